//! `irbeacon eval` end to end on short simulations: tables, JSON, the range plot, bad input.

use crate::util::{irbeacon, stderr, stdout};

#[test]
fn standstill_table_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("t1.json");
    let o = irbeacon(&[
        "eval",
        "standstill",
        "--distances",
        "60",
        "--seconds",
        "3",
        "--night",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("Table I (standstill, night"), "{out}");
    let rows: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 2, "one row per mode");
    for r in rows {
        let b = &r["eval"]["beacons"][0];
        assert_eq!(b["id"], "000100110010");
        assert_eq!(b["error_bits"], 0, "{r}");
        assert!(b["bits"].as_u64().unwrap() >= 20, "{r}");
        assert!(!b["first"].is_null(), "{r}");
    }
}

#[test]
fn range_writes_a_plot() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("range.svg");
    let o = irbeacon(&[
        "eval",
        "range",
        "--from",
        "50",
        "--to",
        "60",
        "--step",
        "10",
        "--seconds",
        "1.5",
        "--plot",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        stdout(&o)
            .lines()
            .filter(|l| l.trim_start().starts_with("50 ") || l.trim_start().starts_with("60 "))
            .count(),
        4
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("bit error rate"),
        "{}",
        &text[..200.min(text.len())]
    );
}

#[test]
fn bad_arguments_exit_2() {
    for args in [
        &["eval", "standstill", "--distances", "0.5"][..],
        &["eval", "range", "--from", "100", "--to", "50"][..],
        &["eval", "drive", "--mode", "fast"][..],
    ] {
        let o = irbeacon(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn demo_passes_and_writes_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("demo.json");
    let o = irbeacon(&["demo", "--quiet", "--json", json.to_str().unwrap()]);
    let out = stdout(&o);
    assert!(o.status.success(), "{out}\n{}", stderr(&o));
    assert!(out.contains("verdict: PASS"), "{out}");
    let rep: host_decoder::Report = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(rep.frames, 2270);
    for id in beacon_core::PAPER_IDS {
        assert!(rep.tracks_of(id).next().is_some(), "{id} not identified");
    }
}

#[test]
fn stress_lists_runs_and_judges_a_case() {
    let o = irbeacon(&["eval", "stress", "--list"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("unlisted-one-bit-60m"),
        "{}",
        stdout(&o)
    );

    let o = irbeacon(&["eval", "stress", "--case", "no-such-case"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no-such-case"), "{}", stderr(&o));

    // One second of one case in one mode: the table, the reliability table and the JSON.
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("stress.json");
    let o = irbeacon(&[
        "eval",
        "stress",
        "--case",
        "unlisted-one-bit-60m",
        "--mode",
        "paper",
        "--max-seconds",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    let out = stdout(&o);
    assert!(o.status.success(), "{out}\n{}", stderr(&o));
    assert!(
        out.contains("unlisted-one-bit-60m") && out.contains("paper"),
        "{out}"
    );
    assert!(out.contains("reliability (paper, every case)"), "{out}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rows = v.as_array().unwrap();
    assert_eq!(rows.len(), 1);
    assert_eq!(rows[0]["case"], "unlisted-one-bit-60m");
    assert_eq!(rows[0]["false_ids"], 0, "{out}");
}
