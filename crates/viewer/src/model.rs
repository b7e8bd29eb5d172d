//! The viewer's data model: plain structs built from the capture and from decoder output.
//!
//! Nothing here draws and nothing here decodes: [`Timeline::observe`] copies what the
//! [`Decoder`] did in one frame into [`FrameResult`]s and [`TrackModel`]s, so that the drawing
//! code can show any decoded frame again (scrubbing back) without re-running the decoder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use beacon_capture::Error as CaptureError;
use beacon_capture::{open_capture, Capture, FrameSource, OpenOptions, GROUND_TRUTH_TOPIC};
use beacon_core::Id;
use host_decoder::detect::{Background, Rejection};
use host_decoder::pipeline::Decoder;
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
    /// Ground truth by frame time (empty when the capture has none).
    pub truth: BTreeMap<u64, TruthFrame>,
    /// A ground-truth channel that was there but could not be read.
    pub truth_error: Option<String>,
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
        let (truth, truth_error) = match &cap {
            Capture::Mcap(c) => match c.json_messages(GROUND_TRUTH_TOPIC) {
                Ok(msgs) => parse_truth(&msgs),
                Err(CaptureError::MissingTopic { .. }) => (BTreeMap::new(), None),
                Err(e) => (BTreeMap::new(), Some(e.to_string())),
            },
            Capture::Folder(_) => (BTreeMap::new(), None),
        };
        Ok(CaptureInfo {
            path: path.to_path_buf(),
            options: options.clone(),
            topic: cap.topic().map(str::to_string),
            frame_count,
            truth,
            truth_error,
        })
    }

    /// Ground truth of the frame at `t_ns`.
    pub fn truth_at(&self, t_ns: u64) -> Option<&TruthFrame> {
        self.truth.get(&t_ns)
    }

    /// The distinct beacon ids of the ground truth, in scenario order.
    pub fn truth_ids(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        if let Some(f) = self.truth.values().next() {
            for b in &f.beacons {
                if !out.contains(&b.id) {
                    out.push(b.id.clone());
                }
            }
        }
        out
    }

    /// The true id of a track: the ground-truth beacon its detections lie on (within
    /// `radius_px`) in at least half of its frames.
    pub fn true_id_of(&self, track: &TrackModel, radius_px: f64) -> Option<String> {
        beacon_eval::truth::track_owner(&track.path, |t| self.truth.get(&t), radius_px)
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

/// The decoded frames and tracks of a capture, as far as decoding has got.
#[derive(Debug, Clone, Default)]
pub struct Timeline {
    /// One result per decoded frame, in capture order.
    pub frames: Vec<FrameResult>,
    /// Every track seen so far, by number.
    pub tracks: BTreeMap<u64, TrackModel>,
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
        let ids = &self.ids;
        let name =
            |d: Option<(usize, f64)>| d.and_then(|(i, c)| ids.get(i).map(|s| (s.clone(), c)));
        let mut states = Vec::with_capacity(dec.active_tracks().len());
        // Tentative tracks (predictive tracker) are recorded too; the views hide short tracks.
        for tr in dec.active_tracks() {
            let (x, y) = tr.position();
            states.push(TrackState {
                number: tr.number,
                x,
                y,
                missed: tr.missed(),
                decision: leader_of(tr),
            });
            let model = self.tracks.entry(tr.number).or_insert_with(|| TrackModel {
                number: tr.number,
                ..TrackModel::default()
            });
            copy_track(model, tr, t_ns, name(leader_of(tr)));
        }
        // Tracks closed in this frame: their final state.
        for tr in dec.ended_tracks() {
            if let Some(m) = self.tracks.get_mut(&tr.number) {
                copy_track(m, tr, t_ns, name(leader_of(tr)));
                m.closed = true;
            }
        }
        self.frames.push(FrameResult {
            index,
            t_ns,
            threshold: det.threshold_used(),
            background: det.background(),
            detections,
            rejected,
            tracks: states,
        });
    }

    /// Tracks that have at least `min_detections` detections (tentative one-frame tracks hidden).
    pub fn visible_tracks(&self, min_detections: usize) -> impl Iterator<Item = &TrackModel> + '_ {
        self.tracks
            .values()
            .filter(move |t| t.path.len() >= min_detections)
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
        m.path.extend_from_slice(&tr.path[n..]);
        let ne = m.estimates.len();
        let est = sig.estimates();
        m.estimates.extend_from_slice(&est[ne.min(est.len())..]);
        if tr.path.len() > n {
            if let Some((sum, state)) = sig.schmitt_state() {
                m.schmitt.push(SchmittSample {
                    t_ns,
                    window_sum: sum,
                    state,
                });
            }
        }
    } else {
        m.path = tr.path.clone();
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
    m.bits.extend_from_slice(&bits[n..]);
    m.bit_t_ns.extend_from_slice(&times[n..]);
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
    let mut dec =
        Decoder::new(cfg.clone(), ids).map_err(|source| ViewerError::Config { source })?;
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
        dec.process(&f);
        tl.observe(f.index, f.t_ns, &dec);
        if until.is_some_and(|u| f.index >= u) {
            return Ok(tl);
        }
    }
    tl.done = true;
    tl.report = Some(dec.report(&file_name(&info.path)));
    Ok(tl)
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
