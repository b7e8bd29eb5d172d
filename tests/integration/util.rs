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

/// Runs `irbeacon args` with its address space limited to 1 GiB and 60 s of wall time, so a
/// reader that trusted a size in the file would fail to allocate (or time out) here; checks
/// that it exited by itself, without a panic or an allocation failure.
pub fn irbeacon_bounded(args: &[&str]) -> std::process::Output {
    let mut script = String::from("ulimit -v 1048576; exec timeout 60 \"$0\"");
    for i in 0..args.len() {
        script.push_str(&format!(" \"${}\"", i + 1));
    }
    let o = std::process::Command::new("sh")
        .arg("-c")
        .arg(&script)
        .arg(env!("CARGO_BIN_EXE_irbeacon"))
        .args(args)
        .output()
        .expect("run irbeacon under ulimit");
    let e = stderr(&o);
    assert!(
        !e.contains("panicked") && !e.contains("memory allocation"),
        "{args:?}: {e}"
    );
    assert_ne!(o.status.code(), Some(124), "{args:?} timed out");
    assert!(o.status.code().is_some(), "{args:?} was killed by a signal");
    o
}
