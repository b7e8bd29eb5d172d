//! A V4L2 device's filled buffers as frames: dequeued, checked, timed, converted to 8-bit
//! grey, counted ([`DeviceStats`]), queued again at the next call.

use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use linuxvideo::VideoCaptureDevice;

use super::ioctl::{self, Dequeued, MmapStream};
use super::{
    fourcc_text, DeviceStats, Geometry, Notes, Pixels, MAX_BAD_IN_A_ROW, POLL_MS, STALL_S,
};
use crate::pixels::{grey16_to_8, luma_of_yuv422};
use crate::{Error, Frame, FrameSource, Mono16Scale};

/// A stream of filled capture buffers: the V4L2 mmap stream ([`MmapStream`]), or a scripted
/// one in tests.
pub trait BufferStream {
    /// Waits up to `timeout_ms` for a filled buffer; `false` after the timeout or a signal.
    fn wait(&self, timeout_ms: i32) -> io::Result<bool>;
    /// Takes the oldest filled buffer.
    fn dequeue(&mut self) -> io::Result<Dequeued>;
    /// Hands a dequeued buffer back to be filled.
    fn queue(&mut self, index: u32) -> io::Result<()>;
    /// The memory of a dequeued buffer.
    fn data(&self, index: u32) -> &[u8];
}

impl<F: std::os::fd::AsFd> BufferStream for MmapStream<F> {
    fn wait(&self, timeout_ms: i32) -> io::Result<bool> {
        ioctl::wait_readable(self.device(), timeout_ms)
    }

    fn dequeue(&mut self) -> io::Result<Dequeued> {
        MmapStream::dequeue(self)
    }

    fn queue(&mut self, index: u32) -> io::Result<()> {
        MmapStream::queue(self, index)
    }

    fn data(&self, index: u32) -> &[u8] {
        MmapStream::data(self, index)
    }
}

/// Frames of a streaming V4L2 capture device, as a [`FrameSource`] that ends when its stop
/// flag is set ([`DeviceFrames::with_stop`]) or the device fails
/// ([`DeviceFrames::take_failure`]). Opened by [`DeviceFrames::open`]; over any
/// [`BufferStream`] by [`DeviceFrames::new`].
pub struct DeviceFrames<S = MmapStream<VideoCaptureDevice>> {
    path: PathBuf,
    stream: S,
    pixels: Pixels,
    width: u32,
    height: u32,
    bytes_per_line: u32,
    /// The buffer whose frame was handed out last (queued again at the next call).
    held: Option<u32>,
    out: Vec<u8>,
    scale: Mono16Scale,
    index: usize,
    last_sequence: Option<u32>,
    stats: DeviceStats,
    bad_in_a_row: u32,
    last_frame_ns: u64,
    /// Wall clock minus monotonic clock at the start, ns (added to every frame time).
    wall_offset_ns: u64,
    stall_warned: bool,
    failure: Option<io::Error>,
    done: bool,
    stop: Option<Arc<AtomicBool>>,
    notes: Notes,
}

impl<S> std::fmt::Debug for DeviceFrames<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceFrames")
            .field("path", &self.path)
            .field("pixels", &self.pixels)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("bytes_per_line", &self.bytes_per_line)
            .field("index", &self.index)
            .field("stats", &self.stats)
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl<S: BufferStream> DeviceFrames<S> {
    /// Frames of `stream` (already streaming) in `geometry`; `path` names them in messages.
    /// Notes go nowhere until [`DeviceFrames::with_notes`].
    pub fn new(path: &Path, stream: S, geometry: Geometry) -> DeviceFrames<S> {
        let Geometry {
            pixels,
            width,
            height,
            bytes_per_line,
        } = geometry;
        DeviceFrames {
            path: path.to_path_buf(),
            stream,
            pixels,
            width,
            height,
            bytes_per_line,
            held: None,
            out: Vec::new(),
            scale: Mono16Scale::default(),
            index: 0,
            last_sequence: None,
            stats: DeviceStats::default(),
            bad_in_a_row: 0,
            last_frame_ns: ioctl::monotonic_now_ns(),
            wall_offset_ns: wall_clock_offset_ns(),
            stall_warned: false,
            failure: None,
            done: false,
            stop: None,
            notes: Box::new(|_| {}),
        }
    }

    /// Ends the frames once `stop` is set (looked at every 100 ms while waiting for a
    /// buffer), as the end of a file does: a stop asked for by a signal.
    pub fn with_stop(mut self, stop: Arc<AtomicBool>) -> DeviceFrames<S> {
        self.stop = Some(stop);
        self
    }

    /// Tells `notes` about dropped frames and a camera that stalls.
    pub fn with_notes(mut self, notes: Notes) -> DeviceFrames<S> {
        self.notes = notes;
        self
    }

    /// What the device delivered so far.
    pub fn stats(&self) -> DeviceStats {
        self.stats
    }

    /// The error the device failed with, which ended the frames (not a stop).
    pub fn take_failure(&mut self) -> Option<Error> {
        self.failure.take().map(|e| Error::DeviceFailed {
            path: self.path.clone(),
            detail: e.to_string(),
        })
    }

    fn fail(&mut self, e: io::Error) {
        self.done = true;
        self.failure = Some(e);
    }

    fn stopped(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    }

    fn bad_frame(&mut self, t_ns: u64, detail: String) -> Error {
        let index = self.index;
        self.index += 1;
        self.bad_in_a_row += 1;
        if self.bad_in_a_row >= MAX_BAD_IN_A_ROW {
            self.fail(io::Error::other(format!(
                "{MAX_BAD_IN_A_ROW} bad buffers in a row (the last: {detail})"
            )));
        }
        Error::FrameFile {
            path: self.path.clone(),
            index,
            t_ns,
            detail,
        }
    }

    fn count_sequence(&mut self, sequence: u32) {
        if let Some(last) = self.last_sequence {
            if sequence > last && sequence - last > 1 {
                let gap = u64::from(sequence - last - 1);
                if self.stats.dropped == 0 {
                    (self.notes)(&format!(
                        "warning: {}: the driver dropped {gap} frame(s) (sequence {last} then \
                         {sequence}); further drops are counted and reported at the end",
                        self.path.display()
                    ));
                }
                self.stats.dropped += gap;
            }
        }
        self.last_sequence = Some(sequence);
    }

    fn check_stall(&mut self) {
        let now = ioctl::monotonic_now_ns();
        if !self.stall_warned && now.saturating_sub(self.last_frame_ns) > STALL_S * 1_000_000_000 {
            self.stall_warned = true;
            (self.notes)(&format!(
                "warning: {}: no frame for {STALL_S} s (is the camera streaming, or waiting \
                 for a trigger?); still waiting, Ctrl-C ends the run",
                self.path.display()
            ));
        }
    }

    /// Waits for the next filled buffer; `Err` with a bad frame for a buffer lost to a
    /// transient error, `None` once stopped or failed.
    fn next_buffer(&mut self) -> Option<Result<Dequeued, Error>> {
        loop {
            if self.done || self.stopped() {
                self.done = true;
                return None;
            }
            match self.stream.wait(POLL_MS) {
                Ok(true) => {}
                Ok(false) => {
                    self.check_stall();
                    continue;
                }
                Err(e) => {
                    self.fail(e);
                    continue;
                }
            }
            match self.stream.dequeue() {
                Ok(d) => return Some(Ok(d)),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                    ) => {}
                // EIO: a buffer lost to a transient error (signal loss); the stream goes on.
                Err(e) if e.raw_os_error() == Some(libc::EIO) => {
                    let now = ioctl::monotonic_now_ns().saturating_add(self.wall_offset_ns);
                    self.stats.received += 1;
                    return Some(Err(self.bad_frame(now, format!("VIDIOC_DQBUF: {e}"))));
                }
                Err(e) => self.fail(io::Error::new(e.kind(), format!("VIDIOC_DQBUF: {e}"))),
            }
        }
    }
}

impl<S: BufferStream> FrameSource for DeviceFrames<S> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        if let Some(i) = self.held.take() {
            if let Err(e) = self.stream.queue(i) {
                self.fail(e);
            }
        }
        let d = match self.next_buffer()? {
            Ok(d) => d,
            Err(e) => return Some(Err(e)),
        };
        let received = ioctl::monotonic_now_ns();
        self.last_frame_ns = received;
        self.stall_warned = false;
        self.stats.received += 1;
        self.count_sequence(d.sequence);
        let t_ns = d
            .timestamp_ns
            .unwrap_or(received)
            .saturating_add(self.wall_offset_ns);
        let received_wall = received.saturating_add(self.wall_offset_ns);
        let need = self.bytes_per_line as usize * self.height as usize;
        let problem = if d.error {
            Some("the driver flagged the buffer as corrupt".to_string())
        } else if d.bytes_used < need {
            Some(format!(
                "the buffer holds {} bytes, a {}x{} {} frame needs {need}",
                d.bytes_used,
                self.width,
                self.height,
                fourcc_text(self.pixels.fourcc())
            ))
        } else {
            None
        };
        if let Some(detail) = problem {
            if let Err(e) = self.stream.queue(d.index) {
                self.fail(e);
            }
            return Some(Err(self.bad_frame(t_ns, detail)));
        }
        self.bad_in_a_row = 0;
        self.stats.frames += 1;
        if d.timestamp_ns.is_some() {
            self.stats.stamped += 1;
        }
        self.stats.first_t_ns.get_or_insert(t_ns);
        self.stats.last_t_ns = t_ns;
        let index = self.index;
        self.index += 1;
        let (w, h, bpl) = (self.width, self.height, self.bytes_per_line);
        let src = &self.stream.data(d.index)[..need];
        let (data, step) = match self.pixels {
            Pixels::Grey => (src, bpl),
            Pixels::Y16 => {
                self.scale.convert(src, w, h, bpl, false, &mut self.out);
                (&self.out[..w as usize * h as usize], w)
            }
            Pixels::Y12 | Pixels::Y10 => {
                let bits = if self.pixels == Pixels::Y12 { 12 } else { 10 };
                grey16_to_8(src, w, h, bpl, bits, &mut self.out);
                (&self.out[..], w)
            }
            Pixels::Yuyv | Pixels::Uyvy => {
                let luma = usize::from(self.pixels == Pixels::Uyvy);
                luma_of_yuv422(src, w, h, bpl, luma, &mut self.out);
                (&self.out[..], w)
            }
        };
        self.held = Some(d.index);
        Some(Frame::checked(index, t_ns, received_wall, w, h, step, data))
    }
}

/// Wall clock (ns since the Unix epoch) minus the monotonic clock, now.
fn wall_clock_offset_ns() -> u64 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    wall.saturating_sub(ioctl::monotonic_now_ns())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_frames_are_read_in_place_with_their_row_stride() {
        // 3x2 grey with rows padded to 4 bytes, as the mapped buffer holds them.
        let buf = [10, 20, 30, 0xee, 40, 50, 60, 0xee];
        let f = Frame::checked(0, 5, 6, 3, 2, 4, &buf).unwrap();
        assert_eq!(f.row(0), &[10, 20, 30]);
        assert_eq!(f.row(1), &[40, 50, 60]);
        assert_eq!(f.pixel_sum(), 210);
    }

    fn le16(v: &[u16], pad: usize) -> Vec<u8> {
        let mut b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        b.extend(std::iter::repeat_n(0xff, pad));
        b
    }

    /// A scripted buffer stream: each step is what one dequeue returns, on buffers of fixed
    /// contents; it checks that no buffer is dequeued while the source still holds it.
    struct Script {
        buffers: Vec<Vec<u8>>,
        steps: std::collections::VecDeque<io::Result<Dequeued>>,
        queued: Vec<bool>,
        queue_log: Vec<u32>,
    }

    impl Script {
        fn new(buffers: Vec<Vec<u8>>, steps: Vec<io::Result<Dequeued>>) -> Script {
            let n = buffers.len();
            Script {
                buffers,
                steps: steps.into(),
                queued: vec![true; n],
                queue_log: Vec::new(),
            }
        }
    }

    impl BufferStream for Script {
        fn wait(&self, _: i32) -> io::Result<bool> {
            Ok(true)
        }

        fn dequeue(&mut self) -> io::Result<Dequeued> {
            let step = self
                .steps
                .pop_front()
                .unwrap_or_else(|| Err(io::Error::from_raw_os_error(libc::ENODEV)));
            if let Ok(d) = &step {
                assert!(
                    self.queued[d.index as usize],
                    "buffer {} dequeued twice",
                    d.index
                );
                self.queued[d.index as usize] = false;
            }
            step
        }

        fn queue(&mut self, index: u32) -> io::Result<()> {
            assert!(!self.queued[index as usize], "buffer {index} queued twice");
            self.queued[index as usize] = true;
            self.queue_log.push(index);
            Ok(())
        }

        fn data(&self, index: u32) -> &[u8] {
            &self.buffers[index as usize]
        }
    }

    fn buf(index: u32, sequence: u32, timestamp_ns: Option<u64>, bytes_used: usize) -> Dequeued {
        Dequeued {
            index,
            bytes_used,
            sequence,
            timestamp_ns,
            error: false,
        }
    }

    type Got = Result<(usize, u64, Vec<u8>), Option<(usize, u64)>>;

    fn drain<S: BufferStream>(src: &mut DeviceFrames<S>) -> Vec<Got> {
        let mut got = Vec::new();
        while let Some(f) = src.next_frame() {
            got.push(match f {
                Ok(f) => Ok((f.index, f.t_ns, f.rows().flatten().copied().collect())),
                Err(e) => Err(e.frame()),
            });
        }
        got
    }

    #[test]
    fn grey_buffers_give_frames_timed_by_the_driver_with_drops_and_bad_buffers_counted() {
        // 2x2 GREY, rows padded to 3 bytes; two buffers.
        let geometry = Geometry {
            pixels: Pixels::Grey,
            width: 2,
            height: 2,
            bytes_per_line: 3,
        };
        let buffers = vec![
            vec![1, 2, 0xee, 3, 4, 0xee, 0, 0],
            vec![5, 6, 0xee, 7, 8, 0xee],
        ];
        let mut corrupt = buf(0, 4, Some(4_000), 6);
        corrupt.error = true;
        let steps = vec![
            Ok(buf(0, 0, Some(1_000), 6)),
            Ok(buf(1, 1, Some(2_000), 6)),
            // Sequence 2 and 3 dropped by the driver.
            Ok(corrupt),
            Ok(buf(1, 5, Some(5_000), 5)), // one byte short of 3 * 2
            Err(io::Error::from_raw_os_error(libc::EAGAIN)), // nothing yet: wait again
            Ok(buf(0, 6, None, 8)),        // no driver timestamp
        ];
        let before = ioctl::monotonic_now_ns();
        let mut src = DeviceFrames::new(
            Path::new("/dev/video0"),
            Script::new(buffers, steps),
            geometry,
        );
        // Frame times are moved to the wall clock (ns since the epoch) ...
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        let moved = ioctl::monotonic_now_ns() + src.wall_offset_ns;
        assert!(moved.abs_diff(wall) < 1_000_000_000, "{moved} vs {wall}");
        // ... by a constant offset; without it the script's times are the frame times.
        src.wall_offset_ns = 0;
        let got = drain(&mut src);
        assert_eq!(got.len(), 5, "{got:?}");
        assert_eq!(got[0], Ok((0, 1_000, vec![1, 2, 3, 4])));
        assert_eq!(got[1], Ok((1, 2_000, vec![5, 6, 7, 8])));
        // Bad buffers are recoverable errors of their own frame index (skipped and counted).
        assert_eq!(got[2], Err(Some((2, 4_000))));
        assert_eq!(got[3], Err(Some((3, 5_000))));
        let Ok((4, t, px)) = &got[4] else {
            panic!("{:?}", got[4])
        };
        assert!(*t >= before, "an unstamped frame is timed when it arrived");
        assert_eq!(px, &[1, 2, 3, 4]);
        let st = src.stats();
        assert_eq!(
            (st.received, st.frames, st.dropped, st.stamped),
            (5, 3, 2, 2)
        );
        assert_eq!(st.first_t_ns, Some(1_000));
        // The scripted stream ends with ENODEV: the device failed, which ends the frames.
        let e = src.take_failure().expect("a failure");
        assert!(e.to_string().contains("VIDIOC_DQBUF"), "{e}");
        // Every buffer went back to the driver, the held ones before the next dequeue.
        assert_eq!(src.stream.queue_log, vec![0, 1, 0, 1, 0]);
    }

    #[test]
    fn sixteen_bit_and_yuv_buffers_are_converted_through_the_source() {
        let mut y12 = le16(&[16, 4095], 2);
        y12.extend(le16(&[2048, 0], 2));
        let cases = [
            (Pixels::Y12, 6, y12.clone(), vec![1, 255, 128, 0]),
            (Pixels::Y10, 6, y12.clone(), vec![4, 255, 255, 0]),
            (Pixels::Y16, 6, y12, vec![1, 255, 128, 0]),
            (
                Pixels::Yuyv,
                4,
                vec![10, 0x80, 11, 0x80, 12, 0x80, 13, 0x80],
                vec![10, 11, 12, 13],
            ),
            (
                Pixels::Uyvy,
                5,
                vec![0x80, 20, 0x80, 21, 0xee, 0x80, 22, 0x80, 23, 0xee],
                vec![20, 21, 22, 23],
            ),
        ];
        for (pixels, bpl, data, want) in cases {
            let n = data.len();
            let geometry = Geometry {
                pixels,
                width: 2,
                height: 2,
                bytes_per_line: bpl,
            };
            let steps = vec![Ok(buf(0, 0, Some(7), n))];
            let mut src = DeviceFrames::new(
                Path::new("/dev/v"),
                Script::new(vec![data], steps),
                geometry,
            );
            src.wall_offset_ns = 0;
            let got = drain(&mut src);
            assert_eq!(got, vec![Ok((0, 7, want))], "{pixels:?}");
        }
    }

    #[test]
    fn a_device_that_only_fails_is_given_up_after_a_bounded_run_of_bad_buffers() {
        let geometry = Geometry {
            pixels: Pixels::Grey,
            width: 1,
            height: 1,
            bytes_per_line: 1,
        };
        let steps = (0..MAX_BAD_IN_A_ROW + 50)
            .map(|_| Err(io::Error::from_raw_os_error(libc::EIO)))
            .collect();
        let mut src = DeviceFrames::new(
            Path::new("/dev/v"),
            Script::new(vec![vec![0]], steps),
            geometry,
        );
        let got = drain(&mut src);
        assert_eq!(got.len(), MAX_BAD_IN_A_ROW as usize);
        assert!(got.iter().all(|g| matches!(g, Err(Some(_)))));
        let e = src.take_failure().expect("given up");
        assert!(e.to_string().contains("bad buffers in a row"), "{e}");
    }

    /// Device frames are the frames every other source gives: grey frames seen through a
    /// YUYV camera with padded rows are, pixel for pixel and time for time, the same frames
    /// read as raw grey from a byte stream (so they decode alike).
    #[test]
    fn yuyv_device_frames_equal_the_same_frames_read_raw() {
        let (w, h, n) = (7u32, 3u32, 5usize);
        let px = (w * h) as usize;
        let grey: Vec<u8> = (0..px * n).map(|i| (i * 37 % 251) as u8).collect();
        let bpl = 2 * w + 8;
        let buffers: Vec<Vec<u8>> = grey
            .chunks_exact(px)
            .map(|f| {
                f.chunks_exact(w as usize)
                    .flat_map(|row| {
                        let yuv = row.iter().flat_map(|&y| [y, 0x80]);
                        yuv.chain(std::iter::repeat_n(0xee, 8))
                    })
                    .collect()
            })
            .collect();
        let steps = (0..n as u32)
            .map(|i| {
                Ok(buf(
                    i,
                    i,
                    Some(u64::from(i) * 10_000_000),
                    (bpl * h) as usize,
                ))
            })
            .collect();
        let geometry = Geometry {
            pixels: Pixels::Yuyv,
            width: w,
            height: h,
            bytes_per_line: bpl,
        };
        let mut dev = DeviceFrames::new(
            Path::new("/dev/video0"),
            Script::new(buffers, steps),
            geometry,
        );
        // The raw frames are timed from 0: so are these, without the wall-clock offset.
        dev.wall_offset_ns = 0;
        let mut raw = crate::RawFrames::new(&grey[..], Path::new("-"), w, h, 100.0);
        let mut want: Vec<Got> = Vec::new();
        while let Some(f) = raw.next_frame() {
            want.push(match f {
                Ok(f) => Ok((f.index, f.t_ns, f.rows().flatten().copied().collect())),
                Err(e) => Err(e.frame()),
            });
        }
        let got = drain(&mut dev);
        assert_eq!(want.len(), n);
        assert_eq!(got[..n], want[..]);
    }
}
