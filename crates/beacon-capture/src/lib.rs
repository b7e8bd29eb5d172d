//! Capture I/O: camera captures (MCAP, frame folders) read as borrowed frames, and written.
//!
//! A capture is an MCAP file with ROS 2 `sensor_msgs/msg/Image` (`mono8`, CDR) messages, as
//! `contracts.md` §1 fixes it, or a folder of PNG/PGM frames. Readers yield [`Frame`]s that
//! borrow the memory-mapped file (uncompressed chunks) or one reused decompression buffer
//! (lz4/zstd chunks): no pixel data is copied and, in steady state, nothing is allocated per
//! frame. [`CaptureWriter`] writes every MCAP file irbeacon makes, all-ROS 2 (images, ground
//! truth, [`messages`] such as odometry and IMU, and the Foxglove SDK's overlays, poses and
//! fixes as `foxglove_msgs` ([`foxglove_msgs`])); [`ros::read_messages`] reads a topic back
//! decoded.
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

mod cdr;
mod error;
mod folder;
pub mod foxglove_msgs;
mod lz4;
mod mcap_read;
mod mcap_write;
pub mod messages;
pub mod ros;
pub mod schemas;

/// The Foxglove SDK this crate encodes (`foxglove::messages` are the overlay, pose and fix
/// types of the writer): use this re-export to get the same version.
pub use foxglove;

use std::path::Path;

pub use cdr::{encode_image, parse_image, ImageMsg};
pub use folder::{FolderCapture, FolderFrames};
pub use mcap_read::{ChannelInfo, McapCapture, McapFrames};
pub use mcap_write::{CaptureWriter, Compression, WriterOptions};

pub use error::Error;

/// The image topic chosen when the file has it and no `--topic` is given.
pub const DEFAULT_IMAGE_TOPIC: &str = "/camera/image_raw";
/// The schema name of image channels.
pub const IMAGE_SCHEMA_NAME: &str = "sensor_msgs/msg/Image";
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

/// One mono8 image, borrowing its pixels; rows are `step` bytes apart, the first `width` of
/// each row are pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Position in the capture (0-based, in time order).
    pub index: usize,
    /// Capture time in ns (the MCAP `log_time`).
    pub t_ns: u64,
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
    /// A frame view over `data`, checking `step >= width` and `data.len() >= step * height`.
    ///
    /// ```
    /// use beacon_capture::Frame;
    /// let px = [0, 9, 0, 7, 7, 7];
    /// let f = Frame::new_checked(0, 0, 2, 2, 3, &px).unwrap();
    /// assert_eq!(f.row(0), &[0, 9]);
    /// assert_eq!(f.pixel_sum(), 9 + 7 + 7);
    /// assert!(Frame::new_checked(0, 0, 4, 2, 3, &px).is_err()); // step < width
    /// assert!(Frame::new_checked(0, 0, 2, 3, 3, &px).is_err()); // 6 bytes < 3 * 3
    /// ```
    pub fn new_checked(
        index: usize,
        t_ns: u64,
        width: u32,
        height: u32,
        step: u32,
        data: &'a [u8],
    ) -> Result<Frame<'a>, Error> {
        let need = if step < width {
            u64::MAX
        } else {
            u64::from(step) * u64::from(height)
        };
        if need > data.len() as u64 {
            return Err(Error::InvalidFrame {
                index,
                width,
                height,
                step,
                need,
                len: data.len(),
            });
        }
        Ok(Frame {
            index,
            t_ns,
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
/// Sources stop after the first error: once `next_frame` returned `Some(Err(_))` it returns
/// `None`.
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

/// How to open a capture.
#[derive(Default, Clone, Debug)]
pub struct OpenOptions {
    /// The image topic (MCAP); default per contracts §1.
    pub topic: Option<String>,
    /// Read the frames before the cut of a truncated MCAP file instead of failing.
    pub allow_truncated: bool,
    /// Frame rate for folders: frame `i` (in file-name order) is at `i / fps` seconds.
    pub fps: Option<f64>,
}

/// An opened capture of either kind.
#[derive(Debug)]
pub enum Capture {
    /// An MCAP file.
    Mcap(McapCapture),
    /// A folder of PNG/PGM frames.
    Folder(FolderCapture),
}

/// Opens `path`: a folder as a [`FolderCapture`], anything else as an [`McapCapture`].
pub fn open_capture(path: &Path, opts: &OpenOptions) -> Result<Capture, Error> {
    if path.is_dir() {
        FolderCapture::open(path, opts).map(Capture::Folder)
    } else {
        McapCapture::open(path, opts).map(Capture::Mcap)
    }
}

impl Capture {
    /// The frames in time order.
    pub fn frames(&self) -> CaptureFrames<'_> {
        match self {
            Capture::Mcap(c) => CaptureFrames::Mcap(c.frames()),
            Capture::Folder(c) => CaptureFrames::Folder(c.frames()),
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
#[derive(Debug)]
pub enum CaptureFrames<'a> {
    /// Of an MCAP file.
    Mcap(McapFrames<'a>),
    /// Of a folder.
    Folder(FolderFrames<'a>),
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
