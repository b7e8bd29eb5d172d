//! `irbeacon localize`: vehicle poses from a capture, a beacon map and a camera file; and
//! `irbeacon eval localize` ([`run_eval`]), the localization evaluation on the simulated
//! street. The work is `beacon_eval::poses` and `beacon_eval::street`.

use std::io::IsTerminal;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_capture::messages::CameraInfo;
use beacon_capture::ros::read_messages;
use beacon_capture::{
    open_capture, Capture, FrameSource, McapCapture, OpenOptions, DEFAULT_CAMERA_INFO_TOPIC,
};
use beacon_eval::poses::{CaptureLocalizer, PoseCsv, PoseMcap, PoseReport};
use beacon_eval::sensors::{RecordedSensors, SensorStats, SensorTopics, TopicChoice};
use beacon_eval::street::{
    Calibration, CalibrationError, CalibrationRun, Source, Street, StreetOptions, TARGETS,
};
use beacon_eval::{plot, tables, truth};
use beacon_localize::{BeaconMap, Camera, MapOptions, Mount};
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
fn mount_of(a: &Args) -> Result<Option<Mount>> {
    if let Some(p) = &a.mount {
        return Mount::load(p)
            .map(Some)
            .with_context(|| format!("in mount file {}", p.display()));
    }
    let Some(arg) = &a.mount_pose else {
        return Ok(None);
    };
    let v: Vec<f64> = arg
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 6)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--mount-pose {arg}: expected six numbers X,Y,Z,ROLL,PITCH,YAW (metres, degrees)"
            )
        })?;
    Ok(Some(
        Mount::from_values([v[0], v[1], v[2], v[3], v[4], v[5]])
            .with_context(|| format!("--mount-pose {arg}"))?,
    ))
}

/// The camera of --camera FILE (and the file's name), if given.
fn camera_file(a: &Args, mount: Option<Mount>) -> Result<Option<(Camera, String)>> {
    let Some(path) = &a.camera else {
        return Ok(None);
    };
    if a.camera_info_topic.is_some() {
        bail!("--camera-info-topic applies only without --camera");
    }
    let c = Camera::load_any(path, mount)
        .with_context(|| format!("in camera file {}", path.display()))?;
    Ok(Some((c, path.display().to_string())))
}

/// The camera of the capture's CameraInfo channel (and where it came from, in words).
fn camera_info(
    a: &Args,
    cap: Option<&McapCapture>,
    mount: Option<Mount>,
) -> Result<(Camera, String)> {
    let Some(cap) = cap else {
        bail!("a frame folder has no camera-info channel: give --camera FILE");
    };
    let topic = TopicChoice::from_option(a.camera_info_topic.as_deref())
        .resolve::<CameraInfo>(cap, DEFAULT_CAMERA_INFO_TOPIC)?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{} has no sensor_msgs/msg/CameraInfo channel: give --camera FILE",
                a.capture.display()
            )
        })?;
    let Some(mount) = mount else {
        bail!(
            "the camera info on {topic} has no mounting on the vehicle: give --mount FILE \
             or --mount-pose X,Y,Z,ROLL,PITCH,YAW"
        );
    };
    let info = read_messages::<CameraInfo>(cap, &topic)?;
    let first = info
        .first()
        .ok_or_else(|| anyhow::anyhow!("{topic} holds no camera info message"))?;
    let m = &first.msg;
    let same = |i: &CameraInfo| {
        (i.width, i.height, i.k, &i.distortion_model, &i.d)
            == (m.width, m.height, m.k, &m.distortion_model, &m.d)
    };
    if !info.iter().all(|i| same(&i.msg)) {
        note!("note: the camera info on {topic} changes during the capture; the first is used");
    }
    let c = Camera::from_calibration(m.width, m.height, &m.k, &m.distortion_model, &m.d, mount)
        .with_context(|| format!("in the camera info on {topic} at {} ns", first.t_ns))?;
    Ok((c, format!("{topic} ({})", a.capture.display())))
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
    super::output::check_outputs(&[], &outputs)?;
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
    let bar = super::progress_bar(Some(street.frame_count()), "street");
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
