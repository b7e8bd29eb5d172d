//! `irbeacon decode`: captures to identified beacons, a summary table and the JSON report.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_capture::{open_capture, CaptureWriter, FrameSource, OpenOptions, WriterOptions};
use beacon_core::Id;
use host_decoder::pipeline::{Decoder, DecoderConfig, Mode, Switches};
use host_decoder::reference::Reference;
use host_decoder::Report;
use rayon::prelude::*;

/// Arguments of `irbeacon decode`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// MCAP captures or folders of PNG/PGM frames.
    #[arg(required = true)]
    captures: Vec<PathBuf>,
    #[command(flatten)]
    pub decoder: DecoderArgs,
    /// Image topic (default per contracts: /camera/image_raw or the only image channel).
    #[arg(long)]
    topic: Option<String>,
    /// Frame rate of a folder capture (otherwise timestamps come from file names).
    #[arg(long)]
    fps: Option<f64>,
    /// Decode the frames before the cut of a truncated file instead of failing.
    #[arg(long)]
    allow_truncated: bool,
    /// Write the report JSON here (a folder when several captures are given).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Write foxglove.ImageAnnotations overlays to this MCAP (one capture only).
    #[arg(long, value_name = "MCAP")]
    annotate: Option<PathBuf>,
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

/// Decoder options shared by the commands that decode.
#[derive(Debug, Clone, clap::Args)]
pub struct DecoderArgs {
    /// Known identifiers, comma separated (default: the paper's three).
    #[arg(long, value_name = "ID,ID,...", conflicts_with = "ids_file")]
    pub ids: Option<String>,
    /// File with one identifier per line (# comments allowed).
    #[arg(long, value_name = "FILE")]
    pub ids_file: Option<PathBuf>,
    /// Pipeline: the paper's or the robust one.
    #[arg(long, default_value = "robust", value_parser = ["paper", "robust"])]
    pub mode: String,
    /// Turn one improvement on (repeatable): adaptive-threshold, background-window, soft-bits,
    /// clock-recovery, track-end-guard, likelihood-id, predictive-tracker.
    #[arg(long = "enable", value_name = "SWITCH")]
    pub enable: Vec<String>,
    /// Turn one improvement off (repeatable).
    #[arg(long = "disable", value_name = "SWITCH")]
    pub disable: Vec<String>,
    /// Binarisation threshold of the paper's detector (pixels above it are foreground).
    #[arg(long, default_value_t = 5)]
    pub threshold: u8,
    /// Largest Hu-moment shape distance of the paper's detector.
    #[arg(long, default_value_t = 0.2)]
    pub max_shape_distance: f64,
    /// Reference crop (8-bit grayscale PNG/PGM) for the Hu shape test.
    #[arg(long, value_name = "PNG")]
    pub reference: Option<PathBuf>,
    /// Largest centroid distance of the tracker, pixels.
    #[arg(long, default_value_t = 20.0)]
    pub max_distance: f64,
    /// Nominal bit period in milliseconds.
    #[arg(long, default_value_t = 70.0)]
    pub bit_period_ms: f64,
    /// Largest tolerated bit error rate of a likelihood identification.
    #[arg(long, default_value_t = 0.1)]
    pub tolerance: f64,
}

impl DecoderArgs {
    /// The known identifiers.
    pub fn ids(&self) -> Result<Vec<Id>> {
        if let Some(f) = &self.ids_file {
            let text = std::fs::read_to_string(f)
                .with_context(|| format!("cannot read identifier file {}", f.display()))?;
            let list: Vec<&str> = text
                .lines()
                .map(|l| l.split('#').next().unwrap_or("").trim())
                .filter(|l| !l.is_empty())
                .collect();
            return super::parse_id_list(&list.join(","))
                .with_context(|| format!("in identifier file {}", f.display()));
        }
        match &self.ids {
            Some(s) => super::parse_id_list(s),
            None => super::parse_id_list(&beacon_core::PAPER_IDS.join(",")),
        }
    }

    /// The decoder configuration.
    pub fn config(&self) -> Result<DecoderConfig> {
        let mode: Mode = self.mode.parse().map_err(anyhow::Error::msg)?;
        let mut switches = match mode {
            Mode::Paper => Switches::default(),
            Mode::Robust => Switches::ALL,
        };
        for s in &self.enable {
            switches.set(s, true)?;
        }
        for s in &self.disable {
            switches.set(s, false)?;
        }
        let mut cfg = DecoderConfig::with_switches(switches);
        cfg.threshold = self.threshold;
        cfg.max_shape_distance = self.max_shape_distance;
        cfg.track.max_distance = self.max_distance;
        if !(self.bit_period_ms > 0.0 && self.bit_period_ms < 10_000.0) {
            bail!(
                "--bit-period-ms {} is outside (0, 10000)",
                self.bit_period_ms
            );
        }
        cfg.schmitt.bit_period_ns = (self.bit_period_ms * 1e6).round() as u64;
        if !(0.0..0.5).contains(&self.tolerance) {
            bail!("--tolerance {} is outside [0, 0.5)", self.tolerance);
        }
        cfg.id.tolerance = self.tolerance;
        if let Some(r) = &self.reference {
            cfg.reference = Some(Reference::load(r)?);
        }
        Ok(cfg)
    }
}

/// Runs the command.
pub fn run(a: Args) -> Result<ExitCode> {
    let ids = a.decoder.ids()?;
    let cfg = a.decoder.config()?;
    if a.annotate.is_some() && a.captures.len() > 1 {
        bail!("--annotate takes one capture");
    }
    let show_progress = !a.quiet && std::io::stderr().is_terminal();
    let multi = indicatif::MultiProgress::new();
    if !show_progress {
        multi.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let results: Vec<Result<Report>> = a
        .captures
        .par_iter()
        .map(|path| decode_one(path, &a, &cfg, &ids, &multi))
        .collect();
    let several = a.captures.len() > 1;
    if let (Some(dir), true) = (&a.json, several) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create report folder {}", dir.display()))?;
    }
    let mut failed = None;
    for (path, r) in a.captures.iter().zip(results) {
        match r {
            Ok(rep) => {
                print_summary(&rep);
                if let Some(j) = &a.json {
                    let out = if several {
                        let stem = path
                            .file_stem()
                            .map_or("capture".into(), |s| s.to_string_lossy().into_owned());
                        j.join(format!("{stem}.json"))
                    } else {
                        j.clone()
                    };
                    write_json_atomic(&out, &rep)?;
                    eprintln!("report written to {}", out.display());
                }
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                failed = Some(e);
            }
        }
    }
    match failed {
        Some(_) => Ok(ExitCode::from(2)),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// Writes `value` as JSON to `path` through a temporary file, so a failure leaves no half file.
pub fn write_json_atomic(path: &Path, value: &impl serde::Serialize) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    let text = serde_json::to_string(value)?;
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

fn decode_one(
    path: &Path,
    a: &Args,
    cfg: &DecoderConfig,
    ids: &[Id],
    multi: &indicatif::MultiProgress,
) -> Result<Report> {
    let opts = OpenOptions {
        topic: a.topic.clone(),
        allow_truncated: a.allow_truncated,
        fps: a.fps,
    };
    let cap =
        open_capture(path, &opts).with_context(|| format!("cannot open {}", path.display()))?;
    let mut dec = Decoder::new(cfg.clone(), ids)?;
    let mut frames = cap.frames();
    let bar = multi.add(super::progress_bar(
        frames.len_hint(),
        &path.display().to_string(),
    ));
    let mut writer = match &a.annotate {
        Some(p) => Some(CaptureWriter::create(p, &WriterOptions::default())?),
        None => None,
    };
    let mut t0 = None;
    for_each_frame_overlapped(&mut frames, |frame| {
        let start = *t0.get_or_insert(frame.t_ns);
        let rel = (frame.t_ns.saturating_sub(start)) as f64 * 1e-9;
        bar.inc(1);
        if a.from.is_some_and(|f| rel < f) {
            return Ok(true);
        }
        if a.to.is_some_and(|t| rel > t) {
            return Ok(false);
        }
        dec.process(frame);
        if let Some(w) = writer.as_mut() {
            let ann = host_decoder::annotate::frame_annotations(&dec, frame.t_ns);
            w.write_annotations(frame.t_ns, &ann.to_string())?;
        }
        Ok(true)
    })
    .with_context(|| format!("while decoding {}", path.display()))?;
    bar.finish_and_clear();
    if let Some(w) = writer {
        w.finish()?;
    }
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    Ok(dec.report(&name))
}

type Packed = (usize, u64, u32, u32, Vec<u8>);

/// Calls `f` on every frame of `frames` while a second thread reads (and decompresses) the
/// frames ahead, so reading and decoding overlap. The reader packs each frame into one of a
/// few recycled buffers; `f` returns `false` to stop early.
pub fn for_each_frame_overlapped<S: FrameSource + Send>(
    frames: &mut S,
    f: impl FnMut(&beacon_capture::Frame<'_>) -> Result<bool>,
) -> Result<()> {
    use std::sync::mpsc::sync_channel;
    const DEPTH: usize = 3;
    let (full_tx, full_rx) = sync_channel::<Result<Packed, beacon_capture::Error>>(DEPTH);
    let (free_tx, free_rx) = sync_channel::<Vec<u8>>(DEPTH + 1);
    for _ in 0..=DEPTH {
        let _ = free_tx.send(Vec::new());
    }
    std::thread::scope(|s| {
        s.spawn(move || {
            while let Some(fr) = frames.next_frame() {
                let msg = match fr {
                    Ok(fr) => {
                        let Ok(mut buf) = free_rx.recv() else { return };
                        buf.clear();
                        for y in 0..fr.height {
                            buf.extend_from_slice(fr.row(y));
                        }
                        Ok((fr.index, fr.t_ns, fr.width, fr.height, buf))
                    }
                    Err(e) => Err(e),
                };
                let last = msg.is_err();
                if full_tx.send(msg).is_err() || last {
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
    full_rx: std::sync::mpsc::Receiver<Result<Packed, beacon_capture::Error>>,
    free_tx: std::sync::mpsc::SyncSender<Vec<u8>>,
    mut f: impl FnMut(&beacon_capture::Frame<'_>) -> Result<bool>,
) -> Result<()> {
    for msg in full_rx {
        let (index, t_ns, w, h, buf) = msg?;
        let frame = beacon_capture::Frame::new_checked(index, t_ns, w, h, w, &buf)?;
        let go = f(&frame)?;
        let _ = free_tx.send(buf);
        if !go {
            break;
        }
    }
    Ok(())
}

/// Prints the summary table of one report.
pub fn print_summary(rep: &Report) {
    println!(
        "{}: {} frames, {} detections, {} tracks ({} mode)",
        rep.capture,
        rep.frames,
        rep.detections,
        rep.tracks.len(),
        rep.mode
    );
    let mut any = false;
    for id in &rep.ids {
        let tracks: Vec<_> = rep.tracks_of(id).collect();
        if tracks.is_empty() {
            continue;
        }
        if !any {
            println!(
                "  {:<14} {:>6} {:>12} {:>12} {:>6} {:>10}",
                "beacon", "tracks", "first rec s", "last rec s", "bits", "confidence"
            );
            any = true;
        }
        let first = tracks
            .iter()
            .filter_map(|t| t.recognitions_t_ns.first())
            .min();
        let last = tracks
            .iter()
            .filter_map(|t| t.recognitions_t_ns.last())
            .max();
        let bits: usize = tracks.iter().map(|t| t.bits.len()).sum();
        let conf = tracks.iter().map(|t| t.confidence).fold(0.0, f64::max);
        let t0 = rep.tracks.iter().map(|t| t.first_t_ns).min().unwrap_or(0);
        let s = |t: Option<&u64>| {
            t.map_or("-".to_string(), |t| {
                format!("{:.2}", (*t - t0.min(*t)) as f64 * 1e-9)
            })
        };
        println!(
            "  {:<14} {:>6} {:>12} {:>12} {:>6} {:>10.3}",
            id,
            tracks.len(),
            s(first),
            s(last),
            bits,
            conf
        );
    }
    if !any {
        println!("  no beacon identified");
    }
}
