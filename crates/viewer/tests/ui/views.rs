//! The main views rendered headless: what they show, how they react, and snapshots.

use std::time::Duration;

use egui_kittest::kittest::Queryable;
use egui_kittest::SnapshotOptions;
use viewer::screenshot::harness;
use viewer::{ViewerApp, ViewerOptions};

use crate::fixture;

const SIZE: [f32; 2] = [1400.0, 860.0];
/// A frame after two identifier loops: the track is recognised by then.
const FRAME: usize = 250;

#[test]
fn main_view_shows_the_frame_the_detections_and_the_tracks() {
    let app = fixture::app(FRAME);
    let mut h = harness(app, SIZE);
    h.run_steps(4);
    h.get_by_label("Play");
    h.get_by_label("Next recognition");
    h.get_by_label_contains(&format!("frame {FRAME} / 300"));
    let n = h
        .state()
        .session()
        .unwrap()
        .timeline()
        .frame(FRAME)
        .unwrap()
        .detections
        .len();
    assert!(n >= 1);
    h.get_by_label_contains(&format!("{n} detections"));
    h.get_by_label_contains("decoded 300 frames");
    // The beacon's track is listed with its decoded id.
    h.get_by_label_contains("000100110010 100%");
    assert!(h.query_all_by_label("shape distance").count() >= 1);
    h.get_by_label("ground truth");
    // No track selected: no plots.
    assert!(h.query_by_label("Schmitt window sum").is_none());
}

#[test]
fn synthetic_capture_decodes_and_renders_as_its_snapshots() {
    let app = fixture::synthetic_app(FRAME);
    {
        let tl = app.session().unwrap().timeline();
        let f = tl.frame(FRAME).unwrap();
        assert_eq!(f.detections.len(), 1, "{:?}", f.rejected);
        let d = f.detections[0];
        assert!((d.x - fixture::SYN_BEACON.0 as f64).abs() < 0.5);
        assert!((d.y - fixture::SYN_BEACON.1 as f64).abs() < 0.5);
        let reasons: Vec<String> = f.rejected.iter().map(|r| r.reason.to_string()).collect();
        assert!(reasons.iter().any(|r| r == "box area 1"), "{reasons:?}");
        assert!(
            reasons.iter().any(|r| r.starts_with("box area 5")),
            "{reasons:?}"
        );
        let tr = &tl.tracks[&d.track.expect("on a track")];
        assert_eq!(
            tr.beacon.as_ref().map(|b| b.0.as_str()),
            Some("000100110010")
        );
    }
    let mut h = harness(app, SIZE);
    h.run_steps(4);
    // Mesa releases (llvmpipe, or lavapipe where Vulkan drivers are installed) sample the
    // scaled frame texture a little differently: one row of the frame (about 120 pixels)
    // moved between 22.3.6 deb12u1 and deb12u2. A label, an overlay or a panel that changes
    // fails by far more than this.
    let opts = SnapshotOptions::new().max_failed_pixels(400);
    h.snapshot_options("main_view", &opts);
    h.get_by_label_contains("000100110010 100%").click();
    h.run_steps(4);
    h.get_by_label_contains("true id 000100110010: 0 error bits");
    h.snapshot_options("track_selected", &opts);
}

#[test]
fn selecting_a_track_shows_its_plots_bits_and_error_bits() {
    let app = fixture::app(FRAME);
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    h.get_by_label_contains("000100110010 100%").click();
    h.run_steps(4);
    assert!(h.state().selected_track().is_some());
    h.get_by_label("theta (rad)");
    h.get_by_label("Schmitt window sum");
    h.get_by_label("Schmitt state and bits");
    h.get_by_label_contains("decoded id 000100110010");
    h.get_by_label_contains("rotation");
    h.get_by_label_contains("true id 000100110010:");
    h.get_by_label_contains("error bits of");
}

#[test]
fn step_and_next_recognition_move_the_frame() {
    let app = fixture::app(10);
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    h.get_by_label("Step forward").click();
    h.run_steps(2);
    assert_eq!(h.state().frame(), Some(11));
    h.get_by_label("Step back").click();
    h.run_steps(2);
    assert_eq!(h.state().frame(), Some(10));
    h.get_by_label("Next recognition").click();
    h.run_steps(2);
    let f = h.state().frame().unwrap();
    let session = h.state().session().unwrap();
    let tl = session.timeline();
    let t = tl.frames[f].t_ns;
    assert!(f > 10);
    assert!(
        tl.tracks.values().any(|tr| tr.recognitions.contains(&t)),
        "frame {f} has no recognition"
    );
}

#[test]
fn play_advances_in_real_time_and_pause_stops() {
    let app = fixture::app(0);
    let mut h = harness(app, SIZE);
    h.run_steps(1);
    h.get_by_label("Play").click();
    h.run_steps(1);
    assert!(h.state().is_playing());
    // kittest steps a quarter second a pass: two passes are half a second, 50 frames at 100 Hz.
    h.run_steps(2);
    let f = h.state().frame().unwrap();
    assert!((45..=55).contains(&f), "frame {f} after 0.5 s");
    h.get_by_label("Pause").click();
    h.run_steps(1);
    let paused_at = h.state().frame().unwrap();
    h.run_steps(4);
    assert_eq!(h.state().frame(), Some(paused_at));
    assert!(!h.state().is_playing());
}

#[test]
fn changing_the_threshold_redecodes_at_once() {
    let mut app = fixture::app(FRAME);
    {
        let tl = app.session().unwrap().timeline();
        assert!(!tl.frame(FRAME).unwrap().detections.is_empty());
    }
    app.params_mut().unwrap().threshold = 254;
    app.wait_ready(Duration::from_secs(60)).unwrap();
    assert_eq!(app.session().unwrap().config().threshold, 254);
    let tl = app.session().unwrap().timeline();
    let f = tl.frame(FRAME).unwrap();
    assert!(f.detections.is_empty());
    assert!(f.rejected.is_empty());
    assert_eq!(f.threshold, 254);
}

#[test]
fn invalid_parameters_show_the_decoder_error() {
    let mut app = fixture::app(FRAME);
    let p = app.params_mut().unwrap();
    p.schmitt.k1 = 6.0;
    p.schmitt.k2 = 2.0;
    app.apply_params();
    assert!(app.session().unwrap().wait_done(Duration::from_secs(10)));
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    h.get_by_label_contains("decoding stopped: invalid decoder parameters");
}

#[test]
fn a_bad_file_shows_the_error_in_the_window() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("garbage.mcap");
    std::fs::write(&bad, b"\x89MCAP0\r\nthis is not a capture at all").unwrap();
    let app = ViewerApp::open(
        &ViewerOptions {
            capture: bad.clone(),
            ..ViewerOptions::default()
        },
        None,
    );
    let err = app.error().expect("an error").to_string();
    assert!(err.contains("garbage.mcap"), "{err}");
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    h.get_by_label("Cannot open the capture");
    h.get_by_label_contains("garbage.mcap");

    let app = ViewerApp::open(
        &ViewerOptions {
            capture: dir.path().join("missing.mcap"),
            ..ViewerOptions::default()
        },
        None,
    );
    assert!(app.error().unwrap().contains("missing.mcap"));
}

#[test]
fn a_truncated_capture_is_refused_or_shown_up_to_the_cut_with_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let cut = dir.path().join("cut.mcap");
    let bytes = std::fs::read(fixture::synthetic()).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let opts = ViewerOptions {
        capture: cut.clone(),
        decoder: host_decoder::DecoderConfig::paper(),
        ..ViewerOptions::default()
    };
    let app = ViewerApp::open(&opts, None);
    assert!(app.error().expect("refused").contains("cut.mcap"));

    let mut opts = opts;
    opts.open.allow_truncated = true;
    let mut app = ViewerApp::open(&opts, None);
    assert_eq!(app.error(), None);
    let n = app.capture().unwrap().frame_count;
    assert!(n > 0 && n < 300, "{n} frames");
    app.set_frame(n - 1);
    app.wait_ready(Duration::from_secs(60)).unwrap();
    assert!(app.session().unwrap().wait_done(Duration::from_secs(60)));
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    h.get_by_label_contains(&format!("frame {} / {n}", n - 1));
    assert!(h.query_by_label_contains("decoding stopped").is_none());
}

#[test]
fn a_bad_report_is_shown_and_the_capture_still_opens() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report.json");
    std::fs::write(&report, "{\"capture\": 3}").unwrap();
    let opts = ViewerOptions {
        report: Some(report),
        ..fixture::options(0)
    };
    let app = ViewerApp::open(&opts, None);
    assert_eq!(app.error(), None);
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    h.get_by_label_contains("report: ");
    h.get_by_label_contains("is not a decode report");
}

#[test]
fn a_loaded_report_gives_the_tracks() {
    let info = viewer::model::CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    let ids = vec![beacon_core::Id::parse_len("000100110010", 12).unwrap()];
    let tl =
        viewer::model::decode_capture(&info, &host_decoder::DecoderConfig::paper(), &ids, None)
            .unwrap();
    let mut report = tl.report.unwrap();
    // Renumber, so that the listed tracks can only come from the file.
    for t in &mut report.tracks {
        t.track += 1000;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("report.json");
    std::fs::write(&path, serde_json::to_string(&report).unwrap()).unwrap();
    let opts = ViewerOptions {
        report: Some(path),
        ..fixture::options(FRAME)
    };
    let mut app = ViewerApp::open(&opts, None);
    app.wait_ready(Duration::from_secs(60)).unwrap();
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    let long = report.tracks.iter().find(|t| t.detections >= 5).unwrap();
    h.get_by_label_contains(&format!("Track {} ", long.track));
    h.get_by_label("tracks from the report");
}

#[test]
fn the_pixel_under_the_pointer_is_read_out_and_scrolling_zooms() {
    let app = fixture::synthetic_app(FRAME);
    let info = app.capture().unwrap().clone();
    let frame = viewer::model::read_frame(&info, FRAME).unwrap();
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    let label = h.get_by_label_contains("pixel: move the pointer").rect();
    // Well inside the frame view, below the label row.
    let at = egui::pos2(label.min.x + 240.0, label.max.y + 300.0);
    h.hover_at(at);
    h.run_steps(2);
    let text = h
        .get_by_label_contains("pixel x ")
        .value()
        .unwrap_or_default();
    let nums: Vec<i64> = text
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let (x, y, v) = (nums[0], nums[1], nums[2]);
    assert_eq!(frame.value(x, y), Some(v as u8), "{text}");

    let before = h.get_by_label_contains("zoom ").value().unwrap_or_default();
    h.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Point,
        delta: egui::vec2(0.0, 120.0),
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Wheel,
        modifiers: egui::Modifiers::NONE,
    });
    h.run_steps(6);
    let after = h.get_by_label_contains("zoom ").value().unwrap_or_default();
    assert_ne!(before, after);
    let zoom = |s: &str| s.split_whitespace().nth(1).unwrap().parse::<f32>().unwrap();
    assert!(zoom(&after) > zoom(&before), "{before} -> {after}");
}

#[test]
fn clicking_a_track_in_the_frame_selects_it_and_arrow_keys_step() {
    let app = fixture::synthetic_app(FRAME);
    let mut h = harness(app, SIZE);
    h.run_steps(2);
    assert_eq!(h.state().selected_track(), None);
    let (bx, by) = fixture::SYN_BEACON;
    let at = h
        .state()
        .screen_pos_of(bx as f64, by as f64)
        .expect("frame drawn");
    h.hover_at(at);
    h.run_steps(1);
    h.event(egui::Event::PointerButton {
        pos: at,
        button: egui::PointerButton::Primary,
        pressed: true,
        modifiers: egui::Modifiers::NONE,
    });
    h.event(egui::Event::PointerButton {
        pos: at,
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: egui::Modifiers::NONE,
    });
    h.run_steps(2);
    assert_eq!(h.state().selected_track(), Some(0));
    h.get_by_label("Track 0");
    h.key_press(egui::Key::ArrowRight);
    h.run_steps(1);
    assert_eq!(h.state().frame(), Some(FRAME + 1));
    h.key_press(egui::Key::ArrowLeft);
    h.key_press(egui::Key::ArrowLeft);
    h.run_steps(2);
    assert_eq!(h.state().frame(), Some(FRAME - 1));
}
