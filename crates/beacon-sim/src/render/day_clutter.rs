//! The day clutter in the image: car glints, headlights by day, signs and tree crowns.

use super::*;
use crate::scenario::{DayHeadlightConfig, FoliageConfig, SignConfig};

impl Simulator {
    /// The day clutter as the camera at `g0` sees it: car glints and lamps as point
    /// sources, signs and crowns as surfaces (farthest first); each listed in the truth.
    pub(super) fn collect_clutter(
        &self,
        g0: &FrameGeom,
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let scene = &self.scenario.scene;
        self.collect_car_glints(g0, truth, scratch);
        if let Some(cfg) = &scene.day_headlights {
            self.collect_day_headlights(cfg, g0, truth, scratch);
        }
        scratch.surfaces.clear();
        if let Some(cfg) = &scene.signs {
            self.collect_signs(cfg, g0, truth, scratch);
        }
        if let Some(cfg) = &scene.foliage {
            self.collect_trees(cfg, g0, truth, scratch);
        }
        scratch
            .surfaces
            .sort_by(|a, b| b.0.partial_cmp(&a.0).unwrap_or(std::cmp::Ordering::Equal));
        let Scratch {
            items, surfaces, ..
        } = scratch;
        items.extend(surfaces.iter().map(|(_, it)| *it));
    }

    /// Whether a disc of radius `r` px about `(u, v)` reaches into the image.
    fn inside_margin(&self, u: f64, v: f64, r: f64) -> bool {
        u > -r - 0.5
            && v > -r - 0.5
            && u < f64::from(self.width) - 0.5 + r
            && v < f64::from(self.height) - 0.5 + r
    }

    /// The car glints that flash now, as point sources.
    fn collect_car_glints(&self, g0: &FrameGeom, truth: &mut FrameTruth, scratch: &mut Scratch) {
        for k in 0..self.clutter.car_glints.len() {
            let source = |g: &FrameGeom| {
                let i = self.clutter.car_glint_intensity(k, g.t);
                if i <= 0.0 {
                    return None;
                }
                let p = self.clutter.car_glint_position(&self.road, k, g.t)?;
                self.point_light(g, &p, i, 0.02)
            };
            let start = scratch.points.len();
            self.push_point_distractor(g0, source, scratch);
            if let Some(p) = scratch.points.get(start) {
                if self.inside_margin(p.u, p.v, 0.0) {
                    truth.clutter.push(ClutterTruth {
                        kind: ClutterKind::CarGlint,
                        pixel: [p.u, p.v],
                        radius_px: 0.0,
                    });
                }
            }
            self.push_points(scratch, start, None);
        }
    }

    /// Oncoming vehicles' headlights by day, as pairs of point sources.
    fn collect_day_headlights(
        &self,
        cfg: &DayHeadlightConfig,
        g0: &FrameGeom,
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        for dl in &self.clutter.day_lights {
            if dl.vehicle.s_at(g0.t).is_none() {
                continue;
            }
            let start = scratch.points.len();
            for side in [-0.75, 0.75] {
                self.push_point_distractor(
                    g0,
                    |g| {
                        self.day_lamp_source(g, &dl.vehicle, side, dl.intensity, cfg.half_angle_deg)
                    },
                    scratch,
                );
            }
            let n = scratch.points.len() - start;
            if n > 0 {
                let (mut u, mut v) = (0.0, 0.0);
                for p in &scratch.points[start..] {
                    u += p.u / n as f64;
                    v += p.v / n as f64;
                }
                let r = scratch.points[start..]
                    .iter()
                    .map(|p| (p.u - u).hypot(p.v - v))
                    .fold(0.0, f64::max);
                if self.inside_margin(u, v, r) {
                    truth.clutter.push(ClutterTruth {
                        kind: ClutterKind::DayHeadlights,
                        pixel: [u, v],
                        radius_px: r,
                    });
                }
            }
            self.push_points(scratch, start, None);
        }
    }

    /// The signs facing the camera: surfaces, or point sources when under two pixels.
    fn collect_signs(
        &self,
        cfg: &SignConfig,
        g0: &FrameGeom,
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let ext_e = self.radiometry.extended_e;
        for sign in &self.clutter.signs {
            let centre = Vector3::new(sign.centre[0], sign.centre[1], sign.centre[2]);
            let normal = Vector3::new(sign.normal[0], sign.normal[1], 0.0);
            let to_cam = g0.centre - centre;
            let d = to_cam.norm();
            // Its back (bare metal) is about as dark as the background: left out.
            if !(1.0..=800.0).contains(&d) || normal.dot(&to_cam) <= 0.0 {
                continue;
            }
            let g = if self.timed {
                let Some((_, v, _)) = self.project(g0, &centre) else {
                    continue;
                };
                self.row_time_geometry(g0, v)
            } else {
                *g0
            };
            if self.occluded(&g, &centre, &mut scratch.boxes) {
                continue;
            }
            let mut corners = [[0.0; 2]; 4];
            let mut ok = true;
            for (c, w) in corners.iter_mut().zip(sign.corners()) {
                match self.project(&g, &w) {
                    Some((u, v, depth)) if depth > 0.5 => *c = [u, v],
                    _ => ok = false,
                }
            }
            if !ok {
                continue;
            }
            let (u, v) = (
                corners.iter().map(|c| c[0]).sum::<f64>() / 4.0,
                corners.iter().map(|c| c[1]).sum::<f64>() / 4.0,
            );
            let radiance =
                sign.radiance + cfg.retro_per_sr * cfg.ego_headlight_w_sr / (d * d).max(1.0);
            let e = radiance * ext_e * (-self.extinction_per_m * d).exp() * self.vignette(u, v);
            let area = polygon_area(&corners);
            let r = corners
                .iter()
                .map(|c| (c[0] - u).hypot(c[1] - v))
                .fold(0.0, f64::max);
            if !self.inside_margin(u, v, r) {
                continue;
            }
            truth.clutter.push(ClutterTruth {
                kind: ClutterKind::Sign,
                pixel: [u, v],
                radius_px: r,
            });
            if area < 2.0 {
                // A plate smaller than a couple of pixels: its light through the optics.
                let start = scratch.points.len();
                scratch.points.push(PointSource {
                    u,
                    v,
                    electrons: e * area,
                    spread_px: 0.3 * area.sqrt(),
                });
                self.push_points(scratch, start, None);
                continue;
            }
            if let Some(rect) = Rect::around(u, v, r + 1.0, r + 1.0).clip(self.width, self.height) {
                scratch.surfaces.push((
                    d,
                    Item {
                        rect,
                        kind: Kind::Sign { corners, e },
                        beacon: None,
                    },
                ));
            }
        }
    }

    /// The tree crowns in view, as surfaces.
    fn collect_trees(
        &self,
        cfg: &FoliageConfig,
        g0: &FrameGeom,
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let ext_e = self.radiometry.extended_e;
        for (k, tree) in self.clutter.trees.iter().enumerate() {
            let centre = Vector3::new(tree.centre[0], tree.centre[1], tree.centre[2]);
            let Some((u, v, depth)) = self.project(g0, &centre) else {
                continue;
            };
            if depth < 3.0 * tree.radius || depth > 800.0 {
                continue;
            }
            let px_per_m = self.focal / depth;
            let r = (tree.radius + cfg.sway_m) * px_per_m + 1.0;
            if !self.inside_margin(u, v, r) {
                continue;
            }
            let d = (centre - g0.centre).norm();
            truth.clutter.push(ClutterTruth {
                kind: ClutterKind::Tree,
                pixel: [u, v],
                radius_px: tree.radius * px_per_m,
            });
            if let Some(rect) = Rect::around(u, v, r, r).clip(self.width, self.height) {
                scratch.surfaces.push((
                    d,
                    Item {
                        rect,
                        kind: Kind::Tree(TreeView {
                            tree: k,
                            u,
                            v,
                            px_per_m,
                            e_per_radiance: ext_e
                                * (-self.extinction_per_m * d).exp()
                                * self.vignette(u, v),
                            t: g0.t,
                        }),
                        beacon: None,
                    },
                ));
            }
        }
    }

    /// Replaces the background by the leaves of a crown (2 x 2 samples a pixel where the
    /// leaves are smaller than 1.5 px), over `own` within the cluster `cl`.
    pub(super) fn add_tree(&self, tv: &TreeView, own: Rect, cl: Rect, acc: &mut [f32]) {
        let Some(cfg) = &self.scenario.scene.foliage else {
            return;
        };
        let tree = &self.clutter.trees[tv.tree];
        let shades = LeafShades::new(cfg, tree, tv.t);
        let cw = cl.width();
        let inv = 1.0 / tv.px_per_m;
        let sub: &[f64] = if cfg.leaf_m * tv.px_per_m < 1.5 {
            &[-0.25, 0.25]
        } else {
            &[0.0]
        };
        let share = 1.0 / (sub.len() * sub.len()) as f64;
        let reach = tree.radius + cfg.sway_m;
        for y in own.y0..own.y1 {
            let row = (y - cl.y0) as usize * cw;
            for x in own.x0..own.x1 {
                let (a0, b0) = ((f64::from(x) - tv.u) * inv, (f64::from(y) - tv.v) * inv);
                if a0 * a0 + b0 * b0 > (reach + inv) * (reach + inv) {
                    continue;
                }
                let (mut cover, mut light) = (0.0, 0.0);
                for &sy in sub {
                    for &sx in sub {
                        if let Some(l) = shades.radiance(tree, a0 + sx * inv, b0 + sy * inv) {
                            cover += share;
                            light += share * l;
                        }
                    }
                }
                if cover > 0.0 {
                    let a = &mut acc[row + (x - cl.x0) as usize];
                    *a = (f64::from(*a) * (1.0 - cover) + light * tv.e_per_radiance) as f32;
                }
            }
        }
    }
}

/// Area (px^2) of a polygon in the image.
pub(super) fn polygon_area(c: &[[f64; 2]; 4]) -> f64 {
    polygon_signed_area(c).abs()
}

/// Replaces the background by an opaque convex quadrilateral of `e` electrons per pixel,
/// anti-aliased by each pixel centre's distance to the nearest edge (a one-pixel ramp).
pub(super) fn add_sign(c: &[[f64; 2]; 4], e: f64, own: Rect, cl: Rect, acc: &mut [f32]) {
    // Edges as unit normals pointing inwards and offsets: inside where n.p - o > 0.
    let orient = if polygon_signed_area(c) >= 0.0 {
        1.0
    } else {
        -1.0
    };
    let mut edges = [(0.0, 0.0, 0.0); 4];
    for (k, edge) in edges.iter_mut().enumerate() {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy).max(1e-9);
        let (nx, ny) = (-dy * orient / len, dx * orient / len);
        *edge = (nx, ny, nx * a[0] + ny * a[1]);
    }
    let cw = cl.width();
    for y in own.y0..own.y1 {
        let row = (y - cl.y0) as usize * cw;
        for x in own.x0..own.x1 {
            let (px, py) = (f64::from(x), f64::from(y));
            let dist = edges
                .iter()
                .map(|&(nx, ny, o)| nx * px + ny * py - o)
                .fold(f64::INFINITY, f64::min);
            let cover = (dist + 0.5).clamp(0.0, 1.0);
            if cover > 0.0 {
                let a = &mut acc[row + (x - cl.x0) as usize];
                *a = (f64::from(*a) * (1.0 - cover) + cover * e) as f32;
            }
        }
    }
}

pub(super) fn polygon_signed_area(c: &[[f64; 2]; 4]) -> f64 {
    let mut s = 0.0;
    for k in 0..4 {
        let (a, b) = (c[k], c[(k + 1) % 4]);
        s += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * s
}
