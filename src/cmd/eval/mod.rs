//! `irbeacon eval`: the paper's experiments in the simulator, beside the paper's figures
//! (the experiments themselves are `beacon_eval::experiments`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

mod run;

use anyhow::Result;
use beacon_eval::experiments::{Modes, Setup};
use beacon_sim::Lighting;

use super::output::write_json_atomic;
use run::{ablation, drive, range, standstill, stress};

/// Arguments of `irbeacon eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, clap::Subcommand)]
enum What {
    /// The paper's Table I: one beacon at standstill at several distances.
    Standstill(StandstillArgs),
    /// The paper's Table II: driving past the three beacons.
    Drive(DriveArgs),
    /// Bit error rate, detection rate and time to identification against distance.
    Range(RangeArgs),
    /// Paper mode, each improvement alone, and all of them, at standstill and in the drive.
    Ablation(AblationArgs),
    /// Localization accuracy on the simulated street.
    Localize(super::localize::EvalArgs),
    /// The stress cases (issue 12's field nuisances, issue 27's other optics, real sensors and
    /// day clutter): bits, error bits, time to name, wrong and false identifications against
    /// each case's targets, and the reliability table.
    Stress(StressArgs),
    /// Detection and symbol decisions of isolated blobs against the ideal matched filter.
    Snr(super::eval_snr::SnrArgs),
}

#[derive(Debug, Clone, clap::Args)]
struct Common {
    /// Night instead of day.
    #[arg(long, conflicts_with = "day")]
    night: bool,
    /// Day (the default).
    #[arg(long)]
    day: bool,
    /// paper, robust or both.
    #[arg(long, default_value = "both", value_parser = ["paper", "robust", "both"])]
    mode: String,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Override every beacon's clock error (parts per million).
    #[arg(long, allow_hyphen_values = true)]
    clock_ppm: Option<f64>,
    /// Also write the results as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

impl Common {
    fn lighting(&self) -> Lighting {
        if self.night {
            Lighting::Night
        } else {
            Lighting::Day
        }
    }

    fn setup(&self) -> Result<Setup> {
        let json: Vec<(&str, &std::path::Path)> =
            self.json.iter().map(|j| ("--json", j.as_path())).collect();
        super::output::check_outputs(&[], &json)?;
        let modes: Modes = self.mode.parse().map_err(anyhow::Error::msg)?;
        let mut s = Setup::new(self.lighting(), self.seed, modes);
        s.clock_ppm = self.clock_ppm;
        Ok(s)
    }

    fn write_json(&self, value: &impl serde::Serialize) -> Result<()> {
        match &self.json {
            Some(j) => write_json_atomic(j, value),
            None => Ok(()),
        }
    }
}

#[derive(Debug, clap::Args)]
struct StandstillArgs {
    /// Distances in metres.
    #[arg(long, value_delimiter = ',', default_value = "40,60,80,100,120")]
    distances: Vec<f64>,
    /// Seconds per distance (the paper: 22.7 s).
    #[arg(long, default_value_t = 22.7)]
    seconds: f64,
    #[command(flatten)]
    common: Common,
}

#[derive(Debug, clap::Args)]
struct DriveArgs {
    /// Number of runs (seeds `seed`, `seed + 1`, ...).
    #[arg(long, default_value_t = 4)]
    runs: u64,
    /// Both day and night.
    #[arg(long)]
    both: bool,
    #[command(flatten)]
    common: Common,
}

#[derive(Debug, clap::Args)]
struct RangeArgs {
    /// First distance, metres.
    #[arg(long, default_value_t = 40.0)]
    from: f64,
    /// Last distance, metres.
    #[arg(long, default_value_t = 200.0)]
    to: f64,
    /// Step, metres.
    #[arg(long, default_value_t = 10.0)]
    step: f64,
    /// Seconds per distance.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Write the plot here (.svg).
    #[arg(long, value_name = "SVG")]
    plot: Option<PathBuf>,
    #[command(flatten)]
    common: Common,
}

#[derive(Debug, clap::Args)]
struct AblationArgs {
    /// Standstill distances in metres.
    #[arg(long, value_delimiter = ',', default_value = "100,120,140,160")]
    distances: Vec<f64>,
    /// Seconds per distance.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Drive runs.
    #[arg(long, default_value_t = 2)]
    runs: u64,
    #[command(flatten)]
    common: Common,
}

#[derive(Debug, clap::Args)]
struct StressArgs {
    /// Only these cases (by name; repeatable; default every case).
    #[arg(long = "case", value_name = "NAME")]
    cases: Vec<String>,
    /// List the cases and exit.
    #[arg(long)]
    list: bool,
    /// paper, robust or both.
    #[arg(long, default_value = "both", value_parser = ["paper", "robust", "both"])]
    mode: String,
    /// Cut every case to at most this many seconds (quicker, but a beacon may then never
    /// come within range).
    #[arg(long, value_name = "S")]
    max_seconds: Option<f64>,
    /// Also write the outcomes as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// Runs the command.
pub fn run(a: Args, out: &mut dyn Write) -> Result<ExitCode> {
    match a.what {
        What::Standstill(s) => standstill(s, out),
        What::Drive(d) => drive(d, out),
        What::Range(r) => range(r, out),
        What::Ablation(x) => ablation(x, out),
        What::Localize(l) => super::localize::run_eval(l, out),
        What::Stress(s) => stress(s, out),
        What::Snr(s) => super::eval_snr::run(s, out),
    }
}
