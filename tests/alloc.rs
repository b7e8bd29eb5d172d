//! Heap allocations per frame in steady state: none, for detection and for the whole decoder
//! in both modes.
//!
//! A separate test binary, because it replaces the global allocator with one that counts
//! every allocation on every thread; its tests take a lock so that nothing else allocates
//! while a frame is being counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use beacon_capture::Frame;
use beacon_core::{Id, PAPER_IDS};
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::detect::Detector;
use host_decoder::pipeline::{Decoder, DecoderConfig};
use host_decoder::reference::Reference;

/// The system allocator, counting allocations and reallocations.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is an atomic
// that itself never allocates.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Frames before counting starts: tracks form and buffers grow to the scene's size.
const WARM_UP: usize = 60;
/// Frames counted (together less than the decoder's per-track path reserve of 2048).
const COUNTED: usize = 120;

/// The tests of this binary run one at a time: the counter is global.
static SERIAL: Mutex<()> = Mutex::new(());

/// Renders the steady scene (a vehicle at rest 60 m before a beacon) and calls `per_frame`
/// on each frame with whether it is counted.
fn steady_scene(lighting: Lighting, mut per_frame: impl FnMut(&Frame<'_>, bool)) {
    let sim = Simulator::new(Scenario::standstill(60.0, 2.0, lighting), 3).unwrap();
    let (w, h) = (sim.width(), sim.height());
    let mut buf = vec![0u8; w as usize * h as usize];
    for i in 0..WARM_UP + COUNTED {
        sim.render(i, &mut buf);
        let f = Frame::new_checked(i, sim.frame_time_ns(i), w, h, w, &buf).unwrap();
        per_frame(&f, i >= WARM_UP);
    }
}

fn counted(f: impl FnOnce()) -> u64 {
    let a = allocations();
    f();
    allocations() - a
}

#[test]
fn detection_allocates_nothing_per_frame() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut report = Vec::new();
    for lighting in [Lighting::Day, Lighting::Night] {
        let mut paper = Detector::new(DecoderConfig::paper().detect_params(), Reference::default());
        let mut robust = Detector::new(
            DecoderConfig::robust().detect_params(),
            Reference::default(),
        );
        let (mut n, mut detections) = ([0u64; 2], 0usize);
        steady_scene(lighting, |f, count| {
            let c = [
                counted(|| detections += usize::from(count) * paper.detect(f).len()),
                counted(|| {
                    robust.detect(f);
                }),
            ];
            if count {
                for (a, b) in n.iter_mut().zip(c) {
                    *a += b;
                }
            }
        });
        // The scene must exercise the detector: the beacon is found in most frames.
        assert!(
            detections > COUNTED / 2,
            "{lighting:?}: only {detections} paper detections"
        );
        report.push((lighting, n));
    }
    assert!(
        report.iter().all(|(_, n)| *n == [0, 0]),
        "allocations in {COUNTED} steady frames (paper, robust): {report:?}"
    );
}

/// Allocations of the whole decoder in the steady frames in which no track starts or ends,
/// and the number of such frames. Starting a track allocates its buffers (sized for a whole
/// drive past a beacon) and closing one may grow the list of closed tracks: those are
/// allocations per track, not per frame.
///
/// With `births_free`, every steady frame counts: the predictive tracker recycles the buffers
/// of tentative tracks that die (so starting one allocates nothing once the spare list has
/// grown), and closing a track recuts its bits in its own buffers.
fn pipeline_allocations(cfg: DecoderConfig, births_free: bool) -> Vec<(Lighting, u64, usize)> {
    let ids: Vec<Id> = PAPER_IDS.iter().map(|s| Id::parse(s).unwrap()).collect();
    let mut report = Vec::new();
    for lighting in [Lighting::Day, Lighting::Night] {
        let mut dec = Decoder::new(cfg.clone(), &ids).unwrap();
        let (mut n, mut frames) = (0u64, 0usize);
        // (tracks alive, lost or closed, tracks closed): unchanged when no track starts or ends.
        let tracks = |d: &Decoder| {
            let closed = d.tracks_closed() as usize;
            if births_free {
                (0, 0)
            } else {
                (
                    d.active_tracks().len() + d.lost_tracks().len() + closed,
                    closed,
                )
            }
        };
        steady_scene(lighting, |f, count| {
            let before = tracks(&dec);
            let c = counted(|| {
                dec.process(f);
            });
            if count && tracks(&dec) == before {
                n += c;
                frames += 1;
            }
        });
        assert!(
            frames > COUNTED / 2,
            "{lighting:?}: tracks start or end in {} of {COUNTED} frames",
            COUNTED - frames
        );
        assert!(
            dec.report("steady").detections > COUNTED as u64 / 2,
            "{lighting:?}: too few detections"
        );
        report.push((lighting, n, frames));
    }
    report
}

#[test]
fn paper_pipeline_allocates_nothing_per_frame() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let report = pipeline_allocations(DecoderConfig::paper(), false);
    assert!(
        report.iter().all(|r| r.1 == 0),
        "(lighting, allocations, frames): {report:?}"
    );
}

/// Upper bound of the allocations a new track's buffers take (path, pending estimates,
/// estimates, bits, times, recognitions, the clock bank's hypotheses, the samples, the slots,
/// the identification scorer's tables; about 22 were measured by day). A per-frame allocation
/// anywhere else would show at night, where the bound is zero.
const ALLOCATIONS_PER_NEW_TRACK: u64 = 24;

/// Upper bound of the allocations of a closed track's report entry (path, bits, bit times,
/// recognition times, the identifier, and growing the list of entries).
const ALLOCATIONS_PER_REPORT_ENTRY: u64 = 8;

#[test]
fn robust_pipeline_allocates_only_for_new_tracks_and_kept_reports() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let ids: Vec<Id> = PAPER_IDS.iter().map(|s| Id::parse(s).unwrap()).collect();
    for all_tracks in [true, false] {
        for lighting in [Lighting::Day, Lighting::Night] {
            let mut cfg = DecoderConfig::robust();
            cfg.all_tracks = all_tracks;
            let mut dec = Decoder::new(cfg, &ids).unwrap();
            let (mut n, mut new_tracks, mut entries, mut frames) = (0u64, 0u64, 0u64, 0usize);
            steady_scene(lighting, |f, count| {
                let before = (dec.allocated_tracks(), dec.closed_reports().len());
                let c = counted(|| {
                    dec.process(f);
                });
                if count {
                    n += c;
                    new_tracks += dec.allocated_tracks() - before.0;
                    entries += (dec.closed_reports().len() - before.1) as u64;
                    frames += 1;
                }
            });
            assert_eq!(frames, COUNTED);
            // Tentative tracks reuse the buffers of dead ones and closed tracks give theirs
            // back: only tracks that had to be created afresh, and the report entries kept,
            // allocate.
            let bound =
                ALLOCATIONS_PER_NEW_TRACK * new_tracks + ALLOCATIONS_PER_REPORT_ENTRY * entries;
            eprintln!(
                "all_tracks {all_tracks}, {lighting:?}: {n} allocations in {frames} frames, \
                 {new_tracks} new tracks, {entries} report entries"
            );
            assert!(
                n <= bound,
                "{lighting:?}: {n} allocations in {frames} frames with {new_tracks} new tracks \
                 and {entries} report entries"
            );
            if lighting == Lighting::Night {
                // The night scene starts at most a track or two (a faint point the matched
                // filter finds), so its bound stays far below one allocation a frame.
                assert!(
                    n <= ALLOCATIONS_PER_NEW_TRACK * new_tracks && n < frames as u64 / 4,
                    "night: {n} allocations, {new_tracks} new tracks"
                );
            }
        }
    }
}

/// Writes 12 frames of 160x120, one chunk each: mono8 with `compression`, or (`None`) 12-bit
/// mono16, uncompressed.
fn small_capture(path: &std::path::Path, compression: Option<beacon_capture::Compression>) {
    use beacon_capture::{CaptureWriter, WriterOptions};
    let (w, h) = (160u32, 120u32);
    let frame =
        |k: u32| -> Vec<u8> { (0..w * h).map(|i| ((i * 7 + k * 13) % 251) as u8).collect() };
    match compression {
        Some(compression) => {
            let opts = WriterOptions {
                compression,
                chunk_size: Some(1000),
                ..WriterOptions::default()
            };
            let mut wr = CaptureWriter::create(path, &opts).unwrap();
            for k in 0..12 {
                wr.write_frame(u64::from(k) * 10_000_000, w, h, w, &frame(k))
                    .unwrap();
            }
            wr.finish().unwrap();
        }
        None => {
            let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
            let mut wr = mcap::WriteOptions::new()
                .compression(None)
                .chunk_size(Some(1000))
                .create(file)
                .unwrap();
            let schema = wr
                .add_schema(
                    beacon_capture::IMAGE_SCHEMA_NAME,
                    "ros2msg",
                    beacon_capture::schemas::IMAGE_MSG_DEF.as_bytes(),
                )
                .unwrap();
            let ch = wr
                .add_channel(schema, "/camera/image_raw", "cdr", &Default::default())
                .unwrap();
            let mut msg = Vec::new();
            for k in 0..12 {
                let px: Vec<u8> = frame(k)
                    .iter()
                    .flat_map(|&v| (u16::from(v) << 4).to_le_bytes())
                    .collect();
                beacon_capture::encode_image(&mut msg, 1, "cam", h, w, "mono16", 2 * w, &px)
                    .unwrap();
                let t = u64::from(k) * 10_000_000 + 1;
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: k,
                    log_time: t,
                    publish_time: t,
                };
                wr.write_to_known_channel(&header, &msg).unwrap();
            }
            wr.finish().unwrap();
        }
    }
}

/// 12 frames of 160x120 as rosbag2 sqlite3 storage with per-message compression (each
/// message's CDR compressed with zstd on its own), as `ros2 bag record --compression-mode
/// message` writes them.
fn small_db3(path: &std::path::Path) {
    let (w, h) = (160u32, 120u32);
    let db = rusqlite::Connection::open(path).unwrap();
    db.execute_batch(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
           serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
           timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         INSERT INTO topics VALUES (1, '/camera/image_raw', 'sensor_msgs/msg/Image', 'cdr', '');",
    )
    .unwrap();
    let mut msg = Vec::new();
    for k in 0..12u32 {
        let px: Vec<u8> = (0..w * h).map(|i| ((i * 7 + k * 13) % 251) as u8).collect();
        beacon_capture::encode_image(&mut msg, 1, "cam", h, w, "mono8", w, &px).unwrap();
        db.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (1, ?1, ?2)",
            rusqlite::params![
                i64::from(k) * 10_000_000,
                zstd::bulk::compress(&msg, 3).unwrap()
            ],
        )
        .unwrap();
    }
}

#[test]
fn capture_reading_allocates_nothing_per_frame() {
    use beacon_capture::{Compression, FrameSource, McapCapture, OpenOptions};
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    for (name, compression) in [
        ("none", Some(Compression::None)),
        ("lz4", Some(Compression::Lz4)),
        ("zstd", Some(Compression::Zstd)),
        ("mono16", None),
        ("sqlite3, zstd per message", None),
    ] {
        let sqlite = name.starts_with("sqlite3");
        let path = dir
            .path()
            .join(if sqlite { "bag_0.db3" } else { "capture.mcap" });
        if sqlite {
            small_db3(&path);
        } else {
            small_capture(&path, compression);
        }
        let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
        assert!(
            cap.chunk_count() >= 12 || sqlite,
            "{name}: one frame a chunk"
        );
        let mut frames = cap.frames();
        // Three frames grow the buffers (and start the one-shot zstd decoder).
        for _ in 0..3 {
            frames.next_frame().unwrap().unwrap();
        }
        let mut n = 0;
        let allocated = counted(|| {
            while let Some(f) = frames.next_frame() {
                std::hint::black_box(f.unwrap().data[0]);
                n += 1;
            }
        });
        assert_eq!(n, 9, "{name}");
        assert_eq!(allocated, 0, "{name}: allocations while reading 9 frames");
    }
}
