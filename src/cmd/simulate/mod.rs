//! `irbeacon simulate`: render a scenario (preset, stress case or TOML) to an MCAP capture with
//! ground truth; camera and defect nuisances can be set from the command line.

mod output;
mod scenario;

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_sim::Simulator;

use output::{write_capture, write_side_files};
use scenario::{build_scenario, list_stress};

/// Built-in scenarios.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// One beacon `000100110010` at `--distance` in front of a vehicle at rest.
    Standstill,
    /// The paper's drive past three beacons 150, 110 and 70 m ahead.
    Drive,
    /// A 1 km street with a curve and a beacon every 40 m, for localization.
    Street,
    /// The street with the field nuisances: occluding vehicles, rolling shutter, lens
    /// distortion, defect pixels, clock errors, unlisted and unconfigured beacons.
    StreetHard,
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
    /// Built-in scenario (or give `--scenario FILE` or `--stress NAME`).
    #[arg(value_enum, required_unless_present_any = ["scenario", "stress", "list_stress"])]
    preset: Option<Preset>,
    /// Scenario TOML file (see `--print-scenario` for the format).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["preset", "stress"])]
    scenario: Option<PathBuf>,
    /// The scenario of a stress case of `irbeacon eval stress` (see `--list-stress`).
    #[arg(long, value_name = "NAME", conflicts_with = "preset")]
    stress: Option<String>,
    /// List the stress cases (name, deployment list, what they exercise) and exit.
    #[arg(long)]
    list_stress: bool,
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
        required_unless_present_any = ["print_scenario", "list_stress", "calibration", "mount_file"]
    )]
    output: Option<PathBuf>,
    /// Print the scenario as TOML and exit (a starting point for `--scenario`).
    #[arg(long)]
    print_scenario: bool,
    /// Camera frame rate in frames per second (overrides the scenario's).
    #[arg(long, value_name = "HZ")]
    fps: Option<f64>,
    /// Exposure time in microseconds (overrides the scenario's).
    #[arg(long, value_name = "US")]
    exposure_us: Option<f64>,
    /// Rolling shutter: delay between the exposure starts of consecutive rows (us; 0: global).
    #[arg(long, value_name = "US")]
    line_time_us: Option<f64>,
    /// Integrate the motion over the exposure (motion blur).
    #[arg(long)]
    motion_blur: bool,
    /// Lens distortion `k1,k2,p1,p2[,k3]` (OpenCV `plumb_bob` order).
    #[arg(long, value_name = "K1,K2,P1,P2[,K3]", allow_hyphen_values = true)]
    distortion: Option<String>,
    /// A hot pixel `X,Y,DN` at column X, row Y adding DN (repeatable).
    #[arg(long, value_name = "X,Y,DN")]
    hot_pixel: Vec<String>,
    /// Write the camera calibration (ROS/OpenCV camera YAML: intrinsics and distortion) here.
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Write the camera's mounting on the vehicle (TOML for `irbeacon localize --mount`) here.
    #[arg(long, value_name = "FILE")]
    mount_file: Option<PathBuf>,
    /// Leave out the vehicle's other sensors: without it the capture also holds wheel
    /// odometry (`/odom`, nav_msgs/msg/Odometry), IMU (`/imu/data`, sensor_msgs/msg/Imu), GNSS
    /// fixes (`/fix`, sensor_msgs/msg/NavSatFix) and the camera calibration with every image
    /// (`/camera/camera_info`, sensor_msgs/msg/CameraInfo), stamped with their sample times.
    #[arg(long)]
    no_sensors: bool,
}

/// Runs the command.
pub fn run(a: Args, out: &mut dyn Write) -> Result<ExitCode> {
    if a.list_stress {
        list_stress(out)?;
        return Ok(ExitCode::SUCCESS);
    }
    let mut outputs: Vec<(&str, &std::path::Path)> = Vec::new();
    for (opt, p) in [
        ("-o", &a.output),
        ("--calibration", &a.calibration),
        ("--mount-file", &a.mount_file),
    ] {
        if let Some(p) = p {
            outputs.push((opt, p));
        }
    }
    let inputs: Vec<(&str, &std::path::Path)> = a
        .scenario
        .iter()
        .map(|p| ("scenario", p.as_path()))
        .collect();
    super::output::check_outputs(&inputs, &outputs)?;
    let scenario = build_scenario(&a)?;
    if a.print_scenario {
        write!(out, "{}", scenario.to_toml_string())?;
        return Ok(ExitCode::SUCCESS);
    }
    let name = scenario.name.clone();
    let sim = Simulator::new(scenario, a.seed).context("cannot set up the simulation")?;
    write_side_files(&a, &sim)?;
    let Some(output) = a.output.as_ref() else {
        if a.calibration.is_some() || a.mount_file.is_some() {
            return Ok(ExitCode::SUCCESS);
        }
        bail!("give the output capture with -o FILE");
    };
    write_capture(&sim, output, a.compression, !a.no_sensors, &name)?;
    Ok(ExitCode::SUCCESS)
}
