//! Radiometry (watts to electrons) and the point-spread function, integrated over pixels
//! (the Gaussian model here; the tabulated Airy and defocus models, and the choice among them, in
//! `crate::psf`).

use crate::scenario::{CameraConfig, OpticsConfig};

/// Planck constant times the speed of light (J m).
const HC: f64 = 6.626_070_15e-34 * 299_792_458.0;

/// Conversion of radiant quantities to electrons in one exposure.
#[derive(Debug, Clone, Copy)]
pub struct Radiometry {
    /// Electrons from a point source of 1 W/sr at 1 m (on axis, clear air).
    pub point_e: f64,
    /// Electrons per pixel from an extended source of 1 W m^-2 sr^-1 (on axis).
    pub extended_e: f64,
}

impl Radiometry {
    /// From the camera's aperture, transmission, quantum efficiency and exposure.
    pub fn new(cam: &CameraConfig) -> Radiometry {
        let pitch = cam.pixel_pitch_um * 1e-6;
        let focal_m = cam.focal_px * pitch;
        let aperture = focal_m / cam.f_number;
        let area = std::f64::consts::PI * 0.25 * aperture * aperture;
        let photon_j = HC / (cam.wavelength_nm * 1e-9);
        let per_joule = cam.transmission * cam.quantum_efficiency / photon_j;
        let exposure = cam.exposure_us * 1e-6;
        let point_e = area * per_joule * exposure;
        // A pixel subtends (1 / focal_px)^2 sr.
        let extended_e = point_e / (cam.focal_px * cam.focal_px);
        Radiometry {
            point_e,
            extended_e,
        }
    }
}

/// Wavelength times f-number in pixels: the Airy pattern's scale (first dark ring at 1.22
/// times it).
pub fn airy_lambda_n_px(cam: &CameraConfig) -> f64 {
    cam.wavelength_nm * 1e-3 * cam.f_number / cam.pixel_pitch_um
}

/// The Gaussian point-spread function: Gaussian core + Gaussian halo + Moffat (beta 1.5)
/// glare wing.
#[derive(Debug, Clone, Copy)]
pub struct GaussianPsf {
    /// Core standard deviation (px).
    pub core_sigma: f64,
    /// Energy share of the halo.
    pub halo_weight: f64,
    /// Halo standard deviation (px).
    pub halo_sigma: f64,
    /// Energy share of the glare wing.
    pub glare_weight: f64,
    /// Moffat alpha of the glare wing (px).
    pub glare_alpha: f64,
}

/// Contributions below this many electrons per pixel are not rendered (the read noise is
/// several electrons, so they are invisible).
pub const NEGLIGIBLE_E: f64 = 0.05;

/// A rectangle of pixels `[x0, x1) x [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// First column.
    pub x0: i32,
    /// First row.
    pub y0: i32,
    /// One past the last column.
    pub x1: i32,
    /// One past the last row.
    pub y1: i32,
}

impl Rect {
    /// The square of half-size `r` around `(u, v)`.
    pub fn around(u: f64, v: f64, rx: f64, ry: f64) -> Rect {
        Rect {
            x0: (u - rx).floor() as i32,
            y0: (v - ry).floor() as i32,
            x1: (u + rx).ceil() as i32 + 1,
            y1: (v + ry).ceil() as i32 + 1,
        }
    }

    /// Intersection with the image `[0, w) x [0, h)`; `None` if empty.
    pub fn clip(self, w: u32, h: u32) -> Option<Rect> {
        let r = Rect {
            x0: self.x0.max(0),
            y0: self.y0.max(0),
            x1: self.x1.min(w as i32),
            y1: self.y1.min(h as i32),
        };
        (r.x0 < r.x1 && r.y0 < r.y1).then_some(r)
    }

    /// Smallest rectangle holding both.
    pub fn union(self, o: Rect) -> Rect {
        Rect {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }

    /// Intersection of the two; `None` if empty.
    pub fn intersect(self, o: Rect) -> Option<Rect> {
        let r = Rect {
            x0: self.x0.max(o.x0),
            y0: self.y0.max(o.y0),
            x1: self.x1.min(o.x1),
            y1: self.y1.min(o.y1),
        };
        (r.x0 < r.x1 && r.y0 < r.y1).then_some(r)
    }

    /// Whether the two overlap or touch.
    pub fn touches(self, o: Rect) -> bool {
        self.x0 <= o.x1 && o.x0 <= self.x1 && self.y0 <= o.y1 && o.y0 <= self.y1
    }

    /// Width in pixels.
    pub fn width(self) -> usize {
        (self.x1 - self.x0).max(0) as usize
    }

    /// Height in pixels.
    pub fn height(self) -> usize {
        (self.y1 - self.y0).max(0) as usize
    }

    /// Number of pixels.
    pub fn area(self) -> usize {
        self.width() * self.height()
    }

    /// Whether `o` lies inside.
    pub fn contains(self, o: Rect) -> bool {
        o.x0 >= self.x0 && o.y0 >= self.y0 && o.x1 <= self.x1 && o.y1 <= self.y1
    }
}

/// One point-like source in the image: a position, the electrons it delivers in total, and
/// its own geometric spread (RMS radius of its image in px) convolved with the PSF.
#[derive(Debug, Clone, Copy)]
pub struct PointSource {
    /// Column of the centre (pixel centres at integers).
    pub u: f64,
    /// Row of the centre.
    pub v: f64,
    /// Total electrons collected from it in the exposure.
    pub electrons: f64,
    /// Standard deviation of its geometric image (px).
    pub spread_px: f64,
}

/// Fraction of a unit 1D Gaussian `N(c, s^2)` landing on pixels `lo..lo+out.len()` (pixel
/// `i` covers `[i - 0.5, i + 0.5)`).
pub fn pixel_fractions(c: f64, s: f64, lo: i32, out: &mut [f32]) {
    let k = std::f64::consts::FRAC_1_SQRT_2 / s;
    let mut prev = libm::erf((f64::from(lo) - 0.5 - c) * k);
    for (i, o) in out.iter_mut().enumerate() {
        let next = libm::erf((f64::from(lo) + i as f64 + 0.5 - c) * k);
        *o = (0.5 * (next - prev)) as f32;
        prev = next;
    }
}

impl GaussianPsf {
    /// From the optics configuration.
    pub fn new(o: &OpticsConfig) -> GaussianPsf {
        GaussianPsf {
            core_sigma: o.core_sigma_px,
            halo_weight: o.halo_weight,
            halo_sigma: o.halo_sigma_px,
            glare_weight: o.glare_weight,
            glare_alpha: o.glare_alpha_px,
        }
    }

    fn sigmas(&self, p: &PointSource) -> (f64, f64) {
        let g2 = p.spread_px * p.spread_px;
        (
            (self.core_sigma * self.core_sigma + g2).sqrt().max(0.05),
            (self.halo_sigma * self.halo_sigma + g2).sqrt().max(0.05),
        )
    }

    /// Half-size of the box outside which the source adds less than [`NEGLIGIBLE_E`] per pixel.
    pub fn radius(&self, p: &PointSource) -> f64 {
        let (sc, sh) = self.sigmas(p);
        let gauss_r = |w: f64, s: f64| {
            let peak = w * p.electrons / (2.0 * std::f64::consts::PI * s * s);
            if peak <= NEGLIGIBLE_E {
                0.0
            } else {
                s * (2.0 * (peak / NEGLIGIBLE_E).ln()).sqrt()
            }
        };
        let core_w = 1.0 - self.halo_weight - self.glare_weight;
        let mut r = gauss_r(core_w, sc)
            .max(gauss_r(self.halo_weight, sh))
            .max(1.0);
        let a = self.glare_alpha;
        let glare_peak = self.glare_weight * p.electrons * 0.5 / (std::f64::consts::PI * a * a);
        if glare_peak > NEGLIGIBLE_E {
            // (1 + r^2/a^2)^-1.5 = NEGLIGIBLE / peak
            let q = (glare_peak / NEGLIGIBLE_E).powf(2.0 / 3.0) - 1.0;
            r = r.max(a * q.max(0.0).sqrt());
        }
        r.min(400.0)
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
        let (sc, sh) = self.sigmas(p);
        let r = self.radius(p);
        let Some(own) = Rect::around(p.u, p.v, r, r)
            .intersect(clip)
            .and_then(|o| o.intersect(rect))
        else {
            return;
        };
        let (w, h) = (own.width(), own.height());
        tmp.clear();
        tmp.resize(2 * (w + h), 0.0);
        let (cx, rest) = tmp.split_at_mut(w);
        let (cy, rest) = rest.split_at_mut(h);
        let (hx, hy) = rest.split_at_mut(w);
        pixel_fractions(p.u, sc, own.x0, cx);
        pixel_fractions(p.v, sc, own.y0, cy);
        pixel_fractions(p.u, sh, own.x0, hx);
        pixel_fractions(p.v, sh, own.y0, hy);
        let core_e = ((1.0 - self.halo_weight - self.glare_weight) * p.electrons) as f32;
        let halo_e = (self.halo_weight * p.electrons) as f32;
        let stride = rect.width();
        let a = self.glare_alpha;
        let glare_peak = self.glare_weight * p.electrons * 0.5 / (std::f64::consts::PI * a * a);
        let with_glare = glare_peak > NEGLIGIBLE_E;
        let inv_a2 = (1.0 / (a * a)) as f32;
        for (j, y) in (own.y0..own.y1).enumerate() {
            let row = (y - rect.y0) as usize * stride + (own.x0 - rect.x0) as usize;
            let out = &mut acc[row..row + w];
            let (cyj, hyj) = (core_e * cy[j], halo_e * hy[j]);
            for i in 0..w {
                out[i] += cyj * cx[i] + hyj * hx[i];
            }
            if with_glare {
                let dy = (f64::from(y) - p.v) as f32;
                let gp = glare_peak as f32;
                for (i, o) in out.iter_mut().enumerate() {
                    let dx = (f64::from(own.x0) + i as f64 - p.u) as f32;
                    let q = 1.0 + (dx * dx + dy * dy) * inv_a2;
                    *o += gp / (q * q.sqrt());
                }
            }
        }
    }
}

/// Relative radiant intensity of an emitter with half-intensity half-angle `half_deg` at
/// `cos_theta` off its axis: `cos^m`, `m = ln 0.5 / ln cos(half)`; zero behind it.
pub fn emission(cos_theta: f64, half_deg: f64) -> f64 {
    if cos_theta <= 0.0 {
        return 0.0;
    }
    let m = 0.5f64.ln() / half_deg.to_radians().cos().ln();
    cos_theta.powf(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn psf() -> GaussianPsf {
        GaussianPsf::new(&OpticsConfig::default())
    }

    #[test]
    fn pixel_fractions_sum_to_one_and_centre() {
        let mut f = vec![0.0f32; 21];
        pixel_fractions(10.3, 0.8, 0, &mut f);
        let sum: f32 = f.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5, "{sum}");
        let mean: f32 = f.iter().enumerate().map(|(i, &w)| i as f32 * w).sum();
        assert!((mean - 10.3).abs() < 1e-3, "{mean}");
        // Centred on a pixel: the central pixel holds erf(0.5/(0.8 sqrt 2)) of the energy.
        pixel_fractions(10.0, 0.8, 0, &mut f);
        assert!((f64::from(f[10]) - libm::erf(0.5 / (0.8 * 2f64.sqrt()))).abs() < 1e-6);
    }

    #[test]
    fn point_source_energy_is_conserved_without_glare() {
        let mut p = psf();
        p.glare_weight = 0.0;
        let src = PointSource {
            u: 20.4,
            v: 19.7,
            electrons: 1000.0,
            spread_px: 0.3,
        };
        let rect = Rect {
            x0: 0,
            y0: 0,
            x1: 40,
            y1: 40,
        };
        let mut acc = vec![0.0f32; rect.area()];
        let mut tmp = Vec::new();
        p.add(&src, rect, rect, &mut acc, &mut tmp);
        let sum: f32 = acc.iter().sum();
        assert!((sum - 1000.0).abs() < 2.0, "{sum}");
        // The halo lights the neighbours: a pixel 2 px away gets more than the core alone gives.
        let at = |x: usize, y: usize| acc[y * 40 + x];
        let core_only = 1000.0 * (1.0 - p.halo_weight) * {
            let mut f = vec![0.0f32; 40];
            pixel_fractions(20.4, p.core_sigma, 0, &mut f);
            let mut g = vec![0.0f32; 40];
            pixel_fractions(19.7, p.core_sigma, 0, &mut g);
            f64::from(f[22] * g[20])
        };
        assert!(
            f64::from(at(22, 20)) > 3.0 * core_only,
            "{} vs {core_only}",
            at(22, 20)
        );
    }

    #[test]
    fn box_radius_bounds_the_source() {
        let p = psf();
        let src = PointSource {
            u: 100.0,
            v: 100.0,
            electrons: 1e6,
            spread_px: 0.0,
        };
        let r = p.radius(&src);
        // At the box edge the glare wing has dropped to the negligible level.
        let a = p.glare_alpha;
        let edge = p.glare_weight * 1e6 * 0.5
            / (std::f64::consts::PI * a * a)
            / (1.0 + r * r / (a * a)).powf(1.5);
        assert!(edge <= NEGLIGIBLE_E * 1.01, "{edge}");
        let faint = PointSource {
            electrons: 10.0,
            ..src
        };
        assert!(p.radius(&faint) < 5.0);
    }

    #[test]
    fn emission_pattern_halves_at_the_half_angle() {
        let c = 30f64.to_radians().cos();
        assert!((emission(c, 30.0) - 0.5).abs() < 1e-12);
        assert_eq!(emission(1.0, 30.0), 1.0);
        assert_eq!(emission(-0.1, 30.0), 0.0);
    }

    #[test]
    fn radiometry_follows_the_aperture() {
        let cam = CameraConfig::default();
        let r = Radiometry::new(&cam);
        let f2 = Radiometry::new(&CameraConfig {
            f_number: 4.0,
            ..cam
        });
        assert!((f2.point_e / r.point_e - 4.0).abs() < 1e-9);
        assert!((r.extended_e * 2000.0 * 2000.0 - r.point_e).abs() < 1e-6 * r.point_e);
    }
}
