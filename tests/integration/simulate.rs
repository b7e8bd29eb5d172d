//! `irbeacon simulate`: the capture it writes holds exactly the simulator's frames and ground
//! truth, read back with this project's reader and, where Python is available, with the
//! Python `mcap` library and an independent CDR parse.

use std::path::{Path, PathBuf};
use std::process::Command;

use beacon_capture::{open_capture, FrameSource, OpenOptions};
use beacon_sim::{FrameTruth, Scenario, Simulator};

use crate::util::{irbeacon, stderr, stdout};

/// A small scenario (so the debug binary renders it quickly) with a beacon, the sun, glints.
fn small_scenario() -> Scenario {
    let mut sc = Scenario::drive(beacon_sim::Lighting::Day);
    sc.camera.width = 320;
    sc.camera.height = 240;
    sc.camera.focal_px = 400.0;
    sc.duration_s = 0.12;
    sc.name = "small".into();
    sc
}

fn simulate(args: &[&str]) {
    let o = irbeacon(args);
    assert!(
        o.status.success(),
        "simulate {args:?} failed: {}",
        stderr(&o)
    );
}

/// What the simulator renders for `sc` and `seed`: per frame (t_ns, pixel sum, bytes, truth).
fn expected(sc: &Scenario, seed: u64) -> Vec<(u64, u64, Vec<u8>, FrameTruth)> {
    let sim = Simulator::new(sc.clone(), seed).unwrap();
    let mut frames = sim.frames();
    let mut out = Vec::new();
    while let Some((truth, img)) = frames.next_frame() {
        let sum = img.iter().map(|&p| u64::from(p)).sum();
        out.push((truth.t_ns, sum, img.to_vec(), truth.clone()));
    }
    out
}

#[test]
fn scenario_file_round_trips_through_the_project_reader() {
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("small.toml");
    let sc = small_scenario();
    std::fs::write(&toml, sc.to_toml_string()).unwrap();
    for (comp, seed) in [("none", 3u64), ("lz4", 4), ("zstd", 5)] {
        let out = dir.path().join(format!("run-{comp}.mcap"));
        let seed_s = seed.to_string();
        simulate(&[
            "simulate",
            "--scenario",
            toml.to_str().unwrap(),
            "--seed",
            &seed_s,
            "--compression",
            comp,
            "-o",
            out.to_str().unwrap(),
        ]);
        let want = expected(&sc, seed);
        assert_eq!(want.len(), 12);
        let cap = open_capture(&out, &OpenOptions::default()).unwrap();
        let mut frames = cap.frames();
        let mut n = 0;
        while let Some(f) = frames.next_frame() {
            let f = f.unwrap();
            let (t, _, bytes, _) = &want[n];
            assert_eq!((f.width, f.height, f.step), (320, 240, 320));
            assert_eq!(f.t_ns, *t, "{comp} frame {n}");
            assert_eq!(&f.data[..320 * 240], &bytes[..], "{comp} frame {n}");
            n += 1;
        }
        assert_eq!(n, want.len(), "{comp}");
    }
}

#[test]
fn the_capture_holds_the_vehicle_sensors_stamped_with_their_sample_times() {
    use beacon_capture::messages::{CameraInfo, Imu, NavSatFix, Odometry};
    use beacon_capture::ros::read_messages;
    use beacon_capture::McapCapture;
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("small.toml");
    let mut sc = small_scenario();
    sc.duration_s = 0.5;
    std::fs::write(&toml, sc.to_toml_string()).unwrap();
    let out = dir.path().join("run.mcap");
    simulate(&[
        "simulate",
        "--scenario",
        toml.to_str().unwrap(),
        "--seed",
        "4",
        "-o",
        out.to_str().unwrap(),
    ]);
    let cap = McapCapture::open(&out, &OpenOptions::default()).unwrap();
    let sim = Simulator::new(sc.clone(), 4).unwrap();
    let (mut odo, mut imu, mut gnss) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..sim.frame_count() {
        let s = sim.sensors(i);
        odo.extend(s.odometry);
        imu.extend(s.imu);
        gnss.extend(s.gnss);
    }
    // 0.5 s at 50, 200 and 5 Hz.
    assert_eq!((odo.len(), imu.len(), gnss.len()), (25, 100, 3));
    let o = read_messages::<Odometry>(&cap, "/odom").unwrap();
    assert_eq!(o.len(), odo.len());
    for (m, s) in o.iter().zip(&odo) {
        assert_eq!(
            (m.t_ns, m.log_time_ns, m.msg.header.stamp_ns),
            (s.t_ns, s.t_ns, s.t_ns)
        );
        assert_eq!(m.msg.header.frame_id, "odom");
        assert_eq!(m.msg.child_frame_id, "base_link");
        assert_eq!(m.msg.twist.twist.linear.x, s.speed_mps);
        assert_eq!(m.msg.twist.twist.angular.z, s.yaw_rate_rad_s);
        let cov = &m.msg.twist.covariance;
        assert_eq!(cov[0], s.speed_sigma_mps * s.speed_sigma_mps);
        assert_eq!(cov[35], s.yaw_rate_sigma_rad_s * s.yaw_rate_sigma_rad_s);
        assert_eq!(
            m.msg.pose.covariance[0], -1.0,
            "dead-reckoned pose, not estimated"
        );
    }
    // The dead-reckoned pose advances by the measured speeds.
    let last = &o.last().unwrap().msg.pose.pose.position;
    let travelled: f64 = odo[1..].iter().map(|s| s.speed_mps * 0.02).sum();
    assert!(
        travelled > 0.1 && (last.x - travelled).abs() < 1e-3,
        "{last:?} {travelled}"
    );
    let m = read_messages::<Imu>(&cap, "/imu/data").unwrap();
    assert_eq!(m.len(), imu.len());
    for (m, s) in m.iter().zip(&imu) {
        assert_eq!(m.t_ns, s.t_ns);
        let w = &m.msg.angular_velocity;
        assert_eq!([w.x, w.y, w.z], s.angular_velocity);
        assert_eq!(m.msg.linear_acceleration.z, s.linear_acceleration[2]);
        assert_eq!(m.msg.orientation_covariance[0], -1.0);
        assert_eq!(
            m.msg.angular_velocity_covariance[8],
            s.gyro_sigma_rad_s.powi(2)
        );
    }
    let f = read_messages::<NavSatFix>(&cap, "/fix").unwrap();
    assert_eq!(f.len(), gnss.len());
    for (m, s) in f.iter().zip(&gnss) {
        assert_eq!(m.t_ns, s.t_ns);
        assert_eq!(
            (m.msg.latitude, m.msg.longitude),
            (s.latitude_deg, s.longitude_deg)
        );
        assert_eq!(m.msg.position_covariance[0], s.variance_enu_m2[0]);
        assert_eq!(
            m.msg.position_covariance_type,
            NavSatFix::COVARIANCE_TYPE_DIAGONAL_KNOWN
        );
    }
    let info = read_messages::<CameraInfo>(&cap, "/camera/camera_info").unwrap();
    assert_eq!(info.len(), sim.frame_count(), "one calibration per image");
    let c = sim.calibration();
    for (k, m) in info.iter().enumerate() {
        assert_eq!(m.t_ns, sim.frame_time_ns(k));
        assert_eq!(m.msg.header.frame_id, "camera");
        assert_eq!((m.msg.width, m.msg.height), (320, 240));
        assert_eq!((m.msg.k, m.msg.p), (c.k(), c.p()));
        assert_eq!(m.msg.distortion_model, "plumb_bob");
        assert_eq!(m.msg.d, c.distortion.to_vec());
    }

    // --no-sensors leaves them out.
    let bare = dir.path().join("bare.mcap");
    simulate(&[
        "simulate",
        "--scenario",
        toml.to_str().unwrap(),
        "--no-sensors",
        "-o",
        bare.to_str().unwrap(),
    ]);
    let cap = McapCapture::open(&bare, &OpenOptions::default()).unwrap();
    let mut topics: Vec<&str> = cap.channels().iter().map(|c| c.topic.as_str()).collect();
    topics.sort_unstable();
    assert_eq!(topics, ["/camera/image_raw", "/irbeacon/ground_truth"]);
}

#[test]
fn print_scenario_is_a_loadable_preset() {
    let o = irbeacon(&["simulate", "drive", "--night", "--print-scenario"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sc = Scenario::from_toml_str(&stdout(&o)).unwrap();
    assert_eq!(sc, Scenario::drive(beacon_sim::Lighting::Night));
    let o = irbeacon(&[
        "simulate",
        "standstill",
        "--distance",
        "120",
        "--seconds",
        "3",
        "--print-scenario",
    ]);
    let sc = Scenario::from_toml_str(&stdout(&o)).unwrap();
    assert_eq!(sc.duration_s, 3.0);
    let b = &sc.beacons[0].position;
    let cam_z = sc.camera.mount.height_m;
    let d = (b[0].powi(2) + b[1].powi(2) + (b[2] - cam_z).powi(2)).sqrt();
    assert!((d - 120.0).abs() < 1e-9, "{d}");
}

#[test]
fn camera_and_defect_options_reach_the_renderer() {
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("small.toml");
    let sc = small_scenario();
    std::fs::write(&toml, sc.to_toml_string()).unwrap();
    let out = dir.path().join("nuisances.mcap");
    let calib = dir.path().join("camera.yaml");
    simulate(&[
        "simulate",
        "--scenario",
        toml.to_str().unwrap(),
        "--fps",
        "50",
        "--exposure-us",
        "300",
        "--line-time-us",
        "20",
        "--motion-blur",
        "--distortion=-0.1,0.02,0.001,-0.001",
        "--hot-pixel",
        "5,6,70",
        "--hot-pixel",
        "300,200,40",
        "--calibration",
        calib.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let mut want_sc = sc.clone();
    let cam = &mut want_sc.camera;
    cam.fps = 50.0;
    cam.exposure_us = 300.0;
    cam.line_time_us = 20.0;
    cam.motion_blur = true;
    cam.distortion.k1 = -0.1;
    cam.distortion.k2 = 0.02;
    cam.distortion.p1 = 0.001;
    cam.distortion.p2 = -0.001;
    for (x, y, dn) in [(5, 6, 70.0), (300, 200, 40.0)] {
        want_sc
            .sensor
            .defects
            .push(beacon_sim::scenario::DefectConfig {
                kind: beacon_sim::scenario::DefectKind::Hot,
                level_dn: dn,
                pixel: Some([x, y]),
                near_beacon: None,
                offset_px: [0.0; 2],
            });
    }
    let want = expected(&want_sc, 1);
    assert_eq!(want.len(), 6);
    let cap = open_capture(&out, &OpenOptions::default()).unwrap();
    let mut frames = cap.frames();
    let mut n = 0;
    while let Some(f) = frames.next_frame() {
        let f = f.unwrap();
        let (t, _, bytes, _) = &want[n];
        assert_eq!(f.t_ns, *t, "frame {n}");
        assert_eq!(&f.data[..320 * 240], &bytes[..], "frame {n}");
        assert!(f.data[6 * 320 + 5] >= 71);
        n += 1;
    }
    assert_eq!(n, 6);
    let yaml = std::fs::read_to_string(&calib).unwrap();
    assert!(yaml.contains("image_width: 320"), "{yaml}");
    assert!(
        yaml.contains("data: [-0.1, 0.02, 0.001, -0.001, 0.0]"),
        "{yaml}"
    );
}

#[test]
fn stress_cases_are_listed_and_render_by_name() {
    let o = irbeacon(&["simulate", "--list-stress"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let list = stdout(&o);
    for c in beacon_sim::stress::cases() {
        assert!(list.contains(&c.name), "{list}");
        assert!(
            list.contains(&format!("--ids {}", c.ids.join(","))),
            "{list}"
        );
    }
    let o = irbeacon(&[
        "simulate",
        "--stress",
        "hot-pixel-3px-75m",
        "--seconds",
        "2",
        "--print-scenario",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sc = Scenario::from_toml_str(&stdout(&o)).unwrap();
    let mut want = beacon_sim::stress::case_named("hot-pixel-3px-75m")
        .unwrap()
        .scenario;
    want.duration_s = 2.0;
    assert_eq!(sc, want);
    let o = irbeacon(&["simulate", "street-hard", "--night", "--print-scenario"]);
    let sc = Scenario::from_toml_str(&stdout(&o)).unwrap();
    assert_eq!(sc, Scenario::street_hard(beacon_sim::Lighting::Night));
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("case.mcap");
    simulate(&[
        "simulate",
        "--stress",
        "unconfigured-60m",
        "--seconds",
        "0.03",
        "-o",
        out.to_str().unwrap(),
    ]);
    let cap = open_capture(&out, &OpenOptions::default()).unwrap();
    let mut frames = cap.frames();
    let mut n = 0;
    while let Some(f) = frames.next_frame() {
        assert_eq!(f.unwrap().width, 1600);
        n += 1;
    }
    assert_eq!(n, 3);
}

#[test]
fn bad_arguments_and_scenarios_exit_2_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mcap");
    let out_s = out.to_str().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "duration_s = 1.0\n[camera]\nfps = -5.0\n").unwrap();
    let typo = dir.path().join("typo.toml");
    std::fs::write(&typo, "[camera]\nfocal = 2.0\n").unwrap();
    let badid = dir.path().join("badid.toml");
    std::fs::write(
        &badid,
        "[[beacons]]\nid = \"0101010101\"\nposition = [10.0, 0.0, 2.0]\n",
    )
    .unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["simulate", "--scenario", bad.to_str().unwrap(), "-o", out_s],
            "camera.fps",
        ),
        (
            vec![
                "simulate",
                "--scenario",
                typo.to_str().unwrap(),
                "-o",
                out_s,
            ],
            "focal",
        ),
        (
            vec![
                "simulate",
                "--scenario",
                badid.to_str().unwrap(),
                "-o",
                out_s,
            ],
            "beacons[0].id",
        ),
        (
            vec!["simulate", "--scenario", "/nonexistent/s.toml", "-o", out_s],
            "/nonexistent/s.toml",
        ),
        (
            vec!["simulate", "standstill", "--distance", "0", "-o", out_s],
            "--distance",
        ),
        (
            vec!["simulate", "standstill", "--seconds", "nan", "-o", out_s],
            "--seconds",
        ),
        (vec!["simulate", "standstill"], "-o"),
        (
            vec!["simulate", "drive", "--distance", "50", "-o", out_s],
            "--distance",
        ),
        (
            vec![
                "simulate",
                "standstill",
                "--seconds",
                "0.01",
                "-o",
                "/nonexistent/dir/x.mcap",
            ],
            "/nonexistent/dir/x.mcap",
        ),
        (
            vec!["simulate", "--stress", "no-such-case", "-o", out_s],
            "clock+5pct-80m",
        ),
        (
            vec!["simulate", "standstill", "--hot-pixel", "3,4", "-o", out_s],
            "--hot-pixel 3,4",
        ),
        (
            vec![
                "simulate",
                "standstill",
                "--hot-pixel",
                "3000,4,60",
                "-o",
                out_s,
            ],
            "sensor.defects[0]",
        ),
        (
            vec![
                "simulate",
                "standstill",
                "--distortion=-0.9,0,0,0",
                "-o",
                out_s,
            ],
            "camera.distortion",
        ),
        (
            vec!["simulate", "drive", "--line-time-us", "20", "-o", out_s],
            "camera.line_time_us",
        ),
        (
            vec!["simulate", "drive", "--distortion", "0.1,0.2", "-o", out_s],
            "--distortion 0.1,0.2",
        ),
    ];
    for (args, needle) in cases {
        let o = irbeacon(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(needle), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{args:?}: {e}");
    }
}

/// A Python with the `mcap` package in a venv under the target dir, or `None` (and why).
fn python_with_mcap() -> Result<PathBuf, String> {
    let base = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("py-mcap-venv");
    let py = base.join("bin/python");
    let has_mcap = |py: &Path| {
        Command::new(py)
            .args(["-c", "import mcap.reader"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if py.exists() && has_mcap(&py) {
        return Ok(py);
    }
    let venv = Command::new("python3")
        .args(["-m", "venv", base.to_str().unwrap()])
        .output();
    match venv {
        Err(e) => return Err(format!("python3 not runnable: {e}")),
        Ok(o) if !o.status.success() => {
            return Err(format!(
                "python3 -m venv failed: {}",
                String::from_utf8_lossy(&o.stderr)
            ))
        }
        Ok(_) => {}
    }
    let pip = Command::new(&py)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "mcap",
            "lz4",
            "zstandard",
        ])
        .output();
    match pip {
        Err(e) => Err(format!("pip not runnable: {e}")),
        Ok(o) if !o.status.success() => Err(format!(
            "pip install mcap failed: {}",
            String::from_utf8_lossy(&o.stderr)
        )),
        Ok(_) if has_mcap(&py) => Ok(py),
        Ok(_) => Err("mcap still not importable after pip install".into()),
    }
}

/// Reads a capture with the Python `mcap` library, parsing the CDR images by hand (not with
/// any ROS library), and prints one JSON object.
const PY_READER: &str = r#"
import json, struct, sys
from mcap.reader import make_reader
from mcap.decoder import DecoderFactory  # noqa: F401  (the library must import cleanly)

def parse_image(b):
    assert b[:4] == b"\x00\x01\x00\x00", b[:4]
    body = b[4:]
    pos = 0
    def align(n):
        nonlocal pos
        pos += (-pos) % n
    def u32():
        nonlocal pos
        align(4)
        v = struct.unpack_from("<I", body, pos)[0]
        pos += 4
        return v
    def i32():
        nonlocal pos
        align(4)
        v = struct.unpack_from("<i", body, pos)[0]
        pos += 4
        return v
    def string():
        nonlocal pos
        n = u32()
        s = body[pos:pos + n]
        pos += n
        assert s[-1:] == b"\x00"
        return s[:-1].decode()
    sec = i32(); nsec = u32(); frame_id = string()
    height = u32(); width = u32(); enc = string()
    big = body[pos]; pos += 1
    step = u32(); n = u32()
    data = body[pos:pos + n]
    assert len(data) == n == step * height, (len(data), n, step, height)
    return dict(stamp=sec * 1_000_000_000 + nsec, frame_id=frame_id, height=height, width=width,
                encoding=enc, big=big, step=step,
                sum=sum(sum(data[r * step:r * step + width]) for r in range(height)))

out = dict(images=[], truth=[], schemas={})
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, msg in reader.iter_messages():
        out["schemas"][channel.topic] = [schema.name, schema.encoding, channel.message_encoding]
        if channel.topic == "/camera/image_raw":
            img = parse_image(msg.data)
            img["log_time"] = msg.log_time
            out["images"].append(img)
        elif channel.topic == "/irbeacon/ground_truth":
            # std_msgs/msg/String: encapsulation header, u32 length (with the NUL), text, NUL.
            assert msg.data[:4] == b"\x00\x01\x00\x00"
            n = struct.unpack_from("<I", msg.data, 4)[0]
            assert msg.data[8 + n - 1] == 0
            t = json.loads(msg.data[8:8 + n - 1])
            out["truth"].append([msg.log_time, t["frame"], t["t_ns"], len(t["beacons"])])
print(json.dumps(out))
"#;

#[test]
fn python_mcap_reads_the_simulated_capture() {
    let py = match python_with_mcap() {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIP python_mcap_reads_the_simulated_capture: {why}");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("small.toml");
    let sc = small_scenario();
    std::fs::write(&toml, sc.to_toml_string()).unwrap();
    let script = dir.path().join("read.py");
    std::fs::write(&script, PY_READER).unwrap();
    for comp in ["none", "lz4", "zstd"] {
        let out = dir.path().join(format!("run-{comp}.mcap"));
        simulate(&[
            "simulate",
            "--scenario",
            toml.to_str().unwrap(),
            "--seed",
            "11",
            "--compression",
            comp,
            "-o",
            out.to_str().unwrap(),
        ]);
        let o = Command::new(&py).arg(&script).arg(&out).output().unwrap();
        assert!(
            o.status.success(),
            "python reader ({comp}): {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let want = expected(&sc, 11);
        let images = v["images"].as_array().unwrap();
        assert_eq!(images.len(), want.len(), "{comp}");
        for (img, (t, sum, _, _)) in images.iter().zip(&want) {
            assert_eq!(img["log_time"].as_u64(), Some(*t));
            assert_eq!(img["stamp"].as_u64(), Some(*t));
            assert_eq!(img["encoding"], "mono8");
            assert_eq!(
                (
                    img["width"].as_u64(),
                    img["height"].as_u64(),
                    img["step"].as_u64()
                ),
                (Some(320), Some(240), Some(320))
            );
            assert_eq!(
                img["sum"].as_u64(),
                Some(*sum),
                "{comp} pixel checksum at t {t}"
            );
        }
        let truth = v["truth"].as_array().unwrap();
        assert_eq!(truth.len(), want.len());
        for (k, (tr, (t, _, _, ft))) in truth.iter().zip(&want).enumerate() {
            assert_eq!(tr[0].as_u64(), Some(*t));
            assert_eq!(tr[1].as_u64(), Some(k as u64));
            assert_eq!(tr[2].as_u64(), Some(ft.t_ns));
            assert_eq!(tr[3].as_u64(), Some(ft.beacons.len() as u64));
        }
        let schemas = &v["schemas"];
        assert_eq!(schemas["/camera/image_raw"][0], "sensor_msgs/msg/Image");
        assert_eq!(schemas["/camera/image_raw"][1], "ros2msg");
        assert_eq!(schemas["/camera/image_raw"][2], "cdr");
        assert_eq!(schemas["/irbeacon/ground_truth"][0], "std_msgs/msg/String");
        assert_eq!(schemas["/irbeacon/ground_truth"][1], "ros2msg");
    }
}
