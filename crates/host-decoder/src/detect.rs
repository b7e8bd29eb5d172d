//! Beacon detection in one frame: the threshold, the size tests and the paper's Hu shape test
//! on the components, and their orientation.
//!
//! The paper's detector ([`DetectParams::paper`]) binarises at a fixed threshold, keeps
//! components whose bounding box area `w*h` lies in `[3, 400]`, compares the Hu invariants of
//! the grayscale box with a [`Reference`] patch (`D < 0.2`) and takes the orientation from the
//! central moments of the box. The robust detector ([`DetectParams::robust`]) estimates the
//! background level and noise of every frame from a sparse sample of its pixels, sets the
//! threshold a few noise widths above it, learns the sensor's defect pixels
//! ([`crate::defects`]), and takes the orientation from a background-removed window a little
//! larger than the blob into which only the blob's own pixels and the background enter
//! ([`crate::orientation`]); it leaves the shape decision to the temporal signature of the
//! track (a beacon's orientation flips with its line code, a glint's does not).
//!
//! The stages live in their own modules: thresholding and components in [`crate::label`],
//! the shape test's moments in [`crate::moments`] against [`crate::reference`], the
//! orientation in [`crate::orientation`], the defect map in [`crate::defects`].

use crate::defects::DefectMap;
use crate::label::{Blob, Labeller};
use crate::matched::{MatchedFilter, MatchedParams, Peak};
use crate::moments::{match_shapes_i1, Moments};
use crate::orientation::{
    box_estimate, Estimate, NoEstimate, PointHint, WindowContext, WindowEstimator,
};
use crate::psf::{self, PsfEstimator};
use crate::reference::Reference;
use beacon_capture::Frame;

/// How the binarisation threshold is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Threshold {
    /// Pixels strictly above this value are foreground (the paper: 5).
    Fixed(u8),
    /// Foreground is above `median + max(min_contrast, k_sigma * noise)`, estimated per frame.
    Adaptive {
        /// Noise widths above the background median.
        k_sigma: f64,
        /// Smallest contrast above the median, in DN.
        min_contrast: f64,
    },
}

/// Which pixels the orientation moments are taken over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MomentWindow {
    /// The blob's bounding box, raw values (the paper).
    Box,
    /// The bounding box grown by `margin` pixels on each side, local background removed,
    /// other components and learned defect pixels kept out ([`crate::orientation`]).
    Expanded {
        /// Extra pixels on each side.
        margin: u32,
    },
}

/// Detector parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectParams {
    /// Binarisation threshold.
    pub threshold: Threshold,
    /// Smallest bounding-box area `w*h`.
    pub min_box_area: u32,
    /// Largest bounding-box area `w*h`. With the robust window a saturated blob (a plateau at
    /// the sensor's ceiling) may be up to [`SATURATED_AREA_FACTOR`] times larger: its size
    /// follows the exposure, not the beacon's distance.
    pub max_box_area: u32,
    /// Smallest number of foreground pixels.
    pub min_pixels: u32,
    /// Hu-moment shape test: largest distance to the reference, `None` to skip the test.
    pub max_shape_distance: Option<f64>,
    /// Orientation window.
    pub window: MomentWindow,
    /// Detection by the PSF-matched filter at a stated false-alarm rate ([`crate::matched`]):
    /// a component whose filter response does not reach the threshold is no detection, and a
    /// point source the filter finds where no pixel passed the threshold is one.
    pub matched: Option<MatchedParams>,
}

impl DetectParams {
    /// The paper's detector: threshold 5, box area `[3, 400]`, Hu distance below 0.2.
    pub fn paper() -> DetectParams {
        DetectParams {
            threshold: Threshold::Fixed(5),
            min_box_area: 3,
            max_box_area: 400,
            min_pixels: 1,
            max_shape_distance: Some(0.2),
            window: MomentWindow::Box,
            matched: None,
        }
    }

    /// The robust detector: adaptive threshold, expanded background-removed window, no Hu test.
    pub fn robust() -> DetectParams {
        DetectParams {
            threshold: Threshold::Adaptive {
                k_sigma: 5.0,
                min_contrast: 2.0,
            },
            min_box_area: 1,
            max_box_area: 400,
            min_pixels: 2,
            max_shape_distance: None,
            window: MomentWindow::Expanded { margin: 2 },
            matched: Some(MatchedParams::default()),
        }
    }
}

impl Default for DetectParams {
    fn default() -> Self {
        DetectParams::robust()
    }
}

/// Per-frame background estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Background {
    /// Median pixel value.
    pub level: f64,
    /// Robust noise standard deviation (DN).
    pub sigma: f64,
}

/// A proposal that passed every test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Intensity centroid, column (pixels, full-frame coordinates).
    pub x: f64,
    /// Intensity centroid, row.
    pub y: f64,
    /// The component.
    pub blob: Blob,
    /// Orientation `0.5 atan2(2 mu11, mu20 - mu02)` in radians; positive for symbol `1`.
    pub theta: f64,
    /// Signed diagonal anisotropy `2 mu11 / (mu20 + mu02)`.
    pub anisotropy: f64,
    /// Whether `theta` and `anisotropy` estimate the symbol. False when the image border cuts
    /// the blob (the light may go on beyond it): the signal side must take such a detection
    /// as no estimate. The robust window then sets both to zero; the paper's box keeps its
    /// own values, as the paper does.
    pub oriented: bool,
    /// Whether the blob reached the sensor's ceiling ([`Detector::ceiling`]) in at least three
    /// pixels (robust window only; false with the paper's box).
    pub saturated: bool,
    /// Signal-to-noise ratio of the window's background-removed, Gaussian-weighted sum: the
    /// sum over the noise of such a sum of background pixels. NaN with the paper's box window,
    /// which has no noise estimate (the blob's peak value is `blob.peak`).
    pub snr: f64,
    /// Hu distance to the reference (NaN when not computed).
    pub shape_distance: f64,
}

impl Detection {
    /// The hard bit estimate (`theta > 0`).
    pub fn bit(&self) -> bool {
        self.theta > 0.0
    }

    /// The hard bit estimate, `None` when the detection has no orientation estimate.
    #[cfg(test)]
    pub(crate) fn oriented_bit(&self) -> Option<bool> {
        self.oriented.then(|| self.bit())
    }
}

/// Why a proposal was rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rejection {
    /// Bounding-box area outside the allowed range.
    Area(u32),
    /// Too few foreground pixels.
    Pixels(u32),
    /// Hu distance to the reference too large.
    Shape(f64),
    /// No signal left in the moment window.
    Empty,
    /// Made of learned defect pixels: fewer than the minimum pixels without them.
    Defect,
    /// The matched filter's response does not reach the false-alarm threshold (its `z`).
    Faint(f64),
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::Area(a) => write!(f, "box area {a}"),
            Rejection::Pixels(n) => write!(f, "{n} px"),
            Rejection::Shape(d) => write!(f, "shape D {d:.3}"),
            Rejection::Empty => write!(f, "empty window"),
            Rejection::Defect => write!(f, "defect pixels"),
            Rejection::Faint(z) => write!(f, "filter z {z:.1}"),
        }
    }
}

/// A rejected component and the reason.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejected {
    /// The component.
    pub blob: Blob,
    /// Why.
    pub reason: Rejection,
}

/// Reusable detector state.
#[derive(Debug, Clone)]
pub struct Detector {
    params: DetectParams,
    reference: Reference,
    labeller: Labeller,
    window: WindowEstimator,
    defects: Option<DefectMap>,
    detections: Vec<Detection>,
    rejected: Vec<Rejected>,
    background: Background,
    threshold_used: u8,
    ceiling: u8,
    keep_rejected: bool,
    matched: Option<MatchedFilter>,
    psf: PsfEstimator,
    blob_z: Vec<f32>,
    blob_peak: Vec<Option<usize>>,
    free_peaks: Vec<Peak>,
    active_blobs: Vec<usize>,
}

/// Samples per frame for the background estimate (a sparse grid).
const BG_SAMPLES: usize = 8192;

/// How much larger than `max_box_area` a saturated blob's box may be (robust window).
pub const SATURATED_AREA_FACTOR: u32 = 16;

/// Relative change of the measured PSF width that re-matches the filter's kernel.
const PSF_CHANGE: f64 = 0.05;

/// Largest box (px) of a component that the matched filter's peak describes better than its
/// window: a point source's core.
pub const POINT_BOX_AREA: u32 = 25;

/// Pixels at the ceiling that make a blob saturated: more than a peak pixel and its twin,
/// which an unsaturated optical image can share by chance.
const PLATEAU_PIXELS: u32 = 3;

impl Detector {
    /// A detector with the given parameters and reference patch.
    pub fn new(params: DetectParams, reference: Reference) -> Detector {
        Detector {
            params,
            reference,
            labeller: Labeller::new(),
            window: WindowEstimator::new(),
            defects: matches!(params.window, MomentWindow::Expanded { .. }).then(DefectMap::new),
            detections: Vec::with_capacity(256),
            rejected: Vec::with_capacity(1024),
            background: Background::default(),
            threshold_used: 0,
            ceiling: 0,
            keep_rejected: true,
            matched: params.matched.map(MatchedFilter::new),
            psf: PsfEstimator::new(),
            blob_z: Vec::with_capacity(256),
            blob_peak: Vec::with_capacity(256),
            free_peaks: Vec::with_capacity(256),
            active_blobs: Vec::with_capacity(256),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &DetectParams {
        &self.params
    }

    /// A copy of the state the next frames depend on (parameters, reference, learned defect
    /// map, brightness ceiling, the last frame's detections and rejections), without the
    /// labeller's and window estimator's scratch buffers, which every frame refills: it detects
    /// on exactly as this one would (the viewer keeps such checkpoints to seek). Only the last
    /// frame's [`Detector::truncated_at`] is not kept.
    pub fn checkpoint(&self) -> Detector {
        Detector {
            params: self.params,
            reference: self.reference.clone(),
            labeller: Labeller::new(),
            window: WindowEstimator::new(),
            defects: self.defects.clone(),
            detections: self.detections.clone(),
            rejected: self.rejected.clone(),
            background: self.background,
            threshold_used: self.threshold_used,
            ceiling: self.ceiling,
            keep_rejected: self.keep_rejected,
            matched: self.matched.clone(),
            psf: self.psf.clone(),
            blob_z: Vec::new(),
            blob_peak: Vec::new(),
            free_peaks: Vec::new(),
            active_blobs: Vec::new(),
        }
    }

    /// Whether rejected proposals are kept for inspection (default true).
    pub fn set_keep_rejected(&mut self, keep: bool) {
        self.keep_rejected = keep;
    }

    /// The reference patch.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// Background estimate of the last frame (zero with a fixed threshold).
    pub fn background(&self) -> Background {
        self.background
    }

    /// Threshold applied to the last frame.
    pub fn threshold_used(&self) -> u8 {
        self.threshold_used
    }

    /// The sensor's ceiling as learned so far: the highest blob peak of any frame (255 once
    /// anything saturated an 8-bit sensor; lower for a camera scaled to fewer levels).
    pub fn ceiling(&self) -> u8 {
        self.ceiling
    }

    /// Rejected proposals of the last frame.
    pub fn rejected(&self) -> &[Rejected] {
        &self.rejected
    }

    /// Detections of the last frame.
    pub fn detections(&self) -> &[Detection] {
        &self.detections
    }

    /// The defect pixels learned so far (robust window only).
    pub fn defects(&self) -> Option<&DefectMap> {
        self.defects.as_ref()
    }

    /// Takes the detection `d` of the last frame, made by a track that named a beacon, into the
    /// estimate of the point-spread function ([`crate::psf`]) when it is bright, small, whole
    /// and unsaturated. Returns whether it was taken.
    pub fn learn_psf(&mut self, frame: &Frame<'_>, d: &Detection) -> bool {
        let Some(mf) = self.matched.as_ref() else {
            return false;
        };
        if d.snr.is_nan()
            || d.snr < psf::MIN_Z
            || d.saturated
            || !d.oriented
            || d.blob.box_area() > 81
        {
            return false;
        }
        let bg = mf.background_at(d.x.round() as u32, d.y.round() as u32);
        match psf::fit_width(frame, d.x, d.y, bg) {
            Some(s) => {
                self.psf.observe(s);
                true
            }
            None => false,
        }
    }

    /// The estimate of the point-spread function (blobs of named beacons taken so far).
    pub fn psf(&self) -> &PsfEstimator {
        &self.psf
    }

    /// The matched filter (its last frame's peaks, background and noise), when it is used.
    pub fn matched(&self) -> Option<&MatchedFilter> {
        self.matched.as_ref()
    }

    /// The first row of the last frame that was not labelled because the frame had too many
    /// components ([`crate::label::MAX_RUNS`]), if any.
    pub fn truncated_at(&self) -> Option<u32> {
        self.labeller.truncated_at()
    }

    /// Runs detection on one frame.
    pub fn detect(&mut self, frame: &Frame<'_>) -> &[Detection] {
        self.detections.clear();
        self.rejected.clear();
        let thr = match self.params.threshold {
            Threshold::Fixed(t) => {
                self.background = Background::default();
                t
            }
            Threshold::Adaptive {
                k_sigma,
                min_contrast,
            } => {
                self.background = estimate_background(frame);
                let b = self.background;
                (b.level + (k_sigma * b.sigma).max(min_contrast))
                    .floor()
                    .clamp(0.0, 254.0) as u8
            }
        };
        self.threshold_used = thr;
        let p = self.params;
        self.labeller.label(frame, thr);
        let bg = self.background;
        if let Some(map) = self.defects.as_mut() {
            map.observe(frame, self.labeller.blobs(), bg.level, bg.sigma, thr);
        }
        let expanded = matches!(p.window, MomentWindow::Expanded { .. });
        if expanded {
            let top = self
                .labeller
                .blobs()
                .iter()
                .map(|b| b.peak)
                .max()
                .unwrap_or(0);
            self.ceiling = self.ceiling.max(top);
        }
        if let Some(mf) = self.matched.as_mut() {
            // The kernel follows the PSF measured so far (a change of 5 % or more).
            if let Some(s) = self.psf.sigma() {
                if (s / mf.psf_sigma() - 1.0).abs() >= PSF_CHANGE {
                    mf.set_psf_sigma(s);
                }
            }
            mf.run(frame, bg.sigma);
            assign_peaks(
                mf,
                &self.labeller,
                &mut self.blob_z,
                &mut self.blob_peak,
                &mut self.free_peaks,
                &mut self.active_blobs,
            );
        }
        let ceiling = self.ceiling;
        let nblobs = self.labeller.blobs().len();
        for index in 0..nblobs {
            let blob = self.labeller.blobs()[index];
            let area = blob.box_area();
            let too_large = area > p.max_box_area
                && !(expanded
                    && area <= p.max_box_area.saturating_mul(SATURATED_AREA_FACTOR)
                    && blob.peak >= ceiling
                    && plateau_pixels(frame, &blob, ceiling) >= PLATEAU_PIXELS);
            let z = self.matched.as_ref().map(|_| self.blob_z[index]);
            // A small blob (the size of a point source's core: where noise at the pixel
            // threshold makes blobs) must reach the filter's threshold too, unless it is in
            // the border margin the filter does not cover; no peak at all is below the
            // candidates'. Larger blobs are above the noise by their size alone.
            let faint = match (z, self.matched.as_ref()) {
                (Some(z), Some(mf)) => {
                    area <= POINT_BOX_AREA
                        && !near_border(&blob, mf, frame)
                        && (z.is_nan() || f64::from(z) < mf.detection_z())
                }
                _ => false,
            };
            let reject = if area < p.min_box_area || too_large {
                Some(Rejection::Area(area))
            } else if blob.pixels < p.min_pixels {
                Some(Rejection::Pixels(blob.pixels))
            } else if faint {
                Some(Rejection::Faint(f64::from(z.unwrap_or(f32::NAN))))
            } else {
                None
            };
            if let Some(reason) = reject {
                // Too few pixels above the threshold for a component, but a point source by
                // the filter: it is detected as one.
                let small = matches!(reason, Rejection::Pixels(_))
                    || matches!(reason, Rejection::Area(a) if a < p.min_box_area);
                if let (true, Some(k)) = (small, self.blob_peak.get(index).copied().flatten()) {
                    if let Some(pk) = self.matched.as_ref().map(|m| m.peaks()[k]) {
                        self.free_peaks.push(pk);
                        continue;
                    }
                }
                if self.keep_rejected {
                    self.rejected.push(Rejected { blob, reason });
                }
                continue;
            }
            let hint = self.point_hint(index, &blob);
            let result = self.estimate(frame, &blob, index, hint.as_ref(), ceiling);
            match result {
                Ok(mut d) => {
                    if let Some(z) = z.filter(|z| z.is_finite()) {
                        d.snr = f64::from(z);
                    }
                    self.detections.push(d)
                }
                Err(reason) if self.keep_rejected => self.rejected.push(Rejected { blob, reason }),
                Err(_) => {}
            }
        }
        if let Some(mf) = self.matched.as_ref() {
            let det_z = mf.detection_z() as f32;
            let half = faint_half_size(mf.psf_sigma());
            for k in 0..self.free_peaks.len() {
                let pk = self.free_peaks[k];
                if pk.z < det_z {
                    continue;
                }
                let blob = synthetic_blob(frame, &pk, half, bg.sigma);
                let hint = PointHint {
                    x: f64::from(pk.sx),
                    y: f64::from(pk.sy),
                    background: Some(f64::from(pk.background)),
                };
                match self.estimate(frame, &blob, usize::MAX, Some(&hint), ceiling) {
                    Ok(mut d) => {
                        d.snr = f64::from(pk.z);
                        self.detections.push(d);
                    }
                    Err(reason) if self.keep_rejected => {
                        self.rejected.push(Rejected { blob, reason })
                    }
                    Err(_) => {}
                }
            }
        }
        &self.detections
    }

    /// The matched filter's hint for the `index`-th component when it is small (a box of at
    /// most [`POINT_BOX_AREA`] pixels): the filter's peak, a better centre for the moments'
    /// weights than the centroid of the blob's few pixels above the threshold.
    fn point_hint(&self, index: usize, blob: &Blob) -> Option<PointHint> {
        if blob.box_area() > POINT_BOX_AREA {
            return None;
        }
        let mf = self.matched.as_ref()?;
        let k = self.blob_peak.get(index).copied().flatten()?;
        let pk = mf.peaks()[k];
        Some(PointHint {
            x: f64::from(pk.sx),
            y: f64::from(pk.sy),
            background: None,
        })
    }

    /// The detection of `blob` (the `index`-th component, or [`usize::MAX`] for a point
    /// source found by the matched filter alone): box or window moments.
    fn estimate(
        &mut self,
        frame: &Frame<'_>,
        blob: &Blob,
        index: usize,
        point: Option<&PointHint>,
        ceiling: u8,
    ) -> Result<Detection, Rejection> {
        let p = self.params;
        let bg = self.background;
        match p.window {
            MomentWindow::Box => box_detection(frame, blob, &self.reference, p),
            MomentWindow::Expanded { margin } => {
                let shape_distance = shape_test(frame, blob, &self.reference, p)?;
                let ctx = WindowContext {
                    labeller: &self.labeller,
                    defects: self.defects.as_ref(),
                    margin,
                    level: bg.level,
                    sigma: bg.sigma,
                    min_pixels: p.min_pixels,
                    ceiling,
                };
                let e = self
                    .window
                    .estimate(frame, blob, index, point, &ctx)
                    .map_err(rejection)?;
                Ok(Detection::from_estimate(&e, blob, shape_distance))
            }
        }
    }
}

/// Whether the filter may have no peak at `blob`: its brightest pixel within two pixels of
/// the margin along the border where no response is computed.
fn near_border(blob: &Blob, mf: &MatchedFilter, frame: &Frame<'_>) -> bool {
    let m = mf.radius() as u32 + 3;
    blob.peak_x < m
        || blob.peak_y < m
        || blob.peak_x + m >= frame.width
        || blob.peak_y + m >= frame.height
}

/// Half the side of the box given to a point source found by the matched filter alone: the
/// PSF's core (1.5 sigma), at least one pixel.
fn faint_half_size(sigma: f64) -> u32 {
    (1.5 * sigma).round().max(1.0) as u32
}

/// The component statistics of a point source found by the matched filter alone: a box of
/// `2 half + 1` px around its peak, its pixels above the local background by twice the
/// pixel noise (at least one), their sums.
fn synthetic_blob(frame: &Frame<'_>, pk: &Peak, half: u32, pixel_sigma: f64) -> Blob {
    let x0 = pk.x.saturating_sub(half);
    let y0 = pk.y.saturating_sub(half);
    let x1 = (pk.x + half).min(frame.width - 1);
    let y1 = (pk.y + half).min(frame.height - 1);
    let cut = f64::from(pk.background) + 2.0 * pixel_sigma;
    let mut b = Blob {
        x0,
        y0,
        x1,
        y1,
        pixels: 0,
        sum: 0,
        sum_x: 0,
        sum_y: 0,
        peak: 0,
        peak_x: pk.x,
        peak_y: pk.y,
    };
    for y in y0..=y1 {
        let row = frame.row(y);
        for x in x0..=x1 {
            let v = row[x as usize];
            if f64::from(v) > cut {
                b.pixels += 1;
                b.sum += u64::from(v);
                b.sum_x += u64::from(x) * u64::from(v);
                b.sum_y += u64::from(y) * u64::from(v);
            }
            if v > b.peak {
                b.peak = v;
                b.peak_x = x;
                b.peak_y = y;
            }
        }
    }
    b.pixels = b.pixels.max(1);
    b
}

/// Gives each labelled component the largest `z` of the filter's peaks on or next to its
/// pixels (NaN where none), and lists the peaks that belong to no component and stand clear of
/// every component's box by a guard of twice the kernel's radius (the skirt of a bright
/// component's response carries noise peaks of high `z` that are no sources of their own).
fn assign_peaks(
    mf: &MatchedFilter,
    lab: &Labeller,
    blob_z: &mut Vec<f32>,
    blob_peak: &mut Vec<Option<usize>>,
    free: &mut Vec<Peak>,
    active: &mut Vec<usize>,
) {
    let blobs = lab.blobs();
    blob_z.clear();
    blob_z.resize(blobs.len(), f32::NAN);
    blob_peak.clear();
    blob_peak.resize(blobs.len(), None);
    free.clear();
    let guard = 2 * mf.radius() as u32 + 1;
    // Components sorted by their top row (the labeller's order), swept with the peaks.
    let mut next = 0usize;
    active.clear();
    for (k, pk) in mf.peaks().iter().enumerate() {
        let mut owner = None;
        for r in lab.runs_in_rows(pk.y.saturating_sub(1), pk.y + 1) {
            if pk.x + 1 >= r.x0 && pk.x <= r.x1 + 1 {
                owner = Some(r.blob as usize);
                if r.y == pk.y && pk.x >= r.x0 && pk.x <= r.x1 {
                    break;
                }
            }
        }
        if let Some(b) = owner {
            let z = &mut blob_z[b];
            if !(z.is_finite() && *z >= pk.z) {
                *z = pk.z;
                blob_peak[b] = Some(k);
            }
            continue;
        }
        while next < blobs.len() && blobs[next].y0 <= pk.y + guard {
            active.push(next);
            next += 1;
        }
        active.retain(|&b| blobs[b].y1 + guard >= pk.y);
        let clear = active.iter().all(|&b| {
            let bl = &blobs[b];
            pk.x + guard < bl.x0 || pk.x > bl.x1 + guard
        });
        if clear {
            free.push(*pk);
        }
    }
}

fn rejection(e: NoEstimate) -> Rejection {
    match e {
        NoEstimate::Empty => Rejection::Empty,
        NoEstimate::Defect => Rejection::Defect,
    }
}

/// The paper's Hu test on the blob's box: the distance, or the rejection. NaN when the test
/// is off.
fn shape_test(
    frame: &Frame<'_>,
    blob: &Blob,
    reference: &Reference,
    p: DetectParams,
) -> Result<f64, Rejection> {
    let Some(max) = p.max_shape_distance else {
        return Ok(f64::NAN);
    };
    let (w, h) = (blob.width() as usize, blob.height() as usize);
    let step = frame.step as usize;
    let patch = &frame.data[blob.y0 as usize * step + blob.x0 as usize..];
    hu_test(&Moments::of_patch(patch, w, h, step), reference, max)
}

impl Detection {
    /// The detection of `blob` with the position and orientation of `e`.
    fn from_estimate(e: &Estimate, blob: &Blob, shape_distance: f64) -> Detection {
        Detection {
            x: e.x,
            y: e.y,
            blob: *blob,
            theta: e.theta,
            anisotropy: e.anisotropy,
            oriented: e.oriented,
            saturated: e.saturated,
            snr: e.snr,
            shape_distance,
        }
    }
}

/// The Hu distance of box moments `m` to the reference if it is below `max`.
fn hu_test(m: &Moments, reference: &Reference, max: f64) -> Result<f64, Rejection> {
    let d = match_shapes_i1(&m.hu(), &reference.hu);
    // NaN-safe: only a distance strictly below the limit passes.
    if d < max {
        Ok(d)
    } else {
        Err(Rejection::Shape(d))
    }
}

/// The paper's detection: Hu test and orientation from the same box moments.
fn box_detection(
    frame: &Frame<'_>,
    blob: &Blob,
    reference: &Reference,
    p: DetectParams,
) -> Result<Detection, Rejection> {
    let e = box_estimate(frame, blob).map_err(rejection);
    // The Hu test comes first, as in the paper (an empty box fails it too).
    let m = e.map(|e| e.moments).unwrap_or_default();
    let shape_distance = match p.max_shape_distance {
        Some(max) => hu_test(&m, reference, max)?,
        None => f64::NAN,
    };
    let e = e?;
    Ok(Detection::from_estimate(&e, blob, shape_distance))
}

/// Pixels of the blob's box at or above `ceiling`.
fn plateau_pixels(frame: &Frame<'_>, blob: &Blob, ceiling: u8) -> u32 {
    (blob.y0..=blob.y1)
        .map(|y| {
            let row = &frame.row(y)[blob.x0 as usize..=blob.x1 as usize];
            row.iter().filter(|&&v| v >= ceiling).count() as u32
        })
        .sum()
}

/// Estimates the background level (median) and noise (from the lower half of the histogram,
/// which beacons and glints do not reach) on a sparse grid of about 8192 pixels.
pub fn estimate_background(frame: &Frame<'_>) -> Background {
    let (w, h) = (frame.width as usize, frame.height as usize);
    if w == 0 || h == 0 {
        return Background::default();
    }
    let stride = ((w * h / BG_SAMPLES) as f64).sqrt().max(1.0) as usize;
    let mut hist = [0u32; 256];
    let mut n = 0u32;
    // Offset odd rows so that the grid does not alias with column patterns.
    for (k, y) in (stride / 2..h).step_by(stride).enumerate() {
        let row = frame.row(y as u32);
        let off = if k % 2 == 1 { stride / 2 } else { 0 };
        for &v in row.iter().skip(off).step_by(stride) {
            hist[v as usize] += 1;
            n += 1;
        }
    }
    let quantile = |q: f64| -> f64 {
        let target = (q * f64::from(n)).max(1.0);
        let mut acc = 0.0;
        for (v, &c) in hist.iter().enumerate() {
            let next = acc + f64::from(c);
            if next >= target {
                // Interpolate inside the bin so quantised dark images still give a spread.
                let frac = if c > 0 {
                    (target - acc) / f64::from(c)
                } else {
                    0.0
                };
                return v as f64 - 0.5 + frac;
            }
            acc = next;
        }
        255.0
    };
    let median = quantile(0.5);
    // For a Gaussian, the 50 % - 15.87 % quantile gap is one standard deviation.
    let sigma = (median - quantile(0.1587)).max(0.3);
    Background {
        level: median.max(0.0),
        sigma,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame<'a>(w: u32, h: u32, px: &'a [u8]) -> Frame<'a> {
        Frame::new_checked(0, 0, w, h, w, px).unwrap()
    }

    /// Draws symbol `one` (or `zero`) at (x, y) as a 4x4 group pattern `scale` px per group.
    fn draw(px: &mut [u8], w: usize, x: usize, y: usize, one: bool, v: u8) {
        let p = beacon_core::Symbol::from_bit(one).pattern();
        for (r, row) in p.iter().enumerate() {
            for (c, &on) in row.iter().enumerate() {
                if on {
                    px[(y + r) * w + x + c] = v;
                }
            }
        }
    }

    #[test]
    fn paper_detector_finds_symbols_and_their_orientation() {
        let (w, h) = (40usize, 20usize);
        let mut px = vec![0u8; w * h];
        draw(&mut px, w, 5, 5, true, 200);
        draw(&mut px, w, 25, 8, false, 200);
        // A 1-pixel speck (box area 1) and a long bar (shape mismatch).
        px[2 * w + 35] = 100;
        for x in 10..30 {
            px[17 * w + x] = 90;
        }
        let mut d = Detector::new(DetectParams::paper(), Reference::default());
        let f = frame(w as u32, h as u32, &px);
        let dets = d.detect(&f).to_vec();
        assert_eq!(dets.len(), 2, "{:?}", d.rejected());
        assert!(dets[0].bit() && !dets[1].bit());
        assert!((dets[0].x - 6.5).abs() < 1e-9 && (dets[0].y - 6.5).abs() < 1e-9);
        let reasons: Vec<_> = d.rejected().iter().map(|r| r.reason).collect();
        assert!(reasons.contains(&Rejection::Area(1)));
        assert!(reasons
            .iter()
            .any(|r| matches!(r, Rejection::Shape(_)) || *r == Rejection::Area(20)));
    }

    #[test]
    fn robust_window_sees_the_halo() {
        // A 2x2 core above threshold with a diagonal halo below it.
        #[rustfmt::skip]
        let px: Vec<u8> = vec![
            2, 2, 2, 2, 2, 2, 2, 2,
            2, 4, 3, 2, 2, 2, 2, 2,
            2, 3, 9, 8, 2, 2, 2, 2,
            2, 2, 8, 9, 3, 2, 2, 2,
            2, 2, 2, 3, 4, 2, 2, 2,
            2, 2, 2, 2, 2, 2, 2, 2,
            2, 2, 2, 2, 2, 2, 2, 2,
        ];
        let f = frame(8, 7, &px);
        let mut d = Detector::new(DetectParams::robust(), Reference::default());
        let dets = d.detect(&f).to_vec();
        assert_eq!(dets.len(), 1, "{:?}", d.rejected());
        assert!(dets[0].anisotropy > 0.1, "{:?}", dets[0]);
        assert_eq!(d.background().level.round(), 2.0);
    }

    #[test]
    fn background_estimate_follows_level_and_noise() {
        let (w, h) = (400usize, 300usize);
        let mut state = 7u64;
        let px: Vec<u8> = (0..w * h)
            .map(|_| {
                // Sum of uniforms: roughly Gaussian with sigma 3 around 20.
                let mut s = 0.0;
                for _ in 0..12 {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    s += (state >> 11) as f64 / (1u64 << 53) as f64;
                }
                (20.0 + 3.0 * (s - 6.0)).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        let b = estimate_background(&frame(w as u32, h as u32, &px));
        assert!((b.level - 20.0).abs() < 0.5, "{b:?}");
        assert!((b.sigma - 3.0).abs() < 0.5, "{b:?}");
    }

    /// A far beacon showing symbol `one`: a 5x5 diagonal with its halo, top-left corner at
    /// `(x, y)`, on a background of 2.
    fn far_beacon(px: &mut [u8], w: usize, x: usize, y: usize, one: bool) {
        #[rustfmt::skip]
        const ONE: [[u8; 5]; 5] = [
            [30, 12,  3,  2,  2],
            [12, 40, 14,  3,  2],
            [ 3, 14, 40, 14,  3],
            [ 2,  3, 14, 40, 12],
            [ 2,  2,  3, 12, 30],
        ];
        for (r, row) in ONE.iter().enumerate() {
            for c in 0..5 {
                px[(y + r) * w + x + c] = if one { row[c] } else { row[4 - c] };
            }
        }
    }

    fn robust() -> Detector {
        Detector::new(DetectParams::robust(), Reference::default())
    }

    /// Detects in `f` and returns the detection nearest to `(x, y)`.
    fn detect_near(d: &mut Detector, f: &Frame<'_>, x: f64, y: f64) -> Detection {
        d.detect(f);
        near(d, x, y)
    }

    /// The robust detection nearest to `(x, y)`.
    fn near(d: &Detector, x: f64, y: f64) -> Detection {
        *d.detections()
            .iter()
            .min_by(|a, b| {
                (a.x - x)
                    .hypot(a.y - y)
                    .total_cmp(&(b.x - x).hypot(b.y - y))
            })
            .expect("a detection")
    }

    #[test]
    fn a_hot_pixel_beside_a_blob_stays_out_of_its_window() {
        let (w, h) = (16usize, 12usize);
        for one in [true, false] {
            let mut clean = vec![2u8; w * h];
            far_beacon(&mut clean, w, 4, 4, one);
            let mut hot = clean.clone();
            // Two columns right of the blob's box, inside the window's margin.
            hot[6 * w + 10] = 65;
            let (mut a, mut b) = (robust(), robust());
            let want = detect_near(&mut a, &frame(w as u32, h as u32, &clean), 6.0, 6.0);
            b.detect(&frame(w as u32, h as u32, &hot));
            // The hot pixel is a component of its own (too small to be a detection) and
            // leaves the beacon's estimate exactly as it is without it.
            assert_eq!(b.detections().len(), 1);
            let got = near(&b, 6.0, 6.0);
            assert!(
                got.oriented && got.bit() == one && (got.anisotropy > 0.2) == one,
                "{got:?}"
            );
            assert_eq!(
                (got.x, got.y, got.anisotropy, got.theta),
                (want.x, want.y, want.anisotropy, want.theta)
            );
        }
    }

    #[test]
    fn a_neighbouring_component_inside_the_window_is_left_out() {
        let (w, h) = (16usize, 12usize);
        let mut clean = vec![2u8; w * h];
        far_beacon(&mut clean, w, 4, 4, true);
        let mut busy = clean.clone();
        // Another light up and to the right (where it would pull the moments towards
        // symbol `0`), one pixel apart from the blob: inside its window.
        for (x, y, v) in [(9, 2, 90), (10, 2, 70), (9, 3, 80), (10, 3, 60)] {
            busy[y * w + x] = v;
        }
        let mut a = robust();
        a.detect(&frame(w as u32, h as u32, &clean));
        let want = near(&a, 6.0, 6.0);
        let mut b = robust();
        b.detect(&frame(w as u32, h as u32, &busy));
        assert_eq!(b.detections().len(), 2, "{:?}", b.rejected());
        let got = near(&b, 6.0, 6.0);
        assert_eq!(
            (got.x, got.y, got.anisotropy),
            (want.x, want.y, want.anisotropy)
        );
        assert!(got.bit());
        // The light itself is measured without the beacon's pixels either (only the faint
        // halo below the threshold is shared).
        let other = near(&b, 9.5, 2.5);
        let (cx, cy) = other.blob.centroid();
        assert!(
            (other.x - cx).abs() < 0.02 && (other.y - cy).abs() < 0.02,
            "{other:?}"
        );
    }

    #[test]
    fn a_hot_pixel_merged_into_a_blob_is_learned_and_repaired() {
        let (w, h) = (16usize, 12usize);
        let hot = (9usize, 6usize);
        // Frames: the blob one column left of its place (the hot pixel a component of its
        // own) until the defect is learned, then in its place, touching the hot pixel.
        let render = |k: u32, with_hot: bool| {
            let mut px = vec![2u8; w * h];
            let x = if k < crate::defects::LEARN_FRAMES + 5 {
                3
            } else {
                4
            };
            far_beacon(&mut px, w, x, 4, (k / 7).is_multiple_of(2));
            if with_hot {
                px[hot.1 * w + hot.0] = 65;
            }
            px
        };
        let mut lab = Labeller::new();
        assert_eq!(
            lab.label(&frame(w as u32, h as u32, &render(0, true)), 4)
                .len(),
            2
        );
        let late = crate::defects::LEARN_FRAMES + 20;
        assert_eq!(
            lab.label(&frame(w as u32, h as u32, &render(late, true)), 4)
                .len(),
            1
        );

        let mut learned = robust();
        for k in 0..late {
            learned.detect(&frame(w as u32, h as u32, &render(k, true)));
        }
        assert!(learned
            .defects()
            .unwrap()
            .is_defect(hot.0 as u32, hot.1 as u32));
        assert_eq!(learned.defects().unwrap().len(), 1);
        let mut fresh = robust();
        let mut clean = robust();
        for k in late..late + 14 {
            let (wu, hu) = (w as u32, h as u32);
            let got = detect_near(&mut learned, &frame(wu, hu, &render(k, true)), 7.0, 6.0);
            let naive = detect_near(&mut fresh, &frame(wu, hu, &render(k, true)), 7.0, 6.0);
            let want = detect_near(&mut clean, &frame(wu, hu, &render(k, false)), 7.0, 6.0);
            assert_eq!(got.bit(), want.bit());
            // Repaired from its neighbours, the defect changes the estimate by a hair; left
            // in, it pulls it many times as far.
            let (err, naive_err) = (
                (got.anisotropy - want.anisotropy).abs(),
                (naive.anisotropy - want.anisotropy).abs(),
            );
            assert!(
                err < 0.01 && naive_err > 10.0 * err,
                "{k}: {err} vs {naive_err}"
            );
            assert!((got.x - want.x).abs() < 0.05, "{got:?} {want:?}");
        }
    }

    #[test]
    fn a_blob_of_defect_pixels_is_rejected() {
        let (w, h) = (12usize, 10usize);
        let mut d = robust();
        let mut px = vec![2u8; w * h];
        px[5 * w + 6] = 70;
        for _ in 0..crate::defects::LEARN_FRAMES {
            d.detect(&frame(w as u32, h as u32, &px));
        }
        // Now a dim neighbour joins it above the threshold: two pixels, one of them a defect.
        px[5 * w + 7] = 9;
        d.detect(&frame(w as u32, h as u32, &px));
        assert!(d.detections().is_empty(), "{:?}", d.detections());
        assert_eq!(
            d.rejected().iter().map(|r| r.reason).collect::<Vec<_>>(),
            vec![Rejection::Defect]
        );
    }

    #[test]
    fn a_blob_cut_by_the_border_gives_no_orientation() {
        let (w, h) = (16usize, 11usize);
        for (x, oriented) in [
            (0usize, false),
            (1, false),
            (2, true),
            (9, true),
            (10, false),
            (11, false),
        ] {
            let mut px = vec![2u8; w * h];
            far_beacon(&mut px, w, x, 3, true);
            let mut d = robust();
            d.detect(&frame(w as u32, h as u32, &px));
            let det = near(&d, x as f64 + 2.0, 5.0);
            assert_eq!(det.oriented, oriented, "x {x}");
            assert_eq!(det.oriented_bit(), oriented.then_some(true), "x {x}");
            if !oriented {
                assert_eq!((det.theta, det.anisotropy), (0.0, 0.0));
            }
            // The paper's box flags it too where the blob itself touches the border, but
            // keeps the box's orientation as the paper computes it.
            let mut p = Detector::new(DetectParams::paper(), Reference::default());
            let mut big = px.clone();
            for v in big.iter_mut() {
                *v = v.saturating_sub(2).saturating_mul(5);
            }
            p.detect(&frame(w as u32, h as u32, &big));
            if let Some(b) = p.detections().first() {
                assert_eq!(b.oriented, x > 0 && x < 11, "paper x {x}");
                assert!(b.theta > 0.0);
            }
        }
    }

    /// A near beacon rendered `scale` pixels per LED group: lit groups saturate at 255, with
    /// a one-pixel rim of 120 around them and charge blooming `bloom` pixels up and down
    /// each saturated column.
    fn saturated_beacon(one: bool, scale: usize, bloom: usize) -> (usize, usize, Vec<u8>) {
        let side = 4 * scale;
        let (w, h) = (side + 12, side + 2 * bloom + 12);
        let (x0, y0) = (6, bloom + 6);
        let mut px = vec![2u8; w * h];
        let p = beacon_core::Symbol::from_bit(one).pattern();
        let lit = |x: usize, y: usize| {
            (x0..x0 + side).contains(&x)
                && (y0..y0 + side).contains(&y)
                && p[(y - y0) / scale][(x - x0) / scale]
        };
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                if lit(x, y) {
                    px[y * w + x] = 255;
                } else if (0..3).any(|dy| (0..3).any(|dx| lit(x + dx - 1, y + dy - 1))) {
                    px[y * w + x] = 120;
                }
            }
        }
        for x in 0..w {
            let col: Vec<usize> = (0..h).filter(|&y| px[y * w + x] == 255).collect();
            if let (Some(&top), Some(&bottom)) = (col.first(), col.last()) {
                for k in 1..=bloom {
                    px[(top - k) * w + x] = 255;
                    px[(bottom + k) * w + x] = 255;
                }
            }
        }
        (w, h, px)
    }

    #[test]
    fn a_saturated_blob_keeps_its_orientation() {
        // A literal plateau: symbol `1` at one pixel a group, every lit pixel at 255.
        #[rustfmt::skip]
        let px: Vec<u8> = vec![
            2,   2,   2,   2,   2,   2,   2,   2,   2,
            2,   2,   2,   2,   2,   2,   2,   2,   2,
            2,   2, 255, 255, 120,   2,   2,   2,   2,
            2,   2, 255, 255, 255, 120,   2,   2,   2,
            2,   2, 120, 255, 255, 255, 120,   2,   2,
            2,   2,   2, 120, 255, 255, 255,   2,   2,
            2,   2,   2,   2, 120, 255, 255,   2,   2,
            2,   2,   2,   2,   2,   2,   2,   2,   2,
            2,   2,   2,   2,   2,   2,   2,   2,   2,
        ];
        let mut d = robust();
        d.detect(&frame(9, 9, &px));
        let det = near(&d, 4.5, 4.5);
        assert!(
            det.saturated && det.oriented && det.anisotropy > 0.2,
            "{det:?}"
        );
        assert_eq!(d.ceiling(), 255);
        // Larger and blooming: the box outgrows the paper's area limit (400) and is kept
        // because it is saturated; both symbols keep their sign.
        for one in [true, false] {
            for (scale, bloom) in [(2, 0), (3, 4), (4, 12)] {
                let (w, h, px) = saturated_beacon(one, scale, bloom);
                let mut d = robust();
                d.detect(&frame(w as u32, h as u32, &px));
                let det = near(&d, w as f64 / 2.0, h as f64 / 2.0);
                assert!(det.saturated, "{det:?}");
                assert_eq!(det.bit(), one, "scale {scale} bloom {bloom}: {det:?}");
                assert!(
                    det.anisotropy.abs() > 0.1,
                    "scale {scale} bloom {bloom}: {det:?}"
                );
                if bloom == 12 {
                    assert!(det.blob.box_area() > 400);
                }
            }
        }
        // As large but below the ceiling the detector has seen (255), a blob is refused.
        let (w, h, px) = saturated_beacon(true, 4, 12);
        let dim: Vec<u8> = px.iter().map(|&v| if v == 255 { 200 } else { v }).collect();
        let mut d = robust();
        d.detect(&frame(w as u32, h as u32, &px));
        assert_eq!(d.detections().len(), 1);
        d.detect(&frame(w as u32, h as u32, &dim));
        assert!(d.detections().is_empty(), "{:?}", d.detections());
        assert!(matches!(d.rejected()[0].reason, Rejection::Area(a) if a > 400));
    }

    #[test]
    fn frames_without_pixels_never_reach_the_detector() {
        // The frame of issue 13 (width 0, height 2^32 - 1, no data) and an empty one are refused
        // where frames are made, so the detector only ever sees frames with pixels.
        assert!(Frame::new_checked(0, 0, 0, u32::MAX, 0, &[]).is_err());
        assert!(Frame::new_checked(1, 0, 9, 0, 9, &[]).is_err());
        for params in [DetectParams::paper(), DetectParams::robust()] {
            let mut d = Detector::new(params, Reference::default());
            assert!(d
                .detect(&Frame::new_checked(2, 0, 1, 1, 1, &[0]).unwrap())
                .is_empty());
        }
    }

    proptest::proptest! {
        /// Any small frame sequence, odd sizes and saturated pixels included: no panic, every
        /// detection inside the frame with finite numbers.
        #[test]
        fn small_arbitrary_frames_are_harmless(
            w in 1u32..14,
            h in 1u32..14,
            seed in proptest::prelude::any::<u64>(),
            frames in 1usize..40,
        ) {
            let mut state = seed | 1;
            let mut next = move || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            let mut px = vec![0u8; (w * h) as usize];
            let mut dets = [Detector::new(DetectParams::paper(), Reference::default()), robust()];
            for k in 0..frames {
                for p in px.iter_mut() {
                    let r = next();
                    *p = match r % 8 { 0 => 255, 1 | 2 => (r >> 8) as u8, _ => 2 + (r >> 16) as u8 % 3 };
                }
                let f = Frame::new_checked(k, k as u64, w, h, w, &px).unwrap();
                for d in dets.iter_mut() {
                    for det in d.detect(&f) {
                        proptest::prop_assert!(det.x >= -0.5 && det.x <= f64::from(w) - 0.5, "{det:?}");
                        proptest::prop_assert!(det.y >= -0.5 && det.y <= f64::from(h) - 0.5, "{det:?}");
                        proptest::prop_assert!(det.theta.is_finite() && det.anisotropy.is_finite());
                        proptest::prop_assert!(det.oriented || (det.theta == 0.0 && det.anisotropy == 0.0) || det.snr.is_nan());
                    }
                }
            }
        }
    }
}
