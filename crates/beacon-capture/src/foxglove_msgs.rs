//! The Foxglove SDK's message structs (`foxglove::messages`) as ROS 2 `foxglove_msgs` CDR
//! messages: image annotations, poses and location fixes.
//!
//! irbeacon builds overlays, poses and fixes as the SDK's structs, so that the same values can
//! go to the SDK's own sinks (its WebSocket server, for a live view, in the SDK's protobuf
//! encoding) and, through these encoders, into MCAP files as `foxglove_msgs/msg/*` ROS 2
//! channels, which Foxglove draws like its protobuf schemas and which ROS tools (rosbags,
//! `ros2 bag`) open because the file stays all-ROS.
//!
//! ROS messages have no optional fields: an absent (`None`) sub-message is written as its
//! default (a zero timestamp, the identity orientation, a zero colour, a NaN heading) and read
//! back as present.
//!
//! ```
//! use beacon_capture::foxglove_msgs::timestamp;
//! use beacon_capture::ros::{decode_message, encode_message};
//! use foxglove::messages::{Color, ImageAnnotations, Point2, TextAnnotation};
//! let ann = ImageAnnotations {
//!     timestamp: Some(timestamp(1_500_000_000)),
//!     texts: vec![TextAnnotation {
//!         timestamp: Some(timestamp(1_500_000_000)),
//!         position: Some(Point2 { x: 10.0, y: 20.0 }),
//!         text: "T1".into(),
//!         font_size: 14.0,
//!         text_color: Some(Color { r: 0.1, g: 1.0, b: 0.2, a: 1.0 }),
//!         background_color: Some(Color { r: 0.0, g: 0.0, b: 0.0, a: 0.6 }),
//!         metadata: vec![],
//!     }],
//!     ..ImageAnnotations::default()
//! };
//! let mut bytes = Vec::new();
//! encode_message(&ann, &mut bytes)?;
//! assert_eq!(decode_message::<ImageAnnotations>(&bytes)?, ann);
//! # Ok::<(), beacon_capture::ros::CdrError>(())
//! ```

use foxglove::messages::{
    CircleAnnotation, Color, ImageAnnotations, KeyValuePair, LocationFix, Point2, PointsAnnotation,
    Pose, PoseInFrame, PosesInFrame, Quaternion, TextAnnotation, Timestamp, Vector3,
};

use crate::cdr::{split_ns, CdrError, CdrReader, CdrWriter, RosMessage};
use crate::messages;
use crate::schemas;
use crate::schemas::MsgDef;

/// The SDK timestamp of `t_ns` ns since the epoch. The SDK's seconds are a `u32`, which
/// saturates at `u32::MAX` (the year 2106); in a ROS message a time goes through [`RosTime`](crate::ros::RosTime),
/// which refuses anything past 2038.
pub fn timestamp(t_ns: u64) -> Timestamp {
    let (sec, nsec) = split_ns(t_ns);
    // A saturated time is still past 2038, so the ROS encoders refuse it ([`RosTime`](crate::ros::RosTime)) rather
    // than writing a wrong one. nsec < 10^9: nothing carries into the seconds, so this cannot
    // panic.
    Timestamp::new(u32::try_from(sec).unwrap_or(u32::MAX), nsec)
}

fn write_stamp(
    w: &mut CdrWriter<'_>,
    field: &'static str,
    t: &Option<Timestamp>,
) -> Result<(), CdrError> {
    w.time_ns(field, t.map_or(0, |t| t.total_nanos()))
}

fn read_stamp(r: &mut CdrReader<'_>, field: &'static str) -> Result<Option<Timestamp>, CdrError> {
    r.time_ns(field).map(|ns| Some(timestamp(ns)))
}

fn write_opt<M: RosMessage + Default>(
    w: &mut CdrWriter<'_>,
    m: &Option<M>,
) -> Result<(), CdrError> {
    match m {
        Some(m) => m.write_cdr(w),
        None => M::default().write_cdr(w),
    }
}

fn small_enum(field: &'static str, v: i32) -> Result<u8, CdrError> {
    u8::try_from(v).map_err(|_| CdrError {
        msg_type: "",
        field,
        offset: 0,
        problem: format!("value {v} does not fit the uint8 of the ROS message"),
    })
}

impl RosMessage for Point2 {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_POINT2;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.f64(self.x);
        w.f64(self.y);
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Point2 {
            x: r.f64("point.x")?,
            y: r.f64("point.y")?,
        })
    }
}

impl RosMessage for Color {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_COLOR;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        for c in [self.r, self.g, self.b, self.a] {
            w.f64(c);
        }
        Ok(())
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Color {
            r: r.f64("color.r")?,
            g: r.f64("color.g")?,
            b: r.f64("color.b")?,
            a: r.f64("color.a")?,
        })
    }
}

impl RosMessage for KeyValuePair {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_KEY_VALUE_PAIR;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        w.string("metadata.key", &self.key)?;
        w.string("metadata.value", &self.value)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(KeyValuePair {
            key: r.string("metadata.key")?,
            value: r.string("metadata.value")?,
        })
    }
}

impl RosMessage for CircleAnnotation {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_CIRCLE_ANNOTATION;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "circles.timestamp", &self.timestamp)?;
        write_opt(w, &self.position)?;
        w.f64(self.diameter);
        w.f64(self.thickness);
        write_opt(w, &self.fill_color)?;
        write_opt(w, &self.outline_color)?;
        w.seq("circles.metadata", &self.metadata)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(CircleAnnotation {
            timestamp: read_stamp(r, "circles.timestamp")?,
            position: Some(r.message()?),
            diameter: r.f64("circles.diameter")?,
            thickness: r.f64("circles.thickness")?,
            fill_color: Some(r.message()?),
            outline_color: Some(r.message()?),
            metadata: r.seq("circles.metadata", 10)?,
        })
    }
}

impl RosMessage for PointsAnnotation {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_POINTS_ANNOTATION;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "points.timestamp", &self.timestamp)?;
        w.u8(small_enum("points.type", self.r#type)?);
        w.seq("points.points", &self.points)?;
        write_opt(w, &self.outline_color)?;
        w.seq("points.outline_colors", &self.outline_colors)?;
        write_opt(w, &self.fill_color)?;
        w.f64(self.thickness);
        w.seq("points.metadata", &self.metadata)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(PointsAnnotation {
            timestamp: read_stamp(r, "points.timestamp")?,
            r#type: i32::from(r.u8("points.type")?),
            points: r.seq("points.points", 16)?,
            outline_color: Some(r.message()?),
            outline_colors: r.seq("points.outline_colors", 32)?,
            fill_color: Some(r.message()?),
            thickness: r.f64("points.thickness")?,
            metadata: r.seq("points.metadata", 10)?,
        })
    }
}

impl RosMessage for TextAnnotation {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_TEXT_ANNOTATION;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "texts.timestamp", &self.timestamp)?;
        write_opt(w, &self.position)?;
        w.string("texts.text", &self.text)?;
        w.f64(self.font_size);
        write_opt(w, &self.text_color)?;
        write_opt(w, &self.background_color)?;
        w.seq("texts.metadata", &self.metadata)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(TextAnnotation {
            timestamp: read_stamp(r, "texts.timestamp")?,
            position: Some(r.message()?),
            text: r.string("texts.text")?,
            font_size: r.f64("texts.font_size")?,
            text_color: Some(r.message()?),
            background_color: Some(r.message()?),
            metadata: r.seq("texts.metadata", 10)?,
        })
    }
}

impl RosMessage for ImageAnnotations {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_IMAGE_ANNOTATIONS;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "timestamp", &self.timestamp)?;
        w.seq("circles", &self.circles)?;
        w.seq("points", &self.points)?;
        w.seq("texts", &self.texts)?;
        w.seq("metadata", &self.metadata)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(ImageAnnotations {
            timestamp: read_stamp(r, "timestamp")?,
            circles: r.seq("circles", 8)?,
            points: r.seq("points", 8)?,
            texts: r.seq("texts", 8)?,
            metadata: r.seq("metadata", 10)?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        self.timestamp.map(|t| t.total_nanos())
    }
}

// The geometry_msgs types are encoded once, in [`crate::messages`]; the SDK's structs convert to
// and from those (an absent part is the ROS default there: zero, the identity orientation).

impl From<&Vector3> for messages::Vector3 {
    fn from(v: &Vector3) -> Self {
        messages::Vector3::new(v.x, v.y, v.z)
    }
}

impl From<messages::Vector3> for Vector3 {
    fn from(v: messages::Vector3) -> Self {
        Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<&Quaternion> for messages::Quaternion {
    fn from(q: &Quaternion) -> Self {
        messages::Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }
    }
}

impl From<messages::Quaternion> for Quaternion {
    fn from(q: messages::Quaternion) -> Self {
        Quaternion {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }
    }
}

impl From<&Pose> for messages::Pose {
    fn from(p: &Pose) -> Self {
        messages::Pose {
            position: p.position.as_ref().map(Into::into).unwrap_or_default(),
            // An absent orientation is no rotation, not the (invalid) zero quaternion.
            orientation: p.orientation.as_ref().map(Into::into).unwrap_or_default(),
        }
    }
}

impl From<messages::Pose> for Pose {
    fn from(p: messages::Pose) -> Self {
        Pose {
            position: Some(p.position.into()),
            orientation: Some(p.orientation.into()),
        }
    }
}

/// `geometry_msgs` in the SDK's structs: the ROS encoding of `$ros`, through the conversions.
macro_rules! encoded_as {
    ($($sdk:ty => $ros:ty),*) => {$(
        impl RosMessage for $sdk {
            const DEF: &'static MsgDef = <$ros as RosMessage>::DEF;
            fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
                <$ros>::from(self).write_cdr(w)
            }
            fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                <$ros as RosMessage>::read_cdr(r).map(Into::into)
            }
        }
    )*};
}

encoded_as!(Vector3 => messages::Vector3, Quaternion => messages::Quaternion, Pose => messages::Pose);

impl RosMessage for PoseInFrame {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_POSE_IN_FRAME;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "timestamp", &self.timestamp)?;
        w.string("frame_id", &self.frame_id)?;
        write_opt(w, &self.pose)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(PoseInFrame {
            timestamp: read_stamp(r, "timestamp")?,
            frame_id: r.string("frame_id")?,
            pose: Some(r.message()?),
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        self.timestamp.map(|t| t.total_nanos())
    }
}

impl RosMessage for PosesInFrame {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_POSES_IN_FRAME;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "timestamp", &self.timestamp)?;
        w.string("frame_id", &self.frame_id)?;
        w.seq("poses", &self.poses)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(PosesInFrame {
            timestamp: read_stamp(r, "timestamp")?,
            frame_id: r.string("frame_id")?,
            poses: r.seq("poses", 56)?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        self.timestamp.map(|t| t.total_nanos())
    }
}

impl RosMessage for LocationFix {
    const DEF: &'static MsgDef = &schemas::FOXGLOVE_LOCATION_FIX;
    fn write_cdr(&self, w: &mut CdrWriter<'_>) -> Result<(), CdrError> {
        write_stamp(w, "timestamp", &self.timestamp)?;
        w.string("frame_id", &self.frame_id)?;
        w.f64(self.latitude);
        w.f64(self.longitude);
        w.f64(self.altitude);
        match self.position_covariance.len() {
            0 => w.f64_array(&[0.0; 9]),
            9 => w.f64_array(&self.position_covariance),
            n => {
                return Err(CdrError {
                    msg_type: "",
                    field: "position_covariance",
                    offset: 0,
                    problem: format!("{n} elements; the ROS message has exactly 9"),
                })
            }
        }
        w.u8(small_enum(
            "position_covariance_type",
            self.position_covariance_type,
        )?);
        w.f64(self.heading.unwrap_or(f64::NAN));
        write_opt(w, &self.velocity)?;
        write_opt(w, &self.color)?;
        w.seq("metadata", &self.metadata)
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(LocationFix {
            timestamp: read_stamp(r, "timestamp")?,
            frame_id: r.string("frame_id")?,
            latitude: r.f64("latitude")?,
            longitude: r.f64("longitude")?,
            altitude: r.f64("altitude")?,
            position_covariance: r.f64_array::<9>("position_covariance")?.to_vec(),
            position_covariance_type: i32::from(r.u8("position_covariance_type")?),
            heading: Some(r.f64("heading")?).filter(|h| !h.is_nan()),
            velocity: Some(r.message()?),
            color: Some(r.message()?),
            metadata: r.seq("metadata", 10)?,
        })
    }
    fn stamp_ns(&self) -> Option<u64> {
        self.timestamp.map(|t| t.total_nanos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::{decode_message, encode_message};

    fn roundtrip<M: RosMessage + PartialEq + std::fmt::Debug>(m: &M) {
        let mut bytes = Vec::new();
        encode_message(m, &mut bytes).unwrap();
        assert_eq!(&decode_message::<M>(&bytes).unwrap(), m);
        for n in 0..bytes.len() {
            assert!(decode_message::<M>(&bytes[..n]).is_err(), "prefix {n}");
        }
    }

    fn color(r: f64) -> Option<Color> {
        Some(Color {
            r,
            g: 0.5,
            b: 0.25,
            a: 1.0,
        })
    }

    fn kv() -> Vec<KeyValuePair> {
        vec![KeyValuePair {
            key: "track".into(),
            value: "7".into(),
        }]
    }

    #[test]
    fn image_annotations_roundtrip() {
        let t = Some(timestamp(1_700_000_000_840_000_000));
        roundtrip(&ImageAnnotations {
            timestamp: t,
            circles: vec![CircleAnnotation {
                timestamp: t,
                position: Some(Point2 { x: 1.5, y: 2.5 }),
                diameter: 4.0,
                thickness: 1.0,
                fill_color: color(0.0),
                outline_color: color(1.0),
                metadata: kv(),
            }],
            points: vec![PointsAnnotation {
                timestamp: t,
                r#type: 2,
                points: vec![Point2 { x: 0.0, y: 0.0 }, Point2 { x: 3.0, y: 4.0 }],
                outline_color: color(0.1),
                outline_colors: vec![],
                fill_color: color(0.2),
                thickness: 1.0,
                metadata: vec![],
            }],
            texts: vec![TextAnnotation {
                timestamp: t,
                position: Some(Point2 { x: 9.0, y: 8.0 }),
                text: "T7 000100110010 99%".into(),
                font_size: 14.0,
                text_color: color(0.3),
                background_color: color(0.4),
                metadata: kv(),
            }],
            metadata: kv(),
        });
    }

    #[test]
    fn poses_and_fixes_roundtrip() {
        let pose = Pose {
            position: Some(Vector3 {
                x: 1.0,
                y: -2.0,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.5f64.sin(),
                w: 0.5f64.cos(),
            }),
        };
        roundtrip(&PoseInFrame {
            timestamp: Some(timestamp(12)),
            frame_id: "map".into(),
            pose: Some(pose),
        });
        roundtrip(&PosesInFrame {
            timestamp: Some(timestamp(12)),
            frame_id: "map".into(),
            poses: vec![pose, pose],
        });
        roundtrip(&LocationFix {
            timestamp: Some(timestamp(99)),
            frame_id: "map".into(),
            latitude: 50.1,
            longitude: 6.2,
            altitude: 180.0,
            position_covariance: vec![0.01, 0., 0., 0., 0.02, 0., 0., 0., 1e4],
            position_covariance_type: 3,
            heading: None,
            velocity: Some(Vector3 {
                x: 1.0,
                y: 0.0,
                z: 0.0,
            }),
            color: color(0.9),
            metadata: vec![],
        });
    }

    #[test]
    fn absent_parts_are_written_as_ros_defaults() {
        let mut bytes = Vec::new();
        encode_message(&PoseInFrame::default(), &mut bytes).unwrap();
        let back: PoseInFrame = decode_message(&bytes).unwrap();
        let q = back.pose.unwrap().orientation.unwrap();
        assert_eq!((q.x, q.y, q.z, q.w), (0.0, 0.0, 0.0, 1.0));
        assert_eq!(back.timestamp.unwrap().total_nanos(), 0);
    }

    #[test]
    fn values_the_ros_message_cannot_hold_are_errors() {
        let bad = LocationFix {
            position_covariance: vec![1.0; 4],
            ..LocationFix::default()
        };
        let e = encode_message(&bad, &mut Vec::new()).unwrap_err();
        assert_eq!(e.field, "position_covariance");
        let bad = ImageAnnotations {
            points: vec![PointsAnnotation {
                r#type: 300,
                ..PointsAnnotation::default()
            }],
            ..ImageAnnotations::default()
        };
        let e = encode_message(&bad, &mut Vec::new()).unwrap_err();
        assert_eq!(
            (e.msg_type, e.field),
            ("foxglove_msgs/msg/ImageAnnotations", "points.type")
        );
    }
}
