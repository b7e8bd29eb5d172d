//! The error type of capture reading and writing.

use std::path::PathBuf;

/// Everything that can go wrong reading or writing a capture.
///
/// Errors name the file and, where it applies, the byte offset, the image message index
/// (0-based, in `log_time` order, on the selected topic) and its time.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An I/O error on a named file.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },

    /// The file does not start with the MCAP magic bytes.
    #[error("{path}: not an MCAP file (bad magic: the file does not start with \\x89MCAP0\\r\\n)")]
    NotMcap {
        /// The file.
        path: PathBuf,
    },

    /// The file ends before the MCAP footer, or a record runs past the end of the file.
    #[error(
        "{path}: the file is truncated ({detail} at byte {offset}); \
         pass --allow-truncated (OpenOptions::allow_truncated) to read the frames before the cut"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Where the truncation shows (the start of the incomplete record, or the file length).
        offset: u64,
        /// What is incomplete.
        detail: String,
    },

    /// A CRC stored in the file does not match the bytes it covers.
    #[error(
        "{path}: bad CRC of {what} at byte {offset}: stored {stored:08x}, computed {computed:08x}"
    )]
    BadCrc {
        /// The file.
        path: PathBuf,
        /// What the CRC covers (`chunk`, `summary section`).
        what: &'static str,
        /// Byte offset of the record the CRC belongs to.
        offset: u64,
        /// The CRC in the file.
        stored: u32,
        /// The CRC of the bytes as read.
        computed: u32,
    },

    /// An MCAP record that cannot be parsed (bad lengths, bad strings, bad index).
    #[error("{path}: malformed MCAP {what} at byte {offset}: {detail}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// The kind of record or structure.
        what: &'static str,
        /// Byte offset in the file (for records inside a chunk: of the chunk record).
        offset: u64,
        /// What is wrong.
        detail: String,
    },

    /// A chunk uses a compression this reader does not support.
    #[error("{path}: chunk at byte {offset} uses unsupported compression `{compression}` (supported: none, lz4, zstd)")]
    UnsupportedCompression {
        /// The file.
        path: PathBuf,
        /// Byte offset of the chunk record.
        offset: u64,
        /// The compression named in the chunk.
        compression: String,
    },

    /// A chunk could not be decompressed.
    #[error("{path}: cannot decompress {compression} chunk at byte {offset}: {detail}")]
    Decompress {
        /// The file.
        path: PathBuf,
        /// Byte offset of the chunk record.
        offset: u64,
        /// The chunk's compression.
        compression: &'static str,
        /// What went wrong.
        detail: String,
    },

    /// A chunk that cannot be read (bad CRC, corrupt compression), met at this image message.
    #[error("image message {index} (t {t_ns} ns): {chunk_error}")]
    DamagedChunk {
        /// The first message of the chunk group being loaded.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// What is wrong with the chunk ([`Error::BadCrc`], [`Error::Decompress`], ...).
        chunk_error: Box<Error>,
    },

    /// No channel of the capture carries `sensor_msgs/msg/Image`.
    #[error("{path}: no sensor_msgs/msg/Image channel (channels: {})", list_or_none(.channels))]
    NoImageTopic {
        /// The file.
        path: PathBuf,
        /// All channel topics with their schema names.
        channels: Vec<String>,
    },

    /// Several image channels and no `--topic` to pick one.
    #[error(
        "{path}: several sensor_msgs/msg/Image channels and none is /camera/image_raw; \
         pick one with --topic: {}", .candidates.join(", ")
    )]
    AmbiguousTopic {
        /// The file.
        path: PathBuf,
        /// The image topics.
        candidates: Vec<String>,
    },

    /// The requested topic does not exist.
    #[error("{path}: no channel with topic {topic} (image topics: {})", list_or_none(.image_topics))]
    UnknownTopic {
        /// The file.
        path: PathBuf,
        /// The requested topic.
        topic: String,
        /// The image topics that do exist.
        image_topics: Vec<String>,
    },

    /// The selected topic is not a CDR `sensor_msgs/msg/Image` channel.
    #[error(
        "{path}: topic {topic} has schema `{schema}` and message encoding `{message_encoding}`, \
         not sensor_msgs/msg/Image in cdr"
    )]
    NotAnImageTopic {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// Its schema name (empty when it has none).
        schema: String,
        /// Its message encoding.
        message_encoding: String,
    },

    /// An image is not `mono8`.
    #[error(
        "{path}: image message {index} (t {t_ns} ns): image encoding `{encoding}` is not `mono8`"
    )]
    NotMono8 {
        /// The file.
        path: PathBuf,
        /// The message index.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// The encoding the message declares.
        encoding: String,
    },

    /// An image's pixel data is shorter than `step * height`.
    #[error(
        "{path}: image message {index} (t {t_ns} ns): data shorter than step*height \
         ({len} bytes < {step} * {height})"
    )]
    ShortData {
        /// The file.
        path: PathBuf,
        /// The message index.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// Bytes of pixel data present.
        len: usize,
        /// Row stride declared.
        step: u32,
        /// Rows declared.
        height: u32,
    },

    /// An image message whose CDR serialisation cannot be parsed.
    #[error("{path}: image message {index} (t {t_ns} ns): bad CDR: {detail}")]
    BadCdr {
        /// The file.
        path: PathBuf,
        /// The message index.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// What is wrong.
        detail: &'static str,
    },

    /// A frame view whose geometry does not fit its buffer.
    #[error("invalid frame {index}: {width}x{height} with step {step} needs {need} bytes, buffer has {len}")]
    InvalidFrame {
        /// The frame index.
        index: usize,
        /// Width in pixels.
        width: u32,
        /// Height in rows.
        height: u32,
        /// Row stride in bytes.
        step: u32,
        /// Bytes needed (`step * height`, or `u64::MAX` when `step < width`).
        need: u64,
        /// Bytes present.
        len: usize,
    },

    /// A topic asked for by name that the capture does not have.
    #[error("{path}: no channel with topic {topic} (topics: {})", list_or_none(.topics))]
    MissingTopic {
        /// The file.
        path: PathBuf,
        /// The requested topic.
        topic: String,
        /// All topics of the file.
        topics: Vec<String>,
    },

    /// A message on a JSON channel is not UTF-8 text.
    #[error("{path}: message {index} on {topic} (t {t_ns} ns) is not UTF-8 text")]
    NotText {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message index on that topic.
        index: usize,
        /// Its log time.
        t_ns: u64,
    },

    /// A frame folder holds no PNG/PGM files.
    #[error("{path}: no .png/.pgm/.pnm frames in this folder")]
    EmptyFolder {
        /// The folder.
        path: PathBuf,
    },

    /// A frame file's name is not a timestamp and no frame rate was given.
    #[error(
        "{path}: file name is not a timestamp (expected nanoseconds like 1700000000010000000.png \
         or seconds like 1700000000.01.png); give --fps to time frames by their order"
    )]
    NoTimestamp {
        /// The frame file.
        path: PathBuf,
    },

    /// Two frame files carry the same timestamp.
    #[error("{path}: same timestamp {t_ns} ns as {other}")]
    DuplicateTimestamp {
        /// The frame file.
        path: PathBuf,
        /// The other file.
        other: PathBuf,
        /// The shared timestamp.
        t_ns: u64,
    },

    /// A frame rate that is not a positive finite number.
    #[error("bad frame rate {fps}: must be a positive number of frames per second")]
    BadFps {
        /// The rate given.
        fps: f64,
    },

    /// A frame image that cannot be decoded.
    #[error("{path}")]
    Image {
        /// The frame file.
        path: PathBuf,
        /// The decoder's error.
        source: image::ImageError,
    },

    /// A frame image that is not 8-bit grey.
    #[error("{path}: frame is {color} ({width}x{height}), not 8-bit grey (L8)")]
    NotGray8 {
        /// The frame file.
        path: PathBuf,
        /// The colour type found.
        color: String,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },

    /// A frame whose size differs from the first frame of its folder.
    #[error("{path}: frame is {width}x{height}, the folder's first frame is {first_width}x{first_height}")]
    FrameSizeMismatch {
        /// The frame file.
        path: PathBuf,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// The first frame's width.
        first_width: u32,
        /// The first frame's height.
        first_height: u32,
    },

    /// A frame handed to the writer that is not well formed.
    #[error("{path}: cannot write frame at t {t_ns} ns: {detail}")]
    BadWriteFrame {
        /// The file being written.
        path: PathBuf,
        /// The frame time.
        t_ns: u64,
        /// What is wrong.
        detail: String,
    },

    /// A message that cannot be written (does not fit its ROS type, or the topic has another).
    #[error("{path}: cannot write message on {topic} at t {t_ns} ns: {detail}")]
    BadWriteMessage {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's log time.
        t_ns: u64,
        /// What is wrong.
        detail: String,
    },

    /// A message of a topic that does not decode as its type.
    #[error("{path}: message {index} on {topic} (log time {t_ns} ns): {detail}")]
    BadMessage {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The message's position on the topic (0-based, log-time order).
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// What is wrong (type, field, byte offset).
        detail: String,
    },

    /// A topic read as one message type carries another.
    #[error("{path}: topic {topic} carries {found}, not {expected}")]
    WrongMessageType {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
        /// The type asked for.
        expected: &'static str,
        /// The channel's schema name (and message encoding).
        found: String,
    },

    /// Several topics carry the message type and none was chosen.
    #[error("{path}: several {msg_type} topics ({}); choose one", .topics.join(", "))]
    AmbiguousMessageTopic {
        /// The file.
        path: PathBuf,
        /// The type.
        msg_type: &'static str,
        /// The topics that carry it.
        topics: Vec<String>,
    },

    /// The MCAP writer failed.
    #[error("{path}: writing MCAP: {source}")]
    McapWrite {
        /// The file being written.
        path: PathBuf,
        /// The writer's error.
        source: mcap::McapError,
    },
}

fn list_or_none(items: &[String]) -> String {
    if items.is_empty() {
        "none".to_string()
    } else {
        items.join(", ")
    }
}
