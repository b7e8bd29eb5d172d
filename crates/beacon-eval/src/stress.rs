//! Identification you can trust, measured: every recognition of a decode judged against the
//! ground truth (right, wrong, or a false identification of an unlisted or unconfigured
//! beacon), the time each listed beacon took to be named after it came into view, and the
//! reliability of the decoder's confidence.
//!
//! Rules (those of `beacon_sim::stress`): a recognition is *wrong* when it names an
//! identifier on a track of a listed beacon with another identifier (rotations are the same
//! beacon) or on a track of no beacon at all; it is a *false identification* when it names
//! anything on a track of an unlisted or unconfigured beacon. A beacon *comes into view* at
//! the first frame in which the truth has it in view within the naming range.

use std::collections::BTreeMap;

use beacon_core::Id;
use host_decoder::{Report, TrackReport};
use serde::Serialize;

use crate::metrics::error_bits;
use crate::truth::{by_time, track_owner, TruthFrame, ASSOC_RADIUS_PX};

/// One recognition as the decoder decided it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recognition {
    /// Frame time.
    pub t_ns: u64,
    /// The identifier named.
    pub beacon: String,
    /// The decoder's confidence then.
    pub confidence: f64,
}

/// The recognitions of a track, oldest first.
///
/// The report gives the recognition times and the identifier and confidence the track ended
/// with; every recognition is attributed to that identifier and confidence.
pub fn recognitions(track: &TrackReport) -> Vec<Recognition> {
    let Some(beacon) = &track.beacon else {
        return Vec::new();
    };
    track
        .recognitions_t_ns
        .iter()
        .map(|&t_ns| Recognition {
            t_ns,
            beacon: beacon.clone(),
            confidence: track.confidence,
        })
        .collect()
}

/// What a recognition turned out to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// It named the beacon the track is on.
    Right,
    /// It named another identifier, or the track is on no beacon.
    Wrong,
    /// The track is on an unlisted or unconfigured beacon.
    False,
}

/// A recognition and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Judged {
    /// Track number.
    pub track: u64,
    /// The recognition.
    #[serde(flatten)]
    pub recognition: Recognition,
    /// Its verdict.
    pub verdict: Verdict,
}

/// One beacon of the truth, scored.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BeaconScore {
    /// Its identifier (empty for an unconfigured beacon).
    pub id: String,
    /// In the deployment list.
    pub listed: bool,
    /// Showing the unconfigured pattern.
    pub unconfigured: bool,
    /// Tracks on it.
    pub tracks: usize,
    /// Bits decoded on its tracks.
    pub bits: usize,
    /// The paper's error bits on its tracks (against its identifier).
    pub error_bits: usize,
    /// When it came into view within the naming range, seconds after the first frame.
    pub in_range_s: Option<f64>,
    /// When it was first named rightly, seconds after the first frame.
    pub named_s: Option<f64>,
}

impl BeaconScore {
    /// Seconds from coming into view within range to being named (0 when it was named
    /// before it came within range; `None` if it never came within range or was never named).
    pub fn time_to_name_s(&self) -> Option<f64> {
        Some((self.named_s? - self.in_range_s?).max(0.0))
    }

    /// Share of its bits that are correct (NaN without bits).
    pub fn correct_share(&self) -> f64 {
        if self.bits == 0 {
            f64::NAN
        } else {
            (self.bits - self.error_bits.min(self.bits)) as f64 / self.bits as f64
        }
    }
}

/// A decode scored for trust.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrustScore {
    /// Frames decoded.
    pub frames: u64,
    /// Every beacon of the truth, in scenario order.
    pub beacons: Vec<BeaconScore>,
    /// Every recognition that named an identifier, judged.
    pub recognitions: Vec<Judged>,
}

impl TrustScore {
    /// Recognitions with the verdict `v`.
    pub fn count(&self, v: Verdict) -> usize {
        self.recognitions.iter().filter(|r| r.verdict == v).count()
    }
}

/// Judges every recognition of `report` and scores each beacon of `truth`; a beacon comes
/// into view when the truth first has it in view within `range_m`.
pub fn score(report: &Report, truth: &[TruthFrame], range_m: f64) -> TrustScore {
    let idx = by_time(truth);
    let t0 = truth.first().map_or(0, |f| f.t_ns);
    let secs = |t: u64| t.saturating_sub(t0) as f64 * 1e-9;
    let mut beacons: Vec<BeaconScore> = truth.first().map_or_else(Vec::new, |f| {
        f.beacons
            .iter()
            .map(|b| BeaconScore {
                id: b.id.clone(),
                listed: b.listed && !b.unconfigured,
                unconfigured: b.unconfigured,
                tracks: 0,
                bits: 0,
                error_bits: 0,
                in_range_s: None,
                named_s: None,
            })
            .collect()
    });
    for f in truth {
        for (k, b) in f.beacons.iter().enumerate() {
            if let Some(s) = beacons.get_mut(k) {
                if s.in_range_s.is_none() && b.in_view && b.distance_m <= range_m {
                    s.in_range_s = Some(secs(f.t_ns));
                }
            }
        }
    }
    let mut judged = Vec::new();
    for tr in &report.tracks {
        let owner = track_owner(&tr.path, |t| idx.get(&t).copied(), ASSOC_RADIUS_PX)
            .and_then(|id| beacons.iter().position(|b| b.id == id));
        if let Some(b) = owner.map(|k| &mut beacons[k]) {
            b.tracks += 1;
            b.bits += tr.bits.len();
            if !b.unconfigured {
                b.error_bits += error_bits(&tr.bits, &b.id).1;
            }
        }
        for r in recognitions(tr) {
            let verdict = match owner.map(|k| &beacons[k]) {
                None => Verdict::Wrong,
                Some(b) if !b.listed => Verdict::False,
                Some(b) if same_beacon(&b.id, &r.beacon) => Verdict::Right,
                Some(_) => Verdict::Wrong,
            };
            if let (Verdict::Right, Some(k)) = (verdict, owner) {
                let t = secs(r.t_ns);
                let b = &mut beacons[k];
                b.named_s = Some(b.named_s.map_or(t, |n: f64| n.min(t)));
            }
            judged.push(Judged {
                track: tr.track,
                recognition: r,
                verdict,
            });
        }
    }
    judged.sort_by_key(|j| (j.recognition.t_ns, j.track));
    TrustScore {
        frames: report.frames,
        beacons,
        recognitions: judged,
    }
}

/// Whether two identifier strings are the same beacon (rotations of each other).
fn same_beacon(a: &str, b: &str) -> bool {
    match (Id::parse(a), Id::parse(b)) {
        (Ok(a), Ok(b)) => a.same_beacon(&b),
        _ => a == b,
    }
}

/// The confidence levels of the reliability table.
pub const RELIABILITY_LEVELS: [f64; 4] = [0.5, 0.9, 0.99, 0.999];

/// Among recognitions with confidence of at least `level`, how many were not right.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reliability {
    /// The confidence level c.
    pub level: f64,
    /// Recognitions with confidence >= c.
    pub recognitions: usize,
    /// Of those, wrong or false identifications.
    pub not_right: usize,
}

impl Reliability {
    /// The fraction not right (NaN without recognitions).
    pub fn fraction(&self) -> f64 {
        if self.recognitions == 0 {
            f64::NAN
        } else {
            self.not_right as f64 / self.recognitions as f64
        }
    }

    /// Whether the confidence means what it says: the fraction not right is at most 1 - c.
    /// With no recognition at that level there is nothing to contradict it.
    pub fn holds(&self) -> bool {
        self.recognitions == 0 || self.fraction() <= 1.0 - self.level + 1e-12
    }
}

/// The reliability table over judged recognitions.
pub fn reliability<'a>(
    recognitions: impl IntoIterator<Item = &'a Judged> + Clone,
) -> Vec<Reliability> {
    RELIABILITY_LEVELS
        .iter()
        .map(|&level| {
            let (mut n, mut bad) = (0, 0);
            for j in recognitions.clone() {
                if j.recognition.confidence >= level {
                    n += 1;
                    bad += usize::from(j.verdict != Verdict::Right);
                }
            }
            Reliability {
                level,
                recognitions: n,
                not_right: bad,
            }
        })
        .collect()
}

/// Recognition counts per verdict, for summaries.
pub fn verdict_counts(s: &TrustScore) -> BTreeMap<&'static str, usize> {
    [
        ("right", Verdict::Right),
        ("wrong", Verdict::Wrong),
        ("false", Verdict::False),
    ]
    .into_iter()
    .map(|(n, v)| (n, s.count(v)))
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::tests::{report, track};
    use crate::truth::{TruthBeacon, TruthVehicle};

    const B1: &str = "000100110010";
    const NEAR: &str = "000100110011";

    /// 100 frames 10 ms apart: B1 at (100, 100) coming from 150 m to 51 m, and an unlisted
    /// beacon one bit away from it at (300, 100), 60 m away.
    fn truth() -> Vec<TruthFrame> {
        (0..100u64)
            .map(|i| {
                let mut near = TruthBeacon::at(NEAR, [300.0, 100.0], 60.0);
                near.listed = false;
                TruthFrame {
                    t_ns: i * 10_000_000,
                    vehicle: TruthVehicle::default(),
                    beacons: vec![TruthBeacon::at(B1, [100.0, 100.0], 150.0 - i as f64), near],
                }
            })
            .collect()
    }

    #[test]
    fn recognitions_are_judged_by_the_beacon_under_the_track() {
        let rotated_b1 = "001001100100";
        let rep = report(vec![
            // Right (named as a rotation of B1) twice, first at 0.6 s.
            track(
                0,
                100.0,
                Some(rotated_b1),
                &B1.repeat(2),
                vec![600_000_000, 900_000_000],
            ),
            // The unlisted beacon named as B1: a false identification.
            track(1, 300.0, Some(B1), NEAR, vec![500_000_000]),
            // A glint named: wrong.
            track(2, 700.0, Some(B1), "", vec![700_000_000]),
            // Nothing named: no recognition.
            track(3, 300.0, None, NEAR, vec![]),
        ]);
        let s = score(&rep, &truth(), 110.0);
        let v: Vec<(u64, Verdict)> = s
            .recognitions
            .iter()
            .map(|j| (j.track, j.verdict))
            .collect();
        assert_eq!(
            v,
            [
                (1, Verdict::False),
                (0, Verdict::Right),
                (2, Verdict::Wrong),
                (0, Verdict::Right)
            ]
        );
        assert_eq!(
            (
                s.count(Verdict::Right),
                s.count(Verdict::Wrong),
                s.count(Verdict::False)
            ),
            (2, 1, 1)
        );
        let b1 = &s.beacons[0];
        // Within 110 m from frame 40 (0.4 s), named at 0.6 s.
        assert_eq!(b1.in_range_s, Some(0.4));
        assert!((b1.time_to_name_s().unwrap() - 0.2).abs() < 1e-9);
        assert_eq!((b1.tracks, b1.bits, b1.error_bits), (1, 24, 0));
        let near = &s.beacons[1];
        assert!(!near.listed && near.named_s.is_none());
        assert_eq!((near.tracks, near.bits, near.error_bits), (2, 24, 0));
        assert_eq!(verdict_counts(&s)["false"], 1);
    }

    #[test]
    fn naming_before_coming_within_range_takes_no_time() {
        let rep = report(vec![track(0, 100.0, Some(B1), B1, vec![100_000_000])]);
        let s = score(&rep, &truth(), 110.0);
        assert_eq!(s.beacons[0].time_to_name_s(), Some(0.0));
        let s = score(&rep, &truth(), 40.0);
        assert_eq!(s.beacons[0].in_range_s, None, "never within 40 m");
        assert_eq!(s.beacons[0].time_to_name_s(), None);
    }

    #[test]
    fn reliability_counts_what_is_not_right_above_each_level() {
        let j = |confidence: f64, verdict| Judged {
            track: 0,
            recognition: Recognition {
                t_ns: 0,
                beacon: B1.into(),
                confidence,
            },
            verdict,
        };
        let all = [
            j(0.6, Verdict::Wrong),
            j(0.95, Verdict::Right),
            j(0.995, Verdict::Right),
            j(0.9999, Verdict::Right),
            j(0.9999, Verdict::False),
        ];
        let r = reliability(&all);
        assert_eq!(r.len(), 4);
        assert_eq!((r[0].recognitions, r[0].not_right), (5, 2));
        assert!(r[0].holds(), "40 % not right above 0.5 is within 50 %");
        assert_eq!((r[1].recognitions, r[1].not_right), (4, 1));
        assert!(!r[1].holds(), "25 % not right above 0.9");
        assert_eq!((r[3].recognitions, r[3].not_right), (2, 1));
        assert!((r[3].fraction() - 0.5).abs() < 1e-12 && !r[3].holds());
        let none = reliability(&[]);
        assert!(none.iter().all(|r| r.holds() && r.fraction().is_nan()));
        assert!(reliability(&all[1..4]).iter().all(Reliability::holds));
    }
}
