//! The distractors: sun, glints, street lamps and headlights as light sources in the image.

use super::*;

impl Simulator {
    /// Pushes a point-like distractor given by `source(g)` (its image and its world position
    /// as the camera at `g` sees it). The default path takes it as the frame sees it; the
    /// timed path at its own row's time, left out if occluded, and with motion blur spread
    /// over instants of the exposure.
    pub(super) fn push_point_distractor(
        &self,
        g0: &FrameGeom,
        source: impl Fn(&FrameGeom) -> Option<(PointSource, Vector3<f64>)>,
        scratch: &mut Scratch,
    ) {
        let Some((p, world)) = source(g0) else { return };
        if !self.timed {
            scratch.points.push(p);
            return;
        }
        let g = self.row_time_geometry(g0, p.v);
        let Some((p, world_r)) = (if self.line_time_ns > 0.0 {
            source(&g)
        } else {
            Some((p, world))
        }) else {
            return;
        };
        if !self.scenario.camera.motion_blur {
            if !self.occluded(&g, &world_r, &mut scratch.boxes) {
                scratch.points.push(p);
            }
            return;
        }
        let e = self.exposure_ns;
        let end = source(&self.geometry_at(g0.index, g.t_nsf + e, false));
        let n = end.map_or(1, |(q, _)| {
            (((q.u - p.u).hypot(q.v - p.v) / (4.0 * MOTION_STEP_PX)).ceil() as usize).clamp(1, 32)
        });
        for j in 0..n {
            let gj = self.geometry_at(g0.index, g.t_nsf + e * (j as f64 + 0.5) / n as f64, false);
            if let Some((mut q, w)) = source(&gj) {
                if !self.occluded(&gj, &w, &mut scratch.boxes) {
                    q.electrons /= n as f64;
                    scratch.points.push(q);
                }
            }
        }
    }

    /// The sun's spot as the camera at `g` sees it.
    pub(super) fn sun_spot(
        &self,
        g: &FrameGeom,
        sun: &SunConfig,
    ) -> Option<(SunSpot, Vector3<f64>)> {
        let ext_e = self.radiometry.extended_e;
        let (az, el) = (sun.azimuth_deg.to_radians(), sun.elevation_deg.to_radians());
        let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let (u, v, _) = self.project_dir(g, &d)?;
        let disc_px = self.focal * sun.disc_radius_deg.to_radians().tan();
        let glare_px = self.focal * sun.glare_radius_deg.to_radians().tan();
        let disc_e = sun.radiance * ext_e * self.vignette(u, v);
        let glare_e = sun.glare_level * disc_e;
        Some((
            SunSpot {
                u,
                v,
                disc_px,
                disc_e,
                glare_e,
                glare_px,
            },
            g.centre + d * 1e4,
        ))
    }

    /// A glint as the camera at `g` sees it: world position, image centre, size (px), peak.
    pub(super) fn glint_view(
        &self,
        g: &FrameGeom,
        gl: &Glint,
    ) -> Option<(Vector3<f64>, f64, f64, f64, f64)> {
        let (world, x_twinkle) = match gl.vehicle {
            None => {
                let p = self.road.point(gl.s, gl.lateral);
                (Vector3::new(p[0], p[1], gl.height), g.travel)
            }
            Some(vi) => {
                let veh = &self.layout.vehicles[vi];
                let sv = veh.s_at(g.t)?;
                let p = self.road.point(sv + gl.s, veh.lane + gl.lateral);
                (Vector3::new(p[0], p[1], gl.height), sv)
            }
        };
        let (u, v, depth) = self.project(g, &world)?;
        if depth > 800.0 {
            return None;
        }
        let size_px = gl.size * self.focal / depth;
        if u < -size_px - 8.0
            || v < -size_px - 8.0
            || u > f64::from(self.width) + size_px + 8.0
            || v > f64::from(self.height) + size_px + 8.0
        {
            return None;
        }
        let tw = gl.twinkle.map_or(1.0, |(period, phase, sharp)| {
            (std::f64::consts::TAU * x_twinkle / period + phase)
                .cos()
                .max(0.0)
                .powf(sharp)
        });
        let peak_e = gl.radiance * self.radiometry.extended_e * tw * self.vignette(u, v);
        if peak_e < 0.2 {
            return None;
        }
        Some((world, u, v, size_px, peak_e))
    }

    /// A street lamp as the camera at `g` sees it.
    pub(super) fn lamp_source(
        &self,
        g: &FrameGeom,
        lamp: &Lamp,
        cfg: &StreetLampConfig,
    ) -> Option<(PointSource, Vector3<f64>)> {
        let p = Vector3::new(lamp.position[0], lamp.position[1], lamp.position[2]);
        let (u, v, depth) = self.project(g, &p)?;
        let d = (p - g.centre).norm();
        if d > 800.0
            || !self.inside(u, v)
                && (u < -200.0
                    || v < -200.0
                    || u > f64::from(self.width) + 200.0
                    || v > f64::from(self.height) + 200.0)
        {
            return None;
        }
        Some((
            PointSource {
                u,
                v,
                electrons: cfg.intensity_w_sr
                    * self.radiometry.point_e
                    * (-self.extinction_per_m * d).exp()
                    / (d * d)
                    * self.vignette(u, v),
                spread_px: 0.5 * cfg.size_m * self.focal / depth,
            },
            p,
        ))
    }

    /// One headlight (`side` m left of the vehicle's lane centre) as the camera at `g` sees it.
    pub(super) fn headlight_source(
        &self,
        g: &FrameGeom,
        veh: &Vehicle,
        side: f64,
    ) -> Option<(PointSource, Vector3<f64>)> {
        let hl = &self.scenario.scene.headlights;
        let sv = veh.s_at(g.t)?;
        let rp = self.road.at(sv);
        let heading = rp.heading
            + if veh.speed < 0.0 {
                std::f64::consts::PI
            } else {
                0.0
            };
        let axis = Vector3::new(heading.cos(), heading.sin(), 0.0);
        let q = self.road.point(sv, veh.lane + side);
        let p = Vector3::new(q[0], q[1], 0.7);
        let to_cam = g.centre - p;
        let d = to_cam.norm().max(1e-3);
        let e = emission(axis.dot(&to_cam) / d, hl.half_angle_deg);
        if e <= 0.0 || d > 1000.0 {
            return None;
        }
        let (u, v, depth) = self.project(g, &p)?;
        if u < -300.0
            || v < -300.0
            || u > f64::from(self.width) + 300.0
            || v > f64::from(self.height) + 300.0
        {
            return None;
        }
        Some((
            PointSource {
                u,
                v,
                electrons: hl.intensity_w_sr
                    * e
                    * self.radiometry.point_e
                    * (-self.extinction_per_m * d).exp()
                    / (d * d)
                    * self.vignette(u, v),
                spread_px: 0.08 * self.focal / depth,
            },
            p,
        ))
    }

    pub(super) fn collect_distractors(&self, g0: &FrameGeom, scratch: &mut Scratch) {
        let scene = &self.scenario.scene;
        // Sun.
        if let Some(sun) = &scene.sun {
            let mut spot = self.sun_spot(g0, sun);
            if self.timed {
                spot = spot.and_then(|(s, _)| {
                    let g = self.row_time_geometry(g0, s.v);
                    self.sun_spot(&g, sun)
                        .filter(|(_, far)| !self.occluded(&g, far, &mut scratch.boxes))
                });
            }
            if let Some((s, _)) = spot {
                let r = s.disc_px + 1.0 + s.glare_px * (s.glare_e / SUN_CUTOFF_E).max(1.0).ln();
                if let Some(rect) = Rect::around(s.u, s.v, r, r).clip(self.width, self.height) {
                    scratch.items.push(Item {
                        rect,
                        kind: Kind::Sun(s),
                        beacon: None,
                    });
                }
            }
        }
        // Glints (seen at their row's time; no motion blur: they are extended and faint).
        for gl in &self.layout.glints {
            let mut view = self.glint_view(g0, gl);
            if self.timed {
                view = view.and_then(|(_, _, v, _, _)| {
                    let g = self.row_time_geometry(g0, v);
                    self.glint_view(&g, gl)
                        .filter(|(w, ..)| !self.occluded(&g, w, &mut scratch.boxes))
                });
            }
            let Some((_, u, v, size_px, peak_e)) = view else {
                continue;
            };
            for lobe in &gl.lobes {
                let lu = u + size_px * lobe.offset[0];
                let lv = v - size_px * lobe.offset[1];
                let (mut a, mut b) = (lobe.axes[0] * size_px, lobe.axes[1] * size_px);
                let mut pk = peak_e;
                if a < 0.6 && b < 0.6 {
                    let start = scratch.points.len();
                    scratch.points.push(PointSource {
                        u: lu,
                        v: lv,
                        electrons: pk * std::f64::consts::PI * a * b,
                        spread_px: (a * b).sqrt() * 0.5,
                    });
                    self.push_points(scratch, start, None);
                    continue;
                }
                if b < 0.6 {
                    pk *= b / 0.6;
                    b = 0.6;
                }
                if a < 0.6 {
                    pk *= a / 0.6;
                    a = 0.6;
                }
                let edge = (0.7 / a.min(b)).clamp(0.15, 0.8);
                let r = a.max(b) * (1.0 + edge) + 1.0;
                if let Some(rect) = Rect::around(lu, lv, r, r).clip(self.width, self.height) {
                    scratch.items.push(Item {
                        rect,
                        kind: Kind::Ellipse(Ellipse {
                            u: lu,
                            v: lv,
                            a,
                            b,
                            cos: lobe.angle.cos(),
                            sin: lobe.angle.sin(),
                            peak_e: pk,
                            edge,
                        }),
                        beacon: None,
                    });
                }
            }
        }
        // Street lamps (isotropic towards the road).
        if let Some(cfg) = &scene.street_lamps {
            for lamp in &self.layout.lamps {
                let start = scratch.points.len();
                self.push_point_distractor(g0, |g| self.lamp_source(g, lamp, cfg), scratch);
                self.push_points(scratch, start, None);
            }
        }
        // Headlights of oncoming vehicles.
        for veh in self.layout.vehicles.iter().filter(|v| v.headlights) {
            if veh.s_at(g0.t).is_none() {
                continue;
            }
            let start = scratch.points.len();
            for side in [-0.75, 0.75] {
                self.push_point_distractor(g0, |g| self.headlight_source(g, veh, side), scratch);
            }
            self.push_points(scratch, start, None);
        }
    }

    /// A point of light of `intensity` W/sr at `p` as the camera at `g` sees it (spread of
    /// its own `size_m`), `None` if behind the camera, far off the image or negligible.
    pub(super) fn point_light(
        &self,
        g: &FrameGeom,
        p: &Vector3<f64>,
        intensity: f64,
        size_m: f64,
    ) -> Option<(PointSource, Vector3<f64>)> {
        let (u, v, depth) = self.project(g, p)?;
        let d = (p - g.centre).norm().max(1e-3);
        if d > 1000.0
            || u < -300.0
            || v < -300.0
            || u > f64::from(self.width) + 300.0
            || v > f64::from(self.height) + 300.0
        {
            return None;
        }
        let electrons = intensity * self.radiometry.point_e * (-self.extinction_per_m * d).exp()
            / (d * d)
            * self.vignette(u, v);
        (electrons > 0.5).then_some((
            PointSource {
                u,
                v,
                electrons,
                spread_px: 0.5 * size_m * self.focal / depth,
            },
            *p,
        ))
    }

    /// One lamp of a vehicle by day (`side` m left of its lane centre) as the camera at `g`
    /// sees it.
    pub(super) fn day_lamp_source(
        &self,
        g: &FrameGeom,
        veh: &Vehicle,
        side: f64,
        intensity: f64,
        half_angle_deg: f64,
    ) -> Option<(PointSource, Vector3<f64>)> {
        let sv = veh.s_at(g.t)?;
        let rp = self.road.at(sv);
        let heading = rp.heading + std::f64::consts::PI;
        let axis = Vector3::new(heading.cos(), heading.sin(), 0.0);
        let q = self.road.point(sv, veh.lane + side);
        let p = Vector3::new(q[0], q[1], 0.7);
        let to_cam = g.centre - p;
        let d = to_cam.norm().max(1e-3);
        let e = emission(axis.dot(&to_cam) / d, half_angle_deg);
        if e <= 0.0 {
            return None;
        }
        self.point_light(g, &p, intensity * e, 0.1)
    }
}
