//! The ROS 2 message definitions irbeacon writes and reads, as [`MsgDef`]s: every channel of
//! every file irbeacon writes is a ROS 2 (`ros2msg` schema, `cdr` message) channel, so that
//! `ros2 bag`, rosbags and Foxglove all open them.
//!
//! The standard types follow ROS 2's `common_interfaces` (Humble and later: the field layout is
//! the same in every release since), the `foxglove_msgs` types the Foxglove SDK's ROS 2 schemas
//! (the version of the `foxglove` crate this crate builds with), which Foxglove's panels
//! recognise by these names. Types referenced inside a text are written fully qualified
//! (`geometry_msgs/Point`), which every `.msg` parser resolves.

/// A ROS 2 message type: its name, its `.msg` text and the types that text refers to.
#[derive(Debug, PartialEq, Eq)]
pub struct MsgDef {
    /// The full type name, e.g. `sensor_msgs/msg/Imu` (the MCAP schema name).
    pub name: &'static str,
    /// The `.msg` text of this type alone (field lines, constants, comments).
    pub text: &'static str,
    /// The message types the fields name directly (not builtin primitives).
    pub deps: &'static [&'static MsgDef],
}

impl MsgDef {
    /// The name as `.msg` texts and `MSG:` lines write it: `sensor_msgs/Imu`.
    pub fn short_name(&self) -> String {
        self.name.replacen("/msg/", "/", 1)
    }

    /// The schema data of an MCAP `ros2msg` schema: this type's text, then every type it
    /// depends on (transitively, each once, depth first) after a line of 80 `=` and a
    /// `MSG: package/Type` line, the form `ros2 bag record` writes.
    pub fn definition(&self) -> String {
        let mut seen: Vec<&'static str> = vec![self.name];
        let mut order: Vec<&MsgDef> = Vec::new();
        fn visit(d: &'static MsgDef, seen: &mut Vec<&'static str>, order: &mut Vec<&MsgDef>) {
            for dep in d.deps {
                if !seen.contains(&dep.name) {
                    seen.push(dep.name);
                    order.push(dep);
                    visit(dep, seen, order);
                }
            }
        }
        for dep in self.deps {
            if !seen.contains(&dep.name) {
                seen.push(dep.name);
                order.push(dep);
                visit(dep, &mut seen, &mut order);
            }
        }
        let mut out = String::from(self.text);
        for d in order {
            if !out.ends_with('\n') {
                out.push('\n');
            }
            out.push('\n');
            out.push_str(&"=".repeat(80));
            out.push_str("\nMSG: ");
            out.push_str(&d.short_name());
            out.push('\n');
            out.push_str(d.text);
        }
        out
    }
}

/// `sensor_msgs/msg/Image` with `std_msgs/Header` and `builtin_interfaces/Time` appended.
pub const IMAGE_MSG_DEF: &str = "\
# This message contains an uncompressed image
# (0, 0) is at top-left corner of image

std_msgs/Header header # Header timestamp should be acquisition time of image
uint32 height                # image height, that is, number of rows
uint32 width                 # image width, that is, number of columns
string encoding       # Encoding of pixels -- channel meaning, ordering, size
uint8 is_bigendian    # is this data bigendian?
uint32 step           # Full row length in bytes
uint8[] data          # actual matrix data, size is (step * rows)

================================================================================
MSG: std_msgs/Header
# Standard metadata for higher-level stamped data types.
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

macro_rules! def {
    ($(#[$m:meta])* $id:ident, $name:literal, [$($dep:ident),*], $text:expr) => {
        $(#[$m])*
        pub static $id: MsgDef = MsgDef { name: $name, text: $text, deps: &[$(&$dep),*] };
    };
}

def!(
    /// `builtin_interfaces/msg/Time`.
    TIME, "builtin_interfaces/msg/Time", [], "int32 sec\nuint32 nanosec\n"
);
def!(
    /// `std_msgs/msg/Header`.
    HEADER, "std_msgs/msg/Header", [TIME],
    "# Standard metadata for higher-level stamped data types.\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
);
def!(
    /// `std_msgs/msg/String`: the ground truth's JSON documents travel in it.
    STRING, "std_msgs/msg/String", [], "string data\n"
);
def!(
    /// `sensor_msgs/msg/Image`: [`IMAGE_MSG_DEF`] is its full definition.
    IMAGE, "sensor_msgs/msg/Image", [HEADER],
    "# This message contains an uncompressed image
# (0, 0) is at top-left corner of image

std_msgs/Header header # Header timestamp should be acquisition time of image
uint32 height                # image height, that is, number of rows
uint32 width                 # image width, that is, number of columns
string encoding       # Encoding of pixels -- channel meaning, ordering, size
uint8 is_bigendian    # is this data bigendian?
uint32 step           # Full row length in bytes
uint8[] data          # actual matrix data, size is (step * rows)
"
);
def!(
    /// `geometry_msgs/msg/Point`.
    POINT, "geometry_msgs/msg/Point", [], "float64 x\nfloat64 y\nfloat64 z\n"
);
def!(
    /// `geometry_msgs/msg/Vector3`.
    VECTOR3, "geometry_msgs/msg/Vector3", [], "float64 x\nfloat64 y\nfloat64 z\n"
);
def!(
    /// `geometry_msgs/msg/Quaternion` (ROS 2 gives it the identity as default).
    QUATERNION, "geometry_msgs/msg/Quaternion", [],
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
);
def!(
    /// `geometry_msgs/msg/Pose`.
    POSE, "geometry_msgs/msg/Pose", [POINT, QUATERNION],
    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
);
def!(
    /// `geometry_msgs/msg/PoseWithCovariance`.
    POSE_WITH_COVARIANCE, "geometry_msgs/msg/PoseWithCovariance", [POSE],
    "geometry_msgs/Pose pose\n\n# Row-major 6x6 covariance of (x, y, z, rotation about X, about Y, about Z)\nfloat64[36] covariance\n"
);
def!(
    /// `geometry_msgs/msg/PoseWithCovarianceStamped`.
    POSE_WITH_COVARIANCE_STAMPED, "geometry_msgs/msg/PoseWithCovarianceStamped",
    [HEADER, POSE_WITH_COVARIANCE],
    "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n"
);
def!(
    /// `geometry_msgs/msg/Twist`.
    TWIST, "geometry_msgs/msg/Twist", [VECTOR3],
    "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
);
def!(
    /// `geometry_msgs/msg/TwistWithCovariance`.
    TWIST_WITH_COVARIANCE, "geometry_msgs/msg/TwistWithCovariance", [TWIST],
    "geometry_msgs/Twist twist\n\n# Row-major 6x6 covariance of (x, y, z, rotation about X, about Y, about Z)\nfloat64[36] covariance\n"
);
def!(
    /// `nav_msgs/msg/Odometry`.
    ODOMETRY, "nav_msgs/msg/Odometry", [HEADER, POSE_WITH_COVARIANCE, TWIST_WITH_COVARIANCE],
    "# An estimate of a position and velocity in free space.
# The pose is in the frame of header.frame_id, the twist in the frame of child_frame_id.
std_msgs/Header header
string child_frame_id
geometry_msgs/PoseWithCovariance pose
geometry_msgs/TwistWithCovariance twist
"
);
def!(
    /// `sensor_msgs/msg/Imu`.
    IMU, "sensor_msgs/msg/Imu", [HEADER, QUATERNION, VECTOR3],
    "# Orientation, angular velocity (rad/s) and linear acceleration (m/s^2) of an IMU.
# A covariance whose element 0 is -1 means that quantity is not provided.
std_msgs/Header header
geometry_msgs/Quaternion orientation
float64[9] orientation_covariance
geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance
geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance
"
);
def!(
    /// `sensor_msgs/msg/NavSatStatus`.
    NAV_SAT_STATUS, "sensor_msgs/msg/NavSatStatus", [],
    "# Navigation satellite fix status for any Global Navigation Satellite System.
int8 STATUS_NO_FIX =  -1        # unable to fix position
int8 STATUS_FIX =      0        # unaugmented fix
int8 STATUS_SBAS_FIX = 1        # with satellite-based augmentation
int8 STATUS_GBAS_FIX = 2        # with ground-based augmentation
int8 status

uint16 SERVICE_GPS =     1
uint16 SERVICE_GLONASS = 2
uint16 SERVICE_COMPASS = 4      # includes BeiDou.
uint16 SERVICE_GALILEO = 8
uint16 service
"
);
def!(
    /// `sensor_msgs/msg/NavSatFix`.
    NAV_SAT_FIX, "sensor_msgs/msg/NavSatFix", [HEADER, NAV_SAT_STATUS],
    "# Navigation Satellite fix for any Global Navigation Satellite System (WGS 84).
std_msgs/Header header
sensor_msgs/NavSatStatus status
float64 latitude
float64 longitude
float64 altitude

# East-north-up covariance of the position (m^2), row-major
float64[9] position_covariance

uint8 COVARIANCE_TYPE_UNKNOWN = 0
uint8 COVARIANCE_TYPE_APPROXIMATED = 1
uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2
uint8 COVARIANCE_TYPE_KNOWN = 3
uint8 position_covariance_type
"
);
def!(
    /// `sensor_msgs/msg/RegionOfInterest`.
    REGION_OF_INTEREST, "sensor_msgs/msg/RegionOfInterest", [],
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
);
def!(
    /// `sensor_msgs/msg/CameraInfo`.
    CAMERA_INFO, "sensor_msgs/msg/CameraInfo", [HEADER, REGION_OF_INTEREST],
    "# Meta information for a camera: calibration (intrinsics K, distortion D, rectification R,
# projection P) for the images of the same header.frame_id.
std_msgs/Header header
uint32 height
uint32 width
string distortion_model
float64[] d
float64[9] k
float64[9] r
float64[12] p
uint32 binning_x
uint32 binning_y
sensor_msgs/RegionOfInterest roi
"
);
def!(
    /// `foxglove_msgs/msg/Point2`.
    FOXGLOVE_POINT2, "foxglove_msgs/msg/Point2", [], "float64 x\nfloat64 y\n"
);
def!(
    /// `foxglove_msgs/msg/Color` (RGBA, each 0 to 1).
    FOXGLOVE_COLOR, "foxglove_msgs/msg/Color", [], "float64 r\nfloat64 g\nfloat64 b\nfloat64 a\n"
);
def!(
    /// `foxglove_msgs/msg/KeyValuePair`.
    FOXGLOVE_KEY_VALUE_PAIR, "foxglove_msgs/msg/KeyValuePair", [], "string key\nstring value\n"
);
def!(
    /// `foxglove_msgs/msg/CircleAnnotation`.
    FOXGLOVE_CIRCLE_ANNOTATION, "foxglove_msgs/msg/CircleAnnotation",
    [TIME, FOXGLOVE_POINT2, FOXGLOVE_COLOR, FOXGLOVE_KEY_VALUE_PAIR],
    "builtin_interfaces/Time timestamp
foxglove_msgs/Point2 position
float64 diameter
float64 thickness
foxglove_msgs/Color fill_color
foxglove_msgs/Color outline_color
foxglove_msgs/KeyValuePair[] metadata
"
);
def!(
    /// `foxglove_msgs/msg/PointsAnnotation`.
    FOXGLOVE_POINTS_ANNOTATION, "foxglove_msgs/msg/PointsAnnotation",
    [TIME, FOXGLOVE_POINT2, FOXGLOVE_COLOR, FOXGLOVE_KEY_VALUE_PAIR],
    "builtin_interfaces/Time timestamp
uint8 UNKNOWN=0
uint8 POINTS=1
uint8 LINE_LOOP=2
uint8 LINE_STRIP=3
uint8 LINE_LIST=4
uint8 type
foxglove_msgs/Point2[] points
foxglove_msgs/Color outline_color
foxglove_msgs/Color[] outline_colors
foxglove_msgs/Color fill_color
float64 thickness
foxglove_msgs/KeyValuePair[] metadata
"
);
def!(
    /// `foxglove_msgs/msg/TextAnnotation`.
    FOXGLOVE_TEXT_ANNOTATION, "foxglove_msgs/msg/TextAnnotation",
    [TIME, FOXGLOVE_POINT2, FOXGLOVE_COLOR, FOXGLOVE_KEY_VALUE_PAIR],
    "builtin_interfaces/Time timestamp
foxglove_msgs/Point2 position
string text
float64 font_size
foxglove_msgs/Color text_color
foxglove_msgs/Color background_color
foxglove_msgs/KeyValuePair[] metadata
"
);
def!(
    /// `foxglove_msgs/msg/ImageAnnotations`: overlays the Image panel draws on the image whose
    /// `header.stamp` equals the annotations' timestamps.
    FOXGLOVE_IMAGE_ANNOTATIONS, "foxglove_msgs/msg/ImageAnnotations",
    [TIME, FOXGLOVE_CIRCLE_ANNOTATION, FOXGLOVE_POINTS_ANNOTATION, FOXGLOVE_TEXT_ANNOTATION, FOXGLOVE_KEY_VALUE_PAIR],
    "# Array of annotations for a 2D image
builtin_interfaces/Time timestamp
foxglove_msgs/CircleAnnotation[] circles
foxglove_msgs/PointsAnnotation[] points
foxglove_msgs/TextAnnotation[] texts
foxglove_msgs/KeyValuePair[] metadata
"
);
def!(
    /// `foxglove_msgs/msg/PoseInFrame`.
    FOXGLOVE_POSE_IN_FRAME, "foxglove_msgs/msg/PoseInFrame", [TIME, POSE],
    "# A timestamped pose for an object or reference frame in 3D space
builtin_interfaces/Time timestamp
string frame_id
geometry_msgs/Pose pose
"
);
def!(
    /// `foxglove_msgs/msg/PosesInFrame`.
    FOXGLOVE_POSES_IN_FRAME, "foxglove_msgs/msg/PosesInFrame", [TIME, POSE],
    "# An array of timestamped poses for an object or reference frame in 3D space
builtin_interfaces/Time timestamp
string frame_id
geometry_msgs/Pose[] poses
"
);
def!(
    /// `foxglove_msgs/msg/LocationFix`.
    FOXGLOVE_LOCATION_FIX, "foxglove_msgs/msg/LocationFix",
    [TIME, VECTOR3, FOXGLOVE_COLOR, FOXGLOVE_KEY_VALUE_PAIR],
    "# A navigation satellite fix for any Global Navigation Satellite System
builtin_interfaces/Time timestamp
string frame_id
float64 latitude
float64 longitude
float64 altitude

# East-north-up covariance of the position (m^2), row-major
float64[9] position_covariance
uint8 UNKNOWN=0
uint8 APPROXIMATED=1
uint8 DIAGONAL_KNOWN=2
uint8 KNOWN=3
uint8 position_covariance_type

# Heading in radians clockwise from north (NaN: not set)
float64 heading
geometry_msgs/Vector3 velocity
foxglove_msgs/Color color
foxglove_msgs/KeyValuePair[] metadata
"
);

/// Every top-level message type irbeacon writes or reads (for schema checks).
pub static ALL: &[&MsgDef] = &[
    &IMAGE,
    &STRING,
    &ODOMETRY,
    &IMU,
    &NAV_SAT_FIX,
    &CAMERA_INFO,
    &POSE_WITH_COVARIANCE_STAMPED,
    &FOXGLOVE_IMAGE_ANNOTATIONS,
    &FOXGLOVE_POSE_IN_FRAME,
    &FOXGLOVE_POSES_IN_FRAME,
    &FOXGLOVE_LOCATION_FIX,
];

#[cfg(test)]
mod tests {
    use super::*;

    static LEAF: MsgDef = MsgDef {
        name: "pkg/msg/Leaf",
        text: "int32 a\n",
        deps: &[],
    };
    static MID: MsgDef = MsgDef {
        name: "pkg/msg/Mid",
        text: "pkg/Leaf l\n",
        deps: &[&LEAF],
    };
    static TOP: MsgDef = MsgDef {
        name: "pkg/msg/Top",
        text: "pkg/Mid m\npkg/Leaf l",
        deps: &[&MID, &LEAF],
    };

    #[test]
    fn definition_lists_each_dependency_once_depth_first() {
        let sep = "=".repeat(80);
        assert_eq!(
            TOP.definition(),
            format!(
                "pkg/Mid m\npkg/Leaf l\n\n{sep}\nMSG: pkg/Mid\npkg/Leaf l\n\n{sep}\nMSG: pkg/Leaf\nint32 a\n"
            )
        );
        assert_eq!(LEAF.definition(), "int32 a\n");
    }

    #[test]
    fn image_definition_has_its_dependencies() {
        let parts: Vec<&str> = IMAGE_MSG_DEF.split(&"=".repeat(80)).collect();
        assert_eq!(parts.len(), 3);
        assert!(parts[1].trim_start().starts_with("MSG: std_msgs/Header"));
        assert!(parts[2]
            .trim_start()
            .starts_with("MSG: builtin_interfaces/Time"));
    }

    #[test]
    fn the_image_definition_is_the_one_built_from_its_parts() {
        assert_eq!(IMAGE.definition(), IMAGE_MSG_DEF);
    }

    #[test]
    fn every_definition_names_only_types_it_carries() {
        // Each non-primitive field type must be defined in the same schema, so that a reader
        // without the ROS packages installed can parse it.
        const PRIMITIVES: &[&str] = &[
            "bool", "byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
            "uint64", "float32", "float64", "string",
        ];
        for d in ALL {
            let text = d.definition();
            let defined: Vec<String> = text
                .lines()
                .filter_map(|l| l.strip_prefix("MSG: "))
                .map(str::to_string)
                .collect();
            for line in text.lines() {
                let line = line.split('#').next().unwrap().trim();
                if line.is_empty()
                    || line.starts_with("MSG:")
                    || line.starts_with("===")
                    || line.contains('=')
                {
                    continue;
                }
                let ty = line.split_whitespace().next().unwrap();
                let base = ty.split('[').next().unwrap();
                assert!(
                    PRIMITIVES.contains(&base) || defined.iter().any(|t| t == base),
                    "{}: type {base} is not in the definition",
                    d.name
                );
            }
        }
    }
}
