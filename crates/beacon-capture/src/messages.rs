//! Plain data structs of the ROS 2 sensor messages irbeacon writes and reads, with their CDR
//! encoding: `nav_msgs/msg/Odometry`, `sensor_msgs/msg/Imu`, `sensor_msgs/msg/NavSatFix`,
//! `sensor_msgs/msg/CameraInfo`, `geometry_msgs/msg/PoseWithCovarianceStamped` and
//! `std_msgs/msg/String`, and the parts they are made of.
//!
//! The structs mirror the ROS definitions field for field (names, order, units: metres,
//! radians, seconds, row-major covariances), except that a `builtin_interfaces/Time` is a `u64`
//! of nanoseconds since the epoch, as everywhere in irbeacon.

use crate::cdr::{CdrError, CdrReader, CdrWriter, RosMessage};
use crate::schemas;
use crate::schemas::MsgDef;

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Header {
    /// `stamp`, ns since the epoch (the measurement time).
    pub stamp_ns: u64,
    /// `frame_id`: the coordinate frame the data is in.
    pub frame_id: String,
}

impl Header {
    /// A header at `stamp_ns` in frame `frame_id`.
    pub fn new(stamp_ns: u64, frame_id: &str) -> Self {
        Header {
            stamp_ns,
            frame_id: frame_id.to_string(),
        }
    }
}

impl RosMessage for Header {
    const DEF: &'static MsgDef = &schemas::HEADER;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.time_ns("header.stamp", self.stamp_ns)?;
        w.string("header.frame_id", &self.frame_id)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Header {
            stamp_ns: r.time_ns("header.stamp")?,
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StringMsg {
    /// `data`.
    pub data: String,
}

impl RosMessage for StringMsg {
    const DEF: &'static MsgDef = &schemas::STRING;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.string("data", &self.data)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(StringMsg {
            data: r.string("data")?,
        })
    }
}

/// `geometry_msgs/msg/Vector3`; also the layout of `geometry_msgs/msg/Point` (see [`Point`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    /// `(x, y, z)`.
    pub fn new(x: f64, y: f64, z: f64) -> Self {
        Vector3 { x, y, z }
    }
}

fn write_xyz(w: &mut CdrWriter<'_>, v: &Vector3) {
    w.f64(v.x);
    w.f64(v.y);
    w.f64(v.z);
}

fn read_xyz(r: &mut CdrReader<'_>, field: &'static str) -> Result<Vector3, CdrError> {
    Ok(Vector3 {
        x: r.f64(field)?,
        y: r.f64(field)?,
        z: r.f64(field)?,
    })
}

impl RosMessage for Vector3 {
    const DEF: &'static MsgDef = &schemas::VECTOR3;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_xyz(w, self);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        read_xyz(r, "vector")
    }
}

/// `geometry_msgs/msg/Point`: a position (same fields as [`Vector3`], another ROS type).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point(pub Vector3);

impl RosMessage for Point {
    const DEF: &'static MsgDef = &schemas::POINT;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_xyz(w, &self.0);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        read_xyz(r, "position").map(Point)
    }
}

/// `geometry_msgs/msg/Quaternion` (x, y, z, w; the default is the identity).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::IDENTITY
    }
}

impl Quaternion {
    /// No rotation.
    pub const IDENTITY: Quaternion = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };

    /// A rotation by `yaw` radians about z (counter-clockwise seen from above).
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (0.5 * yaw).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The rotation about z (yaw, radians in (-pi, pi]) of this orientation, as a z-y-x
    /// (yaw-pitch-roll) decomposition gives it.
    pub fn yaw(&self) -> f64 {
        let Quaternion { x, y, z, w } = *self;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

impl RosMessage for Quaternion {
    const DEF: &'static MsgDef = &schemas::QUATERNION;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.f64(self.x);
        w.f64(self.y);
        w.f64(self.z);
        w.f64(self.w);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Quaternion {
            x: r.f64("orientation.x")?,
            y: r.f64("orientation.y")?,
            z: r.f64("orientation.z")?,
            w: r.f64("orientation.w")?,
        })
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// `position` (a `geometry_msgs/Point`).
    pub position: Vector3,
    /// `orientation`.
    pub orientation: Quaternion,
}

impl RosMessage for Pose {
    const DEF: &'static MsgDef = &schemas::POSE;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_xyz(w, &self.position);
        self.orientation.write_cdr(w)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Pose {
            position: read_xyz(r, "pose.position")?,
            orientation: r.message()?,
        })
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCovariance {
    /// `pose`.
    pub pose: Pose,
    /// `covariance`: row-major 6x6 of (x, y, z, rotation about x, y, z).
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        PoseWithCovariance {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

impl RosMessage for PoseWithCovariance {
    const DEF: &'static MsgDef = &schemas::POSE_WITH_COVARIANCE;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.pose.write_cdr(w)?;
        w.f64_array(&self.covariance);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(PoseWithCovariance {
            pose: r.message()?,
            covariance: r.f64_array("pose.covariance")?,
        })
    }
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// `linear` velocity (m/s).
    pub linear: Vector3,
    /// `angular` velocity (rad/s).
    pub angular: Vector3,
}

impl RosMessage for Twist {
    const DEF: &'static MsgDef = &schemas::TWIST;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_xyz(w, &self.linear);
        write_xyz(w, &self.angular);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Twist {
            linear: read_xyz(r, "twist.linear")?,
            angular: read_xyz(r, "twist.angular")?,
        })
    }
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistWithCovariance {
    /// `twist`.
    pub twist: Twist,
    /// `covariance`: row-major 6x6 of (vx, vy, vz, wx, wy, wz).
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        TwistWithCovariance {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

impl RosMessage for TwistWithCovariance {
    const DEF: &'static MsgDef = &schemas::TWIST_WITH_COVARIANCE;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.twist.write_cdr(w)?;
        w.f64_array(&self.covariance);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(TwistWithCovariance {
            twist: r.message()?,
            covariance: r.f64_array("twist.covariance")?,
        })
    }
}

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Odometry {
    /// `header`.
    pub header: Header,
    /// `child_frame_id`: the frame of the twist (the vehicle body).
    pub child_frame_id: String,
    /// `pose`.
    pub pose: PoseWithCovariance,
    /// `twist`.
    pub twist: TwistWithCovariance,
}

impl RosMessage for Odometry {
    const DEF: &'static MsgDef = &schemas::ODOMETRY;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.header.write_cdr(w)?;
        w.string("child_frame_id", &self.child_frame_id)?;
        self.pose.write_cdr(w)?;
        self.twist.write_cdr(w)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Odometry {
            header: r.message()?,
            child_frame_id: r.string("child_frame_id")?,
            pose: r.message()?,
            twist: r.message()?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.header.stamp_ns)
    }
}

/// `sensor_msgs/msg/Imu`. A covariance whose element 0 is -1 says the quantity is absent.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Imu {
    /// `header`.
    pub header: Header,
    /// `orientation`.
    pub orientation: Quaternion,
    /// `orientation_covariance` (row-major 3x3, about x, y, z).
    pub orientation_covariance: [f64; 9],
    /// `angular_velocity` (rad/s).
    pub angular_velocity: Vector3,
    /// `angular_velocity_covariance`.
    pub angular_velocity_covariance: [f64; 9],
    /// `linear_acceleration` (m/s^2).
    pub linear_acceleration: Vector3,
    /// `linear_acceleration_covariance`.
    pub linear_acceleration_covariance: [f64; 9],
}

impl RosMessage for Imu {
    const DEF: &'static MsgDef = &schemas::IMU;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.header.write_cdr(w)?;
        self.orientation.write_cdr(w)?;
        w.f64_array(&self.orientation_covariance);
        write_xyz(w, &self.angular_velocity);
        w.f64_array(&self.angular_velocity_covariance);
        write_xyz(w, &self.linear_acceleration);
        w.f64_array(&self.linear_acceleration_covariance);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Imu {
            header: r.message()?,
            orientation: r.message()?,
            orientation_covariance: r.f64_array("orientation_covariance")?,
            angular_velocity: read_xyz(r, "angular_velocity")?,
            angular_velocity_covariance: r.f64_array("angular_velocity_covariance")?,
            linear_acceleration: read_xyz(r, "linear_acceleration")?,
            linear_acceleration_covariance: r.f64_array("linear_acceleration_covariance")?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.header.stamp_ns)
    }
}

/// `sensor_msgs/msg/NavSatStatus`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NavSatStatus {
    /// `status`: one of the `STATUS_*` constants.
    pub status: i8,
    /// `service`: a bit set of the `SERVICE_*` constants.
    pub service: u16,
}

impl NavSatStatus {
    /// Unable to fix position.
    pub const STATUS_NO_FIX: i8 = -1;
    /// Unaugmented fix.
    pub const STATUS_FIX: i8 = 0;
    /// With satellite-based augmentation.
    pub const STATUS_SBAS_FIX: i8 = 1;
    /// With ground-based augmentation (RTK and the like).
    pub const STATUS_GBAS_FIX: i8 = 2;
    /// GPS.
    pub const SERVICE_GPS: u16 = 1;
    /// GLONASS.
    pub const SERVICE_GLONASS: u16 = 2;
    /// COMPASS (BeiDou).
    pub const SERVICE_COMPASS: u16 = 4;
    /// Galileo.
    pub const SERVICE_GALILEO: u16 = 8;
}

impl RosMessage for NavSatStatus {
    const DEF: &'static MsgDef = &schemas::NAV_SAT_STATUS;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.i8(self.status);
        w.u16(self.service);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(NavSatStatus {
            status: r.i8("status.status")?,
            service: r.u16("status.service")?,
        })
    }
}

/// `sensor_msgs/msg/NavSatFix` (WGS 84 degrees, altitude in metres above the ellipsoid).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NavSatFix {
    /// `header`.
    pub header: Header,
    /// `status`.
    pub status: NavSatStatus,
    /// `latitude`, degrees (north positive).
    pub latitude: f64,
    /// `longitude`, degrees (east positive).
    pub longitude: f64,
    /// `altitude`, metres.
    pub altitude: f64,
    /// `position_covariance`: east-north-up, m^2, row-major.
    pub position_covariance: [f64; 9],
    /// `position_covariance_type`: one of the `COVARIANCE_TYPE_*` constants.
    pub position_covariance_type: u8,
}

impl NavSatFix {
    /// Nothing known about the covariance.
    pub const COVARIANCE_TYPE_UNKNOWN: u8 = 0;
    /// Approximated.
    pub const COVARIANCE_TYPE_APPROXIMATED: u8 = 1;
    /// Only the diagonal is known.
    pub const COVARIANCE_TYPE_DIAGONAL_KNOWN: u8 = 2;
    /// Fully known.
    pub const COVARIANCE_TYPE_KNOWN: u8 = 3;
}

impl RosMessage for NavSatFix {
    const DEF: &'static MsgDef = &schemas::NAV_SAT_FIX;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.header.write_cdr(w)?;
        self.status.write_cdr(w)?;
        w.f64(self.latitude);
        w.f64(self.longitude);
        w.f64(self.altitude);
        w.f64_array(&self.position_covariance);
        w.u8(self.position_covariance_type);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(NavSatFix {
            header: r.message()?,
            status: r.message()?,
            latitude: r.f64("latitude")?,
            longitude: r.f64("longitude")?,
            altitude: r.f64("altitude")?,
            position_covariance: r.f64_array("position_covariance")?,
            position_covariance_type: r.u8("position_covariance_type")?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.header.stamp_ns)
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    /// `x_offset`: leftmost pixel.
    pub x_offset: u32,
    /// `y_offset`: topmost pixel.
    pub y_offset: u32,
    /// `height`.
    pub height: u32,
    /// `width`.
    pub width: u32,
    /// `do_rectify`.
    pub do_rectify: bool,
}

impl RosMessage for RegionOfInterest {
    const DEF: &'static MsgDef = &schemas::REGION_OF_INTEREST;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.u32(self.x_offset);
        w.u32(self.y_offset);
        w.u32(self.height);
        w.u32(self.width);
        w.bool(self.do_rectify);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(RegionOfInterest {
            x_offset: r.u32("roi.x_offset")?,
            y_offset: r.u32("roi.y_offset")?,
            height: r.u32("roi.height")?,
            width: r.u32("roi.width")?,
            do_rectify: r.bool("roi.do_rectify")?,
        })
    }
}

/// `sensor_msgs/msg/CameraInfo`: the calibration of the images in the same `frame_id`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraInfo {
    /// `header`.
    pub header: Header,
    /// `height` of the calibrated image.
    pub height: u32,
    /// `width` of the calibrated image.
    pub width: u32,
    /// `distortion_model`: `plumb_bob` (k1, k2, t1, t2, k3), `rational_polynomial`, `equidistant`.
    pub distortion_model: String,
    /// `d`: distortion coefficients of the model.
    pub d: Vec<f64>,
    /// `k`: intrinsic matrix (fx 0 cx; 0 fy cy; 0 0 1), row-major.
    pub k: [f64; 9],
    /// `r`: rectification rotation, row-major.
    pub r: [f64; 9],
    /// `p`: 3x4 projection matrix, row-major.
    pub p: [f64; 12],
    /// `binning_x` (0 or 1: none).
    pub binning_x: u32,
    /// `binning_y`.
    pub binning_y: u32,
    /// `roi`.
    pub roi: RegionOfInterest,
}

impl RosMessage for CameraInfo {
    const DEF: &'static MsgDef = &schemas::CAMERA_INFO;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.header.write_cdr(w)?;
        w.u32(self.height);
        w.u32(self.width);
        w.string("distortion_model", &self.distortion_model)?;
        w.f64_seq("d", &self.d)?;
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        self.roi.write_cdr(w)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(CameraInfo {
            header: r.message()?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: r.message()?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.header.stamp_ns)
    }
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`: what ROS localization and fusion nodes
/// (robot_localization, AMCL) exchange.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseWithCovarianceStamped {
    /// `header`.
    pub header: Header,
    /// `pose`.
    pub pose: PoseWithCovariance,
}

impl RosMessage for PoseWithCovarianceStamped {
    const DEF: &'static MsgDef = &schemas::POSE_WITH_COVARIANCE_STAMPED;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        self.header.write_cdr(w)?;
        self.pose.write_cdr(w)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(PoseWithCovarianceStamped {
            header: r.message()?,
            pose: r.message()?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        Some(self.header.stamp_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::{decode_message, encode_message};

    fn roundtrip<M: RosMessage + PartialEq + std::fmt::Debug>(m: &M) -> Vec<u8> {
        let mut bytes = Vec::new();
        encode_message(m, &mut bytes).unwrap();
        assert_eq!(&decode_message::<M>(&bytes).unwrap(), m);
        // Every cut of the message is an error, never a panic or a silent default.
        for n in 0..bytes.len() {
            assert!(
                decode_message::<M>(&bytes[..n]).is_err(),
                "{}: prefix of {n} bytes decoded",
                M::DEF.name
            );
        }
        bytes
    }

    fn odometry() -> Odometry {
        let mut cov = [0.0; 36];
        for (i, c) in cov.iter_mut().enumerate() {
            *c = i as f64 * 0.5;
        }
        Odometry {
            header: Header::new(1_700_000_000_010_000_000, "odom"),
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Vector3::new(12.5, -3.25, 0.125),
                    orientation: Quaternion::from_yaw(0.3),
                },
                covariance: cov,
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: Vector3::new(8.0, 0.1, 0.0),
                    angular: Vector3::new(0.0, 0.0, 0.02),
                },
                covariance: cov,
            },
        }
    }

    #[test]
    fn odometry_roundtrips_and_has_the_ros_layout() {
        let bytes = roundtrip(&odometry());
        // header: 8 (time) + 4 + 5 ("odom\0") = 17 -> child_frame_id at 20: 4 + 10 = 34, pad to
        // 40, then 7 + 36 doubles of pose and 6 + 36 of twist.
        assert_eq!(bytes.len(), 4 + 40 + (7 + 36 + 6 + 36) * 8);
        assert_eq!(&bytes[4 + 20..4 + 24], &10u32.to_le_bytes());
        assert_eq!(&bytes[4 + 40..4 + 48], &12.5f64.to_le_bytes());
    }

    #[test]
    fn imu_roundtrips() {
        let imu = Imu {
            header: Header::new(42_000_000_005, "imu_link"),
            orientation: Quaternion::from_yaw(-1.0),
            orientation_covariance: [0.01, 0., 0., 0., 0.01, 0., 0., 0., 0.02],
            angular_velocity: Vector3::new(0.001, -0.002, 0.05),
            angular_velocity_covariance: [-1.0, 0., 0., 0., 0., 0., 0., 0., 0.],
            linear_acceleration: Vector3::new(0.3, 0.0, 9.81),
            linear_acceleration_covariance: [0.1; 9],
        };
        let bytes = roundtrip(&imu);
        assert_eq!(imu.stamp_ns(), Some(42_000_000_005));
        assert_eq!(bytes.len(), 4 + 24 + (4 + 9 + 3 + 9 + 3 + 9) * 8);
    }

    #[test]
    fn navsatfix_roundtrips() {
        let fix = NavSatFix {
            header: Header::new(5, "gps"),
            status: NavSatStatus {
                status: NavSatStatus::STATUS_GBAS_FIX,
                service: NavSatStatus::SERVICE_GPS | NavSatStatus::SERVICE_GALILEO,
            },
            latitude: 50.7753,
            longitude: 6.0839,
            altitude: 201.5,
            position_covariance: [0.04, 0., 0., 0., 0.04, 0., 0., 0., 0.25],
            position_covariance_type: NavSatFix::COVARIANCE_TYPE_DIAGONAL_KNOWN,
        };
        let bytes = roundtrip(&fix);
        // header ends at 16 ("gps"); status: int8 at 16, uint16 at 18; latitude at 24.
        assert_eq!(bytes[4 + 16], 2);
        assert_eq!(&bytes[4 + 18..4 + 20], &9u16.to_le_bytes());
        assert_eq!(&bytes[4 + 24..4 + 32], &50.7753f64.to_le_bytes());
    }

    #[test]
    fn camera_info_roundtrips() {
        let info = CameraInfo {
            header: Header::new(1, "camera"),
            height: 1200,
            width: 1600,
            distortion_model: "plumb_bob".into(),
            d: vec![-0.1, 0.01, 0.0, 0.0, 0.0],
            k: [2000.0, 0.0, 800.0, 0.0, 2000.0, 600.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                2000.0, 0.0, 800.0, 0.0, 0.0, 2000.0, 600.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            binning_x: 1,
            binning_y: 1,
            roi: RegionOfInterest {
                x_offset: 0,
                y_offset: 0,
                height: 0,
                width: 0,
                do_rectify: true,
            },
        };
        roundtrip(&info);
    }

    #[test]
    fn string_and_pose_stamped_roundtrip() {
        roundtrip(&StringMsg {
            data: "{\"frame\":3}".into(),
        });
        roundtrip(&PoseWithCovarianceStamped {
            header: Header::new(9, "map"),
            pose: odometry().pose,
        });
    }

    #[test]
    fn quaternion_yaw_inverts_from_yaw() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            assert!((Quaternion::from_yaw(yaw).yaw() - yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn a_stamp_past_2038_is_an_encode_error_naming_the_field() {
        let fix = NavSatFix {
            header: Header::new(3_000_000_000 * 1_000_000_000, "gps"),
            ..NavSatFix::default()
        };
        let e = encode_message(&fix, &mut Vec::new()).unwrap_err();
        assert_eq!(
            (e.msg_type, e.field),
            ("sensor_msgs/msg/NavSatFix", "header.stamp")
        );
    }
}
