//! The paper's experiments in the simulator: standstill (Table I), drive (Table II), range
//! curves and the ablation of the robust decoder's switches, as plain result rows.
//!
//! Each experiment simulates every job once and decodes it with every configuration of its
//! [`Setup`] at the same time ([`crate::runner::evaluate_jobs`]).

use beacon_sim::{Lighting, Scenario};
use host_decoder::pipeline::{DecoderConfig, Switches};
use serde::Serialize;

use crate::error::{Error, Result};
use crate::metrics::CaptureEval;
use crate::paper::lighting_name;
use crate::runner::evaluate_jobs;

/// Which decoder pipelines an experiment runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Modes {
    /// The paper's pipeline.
    Paper,
    /// The robust pipeline.
    Robust,
    /// Both, paper first.
    Both,
}

impl Modes {
    /// The named configurations.
    pub fn configs(self) -> Vec<(String, DecoderConfig)> {
        let paper = || ("paper".to_string(), DecoderConfig::paper());
        let robust = || ("robust".to_string(), DecoderConfig::robust());
        match self {
            Modes::Paper => vec![paper()],
            Modes::Robust => vec![robust()],
            Modes::Both => vec![paper(), robust()],
        }
    }
}

impl std::str::FromStr for Modes {
    type Err = String;

    fn from_str(s: &str) -> Result<Modes, String> {
        match s {
            "paper" => Ok(Modes::Paper),
            "robust" => Ok(Modes::Robust),
            "both" => Ok(Modes::Both),
            _ => Err(format!("mode '{s}' is not paper, robust or both")),
        }
    }
}

/// What every experiment shares: lighting, seed, clock override and decoder configurations.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Day or night.
    pub lighting: Lighting,
    /// Simulator seed (drive run `r` uses `seed + r`).
    pub seed: u64,
    /// Every beacon's clock error, parts per million (the scenario's own when `None`).
    pub clock_ppm: Option<f64>,
    /// The decoder configurations, each with its name.
    pub configs: Vec<(String, DecoderConfig)>,
}

impl Setup {
    /// A setup for `lighting` and `seed` with the configurations of `modes`.
    pub fn new(lighting: Lighting, seed: u64, modes: Modes) -> Setup {
        Setup {
            lighting,
            seed,
            clock_ppm: None,
            configs: modes.configs(),
        }
    }

    /// `s` with the setup's overrides applied.
    pub fn apply(&self, mut s: Scenario) -> Scenario {
        if let Some(ppm) = self.clock_ppm {
            for b in &mut s.beacons {
                b.clock_ppm = ppm;
            }
        }
        s
    }

    fn decoder_configs(&self) -> Vec<DecoderConfig> {
        self.configs.iter().map(|c| c.1.clone()).collect()
    }

    fn evaluate<J: Sync>(
        &self,
        jobs: &[J],
        scenario: impl Fn(&J) -> Result<(Scenario, u64)> + Sync,
        done: &(dyn Fn() + Sync),
    ) -> Result<Vec<Vec<CaptureEval>>> {
        evaluate_jobs(
            jobs,
            &self.decoder_configs(),
            &crate::paper::ids(),
            scenario,
            done,
        )
    }
}

/// One standstill distance decoded in one mode.
#[derive(Debug, Clone, Serialize)]
pub struct StandstillRow {
    /// Distance of the beacon, metres.
    pub distance_m: f64,
    /// Configuration name.
    pub mode: String,
    /// The scores.
    pub eval: CaptureEval,
}

/// The paper's Table I: the beacon at each distance for `seconds`, in every configuration.
pub fn standstill(
    distances: &[f64],
    seconds: f64,
    setup: &Setup,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<StandstillRow>> {
    let evals = setup.evaluate(
        distances,
        |&d| {
            if !(d > 1.0 && d < 2000.0) {
                return Err(Error::OutOfRange {
                    name: "distance (m)",
                    value: d,
                    range: "(1, 2000)",
                });
            }
            Ok((
                setup.apply(Scenario::standstill(d, seconds, setup.lighting)),
                setup.seed,
            ))
        },
        done,
    )?;
    Ok(distances
        .iter()
        .zip(evals)
        .flat_map(|(&d, evs)| {
            evs.into_iter()
                .zip(&setup.configs)
                .map(move |(eval, m)| StandstillRow {
                    distance_m: d,
                    mode: m.0.clone(),
                    eval,
                })
        })
        .collect())
}

/// One drive run decoded in one mode.
#[derive(Debug, Clone, Serialize)]
pub struct DriveRow {
    /// Run number (seed offset).
    pub run: u64,
    /// `day` or `night`.
    pub lighting: String,
    /// Configuration name.
    pub mode: String,
    /// The scores.
    pub eval: CaptureEval,
}

/// The paper's Table II: `runs` drives (seeds `seed`, `seed + 1`, ...) under each lighting.
pub fn drive(
    runs: u64,
    lights: &[Lighting],
    setup: &Setup,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<DriveRow>> {
    let jobs: Vec<(u64, Lighting)> = lights
        .iter()
        .flat_map(|&l| (0..runs).map(move |r| (r, l)))
        .collect();
    let evals = setup.evaluate(
        &jobs,
        |&(run, l)| Ok((setup.apply(Scenario::drive(l)), setup.seed + run)),
        done,
    )?;
    Ok(jobs
        .iter()
        .zip(evals)
        .flat_map(|(&(run, l), evs)| {
            evs.into_iter()
                .zip(&setup.configs)
                .map(move |(eval, m)| DriveRow {
                    run,
                    lighting: lighting_name(l).into(),
                    mode: m.0.clone(),
                    eval,
                })
        })
        .collect())
}

/// One beacon averaged over the drive runs of one lighting and mode.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct BeaconAverage {
    /// Runs in which it was recognised.
    pub recognised_runs: usize,
    /// Runs.
    pub runs: usize,
    /// Mean distance of the first recognition over the runs that recognised it (NaN if none).
    pub first_m: f64,
    /// Mean time of the first recognition, seconds (NaN if none).
    pub first_s: f64,
    /// Bits over all runs.
    pub bits: usize,
    /// Error bits over all runs.
    pub error_bits: usize,
}

impl BeaconAverage {
    /// Share of the bits that are correct, percent (NaN without bits).
    pub fn correct_pct(&self) -> f64 {
        if self.bits > 0 {
            100.0 * (self.bits - self.error_bits.min(self.bits)) as f64 / self.bits as f64
        } else {
            f64::NAN
        }
    }
}

/// The drive runs of one lighting and mode, averaged.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DriveAverage {
    /// `day` or `night`.
    pub lighting: String,
    /// Configuration name.
    pub mode: String,
    /// Per beacon, in ground-truth order.
    pub beacons: Vec<BeaconAverage>,
    /// Wrong identifications over all runs.
    pub wrong: usize,
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Averages of drive rows per (lighting, mode), sorted by lighting then mode.
pub fn drive_averages(rows: &[DriveRow]) -> Vec<DriveAverage> {
    let mut keys: Vec<(String, String)> = rows
        .iter()
        .map(|r| (r.lighting.clone(), r.mode.clone()))
        .collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .map(|(lighting, mode)| {
            let sel: Vec<&DriveRow> = rows
                .iter()
                .filter(|r| r.lighting == lighting && r.mode == mode)
                .collect();
            let nb = sel[0].eval.beacons.len();
            let beacons = (0..nb)
                .map(|k| {
                    let firsts: Vec<f64> = sel
                        .iter()
                        .filter_map(|r| r.eval.beacons[k].first.map(|f| f.distance_m))
                        .collect();
                    let first_t: Vec<f64> = sel
                        .iter()
                        .filter_map(|r| r.eval.beacons[k].first.map(|f| f.t_s))
                        .collect();
                    BeaconAverage {
                        recognised_runs: firsts.len(),
                        runs: sel.len(),
                        first_m: mean(&firsts),
                        first_s: mean(&first_t),
                        bits: sel.iter().map(|r| r.eval.beacons[k].bits).sum(),
                        error_bits: sel.iter().map(|r| r.eval.beacons[k].error_bits).sum(),
                    }
                })
                .collect();
            DriveAverage {
                wrong: sel.iter().map(|r| r.eval.wrong_identifications).sum(),
                lighting,
                mode,
                beacons,
            }
        })
        .collect()
}

/// One point of the range curves.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RangeRow {
    /// Distance, metres.
    pub distance_m: f64,
    /// Configuration name.
    pub mode: String,
    /// Error bits per bit (NaN without bits).
    pub ber: f64,
    /// Detections per frame in view.
    pub detection_rate: f64,
    /// Time of the first identification, seconds.
    pub first_id_s: Option<f64>,
    /// Wrong identifications.
    pub wrong: usize,
}

/// The distances `from, from + step, ...` up to `to`.
pub fn distances(from: f64, to: f64, step: f64) -> Result<Vec<f64>> {
    if step.is_nan() || step <= 0.0 || to < from || from <= 1.0 {
        return Err(Error::OutOfRange {
            name: "range (from, to, step)",
            value: from,
            range: "1 < from <= to with step > 0",
        });
    }
    let mut out = Vec::new();
    let mut d = from;
    while d <= to + 1e-9 {
        out.push(d);
        d += step;
    }
    Ok(out)
}

/// Bit error rate, detection rate and time to identification at each distance.
pub fn range(
    distances: &[f64],
    seconds: f64,
    setup: &Setup,
    done: &(dyn Fn() + Sync),
) -> Result<Vec<RangeRow>> {
    Ok(standstill(distances, seconds, setup, done)?
        .into_iter()
        .map(|r| {
            let b = &r.eval.beacons[0];
            RangeRow {
                distance_m: r.distance_m,
                ber: b.bit_error_rate(),
                detection_rate: b.detection_rate(),
                first_id_s: b.first.map(|f| f.t_s),
                wrong: r.eval.wrong_identifications,
                mode: r.mode,
            }
        })
        .collect())
}

/// The ablation: every variant's scores on every job.
#[derive(Debug, Clone, Serialize)]
pub struct Ablation {
    /// Variant names: `paper`, `+switch` for each switch alone, `robust (all)`.
    pub variants: Vec<String>,
    /// Job names: `D m` for each standstill distance, `drive R` for each drive run.
    pub jobs: Vec<String>,
    /// `results[job][variant]`.
    pub results: Vec<Vec<CaptureEval>>,
}

/// The paper's pipeline, each improvement alone on top of it, and all of them, at each
/// standstill distance and in `runs` drives (the setup's configurations are not used).
pub fn ablation(
    distances: &[f64],
    seconds: f64,
    runs: u64,
    setup: &Setup,
    done: &(dyn Fn() + Sync),
) -> Result<Ablation> {
    let mut variants: Vec<(String, DecoderConfig)> = vec![("paper".into(), DecoderConfig::paper())];
    for name in Switches::NAMES {
        variants.push((
            format!("+{name}"),
            DecoderConfig::with_switches(Switches::only(name)?),
        ));
    }
    variants.push(("robust (all)".into(), DecoderConfig::robust()));
    let mut jobs: Vec<(String, Scenario, u64)> = distances
        .iter()
        .map(|&d| {
            (
                format!("{d:.0} m"),
                setup.apply(Scenario::standstill(d, seconds, setup.lighting)),
                setup.seed,
            )
        })
        .collect();
    for r in 0..runs {
        jobs.push((
            format!("drive {r}"),
            setup.apply(Scenario::drive(setup.lighting)),
            setup.seed + r,
        ));
    }
    let with_variants = Setup {
        configs: variants.clone(),
        ..setup.clone()
    };
    let results = with_variants.evaluate(&jobs, |(_, sc, seed)| Ok((sc.clone(), *seed)), done)?;
    Ok(Ablation {
        variants: variants.into_iter().map(|v| v.0).collect(),
        jobs: jobs.into_iter().map(|j| j.0).collect(),
        results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{BeaconEval, RecognitionPoint};

    #[test]
    fn modes_parse_and_name_their_configurations() {
        let both: Modes = "both".parse().unwrap();
        let names: Vec<String> = both.configs().into_iter().map(|c| c.0).collect();
        assert_eq!(names, ["paper", "robust"]);
        assert_eq!("robust".parse::<Modes>().unwrap().configs().len(), 1);
        assert!("fast".parse::<Modes>().unwrap_err().contains("fast"));
    }

    #[test]
    fn distances_step_to_the_end_inclusive() {
        assert_eq!(distances(40.0, 60.0, 10.0).unwrap(), [40.0, 50.0, 60.0]);
        assert_eq!(distances(50.0, 50.0, 1.0).unwrap(), [50.0]);
        for (f, t, s) in [(100.0, 50.0, 10.0), (0.5, 10.0, 1.0), (10.0, 20.0, 0.0)] {
            assert!(distances(f, t, s).is_err(), "{f} {t} {s}");
        }
        assert!(distances(10.0, 20.0, f64::NAN).is_err());
    }

    #[test]
    fn a_clock_override_reaches_every_beacon() {
        let mut s = Setup::new(Lighting::Day, 1, Modes::Paper);
        s.clock_ppm = Some(-250.0);
        let sc = s.apply(Scenario::drive(Lighting::Day));
        assert!(sc.beacons.iter().all(|b| b.clock_ppm == -250.0));
    }

    fn row(run: u64, lighting: &str, first: Option<f64>, bits: usize, errors: usize) -> DriveRow {
        DriveRow {
            run,
            lighting: lighting.into(),
            mode: "robust".into(),
            eval: CaptureEval {
                beacons: vec![BeaconEval {
                    first: first.map(|d| RecognitionPoint {
                        t_s: d / 100.0,
                        vehicle_x: 0.0,
                        distance_m: d,
                    }),
                    bits,
                    error_bits: errors,
                    ..Default::default()
                }],
                wrong_identifications: run as usize,
                ..Default::default()
            },
        }
    }

    #[test]
    fn drive_averages_group_by_lighting_and_mode() {
        let rows = [
            row(0, "night", Some(140.0), 100, 0),
            row(0, "day", Some(150.0), 100, 2),
            row(1, "day", Some(130.0), 100, 0),
            row(2, "day", None, 50, 0),
        ];
        let avg = drive_averages(&rows);
        assert_eq!(avg.len(), 2);
        let day = &avg[0];
        assert_eq!((day.lighting.as_str(), day.wrong), ("day", 3));
        let b = &day.beacons[0];
        assert_eq!(
            (b.recognised_runs, b.runs, b.bits, b.error_bits),
            (2, 3, 250, 2)
        );
        assert!((b.first_m - 140.0).abs() < 1e-12 && (b.first_s - 1.4).abs() < 1e-12);
        assert!((b.correct_pct() - 99.2).abs() < 1e-12);
        assert_eq!(avg[1].lighting, "night");
        assert!(drive_averages(&[row(0, "day", None, 0, 0)])[0].beacons[0]
            .first_m
            .is_nan());
    }
}
