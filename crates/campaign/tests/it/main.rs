//! Integration tests of sunline-campaign: plans, the runner on the twin, the store, exports.

// Grid values must come out as the decimals written: exact comparison is the property.
#![allow(clippy::float_cmp)]

mod plan;
mod runner;
