//! The frame-by-frame decoder: detection, tracking, and each track's signal.
//!
//! Bit reconstruction and identification live in [`crate::signal`]; each track owns a
//! [`TrackSignal`] that this module feeds. [`Decoder::process`] takes one borrowed frame at a time; [`Decoder::report`] gives the
//! report of `contracts.md` section 3 at any point. [`DecoderConfig::paper`] reproduces the
//! paper (and the OpenCV reference decoder); [`DecoderConfig::robust`] turns on every
//! improvement of [`Switches`], each of which can also be used alone.

use std::sync::Arc;

use beacon_core::{Id, SchmittParams};

use crate::clock::ClockParams;
use crate::detect::{DetectParams, Detection, Detector, MomentWindow, Threshold};
use crate::identify::IdParams;
use crate::reference::{Reference, ReferenceParams};
use crate::report::{Report, TrackReport};
use crate::signal::{BitEstimate, SignalParams, SignalSetup, TrackSignal};
use crate::Error;
use beacon_capture::Frame;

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
    };

    /// Names of the switches, for command lines and tables.
    pub const NAMES: [&'static str; 7] = [
        "adaptive-threshold",
        "background-window",
        "soft-bits",
        "clock-recovery",
        "track-end-guard",
        "likelihood-id",
        "predictive-tracker",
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

/// Tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackParams {
    /// Largest centroid distance for an association, pixels. Default 20: a beacon 10 m to
    /// the side at 15 m moves about 6 px a frame at 8.3 m/s, and vibration adds a few; 20 px
    /// covers that with margin while staying far below the spacing of distinct beacons.
    pub max_distance: f64,
    /// A track is dropped after more than this many frames without a match (paper: 30).
    pub max_missed: u32,
    /// Predictive tracker: gate radius around the prediction, pixels (grows with misses).
    pub gate_px: f64,
    /// Predictive tracker: largest ratio of blob pixel counts between track and detection.
    pub size_ratio: f64,
    /// Predictive tracker: detections a track needs before it is reported.
    pub confirm_hits: u32,
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            max_distance: 20.0,
            max_missed: 30,
            gate_px: 6.0,
            size_ratio: 4.0,
            confirm_hits: 5,
        }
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
    /// Tracking.
    pub track: TrackParams,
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
            track: TrackParams::default(),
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
    /// `(t_ns, x, y)` per detection.
    pub path: Vec<(u64, f64, f64)>,
    /// Bits, recognitions and identification of the track.
    pub signal: TrackSignal,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    mean_pixels: f64,
    missed: u32,
    confirmed: bool,
}

impl std::fmt::Debug for Track {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Track")
            .field("number", &self.number)
            .field("detections", &self.path.len())
            .field("bits", &String::from_utf8_lossy(self.signal.bits()))
            .finish()
    }
}

impl Track {
    /// Current position estimate (last centroid).
    pub fn position(&self) -> (f64, f64) {
        (self.x, self.y)
    }

    /// Frames since the last detection.
    pub fn missed(&self) -> u32 {
        self.missed
    }
}

/// What happened in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FrameStats {
    /// Frame time.
    pub t_ns: u64,
    /// Detections in the frame.
    pub detections: usize,
    /// Tracks alive after the frame.
    pub active_tracks: usize,
}

/// The frame-by-frame decoder.
pub struct Decoder {
    cfg: DecoderConfig,
    signal: Arc<SignalSetup>,
    detector: Detector,
    active: Vec<Track>,
    closed: Vec<Track>,
    /// Tracks of tentative detections that died, kept for reuse so that the noise and glint
    /// blobs that start tracks every frame allocate nothing in steady state.
    spare: Vec<Track>,
    allocated_tracks: u64,
    next_number: u64,
    frames: u64,
    detections: u64,
    pairs: Vec<(f64, usize, usize)>,
    track_used: Vec<bool>,
    det_track: Vec<Option<u64>>,
    last_t: Option<u64>,
}

impl std::fmt::Debug for Decoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Decoder")
            .field("mode", &self.cfg.mode_name())
            .field("frames", &self.frames)
            .field("active", &self.active.len())
            .finish()
    }
}

const PATH_RESERVE: usize = 2048;

impl Decoder {
    /// A decoder for the known identifiers `ids` (may be empty: nothing is identified).
    pub fn new(cfg: DecoderConfig, ids: &[Id]) -> Result<Decoder, Error> {
        let signal = SignalSetup::new(cfg.signal_params(), ids)?;
        let positive = |v: f64| v > 0.0;
        if !positive(cfg.track.max_distance) || !positive(cfg.track.gate_px) {
            return Err(Error::Config {
                reason: "tracking distances must be positive".into(),
            });
        }
        if cfg.box_area.0 > cfg.box_area.1 {
            return Err(Error::Config {
                reason: format!(
                    "box area range {}..{} is empty",
                    cfg.box_area.0, cfg.box_area.1
                ),
            });
        }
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
            closed: Vec::with_capacity(4096),
            spare: Vec::new(),
            allocated_tracks: 0,
            next_number: 0,
            frames: 0,
            detections: 0,
            pairs: Vec::with_capacity(256),
            track_used: Vec::with_capacity(64),
            det_track: Vec::with_capacity(256),
            last_t: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &DecoderConfig {
        &self.cfg
    }

    /// The known identifiers.
    pub fn ids(&self) -> &[Id] {
        self.signal.ids()
    }

    /// The detector (last frame's detections, rejections, background).
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// Tracks alive now.
    pub fn active_tracks(&self) -> &[Track] {
        &self.active
    }

    /// Tracks already closed.
    pub fn closed_tracks(&self) -> &[Track] {
        &self.closed
    }

    /// For each detection of the last frame, the number of the track it went to (`None` for
    /// detections that only started a tentative track).
    pub fn detection_tracks(&self) -> &[Option<u64>] {
        &self.det_track
    }

    /// Tracks whose buffers were allocated (rather than reused from a dead tentative track):
    /// the only allocations of `process` once the decoder has warmed up.
    pub fn allocated_tracks(&self) -> u64 {
        self.allocated_tracks
    }

    /// Frames processed.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Processes one frame.
    pub fn process(&mut self, frame: &Frame<'_>) -> FrameStats {
        let t = frame.t_ns;
        let dt = self
            .last_t
            .map_or(0.01, |l| (t.saturating_sub(l)) as f64 * 1e-9)
            .max(1e-4);
        self.last_t = Some(t);
        self.frames += 1;
        self.detector.detect(frame);
        let dets = self.detector.detections();
        self.detections += dets.len() as u64;
        let sw = self.cfg.switches;
        let tp = self.cfg.track;

        // Greedy association from the smallest distance up.
        self.pairs.clear();
        for (ti, tr) in self.active.iter().enumerate() {
            let (px, py, gate) = if sw.predictive_tracker {
                let steps = f64::from(tr.missed + 1);
                let px = tr.x + tr.vx * dt * steps;
                let py = tr.y + tr.vy * dt * steps;
                let speed = (tr.vx * tr.vx + tr.vy * tr.vy).sqrt() * dt;
                (
                    px,
                    py,
                    tp.gate_px + 0.5 * speed + 2.0 * f64::from(tr.missed),
                )
            } else {
                (tr.x, tr.y, tp.max_distance)
            };
            for (di, d) in dets.iter().enumerate() {
                let dd = ((d.x - px).powi(2) + (d.y - py).powi(2)).sqrt();
                if dd > gate {
                    continue;
                }
                if sw.predictive_tracker && tr.mean_pixels > 4.0 {
                    let r = f64::from(d.blob.pixels) / tr.mean_pixels;
                    if r > tp.size_ratio || r < 1.0 / tp.size_ratio {
                        continue;
                    }
                }
                self.pairs.push((dd, ti, di));
            }
        }
        self.pairs
            .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        self.track_used.clear();
        self.track_used.resize(self.active.len(), false);
        self.det_track.clear();
        self.det_track.resize(dets.len(), None);
        for &(_, ti, di) in &self.pairs {
            if self.track_used[ti] || self.det_track[di].is_some() {
                continue;
            }
            self.track_used[ti] = true;
            self.det_track[di] = Some(self.active[ti].number);
        }
        // Update matched tracks.
        let dets: &[Detection] = self.detector.detections();
        for (di, num) in self.det_track.iter().enumerate() {
            let Some(num) = num else { continue };
            if let Some(tr) = self.active.iter_mut().find(|t| t.number == *num) {
                update_track(tr, t, dt, &dets[di], &self.cfg);
            }
        }
        // Age unmatched tracks, close the stale ones.
        let mut i = 0;
        while i < self.active.len() {
            if !self.track_used[i] {
                let tr = &mut self.active[i];
                tr.missed += 1;
                let tentative_dead = sw.predictive_tracker && !tr.confirmed && tr.missed >= 2;
                if tr.missed > tp.max_missed || tentative_dead {
                    self.track_used.remove(i);
                    let mut tr = self.active.remove(i);
                    if tr.confirmed || !sw.predictive_tracker {
                        tr.signal.finish();
                        self.closed.push(tr);
                    } else {
                        self.spare.push(tr);
                    }
                    continue;
                }
            }
            i += 1;
        }
        // New tracks for unmatched detections.
        for (di, d) in dets.iter().enumerate() {
            if self.det_track[di].is_some() {
                continue;
            }
            let mut tr = match self.spare.pop() {
                Some(mut old) => {
                    reuse_track(&mut old, self.next_number, t, d, &self.cfg);
                    old
                }
                None => {
                    self.allocated_tracks += 1;
                    new_track(self.next_number, t, d, &self.cfg, &self.signal)
                }
            };
            self.next_number += 1;
            update_track(&mut tr, t, dt, d, &self.cfg);
            if tr.confirmed {
                self.det_track[di] = Some(tr.number);
            }
            self.active.push(tr);
        }
        FrameStats {
            t_ns: t,
            detections: dets.len(),
            active_tracks: self.active.len(),
        }
    }

    /// The report so far (active tracks included, decoded up to now).
    pub fn report(&self, capture: &str) -> Report {
        let mut tracks: Vec<TrackReport> =
            Vec::with_capacity(self.closed.len() + self.active.len());
        for tr in &self.closed {
            tracks.push(track_report(tr, &tr.signal));
        }
        for tr in self
            .active
            .iter()
            .filter(|t| t.confirmed || !self.cfg.switches.predictive_tracker)
        {
            let mut signal = tr.signal.clone();
            signal.finish();
            tracks.push(track_report(tr, &signal));
        }
        tracks.sort_by_key(|t| t.track);
        Report {
            capture: capture.to_string(),
            mode: self.cfg.mode_name().to_string(),
            frames: self.frames,
            detections: self.detections,
            tracks,
            ids: self.ids().iter().map(|i| i.to_string()).collect(),
            decision_latency_ns: self.signal.decision_latency_ns(),
        }
    }
}

fn new_track(
    number: u64,
    t: u64,
    d: &Detection,
    cfg: &DecoderConfig,
    signal: &Arc<SignalSetup>,
) -> Track {
    Track {
        number,
        first_t_ns: t,
        last_t_ns: t,
        path: Vec::with_capacity(PATH_RESERVE),
        signal: TrackSignal::new(signal),
        x: d.x,
        y: d.y,
        vx: 0.0,
        vy: 0.0,
        mean_pixels: f64::from(d.blob.pixels),
        missed: 0,
        confirmed: !cfg.switches.predictive_tracker,
    }
}

/// Resets a dead tentative track for a new detection, keeping every buffer.
fn reuse_track(tr: &mut Track, number: u64, t: u64, d: &Detection, cfg: &DecoderConfig) {
    tr.number = number;
    tr.first_t_ns = t;
    tr.last_t_ns = t;
    tr.path.clear();
    tr.signal.reset();
    tr.x = d.x;
    tr.y = d.y;
    tr.vx = 0.0;
    tr.vy = 0.0;
    tr.mean_pixels = f64::from(d.blob.pixels);
    tr.missed = 0;
    tr.confirmed = !cfg.switches.predictive_tracker;
}

fn update_track(tr: &mut Track, t: u64, dt: f64, d: &Detection, cfg: &DecoderConfig) {
    if cfg.switches.predictive_tracker && !tr.path.is_empty() {
        let steps = f64::from(tr.missed + 1);
        let (px, py) = (tr.x + tr.vx * dt * steps, tr.y + tr.vy * dt * steps);
        let (rx, ry) = (d.x - px, d.y - py);
        let span = dt * steps;
        tr.vx += 0.4 * rx / span;
        tr.vy += 0.4 * ry / span;
    }
    tr.x = d.x;
    tr.y = d.y;
    tr.missed = 0;
    tr.last_t_ns = t;
    tr.mean_pixels = 0.8 * tr.mean_pixels + 0.2 * f64::from(d.blob.pixels);
    tr.path.push((t, d.x, d.y));
    if !tr.confirmed && tr.path.len() as u32 >= cfg.track.confirm_hits {
        tr.confirmed = true;
    }
    tr.signal.push(t, BitEstimate::from(d));
}

fn track_report(tr: &Track, signal: &TrackSignal) -> TrackReport {
    let mut report = TrackReport {
        track: tr.number,
        first_t_ns: tr.first_t_ns,
        last_t_ns: tr.last_t_ns,
        detections: tr.path.len() as u64,
        path: tr
            .path
            .iter()
            .map(|&(t, x, y)| (t, round2(x), round2(y)))
            .collect(),
        ..TrackReport::default()
    };
    signal.fill_report(&mut report);
    report
}

fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}
