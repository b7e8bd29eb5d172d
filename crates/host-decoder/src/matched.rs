//! Point sources at a stated false-alarm rate: each frame filtered with a kernel matched to the
//! camera's point-spread function and compared with its local background and with the local
//! noise of the filter's own output (a constant-false-alarm-rate test over tiles).
//!
//! The kernel is the pixel-integrated Gaussian of the PSF's width (the nominal width until the
//! decoder has measured it on bright tracks, [`crate::psf`]), normalised to a sum of one, so
//! that its response at a pixel, less the local background, is the best estimate of a point
//! source's amplitude there times `sum k^2`. The background is the median of the 3x3 means of
//! 8x8 blocks around the pixel (a source in one block does not move it). The noise is not
//! assumed but measured: in every 64x64 tile the spread of the background-removed response
//! over a sparse grid of its pixels (the RMS of the lower half of its distribution about the
//! median, which sources do not reach), smoothed over the neighbouring tiles. A pixel is a candidate where its response is
//! a local maximum and `z = response / noise` reaches the threshold: `z_fa`, the normal
//! quantile of one false alarm in [`MatchedParams::false_alarms_per_frame`] frames of
//! 1600x1200 pixels, for detections, or [`MatchedParams::candidate_z`] for the weaker peaks
//! that track-before-detect follows.
//!
//! Noise that is not white (a demosaiced or compressed camera) or not Gaussian (shot noise
//! at low counts) changes the spread of the response, and the measured spread follows it;
//! only its tails are taken as Gaussian.
//!
//! The filter runs in one pass over the frame after a pass of block sums: a ring of
//! horizontally filtered rows (16-bit), three rows of the separable 2D response (32-bit),
//! integer taps summing to 256 per axis. Buffers are kept between frames; a frame allocates
//! nothing once they have grown to its size. At most [`MAX_PEAKS`] peaks are kept (the
//! strongest when more pass, which only noise at a wrong threshold produces).
//!
//! ```
//! use beacon_capture::Frame;
//! use host_decoder::matched::{MatchedFilter, MatchedParams};
//! // A faint point source (peak 8 DN over a background of 20) in noise of about 1 DN.
//! let (w, h) = (96usize, 80usize);
//! let mut state = 1u32;
//! let mut px: Vec<u8> = (0..w * h)
//!     .map(|_| {
//!         state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
//!         20 + (state >> 30) as u8 // 20..23
//!     })
//!     .collect();
//! for (dx, dy, v) in [(0, 0, 8u8), (1, 0, 4), (0, 1, 4), (-1, 0, 4), (0, -1, 4)] {
//!     let (x, y) = ((50 + dx) as usize, (40 + dy) as usize);
//!     px[y * w + x] += v;
//! }
//! let frame = Frame::new_checked(0, 0, w as u32, h as u32, w as u32, &px).unwrap();
//! let mut mf = MatchedFilter::new(MatchedParams::default());
//! let peaks = mf.run(&frame, 1.0);
//! let best = peaks.iter().max_by(|a, b| a.z.total_cmp(&b.z)).unwrap();
//! assert_eq!((best.x, best.y), (50, 40));
//! assert!(best.z >= mf.detection_z() as f32);
//! ```

use beacon_capture::Frame;

/// Pixels of the frame size the false-alarm rate is stated for (1600x1200).
pub const REFERENCE_PIXELS: f64 = 1600.0 * 1200.0;

/// The response's fixed point: DN x 256 in 16 bits.
const ONE: f32 = 256.0;

/// Most peaks kept per frame.
pub const MAX_PEAKS: usize = 8192;

/// Side of a background block (px).
const BLOCK: usize = 8;
/// Side of a noise tile (px).
const TILE: usize = 64;
/// Sampling step of the noise grid (px, both axes).
const SAMPLE_STEP: usize = 4;
/// Fewest samples a tile's own noise estimate needs.
const MIN_SAMPLES: usize = 24;

/// `E[x^2 | 0 < x < 1.645]` of a standard normal: the share of its variance that the half
/// between the median and the 95th percentile holds.
const UPPER_TRIM_SHARE: f32 = 0.623;
/// The pre-threshold of the filter pass is this share of the previous frame's noise times
/// the candidate threshold, so that a frame whose noise fell a little still finds its peaks.
const PREVIOUS_NOISE_SHARE: f64 = 0.75;

/// Parameters of the matched filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchedParams {
    /// Standard deviation (px) of the Gaussian point-spread function assumed until the
    /// decoder has measured it.
    pub psf_sigma_px: f64,
    /// False alarms allowed per frame of 1600x1200 pixels (the rate per pixel is the same for
    /// other sizes).
    pub false_alarms_per_frame: f64,
    /// Lowest `z` kept as a candidate below the detection threshold.
    pub candidate_z: f64,
}

impl Default for MatchedParams {
    fn default() -> Self {
        MatchedParams {
            psf_sigma_px: 0.8,
            false_alarms_per_frame: 1.0,
            candidate_z: 3.5,
        }
    }
}

impl MatchedParams {
    /// The detection threshold: the normal upper quantile of one false alarm in
    /// `1 / false_alarms_per_frame` frames of [`REFERENCE_PIXELS`].
    pub fn detection_z(&self) -> f64 {
        let p = (self.false_alarms_per_frame / REFERENCE_PIXELS).clamp(1e-15, 0.5);
        upper_normal_quantile(p)
    }
}

/// The `z` with `P(N(0,1) > z) = p` (Acklam's rational approximation, refined by one Newton
/// step on the complementary error function).
pub fn upper_normal_quantile(p: f64) -> f64 {
    // Lower-tail quantile of 1 - p, by symmetry the negative lower quantile of p.
    let q = p.clamp(1e-300, 0.5);
    let t = (-2.0 * q.ln()).sqrt();
    // Abramowitz-Stegun 26.2.23 as a start.
    let mut z = t
        - (2.515_517 + 0.802_853 * t + 0.010_328 * t * t)
            / (1.0 + 1.432_788 * t + 0.189_269 * t * t + 0.001_308 * t * t * t);
    for _ in 0..3 {
        let tail = 0.5 * libm::erfc(z / std::f64::consts::SQRT_2);
        let density = (-0.5 * z * z).exp() / (2.0 * std::f64::consts::PI).sqrt();
        if density <= 0.0 {
            break;
        }
        z += (tail - q) / density;
    }
    z
}

/// A local maximum of the filter's response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Column of the pixel.
    pub x: u32,
    /// Row of the pixel.
    pub y: u32,
    /// Sub-pixel column (quadratic interpolation of the response).
    pub sx: f32,
    /// Sub-pixel row.
    pub sy: f32,
    /// The background-removed response over its noise.
    pub z: f32,
    /// Amplitude estimate: the total flux (DN) of a point source of the kernel's shape.
    pub flux: f32,
    /// The local background (DN).
    pub background: f32,
}

/// The matched filter and its buffers (one per decoder).
#[derive(Debug, Clone)]
pub struct MatchedFilter {
    params: MatchedParams,
    sigma: f64,
    taps: Vec<u16>,
    /// `sum k^2` of the normalised 2D kernel.
    k2: f64,
    width: usize,
    height: usize,
    blocks_w: usize,
    blocks_h: usize,
    block_mean: Vec<f32>,
    block_bg: Vec<f32>,
    col_acc: Vec<u16>,
    tiles_w: usize,
    tiles_h: usize,
    samples: Vec<f32>,
    sample_count: Vec<u16>,
    tile_noise: Vec<f32>,
    scratch: Vec<f32>,
    scratch_all: Vec<f32>,
    have_noise: bool,
    first_noise: f64,
    hring: Vec<u16>,
    fring: Vec<u16>,
    thr: Vec<u16>,
    thr_px: Vec<u16>,
    col_bg: Vec<f32>,
    col_of: Vec<(u32, f32)>,
    peaks: Vec<Peak>,
    dropped: usize,
}

impl MatchedFilter {
    /// A filter for `params` (kernel of the nominal width).
    pub fn new(params: MatchedParams) -> MatchedFilter {
        let mut m = MatchedFilter {
            params,
            sigma: 0.0,
            taps: Vec::new(),
            k2: 1.0,
            width: 0,
            height: 0,
            blocks_w: 0,
            blocks_h: 0,
            block_mean: Vec::new(),
            block_bg: Vec::new(),
            col_acc: Vec::new(),
            tiles_w: 0,
            tiles_h: 0,
            samples: Vec::new(),
            sample_count: Vec::new(),
            tile_noise: Vec::new(),
            scratch: Vec::new(),
            scratch_all: Vec::new(),
            have_noise: false,
            first_noise: 0.1,
            hring: Vec::new(),
            fring: Vec::new(),
            thr: Vec::new(),
            thr_px: Vec::new(),
            col_bg: Vec::new(),
            col_of: Vec::new(),
            peaks: Vec::with_capacity(1024),
            dropped: 0,
        };
        m.set_psf_sigma(params.psf_sigma_px);
        m
    }

    /// The parameters.
    pub fn params(&self) -> &MatchedParams {
        &self.params
    }

    /// The PSF width the kernel is matched to (px).
    pub fn psf_sigma(&self) -> f64 {
        self.sigma
    }

    /// Matches the kernel to a PSF of standard deviation `sigma` px (clamped to 0.3..3).
    pub fn set_psf_sigma(&mut self, sigma: f64) {
        let sigma = if sigma.is_finite() {
            sigma.clamp(0.3, 3.0)
        } else {
            self.params.psf_sigma_px.clamp(0.3, 3.0)
        };
        if (sigma - self.sigma).abs() < 1e-9 && !self.taps.is_empty() {
            return;
        }
        self.sigma = sigma;
        let taps = kernel_taps(sigma);
        let k1: f64 = taps.iter().map(|&t| (f64::from(t) / 256.0).powi(2)).sum();
        self.k2 = k1 * k1;
        self.taps = taps;
        // The ring holds one row per tap.
        self.width = 0;
    }

    /// Radius of the kernel (px).
    pub fn radius(&self) -> usize {
        self.taps.len() / 2
    }

    /// `sum k^2` of the normalised kernel: a point source of flux `A` matched by the kernel
    /// gives the response `A sum k^2`.
    #[cfg(test)]
    pub(crate) fn kernel_energy(&self) -> f64 {
        self.k2
    }

    /// The detection threshold on `z`.
    pub fn detection_z(&self) -> f64 {
        self.params.detection_z()
    }

    /// Peaks of the last frame, in raster order of their pixels (`z` at least the candidate
    /// threshold).
    pub fn peaks(&self) -> &[Peak] {
        &self.peaks
    }

    /// Peaks of the last frame that did not fit in [`MAX_PEAKS`] (the weakest were dropped).
    pub fn dropped(&self) -> usize {
        self.dropped
    }

    /// The noise of the background-removed response (DN) of the last frame at pixel `(x, y)`.
    pub fn noise_at(&self, x: u32, y: u32) -> f64 {
        if self.tiles_w == 0 {
            return f64::NAN;
        }
        let tx = (x as usize / TILE).min(self.tiles_w - 1);
        let ty = (y as usize / TILE).min(self.tiles_h - 1);
        f64::from(self.tile_noise[ty * self.tiles_w + tx])
    }

    /// The local background (DN) of the last frame at pixel `(x, y)`: bilinear between the
    /// backgrounds of the blocks' centres.
    pub fn background_at(&self, x: u32, y: u32) -> f64 {
        let (bw, bh) = (self.blocks_w, self.blocks_h);
        if bw == 0 {
            return f64::NAN;
        }
        let at = |v: u32, n: usize| {
            let f = ((f64::from(v) + 0.5) / BLOCK as f64 - 0.5).clamp(0.0, (n - 1) as f64);
            let i = f.floor() as usize;
            (i, (i + 1).min(n - 1), f - i as f64)
        };
        let (x0, x1, u) = at(x, bw);
        let (y0, y1, t) = at(y, bh);
        let b = |xx: usize, yy: usize| f64::from(self.block_bg[yy * bw + xx]);
        let top = b(x0, y0) + u * (b(x1, y0) - b(x0, y0));
        let bottom = b(x0, y1) + u * (b(x1, y1) - b(x0, y1));
        top + t * (bottom - top)
    }

    /// The response's `z` at pixel `(x, y)` of `frame` (the frame last run, whose background
    /// and noise it uses), computed directly; `None` within the kernel's radius of the border.
    #[cfg(test)]
    pub(crate) fn z_at(&self, frame: &Frame<'_>, x: u32, y: u32) -> Option<f64> {
        let r = self.radius();
        let (xu, yu) = (x as usize, y as usize);
        if xu < r || yu < r || xu + r >= frame.width as usize || yu + r >= frame.height as usize {
            return None;
        }
        let mut f = 0u32;
        for (j, &tj) in self.taps.iter().enumerate() {
            let row = frame.row((yu + j - r) as u32);
            let mut hsum = 0u32;
            for (i, &ti) in self.taps.iter().enumerate() {
                hsum += u32::from(ti) * u32::from(row[xu + i - r]);
            }
            f += mulhi(hsum as u16, tj << 8) as u32;
        }
        let response = f64::from(f) / f64::from(ONE) - self.background_at(x, y);
        Some(response / self.noise_at(x, y).max(1e-6))
    }

    fn resize(&mut self, w: usize, h: usize) {
        if self.width == w && self.height == h {
            return;
        }
        self.width = w;
        self.height = h;
        self.blocks_w = w.div_ceil(BLOCK);
        self.blocks_h = h.div_ceil(BLOCK);
        self.block_mean.clear();
        self.block_mean.resize(self.blocks_w * self.blocks_h, 0.0);
        self.block_bg.clear();
        self.block_bg.resize(self.blocks_w * self.blocks_h, 0.0);
        self.col_acc.clear();
        self.col_acc.resize(w, 0);
        self.tiles_w = w.div_ceil(TILE);
        self.tiles_h = h.div_ceil(TILE);
        let per_tile = (TILE / SAMPLE_STEP) * (TILE / SAMPLE_STEP);
        self.samples.clear();
        self.samples
            .resize(self.tiles_w * self.tiles_h * per_tile, 0.0);
        self.sample_count.clear();
        self.sample_count.resize(self.tiles_w * self.tiles_h, 0);
        self.tile_noise.clear();
        self.tile_noise.resize(self.tiles_w * self.tiles_h, 0.0);
        self.have_noise = false;
        self.hring.clear();
        self.hring.resize(self.taps.len() * w, 0);
        self.fring.clear();
        self.fring.resize(3 * w, 0);
        self.thr.clear();
        self.thr.resize(self.blocks_w, u16::MAX);
        self.thr_px.clear();
        self.thr_px.resize(w, u16::MAX);
        self.col_bg.clear();
        self.col_bg.resize(self.blocks_w + 1, 0.0);
        let bw = self.blocks_w;
        self.col_of.clear();
        self.col_of.extend((0..w).map(|x| {
            let fx = ((x as f32 + 0.5) / BLOCK as f32 - 0.5).clamp(0.0, (bw - 1) as f32);
            let c0 = fx as usize;
            (c0 as u32, fx - c0 as f32)
        }));
    }

    /// Means of the 8x8 blocks, then each block's background: the median of the means of
    /// the 3x3 blocks around it.
    fn block_background(&mut self, frame: &Frame<'_>) {
        let (w, h) = (self.width, self.height);
        let (bw, bh) = (self.blocks_w, self.blocks_h);
        for by in 0..bh {
            // Column sums over the block row's rows (16 bits: at most 8 x 255), vectorised,
            // then 8 columns at a time.
            let acc = &mut self.col_acc[..w];
            acc.iter_mut().for_each(|s| *s = 0);
            let (y0, y1) = (by * BLOCK, ((by + 1) * BLOCK).min(h));
            for y in y0..y1 {
                for (a, &v) in acc.iter_mut().zip(&frame.row(y as u32)[..w]) {
                    *a += u16::from(v);
                }
            }
            let rows = (y1 - y0) as f32;
            for (bx, chunk) in acc.chunks(BLOCK).enumerate() {
                let s: u32 = chunk.iter().map(|&v| u32::from(v)).sum();
                self.block_mean[by * bw + bx] = s as f32 / (rows * chunk.len() as f32);
            }
        }
        for by in 0..bh {
            for bx in 0..bw {
                let m = &self.block_mean;
                let v = if by > 0 && bx > 0 && by + 1 < bh && bx + 1 < bw {
                    let r = |yy: usize| {
                        let i = yy * bw + bx;
                        [m[i - 1], m[i], m[i + 1]]
                    };
                    let (a, b, c) = (r(by - 1), r(by), r(by + 1));
                    median9([a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]])
                } else {
                    let mut v = [0f32; 9];
                    let mut n = 0;
                    for yy in by.saturating_sub(1)..(by + 2).min(bh) {
                        for xx in bx.saturating_sub(1)..(bx + 2).min(bw) {
                            v[n] = m[yy * bw + xx];
                            n += 1;
                        }
                    }
                    median_small(&mut v[..n])
                };
                self.block_bg[by * bw + bx] = v;
            }
        }
    }

    /// Filters `frame` and returns its peaks (see the module documentation). `pixel_sigma`
    /// is a rough noise of one pixel (DN), used only on the first frame of a size, before
    /// the response's own noise has been measured, to bound the candidates kept.
    pub fn run(&mut self, frame: &Frame<'_>, pixel_sigma: f64) -> &[Peak] {
        self.peaks.clear();
        self.dropped = 0;
        let (w, h) = (frame.width as usize, frame.height as usize);
        let r = self.radius();
        if w < 2 * r + 3 || h < 2 * r + 3 {
            return &self.peaks;
        }
        self.resize(w, h);
        self.block_background(frame);
        self.sample_count.iter_mut().for_each(|c| *c = 0);
        // Pre-threshold of the filter pass, per tile, from the previous frame's noise (on the
        // first frame, from the pixel noise given); the candidates are cut once this frame's
        // noise is known.
        let pre_z = PREVIOUS_NOISE_SHARE * self.params.candidate_z;
        self.first_noise = pixel_sigma.max(0.05) * self.k2.sqrt();
        let ring = self.taps.len();
        let per_tile = (TILE / SAMPLE_STEP) * (TILE / SAMPLE_STEP);
        for y in 0..h {
            let slot = (y % ring) * w;
            horizontal(
                &self.taps,
                frame.row(y as u32),
                &mut self.hring[slot..slot + w],
            );
            if y < 2 * r {
                continue;
            }
            // Vertical taps: the response of row `yc`.
            let yc = y - r;
            {
                let (fring, hring) = (&mut self.fring, &self.hring);
                let out = &mut fring[(yc % 3) * w..(yc % 3 + 1) * w];
                vertical(&self.taps, hring, w, ring, yc - r, out);
            }
            // Noise samples on a sparse grid.
            if yc % SAMPLE_STEP == SAMPLE_STEP / 2 {
                self.row_backgrounds(yc);
                let slot = (yc % 3) * w;
                let ty = yc / TILE;
                let mut x = r.div_ceil(SAMPLE_STEP) * SAMPLE_STEP + SAMPLE_STEP / 2;
                while x + r < w {
                    let t = ty * self.tiles_w + x / TILE;
                    let c = usize::from(self.sample_count[t]);
                    if c < per_tile {
                        let b = self.row_background(x);
                        self.samples[t * per_tile + c] = f32::from(self.fring[slot + x]) / ONE - b;
                        self.sample_count[t] += 1;
                    }
                    x += SAMPLE_STEP;
                }
            }
            // Peaks of row `yc - 1`, now that rows `yc - 2 ..= yc` are known.
            if yc < r + 1 {
                continue;
            }
            let yp = yc - 1;
            if yp.is_multiple_of(BLOCK) || yp == r + 1 {
                self.set_thresholds(yp, pre_z);
            }
            self.row_peaks(yp);
        }
        self.finish_noise();
        // Cut the candidates with this frame's noise.
        let cz = self.params.candidate_z as f32;
        let (tw, tn) = (self.tiles_w, &self.tile_noise);
        self.peaks.retain_mut(|p| {
            let t = (p.y as usize / TILE) * tw + p.x as usize / TILE;
            let noise = tn[t].max(1e-6);
            p.z /= noise;
            p.z >= cz
        });
        if self.peaks.len() > MAX_PEAKS {
            self.dropped += self.peaks.len() - MAX_PEAKS;
            self.peaks
                .sort_unstable_by(|a, b| b.z.total_cmp(&a.z).then(a.y.cmp(&b.y)));
            self.peaks.truncate(MAX_PEAKS);
            self.peaks.sort_unstable_by_key(|p| (p.y, p.x));
        }
        let k2 = self.k2 as f32;
        for p in &mut self.peaks {
            p.flux /= k2;
        }
        self.have_noise = true;
        &self.peaks
    }

    /// The background of row `y` at every block column's centre (bilinear in `y`), for
    /// [`MatchedFilter::row_background`].
    fn row_backgrounds(&mut self, y: usize) {
        let (bw, bh) = (self.blocks_w, self.blocks_h);
        let fy = ((y as f32 + 0.5) / BLOCK as f32 - 0.5).clamp(0.0, (bh - 1) as f32);
        let b0 = fy as usize;
        let b1 = (b0 + 1).min(bh - 1);
        let t = fy - b0 as f32;
        let (r0, r1) = (
            &self.block_bg[b0 * bw..(b0 + 1) * bw],
            &self.block_bg[b1 * bw..(b1 + 1) * bw],
        );
        for ((c, &a), &b) in self.col_bg.iter_mut().zip(r0).zip(r1) {
            *c = a + t * (b - a);
        }
        // One more column, so that the last block's right neighbour is itself.
        self.col_bg[bw] = self.col_bg[bw - 1];
    }

    /// The background at column `x` of the row of the last [`MatchedFilter::row_backgrounds`]:
    /// linear between the centres of the two blocks around `x` (equal to
    /// [`MatchedFilter::background_at`] there).
    #[inline]
    fn row_background(&self, x: usize) -> f32 {
        let (c0, u) = self.col_of[x];
        let c0 = c0 as usize;
        self.col_bg[c0] + u * (self.col_bg[c0 + 1] - self.col_bg[c0])
    }

    /// The pre-threshold of the response (DN x 256) for the block row of `y`, per block
    /// column: the lowest background of the block centres around the block (so that it is
    /// never above the bilinear background of any of its pixels) plus the candidate margin.
    fn set_thresholds(&mut self, y: usize, pre_z: f64) {
        let (bw, bh) = (self.blocks_w, self.blocks_h);
        let by = (y / BLOCK).min(bh - 1);
        let ty = (y / TILE).min(self.tiles_h - 1);
        for bx in 0..bw {
            let mut lo = f32::INFINITY;
            for yy in by.saturating_sub(1)..(by + 2).min(bh) {
                for xx in bx.saturating_sub(1)..(bx + 2).min(bw) {
                    lo = lo.min(self.block_bg[yy * bw + xx]);
                }
            }
            let noise = if self.have_noise {
                self.tile_noise[ty * self.tiles_w + (bx * BLOCK / TILE)]
            } else {
                self.first_noise as f32
            };
            let thr = (f64::from(lo) + pre_z * f64::from(noise)) * f64::from(ONE);
            self.thr[bx] = thr.clamp(0.0, f64::from(u16::MAX)) as u16;
        }
        for (chunk, &t) in self.thr_px.chunks_mut(BLOCK).zip(&self.thr) {
            chunk.iter_mut().for_each(|v| *v = t);
        }
    }

    /// Local maxima of row `y` above the pre-threshold (their `z` still in DN of response).
    fn row_peaks(&mut self, y: usize) {
        let w = self.width;
        let r = self.radius();
        let mid = (y % 3) * w;
        let up = ((y + 2) % 3) * w;
        let down = ((y + 1) % 3) * w;
        let lo = r + 1;
        let hi = w - r - 1;
        let mut row_ready = false;
        // Spans of 32 pixels against the per-pixel pre-threshold, branch-free (vectorised);
        // only a span with a pixel at or above it is looked at pixel by pixel.
        const SPAN: usize = 32;
        let mut x = lo;
        while x < hi {
            let end = (x + SPAN).min(hi);
            if end - x == SPAN {
                let fr = &self.fring;
                let at = |base: usize, dx: isize| -> &[u16; SPAN] {
                    let s = (base + x).wrapping_add_signed(dx);
                    fr[s..s + SPAN].try_into().expect("a span")
                };
                let (c, l, rr) = (at(mid, 0), at(mid, -1), at(mid, 1));
                let (ul, uc, ur) = (at(up, -1), at(up, 0), at(up, 1));
                let (dl, dc, dr) = (at(down, -1), at(down, 0), at(down, 1));
                let t: &[u16; SPAN] = self.thr_px[x..end].try_into().expect("a span");
                let mut any = false;
                for k in 0..SPAN {
                    let v = c[k];
                    any |= (v >= t[k])
                        & (v > l[k])
                        & (v >= rr[k])
                        & (v > ul[k])
                        & (v > uc[k])
                        & (v > ur[k])
                        & (v >= dl[k])
                        & (v >= dc[k])
                        & (v >= dr[k]);
                }
                if !any {
                    x = end;
                    continue;
                }
            }
            for xx in x..end {
                let t = self.thr_px[xx];
                let row = &self.fring[mid..mid + w];
                let f = row[xx];
                if f < t {
                    continue;
                }
                let u = &self.fring[up..up + w];
                let d = &self.fring[down..down + w];
                // Strictly above the neighbours before it in raster order, at least the ones
                // after: a plateau gives one peak.
                let is_max = f > row[xx - 1]
                    && f >= row[xx + 1]
                    && f > u[xx - 1]
                    && f > u[xx]
                    && f > u[xx + 1]
                    && f >= d[xx - 1]
                    && f >= d[xx]
                    && f >= d[xx + 1];
                if !is_max {
                    continue;
                }
                let (l, c, rr) = (f64::from(row[xx - 1]), f64::from(f), f64::from(row[xx + 1]));
                let (t, b) = (f64::from(u[xx]), f64::from(d[xx]));
                let sx = xx as f64 + parabola(l, c, rr);
                let sy = y as f64 + parabola(t, c, b);
                if !row_ready {
                    self.row_backgrounds(y);
                    row_ready = true;
                }
                let bg = self.row_background(xx);
                let resp = c / f64::from(ONE) - f64::from(bg);
                if self.peaks.len() < 4 * MAX_PEAKS {
                    self.peaks.push(Peak {
                        x: xx as u32,
                        y: y as u32,
                        sx: sx as f32,
                        sy: sy as f32,
                        // Divided by the tile's noise once it is known.
                        z: resp as f32,
                        flux: resp as f32,
                        background: bg,
                    });
                } else {
                    self.dropped += 1;
                }
            }
            x = end;
        }
    }

    /// Each tile's noise from its samples (the RMS deviation of the lower half of the
    /// background-removed response from its median), then the median over the 3x3 tiles
    /// around it; tiles with too few samples take their neighbours' value.
    fn finish_noise(&mut self) {
        let per_tile = (TILE / SAMPLE_STEP) * (TILE / SAMPLE_STEP);
        let (tw, th) = (self.tiles_w, self.tiles_h);
        let mut own = std::mem::take(&mut self.scratch);
        own.clear();
        own.resize(tw * th, f32::NAN);
        for (t, slot) in own.iter_mut().enumerate() {
            let n = usize::from(self.sample_count[t]);
            if n < MIN_SAMPLES {
                continue;
            }
            let s = &mut self.samples[t * per_tile..t * per_tile + n];
            let mid = n / 2;
            let (below, &mut median, above) = s.select_nth_unstable_by(mid, f32::total_cmp);
            // The RMS deviation of the lower half from the median: for Gaussian noise the
            // standard deviation, and sources (the upper tail) do not enter. Unlike a quantile
            // gap it uses every sample of that half, so responses made of a few quantised
            // levels (dark 8-bit frames) still give their true spread.
            let ss: f32 = below.iter().map(|&v| (v - median) * (v - median)).sum();
            let lower = (ss / below.len().max(1) as f32).sqrt();
            // Noise with a heavier upper side (shot noise at a few electrons, a dark frame's
            // few quantised levels) would pass its upper tail off as sources at the lower
            // side's spread: the upper half up to its 95th percentile (sources are fewer
            // than 5 % of the samples) measures that side, its RMS divided by the share
            // of the variance a Gaussian keeps between the median and 1.645 sigma.
            let cut = (n * 95 / 100).saturating_sub(mid + 1).min(above.len());
            let upper = if cut >= 2 {
                let (inner, _, _) = above.select_nth_unstable_by(cut - 1, f32::total_cmp);
                let inner = &inner[..];
                let su: f32 = inner.iter().map(|&v| (v - median) * (v - median)).sum();
                (su / inner.len().max(1) as f32 / UPPER_TRIM_SHARE).sqrt()
            } else {
                0.0
            };
            *slot = lower.max(upper).max(1e-3);
        }
        for ty in 0..th {
            for tx in 0..tw {
                let mut v = [0f32; 9];
                let mut n = 0;
                for yy in ty.saturating_sub(1)..(ty + 2).min(th) {
                    for xx in tx.saturating_sub(1)..(tx + 2).min(tw) {
                        let s = own[yy * tw + xx];
                        if s.is_finite() {
                            v[n] = s;
                            n += 1;
                        }
                    }
                }
                let noise = if n == 0 {
                    f32::NAN
                } else {
                    let s = &mut v[..n];
                    s.sort_unstable_by(f32::total_cmp);
                    s[n / 2]
                };
                self.tile_noise[ty * tw + tx] = noise;
            }
        }
        // Tiles without any estimate near them take the median of all tiles.
        if self.tile_noise.iter().any(|v| !v.is_finite()) {
            let mut all = std::mem::take(&mut self.scratch_all);
            all.clear();
            all.extend(own.iter().copied().filter(|v| v.is_finite()));
            let fallback = if all.is_empty() {
                0.1
            } else {
                let mid = all.len() / 2;
                *all.select_nth_unstable_by(mid, f32::total_cmp).1
            };
            self.scratch_all = all;
            for v in self.tile_noise.iter_mut().filter(|v| !v.is_finite()) {
                *v = fallback;
            }
        }
        self.scratch = own;
    }
}

/// `(a * b) >> 16`: the high half of a 16-bit product (one vector instruction).
#[inline(always)]
fn mulhi(a: u16, b: u16) -> u16 {
    ((u32::from(a) * u32::from(b)) >> 16) as u16
}

/// The horizontal taps of one row into `out` (the pixels within the kernel's radius of the
/// row's ends are left as they were: no response is taken there). The taps sum to 256, so
/// the sum of 8-bit pixels fits 16 bits.
fn horizontal(taps: &[u16], row: &[u8], out: &mut [u16]) {
    let w = out.len();
    let r = taps.len() / 2;
    let out = &mut out[r..w - r];
    for (o, &p) in out.iter_mut().zip(&row[..w - 2 * r]) {
        *o = taps[0] * u16::from(p);
    }
    for (j, &t) in taps.iter().enumerate().skip(1) {
        for (o, &p) in out.iter_mut().zip(&row[j..w - 2 * r + j]) {
            *o += t * u16::from(p);
        }
    }
}

/// The vertical taps over the ring's rows `first ..` into `out`, in DN x 256: each product
/// keeps its high 16 bits (`t h / 256`), so the sum stays within 16 bits.
fn vertical(taps: &[u16], ring: &[u16], w: usize, slots: usize, first: usize, out: &mut [u16]) {
    let r = taps.len() / 2;
    let row = |j: usize| {
        let s = ((first + j) % slots) * w;
        &ring[s + r..s + w - r]
    };
    let out = &mut out[r..w - r];
    let t0 = taps[0] << 8;
    for (o, &h) in out.iter_mut().zip(row(0)) {
        *o = mulhi(h, t0);
    }
    for (j, &t) in taps.iter().enumerate().skip(1) {
        let tj = t << 8;
        for (o, &h) in out.iter_mut().zip(row(j)) {
            *o += mulhi(h, tj);
        }
    }
}

/// The median of nine values by the exchange network of Paeth (19 exchanges, no branches).
fn median9(mut p: [f32; 9]) -> f32 {
    // Plain comparisons (the means are finite): one min and one max instruction each.
    let mut x = |a: usize, b: usize| {
        let (u, v) = (p[a], p[b]);
        let (lo, hi) = if u < v { (u, v) } else { (v, u) };
        p[a] = lo;
        p[b] = hi;
    };
    for (a, b) in [
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 1),
        (3, 4),
        (6, 7),
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 3),
        (5, 8),
        (4, 7),
        (3, 6),
        (1, 4),
        (2, 5),
        (4, 7),
        (4, 2),
        (6, 4),
        (4, 2),
    ] {
        x(a, b);
    }
    p[4]
}

/// The median of a few values (the mean of the middle two for an even count).
fn median_small(v: &mut [f32]) -> f32 {
    let n = v.len();
    // Insertion sort: at most nine values, no allocation, no recursion.
    for i in 1..n {
        let x = v[i];
        let mut j = i;
        while j > 0 && v[j - 1] > x {
            v[j] = v[j - 1];
            j -= 1;
        }
        v[j] = x;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Offset of the vertex of the parabola through `(-1, l), (0, c), (1, r)`, within half a pixel.
fn parabola(l: f64, c: f64, r: f64) -> f64 {
    let den = l - 2.0 * c + r;
    if den >= 0.0 {
        return 0.0;
    }
    (0.5 * (l - r) / den).clamp(-0.5, 0.5)
}

/// Integer taps (summing to 256) of the pixel-integrated Gaussian of `sigma`, over a radius
/// of `ceil(2 sigma)` (at least 1, at most 5).
pub fn kernel_taps(sigma: f64) -> Vec<u16> {
    let r = ((2.0 * sigma).ceil() as usize).clamp(1, 5);
    let cdf = |x: f64| 0.5 * libm::erfc(-x / (sigma * std::f64::consts::SQRT_2));
    let raw: Vec<f64> = (0..=2 * r)
        .map(|i| {
            let c = i as f64 - r as f64;
            cdf(c + 0.5) - cdf(c - 0.5)
        })
        .collect();
    let total: f64 = raw.iter().sum();
    let mut taps: Vec<u16> = raw
        .iter()
        .map(|v| (v / total * 256.0).round().max(0.0) as u16)
        .collect();
    // Exactly 256: the rounding error goes to the centre tap.
    let sum: i32 = taps.iter().map(|&t| i32::from(t)).sum();
    let centre = &mut taps[r];
    *centre = (i32::from(*centre) + 256 - sum).clamp(0, 256) as u16;
    // 256 at the centre alone (a kernel narrower than a pixel) would overflow the vertical
    // pass's 16-bit product: one unit goes to each neighbour instead.
    if taps[r] == 256 {
        taps[r] = 254;
        taps[r - 1] += 1;
        taps[r + 1] += 1;
    }
    taps
}

#[cfg(test)]
mod tests {
    use super::*;

    fn noise_frame(w: usize, h: usize, level: f64, sigma: f64, seed: u64) -> Vec<u8> {
        let mut s = seed | 1;
        let mut unit = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..w * h)
            .map(|_| {
                // Box-Muller.
                let (a, b) = (unit().max(1e-12), unit());
                let n = (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos();
                (level + sigma * n).round().clamp(0.0, 255.0) as u8
            })
            .collect()
    }

    #[test]
    fn the_median_network_agrees_with_sorting() {
        let mut s = 12345u32;
        for _ in 0..2000 {
            let mut v = [0f32; 9];
            for x in v.iter_mut() {
                s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                *x = (s >> 24) as f32;
            }
            let mut sorted = v;
            sorted.sort_by(f32::total_cmp);
            assert_eq!(median9(v), sorted[4], "{v:?}");
        }
    }

    #[test]
    fn taps_sum_to_256_and_narrow_with_sigma() {
        for s in [0.3, 0.6, 1.0, 2.0, 3.0] {
            let t = kernel_taps(s);
            assert_eq!(t.iter().map(|&v| u32::from(v)).sum::<u32>(), 256, "{s}");
            assert_eq!(t.len() % 2, 1);
        }
        assert!(kernel_taps(0.5)[1] > kernel_taps(1.5)[kernel_taps(1.5).len() / 2]);
    }

    #[test]
    fn the_threshold_is_the_normal_quantile_of_the_rate() {
        assert!((upper_normal_quantile(0.5)).abs() < 1e-9);
        assert!((upper_normal_quantile(0.158_655_25) - 1.0).abs() < 1e-6);
        assert!((upper_normal_quantile(2.866_515_7e-7) - 5.0).abs() < 1e-5);
        let p = MatchedParams::default();
        // One false alarm in 1.92 Mpx.
        assert!(
            (p.detection_z() - 4.884).abs() < 0.01,
            "{}",
            p.detection_z()
        );
    }

    #[test]
    fn the_noise_of_the_response_is_measured_and_noise_alone_stays_below_the_rate() {
        let (w, h) = (640usize, 480usize);
        let mut mf = MatchedFilter::new(MatchedParams::default());
        let mut false_alarms = 0;
        let frames = 8;
        for k in 0..frames {
            let px = noise_frame(w, h, 30.0, 2.0, 11 + k);
            let f = Frame::new_checked(0, 0, w as u32, h as u32, w as u32, &px).unwrap();
            mf.run(&f, 2.0);
            let z = mf.detection_z() as f32;
            false_alarms += mf.peaks().iter().filter(|p| p.z >= z).count();
            // White noise of 2 DN through a kernel of energy sum k^2: its noise is
            // 2 sqrt(sum k^2), measured to a few percent (the 3x3 median of tiles).
            let want = 2.0 * mf.kernel_energy().sqrt();
            let got = mf.noise_at(300, 200);
            assert!((got / want - 1.0).abs() < 0.12, "{got} vs {want}");
            assert!((mf.background_at(10, 10) - 30.0).abs() < 0.5);
        }
        // 0.3 Mpx a frame: one false alarm expected in about 6 frames at the stated rate.
        assert!(false_alarms <= 4, "{false_alarms}");
    }

    #[test]
    fn a_point_source_at_snr_8_is_found_on_a_sloped_background() {
        let (w, h) = (200usize, 160usize);
        // Noise around 100 (no clipping), the background and source added on top.
        let mut px = noise_frame(w, h, 100.0, 1.5, 3);
        // Background rising from 20 to 60 DN across the frame, and a Gaussian source of
        // sigma 0.8 px whose ideal matched-filter SNR is 8.
        let sigma = 0.8;
        let k2 = 1.0 / (4.0 * std::f64::consts::PI * sigma * sigma);
        let flux = 8.0 * 1.5 / k2.sqrt();
        let (cx, cy) = (120.3, 77.6);
        for y in 0..h {
            for x in 0..w {
                let g = (-((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2))
                    / (2.0 * sigma * sigma))
                    .exp()
                    / (2.0 * std::f64::consts::PI * sigma * sigma);
                let v = f64::from(px[y * w + x]) - 80.0 + 40.0 * x as f64 / w as f64 + flux * g;
                px[y * w + x] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
        let f = Frame::new_checked(0, 0, w as u32, h as u32, w as u32, &px).unwrap();
        let mut mf = MatchedFilter::new(MatchedParams {
            psf_sigma_px: sigma,
            ..MatchedParams::default()
        });
        mf.run(&f, 2.0);
        let z = mf.detection_z() as f32;
        let found: Vec<&Peak> = mf.peaks().iter().filter(|p| p.z >= z).collect();
        assert_eq!(found.len(), 1, "{found:?}");
        let p = found[0];
        assert!((f64::from(p.sx) - cx).abs() < 0.5 && (f64::from(p.sy) - cy).abs() < 0.5);
        assert!(p.z > 5.5 && p.z < 11.0, "{p:?}");
        assert!(
            (f64::from(p.flux) / flux - 1.0).abs() < 0.35,
            "{} vs {flux}",
            p.flux
        );
        // The direct response agrees with the pass.
        let direct = mf.z_at(&f, p.x, p.y).unwrap();
        assert!(
            (direct - f64::from(p.z)).abs() < 1e-3,
            "{direct} vs {}",
            p.z
        );
    }
}
