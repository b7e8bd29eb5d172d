//! Capture I/O: camera captures (MCAP, rosbag2 folders, frame folders) read as borrowed
//! frames, and written.
//!
//! A capture is an MCAP file with ROS 2 `sensor_msgs/msg/Image` or
//! `sensor_msgs/msg/CompressedImage` (CDR) messages, as `contracts.md` §1 fixes it, a rosbag2
//! folder (`metadata.yaml` and its `.mcap` or sqlite3 `.db3` files, split or not, compressed
//! whole or message by message with zstd, read as one capture), or a folder of PNG/PGM
//! frames. Readers yield 8-bit grey [`Frame`]s that borrow one reused buffer: the chunk as read
//! (`mono8`/`8UC1`), or a conversion buffer (`mono16`/`16UC1`, scaled by the rule of
//! [`Mono16Scale`]; PNG/JPEG, whose decoder allocates its working state per image). In steady
//! state nothing else is allocated per frame. [`CaptureWriter`] writes every MCAP file irbeacon
//! makes, all-ROS 2 (images, ground truth, [`messages`] such as odometry and IMU, and the
//! Foxglove SDK's overlays, poses and fixes as `foxglove_msgs` ([`foxglove_msgs`]));
//! [`ros::read_messages`] reads a topic back decoded.
//!
//! Live sources are [`FrameSource`]s too: [`RawFrames`] cuts raw 8-bit grey frames of a known
//! size and rate from a byte stream (`decode -`), and `v4l2::DeviceFrames` (Linux, feature
//! `v4l2`, on by default) streams a V4L2 camera, its 16-bit and YUV 4:2:2 formats converted
//! by the same pixel rules as captures. Both end at a stop flag their caller sets.
//!
//! # Time
//! A frame's time ([`Frame::t_ns`]) is the image's `header.stamp` when it is non-zero, else the
//! MCAP `log_time` ([`TimeSource::Stamp`], the default); [`TimeSource::Log`] (`--time log`)
//! always takes `log_time`. Frames come in `log_time` order either way, so frame times may
//! repeat or go backwards: they are passed on as they are ([`TimeOrder`] counts them).
//!
//! # Bad input
//! Every size read from a file is checked against the bytes present and the maxima of
//! [`limits`] before anything is reserved. A problem with one frame (bad CDR, unsupported
//! encoding, short data, a damaged chunk's frames, a bad frame file) is an error for which
//! [`Error::is_recoverable`] is true: the source goes on with the next frame at the next call,
//! so a caller may skip and count it or stop (strict use). Any other error ends the source.
//! Files are read with `pread`, never mapped: a capture that changes while it is read gives
//! [`Error::Changed`], not SIGBUS; pipes and other special files are read into memory as the
//! data arrives, up to [`limits::MAX_STREAM_BYTES`].
//!
//! ```
//! use beacon_capture::{CaptureWriter, FrameSource, McapCapture, OpenOptions, WriterOptions};
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("tiny.mcap");
//! let mut w = CaptureWriter::create(&path, &WriterOptions::default())?;
//! // A 3x2 frame with one byte of row padding.
//! w.write_frame(10_000_000, 3, 2, 4, &[1, 2, 3, 0, 4, 5, 6, 0])?;
//! w.finish()?;
//!
//! let cap = McapCapture::open(&path, &OpenOptions::default())?;
//! let mut frames = cap.frames();
//! let f = frames.next_frame().unwrap()?;
//! assert_eq!((f.t_ns, f.width, f.height, f.step), (10_000_000, 3, 2, 4));
//! assert_eq!(f.row(1), &[4, 5, 6]);
//! assert!(frames.next_frame().is_none());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![deny(missing_docs)]

mod bag;
mod cdr;
mod error;
mod folder;
pub mod foxglove_msgs;
mod image_msg;
pub mod limits;
mod lz4;
mod mcap_index;
mod mcap_read;
mod mcap_records;
mod mcap_write;
mod message_zstd;
pub mod messages;
mod metadata_yaml;
pub mod outfile;
mod pixels;
mod raw;
pub mod read_ahead;
pub mod ros;
pub mod schemas;
mod source;
mod sqlite;
mod unpack;
#[cfg(all(feature = "v4l2", target_os = "linux"))]
pub mod v4l2;

/// The Foxglove SDK this crate encodes (`foxglove::messages` are the overlay, pose and fix
/// types of the writer): use this re-export to get the same version.
pub use foxglove;

use std::path::Path;

pub use folder::{FolderCapture, FolderFrames, FolderHeaders};
pub use image_msg::{
    encode_image, parse_compressed_image, parse_image, CompressedImageMsg, ImageMsg,
};
pub use mcap_read::{ChannelInfo, McapCapture, McapFrames, McapHeaders};
pub use mcap_write::{CaptureWriter, Compression, WriterOptions};
pub use pixels::Mono16Scale;
pub use raw::RawFrames;

pub use error::Error;

/// The image topic chosen when the file has it and no `--topic` is given.
pub const DEFAULT_IMAGE_TOPIC: &str = "/camera/image_raw";
/// The schema name of image channels.
pub const IMAGE_SCHEMA_NAME: &str = "sensor_msgs/msg/Image";
/// The schema name of compressed image channels (PNG or JPEG data).
pub const COMPRESSED_IMAGE_SCHEMA_NAME: &str = "sensor_msgs/msg/CompressedImage";
/// The ground-truth topic the simulator writes.
pub const GROUND_TRUTH_TOPIC: &str = "/irbeacon/ground_truth";
/// The overlay topic `decode --annotate` writes.
pub const ANNOTATIONS_TOPIC: &str = "/irbeacon/annotations";
/// The topic of the localizer's `foxglove_msgs/msg/PoseInFrame` poses.
pub const POSE_TOPIC: &str = "/irbeacon/pose";
/// The topic of the localizer's `foxglove_msgs/msg/LocationFix` geodetic fixes.
pub const LOCATION_TOPIC: &str = "/irbeacon/location";
/// The usual topic of `nav_msgs/msg/Odometry` (wheel odometry).
pub const DEFAULT_ODOMETRY_TOPIC: &str = "/odom";
/// The usual topic of `sensor_msgs/msg/Imu`.
pub const DEFAULT_IMU_TOPIC: &str = "/imu/data";
/// The usual topic of `sensor_msgs/msg/NavSatFix` (GNSS receiver drivers publish `/fix`).
pub const DEFAULT_FIX_TOPIC: &str = "/fix";
/// The usual topic of the camera's `sensor_msgs/msg/CameraInfo`.
pub const DEFAULT_CAMERA_INFO_TOPIC: &str = "/camera/camera_info";

/// One 8-bit grey image, borrowing its pixels; rows are `step` bytes apart, the first `width`
/// of each row are pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Position in the capture (0-based, in `log_time` order).
    pub index: usize,
    /// Frame time in ns: `header.stamp` when non-zero, else the MCAP `log_time` (see
    /// [`TimeSource`]); for frame folders, the time from the file name or `--fps`.
    pub t_ns: u64,
    /// The MCAP `log_time` (receive time in recorded bags); equal to `t_ns` for folders.
    pub log_time_ns: u64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from one row to the next (`>= width`).
    pub step: u32,
    /// At least `step * height` bytes.
    pub data: &'a [u8],
}

impl<'a> Frame<'a> {
    /// A frame view over `data` (`log_time_ns` = `t_ns`), checking that the size is at least
    /// 1x1 and within [`limits::MAX_SIDE`] and [`limits::MAX_PIXELS`], `step >= width` and
    /// `data.len() >= step * height`. So no consumer ever sizes a buffer from an absurd header.
    ///
    /// ```
    /// use beacon_capture::Frame;
    /// let px = [0, 9, 0, 7, 7, 7];
    /// let f = Frame::new_checked(0, 0, 2, 2, 3, &px).unwrap();
    /// assert_eq!(f.row(0), &[0, 9]);
    /// assert_eq!(f.pixel_sum(), 9 + 7 + 7);
    /// assert!(Frame::new_checked(0, 0, 4, 2, 3, &px).is_err()); // step < width
    /// assert!(Frame::new_checked(0, 0, 2, 3, 3, &px).is_err()); // 6 bytes < 3 * 3
    /// assert!(Frame::new_checked(0, 0, 0, u32::MAX, 0, &[]).is_err()); // no pixels
    /// assert!(Frame::new_checked(0, 0, 70_000, 1, 70_000, &[0; 70_000]).is_err()); // too wide
    /// ```
    pub fn new_checked(
        index: usize,
        t_ns: u64,
        width: u32,
        height: u32,
        step: u32,
        data: &'a [u8],
    ) -> Result<Frame<'a>, Error> {
        Frame::checked(index, t_ns, t_ns, width, height, step, data)
    }

    /// [`Frame::new_checked`] with a `log_time_ns` of its own.
    pub fn checked(
        index: usize,
        t_ns: u64,
        log_time_ns: u64,
        width: u32,
        height: u32,
        step: u32,
        data: &'a [u8],
    ) -> Result<Frame<'a>, Error> {
        let invalid = |detail: String| Error::InvalidFrame {
            index,
            t_ns,
            width,
            height,
            step,
            len: data.len(),
            detail,
        };
        limits::check_size(width, height).map_err(invalid)?;
        if step < width {
            return Err(invalid("step smaller than width".into()));
        }
        let need = u64::from(step) * u64::from(height);
        if need > data.len() as u64 {
            return Err(invalid(format!("needs {need} bytes")));
        }
        Ok(Frame {
            index,
            t_ns,
            log_time_ns,
            width,
            height,
            step,
            data,
        })
    }

    /// Row `y`: exactly `width` bytes.
    ///
    /// # Panics
    /// If `y >= height` (like slice indexing), or if the fields were changed after
    /// [`Frame::new_checked`] so that they no longer fit `data`.
    pub fn row(&self, y: u32) -> &'a [u8] {
        assert!(
            y < self.height,
            "row {y} of a frame with {} rows",
            self.height
        );
        let start = y as usize * self.step as usize;
        &self.data[start..start + self.width as usize]
    }

    /// Iterates over the rows (each `width` bytes).
    pub fn rows(&self) -> impl ExactSizeIterator<Item = &'a [u8]> + '_ {
        (0..self.height).map(move |y| self.row(y))
    }

    /// The sum of all pixel values, row padding excluded.
    pub fn pixel_sum(&self) -> u64 {
        self.rows()
            .map(|r| r.iter().map(|&p| u64::from(p)).sum::<u64>())
            .sum()
    }
}

/// A source of frames in time order: MCAP captures, frame folders, the simulator.
///
/// After an error `e` for which [`Error::is_recoverable`] holds (a bad frame, named by
/// [`Error::frame`]), the next call goes on with the next frame; after any other error the
/// source returns `None`. A strict consumer stops at the first error; a tolerant one skips
/// and counts recoverable errors.
pub trait FrameSource {
    /// The next frame, borrowed until the next call; `None` at the end.
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>>;

    /// How many frames the source yields in all (from its start), when known; for progress bars.
    fn len_hint(&self) -> Option<usize> {
        None
    }
}

impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        (**self).next_frame()
    }

    fn len_hint(&self) -> Option<usize> {
        (**self).len_hint()
    }
}

/// Which clock gives a frame's time ([`Frame::t_ns`]).
#[derive(Default, Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeSource {
    /// `header.stamp` (the exposure time the camera driver stamped) when it is non-zero, else
    /// the MCAP `log_time` (contracts §1).
    #[default]
    Stamp,
    /// Always the MCAP `log_time` (`--time log`); in recorded ROS 2 bags the receive time.
    Log,
}

impl std::str::FromStr for TimeSource {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "stamp" => Ok(TimeSource::Stamp),
            "log" => Ok(TimeSource::Log),
            other => Err(format!("unknown time source `{other}` (stamp or log)")),
        }
    }
}

/// Frame times that went backwards or repeated, as a reader yields them (frames are in
/// `log_time` order, stamps need not be).
#[derive(Default, Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimeOrder {
    /// Frames whose time is earlier than the previous frame's.
    pub backwards: u64,
    /// Frames whose time equals the previous frame's.
    pub repeated: u64,
    last: Option<u64>,
}

impl TimeOrder {
    /// Takes the next frame time.
    pub fn see(&mut self, t_ns: u64) {
        match self.last {
            Some(l) if t_ns < l => self.backwards += 1,
            Some(l) if t_ns == l => self.repeated += 1,
            _ => {}
        }
        self.last = Some(t_ns);
    }
}

/// How pixels are stored in a capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelEncoding {
    /// 8-bit grey (`mono8`, `8UC1`), or an 8-bit grey frame file.
    Mono8,
    /// 16-bit grey (`mono16`, `16UC1`), scaled to 8 bit ([`Mono16Scale`]).
    Mono16 {
        /// `is_bigendian` of the message.
        big_endian: bool,
    },
    /// A PNG (`CompressedImage`, or a frame file), 8- or 16-bit grey.
    Png,
    /// A JPEG (`CompressedImage`), grey.
    Jpeg,
    /// A PGM/PNM frame file, 8- or 16-bit grey.
    Pnm,
}

impl std::fmt::Display for PixelEncoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            PixelEncoding::Mono8 => "mono8",
            PixelEncoding::Mono16 { big_endian: false } => "mono16 (little endian)",
            PixelEncoding::Mono16 { big_endian: true } => "mono16 (big endian)",
            PixelEncoding::Png => "png",
            PixelEncoding::Jpeg => "jpeg",
            PixelEncoding::Pnm => "pnm",
        })
    }
}

/// What a frame is, without its pixels ([`Capture::frame_headers`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameHeader {
    /// Position in the capture (as [`Frame::index`]).
    pub index: usize,
    /// Frame time (as [`Frame::t_ns`]).
    pub t_ns: u64,
    /// The MCAP `log_time` (as [`Frame::log_time_ns`]).
    pub log_time_ns: u64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from one row to the next as stored (`width` for compressed images and files).
    pub step: u32,
    /// How the pixels are stored.
    pub encoding: PixelEncoding,
}

/// How to open a capture.
#[derive(Default, Clone, Debug)]
pub struct OpenOptions {
    /// The image topic (MCAP); default per contracts §1.
    pub topic: Option<String>,
    /// Read the frames before the cut of a truncated MCAP file instead of failing.
    pub allow_truncated: bool,
    /// Frame rate for folders: frame `i` (in file-name order) is at `i / fps` seconds.
    pub fps: Option<f64>,
    /// Which clock gives frame times (MCAP): `header.stamp` (default) or `log_time`.
    pub time: TimeSource,
}

/// An opened capture of either kind.
#[derive(Debug)]
pub enum Capture {
    /// An MCAP file (or a lone sqlite3 `.db3` file), or a rosbag2 folder of them.
    Mcap(McapCapture),
    /// A folder of PNG/PGM frames.
    Folder(FolderCapture),
}

/// Opens `path`: a rosbag2 folder (one with `metadata.yaml`, or with `.mcap`/`.db3` files and
/// no frame images) as an [`McapCapture`] of its files, another folder as a [`FolderCapture`],
/// anything else as an [`McapCapture`] (an MCAP file, a sqlite3 `.db3` file, either one
/// compressed whole with zstd).
pub fn open_capture(path: &Path, opts: &OpenOptions) -> Result<Capture, Error> {
    if path.is_dir() {
        if bag::is_bag(path) {
            McapCapture::open_bag(path, opts).map(Capture::Mcap)
        } else {
            FolderCapture::open(path, opts).map(Capture::Folder)
        }
    } else {
        McapCapture::open(path, opts).map(Capture::Mcap)
    }
}

impl Capture {
    /// The frames in time order.
    pub fn frames(&self) -> CaptureFrames<'_> {
        self.frames_from(0)
    }

    /// The frames from frame `start` on, reading only what those frames need
    /// ([`McapCapture::frames_from`], [`FolderCapture::frames_from`]).
    pub fn frames_from(&self, start: usize) -> CaptureFrames<'_> {
        match self {
            Capture::Mcap(c) => CaptureFrames::Mcap(c.frames_from(start)),
            Capture::Folder(c) => CaptureFrames::Folder(c.frames_from(start)),
        }
    }

    /// The frame headers in time order, without decoding pixels where that can be avoided
    /// ([`McapCapture::frame_headers`], [`FolderCapture::frame_headers`]); errors as for
    /// [`Capture::frames`].
    pub fn frame_headers(&self) -> Box<dyn Iterator<Item = Result<FrameHeader, Error>> + '_> {
        match self {
            Capture::Mcap(c) => Box::new(c.frame_headers()),
            Capture::Folder(c) => Box::new(c.frame_headers()),
        }
    }

    /// `mcap`, `sqlite3` (a lone `.db3` file), `rosbag2` or `folder`.
    pub fn kind(&self) -> &'static str {
        match self {
            Capture::Mcap(c) if c.path().is_dir() => "rosbag2",
            Capture::Mcap(c) if c.storage().starts_with("sqlite3") => "sqlite3",
            Capture::Mcap(_) => "mcap",
            Capture::Folder(_) => "folder",
        }
    }

    /// The number of frames (image messages for MCAP, files for folders).
    pub fn frame_count(&self) -> Option<usize> {
        match self {
            Capture::Mcap(c) => c.frame_count(),
            Capture::Folder(c) => Some(c.frame_count()),
        }
    }

    /// The file or folder.
    pub fn path(&self) -> &Path {
        match self {
            Capture::Mcap(c) => c.path(),
            Capture::Folder(c) => c.path(),
        }
    }

    /// The image topic of an MCAP capture; `None` for folders.
    pub fn topic(&self) -> Option<&str> {
        match self {
            Capture::Mcap(c) => Some(c.topic()),
            Capture::Folder(_) => None,
        }
    }
}

/// The frames of a [`Capture`].
// One value per pass over a capture: its size does not matter, an extra allocation would.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum CaptureFrames<'a> {
    /// Of an MCAP file.
    Mcap(McapFrames<'a>),
    /// Of a folder.
    Folder(FolderFrames<'a>),
}

impl CaptureFrames<'_> {
    /// Backwards and repeated frame times among the frames yielded so far.
    pub fn time_order(&self) -> TimeOrder {
        match self {
            CaptureFrames::Mcap(f) => f.time_order(),
            CaptureFrames::Folder(f) => f.time_order(),
        }
    }
}

impl FrameSource for CaptureFrames<'_> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        match self {
            CaptureFrames::Mcap(f) => f.next_frame(),
            CaptureFrames::Folder(f) => f.next_frame(),
        }
    }

    fn len_hint(&self) -> Option<usize> {
        match self {
            CaptureFrames::Mcap(f) => f.len_hint(),
            CaptureFrames::Folder(f) => f.len_hint(),
        }
    }
}
