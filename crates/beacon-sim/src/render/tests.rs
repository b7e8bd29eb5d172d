use super::*;
use crate::scenario::{BeaconConfig, HeadlightConfig, SceneConfig};

/// A dark scene with one beacon straight ahead at camera height, nothing else.
fn clean(distance: f64, w: u32, h: u32, seconds: f64) -> Scenario {
    let mut sc = Scenario::standstill(distance, seconds, crate::Lighting::Night);
    sc.camera.width = w;
    sc.camera.height = h;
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
    sc
}

/// Grey-level central moment mu11 over a box around `(u, v)`, background removed.
fn mu11(img: &[u8], w: usize, u: f64, v: f64, r: i64, floor: f64) -> f64 {
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    let (mut m, mut mx, mut my, mut mxy) = (0.0, 0.0, 0.0, 0.0);
    for y in cv - r..=cv + r {
        for x in cu - r..=cu + r {
            let p = (f64::from(img[y as usize * w + x as usize]) - floor).max(0.0);
            m += p;
            mx += p * x as f64;
            my += p * y as f64;
            mxy += p * (x * y) as f64;
        }
    }
    mxy - mx * my / m
}

fn box_sum(img: &[u8], w: usize, u: f64, v: f64, r: i64, floor: f64) -> f64 {
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    let mut s = 0.0;
    for y in cv - r..=cv + r {
        for x in cu - r..=cu + r {
            s += f64::from(img[y as usize * w + x as usize]) - floor;
        }
    }
    s
}

#[test]
fn rendered_orientation_follows_symbol_at() {
    let sc = clean(10.0, 320, 240, 1.0);
    let b = &sc.beacons[0];
    let id = Id::parse(&b.id).unwrap();
    let code = LineCode {
        bit_period_ns: 70_000_000,
        phase_ns: (b.phase_ms * 1e6).round() as u64,
    };
    let scale = 1.0 + b.clock_ppm * 1e-6;
    let sim = Simulator::new(sc, 3).unwrap();
    let mut img = vec![0u8; 320 * 240];
    let (mut ones, mut zeros) = (0, 0);
    for i in 0..sim.frame_count() {
        let t = sim.render(i, &mut img);
        let bt = &t.beacons[0];
        let [u, v] = bt.pixel.unwrap();
        let mid = ((t.t_ns as f64 + 50_000.0) * scale).round() as u64;
        let want = symbol_at(&id, &code, mid);
        assert_eq!(bt.bit, Some(u8::from(want == Symbol::One)), "frame {i}");
        let m = mu11(&img, 320, u, v, 8, 2.0);
        assert_eq!(m > 0.0, want == Symbol::One, "frame {i}: mu11 {m}");
        if want == Symbol::One {
            ones += 1;
        } else {
            zeros += 1;
        }
    }
    assert!(ones > 10 && zeros > 10, "{ones} {zeros}");
}

#[test]
fn switching_inside_the_exposure_blends_the_patterns() {
    // Edge 25 us or 75 us into frame 0's 100 us exposure.
    for (edge_us, first_wins) in [(25.0, false), (75.0, true)] {
        let mut sc = clean(10.0, 320, 240, 0.01);
        sc.beacons[0].clock_ppm = 0.0;
        // 000100110010: bit 2 is 0, bit 3 is 1; start just before the 2->3 edge.
        sc.beacons[0].phase_ms = 3.0 * 70.0 - edge_us / 1000.0;
        let sim = Simulator::new(sc.clone(), 1).unwrap();
        let mut img = vec![0u8; 320 * 240];
        let t = sim.render(0, &mut img);
        let bt = &t.beacons[0];
        assert_eq!(bt.bit, Some(if first_wins { 0 } else { 1 }));
        let [u, v] = bt.pixel.unwrap();
        let blended = mu11(&img, 320, u, v, 8, 2.0);
        sc.beacons[0].phase_ms = 3.0 * 70.0 + 10.0;
        let pure = Simulator::new(sc, 1).unwrap();
        pure.render(0, &mut img);
        let one = mu11(&img, 320, u, v, 8, 2.0);
        assert!(one > 0.0);
        // The blend keeps the majority's sign but is weaker than a pure symbol.
        assert_eq!(blended > 0.0, !first_wins, "{blended}");
        assert!(blended.abs() < 0.8 * one, "{blended} vs {one}");
    }
}

#[test]
fn signal_falls_with_distance_squared_and_emission_angle() {
    let signal = |sc: Scenario| {
        let sim = Simulator::new(sc, 5).unwrap();
        let mut img = vec![0u8; 320 * 240];
        let mut s = 0.0;
        for i in 0..20 {
            let t = sim.render(i, &mut img);
            let [u, v] = t.beacons[0].pixel.unwrap();
            s += box_sum(&img, 320, u, v, 10, 0.0);
            s -= box_sum(&img, 320, u - 40.0, v, 10, 0.0);
        }
        s / 20.0
    };
    let near = signal(clean(30.0, 320, 240, 0.2));
    let far = signal(clean(60.0, 320, 240, 0.2));
    assert!((near / far - 4.0).abs() < 0.3, "{near} {far}");
    let mut turned = clean(30.0, 320, 240, 0.2);
    // Turned by the half-intensity angle: half the light.
    turned.beacons[0].facing_yaw_deg = Some(180.0 + turned.led.half_angle_deg);
    let half = signal(turned);
    assert!((half / near - 0.5).abs() < 0.05, "{half} {near}");
    let mut back = clean(30.0, 320, 240, 0.2);
    back.beacons[0].facing_yaw_deg = Some(0.0);
    let sim = Simulator::new(back, 1).unwrap();
    let mut img = vec![0u8; 320 * 240];
    let t = sim.render(0, &mut img);
    assert!(!t.beacons[0].in_view && t.beacons[0].pixel.is_some());
    assert_eq!(t.beacons[0].peak_dn, 0.0);
}

#[test]
fn deterministic_in_seed_and_frame() {
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.camera.width = 400;
    sc.camera.height = 300;
    sc.duration_s = 0.05;
    let a = Simulator::new(sc.clone(), 9).unwrap();
    let b = Simulator::new(sc.clone(), 9).unwrap();
    let c = Simulator::new(sc, 10).unwrap();
    let mut stream = a.frames();
    let mut alone = vec![0u8; 400 * 300];
    let mut other = vec![0u8; 400 * 300];
    let mut n = 0;
    while let Some((truth, img)) = stream.next_frame() {
        let i = truth.frame;
        let t_alone = b.render(i, &mut alone);
        assert_eq!(img, &alone[..], "frame {i}");
        assert_eq!(truth, &t_alone);
        c.render(i, &mut other);
        assert_ne!(img, &other[..]);
        n += 1;
    }
    assert_eq!(n, 5);
    // Out of order, on another thread.
    let again = std::thread::scope(|s| {
        s.spawn(|| {
            let mut buf = vec![0u8; 400 * 300];
            a.render(3, &mut buf);
            buf
        })
        .join()
        .unwrap()
    });
    b.render(3, &mut alone);
    assert_eq!(again, alone);
}

#[test]
fn hot_pixels_stay_put() {
    let mut sc = clean(50.0, 200, 150, 0.03);
    sc.sensor.hot_pixel_fraction = 0.002;
    sc.sensor.hot_pixel_mean_dn = 40.0;
    let sim = Simulator::new(sc, 2).unwrap();
    let (mut a, mut b) = (vec![0u8; 200 * 150], vec![0u8; 200 * 150]);
    sim.render(0, &mut a);
    sim.render(2, &mut b);
    let bright: Vec<usize> = (0..a.len()).filter(|&i| a[i] > 30).collect();
    assert!(bright.len() > 20, "{}", bright.len());
    let kept = bright.iter().filter(|&&i| b[i] > 20).count();
    assert!(kept * 10 >= bright.len() * 9, "{kept} of {}", bright.len());
}

#[test]
fn night_background_matches_the_noise_model() {
    let sc = clean(50.0, 400, 300, 0.01);
    let sim = Simulator::new(sc.clone(), 4).unwrap();
    let mut img = vec![0u8; 400 * 300];
    sim.render(0, &mut img);
    // Rows well below the horizon: ground radiance times the texture (mean 1).
    let rows = &img[250 * 400..300 * 400];
    let mean = rows.iter().map(|&p| f64::from(p)).sum::<f64>() / rows.len() as f64;
    let e = sc.scene.ground_radiance * sim.radiometry().extended_e;
    let want = sc.sensor.black_level_dn + sc.sensor.gain_dn_per_e * e;
    assert!((mean - want).abs() < 0.1, "{mean} vs {want}");
    assert!(
        rows.iter().all(|&p| p <= 5),
        "night background crosses the threshold"
    );
}

#[test]
fn street_vehicle_follows_the_curve() {
    let sc = Scenario::street(crate::Lighting::Day);
    let mut small = sc.clone();
    small.camera.width = 64;
    small.camera.height = 48;
    small.camera.focal_px = 80.0;
    let sim = Simulator::new(small, 1).unwrap();
    let road = Road::new(&sc.road);
    let mut buf = vec![0u8; 64 * 48];
    let last = sim.frame_count() - 1;
    let end = sim.render(last, &mut buf);
    let start = sim.render(0, &mut buf);
    // 300 m of a 200 m radius arc turn the heading by 1.5 rad.
    assert!(
        (end.vehicle.yaw - start.vehicle.yaw - 1.5).abs() < 0.01,
        "{}",
        end.vehicle.yaw
    );
    let s = road.project(end.vehicle.x, end.vehicle.y);
    assert!(s > 880.0 && s < 910.0, "{s}");
    let mid = sim.render(last / 2, &mut buf);
    let sm = road.project(mid.vehicle.x, mid.vehicle.y);
    let lane = road.point(sm, sc.trajectory.lane_offset_m);
    assert!((lane[0] - mid.vehicle.x).hypot(lane[1] - mid.vehicle.y) < 0.05);
    // Beacons on both sides, each seen at some point.
    let mut seen = vec![false; sc.beacons.len()];
    for i in (0..=last).step_by(50) {
        let t = sim.render(i, &mut buf);
        for b in &t.beacons {
            seen[b.index] |= b.in_view;
        }
    }
    assert!(seen.iter().all(|&s| s), "{seen:?}");
}

#[test]
fn street_always_has_two_beacons_in_view() {
    for lighting in [crate::Lighting::Night, crate::Lighting::Day] {
        let sim = Simulator::new(Scenario::street(lighting), 1).unwrap();
        let mut buf = vec![0u8; sim.width() as usize * sim.height() as usize];
        for i in (0..sim.frame_count()).step_by(100) {
            let t = sim.render(i, &mut buf);
            let seen = t
                .beacons
                .iter()
                .filter(|b| b.in_view && b.peak_dn > 8.0)
                .count();
            assert!(seen >= 2, "{lighting:?} frame {i}: {seen} beacons in view");
        }
    }
}

#[test]
fn invalid_scenarios_name_the_field() {
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.camera.fps = 0.0;
    let e = Simulator::new(sc, 1).unwrap_err();
    assert!(e.to_string().contains("camera.fps"), "{e}");
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.beacons.push(BeaconConfig {
        id: "010101010101".into(),
        ..sc.beacons[0].clone()
    });
    let e = Simulator::new(sc, 1).unwrap_err();
    assert!(matches!(e, SimError::BadId { index: 3, .. }), "{e}");
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.beacons[1].position[2] = f64::NAN;
    let e = Simulator::new(sc, 1).unwrap_err();
    assert!(e.to_string().contains("beacons[1].position[2]"), "{e}");
    // The second look's options: ranges named with their limits.
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.scene.foliage = Some(crate::scenario::FoliageConfig {
        crown_m: [3.0, 2.0],
        ..Default::default()
    });
    let e = Simulator::new(sc, 1).unwrap_err().to_string();
    assert!(e.contains("scene.foliage.crown_m[1]"), "{e}");
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.scene.signs = Some(crate::scenario::SignConfig {
        per_km: 1e6,
        ..Default::default()
    });
    let e = Simulator::new(sc, 1).unwrap_err().to_string();
    assert!(
        e.contains("scene.signs.per_km") && e.contains("0 ..= 1000"),
        "{e}"
    );
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.optics.psf = crate::scenario::PsfKind::Defocus {
        radius_px: 0.0,
        sigma_px: 0.0,
    };
    let e = Simulator::new(sc, 1).unwrap_err().to_string();
    assert!(e.contains("optics.psf.radius_px"), "{e}");
    let mut sc = Scenario::drive(crate::Lighting::Day);
    sc.sensor.dsnu_e = 100.0;
    let e = Simulator::new(sc, 1).unwrap_err().to_string();
    assert!(e.contains("sensor.dsnu_e"), "{e}");
}
