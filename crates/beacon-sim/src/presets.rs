//! The built-in scenarios: the paper's standstill and drive, the localization street and its
//! hard variant with the field nuisances.

use beacon_core::{Codebook, CodebookParams, PAPER_IDS};

use crate::road::Road;
use crate::scenario::{
    BeaconConfig, Lighting, MountConfig, RoadConfig, RoadSegment, Scenario, SceneConfig,
    SpeedProfile, TrajectoryConfig,
};

/// Loop phase of beacon `k` in a preset: spread over the loop so that no two beacons switch
/// together.
fn preset_phase_ms(k: usize) -> f64 {
    // 0.84 s loop; the golden-ratio step keeps phases distinct and not bit-aligned.
    (k as f64 * 0.618_033_988_75 * 840.0 + 13.0) % 840.0
}

/// Clock error of beacon `k` in a preset (typical crystal tolerance, +-30 ppm).
fn preset_ppm(k: usize) -> f64 {
    [12.0, -25.0, 7.0, -9.0, 21.0, -3.0][k % 6]
}

impl Scenario {
    /// One beacon `000100110010` at `distance_m` (camera to beacon) in front of a vehicle at
    /// rest, for `seconds`.
    pub fn standstill(distance_m: f64, seconds: f64, lighting: Lighting) -> Scenario {
        let mount = MountConfig::default();
        let (lateral, height) = (-1.5, 2.0);
        let dz = height - mount.height_m;
        let ahead = (distance_m * distance_m - lateral * lateral - dz * dz)
            .max(0.0)
            .sqrt();
        Scenario {
            name: format!("standstill {distance_m} m"),
            lighting,
            duration_s: seconds,
            beacons: vec![BeaconConfig {
                facing_yaw_deg: Some(180.0),
                phase_ms: preset_phase_ms(0),
                clock_ppm: preset_ppm(0),
                ..BeaconConfig::new(PAPER_IDS[0], [mount.forward_m + ahead, lateral, height])
            }],
            road: RoadConfig {
                segments: vec![RoadSegment::Straight {
                    length_m: distance_m.max(0.0) + 300.0,
                }],
            },
            scene: SceneConfig::for_lighting(lighting),
            ..Scenario::default()
        }
    }

    /// The paper's drive: beacons B1 `000100110010` at 150 m, B2 `010100100110` at 110 m,
    /// B3 `000101010100` at 70 m along a straight road, 3 m to the right at 3 m height; the
    /// vehicle accelerates from rest at 1.2 m/s^2 to 8.3 m/s and passes all three in 22.7 s.
    pub fn drive(lighting: Lighting) -> Scenario {
        let beacons = [150.0, 110.0, 70.0]
            .iter()
            .enumerate()
            .map(|(k, &x)| BeaconConfig {
                phase_ms: preset_phase_ms(k),
                clock_ppm: preset_ppm(k),
                ..BeaconConfig::new(PAPER_IDS[k], [x, -3.0, 3.0])
            })
            .collect();
        Scenario {
            name: "drive".into(),
            lighting,
            duration_s: 22.7,
            beacons,
            road: RoadConfig {
                segments: vec![RoadSegment::Straight { length_m: 600.0 }],
            },
            trajectory: TrajectoryConfig {
                start_s_m: 0.0,
                lane_offset_m: 0.0,
                speed: SpeedProfile::Accelerate {
                    start_mps: 0.0,
                    accel_mps2: 1.2,
                    max_mps: 8.3,
                },
            },
            scene: SceneConfig::for_lighting(lighting),
            ..Scenario::default()
        }
    }

    /// A 1 km street for localization: 350 m straight, a 300 m left curve of 200 m radius,
    /// 350 m straight; beacons every 40 m on alternating sides (5 m from the centreline, 3.5 m
    /// high) with distinct identifiers from the codebook (cyclic distance >= 2, runs <= 4; a
    /// distance of 3 leaves only 11 identifiers); the vehicle
    /// drives in the right lane, accelerating to 50 km/h, for 69 s (to about 895 m, the last
    /// beacons still ahead).
    pub fn street(lighting: Lighting) -> Scenario {
        let road = RoadConfig {
            segments: vec![
                RoadSegment::Straight { length_m: 350.0 },
                RoadSegment::Arc {
                    length_m: 300.0,
                    radius_m: 200.0,
                },
                RoadSegment::Straight { length_m: 350.0 },
            ],
        };
        let geometry = Road::new(&road);
        let params = CodebookParams {
            bits: 12,
            min_distance: 2,
            max_run: Some(4),
            weight: None,
        };
        let book = Codebook::generate(params).expect("12-bit codebook parameters are valid");
        let ids: Vec<String> = book.iter().map(|i| i.to_string()).collect();
        let beacons = (0..24)
            .map(|k| {
                let s = 40.0 * (k + 1) as f64;
                let side = if k % 2 == 0 { -1.0 } else { 1.0 };
                let p = geometry.point(s, side * 5.0);
                BeaconConfig {
                    phase_ms: preset_phase_ms(k),
                    clock_ppm: preset_ppm(k),
                    ..BeaconConfig::new(&ids[k % ids.len()], [p[0], p[1], 3.5])
                }
            })
            .collect();
        let mut scene = SceneConfig::for_lighting(lighting);
        if let Some(l) = scene.street_lamps.as_mut() {
            l.alternate = true;
        }
        scene.glints.static_count *= 4;
        scene.glints.moving_count *= 3;
        scene.headlights.count *= 3;
        Scenario {
            name: "street".into(),
            lighting,
            // Ends at about 895 m, with the last two beacons still ahead: at least two beacons
            // stand above 8 DN in view in every frame.
            duration_s: 69.0,
            beacons,
            road,
            trajectory: TrajectoryConfig {
                start_s_m: 0.0,
                lane_offset_m: -1.75,
                speed: SpeedProfile::Accelerate {
                    start_mps: 0.0,
                    accel_mps2: 1.5,
                    max_mps: 13.9,
                },
            },
            scene,
            ..Scenario::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_round_trip_through_toml() {
        for sc in [
            Scenario::standstill(100.0, 5.0, Lighting::Day),
            Scenario::drive(Lighting::Night),
            Scenario::street(Lighting::Day),
        ] {
            let text = sc.to_toml_string();
            let back = Scenario::from_toml_str(&text).unwrap();
            assert_eq!(back, sc, "{text}");
        }
    }

    #[test]
    fn drive_places_the_paper_beacons() {
        let sc = Scenario::drive(Lighting::Day);
        let xs: Vec<f64> = sc.beacons.iter().map(|b| b.position[0]).collect();
        assert_eq!(xs, vec![150.0, 110.0, 70.0]);
        let ids: Vec<&str> = sc.beacons.iter().map(|b| b.id.as_str()).collect();
        assert_eq!(ids, PAPER_IDS.to_vec());
        let phases: Vec<f64> = sc.beacons.iter().map(|b| b.phase_ms).collect();
        assert!(phases[0] != phases[1] && phases[1] != phases[2] && phases[0] != phases[2]);
    }

    #[test]
    fn street_ids_are_distinct_and_far_apart() {
        let sc = Scenario::street(Lighting::Night);
        let ids: Vec<beacon_core::Id> = sc
            .beacons
            .iter()
            .map(|b| beacon_core::Id::parse(&b.id).unwrap())
            .collect();
        assert_eq!(ids.len(), 24);
        for (i, a) in ids.iter().enumerate() {
            for b in &ids[i + 1..] {
                assert!(a.cyclic_distance(b) >= 2, "{a} {b}");
            }
        }
    }
}
