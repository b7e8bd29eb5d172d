//! Differential test: paper mode against the OpenCV peer (`shared/bench/refdecode.py`) on the
//! same simulated day and night frames: the same detections, tracks, positions and bits.
//!
//! The peer runs in a Python virtual environment under `target/peer-venv` (the one
//! `irbeacon bench --peer` uses), created with pip when missing; without python3 or pip the
//! test says so on stderr and passes without comparing.

use std::path::{Path, PathBuf};
use std::process::Command;

use beacon_capture::{
    CaptureWriter, Compression, FrameSource, McapCapture, OpenOptions, WriterOptions,
};
use beacon_core::{Id, PAPER_IDS};
use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::pipeline::{Decoder, DecoderConfig};
use host_decoder::Report;

fn shared_bench() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/bench")
}

/// The venv's python once it imports the peer's requirements (the one `irbeacon bench
/// --peer` makes), or why it cannot.
fn peer_python() -> Result<PathBuf, String> {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/peer-venv");
    beacon_eval::bench::peer::peer_python(&venv, &shared_bench().join("requirements.txt"))
        .map_err(|e| e.to_string())
}

/// Writes frames `first..first + count` of the drive to `path` (uncompressed MCAP).
fn write_drive(path: &Path, lighting: Lighting, first: usize, count: usize) {
    let sim = Simulator::new(Scenario::drive(lighting), 1).unwrap();
    let (w, h) = (sim.width(), sim.height());
    let mut buf = vec![0u8; w as usize * h as usize];
    let opts = WriterOptions {
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let mut wr = CaptureWriter::create(path, &opts).unwrap();
    for i in first..first + count {
        sim.render(i, &mut buf);
        wr.write_frame(sim.frame_time_ns(i), w, h, w, &buf).unwrap();
    }
    wr.finish().unwrap();
}

fn ours(path: &Path, ids: &[Id]) -> Report {
    let cap = McapCapture::open(path, &OpenOptions::default()).unwrap();
    let mut dec = Decoder::new(DecoderConfig::paper(), ids).unwrap();
    let mut frames = cap.frames();
    while let Some(f) = frames.next_frame() {
        dec.process(&f.unwrap());
    }
    dec.report("drive.mcap")
}

fn peer(python: &Path, path: &Path, ids: &[Id]) -> Report {
    let json = path.with_extension("peer.json");
    let list: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
    let out = Command::new(python)
        .arg(shared_bench().join("refdecode.py"))
        .arg("decode")
        .arg(path)
        .args(["--ids", &list.join(","), "--quiet", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "peer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
}

/// Compares two reports track by track; returns the differences found.
fn differences(a: &Report, b: &Report) -> Vec<String> {
    let mut d = Vec::new();
    if (a.frames, a.detections, a.tracks.len()) != (b.frames, b.detections, b.tracks.len()) {
        d.push(format!(
            "frames/detections/tracks: ours {}/{}/{}, peer {}/{}/{}",
            a.frames,
            a.detections,
            a.tracks.len(),
            b.frames,
            b.detections,
            b.tracks.len()
        ));
    }
    for (x, y) in a.tracks.iter().zip(&b.tracks) {
        let t = x.track;
        if x.path.len() != y.path.len() {
            d.push(format!(
                "track {t}: {} vs {} detections",
                x.path.len(),
                y.path.len()
            ));
            continue;
        }
        // Both round centroids to 0.01 px; allow one rounding step.
        for (p, q) in x.path.iter().zip(&y.path) {
            if p.0 != q.0 || (p.1 - q.1).abs() > 0.011 || (p.2 - q.2).abs() > 0.011 {
                d.push(format!("track {t}: at {:?} ours, {:?} peer", p, q));
                break;
            }
        }
        if x.bits != y.bits || x.bit_t_ns != y.bit_t_ns {
            d.push(format!("track {t}: bits ours {}, peer {}", x.bits, y.bits));
        }
        if x.beacon != y.beacon || x.recognitions_t_ns != y.recognitions_t_ns {
            d.push(format!(
                "track {t}: beacon ours {:?} at {:?}, peer {:?} at {:?}",
                x.beacon, x.recognitions_t_ns, y.beacon, y.recognitions_t_ns
            ));
        }
    }
    d
}

#[test]
fn paper_mode_agrees_with_the_opencv_peer_day_and_night() {
    let python = match peer_python() {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIP paper-vs-OpenCV differential test: {why}");
            return;
        }
    };
    let ids: Vec<Id> = PAPER_IDS.iter().map(|s| Id::parse(s).unwrap()).collect();
    let dir = tempfile::tempdir().unwrap();
    for (name, lighting) in [("day", Lighting::Day), ("night", Lighting::Night)] {
        let path = dir.path().join(format!("{name}.mcap"));
        // Three seconds, six seconds into the drive: all three beacons in view, bits decode.
        write_drive(&path, lighting, 600, 300);
        let (a, b) = (ours(&path, &ids), peer(&python, &path, &ids));
        assert!(
            a.detections > 300,
            "{name}: the beacons are detected ({} detections)",
            a.detections
        );
        assert!(
            a.tracks.iter().any(|t| t.bits.len() >= 12),
            "{name}: bits are decoded"
        );
        let diff = differences(&a, &b);
        assert!(
            diff.is_empty(),
            "{name}: paper mode differs from the peer:\n{}",
            diff.join("\n")
        );
    }
}
