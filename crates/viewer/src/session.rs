//! Background work of the viewer: the decoder running forward through the capture in a worker
//! thread (filling a shared [`Timeline`] and keeping [`Checkpoints`] of its state), the seeker
//! that decodes the frame in view again from the nearest checkpoint when its full result is no
//! longer kept, and a frame loader that fetches pixels for display.
//!
//! Both threads open the capture themselves, so the borrowed frame iterators of
//! `host-decoder` live entirely inside one thread.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use beacon_capture::{open_capture, Frame, FrameSource};
use beacon_core::Id;
use host_decoder::pipeline::Decoder;
use host_decoder::session::{DecodeSession, HookError, SessionHooks};
use host_decoder::DecoderConfig;

use crate::error_chain;
use crate::model::{file_name, CaptureInfo, OwnedFrame, Timeline};
use crate::seek::{Checkpoints, SeekEngine, SeekOutcome};

/// Called from worker threads when there is something new to show (a repaint request).
pub type Waker = Arc<dyn Fn() + Send + Sync>;

type Shared<T> = Arc<(Mutex<T>, Condvar)>;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic in a worker leaves the data as it was after the last complete frame.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The decoder running over a capture in a worker thread, or the tracks of a loaded report.
pub struct BackgroundDecode {
    shared: Shared<Timeline>,
    cancel: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
    cfg: DecoderConfig,
    checkpoints: Arc<Mutex<Checkpoints>>,
    seeker: Option<Seeker>,
}

impl std::fmt::Debug for BackgroundDecode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BackgroundDecode")
            .field("mode", &self.cfg.mode_name())
            .finish()
    }
}

impl BackgroundDecode {
    /// Starts decoding `info`'s capture from its first frame with `cfg` and the known `ids`.
    /// A configuration the decoder refuses gives a finished timeline with that error.
    pub fn start(
        info: &CaptureInfo,
        cfg: DecoderConfig,
        ids: Vec<Id>,
        wake: Option<Waker>,
    ) -> BackgroundDecode {
        let shared: Shared<Timeline> = Arc::new((
            Mutex::new(Timeline::new(info.frame_count, &ids)),
            Condvar::new(),
        ));
        let cancel = Arc::new(AtomicBool::new(false));
        let checkpoints = Arc::new(Mutex::new(Checkpoints::viewer()));
        let seeker = Seeker::new(
            info,
            &ids,
            checkpoints.clone(),
            shared.clone(),
            wake.clone(),
        );
        let handle = {
            let (shared, cancel, cfg, info, ckpts) = (
                shared.clone(),
                cancel.clone(),
                cfg.clone(),
                info.clone(),
                checkpoints.clone(),
            );
            std::thread::Builder::new()
                .name("viewer-decode".into())
                .spawn(move || {
                    decode_worker(&info, cfg, &ids, &shared, &ckpts, &cancel, wake.as_ref())
                })
                .ok()
        };
        if handle.is_none() {
            let mut tl = lock(&shared.0);
            tl.done = true;
            tl.error = Some("cannot start the decoder thread".into());
        }
        BackgroundDecode {
            shared,
            cancel,
            handle,
            cfg,
            checkpoints,
            seeker,
        }
    }

    /// A session showing a loaded report's tracks (nothing is decoded).
    pub fn from_timeline(timeline: Timeline, cfg: DecoderConfig) -> BackgroundDecode {
        BackgroundDecode {
            shared: Arc::new((Mutex::new(timeline), Condvar::new())),
            cancel: Arc::new(AtomicBool::new(false)),
            handle: None,
            cfg,
            checkpoints: Arc::new(Mutex::new(Checkpoints::viewer())),
            seeker: None,
        }
    }

    /// The checkpoints kept so far (locked: keep the guard briefly).
    pub fn checkpoints(&self) -> MutexGuard<'_, Checkpoints> {
        lock(&self.checkpoints)
    }

    /// Asks for frame `index`'s full result to be decoded again from the nearest checkpoint
    /// (when the timeline no longer keeps it); it appears in the timeline, with the tracks alive
    /// then in [`Timeline::seek_tracks`].
    pub fn seek(&self, index: usize) {
        if let Some(s) = &self.seeker {
            s.request(index);
        }
    }

    /// Seeks to frame `index` and waits for it at most `timeout`.
    pub fn seek_blocking(&self, index: usize, timeout: Duration) -> Result<SeekOutcome, String> {
        match &self.seeker {
            Some(s) => s.get_blocking(index, timeout),
            None => Err("nothing is decoded in this session".into()),
        }
    }

    /// The configuration being decoded with.
    pub fn config(&self) -> &DecoderConfig {
        &self.cfg
    }

    /// The timeline as decoded so far (locked: keep the guard briefly).
    pub fn timeline(&self) -> MutexGuard<'_, Timeline> {
        lock(&self.shared.0)
    }

    /// A handle on the timeline that does not borrow the session.
    pub fn handle(&self) -> TimelineHandle {
        TimelineHandle(self.shared.clone())
    }

    /// Blocks until `frames` frames are decoded or decoding is done, at most `timeout`;
    /// returns whether that happened in time.
    pub fn wait_for(&self, frames: usize, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut tl = lock(&self.shared.0);
        while !(tl.done || tl.frames.len() >= frames) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            tl = self
                .shared
                .1
                .wait_timeout(tl, left)
                .map_or_else(|p| p.into_inner().0, |r| r.0);
        }
        true
    }

    /// Blocks until decoding is done, at most `timeout`.
    pub fn wait_done(&self, timeout: Duration) -> bool {
        self.wait_for(usize::MAX, timeout)
    }
}

/// Shared access to a session's timeline.
#[derive(Clone)]
pub struct TimelineHandle(Shared<Timeline>);

impl std::fmt::Debug for TimelineHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TimelineHandle").finish()
    }
}

impl TimelineHandle {
    /// The timeline, locked (the decoder waits while the guard lives; never lock twice).
    pub fn lock(&self) -> MutexGuard<'_, Timeline> {
        lock(&self.0 .0)
    }
}

impl Drop for BackgroundDecode {
    fn drop(&mut self) {
        self.seeker = None;
        self.cancel.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// How often a worker wakes the UI while it makes progress.
const WAKE_EVERY: Duration = Duration::from_millis(100);

fn decode_worker(
    info: &CaptureInfo,
    cfg: DecoderConfig,
    ids: &[Id],
    shared: &Shared<Timeline>,
    ckpts: &Mutex<Checkpoints>,
    cancel: &AtomicBool,
    wake: Option<&Waker>,
) {
    let finish = |error: Option<String>, report| {
        let mut tl = lock(&shared.0);
        tl.done = true;
        tl.error = error;
        tl.report = report;
        drop(tl);
        shared.1.notify_all();
        if let Some(w) = wake {
            w();
        }
    };
    // Closed tracks that never named an identifier are counted, not kept (as `irbeacon decode`
    // does): the decoder's memory, and so each checkpoint's, stays bounded on long recordings.
    let mut cfg = cfg;
    cfg.all_tracks = false;
    let name = file_name(&info.path);
    let mut session = match DecodeSession::new(&name, cfg, ids, Default::default()) {
        Ok(d) => d,
        Err(e) => {
            return finish(
                Some(format!("invalid decoder parameters: {}", error_chain(&e))),
                None,
            )
        }
    };
    let cap = match open_capture(&info.path, &info.options) {
        Ok(c) => c,
        Err(e) => {
            return finish(
                Some(format!(
                    "cannot open {}: {}",
                    info.path.display(),
                    error_chain(&e)
                )),
                None,
            )
        }
    };
    let mut frames = cap.frames();
    let mut hooks = WorkerHooks {
        shared,
        ckpts,
        cancel,
        wake,
        last_wake: Instant::now(),
    };
    // As `decode` does: a frame that cannot be read is skipped and counted in the report.
    let ran = session.run(&mut frames, &mut hooks);
    if cancel.load(Ordering::Relaxed) {
        return;
    }
    if let Err(e) = ran {
        return finish(Some(error_chain(&e)), Some(session.report()));
    }
    match session.finish(&mut ()) {
        Ok(()) => finish(None, Some(session.into_report())),
        Err(e) => finish(Some(error_chain(&e)), Some(session.report())),
    }
}

/// The decoder thread's work per frame: checkpoints before it, the timeline after it.
struct WorkerHooks<'a> {
    shared: &'a Shared<Timeline>,
    ckpts: &'a Mutex<Checkpoints>,
    cancel: &'a AtomicBool,
    wake: Option<&'a Waker>,
    last_wake: Instant,
}

impl SessionHooks for WorkerHooks<'_> {
    fn before(&mut self, f: &Frame<'_>, dec: &Decoder) {
        lock(self.ckpts).offer(f.index, dec);
    }

    fn decoded(&mut self, f: &Frame<'_>, dec: &Decoder) -> Result<(), HookError> {
        lock(&self.shared.0).observe(f.index, f.t_ns, dec);
        self.shared.1.notify_all();
        if let Some(w) = self.wake {
            if self.last_wake.elapsed() >= WAKE_EVERY {
                w();
                self.last_wake = Instant::now();
            }
        }
        Ok(())
    }

    fn stop(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

struct SeekState {
    want: Option<usize>,
    /// The last seek done, or its error.
    served: Option<(usize, Result<SeekOutcome, String>)>,
    quit: bool,
}

/// Full results a seek hands to the timeline: the asked frame and those just before it (so that
/// stepping back a few frames needs no seek).
const SEEK_DETAIL: usize = 32;

/// Decodes the frame in view again, in a worker thread, from the nearest checkpoint (see
/// [`crate::seek`]); the results go into the session's timeline.
struct Seeker {
    shared: Shared<SeekState>,
    handle: Option<JoinHandle<()>>,
}

impl Seeker {
    fn new(
        info: &CaptureInfo,
        ids: &[Id],
        ckpts: Arc<Mutex<Checkpoints>>,
        timeline: Shared<Timeline>,
        wake: Option<Waker>,
    ) -> Option<Seeker> {
        let shared: Shared<SeekState> = Arc::new((
            Mutex::new(SeekState {
                want: None,
                served: None,
                quit: false,
            }),
            Condvar::new(),
        ));
        let (info, ids, st) = (info.clone(), ids.to_vec(), shared.clone());
        let handle = std::thread::Builder::new()
            .name("viewer-seek".into())
            .spawn(move || seek_worker(&info, &ids, &st, &ckpts, &timeline, wake.as_ref()))
            .ok()?;
        Some(Seeker {
            shared,
            handle: Some(handle),
        })
    }

    fn request(&self, index: usize) {
        let mut st = lock(&self.shared.0);
        // A frame served before is asked again when its result has been dropped since (the
        // caller asks only for frames it lacks); one that failed is not tried again.
        let again = st
            .served
            .as_ref()
            .is_some_and(|s| s.0 == index && s.1.is_ok());
        if st.want != Some(index) || again {
            st.want = Some(index);
            st.served = None;
            self.shared.1.notify_all();
        }
    }

    fn get_blocking(&self, index: usize, timeout: Duration) -> Result<SeekOutcome, String> {
        let deadline = Instant::now() + timeout;
        let mut st = lock(&self.shared.0);
        st.served = None;
        st.want = Some(index);
        self.shared.1.notify_all();
        wait_until(&self.shared, st, deadline, |st| {
            st.served
                .as_ref()
                .filter(|(i, _)| *i == index)
                .map(|(_, r)| r.clone())
        })
        .unwrap_or_else(|| Err(format!("frame {index} was not decoded within {timeout:?}")))
    }
}

impl Drop for Seeker {
    fn drop(&mut self) {
        stop_worker(&self.shared, &mut self.handle, |st| st.quit = true);
    }
}

/// Waits on `shared` (its guard `st` held) until `ready` gives a result, or `None` once
/// `deadline` has passed.
fn wait_until<T, R>(
    shared: &Shared<T>,
    mut st: MutexGuard<'_, T>,
    deadline: Instant,
    mut ready: impl FnMut(&mut T) -> Option<R>,
) -> Option<R> {
    loop {
        if let Some(r) = ready(&mut st) {
            return Some(r);
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        st = shared
            .1
            .wait_timeout(st, left)
            .map_or_else(|p| p.into_inner().0, |r| r.0);
    }
}

/// Tells a worker thread to quit (`quit` sets its flag), wakes it and waits for it.
fn stop_worker<T>(
    shared: &Shared<T>,
    handle: &mut Option<JoinHandle<()>>,
    quit: impl FnOnce(&mut T),
) {
    quit(&mut lock(&shared.0));
    shared.1.notify_all();
    if let Some(h) = handle.take() {
        let _ = h.join();
    }
}

fn seek_worker(
    info: &CaptureInfo,
    ids: &[Id],
    shared: &Shared<SeekState>,
    ckpts: &Mutex<Checkpoints>,
    timeline: &Shared<Timeline>,
    wake: Option<&Waker>,
) {
    let (m, cv) = (&shared.0, &shared.1);
    let cap = open_capture(&info.path, &info.options);
    let mut engine = cap.as_ref().ok().map(|c| SeekEngine::new(c, info, ids));
    loop {
        let want = {
            let mut st = lock(m);
            loop {
                if st.quit {
                    return;
                }
                match st.want {
                    Some(w) if st.served.as_ref().is_none_or(|s| s.0 != w) => break w,
                    _ => st = cv.wait(st).unwrap_or_else(|p| p.into_inner()),
                }
            }
        };
        // Only frames the forward decoder has passed have a checkpoint at or before them that
        // gets there quickly: wait for it (a seek further ahead would decode as far).
        let (decoded, done) = {
            let tl = lock(&timeline.0);
            (tl.decoded(), tl.done)
        };
        if want >= decoded && !done {
            let st = lock(m);
            if !st.quit {
                let _ = cv.wait_timeout(st, Duration::from_millis(50));
            }
            continue;
        }
        let result = match (&mut engine, &cap) {
            (Some(e), _) => {
                let mut pending = VecDeque::with_capacity(SEEK_DETAIL);
                let r = e.seek(want, SEEK_DETAIL, ckpts, &mut |fr| {
                    if pending.len() == SEEK_DETAIL {
                        pending.pop_front();
                    }
                    pending.push_back(fr);
                });
                let mut tl = lock(&timeline.0);
                for fr in pending {
                    tl.insert_detail(fr);
                }
                if r.is_ok() {
                    tl.seek_tracks = e.live_tracks().map(|t| (t.number, t.clone())).collect();
                    tl.seek_frame = Some(want);
                }
                r
            }
            (None, Err(err)) => Err(format!(
                "cannot open {}: {}",
                info.path.display(),
                error_chain(err)
            )),
            (None, Ok(_)) => Err("the seek engine did not start".into()),
        };
        let mut st = lock(m);
        st.served = Some((want, result));
        drop(st);
        cv.notify_all();
        timeline.1.notify_all();
        if let Some(w) = wake {
            w();
        }
    }
}

struct LoaderState {
    want: Option<usize>,
    cache: VecDeque<Arc<OwnedFrame>>,
    error: Option<(usize, String)>,
    quit: bool,
    /// Frames read from the capture so far.
    reads: usize,
}

impl LoaderState {
    fn cached(&self, index: usize) -> Option<Arc<OwnedFrame>> {
        self.cache.iter().find(|f| f.index == index).cloned()
    }
}

/// Fetches frame pixels in a worker thread, keeping the frames just before the asked one so that
/// stepping back is quick. A jump (back, or ahead by more than those) starts reading at the
/// asked frame through the capture's index ([`beacon_capture::Capture::frames_from`]), so it
/// costs the same anywhere in a long recording.
pub struct FrameLoader {
    shared: Shared<LoaderState>,
    handle: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for FrameLoader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameLoader").finish()
    }
}

/// Bytes of pixels the loader keeps.
const CACHE_BYTES: usize = 256 << 20;
/// Frames before the asked one that are kept when reading forward to it.
const KEEP_BEHIND: usize = 24;

impl FrameLoader {
    /// A loader for `info`'s capture.
    pub fn new(info: &CaptureInfo, wake: Option<Waker>) -> FrameLoader {
        let shared: Shared<LoaderState> = Arc::new((
            Mutex::new(LoaderState {
                want: None,
                cache: VecDeque::new(),
                error: None,
                quit: false,
                reads: 0,
            }),
            Condvar::new(),
        ));
        let handle = {
            let (shared, info) = (shared.clone(), info.clone());
            std::thread::Builder::new()
                .name("viewer-frames".into())
                .spawn(move || loader_worker(&info, &shared, wake.as_ref()))
                .ok()
        };
        FrameLoader { shared, handle }
    }

    /// Asks for frame `index`; returns it if it is already there.
    pub fn request(&self, index: usize) -> Option<Arc<OwnedFrame>> {
        let mut st = lock(&self.shared.0);
        if let Some(f) = st.cached(index) {
            return Some(f);
        }
        if st.want != Some(index) {
            st.want = Some(index);
            st.error = None;
            self.shared.1.notify_all();
        }
        None
    }

    /// Frames read from the capture so far (a seek reads the asked frame and at most the 24
    /// before it).
    pub fn frames_read(&self) -> usize {
        lock(&self.shared.0).reads
    }

    /// The error met while reading frame `index`, if any.
    pub fn error_for(&self, index: usize) -> Option<String> {
        lock(&self.shared.0)
            .error
            .as_ref()
            .filter(|e| e.0 == index)
            .map(|e| e.1.clone())
    }

    /// Frame `index`, waiting for it at most `timeout`.
    pub fn get_blocking(&self, index: usize, timeout: Duration) -> Result<Arc<OwnedFrame>, String> {
        if let Some(f) = self.request(index) {
            return Ok(f);
        }
        let deadline = Instant::now() + timeout;
        let st = lock(&self.shared.0);
        wait_until(&self.shared, st, deadline, |st| {
            if let Some(f) = st.cached(index) {
                return Some(Ok(f));
            }
            st.error
                .as_ref()
                .filter(|(i, _)| *i == index)
                .map(|(_, e)| Err(e.clone()))
        })
        .unwrap_or_else(|| Err(format!("frame {index} did not load in {timeout:?}")))
    }
}

impl Drop for FrameLoader {
    fn drop(&mut self) {
        stop_worker(&self.shared, &mut self.handle, |st| st.quit = true);
    }
}

fn loader_worker(info: &CaptureInfo, shared: &Shared<LoaderState>, wake: Option<&Waker>) {
    let (m, cv) = (&shared.0, &shared.1);
    let cap = match open_capture(&info.path, &info.options) {
        Ok(c) => c,
        Err(e) => {
            let mut st = lock(m);
            loop {
                if st.quit {
                    return;
                }
                if let Some(w) = st.want {
                    st.error = Some((
                        w,
                        format!("cannot open {}: {}", info.path.display(), error_chain(&e)),
                    ));
                    cv.notify_all();
                }
                st = cv.wait(st).unwrap_or_else(|p| p.into_inner());
            }
        }
    };
    let mut frames = None;
    let mut next = 0usize;
    loop {
        let want = {
            let mut st = lock(m);
            loop {
                if st.quit {
                    return;
                }
                match st.want {
                    Some(w)
                        if st.cached(w).is_none() && st.error.as_ref().is_none_or(|e| e.0 != w) =>
                    {
                        break w
                    }
                    _ => st = cv.wait(st).unwrap_or_else(|p| p.into_inner()),
                }
            }
        };
        if want >= info.frame_count {
            lock(m).error = Some((
                want,
                format!("frame {want} is past the end ({} frames)", info.frame_count),
            ));
            cv.notify_all();
            continue;
        }
        // Backwards, or further ahead than the frames kept behind: jump there through the
        // capture's index rather than reading every frame in between.
        if frames.is_none() || next > want || want > next + KEEP_BEHIND {
            next = want.saturating_sub(KEEP_BEHIND);
            frames = Some(cap.frames_from(next));
        }
        let Some(src) = frames.as_mut() else { continue };
        let mut reset = false;
        while next <= want {
            match src.next_frame() {
                Some(Ok(f)) => {
                    next = f.index + 1;
                    lock(m).reads += 1;
                    if f.index + KEEP_BEHIND >= want {
                        let owned = Arc::new(OwnedFrame::from_frame(&f));
                        let mut st = lock(m);
                        let per = owned.pixels.len().max(1);
                        let cap_frames = (CACHE_BYTES / per).max(KEEP_BEHIND + 2);
                        st.cache.retain(|c| c.index != owned.index);
                        st.cache.push_back(owned);
                        while st.cache.len() > cap_frames {
                            st.cache.pop_front();
                        }
                    }
                }
                Some(Err(e)) => {
                    lock(m).error = Some((want, error_chain(&e)));
                    reset = true;
                    break;
                }
                None => {
                    lock(m).error = Some((want, format!("the capture ended before frame {want}")));
                    reset = true;
                    break;
                }
            }
            // The asked frame changed to an earlier one: start over for it.
            if lock(m)
                .want
                .is_some_and(|w| w < next.saturating_sub(KEEP_BEHIND))
            {
                break;
            }
        }
        if reset {
            frames = None;
        }
        cv.notify_all();
        if let Some(w) = wake {
            w();
        }
    }
}
