//! What the CLI tests share: the binary and scratch folders.

use std::path::PathBuf;
use std::process::Command;

/// The `sunline` binary under test.
pub fn sunline() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sunline"))
}

/// An empty scratch folder of this test process named `name`.
pub fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sunline-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
