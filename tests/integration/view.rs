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

/// The viewer decodes a capture with `decode`'s options (one set of decoder options, one
/// decode session) and so holds the tracks of `decode`'s report, whole.
#[test]
fn the_viewer_decodes_a_capture_as_decode_does_with_the_same_options() {
    use beacon_sim::{Lighting, Scenario};
    use clap::Parser;
    #[derive(Parser)]
    struct Options {
        #[command(flatten)]
        decoder: host_decoder::args::DecoderArgs,
    }
    let dir = tempfile::tempdir().unwrap();
    let mut sc = Scenario::standstill(50.0, 2.5, Lighting::Night);
    sc.camera.width = 320;
    sc.camera.height = 240;
    let toml = dir.path().join("s.toml");
    std::fs::write(&toml, sc.to_toml_string()).unwrap();
    let cap = dir.path().join("s.mcap");
    let o = irbeacon(&[
        "simulate",
        "--scenario",
        toml.to_str().unwrap(),
        "-o",
        cap.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info = viewer::model::CaptureInfo::open(&cap, &Default::default()).unwrap();
    let option_sets: [&[&str]; 3] = [
        &[],
        &["--mode", "paper", "--threshold", "7"],
        &[
            "--disable",
            "soft-bits",
            "--ids",
            "000100110010,001001100101",
            "--min-confidence",
            "0.995",
        ],
    ];
    for opts in option_sets {
        let json = dir.path().join("r.json");
        let mut args = vec![
            "decode",
            cap.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ];
        args.extend_from_slice(opts);
        let o = irbeacon(&args);
        assert!(o.status.success(), "{opts:?}: {}", stderr(&o));
        let written = std::fs::read_to_string(&json).unwrap();
        let decoded: serde_json::Value = serde_json::from_str(&written).unwrap();
        let a = Options::try_parse_from(std::iter::once("viewer").chain(opts.iter().copied()))
            .unwrap()
            .decoder;
        let mut cfg = a.config().unwrap();
        // As `decode` without `--all-tracks`, and as the viewer's decode thread: tracks that
        // named nothing are counted, not listed.
        cfg.all_tracks = false;
        let ids = a.ids_for(&cfg).unwrap();
        let tl = viewer::model::decode_capture(&info, &cfg, &ids, None).unwrap();
        // Compared as the text `decode` writes: parsing the file back may round the last
        // digit of a float differently.
        let shown = serde_json::to_string(tl.report.as_ref().unwrap()).unwrap() + "\n";
        assert!(
            decoded["tracks"].as_array().is_some_and(|t| !t.is_empty()),
            "{opts:?}"
        );
        if shown != written {
            let shown: serde_json::Value = serde_json::from_str(&shown).unwrap();
            panic!("{opts:?}: {:?}", first_difference(&shown, &decoded, ""));
        }
    }
}

/// The path of the first place where `a` and `b` differ, with both values there.
fn first_difference(a: &serde_json::Value, b: &serde_json::Value, at: &str) -> Option<String> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| {
                let (u, v) = (
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                );
                first_difference(u, v, &format!("{at}.{k}"))
            })
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (u, v))| first_difference(u, v, &format!("{at}[{i}]"))),
        _ if a == b => None,
        _ => Some(format!("{at}: {a} against {b}")),
    }
}
