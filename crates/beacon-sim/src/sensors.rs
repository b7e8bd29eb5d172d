//! The vehicle's other sensors and the camera calibration, as plain data for a capture writer:
//! wheel odometry, IMU and GNSS samples with realistic errors, derived from the simulated
//! vehicle motion, deterministic in `(seed, sample index)`.
//!
//! Each stream has its own rate (`[sensors]` of the scenario); sample `k` of a stream
//! at `rate` Hz is stamped `round(k * 1e9 / rate)` ns. [`Simulator::sensors`] gathers the
//! samples stamped within one camera frame period, so a writer that walks the frames writes
//! every sample exactly once, in time order per stream.
//!
//! Frames: the vehicle body is `x` forward, `y` left, `z` up at the vehicle reference point on
//! the ground (ROS REP 103); the world is `x` east, `y` north, `z` up about the map origin of
//! [`crate::scenario::GnssConfig`].

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::render::{Pose, Simulator};
use crate::rng::{hash3, inverse_normal_cdf, unit};
use crate::scenario::MountConfig;

/// Standard gravity (m/s^2).
pub const GRAVITY: f64 = 9.806_65;

/// The true motion of the vehicle at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct VehicleState {
    /// Time (ns).
    pub t_ns: u64,
    /// Pose of the reference point (world) and its speed along the road.
    pub pose: Pose,
    /// Velocity in the world frame (m/s).
    pub velocity: [f64; 3],
    /// Angular velocity in the body frame (rad/s), the vibration included.
    pub angular_velocity: [f64; 3],
    /// Rate of turn of the direction of travel (rad/s, positive left): what wheel odometry
    /// measures, without the body's vibration; 0 at rest.
    pub course_rate_rad_s: f64,
    /// Specific force in the body frame (m/s^2): acceleration minus gravity, what an
    /// accelerometer reads (`+9.81` up at rest).
    pub specific_force: [f64; 3],
}

/// One wheel-odometry sample (`nav_msgs/msg/Odometry` twist).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct OdometrySample {
    /// Stamp (ns).
    pub t_ns: u64,
    /// Measured forward speed (m/s): scale error and noise included.
    pub speed_mps: f64,
    /// Measured yaw rate (rad/s): bias and noise included.
    pub yaw_rate_rad_s: f64,
    /// Standard deviation of the speed noise (m/s), for the message covariance.
    pub speed_sigma_mps: f64,
    /// Standard deviation of the yaw-rate noise (rad/s).
    pub yaw_rate_sigma_rad_s: f64,
    /// True ground speed (m/s).
    pub true_speed_mps: f64,
    /// True yaw rate (rad/s).
    pub true_yaw_rate_rad_s: f64,
}

/// One IMU sample (`sensor_msgs/msg/Imu` without orientation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct ImuSample {
    /// Stamp (ns).
    pub t_ns: u64,
    /// Measured angular velocity, body frame (rad/s).
    pub angular_velocity: [f64; 3],
    /// Measured specific force, body frame (m/s^2).
    pub linear_acceleration: [f64; 3],
    /// Standard deviation of the angular-rate noise (rad/s).
    pub gyro_sigma_rad_s: f64,
    /// Standard deviation of the specific-force noise (m/s^2).
    pub accel_sigma_mps2: f64,
    /// True angular velocity (rad/s).
    pub true_angular_velocity: [f64; 3],
    /// True specific force (m/s^2).
    pub true_linear_acceleration: [f64; 3],
}

/// One GNSS fix (`sensor_msgs/msg/NavSatFix`) of the vehicle reference point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct GnssFix {
    /// Stamp (ns).
    pub t_ns: u64,
    /// WGS84 latitude (degrees).
    pub latitude_deg: f64,
    /// WGS84 longitude (degrees).
    pub longitude_deg: f64,
    /// Ellipsoidal height (m).
    pub altitude_m: f64,
    /// Variances east, north, up (m^2): the diagonal of the message's covariance
    /// (`COVARIANCE_TYPE_DIAGONAL_KNOWN`).
    pub variance_enu_m2: [f64; 3],
    /// The fix in local world metres (east, north, up).
    pub local_m: [f64; 3],
    /// The true position in local world metres.
    pub true_local_m: [f64; 3],
}

/// The sensor samples stamped within one camera frame period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct SensorTruth {
    /// Frame index.
    pub frame: usize,
    /// Wheel odometry.
    pub odometry: Vec<OdometrySample>,
    /// IMU.
    pub imu: Vec<ImuSample>,
    /// GNSS fixes.
    pub gnss: Vec<GnssFix>,
}

/// The camera as a calibration consumer needs it (`sensor_msgs/msg/CameraInfo`, a ROS/OpenCV
/// camera YAML, the mounting on the vehicle).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraCalibration {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal lengths (px).
    pub fx: f64,
    /// Focal length in y (px).
    pub fy: f64,
    /// Principal point (px, pixel centres at integers as in OpenCV and ROS).
    pub cx: f64,
    /// Principal point row (px).
    pub cy: f64,
    /// Distortion model name, `plumb_bob` (Brown-Conrady, as in ROS).
    pub distortion_model: String,
    /// Distortion coefficients `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
    /// Camera body (x forward, y left, z up) on the vehicle; the optical frame (x right,
    /// y down, z forward) is the body rotated by roll -90 deg, then yaw -90 deg.
    pub mount: MountConfig,
    /// Frames per second.
    pub fps: f64,
    /// Exposure (us).
    pub exposure_us: f64,
    /// Rolling-shutter line time (us; 0: global shutter).
    pub line_time_us: f64,
}

impl CameraCalibration {
    /// The intrinsic matrix `K`, row-major.
    pub fn k(&self) -> [f64; 9] {
        [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]
    }

    /// The projection matrix `P` of a monocular camera, row-major (`K` with a zero column).
    pub fn p(&self) -> [f64; 12] {
        [
            self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ]
    }

    /// The calibration in the ROS/OpenCV camera YAML format (`camera_calibration_parsers`).
    pub fn to_ros_yaml(&self, camera_name: &str) -> String {
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        format!(
            "image_width: {}\nimage_height: {}\ncamera_name: {camera_name}\n\
             camera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\n\
             distortion_model: {}\n\
             distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [{}]\n\
             rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\n\
             projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{}]\n",
            self.width,
            self.height,
            list(&self.k()),
            self.distortion_model,
            list(&self.distortion),
            list(&r),
            list(&self.p()),
        )
    }
}

/// WGS84 semi-major axis (m) and first eccentricity squared.
const WGS84_A: f64 = 6_378_137.0;
const WGS84_E2: f64 = 6.694_379_990_14e-3;

fn geodetic_to_ecef(lat_deg: f64, lon_deg: f64, alt: f64) -> Vector3<f64> {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let n = WGS84_A / (1.0 - WGS84_E2 * lat.sin().powi(2)).sqrt();
    Vector3::new(
        (n + alt) * lat.cos() * lon.cos(),
        (n + alt) * lat.cos() * lon.sin(),
        (n * (1.0 - WGS84_E2) + alt) * lat.sin(),
    )
}

fn ecef_to_geodetic(p: &Vector3<f64>) -> (f64, f64, f64) {
    let lon = p.y.atan2(p.x);
    let r = p.x.hypot(p.y);
    let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
    let mut alt = 0.0;
    for _ in 0..8 {
        let n = WGS84_A / (1.0 - WGS84_E2 * lat.sin().powi(2)).sqrt();
        alt = r / lat.cos() - n;
        lat = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + alt)));
    }
    (lat.to_degrees(), lon.to_degrees(), alt)
}

/// WGS84 latitude, longitude (degrees) and ellipsoidal height (m) of the local point
/// `east, north, up` metres from the origin `(lat0, lon0, alt0)` (exact, through ECEF).
pub fn enu_to_wgs84(origin: (f64, f64, f64), enu: [f64; 3]) -> (f64, f64, f64) {
    let (lat0, lon0, alt0) = origin;
    let (la, lo) = (lat0.to_radians(), lon0.to_radians());
    let [e, n, u] = enu;
    let d = Vector3::new(
        -lo.sin() * e - la.sin() * lo.cos() * n + la.cos() * lo.cos() * u,
        lo.cos() * e - la.sin() * lo.sin() * n + la.cos() * lo.sin() * u,
        la.cos() * n + la.sin() * u,
    );
    ecef_to_geodetic(&(geodetic_to_ecef(lat0, lon0, alt0) + d))
}

/// The inverse of [`enu_to_wgs84`]: local `east, north, up` metres of a WGS84 point.
pub fn wgs84_to_enu(origin: (f64, f64, f64), lat: f64, lon: f64, alt: f64) -> [f64; 3] {
    let (lat0, lon0, alt0) = origin;
    let d = geodetic_to_ecef(lat, lon, alt) - geodetic_to_ecef(lat0, lon0, alt0);
    let (la, lo) = (lat0.to_radians(), lon0.to_radians());
    [
        -lo.sin() * d.x + lo.cos() * d.y,
        -la.sin() * lo.cos() * d.x - la.sin() * lo.sin() * d.y + la.cos() * d.z,
        la.cos() * lo.cos() * d.x + la.cos() * lo.sin() * d.y + la.sin() * d.z,
    ]
}

/// Stream tags of the noise (one counter space per stream and purpose).
const TAG_ODOMETRY: u64 = 0x0d0;
const TAG_IMU: u64 = 0x1a0;
const TAG_IMU_BIAS: u64 = 0x1b0;
const TAG_GNSS: u64 = 0x9a0;
const TAG_GNSS_WANDER: u64 = 0x9b0;

/// Time step of the numerical derivatives of the motion (s).
const DERIVATIVE_STEP_S: f64 = 1e-3;

fn stamp(k: u64, rate_hz: f64) -> u64 {
    (k as f64 * 1e9 / rate_hz).round() as u64
}

/// First sample index of a stream at `rate_hz` stamped at or after `t_ns`.
fn first_at_or_after(t_ns: u64, rate_hz: f64) -> u64 {
    let mut k = ((t_ns as f64 * rate_hz / 1e9).floor() as u64).saturating_sub(1);
    while stamp(k, rate_hz) < t_ns {
        k += 1;
    }
    k
}

impl Simulator {
    /// A standard normal number for `(stream, counter, axis)`, fixed by the seed.
    fn gauss(&self, tag: u64, k: u64, axis: u64) -> f64 {
        inverse_normal_cdf(unit(hash3(self.seed(), tag, k, axis)).max(1e-300))
    }

    /// The true motion of the vehicle at `t_ns`: its pose, and velocity, body rates and
    /// specific force by central differences of the pose over 1 ms.
    pub fn vehicle_state(&self, t_ns: u64) -> VehicleState {
        let t = t_ns as f64;
        let h = DERIVATIVE_STEP_S * 1e9;
        let [before, now, after] = [t - h, t, t + h].map(|x| self.poses_at(x).0);
        let pos = |p: &Pose| Vector3::new(p.x, p.y, p.z);
        let rot = |p: &Pose| Rotation3::from_euler_angles(p.roll, p.pitch, p.yaw);
        let dt = DERIVATIVE_STEP_S;
        let velocity = (pos(&after) - pos(&before)) / (2.0 * dt);
        let accel = (pos(&after) - 2.0 * pos(&now) + pos(&before)) / (dt * dt);
        let omega = (rot(&before).inverse() * rot(&after)).scaled_axis() / (2.0 * dt);
        let force = rot(&now).inverse() * (accel + Vector3::new(0.0, 0.0, GRAVITY));
        let v2 = velocity.x * velocity.x + velocity.y * velocity.y;
        let course_rate = if v2 > 1e-6 {
            (velocity.x * accel.y - velocity.y * accel.x) / v2
        } else {
            0.0
        };
        VehicleState {
            t_ns,
            pose: now,
            velocity: velocity.into(),
            angular_velocity: omega.into(),
            course_rate_rad_s: course_rate,
            specific_force: force.into(),
        }
    }

    /// Sample `k` of the wheel odometry.
    pub fn odometry(&self, k: u64) -> OdometrySample {
        let c = &self.scenario().sensors.odometry;
        let t_ns = stamp(k, c.rate_hz);
        let s = self.vehicle_state(t_ns);
        let speed = Vector3::from(s.velocity).norm();
        let yaw_rate = s.course_rate_rad_s;
        OdometrySample {
            t_ns,
            speed_mps: speed * (1.0 + c.scale_error)
                + c.speed_noise_mps * self.gauss(TAG_ODOMETRY, k, 0),
            yaw_rate_rad_s: yaw_rate
                + c.yaw_rate_bias_rad_s
                + c.yaw_rate_noise_rad_s * self.gauss(TAG_ODOMETRY, k, 1),
            speed_sigma_mps: c.speed_noise_mps,
            yaw_rate_sigma_rad_s: c.yaw_rate_noise_rad_s,
            true_speed_mps: speed,
            true_yaw_rate_rad_s: yaw_rate,
        }
    }

    /// Sample `k` of the IMU.
    pub fn imu(&self, k: u64) -> ImuSample {
        let c = &self.scenario().sensors.imu;
        let t_ns = stamp(k, c.rate_hz);
        let s = self.vehicle_state(t_ns);
        let mut w = s.angular_velocity;
        let mut f = s.specific_force;
        for axis in 0..3 {
            let a = axis as u64;
            w[axis] += c.gyro_bias_rad_s * self.gauss(TAG_IMU_BIAS, 0, a)
                + c.gyro_noise_rad_s * self.gauss(TAG_IMU, k, a);
            f[axis] += c.accel_bias_mps2 * self.gauss(TAG_IMU_BIAS, 1, a)
                + c.accel_noise_mps2 * self.gauss(TAG_IMU, k, 3 + a);
        }
        ImuSample {
            t_ns,
            angular_velocity: w,
            linear_acceleration: f,
            gyro_sigma_rad_s: c.gyro_noise_rad_s,
            accel_sigma_mps2: c.accel_noise_mps2,
            true_angular_velocity: s.angular_velocity,
            true_linear_acceleration: s.specific_force,
        }
    }

    /// The slowly wandering GNSS error on `axis` at `t` s, unit variance: smooth steps
    /// between independent normal knots `wander_time_s` apart, renormalised.
    fn gnss_wander(&self, t: f64, axis: u64) -> f64 {
        let tau = self.scenario().sensors.gnss.wander_time_s;
        let x = t / tau;
        let j = x.floor();
        let f = x - j;
        let w = f * f * (3.0 - 2.0 * f);
        let knot = |i: f64| self.gauss(TAG_GNSS_WANDER, (i as i64) as u64, axis);
        let (a, b) = (knot(j), knot(j + 1.0));
        ((1.0 - w) * a + w * b) / ((1.0 - w).powi(2) + w * w).sqrt()
    }

    /// Fix `k` of the GNSS receiver.
    pub fn gnss(&self, k: u64) -> GnssFix {
        let c = &self.scenario().sensors.gnss;
        let t_ns = stamp(k, c.rate_hz);
        let p = self.poses_at(t_ns as f64).0;
        let t = t_ns as f64 * 1e-9;
        let truth = [p.x, p.y, p.z];
        let mut fix = truth;
        for (axis, x) in fix.iter_mut().enumerate() {
            let scale = if axis == 2 { c.vertical_factor } else { 1.0 };
            let a = axis as u64;
            *x += scale
                * (c.wander_m * self.gnss_wander(t, a) + c.noise_m * self.gauss(TAG_GNSS, k, a));
        }
        let var_h = c.wander_m * c.wander_m + c.noise_m * c.noise_m;
        let var_v = var_h * c.vertical_factor * c.vertical_factor;
        let (lat, lon, alt) =
            enu_to_wgs84((c.origin_lat_deg, c.origin_lon_deg, c.origin_alt_m), fix);
        GnssFix {
            t_ns,
            latitude_deg: lat,
            longitude_deg: lon,
            altitude_m: alt,
            variance_enu_m2: [var_h, var_h, var_v],
            local_m: fix,
            true_local_m: truth,
        }
    }

    /// The samples of every sensor stamped within frame `i`'s period
    /// `[t_i, t_i + 1 / fps)`.
    pub fn sensors(&self, i: usize) -> SensorTruth {
        let mut out = SensorTruth::default();
        self.sensors_into(i, &mut out);
        out
    }

    /// [`Simulator::sensors`] into a reused value.
    pub fn sensors_into(&self, i: usize, out: &mut SensorTruth) {
        let c = &self.scenario().sensors;
        let t0 = self.frame_time_ns(i);
        let t1 = self.frame_time_ns(i + 1);
        out.frame = i;
        out.odometry.clear();
        out.imu.clear();
        out.gnss.clear();
        let range = |rate: f64| first_at_or_after(t0, rate)..first_at_or_after(t1, rate);
        out.odometry
            .extend(range(c.odometry.rate_hz).map(|k| self.odometry(k)));
        out.imu.extend(range(c.imu.rate_hz).map(|k| self.imu(k)));
        out.gnss.extend(range(c.gnss.rate_hz).map(|k| self.gnss(k)));
    }

    /// The camera calibration: intrinsics, distortion, mounting and timing.
    pub fn calibration(&self) -> CameraCalibration {
        let lens = self.lens();
        let cam = &self.scenario().camera;
        CameraCalibration {
            width: self.width(),
            height: self.height(),
            fx: lens.focal,
            fy: lens.focal,
            cx: lens.cx,
            cy: lens.cy,
            distortion_model: "plumb_bob".into(),
            distortion: cam.distortion.coefficients(),
            mount: cam.mount.clone(),
            fps: cam.fps,
            exposure_us: cam.exposure_us,
            line_time_us: cam.line_time_us,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{Lighting, Scenario};

    fn small(sc: Scenario) -> Simulator {
        let mut sc = sc;
        sc.camera.width = 160;
        sc.camera.height = 120;
        sc.camera.focal_px = 200.0;
        Simulator::new(sc, 3).unwrap()
    }

    #[test]
    fn wgs84_round_trips_and_has_the_right_scale() {
        let o = (50.7786, 6.06, 250.0);
        let (lat, lon, alt) = enu_to_wgs84(o, [100.0, 200.0, 3.0]);
        let back = wgs84_to_enu(o, lat, lon, alt);
        for (a, b) in back.iter().zip([100.0, 200.0, 3.0]) {
            assert!((a - b).abs() < 1e-6, "{back:?}");
        }
        // One metre north is about 1/111 200 of a degree of latitude at 50.8 deg.
        let (lat1, _, _) = enu_to_wgs84(o, [0.0, 1.0, 0.0]);
        let m_per_deg = 1.0 / (lat1 - o.0);
        assert!((m_per_deg - 111_230.0).abs() < 200.0, "{m_per_deg}");
        let (_, lon1, _) = enu_to_wgs84(o, [1.0, 0.0, 0.0]);
        let m_per_deg_lon = 1.0 / (lon1 - o.1);
        assert!((m_per_deg_lon - 70_570.0).abs() < 200.0, "{m_per_deg_lon}");
    }

    #[test]
    fn standstill_imu_reads_gravity_and_odometry_zero_plus_noise() {
        let sim = small(Scenario::standstill(50.0, 2.0, Lighting::Night));
        let s = sim.vehicle_state(500_000_000);
        // Gravity, tilted by the idle vibration (0.01 deg RMS pitch) only.
        assert!((s.specific_force[2] - GRAVITY).abs() < 1e-3, "{s:?}");
        assert!(s.specific_force[0].abs() < 0.01, "{s:?}");
        assert_eq!(s.course_rate_rad_s, 0.0);
        let (mut n, mut sum, mut sum2) = (0.0, 0.0, 0.0);
        for k in 0..400 {
            let o = sim.odometry(k);
            assert_eq!(o.true_speed_mps, 0.0);
            sum += o.speed_mps;
            sum2 += o.speed_mps * o.speed_mps;
            n += 1.0;
        }
        let sd = (sum2 / n - (sum / n).powi(2)).sqrt();
        let want = sim.scenario().sensors.odometry.speed_noise_mps;
        assert!((sd / want - 1.0).abs() < 0.15, "{sd} vs {want}");
        assert_eq!(sim.odometry(17), sim.odometry(17));
        assert_ne!(sim.odometry(17).speed_mps, sim.odometry(18).speed_mps);
    }

    #[test]
    fn street_truth_follows_the_curve_and_the_speed_profile() {
        let sim = small(Scenario::street(Lighting::Day));
        // 5 s in: accelerating at 1.5 m/s^2 on the straight.
        let s = sim.vehicle_state(5_000_000_000);
        assert!((s.specific_force[0] - 1.5).abs() < 0.05, "{s:?}");
        assert!(s.course_rate_rad_s.abs() < 1e-6, "{s:?}");
        // The gyro sees the body's yaw vibration (0.04 deg RMS at up to 9.6 Hz) on top.
        assert!(s.angular_velocity[2].abs() < 0.1, "{s:?}");
        // On the arc at 13.9 m/s the yaw rate is v / R, the lateral force v^2 / R.
        let t = 40_000_000_000;
        let s = sim.vehicle_state(t);
        let v = Vector3::from(s.velocity).norm();
        let r = 200.0 + 1.75;
        assert!((s.course_rate_rad_s - v / r).abs() < 1e-3, "{s:?}");
        assert!((s.angular_velocity[2] - v / r).abs() < 0.1, "{s:?}");
        assert!((s.specific_force[1] - v * v / r).abs() < 0.05, "{s:?}");
        let o = sim.odometry(40 * 50);
        assert_eq!(o.t_ns, t);
        assert!((o.true_speed_mps - v).abs() < 1e-9);
        let c = &sim.scenario().sensors.odometry;
        assert!((o.speed_mps - v * (1.0 + c.scale_error)).abs() < 5.0 * c.speed_noise_mps);
    }

    #[test]
    fn samples_are_gathered_once_per_frame_period() {
        let mut sc = Scenario::drive(Lighting::Day);
        sc.duration_s = 1.0;
        let sim = small(sc);
        let (mut odo, mut imu, mut gnss) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..sim.frame_count() {
            let s = sim.sensors(i);
            let (a, b) = (sim.frame_time_ns(i), sim.frame_time_ns(i + 1));
            assert!(s.imu.iter().all(|x| x.t_ns >= a && x.t_ns < b));
            odo.extend(s.odometry.iter().map(|x| x.t_ns));
            imu.extend(s.imu.iter().map(|x| x.t_ns));
            gnss.extend(s.gnss.iter().map(|x| x.t_ns));
        }
        // 1 s at 50, 200 and 5 Hz, each stamp once, in order.
        assert_eq!(odo.len(), 50);
        assert_eq!(imu.len(), 200);
        assert_eq!(gnss.len(), 5);
        assert!(imu.windows(2).all(|w| w[1] - w[0] == 5_000_000));
        let fix = sim.gnss(3);
        let err =
            (fix.local_m[0] - fix.true_local_m[0]).hypot(fix.local_m[1] - fix.true_local_m[1]);
        assert!(err < 8.0, "{fix:?}");
        let o = sim.scenario().sensors.gnss.clone();
        let back = wgs84_to_enu(
            (o.origin_lat_deg, o.origin_lon_deg, o.origin_alt_m),
            fix.latitude_deg,
            fix.longitude_deg,
            fix.altitude_m,
        );
        assert!((back[0] - fix.local_m[0]).abs() < 1e-6);
    }

    #[test]
    fn gnss_error_has_the_configured_spread_and_wanders_slowly() {
        let sim = small(Scenario::standstill(50.0, 600.0, Lighting::Day));
        let c = sim.scenario().sensors.gnss.clone();
        let errs: Vec<f64> = (0..3000)
            .map(|k| {
                let f = sim.gnss(k);
                f.local_m[0] - f.true_local_m[0]
            })
            .collect();
        let n = errs.len() as f64;
        let mean = errs.iter().sum::<f64>() / n;
        let var = errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n;
        let want = c.wander_m * c.wander_m + c.noise_m * c.noise_m;
        // 600 s hold about 30 independent wander values: a loose check of the variance.
        assert!(var > 0.3 * want && var < 2.5 * want, "{var} vs {want}");
        // Consecutive fixes (0.2 s apart) differ by about the white noise only.
        let step: f64 = errs.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / (n - 1.0);
        assert!(step < 4.0 * c.noise_m * c.noise_m, "{step}");
    }

    #[test]
    fn calibration_is_the_camera_and_writes_ros_yaml() {
        let mut sc = Scenario::drive(Lighting::Day);
        sc.camera.distortion.k1 = -0.1;
        sc.camera.distortion.p2 = 1e-3;
        let sim = Simulator::new(sc, 1).unwrap();
        let c = sim.calibration();
        assert_eq!((c.width, c.height), (1600, 1200));
        assert_eq!((c.cx, c.cy), (799.5, 599.5));
        assert_eq!(c.distortion, [-0.1, 0.0, 0.0, 1e-3, 0.0]);
        let y = c.to_ros_yaml("irbeacon");
        assert!(y.contains("distortion_model: plumb_bob"), "{y}");
        assert!(y.contains("data: [-0.1, 0.0, 0.0, 0.001, 0.0]"), "{y}");
        assert!(y.contains("data: [2000.0, 0.0, 799.5, 0.0, 2000.0, 599.5, 0.0, 0.0, 1.0]"));
    }
}
