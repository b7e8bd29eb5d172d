//! The localizer: an extended Kalman filter over bearings to identified beacons, with a
//! constant velocity and yaw rate vehicle model, chi-square gating, resection to start and to
//! recover, and optional wheel-speed, yaw-rate and position (GNSS) inputs. Before the first
//! beacon fix, GNSS fixes (and wheel speed) give a metre-level pose of their own
//! ([`Mode::Gnss`]); the beacons take over once a resection that agrees with it knows the
//! position better, and the start keeps the GNSS position as one more measurement (a
//! resection of two far beacons may be metres off along the line of sight).
//!
//! State: `x, y` (m, map frame), `heading` (rad, counter-clockwise from the map's x axis),
//! `speed` (m/s along the heading), `yaw_rate` (rad/s), and the body's `pitch` and `roll`
//! (rad, small deviations from level such as suspension travel; first-order Gauss-Markov; the
//! pitch turns the camera about its own centre, so that it takes a constant mounting-pitch
//! error as well without moving the camera, at the price of neglecting the millimetres a
//! body pitch moves it),
//! and the wheel-speed sensor's relative scale error (learnt while beacons constrain the
//! speed, so that odometry bridges stretches with few beacons without a bias).
//! Measurements: the undistorted normalized image point of each identified beacon, with the
//! pixel noise carried through the undistortion Jacobian.

use beacon_core::Id;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use serde::Serialize;

use crate::camera::Camera;
use crate::error::LocalizeError;
use crate::map::BeaconMap;
use crate::model::{
    wrap_angle, Geometry, Jacobian, Measurement, State, CAM_HEIGHT, FOCAL, HEADING, N, ODO_SCALE,
    PITCH, ROLL, SPEED, X, Y, YAW_RATE,
};
use crate::resection::{resect, Bearing, Fix};
use crate::start::GnssStart;

type Cov = SMatrix<f64, N, N>;
/// The states that are properties of the vehicle, not of its motion (in state order): a
/// restart from a resection keeps their estimates.
const VEHICLE_STATES: [usize; 3] = [ODO_SCALE, FOCAL, CAM_HEIGHT];
/// Random walk of the calibration states (they are constants; a little drift keeps them
/// from freezing), relative focal per sqrt(s) and metres per sqrt(s).
const CALIBRATION_DRIFT: (f64, f64) = (1e-5, 1e-4);

/// Random walk of the odometer scale error, 1/sqrt(s).
const ODO_SCALE_DRIFT: f64 = 1e-4;
/// Chi-square 99.9 % quantile for one degree of freedom (scalar odometry gate).
const GATE_1DOF: f64 = 10.83;
/// Chi-square 99.9 % quantile for two degrees of freedom (position updates).
const GATE_2DOF: f64 = 13.82;
/// Chi-square 99.9 % quantile for three degrees of freedom (filter vs. resection).
const CONSISTENT_3DOF: f64 = 16.27;
/// A provisional observation ([`Observation::provisional`]) updates a tracking filter only
/// inside this gate on its normalised innovation (chi-square 99 % of two degrees of freedom,
/// tighter than the gate for named beacons)...
pub const PROVISIONAL_GATE_CHI2: f64 = 9.21;
/// ... and only where that gate is small in the image: at most this area, square pixels
/// (about a 10 px radius), so that the prediction, not the bits, says that a beacon is there.
pub const PROVISIONAL_MAX_GATE_PX2: f64 = 300.0;
/// A resection that takes a provisional observation as an inlier needs this many distinct
/// beacons agreeing (one more than two beacons' worth of bearings determine).
pub const PROVISIONAL_MIN_RESECTION: usize = 3;
/// Used bearings per step of the noise-scale adaptation: the mean of 100 normalised
/// innovations (chi-square, 2 degrees of freedom) scatters by 10 %, and 100 bearings are a
/// third of a second with 3 beacons at 100 Hz.
const NOISE_WINDOW: u32 = 100;
/// Each step moves the scale by the square root of what the window's innovations say (the
/// covariance follows a new scale only over several frames: a full step would overshoot),
/// and by at most a factor 4 either way.
const NOISE_STEP: (f64, f64) = (0.5, 4.0);
/// Range of the noise scale: a factor 50 either way of the stated noise variance.
const NOISE_SCALE_RANGE: (f64, f64) = (0.02, 50.0);
/// The adaptation starts this long after a resection, once the start's wide covariance has
/// given way to the filter's own.
const NOISE_SCALE_SETTLE_NS: u64 = 1_000_000_000;

/// One identified beacon in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The identifier the decoder matched (any rotation of the map's identifier).
    pub id: Id,
    /// The beacon's centroid in the (distorted) image, pixels.
    pub pixel: [f64; 2],
    /// Standard deviation of the centroid, pixels, when the source knows it (for example from
    /// the scatter of the track's centroids); `None` takes
    /// [`LocalizerConfig::pixel_sigma`].
    pub sigma_px: Option<f64>,
    /// The decoder has not named the beacon: its bits point at this identifier among beacons
    /// (against every other identifier, listed or not), but they do not yet rule out a source
    /// that is no beacon at all. The localizer uses such an observation only where the map
    /// says a beacon must be: inside a tight gate around the predicted pixel of a tracking
    /// filter (see [`PROVISIONAL_GATE_CHI2`]), or as one of at least
    /// [`PROVISIONAL_MIN_RESECTION`] beacons whose bearings agree in a resection.
    pub provisional: bool,
}

impl Observation {
    /// An observation with the configured pixel noise.
    pub fn new(id: Id, pixel: [f64; 2]) -> Observation {
        Observation {
            id,
            pixel,
            sigma_px: None,
            provisional: false,
        }
    }
}

/// What the localizer is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The estimate was (re)started from a resection in this frame.
    Init,
    /// The filter is tracking: a beacon was used within `max_coast_s`.
    Tracking,
    /// No beacon was used for longer than `max_coast_s` and no wheel speed or GNSS fix either
    /// (the estimate is a constant-velocity guess), or the position standard deviation
    /// exceeds `max_position_sigma_m`: not a fix.
    Lost,
    /// No beacon was used for longer than `max_coast_s`, but wheel speed or GNSS fixes keep
    /// coming (within `max_coast_s`) and the position standard deviation is within
    /// `max_position_sigma_m`: dead reckoning whose covariance says how far it may have
    /// drifted. A fix.
    #[serde(rename = "dead_reckoning")]
    DeadReckoning,
    /// Before the first beacon fix: the pose from GNSS fixes (and wheel speed) alone, with the
    /// receiver's metre-level covariance; the heading comes from the motion between fixes
    /// and its variance is that of a uniform angle until the vehicle has moved.
    Gnss,
}

/// The pose estimate after a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseEstimate {
    /// Frame time, ns.
    pub t_ns: u64,
    /// East (map x), metres.
    pub x: f64,
    /// North (map y), metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from the map x axis (east), in `(-pi, pi]`.
    pub heading: f64,
    /// Speed along the heading, m/s.
    pub speed: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Covariance of `(x, y, heading)`.
    pub covariance: [[f64; 3]; 3],
    /// Observations that updated the estimate in this frame.
    pub beacons_used: usize,
    /// Observations of mapped beacons rejected by the gate (or superseded by a better one of
    /// the same beacon) in this frame.
    pub beacons_rejected: usize,
    /// What the localizer is doing.
    pub mode: Mode,
}

impl PoseEstimate {
    /// Whether this estimate counts as a fix (not [`Mode::Lost`]).
    pub fn has_fix(&self) -> bool {
        self.mode != Mode::Lost
    }

    /// Standard deviation of the position along its worst direction, metres.
    pub fn position_sigma(&self) -> f64 {
        let c = &self.covariance;
        largest_sigma(Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]))
    }
}

/// What happened to one observation of the last frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// It updated the estimate.
    Used,
    /// The gate rejected it (squared Mahalanobis distance of its innovation).
    Rejected {
        /// Squared Mahalanobis distance.
        nis: f64,
    },
    /// Another observation of the same beacon in this frame fitted better.
    Superseded,
    /// Its identifier is not on the map.
    UnknownId,
    /// Its pixel could not be undistorted, or the mapped beacon is behind the camera.
    Unusable,
    /// No estimate existed and no resection succeeded, so it was not judged.
    Unused,
}

/// Tuning of the localizer. The defaults describe a road vehicle and a centroid accuracy of
/// about half a pixel; none is fitted to a particular data set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalizerConfig {
    /// Standard deviation of a beacon centroid, pixels.
    pub pixel_sigma: f64,
    /// White-noise longitudinal acceleration, m/s^2 (spectral density sqrt).
    pub accel_sigma: f64,
    /// White-noise yaw acceleration, rad/s^2.
    pub yaw_accel_sigma: f64,
    /// Lateral random walk (side slip, reference point mismatch), m/sqrt(s).
    pub lateral_sigma: f64,
    /// Stationary standard deviation of the body pitch and roll, radians.
    pub attitude_sigma: f64,
    /// Correlation time of the body pitch and roll, seconds.
    pub attitude_tau_s: f64,
    /// Chi-square gate on a bearing's innovation (2 degrees of freedom); 13.82 is the 99.9 %
    /// quantile.
    pub gate_chi2: f64,
    /// Fewest agreeing beacons for a resection (start and recovery); at least 2.
    pub min_resection_beacons: usize,
    /// How long the filter may run without a used beacon before it reports [`Mode::Lost`].
    pub max_coast_s: f64,
    /// Position standard deviation above which the estimate is [`Mode::Lost`], metres.
    pub max_position_sigma_m: f64,
    /// After coasting, bearings update the prediction only while its position standard
    /// deviation is below this (metres); beyond it only a resection restarts the estimate.
    pub max_update_sigma_m: f64,
    /// After this many consecutive frames in which every mapped observation (at least two)
    /// was rejected, the filter tries a resection to recover from divergence.
    pub reinit_after_frames: u32,
    /// Beacons closer than this along the optical axis are ignored, metres.
    pub min_depth_m: f64,
    /// Initial speed standard deviation after a resection, m/s.
    pub initial_speed_sigma: f64,
    /// Initial yaw-rate standard deviation after a resection, rad/s.
    pub initial_yaw_rate_sigma: f64,
    /// Prior standard deviation of the wheel-speed sensor's relative scale error.
    pub odometry_scale_sigma: f64,
    /// Prior standard deviation of the given focal length's relative error (learnt from the
    /// bearings, as the camera height below; 0 takes the calibration as exact).
    pub focal_sigma: f64,
    /// Prior standard deviation of the given camera mounting height's error, metres.
    pub camera_height_sigma: f64,
    /// Rolling shutter: the delay between the exposure starts of consecutive image rows,
    /// seconds (0 for a global shutter). Row `y` of a frame stamped `t` is seen at
    /// `t + y line_time`: a beacon low in the image is seen later, from farther along.
    pub line_time_s: f64,
    /// Learn one scale of the bearing noise and the motion noise from the innovations, so
    /// that the covariance matches the errors (mean normalised innovation of 2 per bearing).
    /// Off by default: an observation that carries its own centroid scatter
    /// ([`Observation::sigma_px`]) already states its noise from data, and the innovations
    /// judge the bearing noise only where the state's own uncertainty does not dominate them:
    /// while the calibration is still being learnt, or with one beacon in view, they come out
    /// small and the learnt scale makes the filter overconfident (a scale of 0.15 and a mean
    /// NEES of 15 on the hard street). For sources whose stated noise is a guess.
    pub adapt_noise: bool,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        LocalizerConfig {
            pixel_sigma: 0.5,
            accel_sigma: 2.0,
            yaw_accel_sigma: 0.5,
            lateral_sigma: 0.05,
            attitude_sigma: 0.01,
            attitude_tau_s: 1.0,
            gate_chi2: 13.82,
            min_resection_beacons: 2,
            max_coast_s: 1.0,
            max_position_sigma_m: 3.0,
            max_update_sigma_m: 10.0,
            reinit_after_frames: 10,
            min_depth_m: 1.0,
            initial_speed_sigma: 20.0,
            initial_yaw_rate_sigma: 0.5,
            odometry_scale_sigma: 0.02,
            focal_sigma: 0.02,
            camera_height_sigma: 0.1,
            line_time_s: 0.0,
            adapt_noise: false,
        }
    }
}

impl LocalizerConfig {
    fn validate(&self) -> Result<(), LocalizeError> {
        let positive = [
            ("pixel_sigma", self.pixel_sigma),
            ("accel_sigma", self.accel_sigma),
            ("yaw_accel_sigma", self.yaw_accel_sigma),
            ("attitude_tau_s", self.attitude_tau_s),
            ("gate_chi2", self.gate_chi2),
            ("max_coast_s", self.max_coast_s),
            ("max_position_sigma_m", self.max_position_sigma_m),
            ("max_update_sigma_m", self.max_update_sigma_m),
            ("initial_speed_sigma", self.initial_speed_sigma),
            ("initial_yaw_rate_sigma", self.initial_yaw_rate_sigma),
            ("odometry_scale_sigma", self.odometry_scale_sigma),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(LocalizeError::Config {
                    field,
                    reason: format!("must be positive, got {v}"),
                });
            }
        }
        let non_negative = [
            ("lateral_sigma", self.lateral_sigma),
            ("focal_sigma", self.focal_sigma),
            ("camera_height_sigma", self.camera_height_sigma),
            ("line_time_s", self.line_time_s),
            ("attitude_sigma", self.attitude_sigma),
            ("min_depth_m", self.min_depth_m),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(LocalizeError::Config {
                    field,
                    reason: format!("must be >= 0, got {v}"),
                });
            }
        }
        if self.min_resection_beacons < 2 {
            return Err(LocalizeError::Config {
                field: "min_resection_beacons",
                reason: format!("must be at least 2, got {}", self.min_resection_beacons),
            });
        }
        Ok(())
    }
}

/// The standard deviation along the most uncertain direction of a position covariance.
fn largest_sigma(m: Matrix2<f64>) -> f64 {
    m.symmetric_eigenvalues().max().max(0.0).sqrt()
}

/// How many distinct beacons `cands` hold.
fn distinct_beacons(cands: &[Candidate]) -> usize {
    let mut n = 0;
    for (i, a) in cands.iter().enumerate() {
        n += usize::from(!cands[..i].iter().any(|b| b.beacon == a.beacon));
    }
    n
}

/// When a resection may replace the estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Policy {
    /// There is no estimate: any consistent resection starts one.
    Fresh,
    /// After coasting: the resection must agree with the dead-reckoned prediction (unless it
    /// has contradicted it `reinit_after_frames` times in a row).
    AgreeWithPrediction,
    /// The filter rejects most bearings: replace it only if the resection contradicts it.
    ContradictFilter,
}

/// A usable observation of a mapped beacon in the current frame.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    observation: usize,
    beacon: usize,
    bearing: Bearing,
    /// When the beacon's row was exposed, after the frame time (rolling shutter), seconds.
    dt_s: f64,
    nis: f64,
    provisional: bool,
}

/// Absolute localization from identified beacons (see the module docs).
#[derive(Debug)]
pub struct Localizer {
    map: BeaconMap,
    geometry: Geometry,
    camera: Camera,
    config: LocalizerConfig,
    state: State,
    cov: Cov,
    /// Time of the state; `None` before the first fix.
    t_ns: Option<u64>,
    last_used_ns: u64,
    /// Time of the last wheel speed or GNSS fix the filter took.
    last_aided_ns: u64,
    rejected_streak: u32,
    prior_rejections: u32,
    outcomes: Vec<Outcome>,
    candidates: Vec<Candidate>,
    bearings: Vec<Bearing>,
    inliers: Vec<bool>,
    used_ids: Vec<Id>,
    /// The learnt scale of the bearing and motion noise ([`LocalizerConfig::adapt_noise`]).
    noise_scale: f64,
    /// The noise scale adapts from this time on.
    adapt_from_ns: u64,
    /// Sum and count of the normalised innovations of the current adaptation window.
    nis_window: (f64, u32),
    /// GNSS before the first beacon fix.
    start: GnssStart,
}

impl Localizer {
    /// A localizer for this map and camera.
    pub fn new(
        map: BeaconMap,
        camera: Camera,
        config: LocalizerConfig,
    ) -> Result<Localizer, LocalizeError> {
        config.validate()?;
        Ok(Localizer {
            geometry: Geometry::new(&camera, config.min_depth_m),
            camera,
            map,
            config,
            state: State::zeros(),
            cov: Cov::identity(),
            t_ns: None,
            last_used_ns: 0,
            last_aided_ns: 0,
            rejected_streak: 0,
            prior_rejections: 0,
            outcomes: Vec::new(),
            candidates: Vec::new(),
            bearings: Vec::new(),
            inliers: Vec::new(),
            used_ids: Vec::new(),
            noise_scale: 1.0,
            adapt_from_ns: u64::MAX,
            nis_window: (0.0, 0),
            start: GnssStart::default(),
        })
    }

    /// The beacon map.
    pub fn map(&self) -> &BeaconMap {
        &self.map
    }

    /// What happened to each observation of the last frame passed to [`Localizer::update`],
    /// in the order given.
    pub fn outcomes(&self) -> &[Outcome] {
        &self.outcomes
    }

    /// The map identifiers of the beacons used in the last frame.
    pub fn used_ids(&self) -> &[Id] {
        &self.used_ids
    }

    /// Whether the filter has a state from beacons (from the first resection on, until a
    /// [`Localizer::reset`]); before it, estimates come from the GNSS start.
    pub fn has_beacon_fix(&self) -> bool {
        self.t_ns.is_some()
    }

    /// Forgets the estimate; the next frame with enough beacons starts from a resection.
    pub fn reset(&mut self) {
        self.t_ns = None;
        self.rejected_streak = 0;
        self.start.reset();
    }

    /// Processes one frame: predicts to `t_ns`, updates with the observations, and returns
    /// the estimate; before the first beacon fix the GNSS start's ([`Mode::Gnss`]); `None`
    /// before any fix, or when `t_ns` is older than the estimate (such a frame is ignored).
    pub fn update(&mut self, t_ns: u64, observations: &[Observation]) -> Option<PoseEstimate> {
        self.outcomes.clear();
        self.outcomes.resize(observations.len(), Outcome::Unused);
        self.used_ids.clear();
        if self.t_ns.is_some_and(|t| t_ns < t) {
            return None;
        }
        if self.t_ns.is_some() {
            self.predict_to(t_ns);
        }
        self.collect_candidates(observations);

        let coasted = self.t_ns.is_none() || self.coasted(t_ns);
        let diverged = self.rejected_streak >= self.config.reinit_after_frames;
        if coasted || diverged {
            // A filter that merely rejects a lot (say, a persistent reflection) is kept unless
            // the resection contradicts it.
            let policy = if self.t_ns.is_none() {
                Policy::Fresh
            } else if coasted {
                Policy::AgreeWithPrediction
            } else {
                Policy::ContradictFilter
            };
            if self.try_resection(t_ns, policy) {
                let mode = if self.position_sigma() > self.config.max_position_sigma_m {
                    Mode::Lost
                } else {
                    Mode::Init
                };
                return Some(self.estimate(t_ns, mode));
            }
            if diverged {
                self.rejected_streak = 0;
            }
        }
        if self.t_ns.is_none() {
            return self.gnss_estimate(t_ns);
        }
        if coasted && self.position_sigma() > self.config.max_update_sigma_m {
            // After dead reckoning this far, linearizing around the prediction lets a single
            // bearing pull the estimate into a wrong but confident state: only a resection
            // may restart it.
            return Some(self.estimate(t_ns, Mode::Lost));
        }
        let (used, rejected) = self.kalman_update();
        if used > 0 {
            self.last_used_ns = t_ns;
        }
        if used > rejected {
            self.rejected_streak = 0;
        } else if rejected > 0 {
            self.rejected_streak = self.rejected_streak.saturating_add(1);
        }
        Some(self.estimate(t_ns, self.mode(t_ns)))
    }

    /// A wheel-speed measurement (m/s along the heading, with its standard deviation).
    /// Returns whether it was applied: not out of time order, not when the gate rejects it,
    /// and before the first fix only as said below.
    ///
    /// The filter estimates the sensor's scale error (tyre radius) from the beacons, so
    /// `sigma` should describe the reading's noise, not its calibration.
    ///
    /// Before the first fix it goes to the GNSS start ([`Mode::Gnss`]), once GNSS fixes have
    /// given the direction of motion.
    pub fn update_speed(&mut self, t_ns: u64, speed: f64, sigma: f64) -> bool {
        if self.t_ns.is_none() {
            return self
                .start
                .update_speed(t_ns, speed, sigma, self.config.accel_sigma);
        }
        let applied = self.scalar_update(t_ns, sigma, speed, |s| {
            let mut h = SVector::<f64, N>::zeros();
            h[SPEED] = 1.0 + s[ODO_SCALE];
            h[ODO_SCALE] = s[SPEED];
            (s[SPEED] * (1.0 + s[ODO_SCALE]), h)
        });
        if applied {
            self.last_aided_ns = t_ns;
        }
        applied
    }

    /// A yaw-rate measurement (rad/s, counter-clockwise positive, e.g. from an IMU's z gyro),
    /// with its standard deviation. Applied under the same conditions as
    /// [`Localizer::update_speed`].
    pub fn update_yaw_rate(&mut self, t_ns: u64, yaw_rate: f64, sigma: f64) -> bool {
        self.scalar_update(t_ns, sigma, yaw_rate, |s| {
            let mut h = SVector::<f64, N>::zeros();
            h[YAW_RATE] = 1.0;
            (s[YAW_RATE], h)
        })
    }

    /// A position measurement of the vehicle reference point in the map frame (metres, e.g. a
    /// GNSS fix converted into the map's East-North-Up frame) with its 2x2 covariance (m^2).
    /// Applied under the same conditions as [`Localizer::update_speed`] (gated at the
    /// chi-square 99.9 % quantile of two degrees of freedom). It does not start the filter:
    /// only beacons do. Before the first beacon fix it goes to the GNSS start, whose pose
    /// [`Localizer::update`] reports as [`Mode::Gnss`].
    pub fn update_position(
        &mut self,
        t_ns: u64,
        position: [f64; 2],
        covariance: [[f64; 2]; 2],
    ) -> bool {
        let r = Matrix2::new(
            covariance[0][0],
            covariance[0][1],
            covariance[1][0],
            covariance[1][1],
        );
        let r = (r + r.transpose()) * 0.5;
        let Some(t) = self.t_ns else {
            return self
                .start
                .update_position(t_ns, position, r, self.config.accel_sigma);
        };
        if t_ns < t
            || !position.iter().all(|v| v.is_finite())
            || !r.iter().all(|v| v.is_finite())
            || r.cholesky().is_none()
        {
            return false;
        }
        self.predict_to(t_ns);
        if !self.position_update(Vector2::new(position[0], position[1]), r) {
            return false;
        }
        self.last_aided_ns = t_ns;
        true
    }

    /// A gated EKF update of the position with a measurement `position` of covariance `r`.
    fn position_update(&mut self, position: Vector2<f64>, r: Matrix2<f64>) -> bool {
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h[(0, X)] = 1.0;
        h[(1, Y)] = 1.0;
        let innovation = Vector2::new(position[0] - self.state[X], position[1] - self.state[Y]);
        let ph = self.cov * h.transpose();
        let s = h * ph + r;
        let Some(s_inv) = s.try_inverse() else {
            return false;
        };
        if innovation.dot(&(s_inv * innovation)) > GATE_2DOF {
            return false;
        }
        let k = ph * s_inv;
        self.state += k * innovation;
        self.state[HEADING] = wrap_angle(self.state[HEADING]);
        let i_kh = Cov::identity() - k * h;
        self.cov = i_kh * self.cov * i_kh.transpose() + k * r * k.transpose();
        self.symmetrize();
        true
    }

    /// A gated scalar EKF update; `model` gives the predicted value and its Jacobian.
    fn scalar_update(
        &mut self,
        t_ns: u64,
        sigma: f64,
        value: f64,
        model: impl Fn(&State) -> (f64, SVector<f64, N>),
    ) -> bool {
        let Some(t) = self.t_ns else { return false };
        if t_ns < t || !value.is_finite() || !(sigma.is_finite() && sigma > 0.0) {
            return false;
        }
        self.predict_to(t_ns);
        let (predicted, h) = model(&self.state);
        let innovation = value - predicted;
        let ph = self.cov * h;
        let s = h.dot(&ph) + sigma * sigma;
        if innovation * innovation / s > GATE_1DOF {
            return false;
        }
        let k = ph / s;
        self.state += k * innovation;
        self.state[HEADING] = wrap_angle(self.state[HEADING]);
        let i_kh = Cov::identity() - k * h.transpose();
        self.cov = i_kh * self.cov * i_kh.transpose() + k * k.transpose() * (sigma * sigma);
        self.symmetrize();
        true
    }

    /// Whether no beacon was used for longer than `max_coast_s`.
    fn coasted(&self, t_ns: u64) -> bool {
        t_ns.saturating_sub(self.last_used_ns) as f64 * 1e-9 > self.config.max_coast_s
    }

    fn mode(&self, t_ns: u64) -> Mode {
        let aided =
            t_ns.saturating_sub(self.last_aided_ns) as f64 * 1e-9 <= self.config.max_coast_s;
        if self.position_sigma() > self.config.max_position_sigma_m {
            Mode::Lost
        } else if !self.coasted(t_ns) {
            Mode::Tracking
        } else if aided {
            Mode::DeadReckoning
        } else {
            Mode::Lost
        }
    }

    fn position_sigma(&self) -> f64 {
        largest_sigma(self.cov.fixed_view::<2, 2>(X, X).into_owned())
    }

    fn collect_candidates(&mut self, observations: &[Observation]) {
        self.candidates.clear();
        for (k, o) in observations.iter().enumerate() {
            let sigma = o
                .sigma_px
                .filter(|s| s.is_finite() && *s > 0.0)
                .unwrap_or(self.config.pixel_sigma);
            let pixel_cov = Matrix2::identity() * (self.noise_scale * sigma * sigma);
            let Some((beacon, b)) = self.map.get(&o.id) else {
                self.outcomes[k] = Outcome::UnknownId;
                continue;
            };
            let camera = &self.camera;
            let (Some(n), Some(j)) = (
                camera.undistort(o.pixel),
                camera.undistort_jacobian(o.pixel),
            ) else {
                self.outcomes[k] = Outcome::Unusable;
                continue;
            };
            let covariance = j * pixel_cov * j.transpose();
            let Some(information) = covariance.try_inverse() else {
                self.outcomes[k] = Outcome::Unusable;
                continue;
            };
            self.candidates.push(Candidate {
                observation: k,
                beacon,
                bearing: Bearing {
                    world: b.position,
                    seen: Vector2::new(n[0], n[1]),
                    information,
                },
                dt_s: o.pixel[1].max(0.0) * self.config.line_time_s,
                nis: f64::INFINITY,
                provisional: o.provisional,
            });
        }
    }

    /// The learnt scale of the stated bearing and motion noise (1 until the innovations say
    /// otherwise; see [`LocalizerConfig::adapt_noise`]).
    pub fn noise_scale(&self) -> f64 {
        self.noise_scale
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    fn symmetrize(&mut self) {
        self.cov = (self.cov + self.cov.transpose()) * 0.5;
    }

    /// The constant velocity and yaw rate motion over `dt` seconds.
    fn transition(&self, s: &State, dt: f64) -> State {
        let (th, v, w) = (s[HEADING], s[SPEED], s[YAW_RATE]);
        let mut n = *s;
        if w.abs() > 1e-6 {
            n[X] += v / w * ((th + w * dt).sin() - th.sin());
            n[Y] += v / w * (th.cos() - (th + w * dt).cos());
        } else {
            // Second-order expansion of the arc for a vanishing yaw rate.
            n[X] += v * dt * th.cos() - 0.5 * v * w * dt * dt * th.sin();
            n[Y] += v * dt * th.sin() + 0.5 * v * w * dt * dt * th.cos();
        }
        n[HEADING] = wrap_angle(th + w * dt);
        let decay = (-dt / self.config.attitude_tau_s).exp();
        n[PITCH] *= decay;
        n[ROLL] *= decay;
        n
    }

    fn predict_to(&mut self, t_ns: u64) {
        let Some(t) = self.t_ns else { return };
        let dt = t_ns.saturating_sub(t) as f64 * 1e-9;
        self.t_ns = Some(t_ns.max(t));
        if dt <= 0.0 {
            return;
        }
        let s = self.state;
        let mut f = Cov::zeros();
        for k in 0..N {
            let h = 1e-6 * s[k].abs().max(1.0);
            let (mut a, mut b) = (s, s);
            a[k] += h;
            b[k] -= h;
            let mut d = self.transition(&a, dt) - self.transition(&b, dt);
            d[HEADING] = wrap_angle(d[HEADING]);
            f.set_column(k, &(d / (2.0 * h)));
        }
        self.state = self.transition(&s, dt);

        let c = &self.config;
        let th = s[HEADING];
        let along = Vector2::new(th.cos(), th.sin());
        let across = Vector2::new(-along.y, along.x);
        let k = self.noise_scale;
        let (qa, qy) = (
            k * c.accel_sigma * c.accel_sigma,
            k * c.yaw_accel_sigma * c.yaw_accel_sigma,
        );
        let (dt2, dt3) = (dt * dt, dt * dt * dt);
        let mut q = Cov::zeros();
        let pos = along * along.transpose() * (qa * dt3 / 3.0)
            + across * across.transpose() * (k * c.lateral_sigma * c.lateral_sigma * dt);
        q.fixed_view_mut::<2, 2>(X, X).copy_from(&pos);
        let pv = along * (qa * dt2 / 2.0);
        q.fixed_view_mut::<2, 1>(X, SPEED).copy_from(&pv);
        q.fixed_view_mut::<1, 2>(SPEED, X)
            .copy_from(&pv.transpose());
        q[(SPEED, SPEED)] = qa * dt;
        q[(HEADING, HEADING)] = qy * dt3 / 3.0;
        q[(HEADING, YAW_RATE)] = qy * dt2 / 2.0;
        q[(YAW_RATE, HEADING)] = qy * dt2 / 2.0;
        q[(YAW_RATE, YAW_RATE)] = qy * dt;
        let decay = (-dt / c.attitude_tau_s).exp();
        let qatt = c.attitude_sigma * c.attitude_sigma * (1.0 - decay * decay);
        q[(PITCH, PITCH)] = qatt;
        q[(ROLL, ROLL)] = qatt;
        // The scale drifts only slowly (tyre temperature and pressure).
        q[(ODO_SCALE, ODO_SCALE)] = ODO_SCALE_DRIFT * ODO_SCALE_DRIFT * dt;
        // Drift only where the calibration is not taken as exact.
        let (df, dh) = CALIBRATION_DRIFT;
        if c.focal_sigma > 0.0 {
            q[(FOCAL, FOCAL)] = df * df * dt;
        }
        if c.camera_height_sigma > 0.0 {
            q[(CAM_HEIGHT, CAM_HEIGHT)] = dh * dh * dt;
        }
        self.cov = f * self.cov * f.transpose() + q;
        self.symmetrize();
    }

    /// The measurement model at the filter's camera.
    fn measurement(&self) -> Measurement<'_> {
        Measurement {
            geometry: &self.geometry,
            camera: &self.camera,
        }
    }

    /// Innovation and measurement Jacobian of one bearing seen `dt_s` after the state's time.
    fn innovation(&self, b: &Bearing, dt_s: f64) -> Option<(Vector2<f64>, Jacobian)> {
        self.measurement()
            .innovation(&self.state, &b.world, &b.seen, dt_s)
    }

    fn nis(&self, b: &Bearing, dt_s: f64, covariance: &Matrix2<f64>) -> Option<f64> {
        let (y, h) = self.innovation(b, dt_s)?;
        let s = h * self.cov * h.transpose() + covariance;
        let inv = s.try_inverse()?;
        Some((y.transpose() * inv * y)[(0, 0)])
    }

    /// Whether the gate of innovation covariance `s` (normalised image coordinates) is small
    /// enough in the image for a provisional observation ([`PROVISIONAL_MAX_GATE_PX2`]).
    fn small_gate(&self, s: &Matrix2<f64>) -> bool {
        let k = self.camera.intrinsics();
        let area = std::f64::consts::PI
            * PROVISIONAL_GATE_CHI2
            * s.determinant().max(0.0).sqrt()
            * k.fx
            * k.fy;
        area <= PROVISIONAL_MAX_GATE_PX2
    }

    /// Gated sequential EKF update with the frame's candidates; returns (used, rejected).
    fn kalman_update(&mut self) -> (usize, usize) {
        let gate = self.config.gate_chi2;
        let mut candidates = std::mem::take(&mut self.candidates);
        for c in candidates.iter_mut() {
            let covariance = c
                .bearing
                .information
                .try_inverse()
                .unwrap_or_else(Matrix2::zeros);
            match self.nis(&c.bearing, c.dt_s, &covariance) {
                Some(nis) => c.nis = nis,
                None => {
                    c.nis = f64::NAN;
                    self.outcomes[c.observation] = Outcome::Unusable;
                }
            }
        }
        candidates.retain(|c| !c.nis.is_nan());
        // Best-fitting observations first, so that a reflection or a wrong identification of
        // an already seen beacon is judged against a state the good ones have corrected; the
        // provisional ones after every named one.
        candidates.sort_by(|a, b| {
            a.provisional
                .cmp(&b.provisional)
                .then(a.nis.total_cmp(&b.nis))
        });
        let (mut used, mut rejected) = (0, 0);
        for i in 0..candidates.len() {
            let c = candidates[i];
            if candidates[..i].iter().any(|o| o.beacon == c.beacon)
                || (c.provisional && candidates[i + 1..].iter().any(|o| o.beacon == c.beacon))
            {
                // Two provisional tracks where one beacon is expected: neither is taken.
                self.outcomes[c.observation] = Outcome::Superseded;
                rejected += 1;
                continue;
            }
            let gate = if c.provisional {
                PROVISIONAL_GATE_CHI2
            } else {
                gate
            };
            if c.nis >= gate {
                self.outcomes[c.observation] = Outcome::Rejected { nis: c.nis };
                rejected += 1;
                continue;
            }
            let Some(covariance) = c.bearing.information.try_inverse() else {
                continue;
            };
            let Some((y, h)) = self.innovation(&c.bearing, c.dt_s) else {
                self.outcomes[c.observation] = Outcome::Unusable;
                continue;
            };
            let s = h * self.cov * h.transpose() + covariance;
            let Some(s_inv) = s.try_inverse() else {
                continue;
            };
            let nis = (y.transpose() * s_inv * y)[(0, 0)];
            if nis >= gate || (c.provisional && !self.small_gate(&s)) {
                self.outcomes[c.observation] = Outcome::Rejected { nis };
                rejected += 1;
                continue;
            }
            let k = self.cov * h.transpose() * s_inv;
            self.state += k * y;
            self.state[HEADING] = wrap_angle(self.state[HEADING]);
            let i_kh = Cov::identity() - k * h;
            self.cov = i_kh * self.cov * i_kh.transpose() + k * covariance * k.transpose();
            self.symmetrize();
            self.outcomes[c.observation] = Outcome::Used;
            self.used_ids.push(self.map.beacons()[c.beacon].id);
            used += 1;
            if self.config.adapt_noise && self.t_ns.is_some_and(|t| t >= self.adapt_from_ns) {
                self.adapt_noise(nis);
            }
        }
        self.candidates = candidates;
        (used, rejected)
    }

    /// Covariance matching: a consistent filter's bearings have a mean normalised innovation
    /// of 2 (their degrees of freedom). If the stated noise is `s` times the true one, the
    /// innovations come out about `1 / s` times that, so the window's mean says by how much
    /// to rescale the bearing and motion noise together.
    fn adapt_noise(&mut self, nis: f64) {
        let (sum, n) = &mut self.nis_window;
        *sum += nis;
        *n += 1;
        if *n < NOISE_WINDOW {
            return;
        }
        let (power, most) = NOISE_STEP;
        let ratio = (*sum / f64::from(*n) / 2.0).clamp(1.0 / most, most);
        let (lo, hi) = NOISE_SCALE_RANGE;
        self.noise_scale = (self.noise_scale * ratio.powf(power)).clamp(lo, hi);
        self.nis_window = (0.0, 0);
    }

    /// Starts (or restarts) the estimate from a resection of this frame's candidates; if that
    /// fails with provisional ones among them, from the named ones alone.
    fn try_resection(&mut self, t_ns: u64, policy: Policy) -> bool {
        if self.resect_candidates(t_ns, policy) {
            return true;
        }
        if !self.candidates.iter().any(|c| c.provisional) {
            return false;
        }
        let all = self.candidates.clone();
        self.candidates.retain(|c| !c.provisional);
        let ok = self.resect_candidates(t_ns, policy);
        if !ok {
            self.candidates = all;
        }
        ok
    }

    /// Starts the estimate from a resection of this frame's candidates, if the resection
    /// holds enough distinct beacons and `policy` lets it replace what the filter knows.
    fn resect_candidates(&mut self, t_ns: u64, policy: Policy) -> bool {
        let c = self.config;
        if distinct_beacons(&self.candidates) < c.min_resection_beacons {
            return false;
        }
        if !self.widen_bearings_by_attitude() {
            return false;
        }
        self.inliers.clear();
        self.inliers.resize(self.bearings.len(), false);
        let Some(fix) = resect(
            &self.geometry,
            &self.bearings,
            c.gate_chi2,
            c.min_resection_beacons,
            &mut self.inliers,
        ) else {
            return false;
        };
        let Some(gnss_start) = self.check_start(&fix, t_ns, policy) else {
            return false;
        };
        self.prior_rejections = 0;
        let agreeing: Vec<Candidate> = self
            .candidates
            .iter()
            .zip(&self.inliers)
            .filter(|(_, &ok)| ok)
            .map(|(c, _)| *c)
            .collect();
        let provisional = agreeing.iter().any(|a| a.provisional);
        if distinct_beacons(&agreeing) < c.min_resection_beacons
            || (provisional && distinct_beacons(&agreeing) < PROVISIONAL_MIN_RESECTION)
        {
            return false;
        }
        self.restart_state(&fix, t_ns);
        // One bearing per beacon (the first, as the outcomes below count it).
        let mut distinct: Vec<Candidate> = Vec::with_capacity(agreeing.len());
        for a in agreeing {
            if !distinct.iter().any(|d| d.beacon == a.beacon) {
                distinct.push(a);
            }
        }
        self.settle_start(&distinct);
        if let Some((position, r)) = gnss_start {
            self.position_update(position, r);
        }
        self.adapt_from_ns = t_ns.saturating_add(NOISE_SCALE_SETTLE_NS);
        self.nis_window = (0.0, 0);
        self.last_used_ns = t_ns;
        self.rejected_streak = 0;
        self.record_resection_outcomes(&fix);
        true
    }

    /// Fills `bearings` from the candidates with the body attitude's spread added to each
    /// one's noise; false if a candidate's covariance cannot be inverted.
    fn widen_bearings_by_attitude(&mut self) -> bool {
        // Without a prior on the body attitude, its spread adds to the bearing noise.
        let att = self.config.attitude_sigma * self.config.attitude_sigma;
        self.bearings.clear();
        for cand in &self.candidates {
            let mut b = cand.bearing;
            let Some(mut cov) = b.information.try_inverse() else {
                continue;
            };
            let (u, v) = (b.seen.x, b.seen.y);
            cov[(0, 0)] += att * (v * v + (u * v).powi(2));
            cov[(1, 1)] += att * (1.0 + v * v).powi(2);
            let Some(information) = cov.try_inverse() else {
                continue;
            };
            b.information = information;
            self.bearings.push(b);
        }
        self.bearings.len() == self.candidates.len()
    }

    /// Whether `policy` lets the resection `fix` (re)start the estimate: `None` if it may
    /// not, else the GNSS start's position and covariance to fold in when the first start
    /// agrees with GNSS.
    fn check_start(
        &mut self,
        fix: &Fix,
        t_ns: u64,
        policy: Policy,
    ) -> Option<Option<(Vector2<f64>, Matrix2<f64>)>> {
        // The GNSS start's position where the resection agrees with it: its fixes are
        // independent of the bearings, and a resection of far beacons is metres off along the
        // line of sight, where GNSS is not.
        let mut gnss_start = None;
        if self.t_ns.is_some() && policy != Policy::Fresh {
            let d = nalgebra::Vector3::new(
                fix.x - self.state[X],
                fix.y - self.state[Y],
                wrap_angle(fix.heading - self.state[HEADING]),
            );
            let s = fix.covariance + self.cov.fixed_view::<3, 3>(X, X);
            let consistent = s
                .try_inverse()
                .is_some_and(|inv| (d.transpose() * inv * d)[(0, 0)] < CONSISTENT_3DOF);
            match policy {
                Policy::ContradictFilter if consistent => return None,
                Policy::AgreeWithPrediction if !consistent && !self.contradiction_persists() => {
                    return None;
                }
                _ => {}
            }
        } else if let Some(g) = self.start.pose(t_ns, self.config.accel_sigma) {
            // The first start, with GNSS: the same guard, on the position (the GNSS heading
            // may still be unknown).
            let d = Vector2::new(fix.x - g.x, fix.y - g.y);
            let s = fix.covariance.fixed_view::<2, 2>(0, 0) + g.position_cov;
            let consistent = s
                .try_inverse()
                .is_some_and(|inv| (d.transpose() * inv * d)[(0, 0)] < GATE_2DOF);
            if !consistent && !self.contradiction_persists() {
                return None;
            }
            if consistent {
                // The beacons take over once they know the position better than GNSS does:
                // a resection of two far beacons may know it to metres only.
                if largest_sigma(fix.covariance.fixed_view::<2, 2>(0, 0).into_owned())
                    > largest_sigma(g.position_cov)
                {
                    return None;
                }
                gnss_start = Some((Vector2::new(g.x, g.y), g.position_cov));
            }
        }
        Some(gnss_start)
    }

    /// Resets the state and covariance to the resection `fix` at `t_ns`, keeping the motion
    /// as a guess and the vehicle's calibration states with their estimates.
    fn restart_state(&mut self, fix: &Fix, t_ns: u64) {
        let c = self.config;
        let att = c.attitude_sigma * c.attitude_sigma;
        // Speed and yaw rate survive a restart as a guess; the odometer's scale and the
        // camera's calibration are properties of the vehicle and keep their estimates (from
        // their priors at the first start).
        let (speed, yaw_rate) = match self.t_ns {
            Some(_) => (self.state[SPEED], self.state[YAW_RATE]),
            None => (0.0, 0.0),
        };
        let priors = [c.odometry_scale_sigma, c.focal_sigma, c.camera_height_sigma];
        let (kept, kept_cov) = match self.t_ns {
            Some(_) => (
                VEHICLE_STATES.map(|k| self.state[k]),
                VEHICLE_STATES.map(|r| VEHICLE_STATES.map(|k| self.cov[(r, k)])),
            ),
            None => (
                [0.0; 3],
                [0, 1, 2].map(|r| [0, 1, 2].map(|k| if r == k { priors[r].powi(2) } else { 0.0 })),
            ),
        };
        self.state = State::from_column_slice(&[
            fix.x,
            fix.y,
            wrap_angle(fix.heading),
            speed,
            yaw_rate,
            0.0,
            0.0,
            kept[0],
            kept[1],
            kept[2],
        ]);
        self.cov = Cov::zeros();
        self.cov
            .fixed_view_mut::<3, 3>(X, X)
            .copy_from(&fix.covariance);
        self.cov[(SPEED, SPEED)] = c.initial_speed_sigma.powi(2);
        self.cov[(YAW_RATE, YAW_RATE)] = c.initial_yaw_rate_sigma.powi(2);
        self.cov[(PITCH, PITCH)] = att;
        self.cov[(ROLL, ROLL)] = att;
        for (i, &r) in VEHICLE_STATES.iter().enumerate() {
            for (j, &k) in VEHICLE_STATES.iter().enumerate() {
                self.cov[(r, k)] = kept_cov[i][j];
            }
        }
        self.t_ns = Some(t_ns);
    }

    /// Records each candidate's outcome after a resection start: the first inlier of each
    /// beacon used, later ones superseded, the outliers rejected with their NIS at `fix`.
    fn record_resection_outcomes(&mut self, fix: &Fix) {
        self.used_ids.clear();
        for (k, cand) in self.candidates.iter().enumerate() {
            if self.inliers[k] && !self.used_ids.contains(&self.map.beacons()[cand.beacon].id) {
                self.outcomes[cand.observation] = Outcome::Used;
                self.used_ids.push(self.map.beacons()[cand.beacon].id);
            } else if self.inliers[k] {
                self.outcomes[cand.observation] = Outcome::Superseded;
            } else {
                let nis = crate::resection::chi2(
                    &self.geometry,
                    &nalgebra::Vector3::new(fix.x, fix.y, fix.heading),
                    &self.bearings[k],
                );
                self.outcomes[cand.observation] = Outcome::Rejected { nis };
            }
        }
    }

    /// Re-solves a resection's pose, with the body attitude, under the filter's own
    /// measurement model (the calibration as estimated so far, the rolling shutter), and gives
    /// the covariance the calibration's share: the resection takes the focal length and the
    /// camera height as given, so its pose is off by their errors, and the filter must know
    /// how the two are correlated to learn either (a start that ignores this is confident
    /// about a pose that a 1 % focal-length error moves by a metre at 100 m).
    fn settle_start(&mut self, agreeing: &[Candidate]) {
        const SOLVED: [usize; 5] = [X, Y, HEADING, PITCH, ROLL];
        const GIVEN: [usize; 2] = [FOCAL, CAM_HEIGHT];
        // The attitude's prior (mean zero at a start) as a pseudo-measurement.
        let prior: [f64; 2] = [PITCH, ROLL].map(|k| {
            let v = self.cov[(k, k)];
            if v > 0.0 {
                1.0 / v
            } else {
                0.0
            }
        });
        // Normal equations: information `a`, gradient `g`, cross terms to the given `b`, cost.
        type Normal = (SMatrix<f64, 5, 5>, SVector<f64, 5>, SMatrix<f64, 5, 2>, f64);
        let normal = |this: &Self| -> Option<Normal> {
            let mut a = SMatrix::<f64, 5, 5>::zeros();
            let mut g = SVector::<f64, 5>::zeros();
            let mut b = SMatrix::<f64, 5, 2>::zeros();
            let mut cost = 0.0;
            for c in agreeing {
                let (y, h) = this.innovation(&c.bearing, c.dt_s)?;
                let w = c.bearing.information;
                let hs = SMatrix::<f64, 2, 5>::from_fn(|r, k| h[(r, SOLVED[k])]);
                let hg = SMatrix::<f64, 2, 2>::from_fn(|r, k| h[(r, GIVEN[k])]);
                a += hs.transpose() * w * hs;
                g += hs.transpose() * w * y;
                b += hs.transpose() * w * hg;
                cost += (y.transpose() * w * y)[(0, 0)];
            }
            for (k, &info) in prior.iter().enumerate() {
                let v = this.state[SOLVED[3 + k]];
                a[(3 + k, 3 + k)] += info;
                g[3 + k] -= info * v;
                cost += info * v * v;
            }
            Some((a, g, b, cost))
        };
        let Some((mut a, mut g, mut b, mut cost)) = normal(self) else {
            return;
        };
        for _ in 0..5 {
            let Some(step) = a.try_inverse().map(|inv| inv * g) else {
                return;
            };
            let before = self.state;
            for (k, &i) in SOLVED.iter().enumerate() {
                self.state[i] += step[k];
            }
            self.state[HEADING] = wrap_angle(self.state[HEADING]);
            match normal(self) {
                Some(n) if n.3 <= cost => (a, g, b, cost) = n,
                _ => {
                    self.state = before;
                    break;
                }
            }
            if step.norm() < 1e-9 {
                break;
            }
        }
        let Some(inv) = a.try_inverse() else { return };
        // The solved states' error is `s` times the given ones' plus the bearings' noise, so
        // their covariance with any other state `z` is `s` times the given ones' with `z`.
        let s = -inv * b;
        let given = SMatrix::<f64, 2, N>::from_fn(|r, z| self.cov[(GIVEN[r], z)]);
        let cross = s * given;
        let pgg = SMatrix::<f64, 2, 2>::from_fn(|r, k| self.cov[(GIVEN[r], GIVEN[k])]);
        let solved = inv + s * pgg * s.transpose();
        for (r, &i) in SOLVED.iter().enumerate() {
            for z in 0..N {
                self.cov[(i, z)] = cross[(r, z)];
                self.cov[(z, i)] = cross[(r, z)];
            }
        }
        for (r, &i) in SOLVED.iter().enumerate() {
            for (k, &j) in SOLVED.iter().enumerate() {
                self.cov[(i, j)] = solved[(r, k)];
            }
        }
        self.symmetrize();
    }

    /// Counts one more resection contradicting the prior (the prediction, or the GNSS start)
    /// and says whether the contradiction has now persisted for `reinit_after_frames`: a jump
    /// the prior cannot explain is more likely a wrong identification than a teleported
    /// vehicle, so only a persistent one overrides it.
    fn contradiction_persists(&mut self) -> bool {
        self.prior_rejections = self.prior_rejections.saturating_add(1);
        self.prior_rejections >= self.config.reinit_after_frames
    }

    /// The GNSS start's pose at `t_ns` ([`Mode::Gnss`], or [`Mode::Lost`] when its position
    /// is too uncertain), `None` without GNSS.
    fn gnss_estimate(&self, t_ns: u64) -> Option<PoseEstimate> {
        let p = self.start.pose(t_ns, self.config.accel_sigma)?;
        let c = &p.position_cov;
        let covariance = [
            [c[(0, 0)], c[(0, 1)], 0.0],
            [c[(1, 0)], c[(1, 1)], 0.0],
            [0.0, 0.0, p.heading_var],
        ];
        let mut e = PoseEstimate {
            t_ns,
            x: p.x,
            y: p.y,
            heading: p.heading,
            speed: p.speed,
            yaw_rate: 0.0,
            covariance,
            beacons_used: 0,
            beacons_rejected: 0,
            mode: Mode::Gnss,
        };
        if e.position_sigma() > self.config.max_position_sigma_m {
            e.mode = Mode::Lost;
        }
        Some(e)
    }

    fn estimate(&self, t_ns: u64, mode: Mode) -> PoseEstimate {
        let mut covariance = [[0.0; 3]; 3];
        for (r, row) in covariance.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = self.cov[(r, c)];
            }
        }
        let used = self
            .outcomes
            .iter()
            .filter(|o| **o == Outcome::Used)
            .count();
        let rejected = self
            .outcomes
            .iter()
            .filter(|o| matches!(o, Outcome::Rejected { .. } | Outcome::Superseded))
            .count();
        PoseEstimate {
            t_ns,
            x: self.state[X],
            y: self.state[Y],
            heading: self.state[HEADING],
            speed: self.state[SPEED],
            yaw_rate: self.state[YAW_RATE],
            covariance,
            beacons_used: used,
            beacons_rejected: rejected,
            mode,
        }
    }
}
