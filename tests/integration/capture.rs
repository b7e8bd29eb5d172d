//! Captures: the shared conformance fixtures through `irbeacon info` and the library, writer
//! round trips (every compression, padded rows, overlapping chunks), frame folders, and
//! truncated/mutated files that must give errors and never panic.

use std::path::{Path, PathBuf};

use beacon_capture::Error;
use beacon_capture::{
    open_capture, CaptureWriter, Compression, FrameSource, McapCapture, OpenOptions, WriterOptions,
};
use serde_json::Value;

use crate::util::{irbeacon, shared_fixture, stderr, stdout};

const T0: u64 = 1_700_000_000_000_000_000;

/// `irbeacon info --json` of `path` (plus `extra` arguments), which must succeed.
fn info_json(path: &Path, extra: &[&str]) -> Value {
    let p = path.to_str().unwrap();
    let mut args = vec!["info", "--json", p];
    args.extend_from_slice(extra);
    let o = irbeacon(&args);
    assert!(o.status.success(), "info {p} failed: {}", stderr(&o));
    serde_json::from_str(&stdout(&o)).expect("info prints JSON")
}

/// `irbeacon info` of `path` that must fail with exit code 2; returns stderr.
fn info_error(path: &Path, extra: &[&str]) -> String {
    let p = path.to_str().unwrap();
    let mut args = vec!["info", p];
    args.extend_from_slice(extra);
    let o = irbeacon(&args);
    assert_eq!(
        o.status.code(),
        Some(2),
        "info {p} should fail: {}",
        stdout(&o)
    );
    let e = stderr(&o);
    assert!(!e.contains("panicked"), "{e}");
    e
}

fn opts() -> OpenOptions {
    OpenOptions::default()
}

/// Pixel values and times of every frame, read through the library.
#[derive(Debug, PartialEq)]
struct Read {
    t: Vec<u64>,
    rows: Vec<Vec<u8>>,
    sums: Vec<u64>,
}

fn read_all(path: &Path, o: &OpenOptions) -> Result<Read, Error> {
    let cap = open_capture(path, o)?;
    let mut frames = cap.frames();
    let mut r = Read {
        t: Vec::new(),
        rows: Vec::new(),
        sums: Vec::new(),
    };
    while let Some(f) = frames.next_frame() {
        let f = f?;
        r.t.push(f.t_ns);
        r.rows.push(f.rows().flatten().copied().collect());
        r.sums.push(f.pixel_sum());
    }
    Ok(r)
}

#[test]
fn good_fixtures_match_their_readme() {
    // (file, width, height, step, pixel_sum, first-frame pixel_sum) from fixtures/README.md.
    let table = [
        ("plain.mcap", 64, 48, 64, 85560, 8346),
        ("lz4.mcap", 64, 48, 64, 85604, 8553),
        ("zstd.mcap", 64, 48, 64, 86036, 8472),
        ("padded.mcap", 61, 48, 64, 82644, 8203),
    ];
    for (name, w, h, step, sum, first_sum) in table {
        let v = info_json(&shared_fixture(name), &[]);
        assert_eq!(v["topic"], "/camera/image_raw", "{name}");
        assert_eq!(v["frames"], 10, "{name}");
        assert_eq!(
            (v["width"].as_u64(), v["height"].as_u64()),
            (Some(w), Some(h)),
            "{name}"
        );
        assert_eq!(v["step"], step, "{name}");
        assert_eq!(v["first_t_ns"], T0, "{name}");
        assert_eq!(v["last_t_ns"], T0 + 90_000_000, "{name}");
        assert_eq!(v["pixel_sum"], sum, "{name}");
        assert_eq!(v["first_frame_pixel_sum"], first_sum, "{name}");

        let cap = McapCapture::open(&shared_fixture(name), &opts()).unwrap();
        assert_eq!(cap.frame_count(), Some(10));
        let r = read_all(&shared_fixture(name), &opts()).unwrap();
        let expected_t: Vec<u64> = (0..10).map(|i| T0 + i * 10_000_000).collect();
        assert_eq!(r.t, expected_t, "{name}: 10 ms apart, in order");
        assert_eq!(r.sums.iter().sum::<u64>(), sum, "{name}");
    }
}

#[test]
fn info_text_output_names_topic_size_and_sums() {
    let o = irbeacon(&["info", shared_fixture("padded.mcap").to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    for needle in [
        "image topic: /camera/image_raw",
        "frames: 10",
        "size: 61x48, step 64",
        "first t_ns: 1700000000000000000",
        "last t_ns: 1700000000090000000",
        "pixel_sum: 82644",
        "first-frame pixel_sum: 8203",
    ] {
        assert!(out.contains(needle), "missing {needle:?} in:\n{out}");
    }
}

#[test]
fn two_cameras_need_a_topic() {
    let path = shared_fixture("two-cameras.mcap");
    let e = info_error(&path, &[]);
    assert!(
        e.contains("/cam_left/image_raw") && e.contains("/cam_right/image_raw"),
        "{e}"
    );
    assert!(e.contains("--topic"), "{e}");

    let v = info_json(&path, &["--topic", "/cam_right/image_raw"]);
    assert_eq!(v["topic"], "/cam_right/image_raw");
    assert_eq!(v["frames"], 10);
    assert_eq!(v["pixel_sum"], 86193);
    assert!(
        v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c["topic"] == "/cam_left/image_raw"),
        "other channel listed: {v}"
    );

    let e = info_error(&path, &["--topic", "/nope"]);
    assert!(
        e.contains("/nope") && e.contains("/cam_left/image_raw"),
        "{e}"
    );
    match McapCapture::open(&path, &opts()) {
        Err(Error::AmbiguousTopic { candidates, .. }) => {
            assert_eq!(candidates, ["/cam_left/image_raw", "/cam_right/image_raw"])
        }
        other => panic!("expected AmbiguousTopic, got {other:?}"),
    }
}

#[test]
fn rgb8_is_rejected_naming_the_encoding() {
    let e = info_error(&shared_fixture("rgb8.mcap"), &[]);
    assert!(e.contains("`rgb8`") && e.contains("mono8"), "{e}");
    match read_all(&shared_fixture("rgb8.mcap"), &opts()) {
        Err(Error::NotMono8 {
            encoding, index: 0, ..
        }) => assert_eq!(encoding, "rgb8"),
        other => panic!("expected NotMono8, got {other:?}"),
    }
}

#[test]
fn short_data_names_message_4_and_its_time() {
    let path = shared_fixture("short-data.mcap");
    let e = info_error(&path, &[]);
    assert!(
        e.contains("message 4") && e.contains("1700000000040000000"),
        "{e}"
    );
    assert!(e.contains("shorter than step*height"), "{e}");

    let cap = McapCapture::open(&path, &opts()).unwrap();
    let mut frames = cap.frames();
    for i in 0..4 {
        let f = frames.next_frame().unwrap().unwrap();
        assert_eq!((f.index, f.t_ns), (i, T0 + i as u64 * 10_000_000));
    }
    match frames.next_frame() {
        Some(Err(Error::ShortData {
            index: 4,
            t_ns,
            step: 64,
            height: 48,
            len,
            ..
        })) => {
            assert_eq!(t_ns, T0 + 40_000_000);
            assert!(len < 64 * 48);
        }
        other => panic!("expected ShortData at 4, got {other:?}"),
    }
    assert!(
        frames.next_frame().is_none(),
        "a source stops after its first error"
    );
}

#[test]
fn truncated_needs_the_flag_and_then_reads_the_good_part() {
    let path = shared_fixture("truncated.mcap");
    let e = info_error(&path, &[]);
    assert!(
        e.contains("truncated") && e.contains("--allow-truncated"),
        "{e}"
    );
    assert!(matches!(
        McapCapture::open(&path, &opts()),
        Err(Error::Truncated { .. })
    ));

    let v = info_json(&path, &["--allow-truncated"]);
    let n = v["frames"].as_u64().unwrap();
    assert!((1..10).contains(&n), "frames before the cut: {n}");
    assert_eq!(v["first_t_ns"], T0);
    assert!(v["truncated_at"].as_u64().is_some());

    // The frames read are exactly the first frames of the file it was cut from.
    let o = OpenOptions {
        allow_truncated: true,
        ..opts()
    };
    let part = read_all(&path, &o).unwrap();
    let whole = read_all(&shared_fixture("plain.mcap"), &opts()).unwrap();
    assert_eq!(part.t[..], whole.t[..part.t.len()]);
    assert_eq!(part.rows[..], whole.rows[..part.rows.len()]);
}

#[test]
fn not_an_mcap_is_bad_magic() {
    let e = info_error(&shared_fixture("not-an-mcap.bin"), &[]);
    assert!(
        e.contains("not an MCAP file") && e.contains("bad magic"),
        "{e}"
    );
    assert!(matches!(
        McapCapture::open(&shared_fixture("not-an-mcap.bin"), &opts()),
        Err(Error::NotMcap { .. })
    ));
    let e = info_error(Path::new("/definitely/not/here.mcap"), &[]);
    assert!(e.contains("/definitely/not/here.mcap"), "{e}");
}

#[test]
fn a_flipped_pixel_byte_fails_the_chunk_crc() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(shared_fixture("plain.mcap")).unwrap();
    let first = read_all(&shared_fixture("plain.mcap"), &opts()).unwrap();
    // A run of first-frame pixels is found in the file and its middle byte changed.
    let needle = &first.rows[0][1000..1016];
    let at = bytes
        .windows(16)
        .position(|w| w == needle)
        .expect("pixels stored uncompressed");
    bytes[at + 8] ^= 0x40;
    let path = dir.path().join("flipped.mcap");
    std::fs::write(&path, &bytes).unwrap();
    match read_all(&path, &opts()) {
        Err(Error::DamagedChunk {
            index: 0,
            t_ns: T0,
            chunk_error,
        }) => {
            assert!(
                matches!(*chunk_error, Error::BadCrc { what: "chunk", .. }),
                "{chunk_error}"
            )
        }
        other => panic!("expected a chunk CRC error, got {other:?}"),
    }
    let e = info_error(&path, &[]);
    assert!(
        e.contains("image message 0 (t 1700000000000000000 ns)"),
        "{e}"
    );
    assert!(e.contains("bad CRC of chunk at byte"), "{e}");
}

/// A test image whose every pixel depends on frame, row and column; padding bytes are 0xEE so
/// that a reader that leaks padding into rows is caught.
fn test_frame(k: u64, width: u32, height: u32, step: u32) -> Vec<u8> {
    let mut data = vec![0xEE; (step * height) as usize];
    for y in 0..height {
        for x in 0..width {
            let v = (x as u64 * 7 + y as u64 * 13 + k * 31) % 251;
            data[(y * step + x) as usize] = v as u8;
        }
    }
    data
}

fn unpadded(data: &[u8], width: u32, height: u32, step: u32) -> Vec<u8> {
    (0..height)
        .flat_map(|y| &data[(y * step) as usize..(y * step + width) as usize])
        .copied()
        .collect()
}

#[test]
fn round_trip_every_compression_with_padded_rows() {
    let dir = tempfile::tempdir().unwrap();
    // 300x240 with step 304: 72960 bytes a frame, more than one 64 KiB LZ4 block.
    let (w, h, step) = (300, 240, 304);
    for compression in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let path = dir.path().join(format!("{compression:?}.mcap"));
        let wo = WriterOptions {
            compression,
            chunk_size: Some(200_000),
            ..Default::default()
        };
        let mut writer = CaptureWriter::create(&path, &wo).unwrap();
        let times: Vec<u64> = (0..7).map(|k| T0 + k * 10_000_000).collect();
        for (k, &t) in times.iter().enumerate() {
            writer
                .write_frame(t, w, h, step, &test_frame(k as u64, w, h, step))
                .unwrap();
            writer
                .write_ground_truth(t, &format!("{{\"frame\":{k}}}"))
                .unwrap();
            if k % 2 == 0 {
                let ann = beacon_capture::foxglove::messages::ImageAnnotations {
                    timestamp: Some(beacon_capture::foxglove_msgs::timestamp(t)),
                    ..Default::default()
                };
                writer.write_annotations(t, &ann).unwrap();
            }
        }
        writer.finish().unwrap();

        let cap = McapCapture::open(&path, &opts()).unwrap();
        assert_eq!(cap.topic(), "/camera/image_raw");
        assert_eq!(cap.frame_count(), Some(7));
        let mut frames = cap.frames();
        let mut k = 0;
        while let Some(f) = frames.next_frame() {
            let f = f.unwrap();
            assert_eq!(
                (f.index, f.t_ns, f.width, f.height, f.step),
                (k, times[k], w, h, step)
            );
            let expected = test_frame(k as u64, w, h, step);
            assert_eq!(
                f.data,
                &expected[..],
                "{compression:?} frame {k} incl. padding"
            );
            k += 1;
        }
        assert_eq!(k, 7, "{compression:?}");

        let gt = cap.json_messages("/irbeacon/ground_truth").unwrap();
        assert_eq!(gt.len(), 7);
        assert_eq!(gt[3], (times[3], "{\"frame\":3}".to_string()));
        let ann = beacon_capture::ros::read_messages::<
            beacon_capture::foxglove::messages::ImageAnnotations,
        >(&cap, "/irbeacon/annotations")
        .unwrap();
        assert_eq!(ann.len(), 4);
        assert_eq!(ann[1].t_ns, times[2]);
        assert!(matches!(
            cap.json_messages("/nope"),
            Err(Error::MissingTopic { .. })
        ));

        let by_topic = |t: &str| {
            cap.channels()
                .iter()
                .find(|c| c.topic == t)
                .unwrap()
                .clone()
        };
        let img = by_topic("/camera/image_raw");
        assert_eq!(
            (
                img.schema_name.as_str(),
                img.schema_encoding.as_str(),
                img.message_encoding.as_str()
            ),
            ("sensor_msgs/msg/Image", "ros2msg", "cdr")
        );
        let ann = by_topic("/irbeacon/annotations");
        assert_eq!(
            (
                ann.schema_name.as_str(),
                ann.schema_encoding.as_str(),
                ann.message_encoding.as_str()
            ),
            ("foxglove_msgs/msg/ImageAnnotations", "ros2msg", "cdr")
        );
        assert_eq!(by_topic("/irbeacon/ground_truth").message_count, Some(7));

        let v = info_json(&path, &[]);
        let sum: u64 = (0..7)
            .flat_map(|k| unpadded(&test_frame(k, w, h, step), w, h, step))
            .map(u64::from)
            .sum();
        assert_eq!(v["pixel_sum"], sum, "{compression:?}");
        assert_eq!(v["step"], step);
    }
}

#[test]
fn overlapping_chunks_are_read_in_log_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (64, 40);
    for compression in [Compression::None, Compression::Zstd] {
        let path = dir.path().join(format!("overlap-{compression:?}.mcap"));
        // About two frames a chunk; written out of order so that chunk time ranges overlap:
        // [0, 20] [10, 30] [50, 40] [60, 70], with a tie at 70.
        let chunk = Some(2 * u64::from(w * h) + 100);
        let wo = WriterOptions {
            compression,
            chunk_size: chunk,
            ..Default::default()
        };
        let mut writer = CaptureWriter::create(&path, &wo).unwrap();
        let order = [0u64, 20, 10, 30, 50, 40, 60, 70, 70];
        for (k, &ms) in order.iter().enumerate() {
            writer
                .write_frame(ms * 1_000_000, w, h, w, &test_frame(k as u64, w, h, w))
                .unwrap();
        }
        writer.finish().unwrap();

        let chunks = McapCapture::open(&path, &opts()).unwrap().chunk_count();
        assert!(
            chunks >= 4,
            "{compression:?}: {chunks} chunks, the test needs several"
        );
        let r = read_all(&path, &opts()).unwrap();
        let t_ms: Vec<u64> = r.t.iter().map(|t| t / 1_000_000).collect();
        assert_eq!(t_ms, [0, 10, 20, 30, 40, 50, 60, 70, 70], "{compression:?}");
        // Each frame carries the pixels written with its time (ties in file order).
        let mut by_time: Vec<(u64, usize)> =
            order.iter().enumerate().map(|(k, &t)| (t, k)).collect();
        by_time.sort();
        for (i, &(_, k)) in by_time.iter().enumerate() {
            assert_eq!(
                r.rows[i],
                test_frame(k as u64, w, h, w),
                "{compression:?} position {i}"
            );
        }
    }
}

#[test]
fn writer_rejects_bad_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let mut writer = CaptureWriter::create(&path, &WriterOptions::default()).unwrap();
    assert!(matches!(
        writer.write_frame(0, 4, 2, 3, &[0; 8]),
        Err(Error::BadWriteFrame { .. })
    ));
    assert!(matches!(
        writer.write_frame(0, 4, 2, 4, &[0; 7]),
        Err(Error::BadWriteFrame { .. })
    ));
    writer.write_frame(5, 4, 2, 4, &[9; 8]).unwrap();
    writer.finish().unwrap();
    let r = read_all(&path, &opts()).unwrap();
    assert_eq!((r.t, r.sums), (vec![5], vec![72]));
}

fn write_pgm(path: &Path, width: u32, height: u32, pixels: &[u8]) {
    let mut bytes = format!("P5\n{width} {height}\n255\n").into_bytes();
    bytes.extend_from_slice(pixels);
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn folder_of_png_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (20u32, 10u32);
    let times = [T0 + 20_000_000, T0, T0 + 10_000_000];
    for (k, t) in times.iter().enumerate() {
        let px = test_frame(k as u64, w, h, w);
        let img = image::GrayImage::from_raw(w, h, px).unwrap();
        img.save(dir.path().join(format!("{t}.png"))).unwrap();
    }
    std::fs::write(dir.path().join("notes.txt"), "not a frame").unwrap();

    let r = read_all(dir.path(), &opts()).unwrap();
    assert_eq!(
        r.t,
        [T0, T0 + 10_000_000, T0 + 20_000_000],
        "ordered by the times in the names"
    );
    assert_eq!(r.rows[0], test_frame(1, w, h, w));
    assert_eq!(r.rows[1], test_frame(2, w, h, w));
    assert_eq!(r.rows[2], test_frame(0, w, h, w));

    let v = info_json(dir.path(), &[]);
    assert_eq!(v["kind"], "folder");
    assert_eq!(v["frames"], 3);
    assert_eq!(
        (
            v["width"].as_u64(),
            v["height"].as_u64(),
            v["step"].as_u64()
        ),
        (Some(20), Some(10), Some(20))
    );
    assert_eq!(v["first_t_ns"], T0);
    assert_eq!(v["pixel_sum"], r.sums.iter().sum::<u64>());

    // Seconds with decimals in the names.
    let secs = tempfile::tempdir().unwrap();
    write_pgm(&secs.path().join("1700000000.5.pgm"), 2, 1, &[1, 2]);
    write_pgm(&secs.path().join("1700000000.25.pgm"), 2, 1, &[3, 4]);
    let r = read_all(secs.path(), &opts()).unwrap();
    assert_eq!(r.t, [T0 + 250_000_000, T0 + 500_000_000]);
    assert_eq!(r.sums, [7, 3]);
}

#[test]
fn folder_with_fps_orders_names_naturally() {
    let dir = tempfile::tempdir().unwrap();
    for (name, v) in [
        ("frame_10.pgm", 10u8),
        ("frame_2.pgm", 2),
        ("frame_1.pgm", 1),
    ] {
        write_pgm(&dir.path().join(name), 3, 2, &[v; 6]);
    }
    let e = info_error(dir.path(), &[]);
    assert!(e.contains("frame_") && e.contains("--fps"), "{e}");

    let o = OpenOptions {
        fps: Some(100.0),
        ..opts()
    };
    let r = read_all(dir.path(), &o).unwrap();
    assert_eq!(r.t, [0, 10_000_000, 20_000_000]);
    assert_eq!(r.sums, [6, 12, 60]);
    let v = info_json(dir.path(), &["--fps", "100"]);
    assert_eq!(v["last_t_ns"], 20_000_000);

    let e = info_error(dir.path(), &["--fps", "0"]);
    assert!(e.contains("frame rate"), "{e}");
}

#[test]
fn folder_errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    write_pgm(&dir.path().join("100.pgm"), 3, 2, &[1; 6]);
    write_pgm(&dir.path().join("200.pgm"), 4, 2, &[1; 8]);
    match read_all(dir.path(), &opts()) {
        Err(Error::FrameSizeMismatch {
            path,
            width: 4,
            first_width: 3,
            ..
        }) => {
            assert!(path.ends_with("200.pgm"))
        }
        other => panic!("expected FrameSizeMismatch, got {other:?}"),
    }

    let rgb = tempfile::tempdir().unwrap();
    image::RgbImage::new(2, 2)
        .save(rgb.path().join("5.png"))
        .unwrap();
    let e = info_error(rgb.path(), &[]);
    assert!(e.contains("5.png") && e.contains("not 8-bit grey"), "{e}");

    let empty = tempfile::tempdir().unwrap();
    let e = info_error(empty.path(), &[]);
    assert!(e.contains("no .png/.pgm/.pnm frames"), "{e}");
}

/// A small deterministic generator (xorshift64*) so that the mutations are reproducible.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Opens and reads `bytes` both with and without `allow_truncated`; any result but a panic is
/// fine, and a successful read yields well-formed frames.
fn read_without_panic(dir: &Path, bytes: &[u8], case: &str) {
    let path: PathBuf = dir.join("case.mcap");
    std::fs::write(&path, bytes).unwrap();
    for allow_truncated in [false, true] {
        let o = OpenOptions {
            allow_truncated,
            ..opts()
        };
        let result = std::panic::catch_unwind(|| {
            let Ok(cap) = McapCapture::open(&path, &o) else {
                return;
            };
            let _ = cap.json_messages("/irbeacon/ground_truth");
            let mut frames = cap.frames();
            let mut n = 0;
            while let Some(f) = frames.next_frame() {
                let Ok(f) = f else { break };
                assert!(f.data.len() as u64 >= u64::from(f.step) * u64::from(f.height));
                assert!(f.step >= f.width);
                n += 1;
                assert!(n <= cap.frame_count().unwrap());
            }
        });
        assert!(
            result.is_ok(),
            "reader panicked on {case} (allow_truncated {allow_truncated})"
        );
    }
}

#[test]
fn truncated_and_mutated_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let written = dir.path().join("written-lz4.mcap");
    let wo = WriterOptions {
        compression: Compression::Lz4,
        chunk_size: Some(3000),
        ..Default::default()
    };
    let mut writer = CaptureWriter::create(&written, &wo).unwrap();
    for k in 0..4 {
        writer
            .write_frame(k * 10, 40, 30, 41, &test_frame(k, 40, 30, 41))
            .unwrap();
        writer.write_ground_truth(k * 10, "{}").unwrap();
    }
    writer.finish().unwrap();

    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let sources = [
        shared_fixture("plain.mcap"),
        shared_fixture("lz4.mcap"),
        shared_fixture("zstd.mcap"),
        written,
    ];
    for src in sources {
        let name = src.file_name().unwrap().to_string_lossy().into_owned();
        let original = std::fs::read(&src).unwrap();
        let n = original.len();
        // Every cut near both ends, and a spread of cuts in between.
        let cuts = (0..n.min(300))
            .chain((n.saturating_sub(300)..n).rev())
            .chain((0..n).step_by(97));
        for cut in cuts {
            read_without_panic(
                dir.path(),
                &original[..cut],
                &format!("{name} cut at {cut}"),
            );
        }
        for case in 0..300 {
            let mut bytes = original.clone();
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(n);
                match rng.below(3) {
                    0 => bytes[at] ^= 1 << rng.below(8),
                    1 => bytes[at] = rng.next() as u8,
                    // Large values in length-like positions.
                    _ => bytes[at] = 0xFF,
                }
            }
            read_without_panic(dir.path(), &bytes, &format!("{name} mutation {case}"));
        }
    }
}
