//! Decoder metrics against ground truth: the paper's error-bit count, recognition range and
//! time, tracks per beacon and wrong identifications.

use serde::{Deserialize, Serialize};

use host_decoder::{Report, TrackReport};

use crate::truth::{by_time, track_owner, TruthFrame};

/// The paper's error-bit count of a decoded bit string against the true id: every occurrence
/// of the id string is replaced by X; a leading fragment that is a suffix of the id and a
/// trailing fragment that is a prefix of it count as correct; every other bit is an error.
/// A string too short to contain the id is correct if it appears in the looped id. Returns
/// `(correct, errors)`.
///
/// ```
/// use beacon_eval::metrics::error_bits;
/// assert_eq!(error_bits("11001000010011001010001001100100001", "000100110010"), (34, 1));
/// ```
pub fn error_bits(bits: &str, id: &str) -> (usize, usize) {
    let (b, p) = (bits.as_bytes(), id.as_bytes());
    let n = p.len();
    if n == 0 || b.is_empty() {
        return (0, b.len());
    }
    let mut occ = Vec::new();
    let mut i = 0;
    while i + n <= b.len() {
        if &b[i..i + n] == p {
            occ.push(i);
            i += n;
        } else {
            i += 1;
        }
    }
    if occ.is_empty() {
        let looped = [p, p].concat();
        let ok = b.len() < n && looped.windows(b.len()).any(|w| w == b);
        return if ok { (b.len(), 0) } else { (0, b.len()) };
    }
    let mut correct = occ.len() * n;
    let mut errors = 0;
    // Leading fragment: its longest tail that is a suffix of the id is correct.
    let lead = &b[..occ[0]];
    let k = (0..=lead.len().min(n - 1))
        .rev()
        .find(|&k| lead[lead.len() - k..] == p[n - k..])
        .unwrap_or(0);
    correct += k;
    errors += lead.len() - k;
    // Between occurrences nothing is correct.
    for w in occ.windows(2) {
        errors += w[1] - (w[0] + n);
    }
    // Trailing fragment: its longest head that is a prefix of the id is correct.
    let tail = &b[occ[occ.len() - 1] + n..];
    let k = (0..=tail.len().min(n - 1))
        .rev()
        .find(|&k| tail[..k] == p[..k])
        .unwrap_or(0);
    correct += k;
    errors += tail.len() - k;
    (correct, errors)
}

/// Where and when a recognition happened.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct RecognitionPoint {
    /// Seconds after the first frame.
    pub t_s: f64,
    /// Vehicle x at that time, metres.
    pub vehicle_x: f64,
    /// Distance from the camera to the beacon, metres.
    pub distance_m: f64,
}

/// Results for one beacon.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct BeaconEval {
    /// Its identifier.
    pub id: String,
    /// Tracks that follow it (by ground truth).
    pub tracks: usize,
    /// Detections on those tracks.
    pub detections: u64,
    /// Frames in which it was inside the image.
    pub frames_in_view: u64,
    /// First correct recognition.
    pub first: Option<RecognitionPoint>,
    /// Last correct recognition.
    pub last: Option<RecognitionPoint>,
    /// Bits decoded on its tracks.
    pub bits: usize,
    /// The paper's error bits on its tracks.
    pub error_bits: usize,
    /// Correct recognitions on its tracks.
    pub recognitions: usize,
}

impl BeaconEval {
    /// Error bits per decoded bit (NaN without bits).
    pub fn bit_error_rate(&self) -> f64 {
        if self.bits > 0 {
            self.error_bits as f64 / self.bits as f64
        } else {
            f64::NAN
        }
    }

    /// Frames with a detection on its tracks per frame in view (0 if never in view).
    pub fn detection_rate(&self) -> f64 {
        if self.frames_in_view > 0 {
            self.detections as f64 / self.frames_in_view as f64
        } else {
            0.0
        }
    }
}

/// Results for one capture.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct CaptureEval {
    /// Frames decoded.
    pub frames: u64,
    /// Detections.
    pub detections: u64,
    /// Tracks in the report.
    pub tracks: usize,
    /// Per beacon, in ground-truth order.
    pub beacons: Vec<BeaconEval>,
    /// Tracks claiming a beacon they are not on (or on no beacon at all).
    pub wrong_identifications: usize,
}

impl CaptureEval {
    /// Bits and error bits summed over every beacon.
    pub fn bits_and_errors(&self) -> (usize, usize) {
        self.beacons
            .iter()
            .fold((0, 0), |(b, e), x| (b + x.bits, e + x.error_bits))
    }
}

/// The beacon each track of `report` follows ([`track_owner`]), or `None` for tracks on
/// distractors.
pub fn assign_tracks(report: &Report, truth: &[TruthFrame], radius_px: f64) -> Vec<Option<String>> {
    let idx = by_time(truth);
    report
        .tracks
        .iter()
        .map(|tr| track_owner(&tr.path, |t| idx.get(&t).copied(), radius_px).map(str::to_string))
        .collect()
}

/// Evaluates a report against ground truth (`radius_px`: association radius, see
/// [`track_owner`]).
pub fn evaluate(report: &Report, truth: &[TruthFrame], radius_px: f64) -> CaptureEval {
    let owner = assign_tracks(report, truth, radius_px);
    let by_t = by_time(truth);
    let t0 = truth.first().map_or(0, |f| f.t_ns);
    let mut beacons: Vec<BeaconEval> = Vec::new();
    if let Some(f) = truth.first() {
        for b in &f.beacons {
            beacons.push(BeaconEval {
                id: b.id.clone(),
                ..Default::default()
            });
        }
    }
    for f in truth {
        for (i, b) in f.beacons.iter().enumerate() {
            if b.visible_pixel().is_some() {
                if let Some(e) = beacons.get_mut(i) {
                    e.frames_in_view += 1;
                }
            }
        }
    }
    let locate = |t: u64, id: &str| -> RecognitionPoint {
        let f = by_t.range(..=t).next_back().map(|(_, f)| *f);
        RecognitionPoint {
            t_s: t.saturating_sub(t0) as f64 * 1e-9,
            vehicle_x: f.map_or(0.0, |f| f.vehicle.x),
            distance_m: f
                .and_then(|f| f.beacons.iter().find(|b| b.id == id))
                .map_or(f64::NAN, |b| b.distance_m),
        }
    };
    let mut wrong = 0;
    for (tr, own) in report.tracks.iter().zip(&owner) {
        if let Some(claim) = &tr.beacon {
            if own.as_deref() != Some(claim.as_str()) {
                wrong += 1;
            }
        }
        let Some(own) = own else { continue };
        let Some(e) = beacons.iter_mut().find(|b| &b.id == own) else {
            continue;
        };
        e.tracks += 1;
        e.detections += tr.detections;
        e.bits += tr.bits.len();
        e.error_bits += error_bits(&tr.bits, own).1;
        if tr.beacon.as_deref() == Some(own.as_str()) {
            record_recognitions(e, tr, own, &locate);
        }
    }
    CaptureEval {
        frames: report.frames,
        detections: report.detections,
        tracks: report.tracks.len(),
        beacons,
        wrong_identifications: wrong,
    }
}

fn record_recognitions(
    e: &mut BeaconEval,
    tr: &TrackReport,
    id: &str,
    locate: &impl Fn(u64, &str) -> RecognitionPoint,
) {
    e.recognitions += tr.recognitions_t_ns.len();
    if let Some(&t) = tr.recognitions_t_ns.first() {
        let l = locate(t, id);
        if e.first.is_none_or(|f| l.t_s < f.t_s) {
            e.first = Some(l);
        }
    }
    if let Some(&t) = tr.recognitions_t_ns.last() {
        let l = locate(t, id);
        if e.last.is_none_or(|f| l.t_s > f.t_s) {
            e.last = Some(l);
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::truth::{TruthBeacon, TruthVehicle};

    #[test]
    fn paper_example() {
        assert_eq!(
            error_bits("11001000010011001010001001100100001", "000100110010"),
            (34, 1)
        );
    }

    #[test]
    fn fragments_and_gaps() {
        let id = "000100110010";
        assert_eq!(error_bits(&id.repeat(3), id), (36, 0));
        // Only a prefix: correct.
        assert_eq!(error_bits("00010011", id), (8, 0));
        // A doubled bit between two loops: one error.
        assert_eq!(error_bits(&format!("{id}1{id}"), id), (24, 1));
        // Garbage before: the part that is no suffix of the id is wrong.
        assert_eq!(error_bits(&format!("1111{id}"), id), (12, 4));
        assert_eq!(error_bits(&format!("11110010{id}"), id), (12 + 6, 2));
        assert_eq!(error_bits("", id), (0, 0));
        assert_eq!(error_bits("111111111111111", id), (0, 15));
    }

    /// 100 frames 10 ms apart, B1 at (100, 100) 60 m away, B2 at (300, 100) 80 m away.
    pub(crate) fn truth(n: u64) -> Vec<TruthFrame> {
        (0..n)
            .map(|i| TruthFrame {
                t_ns: i * 10_000_000,
                vehicle: TruthVehicle {
                    x: i as f64 * 0.1,
                    y: 0.0,
                    yaw: 0.0,
                },
                beacons: vec![
                    TruthBeacon::at("000100110010", [100.0, 100.0], 60.0),
                    TruthBeacon::at("010100100110", [300.0, 100.0], 80.0),
                ],
            })
            .collect()
    }

    /// A track of 100 points at `(x, 100.5)` as a decode report would have it.
    pub(crate) fn track(
        n: u64,
        x: f64,
        beacon: Option<&str>,
        bits: &str,
        rec: Vec<u64>,
    ) -> TrackReport {
        let path: Vec<(u64, f64, f64)> = (0..100).map(|i| (i * 10_000_000, x, 100.5)).collect();
        serde_json::from_value(serde_json::json!({
            "track": n, "first_t_ns": 0, "last_t_ns": 990_000_000u64, "detections": 100,
            "path": path, "bits": bits, "bit_t_ns": [], "beacon": beacon,
            "recognitions_t_ns": rec, "confidence": 1.0,
        }))
        .expect("a contract-shaped track")
    }

    /// A report of 100 frames with `tracks`, as a contract-shaped JSON report reads.
    pub(crate) fn report(tracks: Vec<TrackReport>) -> Report {
        serde_json::from_value(serde_json::json!({
            "capture": "x", "mode": "paper", "frames": 100, "detections": 300,
            "tracks": tracks,
        }))
        .expect("a contract-shaped report")
    }

    #[test]
    fn evaluation_assigns_tracks_and_counts_wrong_ids() {
        let rep = report(vec![
            track(
                0,
                100.0,
                Some("000100110010"),
                "000100110010",
                vec![500_000_000],
            ),
            // On B2 but claims B1: wrong.
            track(
                1,
                300.0,
                Some("000100110010"),
                "010100100110",
                vec![600_000_000],
            ),
            // A glint claiming nothing: fine.
            track(2, 700.0, None, "000000", vec![]),
        ]);
        let e = evaluate(&rep, &truth(100), 5.0);
        assert_eq!(e.wrong_identifications, 1);
        assert_eq!(e.beacons[0].tracks, 1);
        assert_eq!(e.beacons[0].error_bits, 0);
        let f = e.beacons[0].first.unwrap();
        assert!(
            (f.t_s - 0.5).abs() < 1e-9 && (f.vehicle_x - 5.0).abs() < 1e-9 && f.distance_m == 60.0
        );
        assert_eq!(e.beacons[1].tracks, 1);
        assert!(e.beacons[1].first.is_none());
        assert_eq!(e.beacons[1].frames_in_view, 100);
        assert_eq!(e.bits_and_errors(), (24, 0));
        assert_eq!(e.beacons[0].detection_rate(), 1.0);
        assert_eq!(e.beacons[0].bit_error_rate(), 0.0);
    }

    #[test]
    fn first_and_last_recognitions_span_every_track_of_a_beacon() {
        let id = "000100110010";
        let rep = report(vec![
            track(
                0,
                100.0,
                Some(id),
                "0001001100",
                vec![300_000_000, 400_000_000],
            ),
            track(1, 101.0, Some(id), "1111", vec![200_000_000]),
        ]);
        let e = evaluate(&rep, &truth(100), 5.0);
        let b = &e.beacons[0];
        assert_eq!(
            (b.tracks, b.recognitions, b.bits, b.error_bits),
            (2, 3, 14, 4)
        );
        assert!((b.first.unwrap().t_s - 0.2).abs() < 1e-9);
        assert!((b.last.unwrap().t_s - 0.4).abs() < 1e-9);
        assert!(BeaconEval::default().bit_error_rate().is_nan());
    }
}
