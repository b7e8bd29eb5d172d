//! The scene around the beacons: background radiance with texture, the sun, glints, street
//! lamps and oncoming headlights, laid out once from the seed.

use crate::rng::{mix64, SplitMix};
use crate::road::{Motion, Road};
use crate::scenario::{SceneConfig, TrajectoryConfig};

/// Side of the square background texture (a power of two).
pub const TEX_SIZE: usize = 2048;
/// Texture value for a multiplier of 1.
pub const TEX_ONE: u32 = 100;
/// Rows of the row profile above and below the horizon.
pub const PROFILE_HALF: i32 = 4096;

/// Background radiance: a row profile relative to the horizon (sky, treeline, ground) times a
/// world-fixed low-frequency texture, in mean electrons per pixel.
#[derive(Debug, Clone)]
pub struct Background {
    /// Mean electrons by row offset from the horizon, index `y_rel + PROFILE_HALF`.
    pub profile_e: Vec<f64>,
    /// Texture multipliers in units of `1 / TEX_ONE`, row-major `TEX_SIZE x TEX_SIZE`.
    pub texture: Vec<u8>,
    /// Largest texture value.
    pub texture_max: u8,
}

impl Background {
    /// Lays out the background for radiances already converted to electrons per pixel.
    pub fn new(sky_e: f64, ground_e: f64, contrast: f64, seed: u64) -> Background {
        let profile_e = (-PROFILE_HALF..PROFILE_HALF)
            .map(|y| {
                let y = f64::from(y);
                // Treeline and buildings in the 30 rows above the horizon are darker than
                // the sky; the ground brightens a little towards the bottom (nearer road).
                let treeline = 0.75 * ground_e;
                let sky_mix = ((-y - 30.0) / 15.0).clamp(0.0, 1.0);
                let above = treeline + (sky_e - treeline) * sky_mix;
                let below = ground_e * (0.85 + 0.3 * (y / 600.0).clamp(0.0, 1.0));
                let ground_mix = (y / 4.0 + 0.5).clamp(0.0, 1.0);
                above + (below - above) * ground_mix
            })
            .collect();
        let texture = value_noise_texture(seed, contrast);
        let texture_max = texture.iter().copied().max().unwrap_or(TEX_ONE as u8);
        Background {
            profile_e,
            texture,
            texture_max,
        }
    }

    /// Largest mean electrons anywhere.
    pub fn max_e(&self) -> f64 {
        self.profile_e.iter().copied().fold(0.0, f64::max) * f64::from(self.texture_max)
            / f64::from(TEX_ONE)
    }
}

/// Multi-octave value noise (periods 512, 128, 32 px) as multipliers `1 + contrast * n`,
/// `n` in about `[-1, 1]`, tiling seamlessly.
fn value_noise_texture(seed: u64, contrast: f64) -> Vec<u8> {
    let n = TEX_SIZE;
    let mut acc = vec![0f32; n * n];
    let octaves = [(512usize, 0.6f32), (128, 0.3), (32, 0.15)];
    for (k, &(period, amp)) in octaves.iter().enumerate() {
        let cells = n / period;
        let lattice = |cx: usize, cy: usize| -> f32 {
            let h = mix64(
                seed ^ ((k as u64) << 48) ^ ((cx % cells) as u64) << 24 ^ (cy % cells) as u64,
            );
            (h >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for y in 0..n {
            let (cy, fy) = (y / period, (y % period) as f32 / period as f32);
            let sy = fy * fy * (3.0 - 2.0 * fy);
            for cx in 0..cells {
                let (a, b) = (lattice(cx, cy), lattice(cx + 1, cy));
                let (c, d) = (lattice(cx, cy + 1), lattice(cx + 1, cy + 1));
                let top_l = a + (c - a) * sy;
                let top_r = b + (d - b) * sy;
                for i in 0..period {
                    let fx = i as f32 / period as f32;
                    let sx = fx * fx * (3.0 - 2.0 * fx);
                    acc[y * n + cx * period + i] += amp * (top_l + (top_r - top_l) * sx);
                }
            }
        }
    }
    acc.iter()
        .map(|&v| {
            let m = (1.0 + contrast as f32 * v / 1.05).clamp(0.2, 2.5);
            (m * TEX_ONE as f32).round() as u8
        })
        .collect()
}

/// One lobe of a glint's shape, in units of the glint size.
#[derive(Debug, Clone, Copy)]
pub struct Lobe {
    /// Offset of the lobe centre (right, up) in glint sizes.
    pub offset: [f64; 2],
    /// Semi-axes in glint sizes.
    pub axes: [f64; 2],
    /// Orientation in the image (rad).
    pub angle: f64,
}

/// A specular glint: a bright patch of random shape on a static object or a vehicle.
#[derive(Debug, Clone)]
pub struct Glint {
    /// Arc length (static) or offset on its vehicle (moving) along the road.
    pub s: f64,
    /// Lateral offset from the centreline (static) or from the vehicle centre.
    pub lateral: f64,
    /// Height above ground (m).
    pub height: f64,
    /// Size (m).
    pub size: f64,
    /// Peak radiance (W m^-2 sr^-1).
    pub radiance: f64,
    /// Shape.
    pub lobes: Vec<Lobe>,
    /// Glints appear and disappear as the view changes: intensity factor
    /// `max(0, cos(2 pi x / period + phase))^sharpness` of the viewer's (or the glint's)
    /// travel `x`; `None`: steady.
    pub twinkle: Option<(f64, f64, f64)>,
    /// Index of the vehicle it is on, if moving.
    pub vehicle: Option<usize>,
}

/// Another vehicle on the road.
#[derive(Debug, Clone, Copy)]
pub struct Vehicle {
    /// Time it enters (s).
    pub t_enter: f64,
    /// Arc length at `t_enter`.
    pub s_enter: f64,
    /// Signed speed along the road (negative: oncoming).
    pub speed: f64,
    /// Lateral offset of its lane centre.
    pub lane: f64,
    /// Whether its headlights are on.
    pub headlights: bool,
}

impl Vehicle {
    /// Arc length at `t`, `None` before it enters or once it has driven 600 m.
    pub fn s_at(&self, t: f64) -> Option<f64> {
        let dt = t - self.t_enter;
        (dt >= 0.0 && (self.speed * dt).abs() < 600.0).then_some(self.s_enter + self.speed * dt)
    }
}

/// A street lamp.
#[derive(Debug, Clone, Copy)]
pub struct Lamp {
    /// World position (m).
    pub position: [f64; 3],
}

/// Everything in the scene that is not a beacon, laid out from the seed.
#[derive(Debug, Clone, Default)]
pub struct Layout {
    /// Glints.
    pub glints: Vec<Glint>,
    /// Other vehicles.
    pub vehicles: Vec<Vehicle>,
    /// Street lamps.
    pub lamps: Vec<Lamp>,
}

impl Layout {
    /// Lays the scene out along the road covered by the trajectory.
    pub fn new(
        cfg: &SceneConfig,
        road: &Road,
        traj: &TrajectoryConfig,
        motion: &Motion,
        duration: f64,
        seed: u64,
    ) -> Layout {
        let mut rng = SplitMix::new(seed, 0x5ce7e);
        let s_start = traj.start_s_m;
        let s_end = s_start + motion.at(duration).1;
        let g = &cfg.glints;
        let glint = |rng: &mut SplitMix, s: f64, lateral: f64, height: f64| {
            let nlobes = 1 + rng.below(3) as usize;
            let lobes = (0..nlobes)
                .map(|k| {
                    let spread = if k == 0 { 0.0 } else { 0.6 };
                    Lobe {
                        offset: [rng.range(-spread, spread), rng.range(-spread, spread)],
                        axes: [rng.range(0.2, 0.6), rng.range(0.05, 0.3)],
                        angle: rng.range(0.0, std::f64::consts::PI),
                    }
                })
                .collect();
            let twinkle = (rng.unit() < 0.7).then(|| {
                (
                    rng.log_range(3.0, 40.0),
                    rng.range(0.0, std::f64::consts::TAU),
                    rng.range(2.0, 8.0),
                )
            });
            Glint {
                s,
                lateral,
                height,
                size: rng.log_range(
                    g.min_size_m.max(1e-3),
                    g.max_size_m.max(g.min_size_m.max(1e-3)),
                ),
                radiance: rng.log_range(
                    g.min_radiance.max(1e-6),
                    g.max_radiance.max(g.min_radiance.max(1e-6)),
                ),
                lobes,
                twinkle,
                vehicle: None,
            }
        };
        let mut glints = Vec::new();
        for _ in 0..g.static_count {
            let s = rng.range(s_start - 10.0, s_end + 250.0);
            let side = if rng.unit() < 0.5 { -1.0 } else { 1.0 };
            let lateral = side * rng.range(4.5, 30.0);
            let height = rng.range(0.2, 4.0);
            glints.push(glint(&mut rng, s, lateral, height));
        }
        let mut vehicles = Vec::new();
        for _ in 0..g.moving_count {
            let oncoming = rng.unit() < 0.6;
            let t_enter = rng.range(-10.0, duration.max(0.0));
            let s_cam = s_start + motion.at(t_enter.max(0.0)).1;
            let (speed, lane, s_enter) = if oncoming {
                (
                    -rng.range(8.0, 15.0),
                    rng.range(2.5, 4.5),
                    s_cam + rng.range(150.0, 300.0),
                )
            } else {
                (
                    rng.range(6.0, 12.0),
                    rng.range(-2.0, -1.5),
                    s_cam + rng.range(20.0, 150.0),
                )
            };
            vehicles.push(Vehicle {
                t_enter,
                s_enter,
                speed,
                lane,
                headlights: false,
            });
            let (along, across) = (rng.range(-2.0, 2.0), rng.range(-0.8, 0.8));
            let mut gl = glint(&mut rng, along, across, 0.0);
            gl.height = rng.range(0.4, 1.5);
            gl.size = gl.size.min(0.4);
            gl.vehicle = Some(vehicles.len() - 1);
            glints.push(gl);
        }
        let h = &cfg.headlights;
        for k in 0..h.count {
            // Spread the arrivals over the run, jittered.
            let t_enter = (k as f64 + rng.range(0.0, 1.0)) * duration / h.count.max(1) as f64 - 8.0;
            let s_cam = s_start + motion.at(t_enter.max(0.0)).1;
            vehicles.push(Vehicle {
                t_enter,
                s_enter: s_cam + rng.range(250.0, 400.0),
                speed: -h.speed_mps,
                lane: h.lane_offset_m,
                headlights: true,
            });
        }
        let mut lamps = Vec::new();
        if let Some(l) = &cfg.street_lamps {
            if l.spacing_m > 0.0 {
                let mut k = 0usize;
                loop {
                    let s = l.first_s_m + k as f64 * l.spacing_m;
                    if s > s_end + 600.0 || k > 100_000 {
                        break;
                    }
                    let side = if l.alternate && k % 2 == 1 { -1.0 } else { 1.0 };
                    let p = road.point(s, side * l.lateral_m);
                    lamps.push(Lamp {
                        position: [p[0], p[1], l.height_m],
                    });
                    k += 1;
                }
            }
        }
        Layout {
            glints,
            vehicles,
            lamps,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{RoadConfig, Scenario};

    #[test]
    fn texture_has_the_requested_contrast() {
        let bg = Background::new(10.0, 8.0, 0.35, 7);
        let t = &bg.texture;
        let mean = t.iter().map(|&v| f64::from(v)).sum::<f64>() / t.len() as f64;
        let sd = (t
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / t.len() as f64)
            .sqrt();
        assert!((mean - 100.0).abs() < 5.0, "{mean}");
        assert!(sd > 5.0 && sd < 35.0, "{sd}");
        let flat = Background::new(10.0, 8.0, 0.0, 7);
        assert!(flat.texture.iter().all(|&v| v == 100));
        // Sky above, ground below the horizon.
        assert!((bg.profile_e[(PROFILE_HALF - 200) as usize] - 10.0).abs() < 1e-9);
        assert!(bg.profile_e[(PROFILE_HALF + 100) as usize] < 8.0);
    }

    #[test]
    fn layout_is_deterministic_and_counts_match() {
        let sc = Scenario::drive(crate::Lighting::Day);
        let road = Road::new(&RoadConfig::default());
        let motion = Motion::new(&sc.trajectory.speed);
        let a = Layout::new(&sc.scene, &road, &sc.trajectory, &motion, sc.duration_s, 1);
        let b = Layout::new(&sc.scene, &road, &sc.trajectory, &motion, sc.duration_s, 1);
        assert_eq!(
            a.glints.len(),
            sc.scene.glints.static_count + sc.scene.glints.moving_count
        );
        assert_eq!(a.glints[3].s, b.glints[3].s);
        let c = Layout::new(&sc.scene, &road, &sc.trajectory, &motion, sc.duration_s, 2);
        assert_ne!(a.glints[3].s, c.glints[3].s);
    }
}
