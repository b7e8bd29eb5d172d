//! Scenarios: everything a simulation run depends on except the seed, as TOML-able data.
//!
//! Units are SI unless a field name says otherwise (`_deg`, `_px`, `_us`, `_ms`, `_dn`, `_e`).
//! World frame: `x` forward along the road at the start, `y` left, `z` up, origin on the
//! ground at the start of the road. Angles follow the right-hand rule about the world axes
//! (yaw about `z`, counter-clockwise seen from above; pitch about `y`, positive nose *down*;
//! roll about `x`), as in ROS REP 103.

use beacon_core::{Codebook, CodebookParams, PAPER_IDS};
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::road::Road;

/// Day or night: picks the background and distractor presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Lighting {
    /// Sunlit: brighter background, sun, specular glints.
    #[default]
    Day,
    /// Dark: street lamps and oncoming headlights.
    Night,
}

/// A complete simulation scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Free-form name, written into nothing but logs.
    pub name: String,
    /// Day or night (informative; the scene section holds the actual levels).
    pub lighting: Lighting,
    /// Length of the run in seconds (frames are `floor(duration * fps)`).
    pub duration_s: f64,
    /// Camera geometry, radiometry and mounting.
    pub camera: CameraConfig,
    /// Image sensor noise model.
    pub sensor: SensorConfig,
    /// Lens and sensor point-spread function.
    pub optics: OpticsConfig,
    /// LED geometry and emission, shared by all beacons.
    pub led: LedConfig,
    /// The beacons.
    pub beacons: Vec<BeaconConfig>,
    /// Road centreline.
    pub road: RoadConfig,
    /// Vehicle motion along the road.
    pub trajectory: TrajectoryConfig,
    /// Camera vibration.
    pub vibration: VibrationConfig,
    /// Background and distractors.
    pub scene: SceneConfig,
}

/// Camera intrinsics, exposure, radiometry and mounting on the vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length in pixels.
    pub focal_px: f64,
    /// Principal point `[x, y]` in pixels (pixel centres at integers); default: image centre.
    pub principal_point: Option<[f64; 2]>,
    /// Frame rate in frames per second.
    pub fps: f64,
    /// Exposure time in microseconds (starts at the frame timestamp).
    pub exposure_us: f64,
    /// Pixel pitch in micrometres (sets the physical focal length with `focal_px`).
    pub pixel_pitch_um: f64,
    /// Lens f-number (sets the aperture area).
    pub f_number: f64,
    /// In-band transmission of lens and 950 nm band-pass filter.
    pub transmission: f64,
    /// Sensor quantum efficiency at the LED wavelength.
    pub quantum_efficiency: f64,
    /// LED wavelength in nanometres (photon energy).
    pub wavelength_nm: f64,
    /// Exponent of the natural vignetting `cos^n` of the field angle (4 for a thin lens).
    pub vignetting_exponent: f64,
    /// Camera pose on the vehicle.
    pub mount: MountConfig,
}

/// Camera position and attitude relative to the vehicle reference point (on the ground).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountConfig {
    /// Forward offset in metres.
    pub forward_m: f64,
    /// Left offset in metres.
    pub left_m: f64,
    /// Height above the ground in metres.
    pub height_m: f64,
    /// Yaw relative to the vehicle in degrees (positive left).
    pub yaw_deg: f64,
    /// Pitch relative to the vehicle in degrees (positive down).
    pub pitch_deg: f64,
    /// Roll relative to the vehicle in degrees.
    pub roll_deg: f64,
}

/// Sensor noise and conversion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Conversion gain in DN per electron.
    pub gain_dn_per_e: f64,
    /// Read noise in electrons RMS.
    pub read_noise_e: f64,
    /// Black level (offset) in DN.
    pub black_level_dn: f64,
    /// Dark current in electrons per second.
    pub dark_current_e_per_s: f64,
    /// Full-well capacity in electrons.
    pub full_well_e: f64,
    /// Share of pixels that are hot (fixed extra offset).
    pub hot_pixel_fraction: f64,
    /// Mean extra offset of a hot pixel in DN (exponentially distributed).
    pub hot_pixel_mean_dn: f64,
}

/// Point-spread function: a Gaussian core, a Gaussian halo (NIR carrier diffusion in the
/// silicon, lens scatter) and a wide Moffat glare wing (veiling glare of bright sources).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OpticsConfig {
    /// Standard deviation of the core in pixels.
    pub core_sigma_px: f64,
    /// Share of the energy in the halo.
    pub halo_weight: f64,
    /// Standard deviation of the halo in pixels.
    pub halo_sigma_px: f64,
    /// Share of the energy in the glare wing.
    pub glare_weight: f64,
    /// Width parameter `alpha` of the Moffat (`beta = 1.5`) glare wing in pixels.
    pub glare_alpha_px: f64,
    /// Atmospheric extinction in 1/km (0: clear air).
    pub extinction_per_km: f64,
}

/// LED geometry and emission of a beacon (the same for all beacons).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LedConfig {
    /// Pitch of the 4 x 4 LED groups in metres.
    pub pitch_m: f64,
    /// RMS radius of one group of 3 LEDs in metres (spreads a group's image at close range).
    pub group_radius_m: f64,
    /// On-axis radiant intensity of one group in W/sr (in the filter band).
    pub group_intensity_w_sr: f64,
    /// Half-intensity half-angle of the LED emission in degrees.
    pub half_angle_deg: f64,
}

/// One beacon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeaconConfig {
    /// Identifier, a string of `0`/`1` (12 bits by default).
    pub id: String,
    /// Centre of the LED square in world coordinates (m).
    pub position: [f64; 3],
    /// Direction the beacon faces (yaw of its normal, degrees). Default: towards the road
    /// centreline 50 m before the beacon.
    #[serde(default)]
    pub facing_yaw_deg: Option<f64>,
    /// Loop phase: at `t = 0` the beacon is this far into its loop (ms).
    #[serde(default)]
    pub phase_ms: f64,
    /// Clock error of the beacon in parts per million (positive: runs fast).
    #[serde(default)]
    pub clock_ppm: f64,
    /// Brightness relative to `led.group_intensity_w_sr`.
    #[serde(default = "one")]
    pub brightness: f64,
    /// Bit period in ms (70 by default).
    #[serde(default = "default_bit_ms")]
    pub bit_period_ms: f64,
}

fn one() -> f64 {
    1.0
}

fn default_bit_ms() -> f64 {
    70.0
}

/// One piece of the road centreline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RoadSegment {
    /// A straight piece.
    Straight {
        /// Length in metres.
        length_m: f64,
    },
    /// A circular arc; positive radius turns left, negative right.
    Arc {
        /// Length along the arc in metres.
        length_m: f64,
        /// Signed radius in metres.
        radius_m: f64,
    },
}

/// The road centreline, starting at the origin heading along `x`, then straight beyond the
/// last segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoadConfig {
    /// Segments in driving order.
    pub segments: Vec<RoadSegment>,
}

/// Vehicle motion: where it starts along the road, its lane and its speed profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// Arc length along the road at `t = 0` (m).
    pub start_s_m: f64,
    /// Lateral offset of the vehicle from the centreline (m, positive left).
    pub lane_offset_m: f64,
    /// Speed over time.
    pub speed: SpeedProfile,
}

/// Speed of the vehicle over time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SpeedProfile {
    /// Constant speed (0: standstill).
    Constant {
        /// Speed in m/s.
        speed_mps: f64,
    },
    /// From `start_mps`, constant acceleration up to `max_mps`, then constant.
    Accelerate {
        /// Initial speed in m/s.
        start_mps: f64,
        /// Acceleration in m/s^2.
        accel_mps2: f64,
        /// Final speed in m/s.
        max_mps: f64,
    },
    /// Piecewise-linear speed through `[t_s, speed_mps]` points (constant outside).
    Points {
        /// Points in increasing time.
        points: Vec<[f64; 2]>,
    },
}

/// Camera vibration: pitch and yaw oscillations whose RMS grows linearly with speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VibrationConfig {
    /// Pitch RMS at standstill in degrees (engine idle).
    pub pitch_rms_deg_idle: f64,
    /// Pitch RMS at `ref_speed_mps` in degrees.
    pub pitch_rms_deg_at_ref: f64,
    /// Yaw RMS at standstill in degrees.
    pub yaw_rms_deg_idle: f64,
    /// Yaw RMS at `ref_speed_mps` in degrees.
    pub yaw_rms_deg_at_ref: f64,
    /// Reference speed in m/s.
    pub ref_speed_mps: f64,
    /// Vibration frequencies in Hz (each gets a random phase from the seed).
    pub frequencies_hz: Vec<f64>,
}

/// Background radiance and distractors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// In-band radiance of the sky in W m^-2 sr^-1.
    pub sky_radiance: f64,
    /// In-band radiance of the ground and roadside in W m^-2 sr^-1.
    pub ground_radiance: f64,
    /// Relative contrast of the low-frequency background texture (0: flat).
    pub texture_contrast: f64,
    /// The sun, if it is up.
    #[serde(default)]
    pub sun: Option<SunConfig>,
    /// Sunlit specular glints.
    pub glints: GlintConfig,
    /// Street lamps along the road (lit at night).
    #[serde(default)]
    pub street_lamps: Option<StreetLampConfig>,
    /// Oncoming vehicles with headlights on.
    pub headlights: HeadlightConfig,
}

/// The sun: a disc with a glare region around it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SunConfig {
    /// Azimuth in the world frame, degrees counter-clockwise from `x`.
    pub azimuth_deg: f64,
    /// Elevation above the horizon in degrees.
    pub elevation_deg: f64,
    /// Angular radius of the disc in degrees.
    pub disc_radius_deg: f64,
    /// In-band radiance of the disc in W m^-2 sr^-1.
    pub radiance: f64,
    /// E-folding radius of the glare around the disc in degrees.
    pub glare_radius_deg: f64,
    /// Glare just outside the disc, as a share of the disc radiance.
    pub glare_level: f64,
}

/// Specular glints of sunlight on roadside objects and vehicles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GlintConfig {
    /// Glints on static objects along the road.
    pub static_count: usize,
    /// Glints on moving vehicles.
    pub moving_count: usize,
    /// Smallest glint size in metres.
    pub min_size_m: f64,
    /// Largest glint size in metres.
    pub max_size_m: f64,
    /// Smallest peak radiance in W m^-2 sr^-1.
    pub min_radiance: f64,
    /// Largest peak radiance in W m^-2 sr^-1.
    pub max_radiance: f64,
}

/// Street lamps on poles along the road.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreetLampConfig {
    /// Arc length of the first lamp (m).
    pub first_s_m: f64,
    /// Spacing along the road (m).
    pub spacing_m: f64,
    /// Lateral distance from the centreline (m); the sign picks the first side.
    pub lateral_m: f64,
    /// Alternate sides from lamp to lamp.
    pub alternate: bool,
    /// Height of the luminaire (m).
    pub height_m: f64,
    /// In-band radiant intensity towards the road (W/sr).
    pub intensity_w_sr: f64,
    /// Size of the luminaire (m).
    pub size_m: f64,
}

/// Oncoming vehicles with headlights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HeadlightConfig {
    /// Number of oncoming vehicles during the run.
    pub count: usize,
    /// Their speed in m/s.
    pub speed_mps: f64,
    /// Their lane offset from the centreline (m, positive left).
    pub lane_offset_m: f64,
    /// In-band on-axis radiant intensity of one headlight (W/sr).
    pub intensity_w_sr: f64,
    /// Half-intensity half-angle of the beam (degrees).
    pub half_angle_deg: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 1600,
            height: 1200,
            focal_px: 2000.0,
            principal_point: None,
            fps: 100.0,
            exposure_us: 100.0,
            pixel_pitch_um: 3.45,
            f_number: 8.0,
            transmission: 0.5,
            quantum_efficiency: 0.1,
            wavelength_nm: 940.0,
            vignetting_exponent: 4.0,
            mount: MountConfig::default(),
        }
    }
}

impl Default for MountConfig {
    fn default() -> Self {
        MountConfig {
            forward_m: 0.0,
            left_m: 0.0,
            height_m: 1.4,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            gain_dn_per_e: 0.08,
            read_noise_e: 4.0,
            black_level_dn: 1.5,
            dark_current_e_per_s: 20.0,
            full_well_e: 10_000.0,
            hot_pixel_fraction: 2e-5,
            hot_pixel_mean_dn: 8.0,
        }
    }
}

impl Default for OpticsConfig {
    fn default() -> Self {
        OpticsConfig {
            core_sigma_px: 0.5,
            halo_weight: 0.35,
            halo_sigma_px: 1.6,
            glare_weight: 0.002,
            glare_alpha_px: 3.0,
            extinction_per_km: 0.0,
        }
    }
}

impl Default for LedConfig {
    fn default() -> Self {
        LedConfig {
            pitch_m: 0.015,
            group_radius_m: 0.003,
            group_intensity_w_sr: 0.16,
            half_angle_deg: 30.0,
        }
    }
}

impl Default for RoadConfig {
    fn default() -> Self {
        RoadConfig {
            segments: vec![RoadSegment::Straight { length_m: 1000.0 }],
        }
    }
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            start_s_m: 0.0,
            lane_offset_m: 0.0,
            speed: SpeedProfile::Constant { speed_mps: 0.0 },
        }
    }
}

impl Default for VibrationConfig {
    fn default() -> Self {
        VibrationConfig {
            pitch_rms_deg_idle: 0.01,
            pitch_rms_deg_at_ref: 0.08,
            yaw_rms_deg_idle: 0.005,
            yaw_rms_deg_at_ref: 0.04,
            ref_speed_mps: 8.3,
            frequencies_hz: vec![0.9, 1.7, 3.1, 8.5],
        }
    }
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig::day()
    }
}

impl Default for SunConfig {
    fn default() -> Self {
        SunConfig {
            azimuth_deg: 18.0,
            elevation_deg: 10.0,
            disc_radius_deg: 0.27,
            radiance: 1.5e5,
            glare_radius_deg: 0.4,
            glare_level: 0.01,
        }
    }
}

impl Default for GlintConfig {
    fn default() -> Self {
        GlintConfig {
            static_count: 0,
            moving_count: 0,
            min_size_m: 0.02,
            max_size_m: 0.5,
            min_radiance: 5.0,
            max_radiance: 5000.0,
        }
    }
}

impl Default for StreetLampConfig {
    fn default() -> Self {
        StreetLampConfig {
            first_s_m: 20.0,
            spacing_m: 40.0,
            lateral_m: 6.0,
            alternate: false,
            height_m: 7.0,
            intensity_w_sr: 2.0,
            size_m: 0.15,
        }
    }
}

impl Default for HeadlightConfig {
    fn default() -> Self {
        HeadlightConfig {
            count: 0,
            speed_mps: 12.0,
            lane_offset_m: 3.5,
            intensity_w_sr: 3.0,
            half_angle_deg: 12.0,
        }
    }
}

impl SceneConfig {
    /// Sunlit scene: background a little above black, the sun in view, glints.
    pub fn day() -> Self {
        SceneConfig {
            sky_radiance: 3.0,
            ground_radiance: 2.5,
            texture_contrast: 0.35,
            sun: Some(SunConfig::default()),
            glints: GlintConfig {
                static_count: 30,
                moving_count: 8,
                ..GlintConfig::default()
            },
            street_lamps: None,
            headlights: HeadlightConfig::default(),
        }
    }

    /// Night scene: nearly black background, street lamps, oncoming headlights.
    pub fn night() -> Self {
        SceneConfig {
            sky_radiance: 0.02,
            ground_radiance: 0.08,
            texture_contrast: 0.35,
            sun: None,
            glints: GlintConfig::default(),
            street_lamps: Some(StreetLampConfig::default()),
            headlights: HeadlightConfig {
                count: 4,
                ..HeadlightConfig::default()
            },
        }
    }

    /// The preset for a lighting.
    pub fn for_lighting(lighting: Lighting) -> Self {
        match lighting {
            Lighting::Day => SceneConfig::day(),
            Lighting::Night => SceneConfig::night(),
        }
    }
}

impl Default for Scenario {
    fn default() -> Self {
        Scenario {
            name: "custom".into(),
            lighting: Lighting::Day,
            duration_s: 10.0,
            camera: CameraConfig::default(),
            sensor: SensorConfig::default(),
            optics: OpticsConfig::default(),
            led: LedConfig::default(),
            beacons: Vec::new(),
            road: RoadConfig::default(),
            trajectory: TrajectoryConfig::default(),
            vibration: VibrationConfig::default(),
            scene: SceneConfig::day(),
        }
    }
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
                id: PAPER_IDS[0].into(),
                position: [mount.forward_m + ahead, lateral, height],
                facing_yaw_deg: Some(180.0),
                phase_ms: preset_phase_ms(0),
                clock_ppm: preset_ppm(0),
                brightness: 1.0,
                bit_period_ms: 70.0,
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
                id: PAPER_IDS[k].into(),
                position: [x, -3.0, 3.0],
                facing_yaw_deg: None,
                phase_ms: preset_phase_ms(k),
                clock_ppm: preset_ppm(k),
                brightness: 1.0,
                bit_period_ms: 70.0,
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
                    id: ids[k % ids.len()].clone(),
                    position: [p[0], p[1], 3.5],
                    facing_yaw_deg: None,
                    phase_ms: preset_phase_ms(k),
                    clock_ppm: preset_ppm(k),
                    brightness: 1.0,
                    bit_period_ms: 70.0,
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

    /// Parses a scenario from TOML (missing sections take the defaults above).
    pub fn from_toml_str(s: &str) -> Result<Scenario, SimError> {
        Ok(toml::from_str(s)?)
    }

    /// The scenario as TOML (round-trips through [`Scenario::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("scenario types serialise to TOML")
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
    fn partial_toml_takes_defaults_and_typos_are_rejected() {
        let sc = Scenario::from_toml_str(
            "duration_s = 2.0\n[[beacons]]\nid = \"000100110010\"\nposition = [50.0, 0.0, 2.0]\n",
        )
        .unwrap();
        assert_eq!(sc.camera.width, 1600);
        assert_eq!(sc.beacons[0].brightness, 1.0);
        assert_eq!(sc.beacons[0].bit_period_ms, 70.0);
        let err = Scenario::from_toml_str("[camera]\nfocal = 3\n").unwrap_err();
        assert!(err.to_string().contains("focal"), "{err}");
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
