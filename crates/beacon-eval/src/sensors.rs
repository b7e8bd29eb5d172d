//! The vehicle's other sensors as ROS 2 messages: the simulator's odometry, IMU, GNSS and
//! camera calibration written into a capture ([`SimSensorMessages`]), and a recording's
//! `nav_msgs/msg/Odometry`, `sensor_msgs/msg/Imu` and `sensor_msgs/msg/NavSatFix` channels read
//! back, time-aligned by their stamps and fed to the localizer between frames
//! ([`RecordedSensors`]).
//!
//! Frames (REP 103/105): odometry is published in `odom` with the twist in `base_link`
//! (x forward, y left, z up at the vehicle reference point on the ground); the simulated IMU
//! sits at the reference point with the vehicle's axes, so its samples are in `base_link`
//! too; the GNSS antenna is at the reference point (`base_link`); the camera calibration is in
//! the images' frame (`camera`).

use beacon_capture::messages::{
    CameraInfo, Header, Imu, NavSatFix, NavSatStatus, Odometry, Pose, PoseWithCovariance,
    Quaternion, RegionOfInterest, Twist, TwistWithCovariance, Vector3,
};
use beacon_capture::ros::{pick_topic, read_messages, Timed};
use beacon_capture::{
    CaptureWriter, McapCapture, DEFAULT_CAMERA_INFO_TOPIC, DEFAULT_FIX_TOPIC, DEFAULT_IMU_TOPIC,
    DEFAULT_ODOMETRY_TOPIC,
};
use beacon_localize::{EnuFrame, Geodetic, Localizer};
use beacon_sim::sensors::{CameraCalibration, GnssFix, ImuSample, OdometrySample, SensorTruth};
use serde::Serialize;

use crate::error::Result;

/// `header.frame_id` of the odometry pose.
pub const ODOM_FRAME: &str = "odom";
/// The vehicle body frame (`child_frame_id` of the odometry, frame of IMU and GNSS).
pub const BASE_FRAME: &str = "base_link";
/// The frame of the images and of their calibration (the capture writer's default).
pub const CAMERA_FRAME: &str = "camera";

/// Covariance written for the components a sensor does not measure (variance, large).
const NOT_MEASURED: f64 = 1e6;

/// The simulator's sensor samples as ROS 2 messages, with the odometry's dead-reckoned pose
/// integrated from its own twist, as a wheel-odometry node publishes it.
#[derive(Debug, Clone, Default)]
pub struct SimSensorMessages {
    /// Dead reckoning: time (ns), x, y, yaw in `odom`.
    dead_reckoning: Option<(u64, f64, f64, f64)>,
}

fn diagonal3(v: [f64; 3]) -> [f64; 9] {
    [v[0], 0.0, 0.0, 0.0, v[1], 0.0, 0.0, 0.0, v[2]]
}

impl SimSensorMessages {
    /// A converter whose dead reckoning starts at the first odometry sample.
    pub fn new() -> SimSensorMessages {
        SimSensorMessages::default()
    }

    /// One odometry sample: the twist (forward speed, yaw rate) with the sensor's noise
    /// variances on its diagonal (the unmeasured components get a large variance), and the
    /// pose dead-reckoned from the twists so far (its covariance element 0 is -1: not
    /// estimated).
    pub fn odometry(&mut self, s: &OdometrySample) -> Odometry {
        let (x, y, yaw) = match self.dead_reckoning {
            None => (0.0, 0.0, 0.0),
            Some((t0, x, y, yaw)) => {
                let dt = s.t_ns.saturating_sub(t0) as f64 * 1e-9;
                let mid = yaw + 0.5 * s.yaw_rate_rad_s * dt;
                (
                    x + s.speed_mps * dt * mid.cos(),
                    y + s.speed_mps * dt * mid.sin(),
                    beacon_localize::wrap_angle(yaw + s.yaw_rate_rad_s * dt),
                )
            }
        };
        self.dead_reckoning = Some((s.t_ns, x, y, yaw));
        let mut pose_cov = [0.0; 36];
        pose_cov[0] = -1.0;
        let mut twist_cov = [0.0; 36];
        for k in 0..6 {
            twist_cov[7 * k] = NOT_MEASURED;
        }
        twist_cov[0] = s.speed_sigma_mps * s.speed_sigma_mps;
        twist_cov[35] = s.yaw_rate_sigma_rad_s * s.yaw_rate_sigma_rad_s;
        Odometry {
            header: Header::new(s.t_ns, ODOM_FRAME),
            child_frame_id: BASE_FRAME.into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Vector3::new(x, y, 0.0),
                    orientation: Quaternion::from_yaw(yaw),
                },
                covariance: pose_cov,
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3::new(s.speed_mps, 0.0, 0.0),
                    angular: Vector3::new(0.0, 0.0, s.yaw_rate_rad_s),
                },
                covariance: twist_cov,
            },
        }
    }

    /// One IMU sample: angular velocity and specific force with their noise variances; no
    /// orientation (its covariance element 0 is -1, as `sensor_msgs/msg/Imu` says).
    pub fn imu(s: &ImuSample) -> Imu {
        let [wx, wy, wz] = s.angular_velocity;
        let [ax, ay, az] = s.linear_acceleration;
        let g = s.gyro_sigma_rad_s * s.gyro_sigma_rad_s;
        let a = s.accel_sigma_mps2 * s.accel_sigma_mps2;
        let mut orientation_covariance = [0.0; 9];
        orientation_covariance[0] = -1.0;
        Imu {
            header: Header::new(s.t_ns, BASE_FRAME),
            orientation: Quaternion::IDENTITY,
            orientation_covariance,
            angular_velocity: Vector3::new(wx, wy, wz),
            angular_velocity_covariance: diagonal3([g; 3]),
            linear_acceleration: Vector3::new(ax, ay, az),
            linear_acceleration_covariance: diagonal3([a; 3]),
        }
    }

    /// One GNSS fix, its east-north-up variances on the covariance diagonal.
    pub fn fix(f: &GnssFix) -> NavSatFix {
        NavSatFix {
            header: Header::new(f.t_ns, BASE_FRAME),
            status: NavSatStatus {
                status: NavSatStatus::STATUS_FIX,
                service: NavSatStatus::SERVICE_GPS | NavSatStatus::SERVICE_GALILEO,
            },
            latitude: f.latitude_deg,
            longitude: f.longitude_deg,
            altitude: f.altitude_m,
            position_covariance: diagonal3(f.variance_enu_m2),
            position_covariance_type: NavSatFix::COVARIANCE_TYPE_DIAGONAL_KNOWN,
        }
    }

    /// The calibration of the image stamped `t_ns` (a camera driver publishes one with every
    /// image).
    pub fn camera_info(c: &CameraCalibration, t_ns: u64) -> CameraInfo {
        CameraInfo {
            header: Header::new(t_ns, CAMERA_FRAME),
            height: c.height,
            width: c.width,
            distortion_model: c.distortion_model.clone(),
            d: c.distortion.to_vec(),
            k: c.k(),
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: c.p(),
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    /// Writes the samples of one frame period on the usual topics, merged in stamp order
    /// (`log_time` = `header.stamp`), after the frame's calibration at `frame_t_ns`; returns
    /// how many messages were written.
    pub fn write_frame(
        &mut self,
        w: &mut CaptureWriter,
        frame_t_ns: u64,
        calibration: &CameraCalibration,
        s: &SensorTruth,
    ) -> Result<usize> {
        w.write(
            DEFAULT_CAMERA_INFO_TOPIC,
            frame_t_ns,
            &Self::camera_info(calibration, frame_t_ns),
        )?;
        let (mut o, mut i, mut g) = (0, 0, 0);
        loop {
            let next = [
                s.odometry.get(o).map(|x| x.t_ns),
                s.imu.get(i).map(|x| x.t_ns),
                s.gnss.get(g).map(|x| x.t_ns),
            ];
            let Some((k, t)) = next
                .iter()
                .enumerate()
                .filter_map(|(k, t)| t.map(|t| (k, t)))
                .min_by_key(|&(_, t)| t)
            else {
                break;
            };
            match k {
                0 => {
                    let m = self.odometry(&s.odometry[o]);
                    w.write(DEFAULT_ODOMETRY_TOPIC, t, &m)?;
                    o += 1;
                }
                1 => {
                    w.write(DEFAULT_IMU_TOPIC, t, &Self::imu(&s.imu[i]))?;
                    i += 1;
                }
                _ => {
                    w.write(DEFAULT_FIX_TOPIC, t, &Self::fix(&s.gnss[g]))?;
                    g += 1;
                }
            }
        }
        Ok(1 + o + i + g)
    }
}

/// Which channel a sensor is read from.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum TopicChoice {
    /// The usual topic if the capture has it with the right type, else the only channel of
    /// that type, else none (several are an error that lists them).
    #[default]
    Auto,
    /// Not read (`--odom-topic none`).
    Off,
    /// This topic (it must carry the sensor's type).
    Topic(String),
}

impl TopicChoice {
    /// The choice of an option: absent is [`TopicChoice::Auto`], `none` is
    /// [`TopicChoice::Off`], anything else a topic.
    pub fn from_option(arg: Option<&str>) -> TopicChoice {
        match arg {
            None => TopicChoice::Auto,
            Some("none") => TopicChoice::Off,
            Some(t) => TopicChoice::Topic(t.to_string()),
        }
    }

    /// The topic to read `M` from, `usual` being the default name.
    pub fn resolve<M: beacon_capture::ros::RosMessage>(
        &self,
        cap: &McapCapture,
        usual: &str,
    ) -> Result<Option<String>> {
        Ok(match self {
            TopicChoice::Off => None,
            TopicChoice::Topic(t) => pick_topic::<M>(cap, Some(t))?,
            TopicChoice::Auto => {
                if beacon_capture::ros::topics_of::<M>(cap)
                    .iter()
                    .any(|t| t == usual)
                {
                    Some(usual.to_string())
                } else {
                    pick_topic::<M>(cap, None)?
                }
            }
        })
    }
}

/// The sensor channels to read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SensorTopics {
    /// `nav_msgs/msg/Odometry` (speed and yaw rate).
    pub odometry: TopicChoice,
    /// `sensor_msgs/msg/Imu` (gyro z as the yaw rate when the odometry has none).
    pub imu: TopicChoice,
    /// `sensor_msgs/msg/NavSatFix` (position updates, for a map tied to WGS84).
    pub fix: TopicChoice,
}

/// Standard deviation assumed for an odometry speed whose covariance is 0 (not filled in by
/// the driver), m/s.
pub const UNKNOWN_SPEED_SIGMA: f64 = 0.1;
/// Standard deviation assumed for a yaw rate whose covariance is 0, rad/s.
pub const UNKNOWN_YAW_RATE_SIGMA: f64 = 0.01;

/// What became of the sensor messages of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SensorStats {
    /// The odometry topic read, if any.
    pub odometry_topic: Option<String>,
    /// The IMU topic read, if any.
    pub imu_topic: Option<String>,
    /// The GNSS topic read, if any.
    pub fix_topic: Option<String>,
    /// Odometry messages read.
    pub odometry_messages: usize,
    /// IMU messages read.
    pub imu_messages: usize,
    /// GNSS messages read.
    pub fix_messages: usize,
    /// Where the yaw rate came from: `odometry`, `imu` or none.
    pub yaw_rate_source: Option<&'static str>,
    /// Speeds applied by the filter.
    pub speed_used: usize,
    /// Yaw rates applied.
    pub yaw_rate_used: usize,
    /// Fixes applied as position updates.
    pub fixes_used: usize,
    /// Measurements that came before the first fix of the beacons (the filter has no state
    /// to update yet): fixes and speeds go to the GNSS start (`start_used`), yaw rates are
    /// dropped.
    pub before_first_fix: usize,
    /// Of those, the fixes and speeds the GNSS start took.
    pub start_used: usize,
    /// Measurements the filter's gate rejected (or out of time order).
    pub rejected: usize,
    /// Fixes left out: no fix status, unknown covariance, or a map without a geodetic origin.
    pub fixes_skipped: usize,
    /// Messages that say nothing usable (covariance element 0 of -1: quantity absent).
    pub absent: usize,
    /// What was assumed or left out, in words.
    pub notes: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Measurement {
    Speed { v: f64, sigma: f64 },
    YawRate { w: f64, sigma: f64 },
    Position { xy: [f64; 2], cov: [[f64; 2]; 2] },
}

/// A recording's odometry, IMU and GNSS, in stamp order, fed to the localizer between frames.
#[derive(Debug, Clone, Default)]
pub struct RecordedSensors {
    measurements: Vec<(u64, Measurement)>,
    next: usize,
    stats: SensorStats,
}

/// A standard deviation from a variance: `None` when the quantity is absent (negative
/// variance, as `-1` marks it), the assumed `fallback` when it is 0 (unknown).
fn sigma_of(variance: f64, fallback: f64) -> Option<f64> {
    if !variance.is_finite() || variance < 0.0 {
        None
    } else if variance == 0.0 {
        Some(fallback)
    } else {
        Some(variance.sqrt())
    }
}

impl RecordedSensors {
    /// Reads the chosen channels of `cap`; `geo` is the map's geodetic frame (fixes are used
    /// only with one).
    pub fn from_capture(
        cap: &McapCapture,
        topics: &SensorTopics,
        geo: Option<&EnuFrame>,
    ) -> Result<RecordedSensors> {
        let odom_topic = topics
            .odometry
            .resolve::<Odometry>(cap, DEFAULT_ODOMETRY_TOPIC)?;
        let imu_topic = topics.imu.resolve::<Imu>(cap, DEFAULT_IMU_TOPIC)?;
        let fix_topic = topics.fix.resolve::<NavSatFix>(cap, DEFAULT_FIX_TOPIC)?;
        let odometry = match &odom_topic {
            Some(t) => read_messages::<Odometry>(cap, t)?,
            None => Vec::new(),
        };
        let imu = match &imu_topic {
            Some(t) => read_messages::<Imu>(cap, t)?,
            None => Vec::new(),
        };
        let fixes = match &fix_topic {
            Some(t) => read_messages::<NavSatFix>(cap, t)?,
            None => Vec::new(),
        };
        let mut s = RecordedSensors::from_messages(&odometry, &imu, &fixes, geo);
        s.stats.odometry_topic = odom_topic;
        s.stats.imu_topic = imu_topic;
        s.stats.fix_topic = fix_topic;
        Ok(s)
    }

    /// The measurements of decoded messages (each list in stamp order, as
    /// [`read_messages`] gives them).
    pub fn from_messages(
        odometry: &[Timed<Odometry>],
        imu: &[Timed<Imu>],
        fixes: &[Timed<NavSatFix>],
        geo: Option<&EnuFrame>,
    ) -> RecordedSensors {
        let mut stats = SensorStats {
            odometry_messages: odometry.len(),
            imu_messages: imu.len(),
            fix_messages: fixes.len(),
            ..SensorStats::default()
        };
        let mut out = Vec::with_capacity(2 * odometry.len() + imu.len() + fixes.len());
        let mut zero_cov = false;
        let mut odometry_yaw = false;
        let mut zero_imu = false;
        for m in odometry {
            let tw = &m.msg.twist;
            let (speed, yaw) = (tw.covariance[0], tw.covariance[35]);
            zero_cov |= speed == 0.0 || yaw == 0.0;
            match sigma_of(speed, UNKNOWN_SPEED_SIGMA) {
                Some(sigma) => out.push((
                    m.t_ns,
                    Measurement::Speed {
                        v: tw.twist.linear.x,
                        sigma,
                    },
                )),
                None => stats.absent += 1,
            }
            if let Some(sigma) = sigma_of(yaw, UNKNOWN_YAW_RATE_SIGMA) {
                odometry_yaw = true;
                out.push((
                    m.t_ns,
                    Measurement::YawRate {
                        w: tw.twist.angular.z,
                        sigma,
                    },
                ));
            }
        }
        if zero_cov {
            stats.notes.push(format!(
                "odometry without a covariance: speed sigma {UNKNOWN_SPEED_SIGMA} m/s and yaw-rate \
                 sigma {UNKNOWN_YAW_RATE_SIGMA} rad/s assumed"
            ));
        }
        if odometry_yaw {
            stats.yaw_rate_source = Some("odometry");
            if !imu.is_empty() {
                stats
                    .notes
                    .push("IMU not used: the odometry gives the yaw rate".into());
            }
        } else if !imu.is_empty() {
            let mut any = false;
            for m in imu {
                let cov = &m.msg.angular_velocity_covariance;
                if cov[0].is_nan() || cov[0] < 0.0 {
                    stats.absent += 1;
                    continue;
                }
                any = true;
                zero_imu |= cov[8] == 0.0;
                let sigma =
                    sigma_of(cov[8], UNKNOWN_YAW_RATE_SIGMA).unwrap_or(UNKNOWN_YAW_RATE_SIGMA);
                out.push((
                    m.t_ns,
                    Measurement::YawRate {
                        w: m.msg.angular_velocity.z,
                        sigma,
                    },
                ));
            }
            if zero_imu {
                stats.notes.push(format!(
                    "IMU without an angular-velocity covariance: yaw-rate sigma \
                     {UNKNOWN_YAW_RATE_SIGMA} rad/s assumed"
                ));
            }
            if any {
                stats.yaw_rate_source = Some("imu");
            }
        }
        match geo {
            None if !fixes.is_empty() => {
                stats.fixes_skipped = fixes.len();
                stats.notes.push(
                    "GNSS fixes not used: the beacon map has no geodetic origin to place them"
                        .into(),
                );
            }
            None => {}
            Some(frame) => {
                for m in fixes {
                    let f = &m.msg;
                    let c = &f.position_covariance;
                    let usable = f.status.status >= NavSatStatus::STATUS_FIX
                        && f.position_covariance_type != NavSatFix::COVARIANCE_TYPE_UNKNOWN
                        && c[0] > 0.0
                        && c[4] > 0.0
                        && [f.latitude, f.longitude, f.altitude]
                            .iter()
                            .all(|v| v.is_finite());
                    if !usable {
                        stats.fixes_skipped += 1;
                        continue;
                    }
                    let enu = frame.to_enu(&Geodetic {
                        lat_deg: f.latitude,
                        lon_deg: f.longitude,
                        height_m: f.altitude,
                    });
                    out.push((
                        m.t_ns,
                        Measurement::Position {
                            xy: [enu.x, enu.y],
                            cov: [[c[0], c[1]], [c[3], c[4]]],
                        },
                    ));
                }
                if stats.fixes_skipped > 0 {
                    stats.notes.push(format!(
                        "{} GNSS fixes left out (no fix, or no covariance)",
                        stats.fixes_skipped
                    ));
                }
            }
        }
        out.sort_by_key(|m| m.0);
        RecordedSensors {
            measurements: out,
            next: 0,
            stats,
        }
    }

    /// Feeds every measurement stamped at or before `t_ns` not fed yet, in stamp order;
    /// Before the localizer's first fix from beacons, fixes and speeds go to its GNSS start
    /// and are counted apart.
    pub fn feed_until(&mut self, loc: &mut Localizer, t_ns: u64) {
        while let Some(&(t, m)) = self.measurements.get(self.next) {
            if t > t_ns {
                break;
            }
            self.next += 1;
            // Before the first beacon fix the localizer gives fixes and speeds to its GNSS
            // start and drops yaw rates.
            let start = !loc.has_beacon_fix();
            let applied = match m {
                Measurement::Speed { v, sigma } => loc.update_speed(t, v, sigma),
                Measurement::YawRate { w, sigma } => loc.update_yaw_rate(t, w, sigma),
                Measurement::Position { xy, cov } => loc.update_position(t, xy, cov),
            };
            let s = &mut self.stats;
            if start {
                s.before_first_fix += 1;
                s.start_used += usize::from(applied);
                continue;
            }
            *match m {
                Measurement::Speed { .. } => &mut s.speed_used,
                Measurement::YawRate { .. } => &mut s.yaw_rate_used,
                Measurement::Position { .. } => &mut s.fixes_used,
            } += usize::from(applied);
            s.rejected += usize::from(!applied);
        }
    }

    /// Names the topics the messages came from (for [`Self::from_messages`]).
    pub fn with_topics(
        mut self,
        odometry: Option<&str>,
        imu: Option<&str>,
        fix: Option<&str>,
    ) -> RecordedSensors {
        self.stats.odometry_topic = odometry.map(str::to_string);
        self.stats.imu_topic = imu.map(str::to_string);
        self.stats.fix_topic = fix.map(str::to_string);
        self
    }

    /// What became of the messages so far.
    pub fn stats(&self) -> &SensorStats {
        &self.stats
    }

    /// Whether there is anything to feed.
    pub fn is_empty(&self) -> bool {
        self.measurements.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timed<M>(t_ns: u64, msg: M) -> Timed<M> {
        Timed {
            t_ns,
            log_time_ns: t_ns + 1_000_000,
            msg,
        }
    }

    fn odometry(t_ns: u64, speed_var: f64, yaw_var: f64) -> Timed<Odometry> {
        let mut m = Odometry::default();
        m.header.stamp_ns = t_ns;
        m.twist.twist.linear.x = 10.0;
        m.twist.twist.angular.z = 0.01;
        m.twist.covariance[0] = speed_var;
        m.twist.covariance[35] = yaw_var;
        timed(t_ns, m)
    }

    fn imu(t_ns: u64, var: f64) -> Timed<Imu> {
        let mut m = Imu::default();
        m.angular_velocity.z = 0.02;
        m.angular_velocity_covariance = diagonal3([var; 3]);
        timed(t_ns, m)
    }

    #[test]
    fn covariances_say_what_is_absent_unknown_or_known() {
        // Speed absent (-1) in one message, unknown (0) in another; yaw rate known.
        let odo = [
            odometry(20, -1.0, 1e-4),
            odometry(40, 0.0, 1e-4),
            odometry(60, 0.0025, 1e-4),
        ];
        let s = RecordedSensors::from_messages(&odo, &[imu(10, 4e-6)], &[], None);
        assert_eq!(s.stats.absent, 1);
        assert_eq!(s.stats.yaw_rate_source, Some("odometry"));
        assert!(
            s.stats.notes.iter().any(|n| n.contains("0.1 m/s")),
            "{:?}",
            s.stats.notes
        );
        assert!(s.stats.notes.iter().any(|n| n.contains("IMU not used")));
        // Two speeds (the unknown one with the assumed sigma) and three yaw rates, by stamp.
        let speeds: Vec<(u64, f64)> = s
            .measurements
            .iter()
            .filter_map(|(t, m)| match m {
                Measurement::Speed { sigma, .. } => Some((*t, *sigma)),
                _ => None,
            })
            .collect();
        assert_eq!(speeds, [(40, UNKNOWN_SPEED_SIGMA), (60, 0.05)]);
        assert_eq!(s.measurements.len(), 5);
        assert!(s.measurements.windows(2).all(|w| w[0].0 <= w[1].0));

        // Without an odometry yaw rate, the gyro gives it; an IMU with no angular velocity
        // (-1) says nothing.
        let odo = [odometry(20, 0.0025, -1.0)];
        let s = RecordedSensors::from_messages(&odo, &[imu(10, 4e-6), imu(15, -1.0)], &[], None);
        assert_eq!(s.stats.yaw_rate_source, Some("imu"));
        assert_eq!(s.stats.absent, 1);
        assert_eq!(
            s.measurements,
            [
                (
                    10,
                    Measurement::YawRate {
                        w: 0.02,
                        sigma: 0.002
                    }
                ),
                (
                    20,
                    Measurement::Speed {
                        v: 10.0,
                        sigma: 0.05
                    }
                )
            ]
        );
    }

    #[test]
    fn fixes_need_a_map_tied_to_wgs84_a_fix_and_a_covariance() {
        let frame = EnuFrame::new(Geodetic {
            lat_deg: 50.0,
            lon_deg: 6.0,
            height_m: 200.0,
        });
        let g = frame.to_geodetic(&nalgebra::Vector3::new(30.0, -4.0, 0.0));
        let fix = |status: i8, cov_type: u8| {
            timed(
                5,
                NavSatFix {
                    status: NavSatStatus {
                        status,
                        service: NavSatStatus::SERVICE_GPS,
                    },
                    latitude: g.lat_deg,
                    longitude: g.lon_deg,
                    altitude: g.height_m,
                    position_covariance: diagonal3([1.0, 2.0, 4.0]),
                    position_covariance_type: cov_type,
                    ..NavSatFix::default()
                },
            )
        };
        let fixes = [
            fix(
                NavSatStatus::STATUS_FIX,
                NavSatFix::COVARIANCE_TYPE_DIAGONAL_KNOWN,
            ),
            fix(
                NavSatStatus::STATUS_NO_FIX,
                NavSatFix::COVARIANCE_TYPE_DIAGONAL_KNOWN,
            ),
            fix(NavSatStatus::STATUS_FIX, NavSatFix::COVARIANCE_TYPE_UNKNOWN),
        ];
        let s = RecordedSensors::from_messages(&[], &[], &fixes, Some(&frame));
        assert_eq!(s.stats.fixes_skipped, 2);
        let [(5, Measurement::Position { xy, cov })] = s.measurements[..] else {
            panic!("{:?}", s.measurements);
        };
        assert!(
            (xy[0] - 30.0).abs() < 1e-6 && (xy[1] + 4.0).abs() < 1e-6,
            "{xy:?}"
        );
        assert_eq!(cov, [[1.0, 0.0], [0.0, 2.0]]);
        let s = RecordedSensors::from_messages(&[], &[], &fixes, None);
        assert!(s.is_empty());
        assert_eq!(s.stats.fixes_skipped, 3);
        assert!(s.stats.notes[0].contains("no geodetic origin"));
    }
}
