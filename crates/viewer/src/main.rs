//! `viewer`: the irbeacon inspection viewer (or `--screenshot` to render one frame to a PNG).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use beacon_capture::OpenOptions;
use clap::Parser;
use host_decoder::args::DecoderArgs;
use viewer::{ViewerApp, ViewerOptions};

/// Inspect a capture: frames, proposals, detections, tracks and the decoder's state over time.
#[derive(Debug, Parser)]
#[command(name = "viewer", version)]
struct Cli {
    /// Capture to open (MCAP file or frame folder).
    capture: PathBuf,
    /// Decode report (`irbeacon decode --json`) whose tracks to show.
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// Image topic (MCAP).
    #[arg(long)]
    topic: Option<String>,
    /// Show the frames before the cut of a truncated MCAP file instead of refusing it.
    #[arg(long)]
    allow_truncated: bool,
    /// Frame rate of a frame folder.
    #[arg(long)]
    fps: Option<f64>,
    /// The decoder's options, as `irbeacon decode` takes them (so the viewer decodes as the
    /// decode it inspects did).
    #[command(flatten)]
    decoder: DecoderArgs,
    /// Frame to show first.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Track to select first.
    #[arg(long)]
    track: Option<u64>,
    /// List only tracks that were recognised at least once.
    #[arg(long)]
    recognised_only: bool,
    /// Initial zoom (screen pixels per image pixel; default: the whole frame).
    #[arg(long)]
    zoom: Option<f32>,
    /// Image point at the centre of the view, X,Y (with `--zoom`; default: the frame's centre).
    #[arg(long, value_parser = parse_point, requires = "zoom")]
    center: Option<[f64; 2]>,
    /// Render the frame with overlays to this PNG and exit (no window).
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// Size of the screenshot, WIDTHxHEIGHT.
    #[arg(long, default_value = "1600x1000", value_parser = parse_size)]
    size: [f32; 2],
    /// Measure seeking instead of opening a window: decode the capture forward as the viewer
    /// does (timeline and checkpoints), then time random seeks over it and print the times and
    /// the memory.
    #[arg(long, conflicts_with = "screenshot")]
    bench_seek: bool,
    /// Seeks the seek bench times.
    #[arg(long, default_value_t = 200, requires = "bench_seek")]
    seeks: usize,
    /// Frames between checkpoints in the seek bench from the start (default: the viewer's
    /// 100; a larger spacing measures the seeks of a longer recording, whose store has thinned
    /// to it).
    #[arg(long, requires = "bench_seek")]
    checkpoint_every: Option<usize>,
}

fn parse_size(s: &str) -> Result<[f32; 2], String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("'{s}' is not WIDTHxHEIGHT"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|&n| (64..=8192).contains(&n))
            .map(|n| n as f32)
    };
    match (p(w), p(h)) {
        (Some(w), Some(h)) => Ok([w, h]),
        _ => Err(format!(
            "'{s}': width and height must be whole numbers from 64 to 8192"
        )),
    }
}

fn parse_point(s: &str) -> Result<[f64; 2], String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("'{s}' is not X,Y"))?;
    let p = |v: &str| v.trim().parse::<f64>().ok().filter(|v| v.is_finite());
    match (p(x), p(y)) {
        (Some(x), Some(y)) => Ok([x, y]),
        _ => Err(format!("'{s}': X and Y must be numbers")),
    }
}

fn run(cli: Cli) -> Result<ExitCode> {
    let decoder = cli.decoder.config()?;
    let opts = ViewerOptions {
        capture: cli.capture,
        report: cli.report,
        open: OpenOptions {
            topic: cli.topic,
            allow_truncated: cli.allow_truncated,
            fps: cli.fps,
            ..OpenOptions::default()
        },
        ids: Some(cli.decoder.ids_for(&decoder)?),
        decoder,
        frame: cli.frame,
        track: cli.track,
        recognised_only: cli.recognised_only,
        view: cli.zoom.map(|z| (z, cli.center)),
    };
    if let Some(zoom) = cli.zoom {
        anyhow::ensure!(
            zoom.is_finite() && zoom > 0.0,
            "--zoom {zoom}: must be a positive number"
        );
    }
    if cli.bench_seek {
        return bench_seek(&opts, cli.seeks, cli.checkpoint_every);
    }
    if let Some(out) = cli.screenshot {
        let app = ViewerApp::open(&opts, None);
        if let Some(e) = app.error() {
            anyhow::bail!("{e}");
        }
        if let Some(n) = app
            .capture()
            .map(|c| c.frame_count)
            .filter(|&n| opts.frame >= n)
        {
            anyhow::bail!("--frame {}: the capture has {n} frames", opts.frame);
        }
        viewer::screenshot::render_png(app, cli.size, &out)
            .with_context(|| format!("screenshot {}", out.display()))?;
        eprintln!("wrote {}", out.display());
        return Ok(ExitCode::SUCCESS);
    }
    let native = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1600.0, 1000.0])
            .with_title("irbeacon viewer"),
        ..Default::default()
    };
    eframe::run_native(
        "irbeacon viewer",
        native,
        Box::new(move |cc| {
            let ctx = cc.egui_ctx.clone();
            let wake: viewer::session::Waker = Arc::new(move || ctx.request_repaint());
            Ok(Box::new(ViewerApp::open(&opts, Some(wake))))
        }),
    )
    .map_err(|e| anyhow::anyhow!("{e}"))
    .context("cannot open the viewer window")?;
    Ok(ExitCode::SUCCESS)
}

/// `--bench-seek`: prints what [`viewer::seek::bench`] measured.
fn bench_seek(opts: &ViewerOptions, seeks: usize, every: Option<usize>) -> Result<ExitCode> {
    let info = viewer::model::CaptureInfo::open(&opts.capture, &opts.open)?;
    let ids = opts
        .ids
        .clone()
        .unwrap_or_else(|| viewer::app::default_ids(&info, Vec::new()));
    let cfg = opts.decoder.clone();
    eprintln!(
        "decoding {} frames of {} forward ({} mode), then {seeks} seeks",
        info.frame_count,
        opts.capture.display(),
        cfg.mode_name()
    );
    let b = viewer::seek::bench(&info, &cfg, &ids, seeks, every, Some(heap::allocated))?;
    let mib = |b: f64| b / (1u64 << 20) as f64;
    println!(
        "forward decode: {} frames in {:.1} s ({:.2} ms a frame, timeline and checkpoints included)",
        b.frames,
        b.decode_s,
        b.decode_s * 1e3 / b.frames.max(1) as f64
    );
    println!(
        "checkpoints: {} kept, every {} frames, {:.1} MiB in memory and {:.1} MiB on disk together; the last: {:.1} KiB of heap as kept (measured over {} checkpoints) and {:.1} KiB on disk, {:.1} KiB estimated in all, {} live tracks",
        b.checkpoints,
        b.every,
        mib(b.store_bytes as f64),
        mib(b.store_disk as f64),
        b.checkpoint_bytes / 1024.0,
        viewer::seek::CLONES,
        b.spilled_bytes as f64 / 1024.0,
        b.estimated_bytes as f64 / 1024.0,
        b.live_tracks
    );
    if let Some(e) = &b.spill_error {
        println!("checkpoints held in memory, not spilled: {e}");
    }
    println!(
        "timeline: {} frame summaries ({} B each), {} full frame results, {} tracks ({} samples), {:.1} MiB",
        b.held.summaries,
        b.summary_bytes,
        b.held.details,
        b.held.tracks,
        b.held.track_samples,
        mib(b.held.heap_bytes as f64)
    );
    for (name, t) in [("forward", &b.forward), ("backward", &b.backward)] {
        println!(
            "seek {name}: {} seeks, p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
            t.seconds.len(),
            t.quantile(0.5) * 1e3,
            t.quantile(0.99) * 1e3,
            t.quantile(1.0) * 1e3
        );
    }
    println!("frames decoded per seek: at most {}", b.max_decoded);
    if let Some(m) = b.memory {
        println!(
            "process memory: heap {:.1} MiB allocated, resident anonymous {:.1} MiB, resident file pages (the mapped capture) {:.1} MiB, peak resident {:.1} MiB",
            mib(b.heap.unwrap_or(0) as f64),
            mib(m.anon as f64),
            mib(m.file as f64),
            mib(m.peak as f64)
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Counts the heap bytes allocated (for `--bench-seek`'s checkpoint size): the system
/// allocator with one relaxed atomic addition per call.
mod heap {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::sync::atomic::{AtomicUsize, Ordering};

    static ALLOCATED: AtomicUsize = AtomicUsize::new(0);

    struct Counting;

    // SAFETY: every call is passed on to the system allocator unchanged.
    #[allow(unsafe_code)]
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, l: Layout) -> *mut u8 {
            ALLOCATED.fetch_add(l.size(), Ordering::Relaxed);
            // SAFETY: the caller's contract is passed on.
            unsafe { System.alloc(l) }
        }
        unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
            ALLOCATED.fetch_add(l.size(), Ordering::Relaxed);
            // SAFETY: the caller's contract is passed on.
            unsafe { System.alloc_zeroed(l) }
        }
        unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
            ALLOCATED.fetch_sub(l.size(), Ordering::Relaxed);
            // SAFETY: the caller's contract is passed on.
            unsafe { System.dealloc(p, l) }
        }
        unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
            ALLOCATED.fetch_add(new.wrapping_sub(l.size()), Ordering::Relaxed);
            // SAFETY: the caller's contract is passed on.
            unsafe { System.realloc(p, l, new) }
        }
    }

    #[global_allocator]
    static GLOBAL: Counting = Counting;

    /// Heap bytes allocated now.
    pub fn allocated() -> usize {
        ALLOCATED.load(Ordering::Relaxed)
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
