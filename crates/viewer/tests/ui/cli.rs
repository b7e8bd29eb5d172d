//! The `viewer` binary: `--screenshot` and its errors.

use std::process::Command;

use crate::fixture;

fn viewer() -> Command {
    Command::new(env!("CARGO_BIN_EXE_viewer"))
}

#[test]
fn screenshot_writes_a_png_of_the_frame() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("shot.png");
    let o = viewer()
        .arg(fixture::capture())
        .args([
            "--mode",
            "paper",
            "--frame",
            "250",
            "--size",
            "1200x800",
            "--screenshot",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let img = image::open(&out).unwrap().to_rgba8();
    assert_eq!(img.dimensions(), (1200, 800));
    // Overlays draw in their own colours: the detection green must be somewhere.
    assert!(
        img.pixels()
            .any(|p| p.0[0] == 80 && p.0[1] == 255 && p.0[2] == 120),
        "no detection box drawn"
    );
}

#[test]
fn screenshot_errors_exit_2_and_name_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("shot.png");
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"nope").unwrap();
    let o = viewer()
        .arg(&bad)
        .arg("--screenshot")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.mcap"), "{err}");
    assert!(!out.exists());

    let o = viewer()
        .arg(fixture::capture())
        .args(["--frame", "5000", "--screenshot"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("300 frames"));

    let o = viewer()
        .arg(fixture::capture())
        .args(["--ids", "0101", "--screenshot"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("'0101'"));
}
