//! Checks a scenario before it is simulated: every number against its allowed range (tables
//! of field, getter, range and reason per section), then the rules that tie fields together.
//!
//! A value is named by its dotted path as written in the TOML (`camera.fps`,
//! `beacons[2].position[1]`), so an error points at the line to fix.

use crate::error::SimError;
use crate::scenario::{
    BeaconConfig, CameraConfig, CarGlintConfig, DayHeadlightConfig, DefectConfig, FoliageConfig,
    GlintConfig, GnssConfig, HeadlightConfig, ImuConfig, LedConfig, MountConfig, OccluderConfig,
    OdometryConfig, OpticsConfig, PsfKind, RoadSegment, Scenario, SceneConfig, SensorConfig,
    SignConfig, SpeedProfile, StreetLampConfig, SunConfig, TrajectoryConfig, VibrationConfig,
};

/// The values a number may take; every kind also requires a finite number.
#[derive(Debug, Clone, Copy)]
enum Allowed {
    Finite,
    /// `> 0`.
    Positive,
    /// `>= 0`.
    NonNegative,
    /// `lo ..= hi`.
    Closed(f64, f64),
    /// `lo < v < hi`.
    Open(f64, f64),
    /// `lo <= v < hi`.
    HalfOpen(f64, f64),
    /// `lo < v <= hi`.
    LeftOpen(f64, f64),
    /// `|v| < m`.
    AbsBelow(f64),
    /// `|v| <= m`.
    AbsAtMost(f64),
    /// `|v| >= m`.
    AbsAtLeast(f64),
}

impl Allowed {
    fn admits(self, v: f64) -> bool {
        v.is_finite()
            && match self {
                Allowed::Finite => true,
                Allowed::Positive => v > 0.0,
                Allowed::NonNegative => v >= 0.0,
                Allowed::Closed(lo, hi) => (lo..=hi).contains(&v),
                Allowed::Open(lo, hi) => v > lo && v < hi,
                Allowed::HalfOpen(lo, hi) => (lo..hi).contains(&v),
                Allowed::LeftOpen(lo, hi) => v > lo && v <= hi,
                Allowed::AbsBelow(m) => v.abs() < m,
                Allowed::AbsAtMost(m) => v.abs() <= m,
                Allowed::AbsAtLeast(m) => v.abs() >= m,
            }
    }

    fn describe(self) -> String {
        match self {
            Allowed::Finite => "a finite number".into(),
            Allowed::Positive => "a positive number".into(),
            Allowed::NonNegative => "zero or positive".into(),
            Allowed::Closed(lo, hi) => format!("within {lo} ..= {hi}"),
            Allowed::Open(lo, hi) => format!("within ({lo}, {hi}), both ends excluded"),
            Allowed::HalfOpen(lo, hi) => format!("within {lo} ..< {hi}"),
            Allowed::LeftOpen(lo, hi) => format!("within ({lo}, {hi}], {lo} excluded"),
            Allowed::AbsBelow(m) => format!("within +-{m}, the ends excluded"),
            Allowed::AbsAtMost(m) => format!("within +-{m}"),
            Allowed::AbsAtLeast(m) => format!("finite with a magnitude of at least {m}"),
        }
    }

    /// Checks `v` as the field `field`.
    fn check(
        self,
        field: impl FnOnce() -> String,
        v: f64,
        why: &'static str,
    ) -> Result<(), SimError> {
        if self.admits(v) {
            Ok(())
        } else {
            Err(SimError::OutOfRange {
                field: field(),
                value: v,
                allowed: self.describe(),
                why,
            })
        }
    }
}

/// One number of a section `T`: its name in the section, where it is and what it may be.
struct Rule<T> {
    field: &'static str,
    get: fn(&T) -> f64,
    allowed: Allowed,
    /// What the value means or why the limits are there ("" when the name says it all).
    why: &'static str,
}

/// A `[a, b]` pair of a section `T`, each element checked; `ordered` also wants `a <= b`.
struct PairRule<T> {
    field: &'static str,
    get: fn(&T) -> [f64; 2],
    allowed: Allowed,
    ordered: bool,
}

const fn rule<T>(
    field: &'static str,
    get: fn(&T) -> f64,
    allowed: Allowed,
    why: &'static str,
) -> Rule<T> {
    Rule {
        field,
        get,
        allowed,
        why,
    }
}

/// An inclusive `[lo, hi]` range: both inside `min ..= max`, `lo <= hi`.
const fn range<T>(field: &'static str, get: fn(&T) -> [f64; 2], min: f64, max: f64) -> PairRule<T> {
    PairRule {
        field,
        get,
        allowed: Allowed::Closed(min, max),
        ordered: true,
    }
}

fn join(prefix: &str, field: &str) -> String {
    if prefix.is_empty() {
        field.to_string()
    } else {
        format!("{prefix}.{field}")
    }
}

/// Runs a section's table on `item`, whose fields are named `prefix.field`.
fn check<T>(prefix: &str, item: &T, rules: &[Rule<T>]) -> Result<(), SimError> {
    for r in rules {
        r.allowed
            .check(|| join(prefix, r.field), (r.get)(item), r.why)?;
    }
    Ok(())
}

/// Runs a section's table of pairs on `item`.
fn check_pairs<T>(prefix: &str, item: &T, rules: &[PairRule<T>]) -> Result<(), SimError> {
    for r in rules {
        let pair = (r.get)(item);
        for (k, &v) in pair.iter().enumerate() {
            r.allowed
                .check(|| format!("{}[{k}]", join(prefix, r.field)), v, "")?;
        }
        if r.ordered && pair[1] < pair[0] {
            return Err(SimError::invalid(
                format!("{}[1]", join(prefix, r.field)),
                pair[1],
                "must not be below the range's start",
            ));
        }
    }
    Ok(())
}

use Allowed::{
    AbsAtLeast, AbsAtMost, AbsBelow, Closed, Finite, HalfOpen, LeftOpen, NonNegative, Open,
    Positive,
};

const CAMERA: &[Rule<CameraConfig>] = &[
    rule(
        "width",
        |c| f64::from(c.width),
        Closed(1.0, 16384.0),
        "pixels",
    ),
    rule(
        "height",
        |c| f64::from(c.height),
        Closed(1.0, 16384.0),
        "pixels",
    ),
    rule("focal_px", |c| c.focal_px, Positive, ""),
    rule("fps", |c| c.fps, Positive, "frames per second"),
    rule("exposure_us", |c| c.exposure_us, Positive, ""),
    rule("pixel_pitch_um", |c| c.pixel_pitch_um, Positive, ""),
    rule("f_number", |c| c.f_number, Positive, ""),
    rule("transmission", |c| c.transmission, NonNegative, ""),
    rule(
        "quantum_efficiency",
        |c| c.quantum_efficiency,
        NonNegative,
        "",
    ),
    rule("wavelength_nm", |c| c.wavelength_nm, Positive, ""),
    rule(
        "vignetting_exponent",
        |c| c.vignetting_exponent,
        NonNegative,
        "",
    ),
    rule(
        "line_time_us",
        |c| c.line_time_us,
        NonNegative,
        "0: a global shutter",
    ),
];

const MOUNT: &[Rule<MountConfig>] = &[
    rule("forward_m", |m| m.forward_m, Finite, ""),
    rule("left_m", |m| m.left_m, Finite, ""),
    rule("height_m", |m| m.height_m, Finite, ""),
    rule("yaw_deg", |m| m.yaw_deg, Finite, ""),
    rule("pitch_deg", |m| m.pitch_deg, Finite, ""),
    rule("roll_deg", |m| m.roll_deg, Finite, ""),
];

const SENSOR: &[Rule<SensorConfig>] = &[
    rule("gain_dn_per_e", |s| s.gain_dn_per_e, Positive, ""),
    rule("read_noise_e", |s| s.read_noise_e, NonNegative, ""),
    rule("black_level_dn", |s| s.black_level_dn, Finite, ""),
    rule(
        "dark_current_e_per_s",
        |s| s.dark_current_e_per_s,
        NonNegative,
        "",
    ),
    rule("full_well_e", |s| s.full_well_e, Positive, ""),
    rule("prnu_pct", |s| s.prnu_pct, Closed(0.0, 10.0), "percent"),
    rule("dsnu_e", |s| s.dsnu_e, NonNegative, ""),
    rule(
        "hot_pixel_fraction",
        |s| s.hot_pixel_fraction,
        Closed(0.0, 0.01),
        "a share of the pixels",
    ),
    rule(
        "hot_pixel_mean_dn",
        |s| s.hot_pixel_mean_dn,
        NonNegative,
        "",
    ),
    rule(
        "stuck_pixel_fraction",
        |s| s.stuck_pixel_fraction,
        Closed(0.0, 0.01),
        "a share of the pixels",
    ),
    rule(
        "stuck_pixel_dn",
        |s| s.stuck_pixel_dn,
        Closed(0.0, 255.0),
        "an 8-bit level",
    ),
    rule(
        "blooming",
        |s| s.blooming,
        Closed(0.0, 1.0),
        "a share of the charge above the full well",
    ),
];

const DEFECT: &[Rule<DefectConfig>] = &[rule(
    "level_dn",
    |d| d.level_dn,
    Closed(0.0, 255.0),
    "an 8-bit level",
)];

const OPTICS: &[Rule<OpticsConfig>] = &[
    rule("core_sigma_px", |o| o.core_sigma_px, Positive, ""),
    rule("halo_sigma_px", |o| o.halo_sigma_px, Positive, ""),
    rule("glare_alpha_px", |o| o.glare_alpha_px, Positive, ""),
    rule(
        "extinction_per_km",
        |o| o.extinction_per_km,
        NonNegative,
        "",
    ),
];

const LED: &[Rule<LedConfig>] = &[
    rule("pitch_m", |l| l.pitch_m, Positive, ""),
    rule("group_radius_m", |l| l.group_radius_m, NonNegative, ""),
    rule(
        "group_intensity_w_sr",
        |l| l.group_intensity_w_sr,
        NonNegative,
        "",
    ),
    rule(
        "half_angle_deg",
        |l| l.half_angle_deg,
        Open(0.0, 90.0),
        "degrees off the axis",
    ),
];

const BEACON: &[Rule<BeaconConfig>] = &[
    rule("phase_ms", |b| b.phase_ms, NonNegative, ""),
    rule(
        "clock_ppm",
        |b| b.clock_ppm,
        AbsBelow(100_000.0),
        "parts per million",
    ),
    rule("brightness", |b| b.brightness, NonNegative, ""),
    rule("bit_period_ms", |b| b.bit_period_ms, Positive, ""),
    rule(
        "clock_offset_pct",
        |b| b.clock_offset_pct,
        AbsAtMost(20.0),
        "percent",
    ),
    rule(
        "clock_drift_ppm_per_s",
        |b| b.clock_drift_ppm_per_s,
        Finite,
        "",
    ),
];

const OCCLUDER: &[Rule<OccluderConfig>] = &[
    rule("start_s_m", |o| o.start_s_m, Finite, ""),
    rule("lane_offset_m", |o| o.lane_offset_m, Finite, ""),
    rule("length_m", |o| o.length_m, Positive, ""),
    rule("width_m", |o| o.width_m, Positive, ""),
    rule("height_m", |o| o.height_m, Positive, ""),
];

const TRAJECTORY: &[Rule<TrajectoryConfig>] = &[
    rule("start_s_m", |t| t.start_s_m, Finite, ""),
    rule("lane_offset_m", |t| t.lane_offset_m, Finite, ""),
];

const VIBRATION: &[Rule<VibrationConfig>] = &[
    rule(
        "pitch_rms_deg_idle",
        |v| v.pitch_rms_deg_idle,
        NonNegative,
        "",
    ),
    rule(
        "pitch_rms_deg_at_ref",
        |v| v.pitch_rms_deg_at_ref,
        NonNegative,
        "",
    ),
    rule("yaw_rms_deg_idle", |v| v.yaw_rms_deg_idle, NonNegative, ""),
    rule(
        "yaw_rms_deg_at_ref",
        |v| v.yaw_rms_deg_at_ref,
        NonNegative,
        "",
    ),
    rule("ref_speed_mps", |v| v.ref_speed_mps, Positive, ""),
];

const SCENE: &[Rule<SceneConfig>] = &[
    rule("sky_radiance", |s| s.sky_radiance, NonNegative, ""),
    rule("ground_radiance", |s| s.ground_radiance, NonNegative, ""),
    rule(
        "texture_contrast",
        |s| s.texture_contrast,
        Closed(0.0, 1.5),
        "",
    ),
];

const SUN: &[Rule<SunConfig>] = &[
    rule("azimuth_deg", |s| s.azimuth_deg, Finite, ""),
    rule("elevation_deg", |s| s.elevation_deg, Finite, ""),
    rule("disc_radius_deg", |s| s.disc_radius_deg, Positive, ""),
    rule("radiance", |s| s.radiance, NonNegative, ""),
    rule("glare_radius_deg", |s| s.glare_radius_deg, Positive, ""),
    rule("glare_level", |s| s.glare_level, NonNegative, ""),
];

const GLINTS: &[Rule<GlintConfig>] = &[
    rule("min_size_m", |g| g.min_size_m, Positive, ""),
    rule("max_size_m", |g| g.max_size_m, Positive, ""),
    rule("min_radiance", |g| g.min_radiance, NonNegative, ""),
    rule("max_radiance", |g| g.max_radiance, NonNegative, ""),
];

const STREET_LAMPS: &[Rule<StreetLampConfig>] = &[
    rule("first_s_m", |l| l.first_s_m, Finite, ""),
    rule("spacing_m", |l| l.spacing_m, NonNegative, "0: no lamps"),
    rule("lateral_m", |l| l.lateral_m, Finite, ""),
    rule("height_m", |l| l.height_m, Finite, ""),
    rule("intensity_w_sr", |l| l.intensity_w_sr, NonNegative, ""),
    rule("size_m", |l| l.size_m, NonNegative, ""),
];

const HEADLIGHTS: &[Rule<HeadlightConfig>] = &[
    rule(
        "count",
        |h| h.count as f64,
        Closed(0.0, 10_000.0),
        "vehicles",
    ),
    rule("speed_mps", |h| h.speed_mps, NonNegative, ""),
    rule("lane_offset_m", |h| h.lane_offset_m, Finite, ""),
    rule("intensity_w_sr", |h| h.intensity_w_sr, NonNegative, ""),
    rule(
        "half_angle_deg",
        |h| h.half_angle_deg,
        Open(0.0, 90.0),
        "degrees off the axis",
    ),
];

const CAR_GLINTS: &[Rule<CarGlintConfig>] = &[
    rule("cars", |g| g.cars as f64, Closed(0.0, 10_000.0), ""),
    rule("per_car", |g| g.per_car as f64, Closed(0.0, 100.0), ""),
    rule("mean_gap_s", |g| g.mean_gap_s, Closed(1e-3, 1e4), ""),
];
const CAR_GLINT_RANGES: &[PairRule<CarGlintConfig>] = &[
    range("intensity_w_sr", |g| g.intensity_w_sr, 1e-6, 1e4),
    range("flash_s", |g| g.flash_s, 1e-4, 10.0),
];

const DAY_HEADLIGHTS: &[Rule<DayHeadlightConfig>] = &[
    rule(
        "count",
        |h| h.count as f64,
        Closed(0.0, 10_000.0),
        "vehicles",
    ),
    rule("halogen_share", |h| h.halogen_share, Closed(0.0, 1.0), ""),
    rule(
        "half_angle_deg",
        |h| h.half_angle_deg,
        Open(0.0, 90.0),
        "degrees off the axis",
    ),
];
const DAY_HEADLIGHT_RANGES: &[PairRule<DayHeadlightConfig>] = &[
    range("halogen_w_sr", |h| h.halogen_w_sr, 1e-6, 1e4),
    range("led_w_sr", |h| h.led_w_sr, 1e-6, 1e4),
];

const SIGNS: &[Rule<SignConfig>] = &[
    rule("per_km", |s| s.per_km, Closed(0.0, 1000.0), ""),
    rule("retro_per_sr", |s| s.retro_per_sr, Closed(0.0, 1e4), ""),
    rule(
        "ego_headlight_w_sr",
        |s| s.ego_headlight_w_sr,
        Closed(0.0, 1e4),
        "",
    ),
];
const SIGN_RANGES: &[PairRule<SignConfig>] = &[
    range("size_m", |s| s.size_m, 0.01, 20.0),
    range("radiance", |s| s.radiance, 1e-6, 1e6),
    range("lateral_m", |s| s.lateral_m, 0.0, 1000.0),
    range("height_m", |s| s.height_m, 0.0, 100.0),
];

const FOLIAGE: &[Rule<FoliageConfig>] = &[
    rule("per_km", |f| f.per_km, Closed(0.0, 1000.0), ""),
    rule(
        "sunlit_radiance",
        |f| f.sunlit_radiance,
        Closed(0.0, 1e6),
        "",
    ),
    rule(
        "shaded_radiance",
        |f| f.shaded_radiance,
        Closed(0.0, 1e6),
        "",
    ),
    rule("leaf_m", |f| f.leaf_m, Closed(0.005, 1.0), ""),
    rule("sway_m", |f| f.sway_m, Closed(0.0, 5.0), ""),
    rule("sparkle_share", |f| f.sparkle_share, Closed(0.0, 1.0), ""),
    rule(
        "sparkle_radiance",
        |f| f.sparkle_radiance,
        Closed(0.0, 1e7),
        "",
    ),
];
const FOLIAGE_RANGES: &[PairRule<FoliageConfig>] = &[
    range("crown_m", |f| f.crown_m, 0.1, 20.0),
    range("lateral_m", |f| f.lateral_m, 0.0, 1000.0),
    range("sway_hz", |f| f.sway_hz, 0.0, 100.0),
    range("flutter_hz", |f| f.flutter_hz, 0.0, 100.0),
];

const RATE: Allowed = LeftOpen(0.0, 10_000.0);

const ODOMETRY: &[Rule<OdometryConfig>] = &[
    rule("rate_hz", |o| o.rate_hz, RATE, "a rate in Hz"),
    rule(
        "scale_error",
        |o| o.scale_error,
        AbsBelow(0.5),
        "a share of the distance",
    ),
    rule("yaw_rate_bias_rad_s", |o| o.yaw_rate_bias_rad_s, Finite, ""),
    rule("speed_noise_mps", |o| o.speed_noise_mps, NonNegative, ""),
    rule(
        "yaw_rate_noise_rad_s",
        |o| o.yaw_rate_noise_rad_s,
        NonNegative,
        "",
    ),
];

const IMU: &[Rule<ImuConfig>] = &[
    rule("rate_hz", |i| i.rate_hz, RATE, "a rate in Hz"),
    rule("gyro_noise_rad_s", |i| i.gyro_noise_rad_s, NonNegative, ""),
    rule("gyro_bias_rad_s", |i| i.gyro_bias_rad_s, NonNegative, ""),
    rule("accel_noise_mps2", |i| i.accel_noise_mps2, NonNegative, ""),
    rule("accel_bias_mps2", |i| i.accel_bias_mps2, NonNegative, ""),
];

const GNSS: &[Rule<GnssConfig>] = &[
    rule("rate_hz", |g| g.rate_hz, RATE, "a rate in Hz"),
    rule("noise_m", |g| g.noise_m, NonNegative, ""),
    rule("wander_m", |g| g.wander_m, NonNegative, ""),
    rule("vertical_factor", |g| g.vertical_factor, NonNegative, ""),
    rule("wander_time_s", |g| g.wander_time_s, Positive, ""),
    rule(
        "origin_lat_deg",
        |g| g.origin_lat_deg,
        AbsAtMost(89.0),
        "degrees",
    ),
    rule(
        "origin_lon_deg",
        |g| g.origin_lon_deg,
        AbsAtMost(180.0),
        "degrees",
    ),
    rule("origin_alt_m", |g| g.origin_alt_m, Finite, ""),
];

/// Checks every field of the scenario; the first bad one is the error.
pub(crate) fn scenario(sc: &Scenario) -> Result<(), SimError> {
    camera(&sc.camera)?;
    sensor(sc)?;
    optics(sc)?;
    check("led", &sc.led, LED)?;
    Positive.check(|| "duration_s".into(), sc.duration_s, "seconds")?;
    if sc.duration_s * sc.camera.fps > 10_000_000.0 {
        return Err(SimError::invalid(
            "duration_s",
            sc.duration_s,
            "gives more than 10 million frames",
        ));
    }
    for (k, b) in sc.beacons.iter().enumerate() {
        beacon(&format!("beacons[{k}]"), b, sc.duration_s)?;
    }
    for (k, o) in sc.occluders.iter().enumerate() {
        let prefix = format!("occluders[{k}]");
        check(&prefix, o, OCCLUDER)?;
        speed(&format!("{prefix}.speed"), &o.speed, true)?;
        if let Some(w) = o.active_s {
            each(&format!("{prefix}.active_s"), w, Finite)?;
        }
    }
    check("sensors.odometry", &sc.sensors.odometry, ODOMETRY)?;
    check("sensors.imu", &sc.sensors.imu, IMU)?;
    check("sensors.gnss", &sc.sensors.gnss, GNSS)?;
    for (k, seg) in sc.road.segments.iter().enumerate() {
        let (len, radius) = match *seg {
            RoadSegment::Straight { length_m } => (length_m, 1.0),
            RoadSegment::Arc { length_m, radius_m } => (length_m, radius_m),
        };
        Positive.check(|| format!("road.segments[{k}].length_m"), len, "")?;
        AbsAtLeast(1.0).check(
            || format!("road.segments[{k}].radius_m"),
            radius,
            "metres, signed: positive turns left",
        )?;
    }
    check("trajectory", &sc.trajectory, TRAJECTORY)?;
    speed("trajectory.speed", &sc.trajectory.speed, false)?;
    check("vibration", &sc.vibration, VIBRATION)?;
    for (k, &f) in sc.vibration.frequencies_hz.iter().enumerate() {
        NonNegative.check(|| format!("vibration.frequencies_hz[{k}]"), f, "")?;
    }
    scene(&sc.scene)
}

/// Both elements of `pair` (named `field[0]`, `field[1]`).
fn each(field: &str, pair: [f64; 2], allowed: Allowed) -> Result<(), SimError> {
    for (k, &v) in pair.iter().enumerate() {
        allowed.check(|| format!("{field}[{k}]"), v, "")?;
    }
    Ok(())
}

fn camera(c: &CameraConfig) -> Result<(), SimError> {
    check("camera", c, CAMERA)?;
    if c.exposure_us * 1e-6 > 1.0 / c.fps {
        return Err(SimError::invalid(
            "camera.exposure_us",
            c.exposure_us,
            "is longer than a frame",
        ));
    }
    if let Some(p) = c.principal_point {
        each("camera.principal_point", p, Finite)?;
    }
    if c.line_time_us * f64::from(c.height) > 1e6 / c.fps {
        return Err(SimError::invalid(
            "camera.line_time_us",
            c.line_time_us,
            "reads the rows out more slowly than the frame rate allows (height x line time > frame period)",
        ));
    }
    check("camera.mount", &c.mount, MOUNT)
}

fn sensor(sc: &Scenario) -> Result<(), SimError> {
    let s = &sc.sensor;
    check("sensor", s, SENSOR)?;
    if let Some(qe) = s.quantum_efficiency {
        LeftOpen(0.0, 1.0).check(|| "sensor.quantum_efficiency".into(), qe, "")?;
    }
    // The fixed offsets are held in eighths of a DN within +-16 DN: 4 sigma must fit.
    if 4.0 * s.dsnu_e * s.gain_dn_per_e > 15.0 {
        return Err(SimError::invalid(
            "sensor.dsnu_e",
            s.dsnu_e,
            "must be >= 0 with 4 x dsnu_e x gain_dn_per_e <= 15 DN",
        ));
    }
    for (k, d) in s.defects.iter().enumerate() {
        let prefix = format!("sensor.defects[{k}]");
        check(&prefix, d, DEFECT)?;
        match (d.pixel, d.near_beacon) {
            (Some(_), None) => {}
            (None, Some(b)) => {
                if b >= sc.beacons.len() {
                    return Err(SimError::invalid(
                        format!("{prefix}.near_beacon"),
                        b,
                        "is not the index of a beacon",
                    ));
                }
                each(&format!("{prefix}.offset_px"), d.offset_px, Finite)?;
            }
            _ => {
                return Err(SimError::invalid(
                    prefix,
                    "pixel/near_beacon",
                    "give exactly one of `pixel` and `near_beacon`",
                ))
            }
        }
    }
    Ok(())
}

fn optics(sc: &Scenario) -> Result<(), SimError> {
    let o = &sc.optics;
    check("optics", o, OPTICS)?;
    let wsum = o.halo_weight + o.glare_weight;
    if !(o.halo_weight >= 0.0 && o.glare_weight >= 0.0 && wsum < 1.0) {
        return Err(SimError::invalid(
            "optics.halo_weight",
            o.halo_weight,
            "halo and glare weights must be >= 0 with a sum below 1",
        ));
    }
    match o.psf {
        PsfKind::Gaussian => {}
        PsfKind::Airy { obstruction } => {
            HalfOpen(0.0, 0.95).check(
                || "optics.psf.obstruction".into(),
                obstruction,
                "a share of the aperture radius",
            )?;
            let ln = crate::optics::airy_lambda_n_px(&sc.camera);
            if !(0.2..=20.0).contains(&ln) {
                return Err(SimError::invalid(
                    "optics.psf",
                    format!("{ln:.3} px"),
                    "the Airy scale camera.wavelength_nm x camera.f_number / camera.pixel_pitch_um must be within 0.2..=20 px",
                ));
            }
        }
        PsfKind::Defocus {
            radius_px,
            sigma_px,
        } => {
            Closed(0.1, 50.0).check(|| "optics.psf.radius_px".into(), radius_px, "")?;
            Closed(0.0, 10.0).check(|| "optics.psf.sigma_px".into(), sigma_px, "")?;
        }
    }
    Ok(())
}

fn beacon(prefix: &str, b: &BeaconConfig, duration_s: f64) -> Result<(), SimError> {
    for (j, &p) in b.position.iter().enumerate() {
        Finite.check(|| format!("{prefix}.position[{j}]"), p, "")?;
    }
    if let Some(y) = b.facing_yaw_deg {
        Finite.check(|| format!("{prefix}.facing_yaw_deg"), y, "")?;
    }
    check(prefix, b, BEACON)?;
    // The rate error must stay well away from a stopped or reversed clock.
    let end = b.clock_ppm + 1e4 * b.clock_offset_pct + b.clock_drift_ppm_per_s * duration_s;
    if end.abs() >= 300_000.0 {
        return Err(SimError::invalid(
            format!("{prefix}.clock_drift_ppm_per_s"),
            b.clock_drift_ppm_per_s,
            "drives the clock error beyond +-30 % within the run",
        ));
    }
    for (j, w) in b.hidden_s.iter().enumerate() {
        each(&format!("{prefix}.hidden_s[{j}]"), *w, Finite)?;
        if w[1] < w[0] {
            return Err(SimError::invalid(
                format!("{prefix}.hidden_s[{j}][1]"),
                w[1],
                "ends before the window starts",
            ));
        }
    }
    Ok(())
}

/// Checks a speed profile; `signed` allows negative speeds (oncoming traffic).
fn speed(field: &str, speed: &SpeedProfile, signed: bool) -> Result<(), SimError> {
    let speed_rule = if signed { Finite } else { NonNegative };
    match speed {
        SpeedProfile::Constant { speed_mps } => {
            speed_rule.check(|| format!("{field}.speed_mps"), *speed_mps, "m/s")?;
        }
        SpeedProfile::Accelerate {
            start_mps,
            accel_mps2,
            max_mps,
        } => {
            speed_rule.check(|| format!("{field}.start_mps"), *start_mps, "m/s")?;
            NonNegative.check(|| format!("{field}.accel_mps2"), *accel_mps2, "m/s^2")?;
            speed_rule.check(|| format!("{field}.max_mps"), *max_mps, "m/s")?;
        }
        SpeedProfile::Points { points } => {
            let mut prev = f64::NEG_INFINITY;
            for (k, p) in points.iter().enumerate() {
                Finite.check(|| format!("{field}.points[{k}][0]"), p[0], "seconds")?;
                speed_rule.check(|| format!("{field}.points[{k}][1]"), p[1], "m/s")?;
                if p[0] <= prev {
                    return Err(SimError::invalid(
                        format!("{field}.points[{k}][0]"),
                        p[0],
                        "times must increase",
                    ));
                }
                prev = p[0];
            }
        }
    }
    Ok(())
}

fn scene(s: &SceneConfig) -> Result<(), SimError> {
    check("scene", s, SCENE)?;
    if let Some(sun) = &s.sun {
        check("scene.sun", sun, SUN)?;
    }
    check("scene.glints", &s.glints, GLINTS)?;
    if s.glints.static_count + s.glints.moving_count > 100_000 {
        return Err(SimError::invalid(
            "scene.glints.static_count",
            s.glints.static_count,
            "too many glints (limit 100000)",
        ));
    }
    if let Some(l) = &s.street_lamps {
        check("scene.street_lamps", l, STREET_LAMPS)?;
        if l.spacing_m > 0.0 && l.spacing_m < 1.0 {
            return Err(SimError::invalid(
                "scene.street_lamps.spacing_m",
                l.spacing_m,
                "must be 0 (none) or >= 1",
            ));
        }
    }
    if let Some(g) = &s.car_glints {
        check("scene.car_glints", g, CAR_GLINTS)?;
        check_pairs("scene.car_glints", g, CAR_GLINT_RANGES)?;
    }
    if let Some(h) = &s.day_headlights {
        check("scene.day_headlights", h, DAY_HEADLIGHTS)?;
        check_pairs("scene.day_headlights", h, DAY_HEADLIGHT_RANGES)?;
    }
    if let Some(sg) = &s.signs {
        check("scene.signs", sg, SIGNS)?;
        check_pairs("scene.signs", sg, SIGN_RANGES)?;
    }
    if let Some(f) = &s.foliage {
        check("scene.foliage", f, FOLIAGE)?;
        check_pairs("scene.foliage", f, FOLIAGE_RANGES)?;
    }
    check("scene.headlights", &s.headlights, HEADLIGHTS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Lighting, Simulator};

    fn error_of(edit: impl FnOnce(&mut Scenario)) -> SimError {
        let mut sc = Scenario::drive(Lighting::Day);
        edit(&mut sc);
        scenario(&sc).unwrap_err()
    }

    #[test]
    fn every_kind_rejects_non_finite_values_and_keeps_its_ends() {
        let kinds = [
            Finite,
            Positive,
            NonNegative,
            Closed(0.0, 1.0),
            Open(0.0, 1.0),
            HalfOpen(0.0, 1.0),
            LeftOpen(0.0, 1.0),
            AbsBelow(1.0),
            AbsAtMost(1.0),
            AbsAtLeast(1.0),
        ];
        for k in kinds {
            for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                assert!(!k.admits(v), "{k:?} admits {v}");
            }
        }
        let ends = |k: Allowed| (k.admits(0.0), k.admits(1.0));
        assert_eq!(ends(Closed(0.0, 1.0)), (true, true));
        assert_eq!(ends(Open(0.0, 1.0)), (false, false));
        assert_eq!(ends(HalfOpen(0.0, 1.0)), (true, false));
        assert_eq!(ends(LeftOpen(0.0, 1.0)), (false, true));
        assert_eq!(
            (ends(Positive), ends(NonNegative)),
            ((false, true), (true, true))
        );
        assert!(!AbsBelow(1.0).admits(-1.0) && AbsAtMost(1.0).admits(-1.0));
        assert!(AbsAtLeast(1.0).admits(-1.0) && !AbsAtLeast(1.0).admits(0.5));
    }

    #[test]
    fn a_bad_number_is_named_with_its_value_and_the_values_allowed() {
        let e = error_of(|sc| sc.sensors.gnss.origin_lat_deg = 95.0);
        match &e {
            SimError::OutOfRange { field, value, .. } => {
                assert_eq!(
                    (field.as_str(), *value),
                    ("sensors.gnss.origin_lat_deg", 95.0)
                );
            }
            other => panic!("{other}"),
        }
        assert_eq!(
            e.to_string(),
            "scenario field `sensors.gnss.origin_lat_deg` = 95: must be within +-89 (degrees)"
        );
        let e = error_of(|sc| sc.camera.fps = 0.0).to_string();
        assert!(
            e.contains("`camera.fps` = 0: must be a positive number"),
            "{e}"
        );
        let e = error_of(|sc| sc.beacons[2].clock_offset_pct = -25.0).to_string();
        assert!(
            e.contains("`beacons[2].clock_offset_pct` = -25: must be within +-20"),
            "{e}"
        );
        let e = error_of(|sc| {
            sc.road.segments = vec![RoadSegment::Arc {
                length_m: 10.0,
                radius_m: 0.5,
            }]
        })
        .to_string();
        assert!(e.contains("`road.segments[0].radius_m` = 0.5"), "{e}");
        let e = error_of(|sc| sc.scene.headlights.count = 20_000).to_string();
        assert!(
            e.contains("`scene.headlights.count` = 20000: must be within 0 ..= 10000"),
            "{e}"
        );
        let e = error_of(|sc| {
            sc.trajectory.speed = SpeedProfile::Points {
                points: vec![[0.0, 1.0], [0.0, 2.0]],
            }
        })
        .to_string();
        assert!(
            e.contains("`trajectory.speed.points[1][0]` = 0: times must increase"),
            "{e}"
        );
    }

    #[test]
    fn the_presets_and_every_stress_case_pass() {
        for l in [Lighting::Day, Lighting::Night] {
            for sc in [
                Scenario::standstill(40.0, 10.0, l),
                Scenario::drive(l),
                Scenario::street(l),
                Scenario::street_hard(l),
            ] {
                scenario(&sc).unwrap();
            }
        }
        for case in crate::stress::cases() {
            scenario(&case.scenario).unwrap_or_else(|e| panic!("{}: {e}", case.name));
        }
        // And the simulator runs the same checks.
        let mut sc = Scenario::drive(Lighting::Night);
        sc.led.half_angle_deg = 90.0;
        let e = Simulator::new(sc, 1).unwrap_err().to_string();
        assert!(e.contains("`led.half_angle_deg` = 90"), "{e}");
    }
}
