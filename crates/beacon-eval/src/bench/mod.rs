//! Speed of the decoder: every stage timed on simulated frames ([`stages`]), as frames/s,
//! ns/pixel and a ratio to this machine's memory-read bound, and the OpenCV peer on the same
//! frames ([`peer`]).
//!
//! The frames are rendered once (consecutive frames of the paper's drive, so that tracks form
//! as they do on the road) into one buffer ([`Frames`]); each stage then runs over all of them
//! several times and the fastest pass counts. The memory-read bound is one sequential read of
//! the same buffer ([`read_bound`]), the least work any pixel pass must do.

pub mod peer;
pub mod stages;

use std::time::{Duration, Instant};

use beacon_capture::Frame;
use beacon_sim::{Lighting, Scenario, Simulator};
use rayon::prelude::*;

use crate::error::{Error, Result};

/// Which frames to render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOptions {
    /// Frames to render.
    pub frames: usize,
    /// Day or night.
    pub lighting: Lighting,
    /// Image size; the focal length scales with the width, so the scene looks the same.
    pub size: (u32, u32),
    /// First frame of the drive (clamped so that `frames` fit).
    pub start: usize,
    /// Simulator seed.
    pub seed: u64,
}

/// Rendered frames, back to back in one buffer.
#[derive(Debug, Clone)]
pub struct Frames {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Time between frames.
    pub period_ns: u64,
    /// Every pixel of every frame.
    pub pixels: Vec<u8>,
    /// Number of frames.
    pub count: usize,
}

impl Frames {
    /// Renders consecutive frames of the paper's drive (on all cores).
    pub fn render_drive(o: &FrameOptions) -> Result<Frames> {
        if o.frames == 0 {
            return Err(Error::OutOfRange {
                name: "frames",
                value: 0.0,
                range: "1 or more",
            });
        }
        let mut sc = Scenario::drive(o.lighting);
        let (w, h) = o.size;
        let scale = f64::from(w) / f64::from(sc.camera.width);
        sc.camera.focal_px *= scale;
        sc.camera.width = w;
        sc.camera.height = h;
        let sim = Simulator::new(sc, o.seed)?;
        let total = sim.frame_count();
        let start = o.start.min(total.saturating_sub(o.frames));
        let count = o.frames.min(total - start);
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

    /// Frame `i` (`i < count`), stamped `i * period_ns`.
    pub fn frame(&self, i: usize) -> Frame<'_> {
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
        .expect("each frame is a whole width x height slice of the buffer")
    }

    /// Pixels in all frames.
    pub fn pixel_count(&self) -> f64 {
        self.width as f64 * self.height as f64 * self.count as f64
    }
}

/// The fastest of `passes` runs of `f` (at least one).
pub fn time_passes(passes: usize, mut f: impl FnMut()) -> Duration {
    let mut best = Duration::MAX;
    for _ in 0..passes.max(1) {
        let t0 = Instant::now();
        f();
        best = best.min(t0.elapsed());
    }
    best
}

/// One sequential read of every byte: the maximum, in 64-byte spans like the labeller's skip.
pub fn read_bound(pixels: &[u8]) -> u8 {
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

/// The 1-minute load average (Linux), to tell whether other work shared the cores.
pub fn load_average() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_bound_is_the_maximum_of_every_byte() {
        let mut v = vec![3u8; 64 * 5 + 7];
        assert_eq!(read_bound(&v), 3);
        v[64 * 2 + 9] = 200;
        assert_eq!(read_bound(&v), 200);
        v[64 * 5 + 6] = 201;
        assert_eq!(read_bound(&v), 201, "the tail counts");
        assert_eq!(read_bound(&[]), 0);
    }

    #[test]
    fn time_passes_runs_at_least_once_and_keeps_one_pass() {
        let mut n = 0;
        time_passes(0, || n += 1);
        assert_eq!(n, 1);
        let t0 = Instant::now();
        let d = time_passes(3, || n += 1);
        assert_eq!(n, 4);
        assert!(
            d * 3 <= t0.elapsed(),
            "the fastest of three is at most a third of all"
        );
    }

    #[test]
    fn rendered_frames_are_consecutive_slices_of_one_buffer() {
        let o = FrameOptions {
            frames: 3,
            lighting: Lighting::Night,
            size: (160, 120),
            start: 100_000,
            seed: 1,
        };
        let f = Frames::render_drive(&o).unwrap();
        assert_eq!((f.count, f.width, f.height), (3, 160, 120));
        assert_eq!(f.pixels.len(), 3 * 160 * 120);
        assert_eq!(f.frame(2).t_ns, 2 * f.period_ns);
        assert_eq!(f.pixel_count(), 3.0 * 160.0 * 120.0);
        assert!(Frames::render_drive(&FrameOptions { frames: 0, ..o }).is_err());
    }
}
