//! Integration tests of the `sunline` binary.

// Test data is built in range by construction.
#![allow(clippy::cast_possible_truncation)]

mod budget;
mod calibrate;
mod campaign;
mod centroid;
mod lab;
mod paper;
mod simulate;
mod util;
