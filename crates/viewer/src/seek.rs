//! Seeking in long recordings: checkpoints of the decoder state kept while the decoder runs
//! forward, and the seek engine that restores the nearest checkpoint at or before the asked frame
//! and decodes on to it, reading the frames through the capture's index
//! ([`beacon_capture::Capture::frames_from`]).
//!
//! A seek costs the restore (a clone of the checkpoint) plus at most [`Checkpoints::every`]
//! frames decoded; the store holds at most [`Checkpoints::max`] checkpoints and, when a long
//! recording would need more, drops every other one (doubling the spacing), so that memory stays
//! bounded and a seek's cost grows with the recording's length only past that point.
//!
//! The viewer's store spills: each checkpoint's bulk state (every track's clock hypotheses,
//! evidence and open history segments, [`host_decoder::checkpoint`]) goes to a file in a
//! temporary directory and only the rest stays in memory, so that a capture with hundreds of
//! live tracks keeps a checkpoint every few hundred frames for an hour within
//! [`MAX_CHECKPOINT_BYTES`] of memory and [`MAX_SPILL_BYTES`] of disk. A restore reads the file
//! back.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

use beacon_capture::read_ahead::for_each_frame_overlapped;
use beacon_capture::{Capture, CaptureFrames, FrameSource};
use beacon_core::Id;
use host_decoder::checkpoint::PackedDecoder;
use host_decoder::pipeline::Decoder;
use host_decoder::session::DecodeSession;

use crate::error_chain;
use crate::model::{CaptureInfo, FrameResult, Timeline, TrackModel};

/// Frames between two checkpoints at the start (the spacing doubles when the store is full).
pub const CHECKPOINT_EVERY: usize = 100;

/// Checkpoints kept at most (whatever their size).
pub const MAX_CHECKPOINTS: usize = 4096;

/// Estimated bytes of memory the checkpoints may hold together. A decoder's state is mostly
/// its live tracks: on the 1600x1200 day drive, with about 236 live junk tracks, a checkpoint
/// is about 16 MiB in memory, or about 0.4 MiB with its bulk state spilled to disk (measured,
/// see the README).
pub const MAX_CHECKPOINT_BYTES: usize = 1 << 30;

/// Bytes of spilled bulk state the checkpoints may hold together on disk (about 3 700
/// checkpoints of the day drive's, compressed).
pub const MAX_SPILL_BYTES: u64 = 16 << 30;

/// zstd level of the spilled bulk state (the fastest).
const SPILL_ZSTD_LEVEL: i32 = 1;

/// The heap bytes a checkpoint of `dec` holds, estimated from what the decoder shows: each
/// live or lost track's path and signal ([`host_decoder::signal::TrackSignal::heap_bytes`]:
/// clock hypotheses, evidence, history), and the kept report entries, with history segments
/// that earlier checkpoints share counted in equal shares.
pub fn estimated_bytes(dec: &Decoder) -> usize {
    use std::mem::{size_of, size_of_val};
    let track = |t: &host_decoder::pipeline::Track| {
        t.path.fair_bytes() + t.signal.heap_bytes() + size_of::<host_decoder::pipeline::Track>()
    };
    let report = |r: &host_decoder::TrackReport| {
        size_of_val(r.path.as_slice())
            + r.bits.len() * (1 + size_of::<u64>())
            + size_of::<host_decoder::TrackReport>()
    };
    let closed = dec.closed_reports();
    // The report entries are shared by segments too: those in sealed segments count in the
    // shares that `fair_bytes` gives them, the open segment's in full.
    let entries = closed.len().max(1);
    let per_entry = closed.iter().map(report).sum::<usize>() / entries;
    dec.active_tracks()
        .iter()
        .chain(dec.lost_tracks())
        .map(track)
        .sum::<usize>()
        + closed.fair_bytes() / size_of::<host_decoder::TrackReport>().max(1) * per_entry
        + size_of::<Decoder>()
}

/// Bytes free to an unprivileged user in the file system of `dir`, and whether that file
/// system is in memory (tmpfs, ramfs).
#[cfg(unix)]
fn free_disk(dir: &std::path::Path) -> Result<(u64, bool), String> {
    let st = rustix::fs::statvfs(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let free = st.f_bavail.saturating_mul(st.f_frsize);
    #[cfg(any(target_os = "linux", target_os = "android"))]
    let in_memory = {
        const TMPFS_MAGIC: u64 = 0x0102_1994;
        const RAMFS_MAGIC: u64 = 0x8584_58f6;
        let fs = rustix::fs::statfs(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        // The magic is a 32-bit word, in a signed field of the platform's width.
        matches!(fs.f_type as u64 & 0xffff_ffff, TMPFS_MAGIC | RAMFS_MAGIC)
    };
    #[cfg(not(any(target_os = "linux", target_os = "android")))]
    let in_memory = false;
    Ok((free, in_memory))
}

/// Without a way to ask, the limit stands as given.
#[cfg(not(unix))]
fn free_disk(_dir: &std::path::Path) -> Result<(u64, bool), String> {
    Ok((u64::MAX, false))
}

/// Start of a spill directory's name; the process id and a random part follow.
const SPILL_PREFIX: &str = "irbeacon-checkpoints-";

/// Removes the spill directories in `parent` whose process no longer runs (on Linux, where
/// `/proc` says; elsewhere nothing is removed): a viewer ended by a signal leaves its
/// directory behind, up to [`MAX_SPILL_BYTES`] of it. Returns how many were removed.
/// Directories it cannot remove (another user's) are left. A viewer in another PID namespace
/// sharing the directory would look dead: give it a `TMPDIR` of its own.
pub fn remove_stale_spills(parent: &std::path::Path) -> usize {
    if !std::path::Path::new("/proc/self").exists() {
        return 0;
    }
    let Ok(entries) = std::fs::read_dir(parent) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(SPILL_PREFIX)) else {
            continue;
        };
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if !process_runs(pid) && std::fs::remove_dir_all(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

/// Whether process `pid` runs, by `/proc` (a zombie, dead but not yet reaped, does not).
fn process_runs(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name, which may hold anything.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_none_or(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// One kept decoder state: whole in memory, or packed with its bulk state in a file.
#[derive(Debug, Clone)]
pub enum Checkpoint {
    /// The whole state.
    Held(Arc<Decoder>),
    /// The state less its bulk, which is in a file that goes when the last handle does.
    Spilled(Arc<Spilled>),
}

/// A checkpoint whose bulk state is in a file of the store's spill directory.
#[derive(Debug)]
pub struct Spilled {
    packed: PackedDecoder,
    path: PathBuf,
    /// Bytes of the file (compressed).
    file_bytes: usize,
    /// The directory lives as long as any of its files.
    _dir: Arc<tempfile::TempDir>,
}

impl Drop for Spilled {
    fn drop(&mut self) {
        // Nothing to report to: a file left behind goes with its temporary directory.
        let _ = std::fs::remove_file(&self.path);
    }
}

impl Checkpoint {
    /// The decoder state, read back from its file when spilled.
    pub fn restore(&self) -> Result<Decoder, String> {
        match self {
            Checkpoint::Held(d) => Ok((**d).clone()),
            Checkpoint::Spilled(s) => {
                let at = |e: &dyn std::fmt::Display| {
                    format!("checkpoint file {}: {e}", s.path.display())
                };
                let z = std::fs::read(&s.path).map_err(|e| at(&e))?;
                let bulk = zstd::bulk::decompress(&z, s.packed.bulk_len()).map_err(|e| at(&e))?;
                s.packed.unpack(&bulk).map_err(|e| at(&e))
            }
        }
    }

    /// Live and lost tracks in the state.
    pub fn tracks(&self) -> usize {
        match self {
            Checkpoint::Held(d) => d.active_tracks().len() + d.lost_tracks().len(),
            Checkpoint::Spilled(s) => s.packed.tracks(),
        }
    }

    /// Bytes of its file of bulk state on disk, compressed (0 when held).
    pub fn spilled_bytes(&self) -> usize {
        match self {
            Checkpoint::Held(_) => 0,
            Checkpoint::Spilled(s) => s.file_bytes,
        }
    }
}

/// Where and how much a store spills.
#[derive(Debug)]
struct Spill {
    dir: Arc<tempfile::TempDir>,
    max_bytes: u64,
    /// Files written, for unique names.
    written: u64,
}

/// A kept checkpoint and its estimated bytes in memory (on disk: its file's,
/// [`Checkpoint::spilled_bytes`]).
#[derive(Debug)]
struct Kept {
    state: Checkpoint,
    memory: usize,
}

/// The decoder states kept while decoding forward: the state before frame `i` for every `i`
/// that is a multiple of [`Checkpoints::every`].
#[derive(Debug)]
pub struct Checkpoints {
    every: usize,
    max: usize,
    max_bytes: usize,
    bytes: usize,
    disk: u64,
    spill: Option<Spill>,
    spill_error: Option<String>,
    /// Packing buffer, reused.
    bulk: Vec<u8>,
    states: BTreeMap<usize, Kept>,
    thinned: u32,
}

impl Checkpoints {
    /// An empty store holding its checkpoints in memory: a checkpoint every `every` frames (at
    /// least 1), at most `max` (at least 2) and at most `max_bytes` estimated bytes
    /// ([`estimated_bytes`]) together.
    pub fn new(every: usize, max: usize, max_bytes: usize) -> Checkpoints {
        Checkpoints {
            every: every.max(1),
            max: max.max(2),
            max_bytes,
            bytes: 0,
            disk: 0,
            spill: None,
            spill_error: None,
            bulk: Vec::new(),
            states: BTreeMap::new(),
            thinned: 0,
        }
    }

    /// The same store spilling each checkpoint's bulk state to a new temporary directory
    /// (in `std::env::temp_dir()`, `TMPDIR`), at most `max_disk` bytes of it. Without a
    /// directory (it cannot be made) the store holds its checkpoints in memory and
    /// [`Checkpoints::spill_error`] says why.
    ///
    /// The limit is lowered to half the space free there, and a directory in memory (tmpfs)
    /// is not used: the checkpoints would take memory all the same.
    pub fn spilling(self, max_disk: u64) -> Checkpoints {
        self.spilling_in(&std::env::temp_dir(), max_disk)
    }

    /// [`Checkpoints::spilling`] to a new directory in `parent`. Directories that viewers
    /// which no longer run left there (killed before they could remove them) are removed
    /// first ([`remove_stale_spills`]).
    pub fn spilling_in(mut self, parent: &std::path::Path, max_disk: u64) -> Checkpoints {
        remove_stale_spills(parent);
        let made = tempfile::Builder::new()
            .prefix(&format!("{SPILL_PREFIX}{}-", std::process::id()))
            .tempdir_in(parent);
        let dir = match made {
            Ok(dir) => dir,
            Err(e) => {
                self.spill_error = Some(format!("no spill directory for checkpoints: {e}"));
                return self;
            }
        };
        match free_disk(dir.path()) {
            Ok((free, in_memory)) if !in_memory => {
                self.spill = Some(Spill {
                    dir: Arc::new(dir),
                    max_bytes: max_disk.min(free / 2),
                    written: 0,
                });
            }
            Ok(_) => {
                self.spill_error = Some(format!(
                    "{} is in memory (tmpfs): checkpoints are held instead of spilled \
                     (set TMPDIR to a directory on disk)",
                    dir.path().display()
                ));
            }
            Err(e) => self.spill_error = Some(e),
        }
        self
    }

    /// The viewer's store: [`CHECKPOINT_EVERY`], [`MAX_CHECKPOINTS`], [`MAX_CHECKPOINT_BYTES`],
    /// spilling at most [`MAX_SPILL_BYTES`].
    pub fn viewer() -> Checkpoints {
        Checkpoints::new(CHECKPOINT_EVERY, MAX_CHECKPOINTS, MAX_CHECKPOINT_BYTES)
            .spilling(MAX_SPILL_BYTES)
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

    /// Estimated bytes of memory the checkpoints kept hold ([`estimated_bytes`], less what
    /// is spilled).
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Bytes of spilled bulk state on disk.
    pub fn disk_bytes(&self) -> u64 {
        self.disk
    }

    /// The spill directory, when the store spills.
    pub fn spill_dir(&self) -> Option<&std::path::Path> {
        self.spill.as_ref().map(|s| s.dir.path())
    }

    /// Why the store does not spill (any more), when it was asked to.
    pub fn spill_error(&self) -> Option<&str> {
        self.spill_error.as_deref()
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
    /// ([`Decoder::checkpoint`], or [`Decoder::pack`] and a file when spilling) when `next` is
    /// a multiple of the spacing; returns whether it did. Over the count, memory or disk
    /// limit, every other checkpoint goes (the spacing doubles). A file that cannot be written
    /// ends spilling (the checkpoints are held in memory from then on).
    pub fn offer(&mut self, next: usize, dec: &Decoder) -> bool {
        if !next.is_multiple_of(self.every) || self.states.contains_key(&next) {
            return false;
        }
        let size = estimated_bytes(dec);
        let kept = match self.spill.as_mut() {
            Some(sp) => {
                let packed = dec.pack(&mut self.bulk);
                sp.written += 1;
                let path = sp
                    .dir
                    .path()
                    .join(format!("{next}-{}.bulk.zst", sp.written));
                // The hypotheses and evidence compress about 3.5-fold at zstd's fastest level
                // (15.2 MiB to 4.35 MiB on the day drive), a few tens of milliseconds each way.
                let written = zstd::bulk::compress(&self.bulk, SPILL_ZSTD_LEVEL)
                    .and_then(|z| std::fs::write(&path, &z).map(|()| z.len()));
                match written {
                    Ok(len) => Some(Kept {
                        memory: size.saturating_sub(self.bulk.len()),
                        state: Checkpoint::Spilled(Arc::new(Spilled {
                            packed,
                            path,
                            file_bytes: len,
                            _dir: Arc::clone(&sp.dir),
                        })),
                    }),
                    Err(e) => {
                        let _ = std::fs::remove_file(&path);
                        self.spill_error = Some(format!(
                            "cannot write checkpoint file {}: {e}",
                            path.display()
                        ));
                        self.spill = None;
                        None
                    }
                }
            }
            None => None,
        };
        let kept = kept.unwrap_or_else(|| Kept {
            state: Checkpoint::Held(Arc::new(dec.checkpoint())),
            memory: size,
        });
        self.bytes += kept.memory;
        self.disk += kept.state.spilled_bytes() as u64;
        self.states.insert(next, kept);
        let max_disk = self.spill.as_ref().map_or(u64::MAX, |s| s.max_bytes);
        while (self.states.len() > self.max || self.bytes > self.max_bytes || self.disk > max_disk)
            && self.states.len() > 1
        {
            self.every = self.every.saturating_mul(2);
            let every = self.every;
            self.states.retain(|&k, _| k.is_multiple_of(every));
            self.bytes = self.states.values().map(|s| s.memory).sum();
            self.disk = self
                .states
                .values()
                .map(|s| s.state.spilled_bytes() as u64)
                .sum();
            self.thinned += 1;
        }
        true
    }

    /// The checkpoint nearest at or before frame `frame`: the frame it was taken before, and
    /// the state (to [`Checkpoint::restore`] without holding the store's lock).
    pub fn at_or_before(&self, frame: usize) -> Option<(usize, Checkpoint)> {
        self.states
            .range(..=frame)
            .next_back()
            .map(|(&k, d)| (k, d.state.clone()))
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
    dec: Option<DecodeSession>,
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
            self.dec = Some(DecodeSession::from_decoder(
                "seek",
                state.restore()?,
                Default::default(),
            ));
            self.next = at;
            self.frames = Some(self.cap.frames_from(at));
            self.scratch = Timeline::new(self.total, &self.ids);
            restored = Some(at);
        }
        let mut decoded = 0;
        if frame + 1 - self.next > READ_AHEAD_FROM {
            // A long way to go: read (and decompress) on another thread while decoding.
            let Some(dec) = self.dec.as_mut() else {
                return Err("the seek engine lost its state".into());
            };
            let (scratch, next) = (&mut self.scratch, &mut self.next);
            let read = read_ahead(self.cap, *next, frame, |f| {
                decode_toward(dec, scratch, f, frame, keep, out)?;
                *next = f.index + 1;
                decoded += 1;
                Ok(())
            });
            if let Err(e) = read {
                self.dec = None;
                return Err(e);
            }
            self.frames = Some(self.cap.frames_from(self.next));
        }
        let (Some(dec), Some(frames)) = (self.dec.as_mut(), self.frames.as_mut()) else {
            return Err("the seek engine lost its state".into());
        };
        while self.next <= frame {
            match frames.next_frame() {
                Some(Ok(f)) => {
                    if let Err(e) = decode_toward(dec, &mut self.scratch, &f, frame, keep, out) {
                        self.dec = None;
                        return Err(e);
                    }
                    self.next = f.index + 1;
                    decoded += 1;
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
        self.dec.as_ref().map(DecodeSession::decoder)
    }
}

/// Decodes `f` on a seek's way to `frame`: the tracks are copied at `frame` (the decoder holds
/// their history; models of tracks that ended on the way are swept then), and the full results
/// of the last `keep` frames go to `out`.
fn decode_toward(
    session: &mut DecodeSession,
    scratch: &mut Timeline,
    f: &beacon_capture::Frame<'_>,
    frame: usize,
    keep: usize,
    out: &mut dyn FnMut(FrameResult),
) -> Result<(), String> {
    session.feed(Ok(*f), &mut ()).map_err(|e| error_chain(&e))?;
    let dec = session.decoder();
    if f.index >= frame {
        scratch.observe_tracks(f.t_ns, dec);
    }
    if frame - f.index.min(frame) < keep.max(1) {
        out(FrameResult::of(f.index, f.t_ns, dec));
    }
    Ok(())
}

/// Frames to decode above which a seek reads ahead on another thread ([`read_ahead`]).
const READ_AHEAD_FROM: usize = 8;

/// Calls `each` with the frames `from..=to` of `cap`, in order, while another thread reads
/// and decompresses the next ones ([`for_each_frame_overlapped`]). On a compressed capture
/// reading costs about as much as decoding, so a seek takes about half the time with two
/// cores. A read error, or the capture ending before `to`, is the error.
fn read_ahead(
    cap: &Capture,
    from: usize,
    to: usize,
    mut each: impl FnMut(&beacon_capture::Frame<'_>) -> Result<(), String>,
) -> Result<(), String> {
    let mut next = from;
    let mut frames = cap.frames_from(from);
    for_each_frame_overlapped(&mut frames, |f| {
        let f = f.map_err(|e| error_chain(&e))?;
        each(f)?;
        next = f.index + 1;
        Ok::<bool, String>(f.index < to)
    })?;
    if next <= to {
        return Err(format!("the capture ended before frame {to}"));
    }
    Ok(())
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
    /// Heap bytes of the last checkpoint as the store keeps it (packed when it spills): what
    /// [`CLONES`] such checkpoints of the same state allocate, divided by their number (NaN
    /// without a heap counter).
    pub checkpoint_bytes: f64,
    /// Bytes of the last checkpoint's file of bulk state, compressed (0 when the store does
    /// not spill).
    pub spilled_bytes: usize,
    /// Estimated bytes in memory of all the checkpoints kept ([`Checkpoints::bytes`]).
    pub store_bytes: usize,
    /// Bytes on disk of all the checkpoints kept ([`Checkpoints::disk_bytes`]).
    pub store_disk: u64,
    /// Why the store did not spill, if it did not ([`Checkpoints::spill_error`]).
    pub spill_error: Option<String>,
    /// The last checkpoint's whole size as the store estimates it ([`estimated_bytes`]).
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
    every: Option<usize>,
    heap: Option<fn() -> usize>,
) -> Result<SeekBench, crate::ViewerError> {
    use crate::ViewerError;
    let cap = beacon_capture::open_capture(&info.path, &info.options).map_err(|source| {
        ViewerError::Open {
            path: info.path.clone(),
            source,
        }
    })?;
    let (tl, ckpts, decode_s) = decode_forward(&cap, info, cfg, ids, every)?;
    let n = tl.decoded();
    let (checkpoints, every, last, store_bytes, store_disk, spill_error) = {
        let c = ckpts.lock().unwrap_or_else(|p| p.into_inner());
        (
            c.len(),
            c.every(),
            c.at_or_before(usize::MAX),
            c.bytes(),
            c.disk_bytes(),
            c.spill_error().map(str::to_string),
        )
    };
    let restored = match &last {
        Some((_, ck)) => Some(
            ck.restore()
                .map_err(|reason| ViewerError::Render { reason })?,
        ),
        None => None,
    };
    let spilled_bytes = last.as_ref().map_or(0, |l| l.1.spilled_bytes());
    let estimated = restored.as_ref().map_or(0, estimated_bytes);
    let live_tracks = last.as_ref().map_or(0, |l| l.1.tracks());
    let checkpoint_bytes = match (&restored, heap) {
        (Some(state), Some(heap)) => measured_checkpoint_bytes(state, spilled_bytes > 0, heap),
        _ => f64::NAN,
    };
    let (forward, backward, max_decoded) = time_seeks(&cap, info, ids, &ckpts, n, seeks)?;
    Ok(SeekBench {
        frames: n,
        decode_s,
        checkpoints,
        every,
        checkpoint_bytes,
        spilled_bytes,
        store_bytes,
        store_disk,
        spill_error,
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

/// Decodes all of `cap` forward as the viewer's decoder thread does, filling a timeline and a
/// checkpoint store (checkpoints `every` frames, else the viewer's store); gives them with the
/// decode's seconds.
fn decode_forward(
    cap: &Capture,
    info: &CaptureInfo,
    cfg: &host_decoder::DecoderConfig,
    ids: &[Id],
    every: Option<usize>,
) -> Result<(Timeline, std::sync::Mutex<Checkpoints>, f64), crate::ViewerError> {
    use crate::ViewerError;
    use std::time::Instant;
    // As the viewer's decoder thread runs it.
    let mut cfg = cfg.clone();
    cfg.all_tracks = false;
    let mut session = DecodeSession::new("bench", cfg, ids, Default::default())
        .map_err(|source| ViewerError::Config { source })?;
    let mut tl = Timeline::new(info.frame_count, ids);
    let store = match every {
        Some(every) => {
            Checkpoints::new(every, MAX_CHECKPOINTS, MAX_CHECKPOINT_BYTES).spilling(MAX_SPILL_BYTES)
        }
        None => Checkpoints::viewer(),
    };
    let ckpts = std::sync::Mutex::new(store);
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
            .offer(f.index, session.decoder());
        session
            .feed(Ok(f), &mut ())
            .map_err(|source| ViewerError::Decode { source })?;
        tl.observe(f.index, f.t_ns, session.decoder());
    }
    let decode_s = start.elapsed().as_secs_f64();
    drop(frames);
    Ok((tl, ckpts, decode_s))
}

/// What [`CLONES`] more checkpoints of `state` take in memory each, by the `heap` counter, as
/// the store keeps them (packed when it `spills`: the packing buffer is left out).
fn measured_checkpoint_bytes(state: &Decoder, spills: bool, heap: fn() -> usize) -> f64 {
    let mut bulk = Vec::new();
    let before = heap();
    let (mut packed, mut held) = (Vec::new(), Vec::new());
    for _ in 0..CLONES {
        if spills {
            packed.push(state.pack(&mut bulk));
        } else {
            held.push(state.checkpoint());
        }
    }
    let after = heap();
    drop((packed, held));
    after.saturating_sub(before).saturating_sub(bulk.capacity()) as f64 / CLONES as f64
}

/// Times `seeks` seeks over the `n` decoded frames of `cap` in a golden-ratio sequence, each
/// restoring from `ckpts`, decoding to the frame and reading its pixels; gives the forward and
/// backward seeks' times and the most frames a seek decoded.
fn time_seeks(
    cap: &Capture,
    info: &CaptureInfo,
    ids: &[Id],
    ckpts: &std::sync::Mutex<Checkpoints>,
    n: usize,
    seeks: usize,
) -> Result<(Times, Times, usize), crate::ViewerError> {
    use crate::ViewerError;
    use std::time::Instant;
    let mut engine = SeekEngine::new(cap, info, ids);
    let (mut forward, mut backward) = (Times::default(), Times::default());
    let mut max_decoded = 0;
    let mut at = 0usize;
    for i in 0..seeks {
        let frac = (0.5 + i as f64 * 0.618_033_988_749_895).fract();
        let want = ((frac * n as f64) as usize).min(n.saturating_sub(1));
        let t = Instant::now();
        let out = engine
            .seek(want, 1, ckpts, &mut |_| {})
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
    Ok((forward, backward, max_decoded))
}
