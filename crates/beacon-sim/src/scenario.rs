//! Scenarios: everything a simulation run depends on except the seed, as TOML-able data.
//!
//! Units are SI unless a field name says otherwise (`_deg`, `_px`, `_us`, `_ms`, `_dn`, `_e`).
//! World frame: `x` forward along the road at the start, `y` left, `z` up, origin on the
//! ground at the start of the road. Angles follow the right-hand rule about the world axes
//! (yaw about `z`, counter-clockwise seen from above; pitch about `y`, positive nose *down*;
//! roll about `x`), as in ROS REP 103.

use beacon_core::GROUP_PITCH_M;
use serde::{Deserialize, Serialize};

pub use crate::emva::SensorPreset;
use crate::error::SimError;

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
    /// Boxes (other vehicles, parked vans) that hide what is behind them; none by default.
    pub occluders: Vec<OccluderConfig>,
    /// Odometry, IMU and GNSS models for the sensor truth (the `sensors` module).
    pub sensors: SensorsConfig,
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
    /// Rolling shutter: delay between the exposure starts of consecutive rows in microseconds
    /// (row `y` is exposed from `t + y * line_time` for `exposure_us`); 0 is a global shutter.
    pub line_time_us: f64,
    /// Integrate the motion of the scene over the exposure (motion blur). Off by default: with
    /// the 100 us exposure the image moves by far less than a pixel.
    pub motion_blur: bool,
    /// Lens distortion (none by default).
    pub distortion: DistortionConfig,
    /// Camera pose on the vehicle.
    pub mount: MountConfig,
}

/// Lens distortion in the Brown-Conrady form that OpenCV and ROS call `plumb_bob`: on
/// normalised image coordinates `(x, y)` with `r^2 = x^2 + y^2`,
/// `x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)` and
/// `y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct DistortionConfig {
    /// Radial coefficient of `r^2` (negative: barrel).
    pub k1: f64,
    /// Radial coefficient of `r^4`.
    pub k2: f64,
    /// Tangential coefficient `p1` (lens decentring).
    pub p1: f64,
    /// Tangential coefficient `p2`.
    pub p2: f64,
    /// Radial coefficient of `r^6`.
    pub k3: f64,
}

impl DistortionConfig {
    /// Whether every coefficient is zero (a pinhole).
    pub fn is_none(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
            .iter()
            .all(|&c| c == 0.0)
    }

    /// The coefficients in OpenCV order `[k1, k2, p1, p2, k3]` (the `D` of a ROS `CameraInfo`).
    pub fn coefficients(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }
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

/// Sensor noise and conversion. `preset = "imx174"` (see [`SensorPreset`]) fills every field
/// the preset knows from a real sensor's EMVA 1288 figures; fields given beside it override
/// the preset's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "RawSensorConfig")]
pub struct SensorConfig {
    /// The real sensor whose figures the fields below started from (informative once the
    /// scenario is read: the fields hold the values).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub preset: Option<SensorPreset>,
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
    /// Quantum efficiency at the LED wavelength; when given it replaces
    /// `camera.quantum_efficiency` (a sensor preset sets it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quantum_efficiency: Option<f64>,
    /// Photo-response non-uniformity: standard deviation over the pixels of their response,
    /// in percent of the signal (a fixed pattern drawn from the seed; 0 by default).
    pub prnu_pct: f64,
    /// Dark-signal non-uniformity: standard deviation over the pixels of a fixed offset, in
    /// electrons (a fixed pattern drawn from the seed; 0 by default).
    pub dsnu_e: f64,
    /// Share of pixels that are hot (fixed extra offset).
    pub hot_pixel_fraction: f64,
    /// Mean extra offset of a hot pixel in DN (exponentially distributed).
    pub hot_pixel_mean_dn: f64,
    /// Share of pixels stuck at `stuck_pixel_dn` whatever the light (none by default).
    pub stuck_pixel_fraction: f64,
    /// The value the randomly placed stuck pixels read (255: stuck high; 0: dead).
    pub stuck_pixel_dn: f64,
    /// Defect pixels at given places (hot or stuck), on top of the random ones.
    pub defects: Vec<DefectConfig>,
    /// Blooming: share of the charge above the full well that spills into the neighbours
    /// above and below in the same column (0: a perfect anti-blooming drain, the default).
    pub blooming: f64,
}

impl SensorConfig {
    /// The default sensor with the figures of `preset` (see [`SensorPreset::figures`]).
    pub fn from_preset(preset: SensorPreset) -> SensorConfig {
        let f = preset.figures();
        SensorConfig {
            preset: Some(preset),
            read_noise_e: f.read_noise_e,
            full_well_e: f.full_well_e,
            dark_current_e_per_s: f.dark_current_e_per_s,
            quantum_efficiency: Some(f.quantum_efficiency_940),
            prnu_pct: f.prnu_pct,
            dsnu_e: f.dsnu_e,
            ..SensorConfig::default()
        }
    }

    /// Whether the sensor has a fixed pattern (PRNU or DSNU).
    pub fn has_fixed_pattern(&self) -> bool {
        self.prnu_pct > 0.0 || self.dsnu_e > 0.0
    }
}

/// `[sensor]` as written: every field optional, so that a preset can fill the missing ones.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSensorConfig {
    preset: Option<SensorPreset>,
    gain_dn_per_e: Option<f64>,
    read_noise_e: Option<f64>,
    black_level_dn: Option<f64>,
    dark_current_e_per_s: Option<f64>,
    full_well_e: Option<f64>,
    quantum_efficiency: Option<f64>,
    prnu_pct: Option<f64>,
    dsnu_e: Option<f64>,
    hot_pixel_fraction: Option<f64>,
    hot_pixel_mean_dn: Option<f64>,
    stuck_pixel_fraction: Option<f64>,
    stuck_pixel_dn: Option<f64>,
    defects: Option<Vec<DefectConfig>>,
    blooming: Option<f64>,
}

impl From<RawSensorConfig> for SensorConfig {
    fn from(r: RawSensorConfig) -> Self {
        let base = r
            .preset
            .map_or_else(SensorConfig::default, SensorConfig::from_preset);
        SensorConfig {
            preset: r.preset,
            gain_dn_per_e: r.gain_dn_per_e.unwrap_or(base.gain_dn_per_e),
            read_noise_e: r.read_noise_e.unwrap_or(base.read_noise_e),
            black_level_dn: r.black_level_dn.unwrap_or(base.black_level_dn),
            dark_current_e_per_s: r.dark_current_e_per_s.unwrap_or(base.dark_current_e_per_s),
            full_well_e: r.full_well_e.unwrap_or(base.full_well_e),
            quantum_efficiency: r.quantum_efficiency.or(base.quantum_efficiency),
            prnu_pct: r.prnu_pct.unwrap_or(base.prnu_pct),
            dsnu_e: r.dsnu_e.unwrap_or(base.dsnu_e),
            hot_pixel_fraction: r.hot_pixel_fraction.unwrap_or(base.hot_pixel_fraction),
            hot_pixel_mean_dn: r.hot_pixel_mean_dn.unwrap_or(base.hot_pixel_mean_dn),
            stuck_pixel_fraction: r.stuck_pixel_fraction.unwrap_or(base.stuck_pixel_fraction),
            stuck_pixel_dn: r.stuck_pixel_dn.unwrap_or(base.stuck_pixel_dn),
            defects: r.defects.unwrap_or(base.defects),
            blooming: r.blooming.unwrap_or(base.blooming),
        }
    }
}

/// What a defect pixel does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DefectKind {
    /// High dark current: a fixed offset of `level_dn` added to whatever the pixel reads
    /// (saturating at 255), in every frame.
    Hot,
    /// Reads `level_dn` in every frame, whatever the light.
    Stuck,
}

/// One defect pixel, at an image position or beside a beacon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DefectConfig {
    /// Hot or stuck.
    pub kind: DefectKind,
    /// Hot: the DN added; stuck: the DN read (0..=255).
    pub level_dn: f64,
    /// Column and row of the pixel. Give this or `near_beacon`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pixel: Option<[i64; 2]>,
    /// Index of a beacon: the pixel is placed at `offset_px` from that beacon's projected
    /// centre in frame 0 (rounded to the nearest pixel), for "a hot pixel 3 px from the blob".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub near_beacon: Option<usize>,
    /// Offset `[right, down]` in pixels from the beacon's centre (with `near_beacon`).
    #[serde(default)]
    pub offset_px: [f64; 2],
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
    /// Which point-spread function the camera has: the Gaussian core, halo and glare wing
    /// of the fields above (the default), the diffraction of the aperture (`airy`) or a
    /// defocused lens (`defocus`), e.g. `psf = { kind = "airy" }`.
    pub psf: PsfKind,
}

/// The shape of the point-spread function.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PsfKind {
    /// Gaussian core + Gaussian halo + Moffat glare wing (`optics.core_sigma_px`, ...).
    #[default]
    Gaussian,
    /// Diffraction of a circular aperture at `camera.f_number` and `camera.wavelength_nm`
    /// (first dark ring at `1.22 lambda N`), integrated over the pixel area; nothing else (no
    /// carrier diffusion, no aberrations). The `optics` Gaussian fields are not used.
    Airy {
        /// Central obstruction: radius of the blocked centre over the aperture radius
        /// (0: a clear aperture; a mirror lens has 0.3 to 0.5).
        #[serde(default)]
        obstruction: f64,
    },
    /// A lens out of focus: a uniform disc of the blur circle (geometric optics), optionally
    /// softened by a Gaussian (residual aberrations, carrier diffusion), integrated over the
    /// pixel area. The `optics` Gaussian fields are not used.
    Defocus {
        /// Radius of the blur circle in pixels.
        radius_px: f64,
        /// Standard deviation of the Gaussian the disc is convolved with, in pixels.
        #[serde(default)]
        sigma_px: f64,
    },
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
    /// Bit period in ms (70 by default), as `beacon set-period` configures it; the clock
    /// error below applies on top.
    #[serde(default = "default_bit_ms")]
    pub bit_period_ms: f64,
    /// Clock error in percent, added to `clock_ppm` (an RC oscillator instead of a crystal:
    /// `+3` runs 3 % fast, so a 70 ms bit lasts 67.96 ms).
    #[serde(default)]
    pub clock_offset_pct: f64,
    /// Drift of the clock error in ppm per second (warming up, temperature): the rate error at
    /// time `t` is `clock_ppm + 1e4 clock_offset_pct + drift t`.
    #[serde(default)]
    pub clock_drift_ppm_per_s: f64,
    /// Whether the identifier is in the deployment list handed to the decoder (`--ids`);
    /// `false` for a beacon of another road or one not yet in the map. The ground truth says
    /// which beacons are listed.
    #[serde(default = "yes")]
    pub listed: bool,
    /// The beacon has no stored identifier and shows the unconfigured pattern
    /// (`beacon_core::unconfigured_symbol_at`): the two symbols alternate every bit period
    /// (`1, 0, 1, 0, ...`). `id` is then ignored (it may be empty) and the beacon counts as
    /// unlisted.
    #[serde(default)]
    pub unconfigured: bool,
    /// Time windows `[start_s, end_s]` in which something (a pole, a sign, a tree) hides the
    /// beacon from the camera completely.
    #[serde(default)]
    pub hidden_s: Vec<[f64; 2]>,
}

impl BeaconConfig {
    /// A listed beacon showing `id` at `position`, with every other field at its default
    /// (facing the road, phase 0, exact 70 ms clock, full brightness, never hidden).
    pub fn new(id: &str, position: [f64; 3]) -> BeaconConfig {
        BeaconConfig {
            id: id.into(),
            position,
            facing_yaw_deg: None,
            phase_ms: 0.0,
            clock_ppm: 0.0,
            brightness: 1.0,
            bit_period_ms: default_bit_ms(),
            clock_offset_pct: 0.0,
            clock_drift_ppm_per_s: 0.0,
            listed: true,
            unconfigured: false,
            hidden_s: Vec::new(),
        }
    }
}

fn one() -> f64 {
    1.0
}

fn yes() -> bool {
    true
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
    /// Sun glints flashing on passing cars (none unless given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub car_glints: Option<CarGlintConfig>,
    /// Oncoming vehicles with their headlights on by day (none unless given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub day_headlights: Option<DayHeadlightConfig>,
    /// Reflective signs and plates beside the road (none unless given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signs: Option<SignConfig>,
    /// Trees whose sunlit leaves sway and flutter (none unless given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub foliage: Option<FoliageConfig>,
}

/// Sun glints on passing cars: each car carries a few glint points (chrome trim, mirrors,
/// curved panels, windows) that flash briefly when the sun's reflection in them sweeps past
/// the camera. A curved surface of radius of curvature `R` and reflectance `rho` mirrors the
/// sun (radiance `L`, angular radius `theta`) as a point of intensity
/// `rho L pi (R theta / 2)^2`: 0.01 to a few W/sr in band for clear coat (5 %) to chrome
/// (60 %) and 5 cm to 3 m, as bright as a whole beacon at the top.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CarGlintConfig {
    /// Cars passing during the run (60 % oncoming, the rest ahead in the same direction).
    pub cars: usize,
    /// Glint points per car.
    pub per_car: usize,
    /// Peak in-band intensity of a flash, W/sr, log-uniform over `[min, max]`.
    pub intensity_w_sr: [f64; 2],
    /// Duration of a flash in seconds, log-uniform over `[min, max]`.
    pub flash_s: [f64; 2],
    /// Mean time between the flashes of one glint point (s).
    pub mean_gap_s: f64,
}

impl Default for CarGlintConfig {
    fn default() -> Self {
        CarGlintConfig {
            cars: 12,
            per_car: 4,
            intensity_w_sr: [0.01, 2.0],
            flash_s: [0.02, 0.3],
            mean_gap_s: 2.0,
        }
    }
}

/// Oncoming vehicles with their headlights (or daytime running lights) on by day. Halogen and
/// xenon lamps radiate strongly at 940 nm (about as at night); LED lamps hardly at all.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DayHeadlightConfig {
    /// Oncoming vehicles with lights on during the run.
    pub count: usize,
    /// Share of them with halogen or xenon lamps; the rest have LED lamps.
    pub halogen_share: f64,
    /// In-band on-axis intensity of one halogen lamp, W/sr, log-uniform over `[min, max]`.
    pub halogen_w_sr: [f64; 2],
    /// In-band on-axis intensity of one LED lamp, W/sr, log-uniform over `[min, max]`.
    pub led_w_sr: [f64; 2],
    /// Half-intensity half-angle of the beam (degrees).
    pub half_angle_deg: f64,
}

impl Default for DayHeadlightConfig {
    fn default() -> Self {
        DayHeadlightConfig {
            count: 8,
            halogen_share: 0.5,
            halogen_w_sr: [0.5, 3.0],
            led_w_sr: [0.005, 0.05],
            half_angle_deg: 12.0,
        }
    }
}

/// Flat reflective signs and plates beside the road, facing the traffic: bright extended
/// rectangles, some small (plates, delineators). By day a diffuse white sheeting under the
/// in-band sunlight (about 10 W/m^2 from the default sun) is about 3 W m^-2 sr^-1, like the
/// background; retroreflective sheeting with the sun low behind the camera returns tens to
/// hundreds of times more (coefficients of 5 to 500 per sr). At night
/// retroreflective sheeting returns the ego vehicle's own headlights: radiance
/// `retro_per_sr x ego_headlight_w_sr / d^2`, added to `radiance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SignConfig {
    /// Signs per km of road (both sides together).
    pub per_km: f64,
    /// Longer side in metres, log-uniform over `[min, max]` (aspect 1:1 to 2:1).
    pub size_m: [f64; 2],
    /// Radiance in W m^-2 sr^-1, log-uniform over `[min, max]`.
    pub radiance: [f64; 2],
    /// Distance of the sign from the centreline (m), uniform over `[min, max]`, either side.
    pub lateral_m: [f64; 2],
    /// Height of the sign's centre (m), uniform over `[min, max]`.
    pub height_m: [f64; 2],
    /// Coefficient of retroreflection (1/sr: radiance over irradiance) at the small angle
    /// between the ego vehicle's headlights and its camera; 0 (by day) leaves it out.
    pub retro_per_sr: f64,
    /// In-band intensity of the ego vehicle's headlights towards the sign (W/sr).
    pub ego_headlight_w_sr: f64,
}

impl Default for SignConfig {
    fn default() -> Self {
        SignConfig {
            per_km: 25.0,
            size_m: [0.15, 1.5],
            radiance: [3.0, 300.0],
            lateral_m: [3.5, 12.0],
            height_m: [0.8, 3.5],
            retro_per_sr: 0.0,
            ego_headlight_w_sr: 3.0,
        }
    }
}

/// Trees beside the road: crowns of sunlit and shaded leaves (vegetation is bright in the
/// near infrared) that sway as a whole and whose leaves flutter, turning between sun and
/// shade; a few shiny leaves mirror the sun for a frame or two as they turn (sparkles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FoliageConfig {
    /// Trees per km of road (both sides together).
    pub per_km: f64,
    /// Crown radius (m), uniform over `[min, max]`.
    pub crown_m: [f64; 2],
    /// Distance of the trunk from the centreline (m), uniform over `[min, max]`, either side.
    pub lateral_m: [f64; 2],
    /// In-band radiance of a sunlit leaf (W m^-2 sr^-1).
    pub sunlit_radiance: f64,
    /// In-band radiance of a shaded leaf (W m^-2 sr^-1).
    pub shaded_radiance: f64,
    /// Size of a leaf (m).
    pub leaf_m: f64,
    /// Sway frequency of a crown (Hz), uniform over `[min, max]`.
    pub sway_hz: [f64; 2],
    /// Sway amplitude at the top of a crown (m).
    pub sway_m: f64,
    /// Flutter frequency of the leaves of a crown (Hz), uniform over `[min, max]`.
    pub flutter_hz: [f64; 2],
    /// Share of the leaves that mirror the sun when they turn towards it.
    pub sparkle_share: f64,
    /// Radiance of a sparkling leaf (W m^-2 sr^-1): a waxy leaf mirroring the sun.
    pub sparkle_radiance: f64,
}

impl Default for FoliageConfig {
    fn default() -> Self {
        FoliageConfig {
            per_km: 40.0,
            crown_m: [1.5, 4.0],
            lateral_m: [8.0, 25.0],
            sunlit_radiance: 4.0,
            shaded_radiance: 0.8,
            leaf_m: 0.08,
            sway_hz: [0.5, 2.0],
            sway_m: 0.15,
            flutter_hz: [2.0, 8.0],
            sparkle_share: 0.02,
            sparkle_radiance: 150.0,
        }
    }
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

/// A box that hides what is behind it from the camera: a truck ahead in the lane, an
/// oncoming van, a parked bus. It moves along the road with its own speed profile, aligned
/// with the road's heading, standing on the ground. Its own image is not drawn (its in-band radiance is
/// close to the background's); it removes the light of every beacon group, lamp, headlight and
/// glint whose line of sight it cuts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OccluderConfig {
    /// Arc length of the box's centre along the road at `t = 0` (m).
    pub start_s_m: f64,
    /// Lateral offset of its centre from the centreline (m, positive left).
    pub lane_offset_m: f64,
    /// Speed along the road over time (negative speeds: oncoming; default: parked).
    pub speed: SpeedProfile,
    /// Length along the road (m).
    pub length_m: f64,
    /// Width across the road (m).
    pub width_m: f64,
    /// Height above the ground (m).
    pub height_m: f64,
    /// Present only from `[0]` to `[1]` seconds (default: the whole run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub active_s: Option<[f64; 2]>,
}

impl Default for OccluderConfig {
    fn default() -> Self {
        // A box truck.
        OccluderConfig {
            start_s_m: 0.0,
            lane_offset_m: 0.0,
            speed: SpeedProfile::Constant { speed_mps: 0.0 },
            length_m: 8.0,
            width_m: 2.5,
            height_m: 3.6,
            active_s: None,
        }
    }
}

/// The vehicle's own sensors, for the sensor truth (the `sensors` module).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    /// Wheel odometry (speed and yaw rate).
    pub odometry: OdometryConfig,
    /// Inertial measurement unit at the vehicle reference point, axes of the vehicle.
    pub imu: ImuConfig,
    /// Satellite positioning.
    pub gnss: GnssConfig,
}

/// Wheel odometry: speed from the wheel encoders, yaw rate from the wheel-speed difference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdometryConfig {
    /// Samples per second.
    pub rate_hz: f64,
    /// Scale error of the speed (tyre radius): it reads `(1 + scale_error)` times the truth.
    pub scale_error: f64,
    /// White noise of the speed (m/s RMS).
    pub speed_noise_mps: f64,
    /// Constant bias of the yaw rate (rad/s).
    pub yaw_rate_bias_rad_s: f64,
    /// White noise of the yaw rate (rad/s RMS).
    pub yaw_rate_noise_rad_s: f64,
}

/// A MEMS IMU: white noise on every axis plus a turn-on bias drawn once per run from the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Samples per second.
    pub rate_hz: f64,
    /// White noise of the angular rate per sample (rad/s RMS).
    pub gyro_noise_rad_s: f64,
    /// Standard deviation of the per-axis turn-on bias of the angular rate (rad/s).
    pub gyro_bias_rad_s: f64,
    /// White noise of the specific force per sample (m/s^2 RMS).
    pub accel_noise_mps2: f64,
    /// Standard deviation of the per-axis turn-on bias of the specific force (m/s^2).
    pub accel_bias_mps2: f64,
}

/// A GNSS receiver: fixes at a low rate with a slowly wandering error (multipath, atmosphere)
/// plus white noise, converted to WGS84 through the map origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssConfig {
    /// Fixes per second.
    pub rate_hz: f64,
    /// White horizontal noise per axis (m RMS).
    pub noise_m: f64,
    /// Slowly varying horizontal error per axis (m RMS).
    pub wander_m: f64,
    /// Correlation time of the wandering error (s).
    pub wander_time_s: f64,
    /// Vertical errors relative to the horizontal ones.
    pub vertical_factor: f64,
    /// WGS84 latitude of the world origin (degrees; world `x` points east, `y` north).
    pub origin_lat_deg: f64,
    /// WGS84 longitude of the world origin (degrees).
    pub origin_lon_deg: f64,
    /// Ellipsoidal height of the world origin (m).
    pub origin_alt_m: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            rate_hz: 50.0,
            scale_error: 0.005,
            speed_noise_mps: 0.05,
            yaw_rate_bias_rad_s: 0.0005,
            yaw_rate_noise_rad_s: 0.003,
        }
    }
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig {
            rate_hz: 200.0,
            gyro_noise_rad_s: 0.002,
            gyro_bias_rad_s: 0.0005,
            accel_noise_mps2: 0.03,
            accel_bias_mps2: 0.05,
        }
    }
}

impl Default for GnssConfig {
    fn default() -> Self {
        // RWTH Aachen, where the paper's beacons stood.
        GnssConfig {
            rate_hz: 5.0,
            noise_m: 0.3,
            wander_m: 1.0,
            wander_time_s: 20.0,
            vertical_factor: 2.0,
            origin_lat_deg: 50.7786,
            origin_lon_deg: 6.0600,
            origin_alt_m: 250.0,
        }
    }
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
            line_time_us: 0.0,
            motion_blur: false,
            distortion: DistortionConfig::default(),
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
            preset: None,
            gain_dn_per_e: 0.08,
            read_noise_e: 4.0,
            black_level_dn: 1.5,
            dark_current_e_per_s: 20.0,
            full_well_e: 10_000.0,
            quantum_efficiency: None,
            prnu_pct: 0.0,
            dsnu_e: 0.0,
            hot_pixel_fraction: 2e-5,
            hot_pixel_mean_dn: 8.0,
            stuck_pixel_fraction: 0.0,
            stuck_pixel_dn: 255.0,
            defects: Vec::new(),
            blooming: 0.0,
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
            psf: PsfKind::Gaussian,
        }
    }
}

impl Default for LedConfig {
    fn default() -> Self {
        LedConfig {
            pitch_m: GROUP_PITCH_M,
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
            car_glints: None,
            day_headlights: None,
            signs: None,
            foliage: None,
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
            car_glints: None,
            day_headlights: None,
            signs: None,
            foliage: None,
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
            occluders: Vec::new(),
            sensors: SensorsConfig::default(),
        }
    }
}

impl Scenario {
    /// The identifiers of the listed beacons (the deployment list a decoder is given), in
    /// scenario order, without duplicates.
    pub fn listed_ids(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for b in self.beacons.iter().filter(|b| b.listed && !b.unconfigured) {
            if !out.contains(&b.id) {
                out.push(b.id.clone());
            }
        }
        out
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
    fn sensor_presets_fill_the_fields_and_given_fields_win() {
        let sc = Scenario::from_toml_str("[sensor]\npreset = \"imx174\"\n").unwrap();
        let f = SensorPreset::Imx174.figures();
        assert_eq!(sc.sensor.read_noise_e, f.read_noise_e);
        assert_eq!(sc.sensor.full_well_e, f.full_well_e);
        assert_eq!(sc.sensor.prnu_pct, f.prnu_pct);
        assert_eq!(sc.sensor.dsnu_e, f.dsnu_e);
        assert_eq!(sc.sensor.quantum_efficiency, Some(f.quantum_efficiency_940));
        // Fields the preset does not know keep the defaults.
        assert_eq!(
            sc.sensor.gain_dn_per_e,
            SensorConfig::default().gain_dn_per_e
        );
        assert_eq!(
            sc.sensor.hot_pixel_fraction,
            SensorConfig::default().hot_pixel_fraction
        );
        let sc = Scenario::from_toml_str(
            "[sensor]\npreset = \"imx273\"\nread_noise_e = 3.0\nprnu_pct = 0.0\n",
        )
        .unwrap();
        assert_eq!(sc.sensor.read_noise_e, 3.0);
        assert_eq!(sc.sensor.prnu_pct, 0.0);
        assert_eq!(sc.sensor.dsnu_e, SensorPreset::Imx273.figures().dsnu_e);
        assert_eq!(sc.sensor.preset, Some(SensorPreset::Imx273));
        // Round trip: the preset name and the values.
        let back = Scenario::from_toml_str(&sc.to_toml_string()).unwrap();
        assert_eq!(back, sc);
        // Without a preset nothing changes.
        let plain = Scenario::from_toml_str("[sensor]\nread_noise_e = 5.0\n").unwrap();
        assert_eq!(
            plain.sensor,
            SensorConfig {
                read_noise_e: 5.0,
                ..SensorConfig::default()
            }
        );
        for bad in [
            "[sensor]\npreset = \"imx999\"\n",
            "[sensor]\npreset = \"imx174\"\nread_nosie_e = 1.0\n",
        ] {
            let err = Scenario::from_toml_str(bad).unwrap_err().to_string();
            assert!(
                err.contains("imx999") || err.contains("read_nosie_e"),
                "{err}"
            );
        }
    }

    #[test]
    fn clutter_tables_take_their_defaults_and_reject_typos() {
        let sc = Scenario::from_toml_str(
            "[scene.car_glints]\n[scene.signs]\nper_km = 40.0\n[scene.foliage]\nsway_m = 0.3\n",
        )
        .unwrap();
        assert_eq!(sc.scene.car_glints, Some(CarGlintConfig::default()));
        assert_eq!(sc.scene.signs.as_ref().unwrap().per_km, 40.0);
        assert_eq!(sc.scene.foliage.as_ref().unwrap().sway_m, 0.3);
        assert_eq!(sc.scene.day_headlights, None);
        assert_eq!(Scenario::from_toml_str(&sc.to_toml_string()).unwrap(), sc);
        // Without them the scene and its TOML are as before.
        let plain = Scenario::drive(Lighting::Day);
        assert!(!plain.to_toml_string().contains("foliage"));
        let err = Scenario::from_toml_str("[scene.foliage]\nsway = 0.3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("sway"), "{err}");
    }

    #[test]
    fn psf_kinds_parse_and_reject_unknown_fields() {
        let sc = Scenario::from_toml_str("[optics]\npsf = { kind = \"airy\" }\n").unwrap();
        assert_eq!(sc.optics.psf, PsfKind::Airy { obstruction: 0.0 });
        let sc = Scenario::from_toml_str(
            "[optics.psf]\nkind = \"defocus\"\nradius_px = 1.2\nsigma_px = 0.3\n",
        )
        .unwrap();
        assert_eq!(
            sc.optics.psf,
            PsfKind::Defocus {
                radius_px: 1.2,
                sigma_px: 0.3
            }
        );
        assert_eq!(Scenario::from_toml_str(&sc.to_toml_string()).unwrap(), sc);
        let err =
            Scenario::from_toml_str("[optics]\npsf = { kind = \"airy\", obstrution = 0.3 }\n")
                .unwrap_err()
                .to_string();
        assert!(err.contains("obstrution"), "{err}");
        let err = Scenario::from_toml_str("[optics]\npsf = { kind = \"defocus\" }\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("radius_px"), "{err}");
    }
}
