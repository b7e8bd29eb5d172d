//! Issue 14, long recordings: a seek restores the nearest checkpoint and decodes on, giving what
//! a straight decode to that frame gives; the timeline holds bounded memory however long the
//! capture.

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use beacon_capture::{open_capture, CaptureWriter, FrameSource, WriterOptions};
use beacon_core::Id;
use host_decoder::pipeline::Decoder;
use host_decoder::DecoderConfig;
use viewer::model::{decode_capture, CaptureInfo, FrameResult, Timeline, DETAIL_FRAMES};
use viewer::seek::{Checkpoints, SeekEngine};
use viewer::session::BackgroundDecode;

use egui_kittest::kittest::Queryable;

use crate::fixture;

fn ids() -> Vec<Id> {
    vec![Id::parse_len("000100110010", 12).unwrap()]
}

/// A directory on disk for spilled checkpoints (the system's temporary directory may be a
/// tmpfs, which a store does not spill into).
fn on_disk() -> &'static Path {
    Path::new(env!("CARGO_TARGET_TMPDIR"))
}

/// Decodes `info` forward as the viewer's decoder thread does, keeping checkpoints.
fn forward(info: &CaptureInfo, cfg: &DecoderConfig, every: usize, max: usize) -> Checkpoints {
    forward_into(info, cfg, Checkpoints::new(every, max, usize::MAX))
}

/// The same into the store `ck`.
fn forward_into(info: &CaptureInfo, cfg: &DecoderConfig, mut ck: Checkpoints) -> Checkpoints {
    let mut dec = Decoder::new(cfg.clone(), &ids()).unwrap();
    let cap = open_capture(&info.path, &info.options).unwrap();
    let mut frames = cap.frames();
    while let Some(f) = frames.next_frame() {
        let f = f.unwrap();
        ck.offer(f.index, &dec);
        dec.process(&f);
    }
    ck
}

/// A straight decode from the first frame to `frame`: the decoder and the viewer's timeline.
fn straight(info: &CaptureInfo, cfg: &DecoderConfig, frame: usize) -> (Decoder, Timeline) {
    let mut dec = Decoder::new(cfg.clone(), &ids()).unwrap();
    let mut tl = Timeline::new(info.frame_count, &ids());
    let cap = open_capture(&info.path, &info.options).unwrap();
    let mut frames = cap.frames();
    while let Some(f) = frames.next_frame() {
        let f = f.unwrap();
        dec.process(&f);
        tl.observe(f.index, f.t_ns, &dec);
        if f.index == frame {
            break;
        }
    }
    (dec, tl)
}

#[test]
fn seeks_back_and_forth_give_what_a_straight_decode_gives() {
    let info = CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    let cap = open_capture(&info.path, &info.options).unwrap();
    for (cfg, spill) in [
        (DecoderConfig::paper(), false),
        (DecoderConfig::robust(), false),
        (DecoderConfig::robust(), true),
    ] {
        let store = Checkpoints::new(20, 64, usize::MAX);
        let store = if spill {
            store.spilling_in(on_disk(), u64::MAX)
        } else {
            store
        };
        let ck = Mutex::new(forward_into(&info, &cfg, store));
        assert_eq!(ck.lock().unwrap().len(), 15);
        assert_eq!(ck.lock().unwrap().disk_bytes() > 0, spill);
        let mut engine = SeekEngine::new(&cap, &info, &ids());
        // Back, forward, one step on (no restore), far back, to the very start and end.
        for (want, restore) in [
            (250, Some(240)),
            (37, Some(20)),
            (38, None),
            (131, Some(120)),
            (0, Some(0)),
            (299, Some(280)),
            (298, Some(280)),
        ] {
            let mut last: Option<FrameResult> = None;
            let out = engine
                .seek(want, 1, &ck, &mut |r| last = Some(r))
                .unwrap_or_else(|e| panic!("seek to {want}: {e}"));
            assert_eq!(out.restored, restore, "frame {want}");
            let (dec, tl) = straight(&info, &cfg, want);
            let mode = cfg.mode_name();
            // The decoder's whole state: the report it would write now.
            assert_eq!(
                engine.decoder().unwrap().report("c"),
                dec.report("c"),
                "{mode} frame {want}"
            );
            // What the views show at that frame: its detections, rejections and live tracks.
            let last = last.expect("a frame result");
            // (Debug text: the paper detector's SNR is NaN, which equals nothing.)
            assert_eq!(
                format!("{:?}", Some(&last)),
                format!("{:?}", tl.frame(want)),
                "{mode} frame {want}"
            );
            let straight_live: Vec<_> = tl.tracks.values().filter(|t| !t.closed).collect();
            let seek_live: Vec<_> = engine.live_tracks().collect();
            assert_eq!(seek_live.len(), straight_live.len(), "{mode} frame {want}");
            for (a, b) in seek_live.iter().zip(&straight_live) {
                assert_eq!(a.number, b.number);
                assert_eq!(a.path, b.path, "{mode} frame {want} track {}", a.number);
                assert_eq!(a.estimates, b.estimates);
                assert_eq!(a.bits, b.bits, "{mode} frame {want} track {}", a.number);
                assert_eq!(a.bit_t_ns, b.bit_t_ns);
                assert_eq!(a.recognitions, b.recognitions);
                assert_eq!(a.beacon, b.beacon);
            }
        }
    }
}

#[test]
fn checkpoints_thin_to_stay_under_their_cap() {
    let info = CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    let cfg = DecoderConfig::paper();
    // 300 frames, one every 10, at most 8: 10 -> 20 -> 40 (8 kept: 0, 40, ..., 280).
    let ck = forward(&info, &cfg, 10, 8);
    assert_eq!(ck.every(), 40);
    assert_eq!(ck.thinned(), 2);
    assert_eq!(
        ck.frames().collect::<Vec<_>>(),
        [0, 40, 80, 120, 160, 200, 240, 280]
    );
    let cap = open_capture(&info.path, &info.options).unwrap();
    let ck = Mutex::new(ck);
    let mut engine = SeekEngine::new(&cap, &info, &ids());
    let out = engine.seek(279, 1, &ck, &mut |_| {}).unwrap();
    assert_eq!((out.restored, out.decoded), (Some(240), 40));
    assert!(engine.seek(300, 1, &ck, &mut |_| {}).is_err());
}

#[test]
fn a_spilling_store_keeps_one_file_a_checkpoint_and_refuses_a_damaged_one() {
    let info = CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    let cfg = DecoderConfig::robust();
    let files = |dir: &Path| std::fs::read_dir(dir).unwrap().count();
    // 300 frames, one every 10, at most 8: thinned twice, the dropped ones' files gone.
    let ck = forward_into(
        &info,
        &cfg,
        Checkpoints::new(10, 8, usize::MAX).spilling_in(on_disk(), u64::MAX),
    );
    assert_eq!(ck.spill_error(), None);
    assert_eq!((ck.every(), ck.len()), (40, 8));
    let dir = ck.spill_dir().unwrap().to_path_buf();
    assert_eq!(files(&dir), 8);
    // A disk limit thins the same way: here to about two checkpoints' bulk state.
    let one = ck.disk_bytes() / 8;
    let small = forward_into(
        &info,
        &cfg,
        Checkpoints::new(10, 64, usize::MAX).spilling_in(on_disk(), 3 * one),
    );
    assert!(
        small.disk_bytes() <= 3 * one && small.len() <= 3,
        "{}",
        small.len()
    );
    assert_eq!(files(small.spill_dir().unwrap()), small.len());
    // A file overwritten by something else is an error naming it, never a wrong state.
    let (at, state) = ck.at_or_before(150).unwrap();
    assert_eq!(at, 120);
    assert!(state.restore().is_ok());
    let file = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.file_name().unwrap().to_string_lossy().starts_with("120-"))
        .unwrap();
    let good = std::fs::read(&file).unwrap();
    let mut bulk = zstd::bulk::decompress(&good, 1 << 30).unwrap();
    bulk[3] ^= 0xff;
    std::fs::write(&file, zstd::bulk::compress(&bulk, 1).unwrap()).unwrap();
    let e = state.restore().unwrap_err();
    assert!(
        e.contains(&file.display().to_string()) && e.contains("wrong tag"),
        "{e}"
    );
    bulk.truncate(100);
    std::fs::write(&file, zstd::bulk::compress(&bulk, 1).unwrap()).unwrap();
    let e = state.restore().unwrap_err();
    assert!(e.contains("bytes of bulk state"), "{e}");
    std::fs::write(&file, &good[..good.len() / 2]).unwrap();
    let e = state.restore().unwrap_err();
    assert!(e.contains(&file.display().to_string()), "{e}");
    std::fs::write(&file, &good).unwrap();
    assert!(state.restore().is_ok());
    // The directory goes with the store and the last handle.
    drop((ck, state));
    assert!(!dir.exists());
}

#[test]
fn the_spill_directories_of_dead_viewers_are_removed() {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let parent = tempfile::tempdir_in(on_disk()).unwrap();
    // A process id that no process has now.
    let dead = (1..4_000_000u32)
        .rev()
        .find(|p| !Path::new(&format!("/proc/{p}")).exists())
        .unwrap();
    let stale = parent
        .path()
        .join(format!("irbeacon-checkpoints-{dead}-x1"));
    let live = parent
        .path()
        .join(format!("irbeacon-checkpoints-{}-x2", std::process::id()));
    let other = parent.path().join("irbeacon-checkpoints-notapid");
    for d in [&stale, &live, &other] {
        std::fs::create_dir(d).unwrap();
        std::fs::write(d.join("0-1.bulk.zst"), b"x").unwrap();
    }
    let ck = Checkpoints::new(10, 8, usize::MAX).spilling_in(parent.path(), u64::MAX);
    assert!(!stale.exists());
    assert!(live.exists() && other.exists());
    let own = ck.spill_dir().unwrap();
    let name = own.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        name.starts_with(&format!("irbeacon-checkpoints-{}-", std::process::id())),
        "{name}"
    );
    assert_eq!(viewer::seek::remove_stale_spills(parent.path()), 0);
}

#[test]
fn a_store_does_not_spill_into_memory() {
    // Where /dev/shm is a tmpfs (as on most Linux systems), spilling there would take memory.
    let mounts = std::fs::read_to_string("/proc/mounts").unwrap_or_default();
    let shm_is_tmpfs = mounts.lines().any(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        f.get(1) == Some(&"/dev/shm") && f.get(2) == Some(&"tmpfs")
    });
    if !shm_is_tmpfs {
        return;
    }
    let ck = Checkpoints::new(10, 8, usize::MAX).spilling_in(Path::new("/dev/shm"), u64::MAX);
    assert_eq!(ck.spill_dir(), None);
    let e = ck.spill_error().unwrap();
    assert!(e.contains("tmpfs") && e.contains("TMPDIR"), "{e}");
    // It still keeps checkpoints, in memory.
    let info = CaptureInfo::open(fixture::capture(), &Default::default()).unwrap();
    let ck = forward_into(&info, &DecoderConfig::robust(), ck);
    assert_eq!((ck.len(), ck.disk_bytes()), (8, 0));
    // A directory on disk is used.
    let disk = Checkpoints::new(10, 8, usize::MAX).spilling_in(on_disk(), u64::MAX);
    assert!(disk.spill_dir().is_some(), "{:?}", disk.spill_error());
}

/// A capture of `n` frames 160x120 in which a beacon-shaped blob jumps to a new place every
/// 25 frames: each place starts a track that is never recognised (its bits never change) and
/// ends when the blob jumps.
fn write_jumping(path: &Path, n: usize) {
    use host_decoder::reference::{Reference, ReferenceParams};
    let one = Reference::render(&ReferenceParams {
        peak: 60.0,
        ..ReferenceParams::default()
    });
    let k = one.width;
    let (w, h) = (160usize, 120usize);
    let mut wr = CaptureWriter::create(
        path,
        &WriterOptions {
            chunk_size: Some(64 << 10),
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let mut buf = vec![0u8; w * h];
    // Places on a 4 x 3 grid, 40 px apart, visited in an order that never repeats a place or
    // its neighbours back to back.
    let grid = |p: usize| {
        let c = (p * 5) % 12;
        (4 + (c % 4) * 38, 4 + (c / 4) * 38)
    };
    for i in 0..n {
        buf.fill(1);
        let (x0, y0) = grid(i / 25);
        for y in 0..k {
            for x in 0..k {
                buf[(y0 + y) * w + x0 + x] = one.pixels[y * k + x].max(1);
            }
        }
        wr.write_frame(i as u64 * 10_000_000, w as u32, h as u32, w as u32, &buf)
            .unwrap();
    }
    wr.finish().unwrap();
}

#[test]
fn the_timeline_holds_bounded_memory_over_a_long_capture_and_seeks_anywhere() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("jumping.mcap");
    let n = 3000;
    write_jumping(&path, n);
    let info = CaptureInfo::open(&path, &Default::default()).unwrap();
    let cfg = DecoderConfig::robust();
    let session = BackgroundDecode::start(&info, cfg.clone(), ids(), None);
    assert!(session.wait_done(Duration::from_secs(120)));
    {
        let tl = session.timeline();
        assert_eq!(tl.error, None);
        let held = tl.held();
        assert_eq!(held.summaries, n);
        assert_eq!(held.details, DETAIL_FRAMES);
        // One track a place (120 places): the closed ones, never recognised, are dropped.
        assert!(tl.tracks_dropped >= 100, "{} dropped", tl.tracks_dropped);
        assert!(held.tracks <= 3, "{} tracks kept", held.tracks);
        assert!(
            held.track_samples <= 3 * 2 * 25,
            "{} samples",
            held.track_samples
        );
        // The frames kept in full are those around the focus (the first frame: nothing has
        // moved it).
        assert_eq!(tl.focus, 0);
        assert!(tl.frame(0).is_some() && tl.frame(DETAIL_FRAMES).is_none());
    }
    assert_eq!(session.checkpoints().len(), n / 100);
    // A frame no longer kept is decoded again from a checkpoint, as a straight decode has it.
    for want in [100usize, 2950, 1234, 7] {
        session.timeline().focus = want;
        let out = session
            .seek_blocking(want, Duration::from_secs(60))
            .unwrap();
        assert_eq!(out.restored, Some(want / 100 * 100), "frame {want}");
        let tl = session.timeline();
        let direct = decode_capture(&info, &cfg, &ids(), Some(want)).unwrap();
        assert_eq!(
            format!("{:?}", tl.frame(want)),
            format!("{:?}", direct.frame(want)),
            "frame {want}"
        );
        assert_eq!(tl.seek_frame, Some(want));
        let live: Vec<u64> = direct
            .tracks
            .values()
            .filter(|t| !t.closed)
            .map(|t| t.number)
            .collect();
        assert_eq!(tl.seek_tracks.keys().copied().collect::<Vec<_>>(), live);
        assert!(tl.held().details <= DETAIL_FRAMES);
    }
}

/// The window: a frame whose full result was dropped is decoded again when it is shown.
#[test]
fn the_viewer_shows_a_dropped_frame_after_decoding_it_again() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("jumping.mcap");
    write_jumping(&path, 3000);
    let opts = viewer::ViewerOptions {
        capture: path,
        decoder: host_decoder::DecoderConfig::robust(),
        frame: 2900,
        ..viewer::ViewerOptions::default()
    };
    let mut app = viewer::ViewerApp::open(&opts, None);
    app.wait_ready(Duration::from_secs(60)).unwrap();
    assert!(app.session().unwrap().wait_done(Duration::from_secs(60)));
    // Frame 600 was decoded while the first 512 frames were kept, and never again since.
    app.set_frame(600);
    assert!(app.session().unwrap().timeline().frame(600).is_none());
    let mut h = viewer::screenshot::harness(app, [1200.0, 800.0]);
    // The first pass asks for it (and shows "decoding the frame again from a checkpoint"
    // until the seeker is done: not asserted, the seek may be done within the pass).
    h.run_steps(1);
    for _ in 0..200 {
        if h.state().session().unwrap().timeline().seek_frame == Some(600) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    h.run_steps(2);
    h.get_by_label_contains("1 detections · 0 rejected");
    let tl = h.state().session().unwrap().timeline();
    assert_eq!(tl.seek_frame, Some(600));
    assert_eq!(tl.frame(600).map(|f| f.detections.len()), Some(1));
}
