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

use beacon_sim::stress::StressCase;
use host_decoder::{DecoderConfig, Mode};

use crate::error::{Error, Result};
use crate::metrics::error_bits;
use crate::runner::decode_simulation;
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
/// The report's per-recognition decisions (`recognitions[]`: identifier and confidence at
/// each); a report from before them gives only the times, which are attributed to the
/// identifier and confidence the track ended with.
pub fn recognitions(track: &TrackReport) -> Vec<Recognition> {
    if !track.recognitions.is_empty() {
        return track
            .recognitions
            .iter()
            .map(|r| Recognition {
                t_ns: r.t_ns,
                beacon: r.beacon.clone(),
                confidence: r.confidence,
            })
            .collect();
    }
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

/// One stress case decoded in one mode and judged against the case's expectation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaseOutcome {
    /// The case's name.
    pub case: String,
    /// `paper` or `robust`.
    pub mode: String,
    /// Bits decoded on the tracks of listed beacons.
    pub bits: usize,
    /// The paper's error bits on those tracks.
    pub error_bits: usize,
    /// Per listed beacon that came within the naming range: its identifier and the seconds
    /// from then to its first right recognition (`None`: never named).
    pub time_to_name_s: Vec<(String, Option<f64>)>,
    /// Wrong identifications.
    pub wrong: usize,
    /// False identifications of unlisted or unconfigured beacons.
    pub false_ids: usize,
    /// Every target the case misses (empty: it passes).
    pub failures: Vec<String>,
    /// The decode scored.
    pub score: TrustScore,
}

impl CaseOutcome {
    /// Whether every target of the case is met.
    pub fn pass(&self) -> bool {
        self.failures.is_empty()
    }

    /// The slowest time to name of the listed beacons in range (`None` if one was never
    /// named or none came within range).
    pub fn slowest_name_s(&self) -> Option<f64> {
        let mut worst: Option<f64> = None;
        for (_, t) in &self.time_to_name_s {
            let t = (*t)?;
            worst = Some(worst.map_or(t, |w: f64| w.max(t)));
        }
        worst
    }
}

/// Judges a scored decode of `case` against its expectation.
pub fn judge(case: &StressCase, mode: &str, score: TrustScore) -> CaseOutcome {
    let e = &case.expect;
    let listed: Vec<&BeaconScore> = score.beacons.iter().filter(|b| b.listed).collect();
    let mut failures = Vec::new();
    let time_to_name_s: Vec<(String, Option<f64>)> = listed
        .iter()
        .filter(|b| b.in_range_s.is_some())
        .map(|b| (b.id.clone(), b.time_to_name_s()))
        .collect();
    if let Some(limit) = e.name_within_s {
        for (id, t) in &time_to_name_s {
            match t {
                None => failures.push(format!("{id} never named")),
                Some(t) if *t > limit => {
                    failures.push(format!("{id} named after {t:.2} s (> {limit} s)"))
                }
                Some(_) => {}
            }
        }
    }
    let (wrong, false_ids) = (score.count(Verdict::Wrong), score.count(Verdict::False));
    if wrong + false_ids > e.max_wrong_identifications {
        failures.push(format!(
            "{wrong} wrong and {false_ids} false identifications (at most {} allowed)",
            e.max_wrong_identifications
        ));
    }
    if let Some(max) = e.max_error_bits {
        for b in listed.iter().filter(|b| b.error_bits > max) {
            failures.push(format!("{}: {} error bits (> {max})", b.id, b.error_bits));
        }
    }
    for (id, min) in &e.min_correct_bits {
        for b in score.beacons.iter().filter(|b| same_beacon(&b.id, id)) {
            let share = b.correct_share();
            if share.is_nan() || share < *min {
                failures.push(format!(
                    "{id}: {:.1} % correct bits (< {:.1} %)",
                    100.0 * share,
                    100.0 * min
                ));
            }
        }
    }
    CaseOutcome {
        case: case.name.clone(),
        mode: mode.to_string(),
        bits: listed.iter().map(|b| b.bits).sum(),
        error_bits: listed.iter().map(|b| b.error_bits).sum(),
        time_to_name_s,
        wrong,
        false_ids,
        failures,
        score,
    }
}

/// Simulates `case` (its scenario and seed), decodes it in each of `modes` with the case's
/// deployment list and bit period, and judges each decode: one outcome per mode, in order.
pub fn run_case(case: &StressCase, modes: &[Mode]) -> Result<Vec<CaseOutcome>> {
    let ids = case
        .ids
        .iter()
        .map(|i| {
            Id::parse(i).map_err(|source| Error::Id {
                what: format!("stress case {}", case.name),
                id: i.clone(),
                source,
            })
        })
        .collect::<Result<Vec<Id>>>()?;
    let configs: Vec<DecoderConfig> = modes
        .iter()
        .map(|&m| {
            let mut c = DecoderConfig::for_mode(m);
            c.schmitt.bit_period_ns = (case.bit_period_ms * 1e6).round() as u64;
            c
        })
        .collect();
    let d = decode_simulation(case.scenario.clone(), case.seed, &configs, &ids)?;
    Ok(modes
        .iter()
        .zip(&d.reports)
        .map(|(m, r)| {
            let s = score(r, &d.truth, case.expect.name_range_m);
            judge(case, mode_name(*m), s)
        })
        .collect())
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Paper => "paper",
        Mode::Robust => "robust",
    }
}

/// The stress table: one row per case and mode, then the reliability table of each mode over
/// every case.
pub fn table(outcomes: &[CaseOutcome]) -> String {
    use std::fmt::Write as _;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "{:<28} {:<6} {:>6} {:>5} {:>9} {:>5} {:>5}  result",
        "case", "mode", "bits", "err", "name s", "wrong", "false"
    );
    for o in outcomes {
        let name = match (o.time_to_name_s.is_empty(), o.slowest_name_s()) {
            (true, _) => "-".to_string(),
            (false, Some(s)) => format!("{s:.2}"),
            (false, None) => "never".to_string(),
        };
        let _ = writeln!(
            t,
            "{:<28} {:<6} {:>6} {:>5} {:>9} {:>5} {:>5}  {}",
            o.case,
            o.mode,
            o.bits,
            o.error_bits,
            name,
            o.wrong,
            o.false_ids,
            if o.pass() {
                "pass".to_string()
            } else {
                format!("FAIL: {}", o.failures.join("; "))
            }
        );
    }
    let mut modes: Vec<&str> = outcomes.iter().map(|o| o.mode.as_str()).collect();
    modes.dedup();
    modes.sort_unstable();
    modes.dedup();
    for m in modes {
        let judged = outcomes
            .iter()
            .filter(|o| o.mode == m)
            .flat_map(|o| o.score.recognitions.iter());
        let _ = writeln!(
            t,
            "\nreliability ({m}, every case): among recognitions with confidence >= c, the share not right"
        );
        let _ = writeln!(
            t,
            "{:>7} {:>12} {:>9} {:>9}  holds",
            "c", "recognitions", "not right", "share"
        );
        for r in reliability(judged) {
            let share = if r.recognitions == 0 {
                "-".to_string()
            } else {
                format!("{:.4}", r.fraction())
            };
            let _ = writeln!(
                t,
                "{:>7} {:>12} {:>9} {:>9}  {}",
                r.level,
                r.recognitions,
                r.not_right,
                share,
                if r.holds() { "yes" } else { "NO" }
            );
        }
    }
    t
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

    #[test]
    fn a_case_is_judged_against_its_targets() {
        let case = beacon_sim::stress::case_named("unlisted-one-bit-60m").unwrap();
        let named = || track(0, 100.0, Some(B1), &B1.repeat(2), vec![600_000_000]);
        let rep = report(vec![
            named(),
            track(1, 300.0, Some(B1), NEAR, vec![500_000_000]),
        ]);
        let o = judge(&case, "robust", score(&rep, &truth(), 110.0));
        assert_eq!((o.wrong, o.false_ids, o.error_bits), (0, 1, 0));
        assert!(!o.pass());
        // B1 comes within 110 m at 0.4 s and is named at 0.6 s.
        assert_eq!(o.time_to_name_s.len(), 1);
        assert!((o.slowest_name_s().unwrap() - 0.2).abs() < 1e-9);
        assert!(table(std::slice::from_ref(&o)).contains("FAIL"));

        let o = judge(
            &case,
            "robust",
            score(&report(vec![named()]), &truth(), 110.0),
        );
        assert!(o.pass(), "{:?}", o.failures);
        let t = table(&[o]);
        assert!(
            t.contains(" pass") && t.contains("reliability (robust"),
            "{t}"
        );

        let o = judge(&case, "paper", score(&report(vec![]), &truth(), 110.0));
        assert_eq!(o.failures, ["000100110010 never named"]);
    }
}
