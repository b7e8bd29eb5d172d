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
        let decoded: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let a = Options::try_parse_from(std::iter::once("viewer").chain(opts.iter().copied()))
            .unwrap()
            .decoder;
        let cfg = a.config().unwrap();
        let ids = a.ids_for(&cfg).unwrap();
        let tl = viewer::model::decode_capture(&info, &cfg, &ids, None).unwrap();
        let shown = serde_json::to_value(tl.report.as_ref().unwrap()).unwrap();
        assert!(
            decoded["tracks"].as_array().is_some_and(|t| !t.is_empty()),
            "{opts:?}"
        );
        assert_eq!(shown, decoded, "{opts:?}");
    }
}
