//! Raw grey frames from standard input for `decode -`.

use std::io::Read;
use std::path::{Path, PathBuf};

use beacon_capture::{Error as CaptureError, Frame, FrameSource};

/// Raw 8-bit grey frames of a known size read back to back from a byte stream (what
/// `ffmpeg ... -pix_fmt gray -f rawvideo -` writes), at a known frame rate: frame `i` is at
/// `i / fps` seconds. One buffer, reused; a short last frame is an error for that frame.
pub struct RawFrames<R> {
    reader: R,
    name: PathBuf,
    width: u32,
    height: u32,
    fps: f64,
    buf: Vec<u8>,
    index: usize,
    done: bool,
}

impl<R: Read> RawFrames<R> {
    /// Frames of `width` x `height` at `fps` from `reader` (`name` for messages).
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
        }
    }

    fn t_ns(&self) -> u64 {
        (self.index as f64 * 1e9 / self.fps).round() as u64
    }
}

impl<R: Read> FrameSource for RawFrames<R> {
    fn next_frame(&mut self) -> Option<Result<Frame<'_>, CaptureError>> {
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
                    return Some(Err(CaptureError::Io {
                        path: self.name.clone(),
                        source,
                    }));
                }
            }
        }
        let (index, t_ns) = (self.index, self.t_ns());
        self.index += 1;
        // A stop asked for by a signal ends the frames as the end of the input does; the part
        // of a frame read before it is no bad frame.
        if got == 0 || (got < self.buf.len() && super::interrupt::requested()) {
            self.done = true;
            return None;
        }
        if got < self.buf.len() {
            self.done = true;
            return Some(Err(CaptureError::ShortData {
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
}
