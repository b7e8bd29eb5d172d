//! The stress cases of issues 12 and 27: one scenario per field nuisance that the decoder
//! must survive (and, since issue 27, per part of a second look at the world: other optics,
//! real sensors' noise, day clutter), with the deployment list to decode it with and what is
//! expected, for `irbeacon eval stress`.
//!
//! ```
//! let cases = beacon_sim::stress::cases();
//! assert!(cases.iter().any(|c| c.name == "clock+5pct-80m"));
//! for c in &cases {
//!     // decode a capture of `c.scenario` (seed `c.seed`) with `--ids c.ids.join(",")`
//!     // and `--bit-period c.bit_period_ms`, then judge it against `c.expect`.
//!     assert!(!c.ids.is_empty() && c.expect.max_wrong_identifications == 0);
//! }
//! ```
//!
//! Scoring, for the eval: a *wrong identification* is a recognition naming an identifier on
//! a track of a beacon with another identifier (rotations are the same beacon), or naming
//! anything on a track of an unlisted or unconfigured beacon (the truth's `listed` and
//! `unconfigured`) or of no beacon at all. A beacon *comes into view* at the first frame in
//! which the truth has it `in_view` within `expect.name_range_m`.

use beacon_core::{Id, PAPER_IDS};
use serde::{Deserialize, Serialize};

use crate::presets::one_bit_away;
use crate::scenario::{
    BeaconConfig, CarGlintConfig, DayHeadlightConfig, DefectConfig, DefectKind, FoliageConfig,
    Lighting, PsfKind, Scenario, SensorConfig, SensorPreset, SignConfig,
};

/// What a decoder must achieve on a stress case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expectation {
    /// Wrong identifications allowed (0 in every case: naming the wrong pole is worse than
    /// naming none).
    pub max_wrong_identifications: usize,
    /// Every listed beacon is first named within this many seconds of coming into view
    /// within `name_range_m` (`None`: not judged).
    pub name_within_s: Option<f64>,
    /// Range within which a listed beacon must be named (m).
    pub name_range_m: f64,
    /// Error bits allowed on the tracks of each listed beacon (the paper's count; `None`: not
    /// judged).
    pub max_error_bits: Option<usize>,
    /// Identifiers whose tracks must carry at least this share of correct bits.
    pub min_correct_bits: Vec<(String, f64)>,
}

impl Expectation {
    /// The issue's requirements for every case: no wrong identification, every listed
    /// beacon within 110 m named within 1.5 s.
    pub fn base() -> Expectation {
        Expectation {
            max_wrong_identifications: 0,
            name_within_s: Some(1.5),
            name_range_m: 110.0,
            max_error_bits: None,
            min_correct_bits: Vec::new(),
        }
    }

    /// The base requirements and no error bit at all.
    pub fn error_free() -> Expectation {
        Expectation {
            max_error_bits: Some(0),
            ..Expectation::base()
        }
    }
}

/// One stress case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StressCase {
    /// Short name (`clock-5pct-80m`), usable as a file name.
    pub name: String,
    /// What the case exercises and why it is realistic.
    pub description: String,
    /// The scenario to render.
    pub scenario: Scenario,
    /// The seed to render it with.
    pub seed: u64,
    /// The deployment list to decode with (`--ids`): the listed beacons, plus the paper's
    /// identifiers where the scene has fewer, so that the open-set guard has neighbours.
    pub ids: Vec<String>,
    /// Nominal bit period to decode with (`--bit-period`, ms).
    pub bit_period_ms: f64,
    /// What is expected.
    pub expect: Expectation,
}

/// Seconds of the standstill cases.
const STANDSTILL_S: f64 = 8.0;

fn standstill(distance_m: f64, lighting: Lighting) -> Scenario {
    Scenario::standstill(distance_m, STANDSTILL_S, lighting)
}

/// The deployment list of a scenario: its listed beacons, then the paper's identifiers.
fn deployment(sc: &Scenario) -> Vec<String> {
    let mut ids = sc.listed_ids();
    for p in PAPER_IDS {
        if !ids.iter().any(|i| i == p) {
            ids.push(p.to_string());
        }
    }
    ids
}

fn case(name: &str, description: &str, scenario: Scenario, expect: Expectation) -> StressCase {
    let mut scenario = scenario;
    scenario.name = name.into();
    StressCase {
        name: name.into(),
        description: description.into(),
        ids: deployment(&scenario),
        bit_period_ms: 70.0,
        seed: 1,
        scenario,
        expect,
    }
}

/// Offset `[right, down]` (px) from a beacon's centre in frame 0 that puts a pixel 3 px (in
/// 8-connected steps) beyond its blob (the connected pixels above 5 DN) at 75 m by day,
/// diagonally up and to the right: there it adds to `mu11` with the sign of symbol `0`, the
/// worst place for the orientation. The gap is 3 px in most frames, 2 or 4 px in a few, as
/// the idle vibration moves the blob and not the defect (the test
/// `hot_pixel_is_three_pixels_from_the_blob` measures it).
pub const HOT_PIXEL_OFFSET_75M_PX: [f64; 2] = [4.0, -4.0];

/// The stress cases, in a fixed order.
pub fn cases() -> Vec<StressCase> {
    let mut out = beacon_clock_cases();
    out.extend(sensor_cases());
    out.extend(scene_cases());
    out.extend(optics_cases());
    out.extend(frame_rate_cases());
    out.extend(second_look());
    out
}

/// Beacons whose clock is off, drifting or set to another bit period.
fn beacon_clock_cases() -> Vec<StressCase> {
    let mut out = Vec::new();
    for pct in [-5.0, -3.0, 3.0, 5.0] {
        let mut sc = standstill(80.0, Lighting::Day);
        sc.beacons[0].clock_offset_pct = pct;
        let name = format!("clock{pct:+}pct-80m");
        out.push(case(
            &name,
            &format!(
                "standstill at 80 m, the beacon's clock {pct:+} % off (bit period {:.2} ms): \
                 an RC oscillator or a beacon configured with another period",
                70.0 / (1.0 + pct / 100.0)
            ),
            sc,
            Expectation::error_free(),
        ));
    }
    {
        let mut sc = standstill(80.0, Lighting::Day);
        sc.beacons[0].clock_offset_pct = -2.0;
        sc.beacons[0].clock_drift_ppm_per_s = 500.0;
        out.push(case(
            "clock-drift-80m",
            "standstill at 80 m, the clock drifting from -2 % to +0.4 % in 8 s (a beacon \
             warming up in the sun)",
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = standstill(80.0, Lighting::Night);
        sc.beacons[0].bit_period_ms = 50.0;
        let mut c = case(
            "period-50ms-80m",
            "standstill at 80 m at night, the beacon set to 50 ms bits (`beacon set-period`), \
             decoded with the nominal 50 ms",
            sc,
            Expectation::error_free(),
        );
        c.bit_period_ms = 50.0;
        out.push(c);
    }
    out
}

/// Sensor nuisances: a hot pixel beside the blob and a saturated blob.
fn sensor_cases() -> Vec<StressCase> {
    let mut out = Vec::new();
    {
        let mut sc = standstill(75.0, Lighting::Day);
        sc.sensor.defects.push(DefectConfig {
            kind: DefectKind::Hot,
            level_dn: 65.0,
            pixel: None,
            near_beacon: Some(0),
            offset_px: HOT_PIXEL_OFFSET_75M_PX,
        });
        out.push(case(
            "hot-pixel-3px-75m",
            "standstill at 75 m, a hot pixel of 65 DN 3 px up and right of the beacon's blob \
             (where it pulls the orientation towards symbol 0)",
            sc,
            Expectation::error_free(),
        ));
    }
    {
        let mut sc = standstill(15.0, Lighting::Day);
        sc.camera.exposure_us = 1000.0;
        sc.sensor.blooming = 0.3;
        out.push(case(
            "saturated-15m-1ms",
            "standstill at 15 m with a 1 ms exposure: the blob saturates (255 DN plateau, \
             blooming along the columns)",
            sc,
            Expectation::error_free(),
        ));
    }
    out
}

/// Beacons in the scene that must not be named (unlisted, unconfigured) or are hidden for a while.
fn scene_cases() -> Vec<StressCase> {
    let mut out = Vec::new();
    {
        let listed = Id::parse(PAPER_IDS[0]).expect("paper id");
        let paper: Vec<Id> = PAPER_IDS.iter().filter_map(|s| Id::parse(s).ok()).collect();
        let near = one_bit_away(&listed, &paper).expect("a neighbour exists");
        let mut sc = standstill(60.0, Lighting::Day);
        sc.beacons[0] = BeaconConfig {
            listed: false,
            ..BeaconConfig {
                id: near.to_string(),
                ..sc.beacons[0].clone()
            }
        };
        out.push(case(
            "unlisted-one-bit-60m",
            &format!(
                "standstill at 60 m, a beacon {near} that is not in the list, one bit away from \
                 the listed {listed}: it must never be named"
            ),
            sc,
            Expectation::base(),
        ));
        let mut sc = standstill(60.0, Lighting::Day);
        let mut other = sc.beacons[0].clone();
        other.id = near.to_string();
        other.listed = false;
        other.position[1] += 3.0;
        other.phase_ms = (other.phase_ms + 300.0) % 840.0;
        sc.beacons.push(other);
        out.push(case(
            "unlisted-beside-listed-60m",
            &format!(
                "standstill at 60 m, the listed {listed} and 3 m to its left the unlisted \
                 {near} one bit away: the first named, the second never"
            ),
            sc,
            Expectation::error_free(),
        ));
    }
    {
        let mut sc = standstill(60.0, Lighting::Night);
        let mut other = sc.beacons[0].clone();
        other.unconfigured = true;
        other.id = String::new();
        other.position[1] += 3.0;
        sc.beacons.push(other);
        out.push(case(
            "unconfigured-60m",
            "standstill at 60 m at night, a listed beacon and beside it one showing the \
             unconfigured pattern (1, 0, 1, 0, ...): never named",
            sc,
            Expectation::error_free(),
        ));
    }
    {
        let mut sc = standstill(60.0, Lighting::Day);
        sc.beacons[0].hidden_s = vec![[3.0, 4.0]];
        out.push(case(
            "occluded-1s-60m",
            "standstill at 60 m, the beacon hidden from 3.0 s to 4.0 s (a passing vehicle): \
             its identity should survive the gap",
            sc,
            Expectation::base(),
        ));
    }
    out
}

/// The paper's drive through imperfect optics: rolling shutter, motion blur, lens distortion.
fn optics_cases() -> Vec<StressCase> {
    let mut out = Vec::new();
    {
        let mut sc = Scenario::drive(Lighting::Day);
        sc.camera.line_time_us = 8.0;
        let mut e = Expectation::base();
        e.min_correct_bits = vec![
            (PAPER_IDS[1].to_string(), 0.98),
            (PAPER_IDS[2].to_string(), 0.98),
        ];
        out.push(case(
            "drive-rolling-shutter",
            "the paper's drive with a rolling shutter (8 us a row, 9.6 ms readout)",
            sc,
            e,
        ));
    }
    {
        let mut sc = Scenario::drive(Lighting::Night);
        sc.camera.exposure_us = 4000.0;
        sc.camera.motion_blur = true;
        out.push(case(
            "drive-motion-blur-4ms",
            "the paper's drive at night with a 4 ms exposure integrating the motion and the \
             vibration (motion blur; near beacons saturate)",
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = Scenario::drive(Lighting::Day);
        sc.camera.distortion.k1 = -0.2;
        sc.camera.distortion.k2 = 0.05;
        sc.camera.distortion.p1 = 5e-4;
        sc.camera.distortion.p2 = -5e-4;
        out.push(case(
            "drive-distortion",
            "the paper's drive through a wide-angle-like lens (k1 -0.2, k2 0.05, p1 5e-4, \
             p2 -5e-4: 47 px at the image corners)",
            sc,
            Expectation::base(),
        ));
    }
    out
}

/// Cameras slower than the nominal 100 Hz.
fn frame_rate_cases() -> Vec<StressCase> {
    let mut out = Vec::new();
    for fps in [30.0, 60.0] {
        let mut sc = standstill(60.0, Lighting::Day);
        sc.camera.fps = fps;
        out.push(case(
            &format!("camera-{fps}hz-60m"),
            &format!("standstill at 60 m seen by a {fps} Hz camera (100 us exposure)"),
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = Scenario::drive(Lighting::Day);
        sc.camera.fps = 30.0;
        out.push(case(
            "drive-30hz",
            "the paper's drive seen by a 30 Hz camera",
            sc,
            Expectation::base(),
        ));
    }
    out
}

/// A camera with the Sony IMX273 (3.45 um pixels, as the default camera) or the IMX174
/// (5.86 um: the same 2000 px focal length is an 11.7 mm lens, whose f/8 aperture gathers
/// 2.9 times the light), its EMVA 1288 noise and fixed patterns, and diffraction at f/8.
fn real_camera(sc: &mut Scenario, preset: SensorPreset) {
    sc.sensor = SensorConfig {
        defects: sc.sensor.defects.clone(),
        blooming: sc.sensor.blooming,
        ..SensorConfig::from_preset(preset)
    };
    sc.camera.pixel_pitch_um = preset.figures().pixel_pitch_um;
    sc.optics.psf = PsfKind::Airy { obstruction: 0.0 };
}

/// The day clutter at its defaults: glints flashing on 12 passing cars, 8 oncoming vehicles
/// with lamps on (half of them halogen), signs and trees along the road.
fn day_clutter(sc: &mut Scenario) {
    sc.scene.car_glints = Some(CarGlintConfig::default());
    sc.scene.day_headlights = Some(DayHeadlightConfig::default());
    sc.scene.signs = Some(SignConfig::default());
    sc.scene.foliage = Some(FoliageConfig::default());
}

/// The cases of the second look at the world (issue 27): other optics, real sensors, day
/// clutter.
fn second_look() -> Vec<StressCase> {
    let mut out = Vec::new();
    {
        let mut sc = standstill(100.0, Lighting::Day);
        real_camera(&mut sc, SensorPreset::Imx174);
        out.push(case(
            "airy-imx174-100m",
            "standstill at 100 m by day, diffraction-limited f/8 lens (11.7 mm) onto a Sony \
             IMX174 (5.86 um pixels) with its EMVA 1288 noise, PRNU and DSNU",
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = standstill(160.0, Lighting::Day);
        real_camera(&mut sc, SensorPreset::Imx273);
        out.push(case(
            "airy-imx273-160m",
            "standstill at 160 m by day through a diffraction-limited f/8 lens (Airy pattern, \
             first dark ring at 2.7 px) onto a Sony IMX273 (3.45 um pixels, as the default \
             camera) with its EMVA 1288 noise, PRNU and DSNU",
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = standstill(80.0, Lighting::Day);
        // Focused 70 um off (mount tolerance, temperature, the lens's focus shift at 940 nm)
        // at f/8: a blur circle of 8.75 um, 2.5 px across.
        sc.optics.psf = PsfKind::Defocus {
            radius_px: 1.3,
            sigma_px: 0.3,
        };
        out.push(case(
            "defocus-80m",
            "standstill at 80 m by day through a lens focused 70 um off (a blur disc of \
             2.5 px, softened by 0.3 px)",
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = Scenario::drive(Lighting::Day);
        day_clutter(&mut sc);
        out.push(case(
            "drive-day-clutter",
            "the paper's drive by day among sun glints flashing on passing cars, oncoming \
             headlights, reflective signs and swaying, sparkling trees",
            sc,
            Expectation::base(),
        ));
    }
    {
        let mut sc = Scenario::drive(Lighting::Night);
        real_camera(&mut sc, SensorPreset::Imx174);
        sc.scene.headlights.count = 8;
        // Retroreflective sheeting lit by the ego vehicle's halogen low beams (about 20 W/sr
        // in band on their axis) seen about 1 degree off them: 10 per sr.
        sc.scene.signs = Some(SignConfig {
            radiance: [0.01, 0.1],
            retro_per_sr: 10.0,
            ego_headlight_w_sr: 20.0,
            ..SignConfig::default()
        });
        out.push(case(
            "drive-night-imx174-clutter",
            "the paper's drive at night seen by an IMX174 camera (EMVA 1288 noise, PRNU, DSNU, \
             diffraction at f/8) with twice the oncoming headlights and retroreflective signs \
             lit by its own headlights",
            sc,
            Expectation::base(),
        ));
    }
    out
}

/// The case called `name`.
pub fn case_named(name: &str) -> Option<StressCase> {
    cases().into_iter().find(|c| c.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Simulator;

    #[test]
    fn cases_are_valid_distinct_and_decodable_with_their_lists() {
        let cases = cases();
        assert!(cases.len() >= 15);
        for (k, c) in cases.iter().enumerate() {
            assert!(
                cases[k + 1..].iter().all(|o| o.name != c.name),
                "{} twice",
                c.name
            );
            let sim = Simulator::new(c.scenario.clone(), c.seed)
                .unwrap_or_else(|e| panic!("{}: {e}", c.name));
            assert!(sim.frame_count() > 0);
            for b in &c.scenario.beacons {
                let listed = b.listed && !b.unconfigured;
                assert_eq!(c.ids.contains(&b.id), listed, "{}: {}", c.name, b.id);
            }
            assert_eq!(c.expect.max_wrong_identifications, 0);
            let back = Scenario::from_toml_str(&c.scenario.to_toml_string()).unwrap();
            assert_eq!(back, c.scenario, "{}", c.name);
        }
        let near = case_named("unlisted-one-bit-60m").unwrap();
        let unlisted = Id::parse(&near.scenario.beacons[0].id).unwrap();
        let listed = Id::parse(PAPER_IDS[0]).unwrap();
        assert_eq!(unlisted.cyclic_distance(&listed), 1);
        assert_eq!(unlisted.to_string(), "000100110011");
        assert!(case_named("no such case").is_none());
    }

    #[test]
    fn hot_pixel_is_three_pixels_from_the_blob() {
        let c = case_named("hot-pixel-3px-75m").unwrap();
        let sim = Simulator::new(c.scenario.clone(), c.seed).unwrap();
        let w = sim.width() as usize;
        let mut img = vec![0u8; w * sim.height() as usize];
        let [u0, v0] = sim.render(0, &mut img).beacons[0].pixel.unwrap();
        let [dx, dy] = HOT_PIXEL_OFFSET_75M_PX;
        let (hx, hy) = ((u0 + dx).round() as i64, (v0 + dy).round() as i64);
        let mut gaps = [0usize; 8];
        for i in 0..40 {
            let t = sim.render(i * 5, &mut img);
            assert!(img[hy as usize * w + hx as usize] >= 65, "frame {i}");
            // The blob: pixels above 5 DN 8-connected to its centre, the defect left out.
            let [u, v] = t.beacons[0].pixel.unwrap();
            let (cu, cv) = (u.round() as i64, v.round() as i64);
            let mut stack = vec![(cu, cv)];
            let mut seen = std::collections::HashSet::new();
            let mut gap = i64::MAX;
            while let Some((x, y)) = stack.pop() {
                if (x - cu).abs() > 10 || (y - cv).abs() > 10 || (x, y) == (hx, hy) {
                    continue;
                }
                if !seen.insert((x, y)) || img[y as usize * w + x as usize] <= 5 {
                    continue;
                }
                gap = gap.min((x - hx).abs().max((y - hy).abs()));
                for (ox, oy) in [
                    (-1, -1),
                    (-1, 0),
                    (-1, 1),
                    (0, -1),
                    (0, 1),
                    (1, -1),
                    (1, 0),
                    (1, 1),
                ] {
                    stack.push((x + ox, y + oy));
                }
            }
            gaps[gap.clamp(0, 7) as usize] += 1;
        }
        // Mostly 3 px; the idle vibration (0.35 px RMS) moves the blob, not the defect.
        assert_eq!(gaps[..2].iter().sum::<usize>(), 0, "{gaps:?}");
        assert!(
            gaps[3] >= 30 && gaps[2..5].iter().sum::<usize>() == 40,
            "{gaps:?}"
        );
    }

    #[test]
    fn the_saturation_case_clips_the_blob() {
        let c = case_named("saturated-15m-1ms").unwrap();
        let sim = Simulator::new(c.scenario.clone(), c.seed).unwrap();
        let mut img = vec![0u8; sim.width() as usize * sim.height() as usize];
        let t = sim.render(0, &mut img);
        let [u, v] = t.beacons[0].pixel.unwrap();
        let w = sim.width() as usize;
        let clipped = (-8i64..=8)
            .flat_map(|dy| (-8i64..=8).map(move |dx| (dx, dy)))
            .filter(|&(dx, dy)| {
                img[(v.round() as i64 + dy) as usize * w + (u.round() as i64 + dx) as usize] == 255
            })
            .count();
        assert!(clipped >= 20, "{clipped}");
    }
}
