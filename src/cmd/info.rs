//! `irbeacon info`: what a capture holds (image topic, frames, size, times, pixel checksums).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use beacon_capture::{open_capture, Capture, FrameSource, OpenOptions};
use serde_json::json;

/// Arguments of `irbeacon info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The capture: an MCAP file or a folder of PNG/PGM frames.
    capture: PathBuf,
    /// Image topic (default /camera/image_raw, else the only sensor_msgs/msg/Image channel).
    #[arg(long)]
    topic: Option<String>,
    /// Read the frames before the cut of a truncated MCAP file.
    #[arg(long)]
    allow_truncated: bool,
    /// Frame rate of a folder capture (frames in name order); without it, file names are times.
    #[arg(long)]
    fps: Option<f64>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// What reading every frame found.
#[derive(Debug, Default)]
struct Tally {
    frames: usize,
    size: Option<(u32, u32, u32)>,
    /// Frames whose width, height or step differ from the first frame's.
    size_changes: usize,
    first_t_ns: Option<u64>,
    last_t_ns: Option<u64>,
    pixel_sum: u64,
    first_frame_pixel_sum: Option<u64>,
}

/// Runs the command.
pub fn run(a: Args) -> Result<ExitCode> {
    let opts = OpenOptions {
        topic: a.topic.clone(),
        allow_truncated: a.allow_truncated,
        fps: a.fps,
    };
    let cap = open_capture(&a.capture, &opts).context("cannot open the capture")?;
    let mut t = Tally::default();
    let mut frames = cap.frames();
    while let Some(frame) = frames.next_frame() {
        let f = frame.context("cannot read the capture")?;
        let size = (f.width, f.height, f.step);
        if *t.size.get_or_insert(size) != size {
            t.size_changes += 1;
        }
        let sum = f.pixel_sum();
        t.first_frame_pixel_sum.get_or_insert(sum);
        t.pixel_sum += sum;
        t.first_t_ns.get_or_insert(f.t_ns);
        t.last_t_ns = Some(f.t_ns);
        t.frames += 1;
    }
    drop(frames);

    let (kind, channels, truncated_at) = match &cap {
        Capture::Mcap(m) => {
            let channels: Vec<_> = m
                .channels()
                .iter()
                .map(|c| {
                    json!({
                        "topic": c.topic,
                        "schema": c.schema_name,
                        "schema_encoding": c.schema_encoding,
                        "message_encoding": c.message_encoding,
                        "messages": c.message_count,
                    })
                })
                .collect();
            ("mcap", channels, m.truncated_at())
        }
        Capture::Folder(_) => ("folder", Vec::new(), None),
    };
    let (width, height, step) = t
        .size
        .map_or((None, None, None), |(w, h, s)| (Some(w), Some(h), Some(s)));
    if a.json {
        let report = json!({
            "capture": a.capture.display().to_string(),
            "kind": kind,
            "topic": cap.topic(),
            "frames": t.frames,
            "width": width,
            "height": height,
            "step": step,
            "size_changes": t.size_changes,
            "first_t_ns": t.first_t_ns,
            "last_t_ns": t.last_t_ns,
            "pixel_sum": t.pixel_sum,
            "first_frame_pixel_sum": t.first_frame_pixel_sum,
            "truncated_at": truncated_at,
            "channels": channels,
        });
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }

    let show = |v: Option<u64>| v.map_or("-".to_string(), |v| v.to_string());
    println!("capture: {} ({kind})", a.capture.display());
    if let Some(topic) = cap.topic() {
        println!("image topic: {topic}");
    }
    println!("frames: {}", t.frames);
    match t.size {
        Some((w, h, s)) => println!("size: {w}x{h}, step {s}"),
        None => println!("size: -"),
    }
    if t.size_changes > 0 {
        println!(
            "size changes: {} frames differ from the first frame's size",
            t.size_changes
        );
    }
    println!("first t_ns: {}", show(t.first_t_ns));
    println!("last t_ns: {}", show(t.last_t_ns));
    println!("pixel_sum: {}", t.pixel_sum);
    println!("first-frame pixel_sum: {}", show(t.first_frame_pixel_sum));
    if let Some(at) = truncated_at {
        println!("truncated: records end at byte {at}; frames after the cut are lost");
    }
    if let Capture::Mcap(m) = &cap {
        for c in m.channels().iter().filter(|c| c.topic != m.topic()) {
            let count = c.message_count.map_or("?".to_string(), |n| n.to_string());
            let schema = if c.schema_name.is_empty() {
                "no schema"
            } else {
                c.schema_name.as_str()
            };
            println!(
                "other channel: {} ({schema}, {}, {count} messages)",
                c.topic, c.message_encoding
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
