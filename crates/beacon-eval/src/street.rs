//! Localization on the simulated street (`irbeacon eval localize`): every frame decoded (or
//! the true beacon pixels with noise), localized, and compared with the true vehicle poses.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use beacon_capture::Frame;
use beacon_core::Id;
use beacon_localize::{
    BeaconMap, Camera, Localizer, LocalizerConfig, Observation, Outcome, PoseEstimate,
};
use beacon_sim::rng::SplitMix;
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::pipeline::{Decoder, DecoderConfig};
use serde::Serialize;

use crate::accuracy::{Evaluator, Metrics};
use crate::error::{Error, Result};
use crate::localization::{
    map_toml, observations_of, scenario_camera, scenario_map, ObservationStats, WheelOdometry,
};
use crate::paper::lighting_name;
use crate::runner::stream;
use crate::truth::TruthFrame;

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
    /// Where the observations come from.
    pub source: Source,
    /// Also feed a simulated wheel-speed sensor ([`WheelOdometry`]).
    pub odometry: bool,
    /// The localizer's tuning.
    pub filter: LocalizerConfig,
    /// Write a per-frame trace here (CSV).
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
    availability: 0.99,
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

/// The outcome of a street run.
#[derive(Debug, Clone)]
pub struct StreetRun {
    /// Day or night.
    pub lighting: Lighting,
    /// Simulator seed.
    pub seed: u64,
    /// What fed the localizer, in words.
    pub source: &'static str,
    /// Accuracy and availability.
    pub metrics: Metrics,
    /// What became of the observations.
    pub observations: ObservationStats,
    /// Per frame: truth and fix.
    pub track: Vec<TrackPoint>,
}

/// The JSON report of `eval localize`.
#[derive(Debug, Serialize)]
pub struct StreetReport<'a> {
    /// Always `street`.
    pub scenario: &'a str,
    /// `day` or `night`.
    pub lighting: &'a str,
    /// Simulator seed.
    pub seed: u64,
    /// What fed the localizer.
    pub source: &'a str,
    /// Accuracy and availability.
    pub metrics: &'a Metrics,
    /// The targets.
    pub targets: Targets,
    /// Per frame: the truth and the estimate (null without a fix).
    pub track: &'a [TrackPoint],
}

impl StreetRun {
    /// The JSON report of this run.
    pub fn report(&self) -> StreetReport<'_> {
        StreetReport {
            scenario: "street",
            lighting: lighting_name(self.lighting),
            seed: self.seed,
            source: self.source,
            metrics: &self.metrics,
            targets: TARGETS,
            track: &self.track,
        }
    }
}

/// The street scenario, cut to `seconds` if given.
pub fn street_scenario(lighting: Lighting, seconds: Option<f64>) -> Result<Scenario> {
    let mut sc = Scenario::street(lighting);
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

fn source_name(source: &Source, odometry: bool) -> &'static str {
    match (source, odometry) {
        (Source::TruthPixels { .. }, false) => {
            "simulator ground-truth pixels with Gaussian noise (decoder bypassed)"
        }
        (Source::TruthPixels { .. }, true) => {
            "simulator ground-truth pixels with Gaussian noise (decoder bypassed) and wheel speed"
        }
        (Source::Decoder(_), false) => "decoder tracks on rendered frames",
        (Source::Decoder(_), true) => "decoder tracks on rendered frames and wheel speed",
    }
}

/// Purpose tag of the true-pixel noise in the project's generator.
const PIXEL_NOISE_TAG: u64 = 0x7069_7865_6c73;

/// The source of the observations while the street runs.
enum Observer {
    Decoder(Box<Decoder>),
    TruthPixels {
        noise_px: f64,
        range_m: f64,
        rng: SplitMix,
    },
}

impl Observer {
    fn observe(&mut self, frame: &Frame<'_>, truth: &TruthFrame, out: &mut Vec<Observation>) {
        match self {
            Observer::Decoder(dec) => {
                dec.process(frame);
                observations_of(dec, out);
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
    }
}

/// The per-frame trace: truth, estimate, and each observation with the true beacon nearest
/// to it and what the filter made of it.
struct Trace {
    path: PathBuf,
    out: BufWriter<File>,
}

impl Trace {
    fn create(path: &Path) -> Result<Trace> {
        let f = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut t = Trace {
            path: path.to_path_buf(),
            out: BufWriter::new(f),
        };
        writeln!(
            t.out,
            "t_s,x,y,heading_deg,est_x,est_y,est_heading_deg,mode,sigma_m,observations"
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
            "{:.2},{:.3},{:.3},{:.3},{},{},{},{},{},{}",
            truth.t_ns as f64 * 1e-9,
            v.x,
            v.y,
            v.yaw.to_degrees(),
            e.map_or(String::new(), |e| format!("{:.3}", e.x)),
            e.map_or(String::new(), |e| format!("{:.3}", e.y)),
            e.map_or(String::new(), |e| format!("{:.3}", e.heading.to_degrees())),
            e.map_or("none".to_string(), |e| format!("{:?}", e.mode)),
            e.map_or(String::new(), |e| format!("{:.3}", e.position_sigma())),
            obs.join(" ")
        )
        .map_err(|e| Error::io(&self.path, e))
    }

    fn finish(mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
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

impl Street {
    /// The street scenario (cut to `opts.seconds`), its map and camera.
    pub fn new(opts: StreetOptions) -> Result<Street> {
        let sc = street_scenario(opts.lighting, opts.seconds)?;
        let map = scenario_map(&sc)?;
        let camera = scenario_camera(&sc)?;
        let sim = Simulator::new(sc, opts.seed)?;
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
        std::fs::write(&m, map_toml(&self.map)).map_err(|e| Error::io(&m, e))?;
        std::fs::write(&c, self.camera.to_toml_string()).map_err(|e| Error::io(&c, e))?;
        Ok((m, c))
    }

    /// Runs the street: simulation, observations, localizer, scores. `done` is called after
    /// each frame (for a progress bar).
    pub fn run(self, done: &dyn Fn()) -> Result<StreetRun> {
        let Street {
            opts,
            sim,
            map,
            camera,
        } = self;
        let opts = &opts;
        let ids: Vec<Id> = map.ids().collect();
        let mut observer = match &opts.source {
            Source::Decoder(cfg) => {
                Observer::Decoder(Box::new(Decoder::new((**cfg).clone(), &ids)?))
            }
            &Source::TruthPixels { noise_px, range_m } => Observer::TruthPixels {
                noise_px,
                range_m,
                rng: SplitMix::new(opts.seed, PIXEL_NOISE_TAG),
            },
        };
        let mut loc = Localizer::new(map, camera, opts.filter)?;
        let mut trace = opts.trace.as_deref().map(Trace::create).transpose()?;
        let mut eval = Evaluator::new();
        let mut observations = Vec::new();
        let mut odometry = opts.odometry.then(|| WheelOdometry::new(opts.seed));
        let mut track = Vec::with_capacity(sim.frame_count());
        let mut stats = ObservationStats::default();
        let mut failure = None;
        stream(&sim, |frame, sim_truth| {
            done();
            let truth = TruthFrame::from_sim(sim_truth);
            observer.observe(frame, &truth, &mut observations);
            if let Some(r) = odometry.as_mut().and_then(|o| o.measure(&truth)) {
                loc.update_speed(r.t_ns, r.speed, r.sigma);
            }
            let estimate = loc.update(truth.t_ns, &observations);
            stats.add(&observations, loc.outcomes(), &truth);
            if let Some(t) = trace.as_mut() {
                if let Err(e) = t.write(&truth, estimate.as_ref(), &observations, loc.outcomes()) {
                    failure = Some(e);
                    return false;
                }
            }
            let t = truth.pose();
            let fix = eval
                .add(&t, truth.any_in_view(), estimate.as_ref())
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
        if let Some(e) = failure {
            return Err(e);
        }
        if let Some(t) = trace {
            t.finish()?;
        }
        Ok(StreetRun {
            lighting: opts.lighting,
            seed: opts.seed,
            source: source_name(&opts.source, opts.odometry),
            metrics: eval.metrics(),
            observations: stats,
            track,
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
            source: Source::TruthPixels {
                noise_px: 0.3,
                range_m: 150.0,
            },
            odometry: true,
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
        assert_eq!((run.metrics.frames, run.metrics.fixes), (50, 50));
        assert!(
            run.metrics.position.rmse < 0.2,
            "{:?}",
            run.metrics.position
        );
        assert_eq!(run.observations.wrong_id + run.observations.spurious, 0);
        assert!(run.source.contains("wheel speed"));
        let text = std::fs::read_to_string(&trace).unwrap();
        assert_eq!(text.lines().count(), 51);
        let report = serde_json::to_value(run.report()).unwrap();
        assert_eq!(report["lighting"], "night");
        assert_eq!(report["track"].as_array().unwrap().len(), 50);
    }

    #[test]
    fn bad_seconds_and_the_setup_files() {
        let e = street_scenario(Lighting::Day, Some(0.0))
            .unwrap_err()
            .to_string();
        assert!(e.contains("seconds 0 is outside (0, inf)"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let sc = street_scenario(Lighting::Day, Some(1.0)).unwrap();
        assert_eq!(sc.duration_s, 1.0);
        let street = Street::new(StreetOptions {
            lighting: Lighting::Day,
            seed: 1,
            seconds: Some(1.0),
            source: Source::TruthPixels {
                noise_px: 0.0,
                range_m: 100.0,
            },
            odometry: false,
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
