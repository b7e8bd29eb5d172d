//! `irbeacon localize`: vehicle poses from a capture, a beacon map and a camera file; and
//! `irbeacon eval localize` ([`run_eval`]), the localization evaluation on the simulated
//! street. The work is `beacon_eval::poses` and `beacon_eval::street`.
//!
//! - [`camera`]: the camera model from a file, a mount, or the capture's camera info.
//! - [`eval`]: `irbeacon eval localize`.

mod camera;
mod eval;

use std::io::IsTerminal;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_capture::{open_capture, Capture, FrameSource, OpenOptions};
use beacon_eval::poses::{CaptureLocalizer, PoseCsv, PoseMcap, PoseReport};
use beacon_eval::sensors::{RecordedSensors, SensorStats, SensorTopics, TopicChoice};
use beacon_eval::{tables, truth};
use beacon_localize::{BeaconMap, MapOptions};

use super::args::{DecoderArgs, FilterArgs};
use super::output::write_json_atomic;

use self::camera::{camera_file, camera_info, mount_of};
pub use self::eval::{run_eval, EvalArgs};

/// Arguments of `irbeacon localize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// MCAP capture or folder of PNG/PGM frames.
    capture: PathBuf,
    /// Beacon map: .geojson/.json (WGS84), .toml or .csv (local coordinates).
    #[arg(long, value_name = "FILE")]
    map: PathBuf,
    /// Camera: our TOML (intrinsics, distortion, mount) or a ROS/OpenCV camera YAML
    /// (.yaml/.yml: image_width, camera_matrix, distortion_model, distortion_coefficients,
    /// projection_matrix; needs --mount or --mount-pose). Without it, the capture's
    /// sensor_msgs/msg/CameraInfo channel (see --camera-info-topic) and --mount/--mount-pose.
    #[arg(long, value_name = "FILE")]
    camera: Option<PathBuf>,
    /// Camera-to-vehicle mounting (TOML: translation = [forward, left, up] metres, roll_deg,
    /// pitch_deg, yaw_deg; top level or a [mount] table); replaces a camera TOML's own.
    #[arg(long, value_name = "FILE", conflicts_with = "mount_pose")]
    mount: Option<PathBuf>,
    /// Camera-to-vehicle mounting as forward, left, up (metres), roll, pitch (positive
    /// down), yaw (positive left) (degrees).
    #[arg(long, value_name = "X,Y,Z,ROLL,PITCH,YAW", allow_hyphen_values = true)]
    mount_pose: Option<String>,
    /// sensor_msgs/msg/CameraInfo topic used without --camera (default /camera/camera_info
    /// or the only CameraInfo channel).
    #[arg(long, value_name = "TOPIC")]
    camera_info_topic: Option<String>,
    /// nav_msgs/msg/Odometry topic: twist speed and yaw rate fed to the filter (default /odom
    /// or the only Odometry channel; `none`: not read).
    #[arg(long, value_name = "TOPIC")]
    odom_topic: Option<String>,
    /// sensor_msgs/msg/Imu topic: gyro z as the yaw rate when the odometry has none (default
    /// /imu/data or the only Imu channel; `none`: not read).
    #[arg(long, value_name = "TOPIC")]
    imu_topic: Option<String>,
    /// sensor_msgs/msg/NavSatFix topic: position updates once the beacons gave a fix, for a
    /// map tied to WGS84 (default /fix or the only NavSatFix channel; `none`: not read).
    #[arg(long, value_name = "TOPIC")]
    fix_topic: Option<String>,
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
    ];
    if let Some(c) = &a.camera {
        inputs.push(("camera file", c));
    }
    if let Some(m) = &a.mount {
        inputs.push(("mount file", m));
    }
    if let Some(f) = &a.decoder.ids_file {
        inputs.push(("identifier file", f));
    }
    if let Some(f) = &a.decoder.reference {
        inputs.push(("reference patch", f));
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

/// The mounting given by --mount or --mount-pose, if any.
/// Runs `irbeacon localize`.
pub fn run(a: Args, out: &mut dyn Write) -> Result<ExitCode> {
    check_outputs(&a)?;
    let map = BeaconMap::load(
        &a.map,
        &MapOptions {
            max_extent_m: a.max_extent_m,
        },
    )
    .with_context(|| format!("in beacon map {}", a.map.display()))?;
    let mount = mount_of(&a)?;
    let file_camera = camera_file(&a, mount)?;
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
    let mcap = match &cap {
        Capture::Mcap(m) => Some(m),
        Capture::Folder(_) => None,
    };
    let (camera, camera_source) = match file_camera {
        Some(c) => c,
        None => camera_info(&a, mcap, mount)?,
    };
    let geo = map.frame().copied();
    let mut session =
        CaptureLocalizer::new(map, camera, a.decoder.config()?, a.filter.config(), truth)?;
    if let Some(m) = mcap {
        let topics = SensorTopics {
            odometry: TopicChoice::from_option(a.odom_topic.as_deref()),
            imu: TopicChoice::from_option(a.imu_topic.as_deref()),
            fix: TopicChoice::from_option(a.fix_topic.as_deref()),
        };
        let sensors = RecordedSensors::from_capture(m, &topics, geo.as_ref())
            .with_context(|| format!("reading the sensor channels of {}", a.capture.display()))?;
        for n in &sensors.stats().notes {
            note!("note: {n}");
        }
        session = session.with_sensors(sensors);
    } else if a.odom_topic.is_some() || a.imu_topic.is_some() || a.fix_topic.is_some() {
        bail!("--odom-topic / --imu-topic / --fix-topic need an MCAP capture, not a frame folder");
    }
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
        let row = match session.process(&f) {
            Ok(row) => row,
            Err(e) => {
                failure = Some(
                    anyhow::Error::new(e)
                        .context(format!("while decoding {}", a.capture.display())),
                );
                break;
            }
        };
        let Some(row) = row else {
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
            camera: camera_source.clone(),
            sensors: session.sensor_stats(),
            frames: count,
            fixes,
            error: failure.as_ref().map(|e| format!("{e:#}")),
            evaluation: metrics.as_ref(),
            poses: &rows,
        };
        write_json_atomic(p, &report)?;
    }
    writeln!(
        out,
        "{}: {count} frames, {fixes} with a fix ({:.1} %)",
        a.capture.display(),
        100.0 * fixes as f64 / count.max(1) as f64
    )?;
    if let Some(s) = session.sensor_stats() {
        writeln!(out, "{}", sensor_line(s))?;
    }
    if let Some(m) = &metrics {
        writeln!(out, "against the capture's ground truth:")?;
        write!(out, "{}", tables::localization(m))?;
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// One line on what became of the sensor messages.
fn sensor_line(s: &SensorStats) -> String {
    let topic = |t: &Option<String>| t.as_deref().unwrap_or("none").to_string();
    format!(
        "sensors: odometry {} ({} messages), IMU {} ({}), fixes {} ({}); yaw rate from {}; \
         applied {} speeds, {} yaw rates, {} fixes; {} before the first fix ({} to the GNSS start), {} rejected, {} \
         fixes left out",
        topic(&s.odometry_topic),
        s.odometry_messages,
        topic(&s.imu_topic),
        s.imu_messages,
        topic(&s.fix_topic),
        s.fix_messages,
        s.yaw_rate_source.unwrap_or("nothing"),
        s.speed_used,
        s.yaw_rate_used,
        s.fixes_used,
        s.before_first_fix,
        s.start_used,
        s.rejected,
        s.fixes_skipped
    )
}
