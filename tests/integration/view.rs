//! `irbeacon view` forwards to the `viewer` binary, or says how to build it.

use crate::util::{irbeacon, stderr};

#[test]
fn view_without_a_capture_is_a_usage_error() {
    let o = irbeacon(&["view"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn view_of_a_missing_capture_exits_2_naming_it_or_the_missing_viewer() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nowhere.mcap");
    let png = dir.path().join("shot.png");
    let o = irbeacon(&[
        "view",
        missing.to_str().unwrap(),
        "--screenshot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    // With the viewer built beside irbeacon its error names the capture; without, the build step.
    assert!(
        e.contains("nowhere.mcap") || e.contains("cargo build --release -p viewer"),
        "{e}"
    );
    assert!(!png.exists());
}
