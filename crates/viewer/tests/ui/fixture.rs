//! A small simulated capture shared by the tests: the standstill scenario at night, 40 m,
//! with the camera cut to 320x240 around the optical axis (same focal length: a crop).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use beacon_capture::{CaptureWriter, WriterOptions};
use beacon_sim::{Lighting, Scenario, Simulator};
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
        decoder: host_decoder::DecoderConfig::paper(),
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

/// Size of the synthetic capture.
pub const SYN_W: u32 = 200;
/// Rows of the synthetic capture.
pub const SYN_H: u32 = 150;
/// Where its beacon is (pixel centres at integers).
pub const SYN_BEACON: (usize, usize) = (130, 70);

fn write_synthetic(path: &Path) {
    use beacon_core::{symbol_at, Id, LineCode, Symbol};
    use host_decoder::reference::{Reference, ReferenceParams};
    let id = Id::parse_len("000100110010", 12).unwrap();
    let code = LineCode {
        bit_period_ns: 70_000_000,
        phase_ns: 0,
    };
    // Symbol 1 as the paper's reference shape, symbol 0 its mirror image, 60 DN at the peak.
    let one = Reference::render(&ReferenceParams {
        peak: 60.0,
        ..ReferenceParams::default()
    });
    let n = one.width;
    let (w, h) = (SYN_W as usize, SYN_H as usize);
    let mut wr = CaptureWriter::create(path, &WriterOptions::default()).expect("writer");
    let mut buf = vec![0u8; w * h];
    for i in 0..300usize {
        let t = i as u64 * 10_000_000;
        for (k, p) in buf.iter_mut().enumerate() {
            // Fixed dark noise 0..3 DN, the same every frame.
            *p = ((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 62) as u8;
        }
        let sym = symbol_at(&id, &code, t);
        for y in 0..n {
            for x in 0..n {
                let sx = if sym == Symbol::One { x } else { n - 1 - x };
                let v = one.pixels[y * n + sx];
                let (px, py) = (SYN_BEACON.0 + x - n / 2, SYN_BEACON.1 + y - n / 2);
                buf[py * w + px] = buf[py * w + px].max(v);
            }
        }
        // A one-pixel glint (box area 1) and a lamp too large for the box-area test.
        buf[110 * w + 40] = 40;
        for y in 20..44 {
            for x in 28..52 {
                if (x as i32 - 40).pow(2) + (y as i32 - 32).pow(2) <= 144 {
                    buf[y * w + x] = 200;
                }
            }
        }
        wr.write_frame(t, SYN_W, SYN_H, SYN_W, &buf).expect("frame");
        let bit = u8::from(sym == Symbol::One);
        let truth = format!(
            r#"{{"frame":{i},"t_ns":{t},"beacons":[{{"id":"000100110010","pixel":[{},{}],"distance_m":25.0,"in_view":true,"bit":{bit}}}]}}"#,
            SYN_BEACON.0, SYN_BEACON.1
        );
        wr.write_ground_truth(t, &truth).expect("truth");
    }
    wr.finish().expect("finish");
}

/// A synthetic capture that depends on neither the simulator nor the decoder's tuning: the
/// paper's reference shape flipping with the line code, a glint and a lamp, 3 s at 100 Hz.
pub fn synthetic() -> &'static Path {
    static F: OnceLock<Fixture> = OnceLock::new();
    &F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("synthetic.mcap");
        write_synthetic(&path);
        Fixture { _dir: dir, path }
    })
    .path
}

/// A viewer on the synthetic capture (paper mode), decoded to the end, at `frame`.
pub fn synthetic_app(frame: usize) -> ViewerApp {
    let opts = ViewerOptions {
        capture: synthetic().to_path_buf(),
        decoder: host_decoder::DecoderConfig::paper(),
        frame,
        ..ViewerOptions::default()
    };
    let mut app = ViewerApp::open(&opts, None);
    assert_eq!(app.error(), None);
    app.wait_ready(Duration::from_secs(120)).expect("ready");
    assert!(app
        .session()
        .expect("session")
        .wait_done(Duration::from_secs(120)));
    app
}
