//! One decode run, for every caller: frames in (a [`FrameSource`] read ahead on a second
//! thread, or frames fed one at a time), the decoder with its configuration, a time window,
//! strictness and the accounting of skipped frames; the report and each frame's events out,
//! with [`SessionHooks`] for the caller's per-frame work (events streams, overlays, a live
//! view, checkpoints, a localizer).
//!
//! ```
//! use beacon_capture::Frame;
//! use host_decoder::session::{DecodeSession, SessionOptions};
//! use host_decoder::DecoderConfig;
//! let mut s = DecodeSession::new("tiny", DecoderConfig::robust(), &[], SessionOptions::default())?;
//! let pixels = [0u8; 16 * 12];
//! for i in 0..3 {
//!     let f = Frame::new_checked(i, i as u64 * 10_000_000, 16, 12, 16, &pixels);
//!     s.feed(f, &mut ())?;
//! }
//! s.finish(&mut ())?;
//! let rep = s.into_report();
//! assert_eq!((rep.capture.as_str(), rep.frames, rep.frames_skipped), ("tiny", 3, 0));
//! # Ok::<(), host_decoder::Error>(())
//! ```

use std::fmt::Display;

use beacon_capture::{read_ahead::for_each_frame_overlapped, Frame, FrameSource};
use beacon_core::Id;

use crate::error::Error;
use crate::pipeline::{DecodeEvent, Decoder, DecoderConfig, FrameStats};
use crate::report::Report;

pub use crate::error::HookError;

/// Which part of the input is decoded, in seconds after the first frame's time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TimeWindow {
    /// Frames before this are read but not decoded.
    pub from_s: Option<f64>,
    /// The first frame after this ends the run.
    pub to_s: Option<f64>,
}

impl TimeWindow {
    /// A window `from_s..=to_s`; both bounds finite and not negative, `from_s <= to_s`.
    pub fn new(from_s: Option<f64>, to_s: Option<f64>) -> Result<TimeWindow, Error> {
        for (name, v) in [("from", from_s), ("to", to_s)] {
            if let Some(v) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(Error::Window {
                    reason: format!("the {name} time {v} s is not a time of 0 s or later"),
                });
            }
        }
        if let (Some(f), Some(t)) = (from_s, to_s) {
            if f > t {
                return Err(Error::Window {
                    reason: format!("the window starts at {f} s, after its end at {t} s"),
                });
            }
        }
        Ok(TimeWindow { from_s, to_s })
    }
}

/// How a [`DecodeSession`] treats its input beyond the decoder's configuration.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SessionOptions {
    /// The part of the input decoded.
    pub window: TimeWindow,
    /// Stop at the first frame that cannot be read or decoded ([`Error::BadFrame`]) instead
    /// of skipping and counting it.
    pub strict: bool,
}

/// What a caller does as a session decodes; every method has a default that does nothing, and
/// `()` is the session without hooks.
pub trait SessionHooks {
    /// An item was taken from the source (a frame or a reader's error): progress.
    fn read(&mut self) {}
    /// `frame` is about to be decoded; `decoder` holds the state before it (a checkpoint taken
    /// here decodes on from `frame`).
    fn before(&mut self, frame: &Frame<'_>, decoder: &Decoder) {
        let _ = (frame, decoder);
    }
    /// `frame` was decoded; `decoder` holds the state after it and its events
    /// ([`Decoder::events`]).
    fn decoded(&mut self, frame: &Frame<'_>, decoder: &Decoder) -> Result<(), HookError> {
        let _ = (frame, decoder);
        Ok(())
    }
    /// A frame was skipped (it is counted in the report) for `reason`.
    fn skipped(&mut self, index: usize, t_ns: u64, reason: &dyn Display) {
        let _ = (index, t_ns, reason);
    }
    /// The input ended and every track was ended; `decoder`'s events are the track ends.
    fn finished(&mut self, decoder: &Decoder) -> Result<(), HookError> {
        let _ = decoder;
        Ok(())
    }
    /// Whether the caller wants the run to stop now (checked before each item).
    fn stop(&self) -> bool {
        false
    }
}

impl SessionHooks for () {}

/// Whether a run goes on after a fed item.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Feed the next frame.
    Continue,
    /// The window has ended; frames fed later are ignored.
    End,
}

/// One decode run: a [`Decoder`] with its input's window, strictness and skipped frames, and
/// the report at the end. See the module documentation.
#[derive(Debug, Clone)]
pub struct DecodeSession {
    decoder: Decoder,
    name: String,
    opts: SessionOptions,
    t0: Option<u64>,
    ended: bool,
}

impl DecodeSession {
    /// A session decoding the capture `name` (the report's `capture`) with `cfg`, naming only
    /// `ids` when the list is not empty.
    pub fn new(
        name: &str,
        cfg: DecoderConfig,
        ids: &[Id],
        opts: SessionOptions,
    ) -> Result<DecodeSession, Error> {
        Ok(DecodeSession::from_decoder(
            name,
            Decoder::new(cfg, ids)?,
            opts,
        ))
    }

    /// A session that goes on from `decoder` (a checkpoint, say).
    pub fn from_decoder(name: &str, decoder: Decoder, opts: SessionOptions) -> DecodeSession {
        DecodeSession {
            decoder,
            name: name.to_string(),
            opts,
            t0: None,
            ended: false,
        }
    }

    /// The decoder, with the state after the last frame fed.
    pub fn decoder(&self) -> &Decoder {
        &self.decoder
    }

    /// The events of the last frame decoded (or of [`DecodeSession::finish`]).
    pub fn events(&self) -> &[DecodeEvent] {
        self.decoder.events()
    }

    /// The capture's name in the report.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether the window has ended (frames fed now are ignored).
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// Decodes every frame of `frames`, read ahead on a second thread, until the source or the
    /// window ends, a hook fails, [`SessionHooks::stop`] says so or (strict) a frame is bad.
    /// A reader's error that concerns one frame only ([`beacon_capture::Error::frame`]) skips
    /// that frame; any other ends the run with it. Call [`DecodeSession::finish`] afterwards.
    pub fn run<S: FrameSource + Send>(
        &mut self,
        frames: &mut S,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), Error> {
        if self.ended {
            return Ok(());
        }
        for_each_frame_overlapped(frames, |item| {
            if hooks.stop() {
                return Ok(false);
            }
            Ok(self.feed(item.copied(), hooks)? == Flow::Continue)
        })
    }

    /// Decodes one frame (or accounts for one the reader could not deliver).
    pub fn feed(
        &mut self,
        item: Result<Frame<'_>, beacon_capture::Error>,
        hooks: &mut dyn SessionHooks,
    ) -> Result<Flow, Error> {
        if self.ended {
            return Ok(Flow::End);
        }
        hooks.read();
        let frame = &match item {
            Ok(f) => f,
            Err(e) => {
                let Some((index, t_ns)) = e.frame() else {
                    return Err(e.into());
                };
                if self.opts.strict {
                    return Err(bad_frame(index, t_ns, &e));
                }
                hooks.skipped(index, t_ns, &e);
                self.decoder.skip_frame(index, t_ns, &e);
                return Ok(Flow::Continue);
            }
        };
        let start = *self.t0.get_or_insert(frame.t_ns);
        let rel = frame.t_ns.saturating_sub(start) as f64 * 1e-9;
        let w = self.opts.window;
        if w.from_s.is_some_and(|f| rel < f) {
            return Ok(Flow::Continue);
        }
        if w.to_s.is_some_and(|t| rel > t) {
            self.ended = true;
            return Ok(Flow::End);
        }
        hooks.before(frame, &self.decoder);
        let stats: FrameStats = self.decoder.process(frame);
        if let Some(problem) = stats.skipped {
            if self.opts.strict {
                return Err(bad_frame(frame.index, frame.t_ns, &problem));
            }
            hooks.skipped(frame.index, frame.t_ns, &problem);
            return Ok(Flow::Continue);
        }
        hooks
            .decoded(frame, &self.decoder)
            .map_err(|source| Error::Hook { source })?;
        Ok(Flow::Continue)
    }

    /// Ends the run: every track is ended (its report entry final, a track end event for each
    /// that named a beacon, given to [`SessionHooks::finished`]). An input of which no frame
    /// could be decoded, only skipped, is [`Error::NothingDecoded`].
    pub fn finish(&mut self, hooks: &mut dyn SessionHooks) -> Result<(), Error> {
        self.ended = true;
        let d = &self.decoder;
        if d.frames() == 0 && d.frames_skipped() > 0 {
            let rep = d.report(&self.name);
            return Err(Error::NothingDecoded {
                skipped: rep.frames_skipped,
                first: rep
                    .skipped_frames
                    .first()
                    .map_or(String::new(), |s| s.reason.clone()),
            });
        }
        self.decoder.finish();
        hooks
            .finished(&self.decoder)
            .map_err(|source| Error::Hook { source })
    }

    /// The report so far, tracks alive included, without ending them.
    pub fn report(&self) -> Report {
        self.decoder.report(&self.name)
    }

    /// The final report (every track ended).
    pub fn into_report(self) -> Report {
        self.decoder.into_report(&self.name)
    }

    /// The decoder, for a caller that goes on without the session.
    pub fn into_decoder(self) -> Decoder {
        self.decoder
    }
}

fn bad_frame(index: usize, t_ns: u64, reason: &dyn Display) -> Error {
    Error::BadFrame {
        index,
        t_ns,
        reason: reason.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_capture::Error as CaptureError;

    fn frame(i: usize, t_ms: u64, px: &[u8]) -> Frame<'_> {
        Frame::new_checked(i, t_ms * 1_000_000, 8, 4, 8, px).unwrap()
    }

    fn short(index: usize) -> CaptureError {
        CaptureError::ShortData {
            path: "test".into(),
            index,
            t_ns: index as u64 * 10_000_000,
            len: 3,
            step: 8,
            height: 4,
        }
    }

    /// Counts what the session told it.
    #[derive(Default)]
    struct Tally {
        read: usize,
        decoded: Vec<usize>,
        skipped: Vec<usize>,
        finished: bool,
    }

    impl SessionHooks for Tally {
        fn read(&mut self) {
            self.read += 1;
        }
        fn decoded(&mut self, f: &Frame<'_>, _: &Decoder) -> Result<(), HookError> {
            self.decoded.push(f.index);
            Ok(())
        }
        fn skipped(&mut self, index: usize, _: u64, _: &dyn Display) {
            self.skipped.push(index);
        }
        fn finished(&mut self, _: &Decoder) -> Result<(), HookError> {
            self.finished = true;
            Ok(())
        }
    }

    #[test]
    fn the_window_decodes_its_frames_and_ends_after_it() {
        let px = [0u8; 32];
        let opts = SessionOptions {
            window: TimeWindow::new(Some(0.02), Some(0.05)).unwrap(),
            strict: false,
        };
        let mut s = DecodeSession::new("w", DecoderConfig::robust(), &[], opts).unwrap();
        let mut tally = Tally::default();
        let mut flows = Vec::new();
        for i in 0..8 {
            flows.push(
                s.feed(Ok(frame(i, i as u64 * 10, &px)), &mut tally)
                    .unwrap(),
            );
        }
        assert_eq!(tally.decoded, [2, 3, 4, 5]);
        assert_eq!(flows[6], Flow::End);
        assert_eq!(tally.read, 7, "nothing is read after the end");
        s.finish(&mut tally).unwrap();
        assert!(tally.finished);
        assert_eq!(s.into_report().frames, 4);
    }

    #[test]
    fn bad_frames_are_skipped_and_counted_or_stop_a_strict_run() {
        let px = [0u8; 32];
        let mut s =
            DecodeSession::new("s", DecoderConfig::robust(), &[], Default::default()).unwrap();
        let mut tally = Tally::default();
        s.feed(Ok(frame(0, 0, &px)), &mut tally).unwrap();
        s.feed(Err(short(1)), &mut tally).unwrap();
        // A frame whose time does not advance is the decoder's own skip.
        s.feed(Ok(frame(2, 0, &px)), &mut tally).unwrap();
        assert_eq!(tally.skipped, [1, 2]);
        let rep = s.report();
        assert_eq!((rep.frames, rep.frames_skipped), (1, 2));

        let strict = SessionOptions {
            strict: true,
            ..Default::default()
        };
        let mut s = DecodeSession::new("s", DecoderConfig::robust(), &[], strict).unwrap();
        s.feed(Ok(frame(0, 0, &px)), &mut ()).unwrap();
        let e = s.feed(Ok(frame(1, 0, &px)), &mut ()).unwrap_err();
        assert!(
            matches!(e, Error::BadFrame { index: 1, .. }),
            "{e}: a frame that does not advance stops a strict run"
        );
        let e = s.feed(Err(short(2)), &mut ()).unwrap_err();
        assert!(e.to_string().contains("frame 2"), "{e}");
    }

    #[test]
    fn an_input_of_only_bad_frames_is_an_error_and_a_fatal_reader_error_ends_the_run() {
        let mut s =
            DecodeSession::new("b", DecoderConfig::robust(), &[], Default::default()).unwrap();
        s.feed(Err(short(0)), &mut ()).unwrap();
        s.feed(Err(short(1)), &mut ()).unwrap();
        let e = s.clone().finish(&mut ()).unwrap_err();
        assert!(matches!(e, Error::NothingDecoded { skipped: 2, .. }), "{e}");
        let fatal = CaptureError::Io {
            path: "cam".into(),
            source: std::io::Error::other("gone"),
        };
        let e = s.feed(Err(fatal), &mut ()).unwrap_err();
        assert!(matches!(e, Error::Capture(_)), "{e}");
    }

    #[test]
    fn a_failing_hook_ends_the_run_with_its_error() {
        struct Fails;
        impl SessionHooks for Fails {
            fn decoded(&mut self, _: &Frame<'_>, _: &Decoder) -> Result<(), HookError> {
                Err("disk full".into())
            }
        }
        let px = [0u8; 32];
        let mut s =
            DecodeSession::new("h", DecoderConfig::robust(), &[], Default::default()).unwrap();
        let e = s.feed(Ok(frame(0, 0, &px)), &mut Fails).unwrap_err();
        assert_eq!(e.to_string(), "disk full");
    }

    #[test]
    fn a_window_ending_before_it_starts_is_refused() {
        assert!(TimeWindow::new(Some(2.0), Some(1.0)).is_err());
        assert!(TimeWindow::new(Some(f64::NAN), None).is_err());
        assert!(TimeWindow::new(None, Some(-1.0)).is_err());
        assert!(TimeWindow::new(Some(0.0), Some(0.0)).is_ok());
    }
}
