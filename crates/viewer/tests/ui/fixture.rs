//! A small simulated capture shared by the tests: the standstill scenario at night, 40 m,
//! with the camera cut to 320x240 around the optical axis (same focal length: a crop).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use beacon_sim::{Lighting, Scenario, Simulator};
use host_decoder::capture::{CaptureWriter, WriterOptions};
use host_decoder::Mode;
use viewer::{ViewerApp, ViewerOptions};

/// Seconds simulated: enough for two loops of the 0.84 s identifier after the trigger settles.
pub const SECONDS: f64 = 3.0;

struct Fixture {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

fn write_capture(path: &Path) {
    let mut sc = Scenario::standstill(40.0, SECONDS, Lighting::Night);
    sc.camera.width = 320;
    sc.camera.height = 240;
    let sim = Simulator::new(sc, 7).expect("scenario");
    let (w, h) = (sim.width(), sim.height());
    let mut buf = vec![0u8; (w * h) as usize];
    let mut wr = CaptureWriter::create(path, &WriterOptions::default()).expect("writer");
    for i in 0..sim.frame_count() {
        let truth = sim.render(i, &mut buf);
        wr.write_frame(truth.t_ns, w, h, w, &buf).expect("frame");
        wr.write_ground_truth(truth.t_ns, &serde_json::to_string(&truth).expect("json"))
            .expect("truth");
    }
    wr.finish().expect("finish");
}

/// The capture (written once per test run).
pub fn capture() -> &'static Path {
    static F: OnceLock<Fixture> = OnceLock::new();
    &F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("standstill-40m.mcap");
        write_capture(&path);
        Fixture { _dir: dir, path }
    })
    .path
}

/// Viewer options for the capture, paper mode, at `frame`.
pub fn options(frame: usize) -> ViewerOptions {
    ViewerOptions {
        capture: capture().to_path_buf(),
        mode: Mode::Paper,
        frame,
        ..ViewerOptions::default()
    }
}

/// A viewer on the capture, decoded to the end and with `frame` loaded.
pub fn app(frame: usize) -> ViewerApp {
    let mut app = ViewerApp::open(&options(frame), None);
    assert_eq!(app.error(), None);
    app.wait_ready(Duration::from_secs(120)).expect("ready");
    assert!(app
        .session()
        .expect("session")
        .wait_done(Duration::from_secs(120)));
    app
}
