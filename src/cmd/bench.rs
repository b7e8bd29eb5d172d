//! `irbeacon bench`: speed of every decoder stage on simulated frames, as frames/s, ns/pixel
//! and a ratio to this machine's memory-read bound, optionally against the OpenCV peer.
//!
//! The frames are rendered once (consecutive frames of the paper's drive, so that tracks form
//! as they do on the road) into one buffer; each stage then runs over all of them `--passes`
//! times and the fastest pass counts. The memory-read bound is one sequential read of the
//! same buffer (a vectorised maximum over every byte), the least work any pixel pass must do.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use beacon_capture::Frame;
use beacon_capture::{
    CaptureWriter, Compression, FrameSource, McapCapture, OpenOptions, WriterOptions,
};
use beacon_core::{Id, PAPER_IDS};
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::detect::{estimate_background, Detector};
use host_decoder::label::Labeller;
use host_decoder::pipeline::{Decoder, DecoderConfig, Mode};
use host_decoder::reference::Reference;
use rayon::prelude::*;

pub mod soak;

/// Which decoder modes to time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// The paper's pipeline.
    Paper,
    /// The robust pipeline.
    Robust,
    /// Both.
    Both,
}

/// Arguments of `irbeacon bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Frames to render and time.
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// Decoder modes to time.
    #[arg(long, value_enum, default_value = "both")]
    mode: ModeArg,
    /// Night instead of day.
    #[arg(long)]
    night: bool,
    /// Image size `WxH` (the focal length scales with the width, so the scene looks the same).
    #[arg(long, default_value = "1600x1200", value_parser = parse_size)]
    size: (u32, u32),
    /// First frame of the drive (default 600, six seconds in: all three beacons are in view).
    #[arg(long, default_value_t = 600)]
    start: usize,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Timed passes over the frames per stage; the fastest counts.
    #[arg(long, default_value_t = 3)]
    passes: usize,
    /// Worker threads of the parallel memory-read stage (0 or 1: skip that stage).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Also run the OpenCV peer (`../shared/bench/refdecode.py`) on the same frames.
    #[arg(long)]
    peer: bool,
    /// The peer script (default: `shared/bench/refdecode.py` beside the repository).
    #[arg(long, value_name = "FILE")]
    peer_script: Option<PathBuf>,
    /// Python virtual environment for the peer (created when missing; default
    /// `target/peer-venv` in the repository).
    #[arg(long, value_name = "DIR")]
    peer_venv: Option<PathBuf>,
    /// Instead of timing stages: decode SECONDS of 100 Hz frames (the rendered ones cycled
    /// with advancing timestamps) and print the memory and tracks (see [`soak`]).
    #[arg(long, value_name = "SECONDS")]
    soak: Option<f64>,
    /// Frames between two lines of the soak.
    #[arg(long, default_value_t = 10_000)]
    soak_every: u64,
    /// Soak: keep every track in the report (memory then grows, as in `decode --all-tracks`).
    #[arg(long)]
    all_tracks: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("size '{s}' is not WxH"))?;
    let w: u32 = w
        .trim()
        .parse()
        .map_err(|_| format!("width '{w}' is not a number"))?;
    let h: u32 = h
        .trim()
        .parse()
        .map_err(|_| format!("height '{h}' is not a number"))?;
    if w < 64 || h < 64 || u64::from(w) * u64::from(h) > 64_000_000 {
        return Err(format!("size {w}x{h} is outside 64x64 ..= 64 Mpixel"));
    }
    Ok((w, h))
}

/// The rendered frames, back to back in one buffer.
struct Frames {
    width: u32,
    height: u32,
    period_ns: u64,
    pixels: Vec<u8>,
    count: usize,
}

impl Frames {
    fn frame(&self, i: usize) -> Frame<'_> {
        let n = self.width as usize * self.height as usize;
        let t = i as u64 * self.period_ns;
        Frame::new_checked(
            i,
            t,
            self.width,
            self.height,
            self.width,
            &self.pixels[i * n..(i + 1) * n],
        )
        .expect("frame fits its buffer")
    }

    fn pixel_count(&self) -> f64 {
        self.width as f64 * self.height as f64 * self.count as f64
    }
}

/// One timed stage.
struct Stage {
    name: String,
    best: Duration,
}

fn time_passes(passes: usize, mut f: impl FnMut()) -> Duration {
    let mut best = Duration::MAX;
    for _ in 0..passes.max(1) {
        let t0 = Instant::now();
        f();
        best = best.min(t0.elapsed());
    }
    best
}

/// One sequential read of every byte: the maximum, in 64-byte spans like the labeller's skip.
fn read_bound(pixels: &[u8]) -> u8 {
    let mut chunks = pixels.chunks_exact(64);
    let mut acc = [0u8; 64];
    for c in &mut chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = (*a).max(v);
        }
    }
    let tail = chunks.remainder().iter().fold(0u8, |m, &v| m.max(v));
    acc.iter().fold(tail, |m, &v| m.max(v))
}

fn render(a: &Args) -> Result<Frames> {
    let lighting = if a.night {
        Lighting::Night
    } else {
        Lighting::Day
    };
    let mut sc = Scenario::drive(lighting);
    let (w, h) = a.size;
    let scale = f64::from(w) / f64::from(sc.camera.width);
    sc.camera.focal_px *= scale;
    sc.camera.width = w;
    sc.camera.height = h;
    let sim = Simulator::new(sc, a.seed).context("building the simulated drive")?;
    if a.frames == 0 {
        bail!("--frames must be at least 1");
    }
    let total = sim.frame_count();
    let start = a.start.min(total.saturating_sub(a.frames));
    let count = a.frames.min(total - start);
    let n = w as usize * h as usize;
    let mut pixels = vec![0u8; n * count];
    pixels.par_chunks_mut(n).enumerate().for_each(|(i, buf)| {
        sim.render(start + i, buf);
    });
    let period_ns = sim
        .frame_time_ns(1)
        .saturating_sub(sim.frame_time_ns(0))
        .max(1);
    Ok(Frames {
        width: w,
        height: h,
        period_ns,
        pixels,
        count,
    })
}

fn modes(m: ModeArg) -> Vec<Mode> {
    match m {
        ModeArg::Paper => vec![Mode::Paper],
        ModeArg::Robust => vec![Mode::Robust],
        ModeArg::Both => vec![Mode::Paper, Mode::Robust],
    }
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Paper => "paper",
        Mode::Robust => "robust",
    }
}

/// The 1-minute load average (Linux), to tell whether other work shared the cores.
fn load_average() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Runs `irbeacon bench`.
pub fn run(a: Args) -> Result<ExitCode> {
    if let Some(seconds) = a.soak {
        return soak::run(&a, seconds);
    }
    let load_before = load_average();
    let t0 = Instant::now();
    let frames = render(&a)?;
    eprintln!(
        "rendered {} frames of {}x{} ({} drive, seed {}) in {:.1} s",
        frames.count,
        frames.width,
        frames.height,
        if a.night { "night" } else { "day" },
        a.seed,
        t0.elapsed().as_secs_f64()
    );
    let ids: Vec<Id> = PAPER_IDS
        .iter()
        .map(|s| Id::parse(s))
        .collect::<Result<_, _>>()?;
    let passes = a.passes;
    let mut stages: Vec<Stage> = Vec::new();

    let mut sink = 0u8;
    let read = time_passes(passes, || {
        sink ^= read_bound(std::hint::black_box(&frames.pixels))
    });
    stages.push(Stage {
        name: "memory read (1 thread)".into(),
        best: read,
    });
    let threads = a.threads.max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker threads")?;
    let read_mt = if threads > 1 {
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
        });
        Some(d)
    } else {
        None
    };

    let mut our_paper_fps = None;
    let mut detections = Vec::new();
    for mode in modes(a.mode) {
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
        });
        let mut n_det = 0u64;
        let d = time_passes(passes, || {
            let mut dec = Decoder::new(cfg.clone(), &ids).expect("preset configuration is valid");
            for i in 0..frames.count {
                dec.process(&frames.frame(i));
            }
            n_det = dec.report("bench").detections;
        });
        detections.push((m, n_det));
        stages.push(Stage {
            name: format!("{m}: whole pipeline"),
            best: d,
        });
        if mode == Mode::Paper {
            our_paper_fps = Some(frames.count as f64 / d.as_secs_f64());
        }
    }
    std::hint::black_box(sink);

    println!(
        "irbeacon bench: {} frames {}x{}, {} passes per stage (fastest shown), {} threads for the parallel read",
        frames.count, frames.width, frames.height, passes, threads
    );
    println!(
        "{:<52} {:>10} {:>9} {:>9}",
        "stage", "frames/s", "ns/px", "x read"
    );
    for s in &stages {
        let secs = s.best.as_secs_f64();
        let bound = if s.name.contains("threads") {
            read_mt.unwrap_or(read)
        } else {
            read
        };
        println!(
            "{:<52} {:>10.1} {:>9.3} {:>9.2}",
            s.name,
            frames.count as f64 / secs,
            secs * 1e9 / frames.pixel_count(),
            secs / bound.as_secs_f64()
        );
    }
    if let (Some(b), Some(e)) = (load_before, load_average()) {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        println!(
            "load average {b:.2} before, {e:.2} after, on {cores} cores{}",
            if b.max(e) > 0.5 {
                " (other work shared the machine: rerun to confirm)"
            } else {
                ""
            }
        );
    }
    for (m, n) in &detections {
        println!("{m}: {n} detections in {} frames", frames.count);
    }
    if a.peer {
        match run_peer(&a, &frames, &ids) {
            Ok(p) => {
                println!(
                    "OpenCV peer (refdecode.py): processing {:.1} frames/s, including reading {:.1} frames/s, {} detections",
                    p.processing_fps, p.total_fps, p.detections
                );
                println!(
                    "irbeacon paper mode reading the same MCAP: {:.1} frames/s, {} detections",
                    p.ours_mcap_fps, p.ours_mcap_detections
                );
                if let Some(ours) = our_paper_fps {
                    println!(
                        "ratio (paper pipeline / peer processing, both single-threaded): {:.1}x",
                        ours / p.processing_fps
                    );
                }
                println!(
                    "ratio (including reading the MCAP): {:.1}x",
                    p.ours_mcap_fps / p.total_fps
                );
            }
            Err(e) => println!("OpenCV peer skipped: {e:#}"),
        }
    }
    Ok(ExitCode::SUCCESS)
}

struct PeerResult {
    processing_fps: f64,
    total_fps: f64,
    detections: u64,
    ours_mcap_fps: f64,
    ours_mcap_detections: u64,
}

/// The repository's `shared` folder (beside the checkout, as CI lays it out).
fn shared_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared")
}

/// A Python with the peer's requirements: `venv` if it already imports them, else a new
/// virtual environment created there with pip.
pub fn peer_python(venv: &Path, requirements: &Path) -> Result<PathBuf> {
    let python = venv.join("bin/python");
    let ready = |p: &Path| {
        Command::new(p)
            .args(["-c", "import cv2, numpy, mcap, zstandard, lz4"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if python.exists() && ready(&python) {
        return Ok(python);
    }
    eprintln!(
        "creating a Python virtual environment for the OpenCV peer in {} (pip install -r {})",
        venv.display(),
        requirements.display()
    );
    let out = Command::new("python3")
        .args(["-m", "venv"])
        .arg(venv)
        .output()
        .context("running python3 -m venv (is python3 installed?)")?;
    if !out.status.success() {
        bail!(
            "python3 -m venv failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let out = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "--disable-pip-version-check", "-r"])
        .arg(requirements)
        .output()
        .context("running pip in the new virtual environment")?;
    if !out.status.success() {
        bail!(
            "pip install failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    if !ready(&python) {
        bail!(
            "{} still cannot import cv2/numpy/mcap after pip install",
            python.display()
        );
    }
    Ok(python)
}

fn run_peer(a: &Args, frames: &Frames, ids: &[Id]) -> Result<PeerResult> {
    let script = a
        .peer_script
        .clone()
        .unwrap_or_else(|| shared_dir().join("bench/refdecode.py"));
    if !script.is_file() {
        bail!("peer script {} not found", script.display());
    }
    let requirements = script.with_file_name("requirements.txt");
    let venv = a
        .peer_venv
        .clone()
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/peer-venv"));
    let python = peer_python(&venv, &requirements)?;

    let dir = std::env::temp_dir().join(format!("irbeacon-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let result = peer_in(&python, &script, &dir, frames, ids);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn peer_in(
    python: &Path,
    script: &Path,
    dir: &Path,
    frames: &Frames,
    ids: &[Id],
) -> Result<PeerResult> {
    let mcap = dir.join("frames.mcap");
    let opts = WriterOptions {
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let mut w = CaptureWriter::create(&mcap, &opts)?;
    for i in 0..frames.count {
        let f = frames.frame(i);
        w.write_frame(f.t_ns, f.width, f.height, f.step, f.data)?;
    }
    w.finish()?;

    // Ours on the same file, reading included (single-threaded).
    let t0 = Instant::now();
    let cap = McapCapture::open(&mcap, &OpenOptions::default())?;
    let mut dec = Decoder::new(DecoderConfig::paper(), ids)?;
    let mut src = cap.frames();
    while let Some(f) = src.next_frame() {
        dec.process(&f?);
    }
    let ours_mcap_fps = frames.count as f64 / t0.elapsed().as_secs_f64();
    let ours_mcap_detections = dec.report("frames.mcap").detections;

    let json = dir.join("peer.json");
    let id_list: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
    eprintln!("running the OpenCV peer on {} frames", frames.count);
    let out = Command::new(python)
        .arg(script)
        .arg("decode")
        .arg(&mcap)
        .args(["--ids", &id_list.join(","), "--quiet", "--json"])
        .arg(&json)
        .output()
        .with_context(|| format!("running {}", script.display()))?;
    if !out.status.success() {
        bail!(
            "the peer failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text =
        std::fs::read_to_string(&json).with_context(|| format!("reading {}", json.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).context("parsing the peer's report")?;
    let num = |p: &str| {
        v.pointer(p)
            .and_then(serde_json::Value::as_f64)
            .with_context(|| format!("peer report lacks {p}"))
    };
    Ok(PeerResult {
        processing_fps: num("/timing/processing_fps")?,
        total_fps: num("/timing/total_fps")?,
        detections: num("/detections")? as u64,
        ours_mcap_fps,
        ours_mcap_detections,
    })
}
