//! `irbeacon localize`: vehicle poses from a capture, a beacon map and a camera file; and
//! `irbeacon eval localize` ([`run_eval`]), the localization evaluation on the simulated
//! street. The work is `beacon_eval::poses` and `beacon_eval::street`.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_capture::{open_capture, Capture, FrameSource, OpenOptions};
use beacon_eval::poses::{CaptureLocalizer, PoseCsv, PoseMcap, PoseReport};
use beacon_eval::street::{Source, Street, StreetOptions, TARGETS};
use beacon_eval::{plot, tables, truth};
use beacon_localize::{BeaconMap, Camera, MapOptions};
use beacon_sim::Lighting;
use host_decoder::pipeline::{DecoderConfig, Mode, Switches};

use super::args::{DecoderArgs, FilterArgs};
use super::output::write_json_atomic;

/// Arguments of `irbeacon localize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// MCAP capture or folder of PNG/PGM frames.
    capture: PathBuf,
    /// Beacon map: .geojson/.json (WGS84), .toml or .csv (local coordinates).
    #[arg(long, value_name = "FILE")]
    map: PathBuf,
    /// Camera file (TOML): intrinsics, distortion, mount on the vehicle.
    #[arg(long, value_name = "FILE")]
    camera: PathBuf,
    /// Write the poses as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write the poses as CSV here.
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Write the poses (foxglove_msgs/msg/PoseInFrame on /irbeacon/pose) and, for a WGS84
    /// map, the fixes (foxglove_msgs/msg/LocationFix on /irbeacon/location) to this MCAP.
    #[arg(long, value_name = "MCAP")]
    annotate: Option<PathBuf>,
    /// Image topic (default per contracts: /camera/image_raw or the only image channel).
    #[arg(long)]
    topic: Option<String>,
    /// Frame rate of a folder capture (otherwise timestamps come from file names).
    #[arg(long)]
    fps: Option<f64>,
    /// Use the frames before the cut of a truncated file instead of failing.
    #[arg(long)]
    allow_truncated: bool,
    /// Largest distance of a beacon from the first one in the map, metres.
    #[arg(long, default_value_t = beacon_localize::map::DEFAULT_MAX_EXTENT_M)]
    max_extent_m: f64,
    #[command(flatten)]
    filter: FilterArgs,
    #[command(flatten)]
    decoder: DecoderArgs,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

/// Refuses outputs that resolve to an input (capture, map, camera, identifier file) or to each
/// other, before anything is written.
fn check_outputs(a: &Args) -> Result<()> {
    let mut inputs = vec![
        ("capture", a.capture.as_path()),
        ("beacon map", a.map.as_path()),
        ("camera file", a.camera.as_path()),
    ];
    if let Some(f) = &a.decoder.ids_file {
        inputs.push(("identifier file", f));
    }
    let outputs: Vec<(&str, &Path)> = [
        ("--json", &a.json),
        ("--csv", &a.csv),
        ("--annotate", &a.annotate),
    ]
    .into_iter()
    .filter_map(|(o, p)| p.as_deref().map(|p| (o, p)))
    .collect();
    super::output::check_outputs(&inputs, &outputs)
}

/// Runs `irbeacon localize`.
pub fn run(a: Args) -> Result<ExitCode> {
    check_outputs(&a)?;
    let map = BeaconMap::load(
        &a.map,
        &MapOptions {
            max_extent_m: a.max_extent_m,
        },
    )
    .with_context(|| format!("in beacon map {}", a.map.display()))?;
    let camera = Camera::load(&a.camera)
        .with_context(|| format!("in camera file {}", a.camera.display()))?;
    if a.decoder.ids.is_some() || a.decoder.ids_file.is_some() {
        bail!("--ids / --ids-file do not apply: the identifiers are those of the map");
    }
    let opts = OpenOptions {
        topic: a.topic.clone(),
        allow_truncated: a.allow_truncated,
        fps: a.fps,
        ..OpenOptions::default()
    };
    let cap = open_capture(&a.capture, &opts)
        .with_context(|| format!("cannot open {}", a.capture.display()))?;
    let truth = match &cap {
        Capture::Mcap(m) => truth::read_capture_truth(m)?,
        Capture::Folder(_) => Vec::new(),
    };
    let mut session =
        CaptureLocalizer::new(map, camera, a.decoder.config()?, a.filter.config(), truth)?;
    let mut csv = a.csv.as_deref().map(PoseCsv::create).transpose()?;
    let mut mcap = match &a.annotate {
        Some(p) => Some(PoseMcap::create(p, session.has_geo())?),
        None => None,
    };
    let mut frames = cap.frames();
    let bar = super::progress_bar(frames.len_hint(), &a.capture.display().to_string());
    if a.quiet || !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut rows = Vec::new();
    let mut count = 0usize;
    let mut failure = None;
    while let Some(f) = frames.next_frame() {
        let f = match f {
            Ok(f) => f,
            Err(e) => {
                failure = Some(
                    anyhow::Error::new(e).context(format!("while reading {}", a.capture.display())),
                );
                break;
            }
        };
        count += 1;
        bar.inc(1);
        let Some(row) = session.process(&f) else {
            continue;
        };
        if let Some(w) = csv.as_mut() {
            w.write(&row)?;
        }
        if let Some(m) = mcap.as_mut() {
            m.write(&row)?;
        }
        rows.push(row);
    }
    bar.finish_and_clear();
    // Whatever happened, the poses so far are written out before the error is reported.
    if let Some(w) = csv {
        w.finish()?;
    }
    if let Some(m) = mcap {
        m.finish()?;
    }
    let fixes = rows.iter().filter(|r| r.pose.has_fix()).count();
    let metrics = session.metrics();
    if let Some(p) = &a.json {
        let report = PoseReport {
            capture: a.capture.display().to_string(),
            map: a.map.display().to_string(),
            camera: a.camera.display().to_string(),
            frames: count,
            fixes,
            error: failure.as_ref().map(|e| format!("{e:#}")),
            evaluation: metrics.as_ref(),
            poses: &rows,
        };
        write_json_atomic(p, &report)?;
    }
    println!(
        "{}: {count} frames, {fixes} with a fix ({:.1} %)",
        a.capture.display(),
        100.0 * fixes as f64 / count.max(1) as f64
    );
    if let Some(m) = &metrics {
        println!("against the capture's ground truth:");
        print!("{}", tables::localization(m));
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// Arguments of `irbeacon eval localize`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Night instead of day.
    #[arg(long, conflicts_with = "day")]
    night: bool,
    /// Day (the default).
    #[arg(long)]
    day: bool,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only the first this many seconds of the street.
    #[arg(long)]
    seconds: Option<f64>,
    /// Bypass the decoder: observe every in-view beacon at its true pixel plus Gaussian noise
    /// of `--truth-noise` pixels, correctly identified (an upper bound on what the decoder
    /// can give).
    #[arg(long)]
    truth_pixels: bool,
    /// Pixel noise of `--truth-pixels`, standard deviation in pixels.
    #[arg(long, default_value_t = 0.3, requires = "truth_pixels")]
    truth_noise: f64,
    /// Farthest beacon observed with `--truth-pixels`, metres (the decoder's reach).
    #[arg(long, default_value_t = 150.0, requires = "truth_pixels")]
    truth_range_m: f64,
    /// Also feed a simulated wheel-speed sensor: the true speed with a 0.5 % scale error and
    /// 0.05 m/s white noise, every frame.
    #[arg(long)]
    odometry: bool,
    /// Decoder pipeline.
    #[arg(long, default_value = "robust", value_parser = ["paper", "robust"])]
    mode: String,
    #[command(flatten)]
    filter: FilterArgs,
    /// Write the track-versus-truth plot here (.svg).
    #[arg(long, value_name = "SVG")]
    plot: Option<PathBuf>,
    /// Also write the metrics and the per-frame track as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write a per-frame trace here (CSV: time, truth, estimate, and each observation with
    /// the identifier of the true beacon nearest to it and what the filter made of it).
    #[arg(long, value_name = "CSV")]
    trace: Option<PathBuf>,
    /// Write the street's beacon map (TOML) and camera file here, for `irbeacon localize`.
    #[arg(long, value_name = "DIR")]
    write_setup: Option<PathBuf>,
}

/// Runs `irbeacon eval localize`.
pub fn run_eval(a: EvalArgs) -> Result<ExitCode> {
    let lighting = if a.night {
        Lighting::Night
    } else {
        Lighting::Day
    };
    if let Some(s) = a.seconds.filter(|s| s.is_nan() || *s <= 0.0) {
        bail!("--seconds must be positive, got {s}");
    }
    let source = if a.truth_pixels {
        Source::TruthPixels {
            noise_px: a.truth_noise,
            range_m: a.truth_range_m,
        }
    } else {
        let mode: Mode = a.mode.parse().map_err(anyhow::Error::msg)?;
        Source::Decoder(Box::new(DecoderConfig::with_switches(match mode {
            Mode::Paper => Switches::default(),
            Mode::Robust => Switches::ALL,
        })))
    };
    let street = Street::new(StreetOptions {
        lighting,
        seed: a.seed,
        seconds: a.seconds,
        source,
        odometry: a.odometry,
        filter: a.filter.config(),
        trace: a.trace.clone(),
    })?;
    if let Some(dir) = &a.write_setup {
        let (m, c) = street.write_setup(dir)?;
        eprintln!("map written to {}, camera to {}", m.display(), c.display());
    }
    let bar = super::progress_bar(Some(street.frame_count()), "street");
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let run = street.run(&|| bar.inc(1))?;
    bar.finish_and_clear();
    let m = &run.metrics;
    let name = if a.night { "night" } else { "day" };
    println!("street ({name}, seed {}), {}:", a.seed, run.source);
    print!("{}", tables::localization(m));
    print!("{}", tables::observations(&run.observations));
    print!("{}", tables::street_targets(m, &TARGETS));
    if let Some(p) = &a.plot {
        plot::track_plot(p, &run.track, &format!("street, {name}: {}", run.source))?;
        eprintln!("plot written to {}", p.display());
    }
    if let Some(p) = &a.json {
        write_json_atomic(p, &run.report())?;
        eprintln!("results written to {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}
