//! `irbeacon localize`: vehicle poses from a capture, a beacon map and a camera file; and the
//! localization evaluation on the simulated street ([`run_eval`], for `eval localize`).
//!
//! Each frame goes through the decoder; every track identified as a mapped beacon and seen in
//! that frame becomes a bearing observation for the localizer. Poses are written per frame as
//! JSON / CSV and as `foxglove.PoseInFrame` (map frame) and `foxglove.LocationFix` (WGS84,
//! when the map is tied to WGS84) MCAP channels.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_capture::{open_capture, FrameSource, OpenOptions};
use beacon_core::Id;
use beacon_localize::{
    BeaconMap, Camera, Distortion, EnuFrame, Evaluator, Intrinsics, Localizer, LocalizerConfig,
    MapBeacon, MapOptions, Metrics, Mount, Observation, PoseEstimate, TruthPose,
};
use beacon_sim::{FrameTruth, Lighting, Scenario, Simulator};
use host_decoder::pipeline::{Decoder, DecoderConfig, Mode as DecoderMode, Switches};
use nalgebra::Vector3;
use serde::Serialize;

use super::decode::DecoderArgs;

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
    /// Write foxglove.PoseInFrame / foxglove.LocationFix channels to this MCAP.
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

/// Localizer options shared by `localize` and `eval localize`.
#[derive(Debug, Clone, clap::Args)]
pub struct FilterArgs {
    /// Standard deviation of a beacon centroid, pixels.
    #[arg(long, default_value_t = LocalizerConfig::default().pixel_sigma)]
    pixel_sigma: f64,
    /// Chi-square gate on a bearing innovation (2 degrees of freedom).
    #[arg(long, default_value_t = LocalizerConfig::default().gate_chi2)]
    gate: f64,
    /// Fewest agreeing beacons for a resection (start and recovery).
    #[arg(long, default_value_t = LocalizerConfig::default().min_resection_beacons)]
    min_resection_beacons: usize,
    /// Seconds without a used beacon before the estimate is no longer a fix.
    #[arg(long, default_value_t = LocalizerConfig::default().max_coast_s)]
    max_coast_s: f64,
}

impl FilterArgs {
    fn config(&self) -> LocalizerConfig {
        LocalizerConfig {
            pixel_sigma: self.pixel_sigma,
            gate_chi2: self.gate,
            min_resection_beacons: self.min_resection_beacons,
            max_coast_s: self.max_coast_s,
            ..LocalizerConfig::default()
        }
    }
}

/// One line of the pose output.
#[derive(Debug, Clone, Serialize)]
struct PoseRow {
    #[serde(flatten)]
    pose: PoseEstimate,
    /// WGS84 latitude / longitude / ellipsoidal height of the vehicle reference point.
    #[serde(skip_serializing_if = "Option::is_none")]
    latitude: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    longitude: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    altitude: Option<f64>,
    /// Map identifiers of the beacons used.
    beacons: Vec<String>,
}

#[derive(Debug, Serialize)]
struct PoseReport<'a> {
    capture: String,
    map: String,
    camera: String,
    frames: usize,
    fixes: usize,
    /// Set when the capture could not be read to its end; the poses before it are kept.
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    evaluation: Option<&'a Metrics>,
    poses: &'a [PoseRow],
}

/// The observations of one frame: tracks seen in it that the decoder identified.
///
/// A track counts as identified once it has at least one recognition; its current decision
/// names the beacon. Wrong identifications are left to the localizer's gate.
pub fn observations_of(dec: &Decoder, out: &mut Vec<Observation>) {
    out.clear();
    let ids = dec.ids();
    for tr in dec.active_tracks() {
        if tr.missed() != 0 || tr.signal.recognitions().is_empty() {
            continue;
        }
        let Some(leader) = tr.signal.leader() else {
            continue;
        };
        let Some(&id) = ids.get(leader.id) else {
            continue;
        };
        let (x, y) = tr.position();
        out.push(Observation { id, pixel: [x, y] });
    }
}

/// The decoder configuration and identifier list for a map.
fn decoder_for(args: &DecoderArgs, map: &BeaconMap) -> Result<Decoder> {
    if args.ids.is_some() || args.ids_file.is_some() {
        bail!("--ids / --ids-file do not apply: the identifiers are those of the map");
    }
    let ids: Vec<Id> = map.ids().collect();
    Ok(Decoder::new(args.config()?, &ids)?)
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
    let frame = map.frame().copied();
    let mut dec = decoder_for(&a.decoder, &map)?;
    let mut loc = Localizer::new(map, camera, a.filter.config())?;

    let opts = OpenOptions {
        topic: a.topic.clone(),
        allow_truncated: a.allow_truncated,
        fps: a.fps,
        ..OpenOptions::default()
    };
    let cap = open_capture(&a.capture, &opts)
        .with_context(|| format!("cannot open {}", a.capture.display()))?;
    let truth = match &cap {
        beacon_capture::Capture::Mcap(m) => read_truth(m)?,
        beacon_capture::Capture::Folder(_) => Vec::new(),
    };
    let mut csv = match &a.csv {
        Some(p) => Some(CsvWriter::create(p)?),
        None => None,
    };
    let mut mcap = match &a.annotate {
        Some(p) => Some(PoseMcap::create(p, frame.is_some())?),
        None => None,
    };
    let mut frames = cap.frames();
    let bar = super::progress_bar(frames.len_hint(), &a.capture.display().to_string());
    if a.quiet || !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut rows: Vec<PoseRow> = Vec::new();
    let mut observations = Vec::new();
    let mut eval = Evaluator::new();
    let mut truth_at = truth.iter().peekable();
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
        dec.process(&f);
        observations_of(&dec, &mut observations);
        let estimate = loc.update(f.t_ns, &observations);
        while truth_at.peek().is_some_and(|t| t.0.t_ns < f.t_ns) {
            truth_at.next();
        }
        if let Some((t, covered)) = truth_at.peek().filter(|t| t.0.t_ns == f.t_ns) {
            eval.add(t, *covered, estimate.as_ref());
        }
        let Some(pose) = estimate else { continue };
        let geo = frame.map(|fr| fr.to_geodetic(&Vector3::new(pose.x, pose.y, 0.0)));
        let row = PoseRow {
            pose,
            latitude: geo.map(|g| g.lat_deg),
            longitude: geo.map(|g| g.lon_deg),
            altitude: geo.map(|g| g.height_m),
            beacons: loc.used_ids().iter().map(Id::to_string).collect(),
        };
        if let Some(w) = csv.as_mut() {
            w.write(&row)?;
        }
        if let Some(m) = mcap.as_mut() {
            m.write(&row, frame.as_ref())?;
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
    let metrics = (!truth.is_empty()).then(|| eval.metrics());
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
        super::decode::write_json_atomic(p, &report)?;
    }
    println!(
        "{}: {count} frames, {fixes} with a fix ({:.1} %)",
        a.capture.display(),
        100.0 * fixes as f64 / count.max(1) as f64
    );
    if let Some(m) = &metrics {
        println!("against the capture's ground truth:");
        print_metrics(m);
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// The vehicle poses of the simulator's ground truth in a capture, with whether a beacon is
/// in view (empty if it has none).
fn read_truth(m: &beacon_capture::McapCapture) -> Result<Vec<(TruthPose, bool)>> {
    let topic = "/irbeacon/ground_truth";
    if !m.channels().iter().any(|c| c.topic == topic) {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for (i, (t, text)) in m.json_messages(topic)?.into_iter().enumerate() {
        let ft: FrameTruth = serde_json::from_str(&text)
            .with_context(|| format!("ground truth message {i} at {t} ns is not a frame truth"))?;
        out.push((truth_pose(&ft), covered(&ft)));
    }
    out.sort_by_key(|t| t.0.t_ns);
    Ok(out)
}

/// Whether any beacon of the scenario is in the camera's view.
fn covered(t: &FrameTruth) -> bool {
    t.beacons.iter().any(|b| b.in_view)
}

fn truth_pose(t: &FrameTruth) -> TruthPose {
    TruthPose {
        t_ns: t.t_ns,
        x: t.vehicle.x,
        y: t.vehicle.y,
        heading: t.vehicle.yaw,
    }
}

/// Prints the metrics table.
pub fn print_metrics(m: &Metrics) {
    let first = m
        .first_fix_s
        .map_or("none".to_string(), |s| format!("{s:.2} s"));
    println!(
        "  frames {}, fixes {} (availability {:.2} %, {:.2} % after the first fix at {first})",
        m.frames,
        m.fixes,
        100.0 * m.availability,
        100.0 * m.availability_after_first_fix
    );
    println!(
        "  frames with a beacon in view {}: availability there {:.2} %",
        m.covered_frames,
        100.0 * m.availability_covered
    );
    println!(
        "  {:<22} {:>9} {:>9} {:>9} {:>9}",
        "error", "rmse", "p95", "max", "mean"
    );
    for (name, s, unit) in [
        ("position", &m.position, "m"),
        ("lateral", &m.lateral, "m"),
        ("longitudinal", &m.longitudinal, "m"),
        ("heading", &m.heading_deg, "deg"),
    ] {
        println!(
            "  {:<22} {:>9.4} {:>9.4} {:>9.4} {:>9.4}",
            format!("{name} ({unit})"),
            s.rmse,
            s.p95,
            s.max,
            s.mean
        );
    }
    println!(
        "  beacons used per fix {:.2}; covariance: mean NEES {:.2} (2 if consistent), {:.1} % inside the 95 % ellipse",
        m.mean_beacons_used,
        m.mean_nees,
        100.0 * m.inside_95
    );
}

struct CsvWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl CsvWriter {
    fn create(path: &Path) -> Result<CsvWriter> {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = CsvWriter {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
        };
        writeln!(
            w.out,
            "t_ns,mode,x,y,heading_deg,speed,yaw_rate,sigma_x,sigma_y,sigma_heading_deg,\
             beacons_used,beacons_rejected,latitude,longitude"
        )
        .with_context(|| format!("cannot write {}", w.path.display()))?;
        Ok(w)
    }

    fn write(&mut self, r: &PoseRow) -> Result<()> {
        let p = &r.pose;
        let c = &p.covariance;
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.9}"));
        let mode = serde_json::to_value(p.mode)
            .ok()
            .and_then(|v| v.as_str().map(str::to_owned));
        writeln!(
            self.out,
            "{},{},{:.4},{:.4},{:.4},{:.3},{:.5},{:.4},{:.4},{:.4},{},{},{},{}",
            p.t_ns,
            mode.unwrap_or_default(),
            p.x,
            p.y,
            p.heading.to_degrees(),
            p.speed,
            p.yaw_rate,
            c[0][0].max(0.0).sqrt(),
            c[1][1].max(0.0).sqrt(),
            c[2][2].max(0.0).sqrt().to_degrees(),
            p.beacons_used,
            p.beacons_rejected,
            opt(r.latitude),
            opt(r.longitude)
        )
        .with_context(|| format!("cannot write {}", self.path.display()))
    }

    fn finish(mut self) -> Result<()> {
        self.out
            .flush()
            .with_context(|| format!("cannot write {}", self.path.display()))
    }
}

const POSE_IN_FRAME_SCHEMA: &str = r#"{"title":"foxglove.PoseInFrame","description":"A timestamped pose for an object or reference frame in 3D space","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"pose":{"title":"foxglove.Pose","type":"object","properties":{"position":{"title":"foxglove.Vector3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"orientation":{"title":"foxglove.Quaternion","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}}}}}"#;

const LOCATION_FIX_SCHEMA: &str = r#"{"title":"foxglove.LocationFix","description":"A navigation satellite fix for any Global Navigation Satellite System","type":"object","properties":{"timestamp":{"type":"object","title":"time","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"latitude":{"type":"number"},"longitude":{"type":"number"},"altitude":{"type":"number"},"position_covariance":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"position_covariance_type":{"type":"integer","oneOf":[{"title":"UNKNOWN","const":0},{"title":"APPROXIMATED","const":1},{"title":"DIAGONAL_KNOWN","const":2},{"title":"KNOWN","const":3}]}}}"#;

/// Topic of the `foxglove.PoseInFrame` channel.
pub const POSE_TOPIC: &str = "/irbeacon/pose";
/// Topic of the `foxglove.LocationFix` channel.
pub const LOCATION_TOPIC: &str = "/irbeacon/location";

struct PoseMcap {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    pose_channel: u16,
    location_channel: Option<u16>,
    sequence: u32,
}

impl PoseMcap {
    fn create(path: &Path, with_location: bool) -> Result<PoseMcap> {
        let file =
            File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let ctx = || format!("cannot write {}", path.display());
        let mut writer = mcap::WriteOptions::new()
            .library(concat!("irbeacon localize ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .with_context(ctx)?;
        let schema = writer
            .add_schema(
                "foxglove.PoseInFrame",
                "jsonschema",
                POSE_IN_FRAME_SCHEMA.as_bytes(),
            )
            .with_context(ctx)?;
        let pose_channel = writer
            .add_channel(schema, POSE_TOPIC, "json", &BTreeMap::new())
            .with_context(ctx)?;
        let location_channel = if with_location {
            let schema = writer
                .add_schema(
                    "foxglove.LocationFix",
                    "jsonschema",
                    LOCATION_FIX_SCHEMA.as_bytes(),
                )
                .with_context(ctx)?;
            Some(
                writer
                    .add_channel(schema, LOCATION_TOPIC, "json", &BTreeMap::new())
                    .with_context(ctx)?,
            )
        } else {
            None
        };
        Ok(PoseMcap {
            path: path.to_path_buf(),
            writer,
            pose_channel,
            location_channel,
            sequence: 0,
        })
    }

    fn put(&mut self, channel_id: u16, t_ns: u64, value: &serde_json::Value) -> Result<()> {
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(&header, value.to_string().as_bytes())
            .with_context(|| format!("cannot write {}", self.path.display()))
    }

    fn write(&mut self, r: &PoseRow, frame: Option<&EnuFrame>) -> Result<()> {
        let p = &r.pose;
        let stamp =
            serde_json::json!({ "sec": p.t_ns / 1_000_000_000, "nsec": p.t_ns % 1_000_000_000 });
        let (s, c) = (0.5 * p.heading).sin_cos();
        let pose = serde_json::json!({
            "timestamp": stamp,
            "frame_id": "map",
            "pose": {
                "position": { "x": p.x, "y": p.y, "z": 0.0 },
                "orientation": { "x": 0.0, "y": 0.0, "z": s, "w": c },
            },
        });
        self.put(self.pose_channel, p.t_ns, &pose)?;
        if let (Some(ch), Some(_), Some(lat), Some(lon), Some(alt)) = (
            self.location_channel,
            frame,
            r.latitude,
            r.longitude,
            r.altitude,
        ) {
            // East-north-up covariance, as foxglove.LocationFix (like NavSatFix) expects;
            // the height is not estimated: its variance says so.
            let cv = &p.covariance;
            let cov = [
                cv[0][0], cv[0][1], 0.0, cv[1][0], cv[1][1], 0.0, 0.0, 0.0, 1e4,
            ];
            let fix = serde_json::json!({
                "timestamp": stamp,
                "frame_id": "map",
                "latitude": lat,
                "longitude": lon,
                "altitude": alt,
                "position_covariance": cov,
                "position_covariance_type": if p.has_fix() { 3 } else { 1 },
            });
            self.put(ch, p.t_ns, &fix)?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<()> {
        self.writer
            .finish()
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        Ok(())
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

/// The beacon map of a simulated scenario (local coordinates, its x/y/z).
pub fn scenario_map(sc: &Scenario) -> Result<BeaconMap> {
    let beacons = sc
        .beacons
        .iter()
        .enumerate()
        .map(|(k, b)| {
            let id = Id::parse(&b.id)
                .with_context(|| format!("scenario beacon {k}: bad id '{}'", b.id))?;
            Ok(MapBeacon {
                id,
                position: Vector3::from(b.position),
                name: None,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(BeaconMap::new(beacons, None, &MapOptions::default())?)
}

/// The camera of a simulated scenario (pinhole, no distortion, its mount).
pub fn scenario_camera(sc: &Scenario) -> Result<Camera> {
    let c = &sc.camera;
    let [cx, cy] = c.principal_point.unwrap_or([
        (f64::from(c.width) - 1.0) / 2.0,
        (f64::from(c.height) - 1.0) / 2.0,
    ]);
    let m = &c.mount;
    Ok(Camera::new(
        c.width,
        c.height,
        Intrinsics {
            fx: c.focal_px,
            fy: c.focal_px,
            cx,
            cy,
        },
        Distortion::default(),
        Mount {
            translation: Vector3::new(m.forward_m, m.left_m, m.height_m),
            roll: m.roll_deg.to_radians(),
            pitch: m.pitch_deg.to_radians(),
            yaw: m.yaw_deg.to_radians(),
        },
    )?)
}

fn map_toml(map: &BeaconMap) -> String {
    let mut s = String::from(
        "# Beacon map of the simulated street (local metres: x east, y north, z up).\n",
    );
    for b in map.beacons() {
        s += &format!(
            "\n[[beacon]]\nid = \"{}\"\nx = {:?}\ny = {:?}\nz = {:?}\n",
            b.id, b.position.x, b.position.y, b.position.z
        );
    }
    s
}

#[derive(Debug, Serialize)]
struct EvalReport<'a> {
    scenario: &'a str,
    lighting: &'a str,
    seed: u64,
    source: &'a str,
    metrics: &'a Metrics,
    targets: Targets,
    /// Per frame: the truth and the estimate (null without a fix).
    track: &'a [TrackPoint],
}

/// One frame of an evaluated run.
#[derive(Debug, Clone, Copy, Serialize)]
struct TrackPoint {
    t_ns: u64,
    x: f64,
    y: f64,
    heading: f64,
    est_x: Option<f64>,
    est_y: Option<f64>,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct Targets {
    lateral_rmse_m: f64,
    longitudinal_rmse_m: f64,
    availability: f64,
}

const TARGETS: Targets = Targets {
    lateral_rmse_m: 0.10,
    longitudinal_rmse_m: 0.30,
    availability: 0.99,
};

/// Scale error of the simulated wheel-speed sensor (tyre radius, 0.5 %).
const ODOMETRY_SCALE_ERROR: f64 = 0.005;
/// White noise of the simulated wheel-speed sensor, m/s.
const ODOMETRY_NOISE: f64 = 0.05;

/// Gaussian noise from a SplitMix-style generator (deterministic per seed).
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// What became of the observations of a run.
#[derive(Debug, Default, Clone, Serialize)]
pub struct ObservationStats {
    /// Frames seen.
    pub frames: usize,
    /// Frames with at least one observation.
    pub frames_observed: usize,
    /// Observations in all.
    pub observations: usize,
    /// Used by the filter.
    pub used: usize,
    /// Rejected by the gate or superseded by a better one of the same beacon.
    pub rejected: usize,
    /// Unknown identifier, unusable pixel, or not judged (no estimate yet).
    pub other: usize,
    /// Observations whose nearest true beacon (within 6 px) has another identifier.
    pub wrong_id: usize,
    /// Of those, the ones the filter used.
    pub wrong_id_used: usize,
    /// Observations with no true beacon within 6 px (clutter, reflections).
    pub spurious: usize,
    /// Of those, the ones the filter used.
    pub spurious_used: usize,
}

impl ObservationStats {
    /// Counts one frame, checking each observation against the simulator's truth.
    pub fn add(
        &mut self,
        observations: &[Observation],
        outcomes: &[beacon_localize::Outcome],
        truth: &FrameTruth,
    ) {
        use beacon_localize::Outcome;
        self.frames += 1;
        self.frames_observed += usize::from(!observations.is_empty());
        self.observations += observations.len();
        for (o, outcome) in observations.iter().zip(outcomes) {
            let used = *outcome == Outcome::Used;
            match outcome {
                Outcome::Used => self.used += 1,
                Outcome::Rejected { .. } | Outcome::Superseded => self.rejected += 1,
                _ => self.other += 1,
            }
            let nearest = truth
                .beacons
                .iter()
                .filter_map(|b| {
                    let p = b.pixel?;
                    let d = (p[0] - o.pixel[0]).hypot(p[1] - o.pixel[1]);
                    (d <= super::eval::ASSOC_RADIUS_PX).then_some((d, b))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            match nearest {
                None => {
                    self.spurious += 1;
                    self.spurious_used += usize::from(used);
                }
                Some((_, b)) if !Id::parse(&b.id).is_ok_and(|id| id.same_beacon(&o.id)) => {
                    self.wrong_id += 1;
                    self.wrong_id_used += usize::from(used);
                }
                Some(_) => {}
            }
        }
    }

    /// Prints one summary line.
    pub fn print(&self) {
        println!(
            "  observations: {} in {} of {} frames ({:.2} per frame); used {}, rejected {}, other {}",
            self.observations,
            self.frames_observed,
            self.frames,
            self.observations as f64 / self.frames.max(1) as f64,
            self.used,
            self.rejected,
            self.other
        );
        println!(
            "  against the truth: {} with a wrong identifier ({} of them used), {} spurious ({} used)",
            self.wrong_id, self.wrong_id_used, self.spurious, self.spurious_used
        );
    }
}

/// Runs `irbeacon eval localize`: the simulated street, decoded frame by frame (or its true
/// pixels with noise), localized, and compared with the true vehicle poses.
pub fn run_eval(a: EvalArgs) -> Result<ExitCode> {
    let lighting = if a.night {
        Lighting::Night
    } else {
        Lighting::Day
    };
    let lighting_name = if a.night { "night" } else { "day" };
    let mut sc = Scenario::street(lighting);
    if let Some(s) = a.seconds {
        if s.is_nan() || s <= 0.0 {
            bail!("--seconds must be positive, got {s}");
        }
        sc.duration_s = sc.duration_s.min(s);
    }
    let map = scenario_map(&sc)?;
    let camera = scenario_camera(&sc)?;
    if let Some(dir) = &a.write_setup {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let (m, c) = (dir.join("street_map.toml"), dir.join("street_camera.toml"));
        std::fs::write(&m, map_toml(&map))
            .with_context(|| format!("cannot write {}", m.display()))?;
        std::fs::write(&c, camera.to_toml_string())
            .with_context(|| format!("cannot write {}", c.display()))?;
        eprintln!("map written to {}, camera to {}", m.display(), c.display());
    }
    let ids: Vec<Id> = map.ids().collect();
    let mode: DecoderMode = a.mode.parse().map_err(anyhow::Error::msg)?;
    let cfg = match mode {
        DecoderMode::Paper => DecoderConfig::with_switches(Switches::default()),
        DecoderMode::Robust => DecoderConfig::with_switches(Switches::ALL),
    };
    let mut dec = Decoder::new(cfg, &ids)?;
    let mut loc = Localizer::new(map, camera, a.filter.config())?;
    let sim = Simulator::new(sc, a.seed).context("invalid scenario")?;
    let bar = super::progress_bar(Some(sim.frame_count()), "street");
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut eval = Evaluator::new();
    let mut observations = Vec::new();
    let mut noise = Noise(a.seed ^ 0x6c6f_6361_6c69_7a65);
    let mut track = Vec::with_capacity(sim.frame_count());
    let mut stats = ObservationStats::default();
    let mut last_truth: Option<(u64, f64, f64)> = None;
    let mut trace = match &a.trace {
        Some(p) => {
            let f = File::create(p).with_context(|| format!("cannot create {}", p.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(
                w,
                "t_s,x,y,heading_deg,est_x,est_y,est_heading_deg,mode,sigma_m,observations"
            )?;
            Some(w)
        }
        None => None,
    };
    super::simrun::stream(&sim, |frame, truth| {
        bar.inc(1);
        if a.truth_pixels {
            observations.clear();
            for b in truth
                .beacons
                .iter()
                .filter(|b| b.in_view && b.distance_m <= a.truth_range_m)
            {
                let (Some(px), Ok(id)) = (b.pixel, Id::parse(&b.id)) else {
                    continue;
                };
                let pixel = [
                    px[0] + a.truth_noise * noise.gauss(),
                    px[1] + a.truth_noise * noise.gauss(),
                ];
                observations.push(Observation { id, pixel });
            }
        } else {
            dec.process(frame);
            observations_of(&dec, &mut observations);
        }
        // A wheel sensor measures the reference point's own ground speed (in a curve the
        // outer lane is faster than the centreline's), so take it from the true path.
        let previous = last_truth.replace((truth.t_ns, truth.vehicle.x, truth.vehicle.y));
        if let (true, Some((t0, x0, y0))) = (a.odometry, previous) {
            let dt = truth.t_ns.saturating_sub(t0) as f64 * 1e-9;
            if dt > 0.0 {
                let ground = (truth.vehicle.x - x0).hypot(truth.vehicle.y - y0) / dt;
                let speed = ground * (1.0 + ODOMETRY_SCALE_ERROR) + ODOMETRY_NOISE * noise.gauss();
                // The filter learns the scale error; the stated noise is the reading's own.
                loc.update_speed(truth.t_ns, speed, ODOMETRY_NOISE);
            }
        }
        let estimate = loc.update(truth.t_ns, &observations);
        stats.add(&observations, loc.outcomes(), truth);
        if let Some(w) = trace.as_mut() {
            let obs: Vec<String> = observations
                .iter()
                .zip(loc.outcomes())
                .map(|(o, out)| {
                    let nearest = truth
                        .beacons
                        .iter()
                        .filter_map(|b| {
                            Some((
                                (b.pixel?[0] - o.pixel[0]).hypot(b.pixel?[1] - o.pixel[1]),
                                b,
                            ))
                        })
                        .min_by(|a, b| a.0.total_cmp(&b.0));
                    let (d, tid) = nearest.map_or((f64::NAN, "-"), |(d, b)| (d, b.id.as_str()));
                    format!(
                        "{}@{:.1}/{:.1}~{tid}({d:.1}px):{out:?}",
                        o.id, o.pixel[0], o.pixel[1]
                    )
                })
                .collect();
            let e = estimate.as_ref();
            let _ = writeln!(
                w,
                "{:.2},{:.3},{:.3},{:.3},{},{},{},{},{},{}",
                truth.t_ns as f64 * 1e-9,
                truth.vehicle.x,
                truth.vehicle.y,
                truth.vehicle.yaw.to_degrees(),
                e.map_or(String::new(), |e| format!("{:.3}", e.x)),
                e.map_or(String::new(), |e| format!("{:.3}", e.y)),
                e.map_or(String::new(), |e| format!("{:.3}", e.heading.to_degrees())),
                e.map_or("none".to_string(), |e| format!("{:?}", e.mode)),
                e.map_or(String::new(), |e| format!("{:.3}", e.position_sigma())),
                obs.join(" ")
            );
        }
        let t = truth_pose(truth);
        let fix = eval
            .add(&t, covered(truth), estimate.as_ref())
            .and(estimate);
        track.push(TrackPoint {
            t_ns: t.t_ns,
            x: t.x,
            y: t.y,
            heading: t.heading,
            est_x: fix.map(|e| e.x),
            est_y: fix.map(|e| e.y),
        });
        true
    });
    bar.finish_and_clear();
    if let Some(mut w) = trace {
        w.flush().context("cannot write the trace")?;
    }
    let m = eval.metrics();
    let source = match (a.truth_pixels, a.odometry) {
        (true, false) => "simulator ground-truth pixels with Gaussian noise (decoder bypassed)",
        (true, true) => {
            "simulator ground-truth pixels with Gaussian noise (decoder bypassed) and wheel speed"
        }
        (false, false) => "decoder tracks on rendered frames",
        (false, true) => "decoder tracks on rendered frames and wheel speed",
    };
    println!("street ({lighting_name}, seed {}), {source}:", a.seed);
    print_metrics(&m);
    stats.print();
    let pass = |ok: bool| if ok { "met" } else { "NOT met" };
    println!(
        "  targets: lateral rmse <= {:.2} m {}, longitudinal rmse <= {:.2} m {}, availability >= {:.0} %: \
         over all frames {}, after the first fix {}, with a beacon in view {}",
        TARGETS.lateral_rmse_m,
        pass(m.lateral.rmse <= TARGETS.lateral_rmse_m),
        TARGETS.longitudinal_rmse_m,
        pass(m.longitudinal.rmse <= TARGETS.longitudinal_rmse_m),
        100.0 * TARGETS.availability,
        pass(m.availability >= TARGETS.availability),
        pass(m.availability_after_first_fix >= TARGETS.availability),
        pass(m.availability_covered >= TARGETS.availability),
    );
    if let Some(p) = &a.plot {
        track_plot(p, &track, &format!("street, {lighting_name}: {source}"))?;
        eprintln!("plot written to {}", p.display());
    }
    if let Some(p) = &a.json {
        let report = EvalReport {
            scenario: "street",
            lighting: lighting_name,
            seed: a.seed,
            source,
            metrics: &m,
            targets: TARGETS,
            track: &track,
        };
        super::decode::write_json_atomic(p, &report)?;
        eprintln!("results written to {}", p.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Writes the track-versus-truth plot: the path (truth line, fixes as dots) and the position
/// error along the run.
fn track_plot(path: &Path, track: &[TrackPoint], title: &str) -> Result<()> {
    use plotters::prelude::*;
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("cannot draw {}: {e}", path.display());
    let root = SVGBackend::new(path, (1200, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(600);
    let xs = track.iter().map(|t| t.x);
    let ys = track.iter().map(|t| t.y);
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    if !(x0.is_finite() && y0.is_finite()) {
        bail!("nothing to plot");
    }
    // Equal scales on both axes.
    let span = (x1 - x0).max(y1 - y0).max(1.0) * 1.05;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&left)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        )
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            track.iter().map(|t| (t.x, t.y)),
            BLACK.stroke_width(2),
        ))
        .map_err(|e| err(&e))?
        .label("truth")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    let red = RGBColor(200, 40, 40);
    chart
        .draw_series(
            track
                .iter()
                .step_by(10)
                .filter_map(|t| Some((t.est_x?, t.est_y?)))
                .map(|p| Circle::new(p, 1, red.filled())),
        )
        .map_err(|e| err(&e))?
        .label("estimate (every 10th frame)")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, red.filled()));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;

    let t0 = track.first().map_or(0, |t| t.t_ns);
    // (time, lateral, longitudinal) of each fix.
    let errors: Vec<(f64, f64, f64)> = track
        .iter()
        .filter_map(|t| {
            let (dx, dy) = (t.est_x? - t.x, t.est_y? - t.y);
            let (s, c) = t.heading.sin_cos();
            Some((
                (t.t_ns - t0) as f64 * 1e-9,
                -dx * s + dy * c,
                dx * c + dy * s,
            ))
        })
        .collect();
    let tmax = track
        .last()
        .map_or(1.0, |t| (t.t_ns - t0) as f64 * 1e-9)
        .max(1e-3);
    let emax = errors
        .iter()
        .map(|e| e.1.abs().max(e.2.abs()))
        .fold(0.0, f64::max)
        .max(0.05)
        * 1.1;
    let mut chart = ChartBuilder::on(&right)
        .caption("error of the fixes", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..tmax, -emax..emax)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("error (m)")
        .draw()
        .map_err(|e| err(&e))?;
    let blue = RGBColor(30, 90, 200);
    chart
        .draw_series(
            errors
                .iter()
                .map(|&(t, _, lon)| Circle::new((t, lon), 1, red.filled())),
        )
        .map_err(|e| err(&e))?
        .label("longitudinal")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, red.filled()));
    chart
        .draw_series(
            errors
                .iter()
                .map(|&(t, lat, _)| Circle::new((t, lat), 1, blue.filled())),
        )
        .map_err(|e| err(&e))?
        .label("lateral")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, blue.filled()));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
