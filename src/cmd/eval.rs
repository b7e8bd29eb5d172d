//! `irbeacon eval`: the paper's experiments in the simulator, beside the paper's figures.
//!
//! Every evaluation streams frames from the simulator straight into the decoders (no files),
//! renders on all cores and runs independent experiments in parallel.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use beacon_core::Id;
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::eval::{evaluate, CaptureEval, TruthFrame};
use host_decoder::pipeline::{Decoder, DecoderConfig, Switches};
use serde::Serialize;

use super::simrun;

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

    fn modes(&self) -> Vec<(&'static str, DecoderConfig)> {
        match self.mode.as_str() {
            "paper" => vec![("paper", DecoderConfig::paper())],
            "robust" => vec![("robust", DecoderConfig::robust())],
            _ => vec![
                ("paper", DecoderConfig::paper()),
                ("robust", DecoderConfig::robust()),
            ],
        }
    }

    fn apply(&self, mut s: Scenario) -> Scenario {
        if let Some(ppm) = self.clock_ppm {
            for b in &mut s.beacons {
                b.clock_ppm = ppm;
            }
        }
        s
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

/// Runs the command.
pub fn run(a: Args) -> Result<ExitCode> {
    match a.what {
        What::Standstill(s) => standstill(s),
        What::Drive(d) => drive(d),
        What::Range(r) => range(r),
        What::Ablation(x) => ablation(x),
        What::Localize(l) => super::localize::run_eval(l),
    }
}

fn paper_ids() -> Vec<Id> {
    beacon_core::PAPER_IDS
        .iter()
        .filter_map(|s| Id::parse(s).ok())
        .collect()
}

/// Runs one simulation through several decoder configurations at once.
pub fn run_sim(
    scenario: Scenario,
    seed: u64,
    configs: &[DecoderConfig],
    ids: &[Id],
) -> Result<(Vec<host_decoder::Report>, Vec<TruthFrame>)> {
    let sim = Simulator::new(scenario, seed).context("invalid scenario")?;
    let mut decs: Vec<Decoder> = configs
        .iter()
        .map(|c| Decoder::new(c.clone(), ids))
        .collect::<Result<_, _>>()?;
    let mut truth = Vec::with_capacity(sim.frame_count());
    simrun::stream(&sim, |frame, t| {
        for d in &mut decs {
            d.process(frame);
        }
        truth.push(simrun::truth_frame(t));
        true
    });
    Ok((decs.iter().map(|d| d.report("simulation")).collect(), truth))
}

/// Association radius between track centroids and projected beacon centres, pixels.
pub const ASSOC_RADIUS_PX: f64 = 6.0;

#[derive(Debug, Serialize)]
struct StandstillRow {
    distance_m: f64,
    mode: String,
    eval: CaptureEval,
}

/// Simulates each job once (its scenario and seed, in parallel on all cores), decodes it with
/// every configuration and evaluates each report: one `Vec` of evaluations per job, in
/// configuration order.
fn evaluate_jobs<J: Sync>(
    jobs: &[J],
    label: &str,
    configs: &[DecoderConfig],
    scenario: impl Fn(&J) -> Result<(Scenario, u64)> + Sync,
) -> Result<Vec<Vec<CaptureEval>>> {
    let ids = paper_ids();
    let progress = super::progress_bar(Some(jobs.len()), label);
    let results = simrun::parallel_map(jobs, |job| {
        let (sc, seed) = scenario(job)?;
        let (reps, truth) = run_sim(sc, seed, configs, &ids)?;
        progress.inc(1);
        Ok(reps
            .iter()
            .map(|r| evaluate(r, &truth, ASSOC_RADIUS_PX))
            .collect())
    });
    progress.finish_and_clear();
    results.into_iter().collect()
}

/// Every standstill distance simulated once and decoded in every mode of `c`.
fn standstill_rows(
    distances: &[f64],
    seconds: f64,
    c: &Common,
    label: &str,
) -> Result<Vec<StandstillRow>> {
    let modes = c.modes();
    let configs: Vec<DecoderConfig> = modes.iter().map(|m| m.1.clone()).collect();
    let evals = evaluate_jobs(distances, label, &configs, |&d| {
        if !(d > 1.0 && d < 2000.0) {
            bail!("distance {d} m is outside (1, 2000)");
        }
        Ok((
            c.apply(Scenario::standstill(d, seconds, c.lighting())),
            c.seed,
        ))
    })?;
    Ok(distances
        .iter()
        .zip(evals)
        .flat_map(|(&d, evs)| {
            evs.into_iter()
                .zip(&modes)
                .map(move |(eval, m)| StandstillRow {
                    distance_m: d,
                    mode: m.0.to_string(),
                    eval,
                })
        })
        .collect())
}

fn standstill(a: StandstillArgs) -> Result<ExitCode> {
    let c = &a.common;
    let rows = standstill_rows(&a.distances, a.seconds, c, "standstill")?;
    println!(
        "Table I (standstill, {}, {:.1} s, seed {}): one beacon 000100110010",
        if c.night { "night" } else { "day" },
        a.seconds,
        c.seed
    );
    println!(
        "{:>6} {:>7} {:>7} {:>10} {:>7} {:>6} {:>7} {:>8} {:>9} {:>6}  paper",
        "dist m",
        "mode",
        "frames",
        "detections",
        "tracks",
        "bits",
        "errors",
        "BER %",
        "1st id s",
        "wrong"
    );
    for r in &rows {
        let b = &r.eval.beacons[0];
        let ber = if b.bits > 0 {
            100.0 * b.error_bits as f64 / b.bits as f64
        } else {
            f64::NAN
        };
        let paper = match r.distance_m {
            d if d <= 100.0 + 1e-9 => "0 error bits",
            d if (d - 120.0).abs() < 1e-9 => "first errors, missed detections",
            _ => "-",
        };
        println!(
            "{:>6.0} {:>7} {:>7} {:>10} {:>7} {:>6} {:>7} {:>8.2} {:>9} {:>6}  {}",
            r.distance_m,
            r.mode,
            r.eval.frames,
            b.detections,
            b.tracks,
            b.bits,
            b.error_bits,
            ber,
            b.first.map_or("-".into(), |f| format!("{:.2}", f.t_s)),
            r.eval.wrong_identifications,
            if r.mode == "paper" { paper } else { "" }
        );
    }
    println!(
        "(detections, tracks, bits, errors: on the beacon, by ground truth; wrong: tracks \
         claiming a beacon they are not on, e.g. glints)"
    );
    if let Some(j) = &c.json {
        super::decode::write_json_atomic(j, &rows)?;
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Serialize)]
struct DriveRow {
    run: u64,
    lighting: String,
    mode: String,
    eval: CaptureEval,
}

/// The paper's figures for the drive (Table II) that the issues quote: B1's first
/// recognition distance.
fn paper_b1_first_m(lighting: &str) -> &'static str {
    if lighting == "night" {
        "~115 m"
    } else {
        "~99 m"
    }
}

fn drive_rows(runs: u64, seed: u64, lights: &[Lighting], common: &Common) -> Result<Vec<DriveRow>> {
    let modes = common.modes();
    let configs: Vec<DecoderConfig> = modes.iter().map(|m| m.1.clone()).collect();
    let jobs: Vec<(u64, Lighting)> = lights
        .iter()
        .flat_map(|&l| (0..runs).map(move |r| (r, l)))
        .collect();
    let evals = evaluate_jobs(&jobs, "drive runs", &configs, |&(run, l)| {
        Ok((common.apply(Scenario::drive(l)), seed + run))
    })?;
    Ok(jobs
        .iter()
        .zip(evals)
        .flat_map(|(&(run, l), evs)| {
            evs.into_iter().zip(&modes).map(move |(eval, m)| DriveRow {
                run,
                lighting: lighting_name(l).into(),
                mode: m.0.into(),
                eval,
            })
        })
        .collect())
}

fn lighting_name(l: Lighting) -> &'static str {
    match l {
        Lighting::Day => "day",
        Lighting::Night => "night",
    }
}

/// Prints the Table II of a set of drive rows, per run and averaged.
fn print_drive(rows: &[DriveRow]) {
    println!(
        "{:>4} {:>5} {:>7} {:>6} {:>6} {:>6}  {:<4} {:>6} {:>9} {:>9} {:>6} {:>6} {:>6}",
        "run",
        "light",
        "mode",
        "frames",
        "dets",
        "tracks",
        "bcn",
        "tracks",
        "first m",
        "last m",
        "bits",
        "errors",
        "wrong"
    );
    for r in rows {
        for (k, b) in r.eval.beacons.iter().enumerate() {
            let head = if k == 0 {
                format!(
                    "{:>4} {:>5} {:>7} {:>6} {:>6} {:>6}",
                    r.run, r.lighting, r.mode, r.eval.frames, r.eval.detections, r.eval.tracks
                )
            } else {
                format!(
                    "{:>4} {:>5} {:>7} {:>6} {:>6} {:>6}",
                    "", "", "", "", "", ""
                )
            };
            println!(
                "{head}  B{:<3} {:>6} {:>9} {:>9} {:>6} {:>6} {:>6}",
                k + 1,
                b.tracks,
                b.first
                    .map_or("-".into(), |f| format!("{:.1}", f.distance_m)),
                b.last
                    .map_or("-".into(), |f| format!("{:.1}", f.distance_m)),
                b.bits,
                b.error_bits,
                if k == 0 {
                    r.eval.wrong_identifications.to_string()
                } else {
                    String::new()
                }
            );
        }
    }
    // Averages per (lighting, mode).
    let mut keys: Vec<(String, String)> = rows
        .iter()
        .map(|r| (r.lighting.clone(), r.mode.clone()))
        .collect();
    keys.dedup();
    keys.sort();
    keys.dedup();
    println!("averages (first/last recognition: distance to the beacon):");
    for (l, m) in keys {
        let sel: Vec<&DriveRow> = rows
            .iter()
            .filter(|r| r.lighting == l && r.mode == m)
            .collect();
        let nb = sel[0].eval.beacons.len();
        let wrong: usize = sel.iter().map(|r| r.eval.wrong_identifications).sum();
        for k in 0..nb {
            let firsts: Vec<f64> = sel
                .iter()
                .filter_map(|r| r.eval.beacons[k].first.map(|f| f.distance_m))
                .collect();
            let bits: usize = sel.iter().map(|r| r.eval.beacons[k].bits).sum();
            let errs: usize = sel.iter().map(|r| r.eval.beacons[k].error_bits).sum();
            let mean = |v: &[f64]| {
                if v.is_empty() {
                    f64::NAN
                } else {
                    v.iter().sum::<f64>() / v.len() as f64
                }
            };
            let first_t: Vec<f64> = sel
                .iter()
                .filter_map(|r| r.eval.beacons[k].first.map(|f| f.t_s))
                .collect();
            println!(
                "  {l:<5} {m:<7} B{}: recognised in {}/{} runs, first at {:.1} m ({:.2} s), bits {}, correct {:.2} %{}",
                k + 1,
                firsts.len(),
                sel.len(),
                mean(&firsts),
                mean(&first_t),
                bits,
                if bits > 0 { 100.0 * (bits - errs.min(bits)) as f64 / bits as f64 } else { f64::NAN },
                if k == 0 && m == "paper" { format!("   [paper: {}]", paper_b1_first_m(&l)) } else { String::new() }
            );
        }
        println!("  {l:<5} {m:<7} wrong identifications: {wrong}");
    }
}

fn drive(a: DriveArgs) -> Result<ExitCode> {
    let c = &a.common;
    let lights = if a.both {
        vec![Lighting::Day, Lighting::Night]
    } else {
        vec![c.lighting()]
    };
    let rows = drive_rows(a.runs, c.seed, &lights, c)?;
    println!("Table II (drive, {} runs from seed {})", a.runs, c.seed);
    print_drive(&rows);
    if let Some(j) = &c.json {
        super::decode::write_json_atomic(j, &rows)?;
    }
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, Serialize)]
struct RangeRow {
    distance_m: f64,
    mode: String,
    ber: f64,
    detection_rate: f64,
    first_id_s: Option<f64>,
    wrong: usize,
}

fn range(a: RangeArgs) -> Result<ExitCode> {
    let c = &a.common;
    if a.step.is_nan() || a.step <= 0.0 || a.to < a.from || a.from <= 1.0 {
        bail!("need 1 < --from <= --to and --step > 0");
    }
    let mut distances = Vec::new();
    let mut d = a.from;
    while d <= a.to + 1e-9 {
        distances.push(d);
        d += a.step;
    }
    let rows: Vec<RangeRow> = standstill_rows(&distances, a.seconds, c, "range")?
        .into_iter()
        .map(|r| {
            let b = &r.eval.beacons[0];
            RangeRow {
                distance_m: r.distance_m,
                ber: if b.bits > 0 {
                    b.error_bits as f64 / b.bits as f64
                } else {
                    f64::NAN
                },
                detection_rate: if b.frames_in_view > 0 {
                    b.detections as f64 / b.frames_in_view as f64
                } else {
                    0.0
                },
                first_id_s: b.first.map(|f| f.t_s),
                wrong: r.eval.wrong_identifications,
                mode: r.mode,
            }
        })
        .collect();
    println!(
        "Range ({}, {:.1} s per distance, seed {})",
        if c.night { "night" } else { "day" },
        a.seconds,
        c.seed
    );
    println!(
        "{:>6} {:>7} {:>8} {:>10} {:>10} {:>6}",
        "dist m", "mode", "BER %", "det rate", "1st id s", "wrong"
    );
    for r in &rows {
        println!(
            "{:>6.0} {:>7} {:>8.2} {:>10.3} {:>10} {:>6}",
            r.distance_m,
            r.mode,
            100.0 * r.ber,
            r.detection_rate,
            r.first_id_s.map_or("-".into(), |t| format!("{t:.2}")),
            r.wrong
        );
    }
    if let Some(p) = &a.plot {
        super::plot::range_plot(
            p,
            &rows
                .iter()
                .map(|r| {
                    (
                        r.mode.clone(),
                        r.distance_m,
                        r.ber,
                        r.detection_rate,
                        r.first_id_s,
                    )
                })
                .collect::<Vec<_>>(),
            a.seconds,
        )?;
        eprintln!("plot written to {}", p.display());
    }
    if let Some(j) = &c.json {
        super::decode::write_json_atomic(j, &rows)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn ablation(a: AblationArgs) -> Result<ExitCode> {
    let c = &a.common;
    let mut variants: Vec<(String, DecoderConfig)> = vec![("paper".into(), DecoderConfig::paper())];
    for name in Switches::NAMES {
        variants.push((
            format!("+{name}"),
            DecoderConfig::with_switches(Switches::only(name)?),
        ));
    }
    variants.push(("robust (all)".into(), DecoderConfig::robust()));
    let configs: Vec<DecoderConfig> = variants.iter().map(|v| v.1.clone()).collect();
    let mut jobs: Vec<(String, Scenario, u64)> = a
        .distances
        .iter()
        .map(|&d| {
            (
                format!("{d:.0} m"),
                c.apply(Scenario::standstill(d, a.seconds, c.lighting())),
                c.seed,
            )
        })
        .collect();
    for r in 0..a.runs {
        jobs.push((
            format!("drive {r}"),
            c.apply(Scenario::drive(c.lighting())),
            c.seed + r,
        ));
    }
    let results = evaluate_jobs(&jobs, "ablation", &configs, |(_, sc, seed)| {
        Ok((sc.clone(), *seed))
    })?;
    println!("Ablation ({}, seed {}): error bits / bits decoded; drive: B1 first recognition distance, wrong ids", lighting_name(c.lighting()), c.seed);
    let mut head = format!("| {:<22} |", "variant");
    for (name, _, _) in &jobs {
        head += &format!(" {name:>14} |");
    }
    println!("{head}");
    println!("|{}|", vec!["---"; jobs.len() + 1].join("|"));
    for (v, (vname, _)) in variants.iter().enumerate() {
        let mut line = format!("| {vname:<22} |");
        for (j, (name, _, _)) in jobs.iter().enumerate() {
            let e = &results[j][v];
            let cell = if name.starts_with("drive") {
                let b1 = &e.beacons[0];
                format!(
                    "{} m, {} wrong",
                    b1.first
                        .map_or("-".into(), |f| format!("{:.0}", f.distance_m)),
                    e.wrong_identifications
                )
            } else {
                let b = &e.beacons[0];
                format!("{}/{}", b.error_bits, b.bits)
            };
            line += &format!(" {cell:>14} |");
        }
        println!("{line}");
    }
    if let Some(j) = &c.json {
        let names: Vec<&String> = variants.iter().map(|v| &v.0).collect();
        let jobs_n: Vec<&String> = jobs.iter().map(|j| &j.0).collect();
        super::decode::write_json_atomic(
            j,
            &serde_json::json!({"variants": names, "jobs": jobs_n, "results": results}),
        )?;
    }
    Ok(ExitCode::SUCCESS)
}
