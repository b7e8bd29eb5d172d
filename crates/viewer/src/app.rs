//! The viewer's drawing code: frame view with overlays, timeline, track panel and the decoder
//! parameters, all drawn from the [`crate::model`] structs.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use beacon_capture::OpenOptions;
use beacon_core::Id;
use beacon_eval::metrics::error_bits;
use egui::{
    Align2, Color32, FontId, Pos2, Rect, Sense, Stroke, TextureHandle, TextureOptions, Ui, Vec2,
};
use egui_plot::{HLine, Line, MarkerShape, Plot, PlotPoints, Points, VLine};
use host_decoder::DecoderConfig;

use crate::error_chain;
use crate::model::{
    load_report, rotation_of, CaptureInfo, FrameResult, OwnedFrame, Timeline, TrackModel,
};
use crate::session::{BackgroundDecode, FrameLoader, Waker};

/// What to open and how to start.
#[derive(Debug, Clone, Default)]
pub struct ViewerOptions {
    /// The capture (MCAP file or frame folder).
    pub capture: PathBuf,
    /// A decode report whose tracks to show.
    pub report: Option<PathBuf>,
    /// How to open the capture.
    pub open: OpenOptions,
    /// Known identifiers (default: the report's, else the ground truth's, else the paper's;
    /// the viewer's command line passes `decode`'s: [`host_decoder::args::DecoderArgs::ids_for`]).
    pub ids: Option<Vec<Id>>,
    /// The decoder configuration to start with (`decode`'s options).
    pub decoder: DecoderConfig,
    /// Frame to show first.
    pub frame: usize,
    /// Track to select first.
    pub track: Option<u64>,
    /// List only tracks with a recognition.
    pub recognised_only: bool,
    /// Initial view: zoom (screen points per pixel) and the image point at the view's centre
    /// (default: the whole frame).
    pub view: Option<(f32, Option<[f64; 2]>)>,
}

/// Which overlays are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layers {
    /// Boxes of every proposal (accepted or not).
    pub proposals: bool,
    /// Rejected proposals with their reason.
    pub rejected: bool,
    /// Accepted detections with their orientation.
    pub detections: bool,
    /// Tracks with trails and their decoded id.
    pub tracks: bool,
    /// The simulator's ground truth.
    pub truth: bool,
}

impl Default for Layers {
    fn default() -> Self {
        Layers {
            proposals: true,
            rejected: true,
            detections: true,
            tracks: true,
            truth: true,
        }
    }
}

/// How the (nearly black) frames are mapped to the screen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Contrast {
    /// Value shown black (or the bottom of the colour map).
    pub low: u8,
    /// Value shown white (or the top of the colour map).
    pub high: u8,
    /// False colours instead of grey.
    pub false_colour: bool,
    /// Square-root stretch (lifts faint halos next to saturated lamps).
    pub sqrt: bool,
}

impl Default for Contrast {
    fn default() -> Self {
        Contrast {
            low: 0,
            high: 32,
            false_colour: false,
            sqrt: true,
        }
    }
}

impl Contrast {
    /// The colour of pixel value `v`.
    pub fn map(&self, v: u8) -> Color32 {
        let span = f32::from(self.high.saturating_sub(self.low)).max(1.0);
        let t = ((f32::from(v) - f32::from(self.low)) / span).clamp(0.0, 1.0);
        let t = if self.sqrt { t.sqrt() } else { t };
        if self.false_colour {
            false_colour(t)
        } else {
            let g = (t * 255.0).round() as u8;
            Color32::from_gray(g)
        }
    }
}

/// A black-purple-orange-yellow-white map (like "inferno"), `t` in `[0, 1]`.
fn false_colour(t: f32) -> Color32 {
    const STOPS: [(f32, [f32; 3]); 6] = [
        (0.0, [0.0, 0.0, 4.0]),
        (0.2, [40.0, 11.0, 84.0]),
        (0.4, [120.0, 28.0, 109.0]),
        (0.6, [196.0, 58.0, 79.0]),
        (0.8, [246.0, 129.0, 21.0]),
        (1.0, [252.0, 255.0, 164.0]),
    ];
    let i = STOPS
        .iter()
        .position(|s| s.0 >= t)
        .unwrap_or(STOPS.len() - 1)
        .max(1);
    let (a, b) = (STOPS[i - 1], STOPS[i]);
    let f = ((t - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
    let c = |k: usize| (a.1[k] + (b.1[k] - a.1[k]) * f).round() as u8;
    Color32::from_rgb(c(0), c(1), c(2))
}

/// Playback speeds offered (fractions of real time).
const SPEEDS: [f64; 5] = [1.0, 0.5, 0.25, 0.1, 0.02];
/// Tracks with fewer detections are not listed (glints; tentative tracks need 5).
const MIN_TRACK_DETECTIONS: usize = 5;
/// Trail length drawn behind a track, ns.
const TRAIL_NS: u64 = 2_000_000_000;
/// Zoom limits (screen points per pixel).
const MIN_ZOOM: f32 = 0.02;
const MAX_ZOOM: f32 = 64.0;
/// Below this many blobs in a frame their labels are drawn at any zoom.
const FEW_LABELS: usize = 8;
/// Association radius between tracks and ground truth, pixels.
const TRUTH_RADIUS_PX: f64 = 6.0;

const PROPOSAL_COLOUR: Color32 = Color32::from_rgb(90, 140, 255);
const REJECTED_COLOUR: Color32 = Color32::from_rgb(255, 80, 80);
const DETECTION_COLOUR: Color32 = Color32::from_rgb(80, 255, 120);
const TRACK_COLOUR: Color32 = Color32::from_rgb(0, 220, 255);
const SELECTED_COLOUR: Color32 = Color32::from_rgb(255, 0, 255);
const TRUTH_COLOUR: Color32 = Color32::from_rgb(255, 220, 0);

struct Texture {
    handle: TextureHandle,
    index: usize,
    contrast: Contrast,
}

struct Playback {
    /// UI time (s) and frame time (ns) when playback started or the speed changed.
    start: (f64, u64),
}

struct Loaded {
    info: CaptureInfo,
    ids: Vec<Id>,
    loader: FrameLoader,
    session: BackgroundDecode,
    /// The decoder parameters as edited (a change restarts the session).
    edit: DecoderConfig,
    report_tracks: Option<BTreeMap<u64, TrackModel>>,
    has_report: bool,
    report_error: Option<String>,
    show_report: bool,
    frame: usize,
    shown: Option<Arc<OwnedFrame>>,
    playing: Option<Playback>,
    speed: f64,
    zoom: f32,
    offset: Vec2,
    fit: bool,
    /// Time of the first frame.
    t0_ns: u64,
    /// Screen position of image point (0, 0) in the last drawn frame view.
    view_origin: Option<Pos2>,
    initial_view: Option<(f32, Option<[f64; 2]>)>,
    contrast: Contrast,
    auto_contrast: bool,
    auto_for: Option<usize>,
    recognised_only: bool,
    layers: Layers,
    selected: Option<u64>,
    texture: Option<Texture>,
    hover: Option<(i64, i64, Option<u8>)>,
}

/// The viewer: a capture with its decoded timeline, or the error that kept it from opening.
pub struct ViewerApp {
    state: Result<Box<Loaded>, String>,
    wake: Option<Waker>,
}

impl std::fmt::Debug for ViewerApp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ViewerApp")
            .field("error", &self.error())
            .finish()
    }
}

impl ViewerApp {
    /// Opens the capture (and report) of `opts`; an error is kept and shown in the window.
    /// `wake` is called from worker threads when new data arrive (a repaint request).
    pub fn open(opts: &ViewerOptions, wake: Option<Waker>) -> ViewerApp {
        let state = open_loaded(opts, wake.clone()).map(Box::new);
        ViewerApp { state, wake }
    }

    /// The error that kept the capture from opening.
    pub fn error(&self) -> Option<&str> {
        self.state.as_ref().err().map(String::as_str)
    }

    /// The frame shown.
    pub fn frame(&self) -> Option<usize> {
        self.state.as_ref().ok().map(|l| l.frame)
    }

    /// Shows frame `index` (clamped to the capture).
    pub fn set_frame(&mut self, index: usize) {
        if let Ok(l) = &mut self.state {
            l.frame = index.min(l.info.frame_count - 1);
            l.playing = None;
        }
    }

    /// The selected track.
    pub fn selected_track(&self) -> Option<u64> {
        self.state.as_ref().ok().and_then(|l| l.selected)
    }

    /// Selects a track (`None`: none).
    pub fn select_track(&mut self, track: Option<u64>) {
        if let Ok(l) = &mut self.state {
            l.selected = track;
        }
    }

    /// Where image point `(x, y)` (pixel centres at integers) was drawn in the last frame view.
    pub fn screen_pos_of(&self, x: f64, y: f64) -> Option<Pos2> {
        let l = self.state.as_ref().ok()?;
        let origin = l.view_origin?;
        Some(origin + Vec2::new(x as f32 + 0.5, y as f32 + 0.5) * l.zoom)
    }

    /// Whether playback runs.
    pub fn is_playing(&self) -> bool {
        self.state.as_ref().is_ok_and(|l| l.playing.is_some())
    }

    /// The decoder parameters as edited (changing them restarts decoding at the next repaint).
    pub fn params_mut(&mut self) -> Option<&mut DecoderConfig> {
        self.state.as_mut().ok().map(|l| &mut l.edit)
    }

    /// The session decoding now.
    pub fn session(&self) -> Option<&BackgroundDecode> {
        self.state.as_ref().ok().map(|l| &l.session)
    }

    /// The capture.
    pub fn capture(&self) -> Option<&CaptureInfo> {
        self.state.as_ref().ok().map(|l| &l.info)
    }

    /// The overlays drawn.
    pub fn layers_mut(&mut self) -> Option<&mut Layers> {
        self.state.as_mut().ok().map(|l| &mut l.layers)
    }

    /// Restarts decoding if the edited parameters differ from the running ones.
    pub fn apply_params(&mut self) {
        if let Ok(l) = &mut self.state {
            l.apply_params(self.wake.clone());
        }
    }

    /// Waits (at most `timeout`) until the shown frame is decoded and its pixels are loaded,
    /// for offscreen rendering and tests; returns what was not ready.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<(), String> {
        let Ok(l) = &mut self.state else {
            return Ok(());
        };
        l.apply_params(self.wake.clone());
        // The ground truth's thread always ends (with the truth or its error).
        l.info.wait_truth();
        if !l.session.wait_for(l.frame + 1, timeout) {
            return Err(format!(
                "frame {} was not decoded within {timeout:?}",
                l.frame
            ));
        }
        let kept = {
            let mut tl = l.session.timeline();
            tl.focus = l.frame;
            tl.frame(l.frame).is_some()
        };
        if !kept {
            l.session.seek_blocking(l.frame, timeout)?;
        }
        let f = l.loader.get_blocking(l.frame, timeout)?;
        l.shown = Some(f);
        Ok(())
    }

    /// Draws the whole viewer into `ui`.
    pub fn ui(&mut self, ui: &mut Ui) {
        match &mut self.state {
            Err(e) => {
                egui::CentralPanel::default().show(ui, |ui| {
                    ui.heading("Cannot open the capture");
                    ui.colored_label(Color32::from_rgb(255, 90, 90), e.as_str());
                });
            }
            Ok(l) => l.ui(ui, self.wake.clone()),
        }
    }
}

impl eframe::App for ViewerApp {
    fn ui(&mut self, ui: &mut Ui, _frame: &mut eframe::Frame) {
        ViewerApp::ui(self, ui);
    }
}

/// A track's identification as of `now`: `id NN%`, with `?` while not yet recognised.
fn id_text(t: &TrackModel, now: u64) -> String {
    let recognised = t.recognitions.first().is_some_and(|&r| r <= now);
    match t.beacon_at(now) {
        Some((id, c)) if recognised => format!("{id} {:.0}%", c * 100.0),
        Some((id, c)) => format!("{id}? {:.0}%", c * 100.0),
        None => "no id".to_string(),
    }
}

/// The identifiers to decode with when none are given: the report's, else the ground truth's,
/// else the paper's.
pub fn default_ids(info: &CaptureInfo, report_ids: Vec<String>) -> Vec<Id> {
    let truth = info.truth_ids();
    let from: Vec<String> = if !report_ids.is_empty() {
        report_ids
    } else if !truth.is_empty() {
        truth
    } else {
        beacon_core::PAPER_IDS
            .iter()
            .map(|s| s.to_string())
            .collect()
    };
    from.iter()
        .filter_map(|s| Id::parse_len(s, beacon_core::DEFAULT_BITS).ok())
        .collect()
}

fn open_loaded(opts: &ViewerOptions, wake: Option<Waker>) -> Result<Loaded, String> {
    let info = CaptureInfo::open(&opts.capture, &opts.open).map_err(|e| error_chain(&e))?;
    let (report_tracks, report_error, report_ids) = match &opts.report {
        None => (None, None, Vec::new()),
        Some(p) => match load_report(p) {
            Ok(r) => {
                let tracks = r
                    .tracks
                    .iter()
                    .map(|t| (t.track, TrackModel::from_report(t)))
                    .collect();
                (Some(tracks), None, r.ids.clone())
            }
            Err(e) => (None, Some(error_chain(&e)), Vec::new()),
        },
    };
    let ids = match &opts.ids {
        Some(ids) => ids.clone(),
        None => default_ids(&info, report_ids),
    };
    let cfg = opts.decoder.clone();
    let session = BackgroundDecode::start(&info, cfg.clone(), ids.clone(), wake.clone());
    let loader = FrameLoader::new(&info, wake);
    let show_report = report_tracks.is_some();
    Ok(Loaded {
        frame: opts.frame.min(info.frame_count - 1),
        info,
        ids,
        loader,
        session,
        edit: cfg,
        has_report: report_tracks.is_some(),
        report_tracks,
        report_error,
        show_report,
        shown: None,
        playing: None,
        speed: 1.0,
        zoom: 1.0,
        offset: Vec2::ZERO,
        fit: true,
        t0_ns: 0,
        view_origin: None,
        initial_view: opts.view,
        contrast: Contrast::default(),
        auto_contrast: true,
        auto_for: None,
        recognised_only: opts.recognised_only,
        layers: Layers::default(),
        selected: opts.track,
        texture: None,
        hover: None,
    })
}

impl Loaded {
    fn apply_params(&mut self, wake: Option<Waker>) {
        if &self.edit != self.session.config() {
            self.session =
                BackgroundDecode::start(&self.info, self.edit.clone(), self.ids.clone(), wake);
        }
    }

    fn ui(&mut self, ui: &mut Ui, wake: Option<Waker>) {
        self.apply_params(wake);
        self.keyboard(ui);
        self.advance_playback(ui);
        if let Some(f) = self.loader.request(self.frame) {
            self.shown = Some(f);
        }
        // The guard is held while drawing: the tracks are drawn from the timeline in place.
        let handle = self.session.handle();
        let mut tl_guard = handle.lock();
        tl_guard.focus = self.frame;
        let tl: &Timeline = &tl_guard;
        let frame_result = tl.frame(self.frame).cloned();
        // A decoded frame whose full result is no longer kept: decode it again from the
        // nearest checkpoint (the seeker puts it into the timeline and wakes us).
        let seeking = frame_result.is_none() && self.frame < tl.decoded();
        if seeking {
            self.session.seek(self.frame);
        }
        let report_tracks = self.report_tracks.take();
        let tracks: BTreeMap<u64, &TrackModel> = match (&report_tracks, self.show_report) {
            (Some(r), true) => r.iter().map(|(&n, t)| (n, t)).collect(),
            _ => tl.tracks_at(self.frame, MIN_TRACK_DETECTIONS),
        };
        if let Some(f) = tl.frames.first() {
            self.t0_ns = f.t_ns;
        }
        let decoded = tl.decoded();
        let done = tl.done;
        let decode_error = tl.error.clone();
        let next_recognition = self.next_recognition(tl, &tracks);

        let now_t = frame_result
            .as_ref()
            .map(|f| f.t_ns)
            .or(self.shown.as_ref().map(|f| f.t_ns));
        egui::Panel::top("toolbar").show(ui, |ui| {
            self.toolbar(ui, now_t, next_recognition);
        });
        egui::Panel::bottom("timeline").show(ui, |ui| {
            self.timeline_bar(ui, decoded, done, decode_error.as_deref());
        });
        // Scroll areas keep the panels' width: shrunk to their content, wrapped labels would
        // make the panels narrower every frame.
        egui::Panel::left("parameters")
            .default_size(250.0)
            .min_size(200.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical()
                    .auto_shrink([false, false])
                    .show(ui, |ui| self.parameters(ui));
            });
        egui::Panel::right("tracks")
            .default_size(380.0)
            .min_size(280.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical()
                    .auto_shrink([false, false])
                    .show(ui, |ui| self.track_panel(ui, &tracks, now_t));
            });
        egui::CentralPanel::default().show(ui, |ui| {
            self.frame_view(ui, frame_result.as_ref(), seeking, &tracks, now_t);
        });
        drop(tracks);
        drop(tl_guard);
        self.report_tracks = report_tracks;
        if self.playing.is_some() {
            ui.ctx().request_repaint_after(Duration::from_millis(10));
        } else if !done {
            // Progress only: the decoder's wakes (every 100 ms) are enough; this is the fallback.
            ui.ctx().request_repaint_after(Duration::from_millis(100));
        }
    }

    /// Seconds since the first frame (recorded captures carry epoch times).
    fn seconds(&self, t_ns: u64) -> f64 {
        t_ns.saturating_sub(self.t0_ns) as f64 * 1e-9
    }

    fn next_recognition(
        &self,
        tl: &Timeline,
        tracks: &BTreeMap<u64, &TrackModel>,
    ) -> Option<usize> {
        let now = tl.frames.get(self.frame)?.t_ns;
        let candidates = tracks
            .values()
            .filter(|t| self.selected.is_none_or(|s| s == t.number));
        let next_t = candidates
            .flat_map(|t| t.recognitions.iter().copied())
            .filter(|&t| t > now)
            .min()?;
        let i = tl.frames.partition_point(|f| f.t_ns < next_t);
        (i < tl.frames.len()).then_some(i)
    }

    fn keyboard(&mut self, ui: &Ui) {
        let (left, right, space) = ui.input(|i| {
            (
                i.key_pressed(egui::Key::ArrowLeft),
                i.key_pressed(egui::Key::ArrowRight),
                i.key_pressed(egui::Key::Space),
            )
        });
        if ui.ctx().memory(|m| m.focused().is_some()) {
            return;
        }
        if left {
            self.step(-1);
        }
        if right {
            self.step(1);
        }
        if space {
            self.toggle_play(ui, None);
        }
    }

    fn step(&mut self, by: i64) {
        self.playing = None;
        let n = self.info.frame_count as i64;
        self.frame = (self.frame as i64 + by).clamp(0, n - 1) as usize;
    }

    /// Starts or stops playback; `now_t` is the shown frame's time (without it the timeline is
    /// locked, so the caller must not hold it).
    fn toggle_play(&mut self, ui: &Ui, now_t: Option<u64>) {
        if self.playing.is_some() {
            self.playing = None;
        } else {
            let t = now_t.or_else(|| self.frame_time(self.frame)).unwrap_or(0);
            self.playing = Some(Playback {
                start: (ui.input(|i| i.time), t),
            });
        }
    }

    fn frame_time(&self, index: usize) -> Option<u64> {
        self.session.timeline().frames.get(index).map(|f| f.t_ns)
    }

    fn advance_playback(&mut self, ui: &Ui) {
        let Some(p) = &self.playing else { return };
        let now = ui.input(|i| i.time);
        let target = p.start.1 + ((now - p.start.0).max(0.0) * self.speed * 1e9) as u64;
        let tl = self.session.timeline();
        // Only decoded frames have known times; playback waits for the decoder.
        let mut i = self.frame;
        while i + 1 < tl.frames.len() && tl.frames[i + 1].t_ns <= target {
            i += 1;
        }
        let at_end = i + 1 >= self.info.frame_count;
        drop(tl);
        self.frame = i;
        if at_end {
            self.playing = None;
        }
    }

    fn toolbar(&mut self, ui: &mut Ui, now_t: Option<u64>, next_recognition: Option<usize>) {
        ui.horizontal(|ui| {
            ui.strong(crate::model::file_name(&self.info.path));
            ui.separator();
            if ui
                .button("Step back")
                .on_hover_text("previous frame (left arrow)")
                .clicked()
            {
                self.step(-1);
            }
            let play = if self.playing.is_some() {
                "Pause"
            } else {
                "Play"
            };
            if ui.button(play).on_hover_text("space").clicked() {
                self.toggle_play(ui, now_t.or(Some(0)));
            }
            if ui
                .button("Step forward")
                .on_hover_text("next frame (right arrow)")
                .clicked()
            {
                self.step(1);
            }
            let before = self.speed;
            egui::ComboBox::from_label("speed")
                .selected_text(format!("{}x", self.speed))
                .show_ui(ui, |ui| {
                    for s in SPEEDS {
                        ui.selectable_value(&mut self.speed, s, format!("{s}x"));
                    }
                });
            if self.speed != before {
                if let Some(p) = &mut self.playing {
                    p.start = (ui.input(|i| i.time), now_t.unwrap_or(0));
                }
            }
            let next = ui.add_enabled(
                next_recognition.is_some(),
                egui::Button::new("Next recognition"),
            );
            if let Some(i) = next_recognition.filter(|_| next.clicked()) {
                self.frame = i;
                self.playing = None;
            }
            ui.separator();
            ui.label(format!("frame {} / {}", self.frame, self.info.frame_count));
            if let Some(t) = now_t {
                ui.label(format!("t = {:.3} s", self.seconds(t)));
            }
        });
    }

    fn timeline_bar(&mut self, ui: &mut Ui, decoded: usize, done: bool, error: Option<&str>) {
        ui.horizontal(|ui| {
            let last = self.info.frame_count - 1;
            let w = (ui.available_width() - 260.0).max(100.0);
            ui.spacing_mut().slider_width = w;
            let r = ui.add(egui::Slider::new(&mut self.frame, 0..=last).text("frame"));
            if r.changed() {
                self.playing = None;
            }
            if done {
                ui.label(format!("decoded {decoded} frames"));
            } else {
                let frac = decoded as f32 / self.info.frame_count.max(1) as f32;
                ui.add(
                    egui::ProgressBar::new(frac)
                        .desired_width(200.0)
                        .text(format!("decoding {decoded} / {}", self.info.frame_count)),
                );
            }
        });
        if let Some(e) = error {
            ui.colored_label(REJECTED_COLOUR, format!("decoding stopped: {e}"));
        }
    }

    fn parameters(&mut self, ui: &mut Ui) {
        ui.heading("Decoder");
        let mode = self.edit.mode_name();
        ui.horizontal(|ui| {
            egui::ComboBox::from_label("mode")
                .selected_text(mode)
                .show_ui(ui, |ui| {
                    if ui.selectable_label(mode == "paper", "paper").clicked() {
                        self.edit = DecoderConfig::paper();
                    }
                    if ui.selectable_label(mode == "robust", "robust").clicked() {
                        self.edit = DecoderConfig::robust();
                    }
                });
        });
        let adaptive = self.edit.switches.adaptive_threshold;
        ui.add_enabled(
            !adaptive,
            egui::Slider::new(&mut self.edit.threshold, 1..=254).text("threshold"),
        )
        .on_disabled_hover_text("adaptive threshold is on");
        ui.horizontal(|ui| {
            let (lo, hi) = &mut self.edit.box_area;
            let l = ui.label("box area from");
            ui.add(egui::DragValue::new(lo).range(1..=100_000))
                .labelled_by(l.id);
            let l = ui.label("to");
            ui.add(egui::DragValue::new(hi).range(1..=100_000))
                .labelled_by(l.id);
        });
        ui.add_enabled(
            !adaptive,
            egui::Slider::new(&mut self.edit.max_shape_distance, 0.0..=2.0).text("shape distance"),
        )
        .on_disabled_hover_text("adaptive mode skips the Hu test");
        ui.add(
            egui::Slider::new(
                &mut self.edit.schmitt.window,
                1..=beacon_core::schmitt::MAX_WINDOW,
            )
            .text("window"),
        );
        ui.add(egui::Slider::new(&mut self.edit.schmitt.k1, -10.0..=32.0).text("k1"));
        ui.add(egui::Slider::new(&mut self.edit.schmitt.k2, -10.0..=32.0).text("k2"));
        ui.collapsing("switches", |ui| {
            let s = &mut self.edit.switches;
            ui.checkbox(&mut s.adaptive_threshold, "adaptive threshold");
            ui.checkbox(&mut s.background_window, "background window");
            ui.checkbox(&mut s.soft_bits, "soft bits");
            ui.checkbox(&mut s.clock_recovery, "clock recovery");
            ui.checkbox(&mut s.track_end_guard, "track end guard");
            ui.checkbox(&mut s.likelihood_id, "likelihood id");
            ui.checkbox(&mut s.predictive_tracker, "predictive tracker");
        });
        if ui.button("Reset to mode defaults").clicked() {
            self.edit = DecoderConfig::with_switches(self.edit.switches);
        }
        ui.label(format!(
            "ids: {}",
            self.ids
                .iter()
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
        if let Some(e) = &self.report_error {
            ui.colored_label(REJECTED_COLOUR, format!("report: {e}"));
        }
        // `report_tracks` is taken out while a frame is drawn; `show_report` starts true with one.
        if self.has_report {
            ui.checkbox(&mut self.show_report, "tracks from the report");
        }
        ui.separator();
        ui.heading("Display");
        if ui
            .checkbox(&mut self.auto_contrast, "auto contrast")
            .changed()
        {
            self.auto_for = None;
        }
        ui.add_enabled(
            !self.auto_contrast,
            egui::Slider::new(&mut self.contrast.low, 0..=255).text("low"),
        );
        ui.add_enabled(
            !self.auto_contrast,
            egui::Slider::new(&mut self.contrast.high, 0..=255).text("high"),
        );
        ui.checkbox(&mut self.contrast.false_colour, "false colour");
        ui.checkbox(&mut self.contrast.sqrt, "square-root stretch");
        if ui.button("Fit frame").clicked() {
            self.fit = true;
        }
        ui.label("overlays");
        ui.checkbox(&mut self.layers.proposals, "proposals");
        ui.checkbox(&mut self.layers.rejected, "rejected");
        ui.checkbox(&mut self.layers.detections, "detections");
        ui.checkbox(&mut self.layers.tracks, "tracks");
        ui.add_enabled(
            self.info.has_truth(),
            egui::Checkbox::new(&mut self.layers.truth, "ground truth"),
        );
        match self.info.truth() {
            Some(t) => {
                if let Some(e) = &t.error {
                    ui.colored_label(REJECTED_COLOUR, format!("ground truth: {e}"));
                }
            }
            None if self.info.has_truth() => {
                ui.label("ground truth: reading it…");
                // Its thread cannot wake the window: look again shortly.
                ui.ctx()
                    .request_repaint_after(std::time::Duration::from_millis(250));
            }
            None => {}
        }
    }

    fn track_panel(
        &mut self,
        ui: &mut Ui,
        tracks: &BTreeMap<u64, &TrackModel>,
        now_t: Option<u64>,
    ) {
        ui.heading("Tracks");
        let now = now_t.unwrap_or(u64::MAX);
        if tracks.is_empty() {
            ui.label("no tracks yet");
        }
        ui.checkbox(&mut self.recognised_only, "recognised tracks only");
        for t in tracks.values() {
            if self.recognised_only && t.recognitions.is_empty() && self.selected != Some(t.number)
            {
                continue;
            }
            let id = id_text(t, now);
            let alive = t.first_t_ns() <= now && now <= t.last_t_ns();
            let text = format!(
                "Track {}  {id}  {} det{}",
                t.number,
                t.path.len(),
                if alive { "  (live)" } else { "" }
            );
            let selected = self.selected == Some(t.number);
            if ui.selectable_label(selected, text).clicked() {
                self.selected = if selected { None } else { Some(t.number) };
            }
        }
        let Some(t) = self.selected.and_then(|s| tracks.get(&s)) else {
            return;
        };
        ui.separator();
        self.track_details(ui, t, now_t);
    }

    fn track_details(&self, ui: &mut Ui, t: &TrackModel, now_t: Option<u64>) {
        ui.heading(format!("Track {}", t.number));
        ui.label(format!(
            "{} detections, t = {:.2} … {:.2} s{}",
            t.path.len(),
            self.seconds(t.first_t_ns()),
            self.seconds(t.last_t_ns()),
            if t.closed { ", closed" } else { "" }
        ));
        match &t.beacon {
            Some((id, c)) => {
                let rot = Id::parse_len(id, beacon_core::DEFAULT_BITS)
                    .ok()
                    .and_then(|i| rotation_of(&t.bits, &i));
                let rot = rot.map_or_else(
                    || "last bits not a rotation".to_string(),
                    |r| format!("rotation {}", r.rotation),
                );
                ui.label(format!("decoded id {id}, confidence {:.2}, {rot}", c));
            }
            None => {
                ui.label("decoded id: none");
            }
        }
        if let Some(p) = t.bit_period_ns {
            ui.label(format!("recovered bit period {:.2} ms", p * 1e-6));
        }
        ui.label(format!("recognitions: {}", t.recognitions.len()));
        let bits = String::from_utf8_lossy(&t.bits);
        let by_now = now_t.map_or(t.bits.len(), |n| t.bit_t_ns.partition_point(|&b| b <= n));
        ui.label(format!(
            "bits ({}, {by_now} up to this frame):",
            t.bits.len()
        ));
        ui.add(egui::Label::new(egui::RichText::new(bits.as_ref()).monospace()).wrap());
        match self.info.true_id_of(t, TRUTH_RADIUS_PX) {
            Some(true_id) => {
                let (ok, err) = error_bits(&bits, &true_id);
                ui.label(format!(
                    "true id {true_id}: {err} error bits of {} (paper metric), {ok} correct",
                    t.bits.len()
                ));
            }
            None if self.info.truth().is_some_and(|t| !t.frames.is_empty()) => {
                ui.label("true id: not on a beacon");
            }
            None => {}
        }
        let sec = |ns: u64| self.seconds(ns);
        let now = now_t.map(sec);
        let group = ui.scope_id().with("track plots");
        let soft = self.session.config().switches.soft_bits;
        let est: PlotPoints<'_> = t
            .path
            .iter()
            .zip(&t.estimates)
            .map(|(p, &e)| [sec(p.0), e])
            .collect();
        ui.label(if soft { "soft estimate" } else { "theta (rad)" });
        Plot::new("estimate plot")
            .height(110.0)
            .link_axis(group, [true, false])
            .show(ui, |p| {
                p.line(
                    Line::new(if soft { "soft estimate" } else { "theta" }, est)
                        .color(TRACK_COLOUR),
                );
                p.hline(HLine::new("zero", 0.0).color(Color32::GRAY));
                if let Some(n) = now {
                    p.vline(VLine::new("now", n).color(SELECTED_COLOUR));
                }
            });
        if !t.schmitt.is_empty() {
            let cfg = self.session.config().schmitt;
            ui.label("Schmitt window sum");
            let sums: PlotPoints<'_> = t
                .schmitt
                .iter()
                .map(|s| [sec(s.t_ns), f64::from(s.window_sum)])
                .collect();
            Plot::new("window plot")
                .height(110.0)
                .link_axis(group, [true, false])
                .show(ui, |p| {
                    p.line(Line::new("window sum", sums).color(DETECTION_COLOUR));
                    p.hline(HLine::new("k1", f64::from(cfg.k1)).color(REJECTED_COLOUR));
                    p.hline(HLine::new("k2", f64::from(cfg.k2)).color(PROPOSAL_COLOUR));
                    if let Some(n) = now {
                        p.vline(VLine::new("now", n).color(SELECTED_COLOUR));
                    }
                });
        }
        ui.label("Schmitt state and bits");
        let state: PlotPoints<'_> = t
            .schmitt
            .iter()
            .filter_map(|s| s.state.map(|b| [sec(s.t_ns), if b { 1.0 } else { 0.0 }]))
            .collect();
        let bit_pts: PlotPoints<'_> = t
            .bits
            .iter()
            .zip(&t.bit_t_ns)
            .map(|(&b, &bt)| [sec(bt), if b == b'1' { 1.0 } else { 0.0 }])
            .collect();
        let recog: PlotPoints<'_> = t.recognitions.iter().map(|&r| [sec(r), 0.5]).collect();
        Plot::new("state plot")
            .height(90.0)
            .include_y(-0.2)
            .include_y(1.2)
            .link_axis(group, [true, false])
            .show(ui, |p| {
                p.line(Line::new("state", state).color(TRACK_COLOUR));
                p.points(Points::new("bits", bit_pts).radius(3.0).color(TRUTH_COLOUR));
                p.points(
                    Points::new("recognitions", recog)
                        .shape(MarkerShape::Diamond)
                        .radius(5.0)
                        .color(SELECTED_COLOUR),
                );
                if let Some(n) = now {
                    p.vline(VLine::new("now", n).color(SELECTED_COLOUR));
                }
            });
        egui::CollapsingHeader::new("bit times").show(ui, |ui| {
            egui::Grid::new("bit times grid")
                .striped(true)
                .show(ui, |ui| {
                    for (i, (&b, &bt)) in t.bits.iter().zip(&t.bit_t_ns).enumerate() {
                        ui.label(format!("{i}"));
                        ui.monospace(format!("{}", b as char));
                        ui.label(format!("{:.3} s", sec(bt)));
                        ui.end_row();
                    }
                });
        });
    }

    /// Draws the central frame view: the status line, the frame with its overlays, and the
    /// pan, zoom, hover and track-selection interaction.
    fn frame_view(
        &mut self,
        ui: &mut Ui,
        result: Option<&FrameResult>,
        seeking: bool,
        tracks: &BTreeMap<u64, &TrackModel>,
        now_t: Option<u64>,
    ) {
        self.frame_status_line(ui, result, seeking);
        let rect = ui.available_rect_before_wrap();
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_gray(12));
        let Some(frame) = self.shown.clone() else {
            let msg = self
                .loader
                .error_for(self.frame)
                .unwrap_or_else(|| format!("loading frame {}…", self.frame));
            centred_message(&painter, rect, msg, Color32::LIGHT_GRAY);
            return;
        };
        if frame.width == 0 || frame.height == 0 {
            let msg = format!(
                "frame {} is empty ({}x{})",
                frame.index, frame.width, frame.height
            );
            centred_message(&painter, rect, msg, REJECTED_COLOUR);
            return;
        }
        let size = Vec2::new(frame.width as f32, frame.height as f32);
        self.update_view(ui, rect, &response, &frame);
        self.update_auto_contrast(&frame);
        let tex = self.frame_texture(ui, &frame);
        let origin = rect.min + self.offset;
        self.view_origin = Some(origin);
        let zoom = self.zoom;
        let view = ScreenMap { origin, zoom };
        let img_rect = Rect::from_min_size(origin, size * zoom);
        painter.image(
            tex.id(),
            img_rect,
            Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
            Color32::WHITE,
        );
        if let Some(r) = result.filter(|r| r.index == frame.index) {
            self.draw_blobs(&painter, view, r);
        }
        let now = now_t.unwrap_or(frame.t_ns);
        let click = response
            .clicked()
            .then(|| response.interact_pointer_pos())
            .flatten();
        let click_target = self.draw_tracks(&painter, view, tracks, now, click);
        if let Some((_, n)) = click_target {
            self.selected = Some(n);
        }
        self.draw_truth(&painter, view, &frame);
        self.hover = response.hover_pos().map(|p| {
            let img = (p - origin) / zoom;
            let (x, y) = (img.x.floor() as i64, img.y.floor() as i64);
            (x, y, frame.value(x, y))
        });
    }

    /// The line above the frame: the decoder's numbers for it, the pixel under the pointer,
    /// the zoom and the contrast.
    fn frame_status_line(&self, ui: &mut Ui, result: Option<&FrameResult>, seeking: bool) {
        // The paper's fixed threshold estimates no background.
        let adaptive = self.session.config().switches.adaptive_threshold;
        let info_line = match result {
            Some(r) if adaptive => format!(
                "threshold {} · background {:.1} ± {:.1} DN · {} detections · {} rejected",
                r.threshold,
                r.background.level,
                r.background.sigma,
                r.detections.len(),
                r.rejected.len()
            ),
            Some(r) => format!(
                "threshold {} (fixed) · {} detections · {} rejected",
                r.threshold,
                r.detections.len(),
                r.rejected.len()
            ),
            None if seeking => "decoding the frame again from a checkpoint…".to_string(),
            None => "frame not decoded yet".to_string(),
        };
        ui.horizontal(|ui| {
            ui.label(info_line);
            ui.separator();
            let status = match self.hover {
                Some((x, y, Some(v))) => format!("pixel x {x} y {y}: {v} DN"),
                _ => "pixel: move the pointer over the frame".to_string(),
            };
            ui.label(status);
            ui.separator();
            ui.label(format!(
                "zoom {:.2} · contrast {}…{}",
                self.zoom, self.contrast.low, self.contrast.high
            ));
        });
    }

    /// Applies the initial view, fits the frame when asked, and zooms (about the pointer),
    /// pans and refits from the pointer's input on the view.
    fn update_view(&mut self, ui: &Ui, rect: Rect, response: &egui::Response, frame: &OwnedFrame) {
        let size = Vec2::new(frame.width as f32, frame.height as f32);
        if let Some((zoom, centre)) = self.initial_view.take() {
            let half = [f64::from(frame.width) / 2.0, f64::from(frame.height) / 2.0];
            let [cx, cy] = centre.unwrap_or(half);
            self.zoom = zoom.clamp(MIN_ZOOM, MAX_ZOOM);
            self.offset =
                rect.size() / 2.0 - Vec2::new(cx as f32 + 0.5, cy as f32 + 0.5) * self.zoom;
            self.fit = false;
        }
        if self.fit {
            self.zoom = (rect.width() / size.x)
                .min(rect.height() / size.y)
                .max(MIN_ZOOM);
            self.offset = (rect.size() - size * self.zoom) / 2.0;
            self.fit = false;
        }
        if response.hovered() {
            let (scroll, zoom_delta) = ui.input(|i| (i.smooth_scroll_delta.y, i.zoom_delta()));
            let factor = zoom_delta * (scroll / 200.0).exp();
            if factor != 1.0 {
                if let Some(p) = response.hover_pos() {
                    let new_zoom = (self.zoom * factor).clamp(MIN_ZOOM, MAX_ZOOM);
                    let img = (p - rect.min - self.offset) / self.zoom;
                    self.offset = p - rect.min - img * new_zoom;
                    self.zoom = new_zoom;
                }
            }
        }
        if response.dragged() {
            self.offset += response.drag_delta();
        }
        if response.double_clicked() {
            self.fit = true;
        }
    }

    /// With automatic contrast, stretches the contrast to a new frame's values.
    fn update_auto_contrast(&mut self, frame: &OwnedFrame) {
        if self.auto_contrast && self.auto_for != Some(frame.index) {
            // Median to near the top: the background goes dark grey, faint halos stay visible.
            let lo = frame.percentile(0.5);
            let hi = frame.percentile(0.9995).max(lo.saturating_add(8));
            self.contrast.low = lo;
            self.contrast.high = hi;
            self.auto_for = Some(frame.index);
        }
    }

    /// The frame's texture under the current contrast, uploaded again only when the frame or
    /// the contrast changed.
    fn frame_texture(&mut self, ui: &Ui, frame: &OwnedFrame) -> TextureHandle {
        match &self.texture {
            Some(t) if t.index == frame.index && t.contrast == self.contrast => t.handle.clone(),
            _ => {
                // One colour per pixel value, looked up: the map runs 256 times, not per pixel.
                let lut: Vec<Color32> = (0..=255u8).map(|v| self.contrast.map(v)).collect();
                let img = egui::ColorImage::new(
                    [frame.width as usize, frame.height as usize],
                    frame.pixels.iter().map(|&v| lut[v as usize]).collect(),
                );
                let handle = match self.texture.take() {
                    Some(mut t) => {
                        t.handle.set(img, TextureOptions::NEAREST);
                        t.handle
                    }
                    None => ui.ctx().load_texture("frame", img, TextureOptions::NEAREST),
                };
                self.texture = Some(Texture {
                    handle: handle.clone(),
                    index: frame.index,
                    contrast: self.contrast,
                });
                handle
            }
        }
    }

    /// Draws the decoder's blobs of this frame, by layer: every proposal's box, the rejected
    /// ones with their reason, the detections with their orientation.
    fn draw_blobs(&self, painter: &egui::Painter, view: ScreenMap, r: &FrameResult) {
        let font = FontId::monospace(12.0);
        // Per-blob text only where it fits: zoomed in, or few blobs.
        let detail = view.zoom >= 2.0;
        if self.layers.proposals {
            for b in r
                .detections
                .iter()
                .map(|d| &d.bbox)
                .chain(r.rejected.iter().map(|x| &x.bbox))
            {
                painter.rect_stroke(
                    view.box_rect(b),
                    0.0,
                    Stroke::new(1.0, PROPOSAL_COLOUR),
                    egui::StrokeKind::Outside,
                );
            }
        }
        if self.layers.rejected {
            for x in &r.rejected {
                let br = view.box_rect(&x.bbox);
                painter.rect_stroke(
                    br,
                    0.0,
                    Stroke::new(1.0, REJECTED_COLOUR),
                    egui::StrokeKind::Outside,
                );
                if detail || r.rejected.len() < FEW_LABELS {
                    painter.text(
                        br.left_bottom(),
                        Align2::LEFT_TOP,
                        x.reason.to_string(),
                        font.clone(),
                        REJECTED_COLOUR,
                    );
                }
            }
        }
        if self.layers.detections {
            for d in &r.detections {
                let c = view.centre(d.x, d.y);
                let br = view.box_rect(&d.bbox);
                painter.rect_stroke(
                    br,
                    0.0,
                    Stroke::new(1.5, DETECTION_COLOUR),
                    egui::StrokeKind::Outside,
                );
                // Orientation: theta is measured in image axes (y down).
                let len = (br.width().max(br.height()) * 0.8).max(12.0);
                let dir = Vec2::new(d.theta.cos() as f32, d.theta.sin() as f32) * len;
                painter.line_segment([c - dir, c + dir], Stroke::new(1.5, DETECTION_COLOUR));
                let bit = if d.theta > 0.0 { '1' } else { '0' };
                if !(detail || r.detections.len() < FEW_LABELS) {
                    continue;
                }
                painter.text(
                    br.right_top() + Vec2::new(3.0, 0.0),
                    Align2::LEFT_TOP,
                    // The paper's detector has no noise estimate: no SNR to show.
                    if d.snr.is_finite() {
                        format!("bit {bit} theta {:+.2} snr {:.0}", d.theta, d.snr)
                    } else {
                        format!("bit {bit} theta {:+.2}", d.theta)
                    },
                    font.clone(),
                    DETECTION_COLOUR,
                );
            }
        }
    }

    /// Draws the tracks' trails up to `now`, with a marker and label on those seen now;
    /// returns the distance and number of the marker nearest a `click`, if one is near.
    fn draw_tracks(
        &self,
        painter: &egui::Painter,
        view: ScreenMap,
        tracks: &BTreeMap<u64, &TrackModel>,
        now: u64,
        click: Option<Pos2>,
    ) -> Option<(f32, u64)> {
        let mut click_target: Option<(f32, u64)> = None;
        if !self.layers.tracks {
            return click_target;
        }
        let font = FontId::monospace(12.0);
        for t in tracks.values() {
            let from = t.path.partition_point(|p| p.0 + TRAIL_NS < now);
            let to = t.path.partition_point(|p| p.0 <= now);
            if from >= to {
                continue;
            }
            let selected = self.selected == Some(t.number);
            if self.recognised_only && t.recognitions.is_empty() && !selected {
                continue;
            }
            let colour = if selected {
                SELECTED_COLOUR
            } else {
                TRACK_COLOUR
            };
            let pts: Vec<Pos2> = t.path[from..to]
                .iter()
                .map(|p| view.centre(p.1, p.2))
                .collect();
            painter.add(egui::Shape::line(
                pts.clone(),
                Stroke::new(if selected { 2.0 } else { 1.0 }, colour),
            ));
            let last = t.path[to - 1];
            // Only tracks seen in this frame get a marker and a label.
            if last.0 != now {
                continue;
            }
            let c = view.centre(last.1, last.2);
            painter.circle_stroke(c, 8.0, Stroke::new(1.5, colour));
            let recognised = t.recognitions.first().is_some_and(|&r| r <= now);
            if recognised || selected || view.zoom >= 4.0 {
                painter.text(
                    c + Vec2::new(10.0, -18.0),
                    Align2::LEFT_BOTTOM,
                    format!("T{} {}", t.number, id_text(t, now)),
                    font.clone(),
                    colour,
                );
            }
            if let Some(p) = click {
                let d = p.distance(c);
                if d < 20.0 && click_target.is_none_or(|(bd, _)| d < bd) {
                    click_target = Some((d, t.number));
                }
            }
        }
        click_target
    }

    /// Draws the simulator's ground truth for the frame: each beacon in view with its id,
    /// bit and distance.
    fn draw_truth(&self, painter: &egui::Painter, view: ScreenMap, frame: &OwnedFrame) {
        if !self.layers.truth {
            return;
        }
        let font = FontId::monospace(12.0);
        if let Some(f) = self.info.truth_at(frame.t_ns) {
            for b in f.beacons.iter().filter(|b| b.in_view) {
                let Some(p) = b.pixel else { continue };
                let c = view.centre(p[0], p[1]);
                painter.circle_stroke(c, 12.0, Stroke::new(1.0, TRUTH_COLOUR));
                let bit = b.bit.map_or("dark".to_string(), |x| format!("bit {x}"));
                painter.text(
                    c + Vec2::new(14.0, 14.0),
                    Align2::LEFT_TOP,
                    format!("truth {} {bit} {:.0} m", b.id, b.distance_m),
                    font.clone(),
                    TRUTH_COLOUR,
                );
            }
        }
    }
}

/// Where image coordinates land on the screen: the image's top-left corner and the zoom
/// (screen points per pixel).
#[derive(Debug, Clone, Copy)]
struct ScreenMap {
    origin: Pos2,
    zoom: f32,
}

impl ScreenMap {
    /// The screen point of image point `(x, y)`.
    fn to_screen(self, x: f64, y: f64) -> Pos2 {
        self.origin + Vec2::new(x as f32, y as f32) * self.zoom
    }

    /// The screen point of the centre of pixel `(x, y)`.
    fn centre(self, x: f64, y: f64) -> Pos2 {
        // Pixel centres are at integer coordinates: the centre of pixel i is at i + 0.5 on screen.
        self.to_screen(x + 0.5, y + 0.5)
    }

    /// The screen rectangle around the pixels of `b`, one point outside them.
    fn box_rect(self, b: &crate::model::PixelBox) -> Rect {
        Rect::from_min_max(
            self.to_screen(f64::from(b.x0), f64::from(b.y0)),
            self.to_screen(f64::from(b.x1) + 1.0, f64::from(b.y1) + 1.0),
        )
        .expand(1.0)
    }
}

/// Writes `msg` in the middle of the view, in place of a frame.
fn centred_message(painter: &egui::Painter, rect: Rect, msg: String, colour: Color32) {
    painter.text(
        rect.center(),
        Align2::CENTER_CENTER,
        msg,
        FontId::proportional(16.0),
        colour,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contrast_maps_the_stretch_ends() {
        let c = Contrast {
            low: 10,
            high: 20,
            false_colour: false,
            sqrt: false,
        };
        assert_eq!(c.map(0), Color32::from_gray(0));
        assert_eq!(c.map(10), Color32::from_gray(0));
        assert_eq!(c.map(15), Color32::from_gray(128));
        assert_eq!(c.map(20), Color32::from_gray(255));
        assert_eq!(c.map(255), Color32::from_gray(255));
        let mut c = Contrast {
            low: 0,
            high: 100,
            false_colour: false,
            sqrt: true,
        };
        // sqrt(0.25) = 0.5: a quarter of the range shows at half brightness.
        assert_eq!(c.map(25), Color32::from_gray(128));
        c.low = 10;
        c.high = 20;
        c.false_colour = true;
        assert_eq!(c.map(10), Color32::from_rgb(0, 0, 4));
        assert_eq!(c.map(20), Color32::from_rgb(252, 255, 164));
    }
}
