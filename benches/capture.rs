//! Reading MCAP captures frame by frame: uncompressed, lz4 and zstd chunks.
//!
//! `cargo bench --bench capture` (throughput in pixel bytes). The capture holds 40 consecutive
//! 1600x1200 frames of the simulated paper drive (day); each iteration opens the file and
//! reads every frame, touching every pixel row once (the decoder's labelling does the same).

use std::hint::black_box;

use beacon_capture::{
    CaptureWriter, Compression, FrameSource, McapCapture, OpenOptions, WriterOptions,
};
use beacon_sim::{Lighting, Scenario, Simulator};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

const FRAMES: usize = 40;
const START: usize = 600;

fn bench_read(c: &mut Criterion) {
    let sim = Simulator::new(Scenario::drive(Lighting::Day), 1).expect("preset is valid");
    let (w, h) = (sim.width(), sim.height());
    let mut buf = vec![0u8; w as usize * h as usize];
    let dir = tempfile::tempdir().expect("temporary folder");
    let mut files = Vec::new();
    for (name, compression) in [
        ("none", Compression::None),
        ("lz4", Compression::Lz4),
        ("zstd", Compression::Zstd),
    ] {
        let path = dir.path().join(format!("{name}.mcap"));
        let opts = WriterOptions {
            compression,
            ..WriterOptions::default()
        };
        let mut wr = CaptureWriter::create(&path, &opts).expect("create capture");
        for i in START..START + FRAMES {
            sim.render(i, &mut buf);
            wr.write_frame(sim.frame_time_ns(i), w, h, w, &buf)
                .expect("write frame");
        }
        wr.finish().expect("finish capture");
        files.push((name, path));
    }
    let mut g = c.benchmark_group("mcap_read");
    g.throughput(Throughput::Bytes(
        FRAMES as u64 * u64::from(w) * u64::from(h),
    ));
    g.sample_size(10);
    for (name, path) in &files {
        g.bench_function(BenchmarkId::from_parameter(name), |b| {
            b.iter(|| {
                let cap = McapCapture::open(path, &OpenOptions::default()).expect("open capture");
                let mut frames = cap.frames();
                let mut acc = 0u8;
                let mut n = 0usize;
                while let Some(f) = frames.next_frame() {
                    let f = f.expect("frame reads");
                    for row in f.rows() {
                        acc = row.iter().fold(acc, |m, &v| m.max(v));
                    }
                    n += 1;
                }
                assert_eq!(n, FRAMES);
                black_box(acc)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_read);
criterion_main!(benches);
