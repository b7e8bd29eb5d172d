//! ROS 2 messages in CDR: reading a topic's messages decoded and in time order, and the CDR
//! codec ([`RosMessage`], [`CdrWriter`], [`CdrReader`], [`RosTime`]) and `.msg` definitions
//! ([`MsgDef`]) it decodes with, re-exported from the crate's one wire module and
//! [`crate::schemas`].
//!
//! ```
//! use beacon_capture::messages::{Header, NavSatFix};
//! use beacon_capture::ros::{decode_message, encode_message};
//! let fix = NavSatFix {
//!     header: Header::new(1_500_000_000, "gps"),
//!     latitude: 50.78,
//!     longitude: 6.07,
//!     ..NavSatFix::default()
//! };
//! let mut bytes = Vec::new();
//! encode_message(&fix, &mut bytes)?;
//! assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
//! assert_eq!(decode_message::<NavSatFix>(&bytes)?, fix);
//! # Ok::<(), beacon_capture::ros::CdrError>(())
//! ```

pub use crate::cdr::{
    decode_message, encode_message, split_ns, CdrError, CdrReader, CdrWriter, RosMessage, RosTime,
    TimeError, ENCAPSULATION_LE,
};
use crate::mcap_read::McapCapture;
pub use crate::schemas::MsgDef;
use crate::Error;

/// One decoded message of a topic with its times.
#[derive(Debug, Clone, PartialEq)]
pub struct Timed<M> {
    /// The message's time: `header.stamp` when the type has one and it is non-zero, else
    /// `log_time` (contracts §1, the same rule as frames).
    pub t_ns: u64,
    /// The MCAP `log_time` (when the recorder received it).
    pub log_time_ns: u64,
    /// The message.
    pub msg: M,
}

/// The topics of `cap` whose schema is `M`'s type, in channel order.
pub fn topics_of<M: RosMessage>(cap: &McapCapture) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for c in cap.channels() {
        if c.schema_name == M::DEF.name && !out.contains(&c.topic) {
            out.push(c.topic.clone());
        }
    }
    out
}

/// The topic to read `M` from: `topic` if given (it must carry `M`), else the only channel of
/// that type (`None` if there is none; several are an error that lists them).
pub fn pick_topic<M: RosMessage>(
    cap: &McapCapture,
    topic: Option<&str>,
) -> Result<Option<String>, Error> {
    let candidates = topics_of::<M>(cap);
    match topic {
        Some(t) => {
            if candidates.iter().any(|c| c == t) {
                return Ok(Some(t.to_string()));
            }
            match cap.channels().iter().find(|c| c.topic == t) {
                Some(c) => Err(Error::WrongMessageType {
                    path: cap.path().to_path_buf(),
                    topic: t.to_string(),
                    expected: M::DEF.name,
                    found: c.schema_name.clone(),
                }),
                None => Err(Error::MissingTopic {
                    path: cap.path().to_path_buf(),
                    topic: t.to_string(),
                    topics: cap.channels().iter().map(|c| c.topic.clone()).collect(),
                }),
            }
        }
        None => match candidates.len() {
            0 => Ok(None),
            1 => Ok(candidates.into_iter().next()),
            _ => Err(Error::AmbiguousMessageTopic {
                path: cap.path().to_path_buf(),
                msg_type: M::DEF.name,
                topics: candidates,
            }),
        },
    }
}

/// Every message on `topic`, decoded as `M` and sorted by [`Timed::t_ns`] (ties keep file
/// order). The channel must have `M`'s schema name and `cdr` encoding; a message that does not
/// decode is an error naming its index and log time.
///
/// The whole topic is held in memory (a 200 Hz IMU for an hour is about 240 MB as
/// [`crate::messages::Imu`]): sensor topics are small next to images, and ordering by stamp
/// needs them all.
pub fn read_messages<M: RosMessage>(
    cap: &McapCapture,
    topic: &str,
) -> Result<Vec<Timed<M>>, Error> {
    let path = cap.path();
    let channels: Vec<_> = cap.channels().iter().filter(|c| c.topic == topic).collect();
    if channels.is_empty() {
        return Err(Error::MissingTopic {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            topics: cap.channels().iter().map(|c| c.topic.clone()).collect(),
        });
    }
    for c in &channels {
        if c.schema_name != M::DEF.name || c.message_encoding != "cdr" {
            return Err(Error::WrongMessageType {
                path: path.to_path_buf(),
                topic: topic.to_string(),
                expected: M::DEF.name,
                found: format!("{} ({})", c.schema_name, c.message_encoding),
            });
        }
    }
    let mut out: Vec<Timed<M>> = Vec::new();
    cap.for_each_message(topic, |index, log_time_ns, payload| {
        let msg = decode_message::<M>(payload).map_err(|e| Error::BadMessage {
            path: path.to_path_buf(),
            topic: topic.to_string(),
            index,
            t_ns: log_time_ns,
            detail: e.to_string(),
        })?;
        let t_ns = msg.stamp_ns().filter(|&s| s != 0).unwrap_or(log_time_ns);
        out.push(Timed {
            t_ns,
            log_time_ns,
            msg,
        });
        Ok(())
    })?;
    out.sort_by_key(|m| m.t_ns);
    Ok(out)
}
