//! Frames read (and decompressed) ahead on a second thread, so that reading and decoding
//! overlap.

use std::sync::mpsc::{sync_channel, Receiver, SyncSender};

use crate::{Error, Frame, FrameSource};

/// Most bytes the frame buffers read ahead may hold together (beyond the first buffer).
const OVERLAP_BYTES: usize = 128 << 20;

/// Frames read ahead at most (besides the one being decoded).
const DEPTH: usize = 3;

/// Index, time, log time, width, height and the packed rows of a frame.
type Packed = (usize, u64, u64, u32, u32, Vec<u8>);

/// Calls `f` on every frame of `frames` (or the reader's error for it) while a second thread
/// reads the frames ahead.
///
/// The reader packs each frame into one of a few recycled buffers (so nothing is allocated
/// per frame in steady state) and goes on after an error; a source ends itself after an error
/// it cannot go on from ([`Error::is_recoverable`]). `f` returns `Ok(false)` to stop early, or
/// an error to stop with it. Frames reach `f` with their rows packed (`step == width`).
///
/// ```
/// use beacon_capture::{read_ahead::for_each_frame_overlapped, FolderCapture, OpenOptions};
/// # let dir = tempfile::tempdir()?;
/// # image::GrayImage::from_pixel(4, 3, image::Luma([7])).save(dir.path().join("000000.png"))?;
/// # image::GrayImage::from_pixel(4, 3, image::Luma([9])).save(dir.path().join("000001.png"))?;
/// let opts = OpenOptions { fps: Some(100.0), ..OpenOptions::default() };
/// let cap = FolderCapture::open(dir.path(), &opts)?;
/// let mut frames = cap.frames();
/// let mut firsts = Vec::new();
/// for_each_frame_overlapped(&mut frames, |f| {
///     firsts.push(f?.row(0)[0]);
///     Ok::<bool, beacon_capture::Error>(true)
/// })?;
/// assert_eq!(firsts, [7, 9]);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn for_each_frame_overlapped<S: FrameSource + Send, E>(
    frames: &mut S,
    f: impl FnMut(Result<&Frame<'_>, Error>) -> Result<bool, E>,
) -> Result<(), E> {
    let (full_tx, full_rx) = sync_channel::<Result<Packed, Error>>(DEPTH);
    let (free_tx, free_rx) = sync_channel::<Vec<u8>>(DEPTH + 1);
    std::thread::scope(|s| {
        s.spawn(move || read(frames, &full_tx, &free_rx));
        // The consumer owns its channel ends, so they are dropped (and a reader blocked on
        // them wakes up and stops) before the scope waits for the reader.
        consume(full_rx, free_tx, f)
    })
}

fn read<S: FrameSource>(
    frames: &mut S,
    full_tx: &SyncSender<Result<Packed, Error>>,
    free_rx: &Receiver<Vec<u8>>,
) {
    // Buffers are made as they are needed, up to DEPTH + 1 and, past the first, only while
    // all of them together stay within OVERLAP_BYTES: huge frames (a 64 Mpixel capture) are
    // read one or two ahead instead of four.
    let (mut made, mut made_bytes) = (0usize, 0usize);
    while let Some(fr) = frames.next_frame() {
        let msg = match fr {
            Ok(fr) => {
                let need = fr.width as usize * fr.height as usize;
                let may_make = made == 0 || (made <= DEPTH && made_bytes + need <= OVERLAP_BYTES);
                let buf = match free_rx.try_recv() {
                    Ok(b) => Ok(b),
                    Err(_) if may_make => {
                        made += 1;
                        Ok(Vec::new())
                    }
                    Err(_) => free_rx.recv(),
                };
                let Ok(mut buf) = buf else { return };
                let before = buf.capacity();
                buf.clear();
                // A frame without pixels is passed on empty (the decoder skips it) rather
                // than copied row by empty row.
                if fr.width > 0 {
                    for y in 0..fr.height {
                        buf.extend_from_slice(fr.row(y));
                    }
                }
                made_bytes += buf.capacity().saturating_sub(before);
                Ok((fr.index, fr.t_ns, fr.log_time_ns, fr.width, fr.height, buf))
            }
            Err(e) => Err(e),
        };
        if full_tx.send(msg).is_err() {
            return;
        }
    }
}

fn consume<E>(
    full_rx: Receiver<Result<Packed, Error>>,
    free_tx: SyncSender<Vec<u8>>,
    mut f: impl FnMut(Result<&Frame<'_>, Error>) -> Result<bool, E>,
) -> Result<(), E> {
    for msg in full_rx {
        let go = match msg {
            Ok((index, t_ns, log_time_ns, width, height, buf)) => {
                // Packed rows are `width` apart. The decoder checks the geometry itself, so a
                // frame it cannot take is skipped and counted there, not here.
                let frame = Frame {
                    index,
                    t_ns,
                    log_time_ns,
                    width,
                    height,
                    step: width,
                    data: &buf,
                };
                let go = f(Ok(&frame))?;
                let _ = free_tx.send(buf);
                go
            }
            Err(e) => f(Err(e))?,
        };
        if !go {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames `0..n` of 3x2 pixels with padded rows, the frame `bad` an error.
    struct Counting {
        n: usize,
        at: usize,
        bad: Option<usize>,
        buf: Vec<u8>,
    }

    impl FrameSource for Counting {
        fn next_frame(&mut self) -> Option<Result<Frame<'_>, Error>> {
            if self.at == self.n {
                return None;
            }
            let i = self.at;
            self.at += 1;
            if Some(i) == self.bad {
                return Some(Err(Error::ShortData {
                    path: "counting".into(),
                    index: i,
                    t_ns: i as u64,
                    len: 1,
                    step: 4,
                    height: 2,
                }));
            }
            self.buf = vec![i as u8, 1, 2, 0xff, 3, 4, 5, 0xff];
            Some(Frame::new_checked(i, i as u64 * 10, 3, 2, 4, &self.buf))
        }
    }

    #[test]
    fn frames_arrive_in_order_packed_with_errors_in_place() {
        let mut src = Counting {
            n: 20,
            at: 0,
            bad: Some(5),
            buf: Vec::new(),
        };
        let mut seen = Vec::new();
        for_each_frame_overlapped(&mut src, |f| {
            seen.push(match f {
                Ok(f) => {
                    assert_eq!((f.step, f.data.len()), (3, 6));
                    Ok((f.index, f.t_ns, f.data.to_vec()))
                }
                Err(e) => Err(e.frame()),
            });
            Ok::<_, ()>(true)
        })
        .unwrap();
        assert_eq!(seen.len(), 20);
        assert_eq!(seen[5], Err(Some((5, 5))));
        assert_eq!(seen[7], Ok((7, 70, vec![7, 1, 2, 3, 4, 5])));
    }

    #[test]
    fn the_consumer_stops_the_reader_early_or_with_its_error() {
        let mut src = Counting {
            n: 1000,
            at: 0,
            bad: None,
            buf: Vec::new(),
        };
        let mut n = 0;
        for_each_frame_overlapped(&mut src, |_| {
            n += 1;
            Ok::<_, ()>(n < 4)
        })
        .unwrap();
        assert_eq!(n, 4);
        // The reader stopped too: it read at most the few frames ahead.
        assert!(src.at <= 4 + DEPTH + 2, "{}", src.at);
        let e = for_each_frame_overlapped(&mut src, |_| Err::<bool, _>("stop"));
        assert_eq!(e, Err("stop"));
    }
}
