//! V4L2 streaming I/O with memory-mapped buffers, each dequeued with its timestamp, flags and
//! sequence number (`linuxvideo` 0.3 negotiates the format but its stream hides those), the
//! wait for a filled buffer, and the monotonic clock that camera timestamps are on.
//!
//! The structures mirror `linux/videodev2.h`; their sizes (so the ioctl numbers, which encode
//! them) and field offsets are checked against the kernel ABI in the tests.

#![allow(unsafe_code)] // ioctl, mmap, munmap, clock_gettime: each use says why it is sound.

use std::ffi::c_void;
use std::io;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd};

use uoctl::{Ioctl, _IOW, _IOWR};

/// `V4L2_BUF_TYPE_VIDEO_CAPTURE`.
const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
/// `V4L2_MEMORY_MMAP`.
const MEMORY_MMAP: u32 = 1;
/// `V4L2_BUF_FLAG_ERROR`: the driver says the buffer's data may be corrupt.
const BUF_FLAG_ERROR: u32 = 0x0040;
/// `V4L2_BUF_FLAG_TIMESTAMP_MASK` and its `MONOTONIC` value (`UNKNOWN` is 0, `COPY` is a
/// time an application gave an output buffer, not the camera's).
const BUF_FLAG_TIMESTAMP_MASK: u32 = 0xe000;
const BUF_FLAG_TIMESTAMP_MONOTONIC: u32 = 0x2000;

/// `struct v4l2_requestbuffers`.
#[allow(dead_code)] // Fields the kernel reads or writes but this module does not use.
#[repr(C)]
struct RequestBuffers {
    count: u32,
    type_: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

/// `struct v4l2_timecode`.
#[allow(dead_code)] // Fields the kernel reads or writes but this module does not use.
#[repr(C)]
#[derive(Clone, Copy)]
struct Timecode {
    type_: u32,
    flags: u32,
    frames: u8,
    seconds: u8,
    minutes: u8,
    hours: u8,
    userbits: [u8; 4],
}

/// The `m` union of `struct v4l2_buffer` (only `offset` is used, for mmap buffers).
#[allow(dead_code)] // Fields the kernel reads or writes but this module does not use.
#[repr(C)]
#[derive(Clone, Copy)]
union BufferLocation {
    offset: u32,
    userptr: libc::c_ulong,
    planes: *mut c_void,
    fd: i32,
}

/// `struct v4l2_buffer`.
#[allow(dead_code)] // Fields the kernel reads or writes but this module does not use.
#[repr(C)]
#[derive(Clone, Copy)]
struct Buffer {
    index: u32,
    type_: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp: libc::timeval,
    timecode: Timecode,
    sequence: u32,
    memory: u32,
    m: BufferLocation,
    length: u32,
    reserved2: u32,
    request_fd: i32,
}

impl Buffer {
    fn mmap_capture(index: u32) -> Buffer {
        // SAFETY: every field is an integer, an integer array or a union of integers and a raw
        // pointer, for all of which all-zero bytes are a valid value.
        let mut b: Buffer = unsafe { std::mem::zeroed() };
        b.type_ = BUF_TYPE_VIDEO_CAPTURE;
        b.memory = MEMORY_MMAP;
        b.index = index;
        b
    }
}

/// `struct v4l2_capability`.
#[repr(C)]
#[allow(dead_code)] // Fields the kernel writes but this module does not use.
struct Capability {
    driver: [u8; 16],
    card: [u8; 32],
    bus_info: [u8; 32],
    version: u32,
    capabilities: u32,
    device_caps: u32,
    reserved: [u32; 3],
}

const VIDIOC_QUERYCAP: Ioctl<*mut Capability> = uoctl::_IOR(b'V', 0);
const VIDIOC_REQBUFS: Ioctl<*mut RequestBuffers> = _IOWR(b'V', 8);
const VIDIOC_QUERYBUF: Ioctl<*mut Buffer> = _IOWR(b'V', 9);
const VIDIOC_QBUF: Ioctl<*mut Buffer> = _IOWR(b'V', 15);
const VIDIOC_DQBUF: Ioctl<*mut Buffer> = _IOWR(b'V', 17);
const VIDIOC_STREAMON: Ioctl<*const libc::c_int> = _IOW(b'V', 18);
const VIDIOC_STREAMOFF: Ioctl<*const libc::c_int> = _IOW(b'V', 19);

/// Waits up to `timeout_ms` for `fd` to have data (or an error: a dequeue then tells which);
/// `false` after the timeout or a signal.
pub(super) fn wait_readable(fd: BorrowedFd<'_>, timeout_ms: i32) -> io::Result<bool> {
    use rustix::event::{poll, PollFd, PollFlags, Timespec};
    let ms = i64::from(timeout_ms.max(0));
    let timeout = Timespec {
        tv_sec: ms / 1000,
        tv_nsec: (ms % 1000) * 1_000_000,
    };
    let mut fds = [PollFd::new(&fd, PollFlags::IN)];
    match poll(&mut fds, Some(&timeout)) {
        Ok(n) => Ok(n > 0),
        Err(rustix::io::Errno::INTR) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

/// One buffer mapped into this process.
struct Mapping {
    ptr: *mut c_void,
    len: usize,
}

/// A dequeued buffer: which one, what the driver said about it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dequeued {
    /// The buffer's index (to read its data and to queue it again).
    pub index: u32,
    /// Bytes of frame data the driver wrote.
    pub bytes_used: usize,
    /// The driver's frame counter (gaps are frames it dropped).
    pub sequence: u32,
    /// The driver's capture time on the monotonic clock (ns), when it stamps one.
    pub timestamp_ns: Option<u64>,
    /// The driver flagged the data as possibly corrupt.
    pub error: bool,
}

/// A capture stream: buffers requested, mapped and queued, streaming on; off again, unmapped
/// and released on drop.
/// Started by [`super::DeviceFrames::open`]; read through [`super::BufferStream`].
pub struct MmapStream<F: AsFd> {
    device: F,
    maps: Vec<Mapping>,
}

impl<F: AsFd> std::fmt::Debug for MmapStream<F> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MmapStream")
            .field("device", &self.device.as_fd())
            .field("buffers", &self.maps.len())
            .finish()
    }
}

// SAFETY: the mappings are plain memory owned by this stream (nothing else unmaps them), and
// every access to them goes through `&self`/`&mut self`.
unsafe impl<F: AsFd + Send> Send for MmapStream<F> {}

impl<F: AsFd> MmapStream<F> {
    /// Requests `count` mmap buffers of `device` (a capture device whose format is set; the
    /// driver may grant more or fewer, at least two are needed), maps and queues them all,
    /// and starts streaming.
    pub(crate) fn start(device: F, count: u32) -> io::Result<MmapStream<F>> {
        let mut req = RequestBuffers {
            count,
            type_: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            capabilities: 0,
            flags: 0,
            reserved: [0; 3],
        };
        let fd = device.as_fd().as_raw_fd();
        // SAFETY: VIDIOC_REQBUFS takes a `struct v4l2_requestbuffers`, which `RequestBuffers`
        // mirrors (size checked in the tests); the pointer is valid for the call.
        unsafe { VIDIOC_REQBUFS.ioctl(&fd, &mut req) }.map_err(|e| context(e, "VIDIOC_REQBUFS"))?;
        let mut stream = MmapStream {
            device,
            maps: Vec::with_capacity(req.count as usize),
        };
        if req.count < 2 {
            return Err(io::Error::other(format!(
                "the driver granted {} capture buffers; streaming needs at least 2",
                req.count
            )));
        }
        for index in 0..req.count {
            let mut b = Buffer::mmap_capture(index);
            // SAFETY: VIDIOC_QUERYBUF takes a `struct v4l2_buffer`, mirrored by `Buffer`.
            unsafe { VIDIOC_QUERYBUF.ioctl(&fd, &mut b) }
                .map_err(|e| context(e, "VIDIOC_QUERYBUF"))?;
            // SAFETY: for an mmap buffer the driver has set `m.offset`.
            let offset = unsafe { b.m.offset };
            let len = b.length as usize;
            // `off_t` is 32 bits on some targets, where an offset may not fit.
            #[allow(clippy::unnecessary_fallible_conversions)]
            let off = libc::off_t::try_from(offset).map_err(|_| {
                io::Error::other(format!("capture buffer offset {offset} does not fit off_t"))
            })?;
            // SAFETY: maps `len` bytes of the device at the offset the driver gave for this
            // buffer, shared, read-only; the mapping is owned by `stream` and unmapped on drop.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    len,
                    libc::PROT_READ,
                    libc::MAP_SHARED,
                    fd,
                    off,
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(context(
                    io::Error::last_os_error(),
                    "mmap of a capture buffer",
                ));
            }
            stream.maps.push(Mapping { ptr, len });
        }
        for index in 0..req.count {
            stream.queue(index)?;
        }
        let ty = BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
        // SAFETY: VIDIOC_STREAMON takes a pointer to the buffer type, valid for the call.
        unsafe { VIDIOC_STREAMON.ioctl(&fd, &ty) }.map_err(|e| context(e, "VIDIOC_STREAMON"))?;
        Ok(stream)
    }

    /// The device.
    pub(crate) fn device(&self) -> BorrowedFd<'_> {
        self.device.as_fd()
    }

    /// Buffers in the stream.
    pub(crate) fn buffers(&self) -> usize {
        self.maps.len()
    }

    /// Hands buffer `index` back to the driver to fill.
    pub(crate) fn queue(&mut self, index: u32) -> io::Result<()> {
        let mut b = Buffer::mmap_capture(index);
        let fd = self.device.as_fd().as_raw_fd();
        // SAFETY: VIDIOC_QBUF takes a `struct v4l2_buffer`, mirrored by `Buffer`.
        unsafe { VIDIOC_QBUF.ioctl(&fd, &mut b) }.map_err(|e| context(e, "VIDIOC_QBUF"))?;
        Ok(())
    }

    /// Takes the oldest filled buffer from the driver (blocks until one is filled unless the
    /// device was opened non-blocking; wait with poll first). Its data stays valid and
    /// untouched by the driver until it is queued again.
    pub(crate) fn dequeue(&mut self) -> io::Result<Dequeued> {
        let mut b = Buffer::mmap_capture(0);
        let fd = self.device.as_fd().as_raw_fd();
        // SAFETY: VIDIOC_DQBUF takes a `struct v4l2_buffer`, mirrored by `Buffer`.
        unsafe { VIDIOC_DQBUF.ioctl(&fd, &mut b) }?;
        let Some(map) = self.maps.get(b.index as usize) else {
            return Err(io::Error::other(format!(
                "the driver returned buffer {} of {}",
                b.index,
                self.maps.len()
            )));
        };
        let stamped = b.flags & BUF_FLAG_TIMESTAMP_MASK == BUF_FLAG_TIMESTAMP_MONOTONIC;
        let ts = timeval_ns(b.timestamp);
        Ok(Dequeued {
            index: b.index,
            bytes_used: (b.bytesused as usize).min(map.len),
            sequence: b.sequence,
            timestamp_ns: ts.filter(|&t| stamped && t > 0),
            error: b.flags & BUF_FLAG_ERROR != 0,
        })
    }

    /// The whole mapped memory of buffer `index` (a dequeued one: a queued buffer may be
    /// written by the device while it is read).
    pub(crate) fn data(&self, index: u32) -> &[u8] {
        match self.maps.get(index as usize) {
            // SAFETY: the mapping is `len` readable bytes for as long as `self` lives (it is
            // unmapped only on drop), and the returned slice borrows `self`.
            Some(m) => unsafe { std::slice::from_raw_parts(m.ptr.cast::<u8>(), m.len) },
            None => &[],
        }
    }
}

impl<F: AsFd> Drop for MmapStream<F> {
    fn drop(&mut self) {
        let fd = self.device.as_fd().as_raw_fd();
        let ty = BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
        // SAFETY: as in `start`; streaming off takes every buffer back from the driver, so
        // none is written to after it is unmapped below.
        let _ = unsafe { VIDIOC_STREAMOFF.ioctl(&fd, &ty) };
        for m in &self.maps {
            // SAFETY: `ptr`/`len` are a mapping made in `start` and not yet unmapped; no slice
            // of it outlives `self`.
            unsafe { libc::munmap(m.ptr, m.len) };
        }
        let mut req = RequestBuffers {
            count: 0,
            type_: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            capabilities: 0,
            flags: 0,
            reserved: [0; 3],
        };
        // SAFETY: as in `start`; a count of 0 frees the driver's buffers.
        let _ = unsafe { VIDIOC_REQBUFS.ioctl(&fd, &mut req) };
    }
}

/// The driver's and the card's names of a V4L2 device (`VIDIOC_QUERYCAP`), decoded leniently
/// (a name cut inside a UTF-8 sequence is no error).
pub fn names(device: BorrowedFd<'_>) -> io::Result<(String, String)> {
    // SAFETY: all-zero bytes are a valid `Capability` (integers and integer arrays).
    let mut cap: Capability = unsafe { std::mem::zeroed() };
    let fd = device.as_raw_fd();
    // SAFETY: VIDIOC_QUERYCAP writes a `struct v4l2_capability`, mirrored by `Capability`.
    unsafe { VIDIOC_QUERYCAP.ioctl(&fd, &mut cap) }?;
    let text = |b: &[u8]| {
        let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
        String::from_utf8_lossy(&b[..end]).into_owned()
    };
    Ok((text(&cap.driver), text(&cap.card)))
}

fn context(e: io::Error, what: &str) -> io::Error {
    io::Error::new(e.kind(), format!("{what}: {e}"))
}

fn timeval_ns(t: libc::timeval) -> Option<u64> {
    let s = u64::try_from(t.tv_sec).ok()?;
    let us = u64::try_from(t.tv_usec).ok()?;
    s.checked_mul(1_000_000_000)?
        .checked_add(us.checked_mul(1_000)?)
}

/// Now on the monotonic clock (the one V4L2 timestamps are on), in ns.
pub fn monotonic_now_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec for the call to write; CLOCK_MONOTONIC always exists.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
    if r != 0 {
        return 0;
    }
    let s = u64::try_from(t.tv_sec).unwrap_or(0);
    let ns = u64::try_from(t.tv_nsec).unwrap_or(0);
    s.saturating_mul(1_000_000_000).saturating_add(ns)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// Sizes and offsets of `linux/videodev2.h` on 64-bit Linux (x86_64, aarch64), and the
    /// ioctl numbers built from them (`VIDIOC_*` as the kernel headers define them there).
    #[test]
    #[cfg(target_pointer_width = "64")]
    fn structures_and_ioctl_numbers_match_the_kernel_abi() {
        assert_eq!(size_of::<RequestBuffers>(), 20);
        assert_eq!(size_of::<Capability>(), 104);
        assert_eq!(VIDIOC_QUERYCAP.request(), 0x8068_5600);
        assert_eq!(size_of::<Timecode>(), 16);
        assert_eq!(size_of::<Buffer>(), 88);
        assert_eq!(offset_of!(Buffer, timestamp), 24);
        assert_eq!(offset_of!(Buffer, timecode), 40);
        assert_eq!(offset_of!(Buffer, sequence), 56);
        assert_eq!(offset_of!(Buffer, memory), 60);
        assert_eq!(offset_of!(Buffer, m), 64);
        assert_eq!(offset_of!(Buffer, length), 72);
        assert_eq!(offset_of!(Buffer, request_fd), 80);
        assert_eq!(VIDIOC_REQBUFS.request(), 0xc014_5608);
        assert_eq!(VIDIOC_QUERYBUF.request(), 0xc058_5609);
        assert_eq!(VIDIOC_QBUF.request(), 0xc058_560f);
        assert_eq!(VIDIOC_DQBUF.request(), 0xc058_5611);
        assert_eq!(VIDIOC_STREAMON.request(), 0x4004_5612);
        assert_eq!(VIDIOC_STREAMOFF.request(), 0x4004_5613);
    }

    #[test]
    fn timestamps_convert_to_ns_and_the_clock_runs() {
        let t = libc::timeval {
            tv_sec: 12,
            tv_usec: 345_678,
        };
        assert_eq!(timeval_ns(t), Some(12_345_678_000));
        let neg = libc::timeval {
            tv_sec: -1,
            tv_usec: 0,
        };
        assert_eq!(timeval_ns(neg), None);
        let a = monotonic_now_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = monotonic_now_ns();
        assert!(a > 0 && b >= a + 2_000_000, "{a} {b}");
    }

    #[test]
    fn a_pipe_is_readable_once_written_and_at_its_end() {
        use std::io::Write;
        let (r, mut w) = std::io::pipe().unwrap();
        assert!(!wait_readable(r.as_fd(), 10).unwrap());
        w.write_all(b"x").unwrap();
        assert!(wait_readable(r.as_fd(), 10).unwrap());
        drop(w);
        assert!(wait_readable(r.as_fd(), 10).unwrap());
    }

    #[test]
    fn streaming_on_a_file_that_is_not_a_device_is_an_error() {
        let f = tempfile::tempfile().unwrap();
        let e = MmapStream::start(f, 4).expect_err("not a device");
        assert!(e.to_string().contains("VIDIOC_REQBUFS"), "{e}");
    }
}
