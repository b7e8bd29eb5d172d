//! Image moments of grayscale patches: raw, central, normalised, the seven Hu invariants, the
//! Hu-moment shape distance (OpenCV's `CONTOURS_MATCH_I1`) and the blob orientation.
//!
//! The arithmetic follows OpenCV's `cv::moments` on a non-binary 8-bit image and
//! `cv::matchShapes`, so the paper mode agrees with the OpenCV reference decoder.
//!
//! ```
//! use host_decoder::moments::Moments;
//! // A diagonal from top-left to bottom-right: symbol `1`, theta > 0.
//! #[rustfmt::skip]
//! let px = [
//!     9, 3, 0,
//!     3, 9, 3,
//!     0, 3, 9,
//! ];
//! let m = Moments::of_patch(&px, 3, 3, 3);
//! assert!(m.mu11 > 0.0 && m.orientation() > 0.0);
//! ```

/// Raw, central and normalised moments up to order three.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[allow(missing_docs)]
pub struct Moments {
    pub m00: f64,
    pub m10: f64,
    pub m01: f64,
    pub m20: f64,
    pub m11: f64,
    pub m02: f64,
    pub m30: f64,
    pub m21: f64,
    pub m12: f64,
    pub m03: f64,
    pub mu20: f64,
    pub mu11: f64,
    pub mu02: f64,
    pub mu30: f64,
    pub mu21: f64,
    pub mu12: f64,
    pub mu03: f64,
    pub nu20: f64,
    pub nu11: f64,
    pub nu02: f64,
    pub nu30: f64,
    pub nu21: f64,
    pub nu12: f64,
    pub nu03: f64,
}

impl Moments {
    /// Moments of a `w x h` patch whose rows start `step` bytes apart (coordinates relative
    /// to the patch's top-left pixel). Patches too short for `w x h` give zero moments.
    pub fn of_patch(data: &[u8], w: usize, h: usize, step: usize) -> Moments {
        Self::of_patch_with(data, w, h, step, f64::from)
    }

    /// Moments of a patch after mapping each value through `f` (e.g. background removal).
    pub fn of_patch_with(
        data: &[u8],
        w: usize,
        h: usize,
        step: usize,
        f: impl Fn(u8) -> f64,
    ) -> Moments {
        if w == 0 || h == 0 || step < w || data.len() < (h - 1) * step + w {
            return Moments::default();
        }
        let mut raw = [0.0f64; 10];
        for y in 0..h {
            let row = &data[y * step..y * step + w];
            // Row sums first, as OpenCV does, so the result is exact for integer values.
            let (mut x0, mut x1, mut x2, mut x3) = (0.0, 0.0, 0.0, 0.0);
            for (x, &v) in row.iter().enumerate() {
                let p = f(v);
                let xf = x as f64;
                x0 += p;
                x1 += p * xf;
                x2 += p * xf * xf;
                x3 += p * xf * xf * xf;
            }
            let yf = y as f64;
            let y2 = yf * yf;
            raw[0] += x0;
            raw[1] += x1;
            raw[2] += x0 * yf;
            raw[3] += x2;
            raw[4] += x1 * yf;
            raw[5] += x0 * y2;
            raw[6] += x3;
            raw[7] += x2 * yf;
            raw[8] += x1 * y2;
            raw[9] += x0 * y2 * yf;
        }
        Self::from_raw(raw)
    }

    /// Completes central and normalised moments from the raw moments
    /// `[m00, m10, m01, m20, m11, m02, m30, m21, m12, m03]`.
    pub fn from_raw(r: [f64; 10]) -> Moments {
        let mut m = Moments {
            m00: r[0],
            m10: r[1],
            m01: r[2],
            m20: r[3],
            m11: r[4],
            m02: r[5],
            m30: r[6],
            m21: r[7],
            m12: r[8],
            m03: r[9],
            ..Moments::default()
        };
        let (mut cx, mut cy, mut inv_m00) = (0.0, 0.0, 0.0);
        if m.m00.abs() > f64::EPSILON {
            inv_m00 = 1.0 / m.m00;
            cx = m.m10 * inv_m00;
            cy = m.m01 * inv_m00;
        }
        let mu20 = m.m20 - m.m10 * cx;
        let mut mu11 = m.m11 - m.m10 * cy;
        let mu02 = m.m02 - m.m01 * cy;
        m.mu20 = mu20;
        m.mu11 = mu11;
        m.mu02 = mu02;
        m.mu30 = m.m30 - cx * (3.0 * mu20 + cx * m.m10);
        mu11 += mu11;
        m.mu21 = m.m21 - cx * (mu11 + cx * m.m01) - cy * mu20;
        m.mu12 = m.m12 - cy * (mu11 + cy * m.m10) - cx * mu02;
        m.mu03 = m.m03 - cy * (3.0 * mu02 + cy * m.m01);
        let inv_sqrt = inv_m00.abs().sqrt();
        let s2 = inv_m00 * inv_m00;
        let s3 = s2 * inv_sqrt;
        m.nu20 = m.mu20 * s2;
        m.nu11 = m.mu11 * s2;
        m.nu02 = m.mu02 * s2;
        m.nu30 = m.mu30 * s3;
        m.nu21 = m.mu21 * s3;
        m.nu12 = m.mu12 * s3;
        m.nu03 = m.mu03 * s3;
        m
    }

    /// Intensity centroid relative to the patch origin.
    pub fn centroid(&self) -> Option<(f64, f64)> {
        (self.m00 > 0.0).then(|| (self.m10 / self.m00, self.m01 / self.m00))
    }

    /// Orientation of the patch ([`orientation`] of its central moments).
    pub fn orientation(&self) -> f64 {
        orientation(self.mu20, self.mu11, self.mu02)
    }

    /// Signed diagonal anisotropy of the patch ([`anisotropy`] of its central moments).
    pub fn anisotropy(&self) -> f64 {
        anisotropy(self.mu20, self.mu11, self.mu02)
    }

    /// The seven Hu invariants.
    pub fn hu(&self) -> [f64; 7] {
        let mut t0 = self.nu30 + self.nu12;
        let mut t1 = self.nu21 + self.nu03;
        let (mut q0, mut q1) = (t0 * t0, t1 * t1);
        let n4 = 4.0 * self.nu11;
        let s = self.nu20 + self.nu02;
        let d = self.nu20 - self.nu02;
        let mut hu = [0.0; 7];
        hu[0] = s;
        hu[1] = d * d + n4 * self.nu11;
        hu[3] = q0 + q1;
        hu[5] = d * (q0 - q1) + n4 * t0 * t1;
        t0 *= q0 - 3.0 * q1;
        t1 *= 3.0 * q0 - q1;
        q0 = self.nu30 - 3.0 * self.nu12;
        q1 = 3.0 * self.nu21 - self.nu03;
        hu[2] = q0 * q0 + q1 * q1;
        hu[4] = q0 * t0 + q1 * t1;
        hu[6] = q1 * t0 - q0 * t1;
        hu
    }
}

/// Orientation `theta = 0.5 * atan2(2 mu11, mu20 - mu02)` of second central moments (any
/// weighting); positive for symbol `1`.
pub fn orientation(mu20: f64, mu11: f64, mu02: f64) -> f64 {
    0.5 * (2.0 * mu11).atan2(mu20 - mu02)
}

/// Signed diagonal anisotropy `2 mu11 / (mu20 + mu02)` in `[-1, 1]` of second central moments:
/// the strength of the diagonal elongation, positive for symbol `1`. Zero for an empty or
/// round patch.
pub fn anisotropy(mu20: f64, mu11: f64, mu02: f64) -> f64 {
    let s = mu20 + mu02;
    if s > 0.0 {
        (2.0 * mu11 / s).clamp(-1.0, 1.0)
    } else {
        0.0
    }
}

/// Hu invariants below this magnitude are skipped by the shape distance (OpenCV's `eps`).
pub const HU_EPS: f64 = 1e-5;

/// The Hu-moment shape distance of OpenCV's `CONTOURS_MATCH_I1`:
/// `sum_i |1/(sgn(a_i) log10|a_i|) - 1/(sgn(b_i) log10|b_i|)|` over the invariants that are
/// significant in both; infinite when only one of the two has a significant invariant.
pub fn match_shapes_i1(a: &[f64; 7], b: &[f64; 7]) -> f64 {
    let (mut any_a, mut any_b) = (false, false);
    let mut d = 0.0;
    for i in 0..7 {
        let (ama, amb) = (a[i].abs(), b[i].abs());
        any_a |= ama > HU_EPS;
        any_b |= amb > HU_EPS;
        if ama > HU_EPS && amb > HU_EPS {
            let ia = 1.0 / (a[i].signum() * ama.log10());
            let ib = 1.0 / (b[i].signum() * amb.log10());
            d += (ib - ia).abs();
        }
    }
    if any_a != any_b {
        f64::INFINITY
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_of_a_single_pixel_and_a_bar() {
        static ONE: [u8; 9] = [0, 0, 0, 0, 7, 0, 0, 0, 0];
        let m = Moments::of_patch(&ONE, 3, 3, 3);
        assert_eq!((m.m00, m.m10, m.m01), (7.0, 7.0, 7.0));
        assert_eq!((m.mu20, m.mu11, m.mu02), (0.0, 0.0, 0.0));
        // A horizontal bar: mu20 > 0, mu02 = 0, theta = 0.
        static BAR: [u8; 8] = [0, 0, 0, 0, 5, 5, 5, 5];
        let m = Moments::of_patch(&BAR, 4, 2, 4);
        assert_eq!(m.m00, 20.0);
        assert_eq!(m.mu20, 5.0 * (2.25 + 0.25 + 0.25 + 2.25));
        assert_eq!(m.mu02, 0.0);
        assert_eq!(m.orientation(), 0.0);
    }

    #[test]
    fn step_padding_is_skipped() {
        // 2x2 patch in a buffer with step 3: the padding column (99) must not count.
        static PX: [u8; 6] = [1, 2, 99, 3, 4, 99];
        let m = Moments::of_patch(&PX, 2, 2, 3);
        assert_eq!(m.m00, 10.0);
        assert_eq!(m.m10, 6.0);
        assert_eq!(m.m01, 7.0);
    }

    #[test]
    fn hu_invariants_are_rotation_invariant() {
        // An L shape and its 90 degree rotation.
        #[rustfmt::skip]
        static L: [u8; 16] = [
            9, 0, 0, 0,
            9, 0, 0, 0,
            9, 0, 0, 0,
            9, 9, 9, 0,
        ];
        let mut r = [0u8; 16];
        for y in 0..4 {
            for x in 0..4 {
                r[x * 4 + (3 - y)] = L[y * 4 + x];
            }
        }
        let a = Moments::of_patch(&L, 4, 4, 4).hu();
        let b = Moments::of_patch(&r, 4, 4, 4).hu();
        for i in 0..7 {
            assert!((a[i] - b[i]).abs() < 1e-12, "hu{i}: {} {}", a[i], b[i]);
        }
        assert!(match_shapes_i1(&a, &b) < 1e-9);
        // A thin bar is farther from the L than its rotation is.
        static BAR: [u8; 12] = [0, 0, 0, 0, 9, 9, 9, 9, 0, 0, 0, 0];
        let c = Moments::of_patch(&BAR, 4, 3, 4).hu();
        assert!(
            match_shapes_i1(&a, &c) > 0.01,
            "{}",
            match_shapes_i1(&a, &c)
        );
    }

    #[test]
    fn mirror_images_have_opposite_orientation() {
        #[rustfmt::skip]
        static ONE: [u8; 16] = [
            9, 9, 0, 0,
            9, 9, 9, 0,
            0, 9, 9, 9,
            0, 0, 9, 9,
        ];
        let mut zero = [0u8; 16];
        for y in 0..4 {
            for x in 0..4 {
                zero[y * 4 + (3 - x)] = ONE[y * 4 + x];
            }
        }
        let a = Moments::of_patch(&ONE, 4, 4, 4);
        let b = Moments::of_patch(&zero, 4, 4, 4);
        assert!(a.orientation() > 0.0 && b.orientation() < 0.0);
        assert!((a.orientation() + b.orientation()).abs() < 1e-12);
        assert!(a.anisotropy() > 0.5 && b.anisotropy() < -0.5);
    }

    #[test]
    fn empty_patch_is_harmless() {
        let m = Moments::of_patch(&[0u8; 4], 2, 2, 2);
        assert_eq!(m.centroid(), None);
        assert_eq!(m.anisotropy(), 0.0);
        assert!(m.hu().iter().all(|v| *v == 0.0));
        assert_eq!(Moments::of_patch(&[1u8; 3], 2, 2, 2), Moments::default());
    }
}
