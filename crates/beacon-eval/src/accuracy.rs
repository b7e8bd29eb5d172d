//! Accuracy and availability of pose estimates against ground truth: position error (RMSE,
//! 95th percentile, maximum; lateral and longitudinal to the true heading), heading error,
//! availability, and covariance consistency.

use serde::Serialize;

use beacon_localize::{wrap_angle, Mode, PoseEstimate};

/// The true vehicle pose at a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TruthPose {
    /// Frame time, ns.
    pub t_ns: u64,
    /// Map x, metres.
    pub x: f64,
    /// Map y, metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from the map x axis.
    pub heading: f64,
}

/// The error of one estimate, decomposed along and across the true heading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseError {
    /// Across the true heading (positive to the left), metres.
    pub lateral: f64,
    /// Along the true heading (positive ahead), metres.
    pub longitudinal: f64,
    /// Estimated minus true heading, radians in `(-pi, pi]`.
    pub heading: f64,
    /// Squared Mahalanobis distance of the position error under the estimate's covariance
    /// (2 on average for a consistent filter); `None` if the covariance is singular.
    pub nees: Option<f64>,
}

impl PoseError {
    /// The error of `estimate` against `truth`.
    pub fn of(estimate: &PoseEstimate, truth: &TruthPose) -> PoseError {
        let (dx, dy) = (estimate.x - truth.x, estimate.y - truth.y);
        let (s, c) = truth.heading.sin_cos();
        let cov = &estimate.covariance;
        let m = nalgebra::Matrix2::new(cov[0][0], cov[0][1], cov[1][0], cov[1][1]);
        let d = nalgebra::Vector2::new(dx, dy);
        PoseError {
            lateral: -dx * s + dy * c,
            longitudinal: dx * c + dy * s,
            heading: wrap_angle(estimate.heading - truth.heading),
            nees: m.try_inverse().map(|inv| (d.transpose() * inv * d)[(0, 0)]),
        }
    }

    /// Horizontal position error, metres.
    pub fn position(&self) -> f64 {
        self.lateral.hypot(self.longitudinal)
    }
}

/// Summary statistics of one error component.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square.
    pub rmse: f64,
    /// 95th percentile of the absolute value (nearest rank).
    pub p95: f64,
    /// Largest absolute value.
    pub max: f64,
    /// Mean (signed), to show a bias.
    pub mean: f64,
}

impl ErrorStats {
    fn of(values: &mut [f64]) -> ErrorStats {
        if values.is_empty() {
            return ErrorStats {
                rmse: f64::NAN,
                p95: f64::NAN,
                max: f64::NAN,
                mean: f64::NAN,
            };
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let rmse = (values.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let mut abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
        abs.sort_by(f64::total_cmp);
        let rank = ((0.95 * n).ceil() as usize).clamp(1, abs.len());
        ErrorStats {
            rmse,
            p95: abs[rank - 1],
            max: abs[abs.len() - 1],
            mean,
        }
    }
}

/// The evaluation of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Frames in the run.
    pub frames: usize,
    /// Frames with a fix (an estimate that is not [`beacon_localize::Mode::Lost`]).
    pub fixes: usize,
    /// `fixes / frames`.
    pub availability: f64,
    /// Time of the first fix after the first frame, seconds (`None` if there was none).
    pub first_fix_s: Option<f64>,
    /// Share of the frames from the first fix on that have a fix.
    pub availability_after_first_fix: f64,
    /// Frames with a fix from beacons (not the GNSS start, [`beacon_localize::Mode::Gnss`]).
    pub beacon_fixes: usize,
    /// `beacon_fixes / frames`.
    pub availability_beacons: f64,
    /// Time of the first fix from beacons after the first frame, seconds.
    pub first_beacon_fix_s: Option<f64>,
    /// Frames in which the map covers the road: at least one mapped beacon is in view.
    pub covered_frames: usize,
    /// Share of the covered frames that have a fix.
    pub availability_covered: f64,
    /// Horizontal position error over the fixes, metres.
    pub position: ErrorStats,
    /// Lateral error, metres.
    pub lateral: ErrorStats,
    /// Longitudinal error, metres.
    pub longitudinal: ErrorStats,
    /// Heading error, degrees.
    pub heading_deg: ErrorStats,
    /// Mean position NEES over the fixes (2 for a consistent filter).
    pub mean_nees: f64,
    /// Share of fixes whose position error lies inside the 95 % error ellipse (NEES < 5.99).
    pub inside_95: f64,
    /// Mean number of beacons used per fix.
    pub mean_beacons_used: f64,
}

/// Collects estimate/truth pairs frame by frame.
#[derive(Debug, Default, Clone)]
pub struct Evaluator {
    frames: usize,
    first_t_ns: Option<u64>,
    first_fix: Option<(usize, u64)>,
    first_beacon_fix_ns: Option<u64>,
    beacon_fixes: usize,
    covered: usize,
    covered_fixes: usize,
    errors: Vec<PoseError>,
    beacons_used: usize,
}

impl Evaluator {
    /// An empty evaluation.
    pub fn new() -> Evaluator {
        Evaluator::default()
    }

    /// Adds one frame: its truth, whether the map covers it (a mapped beacon is in view),
    /// and the estimate, if any. Returns the error of a fix.
    pub fn add(
        &mut self,
        truth: &TruthPose,
        covered: bool,
        estimate: Option<&PoseEstimate>,
    ) -> Option<PoseError> {
        self.first_t_ns.get_or_insert(truth.t_ns);
        self.frames += 1;
        self.covered += usize::from(covered);
        let e = estimate.filter(|e| e.has_fix())?;
        self.covered_fixes += usize::from(covered);
        self.first_fix.get_or_insert((self.frames - 1, truth.t_ns));
        if e.mode != Mode::Gnss {
            self.beacon_fixes += 1;
            self.first_beacon_fix_ns.get_or_insert(truth.t_ns);
        }
        let err = PoseError::of(e, truth);
        self.errors.push(err);
        self.beacons_used += e.beacons_used;
        Some(err)
    }

    /// The summary.
    pub fn metrics(&self) -> Metrics {
        let fixes = self.errors.len();
        let pick = |f: fn(&PoseError) -> f64| -> ErrorStats {
            let mut v: Vec<f64> = self.errors.iter().map(f).collect();
            ErrorStats::of(&mut v)
        };
        let position = pick(PoseError::position);
        let lateral = pick(|e| e.lateral);
        let longitudinal = pick(|e| e.longitudinal);
        let heading_deg = pick(|e| e.heading.to_degrees());
        let nees: Vec<f64> = self.errors.iter().filter_map(|e| e.nees).collect();
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let after = self.first_fix.map_or(0, |(i, _)| self.frames - i);
        Metrics {
            frames: self.frames,
            fixes,
            availability: ratio(fixes, self.frames),
            first_fix_s: self
                .first_fix
                .map(|(_, t)| t.saturating_sub(self.first_t_ns.unwrap_or(t)) as f64 * 1e-9),
            availability_after_first_fix: ratio(fixes, after),
            beacon_fixes: self.beacon_fixes,
            availability_beacons: ratio(self.beacon_fixes, self.frames),
            first_beacon_fix_s: self
                .first_beacon_fix_ns
                .map(|t| t.saturating_sub(self.first_t_ns.unwrap_or(t)) as f64 * 1e-9),
            covered_frames: self.covered,
            availability_covered: ratio(self.covered_fixes, self.covered),
            position,
            lateral,
            longitudinal,
            heading_deg,
            mean_nees: if nees.is_empty() {
                f64::NAN
            } else {
                nees.iter().sum::<f64>() / nees.len() as f64
            },
            inside_95: ratio(nees.iter().filter(|&&n| n < 5.99).count(), nees.len()),
            mean_beacons_used: ratio(self.beacons_used, fixes),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate(x: f64, y: f64, heading: f64, mode: Mode) -> PoseEstimate {
        PoseEstimate {
            t_ns: 0,
            x,
            y,
            heading,
            speed: 0.0,
            yaw_rate: 0.0,
            covariance: [[0.01, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 1e-4]],
            beacons_used: 3,
            beacons_rejected: 0,
            mode,
        }
    }

    #[test]
    fn errors_are_split_along_and_across_the_true_heading() {
        // Heading north: an estimate 0.3 m east is 0.3 m to the right (lateral -0.3), one
        // 0.2 m north is 0.2 m ahead.
        let truth = TruthPose {
            t_ns: 0,
            x: 10.0,
            y: 20.0,
            heading: std::f64::consts::FRAC_PI_2,
        };
        let e = PoseError::of(&estimate(10.3, 20.2, 1.6, Mode::Tracking), &truth);
        assert!(
            (e.lateral + 0.3).abs() < 1e-12 && (e.longitudinal - 0.2).abs() < 1e-12,
            "{e:?}"
        );
        assert!((e.heading - (1.6 - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
        // NEES = 0.3^2 / 0.01 + 0.2^2 / 0.04 = 10.
        assert!((e.nees.unwrap() - 10.0).abs() < 1e-9);
    }

    #[test]
    fn metrics_count_fixes_and_rank_errors() {
        let mut ev = Evaluator::new();
        let t = |i: u64| TruthPose {
            t_ns: i * 10_000_000,
            x: i as f64,
            y: 0.0,
            heading: 0.0,
        };
        ev.add(&t(0), true, None);
        for i in 1..=20 {
            // Longitudinal errors 0.01 .. 0.20 m.
            let e = estimate(i as f64 + 0.01 * i as f64, 0.0, 0.0, Mode::Tracking);
            ev.add(&t(i), i != 20, Some(&e));
        }
        ev.add(&t(21), false, Some(&estimate(0.0, 0.0, 0.0, Mode::Lost)));
        let m = ev.metrics();
        assert_eq!((m.frames, m.fixes), (22, 20));
        assert!((m.availability - 20.0 / 22.0).abs() < 1e-12);
        assert!((m.availability_after_first_fix - 20.0 / 21.0).abs() < 1e-12);
        assert_eq!(m.first_fix_s, Some(0.01));
        assert_eq!(m.covered_frames, 20);
        assert!((m.availability_covered - 19.0 / 20.0).abs() < 1e-12);
        assert!((m.longitudinal.max - 0.20).abs() < 1e-12);
        assert!(
            (m.longitudinal.p95 - 0.19).abs() < 1e-12,
            "{}",
            m.longitudinal.p95
        );
        let rms = ((1..=20).map(|i| (0.01 * i as f64).powi(2)).sum::<f64>() / 20.0).sqrt();
        assert!((m.longitudinal.rmse - rms).abs() < 1e-12);
        assert_eq!(m.lateral.max, 0.0);
        assert_eq!(m.mean_beacons_used, 3.0);
    }

    #[test]
    fn an_empty_run_has_no_statistics() {
        let m = Evaluator::new().metrics();
        assert_eq!((m.frames, m.fixes, m.availability), (0, 0, 0.0));
        assert!(m.position.rmse.is_nan() && m.first_fix_s.is_none());
    }
}
