//! Seeking in long recordings: checkpoints of the decoder state kept while the decoder runs
//! forward, and the seek engine that restores the nearest checkpoint at or before the asked frame
//! and decodes on to it, reading the frames through the capture's index
//! ([`beacon_capture::Capture::frames_from`]).
//!
//! A seek costs the restore (a clone of the checkpoint) plus at most [`Checkpoints::every`]
//! frames decoded; the store holds at most [`Checkpoints::max`] checkpoints and, when a long
//! recording would need more, drops every other one (doubling the spacing), so that memory stays
//! bounded and a seek's cost grows with the recording's length only past that point.

use std::collections::BTreeMap;
use std::sync::Arc;

use beacon_capture::{Capture, CaptureFrames, FrameSource};
use beacon_core::Id;
use host_decoder::pipeline::Decoder;

use crate::error_chain;
use crate::model::{CaptureInfo, FrameResult, Timeline, TrackModel};

/// Frames between two checkpoints at the start (the spacing doubles when the store is full).
pub const CHECKPOINT_EVERY: usize = 100;

/// Checkpoints kept at most (whatever their size).
pub const MAX_CHECKPOINTS: usize = 4096;

/// Estimated bytes the checkpoints may hold together. A decoder's state is mostly its live
/// tracks: on the 1600x1200 day drive with its junk tracks a checkpoint is about 8 MB
/// (measured, see the README), so 1 GiB holds about 128 of them: a checkpoint every 100
/// frames for the first 12 800 frames, the spacing doubling beyond; with a few small tracks
/// checkpoints are far smaller and the count limit applies first.
pub const MAX_CHECKPOINT_BYTES: usize = 1 << 30;

/// Bytes of a live track's state besides its path, estimates and bits (clock hypotheses,
/// evidence, motion): 64 KiB in robust mode, from the day drive's checkpoints (16 476 KiB of
/// heap for 236 live tracks whose paths, estimates and bits are 836 KiB; with main's later
/// tracker, 8 393 KiB for 121 tracks, estimated 8 161 KiB; see the README). Paper mode's
/// tracks hold less: the estimate errs on the safe side there.
const TRACK_STATE_BYTES: usize = 64 << 10;

/// The heap bytes a checkpoint of `dec` holds, estimated from what the decoder shows: each
/// live track's path, estimates and bits plus `TRACK_STATE_BYTES`, and the kept report
/// entries.
pub fn estimated_bytes(dec: &Decoder) -> usize {
    use std::mem::{size_of, size_of_val};
    // A bit is a byte and its time.
    let track = |t: &host_decoder::pipeline::Track| {
        size_of_val(t.path.as_slice())
            + size_of_val(t.signal.estimates())
            + t.signal.bits().len() * (1 + size_of::<u64>())
            + TRACK_STATE_BYTES
    };
    let report = |r: &host_decoder::TrackReport| {
        size_of_val(r.path.as_slice())
            + r.bits.len() * (1 + size_of::<u64>())
            + size_of::<host_decoder::TrackReport>()
    };
    dec.active_tracks()
        .iter()
        .chain(dec.lost_tracks())
        .map(track)
        .sum::<usize>()
        + dec.closed_reports().iter().map(report).sum::<usize>()
        + size_of::<Decoder>()
}

/// The decoder states kept while decoding forward: the state before frame `i` for every `i`
/// that is a multiple of [`Checkpoints::every`].
#[derive(Debug)]
pub struct Checkpoints {
    every: usize,
    max: usize,
    max_bytes: usize,
    bytes: usize,
    states: BTreeMap<usize, (Arc<Decoder>, usize)>,
    thinned: u32,
}

impl Checkpoints {
    /// An empty store: a checkpoint every `every` frames (at least 1), at most `max` (at least
    /// 2) and at most `max_bytes` estimated bytes ([`estimated_bytes`]) together.
    pub fn new(every: usize, max: usize, max_bytes: usize) -> Checkpoints {
        Checkpoints {
            every: every.max(1),
            max: max.max(2),
            max_bytes,
            bytes: 0,
            states: BTreeMap::new(),
            thinned: 0,
        }
    }

    /// The viewer's store: [`CHECKPOINT_EVERY`], [`MAX_CHECKPOINTS`], [`MAX_CHECKPOINT_BYTES`].
    pub fn viewer() -> Checkpoints {
        Checkpoints::new(CHECKPOINT_EVERY, MAX_CHECKPOINTS, MAX_CHECKPOINT_BYTES)
    }

    /// Frames between two checkpoints now.
    pub fn every(&self) -> usize {
        self.every
    }

    /// Checkpoints kept at most.
    pub fn max(&self) -> usize {
        self.max
    }

    /// Checkpoints kept.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Whether none is kept.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Estimated bytes of the checkpoints kept ([`estimated_bytes`]).
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// How often the store was thinned (each time the spacing doubled).
    pub fn thinned(&self) -> u32 {
        self.thinned
    }

    /// The frames the checkpoints are taken before, in order.
    pub fn frames(&self) -> impl Iterator<Item = usize> + '_ {
        self.states.keys().copied()
    }

    /// Called with the decoder about to process frame `next`: keeps a checkpoint of its state
    /// ([`Decoder::checkpoint`]) when `next` is a multiple of the spacing; returns whether it
    /// did. Over the count or byte limit, every other checkpoint goes (the spacing doubles).
    pub fn offer(&mut self, next: usize, dec: &Decoder) -> bool {
        if !next.is_multiple_of(self.every) || self.states.contains_key(&next) {
            return false;
        }
        let size = estimated_bytes(dec);
        self.states.insert(next, (Arc::new(dec.checkpoint()), size));
        self.bytes += size;
        while (self.states.len() > self.max || self.bytes > self.max_bytes) && self.states.len() > 1
        {
            self.every = self.every.saturating_mul(2);
            let every = self.every;
            self.states.retain(|&k, _| k.is_multiple_of(every));
            self.bytes = self.states.values().map(|s| s.1).sum();
            self.thinned += 1;
        }
        true
    }

    /// The checkpoint nearest at or before frame `frame`: the frame it was taken before, and
    /// the state.
    pub fn at_or_before(&self, frame: usize) -> Option<(usize, Arc<Decoder>)> {
        self.states
            .range(..=frame)
            .next_back()
            .map(|(&k, d)| (k, d.0.clone()))
    }
}

/// What one seek did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeekOutcome {
    /// The frame decoded to.
    pub frame: usize,
    /// The checkpoint restored (the frame it was taken before), or `None` when the engine went
    /// on from where it was (a step forward).
    pub restored: Option<usize>,
    /// Frames decoded to get there.
    pub decoded: usize,
}

/// Restores checkpoints and decodes forward to the asked frame, keeping its position so that
/// stepping forward decodes one frame. Borrows the capture (one engine per thread).
pub struct SeekEngine<'c> {
    cap: &'c Capture,
    frames: Option<CaptureFrames<'c>>,
    dec: Option<Decoder>,
    /// The next frame the decoder would process.
    next: usize,
    scratch: Timeline,
    total: usize,
    ids: Vec<Id>,
}

impl std::fmt::Debug for SeekEngine<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SeekEngine")
            .field("next", &self.next)
            .finish()
    }
}

impl<'c> SeekEngine<'c> {
    /// An engine reading `cap` (opened from `info`), naming tracks with `ids`.
    pub fn new(cap: &'c Capture, info: &CaptureInfo, ids: &[Id]) -> SeekEngine<'c> {
        SeekEngine {
            cap,
            frames: None,
            dec: None,
            next: 0,
            scratch: Timeline::new(info.frame_count, ids),
            total: info.frame_count,
            ids: ids.to_vec(),
        }
    }

    /// Decodes to frame `frame`: on from the current position when that is at or before it and
    /// no farther than a checkpoint spacing, else from the nearest checkpoint at or before it.
    /// `out` gets the full results of the last `keep` frames decoded (at least `frame`'s), in
    /// order; the tracks are copied at `frame` only.
    pub fn seek(
        &mut self,
        frame: usize,
        keep: usize,
        ckpts: &std::sync::Mutex<Checkpoints>,
        out: &mut dyn FnMut(FrameResult),
    ) -> Result<SeekOutcome, String> {
        if frame >= self.total {
            return Err(format!(
                "frame {frame} is past the end ({} frames)",
                self.total
            ));
        }
        let (best, every) = {
            let c = ckpts.lock().unwrap_or_else(|p| p.into_inner());
            (c.at_or_before(frame), c.every())
        };
        let go_on = self.dec.is_some()
            && self.next <= frame
            && (frame - self.next < every || best.as_ref().is_some_and(|b| b.0 <= self.next));
        let mut restored = None;
        if !go_on {
            let (at, state) = best.ok_or_else(|| {
                format!("frame {frame}: no checkpoint yet (the decoder has not got there)")
            })?;
            self.dec = Some((*state).clone());
            self.next = at;
            self.frames = Some(self.cap.frames_from(at));
            self.scratch = Timeline::new(self.total, &self.ids);
            restored = Some(at);
        }
        let (Some(dec), Some(frames)) = (self.dec.as_mut(), self.frames.as_mut()) else {
            return Err("the seek engine lost its state".into());
        };
        let mut decoded = 0;
        while self.next <= frame {
            match frames.next_frame() {
                Some(Ok(f)) => {
                    dec.process(&f);
                    self.next = f.index + 1;
                    decoded += 1;
                    // The tracks as they stand at the asked frame: the decoder holds their
                    // history (models of tracks that ended on the way are swept then).
                    if f.index >= frame {
                        self.scratch.observe_tracks(f.t_ns, dec);
                    }
                    if frame - f.index.min(frame) < keep.max(1) {
                        out(FrameResult::of(f.index, f.t_ns, dec));
                    }
                }
                Some(Err(e)) => {
                    self.dec = None;
                    return Err(error_chain(&e));
                }
                None => {
                    self.dec = None;
                    return Err(format!("the capture ended before frame {frame}"));
                }
            }
        }
        Ok(SeekOutcome {
            frame,
            restored,
            decoded,
        })
    }

    /// The tracks alive at the position reached, as the views show them.
    pub fn live_tracks(&self) -> impl Iterator<Item = &TrackModel> + '_ {
        self.scratch.tracks.values().filter(|t| !t.closed)
    }

    /// The decoder at the position reached.
    pub fn decoder(&self) -> Option<&Decoder> {
        self.dec.as_ref()
    }
}

/// Seek times of one direction, in seconds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Times {
    /// Each seek's time.
    pub seconds: Vec<f64>,
}

impl Times {
    /// The `q` quantile (0..=1, nearest rank), or NaN when empty.
    pub fn quantile(&self, q: f64) -> f64 {
        let mut v = self.seconds.clone();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            return f64::NAN;
        }
        let rank = (q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize;
        v[rank.clamp(1, v.len()) - 1]
    }
}

/// What [`bench`](fn@bench) measured.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SeekBench {
    /// Frames decoded forward.
    pub frames: usize,
    /// Seconds the forward decode took (checkpoints and timeline included).
    pub decode_s: f64,
    /// Checkpoints kept at the end, and their spacing then.
    pub checkpoints: usize,
    /// Frames between checkpoints at the end.
    pub every: usize,
    /// Heap bytes of the last checkpoint: what [`CLONES`] checkpoints of the same state
    /// allocate, divided by their number (NaN without a heap counter).
    pub checkpoint_bytes: f64,
    /// The last checkpoint's size as the store estimates it ([`estimated_bytes`]).
    pub estimated_bytes: usize,
    /// Live tracks (active and lost) in the last checkpoint.
    pub live_tracks: usize,
    /// What the timeline holds after the forward decode.
    pub held: crate::model::Held,
    /// Bytes of a frame summary.
    pub summary_bytes: usize,
    /// Seeks to a later frame than the previous one: decoder restore and decode (with reading
    /// the frames by the index) plus reading the asked frame's pixels.
    pub forward: Times,
    /// Seeks to an earlier frame.
    pub backward: Times,
    /// Frames decoded per seek, at most.
    pub max_decoded: usize,
    /// The process's memory at the end.
    pub memory: Option<ProcessMemory>,
    /// Heap bytes allocated at the end (with a heap counter).
    pub heap: Option<usize>,
}

/// Checkpoints of one state made to measure its size.
pub const CLONES: usize = 16;

/// The process's memory, in bytes, from `/proc/self/status` (Linux).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ProcessMemory {
    /// Resident anonymous memory (`RssAnon`): what the process allocated and touched.
    pub anon: u64,
    /// Resident file pages (`RssFile`): mostly the memory-mapped capture, which the kernel
    /// drops and reads again as it needs.
    pub file: u64,
    /// Peak resident memory (`VmHWM`), both kinds.
    pub peak: u64,
}

/// The process's memory now ([`ProcessMemory`]), where `/proc/self/status` has it.
pub fn process_memory() -> Option<ProcessMemory> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| -> Option<u64> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb * 1024)
    };
    Some(ProcessMemory {
        anon: field("RssAnon:")?,
        file: field("RssFile:")?,
        peak: field("VmHWM:")?,
    })
}

/// Opens `info`'s capture, decodes it forward as the viewer's decoder thread does (timeline and
/// checkpoints), then times `seeks` seeks spread over the whole capture (a golden-ratio
/// sequence: every part of the recording is hit, in no order), each as the viewer does it: the
/// decoder state restored and decoded to the frame, and the frame's pixels read by the index.
pub fn bench(
    info: &CaptureInfo,
    cfg: &host_decoder::DecoderConfig,
    ids: &[Id],
    seeks: usize,
    heap: Option<fn() -> usize>,
) -> Result<SeekBench, crate::ViewerError> {
    use crate::ViewerError;
    use std::time::Instant;
    let cap = beacon_capture::open_capture(&info.path, &info.options).map_err(|source| {
        ViewerError::Open {
            path: info.path.clone(),
            source,
        }
    })?;
    // As the viewer's decoder thread runs it.
    let mut cfg = cfg.clone();
    cfg.all_tracks = false;
    let mut dec = Decoder::new(cfg, ids).map_err(|source| ViewerError::Config { source })?;
    let mut tl = Timeline::new(info.frame_count, ids);
    let ckpts = std::sync::Mutex::new(Checkpoints::viewer());
    let start = Instant::now();
    let mut frames = cap.frames();
    while let Some(f) = frames.next_frame() {
        let f = f.map_err(|source| ViewerError::Read {
            path: info.path.clone(),
            source,
        })?;
        ckpts
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .offer(f.index, &dec);
        dec.process(&f);
        tl.observe(f.index, f.t_ns, &dec);
    }
    let decode_s = start.elapsed().as_secs_f64();
    drop(frames);
    let n = tl.decoded();
    let (checkpoints, every, estimated, last) = {
        let c = ckpts.lock().unwrap_or_else(|p| p.into_inner());
        let last = c.at_or_before(usize::MAX);
        let est = last.as_ref().map_or(0, |l| estimated_bytes(&l.1));
        (c.len(), c.every(), est, last)
    };
    let live_tracks = last
        .as_ref()
        .map_or(0, |l| l.1.active_tracks().len() + l.1.lost_tracks().len());
    let checkpoint_bytes = match (last, heap) {
        (Some((_, state)), Some(heap)) => {
            let before = heap();
            let copies: Vec<Decoder> = (0..CLONES).map(|_| state.checkpoint()).collect();
            let after = heap();
            drop(copies);
            after.saturating_sub(before) as f64 / CLONES as f64
        }
        _ => f64::NAN,
    };
    let mut engine = SeekEngine::new(&cap, info, ids);
    let (mut forward, mut backward) = (Times::default(), Times::default());
    let mut max_decoded = 0;
    let mut at = 0usize;
    for i in 0..seeks {
        let frac = (0.5 + i as f64 * 0.618_033_988_749_895).fract();
        let want = ((frac * n as f64) as usize).min(n.saturating_sub(1));
        let t = Instant::now();
        let out = engine
            .seek(want, 1, &ckpts, &mut |_| {})
            .map_err(|reason| ViewerError::Render { reason })?;
        let pixels = cap
            .frames_from(want)
            .next_frame()
            .map(|r| r.map(|f| crate::model::OwnedFrame::from_frame(&f).pixels.len()));
        let s = t.elapsed().as_secs_f64();
        match pixels {
            Some(Ok(_)) => {}
            Some(Err(source)) => {
                return Err(ViewerError::Read {
                    path: info.path.clone(),
                    source,
                })
            }
            None => {
                return Err(ViewerError::NoFrame {
                    path: info.path.clone(),
                    index: want,
                    count: n,
                })
            }
        }
        max_decoded = max_decoded.max(out.decoded);
        if want >= at {
            forward.seconds.push(s);
        } else {
            backward.seconds.push(s);
        }
        at = want;
    }
    Ok(SeekBench {
        frames: n,
        decode_s,
        checkpoints,
        every,
        checkpoint_bytes,
        estimated_bytes: estimated,
        live_tracks,
        held: tl.held(),
        summary_bytes: std::mem::size_of::<crate::model::FrameSummary>(),
        forward,
        backward,
        max_decoded,
        memory: process_memory(),
        heap: heap.map(|h| h()),
    })
}
