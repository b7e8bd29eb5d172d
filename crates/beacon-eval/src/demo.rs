//! The main job (`irbeacon demo`): the paper's drive simulated and streamed into both
//! decoders, optionally saved as a capture with ground truth and overlays, scored, and a
//! verdict.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use beacon_capture::{CaptureWriter, Compression, WriterOptions};
use beacon_core::Id;
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::pipeline::DecoderConfig;
use host_decoder::session::DecodeSession;
use host_decoder::Report;

use crate::error::{Error, Result};
use crate::metrics::{evaluate, CaptureEval};
use crate::paper::{drive_b1_first_m, lighting_name};
use crate::runner::stream;
use crate::truth::{TruthFrame, ASSOC_RADIUS_PX};

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoOptions {
    /// Day or night.
    pub lighting: Lighting,
    /// Simulator seed.
    pub seed: u64,
    /// Also save the capture (frames, ground truth and the robust decoder's overlays) here.
    pub save: Option<PathBuf>,
}

/// The demo, set up and ready to run.
#[derive(Debug)]
pub struct Demo {
    options: DemoOptions,
    sim: Simulator,
    ids: Vec<Id>,
}

/// What the demo measured.
#[derive(Debug, Clone)]
pub struct DemoResult {
    /// Frames simulated and decoded.
    pub frames: usize,
    /// Wall time of simulating and decoding, seconds.
    pub seconds: f64,
    /// The paper pipeline's scores.
    pub paper: CaptureEval,
    /// The robust pipeline's scores.
    pub robust: CaptureEval,
    /// The robust pipeline's report.
    pub robust_report: Report,
    /// Day or night.
    pub lighting: Lighting,
}

impl Demo {
    /// The drive for `options`.
    pub fn new(options: DemoOptions) -> Result<Demo> {
        let sim = Simulator::new(Scenario::drive(options.lighting), options.seed)?;
        Ok(Demo {
            options,
            sim,
            ids: crate::paper::ids(),
        })
    }

    /// Frames the drive has.
    pub fn frame_count(&self) -> usize {
        self.sim.frame_count()
    }

    /// What is about to run, in one line.
    pub fn header(&self) -> String {
        let id = |k: usize| self.ids.get(k).map_or(String::new(), Id::to_string);
        format!(
            "irbeacon demo: the paper's drive by {} ({} frames of {}x{} at 100 Hz, seed {}), \
             beacons B1 {} (150 m), B2 {} (110 m), B3 {} (70 m)",
            lighting_name(self.options.lighting),
            self.sim.frame_count(),
            self.sim.width(),
            self.sim.height(),
            self.options.seed,
            id(0),
            id(1),
            id(2)
        )
    }

    /// Simulates, decodes (and saves) every frame; `done` is called after each.
    pub fn run(self, done: &dyn Fn()) -> Result<DemoResult> {
        let session = |cfg| DecodeSession::new("demo-drive", cfg, &self.ids, Default::default());
        let mut robust = session(DecoderConfig::robust())?;
        let mut paper = session(DecoderConfig::paper())?;
        let mut writer = match &self.options.save {
            Some(p) => Some(CaptureWriter::create(
                p,
                &WriterOptions {
                    compression: Compression::Zstd,
                    ..WriterOptions::default()
                },
            )?),
            None => None,
        };
        let start = Instant::now();
        let mut truth = Vec::with_capacity(self.sim.frame_count());
        let mut write_err: Option<Error> = None;
        stream(&self.sim, |frame, t| {
            let decoded = robust
                .feed(Ok(*frame), &mut ())
                .and_then(|_| paper.feed(Ok(*frame), &mut ()));
            if let Err(e) = decoded {
                write_err = Some(e.into());
                return false;
            }
            truth.push(TruthFrame::from_sim(t));
            done();
            if let Some(w) = writer.as_mut() {
                let ann = host_decoder::annotate::frame_annotations(robust.decoder(), frame.t_ns);
                let r = w
                    .write_frame(
                        frame.t_ns,
                        frame.width,
                        frame.height,
                        frame.step,
                        frame.data,
                    )
                    .and_then(|_| {
                        w.write_ground_truth(
                            frame.t_ns,
                            &serde_json::to_string(t).unwrap_or_default(),
                        )
                    })
                    .and_then(|_| w.write_annotations(frame.t_ns, &ann));
                if let Err(e) = r {
                    write_err = Some(Error::Capture(e));
                    return false;
                }
            }
            true
        });
        if let Some(e) = write_err {
            return Err(e);
        }
        if let Some(w) = writer {
            w.finish()?;
        }
        let seconds = start.elapsed().as_secs_f64();
        let robust_report = robust.report();
        let paper_report = paper.report();
        Ok(DemoResult {
            frames: truth.len(),
            seconds,
            robust: evaluate(&robust_report, &truth, ASSOC_RADIUS_PX),
            paper: evaluate(&paper_report, &truth, ASSOC_RADIUS_PX),
            robust_report,
            lighting: self.options.lighting,
        })
    }
}

impl DemoResult {
    /// Whether the robust pipeline identified every beacon without a wrong identification.
    pub fn passed(&self) -> bool {
        self.robust.beacons.iter().all(|b| b.first.is_some())
            && self.robust.wrong_identifications == 0
    }

    /// The verdict line.
    pub fn verdict(&self) -> String {
        let e = &self.robust;
        let b1 = |e: &CaptureEval| {
            e.beacons
                .first()
                .and_then(|b| b.first)
                .map_or(f64::NAN, |f| f.distance_m)
        };
        let (bits, errs) = e.bits_and_errors();
        let mut s = String::new();
        let _ = write!(
            s,
            "verdict: {}: robust mode identified {}/3 beacons with {} wrong identifications; \
             B1 first recognised {:.0} m away (paper mode here: {:.0} m; the paper: about {:.0} m); \
             {:.2} % of {} decoded bits correct",
            if self.passed() { "PASS" } else { "FAIL" },
            e.beacons.iter().filter(|b| b.first.is_some()).count(),
            e.wrong_identifications,
            b1(e),
            b1(&self.paper),
            drive_b1_first_m(self.lighting),
            if bits > 0 {
                100.0 * (bits - errs.min(bits)) as f64 / bits as f64
            } else {
                0.0
            },
            bits
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{BeaconEval, RecognitionPoint};

    fn result(first: [Option<f64>; 3], wrong: usize) -> DemoResult {
        let beacons = first
            .iter()
            .map(|f| BeaconEval {
                first: f.map(|d| RecognitionPoint {
                    t_s: 1.0,
                    vehicle_x: 0.0,
                    distance_m: d,
                }),
                bits: 100,
                error_bits: 1,
                ..Default::default()
            })
            .collect();
        let e = CaptureEval {
            beacons,
            wrong_identifications: wrong,
            ..Default::default()
        };
        DemoResult {
            frames: 2270,
            seconds: 20.0,
            paper: e.clone(),
            robust: e,
            robust_report: crate::metrics::tests::report(vec![]),
            lighting: Lighting::Day,
        }
    }

    #[test]
    fn the_verdict_needs_every_beacon_and_no_wrong_identification() {
        let ok = result([Some(149.4), Some(100.0), Some(60.0)], 0);
        assert!(ok.passed());
        assert_eq!(
            ok.verdict(),
            "verdict: PASS: robust mode identified 3/3 beacons with 0 wrong identifications; \
             B1 first recognised 149 m away (paper mode here: 149 m; the paper: about 99 m); \
             99.00 % of 300 decoded bits correct"
        );
        assert!(!result([Some(149.0), None, Some(60.0)], 0).passed());
        let wrong = result([Some(149.0), Some(100.0), Some(60.0)], 1);
        assert!(!wrong.passed() && wrong.verdict().starts_with("verdict: FAIL"));
    }

    #[test]
    fn the_header_names_the_drive() {
        let d = Demo::new(DemoOptions {
            lighting: Lighting::Night,
            seed: 4,
            save: None,
        })
        .unwrap();
        assert_eq!(d.frame_count(), 2270);
        let h = d.header();
        assert!(
            h.contains("by night (2270 frames of 1600x1200") && h.contains("seed 4"),
            "{h}"
        );
        assert!(h.contains("B1 000100110010 (150 m)"), "{h}");
    }
}
