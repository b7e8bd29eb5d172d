//! Helpers shared by the integration tests.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the real `irbeacon` binary with `args`.
pub fn irbeacon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_irbeacon"))
        .args(args)
        .output()
        .expect("run irbeacon")
}

/// Standard output as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The shared fixtures folder (`../shared/fixtures` beside the repository).
#[allow(dead_code)]
pub fn shared_fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/fixtures")
        .join(name)
}
