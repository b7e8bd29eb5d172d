//! The built-in scenarios: the paper's standstill and drive, the localization street and its
//! hard variant with the field nuisances.

use beacon_core::{Codebook, CodebookParams, Id, PAPER_IDS};

use crate::road::{Motion, Road};
use crate::scenario::{
    BeaconConfig, DistortionConfig, Lighting, MountConfig, OccluderConfig, RoadConfig, RoadSegment,
    Scenario, SceneConfig, SpeedProfile, TrajectoryConfig,
};

/// A valid identifier one bit away from `id` that is no rotation of any of `listed` (the
/// unlisted neighbour of issue 12: decoded without an error it differs from `id` in one bit),
/// the last shown bit flipped first (`000100110010` gives `000100110011`).
pub fn one_bit_away(id: &Id, listed: &[Id]) -> Option<Id> {
    (0..id.len()).find_map(|bit| {
        let word = id.word() ^ (1 << bit);
        Id::new(word, id.len())
            .ok()
            .filter(|c| listed.iter().all(|l| !l.same_beacon(c)))
    })
}

/// A valid 12-bit identifier with runs of at most 4 equal bits (as the codebooks generate)
/// at cyclic distance at least 3 from every one of `listed` (a beacon of another
/// deployment), the smallest such word.
pub fn unlisted_far_from(listed: &[Id]) -> Option<Id> {
    (1u16..1 << 12).find_map(|w| {
        Id::new(w, 12)
            .ok()
            .filter(|c| c.max_run() <= 4 && listed.iter().all(|l| l.cyclic_distance(c) >= 3))
    })
}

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

    /// The street of [`Scenario::street`] (same road, listed beacons and drive) with the field
    /// nuisances of a real deployment:
    ///
    /// - camera: rolling shutter (8 us a row, the 1200 rows read out in 9.6 ms), motion blur,
    ///   mild barrel distortion with decentring (`k1 = -0.08`, `k2 = 0.02`,
    ///   `p1 = 2e-4`, `p2 = -1.5e-4`: 19 px at the image corners);
    /// - sensor: five times the hot pixels (1e-4, mean 12 DN), about six stuck pixels,
    ///   blooming (30 % of the charge above the full well spills along the column);
    /// - beacons: clocks off by -3 % to +3 % (cheap oscillators), every fifth one drifting by
    ///   +-50 ppm/s; three beacons that are not in the deployment list (one a single bit away
    ///   from a listed identifier, one of another road, one unconfigured);
    /// - occluders: a truck ahead in the lane from 3 s to 12 s, five oncoming trucks, five
    ///   vans parked at the kerb.
    pub fn street_hard(lighting: Lighting) -> Scenario {
        let mut sc = Scenario::street(lighting);
        sc.name = "street-hard".into();
        sc.camera.line_time_us = 8.0;
        sc.camera.motion_blur = true;
        sc.camera.distortion = DistortionConfig {
            k1: -0.08,
            k2: 0.02,
            p1: 2e-4,
            p2: -1.5e-4,
            k3: 0.0,
        };
        sc.sensor.hot_pixel_fraction = 1e-4;
        sc.sensor.hot_pixel_mean_dn = 12.0;
        sc.sensor.stuck_pixel_fraction = 3e-6;
        sc.sensor.blooming = 0.3;
        const CLOCK_PCT: [f64; 12] = [
            -3.0, 2.0, -1.0, 3.0, 0.5, -2.0, 1.0, -2.5, 2.5, -0.5, 1.5, -1.5,
        ];
        for (k, b) in sc.beacons.iter_mut().enumerate() {
            b.clock_offset_pct = CLOCK_PCT[k % CLOCK_PCT.len()];
            if k % 5 == 2 {
                b.clock_drift_ppm_per_s = if k % 2 == 0 { 50.0 } else { -50.0 };
            }
        }
        let listed: Vec<Id> = sc
            .beacons
            .iter()
            .filter_map(|b| Id::parse(&b.id).ok())
            .collect();
        let geometry = Road::new(&sc.road);
        let place = |s: f64, lateral: f64, height: f64| {
            let p = geometry.point(s, lateral);
            [p[0], p[1], height]
        };
        let near = one_bit_away(&listed[6], &listed).expect("a 12-bit id has a valid neighbour");
        let other = unlisted_far_from(&listed).expect("the 12-bit space has unlisted ids");
        let n = sc.beacons.len();
        sc.beacons.push(BeaconConfig {
            listed: false,
            phase_ms: preset_phase_ms(n),
            clock_offset_pct: 1.2,
            ..BeaconConfig::new(&near.to_string(), place(260.0, 6.5, 4.0))
        });
        sc.beacons.push(BeaconConfig {
            listed: false,
            phase_ms: preset_phase_ms(n + 1),
            clock_offset_pct: -0.8,
            ..BeaconConfig::new(&other.to_string(), place(540.0, -6.5, 3.0))
        });
        sc.beacons.push(BeaconConfig {
            unconfigured: true,
            listed: false,
            phase_ms: preset_phase_ms(n + 2),
            ..BeaconConfig::new("", place(780.0, 6.0, 3.0))
        });
        let ego = Motion::new(&sc.trajectory.speed);
        let truck = |start_s_m: f64, lane_offset_m: f64, speed: SpeedProfile| OccluderConfig {
            start_s_m,
            lane_offset_m,
            speed,
            ..OccluderConfig::default()
        };
        // A truck leaving with the ego vehicle, 28 m ahead, slower at the top; it turns off
        // at 12 s.
        sc.occluders.push(OccluderConfig {
            active_s: Some([3.0, 12.0]),
            ..truck(
                28.0,
                sc.trajectory.lane_offset_m,
                SpeedProfile::Accelerate {
                    start_mps: 0.0,
                    accel_mps2: 1.5,
                    max_mps: 12.5,
                },
            )
        });
        // Oncoming trucks in the other lane, meeting the ego vehicle at these times.
        for t_meet in [8.0, 20.0, 33.0, 47.0, 60.0] {
            let s_meet = ego.at(t_meet).1;
            sc.occluders.push(truck(
                s_meet + 12.0 * t_meet,
                1.75,
                SpeedProfile::Constant { speed_mps: -12.0 },
            ));
        }
        // Vans parked at the right kerb, between beacons.
        for s in [100.0, 300.0, 420.0, 610.0, 850.0] {
            sc.occluders.push(OccluderConfig {
                length_m: 5.5,
                width_m: 2.0,
                height_m: 2.4,
                ..truck(s, -4.3, SpeedProfile::Constant { speed_mps: 0.0 })
            });
        }
        sc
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
            Scenario::street_hard(Lighting::Night),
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
