//! Blob orientation: which diagonal a detected beacon shows, from the moments of its box (the
//! paper) or of a background-removed window around it that only its own pixels enter.
//!
//! The paper's estimate ([`box_estimate`]) takes the raw central moments of the blob's
//! bounding box, exactly as OpenCV's `cv::moments` does. The robust estimate
//! ([`WindowEstimator`]) grows the box by a margin so that halo pixels below the threshold
//! still inform the orientation, removes the local background (the median of the window's
//! border), and weights the second moments by a Gaussian as wide as the blob. Into that
//! window go only
//!
//! - the blob's own component and the pixels below the threshold: the above-threshold pixels
//!   of *other* components (a neighbouring light, a hot pixel beside the blob) count as
//!   background;
//! - no learned defect ([`crate::defects`]): a defect pixel takes the mean of its usable
//!   edge neighbours, so that a hot pixel inside or beside the blob neither pulls the moments
//!   nor leaves a hole.
//!
//! A blob whose window is cut by the image border gives no orientation (the light may go on
//! beyond the border): its estimate says so and carries zero orientation and anisotropy.
//!
//! Saturated blobs need no special case: a plateau at the sensor's ceiling enters the moments
//! with a flat weight, so their second moments are those of the plateau's *shape* plus its
//! unsaturated rim, which keeps the symbol's diagonal (the plateau of symbol `1` is a band
//! from top-left to bottom-right), while charge that blooms along the columns spreads up and
//! down alike and moves no column's centre.
//!
//! ```
//! use host_decoder::orientation::box_estimate;
//! use beacon_capture::Frame;
//! #[rustfmt::skip]
//! let px = [
//!     0, 0, 0, 0, 0, 0,
//!     0, 9, 9, 0, 0, 0,
//!     0, 9, 9, 9, 0, 0,
//!     0, 0, 9, 9, 9, 0,
//!     0, 0, 0, 9, 9, 0,
//!     0, 0, 0, 0, 0, 0,
//! ];
//! let frame = Frame::new_checked(0, 0, 6, 6, 6, &px).unwrap();
//! let blob = host_decoder::label::Labeller::new().label(&frame, 5)[0];
//! let e = box_estimate(&frame, &blob).unwrap();
//! assert!(e.theta > 0.0 && e.oriented); // symbol `1`
//! // The same blob against the image's edge: no orientation estimate.
//! let edge = Frame::new_checked(0, 0, 5, 4, 6, &px[7..]).unwrap();
//! let blob = host_decoder::label::Labeller::new().label(&edge, 5)[0];
//! assert!(!box_estimate(&edge, &blob).unwrap().oriented);
//! ```

use beacon_capture::Frame;

use crate::defects::DefectMap;
use crate::label::{Blob, Labeller};
use crate::moments::{anisotropy, orientation, Moments};

/// An orientation estimate of one blob.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Intensity centroid, column (full-frame pixels).
    pub x: f64,
    /// Intensity centroid, row.
    pub y: f64,
    /// Orientation in radians, positive for symbol `1`.
    pub theta: f64,
    /// Signed diagonal anisotropy in `[-1, 1]`, positive for symbol `1`.
    pub anisotropy: f64,
    /// Whether `theta` and `anisotropy` estimate the symbol: false when the border cuts the
    /// blob (box estimate) or its window (window estimate).
    pub oriented: bool,
    /// Whether at least three of the blob's pixels reach the sensor's ceiling (window
    /// estimate only).
    pub saturated: bool,
    /// Signal-to-noise ratio of the window's weighted sum (NaN for the box estimate).
    pub snr: f64,
    /// Box moments, for the paper's Hu test (zero for the window estimate).
    pub moments: Moments,
}

/// What the matched filter knows of a small blob ([`crate::matched`]): where its response
/// peaks, which centres the moments' weights (a component's reported position stays its
/// centroid; a point source without a component is placed at the peak), and for a point source
/// without a component of its own the local background there (a component's window ring
/// is kept for components: it leaves out the defects and other components the filter sees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointHint {
    /// Sub-pixel column of the response's peak (full-frame pixels).
    pub x: f64,
    /// Sub-pixel row.
    pub y: f64,
    /// Local background (DN), if the window's own ring is not to be used.
    pub background: Option<f64>,
}

/// Why no estimate was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoEstimate {
    /// Nothing above the background in the window.
    Empty,
    /// The blob is made of learned defect pixels (fewer than the minimum pixels without them).
    Defect,
}

/// The paper's estimate: raw central moments of the blob's bounding box (OpenCV's
/// `cv::moments`). `oriented` is false when the box touches the border, but `theta` is the
/// box's all the same, as the paper computes it.
pub fn box_estimate(frame: &Frame<'_>, blob: &Blob) -> Result<Estimate, NoEstimate> {
    let (w, h) = (blob.width() as usize, blob.height() as usize);
    let step = frame.step as usize;
    let start = blob.y0 as usize * step + blob.x0 as usize;
    let m = Moments::of_patch(&frame.data[start..], w, h, step);
    let (cx, cy) = m.centroid().ok_or(NoEstimate::Empty)?;
    let touches =
        blob.x0 == 0 || blob.y0 == 0 || blob.x1 + 1 >= frame.width || blob.y1 + 1 >= frame.height;
    Ok(Estimate {
        x: f64::from(blob.x0) + cx,
        y: f64::from(blob.y0) + cy,
        theta: m.orientation(),
        anisotropy: m.anisotropy(),
        oriented: !touches,
        saturated: false,
        snr: f64::NAN,
        moments: m,
    })
}

/// Pixel classes inside a window.
const FREE: u8 = 0;
const OWN: u8 = 1;
const OTHER: u8 = 2;
const DEFECT: u8 = 3;

/// The robust window estimate, with its buffers (kept between blobs and frames).
#[derive(Debug, Default, Clone)]
pub struct WindowEstimator {
    kind: Vec<u8>,
    value: Vec<f64>,
    ring: Vec<u8>,
    gx: Vec<f64>,
    gy: Vec<f64>,
}

/// What the window estimate needs to know about the frame besides its pixels.
#[derive(Debug, Clone, Copy)]
pub struct WindowContext<'a> {
    /// The labeller that found the blob (its runs tell the blob's pixels from the others').
    pub labeller: &'a Labeller,
    /// Learned defects, if any.
    pub defects: Option<&'a DefectMap>,
    /// Extra pixels on each side of the blob's box.
    pub margin: u32,
    /// Frame background level, the fallback for the local background.
    pub level: f64,
    /// Frame noise (DN), for the signal-to-noise ratio.
    pub sigma: f64,
    /// Fewest pixels a blob keeps without its defects.
    pub min_pixels: u32,
    /// The sensor's ceiling (the highest value it gives).
    pub ceiling: u8,
}

/// A window of a frame's pixels: `h` rows of `w` from `data`, `step` bytes apart.
#[derive(Clone, Copy)]
struct Patch<'a> {
    data: &'a [u8],
    step: usize,
    w: usize,
    h: usize,
}

impl WindowEstimator {
    /// An estimator with empty buffers.
    pub fn new() -> WindowEstimator {
        WindowEstimator::default()
    }

    /// Background-removed values of a window that holds other components or defects: those
    /// count as background, a defect takes the mean of its usable edge neighbours.
    #[allow(clippy::too_many_arguments)]
    fn mixed_values(
        &mut self,
        patch: &[u8],
        step: usize,
        w: usize,
        h: usize,
        local: f64,
        ceiling: u8,
        plateau: &mut u32,
    ) {
        for y in 0..h {
            let row = &patch[y * step..y * step + w];
            for (x, &raw) in row.iter().enumerate() {
                let v = match self.kind[y * w + x] {
                    OWN => {
                        *plateau += u32::from(raw >= ceiling);
                        f64::from(raw) - local
                    }
                    FREE => f64::from(raw) - local,
                    DEFECT => {
                        let (mut s, mut c) = (0.0, 0.0);
                        let mut take = |xx: usize, yy: usize| {
                            if matches!(self.kind[yy * w + xx], FREE | OWN) {
                                s += f64::from(patch[yy * step + xx]);
                                c += 1.0;
                            }
                        };
                        if x > 0 {
                            take(x - 1, y);
                        }
                        if x + 1 < w {
                            take(x + 1, y);
                        }
                        if y > 0 {
                            take(x, y - 1);
                        }
                        if y + 1 < h {
                            take(x, y + 1);
                        }
                        if c > 0.0 {
                            s / c - local
                        } else {
                            0.0
                        }
                    }
                    _ => 0.0,
                };
                self.value[y * w + x] = v;
            }
        }
    }

    /// The window estimate of `blob`, the `index`-th component of `ctx.labeller`.
    pub fn estimate(
        &mut self,
        frame: &Frame<'_>,
        blob: &Blob,
        index: usize,
        point: Option<&PointHint>,
        ctx: &WindowContext<'_>,
    ) -> Result<Estimate, NoEstimate> {
        let margin = ctx.margin;
        let (fw, fh) = (frame.width, frame.height);
        let x0 = blob.x0.saturating_sub(margin);
        let y0 = blob.y0.saturating_sub(margin);
        let x1 = blob.x1.saturating_add(margin).min(fw - 1);
        let y1 = blob.y1.saturating_add(margin).min(fh - 1);
        let clipped = blob.x0 < margin
            || blob.y0 < margin
            || blob.x1.saturating_add(margin) >= fw
            || blob.y1.saturating_add(margin) >= fh;
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let n = w * h;
        self.kind.clear();
        self.kind.resize(n, FREE);
        self.value.clear();
        self.value.resize(n, 0.0);

        let (mixed, own_defects) = self.mark_kinds(blob, index, ctx, (x0, y0, x1, y1))?;
        let (bw, bh) = self.own_extent(blob, own_defects, w, h);
        let step = frame.step as usize;
        let patch = Patch {
            data: &frame.data[y0 as usize * step + x0 as usize..],
            step,
            w,
            h,
        };
        let given_background = point.and_then(|pt| pt.background);
        let local = self.local_background(&patch, mixed, given_background, ctx.level);
        let (m00, m10, m01, plateau) = self.first_moments(
            &patch,
            local,
            !mixed && given_background.is_none(),
            ctx.ceiling,
        );
        if m00 <= 0.0 {
            return Err(NoEstimate::Empty);
        }
        let centroid = (m10 / m00, m01 / m00);
        let (cx, cy) = match point {
            Some(pt) => (
                (pt.x - f64::from(x0)).clamp(0.0, (w - 1) as f64),
                (pt.y - f64::from(y0)).clamp(0.0, (h - 1) as f64),
            ),
            None => centroid,
        };
        // The position reported: the centroid of a blob's pixels, which localization has
        // always used (the filter's peak of a small blob centres the weights below, where it
        // sharpens the symbol, but shifted the bearings of small beacons: 0.79 m against
        // 0.5 m RMSE in the street test); only a point source without a blob of its own
        // takes the peak.
        let (px, py) = match point {
            Some(pt) if pt.background.is_some() => (cx, cy),
            _ => centroid,
        };
        let s2 = ((bw * bw + bh * bh) / 24.0).max(0.6);
        let (m20, m11, m02, sum) = self.weighted_moments(w, h, (cx, cy), s2);
        let sigma = ctx.sigma.max(0.5);
        let snr = sum.max(0.0) / (sigma * (2.0 * std::f64::consts::PI * s2).sqrt());
        let (theta, aniso) = if clipped {
            (0.0, 0.0)
        } else {
            (orientation(m20, m11, m02), anisotropy(m20, m11, m02))
        };
        Ok(Estimate {
            x: f64::from(x0) + px,
            y: f64::from(y0) + py,
            theta,
            anisotropy: aniso,
            oriented: !clipped,
            saturated: plateau >= 3,
            snr,
            moments: Moments::default(),
        })
    }

    /// Marks the window's pixels (`x0, y0, x1, y1`, inclusive) that are the blob's own,
    /// another component's or a defect: whether any are not the blob's own or background,
    /// and how many of the blob's own are defects.
    fn mark_kinds(
        &mut self,
        blob: &Blob,
        index: usize,
        ctx: &WindowContext<'_>,
        (x0, y0, x1, y1): (u32, u32, u32, u32),
    ) -> Result<(bool, u32), NoEstimate> {
        let w = (x1 - x0 + 1) as usize;
        // Above-threshold pixels: the blob's own or another component's.
        let mut mixed = false;
        for r in ctx.labeller.runs_in_rows(y0, y1) {
            if r.x1 < x0 || r.x0 > x1 {
                continue;
            }
            let own = r.blob as usize == index;
            mixed |= !own;
            let row = (r.y - y0) as usize * w;
            let (a, b) = (r.x0.max(x0) - x0, r.x1.min(x1) - x0);
            self.kind[row + a as usize..=row + b as usize].fill(if own { OWN } else { OTHER });
        }
        let mut own_defects = 0u32;
        if let Some(map) = ctx.defects {
            for y in y0..=y1 {
                let row = (y - y0) as usize * w;
                for x in map.defects_in_row(y, x0, x1) {
                    let k = &mut self.kind[row + (x - x0) as usize];
                    own_defects += u32::from(*k == OWN);
                    *k = DEFECT;
                    mixed = true;
                }
            }
            if own_defects > 0 && blob.pixels.saturating_sub(own_defects) < ctx.min_pixels {
                return Err(NoEstimate::Defect);
            }
        }
        Ok((mixed, own_defects))
    }

    /// The blob's extent without its defects, which sets the width of the moments' weighting.
    fn own_extent(&self, blob: &Blob, own_defects: u32, w: usize, h: usize) -> (f64, f64) {
        if own_defects > 0 {
            let (mut lo, mut hi) = ((w, h), (0, 0));
            for (i, _) in self.kind.iter().enumerate().filter(|(_, &k)| k == OWN) {
                let (x, y) = (i % w, i / w);
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
            (
                (hi.0 + 1).saturating_sub(lo.0) as f64,
                (hi.1 + 1).saturating_sub(lo.1) as f64,
            )
        } else {
            (f64::from(blob.width()), f64::from(blob.height()))
        }
    }

    /// Local background: `given`, else the median of the window's border ring, of the
    /// pixels that are neither another component nor a defect (`level` where none are).
    fn local_background(
        &mut self,
        patch: &Patch<'_>,
        mixed: bool,
        given: Option<f64>,
        level: f64,
    ) -> f64 {
        let Patch {
            data: patch,
            step,
            w,
            h,
        } = *patch;
        self.ring.clear();
        for y in 0..h {
            let row = &patch[y * step..y * step + w];
            let edge = y == 0 || y == h - 1;
            if !mixed {
                if edge {
                    self.ring.extend_from_slice(row);
                } else {
                    self.ring.push(row[0]);
                    self.ring.push(row[w - 1]);
                }
                continue;
            }
            let kinds = &self.kind[y * w..(y + 1) * w];
            for (x, (&v, &k)) in row.iter().zip(kinds).enumerate() {
                if (edge || x == 0 || x == w - 1) && k == FREE {
                    self.ring.push(v);
                }
            }
        }
        if let Some(b) = given {
            b
        } else if self.ring.is_empty() {
            level
        } else {
            let mid = self.ring.len() / 2;
            f64::from(*self.ring.select_nth_unstable(mid).1)
        }
    }

    /// Background-removed values (other components count as background, defects take the
    /// mean of their usable edge neighbours) and their positive part's moments `m00, m10,
    /// m01`, with the count of pixels at the ceiling. `exact`: only the blob's own pixels
    /// and background, with a pixel value as the local background.
    fn first_moments(
        &mut self,
        patch: &Patch<'_>,
        local: f64,
        exact: bool,
        ceiling: u8,
    ) -> (f64, f64, f64, u32) {
        let Patch {
            data: patch,
            step,
            w,
            h,
        } = *patch;
        let (mut m00, mut m10, mut m01) = (0.0f64, 0.0f64, 0.0f64);
        let mut plateau = 0u32;
        if exact {
            // Only the blob's own pixels and background: integer sums, exact and fast (the
            // local background is a pixel value here, the ring being the whole border).
            let base = local as i32;
            let (mut s0, mut s1, mut s2) = (0i64, 0i64, 0i64);
            for y in 0..h {
                let row = &patch[y * step..y * step + w];
                let out = &mut self.value[y * w..(y + 1) * w];
                let (mut r0, mut r1) = (0i64, 0i64);
                for (x, (&raw, o)) in row.iter().zip(out.iter_mut()).enumerate() {
                    let d = i32::from(raw) - base;
                    *o = f64::from(d);
                    let p = i64::from(d.max(0));
                    r0 += p;
                    r1 += p * x as i64;
                    plateau += u32::from(raw >= ceiling);
                }
                s0 += r0;
                s1 += r1;
                s2 += r0 * y as i64;
            }
            (m00, m10, m01) = (s0 as f64, s1 as f64, s2 as f64);
        } else {
            self.mixed_values(patch, step, w, h, local, ceiling, &mut plateau);
            for y in 0..h {
                for (x, &v) in self.value[y * w..(y + 1) * w].iter().enumerate() {
                    let p = v.max(0.0);
                    m00 += p;
                    m10 += p * x as f64;
                    m01 += p * y as f64;
                }
            }
        }
        (m00, m10, m01, plateau)
    }

    /// Second moments `m20, m11, m02` and the sum of the values, weighted by a Gaussian of
    /// variance `s2` around `(cx, cy)`: the diagonal signal of a far beacon sits within a
    /// pixel or two of its centre, while noise in the window's corners would dominate
    /// unweighted moments (its lever arm grows as r^2). The weight is separable, so it costs
    /// w + h exponentials, not w * h.
    fn weighted_moments(
        &mut self,
        w: usize,
        h: usize,
        (cx, cy): (f64, f64),
        s2: f64,
    ) -> (f64, f64, f64, f64) {
        let inv = -0.5 / s2;
        self.gx.clear();
        self.gx
            .extend((0..w).map(|x| ((x as f64 - cx).powi(2) * inv).exp()));
        self.gy.clear();
        self.gy
            .extend((0..h).map(|y| ((y as f64 - cy).powi(2) * inv).exp()));
        let (mut m20, mut m11, mut m02, mut sum) = (0.0, 0.0, 0.0, 0.0);
        for y in 0..h {
            let dy = y as f64 - cy;
            let gy = self.gy[y];
            let (mut r0, mut r1, mut r2) = (0.0, 0.0, 0.0);
            for (x, &v) in self.value[y * w..(y + 1) * w].iter().enumerate() {
                let dx = x as f64 - cx;
                let p = v * self.gx[x];
                r0 += p;
                r1 += p * dx;
                r2 += p * dx * dx;
            }
            m20 += gy * r2;
            m11 += gy * r1 * dy;
            m02 += gy * r0 * dy * dy;
            sum += gy * r0;
        }
        (m20, m11, m02, sum)
    }
}
