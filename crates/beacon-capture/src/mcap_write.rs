//! Writing captures: MCAP with CDR `sensor_msgs/msg/Image` frames, ground truth and overlays.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::MessageHeader;

use super::schemas::{
    GROUND_TRUTH_JSONSCHEMA, GROUND_TRUTH_SCHEMA_NAME, IMAGE_ANNOTATIONS_JSONSCHEMA,
    IMAGE_ANNOTATIONS_SCHEMA_NAME, IMAGE_MSG_DEF,
};
use super::{cdr, ANNOTATIONS_TOPIC, DEFAULT_IMAGE_TOPIC, GROUND_TRUTH_TOPIC, IMAGE_SCHEMA_NAME};
use crate::Error;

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

/// Writes an MCAP capture (ROS 2 profile) frame by frame.
///
/// Channels are created on first use, so a capture holds only the channels written to. Call
/// [`CaptureWriter::finish`] to write the summary; a writer dropped without it still finishes the
/// file (the mcap crate does so on drop) but its error is lost.
pub struct CaptureWriter {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    opts: WriterOptions,
    image_channel: Option<u16>,
    ground_truth_channel: Option<u16>,
    annotations_channel: Option<u16>,
    sequence: u32,
    scratch: Vec<u8>,
}

impl std::fmt::Debug for CaptureWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureWriter")
            .field("path", &self.path)
            .field("opts", &self.opts)
            .finish()
    }
}

impl CaptureWriter {
    /// Creates (truncates) `path` and writes the MCAP header.
    pub fn create(path: &Path, opts: &WriterOptions) -> Result<Self, Error> {
        let file = File::create(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let compression = match opts.compression {
            Compression::None => None,
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
        };
        let mut wo = mcap::WriteOptions::new()
            .compression(compression)
            .profile("ros2")
            .library(concat!("irbeacon host-decoder ", env!("CARGO_PKG_VERSION")));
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
            ground_truth_channel: None,
            annotations_channel: None,
            sequence: 0,
            scratch: Vec::new(),
        })
    }

    fn err(&self, source: mcap::McapError) -> Error {
        Error::McapWrite {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(
        &mut self,
        schema: (&str, &str, &str),
        topic: &str,
        message_encoding: &str,
    ) -> Result<u16, Error> {
        let (name, encoding, data) = schema;
        let schema_id = self
            .writer
            .add_schema(name, encoding, data.as_bytes())
            .map_err(|e| self.err(e))?;
        self.writer
            .add_channel(schema_id, topic, message_encoding, &BTreeMap::new())
            .map_err(|e| self.err(e))
    }

    fn write(&mut self, channel_id: u16, t_ns: u64, data: &[u8]) -> Result<(), Error> {
        let header = MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(e))
    }

    /// Writes a mono8 frame at `t_ns` (`log_time` = `publish_time` = `header.stamp`): `data`
    /// holds `height` rows `step` bytes apart, of which the first `width` are pixels.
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
        if t_ns / 1_000_000_000 > i32::MAX as u64 {
            return Err(bad(
                "time past the year 2038 does not fit header.stamp.sec".into()
            ));
        }
        let channel = match self.image_channel {
            Some(c) => c,
            None => {
                let topic = self.opts.topic.clone();
                let c =
                    self.channel((IMAGE_SCHEMA_NAME, "ros2msg", IMAGE_MSG_DEF), &topic, "cdr")?;
                *self.image_channel.insert(c)
            }
        };
        let mut msg = std::mem::take(&mut self.scratch);
        cdr::encode_image(
            &mut msg,
            t_ns,
            &self.opts.frame_id,
            height,
            width,
            "mono8",
            step,
            &data[..need as usize],
        );
        let r = self.write(channel, t_ns, &msg);
        self.scratch = msg;
        r
    }

    /// Writes one ground-truth JSON document on `/irbeacon/ground_truth`.
    pub fn write_ground_truth(&mut self, t_ns: u64, json: &str) -> Result<(), Error> {
        let channel = match self.ground_truth_channel {
            Some(c) => c,
            None => {
                let schema = (
                    GROUND_TRUTH_SCHEMA_NAME,
                    "jsonschema",
                    GROUND_TRUTH_JSONSCHEMA,
                );
                let c = self.channel(schema, GROUND_TRUTH_TOPIC, "json")?;
                *self.ground_truth_channel.insert(c)
            }
        };
        self.write(channel, t_ns, json.as_bytes())
    }

    /// Writes one `foxglove.ImageAnnotations` JSON document on `/irbeacon/annotations`.
    pub fn write_annotations(&mut self, t_ns: u64, json: &str) -> Result<(), Error> {
        let channel = match self.annotations_channel {
            Some(c) => c,
            None => {
                let schema = (
                    IMAGE_ANNOTATIONS_SCHEMA_NAME,
                    "jsonschema",
                    IMAGE_ANNOTATIONS_JSONSCHEMA,
                );
                let c = self.channel(schema, ANNOTATIONS_TOPIC, "json")?;
                *self.annotations_channel.insert(c)
            }
        };
        self.write(channel, t_ns, json.as_bytes())
    }

    /// Writes the last chunk, the summary and the footer, and flushes the file.
    pub fn finish(mut self) -> Result<(), Error> {
        self.writer.finish().map_err(|e| self.err(e))?;
        let CaptureWriter { writer, path, .. } = self;
        // The mcap writer leaves flushing to its stream; flush here so that errors surface.
        writer.into_inner().into_inner().map_err(|e| Error::Io {
            path,
            source: e.into_error(),
        })?;
        Ok(())
    }
}
