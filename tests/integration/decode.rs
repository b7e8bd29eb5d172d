//! `irbeacon decode` and the decoder library end to end: shared fixtures, bad input, simulated
//! standstill and drive captures in both modes.

use beacon_capture::Frame;
use beacon_core::Id;
use beacon_eval::{error_bits, evaluate, TruthFrame};
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::{Decoder, DecoderConfig, Report};

use crate::util::{irbeacon, irbeacon_bounded, shared_fixture, stderr, stdout};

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
    // Every frame rgb8: nothing decodable is an error, not an empty report.
    let cases = [
        ("rgb8.mcap", "rgb8"),
        ("truncated.mcap", "truncated"),
        ("not-an-mcap.bin", "not an MCAP"),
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
    for (flag, needle) in [
        ("--clock-range=60", "--clock-range 60: "),
        ("--clock-range=-1", "--clock-range -1: "),
        ("--min-confidence=1", "--min-confidence 1: "),
        ("--min-among-beacons=0", "--min-among-beacons 0: "),
        ("--tolerance=0.6", "--tolerance 0.6: "),
    ] {
        let o = irbeacon(&["decode", plain.to_str().unwrap(), flag]);
        assert_eq!(o.status.code(), Some(2), "{flag}");
        let e = stderr(&o);
        assert!(
            e.contains(needle) && e.contains("is outside"),
            "{flag}: {e}"
        );
    }
    // An option that the mode ignores is an error naming the mode, not silently dropped.
    for (args, needle) in [
        (
            &["--threshold", "40"][..],
            "--threshold has no effect in robust mode",
        ),
        (
            &["--max-distance", "9"][..],
            "--max-distance has no effect in robust mode",
        ),
        (
            &["--mode", "paper", "--tolerance", "0.2"][..],
            "--tolerance has no effect in paper mode",
        ),
    ] {
        let mut all = vec!["decode", plain.to_str().unwrap()];
        all.extend_from_slice(args);
        let o = irbeacon(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    }
    // A frame whose data is short is skipped and counted (the reader may end there); with
    // --strict it ends the decode.
    let short = shared_fixture("short-data.mcap");
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("short.json");
    let o = irbeacon(&[
        "decode",
        short.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipped frame 4"), "{}", stderr(&o));
    let rep: Report = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(rep.frames_skipped, 1);
    assert!(
        rep.skipped_frames[0].reason.contains("message 4"),
        "{rep:?}"
    );
    let o = irbeacon(&["decode", short.to_str().unwrap(), "--strict"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--strict"), "{}", stderr(&o));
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

/// Synthetic frames: 64x48, background 3, beacon B1 at (20, 16) drawn as 4x4 LED groups of
/// 2x2 pixels showing its line code at `t_ns`, or no beacon.
fn synthetic_frame(t_ns: u64, visible: bool) -> Vec<u8> {
    const W: usize = 64;
    let mut px = vec![3u8; W * 48];
    if visible {
        let id = Id::parse("000100110010").unwrap();
        let p = beacon_core::symbol_at(&id, &beacon_core::LineCode::default(), t_ns).pattern();
        for (r, row) in p.iter().enumerate() {
            for (c, &on) in row.iter().enumerate() {
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    if on {
                        px[(16 + 2 * r + dy) * W + 20 + 2 * c + dx] = 200;
                    }
                }
            }
        }
    }
    px
}

/// Writes an MCAP capture of synthetic frames `(t_ns, beacon visible)`.
fn write_synthetic(path: &std::path::Path, frames: &[(u64, bool)]) {
    let mut w = beacon_capture::CaptureWriter::create(path, &Default::default()).unwrap();
    for &(t, visible) in frames {
        w.write_frame(t, 64, 48, 64, &synthetic_frame(t, visible))
            .unwrap();
    }
    w.finish().unwrap();
}

/// Writes CDR image payloads `(log_time, payload)` on /camera/image_raw with the mcap crate
/// (so that frames our writer refuses can be written).
fn write_payloads(path: &std::path::Path, msgs: &[(u64, Vec<u8>)]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::Writer::new(file).unwrap();
    let schema = w
        .add_schema(
            "sensor_msgs/msg/Image",
            "ros2msg",
            beacon_capture::schemas::IMAGE_MSG_DEF.as_bytes(),
        )
        .unwrap();
    let ch = w
        .add_channel(
            schema,
            "/camera/image_raw",
            "cdr",
            &std::collections::BTreeMap::new(),
        )
        .unwrap();
    for (k, (t, payload)) in msgs.iter().enumerate() {
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: k as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&h, payload).unwrap();
    }
    w.finish().unwrap();
}

/// A CDR Image message of `w`x`h` mono8 pixels with row step `step`.
fn image_msg(t_ns: u64, w: u32, h: u32, step: u32, data: &[u8]) -> Vec<u8> {
    let mut m = Vec::new();
    beacon_capture::encode_image(&mut m, t_ns, "cam", h, w, "mono8", step, data).unwrap();
    m
}

const MS: u64 = 1_000_000;

#[test]
fn outputs_never_overwrite_inputs_or_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cap = d.join("a.mcap");
    let frames: Vec<(u64, bool)> = (0..300).map(|i| (i * 10 * MS, true)).collect();
    write_synthetic(&cap, &frames);
    let before = std::fs::read(&cap).unwrap();
    std::os::unix::fs::symlink(&cap, d.join("link.mcap")).unwrap();
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    let c = p("a.mcap");
    // Issue 13 case 4, and the ways round it: same name, a link, a dotted path, two outputs
    // in one file, decoding through the link.
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![c.clone(), "--annotate".into(), c.clone()],
            "refusing to overwrite",
        ),
        (
            vec![c.clone(), "--json".into(), c.clone()],
            "refusing to overwrite",
        ),
        (
            vec![c.clone(), "--json".into(), p("link.mcap")],
            "resolves to the capture",
        ),
        (
            vec![
                c.clone(),
                "--events".into(),
                format!("{}/./a.mcap", d.display()),
            ],
            "refusing",
        ),
        (
            vec![p("link.mcap"), "--json".into(), c.clone()],
            "refusing to overwrite",
        ),
        (
            vec![
                c.clone(),
                "--json".into(),
                p("x"),
                "--annotate".into(),
                p("x"),
            ],
            "are the same file",
        ),
        (
            vec![
                c.clone(),
                "--json".into(),
                p("x"),
                "--events".into(),
                p("x"),
            ],
            "are the same file",
        ),
    ];
    for (args, needle) in cases {
        let mut all = vec!["decode"];
        all.extend(args.iter().map(String::as_str));
        let o = irbeacon_bounded(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
        assert_eq!(
            std::fs::read(&cap).unwrap(),
            before,
            "{args:?}: input changed"
        );
        assert!(!d.join("x").exists(), "{args:?}");
    }
    // Distinct outputs: all written, whole, and nothing else left in the folder.
    let o = irbeacon_bounded(&[
        "decode",
        &c,
        "--json",
        &p("r.json"),
        "--annotate",
        &p("o.mcap"),
        "--events",
        &p("e.jsonl"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read(&cap).unwrap(), before);
    let mut names: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["a.mcap", "e.jsonl", "link.mcap", "o.mcap", "r.json"]
    );
    let rep: Report = serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
    assert_eq!(rep.tracks_of("000100110010").count(), 1, "{rep:?}");
    // Several captures with the same name would write one report over the other.
    std::fs::create_dir(d.join("b")).unwrap();
    std::fs::copy(&cap, d.join("b/a.mcap")).unwrap();
    let o = irbeacon_bounded(&["decode", &c, &p("b/a.mcap"), "--json", &p("reports")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("would both write"), "{}", stderr(&o));
}

#[test]
fn bad_frames_and_bad_times_are_skipped_counted_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let good = |t: u64| image_msg(t, 64, 48, 64, &synthetic_frame(t, true));
    let msgs = vec![
        (0, good(0)),
        // Issue 13 case 3: width 0, step 0, height 4294967295, no data (step * height = 0).
        (10 * MS, image_msg(10 * MS, 0, u32::MAX, 0, &[])),
        (20 * MS, good(20 * MS)),
        // The same time again: skipped.
        (20 * MS, good(20 * MS)),
        (30 * MS, good(30 * MS)),
        // Data shorter than step * height (the reader may stop after it).
        (40 * MS, image_msg(40 * MS, 64, 48, 64, &[7; 100])),
        (50 * MS, good(50 * MS)),
    ];
    write_payloads(&path, &msgs);
    let before = std::fs::read(&path).unwrap();
    let json = dir.path().join("r.json");
    let o = irbeacon_bounded(&[
        "decode",
        path.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rep: Report = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let skipped: Vec<u64> = rep.skipped_frames.iter().map(|s| s.index).collect();
    assert_eq!(skipped, [1, 3, 5], "{rep:?}");
    assert_eq!(rep.frames_skipped, 3);
    assert!(rep.frames >= 3, "{rep:?}");
    assert!(
        rep.skipped_frames[0].reason.contains("no pixels")
            || rep.skipped_frames[0].reason.contains("pixel")
    );
    assert!(
        rep.skipped_frames[1].reason.contains("not after"),
        "{rep:?}"
    );
    for i in [1, 3, 5] {
        assert!(
            stderr(&o).contains(&format!("skipped frame {i} ")),
            "{}",
            stderr(&o)
        );
    }
    // --strict: the first bad frame ends it, no report.
    let strict = dir.path().join("strict.json");
    let o = irbeacon_bounded(&[
        "decode",
        path.to_str().unwrap(),
        "--strict",
        "--json",
        strict.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    // The reader names the frame as its message ("image message 1 (t 10000000 ns)").
    let e = stderr(&o);
    assert!(
        e.contains("--strict") && (e.contains("frame 1") || e.contains("message 1 (t 10000000")),
        "{e}"
    );
    assert!(!strict.exists());
    assert_eq!(std::fs::read(&path).unwrap(), before, "input unchanged");
}

#[test]
fn a_time_jump_is_a_gap_decoded_at_once() {
    // Issue 13 case 2: four 64x64 frames stamped 0, 10 ms, 1700000000 s and 10 ms later.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("jump.mcap");
    let big = 1_700_000_000 * 1000 * MS;
    let px = vec![9u8; 64 * 64];
    let mut w = beacon_capture::CaptureWriter::create(&path, &Default::default()).unwrap();
    for t in [0, 10 * MS, big, big + 10 * MS] {
        let mut f = px.clone();
        // A bright blob that starts a track in every frame.
        for y in 30..34 {
            f[y * 64 + 30..y * 64 + 34].fill(250);
        }
        w.write_frame(t, 64, 64, 64, &f).unwrap();
    }
    w.finish().unwrap();
    let before = std::fs::read(&path).unwrap();
    let json = dir.path().join("r.json");
    for mode in ["robust", "paper"] {
        let o = irbeacon_bounded(&[
            "decode",
            path.to_str().unwrap(),
            "--mode",
            mode,
            "--all-tracks",
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{mode}: {}", stderr(&o));
        let rep: Report = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        assert_eq!((rep.frames, rep.time_gaps), (4, 1), "{mode}: {rep:?}");
        for tr in &rep.tracks {
            assert!(tr.last_t_ns - tr.first_t_ns <= 10 * MS, "{mode}: {tr:?}");
        }
    }
    assert_eq!(std::fs::read(&path).unwrap(), before);
}

/// Reads the complete lines of an events file, checking that each is a JSON object with a
/// type.
fn event_lines(path: &std::path::Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    complete
        .lines()
        .map(|l| {
            let v: serde_json::Value =
                serde_json::from_str(l).unwrap_or_else(|e| panic!("{l}: {e}"));
            assert!(v["type"].is_string(), "{l}");
            v
        })
        .collect()
}

/// Polls `path` until `done` holds for its events, at most 60 s.
fn wait_for_events(
    path: &std::path::Path,
    child: &mut std::process::Child,
    done: impl Fn(&[serde_json::Value]) -> bool,
) -> Vec<serde_json::Value> {
    let start = std::time::Instant::now();
    loop {
        let ev = event_lines(path);
        if done(&ev) {
            return ev;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the decoder ended early: {ev:?}"
        );
        assert!(start.elapsed().as_secs() < 60, "no event in time: {ev:?}");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

#[test]
fn events_are_streamed_while_the_decode_runs() {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let events = dir.path().join("events.jsonl");
    let json = dir.path().join("r.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_irbeacon"))
        .args(["decode", "-", "--size", "64x48", "--fps", "100", "--events"])
        .arg(&events)
        .arg("--json")
        .arg(&json)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let frame = |i: u64, visible| synthetic_frame(i * 10 * MS, visible);
    // Three seconds of the beacon: the decoder, still waiting for frames, has announced it.
    for i in 0..300 {
        stdin.write_all(&frame(i, true)).unwrap();
    }
    stdin.flush().unwrap();
    let first = wait_for_events(&events, &mut child, |ev| {
        ev.iter().any(|e| e["type"] == "recognition")
    });
    let r = first.iter().find(|e| e["type"] == "recognition").unwrap();
    // No list given: the beacon is named by its least rotation.
    let named = Id::parse(r["beacon"].as_str().unwrap()).unwrap();
    assert!(
        named.same_beacon(&Id::parse("000100110010").unwrap()),
        "{r}"
    );
    for key in ["t_ns", "track", "confidence", "x", "y"] {
        assert!(r[key].is_number(), "{key}: {r}");
    }
    // Three seconds without it: past the re-link horizon the track ends, also announced
    // while the decode runs.
    for i in 300..600 {
        stdin.write_all(&frame(i, false)).unwrap();
    }
    stdin.flush().unwrap();
    let second = wait_for_events(&events, &mut child, |ev| {
        ev.iter().any(|e| e["type"] == "track_end")
    });
    assert!(second.len() > first.len());
    assert_eq!(second[..first.len()], first[..], "the file only grows");
    let end = second.iter().find(|e| e["type"] == "track_end").unwrap();
    assert_eq!((&end["track"], &end["beacon"]), (&r["track"], &r["beacon"]));
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let rep: Report = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(rep.frames, 600);
    assert_eq!(rep.tracks_of("000100110010").count(), 1);
    // A short last frame from the stream is a skipped frame, not an error; events can go to
    // standard output (the summary then goes to standard error).
    let mut child = Command::new(env!("CARGO_BIN_EXE_irbeacon"))
        .args([
            "decode",
            "-",
            "--size",
            "64x48",
            "--fps",
            "100",
            "--events",
            "-",
            "--ids",
            "000100110010",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    for i in 0..300 {
        stdin.write_all(&frame(i, true)).unwrap();
    }
    stdin.write_all(&[1; 100]).unwrap();
    drop(stdin);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.lines().count() >= 2, "{out}");
    for l in out.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert!(
            v["type"] == "recognition" || v["type"] == "track_end",
            "{l}"
        );
    }
    assert!(stderr(&o).contains("skipped frame 300"), "{}", stderr(&o));
    assert!(stderr(&o).contains("000100110010"), "{}", stderr(&o));
}

/// The soak at a small scale (issue 13): 40 s of 100 Hz 320x240 day frames through one
/// decoder; its memory and its live tracks stay bounded and flat.
#[test]
fn soak_memory_and_live_tracks_stay_bounded() {
    let o = irbeacon_bounded(&[
        "bench",
        "--soak",
        "40",
        "--size",
        "320x240",
        "--frames",
        "100",
        "--soak-every",
        "500",
    ]);
    let out = stdout(&o);
    assert!(o.status.success(), "{out}\n{}", stderr(&o));
    assert!(out.contains("soak: PASS"), "{out}");
    // frames t_s rss_MB decoder_MB live lost kept kept_MB omitted allocated longest wall_s
    let rows: Vec<Vec<f64>> = out
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|w| w.parse::<f64>())
                .collect::<Result<_, _>>()
                .ok()?;
            (v.len() == 12).then_some(v)
        })
        .collect();
    assert_eq!(rows.len(), 8, "{out}");
    let at_10s = &rows[1];
    let last = rows.last().unwrap();
    assert_eq!(last[0], 4000.0);
    for r in &rows {
        assert!(r[3] < 300.0, "decoder memory {} MB: {out}", r[3]);
        assert!(
            r[4] + r[5] < 400.0,
            "{} live and lost tracks: {out}",
            r[4] + r[5]
        );
    }
    assert!(
        last[3] - at_10s[3] < 16.0,
        "decoder memory grew from {} to {} MB: {out}",
        at_10s[3],
        last[3]
    );
}
