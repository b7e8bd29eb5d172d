//! `irbeacon bench --latency`: how long a live decode takes from a frame coming in to its
//! events going out (issue 14), on one thread.
//!
//! The rendered frames of the drive (`--frames` of them from `--start`, `--size`, day unless
//! `--night`) are read back to back from an in-memory byte stream by the same reader as
//! `decode -` ([`RawFrames`], at 100 Hz, so frame times advance), `--latency-frames` of
//! them (the rendered ones cycled). Each frame's latency runs from the reader starting on
//! the frame (its bytes copied into the frame buffer) through `Decoder::process` to the
//! frame's events written as JSON Lines (contracts §4) and flushed to a sink: what
//! `decode - --events` does per frame, less the pipe and the disk. Every frame counts, the
//! first ones (cold caches, first allocations) too. The target is a p99 under one frame period
//! (10 ms at 100 Hz).

use std::io::{Read, Write};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use beacon_capture::{FrameSource, RawFrames};
use host_decoder::pipeline::{Decoder, DecoderConfig, Mode};

use super::{render, Args};

/// Frame period of the live stream: 100 Hz.
const PERIOD_NS: u64 = 10_000_000;

/// The rendered frames as an endless byte stream (what a camera pipe delivers).
struct Cycle<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Read for Cycle<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(self.data.len() - self.pos);
        buf[..n].copy_from_slice(&self.data[self.pos..self.pos + n]);
        self.pos = (self.pos + n) % self.data.len();
        Ok(n)
    }
}

/// The `q` quantile (0..=1) of sorted `v`, nearest rank.
fn quantile(v: &[u64], q: f64) -> u64 {
    if v.is_empty() {
        return 0;
    }
    let rank = (q * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

fn ms(ns: u64) -> f64 {
    ns as f64 * 1e-6
}

/// `p50 .. ms, p99 .. ms, max .. ms` of unsorted latencies.
fn summary(mut v: Vec<u64>) -> String {
    v.sort_unstable();
    format!(
        "p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        ms(quantile(&v, 0.5)),
        ms(quantile(&v, 0.99)),
        ms(v.last().copied().unwrap_or(0))
    )
}

/// Runs the latency bench for every mode of `--mode`; fails (exit 1) when a p99 is over
/// the frame period.
pub fn run(a: &Args, out: &mut dyn Write) -> Result<ExitCode> {
    if a.latency_frames == 0 {
        bail!("--latency-frames must be at least 1");
    }
    let frames = render(a)?;
    let ids = beacon_eval::paper::ids();
    let n = frames.width as usize * frames.height as usize;
    // The decode runs on this thread alone; nothing else of the bench runs meanwhile.
    let mut all_ok = true;
    for mode in a.mode.modes() {
        let name = match mode {
            Mode::Paper => "paper",
            Mode::Robust => "robust",
        };
        let mut dec = Decoder::new(DecoderConfig::for_mode(mode), &ids)?;
        let mut stream = RawFrames::new(
            Cycle {
                data: &frames.pixels[..frames.count * n],
                pos: 0,
            },
            Path::new("rendered frames"),
            frames.width,
            frames.height,
            1e9 / PERIOD_NS as f64,
        );
        let mut lat = Vec::with_capacity(a.latency_frames);
        let mut with_events = Vec::new();
        let mut events = 0usize;
        let mut line = Vec::with_capacity(4096);
        let mut sink = std::io::sink();
        let start = Instant::now();
        for _ in 0..a.latency_frames {
            let t0 = Instant::now();
            let frame = stream
                .next_frame()
                .context("the frame stream ended")?
                .context("reading a rendered frame")?;
            dec.process(&frame);
            let ev = dec.events();
            if !ev.is_empty() {
                line.clear();
                for e in ev {
                    serde_json::to_writer(&mut line, e)?;
                    line.push(b'\n');
                }
                sink.write_all(&line)?;
                sink.flush()?;
            }
            let dt = t0.elapsed().as_nanos() as u64;
            lat.push(dt);
            if !ev.is_empty() {
                events += ev.len();
                with_events.push(dt);
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let over = lat.iter().filter(|&&d| d > PERIOD_NS).count();
        let mut sorted = lat.clone();
        sorted.sort_unstable();
        let p99 = quantile(&sorted, 0.99);
        let ok = p99 < PERIOD_NS;
        all_ok &= ok;
        writeln!(
            out,
            "latency {}: {} frames of {}x{}, one thread, frame in -> events out: {}; {} over \
             the {:.0} ms frame period; {} frames with {events} events: {}; {:.0} frames/s",
            name,
            lat.len(),
            frames.width,
            frames.height,
            summary(lat),
            over,
            ms(PERIOD_NS),
            with_events.len(),
            if with_events.is_empty() {
                "-".to_string()
            } else {
                summary(with_events)
            },
            a.latency_frames as f64 / wall.max(1e-9)
        )?;
        writeln!(
            out,
            "latency {}: target p99 < {:.0} ms: {}",
            name,
            ms(PERIOD_NS),
            if ok { "PASS" } else { "FAIL" }
        )?;
    }
    Ok(if all_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(quantile(&v, 0.5), 50);
        assert_eq!(quantile(&v, 0.99), 99);
        assert_eq!(quantile(&v, 1.0), 100);
        assert_eq!(quantile(&[7], 0.99), 7);
        assert_eq!(quantile(&[], 0.5), 0);
    }

    #[test]
    fn the_cycle_repeats_the_frames_endlessly() {
        let data = [1u8, 2, 3];
        let mut c = Cycle {
            data: &data,
            pos: 0,
        };
        let mut buf = [0u8; 2];
        let mut got = Vec::new();
        for _ in 0..4 {
            let n = c.read(&mut buf).unwrap();
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, [1, 2, 3, 1, 2, 3]);
    }
}
