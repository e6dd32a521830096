//! Integration tests of the `sunline` binary.

mod centroid;
