//! `irbeacon localize` on a short simulated capture, and its input errors.

use std::path::Path;

use beacon_capture::{CaptureWriter, WriterOptions};
use beacon_sim::{Lighting, Scenario, Simulator};

use crate::util::{irbeacon, stderr, stdout};

/// The first seconds of the simulated street through a narrow crop of the camera (the same
/// focal length, so the beacons look as they do in the full frame).
fn street_capture(dir: &Path, seconds: f64) -> Scenario {
    let mut sc = Scenario::street(Lighting::Day);
    sc.duration_s = seconds;
    sc.camera.width = 640;
    sc.camera.height = 360;
    let sim = Simulator::new(sc.clone(), 7).unwrap();
    let mut w = CaptureWriter::create(&dir.join("street.mcap"), &WriterOptions::default()).unwrap();
    let mut buf = vec![0u8; 640 * 360];
    for i in 0..sim.frame_count() {
        let truth = sim.render(i, &mut buf);
        w.write_frame(truth.t_ns, 640, 360, 640, &buf).unwrap();
        w.write_ground_truth(truth.t_ns, &serde_json::to_string(&truth).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    let mut map = String::from("[origin]\nlat_deg = 48.137\nlon_deg = 11.575\nheight_m = 520.0\n");
    for b in &sc.beacons {
        let [x, y, z] = b.position;
        map += &format!(
            "\n[[beacon]]\nid = \"{}\"\nx = {x:?}\ny = {y:?}\nz = {z:?}\n",
            b.id
        );
    }
    std::fs::write(dir.join("map.toml"), map).unwrap();
    let c = &sc.camera;
    let camera = format!(
        "[image]\nwidth = {}\nheight = {}\n[intrinsics]\nfx = {f:?}\nfy = {f:?}\ncx = {cx:?}\ncy = {cy:?}\n\
         [mount]\ntranslation = [{:?}, {:?}, {:?}]\n",
        c.width,
        c.height,
        c.mount.forward_m,
        c.mount.left_m,
        c.mount.height_m,
        f = c.focal_px,
        cx = (f64::from(c.width) - 1.0) / 2.0,
        cy = (f64::from(c.height) - 1.0) / 2.0,
    );
    std::fs::write(dir.join("camera.toml"), camera).unwrap();
    sc
}

#[test]
fn localizes_a_simulated_street_capture() {
    let dir = tempfile::tempdir().unwrap();
    street_capture(dir.path(), 3.0);
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let out = irbeacon(&[
        "localize",
        &p("street.mcap"),
        "--map",
        &p("map.toml"),
        "--camera",
        &p("camera.toml"),
        "--json",
        &p("poses.json"),
        "--csv",
        &p("poses.csv"),
        "--annotate",
        &p("poses.mcap"),
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("against the capture's ground truth"),
        "{}",
        stdout(&out)
    );

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("poses.json")).unwrap()).unwrap();
    assert_eq!(report["frames"], 300);
    let poses = report["poses"].as_array().unwrap();
    let fixes = report["fixes"].as_u64().unwrap();
    // The decoder needs a full identifier loop (0.84 s) per beacon before the first fix.
    assert!(fixes >= 100, "only {fixes} fixes");
    assert_eq!(
        poses.iter().filter(|p| p["mode"] != "lost").count() as u64,
        fixes
    );
    assert!(poses.iter().all(|p| p["latitude"]
        .as_f64()
        .is_some_and(|l| (l - 48.137).abs() < 0.01)));
    let eval = &report["evaluation"];
    assert_eq!(eval["fixes"].as_u64(), Some(fixes));
    let rmse = eval["position"]["rmse"].as_f64().unwrap();
    assert!(rmse < 0.5, "position rmse {rmse} m");

    let csv = std::fs::read_to_string(p("poses.csv")).unwrap();
    let mut lines = csv.lines();
    assert!(lines
        .next()
        .unwrap()
        .starts_with("t_ns,mode,x,y,heading_deg"));
    assert_eq!(lines.count(), poses.len());

    let bytes = std::fs::read(p("poses.mcap")).unwrap();
    let mut topics = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
        let doc: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(doc["timestamp"]["sec"].is_u64(), "{doc}");
        if m.channel.topic == "/irbeacon/pose" {
            assert_eq!(
                m.channel.schema.as_ref().unwrap().name,
                "foxglove.PoseInFrame"
            );
            let w = doc["pose"]["orientation"]["w"].as_f64().unwrap();
            let z = doc["pose"]["orientation"]["z"].as_f64().unwrap();
            assert!((w * w + z * z - 1.0).abs() < 1e-9);
        } else {
            assert_eq!(
                m.channel.schema.as_ref().unwrap().name,
                "foxglove.LocationFix"
            );
            assert_eq!(doc["position_covariance"].as_array().unwrap().len(), 9);
        }
    }
    assert_eq!(topics.get("/irbeacon/pose"), Some(&poses.len()));
    assert_eq!(topics.get("/irbeacon/location"), Some(&poses.len()));
}

#[test]
fn bad_inputs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    std::fs::write(p("cam.toml"), "[image]\nwidth = 640\nheight = 360\n[intrinsics]\nfx = 500.0\nfy = 500.0\ncx = 320.0\ncy = 180.0\n[mount]\ntranslation = [0.0, 0.0, 1.4]\n").unwrap();
    std::fs::write(p("capture.mcap"), b"not an mcap").unwrap();

    std::fs::write(
        p("map.csv"),
        "id,x,y,z\n000100110010,0,0,3\n000100110011,nan,0,3\n",
    )
    .unwrap();
    let out = irbeacon(&[
        "localize",
        &p("capture.mcap"),
        "--map",
        &p("map.csv"),
        "--camera",
        &p("cam.toml"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let e = stderr(&out);
    assert!(
        e.contains("map.csv") && e.contains("line 3: `x` 'nan' is not a finite number"),
        "{e}"
    );

    std::fs::write(
        p("map.geojson"),
        r#"{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"Point","coordinates":[11.5,48.1]},"properties":{"id":"0001001100","height":3}}]}"#,
    )
    .unwrap();
    let out = irbeacon(&[
        "localize",
        &p("capture.mcap"),
        "--map",
        &p("map.geojson"),
        "--camera",
        &p("cam.toml"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("feature 0: identifier '0001001100' is invalid"),
        "{}",
        stderr(&out)
    );

    std::fs::write(
        p("map.csv"),
        "id,x,y,z\n000100110010,0,0,3\n010100100110,40,0,3\n",
    )
    .unwrap();
    let out = irbeacon(&[
        "localize",
        &p("capture.mcap"),
        "--map",
        &p("map.csv"),
        "--camera",
        &p("nope.toml"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("nope.toml"), "{}", stderr(&out));

    std::fs::write(p("bad_cam.toml"), "[image]\nwidth = 640\n").unwrap();
    let out = irbeacon(&[
        "localize",
        &p("capture.mcap"),
        "--map",
        &p("map.csv"),
        "--camera",
        &p("bad_cam.toml"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("not a valid camera TOML file"),
        "{}",
        stderr(&out)
    );

    let out = irbeacon(&[
        "localize",
        &p("capture.mcap"),
        "--map",
        &p("map.csv"),
        "--camera",
        &p("cam.toml"),
        "--ids",
        "000100110010",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("identifiers are those of the map"),
        "{}",
        stderr(&out)
    );

    let out = irbeacon(&[
        "localize",
        &p("capture.mcap"),
        "--map",
        &p("map.csv"),
        "--camera",
        &p("cam.toml"),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("capture.mcap"), "{}", stderr(&out));
}

#[test]
fn eval_localize_on_true_pixels_writes_metrics_plot_and_setup() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let out = irbeacon(&[
        "eval",
        "localize",
        "--truth-pixels",
        "--seconds",
        "1",
        "--json",
        &p("eval.json"),
        "--plot",
        &p("track.svg"),
        "--write-setup",
        &p("setup"),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(
        text.contains("decoder bypassed") && text.contains("lateral (m)"),
        "{text}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("eval.json")).unwrap()).unwrap();
    let m = &report["metrics"];
    assert_eq!(m["frames"], 100);
    // Several beacons are in view from the first frame: a fix at once, and centimetres.
    assert_eq!(m["fixes"], 100);
    assert!(m["position"]["rmse"].as_f64().unwrap() < 0.2, "{m}");
    assert_eq!(report["track"].as_array().unwrap().len(), 100);
    assert!(std::fs::read_to_string(p("track.svg"))
        .unwrap()
        .starts_with("<svg"));
    let map = beacon_localize::BeaconMap::load(
        &dir.path().join("setup/street_map.toml"),
        &beacon_localize::MapOptions::default(),
    )
    .unwrap();
    assert_eq!(map.beacons().len(), 24);
    beacon_localize::Camera::load(&dir.path().join("setup/street_camera.toml")).unwrap();

    let out = irbeacon(&["eval", "localize", "--seconds=0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("--seconds must be positive"),
        "{}",
        stderr(&out)
    );
}
