//! Writing MCAP files: the one writer every irbeacon output goes through (simulated captures
//! with ground truth and sensors, decode overlays, localization output).
//!
//! Every channel is a ROS 2 channel (`ros2msg` schema with its dependencies, `cdr` messages),
//! so the file is a true `ros2` profile MCAP: rosbags, `ros2 bag` and Foxglove open it. The
//! file is written as an [`OutFile`]: an unnamed temporary file that
//! [`CaptureWriter::finish`] gives its name (a device or FIFO gets the finished file copied to
//! it); a writer dropped without `finish` (an error, a panic) or a killed process leaves
//! nothing, so a failed run never leaves a half-written file under the name asked for.

use std::collections::HashMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use foxglove::messages::{ImageAnnotations, LocationFix, PoseInFrame};
use mcap::records::MessageHeader;

use crate::cdr::{encode_message, RosMessage, RosTime};
use crate::messages::StringMsg;
use crate::outfile::OutFile;
use crate::schemas::{MsgDef, IMAGE};
use crate::{
    image_msg, Error, ANNOTATIONS_TOPIC, DEFAULT_IMAGE_TOPIC, GROUND_TRUTH_TOPIC, LOCATION_TOPIC,
    POSE_TOPIC,
};

/// Chunk compression of a written capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Chunks stored as they are (fastest to read: frames borrow the mapped file).
    None,
    /// LZ4 frames.
    Lz4,
    /// Zstandard (the mcap crate's default).
    #[default]
    Zstd,
}

/// How to write a capture.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: Compression,
    /// The image topic (default `/camera/image_raw`).
    pub topic: String,
    /// `header.frame_id` of the images (default `camera`).
    pub frame_id: String,
    /// Target uncompressed chunk size in bytes (`None`: the mcap crate's default, 1 MiB).
    pub chunk_size: Option<u64>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: Compression::default(),
            topic: DEFAULT_IMAGE_TOPIC.to_string(),
            frame_id: "camera".to_string(),
            chunk_size: None,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct ChannelSlot {
    id: u16,
    msg_type: &'static str,
    sequence: u32,
}

/// Writes an MCAP file (ROS 2 profile) message by message.
///
/// Channels are created on first use, so a file holds only the channels written to; a topic
/// keeps the type it was first written with. Call [`CaptureWriter::finish`] to write the summary
/// and give the file its name.
pub struct CaptureWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<OutFile>>,
    opts: WriterOptions,
    image_channel: Option<u16>,
    channels: HashMap<String, ChannelSlot>,
    scratch: Vec<u8>,
}

impl std::fmt::Debug for CaptureWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureWriter")
            .field("path", &self.path)
            .field("opts", &self.opts)
            .field("channels", &self.channels.keys().collect::<Vec<_>>())
            .finish()
    }
}

impl CaptureWriter {
    /// Starts writing `path`: creates its temporary file and writes the MCAP header. An
    /// existing file at `path` is replaced only by [`CaptureWriter::finish`]; a folder, a
    /// block device or `-` is refused ([`crate::outfile`]).
    pub fn create(path: &Path, opts: &WriterOptions) -> Result<Self, Error> {
        let file = OutFile::create_seekable(path)?;
        let compression = match opts.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let mut wo = mcap::WriteOptions::new()
            .compression(compression)
            .profile("ros2")
            .library(concat!(
                "irbeacon beacon-capture ",
                env!("CARGO_PKG_VERSION")
            ));
        if let Some(size) = opts.chunk_size {
            wo = wo.chunk_size(Some(size));
        }
        let writer = wo
            .create(BufWriter::new(file))
            .map_err(|source| Error::McapWrite {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(CaptureWriter {
            path: path.to_path_buf(),
            writer,
            opts: opts.clone(),
            image_channel: None,
            channels: HashMap::new(),
            scratch: Vec::new(),
        })
    }

    /// The file this writer gives its name to on [`CaptureWriter::finish`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, source: mcap::McapError) -> Error {
        Error::McapWrite {
            path: self.path.clone(),
            source,
        }
    }

    /// The channel of `topic`, created with `def`'s schema on first use.
    fn channel(&mut self, topic: &str, def: &'static MsgDef, t_ns: u64) -> Result<u16, Error> {
        if let Some(c) = self.channels.get(topic) {
            if c.msg_type != def.name {
                return Err(Error::BadWriteMessage {
                    path: self.path.clone(),
                    topic: topic.to_string(),
                    t_ns,
                    detail: format!(
                        "the topic carries {}, this message is {}",
                        c.msg_type, def.name
                    ),
                });
            }
            return Ok(c.id);
        }
        let schema_id = self
            .writer
            .add_schema(def.name, "ros2msg", def.definition().as_bytes())
            .map_err(|e| self.err(e))?;
        let id = self
            .writer
            .add_channel(schema_id, topic, "cdr", &std::collections::BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.channels.insert(
            topic.to_string(),
            ChannelSlot {
                id,
                msg_type: def.name,
                sequence: 0,
            },
        );
        Ok(id)
    }

    fn put(&mut self, topic: &str, channel_id: u16, t_ns: u64, data: &[u8]) -> Result<(), Error> {
        let slot = self
            .channels
            .get_mut(topic)
            .expect("channel registered before use");
        let header = MessageHeader {
            channel_id,
            sequence: slot.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        slot.sequence = slot.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(e))
    }

    /// Writes `msg` on `topic` with `log_time` = `publish_time` = `t_ns`.
    ///
    /// ```
    /// use beacon_capture::messages::{Header, Imu};
    /// use beacon_capture::{CaptureWriter, WriterOptions, DEFAULT_IMU_TOPIC};
    /// let dir = tempfile::tempdir()?;
    /// let mut w = CaptureWriter::create(&dir.path().join("imu.mcap"), &WriterOptions::default())?;
    /// let imu = Imu { header: Header::new(5_000_000, "imu_link"), ..Imu::default() };
    /// w.write(DEFAULT_IMU_TOPIC, 5_000_000, &imu)?;
    /// w.finish()?;
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn write<M: RosMessage>(&mut self, topic: &str, t_ns: u64, msg: &M) -> Result<(), Error> {
        let channel = self.channel(topic, M::DEF, t_ns)?;
        let mut buf = std::mem::take(&mut self.scratch);
        let r = match encode_message(msg, &mut buf) {
            Ok(()) => self.put(topic, channel, t_ns, &buf),
            Err(e) => Err(Error::BadWriteMessage {
                path: self.path.clone(),
                topic: topic.to_string(),
                t_ns,
                detail: e.to_string(),
            }),
        };
        self.scratch = buf;
        r
    }

    /// Writes a mono8 `sensor_msgs/msg/Image` on the image topic at `t_ns` (`log_time` =
    /// `publish_time` = `header.stamp`): `data` holds `height` rows `step` bytes apart, of
    /// which the first `width` are pixels.
    pub fn write_frame(
        &mut self,
        t_ns: u64,
        width: u32,
        height: u32,
        step: u32,
        data: &[u8],
    ) -> Result<(), Error> {
        let bad = |detail: String| Error::BadWriteFrame {
            path: self.path.clone(),
            t_ns,
            detail,
        };
        if step < width {
            return Err(bad(format!("step {step} is smaller than width {width}")));
        }
        let need = u64::from(step) * u64::from(height);
        if need > u64::from(u32::MAX) {
            return Err(bad(format!(
                "{need} bytes of pixels do not fit a CDR sequence"
            )));
        }
        if (data.len() as u64) < need {
            return Err(bad(format!(
                "{} bytes given, step*height is {need}",
                data.len()
            )));
        }
        // Refused before a channel is made for it; encode_image would refuse it too.
        RosTime::from_ns(t_ns).map_err(|e| bad(format!("header.stamp: {e}")))?;
        let channel = match self.image_channel {
            Some(c) => c,
            None => {
                let topic = self.opts.topic.clone();
                let c = self.channel(&topic, &IMAGE, t_ns)?;
                *self.image_channel.insert(c)
            }
        };
        let mut msg = std::mem::take(&mut self.scratch);
        image_msg::encode_image(
            &mut msg,
            t_ns,
            &self.opts.frame_id,
            height,
            width,
            "mono8",
            step,
            &data[..need as usize],
        )
        .map_err(|e| Error::BadWriteFrame {
            path: self.path.clone(),
            t_ns,
            detail: e.to_string(),
        })?;
        let topic = std::mem::take(&mut self.opts.topic);
        let r = self.put(&topic, channel, t_ns, &msg);
        self.opts.topic = topic;
        self.scratch = msg;
        r
    }

    /// Writes one ground-truth JSON document on `/irbeacon/ground_truth` as a
    /// `std_msgs/msg/String` (so that the file stays all-ROS).
    pub fn write_ground_truth(&mut self, t_ns: u64, json: &str) -> Result<(), Error> {
        let msg = StringMsg {
            data: json.to_string(),
        };
        self.write(GROUND_TRUTH_TOPIC, t_ns, &msg)
    }

    /// Writes the overlay of the image at `t_ns` on `/irbeacon/annotations`
    /// (`foxglove_msgs/msg/ImageAnnotations`). Foxglove draws it on the image whose
    /// `header.stamp` equals the annotations' timestamps, so those should be the frame time.
    pub fn write_annotations(&mut self, t_ns: u64, ann: &ImageAnnotations) -> Result<(), Error> {
        self.write(ANNOTATIONS_TOPIC, t_ns, ann)
    }

    /// Writes a pose estimate on `/irbeacon/pose` (`foxglove_msgs/msg/PoseInFrame`).
    pub fn write_pose(&mut self, t_ns: u64, pose: &PoseInFrame) -> Result<(), Error> {
        self.write(POSE_TOPIC, t_ns, pose)
    }

    /// Writes a geodetic fix on `/irbeacon/location` (`foxglove_msgs/msg/LocationFix`).
    pub fn write_fix(&mut self, t_ns: u64, fix: &LocationFix) -> Result<(), Error> {
        self.write(LOCATION_TOPIC, t_ns, fix)
    }

    /// Writes the last chunk, the summary and the footer, flushes and syncs the file, and
    /// gives it the name [`CaptureWriter::path`] (replacing a regular file of that name), or
    /// copies it to the device or FIFO there.
    pub fn finish(mut self) -> Result<(), Error> {
        self.writer.finish().map_err(|e| self.err(e))?;
        let CaptureWriter { writer, path, .. } = self;
        // The mcap writer leaves flushing to its stream; flush here so that errors surface.
        let file = writer.into_inner().into_inner().map_err(|e| Error::Io {
            path: path.clone(),
            source: e.into_error(),
        })?;
        file.commit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{Header, NavSatFix, Odometry};

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn the_file_appears_only_when_finished() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let mut w = CaptureWriter::create(&path, &WriterOptions::default()).unwrap();
        w.write_frame(1, 2, 1, 2, &[1, 2]).unwrap();
        // Written to an unnamed file: nothing shows in the folder (a process killed now leaves
        // nothing behind).
        if cfg!(target_os = "linux") {
            assert_eq!(entries(dir.path()), Vec::<String>::new());
        }
        w.finish().unwrap();
        assert_eq!(entries(dir.path()), ["run.mcap"]);
    }

    #[test]
    fn a_writer_dropped_unfinished_leaves_nothing_and_keeps_the_old_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        std::fs::write(&path, b"old").unwrap();
        let mut w = CaptureWriter::create(&path, &WriterOptions::default()).unwrap();
        w.write_frame(1, 2, 1, 2, &[1, 2]).unwrap();
        // A bad frame, then the caller gives up.
        assert!(w.write_frame(2, 4, 1, 2, &[1, 2]).is_err());
        drop(w);
        assert_eq!(entries(dir.path()), ["run.mcap"]);
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
    }

    #[test]
    fn a_topic_keeps_its_type() {
        let dir = tempfile::tempdir().unwrap();
        let mut w =
            CaptureWriter::create(&dir.path().join("x.mcap"), &WriterOptions::default()).unwrap();
        w.write("/odom", 1, &Odometry::default()).unwrap();
        let e = w.write("/odom", 2, &NavSatFix::default()).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("/odom") && text.contains("nav_msgs/msg/Odometry"),
            "{text}"
        );
        let e = w.write_frame(3, 1, 1, 1, &[0]);
        assert!(e.is_ok(), "the image topic is another topic");
    }

    #[test]
    fn an_unencodable_message_names_topic_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let mut w =
            CaptureWriter::create(&dir.path().join("x.mcap"), &WriterOptions::default()).unwrap();
        let fix = NavSatFix {
            header: Header::new(0, "bad\0id"),
            ..NavSatFix::default()
        };
        let text = w.write("/fix", 7, &fix).unwrap_err().to_string();
        assert!(
            text.contains("/fix") && text.contains("header.frame_id") && text.contains("NUL"),
            "{text}"
        );
    }

    #[test]
    fn a_missing_folder_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nope/run.mcap");
        let e = CaptureWriter::create(&path, &WriterOptions::default()).unwrap_err();
        assert!(e.to_string().contains("nope/run.mcap"), "{e}");
    }
}
