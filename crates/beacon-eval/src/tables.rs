//! The text tables the `irbeacon` commands print, built from result rows.
//!
//! Every function returns the whole table as a `String` (lines ending in `\n`), so that the
//! command line only prints it and the layout is tested here.

use std::fmt::Write;

use beacon_sim::Lighting;

use crate::accuracy::Metrics;
use crate::experiments::{drive_averages, Ablation, DriveRow, RangeRow, StandstillRow};
use crate::localization::ObservationStats;
use crate::metrics::CaptureEval;
use crate::paper::{drive_b1_first_m, lighting_name, standstill_note};
use crate::street::Targets;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |v| format!("{v:.digits$}"))
}

/// Table I: one line per distance and mode, with the paper's finding beside paper mode.
pub fn standstill(rows: &[StandstillRow], lighting: Lighting, seconds: f64, seed: u64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Table I (standstill, {}, {seconds:.1} s, seed {seed}): one beacon 000100110010",
        lighting_name(lighting)
    );
    let _ = writeln!(
        s,
        "{:>6} {:>7} {:>7} {:>10} {:>7} {:>6} {:>7} {:>8} {:>9} {:>6}  paper",
        "dist m",
        "mode",
        "frames",
        "detections",
        "tracks",
        "bits",
        "errors",
        "BER %",
        "1st id s",
        "wrong"
    );
    for r in rows {
        let b = &r.eval.beacons[0];
        let _ = writeln!(
            s,
            "{:>6.0} {:>7} {:>7} {:>10} {:>7} {:>6} {:>7} {:>8.2} {:>9} {:>6}  {}",
            r.distance_m,
            r.mode,
            r.eval.frames,
            b.detections,
            b.tracks,
            b.bits,
            b.error_bits,
            100.0 * b.bit_error_rate(),
            opt(b.first.map(|f| f.t_s), 2),
            r.eval.wrong_identifications,
            if r.mode == "paper" {
                standstill_note(r.distance_m)
            } else {
                ""
            }
        );
    }
    s.push_str(
        "(detections, tracks, bits, errors: on the beacon, by ground truth; wrong: tracks \
         claiming a beacon they are not on, e.g. glints)\n",
    );
    s
}

/// Table II: per run and beacon, then the averages per lighting and mode.
pub fn drive(rows: &[DriveRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4} {:>5} {:>7} {:>6} {:>6} {:>6}  {:<4} {:>6} {:>9} {:>9} {:>6} {:>6} {:>6}",
        "run",
        "light",
        "mode",
        "frames",
        "dets",
        "tracks",
        "bcn",
        "tracks",
        "first m",
        "last m",
        "bits",
        "errors",
        "wrong"
    );
    for r in rows {
        for (k, b) in r.eval.beacons.iter().enumerate() {
            let head = if k == 0 {
                format!(
                    "{:>4} {:>5} {:>7} {:>6} {:>6} {:>6}",
                    r.run, r.lighting, r.mode, r.eval.frames, r.eval.detections, r.eval.tracks
                )
            } else {
                format!(
                    "{:>4} {:>5} {:>7} {:>6} {:>6} {:>6}",
                    "", "", "", "", "", ""
                )
            };
            let _ = writeln!(
                s,
                "{head}  B{:<3} {:>6} {:>9} {:>9} {:>6} {:>6} {:>6}",
                k + 1,
                b.tracks,
                opt(b.first.map(|f| f.distance_m), 1),
                opt(b.last.map(|f| f.distance_m), 1),
                b.bits,
                b.error_bits,
                if k == 0 {
                    r.eval.wrong_identifications.to_string()
                } else {
                    String::new()
                }
            );
        }
    }
    s.push_str("averages (first/last recognition: distance to the beacon):\n");
    for a in drive_averages(rows) {
        let (l, m) = (&a.lighting, &a.mode);
        for (k, b) in a.beacons.iter().enumerate() {
            let paper = if k == 0 && m == "paper" {
                let lighting = if l == "night" {
                    Lighting::Night
                } else {
                    Lighting::Day
                };
                format!("   [paper: ~{:.0} m]", drive_b1_first_m(lighting))
            } else {
                String::new()
            };
            let _ = writeln!(
                s,
                "  {l:<5} {m:<7} B{}: recognised in {}/{} runs, first at {:.1} m ({:.2} s), bits {}, correct {:.2} %{paper}",
                k + 1,
                b.recognised_runs,
                b.runs,
                b.first_m,
                b.first_s,
                b.bits,
                b.correct_pct(),
            );
        }
        let _ = writeln!(s, "  {l:<5} {m:<7} wrong identifications: {}", a.wrong);
    }
    s
}

/// The range table: bit error rate, detection rate and first identification per distance.
pub fn range(rows: &[RangeRow], lighting: Lighting, seconds: f64, seed: u64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Range ({}, {seconds:.1} s per distance, seed {seed})",
        lighting_name(lighting)
    );
    let _ = writeln!(
        s,
        "{:>6} {:>7} {:>8} {:>10} {:>10} {:>6}",
        "dist m", "mode", "BER %", "det rate", "1st id s", "wrong"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:>6.0} {:>7} {:>8.2} {:>10.3} {:>10} {:>6}",
            r.distance_m,
            r.mode,
            100.0 * r.ber,
            r.detection_rate,
            opt(r.first_id_s, 2),
            r.wrong
        );
    }
    s
}

/// The ablation as a Markdown table: error bits / bits at standstill, B1's first recognition
/// distance and the wrong identifications in each drive.
pub fn ablation(a: &Ablation, lighting: Lighting, seed: u64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "Ablation ({}, seed {seed}): error bits / bits decoded; drive: B1 first recognition distance, wrong ids",
        lighting_name(lighting)
    );
    let mut head = format!("| {:<22} |", "variant");
    for name in &a.jobs {
        head += &format!(" {name:>14} |");
    }
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "|{}|", vec!["---"; a.jobs.len() + 1].join("|"));
    for (v, vname) in a.variants.iter().enumerate() {
        let mut line = format!("| {vname:<22} |");
        for (j, name) in a.jobs.iter().enumerate() {
            let e = &a.results[j][v];
            let b = &e.beacons[0];
            let cell = if name.starts_with("drive") {
                format!(
                    "{} m, {} wrong",
                    opt(b.first.map(|f| f.distance_m), 0),
                    e.wrong_identifications
                )
            } else {
                format!("{}/{}", b.error_bits, b.bits)
            };
            line += &format!(" {cell:>14} |");
        }
        let _ = writeln!(s, "{line}");
    }
    s
}

/// One decode scored against the truth: a summary line and a line per beacon.
pub fn capture(mode: &str, e: &CaptureEval) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{mode} mode: {} frames, {} detections, {} tracks, {} wrong identifications",
        e.frames, e.detections, e.tracks, e.wrong_identifications
    );
    let _ = writeln!(
        s,
        "  {:<4} {:<14} {:>6} {:>10} {:>10} {:>10} {:>6} {:>6}",
        "", "beacon", "tracks", "first s", "first m", "last m", "bits", "errors"
    );
    for (k, b) in e.beacons.iter().enumerate() {
        let _ = writeln!(
            s,
            "  B{:<3} {:<14} {:>6} {:>10} {:>10} {:>10} {:>6} {:>6}",
            k + 1,
            b.id,
            b.tracks,
            opt(b.first.map(|f| f.t_s), 2),
            opt(b.first.map(|f| f.distance_m), 1),
            opt(b.last.map(|f| f.distance_m), 1),
            b.bits,
            b.error_bits
        );
    }
    s
}

/// Localization accuracy, availability and covariance consistency.
pub fn localization(m: &Metrics) -> String {
    let mut s = String::new();
    let first = m
        .first_fix_s
        .map_or("none".to_string(), |s| format!("{s:.2} s"));
    let _ = writeln!(
        s,
        "  frames {}, fixes {} (availability {:.2} %, {:.2} % after the first fix at {first})",
        m.frames,
        m.fixes,
        100.0 * m.availability,
        100.0 * m.availability_after_first_fix
    );
    let _ = writeln!(
        s,
        "  fixes from beacons {} ({:.2} %, the first at {}; the others from GNSS before it)",
        m.beacon_fixes,
        100.0 * m.availability_beacons,
        m.first_beacon_fix_s
            .map_or("none".to_string(), |s| format!("{s:.2} s"))
    );
    let _ = writeln!(
        s,
        "  frames with a beacon in view {}: availability there {:.2} %",
        m.covered_frames,
        100.0 * m.availability_covered
    );
    let _ = writeln!(
        s,
        "  {:<22} {:>9} {:>9} {:>9} {:>9}",
        "error", "rmse", "p95", "max", "mean"
    );
    for (name, e, unit) in [
        ("position", &m.position, "m"),
        ("lateral", &m.lateral, "m"),
        ("longitudinal", &m.longitudinal, "m"),
        ("heading", &m.heading_deg, "deg"),
    ] {
        let _ = writeln!(
            s,
            "  {:<22} {:>9.4} {:>9.4} {:>9.4} {:>9.4}",
            format!("{name} ({unit})"),
            e.rmse,
            e.p95,
            e.max,
            e.mean
        );
    }
    let _ = writeln!(
        s,
        "  beacons used per fix {:.2}; covariance: mean NEES {:.2} (2 if consistent), {:.1} % inside the 95 % ellipse",
        m.mean_beacons_used,
        m.mean_nees,
        100.0 * m.inside_95
    );
    s
}

/// Whether a localization run met the accuracy and availability targets.
pub fn street_targets(m: &Metrics, t: &Targets) -> String {
    let pass = |ok: bool| if ok { "met" } else { "NOT met" };
    format!(
        "  targets: lateral rmse <= {:.2} m {}, longitudinal rmse <= {:.2} m {}, availability >= {:.1} %: \
         over all frames {}, after the first fix {}, with a beacon in view {}\n",
        t.lateral_rmse_m,
        pass(m.lateral.rmse <= t.lateral_rmse_m),
        t.longitudinal_rmse_m,
        pass(m.longitudinal.rmse <= t.longitudinal_rmse_m),
        100.0 * t.availability,
        pass(m.availability >= t.availability),
        pass(m.availability_after_first_fix >= t.availability),
        pass(m.availability_covered >= t.availability),
    )
}

/// What became of the observations of a localization run.
pub fn observations(st: &ObservationStats) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  observations: {} in {} of {} frames ({:.2} per frame); used {}, rejected {}, other {}",
        st.observations,
        st.frames_observed,
        st.frames,
        st.observations as f64 / st.frames.max(1) as f64,
        st.used,
        st.rejected,
        st.other
    );
    let _ = writeln!(
        s,
        "  against the truth: {} with a wrong identifier ({} of them used), {} spurious ({} used)",
        st.wrong_id, st.wrong_id_used, st.spurious, st.spurious_used
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{BeaconEval, RecognitionPoint};

    fn eval(first_m: Option<f64>) -> CaptureEval {
        CaptureEval {
            frames: 500,
            detections: 500,
            tracks: 1,
            beacons: vec![BeaconEval {
                id: "000100110010".into(),
                tracks: 1,
                detections: 500,
                frames_in_view: 500,
                first: first_m.map(|d| RecognitionPoint {
                    t_s: 0.92,
                    vehicle_x: 0.0,
                    distance_m: d,
                }),
                last: None,
                bits: 69,
                error_bits: 40,
                recognitions: 2,
            }],
            wrong_identifications: 0,
        }
    }

    #[test]
    fn standstill_lines_carry_the_paper_note_for_paper_mode_only() {
        let rows = [
            StandstillRow {
                distance_m: 120.0,
                mode: "paper".into(),
                eval: eval(Some(120.0)),
            },
            StandstillRow {
                distance_m: 120.0,
                mode: "robust".into(),
                eval: eval(None),
            },
        ];
        let t = standstill(&rows, Lighting::Day, 5.0, 1);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(
            lines[0],
            "Table I (standstill, day, 5.0 s, seed 1): one beacon 000100110010"
        );
        assert_eq!(
            lines[2],
            "   120   paper     500        500       1     69      40    57.97      0.92      0  first errors, missed detections"
        );
        assert_eq!(
            lines[3],
            "   120  robust     500        500       1     69      40    57.97         -      0  "
        );
        assert_eq!(lines.len(), 5);
    }

    #[test]
    fn drive_table_has_a_line_per_beacon_and_the_paper_figure() {
        let rows = [DriveRow {
            run: 0,
            lighting: "night".into(),
            mode: "paper".into(),
            eval: eval(Some(147.44)),
        }];
        let t = drive(&rows);
        assert!(
            t.contains("B1        1     147.4         -     69     40      0"),
            "{t}"
        );
        assert!(
            t.contains("  night paper   B1: recognised in 1/1 runs, first at 147.4 m (0.92 s), bits 69, correct 42.03 %   [paper: ~115 m]"),
            "{t}"
        );
        assert!(
            t.ends_with("  night paper   wrong identifications: 0\n"),
            "{t}"
        );
    }

    #[test]
    fn ablation_cells_depend_on_the_job() {
        let a = Ablation {
            variants: vec!["paper".into()],
            jobs: vec!["120 m".into(), "drive 0".into()],
            results: vec![vec![eval(None)], vec![eval(Some(144.4))]],
        };
        let t = ablation(&a, Lighting::Day, 1);
        assert!(
            t.contains("| paper                  |          40/69 | 144 m, 0 wrong |"),
            "{t}"
        );
        assert!(t.contains("|---|---|---|"), "{t}");
    }

    #[test]
    fn range_and_capture_tables() {
        let t = range(
            &[RangeRow {
                distance_m: 150.0,
                mode: "robust".into(),
                ber: 0.09,
                detection_rate: 1.0,
                first_id_s: None,
                wrong: 0,
            }],
            Lighting::Night,
            10.0,
            1,
        );
        assert!(
            t.starts_with("Range (night, 10.0 s per distance, seed 1)\n"),
            "{t}"
        );
        assert!(
            t.ends_with("   150  robust     9.00      1.000          -      0\n"),
            "{t}"
        );
        let c = capture("robust", &eval(Some(100.0)));
        assert!(
            c.contains(
                "  B1   000100110010        1       0.92      100.0          -     69     40"
            ),
            "{c}"
        );
    }
}
