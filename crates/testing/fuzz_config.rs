//! The fuzz tests' settings, one file that each crate's fuzz test includes with `#[path]` (a
//! crate of its own would be a dependency for two functions): how many inputs and from which
//! seed, so that a run is the same run everywhere, CI included.
//!
//! `SUNLINE_FUZZ_CASES` sets the number of inputs (each test has its default) and
//! `SUNLINE_FUZZ_SEED` another seed than 2004.

use proptest::test_runner::{Config, RngSeed, TestRunner};

/// The number of inputs: `SUNLINE_FUZZ_CASES`, or `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var("SUNLINE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A runner of `cases` inputs on the fixed seed, persisting no failures (proptest prints the
/// failing input, shrunk).
pub fn runner(cases: u32) -> TestRunner {
    TestRunner::new(Config {
        cases,
        failure_persistence: None,
        rng_seed: RngSeed::Fixed(
            std::env::var("SUNLINE_FUZZ_SEED")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(2004),
        ),
        ..Config::default()
    })
}
