//! `irbeacon bench` runs every stage on a few small simulated frames and rejects bad sizes.

use crate::util::{irbeacon, stderr, stdout};

#[test]
fn bench_reports_every_stage_as_a_ratio_to_the_read_bound() {
    let o = irbeacon(&[
        "bench",
        "--frames",
        "3",
        "--size",
        "320x240",
        "--passes",
        "1",
        "--threads",
        "2",
    ]);
    let out = stdout(&o);
    assert!(o.status.success(), "{}{}", out, stderr(&o));
    for stage in [
        "memory read (1 thread)",
        "memory read (2 threads)",
        "paper: threshold + label",
        "paper: whole pipeline",
        "robust: background estimate",
        "robust: whole pipeline",
    ] {
        let line = out
            .lines()
            .find(|l| l.starts_with(stage))
            .unwrap_or_else(|| panic!("{stage}: {out}"));
        // frames/s, ns/px and the ratio to the read bound: three positive numbers.
        let nums: Vec<f64> = line[stage.len()..]
            .split_whitespace()
            .filter_map(|w| w.parse().ok())
            .collect();
        assert!(
            nums.len() >= 3 && nums.iter().rev().take(3).all(|&v| v > 0.0),
            "{line}"
        );
    }
    assert!(
        !out.contains("OpenCV peer"),
        "no peer without --peer: {out}"
    );
}

#[test]
fn bench_rejects_a_bad_size_with_exit_code_2() {
    let o = irbeacon(&["bench", "--size", "12x", "--frames", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("12x"), "{}", stderr(&o));
}
