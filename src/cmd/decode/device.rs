//! `decode --device`: a V4L2 camera decoded until Ctrl-C (or the device fails).

use std::path::Path;

use anyhow::Result;
use beacon_core::Id;
use host_decoder::pipeline::DecoderConfig;

use super::output::EventSink;

use super::{decode_frames, interrupt, Args, Decoded};

/// Decodes a V4L2 camera until Ctrl-C (or the device fails), then says what it delivered.
#[cfg(target_os = "linux")]
pub(super) fn decode_device(
    path: &Path,
    a: &Args,
    cfg: &DecoderConfig,
    ids: &[Id],
    multi: &indicatif::MultiProgress,
    events: Option<&mut EventSink>,
) -> Result<Decoded> {
    use beacon_capture::v4l2::{DeviceFrames, Request};
    let req = Request {
        size: a.size,
        fps: a.fps,
    };
    let notes = Box::new(|m: &str| note!("{m}"));
    let mut frames = DeviceFrames::open(path, &req, notes)?.with_stop(interrupt::flag());
    let name = path.display().to_string();
    let decoded = decode_frames(&mut frames, &name, a, cfg, ids, multi, events);
    let st = frames.stats();
    let seconds = st
        .first_t_ns
        .map_or(0.0, |f| st.last_t_ns.saturating_sub(f) as f64 * 1e-9);
    let measured = if seconds > 0.0 && st.frames > 1 {
        format!(" ({:.2} fps)", (st.frames - 1) as f64 / seconds)
    } else {
        String::new()
    };
    note!(
        "{name}: {} good frames of {} buffers received in {seconds:.2} s{measured}, {} frames \
         dropped by the driver, {} timed by the driver's timestamp (the rest by the receive \
         time)",
        st.frames,
        st.received,
        st.dropped,
        st.stamped
    );
    let failure = frames
        .take_failure()
        .map(|e| anyhow::Error::new(e).context("the run ended there"));
    // A device that failed before it gave a single frame fails the run with nothing written.
    match (decoded?, failure) {
        (rep, Some(e)) if rep.frames == 0 => Err(e),
        (rep, failure) => Ok((rep, failure)),
    }
}

#[cfg(not(target_os = "linux"))]
pub(super) fn decode_device(
    path: &Path,
    _: &Args,
    _: &DecoderConfig,
    _: &[Id],
    _: &indicatif::MultiProgress,
    _: Option<&mut EventSink>,
) -> Result<Decoded> {
    anyhow::bail!(
        "--device {} reads V4L2 cameras, which only Linux has; elsewhere pipe the camera \
         through ffmpeg into `decode -` (see the README)",
        path.display()
    )
}
