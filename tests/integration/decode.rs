//! `irbeacon decode` and the decoder library end to end: shared fixtures, bad input, simulated
//! standstill and drive captures in both modes.

use beacon_capture::Frame;
use beacon_core::Id;
use beacon_eval::{error_bits, evaluate, TruthFrame};
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::{Decoder, DecoderConfig, Report};

use crate::util::{irbeacon, shared_fixture, stderr, stdout};

fn paper_ids() -> Vec<Id> {
    beacon_core::PAPER_IDS
        .iter()
        .map(|s| Id::parse(s).unwrap())
        .collect()
}

/// Streams a scenario through both decoders, returning their reports and the ground truth.
fn simulate_and_decode(sc: Scenario, seed: u64) -> (Report, Report, Vec<TruthFrame>) {
    let sim = Simulator::new(sc, seed).unwrap();
    let ids = paper_ids();
    let mut paper = Decoder::new(DecoderConfig::paper(), &ids).unwrap();
    let mut robust = Decoder::new(DecoderConfig::robust(), &ids).unwrap();
    let (w, h) = (sim.width(), sim.height());
    let mut buf = vec![0u8; (w * h) as usize];
    let mut truth = Vec::new();
    for i in 0..sim.frame_count() {
        let t = sim.render(i, &mut buf);
        let f = Frame::new_checked(i, t.t_ns, w, h, w, &buf).unwrap();
        paper.process(&f);
        robust.process(&f);
        truth.push(TruthFrame::from_json(&serde_json::to_value(&t).unwrap()).unwrap());
    }
    (paper.report("paper"), robust.report("robust"), truth)
}

#[test]
fn standstill_40_to_100_m_decodes_without_error_bits_in_both_modes() {
    for (d, light) in [
        (40.0, Lighting::Day),
        (70.0, Lighting::Night),
        (100.0, Lighting::Day),
    ] {
        let (paper, robust, truth) = simulate_and_decode(Scenario::standstill(d, 3.0, light), 7);
        for rep in [&paper, &robust] {
            let e = evaluate(rep, &truth, 6.0);
            let b = &e.beacons[0];
            assert!(
                b.first.is_some(),
                "{d} m {}: beacon not recognised: {e:?}",
                rep.mode
            );
            assert!(b.bits >= 35, "{d} m {}: only {} bits", rep.mode, b.bits);
            assert_eq!(b.error_bits, 0, "{d} m {}: {e:?}", rep.mode);
            assert_eq!(e.wrong_identifications, 0, "{d} m {}", rep.mode);
        }
    }
}

#[test]
fn drive_recognises_all_three_beacons_without_wrong_identification() {
    let (paper, robust, truth) = simulate_and_decode(Scenario::drive(Lighting::Day), 3);
    for rep in [&paper, &robust] {
        let e = evaluate(rep, &truth, 6.0);
        for (k, b) in e.beacons.iter().enumerate() {
            assert!(b.first.is_some(), "{}: B{} not recognised", rep.mode, k + 1);
        }
        assert_eq!(e.wrong_identifications, 0, "{}: {e:?}", rep.mode);
    }
    // The robust pipeline recognises B1 (150 m from the start) at least 140 m away.
    let er = evaluate(&robust, &truth, 6.0);
    let r1 = er.beacons[0].first.unwrap();
    assert!(
        r1.distance_m >= 140.0,
        "robust B1 first recognised at {r1:?}"
    );
    let bits: usize = er.beacons.iter().map(|b| b.bits).sum();
    let errs: usize = er.beacons.iter().map(|b| b.error_bits).sum();
    assert!(errs * 50 <= bits, "robust: {errs} error bits of {bits}");
}

#[test]
fn shared_fixtures_decode_to_reports_without_beacons() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["plain.mcap", "lz4.mcap", "zstd.mcap", "padded.mcap"] {
        let out = dir.path().join(format!("{name}.json"));
        let o = irbeacon(&[
            "decode",
            shared_fixture(name).to_str().unwrap(),
            "--json",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        assert!(
            stdout(&o).contains("no beacon identified"),
            "{name}: {}",
            stdout(&o)
        );
        let rep: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        assert_eq!(rep["frames"], 10, "{name}");
        assert_eq!(rep["capture"], name);
        for key in ["mode", "detections", "tracks"] {
            assert!(rep.get(key).is_some(), "{name}: no {key}");
        }
        assert!(rep["tracks"]
            .as_array()
            .unwrap()
            .iter()
            .all(|t| t["beacon"].is_null()));
    }
}

#[test]
fn bad_captures_and_ids_fail_with_exit_2() {
    let cases = [
        ("rgb8.mcap", "rgb8"),
        ("truncated.mcap", "truncated"),
        ("not-an-mcap.bin", "not an MCAP"),
        ("short-data.mcap", "message 4"),
        ("two-cameras.mcap", "/cam_right/image_raw"),
    ];
    for (name, needle) in cases {
        let o = irbeacon(&["decode", shared_fixture(name).to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{name}");
        let e = stderr(&o);
        assert!(e.contains(needle), "{name}: {e}");
        assert!(!e.contains("panicked"), "{name}: {e}");
    }
    let plain = shared_fixture("plain.mcap");
    for (ids, needle) in [
        ("0001001100", "expected 12"),
        ("010101010101", "periodic"),
        ("000100110010,001001100100", "rotations of each other"),
        ("00010011001x", "not 0 or 1"),
    ] {
        let o = irbeacon(&["decode", plain.to_str().unwrap(), "--ids", ids]);
        assert_eq!(o.status.code(), Some(2), "{ids}");
        assert!(stderr(&o).contains(needle), "{ids}: {}", stderr(&o));
    }
    for range in ["--clock-range=60", "--clock-range=-1"] {
        let o = irbeacon(&["decode", plain.to_str().unwrap(), range]);
        assert_eq!(o.status.code(), Some(2), "{range}");
        assert!(stderr(&o).contains("outside"), "{range}: {}", stderr(&o));
    }
    let o = irbeacon(&["decode", "/nonexistent/x.mcap"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/x.mcap"), "{}", stderr(&o));
}

#[test]
fn cli_decodes_a_simulated_capture_in_both_modes() {
    let dir = tempfile::tempdir().unwrap();
    // A small sensor keeps the file small; the optics are those of the default camera.
    let mut sc = Scenario::standstill(50.0, 3.0, Lighting::Night);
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
        "--compression",
        "lz4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for mode in ["paper", "robust"] {
        let json = dir.path().join(format!("{mode}.json"));
        let ann = dir.path().join(format!("{mode}-overlay.mcap"));
        let o = irbeacon(&[
            "decode",
            cap.to_str().unwrap(),
            "--mode",
            mode,
            "--json",
            json.to_str().unwrap(),
            "--annotate",
            ann.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{mode}: {}", stderr(&o));
        // Paper mode matches the paper's three identifiers by default; robust mode without
        // `--ids` names any admissible identifier, by its least rotation.
        let name = if mode == "paper" {
            "000100110010"
        } else {
            "000010011001"
        };
        assert!(stdout(&o).contains(name), "{mode}: {}", stdout(&o));
        let rep: Report = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        assert_eq!(rep.frames, 300);
        assert_eq!(rep.mode, mode);
        let tr: Vec<_> = rep.tracks_of("000100110010").collect();
        assert_eq!(tr.len(), 1, "{mode}: {rep:?}");
        assert_eq!(tr[0].bits.len(), tr[0].bit_t_ns.len());
        assert!(!tr[0].recognitions_t_ns.is_empty());
        assert_eq!(tr[0].recognitions.len(), tr[0].recognitions_t_ns.len());
        assert!(tr[0].recognitions.iter().all(|r| r.beacon == name));
        assert!(!tr[0].unconfigured);
        assert_eq!(rep.decision_latency_ns, 0);
        assert_eq!(
            error_bits(&tr[0].bits, "000100110010").1,
            0,
            "{mode}: {}",
            tr[0].bits
        );
        // The overlay file holds one foxglove_msgs/msg/ImageAnnotations message per frame,
        // each with a box around the beacon, stamped with the frame's time.
        let bytes = std::fs::read(&ann).unwrap();
        let mut n = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert_eq!(
                m.channel.schema.as_ref().unwrap().name,
                "foxglove_msgs/msg/ImageAnnotations"
            );
            let v: beacon_capture::foxglove::messages::ImageAnnotations =
                beacon_capture::ros::decode_message(&m.data).unwrap();
            assert!(!v.points.is_empty(), "{v:?}");
            assert_eq!(v.timestamp.map(|t| t.total_nanos()), Some(m.log_time));
            n += 1;
        }
        assert_eq!(n, 300);
    }
}

#[test]
fn clock_recovery_keeps_bits_aligned_with_clock_errors_of_3_and_5_percent() {
    // +3 %: a 67.96 ms bit (issue 12's beacon that was never named); -5 %: a 73.7 ms bit.
    for ppm in [30_000.0, -50_000.0] {
        let mut sc = Scenario::standstill(60.0, 8.0, Lighting::Night);
        sc.beacons[0].clock_ppm = ppm;
        let (_, robust, truth) = simulate_and_decode(sc, 11);
        let e = evaluate(&robust, &truth, 6.0);
        let b = &e.beacons[0];
        assert_eq!(b.tracks, 1, "{ppm}: {e:?}");
        // 8 s at 70 ms / (1 + ppm) a bit: about 110 to 118 bits, none added or lost.
        let expect = 8.0 / (0.070 / (1.0 + ppm * 1e-6));
        assert!(
            (b.bits as f64 - expect).abs() <= 3.0,
            "{ppm}: {} bits, expected {expect:.0}",
            b.bits
        );
        assert_eq!(b.error_bits, 0, "{ppm}: {e:?}");
        let tr = robust.tracks_of("000100110010").next().unwrap();
        let period = tr.bit_period_ns.unwrap();
        let true_period = 70e6 / (1.0 + ppm * 1e-6);
        assert!(
            (period / true_period - 1.0).abs() < 0.0015,
            "{ppm}: period {period}"
        );
    }
}
