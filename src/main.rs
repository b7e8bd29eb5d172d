//! The `irbeacon` command line: simulate, decode, evaluate and configure infrared beacons.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

/// Infrared beacon localization toolkit.
#[derive(Debug, Parser)]
#[command(name = "irbeacon", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Configure a beacon over USB, or emulate one on a pseudo terminal.
    Beacon(cmd::beacon::Args),
    /// Speed of every decoder stage on simulated frames, against memory bandwidth and OpenCV.
    Bench(cmd::bench::Args),
    /// Generate or check a codebook of cyclic identifiers.
    Codebook(cmd::codebook::Args),
    /// Decode captures: detect, track and identify beacons; print a summary, write the report.
    Decode(cmd::decode::Args),
    /// Reproduce the paper's experiments in the simulator (tables, range curves, ablation).
    Eval(cmd::eval::Args),
    /// The main job: the paper's drive simulated and decoded live, with a verdict.
    Demo(cmd::demo::Args),
    /// Show what a capture holds: image topic, frames, size, times, pixel checksums.
    Info(cmd::info::Args),
    /// Render a simulated capture (preset or TOML scenario) with ground truth to MCAP.
    Simulate(cmd::simulate::Args),
    /// Inspect a capture in the egui viewer (runs the `viewer` binary).
    View(cmd::view::Args),
    /// Vehicle poses from a capture, a beacon map and a camera file (JSON, CSV, MCAP).
    Localize(cmd::localize::Args),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    let result = match cli.command {
        Command::Beacon(a) => cmd::beacon::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Codebook(a) => cmd::codebook::run(a),
        Command::Decode(a) => cmd::decode::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Info(a) => cmd::info::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::View(a) => cmd::view::run(a),
        Command::Localize(a) => cmd::localize::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
