//! The bearing measurement model: where a mapped beacon appears, in undistorted normalized
//! image coordinates, for a given vehicle pose; and the inverse, a viewing ray in the vehicle
//! frame from an observed image point.
//!
//! The vehicle moves on the ground plane `z = 0` of the map frame; its body may pitch and roll
//! slightly (suspension, road camber), which the filter carries as two small extra angles.
//!
//! The filter's measurement model is here too ([`Measurement`]): the point at which a beacon
//! is seen from a filter state (its layout, [`State`], with it), with the state's calibration
//! errors applied, and the innovation of a bearing with its Jacobian.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

use crate::camera::{rotation_zyx, Camera};

/// Length of the localizer's state vector.
pub(crate) const N: usize = 10;
/// The localizer's state: `x, y` (m, map frame), `heading`, `speed`, `yaw_rate`, the body's
/// `pitch` and `roll`, the odometer's scale error, the focal length's relative error and the
/// camera height's error, at the indices below.
pub(crate) type State = SVector<f64, N>;
/// Jacobian of one bearing (undistorted normalized image point) by the state.
pub(crate) type Jacobian = SMatrix<f64, 2, N>;
pub(crate) const X: usize = 0;
pub(crate) const Y: usize = 1;
pub(crate) const HEADING: usize = 2;
pub(crate) const SPEED: usize = 3;
pub(crate) const YAW_RATE: usize = 4;
pub(crate) const PITCH: usize = 5;
pub(crate) const ROLL: usize = 6;
/// Relative scale error of the wheel-speed sensor: it reads `speed * (1 + scale)`.
pub(crate) const ODO_SCALE: usize = 7;
/// Relative error of the focal length the localizer was given: the camera's true focal length
/// is `(1 + focal) f`, so points come out `1 + focal` times too far from the centre (before
/// the given camera undoes the lens distortion, which it then undoes at the wrong radius).
pub(crate) const FOCAL: usize = 8;
/// Error of the camera's mounting height as given, metres (positive: the camera is higher).
pub(crate) const CAM_HEIGHT: usize = 9;

/// The vehicle pose the measurement model depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BodyPose {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub pitch: f64,
    pub roll: f64,
}

impl BodyPose {
    pub fn level(x: f64, y: f64, heading: f64) -> BodyPose {
        BodyPose {
            x,
            y,
            heading,
            pitch: 0.0,
            roll: 0.0,
        }
    }
}

/// The camera geometry relative to the vehicle, prepared for fast projection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Geometry {
    /// Vehicle frame -> optical frame rotation.
    vehicle_to_optical: Matrix3<f64>,
    /// Optical centre in the vehicle frame.
    camera_in_vehicle: Vector3<f64>,
    /// Points closer than this along the optical axis are not projected.
    min_depth: f64,
}

impl Geometry {
    pub fn new(camera: &Camera, min_depth: f64) -> Geometry {
        // Camera body (x forward, y left, z up) -> optical (x right, y down, z forward).
        #[rustfmt::skip]
        let body_to_optical = Matrix3::new(
            0.0, -1.0,  0.0,
            0.0,  0.0, -1.0,
            1.0,  0.0,  0.0,
        );
        Geometry {
            vehicle_to_optical: body_to_optical * camera.mount_rotation().transpose(),
            camera_in_vehicle: camera.mount().translation,
            min_depth,
        }
    }

    pub fn camera_in_vehicle(&self) -> &Vector3<f64> {
        &self.camera_in_vehicle
    }

    /// The beacon at world position `p` in the optical frame, the camera pitched by a
    /// further `tilt` radians about its own optical centre (in the sense of a body pitch).
    fn optical(&self, pose: &BodyPose, p: &Vector3<f64>, tilt: f64) -> Vector3<f64> {
        let r = rotation_zyx(pose.heading, pose.pitch, pose.roll);
        let in_vehicle = r.transpose() * (p - Vector3::new(pose.x, pose.y, 0.0));
        let from_camera = in_vehicle - self.camera_in_vehicle;
        if tilt == 0.0 {
            self.vehicle_to_optical * from_camera
        } else {
            self.vehicle_to_optical * rotation_zyx(0.0, tilt, 0.0).transpose() * from_camera
        }
    }

    /// Undistorted normalized image coordinates of the world point `p`, or `None` if it is
    /// not in front of the camera.
    pub fn project(&self, pose: &BodyPose, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.project_tilted(pose, p, 0.0)
    }

    /// As [`Geometry::project`], with the camera pitched by a further `tilt` radians about its
    /// own optical centre: a body pitch about the vehicle's reference point also moves the
    /// camera (by its height times the angle), a mounting error does not.
    pub fn project_tilted(
        &self,
        pose: &BodyPose,
        p: &Vector3<f64>,
        tilt: f64,
    ) -> Option<Vector2<f64>> {
        let o = self.optical(pose, p, tilt);
        if o.z < self.min_depth {
            return None;
        }
        Some(Vector2::new(o.x / o.z, o.y / o.z))
    }

    /// The viewing ray of an undistorted normalized image point, in the vehicle frame (not
    /// normalized; its forward component is positive for points in front of the camera).
    pub fn ray_in_vehicle(&self, n: &Vector2<f64>) -> Vector3<f64> {
        self.vehicle_to_optical.transpose() * Vector3::new(n.x, n.y, 1.0)
    }
}

/// The filter's measurement model: the camera (its intrinsics and distortion as given) and
/// its geometry on the vehicle.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Measurement<'a> {
    pub geometry: &'a Geometry,
    pub camera: &'a Camera,
}

/// The body pose of a filter state.
fn body_pose(state: &State) -> BodyPose {
    BodyPose {
        x: state[X],
        y: state[Y],
        heading: state[HEADING],
        pitch: state[PITCH],
        roll: state[ROLL],
    }
}

impl Measurement<'_> {
    /// The undistorted normalized point at which `world` is seen from `state` moved on by
    /// `dt_s` (rolling shutter), with the calibration errors of the state applied.
    pub fn predict(&self, state: &State, world: &Vector3<f64>, dt_s: f64) -> Option<Vector2<f64>> {
        let mut moved = *state;
        if dt_s != 0.0 {
            // A few milliseconds: the straight-line step of the motion model is enough.
            let th = state[HEADING];
            moved[X] += state[SPEED] * dt_s * th.cos();
            moved[Y] += state[SPEED] * dt_s * th.sin();
            moved[HEADING] = th + state[YAW_RATE] * dt_s;
        }
        // A camera higher by `h` sees every point `h` lower.
        let p = world - Vector3::new(0.0, 0.0, state[CAM_HEIGHT]);
        // The body's pitch turns the camera about its own centre: it moves the camera by
        // millimetres too (its height times the angle), but a constant mounting-pitch error,
        // which this state also absorbs, does not, and a filter that moved the camera with
        // it would carry that error as a position bias (7 mm for 0.3 deg at 1.4 m).
        let mut pose = body_pose(&moved);
        let tilt = std::mem::take(&mut pose.pitch);
        let n = self.geometry.project_tilted(&pose, &p, tilt)?;
        let scale = 1.0 + state[FOCAL];
        if self.camera.distortion().is_pinhole() {
            return Some(n * scale);
        }
        // The lens distorts before the focal length scales: the pixel is where the true
        // focal length puts the distorted point, and the given camera undoes the distortion
        // at a radius off by the focal length's error.
        let d = self.camera.distortion().apply(n.x, n.y);
        let k = self.camera.intrinsics();
        let pixel = [k.fx * scale * d[0] + k.cx, k.fy * scale * d[1] + k.cy];
        let seen = self.camera.undistort(pixel)?;
        Some(Vector2::new(seen[0], seen[1]))
    }

    /// Innovation and measurement Jacobian (central differences) of the beacon at `world`
    /// seen at `seen`, `dt_s` after the time of `state`.
    pub fn innovation(
        &self,
        state: &State,
        world: &Vector3<f64>,
        seen: &Vector2<f64>,
        dt_s: f64,
    ) -> Option<(Vector2<f64>, Jacobian)> {
        let predicted = self.predict(state, world, dt_s)?;
        let mut h = Jacobian::zeros();
        let moving: &[usize] = if dt_s != 0.0 { &[SPEED, YAW_RATE] } else { &[] };
        for &k in [X, Y, HEADING, PITCH, ROLL, FOCAL, CAM_HEIGHT]
            .iter()
            .chain(moving)
        {
            let step = if matches!(k, X | Y | CAM_HEIGHT) {
                1e-5
            } else {
                1e-7
            };
            let (mut a, mut c) = (*state, *state);
            a[k] += step;
            c[k] -= step;
            let pa = self.predict(&a, world, dt_s)?;
            let pc = self.predict(&c, world, dt_s)?;
            h.set_column(k, &((pa - pc) / (2.0 * step)));
        }
        Some((seen - predicted, h))
    }
}

/// Wraps an angle into `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = a.rem_euclid(TAU);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Distortion, Intrinsics, Mount};

    fn camera(pitch_deg: f64, yaw_deg: f64) -> Camera {
        Camera::new(
            1280,
            1024,
            Intrinsics {
                fx: 1000.0,
                fy: 1000.0,
                cx: 640.0,
                cy: 512.0,
            },
            Distortion::default(),
            Mount {
                translation: Vector3::new(2.0, 0.0, 1.5),
                roll: 0.0,
                pitch: pitch_deg.to_radians(),
                yaw: yaw_deg.to_radians(),
            },
        )
        .unwrap()
    }

    #[test]
    fn a_beacon_straight_ahead_projects_to_the_centre() {
        let g = Geometry::new(&camera(0.0, 0.0), 0.5);
        // Vehicle at (10, 5) heading north; camera 2 m ahead and 1.5 m up.
        let pose = BodyPose::level(10.0, 5.0, std::f64::consts::FRAC_PI_2);
        let n = g.project(&pose, &Vector3::new(10.0, 57.0, 1.5)).unwrap();
        assert!(n.norm() < 1e-12, "{n}");
        // 5 m to the left of the axis at 50 m is x = -0.1; 1 m above the camera is y = -0.02.
        let n = g.project(&pose, &Vector3::new(5.0, 57.0, 2.5)).unwrap();
        assert!((n - Vector2::new(-0.1, -0.02)).norm() < 1e-12, "{n}");
        assert!(g.project(&pose, &Vector3::new(10.0, 0.0, 1.5)).is_none());
    }

    #[test]
    fn mount_pitch_and_body_pitch_move_the_image_the_same_way() {
        let down = Geometry::new(&camera(1.0, 0.0), 0.5);
        let level = Geometry::new(&camera(0.0, 0.0), 0.5);
        let p = Vector3::new(50.0, 0.0, 1.5);
        let a = down.project(&BodyPose::level(0.0, 0.0, 0.0), &p).unwrap();
        // Pitching the camera down makes a point at its height appear higher (y < 0).
        assert!(
            a.y < 0.0 && (a.y + 1f64.to_radians().tan()).abs() < 1e-3,
            "{a}"
        );
        let pitched = BodyPose {
            pitch: 1f64.to_radians(),
            ..BodyPose::level(0.0, 0.0, 0.0)
        };
        let b = level.project(&pitched, &p).unwrap();
        assert!((a.y - b.y).abs() < 2e-3, "{a} {b}");
    }

    #[test]
    fn a_tilt_turns_the_camera_in_place_a_body_pitch_also_moves_it() {
        let g = Geometry::new(&camera(0.0, 0.0), 0.5);
        let p = Vector3::new(60.0, 4.0, 6.0);
        let angle = 0.3f64.to_radians();
        let pitched = BodyPose {
            pitch: angle,
            ..BodyPose::level(0.0, 0.0, 0.0)
        };
        // The body pitch carries the camera (2 m ahead, 1.5 m up) around the reference point.
        let t = *g.camera_in_vehicle();
        let moved = rotation_zyx(0.0, angle, 0.0) * t - t;
        assert!((moved.x - 1.5 * angle).abs() < 1e-4, "{moved}");
        let body = g.project(&pitched, &p).unwrap();
        // The same view: the camera turned in place, from where the body pitch put it.
        let there = BodyPose::level(moved.x, moved.y, 0.0);
        let tilted = g
            .project_tilted(&there, &(p - Vector3::new(0.0, 0.0, moved.z)), angle)
            .unwrap();
        assert!((body - tilted).norm() < 1e-12, "{body} {tilted}");
        // From where the camera was (8 mm behind), the tilt alone sees the beacon elsewhere.
        let in_place = g
            .project_tilted(&BodyPose::level(0.0, 0.0, 0.0), &p, angle)
            .unwrap();
        assert!((body - in_place).norm() > 1e-6, "{body} {in_place}");
    }

    #[test]
    fn rays_invert_projection() {
        let g = Geometry::new(&camera(3.0, 10.0), 0.5);
        let pose = BodyPose::level(0.0, 0.0, 0.0);
        let p = Vector3::new(40.0, 9.0, 4.0);
        let n = g.project(&pose, &p).unwrap();
        let ray = g.ray_in_vehicle(&n);
        let to_p = p - g.camera_in_vehicle();
        assert!((ray.normalize() - to_p.normalize()).norm() < 1e-12);
    }

    #[test]
    fn angles_wrap() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
