//! The localizer on synthetic drives: beacons along a curved road projected through the camera
//! with an independent projection written here, pixel noise, wrong identifications,
//! reflections and outages.

use beacon_core::Id;
use beacon_localize::{
    BeaconMap, Camera, Distortion, Intrinsics, Localizer, LocalizerConfig, MapBeacon, MapOptions,
    Mode, Mount, Observation, Outcome, PoseEstimate,
};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A road: 150 m straight east, a left curve of radius 120 m through 90 degrees, 150 m north.
struct Road;

const STRAIGHT: f64 = 150.0;
const RADIUS: f64 = 120.0;
const ARC: f64 = RADIUS * std::f64::consts::FRAC_PI_2;

impl Road {
    fn length(&self) -> f64 {
        2.0 * STRAIGHT + ARC
    }

    /// Position and heading at arc length `s` (beyond the ends the straights continue).
    fn at(&self, s: f64) -> (f64, f64, f64) {
        if s <= STRAIGHT {
            (s, 0.0, 0.0)
        } else if s <= STRAIGHT + ARC {
            let a = (s - STRAIGHT) / RADIUS;
            (STRAIGHT + RADIUS * a.sin(), RADIUS * (1.0 - a.cos()), a)
        } else {
            let d = s - STRAIGHT - ARC;
            (STRAIGHT + RADIUS, RADIUS + d, std::f64::consts::FRAC_PI_2)
        }
    }

    fn curvature(&self, s: f64) -> f64 {
        if s > STRAIGHT && s <= STRAIGHT + ARC {
            1.0 / RADIUS
        } else {
            0.0
        }
    }
}

fn ids(n: usize) -> Vec<Id> {
    let mut out: Vec<Id> = Vec::new();
    for w in 0..4096u16 {
        if let Ok(id) = Id::new(w, 12) {
            if id.canonical() == id && id.self_distance() >= 2 {
                out.push(id);
            }
        }
        if out.len() == n {
            break;
        }
    }
    out
}

/// Beacons every 40 m on alternating sides, 5 m from the centre line, 2.5 to 3.5 m high.
fn beacon_map() -> BeaconMap {
    let road = Road;
    let n = ((road.length() + 120.0) / 40.0) as usize;
    let beacons = ids(n)
        .into_iter()
        .enumerate()
        .map(|(k, id)| {
            let s = 20.0 + 40.0 * k as f64;
            let (x, y, th) = road.at(s);
            let side = if k % 2 == 0 { 5.0 } else { -5.0 };
            let z = 2.5 + 0.25 * (k % 5) as f64;
            MapBeacon {
                id,
                position: Vector3::new(x - side * th.sin(), y + side * th.cos(), z),
                name: None,
            }
        })
        .collect();
    BeaconMap::new(beacons, None, &MapOptions::default()).unwrap()
}

fn camera() -> Camera {
    Camera::new(
        1280,
        1024,
        Intrinsics {
            fx: 1400.0,
            fy: 1400.0,
            cx: 639.5,
            cy: 511.5,
        },
        Distortion {
            k1: -0.2,
            k2: 0.05,
            k3: 0.0,
            ..Distortion::default()
        },
        Mount {
            translation: Vector3::new(1.6, 0.1, 1.4),
            roll: 0.0,
            pitch: 1f64.to_radians(),
            yaw: -0.5f64.to_radians(),
        },
    )
    .unwrap()
}

fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// The pixel of a world point seen from the vehicle pose, computed independently of the
/// library's model (only its distortion function is shared).
fn pixel_of(camera: &Camera, pose: (f64, f64, f64), p: &Vector3<f64>) -> Option<[f64; 2]> {
    let m = camera.mount();
    let in_vehicle = rot_z(pose.2).transpose() * (p - Vector3::new(pose.0, pose.1, 0.0));
    let r_mount = rot_z(m.yaw) * rot_y(m.pitch);
    let c = r_mount.transpose() * (in_vehicle - m.translation);
    if c.x < 1.0 || c.norm() > 150.0 {
        return None;
    }
    let px = camera.normalized_to_pixel([-c.y / c.x, -c.z / c.x]);
    camera.contains(px).then_some(px)
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// How the observations of a drive are corrupted.
#[derive(Clone, Copy, Default)]
struct Corruption {
    pixel_sigma: f64,
    /// Share of observations reported with the identifier of another mapped beacon.
    wrong_id: f64,
    /// Share of observations accompanied by a reflection (same identifier, mirrored below).
    reflection: f64,
    /// No observations at all in this time span (seconds).
    outage: Option<(f64, f64)>,
    /// In this time span every beacon is reported with the identifier of the next one along
    /// the road: a consistent misidentification that a resection alone cannot detect.
    shifted_ids: Option<(f64, f64)>,
    /// Rolling shutter: row `y` is seen `y * line_time_s` after the frame time.
    line_time_s: f64,
}

struct Frame {
    t_ns: u64,
    truth: (f64, f64, f64),
    speed: f64,
    yaw_rate: f64,
    observations: Vec<Observation>,
    /// For each observation: whether it is a corrupted one (wrong id or reflection).
    corrupt: Vec<bool>,
}

const SPEED: f64 = 12.0;

fn drive(corruption: Corruption, seed: u64) -> Vec<Frame> {
    let road = Road;
    let map = beacon_map();
    let cam = camera();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut frames = Vec::new();
    let mut k = 0u64;
    loop {
        let t = k as f64 * 0.01;
        let s = SPEED * t;
        if s > road.length() {
            break;
        }
        let truth = road.at(s);
        let mut observations = Vec::new();
        let mut corrupt = Vec::new();
        let dark = corruption.outage.is_some_and(|(a, b)| t >= a && t < b);
        for (i, b) in map.beacons().iter().enumerate() {
            if dark {
                break;
            }
            let Some(mut px) = pixel_of(&cam, truth, &b.position) else {
                continue;
            };
            if corruption.line_time_s > 0.0 {
                // The row decides when the beacon is seen; twice is enough to settle it.
                for _ in 0..2 {
                    let later = road.at(SPEED * (t + px[1].max(0.0) * corruption.line_time_s));
                    let Some(p) = pixel_of(&cam, later, &b.position) else {
                        break;
                    };
                    px = p;
                }
            }
            let noisy = [
                px[0] + corruption.pixel_sigma * gauss(&mut rng),
                px[1] + corruption.pixel_sigma * gauss(&mut rng),
            ];
            let wrong = rng.random::<f64>() < corruption.wrong_id;
            let shifted = corruption.shifted_ids.is_some_and(|(a, b)| t >= a && t < b);
            let id = if shifted {
                map.beacons()[(i + 1) % map.beacons().len()].id
            } else if wrong {
                let others = map.beacons().len() - 1;
                let j = (i + 1 + rng.random_range(0..others)) % map.beacons().len();
                map.beacons()[j].id
            } else {
                b.id
            };
            observations.push(Observation::new(id, noisy));
            corrupt.push(wrong || shifted);
            if rng.random::<f64>() < corruption.reflection {
                // A reflection on a wet road: the mirror image below the ground plane.
                let mirrored = Vector3::new(b.position.x, b.position.y, -b.position.z);
                if let Some(r) = pixel_of(&cam, truth, &mirrored) {
                    observations.push(Observation::new(b.id, r));
                    corrupt.push(true);
                }
            }
        }
        frames.push(Frame {
            t_ns: k * 10_000_000,
            truth,
            speed: SPEED,
            yaw_rate: SPEED * road.curvature(s),
            observations,
            corrupt,
        });
        k += 1;
    }
    frames
}

struct Run {
    estimates: Vec<(usize, PoseEstimate)>,
    /// Outcomes of corrupted observations once tracking.
    corrupt_outcomes: Vec<Outcome>,
    /// Outcomes of clean observations once tracking.
    clean_outcomes: Vec<Outcome>,
}

fn run(frames: &[Frame], config: LocalizerConfig, odometry: bool) -> Run {
    run_with_odometer(frames, config, odometry.then_some(1.0))
}

/// Runs the localizer; `odometer` is the wheel-speed sensor's scale (reading / true speed).
fn run_with_odometer(frames: &[Frame], config: LocalizerConfig, odometer: Option<f64>) -> Run {
    run_on(frames, camera(), config, odometer)
}

/// Runs the localizer with the camera it is given (the frames come from [`camera`]).
fn run_on(frames: &[Frame], given: Camera, config: LocalizerConfig, odometer: Option<f64>) -> Run {
    let mut loc = Localizer::new(beacon_map(), given, config).unwrap();
    let mut run = Run {
        estimates: Vec::new(),
        corrupt_outcomes: Vec::new(),
        clean_outcomes: Vec::new(),
    };
    for (i, f) in frames.iter().enumerate() {
        if let Some(scale) = odometer {
            loc.update_speed(f.t_ns, f.speed * scale, 0.05);
            loc.update_yaw_rate(f.t_ns, f.yaw_rate, 0.005);
        }
        if let Some(e) = loc.update(f.t_ns, &f.observations) {
            if e.mode == Mode::Tracking {
                for (o, &c) in loc.outcomes().iter().zip(&f.corrupt) {
                    if c {
                        run.corrupt_outcomes.push(*o);
                    } else {
                        run.clean_outcomes.push(*o);
                    }
                }
            }
            run.estimates.push((i, e));
        }
    }
    run
}

/// The first estimate at or after `t` seconds, with its frame index.
fn estimate_at(frames: &[Frame], r: &Run, t: f64) -> (usize, PoseEstimate) {
    *r.estimates
        .iter()
        .find(|(i, _)| frames[*i].t_ns as f64 * 1e-9 >= t)
        .unwrap()
}

/// Lateral and longitudinal error (m) and heading error (rad) of an estimate.
fn errors(f: &Frame, e: &PoseEstimate) -> (f64, f64, f64) {
    let (dx, dy) = (e.x - f.truth.0, e.y - f.truth.1);
    let th = f.truth.2;
    let longitudinal = dx * th.cos() + dy * th.sin();
    let lateral = -dx * th.sin() + dy * th.cos();
    let dh = (e.heading - th + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    (lateral, longitudinal, dh)
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x * x, n + 1));
    (s / n as f64).sqrt()
}

#[test]
fn the_projection_used_here_agrees_with_the_camera_model() {
    // A point on the optical axis must land on the principal point: checks that the test's
    // independent projection and the camera agree on conventions.
    let cam = camera();
    let m = cam.mount();
    let dir = rot_z(m.yaw) * rot_y(m.pitch) * Vector3::x();
    let p = m.translation + dir * 50.0;
    let px = pixel_of(&cam, (0.0, 0.0, 0.0), &p).unwrap();
    assert!(
        (px[0] - 639.5).abs() < 1e-9 && (px[1] - 511.5).abs() < 1e-9,
        "{px:?}"
    );
}

#[test]
fn converges_and_tracks_a_curved_drive() {
    let frames = drive(
        Corruption {
            pixel_sigma: 0.3,
            ..Default::default()
        },
        1,
    );
    let r = run(&frames, LocalizerConfig::default(), false);
    // The first frame already shows several beacons: the resection starts at once.
    assert_eq!(r.estimates[0].0, 0);
    assert_eq!(r.estimates[0].1.mode, Mode::Init);
    assert_eq!(r.estimates.len(), frames.len());
    let settled: Vec<_> = r.estimates.iter().filter(|(i, _)| *i >= 200).collect();
    assert!(settled.iter().all(|(_, e)| e.mode == Mode::Tracking));
    let errs: Vec<_> = settled
        .iter()
        .map(|(i, e)| errors(&frames[*i], e))
        .collect();
    let lat = rms(errs.iter().map(|e| e.0));
    let lon = rms(errs.iter().map(|e| e.1));
    let head = rms(errs.iter().map(|e| e.2));
    let worst = errs.iter().map(|e| e.0.hypot(e.1)).fold(0.0, f64::max);
    eprintln!("lateral rms {lat:.4} m, longitudinal rms {lon:.4} m, heading rms {:.4} deg, max {worst:.3} m", head.to_degrees());
    assert!(lat < 0.05, "lateral rms {lat}");
    assert!(lon < 0.15, "longitudinal rms {lon}");
    assert!(head.to_degrees() < 0.2, "heading rms {}", head.to_degrees());
    assert!(worst < 0.5, "max error {worst}");
    // Speed and yaw rate are learnt from the bearings alone.
    let (i, last) = settled.last().unwrap();
    assert!(
        (last.speed - frames[*i].speed).abs() < 0.3,
        "{}",
        last.speed
    );
}

/// Mean position NEES of a run over the settled frames (from frame 200 on).
fn mean_nees(frames: &[Frame], r: &Run) -> f64 {
    let mut nees = Vec::new();
    for (i, e) in r.estimates.iter().filter(|(i, _)| *i >= 200) {
        let f = &frames[*i];
        let d = nalgebra::Vector2::new(e.x - f.truth.0, e.y - f.truth.1);
        let c = &e.covariance;
        let p = nalgebra::Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
        nees.push((d.transpose() * p.try_inverse().unwrap() * d)[(0, 0)]);
    }
    nees.iter().sum::<f64>() / nees.len() as f64
}

#[test]
fn the_covariance_describes_the_error() {
    let frames = drive(
        Corruption {
            pixel_sigma: 0.3,
            ..Default::default()
        },
        2,
    );
    let with = |pixel_sigma: f64, adapt_noise: bool| {
        let config = LocalizerConfig {
            pixel_sigma,
            adapt_noise,
            ..Default::default()
        };
        mean_nees(&frames, &run(&frames, config, false))
    };
    let right = with(0.3, true);
    // Stated noise five times the true one: as stated, the covariance is far too wide; the
    // scale learnt from the innovations brings it back.
    let wide_fixed = with(1.5, false);
    let wide_learnt = with(1.5, true);
    // And a third of the true one (as stated, the mean NEES is 11.5 here: far too narrow).
    let narrow_learnt = with(0.1, true);
    eprintln!(
        "mean position NEES (2 for a consistent filter): stated noise right {right:.2}; \
         5x: fixed {wide_fixed:.2}, learnt {wide_learnt:.2}; 1/3: learnt {narrow_learnt:.2}"
    );
    for nees in [right, wide_learnt, narrow_learnt] {
        assert!((0.7..4.0).contains(&nees), "mean NEES {nees}");
    }
    assert!(wide_fixed < 0.5 * wide_learnt, "{wide_fixed} {wide_learnt}");
}

#[test]
fn an_off_calibration_is_learnt_with_an_honest_covariance() {
    // The calibration as users have it: 1 % focal length, 0.3 deg pitch and 5 cm height off.
    let frames = drive(
        Corruption {
            pixel_sigma: 0.3,
            ..Default::default()
        },
        4,
    );
    let true_camera = camera();
    let k = *true_camera.intrinsics();
    let m = *true_camera.mount();
    let off = Camera::new(
        1280,
        1024,
        Intrinsics {
            fx: k.fx * 1.01,
            fy: k.fy * 1.01,
            ..k
        },
        *true_camera.distortion(),
        Mount {
            translation: m.translation + Vector3::new(0.0, 0.0, 0.05),
            pitch: m.pitch + 0.3f64.to_radians(),
            ..m
        },
    )
    .unwrap();
    let config = LocalizerConfig {
        pixel_sigma: 0.3,
        ..Default::default()
    };
    let right = run_on(&frames, camera(), config, Some(1.0));
    let r = run_on(&frames, off, config, Some(1.0));
    let (nees_right, nees_off) = (mean_nees(&frames, &right), mean_nees(&frames, &r));
    let longitudinal = rms(r
        .estimates
        .iter()
        .filter(|(i, _)| *i >= 200)
        .map(|(i, e)| errors(&frames[*i], e).1));
    eprintln!(
        "mean NEES right {nees_right:.2}, off {nees_off:.2}; off longitudinal RMSE {longitudinal:.4} m"
    );
    // As honest as with the right camera. Two things make it so here: the body pitch that
    // takes the mounting pitch error turns the camera in place (turning it about the
    // vehicle's reference point moved the camera 7 mm: mean NEES 5.4), and the focal length's
    // error applies before the given camera undoes the lens distortion (taken as a scale of
    // the undistorted point: mean NEES 3.0, longitudinal RMSE 0.014 m). The start's
    // calibration share matters where few beacons are in view, as on the hard street; here
    // many are.
    assert!((0.5..2.0).contains(&nees_off), "mean NEES {nees_off}");
    assert!(longitudinal < 0.01, "{longitudinal}");
}

#[test]
fn a_rolling_shutter_is_modelled_by_the_line_time() {
    // 20 us a line: the bottom of the image is seen about 20 ms after the top, 0.24 m on.
    let line_time_s = 20e-6;
    let frames = drive(
        Corruption {
            pixel_sigma: 0.3,
            line_time_s,
            ..Default::default()
        },
        5,
    );
    let with = |line_time_s: f64| {
        let config = LocalizerConfig {
            pixel_sigma: 0.3,
            line_time_s,
            ..Default::default()
        };
        let r = run(&frames, config, false);
        let errs: Vec<(f64, f64, f64)> = r
            .estimates
            .iter()
            .filter(|(i, _)| *i >= 200)
            .map(|(i, e)| errors(&frames[*i], e))
            .collect();
        let pos = rms(errs.iter().map(|e| e.0.hypot(e.1)));
        (pos, mean_nees(&frames, &r))
    };
    let (global_pos, global_nees) = with(0.0);
    let (rolling_pos, rolling_nees) = with(line_time_s);
    eprintln!(
        "rolling shutter: taken as global {global_pos:.4} m RMS, NEES {global_nees:.2}; \
         modelled {rolling_pos:.4} m, NEES {rolling_nees:.2}"
    );
    assert!(rolling_pos < 0.7 * global_pos, "{rolling_pos} {global_pos}");
    assert!((0.7..4.0).contains(&rolling_nees), "{rolling_nees}");
}

#[test]
fn gating_rejects_wrong_identifications_and_reflections() {
    let corruption = Corruption {
        pixel_sigma: 0.3,
        wrong_id: 0.05,
        reflection: 0.1,
        ..Default::default()
    };
    let frames = drive(corruption, 3);
    let r = run(&frames, LocalizerConfig::default(), false);
    let rejected = r
        .corrupt_outcomes
        .iter()
        .filter(|o| **o != Outcome::Used)
        .count();
    let share = rejected as f64 / r.corrupt_outcomes.len() as f64;
    let clean_used = r
        .clean_outcomes
        .iter()
        .filter(|o| **o == Outcome::Used)
        .count() as f64
        / r.clean_outcomes.len() as f64;
    eprintln!(
        "{} corrupted observations, {:.1} % rejected; {:.1} % of clean ones used",
        r.corrupt_outcomes.len(),
        100.0 * share,
        100.0 * clean_used
    );
    assert!(r.corrupt_outcomes.len() > 500);
    assert!(
        share > 0.99,
        "only {share} of corrupted observations rejected"
    );
    assert!(
        clean_used > 0.98,
        "only {clean_used} of clean observations used"
    );
    let worst = r
        .estimates
        .iter()
        .filter(|(i, _)| *i >= 200)
        .map(|(i, e)| {
            let (a, b, _) = errors(&frames[*i], e);
            a.hypot(b)
        })
        .fold(0.0, f64::max);
    assert!(worst < 0.5, "max error {worst} with gating");

    // Without the gate the same data pulls the estimate far off.
    let open = LocalizerConfig {
        gate_chi2: 1e12,
        ..Default::default()
    };
    let r = run(&frames, open, false);
    let worst_open = r
        .estimates
        .iter()
        .filter(|(i, _)| *i >= 200)
        .map(|(i, e)| {
            let (a, b, _) = errors(&frames[*i], e);
            a.hypot(b)
        })
        .fold(0.0, f64::max);
    assert!(
        worst_open > 4.0 * worst,
        "without gating max error {worst_open}, with {worst}"
    );
}

#[test]
fn a_start_among_wrong_identifications_is_still_right() {
    // Every fifth observation is wrong from the first frame on: the resection must pick the
    // consistent subset.
    let corruption = Corruption {
        pixel_sigma: 0.3,
        wrong_id: 0.2,
        ..Default::default()
    };
    let frames = drive(corruption, 4);
    let r = run(&frames, LocalizerConfig::default(), false);
    let (i, first) = r.estimates[0];
    let (a, b, _) = errors(&frames[i], &first);
    assert!(a.hypot(b) < 0.5, "initial error {}", a.hypot(b));
}

#[test]
fn an_outage_goes_lost_then_recovers_by_resection() {
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((4.0, 8.0)),
        ..Default::default()
    };
    let frames = drive(corruption, 5);
    let r = run(&frames, LocalizerConfig::default(), false);
    let mode_at = |t: f64| estimate_at(&frames, &r, t).1;
    assert_eq!(
        mode_at(4.5).mode,
        Mode::Tracking,
        "short coasting is still a fix"
    );
    assert_eq!(mode_at(6.0).mode, Mode::Lost);
    assert_eq!(mode_at(8.0).mode, Mode::Init);
    let (i, e) = estimate_at(&frames, &r, 9.0);
    assert_eq!(e.mode, Mode::Tracking);
    let (a, b, _) = errors(&frames[i], &e);
    assert!(a.hypot(b) < 0.3, "error after recovery {}", a.hypot(b));
}

#[test]
fn odometry_bridges_an_outage() {
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((10.0, 10.9)),
        ..Default::default()
    };
    let frames = drive(corruption, 6);
    let error_at_end_of_outage = |odometry| {
        let r = run(&frames, LocalizerConfig::default(), odometry);
        let (i, e) = r
            .estimates
            .iter()
            .find(|(i, _)| frames[*i].t_ns as f64 * 1e-9 >= 10.89)
            .unwrap();
        let (a, b, _) = errors(&frames[*i], e);
        a.hypot(b)
    };
    let without = error_at_end_of_outage(false);
    let with = error_at_end_of_outage(true);
    eprintln!("error after 0.9 s without beacons: {without:.3} m alone, {with:.3} m with odometry");
    assert!(with < 0.3, "{with}");
    assert!(with <= without, "{with} > {without}");
}

#[test]
fn out_of_order_frames_are_ignored_and_unknown_ids_reported() {
    let frames = drive(Corruption::default(), 7);
    let mut loc = Localizer::new(beacon_map(), camera(), LocalizerConfig::default()).unwrap();
    assert!(loc
        .update(frames[5].t_ns, &frames[5].observations)
        .is_some());
    assert!(loc
        .update(frames[4].t_ns, &frames[4].observations)
        .is_none());
    let stranger = Observation::new(Id::parse("111111111110").unwrap(), [600.0, 500.0]);
    let mut obs = frames[6].observations.clone();
    obs.push(stranger);
    let e = loc.update(frames[6].t_ns, &obs).unwrap();
    assert_eq!(loc.outcomes().last(), Some(&Outcome::UnknownId));
    assert_eq!(e.beacons_used, frames[6].observations.len());
    assert_eq!(loc.used_ids().len(), e.beacons_used);
}

#[test]
fn no_fix_from_too_few_beacons() {
    let frames = drive(Corruption::default(), 8);
    let mut loc = Localizer::new(beacon_map(), camera(), LocalizerConfig::default()).unwrap();
    let one = &frames[0].observations[..1];
    assert!(loc.update(0, one).is_none());
    assert!(loc.outcomes().iter().all(|o| *o == Outcome::Unused));
    // Two beacons suffice by default (their elevations give ranges); three can be required.
    let two = &frames[0].observations[..2];
    assert!(loc.update(0, two).is_some());
    let three = LocalizerConfig {
        min_resection_beacons: 3,
        ..Default::default()
    };
    let mut strict = Localizer::new(beacon_map(), camera(), three).unwrap();
    assert!(strict.update(0, two).is_none());
    assert!(strict.update(0, &frames[0].observations[..3]).is_some());
    let e = Localizer::new(
        beacon_map(),
        camera(),
        LocalizerConfig {
            pixel_sigma: -1.0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "configuration `pixel_sigma`: must be positive, got -1"
    );
}

#[test]
fn a_fix_is_never_confidently_wrong() {
    // An outage ending in the curve, where the camera sees only one or two beacons at a
    // time: whatever the filter reports as a fix must lie within a few sigma of the truth.
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((10.0, 14.0)),
        wrong_id: 0.02,
        ..Default::default()
    };
    let frames = drive(corruption, 9);
    let r = run(&frames, LocalizerConfig::default(), false);
    for (i, e) in r.estimates.iter().filter(|(_, e)| e.has_fix()) {
        let (a, b, _) = errors(&frames[*i], e);
        let err = a.hypot(b);
        assert!(
            err < 6.0 * e.position_sigma() + 0.05,
            "frame {i}: error {err} m, sigma {}",
            e.position_sigma()
        );
    }
    let fixes = r.estimates.iter().filter(|(_, e)| e.has_fix()).count();
    assert!(
        fixes as f64 > 0.8 * frames.len() as f64,
        "{fixes} fixes of {}",
        frames.len()
    );
}

#[test]
fn after_an_outage_a_consistent_misidentification_does_not_move_the_fix() {
    // Beacons come back after 2 s, but for 80 ms all are reported as their neighbours: a
    // resection would put the vehicle 40 m ahead. The dead-reckoned prediction vetoes it.
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((4.0, 6.0)),
        shifted_ids: Some((6.0, 6.08)),
        ..Default::default()
    };
    let frames = drive(corruption, 10);
    let r = run(&frames, LocalizerConfig::default(), false);
    for (i, e) in r
        .estimates
        .iter()
        .filter(|(i, _)| frames[*i].t_ns >= 6_000_000_000)
    {
        let (a, b, _) = errors(&frames[*i], e);
        assert!(
            a.hypot(b) < 5.0,
            "frame {i} ({:?}): error {} m",
            e.mode,
            a.hypot(b)
        );
    }
    let (i, e) = r
        .estimates
        .iter()
        .find(|(i, _)| frames[*i].t_ns >= 6_500_000_000)
        .unwrap();
    assert!(e.has_fix());
    let (a, b, _) = errors(&frames[*i], e);
    assert!(a.hypot(b) < 0.3, "error after recovery {}", a.hypot(b));
}

#[test]
fn the_odometer_scale_error_is_learnt() {
    // A wheel-speed sensor reading 4 % high: the filter learns the scale while beacons are in
    // view, so that the reading bridges a 0.9 s outage without the bias.
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((10.0, 10.9)),
        ..Default::default()
    };
    let frames = drive(corruption, 11);
    let r = run_with_odometer(&frames, LocalizerConfig::default(), Some(1.04));
    let (i, e) = r
        .estimates
        .iter()
        .find(|(i, _)| frames[*i].t_ns as f64 * 1e-9 >= 10.89)
        .unwrap();
    let (a, b, _) = errors(&frames[*i], e);
    eprintln!(
        "error after the outage with a 4 % odometer error: {:.3} m",
        a.hypot(b)
    );
    assert!(a.hypot(b) < 0.15, "{}", a.hypot(b));
    assert!(
        (e.speed - frames[*i].speed).abs() < 0.1,
        "speed {} vs {}",
        e.speed,
        frames[*i].speed
    );
}

/// The drive with the beacons out of sight for its first 2 s (GNSS alone until then).
fn drive_beacons_from_2s() -> Vec<Frame> {
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((0.0, 2.0)),
        ..Default::default()
    };
    drive(corruption, 9)
}

/// Runs the localizer with GNSS fixes at 5 Hz (the truth moved by `offset` plus 0.3 m of
/// noise, stated as 1 m) and odometry.
fn run_with_gnss(frames: &[Frame], offset: (f64, f64)) -> Vec<(usize, PoseEstimate)> {
    run_with_gnss_noise(frames, offset, 0.3, 1.0)
}

/// [`run_with_gnss`] with fixes of `noise` metres, stated as `sigma`.
fn run_with_gnss_noise(
    frames: &[Frame],
    offset: (f64, f64),
    noise: f64,
    sigma: f64,
) -> Vec<(usize, PoseEstimate)> {
    let mut loc = Localizer::new(beacon_map(), camera(), LocalizerConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut out = Vec::new();
    let var = sigma * sigma;
    for (i, f) in frames.iter().enumerate() {
        if i % 20 == 0 {
            let xy = [
                f.truth.0 + offset.0 + noise * gauss(&mut rng),
                f.truth.1 + offset.1 + noise * gauss(&mut rng),
            ];
            loc.update_position(f.t_ns, xy, [[var, 0.0], [0.0, var]]);
        }
        loc.update_speed(f.t_ns, f.speed, 0.05);
        loc.update_yaw_rate(f.t_ns, f.yaw_rate, 0.005);
        if let Some(e) = loc.update(f.t_ns, &f.observations) {
            out.push((i, e));
        }
    }
    out
}

#[test]
fn gnss_gives_a_pose_before_the_beacons_and_guards_the_first_start() {
    let frames = drive_beacons_from_2s();
    let est = run_with_gnss(&frames, (0.0, 0.0));
    // A pose from the first frame on: GNSS until the beacons come at 2 s.
    assert_eq!(est[0].0, 0);
    let gnss: Vec<_> = est.iter().filter(|(_, e)| e.mode == Mode::Gnss).collect();
    assert!(gnss.len() >= 195 && gnss.len() <= 200, "{}", gnss.len());
    for (i, e) in &gnss {
        let (lat, lon, _) = errors(&frames[*i], e);
        // Within 4 sigma of the stated (at least 1 m) position covariance.
        assert!(
            lat.hypot(lon) < 4.0 * e.position_sigma(),
            "{lat} {lon} {e:?}"
        );
        assert!(e.position_sigma() >= 1.0);
    }
    // The heading is unknown at first, then learnt from the motion between fixes.
    let first = gnss[0].1;
    assert!(first.covariance[2][2] > 3.0, "{first:?}");
    let (i, last) = gnss[gnss.len() - 1];
    let (_, _, dh) = errors(&frames[*i], last);
    assert!(last.covariance[2][2].sqrt() < 0.3, "{last:?}");
    assert!(
        dh.abs() < 3.0 * last.covariance[2][2].sqrt() + 0.01,
        "{dh} {last:?}"
    );
    // Then the beacons start the filter.
    let init = est.iter().position(|(_, e)| e.mode == Mode::Init).unwrap();
    assert!(frames[est[init].0].t_ns >= 2_000_000_000);

    // GNSS 40 m off: the resection contradicts it, and the first start waits until the
    // beacons have contradicted the GNSS for a while (a wrong identification is the likelier
    // cause of a jump than the receiver), then the beacons win.
    let off = run_with_gnss(&frames, (40.0, 0.0));
    let init_off = off.iter().position(|(_, e)| e.mode == Mode::Init).unwrap();
    let delay = off[init_off].0 - est[init].0;
    assert_eq!(
        delay as u32,
        LocalizerConfig::default().reinit_after_frames - 1,
        "start delayed by {delay} frames"
    );
    let (i, e) = off[init_off + 50];
    let (lat, lon, _) = errors(&frames[i], &e);
    assert!(lat.hypot(lon) < 0.3, "{lat} {lon}");
}

/// The first start from the beacons keeps what GNSS knew: the resection and the GNSS start
/// are independent, so the start's position covariance is at most either's, and the GNSS
/// start's information adds to the resection's.
#[test]
fn the_first_start_keeps_the_gnss_position() {
    let frames = drive_beacons_from_2s();
    let with = run_with_gnss(&frames, (0.0, 0.0));
    let init = with.iter().position(|(_, e)| e.mode == Mode::Init).unwrap();
    let (i, started) = with[init];
    let gnss = with[init - 1].1;
    assert_eq!(gnss.mode, Mode::Gnss);
    // The same frames without GNSS start at the same frame, from the resection alone.
    let mut loc = Localizer::new(beacon_map(), camera(), LocalizerConfig::default()).unwrap();
    let alone = frames
        .iter()
        .find_map(|f| loc.update(f.t_ns, &f.observations))
        .unwrap();
    assert_eq!(alone.mode, Mode::Init);
    assert_eq!(alone.t_ns, started.t_ns);
    let xy = |e: &PoseEstimate| {
        let c = e.covariance;
        nalgebra::Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1])
    };
    let (p_with, p_alone, p_gnss) = (xy(&started), xy(&alone), xy(&gnss));
    // Information adds: (P_alone^-1 + R^-1)^-1, R the GNSS start's covariance (predicted one
    // frame on, so a little wider than the frame before's).
    let fused = (p_alone.try_inverse().unwrap() + p_gnss.try_inverse().unwrap())
        .try_inverse()
        .unwrap();
    for (a, b) in p_with.iter().zip(fused.iter()) {
        assert!(
            (a - b).abs() <= 0.05 * fused.norm(),
            "{p_with} against {fused}"
        );
    }
    assert!(started.position_sigma() < alone.position_sigma());
    assert!(started.position_sigma() < gnss.position_sigma());
    let (lat, lon, _) = errors(&frames[i], &started);
    assert!(
        lat.hypot(lon) < 4.0 * started.position_sigma(),
        "{lat} {lon}"
    );
}

/// The beacons take over from GNSS once their resection knows the position better: with a
/// GNSS of a few centimetres the first start waits for beacons near enough, and GNSS gives
/// the pose until then.
#[test]
fn beacons_take_over_from_gnss_once_they_know_more() {
    let frames = drive_beacons_from_2s();
    let metre = run_with_gnss(&frames, (0.0, 0.0));
    let precise = run_with_gnss_noise(&frames, (0.0, 0.0), 0.02, 0.05);
    let init = |est: &[(usize, PoseEstimate)]| {
        est.iter()
            .find(|(_, e)| e.mode == Mode::Init)
            .map(|(i, e)| (*i, *e))
    };
    // A metre-level GNSS: the beacons start the filter as soon as they come (2 s).
    let (i_metre, _) = init(&metre).unwrap();
    assert_eq!(i_metre, 200);
    // GNSS of 5 cm: the first resections know less (measured: the start came at frame 279,
    // 0.8 s later), and GNSS gives the pose, honestly, until then.
    let (i_precise, start) = init(&precise).unwrap();
    assert!(i_precise > i_metre + 20, "started at frame {i_precise}");
    let waited: Vec<_> = precise
        .iter()
        .filter(|(i, _)| (i_metre..i_precise).contains(i))
        .collect();
    assert_eq!(waited.len(), i_precise - i_metre);
    for (i, e) in waited {
        assert_eq!(e.mode, Mode::Gnss, "frame {i}");
        let (lat, lon, _) = errors(&frames[*i], e);
        assert!(
            lat.hypot(lon) < 4.0 * e.position_sigma(),
            "{lat} {lon} {e:?}"
        );
    }
    let (lat, lon, _) = errors(&frames[i_precise], &start);
    assert!(lat.hypot(lon) < 0.2, "{lat} {lon}");
}

#[test]
fn provisional_observations_count_only_where_the_map_expects_a_beacon() {
    let frames = drive(
        Corruption {
            pixel_sigma: 0.3,
            ..Default::default()
        },
        13,
    );
    let provisional = |o: &Observation| Observation {
        provisional: true,
        ..*o
    };
    // Before any fix: two provisional beacons do not start the filter, three that agree do.
    let f = frames.iter().find(|f| f.observations.len() >= 3).unwrap();
    let mut loc = Localizer::new(beacon_map(), camera(), LocalizerConfig::default()).unwrap();
    let two: Vec<Observation> = f.observations[..2].iter().map(provisional).collect();
    assert!(loc.update(f.t_ns, &two).is_none());
    let three: Vec<Observation> = f.observations[..3].iter().map(provisional).collect();
    assert_eq!(loc.update(f.t_ns + 1, &three).unwrap().mode, Mode::Init);

    // A tracking filter, then each frame's last observation made provisional, in four ways.
    let mut loc = Localizer::new(beacon_map(), camera(), LocalizerConfig::default()).unwrap();
    let map = beacon_map();
    let (mut right, mut wrong_id, mut beside, mut twice) = (vec![], vec![], vec![], vec![]);
    for (i, f) in frames.iter().enumerate() {
        loc.update_speed(f.t_ns, f.speed, 0.05);
        loc.update_yaw_rate(f.t_ns, f.yaw_rate, 0.005);
        let mut obs = f.observations.clone();
        let tracking = i > 300 && obs.len() >= 2;
        let case = i % 4;
        if tracking {
            let last = provisional(obs.last().unwrap());
            obs.pop();
            match case {
                0 => obs.push(last),
                1 => {
                    // Its bits point at another mapped beacon.
                    let k = map.beacons().iter().position(|b| b.id == last.id).unwrap();
                    let other = map.beacons()[(k + 1) % map.beacons().len()].id;
                    obs.push(Observation { id: other, ..last })
                }
                2 => obs.push(Observation {
                    // A source 15 px beside the predicted beacon.
                    pixel: [last.pixel[0] + 15.0, last.pixel[1]],
                    ..last
                }),
                _ => {
                    obs.push(last);
                    obs.push(Observation {
                        pixel: [last.pixel[0] + 2.0, last.pixel[1]],
                        ..last
                    });
                }
            }
        }
        let Some(e) = loc.update(f.t_ns, &obs) else {
            continue;
        };
        if !tracking || e.mode != Mode::Tracking {
            continue;
        }
        let n = f.observations.len() - 1;
        let out = loc.outcomes();
        match case {
            0 => right.push(out[n]),
            1 => wrong_id.push(out[n]),
            2 => beside.push(out[n]),
            _ => twice.extend([out[n], out[n + 1]]),
        }
    }
    let used = |v: &[Outcome]| v.iter().filter(|o| **o == Outcome::Used).count();
    assert!(right.len() > 100, "{}", right.len());
    assert!(
        used(&right) * 10 >= right.len() * 9,
        "{} of {}",
        used(&right),
        right.len()
    );
    assert_eq!(used(&wrong_id), 0, "{wrong_id:?}");
    assert_eq!(used(&beside), 0, "{beside:?}");
    assert_eq!(used(&twice), 0);
}

#[test]
fn wheel_speed_keeps_a_fix_through_an_outage_that_a_guess_would_lose() {
    let corruption = Corruption {
        pixel_sigma: 0.3,
        outage: Some((4.0, 6.5)),
        ..Default::default()
    };
    let frames = drive(corruption, 5);
    let at = |r: &Run, t: f64| estimate_at(&frames, r, t);
    // Without wheel speed, 1 s into the outage the estimate is a guess: no fix.
    let guess = run(&frames, LocalizerConfig::default(), false);
    assert_eq!(at(&guess, 5.5).1.mode, Mode::Lost);
    // With it, dead reckoning whose covariance covers the drift.
    let odo = run(&frames, LocalizerConfig::default(), true);
    assert_eq!(at(&odo, 4.5).1.mode, Mode::Tracking);
    for t in [5.5, 6.4] {
        let (i, e) = at(&odo, t);
        assert_eq!(e.mode, Mode::DeadReckoning, "{t}");
        assert!(e.has_fix());
        let (a, b, _) = errors(&frames[i], &e);
        assert!(
            a.hypot(b) < 3.0 * e.position_sigma(),
            "{t}: {} {e:?}",
            a.hypot(b)
        );
    }
    assert_eq!(at(&odo, 7.0).1.mode, Mode::Tracking);
}
