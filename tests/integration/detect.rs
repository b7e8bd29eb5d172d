//! Detection on rendered frames: a hot pixel beside a far beacon, and a close beacon that
//! saturates the sensor. Each test renders a small camera (640x480, the same focal length)
//! for a few seconds and checks every frame's orientation against the simulator's truth.

use beacon_capture::Frame;
use beacon_core::{Id, PAPER_IDS};
use beacon_eval::error_bits;
use beacon_sim::{FrameTruth, Lighting, Scenario, Simulator};
use host_decoder::detect::{Detection, Detector};
use host_decoder::pipeline::{Decoder, DecoderConfig};
use host_decoder::reference::Reference;

/// A standstill scene on a 640x480 camera.
fn standstill(distance_m: f64, seconds: f64, exposure_us: Option<f64>) -> Simulator {
    let mut sc = Scenario::standstill(distance_m, seconds, Lighting::Day);
    sc.camera.width = 640;
    sc.camera.height = 480;
    if let Some(e) = exposure_us {
        sc.camera.exposure_us = e;
    }
    Simulator::new(sc, 1).expect("valid scenario")
}

/// What the robust detector and decoder made of a run.
struct Run {
    /// Frames with a detection at the beacon.
    found: usize,
    /// Of those, frames whose orientation had the true sign (after `skip` frames).
    right: usize,
    /// Frames judged.
    judged: usize,
    /// Detections at the beacon, one per frame in which there was one.
    at_beacon: Vec<Detection>,
    detector: Detector,
    decoder: Decoder,
}

/// Renders every frame, lets `edit` change its pixels, and runs a robust detector and decoder;
/// orientation is judged from frame `skip` on.
fn run(sim: &Simulator, skip: usize, mut edit: impl FnMut(&FrameTruth, &mut [u8])) -> Run {
    let (w, h) = (sim.width(), sim.height());
    let ids: Vec<Id> = PAPER_IDS.iter().map(|s| Id::parse(s).unwrap()).collect();
    let cfg = DecoderConfig::robust();
    let mut r = Run {
        found: 0,
        right: 0,
        judged: 0,
        at_beacon: Vec::new(),
        detector: Detector::new(cfg.detect_params(), Reference::default()),
        decoder: Decoder::new(cfg, &ids).unwrap(),
    };
    let mut buf = vec![0u8; (w * h) as usize];
    for i in 0..sim.frame_count() {
        let truth = sim.render(i, &mut buf);
        edit(&truth, &mut buf);
        let f = Frame::new_checked(i, sim.frame_time_ns(i), w, h, w, &buf).unwrap();
        r.decoder.process(&f);
        r.detector.detect(&f);
        let b = &truth.beacons[0];
        let (Some(p), Some(bit)) = (b.pixel, b.bit) else {
            continue;
        };
        let near = r
            .detector
            .detections()
            .iter()
            .filter(|d| (d.x - p[0]).hypot(d.y - p[1]) < 3.0)
            .min_by(|a, b| {
                let da = (a.x - p[0]).hypot(a.y - p[1]);
                da.total_cmp(&(b.x - p[0]).hypot(b.y - p[1]))
            });
        if let Some(d) = near {
            r.found += 1;
            r.at_beacon.push(*d);
            if i >= skip {
                r.judged += 1;
                r.right += usize::from(d.oriented && (d.anisotropy > 0.0) == (bit == 1));
            }
        }
    }
    r
}

/// The decoded bits of the track at the beacon and their error count (`error_bits`).
fn beacon_track(r: &Run) -> (Option<String>, usize, usize) {
    let rep = r.decoder.report("test");
    let at = r.at_beacon[0];
    let t = rep
        .tracks
        .iter()
        .max_by_key(|t| {
            t.path
                .iter()
                .filter(|p| (p.1 - at.x).hypot(p.2 - at.y) < 3.0)
                .count()
        })
        .expect("a track");
    let (correct, errors) = error_bits(&t.bits, PAPER_IDS[0]);
    (t.beacon.clone(), correct, errors)
}

#[test]
fn a_hot_pixel_beside_a_far_beacon_does_not_blind_it() {
    // 75 m by day: a blob of about 5x5 pixels. A hot pixel 65 DN brighter than the sensor
    // reads, 3 px right of the beacon's centre: it touches the blob in most frames (the
    // camera's idle vibration moves the blob, not the defect).
    let sim = standstill(75.0, 3.0, None);
    let mut hot = None;
    let r = run(
        &sim,
        host_decoder::defects::LEARN_FRAMES as usize,
        |truth, px| {
            let k = *hot.get_or_insert_with(|| {
                let p = truth.beacons[0].pixel.expect("beacon in view");
                (p[1].round() as usize) * 640 + (p[0] + 3.0).round() as usize
            });
            px[k] = px[k].saturating_add(65);
        },
    );
    let k = hot.unwrap();
    let map = r
        .detector
        .defects()
        .expect("robust detector learns defects");
    assert!(map.is_defect((k % 640) as u32, (k / 640) as u32));
    assert_eq!(
        r.found,
        sim.frame_count(),
        "the beacon is detected in every frame"
    );
    assert_eq!(
        r.right, r.judged,
        "{} of {} frames right",
        r.right, r.judged
    );
    let (beacon, correct, errors) = beacon_track(&r);
    assert_eq!(beacon.as_deref(), Some(PAPER_IDS[0]));
    assert!(
        errors == 0 && correct > 30,
        "{correct} correct, {errors} error bits"
    );
}

#[test]
fn a_saturated_close_beacon_keeps_its_orientation() {
    // 15 m with a 5 ms exposure (50 times the default): a plateau at 255 of about 16x16
    // pixels. (Boxes beyond the paper's area limit, from charge blooming along the columns,
    // are the unit test `detect::tests::a_saturated_blob_keeps_its_orientation`.)
    let sim = standstill(15.0, 3.0, Some(5000.0));
    let r = run(&sim, 0, |_, _| {});
    assert_eq!(r.found, sim.frame_count());
    assert!(
        r.at_beacon
            .iter()
            .all(|d| d.saturated && d.blob.peak == 255 && d.blob.box_area() > 100),
        "every detection at the beacon is a saturated plateau"
    );
    assert_eq!(
        r.right, r.judged,
        "{} of {} frames right",
        r.right, r.judged
    );
    let (beacon, correct, errors) = beacon_track(&r);
    assert_eq!(beacon.as_deref(), Some(PAPER_IDS[0]));
    assert!(
        errors == 0 && correct > 20,
        "{correct} correct, {errors} error bits"
    );
}
