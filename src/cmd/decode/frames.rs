//! Decoding one source's frames in a [`DecodeSession`], with `decode`'s outputs as its hooks.

use anyhow::Result;
use beacon_capture::{CaptureWriter, Frame, FrameSource, WriterOptions};
use beacon_core::Id;
use host_decoder::pipeline::{Decoder, DecoderConfig};
use host_decoder::session::{DecodeSession, HookError, SessionHooks, SessionOptions, TimeWindow};
use host_decoder::Report;

use super::live_view::LiveView;
use super::output::{EventSink, Warnings};

use super::{interrupt, Args};

/// Decodes every frame of `frames` in a [`DecodeSession`]: skipped frames counted and warned
/// about (or, with `--strict`, the end), events streamed, overlays written.
pub(super) fn decode_frames<S: FrameSource + Send>(
    frames: &mut S,
    name: &str,
    a: &Args,
    cfg: &DecoderConfig,
    ids: &[Id],
    multi: &indicatif::MultiProgress,
    events: Option<&mut EventSink>,
) -> Result<Report> {
    let opts = SessionOptions {
        window: TimeWindow::new(a.from, a.to)?,
        strict: a.strict,
    };
    let mut session = DecodeSession::new(name, cfg.clone(), ids, opts)?;
    let mut hooks = Outputs {
        bar: multi.add(crate::cmd::progress_bar(frames.len_hint(), name)),
        warnings: Warnings::new(name),
        events,
        live: match a.live_view {
            Some(addr) => Some(LiveView::start(addr, a.live_view_fps)?),
            None => None,
        },
        writer: match &a.annotate {
            Some(p) => Some(CaptureWriter::create(p, &WriterOptions::default())?),
            None => None,
        },
    };
    let ran = session.run(frames, &mut hooks);
    hooks.bar.finish_and_clear();
    if interrupt::requested() {
        let d = session.decoder();
        note!(
            "{name}: stopped by a signal after {} frames; writing the outputs",
            d.frames() + d.frames_skipped()
        );
    }
    // The overlays of the frames decoded so far are kept even when decoding stopped early.
    if let Some(w) = hooks.writer.take() {
        w.finish()?;
    }
    ran.map_err(|e| match e {
        e @ host_decoder::Error::BadFrame { .. } => {
            anyhow::Error::new(e).context("stopped at a bad frame (--strict)")
        }
        e => e.into(),
    })?;
    session.finish(&mut hooks)?;
    if let Some(lv) = hooks.live.take() {
        lv.stop();
    }
    Ok(session.into_report())
}

/// What `decode` does with each decoded frame besides decoding it: progress, warnings, the
/// events stream, the live view and the overlays.
struct Outputs<'a> {
    bar: indicatif::ProgressBar,
    warnings: Warnings,
    events: Option<&'a mut EventSink>,
    live: Option<LiveView>,
    writer: Option<CaptureWriter>,
}

impl SessionHooks for Outputs<'_> {
    fn read(&mut self) {
        self.bar.inc(1);
    }

    fn decoded(&mut self, frame: &Frame<'_>, dec: &Decoder) -> Result<(), HookError> {
        if let Some(sink) = self.events.as_deref_mut() {
            sink.write(dec.events())?;
        }
        if let Some(lv) = self.live.as_mut() {
            lv.publish(frame, dec);
        }
        if let Some(w) = self.writer.as_mut() {
            let ann = host_decoder::annotate::frame_annotations(dec, frame.t_ns);
            w.write_annotations(frame.t_ns, &ann)?;
        }
        Ok(())
    }

    fn skipped(&mut self, index: usize, t_ns: u64, reason: &dyn std::fmt::Display) {
        self.warnings.skipped(index, t_ns, reason);
    }

    fn finished(&mut self, dec: &Decoder) -> Result<(), HookError> {
        if let Some(sink) = self.events.as_deref_mut() {
            sink.write(dec.events())?;
        }
        if let Some(lv) = self.live.as_mut() {
            lv.publish_events(dec);
        }
        Ok(())
    }
}
