//! Decoder stages per frame, single-threaded: threshold + labelling (day, night, many small
//! blobs), moments and Hu invariants per blob, detection per frame
//! (label, tests and orientation) in both modes, the tracking step with 10 and 100 tracks,
//! Schmitt decoding, and the whole pipeline in both modes.
//!
//! `cargo bench --bench pipeline` (throughput in bytes = pixels, or elements = blobs / frames).
//! Frames are 1600x1200 consecutive frames of the simulated paper drive, six seconds in.

use std::hint::black_box;

use beacon_capture::Frame;
use beacon_core::{Id, SchmittDecoder, SchmittParams, PAPER_IDS};
use beacon_sim::{Lighting, Scenario, Simulator};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use host_decoder::detect::Detector;
use host_decoder::label::Labeller;
use host_decoder::moments::{match_shapes_i1, Moments};
use host_decoder::pipeline::{Decoder, DecoderConfig};
use host_decoder::reference::{Reference, ReferenceParams};

const W: u32 = 1600;
const H: u32 = 1200;
const FRAMES: usize = 8;
const START: usize = 600;
const PERIOD_NS: u64 = 10_000_000;

/// Consecutive frames of the drive.
fn drive(lighting: Lighting) -> Vec<Vec<u8>> {
    let sim = Simulator::new(Scenario::drive(lighting), 1).expect("preset is valid");
    assert_eq!((sim.width(), sim.height()), (W, H));
    (START..START + FRAMES)
        .map(|i| {
            let mut buf = vec![0u8; (W * H) as usize];
            sim.render(i, &mut buf);
            buf
        })
        .collect()
}

/// A worst case for labelling: dark background with one bright pixel in eight, some touching.
fn speckle() -> Vec<u8> {
    let mut state = 0x1234_5678u32;
    (0..W * H)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            if state.is_multiple_of(8) {
                64 + (state >> 24) as u8 % 128
            } else {
                (state >> 28) as u8 % 4
            }
        })
        .collect()
}

/// A dark frame with `n` reference-shaped beacons on a grid, showing symbol `1` or its mirror
/// image `0` depending on `phase` (so the bit decoders see transitions).
fn beacons(n: usize, phase: usize) -> Vec<u8> {
    let r = Reference::render(&ReferenceParams::default());
    let mut px = vec![2u8; (W * H) as usize];
    let cols = 20usize;
    for k in 0..n {
        let (gx, gy) = (k % cols, k / cols);
        let (x0, y0) = (40 + gx * 75, 40 + gy * 110);
        let one = (k + phase / 7).is_multiple_of(2);
        for y in 0..r.height {
            for x in 0..r.width {
                let sx = if one { x } else { r.width - 1 - x };
                let v = r.pixels[y * r.width + sx];
                let p = &mut px[(y0 + y) * W as usize + x0 + x];
                *p = (*p).max(v);
            }
        }
    }
    px
}

fn frame(i: usize, px: &[u8]) -> Frame<'_> {
    Frame::new_checked(i, i as u64 * PERIOD_NS, W, H, W, px).expect("frame fits")
}

fn ids() -> Vec<Id> {
    PAPER_IDS
        .iter()
        .map(|s| Id::parse(s).expect("paper id"))
        .collect()
}

fn bench_label(c: &mut Criterion) {
    let mut g = c.benchmark_group("label");
    g.throughput(Throughput::Bytes(u64::from(W * H)));
    g.sample_size(20);
    let cases = [
        ("day", drive(Lighting::Day)),
        ("night", drive(Lighting::Night)),
        ("speckle", vec![speckle()]),
    ];
    for (name, frames) in &cases {
        let mut lab = Labeller::new();
        let mut i = 0usize;
        g.bench_function(BenchmarkId::new("one_thread", name), |b| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                black_box(lab.label(&frame(i, &frames[i]), 5).len())
            })
        });
    }
    g.finish();
}

fn bench_moments(c: &mut Criterion) {
    let frames = drive(Lighting::Day);
    let f = frame(0, &frames[0]);
    let mut lab = Labeller::new();
    let blobs: Vec<_> = lab
        .label(&f, 5)
        .iter()
        .filter(|b| (3..=400).contains(&b.box_area()))
        .copied()
        .collect();
    assert!(!blobs.is_empty(), "the day frame has candidate blobs");
    let reference = Reference::default();
    let mut g = c.benchmark_group("moments");
    g.throughput(Throughput::Elements(blobs.len() as u64));
    g.bench_function("moments_hu_match_per_blob", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for blob in &blobs {
                let start = blob.y0 as usize * W as usize + blob.x0 as usize;
                let m = Moments::of_patch(
                    &f.data[start..],
                    blob.width() as usize,
                    blob.height() as usize,
                    W as usize,
                );
                acc += match_shapes_i1(&m.hu(), &reference.hu) + m.orientation();
            }
            black_box(acc)
        })
    });
    g.finish();
}

fn bench_detect(c: &mut Criterion) {
    let mut g = c.benchmark_group("detect");
    g.throughput(Throughput::Bytes(u64::from(W * H)));
    g.sample_size(20);
    for (light, frames) in [
        ("day", drive(Lighting::Day)),
        ("night", drive(Lighting::Night)),
    ] {
        for (mode, cfg) in [
            ("paper", DecoderConfig::paper()),
            ("robust", DecoderConfig::robust()),
        ] {
            let mut det = Detector::new(cfg.detect_params(), Reference::default());
            det.set_keep_rejected(false);
            let mut i = 0usize;
            g.bench_function(BenchmarkId::new(mode, light), |b| {
                b.iter(|| {
                    i += 1;
                    black_box(det.detect(&frame(i, &frames[i % frames.len()])).len())
                })
            });
        }
    }
    g.finish();
}

fn bench_tracking(c: &mut Criterion) {
    let mut g = c.benchmark_group("tracking");
    g.throughput(Throughput::Elements(1));
    g.sample_size(20);
    let ids = ids();
    for n in [10usize, 100] {
        // Two frames per symbol phase, 14 phases: every track sees transitions.
        let frames: Vec<Vec<u8>> = (0..28).map(|p| beacons(n, p / 2 * 7)).collect();
        let mut dec = Decoder::new(DecoderConfig::paper(), &ids).expect("paper config");
        let found = dec.process(&frame(0, &frames[0])).detections;
        assert_eq!(found, n, "every drawn beacon is detected");
        let mut i = 1usize;
        g.bench_function(BenchmarkId::new("paper_frame_with_tracks", n), |b| {
            b.iter(|| {
                i += 1;
                black_box(dec.process(&frame(i, &frames[i % frames.len()])))
            })
        });
    }
    g.finish();
}

fn bench_schmitt(c: &mut Criterion) {
    let mut g = c.benchmark_group("schmitt");
    g.throughput(Throughput::Elements(1));
    let mut dec = SchmittDecoder::new(SchmittParams::default()).expect("default parameters");
    let mut t = 0u64;
    let mut bits = 0u64;
    g.bench_function("push_per_frame", |b| {
        b.iter(|| {
            t += PERIOD_NS;
            // 70 ms bits at 10 ms frames: the estimate flips every seven frames.
            let est = !(t / 70_000_000).is_multiple_of(3);
            dec.push(t, black_box(est), |_| bits += 1);
        })
    });
    black_box(bits);
    g.finish();
}

fn bench_pipeline(c: &mut Criterion) {
    let mut g = c.benchmark_group("pipeline");
    g.throughput(Throughput::Bytes(u64::from(W * H)));
    g.sample_size(20);
    let ids = ids();
    for (light, frames) in [
        ("day", drive(Lighting::Day)),
        ("night", drive(Lighting::Night)),
    ] {
        for (mode, cfg) in [
            ("paper", DecoderConfig::paper()),
            ("robust", DecoderConfig::robust()),
        ] {
            let mut dec = Decoder::new(cfg, &ids).expect("preset config");
            let mut i = 0usize;
            g.bench_function(BenchmarkId::new(mode, light), |b| {
                b.iter(|| {
                    i += 1;
                    black_box(dec.process(&frame(i, &frames[i % frames.len()])))
                })
            });
        }
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_label,
    bench_moments,
    bench_detect,
    bench_tracking,
    bench_schmitt,
    bench_pipeline
);
criterion_main!(benches);
