//! Integration tests of sunline-core: one binary, modules per topic.

mod centroid;
mod model;
mod util;
