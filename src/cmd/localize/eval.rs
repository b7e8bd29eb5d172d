//! `irbeacon eval localize`: the localization evaluation on the simulated street.

use std::io::IsTerminal;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Result};
use beacon_eval::sensors::{SensorTopics, TopicChoice};
use beacon_eval::street::{
    Calibration, CalibrationError, CalibrationRun, Source, Street, StreetOptions, TARGETS,
};
use beacon_eval::{plot, tables};
use beacon_sim::Lighting;
use host_decoder::pipeline::{DecoderConfig, Mode, Switches};

use super::super::args::FilterArgs;
use super::super::output::write_json_atomic;

use super::sensor_line;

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
    /// The hard street: occluding vehicles, rolling shutter, lens distortion, defect pixels,
    /// clock errors, unlisted and unconfigured beacons (`simulate street-hard`).
    #[arg(long)]
    hard: bool,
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
    /// The simulator's sensor streams the localizer gets, as the messages it writes into a
    /// capture (`odometry`, `imu`, `fix`, comma-separated; `none`).
    #[arg(long, value_name = "LIST", default_value = "odometry,imu,fix")]
    sensors: String,
    /// The calibration the localizer is given: the simulator's (`perfect`), one off by 1 %
    /// focal length, 0.3 deg pitch and 5 cm height (`off`), or one row each (`both`).
    #[arg(long, value_enum, default_value = "both")]
    calibration: CalibrationArg,
    /// Relative focal-length error of the off calibration.
    #[arg(long, default_value_t = beacon_eval::street::OFF_FOCAL, allow_hyphen_values = true)]
    off_focal: f64,
    /// Mounting pitch error of the off calibration, degrees (positive: believed further down).
    #[arg(long, default_value_t = beacon_eval::street::OFF_PITCH_DEG, allow_hyphen_values = true)]
    off_pitch_deg: f64,
    /// Mounting height error of the off calibration, metres (positive: believed higher).
    #[arg(long, default_value_t = beacon_eval::street::OFF_HEIGHT_M, allow_hyphen_values = true)]
    off_height_m: f64,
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
    /// Write a per-frame trace here, of the last calibration run (CSV: time, truth, estimate, NEES, and each observation with
    /// the identifier of the true beacon nearest to it and what the filter made of it).
    #[arg(long, value_name = "CSV")]
    trace: Option<PathBuf>,
    /// Write the street's beacon map (TOML) and camera file here, for `irbeacon localize`.
    #[arg(long, value_name = "DIR")]
    write_setup: Option<PathBuf>,
}

/// `--calibration` of `eval localize`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CalibrationArg {
    /// The simulator's camera and mounting.
    Perfect,
    /// 1 % focal length, 0.3 deg pitch and 5 cm height off.
    Off,
    /// Both, one row each (one decoder run feeds both localizers).
    Both,
}

/// The sensor streams of `--sensors LIST`.
fn sensor_list(arg: &str) -> Result<SensorTopics> {
    let mut t = SensorTopics {
        odometry: TopicChoice::Off,
        imu: TopicChoice::Off,
        fix: TopicChoice::Off,
    };
    if arg.trim() == "none" {
        return Ok(t);
    }
    for name in arg.split(',').map(str::trim) {
        match name {
            "odometry" => t.odometry = TopicChoice::Auto,
            "imu" => t.imu = TopicChoice::Auto,
            "fix" => t.fix = TopicChoice::Auto,
            other => {
                bail!("--sensors {arg}: unknown stream '{other}' (odometry, imu, fix or none)")
            }
        }
    }
    Ok(t)
}

/// Runs `irbeacon eval localize`.
pub fn run_eval(a: EvalArgs, out: &mut dyn Write) -> Result<ExitCode> {
    let outputs: Vec<(&str, &Path)> = [
        ("--plot", &a.plot),
        ("--json", &a.json),
        ("--trace", &a.trace),
    ]
    .into_iter()
    .filter_map(|(o, p)| p.as_deref().map(|p| (o, p)))
    .collect();
    super::super::output::check_outputs(&[], &outputs)?;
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
    for (name, v) in [
        ("--off-focal", a.off_focal),
        ("--off-pitch-deg", a.off_pitch_deg),
        ("--off-height-m", a.off_height_m),
    ] {
        if !v.is_finite() || (name == "--off-focal" && v <= -1.0) {
            bail!("{name} {v}: must be a finite number (a focal error above -1)");
        }
    }
    let street = Street::new(StreetOptions {
        lighting,
        seed: a.seed,
        seconds: a.seconds,
        hard: a.hard,
        source,
        sensors: sensor_list(&a.sensors)?,
        calibrations: match a.calibration {
            CalibrationArg::Perfect => vec![Calibration::Perfect],
            CalibrationArg::Off => vec![Calibration::Off],
            CalibrationArg::Both => vec![Calibration::Perfect, Calibration::Off],
        },
        off: CalibrationError {
            focal: a.off_focal,
            pitch_deg: a.off_pitch_deg,
            height_m: a.off_height_m,
        },
        camera_line_time: !a.filter.line_time_given(),
        filter: a.filter.config(),
        trace: a.trace.clone(),
    })?;
    if let Some(dir) = &a.write_setup {
        let (m, c) = street.write_setup(dir)?;
        note!("map written to {}, camera to {}", m.display(), c.display());
    }
    let bar = super::super::progress_bar(Some(street.frame_count()), "street");
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let run = street.run(&|| bar.inc(1))?;
    bar.finish_and_clear();
    let name = if a.night { "night" } else { "day" };
    writeln!(
        out,
        "{} ({name}, seed {}), {}, sensors {}; the off calibration: focal {:+.2} %, pitch \
         {:+.2} deg, height {:+.3} m:",
        run.scenario,
        a.seed,
        run.source,
        a.sensors,
        100.0 * a.off_focal,
        a.off_pitch_deg,
        a.off_height_m
    )?;
    for r in &run.runs {
        writeln!(out, "calibration {}:", r.calibration.name())?;
        write!(out, "{}", tables::localization(&r.metrics))?;
        write!(out, "{}", tables::observations(&r.observations))?;
        writeln!(out, "  {}", sensor_line(&r.sensors))?;
        write!(out, "{}", tables::street_targets(&r.metrics, &TARGETS))?;
    }
    write!(out, "{}", calibration_rows(&run.runs))?;
    if let Some(p) = &a.plot {
        let first = &run.runs[0];
        plot::track_plot(
            p,
            &first.track,
            &format!(
                "street, {name}: {}, {} calibration",
                run.source,
                first.calibration.name()
            ),
        )?;
        note!("plot written to {}", p.display());
    }
    if let Some(p) = &a.json {
        write_json_atomic(p, &run.report())?;
        note!("results written to {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// One row per calibration: accuracy, availability over all frames, NEES, wrong ids used.
fn calibration_rows(runs: &[CalibrationRun]) -> String {
    let mut s = format!(
        "{:<12} {:>12} {:>12} {:>12} {:>9} {:>14}\n",
        "calibration", "lateral rmse", "long. rmse", "availability", "mean NEES", "wrong ids used"
    );
    for r in runs {
        let m = &r.metrics;
        s += &format!(
            "{:<12} {:>10.4} m {:>10.4} m {:>10.2} % {:>9.2} {:>14}\n",
            r.calibration.name(),
            m.lateral.rmse,
            m.longitudinal.rmse,
            100.0 * m.availability,
            m.mean_nees,
            r.observations.wrong_id_used
        );
    }
    s
}
