//! The viewer's data model: plain structs built from the capture and from decoder output.
//!
//! Nothing here draws and nothing here decodes: [`Timeline::observe`] copies what the
//! [`Decoder`] did in one frame into [`FrameResult`]s and [`TrackModel`]s, so that the drawing
//! code can show any decoded frame again (scrubbing back) without re-running the decoder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use beacon_capture::Error as CaptureError;
use beacon_capture::{open_capture, Capture, FrameSource, OpenOptions, GROUND_TRUTH_TOPIC};
use beacon_core::Id;
use host_decoder::detect::{Background, Rejection};
use host_decoder::pipeline::Decoder;
use host_decoder::session::{DecodeSession, HookError, SessionHooks};
use host_decoder::{DecoderConfig, Report};

use crate::ViewerError;

/// One frame's pixels, owned (row padding removed), for display.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OwnedFrame {
    /// Position in the capture.
    pub index: usize,
    /// Capture time.
    pub t_ns: u64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width * height` bytes, row by row.
    pub pixels: Vec<u8>,
}

impl OwnedFrame {
    /// Copies a borrowed frame.
    pub fn from_frame(f: &beacon_capture::Frame<'_>) -> OwnedFrame {
        let mut pixels = Vec::with_capacity(f.width as usize * f.height as usize);
        for row in f.rows() {
            pixels.extend_from_slice(row);
        }
        OwnedFrame {
            index: f.index,
            t_ns: f.t_ns,
            width: f.width,
            height: f.height,
            pixels,
        }
    }

    /// The value at column `x`, row `y`, if inside the frame.
    pub fn value(&self, x: i64, y: i64) -> Option<u8> {
        if x < 0 || y < 0 || x >= i64::from(self.width) || y >= i64::from(self.height) {
            return None;
        }
        self.pixels
            .get(y as usize * self.width as usize + x as usize)
            .copied()
    }

    /// The smallest and largest pixel values.
    pub fn min_max(&self) -> (u8, u8) {
        let lo = self.pixels.iter().copied().min().unwrap_or(0);
        let hi = self.pixels.iter().copied().max().unwrap_or(0);
        (lo, hi)
    }

    /// The value below which `q` (0..1) of the pixels lie (a contrast stretch end).
    pub fn percentile(&self, q: f64) -> u8 {
        let mut hist = [0u64; 256];
        for &p in &self.pixels {
            hist[p as usize] += 1;
        }
        let goal = (q.clamp(0.0, 1.0) * self.pixels.len() as f64).ceil() as u64;
        let mut acc = 0u64;
        for (v, &n) in hist.iter().enumerate() {
            acc += n;
            if acc >= goal.max(1) {
                return v as u8;
            }
        }
        255
    }
}

/// A pixel box, inclusive on both ends (as the labeller gives it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelBox {
    /// Leftmost column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Rightmost column.
    pub x1: u32,
    /// Bottom row.
    pub y1: u32,
}

impl PixelBox {
    fn of(b: &host_decoder::label::Blob) -> PixelBox {
        PixelBox {
            x0: b.x0,
            y0: b.y0,
            x1: b.x1,
            y1: b.y1,
        }
    }

    /// Whether the pixel `(x, y)` lies in the box.
    pub fn contains(&self, x: i64, y: i64) -> bool {
        x >= i64::from(self.x0)
            && x <= i64::from(self.x1)
            && y >= i64::from(self.y0)
            && y <= i64::from(self.y1)
    }
}

/// An accepted detection of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionView {
    /// Intensity centroid (pixel centres at integer coordinates).
    pub x: f64,
    /// Intensity centroid, row.
    pub y: f64,
    /// The component's bounding box.
    pub bbox: PixelBox,
    /// Foreground pixels.
    pub pixels: u32,
    /// Orientation (radians, positive for symbol `1`).
    pub theta: f64,
    /// Signed anisotropy.
    pub anisotropy: f64,
    /// Signal-to-noise ratio.
    pub snr: f64,
    /// Hu distance to the reference (NaN when not computed).
    pub shape_distance: f64,
    /// The track it went to.
    pub track: Option<u64>,
}

/// A rejected proposal of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RejectedView {
    /// The component's bounding box.
    pub bbox: PixelBox,
    /// Why it was rejected.
    pub reason: Rejection,
}

/// A track as it stood right after one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackState {
    /// Track number.
    pub number: u64,
    /// Last centroid.
    pub x: f64,
    /// Last centroid, row.
    pub y: f64,
    /// Frames since the last detection.
    pub missed: u32,
    /// Best identification so far (index into the known ids, confidence).
    pub decision: Option<(usize, f64)>,
}

/// What the decoder saw and did in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Position in the capture.
    pub index: usize,
    /// Frame time.
    pub t_ns: u64,
    /// Binarisation threshold used.
    pub threshold: u8,
    /// Background estimate.
    pub background: Background,
    /// Accepted detections.
    pub detections: Vec<DetectionView>,
    /// Rejected proposals.
    pub rejected: Vec<RejectedView>,
    /// Tracks alive after the frame.
    pub tracks: Vec<TrackState>,
}

/// The Schmitt trigger of a track after one of its detections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SchmittSample {
    /// Frame time.
    pub t_ns: u64,
    /// Sum of the estimates in the window.
    pub window_sum: f32,
    /// Trigger state (`None` before the first decisive window).
    pub state: Option<bool>,
}

/// Everything decoded on one track, up to the last observed frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackModel {
    /// Track number.
    pub number: u64,
    /// `(t_ns, x, y)` per detection.
    pub path: Vec<(u64, f64, f64)>,
    /// Bit estimate per detection (theta, or the soft value in soft-bit mode), parallel to `path`.
    pub estimates: Vec<f64>,
    /// Schmitt window after each detection (empty in clock-recovery mode).
    pub schmitt: Vec<SchmittSample>,
    /// Bits as `0`/`1` bytes, oldest first.
    pub bits: Vec<u8>,
    /// Time each bit was appended.
    pub bit_t_ns: Vec<u64>,
    /// Recognition times.
    pub recognitions: Vec<u64>,
    /// Identification after the last observed frame: the known id and the confidence.
    pub beacon: Option<(String, f64)>,
    /// Recovered bit period (clock-recovery mode).
    pub bit_period_ns: Option<f64>,
    /// Whether the decoder has closed the track.
    pub closed: bool,
    /// Frame times at which the identification changed, and what it became.
    pub decisions: Vec<(u64, Option<(String, f64)>)>,
}

impl TrackModel {
    /// First detection time.
    pub fn first_t_ns(&self) -> u64 {
        self.path.first().map_or(0, |p| p.0)
    }

    /// Last detection time.
    pub fn last_t_ns(&self) -> u64 {
        self.path.last().map_or(0, |p| p.0)
    }

    /// The identification as of time `t_ns`.
    pub fn beacon_at(&self, t_ns: u64) -> Option<&(String, f64)> {
        if self.decisions.is_empty() {
            return self.beacon.as_ref();
        }
        let i = self.decisions.partition_point(|d| d.0 <= t_ns);
        if i == 0 {
            None
        } else {
            self.decisions[i - 1].1.as_ref()
        }
    }

    /// The bits appended up to `t_ns`, as a string.
    pub fn bits_until(&self, t_ns: u64) -> String {
        let n = self.bit_t_ns.partition_point(|&t| t <= t_ns);
        String::from_utf8_lossy(&self.bits[..n.min(self.bits.len())]).into_owned()
    }

    /// A track from a decode report.
    pub fn from_report(t: &host_decoder::TrackReport) -> TrackModel {
        let beacon = t.beacon.clone().map(|b| (b, t.confidence));
        TrackModel {
            number: t.track,
            path: t.path.clone(),
            bits: t.bits.bytes().collect(),
            bit_t_ns: t.bit_t_ns.clone(),
            recognitions: t.recognitions_t_ns.clone(),
            beacon: beacon.clone(),
            bit_period_ns: t.bit_period_ns,
            closed: true,
            decisions: t
                .recognitions_t_ns
                .first()
                .map(|&r| vec![(r, beacon)])
                .unwrap_or_default(),
            ..TrackModel::default()
        }
    }
}

/// How the latest bits of a track line up with its identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RotationMatch {
    /// The id is shown starting `rotation` bits in: the last 12 bits equal `id.rotate(rotation)`.
    pub rotation: u32,
}

/// The rotation of `id` that the last `id.len()` bits of `bits` spell, if any.
pub fn rotation_of(bits: &[u8], id: &Id) -> Option<RotationMatch> {
    let n = id.len() as usize;
    if bits.len() < n {
        return None;
    }
    let tail = &bits[bits.len() - n..];
    (0..n).find_map(|k| {
        let r = id.rotate(k);
        let ok = (0..n).all(|i| (tail[i] == b'1') == r.bit(i));
        ok.then_some(RotationMatch { rotation: k as u32 })
    })
}

/// Ground truth as the evaluation reads it (one definition and one association rule for the
/// viewer and `beacon_eval`).
pub use beacon_eval::truth::{TruthBeacon, TruthFrame};

/// What the viewer knows about a capture before decoding it.
#[derive(Debug, Clone)]
pub struct CaptureInfo {
    /// The file or folder.
    pub path: PathBuf,
    /// How it was opened.
    pub options: OpenOptions,
    /// Image topic (MCAP).
    pub topic: Option<String>,
    /// Frames in the capture.
    pub frame_count: usize,
    /// The first ground-truth frame (the scenario's beacons), read when opening; `None` when
    /// the capture has no ground truth.
    pub first_truth: Option<TruthFrame>,
    /// The whole ground truth, read on a thread of its own ([`CaptureInfo::truth`]): in a
    /// simulated capture it is spread over every chunk, so reading it means decompressing the
    /// whole file (minutes for an hour-long one), which the viewer does not wait for.
    truth: Arc<OnceLock<Truth>>,
}

/// A capture's ground truth.
#[derive(Debug, Clone, Default)]
pub struct Truth {
    /// By frame time (empty when the capture has none).
    pub frames: BTreeMap<u64, TruthFrame>,
    /// A ground-truth channel that was there but could not be read (the frames before the
    /// bad message are kept).
    pub error: Option<String>,
}

impl CaptureInfo {
    /// Opens `path` and reads its frame count and ground truth.
    pub fn open(path: &Path, options: &OpenOptions) -> Result<CaptureInfo, ViewerError> {
        let cap = open_capture(path, options).map_err(|source| ViewerError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let frame_count = match cap.frame_count() {
            Some(n) => n,
            None => count_frames(&cap).map_err(|source| ViewerError::Open {
                path: path.to_path_buf(),
                source,
            })?,
        };
        if frame_count == 0 {
            return Err(ViewerError::Empty {
                path: path.to_path_buf(),
            });
        }
        let truth = Arc::new(OnceLock::new());
        let first = match &cap {
            Capture::Mcap(c) => match c.first_json_messages(GROUND_TRUTH_TOPIC, 1) {
                Ok(msgs) => match parse_truth(&msgs) {
                    (f, None) => Ok(f.into_values().next()),
                    (_, Some(e)) => Err(e),
                },
                Err(CaptureError::MissingTopic { .. }) => Ok(None),
                Err(e) => Err(e.to_string()),
            },
            Capture::Folder(_) => Ok(None),
        };
        let first_truth = match first {
            Ok(Some(f)) => {
                let (p, o, slot) = (path.to_path_buf(), options.clone(), Arc::clone(&truth));
                let spawned = std::thread::Builder::new()
                    .name("ground truth".into())
                    .spawn(move || {
                        let _ = slot.set(read_truth(&p, &o));
                    });
                if spawned.is_err() {
                    // Without a thread it is read here.
                    let _ = truth.set(read_truth(path, options));
                }
                Some(f)
            }
            Ok(None) => {
                let _ = truth.set(Truth::default());
                None
            }
            Err(error) => {
                let _ = truth.set(Truth {
                    frames: BTreeMap::new(),
                    error: Some(error),
                });
                None
            }
        };
        Ok(CaptureInfo {
            path: path.to_path_buf(),
            options: options.clone(),
            topic: cap.topic().map(str::to_string),
            frame_count,
            first_truth,
            truth,
        })
    }

    /// The ground truth, once its thread has read it (`None` before).
    pub fn truth(&self) -> Option<&Truth> {
        self.truth.get()
    }

    /// The ground truth, waiting for its thread.
    pub fn wait_truth(&self) -> &Truth {
        self.truth.wait()
    }

    /// Whether the capture has ground truth (read or still being read).
    pub fn has_truth(&self) -> bool {
        self.first_truth.is_some()
    }

    /// Ground truth of the frame at `t_ns`.
    pub fn truth_at(&self, t_ns: u64) -> Option<&TruthFrame> {
        self.truth()?.frames.get(&t_ns)
    }

    /// The distinct beacon ids of the ground truth, in scenario order.
    pub fn truth_ids(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        if let Some(f) = &self.first_truth {
            for b in &f.beacons {
                if !out.contains(&b.id) {
                    out.push(b.id.clone());
                }
            }
        }
        out
    }

    /// The true id of a track: the ground-truth beacon its detections lie on (within
    /// `radius_px`) in at least half of its frames (`None` while the truth is being read).
    pub fn true_id_of(&self, track: &TrackModel, radius_px: f64) -> Option<String> {
        let truth = &self.truth()?.frames;
        beacon_eval::truth::track_owner(&track.path, |t| truth.get(&t), radius_px)
            .map(str::to_string)
    }
}

fn count_frames(cap: &Capture) -> Result<usize, CaptureError> {
    let mut frames = cap.frames();
    let mut n = 0;
    while let Some(f) = frames.next_frame() {
        f?;
        n += 1;
    }
    Ok(n)
}

/// Reads the whole ground truth of the capture at `path`.
fn read_truth(path: &Path, options: &OpenOptions) -> Truth {
    let read = open_capture(path, options).and_then(|cap| match cap {
        Capture::Mcap(c) => c.json_messages(GROUND_TRUTH_TOPIC),
        Capture::Folder(_) => Ok(Vec::new()),
    });
    match read {
        Ok(msgs) => {
            let (frames, error) = parse_truth(&msgs);
            Truth { frames, error }
        }
        Err(e) => Truth {
            frames: BTreeMap::new(),
            error: Some(e.to_string()),
        },
    }
}

fn parse_truth(msgs: &[(u64, String)]) -> (BTreeMap<u64, TruthFrame>, Option<String>) {
    let mut out = BTreeMap::new();
    for (i, (t, json)) in msgs.iter().enumerate() {
        match serde_json::from_str::<TruthFrame>(json) {
            Ok(f) => {
                out.insert(f.t_ns, f);
            }
            Err(e) => {
                return (
                    out,
                    Some(format!("ground truth message {i} at t = {t} ns: {e}")),
                );
            }
        }
    }
    (out, None)
}

/// What the timeline bar needs of every decoded frame: a few bytes, so that an hour at 100 Hz
/// (360 000 frames) holds about 10 MB.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameSummary {
    /// Position in the capture.
    pub index: usize,
    /// Frame time.
    pub t_ns: u64,
    /// Accepted detections.
    pub detections: u32,
    /// Rejected proposals.
    pub rejected: u32,
    /// Tracks alive after the frame.
    pub tracks: u32,
    /// Binarisation threshold used.
    pub threshold: u8,
}

impl FrameResult {
    /// What `dec` saw and did in the frame it just processed (`index`, `t_ns`).
    pub fn of(index: usize, t_ns: u64, dec: &Decoder) -> FrameResult {
        let det = dec.detector();
        let assigned = dec.detection_tracks();
        let detections = det
            .detections()
            .iter()
            .enumerate()
            .map(|(i, d)| DetectionView {
                x: d.x,
                y: d.y,
                bbox: PixelBox::of(&d.blob),
                pixels: d.blob.pixels,
                theta: d.theta,
                anisotropy: d.anisotropy,
                snr: d.snr,
                shape_distance: d.shape_distance,
                track: assigned.get(i).copied().flatten(),
            })
            .collect();
        let rejected = det
            .rejected()
            .iter()
            .map(|r| RejectedView {
                bbox: PixelBox::of(&r.blob),
                reason: r.reason,
            })
            .collect();
        // Tentative tracks (predictive tracker) are recorded too; the views hide short tracks.
        let tracks = dec
            .active_tracks()
            .iter()
            .map(|tr| {
                let (x, y) = tr.position();
                TrackState {
                    number: tr.number,
                    x,
                    y,
                    missed: tr.missed(),
                    decision: leader_of(tr),
                }
            })
            .collect();
        FrameResult {
            index,
            t_ns,
            threshold: det.threshold_used(),
            background: det.background(),
            detections,
            rejected,
            tracks,
        }
    }

    /// The frame's summary for the timeline bar.
    pub fn summary(&self) -> FrameSummary {
        let n = |l: usize| u32::try_from(l).unwrap_or(u32::MAX);
        FrameSummary {
            index: self.index,
            t_ns: self.t_ns,
            detections: n(self.detections.len()),
            rejected: n(self.rejected.len()),
            tracks: n(self.tracks.len()),
            threshold: self.threshold,
        }
    }

    /// Heap bytes the result holds.
    pub fn heap_bytes(&self) -> usize {
        self.detections.capacity() * std::mem::size_of::<DetectionView>()
            + self.rejected.capacity() * std::mem::size_of::<RejectedView>()
            + self.tracks.capacity() * std::mem::size_of::<TrackState>()
    }
}

impl TrackModel {
    /// Heap bytes the model holds.
    pub fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        self.path.capacity() * size_of::<(u64, f64, f64)>()
            + self.estimates.capacity() * size_of::<f64>()
            + self.schmitt.capacity() * size_of::<SchmittSample>()
            + self.bits.capacity()
            + self.bit_t_ns.capacity() * size_of::<u64>()
            + self.recognitions.capacity() * size_of::<u64>()
            + self.decisions.capacity() * size_of::<(u64, Option<(String, f64)>)>()
            + self
                .decisions
                .iter()
                .filter_map(|d| d.1.as_ref().map(|b| b.0.capacity()))
                .sum::<usize>()
    }

    /// Keeps what the report keeps of a closed track (path, bits, recognitions, decisions) and
    /// drops the per-detection plots' data.
    fn thin(&mut self) {
        self.estimates = Vec::new();
        self.schmitt = Vec::new();
        self.path.shrink_to_fit();
        self.bits.shrink_to_fit();
        self.bit_t_ns.shrink_to_fit();
    }
}

/// Full frame results the timeline keeps at most (around the frame in view; the others are
/// summaries, and a seek decodes them again from a checkpoint).
pub const DETAIL_FRAMES: usize = 512;

/// Schmitt samples a live track keeps at most (the older half is dropped beyond this, as the
/// decoder bounds an unrecognised track's history).
const MAX_SCHMITT: usize = 4096;

/// What a timeline holds, counted (for the memory bound and the bench).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Held {
    /// Frame summaries (one per decoded frame).
    pub summaries: usize,
    /// Full frame results.
    pub details: usize,
    /// Tracks (live, and closed ones that were recognised).
    pub tracks: usize,
    /// Per-detection samples of all tracks (path points, estimates, Schmitt samples).
    pub track_samples: usize,
    /// Heap bytes of all of it.
    pub heap_bytes: usize,
}

/// The decoded frames and tracks of a capture, as far as decoding has got, in bounded memory:
/// a [`FrameSummary`] per frame, the full [`FrameResult`] of at most [`DETAIL_FRAMES`] frames
/// around the [`Timeline::focus`], every live track, and of the closed tracks only those that
/// were recognised, thinned to what the report keeps.
#[derive(Debug, Clone)]
pub struct Timeline {
    /// One summary per decoded frame, in capture order.
    pub frames: Vec<FrameSummary>,
    /// Full results of some frames, by index.
    detail: BTreeMap<usize, FrameResult>,
    /// Full results kept at most.
    pub detail_limit: usize,
    /// The frame in view: the full results farthest from it are dropped first.
    pub focus: usize,
    /// Live tracks, and the closed ones that were recognised, by number.
    pub tracks: BTreeMap<u64, TrackModel>,
    /// Tracks dropped from [`Timeline::tracks`]: closed ones that were never recognised (as
    /// the report omits them), and tentative ones the decoder let go.
    pub tracks_dropped: u64,
    /// Tracks in [`Timeline::tracks`] that are not closed.
    open: usize,
    /// The tracks alive at [`Timeline::seek_frame`] as a seek rebuilt them from a checkpoint
    /// (with their estimates, which closed tracks no longer hold).
    pub seek_tracks: BTreeMap<u64, TrackModel>,
    /// The frame the last seek decoded to.
    pub seek_frame: Option<usize>,
    /// The known identifiers.
    pub ids: Vec<String>,
    /// Frames in the capture.
    pub total: usize,
    /// Whether decoding has reached the end (or stopped at an error).
    pub done: bool,
    /// The error decoding stopped at.
    pub error: Option<String>,
    /// The decoder's report once decoding is done.
    pub report: Option<Report>,
}

impl Default for Timeline {
    fn default() -> Self {
        Timeline {
            frames: Vec::new(),
            detail: BTreeMap::new(),
            detail_limit: DETAIL_FRAMES,
            focus: 0,
            tracks: BTreeMap::new(),
            tracks_dropped: 0,
            open: 0,
            seek_tracks: BTreeMap::new(),
            seek_frame: None,
            ids: Vec::new(),
            total: 0,
            done: false,
            error: None,
            report: None,
        }
    }
}

impl Timeline {
    /// An empty timeline for a capture of `total` frames and the known `ids`.
    pub fn new(total: usize, ids: &[Id]) -> Timeline {
        Timeline {
            total,
            ids: ids.iter().map(|i| i.to_string()).collect(),
            ..Timeline::default()
        }
    }

    /// Records what `dec` did in the frame it just processed (`index`, `t_ns`).
    pub fn observe(&mut self, index: usize, t_ns: u64, dec: &Decoder) {
        let result = FrameResult::of(index, t_ns, dec);
        self.frames.push(result.summary());
        self.insert_detail(result);
        self.observe_tracks(t_ns, dec);
    }

    /// Copies the tracks of the frame `dec` just processed (at `t_ns`).
    pub(crate) fn observe_tracks(&mut self, t_ns: u64, dec: &Decoder) {
        let ids = &self.ids;
        let name =
            |d: Option<(usize, f64)>| d.and_then(|(i, c)| ids.get(i).map(|s| (s.clone(), c)));
        for tr in dec.active_tracks() {
            let open = &mut self.open;
            let model = self.tracks.entry(tr.number).or_insert_with(|| {
                *open += 1;
                TrackModel {
                    number: tr.number,
                    ..TrackModel::default()
                }
            });
            copy_track(model, tr, t_ns, name(leader_of(tr)));
        }
        // Tracks awaiting re-linking are alive too (a timeline started from a checkpoint meets
        // them here first).
        for tr in dec.lost_tracks() {
            if let std::collections::btree_map::Entry::Vacant(v) = self.tracks.entry(tr.number) {
                let mut model = TrackModel {
                    number: tr.number,
                    ..TrackModel::default()
                };
                copy_track(&mut model, tr, t_ns, name(leader_of(tr)));
                v.insert(model);
                self.open += 1;
            }
        }
        // Tracks closed in this frame: their final state, thinned; unrecognised ones go (as
        // the decoder's report omits them, unless it keeps all tracks).
        let all = dec.config().all_tracks;
        for tr in dec.ended_tracks() {
            let beacon = name(leader_of(tr));
            let keep = match self.tracks.get_mut(&tr.number) {
                Some(m) if !m.closed => {
                    copy_track(m, tr, t_ns, beacon);
                    m.closed = true;
                    m.thin();
                    self.open -= 1;
                    all || !m.recognitions.is_empty()
                }
                _ => continue,
            };
            if !keep {
                self.tracks.remove(&tr.number);
                self.tracks_dropped += 1;
            }
        }
        // Tracks the decoder let go without closing them (tentative ones that died, young ones
        // merged into the track they continue): their models go.
        let alive = dec.active_tracks().len() + dec.lost_tracks().len();
        if self.open > alive {
            let mut numbers: Vec<u64> = dec
                .active_tracks()
                .iter()
                .chain(dec.lost_tracks())
                .map(|t| t.number)
                .collect();
            numbers.sort_unstable();
            let before = self.tracks.len();
            self.tracks
                .retain(|n, t| t.closed || numbers.binary_search(n).is_ok());
            let gone = before - self.tracks.len();
            self.open -= gone;
            self.tracks_dropped += gone as u64;
        }
    }

    /// Keeps the full result of a frame (dropping the one farthest from the focus when over
    /// [`Timeline::detail_limit`]).
    pub fn insert_detail(&mut self, result: FrameResult) {
        self.detail.insert(result.index, result);
        while self.detail.len() > self.detail_limit.max(1) {
            let (lo, hi) = match (self.detail.keys().next(), self.detail.keys().next_back()) {
                (Some(&lo), Some(&hi)) => (lo, hi),
                _ => break,
            };
            let far = if self.focus.abs_diff(lo) >= self.focus.abs_diff(hi) {
                lo
            } else {
                hi
            };
            self.detail.remove(&far);
        }
    }

    /// The full result of frame `index`, if it is kept.
    pub fn frame(&self, index: usize) -> Option<&FrameResult> {
        self.detail.get(&index)
    }

    /// The frames whose full results are kept, in order.
    pub fn details(&self) -> impl Iterator<Item = &FrameResult> + '_ {
        self.detail.values()
    }

    /// Frames decoded so far.
    pub fn decoded(&self) -> usize {
        self.frames.len()
    }

    /// What the timeline holds, counted.
    pub fn held(&self) -> Held {
        let all_tracks = || self.tracks.values().chain(self.seek_tracks.values());
        Held {
            summaries: self.frames.len(),
            details: self.detail.len(),
            tracks: self.tracks.len(),
            track_samples: all_tracks()
                .map(|t| t.path.len() + t.estimates.len() + t.schmitt.len())
                .sum(),
            heap_bytes: self.frames.capacity() * std::mem::size_of::<FrameSummary>()
                + self
                    .detail
                    .values()
                    .map(|d| d.heap_bytes() + std::mem::size_of::<FrameResult>() + 16)
                    .sum::<usize>()
                + all_tracks()
                    .map(|t| t.heap_bytes() + std::mem::size_of::<TrackModel>() + 16)
                    .sum::<usize>(),
        }
    }

    /// Tracks that have at least `min_detections` detections (tentative one-frame tracks hidden).
    pub fn visible_tracks(&self, min_detections: usize) -> impl Iterator<Item = &TrackModel> + '_ {
        self.tracks
            .values()
            .filter(move |t| t.path.len() >= min_detections)
    }

    /// The tracks to show at frame `index`: those of the timeline, and where a seek decoded to
    /// that frame, the tracks alive then as the seek rebuilt them (in place of the timeline's).
    pub fn tracks_at(&self, index: usize, min_detections: usize) -> BTreeMap<u64, &TrackModel> {
        let mut out: BTreeMap<u64, &TrackModel> = self
            .visible_tracks(min_detections)
            .map(|t| (t.number, t))
            .collect();
        if self.seek_frame == Some(index) {
            for t in self
                .seek_tracks
                .values()
                .filter(|t| t.path.len() >= min_detections)
            {
                out.insert(t.number, t);
            }
        }
        out
    }
}

/// The leading listed identifier of a track and its confidence (shown as the track's name).
fn leader_of(tr: &host_decoder::pipeline::Track) -> Option<(usize, f64)> {
    tr.signal
        .leader()
        .and_then(|l| l.listed.map(|i| (i, l.confidence)))
}

fn copy_track(
    m: &mut TrackModel,
    tr: &host_decoder::pipeline::Track,
    t_ns: u64,
    beacon: Option<(String, f64)>,
) {
    // Paths only grow: copy the new tail.
    let sig = &tr.signal;
    if tr.path.len() >= m.path.len() {
        let n = m.path.len();
        m.path.extend(tr.path.iter_from(n));
        let ne = m.estimates.len();
        let est = sig.estimates();
        m.estimates.extend(est.iter_from(ne));
        if tr.path.len() > n {
            if let Some((sum, state)) = sig.schmitt_state() {
                if m.schmitt.len() >= MAX_SCHMITT {
                    m.schmitt.drain(..MAX_SCHMITT / 2);
                }
                m.schmitt.push(SchmittSample {
                    t_ns,
                    window_sum: sum,
                    state,
                });
            }
        }
    } else {
        m.path = tr.path.to_vec();
        m.estimates = sig.estimates().to_vec();
    }
    // The decoder's bits are causal (decided once, never recut while the track lives): copy
    // the new tail, so that a frame costs what it adds, not the length of the track.
    // Bits and their times are copied together, so both copies have the same length.
    let (bits, times) = (sig.bits(), sig.bit_t_ns());
    if bits.len() < m.bits.len() {
        m.bits.clear();
        m.bit_t_ns.clear();
    }
    let n = m.bits.len();
    m.bits.extend(bits.iter_from(n));
    m.bit_t_ns.extend(times.iter_from(n));
    if m.recognitions.len() != sig.recognition_times().len() {
        m.recognitions = sig.recognition_times().to_vec();
    }
    m.bit_period_ns = sig.clock().map(|c| c.period_ns);
    if m.beacon != beacon {
        m.decisions.push((t_ns, beacon.clone()));
        m.beacon = beacon;
    }
}

/// Decodes a whole capture in the calling thread (for `--screenshot` and tests), stopping
/// after frame `until` when given.
pub fn decode_capture(
    info: &CaptureInfo,
    cfg: &DecoderConfig,
    ids: &[Id],
    until: Option<usize>,
) -> Result<Timeline, ViewerError> {
    let mut tl = Timeline::new(info.frame_count, ids);
    // The full results kept are those of the last frames decoded.
    tl.focus = until.unwrap_or(usize::MAX);
    let mut session =
        DecodeSession::new(&file_name(&info.path), cfg.clone(), ids, Default::default())
            .map_err(|source| ViewerError::Config { source })?;
    let cap = open_capture(&info.path, &info.options).map_err(|source| ViewerError::Open {
        path: info.path.clone(),
        source,
    })?;
    let mut frames = cap.frames();
    let mut hooks = Observe {
        tl: &mut tl,
        until,
        reached: false,
    };
    let decoded = session.run(&mut frames, &mut hooks);
    let reached = hooks.reached;
    decoded.map_err(|source| ViewerError::Decode { source })?;
    if reached {
        return Ok(tl);
    }
    session
        .finish(&mut ())
        .map_err(|source| ViewerError::Decode { source })?;
    tl.done = true;
    tl.report = Some(session.into_report());
    Ok(tl)
}

/// Each decoded frame into the timeline, up to frame `until`.
struct Observe<'a> {
    tl: &'a mut Timeline,
    until: Option<usize>,
    reached: bool,
}

impl SessionHooks for Observe<'_> {
    fn decoded(&mut self, f: &beacon_capture::Frame<'_>, dec: &Decoder) -> Result<(), HookError> {
        self.tl.observe(f.index, f.t_ns, dec);
        self.reached = self.until.is_some_and(|u| f.index >= u);
        Ok(())
    }

    fn stop(&self) -> bool {
        self.reached
    }
}

/// The file name of `path` (for reports).
pub fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Reads the pixels of frame `index` (for `--screenshot` and tests).
pub fn read_frame(info: &CaptureInfo, index: usize) -> Result<OwnedFrame, ViewerError> {
    let cap = open_capture(&info.path, &info.options).map_err(|source| ViewerError::Open {
        path: info.path.clone(),
        source,
    })?;
    let mut frames = cap.frames();
    while let Some(f) = frames.next_frame() {
        let f = f.map_err(|source| ViewerError::Read {
            path: info.path.clone(),
            source,
        })?;
        if f.index == index {
            return Ok(OwnedFrame::from_frame(&f));
        }
    }
    Err(ViewerError::NoFrame {
        path: info.path.clone(),
        index,
        count: info.frame_count,
    })
}

/// Loads a decode report (contracts §3).
pub fn load_report(path: &Path) -> Result<Report, ViewerError> {
    let text = std::fs::read_to_string(path).map_err(|source| ViewerError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|source| ViewerError::Report {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_of_finds_the_shift() {
        let id = Id::parse_len("000100110010", 12).unwrap();
        // Shown from bit 3 on: "100110010000".
        assert_eq!(
            rotation_of(b"xx100110010000", &id),
            Some(RotationMatch { rotation: 3 })
        );
        assert_eq!(
            rotation_of(b"000100110010", &id),
            Some(RotationMatch { rotation: 0 })
        );
        assert_eq!(rotation_of(b"111111111111", &id), None);
        assert_eq!(rotation_of(b"0001", &id), None);
    }

    #[test]
    fn percentile_and_value() {
        let f = OwnedFrame {
            index: 0,
            t_ns: 0,
            width: 4,
            height: 1,
            pixels: vec![0, 0, 10, 200],
        };
        assert_eq!(f.percentile(0.5), 0);
        assert_eq!(f.percentile(0.75), 10);
        assert_eq!(f.percentile(1.0), 200);
        assert_eq!(f.value(3, 0), Some(200));
        assert_eq!(f.value(4, 0), None);
        assert_eq!(f.value(-1, 0), None);
        assert_eq!(f.min_max(), (0, 200));
    }

    #[test]
    fn beacon_at_follows_decisions() {
        let m = TrackModel {
            decisions: vec![
                (10, None),
                (20, Some(("a".into(), 0.5))),
                (30, Some(("b".into(), 0.9))),
            ],
            ..TrackModel::default()
        };
        assert_eq!(m.beacon_at(5), None);
        assert_eq!(m.beacon_at(15), None);
        assert_eq!(m.beacon_at(25).map(|b| b.0.as_str()), Some("a"));
        assert_eq!(m.beacon_at(99).map(|b| b.0.as_str()), Some("b"));
    }
}
