//! Evaluation metrics against ground truth: the paper's error-bit count, recognition range and
//! time, tracks per beacon and wrong identifications.
//!
//! Ground truth comes as [`TruthFrame`]s, the subset of the simulator's
//! `/irbeacon/ground_truth` JSON that evaluation needs, so that recorded captures with such a
//! channel can be evaluated as well as streamed simulations.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::report::{Report, TrackReport};

/// The paper's error-bit count of a decoded bit string against the true id: every occurrence
/// of the id string is replaced by X; a leading fragment that is a suffix of the id and a
/// trailing fragment that is a prefix of it count as correct; every other bit is an error.
/// A string too short to contain the id is correct if it appears in the looped id. Returns
/// `(correct, errors)`.
///
/// ```
/// use host_decoder::eval::error_bits;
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

/// Vehicle state in one frame of ground truth.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct TruthVehicle {
    /// Position, metres (world x: forward along the road at the start).
    pub x: f64,
    /// Position, metres (world y: left).
    pub y: f64,
}

/// One beacon in one frame of ground truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TruthBeacon {
    /// Its identifier.
    pub id: String,
    /// Projected centre in the image, if in front of the camera and inside the image.
    pub pixel: Option<[f64; 2]>,
    /// Distance from the camera, metres.
    pub distance_m: f64,
    /// Whether it can be seen (front towards the camera, centre in the image); a beacon not
    /// in view is never associated with a track.
    #[serde(default = "yes")]
    pub in_view: bool,
}

fn yes() -> bool {
    true
}

impl TruthBeacon {
    /// The projected centre if the beacon is in view.
    pub fn visible_pixel(&self) -> Option<[f64; 2]> {
        self.pixel.filter(|_| self.in_view)
    }
}

/// One frame of ground truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TruthFrame {
    /// Frame time.
    pub t_ns: u64,
    /// The vehicle.
    pub vehicle: TruthVehicle,
    /// The beacons.
    pub beacons: Vec<TruthBeacon>,
}

/// Reads one frame of ground truth from the JSON the simulator writes (extra fields ignored).
pub fn truth_from_json(v: &serde_json::Value) -> Result<TruthFrame, serde_json::Error> {
    TruthFrame::deserialize(v)
}

/// A recognition located in time and space.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct Located {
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
    pub first: Option<Located>,
    /// Last correct recognition.
    pub last: Option<Located>,
    /// Bits decoded on its tracks.
    pub bits: usize,
    /// The paper's error bits on its tracks.
    pub error_bits: usize,
    /// Correct recognitions on its tracks.
    pub recognitions: usize,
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

/// Assigns each track to the beacon its detections fall on most often (within `radius_px` of
/// the projected centre in the same frame), or `None` for tracks on distractors.
pub fn assign_tracks(report: &Report, truth: &[TruthFrame], radius_px: f64) -> Vec<Option<String>> {
    let by_t: BTreeMap<u64, &TruthFrame> = truth.iter().map(|f| (f.t_ns, f)).collect();
    report
        .tracks
        .iter()
        .map(|tr| {
            let mut votes: BTreeMap<&str, usize> = BTreeMap::new();
            for &(t, x, y) in &tr.path {
                let Some(f) = by_t.get(&t) else { continue };
                let near = f
                    .beacons
                    .iter()
                    .filter_map(|b| b.visible_pixel().map(|p| (b, (p[0] - x).hypot(p[1] - y))))
                    .filter(|(_, d)| *d <= radius_px)
                    .min_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((b, _)) = near {
                    *votes.entry(b.id.as_str()).or_default() += 1;
                }
            }
            let best = votes.iter().max_by_key(|(_, &v)| v)?;
            // A track that is on a beacon in fewer than half its frames is not that beacon's.
            (*best.1 * 2 >= tr.path.len()).then(|| best.0.to_string())
        })
        .collect()
}

/// Evaluates a report against ground truth (`radius_px`: association radius, see
/// [`assign_tracks`]).
pub fn evaluate(report: &Report, truth: &[TruthFrame], radius_px: f64) -> CaptureEval {
    let owner = assign_tracks(report, truth, radius_px);
    let by_t: BTreeMap<u64, &TruthFrame> = truth.iter().map(|f| (f.t_ns, f)).collect();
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
    let locate = |t: u64, id: &str| -> Located {
        let f = by_t.range(..=t).next_back().map(|(_, f)| *f);
        Located {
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
    locate: &impl Fn(u64, &str) -> Located,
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
mod tests {
    use super::*;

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

    fn truth(n: u64) -> Vec<TruthFrame> {
        (0..n)
            .map(|i| TruthFrame {
                t_ns: i * 10_000_000,
                vehicle: TruthVehicle {
                    x: i as f64 * 0.1,
                    y: 0.0,
                },
                beacons: vec![
                    TruthBeacon {
                        id: "000100110010".into(),
                        pixel: Some([100.0, 100.0]),
                        distance_m: 60.0,
                        in_view: true,
                    },
                    TruthBeacon {
                        id: "010100100110".into(),
                        pixel: Some([300.0, 100.0]),
                        distance_m: 80.0,
                        in_view: true,
                    },
                ],
            })
            .collect()
    }

    fn track(n: u64, x: f64, beacon: Option<&str>, bits: &str, rec: Vec<u64>) -> TrackReport {
        TrackReport {
            track: n,
            first_t_ns: 0,
            last_t_ns: 990_000_000,
            detections: 100,
            path: (0..100).map(|i| (i * 10_000_000, x, 100.5)).collect(),
            bits: bits.into(),
            bit_t_ns: vec![],
            beacon: beacon.map(String::from),
            recognitions_t_ns: rec,
            confidence: 1.0,
            ..TrackReport::default()
        }
    }

    #[test]
    fn evaluation_assigns_tracks_and_counts_wrong_ids() {
        let rep = Report {
            capture: "x".into(),
            mode: "paper".into(),
            frames: 100,
            detections: 300,
            tracks: vec![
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
            ],
            ids: vec![],
            ..Report::default()
        };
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
    }
}
