//! The beacons: their LED groups through the optics as point sources, the symbol shown over
//! each exposure, rolling shutter, motion blur and occlusion, and their ground truth.

use super::*;

impl Simulator {
    /// Image position of beacon `k`'s centre in the frame of `g0`: with a rolling shutter,
    /// where it is when its own row is exposed; with motion blur, at the middle of that
    /// exposure. Also returns the geometry of that instant.
    pub(super) fn beacon_centre(&self, g0: &FrameGeom, k: usize) -> Option<(f64, f64)> {
        let g = self.beacon_row_geometry(g0, k);
        let g = if self.scenario.camera.motion_blur {
            self.geometry_at(g0.index, g.t_nsf + 0.5 * self.exposure_ns, false)
        } else {
            g
        };
        self.project(&g, &self.beacons[k].position)
            .map(|(u, v, _)| (u, v))
    }

    /// The geometry at the start of the exposure of the row where beacon `k`'s centre is
    /// imaged (the frame's own geometry for a global shutter).
    pub(super) fn beacon_row_geometry(&self, g0: &FrameGeom, k: usize) -> FrameGeom {
        let mut g = *g0;
        if self.line_time_ns > 0.0 {
            let last = f64::from(self.height) - 1.0;
            for _ in 0..4 {
                let Some((_, v, _)) = self.project(&g, &self.beacons[k].position) else {
                    break;
                };
                let t = g0.t_nsf + v.clamp(0.0, last) * self.line_time_ns;
                if (t - g.t_nsf).abs() < 1.0 {
                    break;
                }
                g = self.geometry_at(g0.index, t, false);
            }
        }
        g
    }

    pub(super) fn push_points(&self, scratch: &mut Scratch, start: usize, beacon: Option<usize>) {
        let len = scratch.points.len() - start;
        if len == 0 {
            return;
        }
        let mut rect: Option<Rect> = None;
        for p in &scratch.points[start..] {
            let r = self.psf.radius(p);
            let b = Rect::around(p.u, p.v, r, r);
            rect = Some(rect.map_or(b, |a| a.union(b)));
        }
        match rect.and_then(|r| r.clip(self.width, self.height)) {
            Some(rect) => scratch.items.push(Item {
                rect,
                kind: Kind::Points { start, len },
                beacon,
            }),
            None => scratch.points.truncate(start),
        }
    }

    pub(super) fn collect_beacons(
        &self,
        g: &FrameGeom,
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let pitch = self.scenario.led.pitch_m;
        let half = self.scenario.led.half_angle_deg;
        let t0 = g.t_ns as f64;
        for (k, b) in self.beacons.iter().enumerate() {
            let bt = &mut truth.beacons[k];
            bt.position = [b.position.x, b.position.y, b.position.z];
            let to_cam = g.centre - b.position;
            let d = to_cam.norm().max(1e-6);
            bt.distance_m = d;
            bt.peak_dn = 0.0;
            let proj = self.project(g, &b.position);
            bt.pixel = proj
                .filter(|&(u, v, _)| self.inside(u, v))
                .map(|(u, v, _)| [u, v]);
            let cos_theta = b.normal.dot(&to_cam) / d;
            bt.in_view = bt.pixel.is_some() && cos_theta > 0.0;
            // Symbol shown during the exposure: at most one edge inside 100 us.
            let tb0 = b.local_ns(t0).round().max(0.0) as u64;
            let tb1 = b.local_ns(t0 + self.exposure_ns).round().max(0.0) as u64;
            let s0 = b.symbol_at(tb0);
            let edge = b.code.next_edge_after(tb0);
            let (f0, s1) = if edge < tb1 && tb1 > tb0 {
                ((edge - tb0) as f64 / (tb1 - tb0) as f64, b.symbol_at(edge))
            } else {
                (1.0, s0)
            };
            let shown = if f0 >= 0.5 { s0 } else { s1 };
            bt.bit = (b.intensity > 0.0).then_some(u8::from(shown == Symbol::One));
            let Some((u, v, _)) = proj else { continue };
            let e = emission(cos_theta, half);
            if e <= 0.0 || b.intensity <= 0.0 {
                continue;
            }
            // Skip beacons whose image cannot reach the frame.
            let margin = 64.0 + 2.0 * pitch * self.focal / d;
            if u < -margin
                || v < -margin
                || u > f64::from(self.width) + margin
                || v > f64::from(self.height) + margin
            {
                continue;
            }
            let base =
                b.intensity * e * self.radiometry.point_e * (-self.extinction_per_m * d).exp()
                    / (d * d)
                    * self.vignette(u, v);
            let (m0, m1) = (s0.mask(), s1.mask());
            let start = scratch.points.len();
            for r in 0..GRID {
                for c in 0..GRID {
                    let bit = 1u16 << (GRID * r + c);
                    let wgt = if m0 & bit != 0 { f0 } else { 0.0 }
                        + if m1 & bit != 0 { 1.0 - f0 } else { 0.0 };
                    if wgt <= 0.0 {
                        continue;
                    }
                    let [right, down] = group_offset(r, c);
                    let p = b.position + b.right * (right * pitch) + b.up * (-down * pitch);
                    let Some((gu, gv, depth)) = self.project(g, &p) else {
                        continue;
                    };
                    scratch.points.push(PointSource {
                        u: gu,
                        v: gv,
                        electrons: base * wgt,
                        spread_px: self.scenario.led.group_radius_m * self.focal / depth,
                    });
                }
            }
            self.push_points(scratch, start, Some(k));
        }
    }

    /// Like [`Simulator::push_points`], the item limited to rows `rows.0..rows.1` (a band of a
    /// rolling-shutter exposure).
    pub(super) fn push_points_rows(
        &self,
        scratch: &mut Scratch,
        start: usize,
        beacon: Option<usize>,
        rows: (i32, i32),
    ) {
        let before = scratch.items.len();
        self.push_points(scratch, start, beacon);
        if scratch.items.len() > before {
            let it = scratch.items.last_mut().expect("an item was pushed");
            let band = Rect {
                x0: it.rect.x0,
                y0: rows.0,
                x1: it.rect.x1,
                y1: rows.1,
            };
            match it.rect.intersect(band) {
                Some(r) => it.rect = r,
                None => {
                    scratch.items.pop();
                    scratch.points.truncate(start);
                }
            }
        }
    }

    /// Places the occluders at camera time `t_ns` into `boxes`.
    pub(super) fn place_boxes(&self, t_ns: f64, boxes: &mut Vec<PlacedBox>) {
        boxes.clear();
        boxes.extend(
            self.scenario
                .occluders
                .iter()
                .zip(&self.occluder_motion)
                .filter_map(|(o, m)| PlacedBox::of(o, m, &self.road, t_ns * 1e-9)),
        );
    }

    /// Pushes the 16 groups of beacon `k` as the camera at `g` sees them, for the exposure
    /// interval `[ta, tb]` (camera ns) weighted by `weight`, leaving out groups whose line of
    /// sight an occluder in `boxes` cuts.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn push_beacon_groups(
        &self,
        k: usize,
        g: &FrameGeom,
        ta: f64,
        tb: f64,
        weight: f64,
        boxes: &[PlacedBox],
        points: &mut Vec<PointSource>,
    ) {
        let b = &self.beacons[k];
        let to_cam = g.centre - b.position;
        let d = to_cam.norm().max(1e-6);
        let e = emission(b.normal.dot(&to_cam) / d, self.scenario.led.half_angle_deg);
        let Some((u, v, _)) = self.project(g, &b.position) else {
            return;
        };
        if e <= 0.0 {
            return;
        }
        let base = b.intensity * e * self.radiometry.point_e * (-self.extinction_per_m * d).exp()
            / (d * d)
            * self.vignette(u, v)
            * weight;
        let one = b.one_share(ta, tb);
        let pitch = self.scenario.led.pitch_m;
        for r in 0..GRID {
            for c in 0..GRID {
                let bit = 1u16 << (GRID * r + c);
                let wgt = if Symbol::One.mask() & bit != 0 {
                    one
                } else {
                    0.0
                } + if Symbol::Zero.mask() & bit != 0 {
                    1.0 - one
                } else {
                    0.0
                };
                if wgt <= 0.0 {
                    continue;
                }
                let [right, down] = group_offset(r, c);
                let p = b.position + b.right * (right * pitch) + b.up * (-down * pitch);
                if !boxes.is_empty() && blocked(boxes, &g.centre, &p) {
                    continue;
                }
                let Some((gu, gv, depth)) = self.project(g, &p) else {
                    continue;
                };
                points.push(PointSource {
                    u: gu,
                    v: gv,
                    electrons: base * wgt,
                    spread_px: self.scenario.led.group_radius_m * self.focal / depth,
                });
            }
        }
    }

    /// Pushes beacon `k` for one row band whose exposure starts at `t` (camera ns): with
    /// motion blur as several instants over the exposure, each with its share of the light.
    pub(super) fn push_beacon_exposure(
        &self,
        k: usize,
        g0: &FrameGeom,
        t: f64,
        scratch: &mut Scratch,
    ) {
        let e = self.exposure_ns;
        let n = if self.scenario.camera.motion_blur {
            let b = &self.beacons[k];
            let a = self.project(&self.geometry_at(g0.index, t, false), &b.position);
            let z = self.project(&self.geometry_at(g0.index, t + e, false), &b.position);
            match (a, z) {
                (Some(a), Some(z)) => {
                    let path = (z.0 - a.0).hypot(z.1 - a.1);
                    ((path / MOTION_STEP_PX).ceil() as usize).clamp(1, 64)
                }
                _ => 1,
            }
        } else {
            0
        };
        let Scratch { points, boxes, .. } = scratch;
        if n == 0 {
            // No motion blur: the scene as it is at the start of the exposure.
            let g = self.geometry_at(g0.index, t, false);
            self.place_boxes(t, boxes);
            self.push_beacon_groups(k, &g, t, t + e, 1.0, boxes, points);
            return;
        }
        for j in 0..n {
            let (ta, tb) = (
                t + e * j as f64 / n as f64,
                t + e * (j + 1) as f64 / n as f64,
            );
            let mid = 0.5 * (ta + tb);
            let g = self.geometry_at(g0.index, mid, false);
            self.place_boxes(mid, boxes);
            self.push_beacon_groups(k, &g, ta, tb, 1.0 / n as f64, boxes, points);
        }
    }

    /// The beacons under a rolling shutter, motion blur or occlusion: each row band of a
    /// beacon's image is exposed at its own time, the light integrated over the exposure.
    pub(super) fn collect_beacons_timed(
        &self,
        g0: &FrameGeom,
        truth: &mut FrameTruth,
        scratch: &mut Scratch,
    ) {
        let e = self.exposure_ns;
        let l = self.line_time_ns;
        let blur = self.scenario.camera.motion_blur;
        let half = self.scenario.led.half_angle_deg;
        let pitch = self.scenario.led.pitch_m;
        for (k, b) in self.beacons.iter().enumerate() {
            let g = self.beacon_row_geometry(g0, k);
            let t_row = g.t_nsf;
            // The truth: where the centre is (mid-exposure with motion blur), what it shows.
            let gt = if blur {
                self.geometry_at(g0.index, t_row + 0.5 * e, false)
            } else {
                g
            };
            let bt = &mut truth.beacons[k];
            bt.position = [b.position.x, b.position.y, b.position.z];
            let to_cam = gt.centre - b.position;
            let d = to_cam.norm().max(1e-6);
            bt.distance_m = d;
            bt.peak_dn = 0.0;
            let proj = self.project(&gt, &b.position);
            bt.pixel = proj
                .filter(|&(u, v, _)| self.inside(u, v))
                .map(|(u, v, _)| [u, v]);
            let cos_theta = b.normal.dot(&to_cam) / d;
            let hidden = b.hidden_at(gt.t_nsf);
            self.place_boxes(gt.t_nsf, &mut scratch.boxes);
            bt.occluded = hidden || blocked(&scratch.boxes, &gt.centre, &b.position);
            bt.in_view = bt.pixel.is_some() && cos_theta > 0.0 && !bt.occluded;
            let one = b.one_share(t_row, t_row + e);
            let first = b.symbol_at(b.local_ns(t_row).round().max(0.0) as u64);
            let shown = if one > 0.5 || (one == 0.5 && first == Symbol::One) {
                Symbol::One
            } else {
                Symbol::Zero
            };
            bt.bit = (b.intensity > 0.0).then_some(u8::from(shown == Symbol::One));
            if hidden || b.intensity <= 0.0 || emission(cos_theta, half) <= 0.0 {
                continue;
            }
            let Some((u, v, _)) = proj else { continue };
            let margin = 64.0 + 2.0 * pitch * self.focal / d;
            if u < -margin
                || v < -margin
                || u > f64::from(self.width) + margin
                || v > f64::from(self.height) + margin
            {
                continue;
            }
            if l <= 0.0 {
                // Global shutter: one exposure for the whole image.
                let start = scratch.points.len();
                self.push_beacon_exposure(k, g0, g0.t_nsf, scratch);
                self.push_points(scratch, start, Some(k));
                continue;
            }
            // Rolling shutter: the rows the image covers, at the centre row's time ...
            let start = scratch.points.len();
            self.push_beacon_exposure(k, g0, t_row, scratch);
            let mut rows: Option<(i32, i32)> = None;
            for p in &scratch.points[start..] {
                let r = self.psf.radius(p);
                let (y0, y1) = ((p.v - r).floor() as i32, (p.v + r).ceil() as i32 + 1);
                rows = Some(rows.map_or((y0, y1), |(a, b)| (a.min(y0), b.max(y1))));
            }
            scratch.points.truncate(start);
            let Some((y0, y1)) = rows else { continue };
            let (y0, y1) = (y0.max(0), y1.min(self.height as i32));
            // ... then band by band: as many rows per band as keep the image within
            // MOTION_STEP_PX of where it is at the band's own time, and single rows where the
            // pattern changes between rows (an edge inside some rows' exposure).
            let speed = {
                let a = self.project(
                    &self.geometry_at(g0.index, t_row - 8.0 * l, false),
                    &b.position,
                );
                let z = self.project(
                    &self.geometry_at(g0.index, t_row + 8.0 * l, false),
                    &b.position,
                );
                match (a, z) {
                    (Some(a), Some(z)) => (z.0 - a.0).hypot(z.1 - a.1) / 16.0,
                    _ => 0.0,
                }
            };
            let max_band = if speed > 0.0 {
                ((MOTION_STEP_PX / speed).floor() as i32).clamp(1, 32)
            } else {
                32
            };
            let row_time = |y: i32| g0.t_nsf + f64::from(y) * l;
            let mut ya = y0;
            while ya < y1 {
                let share = b.one_share(row_time(ya), row_time(ya) + e);
                let mut yb = ya + 1;
                while yb < y1
                    && yb - ya < max_band
                    && b.one_share(row_time(yb), row_time(yb) + e) == share
                {
                    yb += 1;
                }
                let mid = 0.5 * f64::from(ya + yb - 1);
                let start = scratch.points.len();
                self.push_beacon_exposure(k, g0, g0.t_nsf + mid * l, scratch);
                self.push_points_rows(scratch, start, Some(k), (ya, yb));
                ya = yb;
            }
        }
    }

    /// Whether an occluder cuts the line of sight from the camera at `g` to `p`.
    pub(super) fn occluded(
        &self,
        g: &FrameGeom,
        p: &Vector3<f64>,
        boxes: &mut Vec<PlacedBox>,
    ) -> bool {
        if self.scenario.occluders.is_empty() {
            return false;
        }
        self.place_boxes(g.t_nsf, boxes);
        blocked(boxes, &g.centre, p)
    }
}
