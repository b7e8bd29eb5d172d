//! Captures: the shared conformance fixtures through `irbeacon info` and the library, writer
//! round trips (every compression, padded rows, overlapping chunks), frame folders, and
//! truncated/mutated files that must give errors and never panic.

use std::path::{Path, PathBuf};

use beacon_capture::Error;
use beacon_capture::{
    open_capture, CaptureWriter, Compression, FrameSource, McapCapture, OpenOptions, TimeSource,
    WriterOptions,
};
use serde_json::Value;

use crate::util::{irbeacon, irbeacon_bounded, shared_fixture, stderr, stdout};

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

/// `irbeacon info --json` of `path` that prints its report but exits 2 (frames skipped).
fn info_json_failing(path: &Path, extra: &[&str]) -> Value {
    let p = path.to_str().unwrap();
    let mut args = vec!["info", "--json", p];
    args.extend_from_slice(extra);
    let o = irbeacon(&args);
    assert_eq!(o.status.code(), Some(2), "info {p}: {}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"));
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
        // Headers only (the default) and every pixel agree on everything but the sums.
        let quick = info_json(&shared_fixture(name), &[]);
        let v = info_json(&shared_fixture(name), &["--pixels"]);
        for key in [
            "frames",
            "width",
            "height",
            "step",
            "first_t_ns",
            "last_t_ns",
            "encoding",
        ] {
            assert_eq!(quick[key], v[key], "{name}: {key}");
        }
        assert_eq!(
            quick["pixel_sum"],
            Value::Null,
            "{name}: no pixel sum by default"
        );
        assert_eq!(v["encoding"], "mono8", "{name}");
        assert_eq!(v["frames_skipped"], 0, "{name}");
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
    let o = irbeacon(&[
        "info",
        shared_fixture("padded.mcap").to_str().unwrap(),
        "--pixels",
    ]);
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

    let v = info_json(&path, &["--topic", "/cam_right/image_raw", "--pixels"]);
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
        Err(Error::UnsupportedEncoding {
            encoding, index: 0, ..
        }) => assert_eq!(encoding, "rgb8"),
        other => panic!("expected UnsupportedEncoding, got {other:?}"),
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
    // A bad frame is skipped: the next call yields the frame after it.
    for i in 5..10 {
        let f = frames.next_frame().unwrap().unwrap();
        assert_eq!((f.index, f.t_ns), (i, T0 + i as u64 * 10_000_000));
    }
    assert!(frames.next_frame().is_none());

    let v = info_json_failing(&path, &[]);
    assert_eq!(
        (v["frames"].as_u64(), v["frames_skipped"].as_u64()),
        (Some(9), Some(1))
    );
    assert_eq!(v["skipped"][0]["index"], 4);
    assert_eq!(v["skipped"][0]["t_ns"], T0 + 40_000_000);
    // --strict stops at the bad frame.
    let e = info_error(&path, &["--strict"]);
    assert!(e.contains("message 4") && !e.contains("warning"), "{e}");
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
    // Chunk CRCs are checked when pixels are read (`--pixels`), not by the header summary.
    let e = info_error(&path, &["--pixels"]);
    assert!(
        e.contains("image message 0 (t 1700000000000000000 ns)"),
        "{e}"
    );
    assert!(e.contains("bad CRC of chunk at byte"), "{e}");
    assert!(irbeacon(&["info", path.to_str().unwrap()]).status.success());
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
        let first = cap
            .first_json_messages("/irbeacon/ground_truth", 2)
            .unwrap();
        assert_eq!(first, gt[..2]);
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

        let v = info_json(&path, &["--pixels"]);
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

    let v = info_json(dir.path(), &["--pixels"]);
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
        Err(Error::FrameFile {
            path,
            index: 1,
            detail,
            ..
        }) => {
            assert!(path.ends_with("200.pgm"));
            assert!(
                detail.contains("4x2") && detail.contains("first frame is 3x2"),
                "{detail}"
            );
        }
        other => panic!("expected FrameFile, got {other:?}"),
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

// ---------------------------------------------------------------------------------------------
// Hostile and damaged files (issue 13): a clean error or a correct result, in seconds, under
// 1 GB, with the input unchanged.

/// The bytes of every file under `path`, to check that reading left them as they were.
fn snapshot(path: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    if path.is_dir() {
        for e in std::fs::read_dir(path).unwrap() {
            out.extend(snapshot(&e.unwrap().path()));
        }
        out.sort();
    } else {
        out.push((path.to_path_buf(), std::fs::read(path).unwrap()));
    }
    out
}

/// Writes CDR Image payloads `(log_time, payload)` on /camera/image_raw with the mcap crate,
/// one chunk for every `per_chunk` messages.
fn write_payloads(path: &Path, msgs: &[(u64, Vec<u8>)], per_chunk: usize) {
    write_schema_payloads(path, "sensor_msgs/msg/Image", msgs, per_chunk);
}

/// [`write_payloads`] for messages of schema `schema` (its text is the Image definition: the
/// reader goes by the name).
fn write_schema_payloads(path: &Path, schema: &str, msgs: &[(u64, Vec<u8>)], per_chunk: usize) {
    use std::collections::BTreeMap;
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .chunk_size(None)
        .compression(None)
        .create(file)
        .unwrap();
    let schema = w
        .add_schema(
            schema,
            "ros2msg",
            beacon_capture::schemas::IMAGE_MSG_DEF.as_bytes(),
        )
        .unwrap();
    let ch = w
        .add_channel(schema, "/camera/image_raw", "cdr", &BTreeMap::new())
        .unwrap();
    for (k, (t, payload)) in msgs.iter().enumerate() {
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: k as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&h, payload).unwrap();
        if (k + 1) % per_chunk == 0 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
}

/// A CDR Image with stamp `stamp`.
#[allow(clippy::too_many_arguments)]
fn image_msg(stamp: u64, w: u32, h: u32, encoding: &str, step: u32, data: &[u8]) -> Vec<u8> {
    let mut m = Vec::new();
    beacon_capture::encode_image(&mut m, stamp, "cam", h, w, encoding, step, data).unwrap();
    m
}

/// Every frame of `cap` as `Ok(index)` or `Err(error)`, checking that errors are recoverable.
fn outcomes(path: &Path, o: &OpenOptions) -> Vec<Result<(usize, u64), Error>> {
    let cap = open_capture(path, o).unwrap();
    let mut frames = cap.frames();
    let mut out = Vec::new();
    while let Some(f) = frames.next_frame() {
        out.push(f.map(|f| (f.index, f.t_ns)));
        assert!(out.len() <= 1000, "the source does not end");
    }
    out
}

#[test]
fn frames_of_zero_or_absurd_size_are_skipped_never_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sizes.mcap");
    let good = test_frame(0, 5, 4, 5);
    let msgs = vec![
        (T0, image_msg(T0, 5, 4, "mono8", 5, &good)),
        // Issue 13 case 3: width 0, step 0, height 4294967295, no data (step * height = 0).
        (T0 + 1, image_msg(T0 + 1, 0, u32::MAX, "mono8", 0, &[])),
        (T0 + 2, image_msg(T0 + 2, 5, 4, "mono8", 5, &good)),
        // Wider than the 65535 limit, with all its bytes present.
        (
            T0 + 3,
            image_msg(T0 + 3, 70_000, 1, "mono8", 70_000, &vec![1; 70_000]),
        ),
        // 16384 x 16384 claimed (over the pixel limit), no data.
        (
            T0 + 4,
            image_msg(T0 + 4, 16_384, 16_384, "mono8", 16_384, &[]),
        ),
        (T0 + 5, image_msg(T0 + 5, 5, 4, "mono16", 10, &[7; 40])),
    ];
    write_payloads(&path, &msgs, 2);
    let before = snapshot(&path);
    let got = outcomes(&path, &opts());
    assert_eq!(got.len(), 6);
    for (i, r) in got.iter().enumerate() {
        match (i, r) {
            (0 | 2 | 5, Ok((index, t))) => assert_eq!((*index, *t), (i, T0 + i as u64)),
            (1 | 3 | 4, Err(e @ Error::BadImage { index, .. })) => {
                assert_eq!(*index, i);
                assert!(e.is_recoverable());
                assert_eq!(e.frame(), Some((i, T0 + i as u64)));
                let why = match i {
                    1 => "a frame needs at least one pixel",
                    3 => "a side exceeds the maximum of 65535",
                    _ => "more than the maximum of 67108864",
                };
                assert!(e.to_string().contains(why), "{e}");
            }
            other => panic!("frame {i}: {other:?}"),
        }
    }
    let o = irbeacon_bounded(&["info", "--json", "--pixels", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(
        (v["frames"].as_u64(), v["frames_skipped"].as_u64()),
        (Some(3), Some(3))
    );
    assert!(
        stderr(&o).contains("a frame needs at least one pixel"),
        "{}",
        stderr(&o)
    );
    assert_eq!(snapshot(&path), before, "input unchanged");
}

#[test]
fn frame_files_whose_headers_claim_too_much_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    write_pgm(&dir.path().join("100.pgm"), 3, 2, &[1; 6]);
    // Issue 13 case 5: a 20-byte file claiming 60000 x 60000 (3.6 GB of pixels).
    std::fs::write(dir.path().join("200.pgm"), b"P5 60000 60000 255\n\0").unwrap();
    // 4294967295 squared: no capacity overflow.
    std::fs::write(
        dir.path().join("300.pgm"),
        b"P5 4294967295 4294967295 255\n\0",
    )
    .unwrap();
    // Within the size limits, but far more pixels than the file's bytes.
    std::fs::write(dir.path().join("400.pgm"), b"P5 8000 8000 255\n\0\0\0\0").unwrap();
    write_pgm(&dir.path().join("500.pgm"), 3, 2, &[5; 6]);
    let before = snapshot(dir.path());

    let got = outcomes(dir.path(), &opts());
    assert!(matches!(got[0], Ok((0, 100))), "{:?}", got[0]);
    assert!(matches!(got[4], Ok((4, 500))), "{:?}", got[4]);
    for (i, r) in got.iter().enumerate().take(4).skip(1) {
        match r {
            Err(e @ Error::FrameFile { path, index, .. }) => {
                assert_eq!(*index, i);
                assert!(e.is_recoverable());
                assert!(path.ends_with(format!("{}00.pgm", i + 1)), "{e}");
            }
            other => panic!("frame {i}: {other:?}"),
        }
    }
    let e = got[3].as_ref().unwrap_err().to_string();
    assert!(e.contains("8000x8000") && e.contains("bytes"), "{e}");

    for extra in [&[][..], &["--pixels"][..]] {
        let mut args = vec!["info", "--json", dir.path().to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = irbeacon_bounded(&args);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
        assert_eq!(
            (v["frames"].as_u64(), v["frames_skipped"].as_u64()),
            (Some(2), Some(3))
        );
    }
    assert_eq!(snapshot(dir.path()), before, "input unchanged");
}

/// File offsets of the chunk records of an MCAP file (walking the top-level records).
fn chunk_offsets(bytes: &[u8]) -> Vec<usize> {
    let mut at = 8;
    let mut out = Vec::new();
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        match bytes[at] {
            0x06 => out.push(at),
            0x0F => break, // data end
            _ => {}
        }
        at += 9 + len;
    }
    out
}

#[test]
fn compressed_chunks_that_lie_about_their_size() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [Compression::Lz4, Compression::Zstd] {
        let src = dir.path().join(format!("{compression:?}.mcap"));
        let wo = WriterOptions {
            compression,
            chunk_size: Some(1000),
            ..Default::default()
        };
        let mut writer = CaptureWriter::create(&src, &wo).unwrap();
        for k in 0..6 {
            writer
                .write_frame(T0 + k * 10_000_000, 30, 20, 30, &test_frame(k, 30, 20, 30))
                .unwrap();
        }
        writer.finish().unwrap();
        let original = std::fs::read(&src).unwrap();
        let chunks = chunk_offsets(&original);
        assert!(chunks.len() >= 3, "{} chunks", chunks.len());
        // Chunk 1 claims ~1 GiB (within the record limit, far beyond its data), 1 TiB (beyond
        // the limit), then less than its data; its frames are skipped, the others read.
        for claim in [(1u64 << 30) - 1, 1 << 40, 100] {
            let mut bytes = original.clone();
            let at = chunks[1] + 9 + 16;
            bytes[at..at + 8].copy_from_slice(&claim.to_le_bytes());
            let path = dir.path().join(format!("{compression:?}-{claim}.mcap"));
            std::fs::write(&path, &bytes).unwrap();
            let got = outcomes(&path, &opts());
            assert_eq!(got.len(), 6, "{compression:?} {claim}");
            let bad: Vec<usize> = got
                .iter()
                .filter_map(|r| r.as_ref().err())
                .map(|e| {
                    assert!(
                        matches!(e, Error::DamagedChunk { chunk_error, .. }
                            if matches!(**chunk_error, Error::Decompress { .. } | Error::TooLarge { .. })),
                        "{e}"
                    );
                    e.frame().unwrap().0
                })
                .collect();
            assert!(!bad.is_empty() && bad.len() < 6, "{compression:?}: {bad:?}");
            let o = irbeacon_bounded(&["info", "--pixels", path.to_str().unwrap()]);
            assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
            assert_eq!(std::fs::read(&path).unwrap(), bytes, "input unchanged");
        }
    }
}

#[test]
fn one_outlying_log_time_is_read_last_and_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("outlier.mcap");
    let wo = WriterOptions {
        compression: Compression::Zstd,
        chunk_size: Some(2000),
        ..Default::default()
    };
    let mut writer = CaptureWriter::create(&path, &wo).unwrap();
    // The first message is stamped 10 years on: its chunk overlaps every other chunk in time.
    let far = T0 + 10 * 365 * 86_400 * 1_000_000_000;
    writer
        .write_frame(far, 40, 30, 40, &test_frame(99, 40, 30, 40))
        .unwrap();
    for k in 0..30 {
        writer
            .write_frame(T0 + k * 10_000_000, 40, 30, 40, &test_frame(k, 40, 30, 40))
            .unwrap();
    }
    writer.finish().unwrap();
    let cap = McapCapture::open(&path, &opts()).unwrap();
    assert!(cap.chunk_count() > 10, "{} chunks", cap.chunk_count());
    let r = read_all(&path, &opts()).unwrap();
    let mut want: Vec<u64> = (0..30).map(|k| T0 + k * 10_000_000).collect();
    want.push(far);
    assert_eq!(r.t, want);
    assert_eq!(r.rows[30], test_frame(99, 40, 30, 40));
    assert_eq!(r.rows[7], test_frame(7, 40, 30, 40));
}

#[test]
fn a_capture_that_shrinks_while_read_gives_an_error_not_sigbus() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("shrinks.mcap");
    let wo = WriterOptions {
        compression: Compression::None,
        chunk_size: Some(3000),
        ..Default::default()
    };
    let mut writer = CaptureWriter::create(&path, &wo).unwrap();
    for k in 0..20 {
        writer
            .write_frame(T0 + k * 10_000_000, 64, 40, 64, &test_frame(k, 64, 40, 64))
            .unwrap();
    }
    writer.finish().unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    for headers in [false, true] {
        let cap = McapCapture::open(&path, &opts()).unwrap();
        let mut frames = cap.frames();
        let mut heads = cap.frame_headers();
        for _ in 0..3 {
            if headers {
                heads.next().unwrap().unwrap();
            } else {
                frames.next_frame().unwrap().unwrap();
            }
        }
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(len / 2).unwrap();
        let mut errors = Vec::new();
        for _ in 0..30 {
            let r = if headers {
                heads.next().map(|r| r.map(|_| ()))
            } else {
                frames.next_frame().map(|r| r.map(|_| ()))
            };
            match r {
                None => break,
                Some(Ok(())) => {}
                Some(Err(e)) => errors.push(e),
            }
        }
        let last = errors.last().expect("the cut is noticed");
        assert!(
            matches!(last, Error::Changed { .. }),
            "headers {headers}: {errors:?}"
        );
        assert!(
            last.to_string().contains("changed while it was being read"),
            "{last}"
        );
        // Restore for the next round.
        drop(f);
        let mut writer = CaptureWriter::create(&path, &wo).unwrap();
        for k in 0..20 {
            writer
                .write_frame(T0 + k * 10_000_000, 64, 40, 64, &test_frame(k, 64, 40, 64))
                .unwrap();
        }
        writer.finish().unwrap();
    }
}

#[test]
fn a_capture_from_a_fifo_is_read_without_mapping() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("capture.fifo");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if !made.is_ok_and(|s| s.success()) {
        eprintln!("SKIP: mkfifo is not available");
        return;
    }
    let bytes = std::fs::read(shared_fixture("zstd.mcap")).unwrap();
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::write(fifo, bytes).unwrap())
    };
    let r = read_all(&fifo, &opts()).unwrap();
    writer.join().unwrap();
    assert_eq!(r, read_all(&shared_fixture("zstd.mcap"), &opts()).unwrap());
}

#[test]
fn a_damaged_chunk_costs_only_its_own_frames() {
    let dir = tempfile::tempdir().unwrap();
    for compression in [Compression::None, Compression::Zstd] {
        let path = dir.path().join(format!("damaged-{compression:?}.mcap"));
        let wo = WriterOptions {
            compression,
            chunk_size: Some(1000),
            ..Default::default()
        };
        let mut writer = CaptureWriter::create(&path, &wo).unwrap();
        for k in 0..10 {
            writer
                .write_frame(T0 + k * 10_000_000, 40, 30, 40, &test_frame(k, 40, 30, 40))
                .unwrap();
        }
        writer.finish().unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        let chunks = chunk_offsets(&bytes);
        assert_eq!(chunks.len(), 10, "one frame a chunk");
        // Damage the stored data in the middle of chunk 4.
        let mid = (chunks[4] + chunks[5]) / 2;
        for b in &mut bytes[mid..mid + 8] {
            *b ^= 0x5A;
        }
        std::fs::write(&path, &bytes).unwrap();
        let got = outcomes(&path, &opts());
        assert_eq!(got.len(), 10);
        for (i, r) in got.iter().enumerate() {
            if i == 4 {
                let e = r.as_ref().unwrap_err();
                assert!(matches!(e, Error::DamagedChunk { index: 4, .. }), "{e}");
                assert!(e.is_recoverable());
            } else {
                assert!(
                    matches!(r, Ok((j, _)) if *j == i),
                    "{compression:?} frame {i}: {r:?}"
                );
            }
        }
        let v = info_json_failing(&path, &["--pixels"]);
        assert_eq!(
            (v["frames"].as_u64(), v["frames_skipped"].as_u64()),
            (Some(9), Some(1))
        );
        assert_eq!(v["skipped"][0]["index"], 4);
        let e = info_error(&path, &["--pixels", "--strict"]);
        assert!(e.contains("image message 4"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), bytes, "input unchanged");
    }
}

#[test]
fn stamps_jump_repeat_and_go_backwards_and_are_passed_on() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("times.mcap");
    let px = test_frame(0, 64, 64, 64);
    // Log times 10 ms apart; stamps: 0 (none: the log time counts), 10 ms, a jump of 1.7e9 s,
    // +10 ms, a repeat, and one going back.
    let stamps = [
        0,
        10_000_000,
        1_700_000_000_000_000_000,
        1_700_000_000_010_000_000,
        1_700_000_000_010_000_000,
        1_700_000_000_005_000_000,
    ];
    let msgs: Vec<(u64, Vec<u8>)> = stamps
        .iter()
        .enumerate()
        .map(|(k, &s)| {
            (
                k as u64 * 10_000_000 + 1,
                image_msg(s, 64, 64, "mono8", 64, &px),
            )
        })
        .collect();
    write_payloads(&path, &msgs, 2);
    let cap = open_capture(&path, &opts()).unwrap();
    let mut frames = cap.frames();
    let mut t = Vec::new();
    while let Some(f) = frames.next_frame() {
        let f = f.unwrap();
        t.push((f.t_ns, f.log_time_ns));
    }
    let want: Vec<(u64, u64)> = stamps
        .iter()
        .enumerate()
        .map(|(k, &s)| {
            let log = k as u64 * 10_000_000 + 1;
            (if s == 0 { log } else { s }, log)
        })
        .collect();
    assert_eq!(t, want);
    let order = frames.time_order();
    assert_eq!((order.backwards, order.repeated), (1, 1));

    let log = OpenOptions {
        time: TimeSource::Log,
        ..opts()
    };
    let r = read_all(&path, &log).unwrap();
    assert_eq!(r.t, want.iter().map(|w| w.1).collect::<Vec<_>>());

    let v = info_json(&path, &[]);
    assert_eq!(
        (v["times_backwards"].as_u64(), v["times_repeated"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(v["time"], "header.stamp");
    assert_eq!(v["last_t_ns"], 1_700_000_000_005_000_000u64);
    let v = info_json(&path, &["--time", "log"]);
    assert_eq!(v["last_t_ns"], 50_000_001);
    assert_eq!(v["times_backwards"], 0);
}

// ---------------------------------------------------------------------------------------------
// Files written by other writers (issue 14): the Python `mcap` library, `mcap-ros2-support` and
// `rosbags`, generated by `tests/writers/write_captures.py`, read frame for frame as that
// script says they must be.

/// The Python of a virtual environment under `target/writers-venv` with the writers
/// installed (created with pip when missing), or why there is none.
pub(crate) fn writers_python() -> Result<PathBuf, String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let venv = root.join("target/writers-venv");
    let python = venv.join("bin/python");
    let ready = |p: &Path| {
        std::process::Command::new(p)
            .args(["-c", "import mcap, mcap_ros2, rosbags, PIL, numpy"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if ready(&python) {
        return Ok(python);
    }
    let run = |c: &mut std::process::Command, what: &str| -> Result<(), String> {
        let o = c.output().map_err(|e| format!("{what}: {e}"))?;
        if o.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{what} failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
    };
    eprintln!(
        "creating {} for the other writers (pip install)",
        venv.display()
    );
    run(
        std::process::Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv),
        "python3 -m venv",
    )?;
    run(
        std::process::Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "--disable-pip-version-check", "-r"])
            .arg(root.join("tests/writers/requirements.txt")),
        "pip install",
    )?;
    if ready(&python) {
        Ok(python)
    } else {
        Err("the writers do not import after pip install".into())
    }
}

#[test]
fn captures_from_other_writers_read_exactly_as_written() {
    let python = match writers_python() {
        Ok(p) => p,
        Err(why) => {
            // In CI the writers must be installable; elsewhere say so loudly and go on.
            assert!(
                std::env::var_os("CI").is_none(),
                "cannot install the Python MCAP writers: {why}"
            );
            eprintln!("!!!!!!!! SKIP other-writer capture test: {why} !!!!!!!!");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/writers/write_captures.py");
    let o = std::process::Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "write_captures.py: {}", stderr(&o));
    let expect: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("expect.json")).unwrap())
            .unwrap();
    let cases = expect.as_object().unwrap();
    assert!(cases.len() >= 8, "{} cases", cases.len());
    for (name, case) in cases {
        let path = dir.path().join(case["path"].as_str().unwrap());
        let gray = std::fs::read(dir.path().join(format!("{name}.gray"))).unwrap();
        let tolerance = case["tolerance"].as_u64().unwrap() as u8;
        let want = case["frames"].as_array().unwrap();
        let cap = open_capture(&path, &opts()).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(cap.topic(), case["topic"].as_str(), "{name}");
        assert_eq!(cap.frame_count(), Some(want.len()), "{name}");
        let mut frames = cap.frames();
        let (mut k, mut at) = (0, 0);
        let mut worst = 0u8;
        while let Some(f) = frames.next_frame() {
            let f = f.unwrap_or_else(|e| panic!("{name}: {e}"));
            let w = &want[k];
            assert_eq!(
                (f.index, f.t_ns, f.log_time_ns, f.width, f.height),
                (
                    k,
                    w["t_ns"].as_u64().unwrap(),
                    w["log_time_ns"].as_u64().unwrap(),
                    w["width"].as_u64().unwrap() as u32,
                    w["height"].as_u64().unwrap() as u32
                ),
                "{name} frame {k}"
            );
            let n = (f.width * f.height) as usize;
            let px: Vec<u8> = f.rows().flatten().copied().collect();
            for (a, b) in px.iter().zip(&gray[at..at + n]) {
                worst = worst.max(a.abs_diff(*b));
            }
            at += n;
            k += 1;
        }
        assert_eq!((k, at), (want.len(), gray.len()), "{name}: every frame");
        assert!(
            worst <= tolerance,
            "{name}: pixels differ by up to {worst} (allowed {tolerance})"
        );

        // `--time log` gives the log times; info counts every channel's messages (there is
        // no Statistics record in some of these files) and names the kind.
        let log = read_all(
            &path,
            &OpenOptions {
                time: TimeSource::Log,
                ..opts()
            },
        )
        .unwrap();
        let log_want: Vec<u64> = want
            .iter()
            .map(|w| w["log_time_ns"].as_u64().unwrap())
            .collect();
        assert_eq!(log.t, log_want, "{name}");
        let v = info_json(&path, &[]);
        assert_eq!(v["frames"], want.len(), "{name}");
        assert_eq!(
            v["kind"],
            if path.is_dir() { "rosbag2" } else { "mcap" },
            "{name}"
        );
        for c in v["channels"].as_array().unwrap() {
            assert!(c["messages"].as_u64().is_some(), "{name}: {c}");
        }
        let image = v["channels"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["topic"] == case["topic"])
            .unwrap();
        assert_eq!(image["messages"], want.len(), "{name}");
    }

    // The same 8-bit frames written by irbeacon's own writer read back the same.
    for name in [
        "py-schemas-in-chunks",
        "rosbags-bag",
        "split-bag",
        "ros2-png",
    ] {
        let case = &cases[name];
        let theirs = read_all(&dir.path().join(case["path"].as_str().unwrap()), &opts()).unwrap();
        let ours_path = dir.path().join(format!("{name}-ours.mcap"));
        let mut writer = CaptureWriter::create(&ours_path, &WriterOptions::default()).unwrap();
        for (f, (t, rows)) in case["frames"]
            .as_array()
            .unwrap()
            .iter()
            .zip(theirs.t.iter().zip(&theirs.rows))
        {
            let w = f["width"].as_u64().unwrap() as u32;
            let h = f["height"].as_u64().unwrap() as u32;
            writer.write_frame(*t, w, h, w, rows).unwrap();
        }
        writer.finish().unwrap();
        let ours = read_all(&ours_path, &opts()).unwrap();
        assert_eq!(ours, theirs, "{name}: ours and theirs");
    }

    // A rosbag2 folder is never a folder of frames, even with a stray PNG in it.
    let bag = dir.path().join("split-bag");
    image::GrayImage::new(2, 2)
        .save(bag.join("1700000000000000000.png"))
        .unwrap();
    let cap = open_capture(&bag, &opts()).unwrap();
    assert!(matches!(cap, beacon_capture::Capture::Mcap(_)));
    assert_eq!(cap.frame_count(), Some(12));
    // Without metadata.yaml its .mcap files are still one capture, in name order...
    std::fs::remove_file(bag.join("1700000000000000000.png")).unwrap();
    std::fs::remove_file(bag.join("metadata.yaml")).unwrap();
    assert_eq!(read_all(&bag, &opts()).unwrap().t.len(), 12);
    // ...and a metadata.yaml naming a missing file is an error naming it.
    std::fs::write(
        bag.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: [split-bag_0.mcap, split-bag_9.mcap]\n",
    )
    .unwrap();
    let e = info_error(&bag, &[]);
    assert!(
        e.contains("split-bag_9.mcap") && e.contains("metadata.yaml"),
        "{e}"
    );
}

/// File offsets of the top-level records with opcode `op`.
fn record_offsets(bytes: &[u8], op: u8) -> Vec<usize> {
    let mut at = 8;
    let mut out = Vec::new();
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == op {
            out.push(at);
        }
        at = at.saturating_add(9).saturating_add(len);
    }
    out
}

#[test]
fn records_that_claim_huge_lengths_give_clean_errors() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("plain.mcap");
    let wo = WriterOptions {
        compression: Compression::None,
        chunk_size: Some(2000),
        ..Default::default()
    };
    let mut writer = CaptureWriter::create(&src, &wo).unwrap();
    for k in 0..6 {
        writer
            .write_frame(T0 + k * 10_000_000, 30, 20, 30, &test_frame(k, 30, 20, 30))
            .unwrap();
    }
    writer.finish().unwrap();
    let original = std::fs::read(&src).unwrap();
    let n = original.len();
    let chunk = record_offsets(&original, 0x06)[1];
    let index = record_offsets(&original, 0x07)[0];
    // Byte positions of lengths and offsets, and the values they are made to claim.
    let footer = n - 8 - 29;
    // With the summary, chunk indexes locate chunks (a lying record length does not matter)
    // and a chunk whose sizes lie costs its own frames (3 of 6); without it (footer zeroed,
    // the file is scanned) the scan cannot go past the lie: an error naming the record.
    let frames = |good: usize, bad: usize| -> Result<(usize, usize), String> { Ok((good, bad)) };
    let error = |e: &str| -> Result<(usize, usize), String> { Err(e.to_string()) };
    let cases = [
        (
            "chunk record length 1 TiB",
            chunk + 1,
            1 << 40,
            frames(6, 0),
        ),
        (
            "chunk record length u64::MAX",
            chunk + 1,
            u64::MAX,
            frames(6, 0),
        ),
        (
            "chunk uncompressed size u64::MAX",
            chunk + 9 + 16,
            u64::MAX,
            frames(3, 3),
        ),
        // Past the 4-byte CRC and the empty compression string: the records' length.
        (
            "chunk records length 1 TiB",
            chunk + 9 + 16 + 8 + 4 + 4,
            1 << 40,
            frames(3, 3),
        ),
        (
            "message index length u64::MAX",
            index + 1,
            u64::MAX,
            error("malformed MCAP message index at byte"),
        ),
        (
            "summary start past the end",
            footer + 9,
            1 << 40,
            error("summary start 1099511627776 out of range"),
        ),
        (
            "summary offset start u64::MAX",
            footer + 17,
            u64::MAX,
            error("bad CRC of summary section"),
        ),
    ];
    let scan_errors = [
        "record runs past the end of the data section",
        "record runs past the end of the data section",
        "bytes, more than the limit of 1073741824",
        "compressed size 1099511627776 exceeds the 2049 bytes in the record",
        "record runs past the end of the data section",
    ];
    type Case = (String, usize, u64, Result<(usize, usize), String>, bool);
    let scanned: Vec<Case> = cases
        .iter()
        .map(|(what, at, claim, want)| (what.to_string(), *at, *claim, want.clone(), false))
        .chain(cases.iter().filter(|c| c.1 < footer).zip(scan_errors).map(
            |((what, at, claim, _), want)| {
                (
                    format!("{what}, no summary"),
                    *at,
                    *claim,
                    error(want),
                    true,
                )
            },
        ))
        .collect();
    for (what, at, claim, want, no_summary) in scanned {
        let what = what.as_str();
        let mut bytes = original.clone();
        if no_summary {
            bytes[footer + 9..footer + 29].fill(0);
        }
        bytes[at..at + 8].copy_from_slice(&claim.to_le_bytes());
        let path = dir.path().join("claims.mcap");
        std::fs::write(&path, &bytes).unwrap();
        // Through the library: an error on opening, or frames that end, each an image or an
        // error of its own; never a panic.
        let read = std::panic::catch_unwind(|| match open_capture(&path, &opts()) {
            Err(e) => Err(e.to_string()),
            Ok(cap) => {
                let mut frames = cap.frames();
                let (mut good, mut bad) = (0, 0);
                while let Some(f) = frames.next_frame() {
                    match f {
                        Ok(_) => good += 1,
                        Err(e) if e.is_recoverable() => bad += 1,
                        Err(e) => return Err(e.to_string()),
                    }
                    assert!(good + bad <= 6, "{what}: more frames than written");
                }
                Ok((good, bad))
            }
        });
        let read = read.unwrap_or_else(|_| panic!("{what}: the reader panicked"));
        match (&read, &want) {
            (Err(e), Err(w)) => assert!(e.contains(w.as_str()), "{what}: {e}"),
            _ => assert_eq!(read, want, "{what}"),
        }
        // Through the CLI with 1 GiB of address space: no allocation from the claim.
        for extra in [&[][..], &["--pixels"][..]] {
            let mut args = vec!["info", path.to_str().unwrap()];
            args.extend_from_slice(extra);
            let o = irbeacon_bounded(&args);
            // The header pass reads only the start of each message of an uncompressed chunk:
            // it does not see chunk sizes that lie about intact messages (`--pixels` does).
            let clean = matches!(want, Ok((6, 0))) || (want.is_ok() && extra.is_empty());
            assert_eq!(
                o.status.code(),
                Some(if clean { 0 } else { 2 }),
                "{what}: {extra:?}: {}",
                stderr(&o)
            );
            if let Err(w) = &want {
                assert!(stderr(&o).contains(w.as_str()), "{what}: {}", stderr(&o));
            }
        }
        assert_eq!(
            std::fs::read(&path).unwrap(),
            bytes,
            "{what}: input unchanged"
        );
    }
}

/// A CDR `sensor_msgs/msg/CompressedImage` (little endian) with stamp `stamp`.
fn compressed_msg(stamp: u64, format: &str, data: &[u8]) -> Vec<u8> {
    fn string(m: &mut Vec<u8>, s: &str) {
        while !m.len().is_multiple_of(4) {
            m.push(0);
        }
        m.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
        m.extend_from_slice(s.as_bytes());
        m.push(0);
    }
    let mut m = vec![0, 1, 0, 0];
    m.extend_from_slice(&((stamp / 1_000_000_000) as i32).to_le_bytes());
    m.extend_from_slice(&((stamp % 1_000_000_000) as u32).to_le_bytes());
    string(&mut m, "cam");
    string(&mut m, format);
    while m.len() % 4 != 0 {
        m.push(0);
    }
    m.extend_from_slice(&(data.len() as u32).to_le_bytes());
    m.extend_from_slice(data);
    m
}

/// The CRC-32 of PNG chunks (bitwise; for a few bytes in tests).
fn png_crc(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// `png` with its IHDR claiming `width` x `height` (CRC fixed up).
fn png_claiming(png: &[u8], width: u32, height: u32) -> Vec<u8> {
    let mut p = png.to_vec();
    // Signature (8), IHDR length (4), "IHDR" (4), then width and height; CRC after 13 bytes.
    assert_eq!(&p[12..16], b"IHDR");
    p[16..20].copy_from_slice(&width.to_be_bytes());
    p[20..24].copy_from_slice(&height.to_be_bytes());
    let crc = png_crc(&p[12..29]);
    p[29..33].copy_from_slice(&crc.to_be_bytes());
    p
}

#[test]
fn compressed_images_whose_headers_claim_too_much_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let mut png = Vec::new();
    image::GrayImage::from_raw(5, 4, test_frame(0, 5, 4, 5))
        .unwrap()
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let msgs = vec![
        (T0, compressed_msg(T0, "png", &png)),
        // Within the pixel limit (64 Mi), but far more than a PNG of this length can hold.
        (
            T0 + 1,
            compressed_msg(T0 + 1, "png", &png_claiming(&png, 8000, 8000)),
        ),
        // Over the limits: 3.6 G pixels, and sides of 4294967295.
        (
            T0 + 2,
            compressed_msg(T0 + 2, "png", &png_claiming(&png, 60_000, 60_000)),
        ),
        (
            T0 + 3,
            compressed_msg(T0 + 3, "png", &png_claiming(&png, u32::MAX, u32::MAX)),
        ),
        (
            T0 + 4,
            compressed_msg(T0 + 4, "png", &png_claiming(&png, 0, 4)),
        ),
        (
            T0 + 5,
            compressed_msg(T0 + 5, "mono8; png compressed mono8", &png),
        ),
    ];
    let path = dir.path().join("claims.mcap");
    write_schema_payloads(&path, "sensor_msgs/msg/CompressedImage", &msgs, 2);
    let before = snapshot(&path);
    let got = outcomes(&path, &opts());
    assert_eq!(got.len(), 6, "{got:?}");
    assert!(matches!(got[0], Ok((0, T0))), "{:?}", got[0]);
    assert!(matches!(got[5], Ok((5, t)) if t == T0 + 5), "{:?}", got[5]);
    for (i, r) in got.iter().enumerate().take(5).skip(1) {
        match r {
            Err(e @ Error::BadImage { index, .. }) => {
                assert_eq!(*index, i);
                assert!(e.is_recoverable());
                if i == 1 {
                    let e = e.to_string();
                    assert!(e.contains("claims 8000x8000") && e.contains("bytes"), "{e}");
                }
            }
            other => panic!("frame {i}: {other:?}"),
        }
    }
    // The header pass (default) and the pixel pass (`--pixels`) both decode the PNG headers.
    for extra in [&[][..], &["--pixels"][..]] {
        let mut args = vec!["info", "--json", path.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = irbeacon_bounded(&args);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {}", stderr(&o));
        let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
        assert_eq!(
            (v["frames"].as_u64(), v["frames_skipped"].as_u64()),
            (Some(2), Some(4)),
            "{extra:?}"
        );
    }
    assert_eq!(snapshot(&path), before, "input unchanged");
}
