//! `irbeacon decode`: captures to identified beacons, a summary table and the JSON report.
//!
//! The frame sources are `beacon-capture`'s: captures, raw grey frames from standard input
//! ([`beacon_capture::RawFrames`]) and V4L2 cameras (`beacon_capture::v4l2`, Linux,
//! `--device /dev/videoN`).
//!
//! - `frames`: one source's frames decoded in a [`DecodeSession`](host_decoder::DecodeSession) with the outputs as hooks.
//! - `device`: `--device`, a V4L2 camera until Ctrl-C.
//! - [`interrupt`]: Ctrl-C and SIGTERM end a live run (`-`, `--device`) like the end of its
//!   input, so the outputs are still written.
//! - [`output`]: the events stream (`--events`), warnings, the summary table.
//! - [`live_view`]: frames, overlays and events on the Foxglove SDK's WebSocket server
//!   (`--live-view`).
//!
//! The decoding itself is a [`DecodeSession`](host_decoder::DecodeSession) (frames read ahead, window, strictness); this
//! module gives it its source and outputs. A frame that cannot be read or decoded is skipped,
//! counted in the report (`frames_skipped`, `skipped_frames`) and warned about on stderr;
//! `--strict` stops at the first one instead. Outputs are checked against the inputs and each other before anything
//! is written ([`super::output::check_outputs`]); the report is written whole or not at all.

mod device;
mod frames;
pub mod interrupt;
pub mod live_view;
pub mod output;
mod paths;

use std::io::IsTerminal;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_capture::{open_capture, OpenOptions, RawFrames};
use beacon_core::Id;
use host_decoder::pipeline::DecoderConfig;
use host_decoder::Report;
use rayon::prelude::*;

pub use self::output::print_summary;
use self::output::EventSink;
pub use super::args::DecoderArgs;
pub use super::output::write_json_atomic;

/// Arguments of `irbeacon decode`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// MCAP captures or folders of PNG/PGM frames; `-` reads raw 8-bit grey frames from
    /// standard input (with `--size` and `--fps`).
    #[arg(required_unless_present = "device")]
    captures: Vec<PathBuf>,
    /// Decode a V4L2 camera live (Linux), e.g. /dev/video0: 8-bit grey (GREY) preferred, else
    /// 16-bit (Y16, Y12, Y10) scaled to 8 bit, else the luma of YUYV/UYVY; `--size` and `--fps`
    /// ask for a size and rate (what the driver granted is printed). Ctrl-C ends the run and
    /// writes the outputs.
    #[arg(long, value_name = "DEVICE", conflicts_with = "captures")]
    device: Option<PathBuf>,
    #[command(flatten)]
    pub decoder: DecoderArgs,
    /// Image topic (default per contracts: /camera/image_raw or the only image channel).
    #[arg(long)]
    topic: Option<String>,
    /// Frame rate of a folder capture (otherwise timestamps come from file names), of raw
    /// frames from standard input, or the rate to ask of a `--device`.
    #[arg(long)]
    fps: Option<f64>,
    /// Size `WxH` of the raw frames read from standard input (`-`), or the size to ask of a
    /// `--device` (default: its current one).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Decode the frames before the cut of a truncated file instead of failing.
    #[arg(long)]
    allow_truncated: bool,
    /// Write the report JSON here (a folder when several captures are given).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Write foxglove.ImageAnnotations overlays to this MCAP (one capture only).
    #[arg(long, value_name = "MCAP")]
    annotate: Option<PathBuf>,
    /// Stream recognitions and track ends as JSON Lines to this file as they happen (`-`:
    /// standard output, the summary then goes to standard error; one capture only).
    #[arg(long, value_name = "FILE")]
    events: Option<PathBuf>,
    /// Publish frames, overlays and events on a Foxglove WebSocket server at this address
    /// (default 127.0.0.1:8765; port 0: any free port, printed) while decoding; one capture.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = live_view::DEFAULT_ADDR, value_parser = live_view::parse_addr)]
    live_view: Option<std::net::SocketAddr>,
    /// Frames per second the live view publishes at most (full size, `mono8`).
    #[arg(long, value_name = "FPS", default_value_t = 10.0)]
    live_view_fps: f64,
    /// List every track in the report, also those that never named an identifier (memory
    /// then grows with the recording; by default they are only counted, `tracks_omitted`).
    #[arg(long)]
    all_tracks: bool,
    /// Stop at the first frame that cannot be read or decoded instead of skipping it.
    #[arg(long)]
    strict: bool,
    /// Start at this many seconds after the first frame.
    #[arg(long, value_name = "SECONDS")]
    from: Option<f64>,
    /// Stop at this many seconds after the first frame.
    #[arg(long, value_name = "SECONDS")]
    to: Option<f64>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("size '{s}' is not WxH"))?;
    let num = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|&v| (1..=65_535).contains(&v))
            .ok_or_else(|| format!("'{v}' in size '{s}' is not a side of 1 to 65535 pixels"))
    };
    let (w, h) = (num(w)?, num(h)?);
    // Checked here, before any input is read: a frame over the limit would be refused anyway,
    // after its bytes (up to 4 GiB at 65535x65535) had been read.
    let pixels = u64::from(w) * u64::from(h);
    if pixels > beacon_capture::limits::MAX_PIXELS {
        return Err(format!(
            "size {w}x{h} is {pixels} pixels, more than the frame limit of {} \
             (64 Mi pixels, e.g. 8192x8192)",
            beacon_capture::limits::MAX_PIXELS
        ));
    }
    Ok((w, h))
}

/// Runs the command.
pub fn run(mut a: Args, out: &mut dyn Write) -> Result<ExitCode> {
    if let Some(dev) = &a.device {
        // The device is the one input from here on (outputs are checked against it too).
        a.captures = vec![dev.clone()];
    }
    let mut cfg = a.decoder.config()?;
    cfg.all_tracks = a.all_tracks;
    let ids = a.decoder.ids_for(&cfg)?;
    if a.annotate.is_some() && a.captures.len() > 1 {
        bail!("--annotate takes one capture");
    }
    if a.events.is_some() && a.captures.len() > 1 {
        bail!("--events takes one capture");
    }
    if a.live_view.is_some() && a.captures.len() > 1 {
        bail!("--live-view takes one capture");
    }
    let stdin = a.device.is_none() && a.captures.iter().any(|c| c.as_os_str() == "-");
    if stdin && a.captures.len() > 1 {
        bail!("standard input (-) is decoded alone");
    }
    if stdin && (a.size.is_none() || a.fps.is_none()) {
        bail!("decoding standard input (-) needs --size WxH and --fps F");
    }
    if stdin || a.device.is_some() {
        interrupt::install()?;
    }
    let several = a.captures.len() > 1;
    let json_outs = paths::json_outputs(&a, several)?;
    paths::check_outputs(&a, &json_outs)?;
    let show_progress = !a.quiet && std::io::stderr().is_terminal();
    let multi = indicatif::MultiProgress::new();
    if !show_progress {
        multi.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut events = match &a.events {
        Some(p) => Some(EventSink::open(p)?),
        None => None,
    };
    let results: Vec<Result<Decoded>> = if let Some(sink) = events.as_mut() {
        vec![decode_one(
            &a.captures[0],
            &a,
            &cfg,
            &ids,
            &multi,
            Some(sink),
        )]
    } else {
        a.captures
            .par_iter()
            .map(|path| decode_one(path, &a, &cfg, &ids, &multi, None))
            .collect()
    };
    // The events streamed so far stand also when the decode failed later: a new file has them
    // already, an existing one is replaced by them now.
    if let Some(sink) = events {
        sink.finish()?;
    }
    if let (Some(dir), true) = (&a.json, several) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create report folder {}", dir.display()))?;
    }
    let mut failed = None;
    for ((path, r), json) in a.captures.iter().zip(results).zip(&json_outs) {
        match r {
            Ok((rep, ended_by)) => {
                if a.events.as_deref() == Some(Path::new("-")) {
                    // Standard output carries the events; the summary is for a person.
                    let _ = print_summary(&rep, &mut std::io::stderr());
                } else {
                    print_summary(&rep, out).context("cannot print the summary")?;
                }
                if let Some(json) = json {
                    write_json_atomic(json, &rep)?;
                    note!("report written to {}", json.display());
                }
                // A live input that failed after frames were decoded: the outputs are
                // written above, then the run fails.
                if let Some(e) = ended_by {
                    note!("error: {}: {e:#}", path.display());
                    failed = Some(e);
                }
            }
            Err(e) => {
                note!("error: {}: {e:#}", path.display());
                failed = Some(e);
            }
        }
    }
    match failed {
        Some(_) => Ok(ExitCode::from(2)),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// A decoded input's report, and for a live input the error that ended it early, if one did.
type Decoded = (Report, Option<anyhow::Error>);

fn decode_one(
    path: &Path,
    a: &Args,
    cfg: &DecoderConfig,
    ids: &[Id],
    multi: &indicatif::MultiProgress,
    events: Option<&mut EventSink>,
) -> Result<Decoded> {
    if a.device.is_some() {
        return decode_device(path, a, cfg, ids, multi, events);
    }
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    if path.as_os_str() == "-" {
        let (w, h) = a.size.context("--size is needed for standard input")?;
        let fps = a.fps.context("--fps is needed for standard input")?;
        if !(fps.is_finite() && fps > 0.0) {
            bail!("--fps {fps} is not a positive frame rate");
        }
        let stdin = interrupt::StoppableStdin::new().context("cannot read standard input")?;
        let mut frames = RawFrames::new(stdin, path, w, h, fps).with_stop(interrupt::flag());
        let rep = decode_frames(&mut frames, "standard input", a, cfg, ids, multi, events)?;
        return Ok((rep, None));
    }
    let opts = OpenOptions {
        topic: a.topic.clone(),
        allow_truncated: a.allow_truncated,
        fps: a.fps,
        ..OpenOptions::default()
    };
    let cap =
        open_capture(path, &opts).with_context(|| format!("cannot open {}", path.display()))?;
    let mut frames = cap.frames();
    let rep = decode_frames(&mut frames, &name, a, cfg, ids, multi, events)
        .with_context(|| format!("while decoding {}", path.display()))?;
    Ok((rep, None))
}

use self::device::decode_device;
use self::frames::decode_frames;
