//! Raw 8-bit grey frames of a known size and rate read back to back from a byte stream (what
//! `ffmpeg ... -pix_fmt gray -f rawvideo -` writes, e.g. on standard input).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::{Error, Frame, FrameSource};

/// Raw 8-bit grey frames of `width` x `height` read back to back from `reader`, at a known
/// frame rate: frame `i` is at `i / fps` seconds. One buffer, reused; a short last frame is a
/// recoverable error for that frame ([`Error::ShortData`]) and ends the frames, unless a stop
/// was asked for ([`RawFrames::with_stop`]) while it was read.
///
/// ```
/// use beacon_capture::{FrameSource, RawFrames};
/// let bytes = [1u8, 2, 3, 4, 5, 6];
/// let mut frames = RawFrames::new(&bytes[..], "-".as_ref(), 3, 1, 10.0);
/// let f = frames.next_frame().unwrap()?;
/// assert_eq!((f.index, f.t_ns, f.row(0)), (0, 0, &[1, 2, 3][..]));
/// let f = frames.next_frame().unwrap()?;
/// assert_eq!((f.index, f.t_ns, f.row(0)), (1, 100_000_000, &[4, 5, 6][..]));
/// assert!(frames.next_frame().is_none());
/// # Ok::<(), beacon_capture::Error>(())
/// ```
#[derive(Debug)]
pub struct RawFrames<R> {
    reader: R,
    name: PathBuf,
    width: u32,
    height: u32,
    fps: f64,
    buf: Vec<u8>,
    index: usize,
    done: bool,
    stop: Option<Arc<AtomicBool>>,
}

impl<R: Read> RawFrames<R> {
    /// Frames of `width` x `height` at `fps` from `reader` (`name` for messages). The size is
    /// checked by [`Frame::new_checked`] at every frame; the caller checks it against
    /// [`crate::limits`] before reading, if the bytes of one oversized frame should not be
    /// read at all.
    pub fn new(reader: R, name: &Path, width: u32, height: u32, fps: f64) -> RawFrames<R> {
        RawFrames {
            reader,
            name: name.to_path_buf(),
            width,
            height,
            fps,
            buf: vec![0; width as usize * height as usize],
            index: 0,
            done: false,
            stop: None,
        }
    }

    /// Ends the frames as the end of the input does once `stop` is set: a part of a frame
    /// read before a stop asked for by a signal is no bad frame. (The reader itself should
    /// then return the end of its input; a reader waiting for data is not woken by this.)
    pub fn with_stop(mut self, stop: Arc<AtomicBool>) -> RawFrames<R> {
        self.stop = Some(stop);
        self
    }

    fn t_ns(&self) -> u64 {
        (self.index as f64 * 1e9 / self.fps).round() as u64
    }

    fn stopped(&self) -> bool {
        self.stop
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed))
    }
}

impl<R: Read> FrameSource for RawFrames<R> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
        if self.done {
            return None;
        }
        let mut got = 0;
        while got < self.buf.len() {
            match self.reader.read(&mut self.buf[got..]) {
                Ok(0) => break,
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(source) => {
                    self.done = true;
                    return Some(Err(Error::Io {
                        path: self.name.clone(),
                        source,
                    }));
                }
            }
        }
        let (index, t_ns) = (self.index, self.t_ns());
        self.index += 1;
        if got == 0 || (got < self.buf.len() && self.stopped()) {
            self.done = true;
            return None;
        }
        if got < self.buf.len() {
            self.done = true;
            return Some(Err(Error::ShortData {
                path: self.name.clone(),
                index,
                t_ns,
                len: got,
                step: self.width,
                height: self.height,
            }));
        }
        Some(Frame::new_checked(
            index,
            t_ns,
            self.width,
            self.height,
            self.width,
            &self.buf,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_frames_are_cut_from_the_stream_with_times_from_the_rate() {
        let bytes: Vec<u8> = (0..3 * 6 + 4).map(|i| i as u8).collect();
        let mut src = RawFrames::new(&bytes[..], Path::new("-"), 3, 2, 30.0);
        let mut got = Vec::new();
        while let Some(f) = src.next_frame() {
            got.push(f.map(|f| (f.index, f.t_ns, f.row(1).to_vec())));
        }
        assert_eq!(got.len(), 4);
        assert_eq!(got[0].as_ref().unwrap(), &(0, 0, vec![3, 4, 5]));
        assert_eq!(got[2].as_ref().unwrap(), &(2, 66_666_667, vec![15, 16, 17]));
        // The 4 bytes left are a short last frame: an error for that frame.
        let e = got[3].as_ref().unwrap_err();
        assert_eq!(e.frame(), Some((3, 100_000_000)));
        assert!(e.to_string().contains("4 bytes"), "{e}");
    }

    #[test]
    fn a_part_frame_read_after_a_stop_ends_the_frames_without_an_error() {
        let bytes: Vec<u8> = (0..6 + 4).map(|i| i as u8).collect();
        let stop = Arc::new(AtomicBool::new(false));
        let mut src =
            RawFrames::new(&bytes[..], Path::new("-"), 3, 2, 30.0).with_stop(Arc::clone(&stop));
        assert!(matches!(src.next_frame(), Some(Ok(_))));
        stop.store(true, Ordering::Relaxed);
        assert!(src.next_frame().is_none());
        assert!(src.next_frame().is_none());
    }
}
