//! Tabulated point-spread functions: the Airy pattern of a circular aperture (optionally
//! obstructed) and a defocused lens (a uniform blur disc, optionally softened by a Gaussian),
//! both integrated over the pixel area.
//!
//! A source's light on a pixel is the PSF integrated over that pixel's square. Near the
//! source that integral is tabulated once per simulator, as a function of the pixel centre's
//! offset from the source on a grid of `1/SUB` px, and read with bilinear interpolation; the
//! table is built from the PSF integrated over cells of `1/SUB` px (Gauss-Legendre points in
//! each cell), summed `SUB x SUB` cells to a pixel. Beyond the table (the Airy rings far
//! out) the PSF varies little across a pixel and a radial profile averaged over a pixel's
//! width serves. A source's own geometric spread (an LED group's image at close range) is a
//! Gaussian, folded in by Gauss-Hermite quadrature over a few shifted copies.

use crate::optics::{airy_lambda_n_px, GaussianPsf, PointSource, Rect, NEGLIGIBLE_E};
use crate::scenario::{CameraConfig, OpticsConfig, PsfKind};

/// The point-spread function of the scenario: the Gaussian model or a tabulated one (Airy,
/// defocus).
#[derive(Debug, Clone)]
pub enum Psf {
    /// Gaussian core + halo + glare wing.
    Gaussian(GaussianPsf),
    /// A tabulated, pixel-integrated PSF.
    Table(Box<TablePsf>),
}

impl Psf {
    /// From the optics and camera configuration (the Airy pattern's scale is the
    /// wavelength times the f-number over the pixel pitch).
    pub fn new(o: &OpticsConfig, cam: &CameraConfig) -> Psf {
        match o.psf {
            PsfKind::Gaussian => Psf::Gaussian(GaussianPsf::new(o)),
            PsfKind::Airy { obstruction } => {
                Psf::Table(Box::new(TablePsf::airy(airy_lambda_n_px(cam), obstruction)))
            }
            PsfKind::Defocus {
                radius_px,
                sigma_px,
            } => Psf::Table(Box::new(TablePsf::defocus(radius_px, sigma_px))),
        }
    }

    /// Half-size of the box outside which the source adds less than [`NEGLIGIBLE_E`] per pixel.
    pub fn radius(&self, p: &PointSource) -> f64 {
        match self {
            Psf::Gaussian(g) => g.radius(p),
            Psf::Table(t) => t.radius(p.electrons, p.spread_px),
        }
    }

    /// Adds the source's electrons to `acc`, a row-major buffer covering `rect`, on the pixels
    /// inside `clip` only (the whole source: `clip = rect`; a rolling-shutter band: its rows);
    /// `tmp` is scratch, grown as needed.
    pub fn add(
        &self,
        p: &PointSource,
        clip: Rect,
        rect: Rect,
        acc: &mut [f32],
        tmp: &mut Vec<f32>,
    ) {
        match self {
            Psf::Gaussian(g) => g.add(p, clip, rect, acc, tmp),
            Psf::Table(t) => {
                let r = t.radius(p.electrons, p.spread_px);
                let Some(own) = Rect::around(p.u, p.v, r, r)
                    .intersect(clip)
                    .and_then(|o| o.intersect(rect))
                else {
                    return;
                };
                t.add(p, own, rect, acc);
            }
        }
    }
}

/// Table steps per pixel.
const SUB: usize = 8;
/// Radial profile steps per pixel.
const RSUB: f64 = 8.0;
/// Farthest radius of the radial profile (px); the render box is capped there too.
pub const MAX_RADIUS_PX: f64 = 400.0;
/// Above this geometric spread (px) a source is rendered as a Gaussian of the combined
/// width (its own image dominates the PSF).
const MAX_QUADRATURE_SPREAD_PX: f64 = 3.0;
/// Below this spread (px) a source is rendered as a point.
const MIN_QUADRATURE_SPREAD_PX: f64 = 0.1;

/// Gauss-Legendre points and weights on `[-1/2, 1/2]` (3 points).
const GL3: [(f64, f64); 3] = [
    (-0.387_298_334_620_741_7, 5.0 / 18.0),
    (0.0, 8.0 / 18.0),
    (0.387_298_334_620_741_7, 5.0 / 18.0),
];

/// A pixel-integrated PSF held as tables.
#[derive(Debug, Clone)]
pub struct TablePsf {
    /// Half-size of the near table in pixels: offsets `-near..=near` in both axes.
    near: i32,
    /// Entries per axis of the near table (`2 near SUB + 1`).
    n: usize,
    /// Near table, row-major: share of the energy on a pixel whose centre is at offset
    /// `((i - near SUB) / SUB, (j - near SUB) / SUB)` from the source.
    table: Vec<f32>,
    /// Share of the energy per pixel at radius `k / RSUB` px (averaged over a pixel's width).
    radial: Vec<f32>,
    /// Largest per-pixel share at a Chebyshev distance of at least `r` px, `r = 0..`.
    tail_max: Vec<f32>,
    /// Standard deviation of a Gaussian with the same core (for very spread sources).
    pub equivalent_sigma_px: f64,
}

/// Point value of the Airy pattern of unit energy at radius `r` (px) for `lambda_n` =
/// wavelength x f-number in pixels and central obstruction `eps`.
pub fn airy_point(r: f64, lambda_n: f64, eps: f64) -> f64 {
    let x = std::f64::consts::PI * r / lambda_n;
    let amp = |x: f64| {
        if x.abs() < 1e-6 {
            1.0 - x * x / 8.0
        } else {
            2.0 * libm::j1(x) / x
        }
    };
    let a = amp(x) - eps * eps * amp(eps * x);
    std::f64::consts::PI / (4.0 * lambda_n * lambda_n * (1.0 - eps * eps)) * a * a
}

/// Energy of the unobstructed Airy pattern within radius `r` (px): `1 - J0(x)^2 - J1(x)^2`.
pub fn airy_encircled(r: f64, lambda_n: f64) -> f64 {
    let x = std::f64::consts::PI * r / lambda_n;
    1.0 - libm::j0(x).powi(2) - libm::j1(x).powi(2)
}

impl TablePsf {
    /// The Airy pattern for `lambda_n` (wavelength x f-number, in pixels) and obstruction
    /// `eps` in `[0, 1)`.
    pub fn airy(lambda_n: f64, eps: f64) -> TablePsf {
        let near = ((6.0 * lambda_n).ceil() as i32).clamp(8, 32);
        let point = |x: f64, y: f64| airy_point(x.hypot(y), lambda_n, eps);
        let cells = cell_grid(near, |x0, y0| {
            let h = 1.0 / SUB as f64;
            let mut s = 0.0;
            for &(a, wa) in &GL3 {
                for &(b, wb) in &GL3 {
                    s += wa * wb * point(x0 + h * (0.5 + a), y0 + h * (0.5 + b));
                }
            }
            s * h * h
        });
        let radial = radial_profile(|r| airy_point(r, lambda_n, eps));
        // The core of the unobstructed pattern is close to a Gaussian of 0.42 lambda N.
        TablePsf::from_cells(near, &cells, radial, 0.42 * lambda_n)
    }

    /// A uniform disc of radius `radius_px` convolved with a Gaussian of `sigma_px`.
    pub fn defocus(radius_px: f64, sigma_px: f64) -> TablePsf {
        let reach = radius_px + 5.0 * sigma_px + 1.5;
        let near = (reach.ceil() as i32).max(2);
        let r2 = radius_px * radius_px;
        // The disc's coverage of each cell, by 8 x 8 points (cells wholly inside or outside
        // are decided from their corners).
        let h = 1.0 / SUB as f64;
        let mut cells = cell_grid(near, |x0, y0| {
            let corners = [(x0, y0), (x0 + h, y0), (x0, y0 + h), (x0 + h, y0 + h)];
            let inside = corners.iter().filter(|(x, y)| x * x + y * y <= r2).count();
            match inside {
                4 => h * h,
                0 if nearest_sq(x0, y0, h) > r2 => 0.0,
                _ => {
                    let mut n = 0u32;
                    for i in 0..8 {
                        for j in 0..8 {
                            let x = x0 + h * (f64::from(i) + 0.5) / 8.0;
                            let y = y0 + h * (f64::from(j) + 0.5) / 8.0;
                            n += u32::from(x * x + y * y <= r2);
                        }
                    }
                    h * h * f64::from(n) / 64.0
                }
            }
        });
        if sigma_px > 0.0 {
            blur_cells(&mut cells, sigma_px * SUB as f64);
        }
        // The disc is the whole energy: normalise what the sampling left.
        let sum: f64 = cells.values.iter().sum();
        if sum > 0.0 {
            for c in &mut cells.values {
                *c /= sum;
            }
        }
        let eq = (0.25 * r2 + sigma_px * sigma_px).sqrt().max(0.3);
        TablePsf::from_cells(near, &cells, vec![0.0; 2], eq)
    }

    fn from_cells(
        near: i32,
        cells: &Cells,
        radial: Vec<f32>,
        equivalent_sigma_px: f64,
    ) -> TablePsf {
        let sub = SUB as i32;
        let n = (2 * near * sub + 1) as usize;
        let mut table = vec![0.0f32; n * n];
        // Summed-area table of the cells.
        let w = cells.side;
        let mut sat = vec![0.0f64; (w + 1) * (w + 1)];
        for j in 0..w {
            let mut row = 0.0;
            for i in 0..w {
                row += cells.values[j * w + i];
                sat[(j + 1) * (w + 1) + i + 1] = sat[j * (w + 1) + i + 1] + row;
            }
        }
        let rect_sum = |k0: usize, l0: usize, k1: usize, l1: usize| {
            sat[l1 * (w + 1) + k1] - sat[l0 * (w + 1) + k1] - sat[l1 * (w + 1) + k0]
                + sat[l0 * (w + 1) + k0]
        };
        for j in 0..n {
            for i in 0..n {
                // Pixel centre at offset a / SUB covers cells a - SUB/2 .. a + SUB/2 - 1.
                let a = i as i32 - near * sub;
                let b = j as i32 - near * sub;
                let k0 = (a - sub / 2 - cells.first) as usize;
                let l0 = (b - sub / 2 - cells.first) as usize;
                table[j * n + i] = rect_sum(k0, l0, k0 + SUB, l0 + SUB) as f32;
            }
        }
        // The largest share at each Chebyshev distance and beyond.
        let cheb_max = (MAX_RADIUS_PX as usize) + 2;
        let mut tail_max = vec![0.0f32; cheb_max + 1];
        for j in 0..n {
            for i in 0..n {
                let d = (i as i32 - near * sub)
                    .abs()
                    .max((j as i32 - near * sub).abs()) as usize
                    / SUB;
                tail_max[d] = tail_max[d].max(table[j * n + i]);
            }
        }
        for (k, &v) in radial.iter().enumerate() {
            let r = (k as f64 / RSUB) as usize;
            // A pixel at Chebyshev distance d is at least d away.
            if r >= near as usize && r < tail_max.len() {
                tail_max[r] = tail_max[r].max(v);
            }
        }
        for r in (0..cheb_max).rev() {
            tail_max[r] = tail_max[r].max(tail_max[r + 1]);
        }
        TablePsf {
            near,
            n,
            table,
            radial,
            tail_max,
            equivalent_sigma_px,
        }
    }

    /// Share of the energy on the pixel whose centre is `(dx, dy)` px from the source.
    #[inline]
    pub fn share(&self, dx: f64, dy: f64) -> f64 {
        let near = f64::from(self.near);
        if dx.abs() <= near && dy.abs() <= near {
            let last = (self.n - 1) as f64;
            let fx = ((dx + near) * SUB as f64).clamp(0.0, last);
            let fy = ((dy + near) * SUB as f64).clamp(0.0, last);
            let (i0, j0) = (fx.floor() as usize, fy.floor() as usize);
            let (i1, j1) = ((i0 + 1).min(self.n - 1), (j0 + 1).min(self.n - 1));
            let (tx, ty) = ((fx - i0 as f64) as f32, (fy - j0 as f64) as f32);
            let t = &self.table;
            let top = t[j0 * self.n + i0] + (t[j0 * self.n + i1] - t[j0 * self.n + i0]) * tx;
            let bot = t[j1 * self.n + i0] + (t[j1 * self.n + i1] - t[j1 * self.n + i0]) * tx;
            return f64::from(top + (bot - top) * ty);
        }
        self.radial_share((dx * dx + dy * dy).sqrt())
    }

    #[inline]
    fn radial_share(&self, r: f64) -> f64 {
        let f = r * RSUB;
        let k = f as usize;
        if k + 1 >= self.radial.len() {
            return 0.0;
        }
        let t = (f - k as f64) as f32;
        f64::from(self.radial[k] + (self.radial[k + 1] - self.radial[k]) * t)
    }

    /// Half-size of the box outside which a point source of `electrons` adds less than
    /// [`NEGLIGIBLE_E`] per pixel (at least 1, at most [`MAX_RADIUS_PX`]).
    pub fn radius(&self, electrons: f64, spread_px: f64) -> f64 {
        if spread_px > MAX_QUADRATURE_SPREAD_PX {
            let s = (spread_px * spread_px + self.equivalent_sigma_px * self.equivalent_sigma_px)
                .sqrt();
            let peak = electrons / (2.0 * std::f64::consts::PI * s * s);
            let r = if peak <= NEGLIGIBLE_E {
                1.0
            } else {
                s * (2.0 * (peak / NEGLIGIBLE_E).ln()).sqrt()
            };
            return r.clamp(1.0, MAX_RADIUS_PX);
        }
        let limit = (NEGLIGIBLE_E / electrons.max(1e-300)) as f32;
        let r = self.tail_max.partition_point(|&m| m >= limit);
        let spread = if spread_px >= MIN_QUADRATURE_SPREAD_PX {
            3.0 * spread_px
        } else {
            0.0
        };
        (r as f64 + 1.0 + spread).clamp(1.0, MAX_RADIUS_PX)
    }

    /// Adds the point source `p` (its electrons and its geometric spread) to `acc`
    /// (row-major over `rect`), on the pixels of `own` only (`own` inside `rect`).
    pub fn add(&self, p: &PointSource, own: Rect, rect: Rect, acc: &mut [f32]) {
        let (u, v, electrons, spread_px) = (p.u, p.v, p.electrons, p.spread_px);
        if spread_px > MAX_QUADRATURE_SPREAD_PX {
            let s = (spread_px * spread_px + self.equivalent_sigma_px * self.equivalent_sigma_px)
                .sqrt();
            add_gaussian(u, v, electrons, s, own, rect, acc);
            return;
        }
        if spread_px < MIN_QUADRATURE_SPREAD_PX {
            self.add_point(u, v, electrons, own, rect, acc);
            return;
        }
        let nodes: &[(f64, f64)] = if spread_px <= 0.6 {
            &GH3
        } else if spread_px <= 1.5 {
            &GH5
        } else {
            &GH7
        };
        let scale = spread_px * std::f64::consts::SQRT_2;
        let norm = 1.0 / std::f64::consts::PI;
        for &(tx, wx) in nodes {
            for &(ty, wy) in nodes {
                let e = electrons * wx * wy * norm;
                if e > 1e-9 {
                    self.add_point(u + scale * tx, v + scale * ty, e, own, rect, acc);
                }
            }
        }
    }

    fn add_point(&self, u: f64, v: f64, electrons: f64, own: Rect, rect: Rect, acc: &mut [f32]) {
        let stride = rect.width();
        let near = f64::from(self.near);
        for y in own.y0..own.y1 {
            let dy = f64::from(y) - v;
            let row = (y - rect.y0) as usize * stride;
            let out =
                &mut acc[row + (own.x0 - rect.x0) as usize..row + (own.x1 - rect.x0) as usize];
            if dy.abs() > near {
                for (i, o) in out.iter_mut().enumerate() {
                    let dx = f64::from(own.x0) + i as f64 - u;
                    *o += (electrons * self.radial_share((dx * dx + dy * dy).sqrt())) as f32;
                }
            } else {
                for (i, o) in out.iter_mut().enumerate() {
                    let dx = f64::from(own.x0) + i as f64 - u;
                    *o += (electrons * self.share(dx, dy)) as f32;
                }
            }
        }
    }
}

/// Gauss-Hermite nodes and weights (for `exp(-t^2)`), 3, 5 and 7 points.
const GH3: [(f64, f64); 3] = [
    (-1.224_744_871_391_589, 0.295_408_975_150_919_3),
    (0.0, 1.181_635_900_603_677),
    (1.224_744_871_391_589, 0.295_408_975_150_919_3),
];
const GH5: [(f64, f64); 5] = [
    (-2.020_182_870_456_086, 0.019_953_242_059_045_91),
    (-0.958_572_464_613_818_5, 0.393_619_323_152_241_2),
    (0.0, 0.945_308_720_482_941_9),
    (0.958_572_464_613_818_5, 0.393_619_323_152_241_2),
    (2.020_182_870_456_086, 0.019_953_242_059_045_91),
];
const GH7: [(f64, f64); 7] = [
    (-2.651_961_356_835_233, 0.000_971_781_245_099_519_2),
    (-1.673_551_628_767_471, 0.054_515_582_819_127_03),
    (-0.816_287_882_858_964_7, 0.425_607_252_610_127_8),
    (0.0, 0.810_264_617_556_807_3),
    (0.816_287_882_858_964_7, 0.425_607_252_610_127_8),
    (1.673_551_628_767_471, 0.054_515_582_819_127_03),
    (2.651_961_356_835_233, 0.000_971_781_245_099_519_2),
];

/// A pixel-integrated Gaussian (erf per axis), for sources much wider than the PSF.
fn add_gaussian(u: f64, v: f64, electrons: f64, s: f64, own: Rect, rect: Rect, acc: &mut [f32]) {
    let (w, h) = (own.width(), own.height());
    let mut fx = vec![0.0f32; w];
    let mut fy = vec![0.0f32; h];
    crate::optics::pixel_fractions(u, s, own.x0, &mut fx);
    crate::optics::pixel_fractions(v, s, own.y0, &mut fy);
    let stride = rect.width();
    let e = electrons as f32;
    for (j, y) in (own.y0..own.y1).enumerate() {
        let row = (y - rect.y0) as usize * stride + (own.x0 - rect.x0) as usize;
        let ey = e * fy[j];
        for (o, &x) in acc[row..row + w].iter_mut().zip(&fx) {
            *o += ey * x;
        }
    }
}

/// Energy of the PSF on cells of `1/SUB` px: cell `k` of an axis spans
/// `[k / SUB, (k + 1) / SUB)`, `k` from `first`.
#[derive(Debug)]
struct Cells {
    first: i32,
    side: usize,
    values: Vec<f64>,
}

/// The cells a near table of half-size `near` px needs, each from `cell(x0, y0)` (its
/// lower corner, px).
fn cell_grid(near: i32, cell: impl Fn(f64, f64) -> f64) -> Cells {
    let sub = SUB as i32;
    let first = -near * sub - sub / 2;
    let side = (2 * near * sub + sub) as usize;
    let h = 1.0 / SUB as f64;
    let mut values = vec![0.0; side * side];
    for j in 0..side {
        for i in 0..side {
            let x0 = f64::from(first + i as i32) * h;
            let y0 = f64::from(first + j as i32) * h;
            values[j * side + i] = cell(x0, y0);
        }
    }
    Cells {
        first,
        side,
        values,
    }
}

/// Squared distance from the origin to the nearest point of the cell `[x0, x0+h) x [y0, y0+h)`.
fn nearest_sq(x0: f64, y0: f64, h: f64) -> f64 {
    let nx = if x0 > 0.0 {
        x0
    } else if x0 + h < 0.0 {
        x0 + h
    } else {
        0.0
    };
    let ny = if y0 > 0.0 {
        y0
    } else if y0 + h < 0.0 {
        y0 + h
    } else {
        0.0
    };
    nx * nx + ny * ny
}

/// Separable Gaussian blur of the cells, `sigma` in cells.
fn blur_cells(cells: &mut Cells, sigma: f64) {
    let reach = (4.0 * sigma).ceil() as i64;
    let kernel: Vec<f64> = (-reach..=reach)
        .map(|k| (-0.5 * (k as f64 / sigma).powi(2)).exp())
        .collect();
    let ksum: f64 = kernel.iter().sum();
    let kernel: Vec<f64> = kernel.iter().map(|k| k / ksum).collect();
    let n = cells.side as i64;
    let mut tmp = vec![0.0; cells.values.len()];
    for pass in 0..2 {
        for j in 0..n {
            for i in 0..n {
                let mut s = 0.0;
                for (t, &k) in kernel.iter().enumerate() {
                    let o = t as i64 - reach;
                    let (x, y) = if pass == 0 { (i + o, j) } else { (i, j + o) };
                    if (0..n).contains(&x) && (0..n).contains(&y) {
                        s += k * cells.values[(y * n + x) as usize];
                    }
                }
                tmp[(j * n + i) as usize] = s;
            }
        }
        std::mem::swap(&mut cells.values, &mut tmp);
    }
}

/// Per-pixel share at radius `k / RSUB`, `k = 0..`, of a radial PSF: its point value
/// averaged over a radial interval of one pixel (the rings far out are narrower than a
/// few pixels, so a pixel sees their mean more than their peaks).
fn radial_profile(point: impl Fn(f64) -> f64) -> Vec<f32> {
    let len = (MAX_RADIUS_PX * RSUB) as usize + 2;
    (0..len)
        .map(|k| {
            let r = k as f64 / RSUB;
            let mut s = 0.0;
            for q in 0..16 {
                s += point((r - 0.5 + (f64::from(q) + 0.5) / 16.0).abs());
            }
            (s / 16.0) as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn render(psf: &TablePsf, u: f64, v: f64, e: f64, spread: f64, half: i32) -> (Rect, Vec<f32>) {
        let rect = Rect {
            x0: 0,
            y0: 0,
            x1: 2 * half + 1,
            y1: 2 * half + 1,
        };
        let mut acc = vec![0.0f32; rect.area()];
        let p = PointSource {
            u,
            v,
            electrons: e,
            spread_px: spread,
        };
        psf.add(&p, rect, rect, &mut acc);
        (rect, acc)
    }

    fn centroid(rect: Rect, acc: &[f32]) -> (f64, f64, f64) {
        let w = rect.width();
        let (mut s, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for (k, &a) in acc.iter().enumerate() {
            let a = f64::from(a);
            s += a;
            sx += a * (k % w) as f64;
            sy += a * (k / w) as f64;
        }
        (s, sx / s, sy / s)
    }

    #[test]
    fn airy_encircled_energy_matches_the_closed_form() {
        // f/8 at 940 nm on 3.45 um pixels.
        let ln = 0.94 * 8.0 / 3.45;
        let psf = TablePsf::airy(ln, 0.0);
        let (rect, acc) = render(&psf, 150.3, 149.8, 1.0, 0.0, 300);
        let w = rect.width();
        for r in [10.0, 30.0, 100.0] {
            let mut s = 0.0;
            for (k, &a) in acc.iter().enumerate() {
                let (x, y) = ((k % w) as f64 - 150.3, (k / w) as f64 - 149.8);
                if x.hypot(y) <= r {
                    s += f64::from(a);
                }
            }
            let want = airy_encircled(r, ln);
            assert!((s - want).abs() < 2e-3, "r {r}: {s} vs {want}");
        }
    }

    #[test]
    fn airy_first_dark_ring_holds_84_percent() {
        // A slow lens (lambda N = 8 px) so that the ring spans several pixels.
        let ln = 8.0;
        let psf = TablePsf::airy(ln, 0.0);
        let (rect, acc) = render(&psf, 60.0, 60.0, 1.0, 0.0, 60);
        let w = rect.width();
        let ring = 1.22 * ln;
        let mut inside = 0.0;
        // Azimuthal means in 1 px annuli: the minimum is at the first dark ring.
        let mut annulus = [0.0f64; 30];
        let mut count = [0usize; 30];
        for (k, &a) in acc.iter().enumerate() {
            let r = ((k % w) as f64 - 60.0).hypot((k / w) as f64 - 60.0);
            if r <= ring {
                inside += f64::from(a);
            }
            if (r.round() as usize) < 30 {
                annulus[r.round() as usize] += f64::from(a);
                count[r.round() as usize] += 1;
            }
        }
        assert!((inside - 0.838).abs() < 0.01, "{inside}");
        let mean: Vec<f64> = (0..30).map(|k| annulus[k] / count[k] as f64).collect();
        let first_min = (1..29)
            .find(|&k| mean[k] < mean[k - 1] && mean[k] < mean[k + 1])
            .unwrap();
        assert!(
            (first_min as f64 - ring).abs() <= 1.0,
            "minimum at {first_min} px, ring at {ring}"
        );
    }

    #[test]
    fn airy_energy_and_centroid() {
        let ln = 2.18;
        for eps in [0.0, 0.4] {
            let psf = TablePsf::airy(ln, eps);
            for spread in [0.0, 0.4, 1.2, 5.0] {
                let (rect, acc) = render(&psf, 250.37, 249.71, 1000.0, spread, 250);
                let (s, cx, cy) = centroid(rect, &acc);
                // The wings beyond 250 px hold about 2 / (pi x) of the energy, 0.18 %, less
                // beyond the square's corners (with the spread of 5 px all is in a Gaussian).
                let lost = 2.0 / (std::f64::consts::PI * std::f64::consts::PI * 250.0 / ln);
                let kept = s / 1000.0;
                assert!(
                    kept <= 1.0 + 1e-3 && kept > 1.0 - lost - 1.5e-3,
                    "eps {eps} spread {spread}: {s}"
                );
                assert!(
                    (cx - 250.37).abs() < 0.01 && (cy - 249.71).abs() < 0.01,
                    "{cx} {cy}"
                );
            }
        }
    }

    #[test]
    fn obstruction_moves_energy_into_the_rings() {
        let ln = 4.0;
        let clear = TablePsf::airy(ln, 0.0);
        let ring = TablePsf::airy(ln, 0.5);
        assert!(ring.share(0.0, 0.0) < clear.share(0.0, 0.0));
        let r = 1.22 * ln;
        let outside = |p: &TablePsf| {
            let (rect, acc) = render(p, 50.0, 50.0, 1.0, 0.0, 50);
            let w = rect.width();
            acc.iter()
                .enumerate()
                .filter(|(k, _)| ((k % w) as f64 - 50.0).hypot((k / w) as f64 - 50.0) > r)
                .map(|(_, &a)| f64::from(a))
                .sum::<f64>()
        };
        assert!(outside(&ring) > outside(&clear) + 0.05);
    }

    #[test]
    fn defocus_is_a_uniform_disc() {
        let psf = TablePsf::defocus(4.0, 0.0);
        let (rect, acc) = render(&psf, 20.25, 19.6, 1000.0, 0.0, 20);
        let (s, cx, cy) = centroid(rect, &acc);
        assert!((s - 1000.0).abs() < 1e-2, "{s}");
        assert!(
            (cx - 20.25).abs() < 0.01 && (cy - 19.6).abs() < 0.01,
            "{cx} {cy}"
        );
        let w = rect.width();
        // Pixels well inside the disc each get 1 / (pi R^2), nothing beyond it.
        let flat = 1000.0 / (std::f64::consts::PI * 16.0);
        for (k, &a) in acc.iter().enumerate() {
            let r = ((k % w) as f64 - 20.25).hypot((k / w) as f64 - 19.6);
            if r < 2.8 {
                assert!(
                    (f64::from(a) - flat).abs() < 0.01 * flat,
                    "r {r}: {a} vs {flat}"
                );
            }
            if r > 4.0 + 0.75 {
                assert_eq!(a, 0.0, "r {r}");
            }
        }
        // Softened: the same energy, no longer flat near the edge.
        let soft = TablePsf::defocus(4.0, 0.5);
        let (rect, acc) = render(&soft, 20.25, 19.6, 1000.0, 0.0, 20);
        let (s, cx, _) = centroid(rect, &acc);
        assert!(
            (s - 1000.0).abs() < 1e-2 && (cx - 20.25).abs() < 0.01,
            "{s} {cx}"
        );
    }

    #[test]
    fn radius_bounds_the_rendered_light() {
        let psf = TablePsf::airy(2.18, 0.0);
        for e in [50.0, 5e3, 1e6] {
            let r = psf.radius(e, 0.0);
            // Just outside the box a pixel gets less than the negligible level.
            let edge = (0..360)
                .map(|d| {
                    let a = f64::from(d).to_radians();
                    e * psf.share((r + 1.0) * a.cos(), (r + 1.0) * a.sin())
                })
                .fold(0.0, f64::max);
            assert!(edge < NEGLIGIBLE_E, "e {e}: r {r}, edge {edge}");
        }
        assert!(psf.radius(50.0, 0.0) < psf.radius(1e6, 0.0));
    }
}
