//! How `decode` reads its frames: read ahead on a second thread, and which reader errors
//! concern one frame only (skipped and counted) rather than the whole input.

use anyhow::Result;
use beacon_capture::{Error as CaptureError, Frame, FrameSource};

/// The frame (index, time) a reader error is about, when it concerns that frame only, so that
/// decoding may skip it and go on.
///
/// The capture crate's [`CaptureError::frame`].
pub fn frame_error(e: &CaptureError) -> Option<(usize, u64)> {
    e.frame()
}

/// Most bytes the frame buffers read ahead may hold together (beyond the first buffer).
const OVERLAP_BYTES: usize = 128 << 20;

/// Index, time, log time, width, height and the packed rows of a frame.
type Packed = (usize, u64, u64, u32, u32, Vec<u8>);

/// Calls `f` on every frame of `frames` (or the reader's error for it) while a second thread
/// reads (and decompresses) the frames ahead, so reading and decoding overlap. The reader
/// packs each frame into one of a few recycled buffers and goes on after an error (a source
/// ends itself after an error it cannot go on from); `f` returns `false` to stop early, or an
/// error to stop with it.
pub fn for_each_frame_overlapped<S: FrameSource + Send>(
    frames: &mut S,
    f: impl FnMut(Result<&Frame<'_>, CaptureError>) -> Result<bool>,
) -> Result<()> {
    use std::sync::mpsc::sync_channel;
    const DEPTH: usize = 3;
    let (full_tx, full_rx) = sync_channel::<Result<Packed, CaptureError>>(DEPTH);
    let (free_tx, free_rx) = sync_channel::<Vec<u8>>(DEPTH + 1);
    std::thread::scope(|s| {
        s.spawn(move || {
            // Buffers are made as they are needed, up to DEPTH + 1 and, past the first, only
            // while all of them together stay within OVERLAP_BYTES: huge frames (a 64
            // Mpixel capture) are read one or two ahead instead of four.
            let (mut made, mut made_bytes) = (0usize, 0usize);
            while let Some(fr) = frames.next_frame() {
                let msg = match fr {
                    Ok(fr) => {
                        let need = fr.width as usize * fr.height as usize;
                        let may_make =
                            made == 0 || (made <= DEPTH && made_bytes + need <= OVERLAP_BYTES);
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
                        // A frame without pixels is passed on empty (the decoder skips it)
                        // rather than copied row by empty row.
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
        });
        // The consumer owns its channel ends, so they are dropped (and a reader blocked on
        // them wakes up and stops) before the scope waits for the reader.
        consume(full_rx, free_tx, f)
    })
}

fn consume(
    full_rx: std::sync::mpsc::Receiver<Result<Packed, CaptureError>>,
    free_tx: std::sync::mpsc::SyncSender<Vec<u8>>,
    mut f: impl FnMut(Result<&Frame<'_>, CaptureError>) -> Result<bool>,
) -> Result<()> {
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
