//! Frames straight from a V4L2 camera (Linux, feature `v4l2`): [`DeviceFrames`].
//!
//! The device is opened and checked to be a streaming video capture device, a pixel format is
//! negotiated ([`Pixels::PREFERENCE`]: 8-bit grey, else 16-bit grey, else the luma of packed
//! YUV 4:2:2), a size and rate are asked for ([`Request`]) and what the driver granted is told
//! through the caller's [`Notes`]. Frames stream through memory-mapped buffers; a frame's time
//! is the driver's capture timestamp (monotonic clock) when it stamps one, else the time the
//! buffer was received (same clock), moved to the wall clock (ns since the Unix epoch, like a
//! ROS `header.stamp`) by the offset between the two clocks when streaming started: a wall
//! clock stepped later (NTP) does not make frame times jump. Gaps in the driver's sequence
//! numbers count the frames it dropped. Grey frames are read in place in the mapped buffer;
//! the other formats are converted by [`crate::pixels`] into one reused buffer.
//!
//! A buffer the driver flags as corrupt is a bad frame (a recoverable error, as in any
//! capture); the device failing (unplugged) ends the frames like the end of a file, and
//! [`DeviceFrames::take_failure`] tells why afterwards.
//!
//! - `ioctl`: the `unsafe` part, V4L2 streaming I/O with mapped buffers ([`MmapStream`]).
//! - `open`: opening and negotiating ([`DeviceFrames::open`]).
//! - `frames`: the buffers as frames ([`DeviceFrames`], over any [`BufferStream`]).

mod frames;
mod ioctl;
mod open;

pub use self::frames::{BufferStream, DeviceFrames};
pub use self::ioctl::{Dequeued, MmapStream};
use crate::error::fourcc_text;

/// How long a device source waits for a buffer before it looks at its stop flag again, ms.
const POLL_MS: i32 = 100;
/// Mapped buffers asked of the driver: one held while its frame is read, the rest for the
/// driver to fill meanwhile.
const BUFFERS: u32 = 4;
/// Seconds without a frame before a warning that the camera sends none.
const STALL_S: u64 = 5;
/// Bad buffers in a row (and no good one) after which the device counts as failed.
const MAX_BAD_IN_A_ROW: u32 = 200;

/// Where a device source tells a person what the driver granted and what went wrong on the
/// way (dropped frames, a stalled camera): one line a call, the device path in it.
pub type Notes = Box<dyn FnMut(&str) + Send>;

/// A pixel format that frames are read in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pixels {
    /// `GREY`: 8-bit grey.
    Grey,
    /// `Y16 `: 16-bit grey, little-endian, scaled to 8 bit by the running rule of mono16
    /// captures ([`crate::Mono16Scale`]: a 12-bit sensor in a 16-bit container is shifted by
    /// 4).
    Y16,
    /// `Y12 `: 12-bit grey in 16-bit little-endian words, shifted by 4.
    Y12,
    /// `Y10 `: 10-bit grey in 16-bit little-endian words, shifted by 2.
    Y10,
    /// `YUYV`: packed YUV 4:2:2, luma in the even bytes.
    Yuyv,
    /// `UYVY`: packed YUV 4:2:2, luma in the odd bytes.
    Uyvy,
}

impl Pixels {
    /// The formats frames are read in, most preferred first.
    pub const PREFERENCE: [Pixels; 6] = [
        Pixels::Grey,
        Pixels::Y16,
        Pixels::Y12,
        Pixels::Y10,
        Pixels::Yuyv,
        Pixels::Uyvy,
    ];

    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            Pixels::Grey => *b"GREY",
            Pixels::Y16 => *b"Y16 ",
            Pixels::Y12 => *b"Y12 ",
            Pixels::Y10 => *b"Y10 ",
            Pixels::Yuyv => *b"YUYV",
            Pixels::Uyvy => *b"UYVY",
        }
    }

    /// Bytes a pixel takes in a row.
    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Pixels::Grey => 1,
            _ => 2,
        }
    }
}

/// The preferred format among those a device offers (four-character codes), if any.
fn choose_format(offered: &[[u8; 4]]) -> Option<Pixels> {
    Pixels::PREFERENCE
        .into_iter()
        .find(|p| offered.contains(&p.fourcc()))
}

/// The size and rate to ask of a device.
#[derive(Debug, Clone, Copy, Default)]
pub struct Request {
    /// Frame size; without it the device's current one.
    pub size: Option<(u32, u32)>,
    /// Frame rate; without it the device's current one.
    pub fps: Option<f64>,
}

/// The frame geometry a device granted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Geometry {
    /// The pixel format.
    pub pixels: Pixels,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Bytes from one row to the next (`>= width * bytes_per_pixel`).
    pub bytes_per_line: u32,
}

/// What a device delivered, for the end of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceStats {
    /// Buffers received (good and bad).
    pub received: u64,
    /// Good frames handed on.
    pub frames: u64,
    /// Frames the driver dropped (gaps in its sequence numbers).
    pub dropped: u64,
    /// Frames timed by the driver's timestamp (the rest by the receive time).
    pub stamped: u64,
    /// The first frame time, ns.
    pub first_t_ns: Option<u64>,
    /// The last frame time, ns.
    pub last_t_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_are_chosen_in_order_of_preference() {
        assert_eq!(choose_format(&[*b"YUYV", *b"GREY"]), Some(Pixels::Grey));
        assert_eq!(
            choose_format(&[*b"MJPG", *b"Y10 ", *b"Y12 "]),
            Some(Pixels::Y12)
        );
        assert_eq!(choose_format(&[*b"UYVY", *b"Y16 "]), Some(Pixels::Y16));
        assert_eq!(choose_format(&[*b"MJPG", *b"UYVY"]), Some(Pixels::Uyvy));
        assert_eq!(choose_format(&[*b"MJPG", *b"RGB3"]), None);
        assert_eq!(choose_format(&[]), None);
        assert_eq!(fourcc_text([b'Y', 0x01, b' ', b' ']), "Y\\x01");
    }
}
