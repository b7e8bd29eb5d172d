//! The lens: pinhole projection with Brown-Conrady (`plumb_bob`) distortion, and its inverse.
//!
//! Coordinates: the optical frame has `x` right, `y` down, `z` forward; normalised image
//! coordinates are `(x / z, y / z)`; pixels are `(cx + f x_d, cy + f y_d)` with pixel centres at
//! integers.

use crate::error::SimError;
use crate::scenario::DistortionConfig;

/// Pinhole intrinsics and distortion of the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lens {
    /// Focal length in pixels (square pixels).
    pub focal: f64,
    /// Principal point, column.
    pub cx: f64,
    /// Principal point, row.
    pub cy: f64,
    /// Distortion coefficients.
    pub distortion: DistortionConfig,
    /// Largest squared normalised radius that is projected: beyond it the radial polynomial
    /// folds back (stops growing) and would put far-off points into the image.
    r2_max: f64,
    plain: bool,
}

/// Normalised radius up to which radial distortion is searched for a fold.
const R_SEARCH: f64 = 3.0;

impl Lens {
    /// The lens of an image `width x height`; checks that the distortion is monotonic over the
    /// image (every pixel has one direction).
    pub fn new(
        focal: f64,
        cx: f64,
        cy: f64,
        distortion: DistortionConfig,
        width: u32,
        height: u32,
    ) -> Result<Lens, SimError> {
        let plain = distortion.is_none();
        let mut lens = Lens {
            focal,
            cx,
            cy,
            distortion,
            r2_max: f64::INFINITY,
            plain,
        };
        if plain {
            return Ok(lens);
        }
        for (name, c) in [
            ("k1", distortion.k1),
            ("k2", distortion.k2),
            ("p1", distortion.p1),
            ("p2", distortion.p2),
            ("k3", distortion.k3),
        ] {
            if !(c.is_finite() && c.abs() <= 10.0) {
                return Err(SimError::invalid(
                    format!("camera.distortion.{name}"),
                    c,
                    "must be a finite number within +-10",
                ));
            }
        }
        // The radial mapping r -> r (1 + k1 r^2 + k2 r^4 + k3 r^6) must grow; find where it
        // stops (its derivative 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6 reaches 0).
        let d = &distortion;
        let slope = |r: f64| {
            let r2 = r * r;
            1.0 + 3.0 * d.k1 * r2 + 5.0 * d.k2 * r2 * r2 + 7.0 * d.k3 * r2 * r2 * r2
        };
        let steps = 30_000;
        let mut r_fold = R_SEARCH;
        for i in 1..=steps {
            let r = R_SEARCH * f64::from(i) / f64::from(steps);
            if slope(r) <= 0.0 {
                r_fold = R_SEARCH * f64::from(i - 1) / f64::from(steps);
                break;
            }
        }
        lens.r2_max = r_fold * r_fold;
        let rd_fold = r_fold * lens.radial(r_fold * r_fold);
        let (w, h) = (f64::from(width), f64::from(height));
        let corner = [
            (-0.5, -0.5),
            (w - 0.5, -0.5),
            (-0.5, h - 0.5),
            (w - 0.5, h - 0.5),
        ]
        .iter()
        .map(|&(u, v)| ((u - cx) / focal).hypot((v - cy) / focal))
        .fold(0.0, f64::max);
        // Tangential terms shift a point by at most about 3 (|p1| + |p2|) r^2.
        let tangential = 3.0 * (d.p1.abs() + d.p2.abs()) * r_fold * r_fold;
        if rd_fold - tangential < corner * 1.02 {
            return Err(SimError::invalid(
                "camera.distortion.k1",
                d.k1,
                "the distortion folds back inside the image (not monotonic out to its corners)",
            ));
        }
        Ok(lens)
    }

    /// Whether there is no distortion.
    pub fn is_pinhole(&self) -> bool {
        self.plain
    }

    #[inline]
    fn radial(&self, r2: f64) -> f64 {
        let d = &self.distortion;
        1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3))
    }

    /// Distorted normalised coordinates of undistorted ones.
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let d = &self.distortion;
        let r2 = x * x + y * y;
        let k = self.radial(r2);
        (
            x * k + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x),
            y * k + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y,
        )
    }

    /// Pixel and depth of an optical-frame point; `None` behind the camera (or beyond the
    /// distortion's fold).
    #[inline]
    pub fn project(&self, xo: f64, yo: f64, zo: f64) -> Option<(f64, f64, f64)> {
        if zo <= 1e-3 {
            return None;
        }
        if self.plain {
            return Some((
                self.cx + self.focal * xo / zo,
                self.cy + self.focal * yo / zo,
                zo,
            ));
        }
        let (x, y) = (xo / zo, yo / zo);
        if x * x + y * y > self.r2_max {
            return None;
        }
        let (xd, yd) = self.distort(x, y);
        Some((self.cx + self.focal * xd, self.cy + self.focal * yd, zo))
    }

    /// Undistorted normalised coordinates of a pixel (the inverse of [`Lens::project`] up to
    /// depth), by fixed-point iteration as OpenCV's `undistortPoints` does, refined until it
    /// converges to 1e-12.
    pub fn undistort(&self, u: f64, v: f64) -> (f64, f64) {
        let (xd, yd) = ((u - self.cx) / self.focal, (v - self.cy) / self.focal);
        if self.plain {
            return (xd, yd);
        }
        let d = &self.distortion;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..100 {
            let r2 = x * x + y * y;
            let k = self.radial(r2);
            let dx = 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x);
            let dy = d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y;
            let (nx, ny) = ((xd - dx) / k, (yd - dy) / k);
            let done = (nx - x).abs() < 1e-12 && (ny - y).abs() < 1e-12;
            (x, y) = (nx, ny);
            if done {
                break;
            }
        }
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn barrel() -> DistortionConfig {
        DistortionConfig {
            k1: -0.12,
            k2: 0.03,
            p1: 4e-4,
            p2: -3e-4,
            k3: 0.0,
        }
    }

    #[test]
    fn pinhole_is_unchanged_and_distortion_moves_the_corners_in() {
        let plain = Lens::new(
            2000.0,
            799.5,
            599.5,
            DistortionConfig::default(),
            1600,
            1200,
        )
        .unwrap();
        assert!(plain.is_pinhole());
        assert_eq!(
            plain.project(0.3, -0.2, 5.0),
            Some((799.5 + 2000.0 * 0.3 / 5.0, 599.5 + 2000.0 * -0.2 / 5.0, 5.0))
        );
        let lens = Lens::new(2000.0, 799.5, 599.5, barrel(), 1600, 1200).unwrap();
        // On the axis nothing moves; towards the corner barrel distortion pulls points in.
        let (u0, v0, _) = lens.project(0.0, 0.0, 1.0).unwrap();
        assert!((u0 - 799.5).abs() < 1e-12 && (v0 - 599.5).abs() < 1e-12);
        let (u, v, _) = lens.project(0.4, 0.3, 1.0).unwrap();
        let (up, vp, _) = plain.project(0.4, 0.3, 1.0).unwrap();
        let (r, rp) = ((u - 799.5).hypot(v - 599.5), (up - 799.5).hypot(vp - 599.5));
        // r^2 = 0.25: radial factor 1 - 0.03 + 0.0019 = 0.972.
        assert!((r / rp - 0.972).abs() < 0.002, "{r} {rp}");
    }

    #[test]
    fn undistort_inverts_project() {
        let lens = Lens::new(2000.0, 790.0, 610.0, barrel(), 1600, 1200).unwrap();
        for &(x, y) in &[(0.0, 0.0), (0.1, -0.05), (-0.38, 0.28), (0.2, 0.29)] {
            let (u, v, _) = lens.project(x, y, 1.0).unwrap();
            let (bx, by) = lens.undistort(u, v);
            assert!((bx - x).abs() < 1e-10 && (by - y).abs() < 1e-10, "{x} {y}");
        }
    }

    #[test]
    fn folding_distortion_is_rejected_and_far_points_are_not_projected() {
        let strong = DistortionConfig {
            k1: -0.9,
            ..DistortionConfig::default()
        };
        // r (1 - 0.9 r^2) peaks at r = 0.61 (r_d = 0.41); the 1600x1200 corner is at 0.5.
        let e = Lens::new(2000.0, 799.5, 599.5, strong, 1600, 1200).unwrap_err();
        assert!(e.to_string().contains("camera.distortion"), "{e}");
        let lens = Lens::new(2000.0, 199.5, 149.5, strong, 400, 300).unwrap();
        assert!(lens.project(0.5, 0.0, 1.0).is_some());
        // Far outside the fold a point must not come back into the image.
        assert!(lens.project(5.0, 0.0, 1.0).is_none());
    }
}
