//! Localization on the simulated street (`irbeacon eval localize`): every frame decoded (or
//! the true beacon pixels with noise), localized, and compared with the true vehicle poses.
//!
//! The localizer gets what `irbeacon localize` gets from a recording: the camera from the
//! simulator's `sensor_msgs/msg/CameraInfo` with its mounting ([`Camera::from_calibration`]),
//! and the odometry, IMU and GNSS as the ROS 2 messages the simulator writes, CDR-encoded and
//! decoded again in memory and fed by [`RecordedSensors`] in stamp order between frames. It
//! runs once per calibration ([`Calibration`]) on the same observations: the perfect one, and
//! one that is off by realistic amounts.

use beacon_capture::outfile::OutFile;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use beacon_capture::messages::{Imu, NavSatFix, Odometry};
use beacon_capture::ros::{decode_message, encode_message, RosMessage, Timed};
use beacon_capture::{Frame, DEFAULT_FIX_TOPIC, DEFAULT_IMU_TOPIC, DEFAULT_ODOMETRY_TOPIC};
use beacon_core::Id;
use beacon_localize::{
    BeaconMap, Camera, EnuFrame, Geodetic, Intrinsics, Localizer, LocalizerConfig, Mount,
    Observation, Outcome, PoseEstimate,
};
use beacon_sim::rng::SplitMix;
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::pipeline::DecoderConfig;
use host_decoder::session::{DecodeSession, SessionOptions};
use serde::Serialize;

use crate::accuracy::{Evaluator, Metrics, PoseError};
use crate::error::{Error, Result};
use crate::localization::{map_toml, observations_of, scenario_map, ObservationStats};
use crate::paper::lighting_name;
use crate::runner::stream;
use crate::sensors::{RecordedSensors, SensorStats, SensorTopics, SimSensorMessages, TopicChoice};
use crate::truth::TruthFrame;

/// The calibration the localizer is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Calibration {
    /// The simulator's camera and mounting.
    Perfect,
    /// Off by [`StreetOptions::off`] (by default the realistic amounts [`OFF_FOCAL`],
    /// [`OFF_PITCH_DEG`], [`OFF_HEIGHT_M`]).
    Off,
}

/// Relative focal-length error of [`Calibration::Off`] (+1 %).
pub const OFF_FOCAL: f64 = 0.01;
/// Mounting pitch error of [`Calibration::Off`], degrees (the camera believed 0.3 deg further
/// down than it is).
pub const OFF_PITCH_DEG: f64 = 0.3;
/// Mounting height error of [`Calibration::Off`], metres (believed 5 cm higher).
pub const OFF_HEIGHT_M: f64 = 0.05;

/// How far [`Calibration::Off`] is off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CalibrationError {
    /// Relative error of both focal lengths.
    pub focal: f64,
    /// Error of the mounting pitch, degrees (positive: believed further down).
    pub pitch_deg: f64,
    /// Error of the mounting height, metres (positive: believed higher).
    pub height_m: f64,
}

impl Default for CalibrationError {
    /// The realistic amounts of the localization issue: 1 % focal length, 0.3 deg pitch, 5 cm
    /// height.
    fn default() -> Self {
        CalibrationError {
            focal: OFF_FOCAL,
            pitch_deg: OFF_PITCH_DEG,
            height_m: OFF_HEIGHT_M,
        }
    }
}

impl Calibration {
    /// Its name in tables and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Calibration::Perfect => "perfect",
            Calibration::Off => "off",
        }
    }

    /// The camera the localizer is given: the calibration message's camera (mounted as the
    /// simulator mounts it), with this calibration's errors (`off` for [`Calibration::Off`]).
    pub fn camera(self, sim: &Simulator, off: &CalibrationError) -> Result<Camera> {
        let c = sim.calibration();
        let info = SimSensorMessages::camera_info(&c, 0);
        let m = &c.mount;
        let mut mount = Mount::from_values([
            m.forward_m,
            m.left_m,
            m.height_m,
            m.roll_deg,
            m.pitch_deg,
            m.yaw_deg,
        ])?;
        let camera = Camera::from_calibration(
            info.width,
            info.height,
            &info.k,
            &info.distortion_model,
            &info.d,
            mount,
        )?;
        if self == Calibration::Perfect {
            return Ok(camera);
        }
        let i = camera.intrinsics();
        let intrinsics = Intrinsics {
            fx: i.fx * (1.0 + off.focal),
            fy: i.fy * (1.0 + off.focal),
            ..*i
        };
        mount.pitch += off.pitch_deg.to_radians();
        mount.translation.z += off.height_m;
        Ok(Camera::new(
            camera.width(),
            camera.height(),
            intrinsics,
            *camera.distortion(),
            mount,
        )?)
    }
}

/// The sensor messages the simulator writes for the whole run, CDR-encoded and decoded
/// again as a reader of the capture gets them.
#[derive(Debug, Default)]
struct RecordedMessages {
    odometry: Vec<Timed<Odometry>>,
    imu: Vec<Timed<Imu>>,
    fixes: Vec<Timed<NavSatFix>>,
}

fn through_cdr<M: RosMessage>(t_ns: u64, msg: &M, bytes: &mut Vec<u8>) -> Result<Timed<M>> {
    let codec = |e: beacon_capture::ros::CdrError| Error::SensorMessage(e.to_string());
    encode_message(msg, bytes).map_err(codec)?;
    Ok(Timed {
        t_ns,
        log_time_ns: t_ns,
        msg: decode_message(bytes).map_err(codec)?,
    })
}

impl RecordedMessages {
    fn of(sim: &Simulator, topics: &SensorTopics) -> Result<RecordedMessages> {
        let mut out = RecordedMessages::default();
        let mut conv = SimSensorMessages::new();
        let mut bytes = Vec::new();
        for i in 0..sim.frame_count() {
            let s = sim.sensors(i);
            for o in &s.odometry {
                let m = conv.odometry(o);
                if topics.odometry != TopicChoice::Off {
                    out.odometry.push(through_cdr(o.t_ns, &m, &mut bytes)?);
                }
            }
            if topics.imu != TopicChoice::Off {
                for x in &s.imu {
                    let m = SimSensorMessages::imu(x);
                    out.imu.push(through_cdr(x.t_ns, &m, &mut bytes)?);
                }
            }
            if topics.fix != TopicChoice::Off {
                for x in &s.gnss {
                    let m = SimSensorMessages::fix(x);
                    out.fixes.push(through_cdr(x.t_ns, &m, &mut bytes)?);
                }
            }
        }
        Ok(out)
    }
}

/// Where the localizer's observations come from.
#[derive(Debug, Clone)]
pub enum Source {
    /// The decoder on the rendered frames.
    Decoder(Box<DecoderConfig>),
    /// Every in-view beacon at its true pixel plus Gaussian noise, correctly identified: an
    /// upper bound on what the decoder can give.
    TruthPixels {
        /// Standard deviation of the pixel noise.
        noise_px: f64,
        /// Farthest beacon observed, metres (the decoder's reach).
        range_m: f64,
    },
}

/// A street run.
#[derive(Debug, Clone)]
pub struct StreetOptions {
    /// Day or night.
    pub lighting: Lighting,
    /// Simulator seed (also of the pixel and odometry noise).
    pub seed: u64,
    /// Only the first this many seconds of the street.
    pub seconds: Option<f64>,
    /// The hard street ([`Scenario::street_hard`]: occluding vehicles, rolling shutter, lens
    /// distortion, defect pixels, clock errors, unlisted and unconfigured beacons).
    pub hard: bool,
    /// Where the observations come from.
    pub source: Source,
    /// Which of the simulator's sensor streams the localizer gets (`Auto`: the stream is used,
    /// `Off`: left out).
    pub sensors: SensorTopics,
    /// The calibrations to run, each a row of the results.
    pub calibrations: Vec<Calibration>,
    /// How far [`Calibration::Off`] is off.
    pub off: CalibrationError,
    /// Give the localizer the simulated camera's rolling-shutter line time (what a user
    /// reads off the sensor's data sheet), replacing `filter.line_time_s`.
    pub camera_line_time: bool,
    /// The localizer's tuning.
    pub filter: LocalizerConfig,
    /// Write a per-frame trace of the last calibration here (CSV).
    pub trace: Option<PathBuf>,
}

/// The accuracy targets of the localization issue.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Targets {
    /// Largest lateral RMSE, metres.
    pub lateral_rmse_m: f64,
    /// Largest longitudinal RMSE, metres.
    pub longitudinal_rmse_m: f64,
    /// Smallest share of frames with a fix.
    pub availability: f64,
}

/// The targets `eval localize` checks.
pub const TARGETS: Targets = Targets {
    lateral_rmse_m: 0.10,
    longitudinal_rmse_m: 0.30,
    availability: 0.995,
};

/// One frame of an evaluated run.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct TrackPoint {
    /// Frame time.
    pub t_ns: u64,
    /// True position x, metres.
    pub x: f64,
    /// True position y, metres.
    pub y: f64,
    /// True heading, radians.
    pub heading: f64,
    /// Estimated x of a fix.
    pub est_x: Option<f64>,
    /// Estimated y of a fix.
    pub est_y: Option<f64>,
}

/// The outcome of a street run with one calibration.
#[derive(Debug, Clone)]
pub struct CalibrationRun {
    /// The calibration the localizer was given.
    pub calibration: Calibration,
    /// Accuracy and availability.
    pub metrics: Metrics,
    /// What became of the observations.
    pub observations: ObservationStats,
    /// What became of the sensor messages.
    pub sensors: SensorStats,
    /// Per frame: truth and fix.
    pub track: Vec<TrackPoint>,
}

/// The outcome of a street run.
#[derive(Debug, Clone)]
pub struct StreetRun {
    /// `street` or `street-hard`.
    pub scenario: &'static str,
    /// Day or night.
    pub lighting: Lighting,
    /// Simulator seed.
    pub seed: u64,
    /// What fed the localizer, in words.
    pub source: &'static str,
    /// One per calibration, in the order asked.
    pub runs: Vec<CalibrationRun>,
}

/// One calibration's results in the JSON report.
#[derive(Debug, Serialize)]
pub struct CalibrationReport<'a> {
    /// `perfect` or `off`.
    pub calibration: Calibration,
    /// Accuracy, availability, NEES.
    pub metrics: &'a Metrics,
    /// Observations used, rejected, with wrong identifiers.
    pub observations: &'a ObservationStats,
    /// Sensor messages read and applied.
    pub sensors: &'a SensorStats,
}

/// The JSON report of `eval localize`.
#[derive(Debug, Serialize)]
pub struct StreetReport<'a> {
    /// `street` or `street-hard`.
    pub scenario: &'a str,
    /// `day` or `night`.
    pub lighting: &'a str,
    /// Simulator seed.
    pub seed: u64,
    /// What fed the localizer.
    pub source: &'a str,
    /// Accuracy and availability of the first calibration run.
    pub metrics: &'a Metrics,
    /// The targets.
    pub targets: Targets,
    /// Every calibration run.
    pub calibrations: Vec<CalibrationReport<'a>>,
    /// Per frame of the first calibration run: the truth and the estimate (null without a
    /// fix).
    pub track: &'a [TrackPoint],
}

impl StreetRun {
    /// The JSON report of this run.
    pub fn report(&self) -> StreetReport<'_> {
        let first = &self.runs[0];
        StreetReport {
            scenario: self.scenario,
            lighting: lighting_name(self.lighting),
            seed: self.seed,
            source: self.source,
            metrics: &first.metrics,
            targets: TARGETS,
            calibrations: self
                .runs
                .iter()
                .map(|r| CalibrationReport {
                    calibration: r.calibration,
                    metrics: &r.metrics,
                    observations: &r.observations,
                    sensors: &r.sensors,
                })
                .collect(),
            track: &first.track,
        }
    }
}

/// The street scenario, cut to `seconds` if given.
pub fn street_scenario(lighting: Lighting, seconds: Option<f64>, hard: bool) -> Result<Scenario> {
    let mut sc = if hard {
        Scenario::street_hard(lighting)
    } else {
        Scenario::street(lighting)
    };
    if let Some(s) = seconds {
        if s.is_nan() || s <= 0.0 {
            return Err(Error::OutOfRange {
                name: "seconds",
                value: s,
                range: "(0, inf)",
            });
        }
        sc.duration_s = sc.duration_s.min(s);
    }
    Ok(sc)
}

fn source_name(source: &Source) -> &'static str {
    match source {
        Source::TruthPixels { .. } => {
            "simulator ground-truth pixels with Gaussian noise (decoder bypassed)"
        }
        Source::Decoder(_) => "decoder tracks on rendered frames",
    }
}

/// Purpose tag of the true-pixel noise in the project's generator.
const PIXEL_NOISE_TAG: u64 = 0x7069_7865_6c73;

/// The source of the observations while the street runs.
enum Observer {
    Decoder(Box<DecodeSession>),
    TruthPixels {
        noise_px: f64,
        range_m: f64,
        rng: SplitMix,
    },
}

impl Observer {
    fn observe(
        &mut self,
        frame: &Frame<'_>,
        truth: &TruthFrame,
        out: &mut Vec<Observation>,
    ) -> Result<()> {
        match self {
            Observer::Decoder(session) => {
                session.feed(Ok(*frame), &mut ())?;
                observations_of(session.decoder(), out);
            }
            Observer::TruthPixels {
                noise_px,
                range_m,
                rng,
            } => {
                out.clear();
                for b in truth
                    .beacons
                    .iter()
                    .filter(|b| b.in_view && b.distance_m <= *range_m)
                {
                    let (Some(px), Ok(id)) = (b.pixel, Id::parse(&b.id)) else {
                        continue;
                    };
                    let pixel = [
                        px[0] + *noise_px * rng.normal(),
                        px[1] + *noise_px * rng.normal(),
                    ];
                    out.push(Observation::new(id, pixel));
                }
            }
        }
        Ok(())
    }
}

/// The per-frame trace: truth, estimate, and each observation with the true beacon nearest
/// to it and what the filter made of it.
struct Trace {
    path: PathBuf,
    out: BufWriter<OutFile>,
}

impl Trace {
    fn create(path: &Path) -> Result<Trace> {
        let f = OutFile::create(path)?;
        let mut t = Trace {
            path: path.to_path_buf(),
            out: BufWriter::new(f),
        };
        writeln!(
            t.out,
            "t_s,x,y,heading_deg,est_x,est_y,est_heading_deg,mode,sigma_m,nees,observations"
        )
        .map_err(|e| Error::io(path, e))?;
        Ok(t)
    }

    fn write(
        &mut self,
        truth: &TruthFrame,
        estimate: Option<&PoseEstimate>,
        observations: &[Observation],
        outcomes: &[Outcome],
    ) -> Result<()> {
        let obs: Vec<String> = observations
            .iter()
            .zip(outcomes)
            .map(|(o, out)| {
                let (tid, d) = truth
                    .nearest_beacon(o.pixel, f64::INFINITY)
                    .map_or(("-", f64::NAN), |(k, d)| (truth.beacons[k].id.as_str(), d));
                format!(
                    "{}@{:.1}/{:.1}~{tid}({d:.1}px):{out:?}",
                    o.id, o.pixel[0], o.pixel[1]
                )
            })
            .collect();
        let e = estimate;
        let v = &truth.vehicle;
        writeln!(
            self.out,
            "{:.2},{:.3},{:.3},{:.3},{},{},{},{},{},{},{}",
            truth.t_ns as f64 * 1e-9,
            v.x,
            v.y,
            v.yaw.to_degrees(),
            e.map_or(String::new(), |e| format!("{:.3}", e.x)),
            e.map_or(String::new(), |e| format!("{:.3}", e.y)),
            e.map_or(String::new(), |e| format!("{:.3}", e.heading.to_degrees())),
            e.map_or("none".to_string(), |e| format!("{:?}", e.mode)),
            e.map_or(String::new(), |e| format!("{:.3}", e.position_sigma())),
            e.and_then(|e| PoseError::of(e, &truth.pose()).nees)
                .map_or(String::new(), |n| format!("{n:.3}")),
            obs.join(" ")
        )
        .map_err(|e| Error::io(&self.path, e))
    }

    fn finish(self) -> Result<()> {
        let file = self
            .out
            .into_inner()
            .map_err(|e| Error::io(&self.path, e.into_error()))?;
        Ok(file.commit()?)
    }
}

/// The street, set up and ready to run.
#[derive(Debug)]
pub struct Street {
    opts: StreetOptions,
    sim: Simulator,
    map: BeaconMap,
    camera: Camera,
}

/// One localizer of a run, with what it is given and what it made of it.
struct Lane {
    calibration: Calibration,
    loc: Localizer,
    sensors: RecordedSensors,
    eval: Evaluator,
    stats: ObservationStats,
    track: Vec<TrackPoint>,
}

impl Street {
    /// The street scenario (cut to `opts.seconds`), its map and camera.
    pub fn new(opts: StreetOptions) -> Result<Street> {
        let sc = street_scenario(opts.lighting, opts.seconds, opts.hard)?;
        let mut opts = opts;
        if opts.camera_line_time {
            opts.filter.line_time_s = sc.camera.line_time_us * 1e-6;
        }
        let g = &sc.sensors.gnss;
        let geo = EnuFrame::new(Geodetic {
            lat_deg: g.origin_lat_deg,
            lon_deg: g.origin_lon_deg,
            height_m: g.origin_alt_m,
        });
        let local = scenario_map(&sc)?;
        let map = BeaconMap::new(local.beacons().to_vec(), Some(geo), &Default::default())?;
        let sim = Simulator::new(sc, opts.seed)?;
        let camera = Calibration::Perfect.camera(&sim, &opts.off)?;
        Ok(Street {
            opts,
            sim,
            map,
            camera,
        })
    }

    /// Frames of the run.
    pub fn frame_count(&self) -> usize {
        self.sim.frame_count()
    }

    /// Writes the street's beacon map (`street_map.toml`) and camera file
    /// (`street_camera.toml`) into `dir`, for `irbeacon localize`; returns both paths.
    pub fn write_setup(&self, dir: &Path) -> Result<(PathBuf, PathBuf)> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let (m, c) = (dir.join("street_map.toml"), dir.join("street_camera.toml"));
        for (path, text) in [
            (&m, map_toml(&self.map)),
            (&c, self.camera.to_toml_string()),
        ] {
            let mut f = OutFile::create(path)?;
            f.write_all(text.as_bytes())
                .map_err(|e| Error::io(path, e))?;
            f.commit()?;
        }
        Ok((m, c))
    }

    /// Runs the street: simulation, observations, one localizer per calibration, scores.
    /// `done` is called after each frame (for a progress bar).
    pub fn run(self, done: &dyn Fn()) -> Result<StreetRun> {
        let Street { opts, sim, map, .. } = self;
        let opts = &opts;
        let ids: Vec<Id> = map.ids().collect();
        let mut observer = match &opts.source {
            Source::Decoder(cfg) => Observer::Decoder(Box::new(DecodeSession::new(
                "street",
                (**cfg).clone(),
                &ids,
                SessionOptions::default(),
            )?)),
            &Source::TruthPixels { noise_px, range_m } => Observer::TruthPixels {
                noise_px,
                range_m,
                rng: SplitMix::new(opts.seed, PIXEL_NOISE_TAG),
            },
        };
        let messages = RecordedMessages::of(&sim, &opts.sensors)?;
        let geo = map.frame().copied();
        // The simulator writes each stream on its usual topic.
        let topic =
            |c: &TopicChoice, usual: &'static str| (*c != TopicChoice::Off).then_some(usual);
        let calibrations = if opts.calibrations.is_empty() {
            vec![Calibration::Perfect]
        } else {
            opts.calibrations.clone()
        };
        let mut lanes = calibrations
            .iter()
            .map(|&calibration| {
                Ok(Lane {
                    calibration,
                    loc: Localizer::new(
                        map.clone(),
                        calibration.camera(&sim, &opts.off)?,
                        opts.filter,
                    )?,
                    sensors: RecordedSensors::from_messages(
                        &messages.odometry,
                        &messages.imu,
                        &messages.fixes,
                        geo.as_ref(),
                    )
                    .with_topics(
                        topic(&opts.sensors.odometry, DEFAULT_ODOMETRY_TOPIC),
                        topic(&opts.sensors.imu, DEFAULT_IMU_TOPIC),
                        topic(&opts.sensors.fix, DEFAULT_FIX_TOPIC),
                    ),
                    eval: Evaluator::new(),
                    stats: ObservationStats::default(),
                    track: Vec::with_capacity(sim.frame_count()),
                })
            })
            .collect::<Result<Vec<Lane>>>()?;
        drop(messages);
        let mut trace = opts.trace.as_deref().map(Trace::create).transpose()?;
        let mut observations = Vec::new();
        let mut failure = None;
        let traced = lanes.len().saturating_sub(1);
        stream(&sim, |frame, sim_truth| {
            done();
            let truth = TruthFrame::from_sim(sim_truth);
            if let Err(e) = observer.observe(frame, &truth, &mut observations) {
                failure = Some(e);
                return false;
            }
            for (k, lane) in lanes.iter_mut().enumerate() {
                lane.sensors.feed_until(&mut lane.loc, truth.t_ns);
                let estimate = lane.loc.update(truth.t_ns, &observations);
                lane.stats.add(&observations, lane.loc.outcomes(), &truth);
                if k == traced {
                    if let Some(t) = trace.as_mut() {
                        if let Err(e) = t.write(
                            &truth,
                            estimate.as_ref(),
                            &observations,
                            lane.loc.outcomes(),
                        ) {
                            failure = Some(e);
                            return false;
                        }
                    }
                }
                let t = truth.pose();
                let fix = lane
                    .eval
                    .add(&t, truth.any_in_view(), estimate.as_ref())
                    .and(estimate);
                lane.track.push(TrackPoint {
                    t_ns: t.t_ns,
                    x: t.x,
                    y: t.y,
                    heading: t.heading,
                    est_x: fix.map(|e| e.x),
                    est_y: fix.map(|e| e.y),
                });
            }
            true
        });
        if let Some(e) = failure {
            return Err(e);
        }
        if let Some(t) = trace {
            t.finish()?;
        }
        Ok(StreetRun {
            scenario: if opts.hard { "street-hard" } else { "street" },
            lighting: opts.lighting,
            seed: opts.seed,
            source: source_name(&opts.source),
            runs: lanes
                .into_iter()
                .map(|l| CalibrationRun {
                    calibration: l.calibration,
                    metrics: l.eval.metrics(),
                    observations: l.stats,
                    sensors: l.sensors.stats().clone(),
                    track: l.track,
                })
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_second_of_true_pixels_gives_a_fix_in_every_frame() {
        let dir = tempfile::tempdir().unwrap();
        let trace = dir.path().join("trace.csv");
        let opts = StreetOptions {
            lighting: Lighting::Night,
            seed: 2,
            seconds: Some(0.5),
            hard: false,
            source: Source::TruthPixels {
                noise_px: 0.3,
                range_m: 150.0,
            },
            sensors: SensorTopics::default(),
            calibrations: vec![Calibration::Perfect, Calibration::Off],
            off: CalibrationError::default(),
            camera_line_time: true,
            filter: LocalizerConfig::default(),
            trace: Some(trace.clone()),
        };
        let frames = std::sync::atomic::AtomicUsize::new(0);
        let street = Street::new(opts.clone()).unwrap();
        assert_eq!(street.frame_count(), 50);
        let run = street
            .run(&|| {
                frames.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
            .unwrap();
        assert_eq!(frames.into_inner(), 50);
        assert_eq!(run.runs.len(), 2);
        for r in &run.runs {
            let m = &r.metrics;
            assert_eq!((m.frames, m.fixes), (50, 50), "{:?}", r.calibration);
            // The first fix joins a resection of beacons up to 150 m away (a sigma of 1.3 m
            // with the perfect calibration) and the GNSS start (about 1 m), so the error of
            // these first half second is that of the two together, a sigma of 0.5 to 0.8 m
            // (measured 0.59 m); the off calibration's pitch and height errors bias the range
            // to the beacons on top.
            let limit = match r.calibration {
                Calibration::Perfect => 1.0,
                Calibration::Off => 1.5,
            };
            assert!(
                m.position.rmse < limit,
                "{:?} {:?}",
                r.calibration,
                m.position
            );
            assert!(
                m.mean_nees < 4.0,
                "{:?} NEES {}",
                r.calibration,
                m.mean_nees
            );
            assert_eq!(r.observations.wrong_id + r.observations.spurious, 0);
            // 0.5 s of odometry (25), IMU (100, not used: the odometry has a yaw rate) and
            // GNSS (3), read as the messages the simulator writes; a fix from the first frame.
            let s = &r.sensors;
            assert_eq!(
                (s.odometry_messages, s.imu_messages, s.fix_messages),
                (25, 100, 3)
            );
            assert_eq!(s.yaw_rate_source, Some("odometry"));
            assert!(s.speed_used >= 20 && s.yaw_rate_used >= 20, "{s:?}");
            assert!(s.fixes_used >= 2, "{s:?}");
        }
        // The off calibration costs accuracy.
        let (perfect, off) = (&run.runs[0].metrics, &run.runs[1].metrics);
        assert!(
            off.position.rmse > perfect.position.rmse,
            "{perfect:?} {off:?}"
        );
        let text = std::fs::read_to_string(&trace).unwrap();
        assert_eq!(text.lines().count(), 51);
        // The off calibration's run, with each fix's NEES.
        let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
        let col = header.iter().position(|c| *c == "nees").unwrap();
        let nees: Vec<f64> = text
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').nth(col)?.parse().ok())
            .collect();
        assert!(
            !nees.is_empty() && nees.iter().all(|n| *n >= 0.0),
            "{nees:?}"
        );
        let report = serde_json::to_value(run.report()).unwrap();
        assert_eq!(report["lighting"], "night");
        assert_eq!(report["calibrations"][1]["calibration"], "off");
        assert_eq!(report["track"].as_array().unwrap().len(), 50);
    }

    #[test]
    fn bad_seconds_and_the_setup_files() {
        let e = street_scenario(Lighting::Day, Some(0.0), false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("seconds 0 is outside (0, inf)"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let sc = street_scenario(Lighting::Day, Some(1.0), false).unwrap();
        assert_eq!(sc.duration_s, 1.0);
        let street = Street::new(StreetOptions {
            lighting: Lighting::Day,
            seed: 1,
            seconds: Some(1.0),
            hard: false,
            source: Source::TruthPixels {
                noise_px: 0.0,
                range_m: 100.0,
            },
            sensors: SensorTopics::default(),
            calibrations: Vec::new(),
            off: CalibrationError::default(),
            camera_line_time: true,
            filter: LocalizerConfig::default(),
            trace: None,
        })
        .unwrap();
        let (m, c) = street.write_setup(&dir.path().join("setup")).unwrap();
        let map = BeaconMap::load(&m, &Default::default()).unwrap();
        assert_eq!(map.beacons().len(), sc.beacons.len());
        Camera::load(&c).unwrap();
    }
}
