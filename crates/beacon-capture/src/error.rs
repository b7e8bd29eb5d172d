//! The error type of capture reading and writing.

use std::path::PathBuf;
use std::sync::Arc;

/// Everything that can go wrong reading or writing a capture.
///
/// Errors name the file and, where it applies, the byte offset, the image message index
/// (0-based, in `log_time` order, on the selected topic) and its time (the message's
/// `log_time`: a frame that cannot be parsed has no usable `header.stamp`).
///
/// Errors about one frame ([`Error::is_recoverable`]) let a reader go on with the next frame;
/// [`Error::frame`] gives that frame's index and time.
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

    /// An image message in a chunk that cannot be read (bad CRC, corrupt compression, bad
    /// sizes): every frame of that chunk gives this error, with the chunk's error shared.
    #[error("image message {index} (t {t_ns} ns): {chunk_error}")]
    DamagedChunk {
        /// The image message.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// What is wrong with the chunk ([`Error::BadCrc`], [`Error::Decompress`], ...).
        chunk_error: Arc<Error>,
    },

    /// A message record (image or other) that cannot be found or parsed where the index says
    /// it is.
    #[error("{path}: message record {index} (t {t_ns} ns): {detail}")]
    BadRecord {
        /// The file.
        path: PathBuf,
        /// The message index.
        index: usize,
        /// Its log time (from the message index).
        t_ns: u64,
        /// What is wrong.
        detail: String,
    },

    /// The file changed (shrank, grew or was rewritten) while it was being read.
    #[error("{path}: the capture changed while it was being read: {detail}")]
    Changed {
        /// The file.
        path: PathBuf,
        /// What changed.
        detail: String,
    },

    /// An output path that cannot be written (a folder, a block device, a socket, `-` where
    /// standard output is not offered; see [`crate::outfile`]).
    #[error("{path}: {detail}")]
    BadOutput {
        /// The output path as given.
        path: PathBuf,
        /// Why it is refused.
        detail: String,
    },

    /// A chunk too large to hold in memory, read as a stream of its records, whose frames
    /// cannot be read in bounded time (see [`crate::limits::MAX_CHUNK_CACHE_BYTES`]).
    #[error(
        "{path}: chunk at byte {offset} ({size} bytes uncompressed, more than the {max} bytes \
         held at once) is read as a stream: {detail}"
    )]
    StreamedChunk {
        /// The file.
        path: PathBuf,
        /// Byte offset of the chunk record.
        offset: u64,
        /// Its uncompressed size.
        size: u64,
        /// The memory budget it exceeds.
        max: u64,
        /// What went wrong.
        detail: String,
    },

    /// A size in the file exceeds a stated limit ([`crate::limits`]).
    #[error("{path}: {what} at byte {offset} is {size} bytes, more than the limit of {max}")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What is too large.
        what: &'static str,
        /// Byte offset of the record.
        offset: u64,
        /// The size found.
        size: u64,
        /// The limit.
        max: u64,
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

    /// The selected topic is not a CDR `sensor_msgs/msg/Image` or
    /// `sensor_msgs/msg/CompressedImage` channel.
    #[error(
        "{path}: topic {topic} has schema `{schema}` and message encoding `{message_encoding}`, \
         not sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage in cdr"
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

    /// An image encoding (or CompressedImage format) this reader does not convert.
    #[error(
        "{path}: image message {index} (t {t_ns} ns): image encoding `{encoding}` is not supported \
         (supported: mono8, 8UC1, mono16, 16UC1; CompressedImage png or jpeg)"
    )]
    UnsupportedEncoding {
        /// The file.
        path: PathBuf,
        /// The message index.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// The encoding (or format) the message declares.
        encoding: String,
    },

    /// An image whose geometry or pixel data is unusable (zero or huge size, step too small,
    /// a compressed image that does not decode to grey).
    #[error("{path}: image message {index} (t {t_ns} ns): {detail}")]
    BadImage {
        /// The file.
        path: PathBuf,
        /// The message index.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// What is wrong.
        detail: String,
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
        /// What is wrong: the field, its byte offset and the problem.
        detail: String,
    },

    /// A frame view whose geometry is invalid (zero or above the limits of
    /// [`crate::limits`]) or does not fit its buffer.
    #[error("invalid frame {index} (t {t_ns} ns): {width}x{height} with step {step} over {len} bytes: {detail}")]
    InvalidFrame {
        /// The frame index.
        index: usize,
        /// The frame time.
        t_ns: u64,
        /// Width in pixels.
        width: u32,
        /// Height in rows.
        height: u32,
        /// Row stride in bytes.
        step: u32,
        /// Bytes present.
        len: usize,
        /// What is wrong.
        detail: String,
    },

    /// A frame file of a folder that cannot be used; the folder's other frames still can.
    #[error("{path}: frame {index} (t {t_ns} ns): {detail}")]
    FrameFile {
        /// The frame file.
        path: PathBuf,
        /// The frame index (position in time order).
        index: usize,
        /// The frame time.
        t_ns: u64,
        /// What is wrong (the image decoder's message, a colour type, a size).
        detail: String,
    },

    /// A zstd-compressed file (a file-compressed rosbag2 file) whose stream cannot be
    /// decompressed.
    #[error("{path}: cannot decompress the zstd-compressed file: {detail}")]
    CompressedFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },

    /// A zstd-compressed file that decompresses to more than may be spooled to disk.
    #[error(
        "{path}: decompresses to more than {limit} bytes, the most written to a temporary file \
         in {}{} (at most 64 GiB, leaving 1 GiB free); set TMPDIR to a folder with more \
         room, or decompress it first (`zstd -d`: a bag reads the decompressed file in its place)",
        .dir.display(),
        .free.map(|f| format!(", where {f} bytes were free")).unwrap_or_default()
    )]
    SpoolLimit {
        /// The compressed file.
        path: PathBuf,
        /// The temporary folder.
        dir: PathBuf,
        /// The limit that applied.
        limit: u64,
        /// Free bytes on the temporary folder's disk when decompression started, if known.
        free: Option<u64>,
    },

    /// A sqlite3 storage file (`.db3`) of a rosbag2 bag that cannot be read.
    #[error("{path}: sqlite3 bag storage: {detail}")]
    BadDb3 {
        /// The file.
        path: PathBuf,
        /// What is wrong (SQLite's message, a missing table, a bad value).
        detail: String,
    },

    /// A rosbag2 folder whose `metadata.yaml` cannot be used.
    #[error("{path}: {detail}")]
    BadBag {
        /// The `metadata.yaml` file (or the folder).
        path: PathBuf,
        /// What is wrong.
        detail: String,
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

    /// A camera device path where there is nothing.
    #[error("{path}: no such device ({})", video_devices(.present))]
    NoDevice {
        /// The path given.
        path: PathBuf,
        /// The video devices (`/dev/video*`) this machine has.
        present: Vec<PathBuf>,
    },

    /// A camera device path that is no character device (a file, a folder).
    #[error(
        "{path}: not a V4L2 device: it is {what} (cameras are character devices such as \
         /dev/video0; {})", video_devices(.present)
    )]
    NotACharDevice {
        /// The path given.
        path: PathBuf,
        /// What it is instead (`a regular file`, `a folder`, ...).
        what: &'static str,
        /// The video devices (`/dev/video*`) this machine has.
        present: Vec<PathBuf>,
    },

    /// A character device that does not answer V4L2's `VIDIOC_QUERYCAP`.
    #[error("{path}: not a V4L2 device (it does not answer VIDIOC_QUERYCAP: {cause})")]
    NotV4l2 {
        /// The device.
        path: PathBuf,
        /// The error of the query.
        cause: std::io::Error,
    },

    /// A camera device this user may not open.
    #[error(
        "{path}: cannot open the device: permission denied (cameras usually belong to the \
         `video` group: add the user to it)"
    )]
    DevicePermission {
        /// The device.
        path: PathBuf,
    },

    /// A camera device held by another program.
    #[error("{path}: {what}: the device is busy (another program is using the camera?)")]
    DeviceBusy {
        /// The device.
        path: PathBuf,
        /// What could not be done.
        what: &'static str,
    },

    /// A request to a camera device (an ioctl, opening it) that failed.
    #[error("{path}: {what}: {cause}")]
    DeviceIo {
        /// The device.
        path: PathBuf,
        /// What could not be done (`cannot set the capture format`, `VIDIOC_QUERYCAP`, ...).
        what: &'static str,
        /// The error of the request.
        cause: std::io::Error,
    },

    /// A camera device that works but whose capture cannot be read (not a single-planar
    /// streaming capture device, a format or geometry the driver granted that is unusable).
    #[error("{path}: {detail}")]
    DeviceUnusable {
        /// The device.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },

    /// A camera device that offers none of the pixel formats frames can be read in.
    #[error(
        "{path}: the device offers none of the pixel formats decode reads ({}); it offers: {}. \
         Convert with ffmpeg instead: ffmpeg -f v4l2 -i {path} -pix_fmt gray -f rawvideo - | \
         irbeacon decode - --size WxH --fps F",
        fourcc_list(.readable), if .offered.is_empty() { "no format at all".into() }
        else { fourcc_list(.offered) }
    )]
    NoPixelFormat {
        /// The device.
        path: PathBuf,
        /// The four-character codes the device offers.
        offered: Vec<[u8; 4]>,
        /// The codes that could be read, most preferred first.
        readable: Vec<[u8; 4]>,
    },

    /// A frame rate to ask of a camera outside what can be asked.
    #[error("{path}: --fps {fps} is not a frame rate from 0.001 to 10000")]
    DeviceFps {
        /// The device.
        path: PathBuf,
        /// The rate asked for.
        fps: f64,
    },

    /// A camera device that failed while streaming (unplugged, or only bad buffers): the end
    /// of its frames.
    #[error("{path}: the device failed: {detail}")]
    DeviceFailed {
        /// The device.
        path: PathBuf,
        /// What failed (the request and the system's error).
        detail: String,
    },
}

impl Error {
    /// Whether the error concerns one frame only, so that a reader can skip that frame and go
    /// on with the next (bad CDR, unsupported encoding, short or unusable pixel data, a damaged
    /// chunk's frames, a bad frame file). File-level errors (bad magic, unreadable summary,
    /// truncation, I/O, a file that changed) are not recoverable: the source ends after them.
    pub fn is_recoverable(&self) -> bool {
        self.frame().is_some()
    }

    /// The index and time (ns) of the frame a recoverable error is about.
    pub fn frame(&self) -> Option<(usize, u64)> {
        match self {
            Error::DamagedChunk { index, t_ns, .. }
            | Error::BadRecord { index, t_ns, .. }
            | Error::UnsupportedEncoding { index, t_ns, .. }
            | Error::BadImage { index, t_ns, .. }
            | Error::ShortData { index, t_ns, .. }
            | Error::BadCdr { index, t_ns, .. }
            | Error::InvalidFrame { index, t_ns, .. }
            | Error::FrameFile { index, t_ns, .. } => Some((*index, *t_ns)),
            _ => None,
        }
    }
}

fn list_or_none(items: &[String]) -> String {
    if items.is_empty() {
        "none".to_string()
    } else {
        items.join(", ")
    }
}

/// The video devices of a machine, for messages.
fn video_devices(found: &[PathBuf]) -> String {
    if found.is_empty() {
        "this machine has no /dev/video* device".into()
    } else {
        let names: Vec<String> = found.iter().map(|p| p.display().to_string()).collect();
        format!("video devices here: {}", names.join(", "))
    }
}

/// A four-character code as text, trailing blanks dropped and other bytes escaped.
pub(crate) fn fourcc_text(code: [u8; 4]) -> String {
    let s: String = code
        .iter()
        .flat_map(|&b| std::ascii::escape_default(b))
        .map(char::from)
        .collect();
    s.trim_end().to_string()
}

fn fourcc_list(codes: &[[u8; 4]]) -> String {
    codes
        .iter()
        .map(|&c| fourcc_text(c))
        .collect::<Vec<_>>()
        .join(", ")
}
