//! `irbeacon simulate`: render a scenario (preset or TOML) to an MCAP capture with ground truth.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use beacon_capture::{CaptureWriter, Compression, WriterOptions};
use beacon_sim::{FrameTruth, Lighting, Scenario, Simulator};
use rayon::prelude::*;

/// Built-in scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// One beacon `000100110010` at `--distance` in front of a vehicle at rest.
    Standstill,
    /// The paper's drive past three beacons 150, 110 and 70 m ahead.
    Drive,
    /// A 1 km street with a curve and a beacon every 40 m, for localization.
    Street,
}

/// Chunk compression of the written capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CompressionArg {
    /// Uncompressed chunks (fastest to read).
    None,
    /// LZ4.
    Lz4,
    /// Zstandard.
    Zstd,
}

/// Arguments of `irbeacon simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Built-in scenario (or give `--scenario FILE`).
    #[arg(value_enum, required_unless_present = "scenario")]
    preset: Option<Preset>,
    /// Scenario TOML file (see `--print-scenario` for the format).
    #[arg(long, value_name = "FILE", conflicts_with = "preset")]
    scenario: Option<PathBuf>,
    /// Camera-to-beacon distance of the `standstill` preset, in metres (default 40).
    #[arg(long)]
    distance: Option<f64>,
    /// Length of the run in seconds (default: 10 for `standstill`, the scenario's own otherwise).
    #[arg(long)]
    seconds: Option<f64>,
    /// Night instead of day (presets only).
    #[arg(long)]
    night: bool,
    /// Seed of all random choices (scene layout, noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Chunk compression.
    #[arg(long, value_enum, default_value = "zstd")]
    compression: CompressionArg,
    /// Output capture (MCAP).
    #[arg(
        short,
        long,
        value_name = "FILE",
        required_unless_present = "print_scenario"
    )]
    output: Option<PathBuf>,
    /// Print the scenario as TOML and exit (a starting point for `--scenario`).
    #[arg(long)]
    print_scenario: bool,
}

fn build_scenario(a: &Args) -> Result<Scenario> {
    let lighting = if a.night {
        Lighting::Night
    } else {
        Lighting::Day
    };
    if let Some(s) = a.seconds {
        if !(s.is_finite() && s > 0.0) {
            bail!("--seconds {s}: must be a positive number of seconds");
        }
    }
    if a.distance.is_some() && a.preset != Some(Preset::Standstill) {
        bail!("--distance applies to the standstill preset only");
    }
    let mut sc = match (&a.scenario, a.preset) {
        (Some(path), _) => {
            if a.night {
                bail!(
                    "--night applies to presets only; set the scene in {}",
                    path.display()
                );
            }
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read scenario {}", path.display()))?;
            Scenario::from_toml_str(&text)
                .with_context(|| format!("scenario {} is invalid", path.display()))?
        }
        (None, Some(Preset::Standstill)) => {
            let d = a.distance.unwrap_or(40.0);
            if !(d.is_finite() && d > 0.0) {
                bail!("--distance {d}: must be a positive number of metres");
            }
            Scenario::standstill(d, a.seconds.unwrap_or(10.0), lighting)
        }
        (None, Some(Preset::Drive)) => Scenario::drive(lighting),
        (None, Some(Preset::Street)) => Scenario::street(lighting),
        (None, None) => bail!("give a preset (standstill, drive, street) or --scenario FILE"),
    };
    if let Some(s) = a.seconds {
        sc.duration_s = s;
    }
    Ok(sc)
}

/// Runs the command.
pub fn run(a: Args) -> Result<ExitCode> {
    let scenario = build_scenario(&a)?;
    if a.print_scenario {
        print!("{}", scenario.to_toml_string());
        return Ok(ExitCode::SUCCESS);
    }
    let Some(output) = a.output.as_ref() else {
        bail!("give the output capture with -o FILE");
    };
    let name = scenario.name.clone();
    let sim = Simulator::new(scenario, a.seed).context("cannot set up the simulation")?;
    let compression = match a.compression {
        CompressionArg::None => Compression::None,
        CompressionArg::Lz4 => Compression::Lz4,
        CompressionArg::Zstd => Compression::Zstd,
    };
    let opts = WriterOptions {
        compression,
        ..WriterOptions::default()
    };
    let mut writer = CaptureWriter::create(output, &opts)
        .with_context(|| format!("cannot create {}", output.display()))?;
    let (w, h) = (sim.width(), sim.height());
    let n = sim.frame_count();
    let bar = indicatif::ProgressBar::new(n as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg} [{bar:30}] {pos}/{len} frames ({per_sec}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_message("simulate");
    let started = Instant::now();
    // Two sets of buffers: one batch renders on the pool while the previous one is written in
    // order; buffers are reused.
    let batch = (2 * rayon::current_num_threads()).max(2);
    let new_set = || -> Vec<(Vec<u8>, FrameTruth)> {
        (0..batch)
            .map(|_| (vec![0u8; w as usize * h as usize], FrameTruth::default()))
            .collect()
    };
    let (mut ready, mut spare) = (new_set(), new_set());
    let render = |start: usize, set: &mut Vec<(Vec<u8>, FrameTruth)>| -> usize {
        let count = batch.min(n.saturating_sub(start));
        set[..count]
            .par_iter_mut()
            .enumerate()
            .for_each(|(j, (buf, truth))| {
                *truth = sim.render(start + j, buf);
            });
        count
    };
    let mut json = String::new();
    let mut written = 0usize;
    let mut count = render(0, &mut ready);
    while count > 0 {
        let next_start = written + count;
        let (next_count, result) = rayon::join(
            || render(next_start, &mut spare),
            || -> Result<(), beacon_capture::Error> {
                for (buf, truth) in &ready[..count] {
                    writer.write_frame(truth.t_ns, w, h, w, buf)?;
                    json.clear();
                    json.push_str(&serde_json::to_string(truth).expect("ground truth serialises"));
                    writer.write_ground_truth(truth.t_ns, &json)?;
                }
                Ok(())
            },
        );
        if let Err(e) = result {
            bar.abandon();
            // Keep what was written readable before reporting the error.
            let _ = writer.finish();
            return Err(e).with_context(|| {
                format!(
                    "cannot write frames from {written} on to {}",
                    output.display()
                )
            });
        }
        written += count;
        bar.inc(count as u64);
        std::mem::swap(&mut ready, &mut spare);
        count = next_count;
    }
    writer
        .finish()
        .with_context(|| format!("cannot finish {}", output.display()))?;
    bar.finish_and_clear();
    let secs = started.elapsed().as_secs_f64();
    let size = std::fs::metadata(output).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "{name}: {written} frames {w}x{h} ({:.2} s simulated) written to {} ({:.1} MB) in {secs:.1} s ({:.0} frames/s)",
        written as f64 / sim.scenario().camera.fps,
        output.display(),
        size as f64 / 1e6,
        written as f64 / secs.max(1e-9),
    );
    Ok(ExitCode::SUCCESS)
}
