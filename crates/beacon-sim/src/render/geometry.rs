//! The camera geometry of an instant: vehicle pose on the road, mounting and vibration,
//! projection into the image.

use super::*;

impl Simulator {
    pub(super) fn vibration(&self, t: f64, speed: f64) -> (f64, f64) {
        let v = &self.scenario.vibration;
        let k = (speed / v.ref_speed_mps).max(0.0);
        let n = self.vib_phases.len().max(1) as f64;
        let amp = (2.0 / n).sqrt();
        let pitch_rms =
            (v.pitch_rms_deg_idle + (v.pitch_rms_deg_at_ref - v.pitch_rms_deg_idle) * k).max(0.0);
        let yaw_rms =
            (v.yaw_rms_deg_idle + (v.yaw_rms_deg_at_ref - v.yaw_rms_deg_idle) * k).max(0.0);
        let (mut p, mut y) = (0.0, 0.0);
        for (&f, &(pp, py)) in v.frequencies_hz.iter().zip(&self.vib_phases) {
            let w = std::f64::consts::TAU * f * t;
            p += (w + pp).sin();
            y += (w * 1.13 + py).sin();
        }
        (
            (p * amp * pitch_rms).to_radians(),
            (y * amp * yaw_rms).to_radians(),
        )
    }

    pub(super) fn geometry(&self, i: usize) -> FrameGeom {
        self.geometry_at(i, self.frame_time_ns(i) as f64, true)
    }

    /// The vehicle and camera at camera time `t_ns` (within frame `i`); the background's
    /// horizon only `with_horizon`.
    pub(super) fn geometry_at(&self, i: usize, t_ns: f64, with_horizon: bool) -> FrameGeom {
        let t = t_ns * 1e-9;
        let (speed, travel) = self.motion.at(t);
        let s = self.scenario.trajectory.start_s_m + travel;
        let rp = self.road.at(s);
        let [x, y] = self.road.point(s, self.scenario.trajectory.lane_offset_m);
        let (vp, vy) = self.vibration(t, speed);
        let vehicle = Pose {
            x,
            y,
            z: 0.0,
            yaw: rp.heading + vy,
            pitch: vp,
            roll: 0.0,
            speed,
        };
        let r_vehicle = Rotation3::from_euler_angles(vehicle.roll, vehicle.pitch, vehicle.yaw);
        let centre = Vector3::new(x, y, 0.0) + r_vehicle * self.mount_t;
        let r_cam = r_vehicle * self.mount_r;
        let (roll, pitch, yaw) = r_cam.euler_angles();
        let camera = Pose {
            x: centre.x,
            y: centre.y,
            z: centre.z,
            yaw,
            pitch,
            roll,
            speed,
        };
        let world_to_body = *r_cam.matrix();
        let world_to_body = world_to_body.transpose();
        let mut g = FrameGeom {
            index: i,
            t,
            t_ns: t_ns.round().max(0.0) as u64,
            t_nsf: t_ns,
            vehicle,
            camera,
            centre,
            world_to_body,
            travel,
            bg: RowGeom::default(),
        };
        if !with_horizon {
            return g;
        }
        // Horizon: where level directions around the camera's heading project.
        let row_at = |az: f64| -> Option<(f64, f64)> {
            let d = Vector3::new(az.cos(), az.sin(), 0.0);
            self.project_dir(&g, &d).map(|(u, v, _)| (u, v))
        };
        match (row_at(yaw - 0.2), row_at(yaw + 0.2)) {
            (Some((u0, v0)), Some((u1, v1))) if (u1 - u0).abs() > 1e-9 => {
                g.bg.horizon_slope = (v1 - v0) / (u1 - u0);
                g.bg.horizon0 = v0 - g.bg.horizon_slope * u0;
            }
            _ => g.bg.horizon0 = self.cy,
        }
        g.bg.tex_shift = (-self.focal * yaw).round() as i64;
        g
    }

    /// Body-frame direction to (distorted) pixel coordinates and depth.
    pub(super) fn project_body(&self, b: &Vector3<f64>) -> Option<(f64, f64, f64)> {
        // Optical frame: x right = -body y, y down = -body z, z forward = body x.
        self.lens.project(-b.y, -b.z, b.x)
    }

    pub(super) fn project(&self, g: &FrameGeom, p: &Vector3<f64>) -> Option<(f64, f64, f64)> {
        self.project_body(&(g.world_to_body * (p - g.centre)))
    }

    pub(super) fn project_dir(&self, g: &FrameGeom, d: &Vector3<f64>) -> Option<(f64, f64, f64)> {
        self.project_body(&(g.world_to_body * d))
    }

    /// Natural vignetting at an image point.
    pub(super) fn vignette(&self, u: f64, v: f64) -> f64 {
        let (dx, dy) = ((u - self.cx) / self.focal, (v - self.cy) / self.focal);
        let cos2 = 1.0 / (1.0 + dx * dx + dy * dy);
        cos2.powf(0.5 * self.vignetting)
    }

    pub(super) fn inside(&self, u: f64, v: f64) -> bool {
        u >= -0.5
            && v >= -0.5
            && u < f64::from(self.width) - 0.5
            && v < f64::from(self.height) - 0.5
    }

    /// The geometry at which something imaged at row `v` in the frame of `g0` is exposed: the
    /// start of that row's exposure (the frame's own geometry for a global shutter).
    pub(super) fn row_time_geometry(&self, g0: &FrameGeom, v: f64) -> FrameGeom {
        if self.line_time_ns <= 0.0 {
            return *g0;
        }
        let last = f64::from(self.height) - 1.0;
        self.geometry_at(
            g0.index,
            g0.t_nsf + v.clamp(0.0, last) * self.line_time_ns,
            false,
        )
    }
}
