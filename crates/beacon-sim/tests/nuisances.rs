//! Each field nuisance of the simulator is really in the rendered frames (and in the truth).

use beacon_core::{symbol_at, unconfigured_symbol_at, Id, LineCode, Symbol};
use beacon_sim::scenario::{
    DefectConfig, DefectKind, HeadlightConfig, OccluderConfig, SceneConfig, SpeedProfile,
    VibrationConfig,
};
use beacon_sim::{FrameTruth, Lighting, Scenario, Simulator};

/// A dark scene (no lamps, headlights or hot pixels) with one beacon straight ahead at
/// camera height, `distance` m away, seen by a `w x h` camera of focal length `f` px.
fn clean(distance: f64, w: u32, h: u32, f: f64, seconds: f64) -> Scenario {
    let mut sc = Scenario::standstill(distance, seconds, Lighting::Night);
    sc.camera.width = w;
    sc.camera.height = h;
    sc.camera.focal_px = f;
    sc.scene = SceneConfig {
        street_lamps: None,
        headlights: HeadlightConfig {
            count: 0,
            ..HeadlightConfig::default()
        },
        ..SceneConfig::night()
    };
    sc.sensor.hot_pixel_fraction = 0.0;
    sc.beacons[0].position = [distance, 0.0, sc.camera.mount.height_m];
    sc.beacons[0].clock_ppm = 0.0;
    sc
}

fn still(sc: &mut Scenario) {
    sc.vibration = VibrationConfig {
        pitch_rms_deg_idle: 0.0,
        pitch_rms_deg_at_ref: 0.0,
        yaw_rms_deg_idle: 0.0,
        yaw_rms_deg_at_ref: 0.0,
        ..VibrationConfig::default()
    };
}

fn render(sim: &Simulator, i: usize) -> (FrameTruth, Vec<u8>) {
    let mut img = vec![0u8; sim.width() as usize * sim.height() as usize];
    let t = sim.render(i, &mut img);
    (t, img)
}

/// Background-subtracted grey-level moments over the box of half-size `r` around `(u, v)`,
/// rows limited to `rows`: (sum, mean x, mean y, var x, var y, mu11 / sum).
fn moments(
    img: &[u8],
    w: usize,
    (u, v): (f64, f64),
    r: i64,
    rows: std::ops::RangeInclusive<i64>,
) -> [f64; 6] {
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    let (mut m, mut mx, mut my, mut mxx, mut myy, mut mxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for y in (cv - r..=cv + r).filter(|y| rows.contains(y)) {
        for x in cu - r..=cu + r {
            let p = (f64::from(img[y as usize * w + x as usize]) - 2.0).max(0.0);
            let (xf, yf) = (x as f64, y as f64);
            m += p;
            mx += p * xf;
            my += p * yf;
            mxx += p * xf * xf;
            myy += p * yf * yf;
            mxy += p * xf * yf;
        }
    }
    let (ax, ay) = (mx / m, my / m);
    [
        m,
        ax,
        ay,
        mxx / m - ax * ax,
        myy / m - ay * ay,
        mxy / m - ax * ay,
    ]
}

fn all_rows() -> std::ops::RangeInclusive<i64> {
    i64::MIN..=i64::MAX
}

#[test]
fn defect_pixels_are_where_the_scenario_puts_them() {
    let mut sc = clean(20.0, 320, 240, 400.0, 0.1);
    let defect = |kind, level_dn, pixel, near_beacon, offset_px| DefectConfig {
        kind,
        level_dn,
        pixel,
        near_beacon,
        offset_px,
    };
    sc.sensor.defects = vec![
        defect(DefectKind::Hot, 40.0, Some([10, 20]), None, [0.0; 2]),
        defect(DefectKind::Stuck, 200.0, Some([30, 40]), None, [0.0; 2]),
        defect(DefectKind::Stuck, 0.0, Some([50, 60]), None, [0.0; 2]),
        defect(DefectKind::Hot, 65.0, None, Some(0), [6.0, -2.0]),
    ];
    sc.sensor.stuck_pixel_fraction = 0.001;
    let sim = Simulator::new(sc.clone(), 4).unwrap();
    let (t0, a) = render(&sim, 0);
    let (_, b) = render(&sim, 7);
    let at = |img: &[u8], x: usize, y: usize| img[y * 320 + x];
    let [u, v] = t0.beacons[0].pixel.unwrap();
    let (hx, hy) = ((u + 6.0).round() as usize, (v - 2.0).round() as usize);
    for img in [&a, &b] {
        // Hot pixels add to the dark background (about 1.5 DN); stuck ones read their value.
        assert!(at(img, 10, 20) >= 41, "{}", at(img, 10, 20));
        assert_eq!(at(img, 30, 40), 200);
        assert_eq!(at(img, 50, 60), 0);
        assert!(at(img, hx, hy) >= 66, "{}", at(img, hx, hy));
    }
    // 0.1 % of 76 800 pixels stuck at 255, the same ones in every frame.
    let high: Vec<usize> = (0..a.len()).filter(|&i| a[i] == 255).collect();
    assert!((70..=80).contains(&high.len()), "{}", high.len());
    assert!(high.iter().all(|&i| b[i] == 255));
    // A defect outside the image, or with two places, is an error naming it.
    sc.sensor.defects[0].pixel = Some([320, 5]);
    let e = Simulator::new(sc.clone(), 4).unwrap_err().to_string();
    assert!(
        e.contains("sensor.defects[0]") && e.contains("outside"),
        "{e}"
    );
    sc.sensor.defects[0].pixel = Some([3, 5]);
    sc.sensor.defects[0].near_beacon = Some(0);
    let e = Simulator::new(sc, 4).unwrap_err().to_string();
    assert!(e.contains("sensor.defects[0]"), "{e}");
}

/// The bit a beacon shows at the middle of frame `t`'s exposure, from first principles.
fn expected_bit(id: &str, period_ms: f64, phase_ms: f64, rate: f64, drift: f64, t_ns: u64) -> u8 {
    let id = Id::parse(id).unwrap();
    let code = LineCode {
        bit_period_ns: (period_ms * 1e6).round() as u64,
        phase_ns: (phase_ms * 1e6).round() as u64,
    };
    let t = t_ns as f64 + 50_000.0;
    let local = t * rate + 0.5 * drift * 1e-15 * t * t;
    u8::from(symbol_at(&id, &code, local.round() as u64) == Symbol::One)
}

#[test]
fn clock_offset_period_and_drift_set_the_bit_timing() {
    let mut sc = clean(20.0, 160, 120, 200.0, 3.0);
    let b = &mut sc.beacons[0];
    b.bit_period_ms = 50.0;
    b.clock_offset_pct = 5.0;
    b.clock_ppm = 30.0;
    let (id, phase) = (b.id.clone(), b.phase_ms);
    let sim = Simulator::new(sc.clone(), 1).unwrap();
    let rate = 1.0 + (30.0 + 5e4) * 1e-6;
    let mut nominal_mismatch = 0;
    for i in 0..sim.frame_count() {
        let (t, _) = render(&sim, i);
        let bit = t.beacons[0].bit.unwrap();
        assert_eq!(
            bit,
            expected_bit(&id, 50.0, phase, rate, 0.0, t.t_ns),
            "frame {i}"
        );
        if bit != expected_bit(&id, 50.0, phase, 1.0, 0.0, t.t_ns) {
            nominal_mismatch += 1;
        }
    }
    // 5 % off for 3 s is 3 bit periods of slip: most frames differ from a nominal clock.
    assert!(nominal_mismatch > 60, "{nominal_mismatch}");
    // Drift: the rate error grows by 1 % a second.
    sc.beacons[0].clock_drift_ppm_per_s = 10_000.0;
    let sim = Simulator::new(sc, 1).unwrap();
    let mut drift_mismatch = 0;
    for i in (0..sim.frame_count()).step_by(3) {
        let (t, _) = render(&sim, i);
        let bit = t.beacons[0].bit.unwrap();
        assert_eq!(
            bit,
            expected_bit(&id, 50.0, phase, rate, 10_000.0, t.t_ns),
            "frame {i}"
        );
        if bit != expected_bit(&id, 50.0, phase, rate, 0.0, t.t_ns) {
            drift_mismatch += 1;
        }
    }
    assert!(drift_mismatch > 5, "{drift_mismatch}");
}

#[test]
fn unlisted_and_unconfigured_beacons_are_marked_and_shown() {
    let mut sc = clean(10.0, 320, 240, 2000.0, 0.7);
    let mut unlisted = sc.beacons[0].clone();
    unlisted.id = "000100110011".into();
    unlisted.listed = false;
    unlisted.position[1] = 0.6;
    let mut blank = sc.beacons[0].clone();
    blank.unconfigured = true;
    blank.id = String::new();
    blank.position[1] = -0.6;
    blank.phase_ms = 0.0;
    sc.beacons.push(unlisted);
    sc.beacons.push(blank);
    assert_eq!(sc.listed_ids(), vec!["000100110010".to_string()]);
    let sim = Simulator::new(sc, 2).unwrap();
    let mut shown = Vec::new();
    for i in 0..sim.frame_count() {
        let (t, img) = render(&sim, i);
        let flags: Vec<(bool, bool)> = t
            .beacons
            .iter()
            .map(|b| (b.listed, b.unconfigured))
            .collect();
        assert_eq!(flags, vec![(true, false), (false, false), (false, true)]);
        assert_eq!(t.beacons[1].id, "000100110011");
        let b = &t.beacons[2];
        let [u, v] = b.pixel.unwrap();
        let m = moments(&img, 320, (u, v), 8, all_rows());
        // The rendered orientation is the bit the truth says.
        assert_eq!(m[5] > 0.0, b.bit == Some(1), "frame {i}");
        shown.push(b.bit.unwrap());
    }
    // The unconfigured pattern of beacon-core: alternating every 70 ms, 1 first at phase 0.
    let code = LineCode {
        bit_period_ns: 70_000_000,
        phase_ns: 0,
    };
    for (i, &bit) in shown.iter().enumerate() {
        assert_eq!(bit, u8::from((i / 7) % 2 == 0), "frame {i}");
        let t = i as u64 * 10_000_000 + 50_000;
        assert_eq!(bit == 1, unconfigured_symbol_at(&code, t) == Symbol::One);
    }
}

#[test]
fn hidden_windows_and_a_passing_truck_hide_the_beacon() {
    let mut sc = clean(30.0, 320, 240, 2000.0, 0.3);
    sc.beacons[0].hidden_s = vec![[0.1, 0.2]];
    let sim = Simulator::new(sc, 3).unwrap();
    for i in 0..sim.frame_count() {
        let (t, img) = render(&sim, i);
        let b = &t.beacons[0];
        let hidden = (10..=20).contains(&i);
        assert_eq!(b.occluded, hidden, "frame {i}");
        assert_eq!(b.in_view, !hidden, "frame {i}");
        let [u, v] = b.pixel.unwrap();
        let m = moments(&img, 320, (u, v), 3, all_rows());
        if hidden {
            assert_eq!(b.peak_dn, 0.0);
            assert!(m[0] < 15.0, "frame {i}: {m:?}");
        } else {
            assert!(b.peak_dn > 30.0 && m[0] > 300.0, "frame {i}: {m:?}");
        }
    }
    // A truck in the next lane on the right drives past the waiting vehicle at 15 m/s.
    let mut sc = clean(40.0, 640, 240, 2000.0, 3.0);
    sc.beacons[0].position = [40.0, -4.0, 3.0];
    sc.occluders.push(OccluderConfig {
        start_s_m: -15.0,
        lane_offset_m: -3.5,
        speed: SpeedProfile::Constant { speed_mps: 15.0 },
        ..OccluderConfig::default()
    });
    let sim = Simulator::new(sc, 3).unwrap();
    let mut occluded = Vec::new();
    for i in (0..sim.frame_count()).step_by(5) {
        let (t, img) = render(&sim, i);
        let b = &t.beacons[0];
        let [u, v] = b.pixel.unwrap();
        let m = moments(&img, 640, (u, v), 3, all_rows());
        if b.occluded {
            occluded.push(i);
            assert!(m[0] < 15.0, "frame {i}: {m:?}");
        } else {
            assert!(m[0] > 200.0, "frame {i}: {m:?}");
        }
    }
    // The line of sight crosses the lane (y -2.25 .. -4.75) at 22.5 .. 40 m; the 8 m truck
    // covers it while its centre is at 18.5 .. 44 m, 2.25 .. 3.95 s (0.1 s rounding).
    let (first, last) = (
        occluded[0] as f64 / 100.0,
        *occluded.last().unwrap() as f64 / 100.0,
    );
    assert!((first - 2.25).abs() <= 0.06 && last > 2.85, "{occluded:?}");
}

/// A beacon at 10 m straight ahead, f = 2000 px, its image about 16 px tall.
fn big_beacon(line_time_us: f64) -> Scenario {
    let mut sc = clean(10.0, 320, 240, 2000.0, 0.01);
    still(&mut sc);
    sc.camera.line_time_us = line_time_us;
    // 000100110010: bit 2 (0) changes to bit 3 (1) 4.8 ms after t = 0, when row 120 starts
    // its exposure (40 us a row).
    sc.beacons[0].phase_ms = 3.0 * 70.0 - 4.8;
    sc
}

#[test]
fn rolling_shutter_exposes_each_row_at_its_own_time() {
    // Symbol 0 lights top-right and bottom-left: the halves' centroids lie on opposite
    // sides. Read out row by row across the edge, the upper rows still show 0 (right) while
    // the lower rows already show 1 (top-left to bottom-right: the lower half lies right).
    for (line_us, same_side) in [(0.0, false), (40.0, true)] {
        let sim = Simulator::new(big_beacon(line_us), 1).unwrap();
        let (t, img) = render(&sim, 0);
        let [u, v] = t.beacons[0].pixel.unwrap();
        let vr = v.round() as i64;
        let upper = moments(&img, 320, (u, v), 12, i64::MIN..=vr - 2);
        let lower = moments(&img, 320, (u, v), 12, vr + 2..=i64::MAX);
        let (du, dl) = (upper[1] - u, lower[1] - u);
        assert!(du > 0.5, "{line_us}: upper {du}");
        if same_side {
            assert!(dl > 0.5, "{line_us}: lower {dl}");
        } else {
            assert!(dl < -0.5, "{line_us}: lower {dl}");
        }
    }
}

/// A vehicle at 30 m/s with a beacon 10 m ahead, 3 m right and 0.9 m below the camera
/// (imaged at row 156 of 240, f = 400).
fn passing(line_time_us: f64, exposure_us: f64, blur: bool, ahead: f64) -> Scenario {
    let mut sc = clean(ahead, 320, 240, 400.0, 0.02);
    still(&mut sc);
    sc.trajectory.speed = SpeedProfile::Constant { speed_mps: 30.0 };
    sc.beacons[0].position = [ahead, -3.0, 0.5];
    sc.beacons[0].brightness = 100.0 / exposure_us;
    sc.camera.line_time_us = line_time_us;
    sc.camera.exposure_us = exposure_us;
    sc.camera.motion_blur = blur;
    sc
}

#[test]
fn rolling_shutter_places_a_moving_beacon_where_its_row_sees_it() {
    let sim = Simulator::new(passing(40.0, 100.0, false, 10.0), 1).unwrap();
    let global = Simulator::new(passing(0.0, 100.0, false, 10.0), 1).unwrap();
    let (t, img) = render(&sim, 0);
    let (tg, _) = render(&global, 0);
    let [u, v] = t.beacons[0].pixel.unwrap();
    let [ug, vg] = tg.beacons[0].pixel.unwrap();
    // Row 156 is exposed 6.2 ms late: the vehicle is 0.19 m closer, the beacon 2.3 px
    // further right.
    assert!((u - ug - 2.3).abs() < 0.3, "{u} {ug}");
    assert!(v > vg);
    let m = moments(&img, 320, (u, v), 6, all_rows());
    assert!(
        (m[1] - u).abs() < 0.3 && (m[2] - v).abs() < 0.3,
        "{m:?} vs {u} {v}"
    );
}

#[test]
fn motion_blur_smears_a_moving_beacon_along_its_path() {
    // 8 ms at 30 m/s, 5 m ahead and 1.5 m to the right: 0.24 m of travel, 7 px of image path.
    let mut blurred = passing(0.0, 8000.0, true, 5.0);
    blurred.beacons[0].position[1] = -1.5;
    let mut sharp = blurred.clone();
    sharp.camera.motion_blur = false;
    let blurred = Simulator::new(blurred, 1).unwrap();
    let sharp = Simulator::new(sharp, 1).unwrap();
    let (tb, ib) = render(&blurred, 0);
    let (ts, is) = render(&sharp, 0);
    let [ub, vb] = tb.beacons[0].pixel.unwrap();
    let [us, vs] = ts.beacons[0].pixel.unwrap();
    // The blurred truth is the middle of the exposure, the sharp one its start.
    assert!(ub - us > 2.5, "{ub} {us}");
    let mb = moments(&ib, 320, (ub, vb), 12, all_rows());
    let ms = moments(&is, 320, (us, vs), 12, all_rows());
    let path = ((ub - us) * 2.0).hypot((vb - vs) * 2.0);
    assert!(path > 6.0 && path < 8.5, "{path}");
    // The streak's centroid is the mid-exposure truth; its spread grows by path^2 / 12 along
    // the motion, and the light is the same.
    assert!(
        (mb[1] - ub).abs() < 0.4 && (mb[2] - vb).abs() < 0.4,
        "{mb:?} {ub} {vb}"
    );
    let grown = mb[3] + mb[4] - ms[3] - ms[4];
    assert!(
        (grown - path * path / 12.0).abs() < 0.25 * path * path / 12.0,
        "{grown}"
    );
    assert!((mb[0] / ms[0] - 1.0).abs() < 0.1, "{} {}", mb[0], ms[0]);
}

#[test]
fn lens_distortion_moves_the_truth_and_the_image_together() {
    // A beacon that a pinhole would image at (290, 25), near the top-right corner.
    let mut sc = clean(20.0, 320, 240, 400.0, 0.01);
    still(&mut sc);
    let (cx, cy) = (159.5, 119.5);
    sc.beacons[0].position = [
        20.0,
        -(290.0 - cx) / 400.0 * 20.0,
        1.4 + (cy - 25.0) / 400.0 * 20.0,
    ];
    sc.beacons[0].facing_yaw_deg = Some(180.0);
    sc.beacons[0].brightness = 4.0;
    sc.camera.distortion.k1 = -0.2;
    sc.camera.distortion.k2 = 0.05;
    sc.camera.distortion.p1 = 1e-3;
    sc.camera.distortion.p2 = -1e-3;
    let sim = Simulator::new(sc, 1).unwrap();
    let (t, img) = render(&sim, 0);
    let [u, v] = t.beacons[0].pixel.unwrap();
    // Barrel distortion pulls it towards the centre by several pixels ...
    assert!(u < 287.0 && v > 27.5, "{u} {v}");
    // ... exactly as the lens model says, and the image is where the truth is.
    let (x, y) = sim.lens().undistort(u, v);
    assert!((x - (290.0 - cx) / 400.0).abs() < 1e-6 && (y - (25.0 - cy) / 400.0).abs() < 1e-6);
    let m = moments(&img, 320, (u, v), 5, all_rows());
    assert!(
        (m[1] - u).abs() < 0.25 && (m[2] - v).abs() < 0.25,
        "{m:?} {u} {v}"
    );
    assert_eq!(sim.calibration().distortion, [-0.2, 0.05, 1e-3, -1e-3, 0.0]);
}

#[test]
fn a_close_bright_beacon_saturates_and_blooms_along_the_columns() {
    let extent = |blooming: f64| {
        let mut sc = clean(15.0, 320, 240, 2000.0, 0.01);
        still(&mut sc);
        sc.camera.exposure_us = 1000.0;
        sc.sensor.blooming = blooming;
        let sim = Simulator::new(sc, 1).unwrap();
        let (t, img) = render(&sim, 0);
        assert_eq!(t.beacons[0].peak_dn, 255.0);
        let sat: Vec<(usize, usize)> = (0..img.len())
            .filter(|&i| img[i] == 255)
            .map(|i| (i % 320, i / 320))
            .collect();
        let span = |f: fn(&(usize, usize)) -> usize| {
            sat.iter().map(f).max().unwrap() - sat.iter().map(f).min().unwrap() + 1
        };
        (sat.len(), span(|p| p.0), span(|p| p.1))
    };
    let (n, wide, tall) = extent(0.0);
    // A plateau of clipped pixels, about as tall as wide.
    assert!(n >= 20, "{n}");
    assert!(tall.abs_diff(wide) <= 3, "{wide} x {tall}");
    let (nb, wide_b, tall_b) = extent(1.0);
    // Blooming: the charge above the full well runs up and down the columns.
    assert!(
        nb > n && tall_b >= tall + 4 && wide_b <= wide + 1,
        "{wide_b} x {tall_b} vs {wide} x {tall}"
    );
}

#[test]
fn other_camera_rates_sample_the_beacon_at_their_own_times() {
    for (fps, exposure_us) in [(30.0, 2000.0), (60.0, 500.0), (120.0, 100.0)] {
        let mut sc = clean(20.0, 160, 120, 200.0, 1.0);
        sc.camera.fps = fps;
        sc.camera.exposure_us = exposure_us;
        let (id, phase) = (sc.beacons[0].id.clone(), sc.beacons[0].phase_ms);
        let sim = Simulator::new(sc, 1).unwrap();
        assert_eq!(sim.frame_count(), fps as usize);
        let mut edges = 0;
        for i in 0..sim.frame_count() {
            let (t, _) = render(&sim, i);
            assert_eq!(t.t_ns, (i as f64 * 1e9 / fps).round() as u64);
            // The majority of the exposure: the symbol at its middle unless an edge is
            // inside it.
            let mid = t.t_ns as f64 + exposure_us * 500.0;
            let want = expected_bit(&id, 70.0, phase, 1.0, 0.0, (mid - 50_000.0) as u64);
            if t.beacons[0].bit != Some(want) {
                edges += 1;
            }
        }
        assert!(edges <= 1, "{fps} Hz: {edges}");
    }
    let mut sc = clean(20.0, 160, 120, 200.0, 1.0);
    sc.camera.fps = 120.0;
    sc.camera.exposure_us = 9000.0;
    let e = Simulator::new(sc.clone(), 1).unwrap_err().to_string();
    assert!(e.contains("camera.exposure_us"), "{e}");
    sc.camera.exposure_us = 100.0;
    sc.camera.line_time_us = 100.0;
    let e = Simulator::new(sc, 1).unwrap_err().to_string();
    assert!(e.contains("camera.line_time_us"), "{e}");
}

#[test]
fn the_timed_path_renders_like_the_default_one_where_nothing_differs() {
    // An occluder far behind the vehicle switches on the timed path and changes nothing.
    let mut sc = Scenario::drive(Lighting::Night);
    sc.camera.width = 400;
    sc.camera.height = 300;
    sc.camera.focal_px = 500.0;
    sc.duration_s = 0.2;
    let plain = Simulator::new(sc.clone(), 5).unwrap();
    sc.occluders.push(OccluderConfig {
        start_s_m: -500.0,
        ..OccluderConfig::default()
    });
    let timed = Simulator::new(sc, 5).unwrap();
    for i in 0..plain.frame_count() {
        let (ta, a) = render(&plain, i);
        let (tb, b) = render(&timed, i);
        assert!(a == b, "frame {i}");
        assert_eq!(ta, tb);
    }
}

#[test]
fn the_hard_street_has_the_nuisances_in_its_truth() {
    let sc = Scenario::street_hard(Lighting::Night);
    assert!(sc.camera.line_time_us > 0.0 && sc.camera.motion_blur);
    assert!(!sc.camera.distortion.is_none() && sc.occluders.len() >= 10);
    let listed = sc.listed_ids();
    assert_eq!(listed.len(), 24);
    let sim = Simulator::new(sc.clone(), 1).unwrap();
    let mut img = vec![0u8; sim.width() as usize * sim.height() as usize];
    let mut occluded = vec![0usize; sc.beacons.len()];
    let mut seen = vec![0usize; sc.beacons.len()];
    for i in (0..sim.frame_count()).step_by(100) {
        let t = sim.render(i, &mut img);
        for b in &t.beacons {
            occluded[b.index] += usize::from(b.occluded && b.pixel.is_some());
            seen[b.index] += usize::from(b.in_view && b.peak_dn > 8.0);
        }
    }
    // Most beacons are hidden at times, and every beacon, unlisted ones included, is seen.
    let hidden = occluded.iter().filter(|&&n| n > 0).count();
    assert!(hidden >= 12, "{occluded:?}");
    assert!(seen.iter().all(|&n| n > 0), "{seen:?}");
    let flags: Vec<(bool, bool)> = sim
        .render(0, &mut img)
        .beacons
        .iter()
        .map(|b| (b.listed, b.unconfigured))
        .collect();
    assert_eq!(flags.iter().filter(|f| !f.0).count(), 3);
    assert_eq!(flags.iter().filter(|f| f.1).count(), 1);
}

#[test]
fn the_readme_scenarios_parse_and_build() {
    let readme = include_str!("../README.md");
    let blocks: Vec<&str> = readme
        .split("```toml\n")
        .skip(1)
        .filter_map(|b| b.split("```").next())
        .collect();
    assert!(blocks.len() >= 2);
    for b in blocks {
        let sc = Scenario::from_toml_str(b).unwrap_or_else(|e| panic!("{e}\n{b}"));
        Simulator::new(sc, 1).unwrap_or_else(|e| panic!("{e}\n{b}"));
    }
}
