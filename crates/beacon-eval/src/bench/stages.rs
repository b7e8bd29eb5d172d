//! Every decoder stage timed over the same frames: the memory-read bound (one and several
//! threads), background estimate, threshold and labelling,
//! detection, and the whole pipeline, in each mode.

use std::fmt::Write as _;
use std::time::Duration;

use beacon_core::Id;
use host_decoder::detect::{estimate_background, Detector};
use host_decoder::label::Labeller;
use host_decoder::pipeline::{Decoder, DecoderConfig, Mode};
use host_decoder::reference::Reference;
use rayon::prelude::*;

use super::{load_average, read_bound, time_passes, Frames};
use crate::error::{Error, Result};

/// How to time the stages.
#[derive(Debug, Clone, PartialEq)]
pub struct StageOptions {
    /// Decoder modes to time.
    pub modes: Vec<Mode>,
    /// Timed passes over the frames per stage; the fastest counts.
    pub passes: usize,
    /// Worker threads of the parallel read bound (0 or 1: it does not run).
    pub threads: usize,
}

/// One timed stage.
#[derive(Debug, Clone, PartialEq)]
pub struct Stage {
    /// What ran.
    pub name: String,
    /// Its fastest pass.
    pub best: Duration,
    /// Whether it ran on several threads (compared with the parallel read bound).
    pub parallel: bool,
}

/// The timings of every stage.
#[derive(Debug, Clone, PartialEq)]
pub struct StageTimes {
    /// In the order they ran.
    pub stages: Vec<Stage>,
    /// The one-thread read bound.
    pub read: Duration,
    /// The parallel read bound, when threads > 1.
    pub read_parallel: Option<Duration>,
    /// Frames per second of the whole paper pipeline, when paper mode ran.
    pub paper_fps: Option<f64>,
    /// Detections of the whole pipeline per mode.
    pub detections: Vec<(&'static str, u64)>,
    /// Load average before and after, when the system tells.
    pub load: Option<(f64, f64)>,
}

/// The name of a mode in the table.
pub fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Paper => "paper",
        Mode::Robust => "robust",
    }
}

/// Times every stage over `frames`.
pub fn run(frames: &Frames, ids: &[Id], o: &StageOptions) -> Result<StageTimes> {
    let load_before = load_average();
    let passes = o.passes;
    let mut stages: Vec<Stage> = Vec::new();
    let mut sink = 0u8;
    let read = time_passes(passes, || {
        sink ^= read_bound(std::hint::black_box(&frames.pixels))
    });
    stages.push(Stage {
        name: "memory read (1 thread)".into(),
        best: read,
        parallel: false,
    });
    let threads = o.threads.max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Bench(format!("cannot start the worker threads: {e}")))?;
    let read_parallel = if threads > 1 {
        let per = frames.pixels.len().div_ceil(threads);
        let d = time_passes(passes, || {
            let m = pool.install(|| {
                frames
                    .pixels
                    .par_chunks(per)
                    .map(read_bound)
                    .max()
                    .unwrap_or(0)
            });
            sink ^= m;
        });
        stages.push(Stage {
            name: format!("memory read ({threads} threads)"),
            best: d,
            parallel: true,
        });
        Some(d)
    } else {
        None
    };

    let mut paper_fps = None;
    let mut detections = Vec::new();
    for &mode in &o.modes {
        let m = mode_name(mode);
        let cfg = DecoderConfig::for_mode(mode);
        // Per-frame thresholds as the detector chooses them (fixed in paper mode).
        let mut det = Detector::new(cfg.detect_params(), Reference::default());
        det.set_keep_rejected(false);
        let thresholds: Vec<u8> = (0..frames.count)
            .map(|i| {
                det.detect(&frames.frame(i));
                det.threshold_used()
            })
            .collect();
        if mode == Mode::Robust {
            let d = time_passes(passes, || {
                for i in 0..frames.count {
                    std::hint::black_box(estimate_background(&frames.frame(i)));
                }
            });
            stages.push(Stage {
                name: format!("{m}: background estimate"),
                best: d,
                parallel: false,
            });
        }
        let mut lab = Labeller::new();
        let mut blobs = 0usize;
        let d = time_passes(passes, || {
            blobs = 0;
            for (i, &thr) in thresholds.iter().enumerate() {
                blobs += lab.label(&frames.frame(i), thr).len();
            }
        });
        stages.push(Stage {
            name: format!(
                "{m}: threshold + label ({} blobs/frame)",
                blobs / frames.count
            ),
            best: d,
            parallel: false,
        });
        let reference = Reference::render(&cfg.reference_params);
        let mut det = Detector::new(cfg.detect_params(), reference);
        let d = time_passes(passes, || {
            for i in 0..frames.count {
                det.detect(&frames.frame(i));
            }
        });
        stages.push(Stage {
            name: format!("{m}: detect (label + moments + tests)"),
            best: d,
            parallel: false,
        });
        // A preset configuration is valid; check once outside the timed passes.
        Decoder::new(cfg.clone(), ids)?;
        let mut n_det = 0u64;
        let d = time_passes(passes, || {
            if let Ok(mut dec) = Decoder::new(cfg.clone(), ids) {
                for i in 0..frames.count {
                    dec.process(&frames.frame(i));
                }
                n_det = dec.report("bench").detections;
            }
        });
        detections.push((m, n_det));
        stages.push(Stage {
            name: format!("{m}: whole pipeline"),
            best: d,
            parallel: false,
        });
        if mode == Mode::Paper {
            paper_fps = Some(frames.count as f64 / d.as_secs_f64());
        }
    }
    std::hint::black_box(sink);
    Ok(StageTimes {
        stages,
        read,
        read_parallel,
        paper_fps,
        detections,
        load: load_before.zip(load_average()),
    })
}

/// The stage table: frames/s, ns/pixel and the ratio to the read bound per stage, the load
/// average and the detections per mode.
pub fn table(frames: &Frames, t: &StageTimes, passes: usize, threads: usize) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "irbeacon bench: {} frames {}x{}, {} passes per stage (fastest shown), {} threads for the parallel read",
        frames.count, frames.width, frames.height, passes, threads
    );
    let _ = writeln!(
        s,
        "{:<52} {:>10} {:>9} {:>9}",
        "stage", "frames/s", "ns/px", "x read"
    );
    for st in &t.stages {
        let secs = st.best.as_secs_f64();
        let bound = if st.parallel {
            t.read_parallel.unwrap_or(t.read)
        } else {
            t.read
        };
        let _ = writeln!(
            s,
            "{:<52} {:>10.1} {:>9.3} {:>9.2}",
            st.name,
            frames.count as f64 / secs,
            secs * 1e9 / frames.pixel_count(),
            secs / bound.as_secs_f64()
        );
    }
    if let Some((b, e)) = t.load {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let _ = writeln!(
            s,
            "load average {b:.2} before, {e:.2} after, on {cores} cores{}",
            if b.max(e) > 0.5 {
                " (other work shared the machine: rerun to confirm)"
            } else {
                ""
            }
        );
    }
    for (m, n) in &t.detections {
        let _ = writeln!(s, "{m}: {n} detections in {} frames", frames.count);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::FrameOptions;
    use beacon_sim::Lighting;

    #[test]
    fn every_stage_runs_on_a_few_small_frames() {
        let frames = Frames::render_drive(&FrameOptions {
            frames: 2,
            lighting: Lighting::Day,
            size: (320, 240),
            start: 600,
            seed: 1,
        })
        .unwrap();
        let o = StageOptions {
            modes: vec![Mode::Paper, Mode::Robust],
            passes: 1,
            threads: 2,
        };
        let t = run(&frames, &crate::paper::ids(), &o).unwrap();
        let names: Vec<&str> = t.stages.iter().map(|s| s.name.as_str()).collect();
        for want in [
            "memory read (1 thread)",
            "memory read (2 threads)",
            "paper: whole pipeline",
            "robust: background estimate",
            "robust: whole pipeline",
        ] {
            assert!(names.contains(&want), "{want}: {names:?}");
        }
        assert!(t.paper_fps.is_some_and(|f| f > 0.0));
        assert_eq!(t.detections.len(), 2);
        let text = table(&frames, &t, 1, 2);
        assert!(
            text.starts_with("irbeacon bench: 2 frames 320x240, 1 passes"),
            "{text}"
        );
        assert!(text.contains("robust: whole pipeline"), "{text}");

        let one = run(
            &frames,
            &crate::paper::ids(),
            &StageOptions {
                modes: vec![Mode::Paper],
                passes: 1,
                threads: 1,
            },
        )
        .unwrap();
        assert!(one.read_parallel.is_none());
        assert!(!one.stages.iter().any(|s| s.parallel));
    }
}
