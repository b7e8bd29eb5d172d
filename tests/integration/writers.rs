//! Every kind of MCAP file irbeacon writes, read by independent tools: rosbags' `AnyReader`
//! and the `mcap-ros2-support` decoder (Python), and Foxglove's own ROS 2 schema parser and CDR
//! reader (`@foxglove/rosmsg`, `@foxglove/rosmsg2-serialization`, Node); and our sensor-message
//! decoders on what rosbags encodes.
//!
//! The readers live in `target/writers-venv` (pip, `tests/writers/requirements.txt`) and
//! `target/writers-node` (npm, `tests/writers/package.json`), created when missing; without
//! python3/pip or node/npm a test says so on stderr and passes without comparing.

use std::path::{Path, PathBuf};
use std::process::Command;

use beacon_capture::foxglove::messages::{
    Color, ImageAnnotations, LocationFix, Point2, Pose, PoseInFrame, Quaternion, TextAnnotation,
    Vector3 as FoxVector3,
};
use beacon_capture::foxglove_msgs::timestamp;
use beacon_capture::messages::{
    CameraInfo, Header, Imu, NavSatFix, NavSatStatus, Odometry, PoseWithCovariance,
    PoseWithCovarianceStamped, Quaternion as RosQuaternion, RegionOfInterest, Twist,
    TwistWithCovariance, Vector3,
};
use beacon_capture::ros::{decode_message, read_messages, RosMessage};
use beacon_capture::{
    CaptureWriter, Compression, McapCapture, OpenOptions, WriterOptions, DEFAULT_CAMERA_INFO_TOPIC,
    DEFAULT_FIX_TOPIC, DEFAULT_IMU_TOPIC, DEFAULT_ODOMETRY_TOPIC,
};
use serde_json::{json, Value};

use crate::util::{irbeacon, stderr};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run(c: &mut Command, what: &str) -> Result<Vec<u8>, String> {
    let o = c.output().map_err(|e| format!("{what}: {e}"))?;
    if o.status.success() {
        Ok(o.stdout)
    } else {
        Err(format!(
            "{what} failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

/// The venv's python once it imports rosbags and mcap-ros2-support, or why it cannot.
fn python() -> Result<PathBuf, String> {
    let venv = root().join("target/writers-venv");
    let python = venv.join("bin/python");
    let ready = |p: &Path| {
        Command::new(p)
            .args(["-c", "import rosbags.highlevel, mcap_ros2.decoder, numpy"])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if ready(&python) {
        return Ok(python);
    }
    eprintln!("creating {} (pip install)", venv.display());
    run(
        Command::new("python3").args(["-m", "venv"]).arg(&venv),
        "python3 -m venv",
    )?;
    run(
        Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "--disable-pip-version-check", "-r"])
            .arg(root().join("tests/writers/requirements.txt")),
        "pip install",
    )?;
    if ready(&python) {
        Ok(python)
    } else {
        Err("rosbags/mcap-ros2-support do not import after pip install".into())
    }
}

/// The `node_modules` folder with Foxglove's ROS 2 readers, or why there is none.
fn node_modules() -> Result<PathBuf, String> {
    let dir = root().join("target/writers-node");
    let modules = dir.join("node_modules");
    let ready = |m: &Path| {
        Command::new("node")
            .env("NODE_PATH", m)
            .args([
                "-e",
                "require('@foxglove/rosmsg'); require('@foxglove/rosmsg2-serialization'); \
                 require('@mcap/core'); require('@mcap/support')",
            ])
            .output()
            .is_ok_and(|o| o.status.success())
    };
    if ready(&modules) {
        return Ok(modules);
    }
    eprintln!("installing Foxglove's readers in {} (npm)", dir.display());
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    std::fs::copy(
        root().join("tests/writers/package.json"),
        dir.join("package.json"),
    )
    .map_err(|e| format!("package.json: {e}"))?;
    run(
        Command::new("npm").current_dir(&dir).args([
            "install",
            "--no-audit",
            "--no-fund",
            "--silent",
        ]),
        "npm install",
    )?;
    if ready(&modules) {
        Ok(modules)
    } else {
        Err("the Foxglove packages do not load after npm install".into())
    }
}

fn script(name: &str) -> PathBuf {
    root().join("tests/writers").join(name)
}

const T0: u64 = 1_700_000_000_000_000_000;

fn header(t: u64, frame: &str) -> Header {
    Header::new(t, frame)
}

fn odometry(t: u64) -> Odometry {
    let mut cov = [0.0; 36];
    for (i, c) in cov.iter_mut().enumerate() {
        *c = i as f64 * 0.25;
    }
    Odometry {
        header: header(t, "odom"),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: beacon_capture::messages::Pose {
                position: Vector3::new(12.5, -3.25, 0.125),
                orientation: RosQuaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.6,
                    w: 0.8,
                },
            },
            covariance: cov,
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3::new(8.0, 0.1, 0.0),
                angular: Vector3::new(0.0, 0.0, 0.02),
            },
            covariance: cov.map(|c| c * 2.0),
        },
    }
}

fn imu(t: u64) -> Imu {
    let mut oc = [0.0; 9];
    oc[0] = -1.0;
    Imu {
        header: header(t, "imu_link"),
        orientation: RosQuaternion::IDENTITY,
        orientation_covariance: oc,
        angular_velocity: Vector3::new(0.001, -0.002, 0.05),
        angular_velocity_covariance: [0.01; 9],
        linear_acceleration: Vector3::new(0.3, 0.0, 9.81),
        linear_acceleration_covariance: [0.1; 9],
    }
}

fn fix(t: u64) -> NavSatFix {
    NavSatFix {
        header: header(t, "gps"),
        status: NavSatStatus {
            status: NavSatStatus::STATUS_GBAS_FIX,
            service: NavSatStatus::SERVICE_GPS | NavSatStatus::SERVICE_GALILEO,
        },
        latitude: 50.7753,
        longitude: 6.0839,
        altitude: 201.5,
        position_covariance: [0.04, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.25],
        position_covariance_type: NavSatFix::COVARIANCE_TYPE_DIAGONAL_KNOWN,
    }
}

fn camera_info(t: u64) -> CameraInfo {
    CameraInfo {
        header: header(t, "camera"),
        height: 1200,
        width: 1600,
        distortion_model: "plumb_bob".into(),
        d: vec![-0.1, 0.01, 0.0, 0.0, 0.0],
        k: [2000.0, 0.0, 800.0, 0.0, 2000.0, 600.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            2000.0, 0.0, 800.0, 0.0, 0.0, 2000.0, 600.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest {
            x_offset: 4,
            y_offset: 8,
            height: 100,
            width: 200,
            do_rectify: true,
        },
    }
}

fn annotations(t: u64) -> ImageAnnotations {
    ImageAnnotations {
        timestamp: Some(timestamp(t)),
        texts: vec![TextAnnotation {
            timestamp: Some(timestamp(t)),
            position: Some(Point2 { x: 10.0, y: 20.0 }),
            text: "T1 000100110010 99%".into(),
            font_size: 14.0,
            text_color: Some(Color {
                r: 0.1,
                g: 1.0,
                b: 0.2,
                a: 1.0,
            }),
            background_color: Some(Color {
                r: 0.0,
                g: 0.0,
                b: 0.0,
                a: 0.6,
            }),
            metadata: vec![],
        }],
        ..ImageAnnotations::default()
    }
}

fn pose(t: u64) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(timestamp(t)),
        frame_id: "map".into(),
        pose: Some(Pose {
            position: Some(FoxVector3 {
                x: 3.0,
                y: -0.5,
                z: 0.0,
            }),
            orientation: Some(Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            }),
        }),
    }
}

fn location(t: u64) -> LocationFix {
    LocationFix {
        timestamp: Some(timestamp(t)),
        frame_id: "map".into(),
        latitude: 50.77,
        longitude: 6.08,
        altitude: 200.0,
        position_covariance: vec![0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 1e4],
        position_covariance_type: 3,
        heading: None,
        velocity: None,
        color: Some(Color {
            r: 0.2,
            g: 0.4,
            b: 1.0,
            a: 1.0,
        }),
        metadata: vec![],
    }
}

/// Writes a file with every channel type the writer has, `n` messages each.
fn write_everything(path: &Path, compression: Compression, n: u64) {
    let mut w = CaptureWriter::create(
        path,
        &WriterOptions {
            compression,
            ..WriterOptions::default()
        },
    )
    .unwrap();
    let (width, height) = (80u32, 60u32);
    for k in 0..n {
        let t = T0 + k * 10_000_000;
        let px: Vec<u8> = (0..width * height)
            .map(|i| ((i + k as u32) % 251) as u8)
            .collect();
        w.write_frame(t, width, height, width, &px).unwrap();
        w.write_ground_truth(t, &format!("{{\"frame\":{k},\"t_ns\":{t}}}"))
            .unwrap();
        w.write_annotations(t, &annotations(t)).unwrap();
        w.write(DEFAULT_ODOMETRY_TOPIC, t, &odometry(t)).unwrap();
        w.write(DEFAULT_IMU_TOPIC, t, &imu(t)).unwrap();
        w.write(DEFAULT_FIX_TOPIC, t, &fix(t)).unwrap();
        w.write(DEFAULT_CAMERA_INFO_TOPIC, t, &camera_info(t))
            .unwrap();
        w.write_pose(t, &pose(t)).unwrap();
        w.write_fix(t, &location(t)).unwrap();
        let stamped = PoseWithCovarianceStamped {
            header: header(t, "map"),
            pose: odometry(t).pose,
        };
        w.write("/irbeacon/pose_with_covariance", t, &stamped)
            .unwrap();
    }
    w.finish().unwrap();
}

/// The files of each kind: a simulated capture and the overlay of its decode (both from the
/// real binary), and writer files with every channel type in each compression.
fn written_files(dir: &Path) -> Vec<PathBuf> {
    let mut sc = beacon_sim::Scenario::drive(beacon_sim::Lighting::Day);
    sc.camera.width = 320;
    sc.camera.height = 240;
    sc.camera.focal_px = 400.0;
    sc.duration_s = 0.05;
    sc.name = "tiny".into();
    let toml = dir.join("tiny.toml");
    std::fs::write(&toml, sc.to_toml_string()).unwrap();
    let capture = dir.join("sim.mcap");
    let overlay = dir.join("overlay.mcap");
    let o = irbeacon(&[
        "simulate",
        "--scenario",
        toml.to_str().unwrap(),
        "-o",
        capture.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "simulate: {}", stderr(&o));
    let o = irbeacon(&[
        "decode",
        capture.to_str().unwrap(),
        "--annotate",
        overlay.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "decode --annotate: {}", stderr(&o));
    let mut files = vec![capture, overlay];
    for c in [Compression::None, Compression::Lz4, Compression::Zstd] {
        let p = dir.join(format!("everything-{c:?}.mcap"));
        write_everything(&p, c, 3);
        files.push(p);
    }
    files
}

/// Channels of `file` as the Rust reader sees them: topic -> (schema, message count).
fn our_channels(file: &Path) -> Vec<(String, String)> {
    let cap = McapCapture::open(file, &OpenOptions::default());
    match cap {
        Ok(c) => c
            .channels()
            .iter()
            .map(|c| (c.topic.clone(), c.schema_name.clone()))
            .collect(),
        // Files without images (the overlay) are not captures; their channels come from the
        // independent readers only.
        Err(_) => Vec::new(),
    }
}

/// The expected rosbags/Foxglove JSON of our sensor messages (ROS field names; times as
/// `sec`/`nanosec`).
fn expected_json(topic: &str, t: u64) -> Option<Value> {
    let stamp = json!({"sec": t / 1_000_000_000, "nanosec": t % 1_000_000_000});
    let o = odometry(t);
    Some(match topic {
        "/odom" => json!({
            "header": {"stamp": stamp, "frame_id": "odom"},
            "child_frame_id": "base_link",
            "pose": {
                "pose": {
                    "position": {"x": 12.5, "y": -3.25, "z": 0.125},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.6, "w": 0.8}
                },
                "covariance": o.pose.covariance.to_vec()
            },
            "twist": {
                "twist": {
                    "linear": {"x": 8.0, "y": 0.1, "z": 0.0},
                    "angular": {"x": 0.0, "y": 0.0, "z": 0.02}
                },
                "covariance": o.twist.covariance.to_vec()
            }
        }),
        "/imu/data" => json!({
            "header": {"stamp": stamp, "frame_id": "imu_link"},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            "orientation_covariance": [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            "angular_velocity": {"x": 0.001, "y": -0.002, "z": 0.05},
            "angular_velocity_covariance": vec![0.01; 9],
            "linear_acceleration": {"x": 0.3, "y": 0.0, "z": 9.81},
            "linear_acceleration_covariance": vec![0.1; 9]
        }),
        "/fix" => json!({
            "header": {"stamp": stamp, "frame_id": "gps"},
            "status": {"status": 2, "service": 9},
            "latitude": 50.7753, "longitude": 6.0839, "altitude": 201.5,
            "position_covariance": [0.04, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.25],
            "position_covariance_type": 2
        }),
        "/camera/camera_info" => json!({
            "header": {"stamp": stamp, "frame_id": "camera"},
            "height": 1200, "width": 1600,
            "distortion_model": "plumb_bob",
            "d": [-0.1, 0.01, 0.0, 0.0, 0.0],
            "k": [2000.0, 0.0, 800.0, 0.0, 2000.0, 600.0, 0.0, 0.0, 1.0],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [2000.0, 0.0, 800.0, 0.0, 0.0, 2000.0, 600.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            "binning_x": 1, "binning_y": 2,
            "roi": {"x_offset": 4, "y_offset": 8, "height": 100, "width": 200, "do_rectify": true}
        }),
        "/irbeacon/location" => json!({
            "timestamp": stamp, "frame_id": "map",
            "latitude": 50.77, "longitude": 6.08, "altitude": 200.0,
            "position_covariance": [0.01, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 1e4],
            "position_covariance_type": 3,
            "heading": "NaN",
            "velocity": {"x": 0.0, "y": 0.0, "z": 0.0},
            "color": {"r": 0.2, "g": 0.4, "b": 1.0, "a": 1.0},
            "metadata": []
        }),
        "/irbeacon/pose" => json!({
            "timestamp": stamp, "frame_id": "map",
            "pose": {
                "position": {"x": 3.0, "y": -0.5, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
            }
        }),
        _ => return None,
    })
}

/// `a` and `b` agree: same keys (those of `b`, the expectation), numbers equal to 1e-12.
fn assert_matches(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-12 * y.abs().max(1.0),
                "{at}: {x} != {y}"
            );
        }
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in y {
                let got = x
                    .get(k)
                    .unwrap_or_else(|| panic!("{at}: no field {k} in {a}"));
                assert_matches(got, v, &format!("{at}.{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}: lengths");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                assert_matches(p, q, &format!("{at}[{i}]"));
            }
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

#[test]
fn every_written_file_opens_in_rosbags_and_in_foxglove_readers() {
    let dir = tempfile::tempdir().unwrap();
    let files = written_files(dir.path());
    let names: Vec<&str> = files.iter().map(|p| p.to_str().unwrap()).collect();
    let mut checked = 0;

    match python() {
        Err(why) => eprintln!("SKIP rosbags / mcap-ros2-support check: {why}"),
        Ok(py) => {
            let out = run(
                Command::new(py).arg(script("rosbags_read.py")).args(&names),
                "rosbags_read.py",
            )
            .unwrap();
            let v: Value = serde_json::from_slice(&out).unwrap();
            for f in &names {
                let r = &v[*f];
                assert!(r.get("error").is_none(), "rosbags cannot open {f}: {r}");
                assert_eq!(r["profile"], "ros2", "{f}");
                let topics = r["topics"].as_object().unwrap();
                assert!(!topics.is_empty(), "{f}: no messages");
                for (topic, t) in topics {
                    let a = t["rosbags"].as_array().unwrap();
                    let b = t["mcap_ros2"].as_array().unwrap();
                    assert!(!a.is_empty(), "{f} {topic}");
                    // Two independent decoders agree on every message.
                    assert_eq!(a, b, "{f} {topic}: rosbags and mcap-ros2-support differ");
                    if f.contains("everything") {
                        assert_eq!(a.len(), 3, "{f} {topic}");
                        for (k, m) in a.iter().enumerate() {
                            if let Some(want) = expected_json(topic, T0 + k as u64 * 10_000_000) {
                                assert_matches(m, &want, &format!("{f} {topic}[{k}]"));
                            }
                        }
                    }
                }
                // Our reader sees the same channels with the same types.
                for (topic, schema) in our_channels(Path::new(f)) {
                    assert_eq!(topics[&topic]["type"], schema.as_str(), "{f} {topic}");
                }
            }
            let sim = &v[names[0]]["topics"];
            assert_eq!(sim["/camera/image_raw"]["type"], "sensor_msgs/msg/Image");
            assert_eq!(sim["/irbeacon/ground_truth"]["type"], "std_msgs/msg/String");
            let gt: Value = serde_json::from_str(
                sim["/irbeacon/ground_truth"]["rosbags"][0]["data"]
                    .as_str()
                    .unwrap(),
            )
            .unwrap();
            assert_eq!(gt["frame"], 0);
            let ov = &v[names[1]]["topics"]["/irbeacon/annotations"];
            assert_eq!(ov["type"], "foxglove_msgs/msg/ImageAnnotations");
            // Overlay timestamps are the image stamps (contracts §1).
            let images = sim["/camera/image_raw"]["rosbags"].as_array().unwrap();
            let anns = ov["rosbags"].as_array().unwrap();
            assert_eq!(images.len(), anns.len());
            for (img, ann) in images.iter().zip(anns) {
                assert_eq!(img["header"]["stamp"], ann["timestamp"]);
            }
            checked += 1;
        }
    }

    match node_modules() {
        Err(why) => eprintln!("SKIP Foxglove reader check: {why}"),
        Ok(modules) => {
            let out = run(
                Command::new("node")
                    .env("NODE_PATH", &modules)
                    .arg(script("foxglove_check.js"))
                    .args(&names),
                "foxglove_check.js",
            )
            .unwrap();
            let v: Value = serde_json::from_slice(&out).unwrap();
            for f in &names {
                let r = &v[*f];
                assert_eq!(r["profile"], "ros2", "{f}");
                let channels = r["channels"].as_object().unwrap();
                assert!(!channels.is_empty(), "{f}");
                for (topic, c) in channels {
                    assert_eq!(c["errors"], json!([]), "{f} {topic}");
                    assert_eq!(c["schemaEncoding"], "ros2msg", "{f} {topic}");
                    assert_eq!(c["messageEncoding"], "cdr", "{f} {topic}");
                    assert!(c["count"].as_u64().unwrap() > 0, "{f} {topic}");
                    if let Some(want) = expected_json(topic, T0) {
                        if f.contains("everything") {
                            assert_matches(&c["first"], &want, &format!("{f} {topic}"));
                        }
                    }
                }
            }
            let ev = &v[names[2]]["channels"];
            // The names Foxglove's panels recognise.
            for (topic, schema) in [
                (
                    "/irbeacon/annotations",
                    "foxglove_msgs/msg/ImageAnnotations",
                ),
                ("/irbeacon/pose", "foxglove_msgs/msg/PoseInFrame"),
                ("/irbeacon/location", "foxglove_msgs/msg/LocationFix"),
                ("/camera/image_raw", "sensor_msgs/msg/Image"),
            ] {
                assert_eq!(ev[topic]["schema"], schema);
            }
            assert_eq!(
                ev["/irbeacon/annotations"]["first"]["texts"][0]["text"],
                "T1 000100110010 99%"
            );
            checked += 1;
        }
    }
    eprintln!("{checked} of 2 independent reader sets checked");
}

fn rosbags_encoded() -> Option<Value> {
    let py = match python() {
        Ok(p) => p,
        Err(why) => {
            eprintln!("SKIP decoding rosbags' encoding: {why}");
            return None;
        }
    };
    let out = run(
        Command::new(py).arg(script("rosbags_encode.py")),
        "rosbags_encode.py",
    )
    .unwrap();
    Some(serde_json::from_slice(&out).unwrap())
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn check_decodes<M: RosMessage + PartialEq + std::fmt::Debug>(v: &Value, want: &M) {
    for order in ["le", "be"] {
        let bytes = unhex(v[M::DEF.name][order].as_str().unwrap());
        let got: M =
            decode_message(&bytes).unwrap_or_else(|e| panic!("{} ({order}): {e}", M::DEF.name));
        assert_eq!(&got, want, "{} ({order})", M::DEF.name);
    }
}

#[test]
fn our_decoders_read_what_rosbags_encodes_in_both_byte_orders() {
    let Some(v) = rosbags_encoded() else { return };
    // rosbags_encode.py writes the values of these constructors with its own type definitions.
    check_decodes(&v, &odometry(1_700_000_000_010_000_000));
    check_decodes(&v, &imu(42_000_000_005));
    check_decodes(&v, &fix(5_000_000_000));
    check_decodes(&v, &camera_info(1_000_000_000));
}

#[test]
fn sensor_topics_read_back_in_stamp_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("late.mcap");
    let mut w = CaptureWriter::create(&path, &WriterOptions::default()).unwrap();
    w.write_frame(T0, 2, 1, 2, &[0, 0]).unwrap();
    // Received in log-time order, stamped earlier and out of order (transport latency jitter);
    // one message without a stamp falls back to its log time.
    for (log, stamp) in [(10u64, 8u64), (20, 5), (30, 0), (40, 31)] {
        w.write(
            DEFAULT_IMU_TOPIC,
            T0 + log,
            &imu(if stamp == 0 { 0 } else { T0 + stamp }),
        )
        .unwrap();
    }
    w.finish().unwrap();
    let cap = McapCapture::open(&path, &OpenOptions::default()).unwrap();
    let got: Vec<(u64, u64)> = read_messages::<Imu>(&cap, DEFAULT_IMU_TOPIC)
        .unwrap()
        .iter()
        .map(|m| (m.t_ns - T0, m.log_time_ns - T0))
        .collect();
    assert_eq!(got, [(5, 20), (8, 10), (30, 30), (31, 40)]);
    assert_eq!(
        beacon_capture::ros::pick_topic::<Imu>(&cap, None).unwrap(),
        Some(DEFAULT_IMU_TOPIC.to_string())
    );
    assert_eq!(
        beacon_capture::ros::pick_topic::<Odometry>(&cap, None).unwrap(),
        None
    );
    let e = read_messages::<Odometry>(&cap, DEFAULT_IMU_TOPIC).unwrap_err();
    assert!(e.to_string().contains("sensor_msgs/msg/Imu"), "{e}");
}
