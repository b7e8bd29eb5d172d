//! The `viewer` binary: `--screenshot` and its errors, `--bench-seek`.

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

/// `--bench-seek` decodes forward, seeks and prints times and memory (what is timed is not
/// asserted: only that every line is there with the counts of this capture).
#[test]
fn bench_seek_prints_seek_times_and_memory() {
    let o = viewer()
        .arg(fixture::capture())
        .args(["--mode", "paper", "--bench-seek", "--seeks", "6"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("forward decode: 300 frames"), "{out}");
    // A checkpoint every 100 frames: before frames 0, 100 and 200.
    assert!(
        out.contains("checkpoints: 3 kept, every 100 frames"),
        "{out}"
    );
    assert!(out.contains("timeline: 300 frame summaries"), "{out}");
    // Six seeks from frame 0: the first goes forward; all are counted once.
    let count = |dir: &str| -> usize {
        let line = out.lines().find(|l| l.starts_with(dir)).unwrap();
        line.split_whitespace().nth(2).unwrap().parse().unwrap()
    };
    assert_eq!(count("seek forward:") + count("seek backward:"), 6, "{out}");
    assert!(out.contains("frames decoded per seek: at most"), "{out}");
    assert!(out.contains("process memory: heap"), "{out}");
    // Another spacing from the start; the bulk state is spilled (some of it is on disk).
    let o = viewer()
        .arg(fixture::capture())
        .args(["--bench-seek", "--seeks", "2", "--checkpoint-every", "150"])
        // A directory on disk: a store does not spill into a tmpfs.
        .env("TMPDIR", env!("CARGO_TARGET_TMPDIR"))
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = out.lines().find(|l| l.starts_with("checkpoints:")).unwrap();
    assert!(
        line.starts_with("checkpoints: 2 kept, every 150 frames"),
        "{out}"
    );
    assert!(!line.contains(" and 0.0 MiB on disk"), "{line}");
}
