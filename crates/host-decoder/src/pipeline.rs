//! The frame-by-frame decoder: detection, tracking and each track's signal, orchestrated.
//!
//! [`Decoder::process`] takes one borrowed frame at a time: it checks the frame (a frame
//! without pixels, with a geometry that does not fit its data, or with a time that is not after
//! the previous frame's is skipped and counted, never decoded), detects beacons
//! ([`crate::detect`]), associates the detections with the tracks ([`crate::tracking`]:
//! prediction, gating, re-linking of lost tracks) and feeds each track's [`TrackSignal`]
//! ([`crate::signal`]: bits, recognitions, identification). After each frame,
//! [`Decoder::events`] lists what happened in it (recognitions, track ends: contracts §4).
//! [`Decoder::report`] gives the report of contracts §3 at any point.
//!
//! [`DecoderConfig::paper`] reproduces the paper (and the OpenCV reference decoder);
//! [`DecoderConfig::robust`] turns on every improvement of [`Switches`], each of which can
//! also be used alone.
//!
//! # Memory
//! Nothing is allocated per frame in steady state. A track's buffers are allocated when it
//! starts (or taken from a pool of ended tracks); when it is closed, only its report entry is
//! kept (and none for a track that never named an identifier unless
//! [`DecoderConfig::all_tracks`]), and its buffers go back to the pool. The pool, the lost
//! tracks awaiting re-linking and the tracks alive are bounded, so memory does not grow with
//! the length of a recording beyond the report entries of named tracks.
//!
//! # Time
//! Frame times must increase. A frame whose time is not after the previous frame's by at
//! most [`TrackParams::max_gap_ns`] back (a duplicate, a frame out of order) is skipped and
//! counted ([`FrameProblem::TimeNotIncreasing`]); a jump back by more is a new clock (every
//! track ends, [`Report::time_resets`]); a gap forward longer than `max_gap_ns` ends every
//! track ([`Report::time_gaps`]). So no track ever spans more than `max_gap_ns` without a
//! detection and nothing is bridged, predicted or repeated in proportion to a time jump.

use std::sync::Arc;

use beacon_core::{Id, SchmittParams};

use crate::clock::ClockParams;
use crate::detect::{DetectParams, Detection, Detector, MomentWindow, Threshold};
use crate::identify::IdParams;
use crate::matched::MatchedParams;
use crate::parking::FlipTest;
use crate::reference::{Reference, ReferenceParams};
use crate::report::{Report, SkippedFrame, TrackReport, MAX_LISTED_SKIPS};
use crate::shared::SharedVec;
use crate::signal::{BitEstimate, SignalParams, SignalSetup, TrackSignal};
use crate::tracking::{self, Appearance, Associator, Fate, Measurement, Motion, Relink};
use crate::Error;
use beacon_capture::Frame;

pub use crate::tracking::TrackParams;

/// Decoding mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// The paper's pipeline.
    Paper,
    /// Every improvement on.
    #[default]
    Robust,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Mode, String> {
        match s {
            "paper" => Ok(Mode::Paper),
            "robust" => Ok(Mode::Robust),
            _ => Err(format!("unknown mode '{s}' (expected paper or robust)")),
        }
    }
}

/// The improvements over the paper, each a switch (all off: the paper; all on: robust).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Switches {
    /// Threshold from each frame's background and noise instead of a fixed value, and no Hu
    /// test (the track's temporal signature decides instead).
    pub adaptive_threshold: bool,
    /// Moments in a window larger than the blob with the local background removed.
    pub background_window: bool,
    /// Soft bit estimates (signed anisotropy) instead of the sign of theta.
    pub soft_bits: bool,
    /// Per-beacon bit clock recovery instead of repetitions from the nominal period.
    pub clock_recovery: bool,
    /// No bits bridged over detection gaps or appended after a track's last detection.
    pub track_end_guard: bool,
    /// Likelihood identification over all rotations and loops instead of an exact 12-bit match.
    pub likelihood_id: bool,
    /// Constant-velocity prediction with position and size gating, tentative tracks.
    pub predictive_tracker: bool,
    /// Detection by a filter matched to the point-spread function at a stated false-alarm
    /// rate ([`crate::matched`]): faint point sources found below the pixel threshold, noise
    /// at the threshold left out.
    pub matched_filter: bool,
    /// Clutter parked: a confirmed track runs its signal only once its samples show a bit
    /// clock ([`crate::parking`]); tracks that never do are not reported.
    pub park_clutter: bool,
}

impl Switches {
    /// Every switch on.
    pub const ALL: Switches = Switches {
        adaptive_threshold: true,
        background_window: true,
        soft_bits: true,
        clock_recovery: true,
        track_end_guard: true,
        likelihood_id: true,
        predictive_tracker: true,
        matched_filter: true,
        park_clutter: true,
    };

    /// Names of the switches, for command lines and tables.
    pub const NAMES: [&'static str; 9] = [
        "adaptive-threshold",
        "background-window",
        "soft-bits",
        "clock-recovery",
        "track-end-guard",
        "likelihood-id",
        "predictive-tracker",
        "matched-filter",
        "park-clutter",
    ];

    /// Sets the switch called `name` (see [`Switches::NAMES`]).
    pub fn set(&mut self, name: &str, on: bool) -> Result<(), Error> {
        let f = match name {
            "adaptive-threshold" => &mut self.adaptive_threshold,
            "background-window" => &mut self.background_window,
            "soft-bits" => &mut self.soft_bits,
            "clock-recovery" => &mut self.clock_recovery,
            "track-end-guard" => &mut self.track_end_guard,
            "likelihood-id" => &mut self.likelihood_id,
            "predictive-tracker" => &mut self.predictive_tracker,
            "matched-filter" => &mut self.matched_filter,
            "park-clutter" => &mut self.park_clutter,
            _ => {
                return Err(Error::Config {
                    reason: format!("unknown switch '{name}'"),
                })
            }
        };
        *f = on;
        Ok(())
    }

    /// Only the switch called `name` on.
    pub fn only(name: &str) -> Result<Switches, Error> {
        let mut s = Switches::default();
        s.set(name, true)?;
        Ok(s)
    }
}

/// Full decoder configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct DecoderConfig {
    /// Which improvements are on.
    pub switches: Switches,
    /// Paper threshold (used unless `adaptive_threshold`).
    pub threshold: u8,
    /// Box-area range.
    pub box_area: (u32, u32),
    /// Hu distance limit (used unless `adaptive_threshold`).
    pub max_shape_distance: f64,
    /// Reference patch for the Hu test (`None`: rendered from `reference_params`).
    pub reference: Option<Reference>,
    /// How the default reference is rendered.
    pub reference_params: ReferenceParams,
    /// Signal reconstruction (window, k1, k2, nominal bit period).
    pub schmitt: SchmittParams,
    /// Clock recovery.
    pub clock: ClockParams,
    /// Likelihood identification.
    pub id: IdParams,
    /// The matched filter (used with [`Switches::matched_filter`]).
    pub matched: MatchedParams,
    /// Tracking.
    pub track: TrackParams,
    /// Keep the report entry of every closed track, also of tracks that never named an
    /// identifier (`decode --all-tracks`). Default `true` here, so that evaluations see
    /// every track; `irbeacon decode` turns it off unless asked, so that memory stays
    /// bounded on long recordings (the report then counts the others in `tracks_omitted`).
    pub all_tracks: bool,
}

impl Default for DecoderConfig {
    /// The default mode's configuration.
    fn default() -> DecoderConfig {
        DecoderConfig::for_mode(Mode::default())
    }
}

impl DecoderConfig {
    /// The paper's pipeline.
    pub fn paper() -> DecoderConfig {
        DecoderConfig::with_switches(Switches::default())
    }

    /// Every improvement on.
    pub fn robust() -> DecoderConfig {
        DecoderConfig::with_switches(Switches::ALL)
    }

    /// The configuration of `mode`.
    pub fn for_mode(mode: Mode) -> DecoderConfig {
        match mode {
            Mode::Paper => DecoderConfig::paper(),
            Mode::Robust => DecoderConfig::robust(),
        }
    }

    /// Paper defaults with the given switches.
    pub fn with_switches(switches: Switches) -> DecoderConfig {
        DecoderConfig {
            switches,
            threshold: 5,
            box_area: (3, 400),
            max_shape_distance: 0.2,
            reference: None,
            reference_params: ReferenceParams::default(),
            schmitt: SchmittParams::default(),
            clock: ClockParams::default(),
            id: IdParams::default(),
            matched: MatchedParams::default(),
            track: TrackParams::default(),
            all_tracks: true,
        }
    }

    /// `paper`, `robust` or `custom`.
    pub fn mode_name(&self) -> &'static str {
        if self.switches == Switches::default() {
            "paper"
        } else if self.switches == Switches::ALL {
            "robust"
        } else {
            "custom"
        }
    }

    /// Checks every range of the configuration (each check is written once, in the
    /// parameters' own `validate`); [`Decoder::new`] refuses a configuration that fails.
    pub fn validate(&self) -> Result<(), Error> {
        if self.box_area.0 > self.box_area.1 {
            return Err(Error::Config {
                reason: format!(
                    "box area range {}..{} is empty",
                    self.box_area.0, self.box_area.1
                ),
            });
        }
        crate::error::check(
            "max_shape_distance",
            self.max_shape_distance,
            "[0, inf]",
            |d| d >= 0.0,
        )?;
        self.track.validate()?;
        self.signal_params().validate()
    }

    /// Signal-reconstruction and identification parameters implied by the switches.
    pub fn signal_params(&self) -> SignalParams {
        let sw = self.switches;
        SignalParams {
            soft_bits: sw.soft_bits,
            clock_recovery: sw.clock_recovery,
            track_end_guard: sw.track_end_guard,
            likelihood_id: sw.likelihood_id,
            schmitt: self.schmitt,
            clock: self.clock,
            id: self.id,
        }
    }

    /// Detector parameters implied by the switches.
    pub fn detect_params(&self) -> DetectParams {
        let mut p = DetectParams::paper();
        p.threshold = Threshold::Fixed(self.threshold);
        p.min_box_area = self.box_area.0;
        p.max_box_area = self.box_area.1;
        p.max_shape_distance = Some(self.max_shape_distance);
        if self.switches.adaptive_threshold {
            let r = DetectParams::robust();
            p.threshold = r.threshold;
            p.min_box_area = 1;
            p.min_pixels = r.min_pixels;
            p.max_shape_distance = None;
        }
        if self.switches.background_window {
            p.window = DetectParams::robust().window;
        } else {
            p.window = MomentWindow::Box;
        }
        p.matched = self.switches.matched_filter.then_some(self.matched);
        p
    }
}

/// A track and everything decoded on it.
#[derive(Clone)]
pub struct Track {
    /// Track number.
    pub number: u64,
    /// First detection time.
    pub first_t_ns: u64,
    /// Last detection time.
    pub last_t_ns: u64,
    /// `(t_ns, x, y)` per detection (its clones share the filled segments).
    pub path: SharedVec<(u64, f64, f64)>,
    /// Bits, recognitions and identification of the track.
    pub signal: TrackSignal,
    motion: Motion,
    /// The first detection (where the track appeared, for re-linking).
    first: Measurement,
    /// Estimates of a track whose identity is not settled yet (a tentative track of the
    /// predictive tracker, which may turn out to continue a lost track): fed to a signal once
    /// it is.
    pending: Vec<(u64, BitEstimate, f64, f64)>,
    /// Whether the track's identity is settled (its estimates go to its own signal).
    settled: bool,
    /// Whether the track is parked ([`Switches::park_clutter`]): its estimates wait in
    /// `pending` until `flips` says that it may be a beacon.
    parked: bool,
    flips: FlipTest,
    relinks: u32,
    /// Whether a recognition event was emitted for this track (its end is then an event too).
    announced: bool,
    /// Detections dropped from the front of `path` (see [`bound_history`]).
    path_dropped: u64,
}

impl std::fmt::Debug for Track {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Track")
            .field("number", &self.number)
            .field("detections", &self.path.len())
            .field("relinks", &self.relinks)
            .field(
                "bits",
                &String::from_utf8_lossy(&self.signal.bits().to_vec()),
            )
            .finish()
    }
}

impl Track {
    /// Current position estimate (last centroid).
    pub fn position(&self) -> (f64, f64) {
        (self.motion.x, self.motion.y)
    }

    /// Frames since the last detection.
    pub fn missed(&self) -> u32 {
        self.motion.missed
    }

    /// Whether the track is confirmed (always, for the paper's tracker).
    pub fn confirmed(&self) -> bool {
        self.motion.confirmed
    }

    /// The tracker's state of the track (position, velocity, size).
    pub fn motion(&self) -> &Motion {
        &self.motion
    }

    /// Times the track was lost and re-linked.
    pub fn relinks(&self) -> u32 {
        self.relinks
    }

    fn appearance(&self) -> Appearance {
        Appearance {
            t_ns: self.first_t_ns,
            at: self.first,
        }
    }
}

/// Why [`Decoder::process`] skipped a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameProblem {
    /// No pixels: width or height 0.
    Empty {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A side or a pixel count above [`MAX_FRAME_SIDE`] / [`MAX_FRAME_PIXELS`].
    TooLarge {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A row step smaller than the width, or pixel data shorter than `step * height`.
    BadGeometry {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
        /// Row step.
        step: u32,
        /// Bytes of pixel data.
        len: usize,
    },
    /// A time not after the previous frame's (a duplicate, or a step back by at most the gap
    /// limit).
    TimeNotIncreasing {
        /// The previous frame's time.
        previous_t_ns: u64,
    },
}

impl std::fmt::Display for FrameProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            FrameProblem::Empty { width, height } => {
                write!(f, "frame of {width}x{height} pixels has no pixels")
            }
            FrameProblem::TooLarge { width, height } => write!(
                f,
                "frame of {width}x{height} pixels exceeds the decoder's limit \
                 ({MAX_FRAME_SIDE} a side, {MAX_FRAME_PIXELS} pixels)"
            ),
            FrameProblem::BadGeometry {
                width,
                height,
                step,
                len,
            } => write!(
                f,
                "frame of {width}x{height} pixels with row step {step} does not fit its {len} bytes"
            ),
            FrameProblem::TimeNotIncreasing { previous_t_ns } => write!(
                f,
                "frame time is not after the previous frame's ({previous_t_ns} ns)"
            ),
        }
    }
}

/// Largest frame side the decoder takes, pixels.
pub const MAX_FRAME_SIDE: u32 = 65_535;
/// Largest frame the decoder takes, pixels (64 Mpixel).
pub const MAX_FRAME_PIXELS: u64 = 1 << 26;

/// What happened in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameStats {
    /// Frame time.
    pub t_ns: u64,
    /// Detections in the frame.
    pub detections: usize,
    /// Tracks alive after the frame.
    pub active_tracks: usize,
    /// Why the frame was skipped, if it was (then nothing else happened).
    pub skipped: Option<FrameProblem>,
}

/// An event of one frame (contracts §4), from [`Decoder::events`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DecodeEvent {
    /// A track recognised a full identifier.
    Recognition {
        /// Time of the frame whose detection completed the recognition.
        t_ns: u64,
        /// Track number.
        track: u64,
        /// The identifier recognised.
        beacon: Id,
        /// Its confidence (1 for the paper's exact match).
        confidence: f64,
        /// Position of the track (centroid, pixels).
        x: f64,
        /// Position of the track.
        y: f64,
    },
    /// A track that had announced a recognition ended (unseen past the re-link horizon, a
    /// time gap, or the end of the input).
    TrackEnd {
        /// Time of the frame at which the decoder ended it (the last frame before a gap or at
        /// the end of the input).
        t_ns: u64,
        /// Track number.
        track: u64,
        /// What it is identified as at its end, if anything.
        beacon: Option<Id>,
    },
}

/// Lost tracks kept for re-linking at most (the oldest is closed first).
const MAX_LOST: usize = 64;

/// Most active tracks: a frame with more blobs than this (a scene of glitter, a hostile
/// capture) starts no further tracks until some end, and counts the detections left
/// untracked, so that time and memory stay bounded (a real scene holds a few hundred).
pub const MAX_ACTIVE_TRACKS: usize = 4096;
/// Ended tracks kept for reuse at most.
const MAX_SPARE: usize = 64;
/// Detections a track that has not named an identifier keeps at most ([`bound_history`]).
const PATH_RESERVE: usize = 2048;

/// The frame-by-frame decoder. A clone is a checkpoint: it decodes on exactly as the
/// original would (the viewer restores one to seek).
#[derive(Clone)]
pub struct Decoder {
    cfg: DecoderConfig,
    signal: Arc<SignalSetup>,
    detector: Detector,
    /// Tracks being associated (tentative and confirmed), in creation order.
    active: Vec<Track>,
    /// Confirmed tracks unseen past coasting, awaiting re-linking (predictive tracker).
    lost: Vec<Track>,
    /// Tracks ended by the last call (their final state, for [`Decoder::ended_tracks`]).
    ended: Vec<Track>,
    /// Buffers of ended tracks for reuse, so that the noise blobs that start tracks every
    /// frame allocate nothing in steady state.
    spare: Vec<Track>,
    /// Report entries of closed tracks (a checkpoint shares the filled segments).
    closed: SharedVec<TrackReport>,
    tracks_closed: u64,
    merges: u64,
    tracks_omitted: u64,
    parked_closed: u64,
    detections_untracked: u64,
    allocated_tracks: u64,
    next_number: u64,
    frames: u64,
    detections: u64,
    assoc: Associator,
    points: Vec<Measurement>,
    matched: Vec<bool>,
    confirmed_now: Vec<u64>,
    lost_motions: Vec<Motion>,
    young: Vec<Appearance>,
    det_track: Vec<Option<u64>>,
    named_dets: Vec<usize>,
    /// Per-frame scratch of the track sweep: each active track's fate, the buffer that
    /// becomes `active`, and lost tracks on their way to `close`.
    fates: Vec<Fate>,
    spare_active: Vec<Track>,
    ending: Vec<Track>,
    events: Vec<DecodeEvent>,
    frames_skipped: u64,
    skipped_frames: Vec<SkippedFrame>,
    time_resets: u64,
    time_gaps: u64,
    last_t: Option<u64>,
    last_size: Option<(u32, u32)>,
}

impl std::fmt::Debug for Decoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Decoder")
            .field("mode", &self.cfg.mode_name())
            .field("frames", &self.frames)
            .field("active", &self.active.len())
            .field("lost", &self.lost.len())
            .field("closed", &self.tracks_closed)
            .field("merges", &self.merges)
            .finish()
    }
}

impl Decoder {
    /// A decoder for the known identifiers `ids` (may be empty: nothing is identified).
    pub fn new(cfg: DecoderConfig, ids: &[Id]) -> Result<Decoder, Error> {
        cfg.validate()?;
        let signal = SignalSetup::new(cfg.signal_params(), ids)?;
        let reference = cfg
            .reference
            .clone()
            .unwrap_or_else(|| Reference::render(&cfg.reference_params));
        let detector = Detector::new(cfg.detect_params(), reference);
        Ok(Decoder {
            cfg,
            signal,
            detector,
            active: Vec::with_capacity(64),
            lost: Vec::with_capacity(MAX_LOST + 1),
            ended: Vec::with_capacity(64),
            spare: Vec::with_capacity(MAX_SPARE),
            closed: SharedVec::reserved(),
            tracks_closed: 0,
            merges: 0,
            tracks_omitted: 0,
            parked_closed: 0,
            detections_untracked: 0,
            allocated_tracks: 0,
            next_number: 0,
            frames: 0,
            detections: 0,
            assoc: Associator::with_capacity(64, 256),
            points: Vec::with_capacity(256),
            matched: Vec::with_capacity(64),
            confirmed_now: Vec::with_capacity(16),
            lost_motions: Vec::with_capacity(MAX_LOST + 1),
            young: Vec::with_capacity(64),
            det_track: Vec::with_capacity(256),
            named_dets: Vec::with_capacity(16),
            fates: Vec::with_capacity(256),
            spare_active: Vec::with_capacity(256),
            ending: Vec::with_capacity(MAX_LOST + 1),
            events: Vec::with_capacity(16),
            frames_skipped: 0,
            skipped_frames: Vec::new(),
            time_resets: 0,
            time_gaps: 0,
            last_t: None,
            last_size: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DecoderConfig {
        &self.cfg
    }

    /// A checkpoint to resume from: a clone without the buffers that only save allocations
    /// (the spare track pool, the last call's ended tracks, the detector's scratch, see
    /// [`Detector::checkpoint`]), so that it is small; it decodes on exactly as this decoder
    /// would. The viewer keeps these to seek in long recordings.
    pub fn checkpoint(&self) -> Decoder {
        Decoder {
            detector: self.detector.checkpoint(),
            spare: Vec::new(),
            ended: Vec::new(),
            ..self.clone()
        }
    }

    /// Writes the bulk state of every live and lost track to `bulk` and frees it here
    /// ([`crate::checkpoint`]).
    pub(crate) fn pack_tracks(&mut self, bulk: &mut Vec<u8>) {
        use crate::bytes::{put_f64, put_u64};
        for tr in self.active.iter_mut().chain(self.lost.iter_mut()) {
            put_u64(bulk, tr.number);
            tr.path.pack_open(bulk, |&(t, x, y), o| {
                put_u64(o, t);
                put_f64(o, x);
                put_f64(o, y);
            });
            tr.signal.pack(bulk);
        }
    }

    /// Reads back what [`Decoder::pack_tracks`] wrote.
    pub(crate) fn unpack_tracks(&mut self, r: &mut crate::bytes::Reader<'_>) -> Result<(), Error> {
        for tr in self.active.iter_mut().chain(self.lost.iter_mut()) {
            let number = r.u64()?;
            if number != tr.number {
                return Err(r.error(format!(
                    "state of track {number} where track {} was packed",
                    tr.number
                )));
            }
            tr.path
                .unpack_open(r, 24, |r| Ok((r.u64()?, r.f64()?, r.f64()?)))?;
            tr.signal.unpack(r)?;
        }
        Ok(())
    }

    /// The known identifiers.
    pub fn ids(&self) -> &[Id] {
        self.signal.ids()
    }

    /// The detector (last frame's detections, rejections, background).
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// Tracks being associated now (tentative ones included).
    pub fn active_tracks(&self) -> &[Track] {
        &self.active
    }

    /// Confirmed tracks unseen for a while, kept for re-linking (predictive tracker).
    pub fn lost_tracks(&self) -> &[Track] {
        &self.lost
    }

    /// The tracks that the last [`Decoder::process`] (or [`Decoder::finish`]) closed, in
    /// their final state (the whole-track re-cut only for those the report keeps); their
    /// buffers are reused from the next call on.
    pub fn ended_tracks(&self) -> &[Track] {
        &self.ended
    }

    /// Report entries of the closed tracks kept so far (in closing order).
    pub fn closed_reports(&self) -> &SharedVec<TrackReport> {
        &self.closed
    }

    /// Tracks closed so far (kept or omitted).
    pub fn tracks_closed(&self) -> u64 {
        self.tracks_closed
    }

    /// Tracks ended so far because their blob merged with another confirmed track's
    /// ([`tracking::Associator::associate`]).
    pub fn merges(&self) -> u64 {
        self.merges
    }

    /// The events of the last [`Decoder::process`] (followed by those of [`Decoder::finish`]
    /// when it was called after it), oldest first.
    pub fn events(&self) -> &[DecodeEvent] {
        &self.events
    }

    /// For each detection of the last frame, the number of the track it went to (`None` for
    /// detections that only started a tentative track).
    pub fn detection_tracks(&self) -> &[Option<u64>] {
        &self.det_track
    }

    /// Tracks whose buffers were allocated (rather than reused from an ended track): the only
    /// allocations of `process` besides the report entries of closed tracks, once the decoder
    /// has warmed up.
    pub fn allocated_tracks(&self) -> u64 {
        self.allocated_tracks
    }

    /// Frames decoded (skipped frames not included).
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Frames skipped so far ([`Decoder::process`]'s own, and [`Decoder::skip_frame`]'s).
    pub fn frames_skipped(&self) -> u64 {
        self.frames_skipped
    }

    /// Counts a frame that was not decoded (for a frame the reader could not deliver: the
    /// report lists the first [`MAX_LISTED_SKIPS`] with their reason).
    pub fn skip_frame(&mut self, index: usize, t_ns: u64, reason: &dyn std::fmt::Display) {
        self.frames_skipped += 1;
        if self.skipped_frames.len() < MAX_LISTED_SKIPS {
            self.skipped_frames.push(SkippedFrame {
                index: index as u64,
                t_ns,
                reason: reason.to_string(),
            });
        }
    }

    /// Why `frame` cannot be decoded now, if it cannot.
    pub fn check(&self, frame: &Frame<'_>) -> Option<FrameProblem> {
        let (width, height, step) = (frame.width, frame.height, frame.step);
        if width == 0 || height == 0 {
            return Some(FrameProblem::Empty { width, height });
        }
        if width > MAX_FRAME_SIDE
            || height > MAX_FRAME_SIDE
            || u64::from(width) * u64::from(height) > MAX_FRAME_PIXELS
        {
            return Some(FrameProblem::TooLarge { width, height });
        }
        if step < width || (frame.data.len() as u64) < u64::from(step) * u64::from(height) {
            return Some(FrameProblem::BadGeometry {
                width,
                height,
                step,
                len: frame.data.len(),
            });
        }
        match self.last_t {
            Some(l) if frame.t_ns <= l && l - frame.t_ns <= self.cfg.track.max_gap_ns => {
                Some(FrameProblem::TimeNotIncreasing { previous_t_ns: l })
            }
            _ => None,
        }
    }

    /// Processes one frame (or skips it, see [`Decoder::check`]).
    pub fn process(&mut self, frame: &Frame<'_>) -> FrameStats {
        self.events.clear();
        self.recycle_ended();
        self.det_track.clear();
        let t = frame.t_ns;
        if let Some(problem) = self.check(frame) {
            self.skip_frame(frame.index, t, &problem);
            return FrameStats {
                t_ns: t,
                detections: 0,
                active_tracks: self.active.len(),
                skipped: Some(problem),
            };
        }
        let tp = self.cfg.track;
        let frame_s = match self.last_t {
            Some(l) if t < l => {
                // Checked above: back by more than the gap limit, a new clock.
                self.time_resets += 1;
                self.end_all(l);
                0.01
            }
            Some(l) if t - l > tp.max_gap_ns => {
                self.time_gaps += 1;
                self.end_all(l);
                0.01
            }
            Some(l) => {
                if self.last_size != Some((frame.width, frame.height)) {
                    // Another image size: another camera or stream, nothing carries over.
                    self.end_all(l);
                }
                (t - l) as f64 * 1e-9
            }
            None => 0.01,
        };
        self.last_t = Some(t);
        self.last_size = Some((frame.width, frame.height));
        self.frames += 1;
        self.detector.detect(frame);
        let predictive = self.cfg.switches.predictive_tracker;
        self.points.clear();
        self.points
            .extend(self.detector.detections().iter().map(|d| Measurement {
                x: d.x,
                y: d.y,
                pixels: d.blob.pixels,
            }));
        let ndet = self.points.len();
        self.detections += ndet as u64;
        if predictive {
            self.expire(t);
        }

        for tr in self.active.iter_mut() {
            tr.motion.named = !tr.signal.recognitions().is_empty();
        }
        self.assoc.associate(
            self.active.iter().map(|tr| &tr.motion),
            &self.points,
            t,
            frame_s,
            &tp,
            predictive,
        );
        self.det_track.resize(ndet, None);
        self.named_dets.clear();
        self.confirmed_now.clear();
        self.matched.clear();
        let all_tracks = self.cfg.all_tracks;
        for (ti, tr) in self.active.iter_mut().enumerate() {
            let Some(di) = self.assoc.detection_of(ti) else {
                self.matched.push(false);
                continue;
            };
            self.matched.push(true);
            self.det_track[di] = Some(tr.number);
            if tr.motion.update(t, &self.points[di], predictive, &tp) {
                self.confirmed_now.push(tr.number);
            }
            take_detection(tr, t, &self.detector.detections()[di], &mut self.events);
            if !all_tracks {
                bound_history(tr);
            }
            if !tr.signal.recognitions().is_empty() {
                self.named_dets.push(di);
            }
        }
        // The blobs of named beacons measure the point-spread function.
        for k in 0..self.named_dets.len() {
            let d = self.detector.detections()[self.named_dets[k]];
            self.detector.learn_psf(frame, &d);
        }

        // Unmatched tracks age: closed (paper), lost or discarded (predictive); tracks whose
        // blobs merged end here, neither identity going on with the merged blob.
        // Fates first, then one pass that keeps or retires each track: removing from the
        // middle of `active` one by one would be quadratic in the tracks that end at once.
        self.fates.clear();
        for k in 0..self.matched.len() {
            let fate = if self.matched[k] {
                Fate::Keep
            } else if self.assoc.merged(k) {
                self.merges += 1;
                Fate::Close
            } else {
                tracking::miss(&mut self.active[k].motion, t, &tp, predictive)
            };
            self.fates.push(fate);
        }
        self.sweep_active(t);

        // New tracks for unmatched detections.
        for di in 0..ndet {
            if self.assoc.track_of(di).is_some() {
                continue;
            }
            if self.active.len() >= MAX_ACTIVE_TRACKS {
                self.detections_untracked += 1;
                continue;
            }
            let d = self.detector.detections()[di];
            let m = self.points[di];
            let mut tr = self.start_track(t, &m);
            if predictive && tr.motion.confirmed {
                self.confirmed_now.push(tr.number);
            }
            if tr.motion.confirmed {
                self.det_track[di] = Some(tr.number);
            }
            take_detection(&mut tr, t, &d, &mut self.events);
            self.active.push(tr);
        }

        for k in 0..self.confirmed_now.len() {
            let number = self.confirmed_now[k];
            self.settle(number, t);
        }
        FrameStats {
            t_ns: t,
            detections: ndet,
            active_tracks: self.active.len(),
            skipped: None,
        }
    }

    /// Ends every track now (at the end of the input): their report entries are final, and
    /// [`Decoder::events`] gets a track end for each track that announced a recognition.
    /// Decoding may go on afterwards with new tracks.
    pub fn finish(&mut self) {
        if let Some(t) = self.last_t {
            self.end_all(t);
        }
    }

    /// The report so far (tracks alive and lost included, decoded up to now), without
    /// changing the decoder.
    pub fn report(&self, capture: &str) -> Report {
        let mut tracks: Vec<TrackReport> =
            Vec::with_capacity(self.closed.len() + self.active.len() + self.lost.len());
        tracks.extend(self.closed.iter().cloned());
        let mut omitted = self.tracks_omitted;
        let mut parked = self.parked_closed;
        for tr in self.active.iter().chain(&self.lost) {
            if !tr.motion.confirmed {
                continue;
            }
            if tr.parked {
                parked += 1;
                if self.cfg.all_tracks {
                    tracks.push(parked_report(tr));
                }
                continue;
            }
            if self.keeps(tr) {
                let mut r = track_report(tr);
                tr.signal.fill_report(&mut r);
                tracks.push(r);
            } else {
                omitted += 1;
            }
        }
        self.report_with(capture, tracks, omitted, parked)
    }

    /// The final report: every track ended ([`Decoder::finish`]), the report entries moved
    /// out rather than copied.
    pub fn into_report(mut self, capture: &str) -> Report {
        self.finish();
        let tracks = std::mem::take(&mut self.closed).into_vec();
        let omitted = self.tracks_omitted;
        let parked = self.parked_closed;
        self.report_with(capture, tracks, omitted, parked)
    }

    fn report_with(
        &self,
        capture: &str,
        mut tracks: Vec<TrackReport>,
        omitted: u64,
        parked: u64,
    ) -> Report {
        tracks.sort_by_key(|t| t.track);
        Report {
            capture: capture.to_string(),
            mode: self.cfg.mode_name().to_string(),
            frames: self.frames,
            detections: self.detections,
            tracks,
            ids: self.ids().iter().map(|i| i.to_string()).collect(),
            decision_latency_ns: self.signal.decision_latency_ns(),
            tracks_omitted: omitted,
            frames_skipped: self.frames_skipped,
            skipped_frames: self.skipped_frames.clone(),
            time_resets: self.time_resets,
            time_gaps: self.time_gaps,
            parked_candidates: parked,
            detections_untracked: self.detections_untracked,
        }
    }

    /// Whether a lost track is kept for re-linking: it named an identifier, or it was tracked
    /// for at least as long as a track may coast (the glints and noise that make short
    /// confirmed tracks by day have no evidence worth carrying over, and would crowd out the
    /// beacons).
    fn worth_relinking(&self, tr: &Track) -> bool {
        !tr.signal.recognitions().is_empty()
            || tr.last_t_ns - tr.first_t_ns >= self.cfg.track.coast_ns
    }

    /// Whether the report keeps this track: it named an identifier, or every track is kept.
    fn keeps(&self, tr: &Track) -> bool {
        self.cfg.all_tracks || !tr.signal.recognitions().is_empty()
    }

    /// Ended tracks from the previous call go back to the pool (or are freed, when the pool is
    /// full or their buffers grew large on a long track).
    fn recycle_ended(&mut self) {
        while let Some(tr) = self.ended.pop() {
            self.discard(tr);
        }
    }

    fn discard(&mut self, tr: Track) {
        if self.spare.len() < MAX_SPARE {
            self.spare.push(tr);
        }
    }

    /// A new track for the detection `m` at `t`, with buffers from the pool when there are.
    fn start_track(&mut self, t: u64, m: &Measurement) -> Track {
        let predictive = self.cfg.switches.predictive_tracker;
        let park = self.cfg.switches.park_clutter;
        let confirmed = !predictive || self.cfg.track.confirm_hits <= 1;
        let number = self.next_number;
        self.next_number += 1;
        let motion = Motion::start(t, m, confirmed);
        match self.spare.pop() {
            Some(mut tr) => {
                tr.number = number;
                tr.first_t_ns = t;
                tr.last_t_ns = t;
                tr.path.clear();
                tr.signal.reset();
                tr.motion = motion;
                tr.first = *m;
                tr.pending.clear();
                tr.settled = !predictive;
                tr.parked = park;
                tr.flips.reset();
                tr.relinks = 0;
                tr.announced = false;
                tr.path_dropped = 0;
                tr
            }
            None => {
                self.allocated_tracks += 1;
                Track {
                    number,
                    first_t_ns: t,
                    last_t_ns: t,
                    path: SharedVec::reserved(),
                    signal: TrackSignal::new(&self.signal),
                    motion,
                    first: *m,
                    pending: Vec::with_capacity(self.cfg.track.confirm_hits as usize + 1),
                    settled: !predictive,
                    parked: park,
                    flips: FlipTest::new(self.cfg.schmitt.bit_period_ns),
                    relinks: 0,
                    announced: false,
                    path_dropped: 0,
                }
            }
        }
    }

    /// Predictive tracker, before association: lost tracks past the re-link horizon are
    /// closed, and live tracks unseen past coasting (after a time gap, say) are lost or
    /// discarded without being offered this frame's detections.
    fn expire(&mut self, t: u64) {
        let tp = self.cfg.track;
        let mut ending = std::mem::take(&mut self.ending);
        ending.extend(
            self.lost
                .extract_if(.., |l| l.motion.unseen_ns(t) > tp.relink_ns),
        );
        for tr in ending.drain(..) {
            self.close(tr, t);
        }
        self.ending = ending;
        self.fates.clear();
        for tr in &self.active {
            self.fates.push(tracking::expire(&tr.motion, t, &tp, true));
        }
        self.sweep_active(t);
    }

    /// Keeps the active tracks whose entry in `fates` is [`Fate::Keep`] (in order) and
    /// retires the others, in one pass over them.
    fn sweep_active(&mut self, t: u64) {
        if self.fates.iter().all(|f| matches!(f, Fate::Keep)) {
            return;
        }
        let mut old = std::mem::replace(&mut self.active, std::mem::take(&mut self.spare_active));
        let fates = std::mem::take(&mut self.fates);
        for (tr, &fate) in old.drain(..).zip(&fates) {
            match fate {
                Fate::Keep => self.active.push(tr),
                fate => self.retire(tr, fate, t),
            }
        }
        self.fates = fates;
        self.spare_active = old;
    }

    fn retire(&mut self, tr: Track, fate: Fate, t: u64) {
        match fate {
            Fate::Keep => self.active.push(tr),
            Fate::Lose if self.worth_relinking(&tr) => {
                self.lost.push(tr);
                if self.lost.len() > MAX_LOST {
                    // Room for the new one: the oldest that never named an identifier goes
                    // first, else the oldest.
                    let i = self
                        .lost
                        .iter()
                        .position(|l| l.signal.recognitions().is_empty())
                        .unwrap_or(0);
                    let old = self.lost.remove(i);
                    self.close(old, t);
                }
            }
            Fate::Lose => self.close(tr, t),
            Fate::Close => self.close(tr, t),
            Fate::Discard => self.discard(tr),
        }
    }

    /// Closes a track at `t`: its signal finishes, its report entry is kept (or counted as
    /// omitted), a track end is announced if it announced a recognition, and it joins the
    /// tracks ended by this call.
    fn close(&mut self, mut tr: Track, t: u64) {
        if tr.parked {
            // Never taken for a track: counted, and listed only when every track is.
            self.parked_closed += 1;
            if self.cfg.all_tracks {
                self.closed.push(parked_report(&tr));
            }
            self.ended.push(tr);
            return;
        }
        if !tr.settled {
            flush_pending(&mut tr, &mut self.events);
        }
        let keep = self.keeps(&tr);
        if keep {
            // The whole-track re-cut is for the report; a track it leaves out (junk ending,
            // often, where clutter blobs merge) needs none, and allocates nothing.
            tr.signal.finish();
        }
        if tr.announced {
            let ident = tr.signal.identification();
            self.events.push(DecodeEvent::TrackEnd {
                t_ns: t,
                track: tr.number,
                beacon: ident.id,
            });
        }
        self.tracks_closed += 1;
        if keep {
            let mut r = track_report(&tr);
            tr.signal.fill_report(&mut r);
            self.closed.push(r);
        } else {
            self.tracks_omitted += 1;
        }
        self.ended.push(tr);
    }

    /// Ends every track (a gap, a new clock, another image size, the end of the input).
    fn end_all(&mut self, t: u64) {
        // Drained in order, each in one pass (not `remove(0)` a track at a time).
        let mut active = std::mem::take(&mut self.active);
        for tr in active.drain(..) {
            if tr.motion.confirmed {
                self.close(tr, t);
            } else {
                self.discard(tr);
            }
        }
        self.active = active;
        let mut lost = std::mem::take(&mut self.lost);
        for tr in lost.drain(..) {
            self.close(tr, t);
        }
        self.lost = lost;
    }

    /// Settles the identity of the track `number`, confirmed in this frame: it continues a
    /// lost track when exactly that one is where it appeared and nothing else is (see
    /// [`tracking::relink_decision`]); otherwise it is a track of its own.
    fn settle(&mut self, number: u64, t: u64) {
        let Some(yi) = self.active.iter().position(|tr| tr.number == number) else {
            return;
        };
        if self.active[yi].settled {
            return;
        }
        let tp = self.cfg.track;
        let decision = if self.lost.is_empty() {
            Relink::New
        } else {
            self.lost_motions.clear();
            self.lost_motions.extend(self.lost.iter().map(|l| l.motion));
            self.young.clear();
            self.young.extend(
                self.active
                    .iter()
                    .enumerate()
                    .filter(|&(i, _)| i != yi)
                    .map(|(_, tr)| tr.appearance()),
            );
            tracking::relink_decision(
                &self.lost_motions,
                &self.active[yi].appearance(),
                &self.young,
                &tp,
            )
        };
        match decision {
            Relink::Into(li) => {
                let old = self.lost.remove(li);
                let young = std::mem::replace(&mut self.active[yi], old);
                let tr = &mut self.active[yi];
                tr.motion = Motion {
                    hits: tr.motion.hits.saturating_add(young.motion.hits),
                    ..young.motion
                };
                tr.last_t_ns = young.last_t_ns;
                tr.path.extend(young.path.iter().copied());
                tr.relinks += 1;
                for &(pt, est, x, y) in &young.pending {
                    take_sample(tr, pt, est, x, y, &mut self.events);
                }
                let (from, to) = (young.number, tr.number);
                for d in self.det_track.iter_mut().filter(|d| **d == Some(from)) {
                    *d = Some(to);
                }
                self.discard(young);
            }
            Relink::New => {
                let tr = &mut self.active[yi];
                settle_own(tr, &mut self.events);
            }
            Relink::Ambiguous => {
                let a = self.active[yi].appearance();
                let mut i = 0;
                while i < self.lost.len() {
                    if tracking::relink_compatible(&self.lost[i].motion, &a, &tp) {
                        let tr = self.lost.remove(i);
                        self.close(tr, t);
                    } else {
                        i += 1;
                    }
                }
                let tr = &mut self.active[yi];
                settle_own(tr, &mut self.events);
            }
        }
    }
}

/// Adds the detection `d` at `t` to the track's path and to its signal (or, while its
/// identity is not settled, to its pending estimates).
fn take_detection(tr: &mut Track, t: u64, d: &Detection, events: &mut Vec<DecodeEvent>) {
    tr.last_t_ns = t;
    tr.path.push((t, d.x, d.y));
    let est = BitEstimate::from(d);
    if tr.parked || tr.settled {
        take_sample(tr, t, est, d.x, d.y, events);
    } else {
        tr.pending.push((t, est, d.x, d.y));
    }
}

/// One sample of a track whose signal may run: to the parking test while it is parked, else
/// to its signal.
fn take_sample(
    tr: &mut Track,
    t: u64,
    est: BitEstimate,
    x: f64,
    y: f64,
    events: &mut Vec<DecodeEvent>,
) {
    if tr.parked {
        park(tr, t, est, x, y, events);
    } else {
        feed(tr, t, est, x, y, events);
    }
}

/// Estimates a parked track keeps at most: the older half goes when it is full (a beacon is
/// promoted within seconds; a glint in view for an hour holds no more).
const PARKED_RESERVE: usize = 2048;

/// One estimate of a parked track: to its cheap test and its waiting estimates; once the test
/// passes (and its identity is settled), the track is promoted.
fn park(tr: &mut Track, t: u64, est: BitEstimate, x: f64, y: f64, events: &mut Vec<DecodeEvent>) {
    tr.flips.push(t, est.anisotropy);
    if tr.pending.capacity() < PARKED_RESERVE {
        // Once for the track's buffers (kept when the pool gives them to the next track),
        // rather than a doubling every few hundred frames.
        tr.pending.reserve_exact(PARKED_RESERVE - tr.pending.len());
    }
    if tr.pending.len() >= PARKED_RESERVE {
        tr.pending.drain(..PARKED_RESERVE / 2);
    }
    tr.pending.push((t, est, x, y));
    if tr.settled && tr.flips.passes() {
        tr.parked = false;
        flush_pending(tr, events);
    }
}

/// Settles a track as its own: a parked one keeps waiting unless its test has passed;
/// otherwise its estimates go to its signal.
fn settle_own(tr: &mut Track, events: &mut Vec<DecodeEvent>) {
    tr.settled = true;
    if tr.parked && !tr.flips.passes() {
        return;
    }
    tr.parked = false;
    flush_pending(tr, events);
}

/// Bounds the per-frame history of a track that has not named an identifier (and so is not
/// in the report unless `all_tracks`): once its path fills its reserve, the older half of the
/// path and of the signal's per-frame buffers is forgotten (counted in `detections`), so that
/// a glint in view for an hour holds no more than [`PATH_RESERVE`] detections. A track that
/// names an identifier keeps its history from then on (the report's path and bits); one that
/// does so after more than [`PATH_RESERVE`] detections reports the path from the last
/// forgetting on.
fn bound_history(tr: &mut Track) {
    if tr.path.len() < PATH_RESERVE || !tr.signal.recognitions().is_empty() {
        return;
    }
    let drop = PATH_RESERVE / 2;
    tr.path.drain_front(drop);
    tr.path_dropped += drop as u64;
    tr.signal.forget_history(PATH_RESERVE - drop);
}

/// Settles a track as its own: the pending estimates go to its signal.
fn flush_pending(tr: &mut Track, events: &mut Vec<DecodeEvent>) {
    tr.settled = true;
    let mut pending = std::mem::take(&mut tr.pending);
    for &(t, est, x, y) in &pending {
        feed(tr, t, est, x, y, events);
    }
    pending.clear();
    tr.pending = pending;
}

/// One estimate into the track's signal; a recognition it completes is an event.
fn feed(tr: &mut Track, t: u64, est: BitEstimate, x: f64, y: f64, events: &mut Vec<DecodeEvent>) {
    let before = tr.signal.recognitions().len();
    tr.signal.push(t, est);
    let recs = tr.signal.recognitions();
    if recs.len() > before {
        if let Some(&r) = recs.last() {
            tr.announced = true;
            events.push(DecodeEvent::Recognition {
                t_ns: r.t_ns,
                track: tr.number,
                beacon: r.id,
                confidence: r.confidence,
                x,
                y,
            });
        }
    }
}

/// The tracker's fields of a track's report entry (the signal's are filled by the caller).
fn track_report(tr: &Track) -> TrackReport {
    TrackReport {
        track: tr.number,
        first_t_ns: tr.first_t_ns,
        last_t_ns: tr.last_t_ns,
        detections: tr.path.len() as u64 + tr.path_dropped,
        path: tr
            .path
            .iter()
            .map(|&(t, x, y)| (t, round2(x), round2(y)))
            .collect(),
        relinks: tr.relinks,
        ..TrackReport::default()
    }
}

/// The report entry of a parked candidate: where it was, no bits.
fn parked_report(tr: &Track) -> TrackReport {
    TrackReport {
        parked: true,
        ..track_report(tr)
    }
}

fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_core::{symbol_at, LineCode, PAPER_IDS};

    const MS: u64 = 1_000_000;
    const W: u32 = 64;
    const H: u32 = 48;

    fn paper_ids() -> Vec<Id> {
        PAPER_IDS.iter().map(|s| Id::parse(s).unwrap()).collect()
    }

    /// A frame with background 3 and the beacons `(id, x, y)` drawn as 4x4 groups of 2x2
    /// pixels each, showing the symbol of their line code at `t_ns`.
    fn render(t_ns: u64, beacons: &[(Id, usize, usize)], px: &mut Vec<u8>) {
        px.clear();
        px.resize((W * H) as usize, 3);
        for (id, x0, y0) in beacons {
            let p = symbol_at(id, &LineCode::default(), t_ns).pattern();
            for (r, row) in p.iter().enumerate() {
                for (c, &on) in row.iter().enumerate() {
                    if on {
                        for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                            px[(y0 + 2 * r + dy) * W as usize + x0 + 2 * c + dx] = 200;
                        }
                    }
                }
            }
        }
    }

    /// Decodes 100 Hz frames from 0 to `until_ns`; `beacons(t)` says what is in view.
    fn run(
        dec: &mut Decoder,
        until_ns: u64,
        beacons: impl Fn(u64) -> Vec<(Id, usize, usize)>,
    ) -> Vec<(u64, DecodeEvent)> {
        let mut px = Vec::new();
        let mut events = Vec::new();
        for i in 0..until_ns / (10 * MS) {
            let t = i * 10 * MS;
            render(t, &beacons(t), &mut px);
            let f = Frame::new_checked(i as usize, t, W, H, W, &px).unwrap();
            dec.process(&f);
            events.extend(dec.events().iter().map(|e| (t, *e)));
        }
        dec.finish();
        events.extend(dec.events().iter().map(|e| (until_ns, *e)));
        events
    }

    fn recognitions(events: &[(u64, DecodeEvent)]) -> Vec<(u64, u64, Id)> {
        events
            .iter()
            .filter_map(|(_, e)| match *e {
                DecodeEvent::Recognition {
                    t_ns,
                    track,
                    beacon,
                    ..
                } => Some((t_ns, track, beacon)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_beacon_hidden_for_a_second_keeps_its_track_and_identification() {
        let ids = paper_ids();
        let b1 = ids[0];
        // In view 0..3 s, hidden 3..4 s (a truck), in view again 4..7 s.
        let seen = |t: u64| {
            if (3000 * MS..4000 * MS).contains(&t) {
                vec![]
            } else {
                vec![(b1, 20, 16)]
            }
        };
        let mut dec = Decoder::new(DecoderConfig::robust(), &ids).unwrap();
        let events = run(&mut dec, 7000 * MS, seen);
        let rep = dec.report("hidden");
        assert_eq!(rep.tracks.len(), 1, "{:?}", rep.tracks);
        let tr = &rep.tracks[0];
        assert_eq!(tr.relinks, 1);
        assert_eq!(tr.beacon.as_deref(), Some(PAPER_IDS[0]));
        let recs = recognitions(&events);
        let before: Vec<_> = recs.iter().filter(|r| r.0 < 3000 * MS).collect();
        let after: Vec<_> = recs.iter().filter(|r| r.0 >= 4000 * MS).collect();
        assert!(!before.is_empty() && !after.is_empty(), "{recs:?}");
        // The same track number and identifier on both sides of the gap.
        assert!(
            recs.iter().all(|r| r.1 == tr.track && r.2 == b1),
            "{recs:?}"
        );
        // The evidence carried over: recognised again sooner after the gap than the first
        // recognition took from a standing start.
        let first = before[0].0;
        let again = after[0].0 - 4000 * MS;
        assert!(
            again < first,
            "first after {first} ns, again {again} ns after the gap"
        );
        // Nothing was detected in the gap, so the path has a hole there.
        assert!(tr
            .path
            .iter()
            .all(|p| !(3000 * MS..4000 * MS).contains(&p.0)));
        // One track end, at the end of the input.
        let ends: Vec<_> = events
            .iter()
            .filter(|(_, e)| matches!(e, DecodeEvent::TrackEnd { .. }))
            .collect();
        assert_eq!(ends.len(), 1);
        assert!(matches!(
            ends[0].1,
            DecodeEvent::TrackEnd { track, beacon: Some(b), .. } if track == tr.track && b == b1
        ));

        // The paper's tracker drops the track after 30 frames: two tracks.
        let mut paper = Decoder::new(DecoderConfig::paper(), &ids).unwrap();
        run(&mut paper, 7000 * MS, seen);
        let rep = paper.report("hidden");
        assert_eq!(rep.tracks.len(), 2, "{:?}", rep.tracks);
        assert!(rep.tracks.iter().all(|t| t.relinks == 0));
    }

    #[test]
    fn two_beacons_hidden_side_by_side_are_never_swapped() {
        let ids = paper_ids();
        let (b1, b2) = (ids[0], ids[1]);
        // B1 at x = 20 and B2 at x = 32, both hidden 3..4 s; only B2 comes back, where either
        // could be expected: a new track, and neither lost track is continued.
        let seen = |t: u64| {
            if t < 3000 * MS {
                vec![(b1, 20, 16), (b2, 32, 16)]
            } else if t < 4000 * MS {
                vec![]
            } else {
                vec![(b2, 32, 16)]
            }
        };
        let mut dec = Decoder::new(DecoderConfig::robust(), &ids).unwrap();
        let events = run(&mut dec, 7000 * MS, seen);
        let rep = dec.report("pair");
        assert_eq!(rep.tracks.len(), 3, "{:?}", rep.tracks);
        assert!(rep.tracks.iter().all(|t| t.relinks == 0));
        let recs = recognitions(&events);
        // Every track names one identifier only, and the late track is B2.
        for tr in &rep.tracks {
            let named: Vec<Id> = recs
                .iter()
                .filter(|r| r.1 == tr.track)
                .map(|r| r.2)
                .collect();
            assert!(named.windows(2).all(|w| w[0] == w[1]), "{named:?}");
        }
        let late = rep.tracks.iter().max_by_key(|t| t.first_t_ns).unwrap();
        assert!(late.first_t_ns >= 4000 * MS);
        assert_eq!(late.beacon.as_deref(), Some(PAPER_IDS[1]));
        // Alone, B1 would have been re-linked at the same place.
        let seen1 = |t: u64| {
            if (3000 * MS..4000 * MS).contains(&t) {
                vec![]
            } else {
                vec![(b1, 20, 16)]
            }
        };
        let mut alone = Decoder::new(DecoderConfig::robust(), &ids).unwrap();
        run(&mut alone, 5000 * MS, seen1);
        assert_eq!(alone.report("alone").tracks[0].relinks, 1);
    }

    #[test]
    fn time_jumps_are_gaps_and_bad_times_are_skipped_and_counted() {
        let ids = paper_ids();
        let b1 = ids[0];
        let mut px = Vec::new();
        render(0, &[(b1, 20, 16)], &mut px);
        for cfg in [DecoderConfig::robust(), DecoderConfig::paper()] {
            let mut dec = Decoder::new(cfg, &ids).unwrap();
            let mut stats = Vec::new();
            // Issue 13 case 2: 0, 10 ms, 1700000000 s, +10 ms; then a duplicate, a step back,
            // and a clock reset to 0.
            let big = 1_700_000_000 * 1000 * MS;
            let times = [
                0,
                10 * MS,
                big,
                big + 10 * MS,
                big + 10 * MS,
                big + 5 * MS,
                0,
            ];
            for (i, &t) in times.iter().enumerate() {
                let f = Frame::new_checked(i, t, W, H, W, &px).unwrap();
                stats.push(dec.process(&f));
            }
            assert_eq!(
                stats[4].skipped,
                Some(FrameProblem::TimeNotIncreasing {
                    previous_t_ns: big + 10 * MS
                })
            );
            assert!(stats[5].skipped.is_some() && stats[6].skipped.is_none());
            let rep = dec.into_report("jumps");
            assert_eq!(
                (
                    rep.frames,
                    rep.frames_skipped,
                    rep.time_gaps,
                    rep.time_resets
                ),
                (5, 2, 1, 1),
                "{}",
                rep.mode
            );
            assert_eq!(rep.skipped_frames.len(), 2);
            assert_eq!(rep.skipped_frames[0].index, 4);
            assert!(rep.skipped_frames[0].reason.contains("not after"));
            // Nothing spans a jump: no track longer than the gap limit, no bit slot per
            // missed bit period.
            for tr in &rep.tracks {
                assert!(tr.last_t_ns - tr.first_t_ns <= 2000 * MS, "{tr:?}");
                assert!(tr.bits.len() < 4, "{tr:?}");
            }
        }
    }

    #[test]
    fn frames_without_pixels_or_that_do_not_fit_their_data_are_skipped() {
        let mut dec = Decoder::new(DecoderConfig::robust(), &paper_ids()).unwrap();
        // Issue 13 case 3: width 0, step 0, height 4294967295, no data.
        let empty = Frame {
            index: 0,
            t_ns: 0,
            log_time_ns: 0,
            width: 0,
            height: u32::MAX,
            step: 0,
            data: &[],
        };
        let s = dec.process(&empty);
        assert!(matches!(s.skipped, Some(FrameProblem::Empty { .. })));
        let short = Frame {
            index: 1,
            t_ns: 10 * MS,
            log_time_ns: 10 * MS,
            width: 8,
            height: 8,
            step: 8,
            data: &[0; 63],
        };
        assert!(matches!(
            dec.process(&short).skipped,
            Some(FrameProblem::BadGeometry { len: 63, .. })
        ));
        let narrow = Frame {
            step: 4,
            data: &[0; 64],
            ..short
        };
        assert!(dec.process(&narrow).skipped.is_some());
        let huge = Frame {
            width: 70_000,
            height: 1,
            step: 70_000,
            data: &[],
            ..short
        };
        assert!(matches!(
            dec.process(&huge).skipped,
            Some(FrameProblem::TooLarge { .. })
        ));
        let good = Frame {
            data: &[0; 64],
            ..short
        };
        assert_eq!(dec.process(&good).skipped, None);
        let rep = dec.report("bad");
        assert_eq!((rep.frames, rep.frames_skipped), (1, 4));
        assert!(rep.skipped_frames[0].reason.contains("no pixels"));
    }

    #[test]
    fn unnamed_tracks_are_counted_not_kept_unless_all_tracks() {
        let ids = paper_ids();
        // A steady blob that is no beacon (always symbol 1 would be a beacon showing one
        // symbol: draw a plain square instead).
        let mut px = vec![10u8; (W * H) as usize];
        for y in 10..16 {
            for x in 10..16 {
                px[y * W as usize + x] = 200;
            }
        }
        for all in [false, true] {
            let mut cfg = DecoderConfig::robust();
            cfg.all_tracks = all;
            // Unparked, so that the square becomes a track (parking has its own test).
            cfg.switches.park_clutter = false;
            let mut dec = Decoder::new(cfg, &ids).unwrap();
            for i in 0..100u64 {
                // Visible 0.5 s, away 2.5 s (the track ends), twice.
                let visible = i % 30 < 5 || (50..55).contains(&i);
                let t = i * 100 * MS;
                let blank = vec![10u8; (W * H) as usize];
                let data = if visible { &px } else { &blank };
                dec.process(&Frame::new_checked(i as usize, t, W, H, W, data).unwrap());
            }
            let rep = dec.report("blob");
            let expect = if all {
                (rep.tracks.len() as u64, 0)
            } else {
                (0, rep.tracks_omitted)
            };
            assert_eq!((rep.tracks.len() as u64, rep.tracks_omitted), expect);
            assert!(rep.tracks.len() as u64 + rep.tracks_omitted >= 2, "{rep:?}");
            // The buffers of closed tracks were reused: one allocation for all of them.
            assert!(dec.allocated_tracks() <= 2, "{}", dec.allocated_tracks());
        }
    }

    #[test]
    fn checkpoints_of_a_long_named_track_share_its_history() {
        use crate::shared::SEGMENT;
        let ids = paper_ids();
        let mut dec = Decoder::new(DecoderConfig::robust(), &ids).unwrap();
        let mut px = Vec::new();
        let mut checkpoints = Vec::new();
        let n = 6 * SEGMENT;
        for i in 0..n {
            let t = i as u64 * 10 * MS;
            if i % 500 == 0 {
                checkpoints.push(dec.checkpoint());
            }
            render(t, &[(ids[0], 20, 16)], &mut px);
            dec.process(&Frame::new_checked(i, t, W, H, W, &px).unwrap());
        }
        let named = |d: &Decoder| {
            let tr = d
                .active_tracks()
                .iter()
                .find(|t| !t.signal.recognitions().is_empty())
                .cloned();
            tr.expect("the beacon is named")
        };
        let tr = named(&dec);
        assert!(tr.path.len() > n - 20, "{}", tr.path.len());
        // What the path and the estimates would cost a checkpoint as plain copies.
        let history = |t: &Track| (t.path.fair_bytes(), t.signal.estimates().fair_bytes());
        let plain = tr.path.len() * (size_of::<(u64, f64, f64)>() + size_of::<f64>());
        let ck = dec.checkpoint();
        let (path, est) = history(&named(&ck));
        assert!(
            path + est < plain / 3,
            "a checkpoint pays {path} + {est} bytes of a {plain}-byte history"
        );
        // The checkpoints taken along the way kept what they saw.
        for (k, c) in checkpoints.iter().enumerate().skip(1) {
            let t = named(c);
            assert_eq!(
                t.path.len(),
                tr.path.len() - (n - 500 * k),
                "checkpoint {k}"
            );
            assert!(t.path.iter().eq(tr.path.iter().take(t.path.len())));
        }
        // And the clone decodes on as the original does.
        let mut again = ck.clone();
        let mut orig = dec;
        for i in n..n + 300 {
            let t = i as u64 * 10 * MS;
            render(t, &[(ids[0], 20, 16)], &mut px);
            let f = Frame::new_checked(i, t, W, H, W, &px).unwrap();
            orig.process(&f);
            again.process(&f);
        }
        assert_eq!(orig.report("a"), again.report("a"));
    }

    #[test]
    fn a_packed_checkpoint_decodes_on_as_the_original_and_refuses_other_bytes() {
        let ids = paper_ids();
        let scene = |t: u64| {
            let mut b = vec![(ids[0], 4, 4)];
            if t > 500 * MS {
                b.push((ids[1], 36, 24));
            }
            b
        };
        let mut dec = Decoder::new(DecoderConfig::robust(), &ids).unwrap();
        let mut px = Vec::new();
        let frame = |i: usize, px: &mut Vec<u8>| {
            let t = i as u64 * 10 * MS;
            render(t, &scene(t), px);
            t
        };
        for i in 0..200 {
            let t = frame(i, &mut px);
            dec.process(&Frame::new_checked(i, t, W, H, W, &px).unwrap());
        }
        let mut bulk = Vec::new();
        let packed = dec.pack(&mut bulk);
        let tracks = dec.active_tracks().len() + dec.lost_tracks().len();
        assert!(tracks >= 2, "{tracks}");
        // The clock hypotheses and the soft evidence of each track.
        assert!(bulk.len() > tracks * 40_000, "{} bytes", bulk.len());
        let mut back = packed.unpack(&bulk).unwrap();
        for i in 200..400 {
            let t = frame(i, &mut px);
            let f = Frame::new_checked(i, t, W, H, W, &px).unwrap();
            dec.process(&f);
            back.process(&f);
        }
        let (a, b) = (dec.report("a"), back.report("a"));
        assert_eq!(a, b);
        assert!(a.tracks.iter().filter(|t| t.beacon.is_some()).count() >= 2);
        // Bytes that are not this checkpoint's are an error naming where, never a decoder.
        let err = |b: &[u8]| match packed.unpack(b) {
            Err(Error::Checkpoint { at, reason }) => format!("{at}: {reason}"),
            other => panic!("{:?}", other.map(|_| ())),
        };
        assert!(err(&bulk[..bulk.len() - 1]).contains("bytes of bulk state"));
        let mut tag = bulk.clone();
        tag[0] ^= 1;
        assert!(err(&tag).contains("wrong tag"), "{}", err(&tag));
        let mut number = bulk.clone();
        number[8] ^= 0x40;
        assert!(err(&number).contains("where track"), "{}", err(&number));
        let mut length = bulk.clone();
        length[16 + 7] = 0x10;
        assert!(
            err(&length).starts_with("24: a length of"),
            "{}",
            err(&length)
        );
    }

    #[test]
    fn a_long_unnamed_track_holds_a_bounded_history_unless_all_tracks() {
        let ids = paper_ids();
        let mut px = vec![10u8; (W * H) as usize];
        for y in 10..16 {
            for x in 10..16 {
                px[y * W as usize + x] = 200;
            }
        }
        let n = 2 * PATH_RESERVE as u64 + 100;
        for all in [false, true] {
            let mut cfg = DecoderConfig::robust();
            cfg.all_tracks = all;
            cfg.switches.park_clutter = false;
            let mut dec = Decoder::new(cfg, &ids).unwrap();
            for i in 0..n {
                let f = Frame::new_checked(i as usize, i * 10 * MS, W, H, W, &px).unwrap();
                dec.process(&f);
            }
            let tr = &dec.active_tracks()[0];
            assert!(tr.signal.recognitions().is_empty());
            if all {
                assert_eq!(tr.path.len() as u64, n);
                assert_eq!(tr.signal.estimates().len() as u64, n);
            } else {
                assert!(tr.path.len() <= PATH_RESERVE, "{}", tr.path.len());
                assert!(tr.signal.estimates().len() <= PATH_RESERVE);
                let bytes = (PATH_RESERVE + crate::shared::SEGMENT)
                    * std::mem::size_of::<(u64, f64, f64)>();
                assert!(tr.path.fair_bytes() <= bytes, "{}", tr.path.fair_bytes());
            }
            dec.finish();
            let rep = dec.report("glint");
            if all {
                // Kept, with every detection counted.
                assert_eq!(rep.tracks[0].detections, n);
            } else {
                assert_eq!((rep.tracks.len(), rep.tracks_omitted), (0, 1));
            }
        }
    }

    #[test]
    fn clutter_is_parked_and_counted_while_a_beacon_names_as_soon_as_unparked() {
        let ids = paper_ids();
        let b1 = ids[0];
        // A beacon and, beside it, a steady square (a lamp) for 4 s.
        let mut named_at = Vec::new();
        for park in [true, false] {
            let mut cfg = DecoderConfig::robust();
            cfg.switches.park_clutter = park;
            cfg.all_tracks = true;
            let mut dec = Decoder::new(cfg, &ids).unwrap();
            let mut px = Vec::new();
            let mut events = Vec::new();
            for i in 0..400u64 {
                let t = i * 10 * MS;
                render(t, &[(b1, 8, 16)], &mut px);
                for y in 30..36 {
                    for x in 40..46 {
                        px[y * W as usize + x] = 200;
                    }
                }
                let f = Frame::new_checked(i as usize, t, W, H, W, &px).unwrap();
                dec.process(&f);
                events.extend(dec.events().iter().map(|e| (t, *e)));
            }
            let rep = dec.report("lamp");
            let recs = recognitions(&events);
            assert!(!recs.is_empty(), "park {park}: not named");
            assert!(recs.iter().all(|r| r.2 == b1));
            named_at.push(recs[0].0);
            if park {
                // Only the beacon is a track; the lamp is a parked candidate, listed as such
                // (all tracks are listed here) with its path and no bits.
                assert_eq!(rep.tracks.len(), 2, "{:?}", rep.tracks);
                let lamp: Vec<_> = rep.tracks.iter().filter(|t| t.parked).collect();
                assert_eq!(lamp.len(), 1);
                assert!(lamp[0].bits.is_empty() && lamp[0].detections == 400);
                assert_eq!(rep.parked_candidates, 1);
            } else {
                assert_eq!(rep.tracks.len(), 2, "{:?}", rep.tracks);
                assert_eq!(rep.parked_candidates, 0);
            }
        }
        // Parking changed when the evidence was weighed, not what it said or when.
        assert_eq!(named_at[0], named_at[1]);
    }

    #[test]
    fn a_frame_of_glitter_starts_a_bounded_number_of_tracks_and_ends_them_in_one_pass() {
        // 2x2 dots every 4 pixels: 16 384 blobs in one 512x512 frame, then the same frame.
        let (w, h) = (512u32, 512u32);
        let mut px = vec![0u8; (w * h) as usize];
        for y in (0..h as usize).step_by(4) {
            for x in (0..w as usize).step_by(4) {
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    px[(y + dy) * w as usize + x + dx] = 255;
                }
            }
        }
        let ids = paper_ids();
        let mut dec = Decoder::new(DecoderConfig::paper(), &ids).unwrap();
        for i in 0..3u64 {
            let f = Frame::new_checked(i as usize, i * 10 * MS, w, h, w, &px).unwrap();
            dec.process(&f);
            assert!(dec.active_tracks().len() <= MAX_ACTIVE_TRACKS);
        }
        dec.finish();
        let rep = dec.report("glitter");
        assert_eq!(rep.frames, 3);
        // Every blob was seen; those beyond the cap are counted, not lost silently.
        assert_eq!(
            rep.detections_untracked,
            3 * (16_384 - MAX_ACTIVE_TRACKS as u64)
        );
        assert!(dec.active_tracks().is_empty());
    }
}
