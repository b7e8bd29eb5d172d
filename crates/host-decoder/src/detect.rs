//! Beacon detection in one frame: threshold, components, size and shape tests, orientation.
//!
//! The paper's detector ([`DetectParams::paper`]) binarises at a fixed threshold, keeps
//! components whose bounding box area `w*h` lies in `[3, 400]`, compares the Hu invariants of
//! the grayscale box with a [`Reference`] patch (`D < 0.2`) and takes the orientation from the
//! central moments of the box. The robust detector ([`DetectParams::robust`]) estimates the
//! background level and noise of every frame from a sparse sample of its pixels, sets the
//! threshold a few noise widths above it, and computes the moments in a window a little larger
//! than the blob with the local background removed, so that halo pixels below the threshold
//! still inform the orientation; it leaves the shape decision to the temporal signature of the
//! track (a beacon's orientation flips with its line code, a glint's does not).

use crate::label::{Blob, Labeller};
use crate::moments::{anisotropy, match_shapes_i1, orientation, Moments};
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
    /// The bounding box grown by `margin` pixels on each side, local background removed.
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
    /// Largest bounding-box area `w*h`.
    pub max_box_area: u32,
    /// Smallest number of foreground pixels.
    pub min_pixels: u32,
    /// Hu-moment shape test: largest distance to the reference, `None` to skip the test.
    pub max_shape_distance: Option<f64>,
    /// Orientation window.
    pub window: MomentWindow,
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
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejection::Area(a) => write!(f, "box area {a}"),
            Rejection::Pixels(n) => write!(f, "{n} px"),
            Rejection::Shape(d) => write!(f, "shape D {d:.3}"),
            Rejection::Empty => write!(f, "empty window"),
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
#[derive(Debug)]
pub struct Detector {
    params: DetectParams,
    reference: Reference,
    labeller: Labeller,
    detections: Vec<Detection>,
    rejected: Vec<Rejected>,
    ring: Vec<u8>,
    background: Background,
    threshold_used: u8,
    keep_rejected: bool,
}

/// Samples per frame for the background estimate (a sparse grid).
const BG_SAMPLES: usize = 8192;

impl Detector {
    /// A detector with the given parameters and reference patch.
    pub fn new(params: DetectParams, reference: Reference) -> Detector {
        Detector {
            params,
            reference,
            labeller: Labeller::new(),
            detections: Vec::with_capacity(256),
            rejected: Vec::with_capacity(1024),
            ring: Vec::with_capacity(1024),
            background: Background::default(),
            threshold_used: 0,
            keep_rejected: true,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &DetectParams {
        &self.params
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

    /// Rejected proposals of the last frame.
    pub fn rejected(&self) -> &[Rejected] {
        &self.rejected
    }

    /// Detections of the last frame.
    pub fn detections(&self) -> &[Detection] {
        &self.detections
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
        let blobs = self.labeller.label(frame, thr);
        for blob in blobs {
            let area = blob.box_area();
            let reject = if area < p.min_box_area || area > p.max_box_area {
                Some(Rejection::Area(area))
            } else if blob.pixels < p.min_pixels {
                Some(Rejection::Pixels(blob.pixels))
            } else {
                None
            };
            if let Some(reason) = reject {
                if self.keep_rejected {
                    self.rejected.push(Rejected {
                        blob: *blob,
                        reason,
                    });
                }
                continue;
            }
            let result = match p.window {
                MomentWindow::Box => box_detection(frame, blob, &self.reference, p),
                MomentWindow::Expanded { margin } => shape_test(frame, blob, &self.reference, p)
                    .and_then(|shape_distance| {
                        window_detection(frame, blob, margin, self.background, &mut self.ring).map(
                            |d| Detection {
                                shape_distance,
                                ..d
                            },
                        )
                    }),
            };
            match result {
                Ok(d) => self.detections.push(d),
                Err(reason) if self.keep_rejected => self.rejected.push(Rejected {
                    blob: *blob,
                    reason,
                }),
                Err(_) => {}
            }
        }
        &self.detections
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

fn box_detection(
    frame: &Frame<'_>,
    blob: &Blob,
    reference: &Reference,
    p: DetectParams,
) -> Result<Detection, Rejection> {
    let (w, h) = (blob.width() as usize, blob.height() as usize);
    let step = frame.step as usize;
    let start = blob.y0 as usize * step + blob.x0 as usize;
    let patch = &frame.data[start..];
    let m = Moments::of_patch(patch, w, h, step);
    let shape_distance = match p.max_shape_distance {
        Some(max) => hu_test(&m, reference, max)?,
        None => f64::NAN,
    };
    let Some((cx, cy)) = m.centroid() else {
        return Err(Rejection::Empty);
    };
    Ok(Detection {
        x: f64::from(blob.x0) + cx,
        y: f64::from(blob.y0) + cy,
        blob: *blob,
        theta: m.orientation(),
        anisotropy: m.anisotropy(),
        snr: f64::NAN,
        shape_distance,
    })
}

fn window_detection(
    frame: &Frame<'_>,
    blob: &Blob,
    margin: u32,
    bg: Background,
    ring: &mut Vec<u8>,
) -> Result<Detection, Rejection> {
    let x0 = blob.x0.saturating_sub(margin);
    let y0 = blob.y0.saturating_sub(margin);
    let x1 = (blob.x1 + margin).min(frame.width - 1);
    let y1 = (blob.y1 + margin).min(frame.height - 1);
    let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
    let step = frame.step as usize;
    let base = y0 as usize * step + x0 as usize;
    let patch = &frame.data[base..];
    // Local background: median of the window's border ring.
    ring.clear();
    for y in 0..h {
        let row = &patch[y * step..y * step + w];
        if y == 0 || y == h - 1 {
            ring.extend_from_slice(row);
        } else {
            ring.push(row[0]);
            ring.push(row[w - 1]);
        }
    }
    let mid = ring.len() / 2;
    let local = if ring.is_empty() {
        bg.level
    } else {
        f64::from(*ring.select_nth_unstable(mid).1)
    };
    let m = Moments::of_patch_with(patch, w, h, step, |v| (f64::from(v) - local).max(0.0));
    let Some((cx, cy)) = m.centroid() else {
        return Err(Rejection::Empty);
    };
    // Second moments weighted by a Gaussian around the centroid, as wide as the blob: the
    // diagonal signal of a far beacon sits within a pixel or two of its centre, while noise
    // in the window's corners would dominate unweighted moments (its lever arm grows as r^2).
    let bw = f64::from(blob.width());
    let bh = f64::from(blob.height());
    let s2 = ((bw * bw + bh * bh) / 24.0).max(0.6);
    let inv = -0.5 / s2;
    let (mut m20, mut m11, mut m02, mut sum) = (0.0, 0.0, 0.0, 0.0);
    for y in 0..h {
        let row = &patch[y * step..y * step + w];
        let dy = y as f64 - cy;
        for (x, &v) in row.iter().enumerate() {
            let dx = x as f64 - cx;
            let g = ((dx * dx + dy * dy) * inv).exp();
            let p = (f64::from(v) - local) * g;
            m20 += p * dx * dx;
            m11 += p * dx * dy;
            m02 += p * dy * dy;
            sum += p;
        }
    }
    let sigma = bg.sigma.max(0.5);
    let snr = sum.max(0.0) / (sigma * (2.0 * std::f64::consts::PI * s2).sqrt());
    Ok(Detection {
        x: f64::from(x0) + cx,
        y: f64::from(y0) + cy,
        blob: *blob,
        theta: orientation(m20, m11, m02),
        anisotropy: anisotropy(m20, m11, m02),
        snr,
        shape_distance: f64::NAN,
    })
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
        let dets = d.detect(&f);
        assert_eq!(dets.len(), 1);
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
}
