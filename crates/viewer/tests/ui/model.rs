//! The model layer copies the decoder's output faithfully.

use std::time::Duration;

use host_decoder::DecoderConfig;
use viewer::model::{decode_capture, read_frame, CaptureInfo};

use crate::fixture;

#[test]
fn capture_info_has_frames_and_ground_truth() {
    let info = CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    assert_eq!(info.frame_count, (fixture::SECONDS * 100.0) as usize);
    assert_eq!(info.truth.len(), info.frame_count);
    assert_eq!(info.truth_ids(), vec!["000100110010".to_string()]);
    let f = read_frame(&info, 10).unwrap();
    assert_eq!(
        (f.index, f.width, f.height, f.pixels.len()),
        (10, 320, 240, 320 * 240)
    );
    let truth = info.truth_at(f.t_ns).unwrap();
    let [x, y] = truth.beacons[0].pixel.unwrap();
    // The beacon is brighter than the frame's median.
    let v = f.value(x.round() as i64, y.round() as i64).unwrap();
    assert!(v > f.percentile(0.5) + 5, "beacon pixel {v}");
}

#[test]
fn timeline_tracks_match_the_decoder_report() {
    let info = CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    let ids = vec![beacon_core::Id::parse_len("000100110010", 12).unwrap()];
    for cfg in [DecoderConfig::paper(), DecoderConfig::robust()] {
        let tl = decode_capture(&info, &cfg, &ids, None).unwrap();
        assert!(tl.done);
        assert_eq!(tl.frames.len(), info.frame_count);
        let report = tl.report.clone().unwrap();
        assert!(
            !report.tracks.is_empty(),
            "{} found no track",
            cfg.mode_name()
        );
        for rt in &report.tracks {
            let m = &tl.tracks[&rt.track];
            assert_eq!(m.path.len() as u64, rt.detections, "track {}", rt.track);
            assert_eq!(m.estimates.len(), m.path.len());
            assert_eq!(m.recognitions, rt.recognitions_t_ns);
            if cfg.switches.clock_recovery && !m.closed {
                // The report recuts open tracks at the end; the model holds the last interim cut.
                assert!(
                    !m.bits.is_empty() || m.path.len() < 20,
                    "track {} has no bits",
                    rt.track
                );
                continue;
            }
            assert_eq!(
                String::from_utf8_lossy(&m.bits),
                rt.bits,
                "track {}",
                rt.track
            );
            assert_eq!(m.bit_t_ns, rt.bit_t_ns);
        }
        // Every detection is in the frame results, and those with a track point at it.
        let dets: usize = tl.frames.iter().map(|f| f.detections.len()).sum();
        assert_eq!(dets as u64, report.detections);
        for f in &tl.frames {
            for d in f.detections.iter().filter_map(|d| d.track.map(|t| (t, d))) {
                let m = &tl.tracks[&d.0];
                assert!(
                    m.path.iter().any(|p| p.0 == f.t_ns && p.1 == d.1.x),
                    "frame {}",
                    f.index
                );
            }
        }
    }
}

#[test]
fn the_beacon_is_recognised_and_true_id_matches() {
    let app = fixture::app(0);
    let session = app.session().unwrap();
    assert!(session.wait_done(Duration::from_secs(60)));
    let tl = session.timeline();
    let info = app.capture().unwrap();
    let best = tl
        .visible_tracks(5)
        .max_by_key(|t| t.path.len())
        .expect("a track");
    assert_eq!(
        best.beacon.as_ref().map(|b| b.0.as_str()),
        Some("000100110010")
    );
    assert!(!best.recognitions.is_empty());
    assert_eq!(info.true_id_of(best, 6.0).as_deref(), Some("000100110010"));
    // Paper mode keeps the Schmitt trigger's window for every detection.
    assert_eq!(best.schmitt.len(), best.path.len());
}
