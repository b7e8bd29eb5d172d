//! Reading MCAP captures frame by frame: uncompressed, lz4 and zstd chunks, 16-bit frames, and
//! the header-only pass of `irbeacon info`.
//!
//! `cargo bench --bench capture` (throughput in 8-bit pixel bytes). The capture holds 40
//! consecutive 1600x1200 frames of the simulated paper drive (day); each iteration opens the
//! file and reads every frame, touching every pixel row once (the decoder's labelling does the
//! same). `mono16` stores the same frames as 12-bit values in `mono16` (scaled back to 8 bit
//! while reading); `headers` reads only the frame headers of the uncompressed file.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::path::Path;

use beacon_capture::{
    encode_image, schemas::IMAGE_MSG_DEF, CaptureWriter, Compression, FrameSource, McapCapture,
    OpenOptions, WriterOptions, DEFAULT_IMAGE_TOPIC, IMAGE_SCHEMA_NAME,
};
use beacon_sim::{Lighting, Scenario, Simulator};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

const FRAMES: usize = 40;
const START: usize = 600;

/// Writes `frames` (8-bit, `w` x `h`) as 12-bit `mono16` images, uncompressed.
fn write_mono16(path: &Path, frames: &[(u64, Vec<u8>)], w: u32, h: u32) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).expect("create capture"));
    let mut wr = mcap::WriteOptions::new()
        .compression(None)
        .create(file)
        .expect("start capture");
    let schema = wr
        .add_schema(IMAGE_SCHEMA_NAME, "ros2msg", IMAGE_MSG_DEF.as_bytes())
        .expect("schema");
    let ch = wr
        .add_channel(schema, DEFAULT_IMAGE_TOPIC, "cdr", &BTreeMap::new())
        .expect("channel");
    let (mut px, mut msg) = (Vec::new(), Vec::new());
    for (k, (t, frame)) in frames.iter().enumerate() {
        px.clear();
        px.extend(
            frame
                .iter()
                .flat_map(|&v| (u16::from(v) << 4).to_le_bytes()),
        );
        encode_image(&mut msg, *t, "cam", h, w, "mono16", 2 * w, &px).unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: k as u32,
            log_time: *t,
            publish_time: *t,
        };
        wr.write_to_known_channel(&header, &msg)
            .expect("write frame");
    }
    wr.finish().expect("finish capture");
}

fn bench_read(c: &mut Criterion) {
    let sim = Simulator::new(Scenario::drive(Lighting::Day), 1).expect("preset is valid");
    let (w, h) = (sim.width(), sim.height());
    let frames: Vec<(u64, Vec<u8>)> = (START..START + FRAMES)
        .map(|i| {
            let mut buf = vec![0u8; w as usize * h as usize];
            sim.render(i, &mut buf);
            (sim.frame_time_ns(i), buf)
        })
        .collect();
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
        for (t, buf) in &frames {
            wr.write_frame(*t, w, h, w, buf).expect("write frame");
        }
        wr.finish().expect("finish capture");
        files.push((name, path));
    }
    let mono16 = dir.path().join("mono16.mcap");
    write_mono16(&mono16, &frames, w, h);
    files.push(("mono16", mono16));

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
    g.bench_function(BenchmarkId::from_parameter("headers"), |b| {
        b.iter(|| {
            let cap =
                McapCapture::open(&files[0].1, &OpenOptions::default()).expect("open capture");
            let n = cap.frame_headers().filter(Result::is_ok).count();
            assert_eq!(n, FRAMES);
            black_box(n)
        })
    });
    g.finish();
}

criterion_group!(benches, bench_read);
criterion_main!(benches);
