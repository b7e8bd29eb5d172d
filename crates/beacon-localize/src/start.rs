//! The pose before the first beacon fix: GNSS fixes and wheel speed in a small
//! constant-velocity filter, so that a vehicle has a (metre-level) pose from its first GNSS
//! fix on, and the beacon filter a prior to compare its first resection with.
//!
//! The filter's state is east and north position and velocity. The position it reports keeps
//! at least the covariance the receiver states for its latest fix: GNSS errors wander slowly
//! (multipath, the atmosphere) and successive fixes share most of theirs, so averaging fixes
//! does not make the position better than one fix says it is. The velocity, from differences of
//! fixes, is where averaging helps; it gives the heading once the vehicle moves.

use nalgebra::{Matrix2, Matrix4, RowVector4, Vector2, Vector4};

/// Largest speed a road vehicle is assumed to have at the first fix (the velocity prior's
/// standard deviation), m/s.
const SPEED_PRIOR_SIGMA: f64 = 40.0;
/// Variance of a heading about which nothing is known (uniform on the circle): `pi^2 / 3`.
pub const UNKNOWN_HEADING_VAR: f64 = std::f64::consts::PI * std::f64::consts::PI / 3.0;
/// The heading is taken from the velocity once its direction is known this well (standard
/// deviation, radians); before that it is reported as unknown.
const HEADING_KNOWN_SIGMA: f64 = 0.5;
/// Longest prediction from the last GNSS fix, seconds: without fixes for this long the start
/// estimate is dropped (a receiver that stopped; dead reckoning on a guessed heading would
/// soon be worse than nothing).
const MAX_FIX_AGE_S: f64 = 5.0;

/// What the start filter says at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartPose {
    /// East, metres.
    pub x: f64,
    /// North, metres.
    pub y: f64,
    /// Heading of the velocity, radians from east (0 while unknown).
    pub heading: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// Covariance of `(x, y)`.
    pub position_cov: Matrix2<f64>,
    /// Variance of the heading ([`UNKNOWN_HEADING_VAR`] while unknown).
    pub heading_var: f64,
}

/// GNSS (and wheel-speed) filter for the time before the first beacon fix.
#[derive(Debug, Clone, Default)]
pub struct GnssStart {
    /// `(t_ns, state, covariance)` once a fix came in.
    filter: Option<(u64, Vector4<f64>, Matrix4<f64>)>,
    /// Covariance the receiver stated for its latest fix.
    last_fix_cov: Matrix2<f64>,
    last_fix_ns: u64,
    /// The latest wheel speed and its standard deviation.
    last_speed: Option<(f64, f64)>,
}

impl GnssStart {
    /// Forgets everything.
    pub fn reset(&mut self) {
        *self = GnssStart::default();
    }

    /// The filter's state and covariance predicted to `t_ns` (`None` before the first fix or
    /// for an earlier time).
    fn predicted(&self, t_ns: u64, accel_sigma: f64) -> Option<(Vector4<f64>, Matrix4<f64>)> {
        let (t, x, p) = self.filter?;
        if t_ns < t {
            return None;
        }
        let dt = (t_ns - t) as f64 * 1e-9;
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        let q = accel_sigma * accel_sigma;
        let (a, b, c) = (dt * dt * dt / 3.0 * q, dt * dt / 2.0 * q, dt * q);
        let mut qm = Matrix4::zeros();
        for k in 0..2 {
            qm[(k, k)] = a;
            qm[(k, k + 2)] = b;
            qm[(k + 2, k)] = b;
            qm[(k + 2, k + 2)] = c;
        }
        Some((f * x, f * p * f.transpose() + qm))
    }

    fn predict(&mut self, t_ns: u64, accel_sigma: f64) -> bool {
        let Some((x, p)) = self.predicted(t_ns, accel_sigma) else {
            return false;
        };
        self.filter = Some((t_ns, x, p));
        true
    }

    /// A GNSS position (map east, north) with its covariance at `t_ns`; returns whether it
    /// was applied (fixes out of time order, non-finite or with a covariance that is not
    /// positive definite are not).
    pub fn update_position(
        &mut self,
        t_ns: u64,
        xy: [f64; 2],
        r: Matrix2<f64>,
        accel_sigma: f64,
    ) -> bool {
        if !xy.iter().all(|v| v.is_finite()) || r.cholesky().is_none() {
            return false;
        }
        if self.filter.is_none() {
            let mut p = Matrix4::zeros();
            p.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
            p[(2, 2)] = SPEED_PRIOR_SIGMA * SPEED_PRIOR_SIGMA;
            p[(3, 3)] = SPEED_PRIOR_SIGMA * SPEED_PRIOR_SIGMA;
            self.filter = Some((t_ns, Vector4::new(xy[0], xy[1], 0.0, 0.0), p));
        } else {
            if !self.predict(t_ns, accel_sigma) {
                return false;
            }
            let Some((_, x, p)) = self.filter.as_mut() else {
                return false;
            };
            let h = nalgebra::Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
            let s = h * *p * h.transpose() + r;
            let Some(s_inv) = s.try_inverse() else {
                return false;
            };
            let k = *p * h.transpose() * s_inv;
            let innovation = Vector2::new(xy[0] - x[0], xy[1] - x[1]);
            *x += k * innovation;
            let i_kh = Matrix4::identity() - k * h;
            *p = i_kh * *p * i_kh.transpose() + k * r * k.transpose();
        }
        self.last_fix_cov = r;
        self.last_fix_ns = t_ns;
        true
    }

    /// A wheel speed (m/s, its standard deviation) at `t_ns`: the velocity's length once the
    /// direction of motion is known; before, it bounds the velocity's spread (the speed says
    /// nothing linear about the east and north velocities).
    pub fn update_speed(&mut self, t_ns: u64, speed: f64, sigma: f64, accel_sigma: f64) -> bool {
        if !(speed.is_finite() && sigma.is_finite() && sigma > 0.0) {
            return false;
        }
        if !self.predict(t_ns, accel_sigma) {
            return false;
        }
        let Some((_, x, p)) = self.filter.as_mut() else {
            return false;
        };
        let v = Vector2::new(x[2], x[3]);
        let norm = v.norm();
        let pv = p.fixed_view::<2, 2>(2, 2).into_owned();
        if norm <= 0.0 || direction_sigma(&v, &pv) > HEADING_KNOWN_SIGMA {
            // The direction is unknown, but not the length: kept for the pose's spread.
            self.last_speed = Some((speed, sigma));
            return true;
        }
        let h = RowVector4::new(0.0, 0.0, v[0] / norm, v[1] / norm);
        let s = (h * *p * h.transpose())[(0, 0)] + sigma * sigma;
        let innovation = speed - norm;
        if innovation * innovation / s > 9.0 {
            return false;
        }
        let k = *p * h.transpose() / s;
        *x += k * innovation;
        let i_kh = Matrix4::identity() - k * h;
        *p = i_kh * *p * i_kh.transpose() + k * k.transpose() * (sigma * sigma);
        true
    }

    /// The pose at `t_ns` (predicted from the last update), `None` before the first fix or
    /// when the last fix is more than [`MAX_FIX_AGE_S`] old.
    pub fn pose(&self, t_ns: u64, accel_sigma: f64) -> Option<StartPose> {
        let (x, p) = self.predicted(t_ns, accel_sigma)?;
        if (t_ns - self.last_fix_ns) as f64 * 1e-9 > MAX_FIX_AGE_S {
            return None;
        }
        // The latest fix's own covariance, carried forward with the velocity's uncertainty,
        // is a floor: what successive fixes share does not average out.
        let dt = (t_ns - self.last_fix_ns) as f64 * 1e-9;
        let q = accel_sigma * accel_sigma;
        let pv = p.fixed_view::<2, 2>(2, 2).into_owned();
        let v = Vector2::new(x[2], x[3]);
        let ds = direction_sigma(&v, &pv);
        // While the direction is unknown, a known speed bounds the motion since the fix: a
        // velocity of that length in a uniformly random direction has mean 0 and variance
        // s^2 / 2 per axis.
        let spread = match self.last_speed {
            Some((s, sigma)) if ds > HEADING_KNOWN_SIGMA => {
                let circle = Matrix2::identity() * (0.5 * s * s + sigma * sigma);
                if circle.trace() < pv.trace() {
                    circle
                } else {
                    pv
                }
            }
            _ => pv,
        };
        let position_cov =
            self.last_fix_cov + spread * (dt * dt) + Matrix2::identity() * (q * dt.powi(3) / 3.0);
        let (heading, heading_var) = if ds <= HEADING_KNOWN_SIGMA {
            (v[1].atan2(v[0]), ds * ds)
        } else {
            (0.0, UNKNOWN_HEADING_VAR)
        };
        Some(StartPose {
            x: x[0],
            y: x[1],
            heading,
            speed: v.norm(),
            position_cov: (position_cov + position_cov.transpose()) * 0.5,
            heading_var,
        })
    }
}

/// Standard deviation of the direction of velocity `v` with covariance `pv`, radians
/// (infinite at rest).
fn direction_sigma(v: &Vector2<f64>, pv: &Matrix2<f64>) -> f64 {
    let n2 = v.norm_squared();
    if n2 <= 0.0 {
        return f64::INFINITY;
    }
    let perp = Vector2::new(-v[1], v[0]) / n2.sqrt();
    ((perp.transpose() * pv * perp)[(0, 0)].max(0.0)).sqrt() / n2.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn iso(sigma: f64) -> Matrix2<f64> {
        Matrix2::identity() * (sigma * sigma)
    }

    #[test]
    fn no_pose_before_a_fix_and_an_unknown_heading_at_the_first() {
        let mut g = GnssStart::default();
        assert!(g.pose(0, 2.0).is_none());
        assert!(g.update_position(0, [10.0, 20.0], iso(1.0), 2.0));
        let p = g.pose(0, 2.0).unwrap();
        assert_eq!((p.x, p.y), (10.0, 20.0));
        assert_eq!(p.heading_var, UNKNOWN_HEADING_VAR);
        assert!((p.position_cov[(0, 0)] - 1.0).abs() < 1e-9);
        // Bad fixes are refused.
        assert!(!g.update_position(S, [f64::NAN, 0.0], iso(1.0), 2.0));
        assert!(!g.update_position(S, [0.0, 0.0], Matrix2::zeros(), 2.0));
    }

    #[test]
    fn the_heading_comes_from_the_fixes_and_the_position_never_beats_one_fix() {
        let mut g = GnssStart::default();
        // Driving north-east at 10 m/s, fixes at 5 Hz with 0.3 m white noise stated as 1 m.
        let (vx, vy) = (7.071, 7.071);
        let mut seed = 1u64;
        let mut noise = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6
        };
        for k in 0..15u64 {
            let t = k as f64 * 0.2;
            assert!(g.update_position(
                k * S / 5,
                [vx * t + noise(), vy * t + noise()],
                iso(1.0),
                2.0
            ));
        }
        let p = g.pose(3 * S, 2.0).unwrap();
        assert!(
            (p.heading - std::f64::consts::FRAC_PI_4).abs() < 0.1,
            "{p:?}"
        );
        assert!(p.heading_var.sqrt() < 0.2, "{p:?}");
        assert!((p.speed - 10.0).abs() < 1.0, "{p:?}");
        assert!(
            (p.x - 21.2).abs() < 1.0 && (p.y - 21.2).abs() < 1.0,
            "{p:?}"
        );
        // Fifteen fixes averaged, but the reported position is no better than one fix.
        assert!(p.position_cov[(0, 0)] >= 1.0 && p.position_cov[(1, 1)] >= 1.0);
        // Wheel speed is taken once the direction is known.
        assert!(g.update_speed(3 * S, 10.0, 0.1, 2.0));
        // A receiver silent for longer than the horizon leaves no pose.
        assert!(g.pose(9 * S, 2.0).is_none());
    }
}
