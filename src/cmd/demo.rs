//! `irbeacon demo`: the paper's drive in the simulator, streamed into the decoder, with a
//! per-beacon table and a verdict.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use beacon_capture::{CaptureWriter, Compression, WriterOptions};
use beacon_core::Id;
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::eval::{evaluate, CaptureEval};
use host_decoder::pipeline::{Decoder, DecoderConfig};

use super::{eval::ASSOC_RADIUS_PX, simrun};

/// Arguments of `irbeacon demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Drive by night instead of by day.
    #[arg(long)]
    night: bool,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Where to write the robust decoder's report.
    #[arg(long, default_value = "irbeacon-demo.json")]
    json: PathBuf,
    /// Also save the capture (frames, ground truth and overlays) to this MCAP file.
    #[arg(long, value_name = "MCAP")]
    save: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    quiet: bool,
}

/// Runs the command.
pub fn run(a: Args) -> Result<ExitCode> {
    let lighting = if a.night {
        Lighting::Night
    } else {
        Lighting::Day
    };
    let scenario = Scenario::drive(lighting);
    let sim = Simulator::new(scenario, a.seed).context("drive scenario")?;
    let ids: Vec<Id> = beacon_core::PAPER_IDS
        .iter()
        .filter_map(|s| Id::parse(s).ok())
        .collect();
    let mut robust = Decoder::new(DecoderConfig::robust(), &ids)?;
    let mut paper = Decoder::new(DecoderConfig::paper(), &ids)?;
    let mut writer = match &a.save {
        Some(p) => Some(CaptureWriter::create(
            p,
            &WriterOptions {
                compression: Compression::Zstd,
                ..WriterOptions::default()
            },
        )?),
        None => None,
    };
    let bar = super::progress_bar(Some(sim.frame_count()), "demo drive");
    if a.quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    println!(
        "irbeacon demo: the paper's drive by {} ({} frames of {}x{} at 100 Hz, seed {}), \
         beacons B1 {} (150 m), B2 {} (110 m), B3 {} (70 m)",
        if a.night { "night" } else { "day" },
        sim.frame_count(),
        sim.width(),
        sim.height(),
        a.seed,
        ids[0],
        ids[1],
        ids[2]
    );
    let start = Instant::now();
    let mut truth = Vec::with_capacity(sim.frame_count());
    let mut write_err: Option<anyhow::Error> = None;
    simrun::stream(&sim, |frame, t| {
        robust.process(frame);
        paper.process(frame);
        truth.push(simrun::truth_frame(t));
        bar.inc(1);
        if let Some(w) = writer.as_mut() {
            let ann = host_decoder::annotate::frame_annotations(&robust, frame.t_ns);
            let r = w
                .write_frame(
                    frame.t_ns,
                    frame.width,
                    frame.height,
                    frame.step,
                    frame.data,
                )
                .and_then(|_| {
                    w.write_ground_truth(frame.t_ns, &serde_json::to_string(t).unwrap_or_default())
                })
                .and_then(|_| w.write_annotations(frame.t_ns, &ann));
            if let Err(e) = r {
                write_err = Some(e.into());
                return false;
            }
        }
        true
    });
    bar.finish_and_clear();
    if let Some(e) = write_err {
        return Err(e.context("cannot save the capture"));
    }
    if let Some(w) = writer {
        w.finish()?;
    }
    let secs = start.elapsed().as_secs_f64();
    let rep_robust = robust.report("demo-drive");
    let rep_paper = paper.report("demo-drive");
    let e_robust = evaluate(&rep_robust, &truth, ASSOC_RADIUS_PX);
    let e_paper = evaluate(&rep_paper, &truth, ASSOC_RADIUS_PX);
    println!(
        "{} frames simulated and decoded in {:.1} s ({:.0} frames/s)",
        truth.len(),
        secs,
        truth.len() as f64 / secs
    );
    print_table("paper", &e_paper);
    print_table("robust", &e_robust);
    super::decode::write_json_atomic(&a.json, &rep_robust)?;
    println!("robust report written to {}", a.json.display());
    if let Some(p) = &a.save {
        println!(
            "capture with ground truth and overlays saved to {}",
            p.display()
        );
    }
    let all = e_robust.beacons.iter().all(|b| b.first.is_some());
    let b1 = e_robust.beacons[0].first.map_or(f64::NAN, |f| f.distance_m);
    let p1 = e_paper.beacons[0].first.map_or(f64::NAN, |f| f.distance_m);
    let bits: usize = e_robust.beacons.iter().map(|b| b.bits).sum();
    let errs: usize = e_robust.beacons.iter().map(|b| b.error_bits).sum();
    let verdict = if all && e_robust.wrong_identifications == 0 {
        "PASS"
    } else {
        "FAIL"
    };
    println!(
        "verdict: {verdict}: robust mode identified {}/3 beacons with {} wrong identifications; \
         B1 first recognised {:.0} m away (paper mode here: {:.0} m; the paper: about {} m); \
         {:.2} % of {} decoded bits correct",
        e_robust
            .beacons
            .iter()
            .filter(|b| b.first.is_some())
            .count(),
        e_robust.wrong_identifications,
        b1,
        p1,
        if a.night { 115 } else { 99 },
        if bits > 0 {
            100.0 * (bits - errs.min(bits)) as f64 / bits as f64
        } else {
            0.0
        },
        bits
    );
    Ok(if verdict == "PASS" {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn print_table(mode: &str, e: &CaptureEval) {
    println!(
        "{mode} mode: {} frames, {} detections, {} tracks, {} wrong identifications",
        e.frames, e.detections, e.tracks, e.wrong_identifications
    );
    println!(
        "  {:<4} {:<14} {:>6} {:>10} {:>10} {:>10} {:>6} {:>6}",
        "", "beacon", "tracks", "first s", "first m", "last m", "bits", "errors"
    );
    for (k, b) in e.beacons.iter().enumerate() {
        println!(
            "  B{:<3} {:<14} {:>6} {:>10} {:>10} {:>10} {:>6} {:>6}",
            k + 1,
            b.id,
            b.tracks,
            b.first.map_or("-".into(), |f| format!("{:.2}", f.t_s)),
            b.first
                .map_or("-".into(), |f| format!("{:.1}", f.distance_m)),
            b.last
                .map_or("-".into(), |f| format!("{:.1}", f.distance_m)),
            b.bits,
            b.error_bits
        );
    }
}
