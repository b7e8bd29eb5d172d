//! The simulator: camera pose per frame, beacons and distractors through the optics, the
//! sensor noise, and the ground truth beside every frame.

use std::cell::RefCell;

use beacon_core::{
    group_offset, symbol_at, unconfigured_symbol_at, Id, LineCode, Symbol, GRID,
    UNCONFIGURED_LOOP_BITS,
};
use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::clutter::{ClutterLayout, LeafShades, TreeView};
use crate::error::SimError;
use crate::lens::Lens;
use crate::occlusion::{blocked, PlacedBox};
use crate::optics::{emission, PointSource, Radiometry, Rect};
use crate::psf::Psf;
use crate::rng::{hash3, mix64, NormalTable, SplitMix, GOLDEN};
use crate::road::{Motion, Road};
use crate::scenario::{DefectKind, Scenario};
use crate::scenario::{StreetLampConfig, SunConfig};
use crate::scene::{Background, Glint, Lamp, Layout, Vehicle, PROFILE_HALF, TEX_SIZE};
use crate::sensor::{FixedPattern, LevelTables, Sensor, EXACT, LEVELS, LUT_SIZE};

mod background;
mod beacons;
mod day_clutter;
mod distractors;
mod geometry;
mod raster;
mod truth;

pub use truth::{BeaconTruth, ClutterKind, ClutterTruth, FrameTruth, Pose};

#[derive(Debug, Clone)]
struct BeaconModel {
    id: Id,
    id_str: String,
    code: LineCode,
    clock_scale: f64,
    /// Drift of the clock rate, in 1/ns per ns (`clock_drift_ppm_per_s * 1e-15`).
    clock_drift: f64,
    listed: bool,
    unconfigured: bool,
    /// Hidden windows in ns.
    hidden_ns: Vec<[f64; 2]>,
    position: Vector3<f64>,
    normal: Vector3<f64>,
    right: Vector3<f64>,
    up: Vector3<f64>,
    intensity: f64,
}

impl BeaconModel {
    /// The symbol it shows at its own time `t` (ns): its identifier's, or the unconfigured
    /// pattern of `beacon-core`.
    #[inline]
    fn symbol_at(&self, t: u64) -> Symbol {
        if self.unconfigured {
            unconfigured_symbol_at(&self.code, t)
        } else {
            symbol_at(&self.id, &self.code, t)
        }
    }

    /// The beacon's own clock (ns) at camera time `t_ns`: its rate error grows linearly with
    /// the drift.
    #[inline]
    fn local_ns(&self, t_ns: f64) -> f64 {
        t_ns * self.clock_scale + 0.5 * self.clock_drift * t_ns * t_ns
    }

    fn hidden_at(&self, t_ns: f64) -> bool {
        self.hidden_ns.iter().any(|w| t_ns >= w[0] && t_ns <= w[1])
    }

    /// Share of the camera-time interval `[ta, tb]` (ns) in which it shows symbol `1`.
    fn one_share(&self, ta: f64, tb: f64) -> f64 {
        let a = self.local_ns(ta).round().max(0.0) as u64;
        let b = self.local_ns(tb).round().max(0.0) as u64;
        if b <= a {
            return f64::from(u8::from(self.symbol_at(a) == Symbol::One));
        }
        let period = self.code.bit_period_ns.max(1);
        if (b - a) / period > 256 {
            // Many bits inside the exposure: the loop's average.
            return if self.unconfigured {
                0.5
            } else {
                f64::from(self.id.weight()) / f64::from(self.id.len())
            };
        }
        let (mut t, mut ones) = (a, 0u64);
        while t < b {
            let next = self.code.next_edge_after(t).min(b);
            if self.symbol_at(t) == Symbol::One {
                ones += next - t;
            }
            t = next;
        }
        ones as f64 / (b - a) as f64
    }
}

/// Where the background's horizon and texture lie for a band of rows.
#[derive(Debug, Clone, Copy, Default)]
struct RowGeom {
    /// Horizon row at column 0 and its slope per column.
    horizon0: f64,
    horizon_slope: f64,
    /// Texture column shift (world-fixed texture).
    tex_shift: i64,
}

/// Rows per band of the rolling-shutter background (one camera pose per band).
const ROW_BAND: usize = 16;

/// Largest image motion (px) of a beacon within one row band or one motion-blur sample.
const MOTION_STEP_PX: f64 = 0.1;

/// Per-frame camera geometry.
#[derive(Debug, Clone, Copy)]
struct FrameGeom {
    index: usize,
    t: f64,
    t_ns: u64,
    /// Camera time of this geometry in ns (`t_ns` unrounded).
    t_nsf: f64,
    vehicle: Pose,
    camera: Pose,
    centre: Vector3<f64>,
    world_to_body: Matrix3<f64>,
    /// Vehicle travel since t = 0 (m).
    travel: f64,
    /// The background's horizon and texture.
    bg: RowGeom,
}

#[derive(Debug, Clone, Copy)]
struct Ellipse {
    u: f64,
    v: f64,
    a: f64,
    b: f64,
    cos: f64,
    sin: f64,
    peak_e: f64,
    edge: f64,
}

#[derive(Debug, Clone, Copy)]
struct SunSpot {
    u: f64,
    v: f64,
    disc_px: f64,
    disc_e: f64,
    glare_e: f64,
    glare_px: f64,
}

#[derive(Debug, Clone, Copy)]
enum Kind {
    Points {
        start: usize,
        len: usize,
    },
    Ellipse(Ellipse),
    Sun(SunSpot),
    /// An opaque sign: its image corners and electrons per fully covered pixel.
    Sign {
        corners: [[f64; 2]; 4],
        e: f64,
    },
    /// A tree crown seen at one instant.
    Tree(TreeView),
}

impl Kind {
    /// Whether it hides the background behind it (drawn before the light added on top).
    fn is_surface(&self) -> bool {
        matches!(self, Kind::Sign { .. } | Kind::Tree(_))
    }
}

#[derive(Debug, Clone, Copy)]
struct Item {
    rect: Rect,
    kind: Kind,
    beacon: Option<usize>,
}

/// Reusable per-thread working memory of [`Simulator::render_into`] (no allocation per frame
/// once it has grown to the scene's needs).
#[derive(Debug, Default)]
pub struct Scratch {
    items: Vec<Item>,
    points: Vec<PointSource>,
    clusters: Vec<Rect>,
    acc: Vec<f32>,
    tmp: Vec<f32>,
    levels: Vec<u8>,
    /// Background geometry per band of [`ROW_BAND`] rows (rolling shutter only).
    bands: Vec<RowGeom>,
    /// Occluders placed at the instant being rendered.
    boxes: Vec<PlacedBox>,
    /// Blooming: charge carried along a column.
    carry: Vec<f32>,
    /// Clutter surfaces (signs, crowns) with their depths, to push farthest first.
    surfaces: Vec<(f64, Item)>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// Contribution (electrons) below which the sun's glare is not rendered.
const SUN_CUTOFF_E: f64 = 0.5;

/// A deterministic renderer of a scenario: frame `i` depends only on the scenario, the seed
/// and `i`.
#[derive(Debug)]
pub struct Simulator {
    scenario: Scenario,
    seed: u64,
    width: u32,
    height: u32,
    focal: f64,
    cx: f64,
    cy: f64,
    frames: usize,
    fps: f64,
    exposure_ns: f64,
    /// Rolling shutter: delay between rows (ns); 0 for a global shutter.
    line_time_ns: f64,
    /// Whether beacons and distractors take the timed path (rolling shutter, motion blur,
    /// occlusion); the default path renders exactly as before these existed.
    timed: bool,
    lens: Lens,
    vignetting: f64,
    extinction_per_m: f64,
    mount_t: Vector3<f64>,
    mount_r: Rotation3<f64>,
    road: Road,
    motion: Motion,
    /// The occluders' motions along the road.
    occluder_motion: Vec<Motion>,
    vib_phases: Vec<(f64, f64)>,
    beacons: Vec<BeaconModel>,
    radiometry: Radiometry,
    psf: Psf,
    sensor: Sensor,
    levels: LevelTables,
    /// The sensor's fixed patterns (PRNU, DSNU), if it has any.
    fpn: Option<FixedPattern>,
    normals: NormalTable,
    background: Background,
    /// Row profile in level units scaled for the texture product (see `render_background`).
    profile_q: Vec<u32>,
    hot_pixels: Vec<(u32, u8)>,
    /// Pixels that read a fixed value (applied after everything else).
    stuck_pixels: Vec<(u32, u8)>,
    /// Share of the charge above the full well that blooms along the column.
    blooming: f64,
    layout: Layout,
    /// The day clutter.
    clutter: ClutterLayout,
}

impl Simulator {
    /// Builds the simulator: validates the scenario, lays out the scene from the seed and
    /// precomputes the noise tables.
    pub fn new(scenario: Scenario, seed: u64) -> Result<Simulator, SimError> {
        crate::validate::scenario(&scenario)?;
        let cam = &scenario.camera;
        let (width, height) = (cam.width, cam.height);
        let [cx, cy] = cam.principal_point.unwrap_or([
            (f64::from(width) - 1.0) / 2.0,
            (f64::from(height) - 1.0) / 2.0,
        ]);
        let frames = (scenario.duration_s * cam.fps + 1e-9).floor() as usize;
        let road = Road::new(&scenario.road);
        let motion = Motion::new(&scenario.trajectory.speed);
        let m = &cam.mount;
        let mount_t = Vector3::new(m.forward_m, m.left_m, m.height_m);
        let mount_r = Rotation3::from_euler_angles(
            m.roll_deg.to_radians(),
            m.pitch_deg.to_radians(),
            m.yaw_deg.to_radians(),
        );
        let mut rng = SplitMix::new(seed, 0x7168);
        let vib_phases = scenario
            .vibration
            .frequencies_hz
            .iter()
            .map(|_| {
                (
                    rng.range(0.0, std::f64::consts::TAU),
                    rng.range(0.0, std::f64::consts::TAU),
                )
            })
            .collect();
        let beacons = beacon_models(&scenario, &road)?;
        let radiometry = match scenario.sensor.quantum_efficiency {
            Some(qe) => Radiometry::new(&crate::scenario::CameraConfig {
                quantum_efficiency: qe,
                ..cam.clone()
            }),
            None => Radiometry::new(cam),
        };
        let psf = Psf::new(&scenario.optics, cam);
        let exposure_s = cam.exposure_us * 1e-6;
        let sensor = Sensor::new(&scenario.sensor, exposure_s);
        let background = Background::new(
            scenario.scene.sky_radiance * radiometry.extended_e,
            scenario.scene.ground_radiance * radiometry.extended_e,
            scenario.scene.texture_contrast,
            mix64(seed ^ 0x7e47),
        );
        // A pixel's PRNU may lift the brightest background above its mean: headroom.
        let top_e = if scenario.sensor.prnu_pct > 0.0 {
            background.max_e() * (1.0 + 0.06 * scenario.sensor.prnu_pct)
        } else {
            background.max_e()
        };
        let levels = LevelTables::new(&sensor, top_e);
        let fpn = FixedPattern::new(
            &sensor,
            &levels,
            scenario.sensor.prnu_pct,
            scenario.sensor.dsnu_e,
            (width, height),
            seed,
        );
        // Fixed point: level = (profile_q * texture + 2^15) >> 16.
        let profile_q = background
            .profile_e
            .iter()
            .map(|&e| {
                (e / levels.step_e * 65536.0 / f64::from(crate::scene::TEX_ONE))
                    .round()
                    .max(0.0) as u32
            })
            .collect();
        let (hot_pixels, stuck_pixels) = random_defects(&scenario, seed);
        let lens = Lens::new(cam.focal_px, cx, cy, cam.distortion, width, height)?;
        let timed = cam.line_time_us > 0.0
            || cam.motion_blur
            || !scenario.occluders.is_empty()
            || scenario.beacons.iter().any(|b| !b.hidden_s.is_empty());
        let layout = Layout::new(
            &scenario.scene,
            &road,
            &scenario.trajectory,
            &motion,
            scenario.duration_s,
            seed,
        );
        let beacon_centres: Vec<Vector3<f64>> = beacons.iter().map(|b| b.position).collect();
        let clutter = ClutterLayout::new(
            &scenario.scene,
            &road,
            &scenario.trajectory,
            &motion,
            scenario.duration_s,
            seed,
            &beacon_centres,
        );
        let mut sim = Simulator {
            seed,
            width,
            height,
            focal: cam.focal_px,
            cx,
            cy,
            frames,
            fps: cam.fps,
            exposure_ns: exposure_s * 1e9,
            line_time_ns: cam.line_time_us * 1e3,
            timed,
            lens,
            vignetting: cam.vignetting_exponent,
            extinction_per_m: scenario.optics.extinction_per_km / 1000.0,
            mount_t,
            mount_r,
            road,
            motion,
            occluder_motion: scenario
                .occluders
                .iter()
                .map(|o| Motion::new(&o.speed))
                .collect(),
            vib_phases,
            beacons,
            radiometry,
            psf,
            sensor,
            levels,
            fpn,
            normals: NormalTable::new(),
            background,
            profile_q,
            hot_pixels,
            stuck_pixels,
            blooming: scenario.sensor.blooming,
            layout,
            clutter,
            scenario,
        };
        sim.place_defects()?;
        Ok(sim)
    }

    /// Adds the scenario's listed defect pixels (after the random ones, so that they win).
    fn place_defects(&mut self) -> Result<(), SimError> {
        let g0 = self.geometry(0);
        let mut placed = Vec::with_capacity(self.scenario.sensor.defects.len());
        for (k, d) in self.scenario.sensor.defects.iter().enumerate() {
            let [x, y] = match (d.pixel, d.near_beacon) {
                (Some(p), _) => p,
                (None, Some(b)) => {
                    let Some((u, v)) = self.beacon_centre(&g0, b) else {
                        return Err(SimError::invalid(
                            format!("sensor.defects[{k}].near_beacon"),
                            b,
                            "that beacon is not in front of the camera in frame 0",
                        ));
                    };
                    [
                        (u + d.offset_px[0]).round() as i64,
                        (v + d.offset_px[1]).round() as i64,
                    ]
                }
                // Rejected by the validation.
                (None, None) => continue,
            };
            if !(0..i64::from(self.width)).contains(&x) || !(0..i64::from(self.height)).contains(&y)
            {
                return Err(SimError::invalid(
                    format!("sensor.defects[{k}]"),
                    format!("[{x}, {y}]"),
                    "the pixel is outside the image",
                ));
            }
            let idx = (y as u64 * u64::from(self.width) + x as u64) as u32;
            placed.push((d.kind, idx, d.level_dn.round() as u8));
        }
        for (kind, idx, dn) in placed {
            match kind {
                DefectKind::Hot => self.hot_pixels.push((idx, dn)),
                DefectKind::Stuck => self.stuck_pixels.push((idx, dn)),
            }
        }
        Ok(())
    }

    /// The scenario being rendered.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Number of frames in the run.
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// Time of frame `i` (start of its exposure) in ns.
    pub fn frame_time_ns(&self, i: usize) -> u64 {
        (i as f64 * 1e9 / self.fps).round() as u64
    }

    /// The lens: intrinsics and distortion.
    pub fn lens(&self) -> &Lens {
        &self.lens
    }

    /// The vehicle and camera poses at camera time `t_ns` (vibration included).
    pub(crate) fn poses_at(&self, t_ns: f64) -> (Pose, Pose) {
        let g = self.geometry_at(0, t_ns, false);
        (g.vehicle, g.camera)
    }

    /// The radiometric conversion in use (electrons per W/sr at 1 m, per W m^-2 sr^-1).
    pub fn radiometry(&self) -> Radiometry {
        self.radiometry
    }

    /// Renders frame `i` into `buf` (`width * height` bytes, row-major, no padding) and
    /// returns its ground truth. Deterministic in `(seed, i)`: frames may be rendered on any
    /// thread in any order. Working memory is per thread and reused; the returned truth is a
    /// fresh value (use [`Simulator::render_into`] or [`Simulator::frames`] to reuse it too).
    ///
    /// # Panics
    /// If `buf.len() != width * height`.
    pub fn render(&self, i: usize, buf: &mut [u8]) -> FrameTruth {
        let mut truth = FrameTruth::default();
        SCRATCH.with(|s| self.render_into(i, buf, &mut truth, &mut s.borrow_mut()));
        truth
    }

    /// A stream of all frames that reuses one image buffer and one truth value.
    pub fn frames(&self) -> SimFrames<'_> {
        SimFrames {
            sim: self,
            next: 0,
            buf: vec![0; self.width as usize * self.height as usize],
            truth: FrameTruth::default(),
            scratch: Scratch::default(),
        }
    }

    /// Renders frame `i` into `buf`, filling `truth` (its vectors reused) and using `scratch`
    /// for working memory. Deterministic in `(seed, i)`.
    ///
    /// # Panics
    /// If `buf.len() != width * height`.
    pub fn render_into(
        &self,
        i: usize,
        buf: &mut [u8],
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let (w, h) = (self.width as usize, self.height as usize);
        assert_eq!(
            buf.len(),
            w * h,
            "frame buffer must hold width * height = {} bytes",
            w * h
        );
        let g = self.geometry(i);
        truth.frame = i;
        truth.t_ns = g.t_ns;
        truth.vehicle = g.vehicle;
        truth.camera = g.camera;
        truth.beacons.truncate(self.beacons.len());
        for (k, b) in self.beacons.iter().enumerate() {
            if truth.beacons.len() <= k {
                truth.beacons.push(BeaconTruth {
                    index: k,
                    id: b.id_str.clone(),
                    position: [0.0; 3],
                    distance_m: 0.0,
                    pixel: None,
                    in_view: false,
                    bit: None,
                    peak_dn: 0.0,
                    listed: b.listed,
                    unconfigured: b.unconfigured,
                    occluded: false,
                });
            } else if truth.beacons[k].id != b.id_str {
                truth.beacons[k].id.clone_from(&b.id_str);
            }
            let bt = &mut truth.beacons[k];
            bt.index = k;
            bt.listed = b.listed;
            bt.unconfigured = b.unconfigured;
            bt.occluded = false;
        }
        scratch.bands.clear();
        if self.line_time_ns > 0.0 {
            // One camera pose per band of rows, at the band's middle row.
            for band in 0..h.div_ceil(ROW_BAND) {
                let row = (band * ROW_BAND + ROW_BAND / 2).min(h - 1) as f64;
                let t = g.t_nsf + row * self.line_time_ns;
                scratch.bands.push(self.geometry_at(i, t, true).bg);
            }
        }
        self.render_background(&g, &scratch.bands, buf);
        scratch.items.clear();
        scratch.points.clear();
        if self.timed {
            self.collect_beacons_timed(&g, truth, scratch);
        } else {
            self.collect_beacons(&g, truth, scratch);
        }
        self.collect_distractors(&g, scratch);
        truth.clutter.clear();
        if !self.clutter.is_empty() {
            self.collect_clutter(&g, truth, scratch);
        }
        self.render_items(&g, buf, truth, scratch);
        for &(idx, dn) in &self.hot_pixels {
            let p = &mut buf[idx as usize];
            *p = p.saturating_add(dn);
        }
        for &(idx, dn) in &self.stuck_pixels {
            buf[idx as usize] = dn;
        }
    }
}

/// The beacons of the scenario as rendered: identifier, line code, clock, pose of the LED
/// square (facing back along the road unless `facing_yaw_deg` is given).
fn beacon_models(scenario: &Scenario, road: &Road) -> Result<Vec<BeaconModel>, SimError> {
    let mut beacons = Vec::with_capacity(scenario.beacons.len());
    for (k, b) in scenario.beacons.iter().enumerate() {
        let id = if b.unconfigured {
            // Only its length is used: the unconfigured loop of UNCONFIGURED_LOOP_BITS.
            unconfigured_loop()
        } else {
            Id::parse(&b.id).map_err(|source| SimError::BadId {
                index: k,
                id: b.id.clone(),
                source,
            })?
        };
        let position = Vector3::new(b.position[0], b.position[1], b.position[2]);
        let yaw = match b.facing_yaw_deg {
            Some(y) => y.to_radians(),
            None => {
                let s = road.project(position.x, position.y);
                let target = road.at(s - 50.0);
                (target.y - position.y).atan2(target.x - position.x)
            }
        };
        let normal = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
        let up = Vector3::z();
        let right = up.cross(&normal);
        let bit_period_ns = (b.bit_period_ms * 1e6).round().max(1.0) as u64;
        let loop_ns = bit_period_ns * u64::from(id.len());
        let phase_ns = ((b.phase_ms * 1e6).round() as u64) % loop_ns.max(1);
        beacons.push(BeaconModel {
            id_str: if b.unconfigured {
                b.id.clone()
            } else {
                id.to_string()
            },
            id,
            code: LineCode {
                bit_period_ns,
                phase_ns,
            },
            clock_scale: 1.0 + (b.clock_ppm + 1e4 * b.clock_offset_pct) * 1e-6,
            clock_drift: b.clock_drift_ppm_per_s * 1e-15,
            listed: b.listed && !b.unconfigured,
            unconfigured: b.unconfigured,
            hidden_ns: b
                .hidden_s
                .iter()
                .map(|w| [w[0] * 1e9, w[1] * 1e9])
                .collect(),
            position,
            normal,
            right,
            up,
            intensity: scenario.led.group_intensity_w_sr * b.brightness,
        });
    }
    Ok(beacons)
}

/// Defect pixels: (pixel index, DN) each.
type DefectPixels = Vec<(u32, u8)>;

/// The random hot and stuck pixels of the sensor.
fn random_defects(scenario: &Scenario, seed: u64) -> (DefectPixels, DefectPixels) {
    let (width, height) = (scenario.camera.width, scenario.camera.height);
    let n_hot = (f64::from(width) * f64::from(height) * scenario.sensor.hot_pixel_fraction).round()
        as usize;
    let mut hot_rng = SplitMix::new(seed, 0x407);
    let npix = u64::from(width) * u64::from(height);
    let hot_pixels = (0..n_hot)
        .map(|_| {
            let idx = hot_rng.below(npix) as u32;
            let dn = -scenario.sensor.hot_pixel_mean_dn * (1.0 - hot_rng.unit()).ln();
            (idx, dn.round().clamp(1.0, 255.0) as u8)
        })
        .collect();
    let n_stuck = (f64::from(width) * f64::from(height) * scenario.sensor.stuck_pixel_fraction)
        .round() as usize;
    let mut stuck_rng = SplitMix::new(seed, 0x57c4);
    let stuck_dn = scenario.sensor.stuck_pixel_dn.round() as u8;
    let stuck_pixels = (0..n_stuck)
        .map(|_| (stuck_rng.below(npix) as u32, stuck_dn))
        .collect();
    (hot_pixels, stuck_pixels)
}

/// A stand-in identifier as long as the unconfigured loop, for the loop phase of an
/// unconfigured beacon (what it shows comes from `unconfigured_symbol_at`).
fn unconfigured_loop() -> Id {
    Id::new(0b10, UNCONFIGURED_LOOP_BITS).expect("the 2-bit word 10 is aperiodic")
}

/// A stream of rendered frames that reuses one buffer (a lending iterator).
#[derive(Debug)]
pub struct SimFrames<'a> {
    sim: &'a Simulator,
    next: usize,
    buf: Vec<u8>,
    truth: FrameTruth,
    scratch: Scratch,
}

impl SimFrames<'_> {
    /// The next frame and its truth, `None` after the last.
    #[allow(clippy::should_implement_trait)]
    pub fn next_frame(&mut self) -> Option<(&FrameTruth, &[u8])> {
        if self.next >= self.sim.frames {
            return None;
        }
        self.sim
            .render_into(self.next, &mut self.buf, &mut self.truth, &mut self.scratch);
        self.next += 1;
        Some((&self.truth, &self.buf))
    }

    /// Index of the frame the next call renders.
    pub fn position(&self) -> usize {
        self.next
    }

    /// Frames left.
    pub fn remaining(&self) -> usize {
        self.sim.frames - self.next
    }
}

#[cfg(test)]
mod tests;
