//! The OpenCV peer (`shared/bench/refdecode.py`, the paper's pipeline in Python) on the same
//! frames as our paper mode, both reading the same MCAP, in a Python virtual environment
//! made on demand.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use beacon_capture::{
    CaptureWriter, Compression, FrameSource, McapCapture, OpenOptions, WriterOptions,
};
use beacon_core::Id;
use host_decoder::pipeline::DecoderConfig;
use host_decoder::session::{DecodeSession, SessionOptions};

use super::Frames;
use crate::error::{Error, Result};

/// Where the peer and its Python live.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerOptions {
    /// The peer script; `requirements.txt` beside it lists what it imports.
    pub script: PathBuf,
    /// The virtual environment (created when missing or incomplete).
    pub venv: PathBuf,
}

/// What the peer and our paper mode did on the same MCAP.
#[derive(Debug, Clone, PartialEq)]
pub struct PeerResult {
    /// The peer's frames per second, processing only.
    pub processing_fps: f64,
    /// The peer's frames per second, reading included.
    pub total_fps: f64,
    /// The peer's detections.
    pub detections: u64,
    /// Our paper mode's frames per second, reading the MCAP included (one thread).
    pub ours_mcap_fps: f64,
    /// Our paper mode's detections on the MCAP.
    pub ours_mcap_detections: u64,
}

fn command_failed(what: &str, out: &std::process::Output) -> Error {
    Error::Bench(format!(
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr).trim()
    ))
}

/// A Python with the peer's requirements: `venv` if it already imports them, else a new
/// virtual environment created there with pip.
pub fn peer_python(venv: &Path, requirements: &Path) -> Result<PathBuf> {
    let python = venv.join("bin/python");
    let ready = |p: &Path| {
        Command::new(p)
            .args(["-c", "import cv2, numpy, mcap, zstandard, lz4"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if python.exists() && ready(&python) {
        return Ok(python);
    }
    eprintln!(
        "creating a Python virtual environment for the OpenCV peer in {} (pip install -r {})",
        venv.display(),
        requirements.display()
    );
    let out = Command::new("python3")
        .args(["-m", "venv"])
        .arg(venv)
        .output()
        .map_err(|e| {
            Error::Bench(format!(
                "cannot run python3 -m venv (is python3 installed?): {e}"
            ))
        })?;
    if !out.status.success() {
        return Err(command_failed("python3 -m venv", &out));
    }
    let out = Command::new(venv.join("bin/pip"))
        .args(["install", "--quiet", "--disable-pip-version-check", "-r"])
        .arg(requirements)
        .output()
        .map_err(|e| {
            Error::Bench(format!(
                "cannot run pip in the new virtual environment: {e}"
            ))
        })?;
    if !out.status.success() {
        return Err(command_failed("pip install", &out));
    }
    if !ready(&python) {
        return Err(Error::Bench(format!(
            "{} still cannot import cv2/numpy/mcap after pip install",
            python.display()
        )));
    }
    Ok(python)
}

/// Writes `frames` to an MCAP in a scratch folder, decodes it with our paper mode and with
/// the peer, and removes the folder.
pub fn run(o: &PeerOptions, frames: &Frames, ids: &[Id]) -> Result<PeerResult> {
    if !o.script.is_file() {
        return Err(Error::Bench(format!(
            "peer script {} not found",
            o.script.display()
        )));
    }
    let python = peer_python(&o.venv, &o.script.with_file_name("requirements.txt"))?;
    let dir = std::env::temp_dir().join(format!("irbeacon-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let result = peer_in(&python, &o.script, &dir, frames, ids);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn peer_in(
    python: &Path,
    script: &Path,
    dir: &Path,
    frames: &Frames,
    ids: &[Id],
) -> Result<PeerResult> {
    let mcap = dir.join("frames.mcap");
    let opts = WriterOptions {
        compression: Compression::None,
        ..WriterOptions::default()
    };
    let mut w = CaptureWriter::create(&mcap, &opts)?;
    for i in 0..frames.count {
        let f = frames.frame(i);
        w.write_frame(f.t_ns, f.width, f.height, f.step, f.data)?;
    }
    w.finish()?;

    // Ours on the same file, reading included (single-threaded).
    let t0 = Instant::now();
    let cap = McapCapture::open(&mcap, &OpenOptions::default())?;
    let strict = SessionOptions {
        strict: true,
        ..SessionOptions::default()
    };
    let mut session = DecodeSession::new("frames.mcap", DecoderConfig::paper(), ids, strict)?;
    let mut src = cap.frames();
    while let Some(f) = src.next_frame() {
        session.feed(f, &mut ())?;
    }
    let ours_mcap_fps = frames.count as f64 / t0.elapsed().as_secs_f64();
    let ours_mcap_detections = session.report().detections;

    let json = dir.join("peer.json");
    let id_list: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
    eprintln!("running the OpenCV peer on {} frames", frames.count);
    let out = Command::new(python)
        .arg(script)
        .arg("decode")
        .arg(&mcap)
        .args(["--ids", &id_list.join(","), "--quiet", "--json"])
        .arg(&json)
        .output()
        .map_err(|e| Error::Bench(format!("cannot run {}: {e}", script.display())))?;
    if !out.status.success() {
        return Err(command_failed("the peer", &out));
    }
    let text = std::fs::read_to_string(&json)
        .map_err(|e| Error::Bench(format!("cannot read {}: {e}", json.display())))?;
    parse_peer_report(&text, ours_mcap_fps, ours_mcap_detections)
}

/// The peer's timings and detections from its JSON report.
fn parse_peer_report(
    text: &str,
    ours_mcap_fps: f64,
    ours_mcap_detections: u64,
) -> Result<PeerResult> {
    let v: serde_json::Value = serde_json::from_str(text)
        .map_err(|e| Error::Bench(format!("the peer's report is not JSON: {e}")))?;
    let num = |p: &str| {
        v.pointer(p)
            .and_then(serde_json::Value::as_f64)
            .ok_or_else(|| Error::Bench(format!("the peer's report lacks {p}")))
    };
    Ok(PeerResult {
        processing_fps: num("/timing/processing_fps")?,
        total_fps: num("/timing/total_fps")?,
        detections: num("/detections")? as u64,
        ours_mcap_fps,
        ours_mcap_detections,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peer_report_gives_its_timings_or_says_what_is_missing() {
        let r = parse_peer_report(
            r#"{"detections": 42, "timing": {"processing_fps": 12.5, "total_fps": 10.0}}"#,
            400.0,
            41,
        )
        .unwrap();
        assert_eq!(
            (r.processing_fps, r.total_fps, r.detections),
            (12.5, 10.0, 42)
        );
        let e = parse_peer_report(r#"{"detections": 1}"#, 1.0, 1).unwrap_err();
        assert!(e.to_string().contains("/timing/processing_fps"), "{e}");
        assert!(parse_peer_report("nope", 1.0, 1).is_err());
    }

    #[test]
    fn a_missing_script_is_named() {
        let o = PeerOptions {
            script: PathBuf::from("/nonexistent/refdecode.py"),
            venv: PathBuf::from("/nonexistent/venv"),
        };
        let frames = Frames {
            width: 64,
            height: 64,
            period_ns: 10_000_000,
            pixels: vec![0; 64 * 64],
            count: 1,
        };
        let e = run(&o, &frames, &crate::paper::ids())
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/refdecode.py"), "{e}");
    }
}
