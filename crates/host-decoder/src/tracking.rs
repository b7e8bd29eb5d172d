//! Tracking: prediction, gating, association and re-linking of detections from frame to frame.
//!
//! Two trackers share these functions:
//!
//! - **The paper's** (`predictive == false`): each track is matched to the nearest detection
//!   within [`TrackParams::max_distance`] of its last position, greedily from the smallest
//!   distance up, and dropped after more than [`TrackParams::max_missed`] frames without a
//!   match. Frame-based, exactly as the paper (and the OpenCV peer) does it.
//! - **The predictive one**: constant-velocity prediction (pixels per second), a gate around
//!   the prediction that grows with the speed and the time unseen, a blob-size test, tentative
//!   tracks confirmed after [`TrackParams::confirm_hits`] detections. A confirmed track unseen
//!   for [`TrackParams::coast_ns`] is *lost*: it keeps its identity and its evidence for
//!   [`TrackParams::relink_ns`] (the decoder keeps only lost tracks that named an identifier or
//!   were tracked for at least `coast_ns`), and a new track that appears where the lost one is predicted
//!   continues it ([`relink_decision`]), but only when the match is unambiguous; otherwise
//!   the new track stays new, never a swap. Two confirmed tracks whose blobs merge into one
//!   detection, one of them named, both end ([`Associator::merged`]): the merged blob gets a
//!   new track, and neither name goes on with it.
//!
//! Durations are time, not frames: prediction, gate growth, coasting and the re-link horizon
//! are in nanoseconds, so the tracker behaves the same at 30, 60, 100 or 120 Hz. What counts
//! evidence counts frames: the detections that confirm a track, and the missed frames that
//! end a tentative one. The work per frame is bounded by the frame's tracks and detections,
//! never by the length of a time gap (a prediction looks at most [`MAX_HORIZON_S`] ahead).
//!
//! ```
//! use host_decoder::tracking::{Associator, Measurement, Motion, TrackParams};
//! let p = TrackParams::default();
//! // Two tracks, two detections: each detection goes to the track it is nearest.
//! let tracks = [
//!     Motion::start(0, &Measurement { x: 10.0, y: 10.0, pixels: 9 }, true),
//!     Motion::start(0, &Measurement { x: 50.0, y: 10.0, pixels: 9 }, true),
//! ];
//! let dets = [
//!     Measurement { x: 49.0, y: 11.0, pixels: 9 },
//!     Measurement { x: 11.0, y: 10.0, pixels: 9 },
//! ];
//! let mut a = Associator::default();
//! a.associate(&tracks, &dets, 10_000_000, 0.01, &p, false);
//! assert_eq!((a.detection_of(0), a.detection_of(1)), (Some(1), Some(0)));
//! ```

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackParams {
    /// Paper tracker: largest centroid distance for an association, pixels. Default 20: a
    /// beacon 10 m to the side at 15 m moves about 6 px a frame at 8.3 m/s, and vibration adds
    /// a few; 20 px covers that with margin while staying far below the spacing of distinct
    /// beacons.
    pub max_distance: f64,
    /// Paper tracker: a track is dropped after more than this many frames without a match
    /// (paper: 30).
    pub max_missed: u32,
    /// Predictive tracker: gate radius around the prediction, pixels (grows with the speed and
    /// the time unseen).
    pub gate_px: f64,
    /// Predictive tracker: largest ratio of blob pixel counts between track and detection.
    pub size_ratio: f64,
    /// Predictive tracker: detections a track needs before it is confirmed (reported, fed to
    /// its signal, eligible to continue a lost track).
    pub confirm_hits: u32,
    /// Predictive tracker: a confirmed track unseen for this long is lost (0.3 s: the paper's
    /// 30 frames at 100 Hz).
    pub coast_ns: u64,
    /// Predictive tracker: a lost track can be re-linked for this long after its last
    /// detection (2 s: a truck passing in front of a pole), then it is closed.
    pub relink_ns: u64,
    /// Any tracker: a time gap between two frames longer than this ends every track (a pause,
    /// a clock jump): nothing is predicted or bridged across it.
    pub max_gap_ns: u64,
}

impl TrackParams {
    /// Checks the distances and times.
    pub fn validate(&self) -> Result<(), crate::Error> {
        use crate::error::check;
        let positive = |v: f64| v > 0.0;
        check(
            "track.max_distance",
            self.max_distance,
            "(0, inf)",
            positive,
        )?;
        check("track.gate_px", self.gate_px, "(0, inf)", positive)?;
        check(
            "track.max_gap_ns",
            self.max_gap_ns as f64,
            "(0, inf)",
            positive,
        )?;
        if self.coast_ns > self.relink_ns {
            return Err(crate::Error::Config {
                reason: format!(
                    "tracking times: coasting ({} ns) must not exceed the re-link horizon ({} ns)",
                    self.coast_ns, self.relink_ns
                ),
            });
        }
        Ok(())
    }
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            max_distance: 20.0,
            max_missed: 30,
            gate_px: 6.0,
            size_ratio: 4.0,
            confirm_hits: 5,
            coast_ns: 300_000_000,
            relink_ns: 2_000_000_000,
            max_gap_ns: 2_000_000_000,
        }
    }
}

/// Longest time a prediction extrapolates, seconds: beyond the re-link horizon no track is
/// predicted, so this only keeps the arithmetic finite for absurd inputs.
pub const MAX_HORIZON_S: f64 = 2.5;

/// Gain of the velocity update from the prediction residual (per detection).
const VELOCITY_GAIN: f64 = 0.4;
/// Growth of a coasting track's gate per second unseen, pixels: 2 px per missed frame at
/// 100 Hz (what the frame-counting tracker used), now in time so that other camera rates get
/// the same gate after the same time.
const COAST_GROWTH_PX_PER_S: f64 = 200.0;
/// Re-link gate: relative error of the velocity over the gap (perspective makes a beacon's
/// image speed up as the vehicle approaches).
const RELINK_SPEED_ERROR: f64 = 0.25;
/// Re-link gate: growth per second lost independent of the speed (vibration, a standing
/// vehicle starting to move), pixels per second.
const RELINK_GROWTH_PX_PER_S: f64 = 10.0;
/// Blobs smaller than this many pixels on average skip the size test (their counts are noise).
const SIZE_TEST_MIN_PIXELS: f64 = 4.0;

/// A detection as the tracker sees it: centroid and blob size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Centroid column, pixels.
    pub x: f64,
    /// Centroid row, pixels.
    pub y: f64,
    /// Foreground pixels of the blob.
    pub pixels: u32,
}

/// The kinematic state of one track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Last matched centroid, column.
    pub x: f64,
    /// Last matched centroid, row.
    pub y: f64,
    /// Velocity, pixels per second (predictive tracker; 0 otherwise).
    pub vx: f64,
    /// Velocity, pixels per second.
    pub vy: f64,
    /// Time of the last match.
    pub last_t_ns: u64,
    /// Smoothed blob size, pixels.
    pub mean_pixels: f64,
    /// Detections matched so far.
    pub hits: u32,
    /// Frames since the last match.
    pub missed: u32,
    /// Confirmed (always, for the paper tracker).
    pub confirmed: bool,
    /// Whether the track has named an identifier (set by the decoder): only then can a merge
    /// carry an identity onto another source ([`Associator::associate`]).
    pub named: bool,
}

impl Motion {
    /// A track started by the detection `m` at `t_ns` (one hit).
    pub fn start(t_ns: u64, m: &Measurement, confirmed: bool) -> Motion {
        Motion {
            x: m.x,
            y: m.y,
            vx: 0.0,
            vy: 0.0,
            last_t_ns: t_ns,
            mean_pixels: f64::from(m.pixels),
            hits: 1,
            missed: 0,
            confirmed,
            named: false,
        }
    }

    /// Time since the last match at `t_ns`, nanoseconds (0 for earlier times).
    pub fn unseen_ns(&self, t_ns: u64) -> u64 {
        t_ns.saturating_sub(self.last_t_ns)
    }

    fn unseen_s(&self, t_ns: u64) -> f64 {
        (self.unseen_ns(t_ns) as f64 * 1e-9).min(MAX_HORIZON_S)
    }

    /// Speed, pixels per second.
    pub fn speed(&self) -> f64 {
        (self.vx * self.vx + self.vy * self.vy).sqrt()
    }

    /// Where the track is expected at `t_ns` (constant velocity from the last match).
    pub fn predict(&self, t_ns: u64) -> (f64, f64) {
        let s = self.unseen_s(t_ns);
        (self.x + self.vx * s, self.y + self.vy * s)
    }

    /// Gate radius of a live track at `t_ns`, pixels: the base radius, half the distance the
    /// track moves in one frame (`frame_s` seconds), and a growth with the time unseen beyond
    /// one frame.
    pub fn gate(&self, t_ns: u64, frame_s: f64, p: &TrackParams) -> f64 {
        let frame_s = frame_s.clamp(0.0, MAX_HORIZON_S);
        let unseen = self.unseen_s(t_ns);
        p.gate_px
            + 0.5 * self.speed() * frame_s
            + COAST_GROWTH_PX_PER_S * (unseen - frame_s).max(0.0)
    }

    /// Gate radius for re-linking this (lost) track at `t_ns`, pixels.
    pub fn relink_gate(&self, t_ns: u64, p: &TrackParams) -> f64 {
        let s = self.unseen_s(t_ns);
        p.gate_px + (RELINK_SPEED_ERROR * self.speed() + RELINK_GROWTH_PX_PER_S) * s
    }

    /// Whether a blob of `pixels` may belong to this track (predictive tracker).
    pub fn size_matches(&self, pixels: u32, p: &TrackParams) -> bool {
        if self.mean_pixels <= SIZE_TEST_MIN_PIXELS {
            return true;
        }
        let r = f64::from(pixels) / self.mean_pixels;
        r <= p.size_ratio && r >= 1.0 / p.size_ratio
    }

    /// Takes the detection `m` at `t_ns` (after the last match): position, velocity (when
    /// `predictive`), size, hits; confirms the track at `confirm_hits` hits. Returns whether
    /// this detection confirmed it.
    pub fn update(
        &mut self,
        t_ns: u64,
        m: &Measurement,
        predictive: bool,
        p: &TrackParams,
    ) -> bool {
        let span = self.unseen_s(t_ns);
        if predictive && span > 0.0 {
            let (px, py) = self.predict(t_ns);
            self.vx += VELOCITY_GAIN * (m.x - px) / span;
            self.vy += VELOCITY_GAIN * (m.y - py) / span;
        }
        self.x = m.x;
        self.y = m.y;
        self.missed = 0;
        self.last_t_ns = t_ns;
        self.mean_pixels = 0.8 * self.mean_pixels + 0.2 * f64::from(m.pixels);
        self.hits = self.hits.saturating_add(1);
        let confirms = !self.confirmed && self.hits >= p.confirm_hits;
        self.confirmed |= confirms;
        confirms
    }
}

/// What becomes of a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// Still tracked.
    Keep,
    /// Predictive tracker: a confirmed track unseen too long; kept for re-linking.
    Lose,
    /// Ended: reported.
    Close,
    /// A tentative track that died: never reported, its buffers are reused.
    Discard,
}

/// Before association: whether a live track is too old at `t_ns` to be matched at all
/// (predictive tracker: unseen for more than `coast_ns`, which a time gap can make happen in a
/// single frame). The paper tracker counts frames only, so it never expires a track here.
pub fn expire(m: &Motion, t_ns: u64, p: &TrackParams, predictive: bool) -> Fate {
    if !predictive || m.unseen_ns(t_ns) <= p.coast_ns {
        Fate::Keep
    } else if m.confirmed {
        Fate::Lose
    } else {
        Fate::Discard
    }
}

/// After association: counts a missed frame for a track that no detection of the frame at
/// `t_ns` matched, and says what becomes of it.
pub fn miss(m: &mut Motion, t_ns: u64, p: &TrackParams, predictive: bool) -> Fate {
    m.missed = m.missed.saturating_add(1);
    if !predictive {
        return if m.missed > p.max_missed {
            Fate::Close
        } else {
            Fate::Keep
        };
    }
    if !m.confirmed {
        // A tentative track is a blob seen in consecutive frames: two misses end it.
        return if m.missed >= 2 {
            Fate::Discard
        } else {
            Fate::Keep
        };
    }
    if m.unseen_ns(t_ns) >= p.coast_ns {
        Fate::Lose
    } else {
        Fate::Keep
    }
}

/// Greedy association of one frame's detections to the live tracks, from the smallest
/// distance up (ties: lower track index, then lower detection index), with reused buffers.
#[derive(Debug, Default, Clone)]
pub struct Associator {
    pairs: Vec<(f64, usize, usize)>,
    track_det: Vec<Option<usize>>,
    det_track: Vec<Option<usize>>,
    /// Per track: confirmed and matched in the previous frame (may take part in a merge).
    steady: Vec<bool>,
    /// Per track: its blob merged with another confirmed track's in this frame.
    merged: Vec<bool>,
    /// Per track: it has named an identifier.
    named: Vec<bool>,
}

impl Associator {
    /// An associator with room for `tracks` tracks and `detections` detections.
    pub fn with_capacity(tracks: usize, detections: usize) -> Associator {
        Associator {
            pairs: Vec::with_capacity(detections.max(tracks)),
            track_det: Vec::with_capacity(tracks),
            det_track: Vec::with_capacity(detections),
            steady: Vec::with_capacity(tracks),
            merged: Vec::with_capacity(tracks),
            named: Vec::with_capacity(tracks),
        }
    }

    /// Associates `dets` (the frame at `t_ns`, `frame_s` seconds after the previous frame) with
    /// `tracks`: the paper's nearest neighbour within `max_distance` of the last position, or
    /// (`predictive`) the nearest within the gate around the prediction whose size matches.
    ///
    /// The predictive tracker also finds *merges*: a confirmed track, matched in the previous
    /// frame, that finds no detection of its own now while the detection another confirmed
    /// track took lies in its gate, one of the two having named an identifier
    /// ([`Motion::named`]). Two sources have become one blob (two beacons whose images
    /// converge, a beacon passing a lamp), and which of them the blob continues cannot be told
    /// from where it is. Neither track takes it: both are [`merged`](Associator::merged) (the
    /// decoder ends them, so that neither identity is carried onto the other source) and the
    /// detection is left for a new track. Clutter blobs that merge and split all the time with
    /// no name between them go on as before (ending them would only multiply tracks).
    pub fn associate<'a>(
        &mut self,
        tracks: impl IntoIterator<Item = &'a Motion>,
        dets: &[Measurement],
        t_ns: u64,
        frame_s: f64,
        p: &TrackParams,
        predictive: bool,
    ) {
        self.pairs.clear();
        self.steady.clear();
        self.named.clear();
        let mut n = 0;
        for (ti, m) in tracks.into_iter().enumerate() {
            n += 1;
            self.steady.push(predictive && m.confirmed && m.missed == 0);
            self.named.push(m.named);
            let (px, py, gate) = if predictive {
                let (px, py) = m.predict(t_ns);
                (px, py, m.gate(t_ns, frame_s, p))
            } else {
                (m.x, m.y, p.max_distance)
            };
            for (di, d) in dets.iter().enumerate() {
                let dd = ((d.x - px).powi(2) + (d.y - py).powi(2)).sqrt();
                // A NaN distance (a degenerate centroid) matches nothing.
                let inside = dd <= gate;
                if !inside || (predictive && !m.size_matches(d.pixels, p)) {
                    continue;
                }
                self.pairs.push((dd, ti, di));
            }
        }
        self.pairs
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        self.track_det.clear();
        self.track_det.resize(n, None);
        self.det_track.clear();
        self.det_track.resize(dets.len(), None);
        for &(_, ti, di) in &self.pairs {
            if self.track_det[ti].is_some() || self.det_track[di].is_some() {
                continue;
            }
            self.track_det[ti] = Some(di);
            self.det_track[di] = Some(ti);
        }
        self.merged.clear();
        self.merged.resize(n, false);
        for &(_, ti, di) in &self.pairs {
            if !self.steady[ti] || self.track_det[ti].is_some() {
                continue;
            }
            // The pair's detection may already have been taken away from a merge.
            let Some(other) = self.det_track[di] else {
                continue;
            };
            if other != ti && self.steady[other] && (self.named[ti] || self.named[other]) {
                self.merged[ti] = true;
                self.merged[other] = true;
                self.track_det[other] = None;
                self.det_track[di] = None;
            }
        }
    }

    /// Whether track `i`'s blob merged with another track's in the last association (it took
    /// no detection then; see [`Associator::associate`]).
    pub fn merged(&self, track: usize) -> bool {
        self.merged.get(track).copied().unwrap_or(false)
    }

    /// The detection matched to track `i` of the last association.
    pub fn detection_of(&self, track: usize) -> Option<usize> {
        self.track_det.get(track).copied().flatten()
    }

    /// The track matched to detection `i` of the last association.
    pub fn track_of(&self, detection: usize) -> Option<usize> {
        self.det_track.get(detection).copied().flatten()
    }
}

/// Where and when a young track first appeared (what re-linking compares with a lost track's
/// prediction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Appearance {
    /// Time of the first detection.
    pub t_ns: u64,
    /// The first detection.
    pub at: Measurement,
}

/// Whether a track that first appeared as `a` may be the continuation of the lost track
/// `lost`: it appeared after the lost track's last detection, within the re-link horizon,
/// inside the re-link gate around the prediction, with a matching blob size.
pub fn relink_compatible(lost: &Motion, a: &Appearance, p: &TrackParams) -> bool {
    if a.t_ns <= lost.last_t_ns || a.t_ns - lost.last_t_ns > p.relink_ns {
        return false;
    }
    let (px, py) = lost.predict(a.t_ns);
    let d = ((a.at.x - px).powi(2) + (a.at.y - py).powi(2)).sqrt();
    d <= lost.relink_gate(a.t_ns, p) && lost.size_matches(a.at.pixels, p)
}

/// What a newly confirmed track is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Relink {
    /// A new track: no lost track is where it appeared.
    New,
    /// The continuation of lost track `i`: it takes that track's number and evidence.
    Into(usize),
    /// A new track, and every lost track it is compatible with is ambiguous (two lost tracks
    /// for it, or another young track for its one lost track): those are closed, so that no
    /// later track can take their identity by elimination.
    Ambiguous,
}

/// Decides whether the newly confirmed track `candidate` continues one of the `lost` tracks:
/// exactly one lost track is compatible with it ([`relink_compatible`]), and no other young
/// track (`others`: the other live tracks, by where they first appeared) is compatible with
/// that lost track.
///
/// ```
/// use host_decoder::tracking::{relink_decision, Appearance, Measurement, Motion, Relink, TrackParams};
/// let p = TrackParams::default();
/// let at = |t, x| Appearance { t_ns: t, at: Measurement { x, y: 50.0, pixels: 9 } };
/// let lost = [Motion::start(0, &Measurement { x: 100.0, y: 50.0, pixels: 9 }, true)];
/// // Back where it was a second later: the same track.
/// assert_eq!(relink_decision(&lost, &at(1_000_000_000, 101.0), &[], &p), Relink::Into(0));
/// // Two blobs there: neither gets the lost track's identity.
/// let other = [at(1_010_000_000, 99.0)];
/// assert_eq!(relink_decision(&lost, &at(1_000_000_000, 101.0), &other, &p), Relink::Ambiguous);
/// // Far from it: new.
/// assert_eq!(relink_decision(&lost, &at(1_000_000_000, 300.0), &[], &p), Relink::New);
/// ```
pub fn relink_decision(
    lost: &[Motion],
    candidate: &Appearance,
    others: &[Appearance],
    p: &TrackParams,
) -> Relink {
    let mut found = None;
    for (i, l) in lost.iter().enumerate() {
        if relink_compatible(l, candidate, p) {
            if found.is_some() {
                return Relink::Ambiguous;
            }
            found = Some(i);
        }
    }
    let Some(i) = found else {
        return Relink::New;
    };
    if others.iter().any(|o| relink_compatible(&lost[i], o, p)) {
        Relink::Ambiguous
    } else {
        Relink::Into(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn m(x: f64, y: f64) -> Measurement {
        Measurement { x, y, pixels: 9 }
    }

    fn at(t_ns: u64, x: f64, y: f64) -> Appearance {
        Appearance { t_ns, at: m(x, y) }
    }

    /// A confirmed track moving at `vx` px/s seen for the last time at `t_ns` at `x`.
    fn moving(t_ns: u64, x: f64, vx: f64) -> Motion {
        Motion {
            vx,
            ..Motion::start(t_ns, &m(x, 100.0), true)
        }
    }

    #[test]
    fn prediction_is_constant_velocity_in_time_not_frames() {
        let tr = moving(0, 100.0, 50.0);
        // 0.2 s later: 10 px on, whatever the frame rate.
        assert_eq!(tr.predict(200 * MS), (110.0, 100.0));
        // An absurd gap predicts at most MAX_HORIZON_S ahead.
        let (x, _) = tr.predict(1_700_000_000 * 1_000_000_000);
        assert_eq!(x, 100.0 + 50.0 * MAX_HORIZON_S);
        // Earlier times predict the last position.
        assert_eq!(moving(500 * MS, 1.0, 9.0).predict(0), (1.0, 100.0));
    }

    #[test]
    fn velocity_is_learnt_from_the_time_between_detections() {
        let p = TrackParams::default();
        // The same motion at 30 Hz and at 120 Hz: 60 px/s to the right.
        for hz in [30u64, 120] {
            let dt = 1_000_000_000 / hz;
            let mut tr = Motion::start(0, &m(0.0, 0.0), false);
            for k in 1..40 {
                let t = k * dt;
                tr.update(t, &m(60.0 * t as f64 * 1e-9, 0.0), true, &p);
            }
            assert!((tr.vx - 60.0).abs() < 1.0, "{hz} Hz: {}", tr.vx);
            assert!(tr.confirmed);
        }
    }

    #[test]
    fn update_confirms_at_the_hit_count() {
        let p = TrackParams::default();
        let mut tr = Motion::start(0, &m(5.0, 5.0), false);
        let confirms: Vec<bool> = (1..=6)
            .map(|k| tr.update(k * 10 * MS, &m(5.0, 5.0), true, &p))
            .collect();
        // Hits 2..=7: the 5th hit (the 4th update) confirms, once.
        assert_eq!(confirms, [false, false, false, true, false, false]);
    }

    #[test]
    fn paper_association_is_nearest_first_within_max_distance() {
        let p = TrackParams::default();
        let tracks = [
            Motion::start(0, &m(0.0, 0.0), true),
            Motion::start(0, &m(10.0, 0.0), true),
            Motion::start(0, &m(100.0, 0.0), true),
        ];
        // Detection 0 is 4 px from track 0 and 6 px from track 1; detection 1 is 3 px from
        // track 1: the nearest pair (d1, t1) goes first, then (d0, t0). Track 2 has nothing
        // within 20 px.
        let dets = [m(4.0, 0.0), m(13.0, 0.0), m(125.0, 0.0)];
        let mut a = Associator::with_capacity(3, 3);
        a.associate(&tracks, &dets, 10 * MS, 0.01, &p, false);
        assert_eq!(a.detection_of(0), Some(0));
        assert_eq!(a.detection_of(1), Some(1));
        assert_eq!(a.detection_of(2), None);
        assert_eq!(a.track_of(2), None);
        // Greedy, not optimal: one detection between two tracks goes to the nearer one only.
        a.associate(&tracks[..2], &[m(6.0, 0.0)], 10 * MS, 0.01, &p, false);
        assert_eq!((a.detection_of(0), a.detection_of(1)), (None, Some(0)));
    }

    #[test]
    fn predictive_gate_follows_the_prediction_and_the_blob_size() {
        let p = TrackParams::default();
        let tr = Motion {
            mean_pixels: 20.0,
            ..moving(0, 100.0, 500.0)
        };
        let mut a = Associator::default();
        // 10 ms later it is expected at x = 105 with a gate of 6 + 0.5 * 5 px: a detection
        // there matches, one 12 px off does not.
        a.associate([&tr], &[m(105.5, 100.0)], 10 * MS, 0.01, &p, true);
        assert_eq!(a.detection_of(0), Some(0));
        a.associate([&tr], &[m(117.0, 100.0)], 10 * MS, 0.01, &p, true);
        assert_eq!(a.detection_of(0), None);
        // Right place, five times the size: not this track.
        a.associate(
            [&tr],
            &[Measurement {
                x: 105.0,
                y: 100.0,
                pixels: 100,
            }],
            10 * MS,
            0.01,
            &p,
            true,
        );
        assert_eq!(a.detection_of(0), None);
        // The paper tracker ignores prediction and size: 20 px around the last position.
        a.associate([&tr], &[m(117.0, 100.0)], 10 * MS, 0.01, &p, false);
        assert_eq!(a.detection_of(0), Some(0));
    }

    #[test]
    fn the_gate_grows_with_the_time_unseen_not_the_frames() {
        let p = TrackParams::default();
        let tr = moving(0, 0.0, 0.0);
        // 100 ms unseen: about the same gate whether 3 frames (30 Hz) or 12 frames (120 Hz)
        // passed (they differ by the one frame period the gate always allows).
        let g30 = tr.gate(100 * MS, 1.0 / 30.0, &p);
        let g120 = tr.gate(100 * MS, 1.0 / 120.0, &p);
        assert!((g30 - (6.0 + 200.0 * (0.1 - 1.0 / 30.0))).abs() < 1e-9);
        assert!(g120 > g30 && g120 - g30 < 200.0 * (1.0 / 30.0));
        // Seen in the last frame: the base gate.
        assert_eq!(tr.gate(10 * MS, 0.01, &p), 6.0);
    }

    #[test]
    fn ageing_counts_frames_for_the_paper_and_time_for_the_predictive_tracker() {
        let p = TrackParams::default();
        // Paper: closed after more than 30 missed frames, however long they took.
        let mut paper = Motion::start(0, &m(0.0, 0.0), true);
        let fates: Vec<Fate> = (1..=31)
            .map(|k| miss(&mut paper, k * MS, &p, false))
            .collect();
        assert!(fates[..30].iter().all(|f| *f == Fate::Keep));
        assert_eq!(fates[30], Fate::Close);
        assert_eq!(expire(&paper, u64::MAX, &p, false), Fate::Keep);
        // Predictive, confirmed: lost once unseen for 0.3 s, at 30 Hz as at 100 Hz.
        for frame in [10 * MS, 33 * MS] {
            let mut tr = Motion::start(0, &m(0.0, 0.0), true);
            let mut k = 1;
            while miss(&mut tr, k * frame, &p, true) == Fate::Keep {
                k += 1;
            }
            assert!(k * frame >= 300 * MS && (k - 1) * frame < 300 * MS);
        }
        // Predictive, tentative: two missed frames end it.
        let mut tent = Motion::start(0, &m(0.0, 0.0), false);
        assert_eq!(miss(&mut tent, 10 * MS, &p, true), Fate::Keep);
        assert_eq!(miss(&mut tent, 20 * MS, &p, true), Fate::Discard);
        // A time gap expires a predictive track before it can be matched across it.
        let tr = Motion::start(0, &m(0.0, 0.0), true);
        assert_eq!(expire(&tr, 200 * MS, &p, true), Fate::Keep);
        assert_eq!(expire(&tr, 1_700_000_000_000_000_000, &p, true), Fate::Lose);
        let tent = Motion::start(0, &m(0.0, 0.0), false);
        assert_eq!(expire(&tent, 400 * MS, &p, true), Fate::Discard);
    }

    #[test]
    fn a_lost_track_is_relinked_where_it_is_predicted_within_the_horizon() {
        let p = TrackParams::default();
        // Static beacon lost at t = 0, reappearing 1 s later 3 px off: re-linked.
        let lost = [moving(0, 200.0, 0.0)];
        let back = at(1_000 * MS, 203.0, 100.0);
        assert!(relink_compatible(&lost[0], &back, &p));
        assert_eq!(relink_decision(&lost, &back, &[], &p), Relink::Into(0));
        // The same after 2.5 s: past the horizon, a new track.
        assert_eq!(
            relink_decision(&lost, &at(2_500 * MS, 200.0, 100.0), &[], &p),
            Relink::New
        );
        // 30 px away after 1 s (gate 6 + 10 px): a new track.
        assert_eq!(
            relink_decision(&lost, &at(1_000 * MS, 230.0, 100.0), &[], &p),
            Relink::New
        );
        // A moving beacon (100 px/s) hidden 1 s reappears 100 px on, 20 px off the line
        // (gate 6 + 25 + 10 = 41 px): re-linked; at its old place instead: not.
        let lost = [moving(0, 200.0, 100.0)];
        assert_eq!(
            relink_decision(&lost, &at(1_000 * MS, 320.0, 100.0), &[], &p),
            Relink::Into(0)
        );
        assert_eq!(
            relink_decision(&lost, &at(1_000 * MS, 200.0, 100.0), &[], &p),
            Relink::New
        );
        // Appearing before the lost track's last detection (a track that overlapped it in
        // time): never its continuation.
        let lost = [moving(500 * MS, 200.0, 0.0)];
        assert_eq!(
            relink_decision(&lost, &at(400 * MS, 200.0, 100.0), &[], &p),
            Relink::New
        );
    }

    #[test]
    fn two_blobs_becoming_one_end_both_tracks_never_a_swap() {
        let p = TrackParams::default();
        let mut a = Associator::default();
        let named = |x: f64| Motion {
            named: true,
            ..moving(0, x, 0.0)
        };
        let one_blob = [m(203.0, 100.0)];
        // Two confirmed tracks 5 px apart, both seen in the previous frame (10 ms ago), the
        // second one named; now one blob between them: whichever took it could be the wrong
        // source.
        let tracks = [moving(0, 200.0, 0.0), named(205.0)];
        a.associate(&tracks, &one_blob, 10 * MS, 0.01, &p, true);
        assert!(a.merged(0) && a.merged(1));
        let taken = (a.detection_of(0), a.detection_of(1), a.track_of(0));
        assert_eq!(taken, (None, None, None));
        // Still two blobs: each keeps its own.
        let two = [m(200.5, 100.0), m(205.5, 100.0)];
        a.associate(&tracks, &two, 10 * MS, 0.01, &p, true);
        assert!(!a.merged(0) && !a.merged(1));
        assert_eq!((a.detection_of(0), a.detection_of(1)), (Some(0), Some(1)));
        // A track already unseen (occluded before) does not claim its neighbour's blob.
        let mut hidden = named(207.0);
        hidden.missed = 3;
        a.associate(
            &[moving(0, 200.0, 0.0), hidden],
            &one_blob,
            10 * MS,
            0.01,
            &p,
            true,
        );
        assert!(!a.merged(0) && !a.merged(1));
        assert_eq!(a.detection_of(0), Some(0));
        // Nor does a tentative track.
        let mut young = named(205.0);
        young.confirmed = false;
        a.associate(
            &[moving(0, 200.0, 0.0), young],
            &one_blob,
            10 * MS,
            0.01,
            &p,
            true,
        );
        assert!(!a.merged(0));
        // The paper's tracker knows no merges.
        a.associate(&tracks, &one_blob, 10 * MS, 0.01, &p, false);
        assert!(!a.merged(0) && !a.merged(1));
        assert_eq!(a.detection_of(1), Some(0));
        // Two unnamed tracks (clutter) merging: the nearer takes the blob, as always.
        let clutter = [moving(0, 200.0, 0.0), moving(0, 205.0, 0.0)];
        a.associate(&clutter, &one_blob, 10 * MS, 0.01, &p, true);
        assert!(!a.merged(0) && !a.merged(1));
        assert_eq!(a.detection_of(1), Some(0));
    }

    #[test]
    fn ambiguity_gives_a_new_track_never_a_swap() {
        let p = TrackParams::default();
        // Two lost tracks 8 px apart, one young track between them: compatible with both.
        let lost = [moving(0, 200.0, 0.0), moving(0, 208.0, 0.0)];
        let young = at(1_000 * MS, 204.0, 100.0);
        assert!(lost.iter().all(|l| relink_compatible(l, &young, &p)));
        assert_eq!(relink_decision(&lost, &young, &[], &p), Relink::Ambiguous);
        // One lost track, two young tracks where it is predicted: neither takes it.
        let lost = [moving(0, 200.0, 0.0)];
        let a = at(1_000 * MS, 202.0, 100.0);
        let b = at(1_200 * MS, 198.0, 100.0);
        assert_eq!(relink_decision(&lost, &a, &[b], &p), Relink::Ambiguous);
        assert_eq!(relink_decision(&lost, &b, &[a], &p), Relink::Ambiguous);
        // The other young track far away does not make it ambiguous.
        let far = at(1_000 * MS, 600.0, 100.0);
        assert_eq!(relink_decision(&lost, &a, &[far], &p), Relink::Into(0));
        // Of two lost tracks far apart, the right one is chosen.
        let lost = [moving(0, 200.0, 0.0), moving(0, 600.0, 0.0)];
        assert_eq!(relink_decision(&lost, &far, &[a], &p), Relink::Into(1));
    }
}
