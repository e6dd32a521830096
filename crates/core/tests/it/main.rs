//! Integration tests of sunline-core: one binary, modules per topic.

// Synthetic test images: values and sizes in range by construction.
#![allow(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    clippy::cast_precision_loss,
    clippy::type_complexity
)]

mod centroid;
mod fuzz;
mod model;
mod util;
