//! Multi-beacon resection: the vehicle pose `(x, y, heading)` from the bearings to several
//! identified beacons in one frame, without any prior, robust to a wrong identification.
//!
//! For a trial heading the camera's ground position follows linearly from the bearing lines
//! (and, where the beacons stand higher or lower than the camera, from the ranges their
//! elevation angles imply); a scan over headings gives starting points, Levenberg-Marquardt
//! on the full reprojection error refines them. Minimal subsets of three beacons are tried in
//! turn and the solution that most observations agree with (chi-square gate) wins, so one
//! wrong identification or a reflection cannot pull the fix away.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use crate::model::{wrap_angle, BodyPose, Geometry};

/// One bearing: the mapped position of the beacon and where it was seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bearing {
    /// Beacon position in the map frame.
    pub world: Vector3<f64>,
    /// Observed undistorted normalized image point.
    pub seen: Vector2<f64>,
    /// Inverse of the measurement covariance (normalized image units).
    pub information: Matrix2<f64>,
}

/// The result of a resection.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Fix {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// Covariance of `(x, y, heading)`.
    pub covariance: Matrix3<f64>,
    /// Number of bearings consistent with the fix.
    pub inliers: usize,
}

/// Heading scan step (radians): fine enough that the refinement starts in the right basin.
const SCAN_STEP: f64 = std::f64::consts::PI / 90.0;
/// Most minimal subsets tried.
const MAX_SUBSETS: usize = 60;
/// Pairs are tried as minimal subsets up to this many bearings.
const MAX_PAIR_BEARINGS: usize = 8;
/// Equally supported poses farther apart than this make a resection ambiguous.
const AMBIGUITY_M: f64 = 1.0;
/// Equally supported headings farther apart than this make a resection ambiguous.
const AMBIGUITY_RAD: f64 = 0.05;
/// Penalty for a bearing whose beacon would be behind the camera.
const BEHIND_PENALTY: f64 = 1e9;

/// Squared Mahalanobis distance of each bearing from its prediction at `q`.
pub(crate) fn chi2(geom: &Geometry, q: &Vector3<f64>, b: &Bearing) -> f64 {
    match geom.project(&BodyPose::level(q.x, q.y, q.z), &b.world) {
        Some(p) => {
            let r = b.seen - p;
            (r.transpose() * b.information * r)[(0, 0)]
        }
        None => BEHIND_PENALTY,
    }
}

fn cost(geom: &Geometry, q: &Vector3<f64>, bearings: &[Bearing], subset: &[usize]) -> f64 {
    subset.iter().map(|&i| chi2(geom, q, &bearings[i])).sum()
}

/// The vehicle pose for a trial heading from the bearing lines (linear least squares).
fn position_for_heading(
    geom: &Geometry,
    heading: f64,
    bearings: &[Bearing],
    subset: &[usize],
) -> Option<Vector3<f64>> {
    let cam = geom.camera_in_vehicle();
    let mut a = Matrix2::zeros();
    let mut rhs = Vector2::zeros();
    for &i in subset {
        let b = &bearings[i];
        let ray = geom.ray_in_vehicle(&b.seen);
        let horizontal = (ray.x * ray.x + ray.y * ray.y).sqrt();
        if horizontal < 1e-9 {
            continue;
        }
        let azimuth = heading + ray.y.atan2(ray.x);
        let along = Vector2::new(azimuth.cos(), azimuth.sin());
        let across = Vector2::new(-along.y, along.x);
        let beacon = b.world.xy();
        // The camera lies on the bearing line through the beacon.
        a += across * across.transpose();
        rhs += across * across.dot(&beacon);
        // Its distance along the line follows from the elevation if the height differs.
        let dz = b.world.z - cam.z;
        let tan_elevation = ray.z / horizontal;
        if dz.abs() > 0.2 && tan_elevation.abs() > 1e-3 {
            let range = dz / tan_elevation;
            if range > 0.0 {
                // Range from elevation degrades with the square of the range: weigh it down.
                let w = 0.1 * (dz.abs() / range).min(1.0);
                a += w * along * along.transpose();
                rhs += w * along * (along.dot(&beacon) - range);
            }
        }
    }
    let camera = a.try_inverse()? * rhs;
    let (s, c) = heading.sin_cos();
    let offset = Vector2::new(c * cam.x - s * cam.y, s * cam.x + c * cam.y);
    let vehicle = camera - offset;
    Some(Vector3::new(vehicle.x, vehicle.y, heading))
}

/// Levenberg-Marquardt on the reprojection error of the bearings in `subset`.
fn refine(
    geom: &Geometry,
    start: Vector3<f64>,
    bearings: &[Bearing],
    subset: &[usize],
) -> (Vector3<f64>, f64, Matrix3<f64>) {
    let mut q = start;
    let mut current = cost(geom, &q, bearings, subset);
    let mut lambda = 1e-3;
    let mut normal = Matrix3::zeros();
    for _ in 0..50 {
        normal = Matrix3::zeros();
        let mut gradient = Vector3::zeros();
        for &i in subset {
            let b = &bearings[i];
            let pose = BodyPose::level(q.x, q.y, q.z);
            let Some(p0) = geom.project(&pose, &b.world) else {
                continue;
            };
            let mut jac = nalgebra::Matrix2x3::zeros();
            for k in 0..3 {
                let h = if k == 2 { 1e-7 } else { 1e-5 };
                let mut dq = q;
                dq[k] += h;
                let Some(p1) = geom.project(&BodyPose::level(dq.x, dq.y, dq.z), &b.world) else {
                    continue;
                };
                jac.set_column(k, &((p1 - p0) / h));
            }
            let r = b.seen - p0;
            normal += jac.transpose() * b.information * jac;
            gradient += jac.transpose() * b.information * r;
        }
        let mut improved = false;
        for _ in 0..10 {
            let damped = normal + Matrix3::from_diagonal(&normal.diagonal()) * lambda;
            let Some(inv) = damped.try_inverse() else {
                break;
            };
            let step = inv * gradient;
            let mut next = q + step;
            next.z = wrap_angle(next.z);
            let c = cost(geom, &next, bearings, subset);
            if c < current {
                let done = (current - c) < 1e-10 * current.max(1e-12) || step.norm() < 1e-9;
                q = next;
                current = c;
                lambda = (lambda * 0.3).max(1e-9);
                improved = true;
                if done {
                    let cov = normal
                        .try_inverse()
                        .unwrap_or_else(|| Matrix3::identity() * 1e6);
                    return (q, current, cov);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let cov = normal
        .try_inverse()
        .unwrap_or_else(|| Matrix3::identity() * 1e6);
    (q, current, cov)
}

/// The best pose for the bearings in `subset`: heading scan, then refinement of the three
/// best distinct starting headings.
fn solve(geom: &Geometry, bearings: &[Bearing], subset: &[usize]) -> Option<(Vector3<f64>, f64)> {
    let steps = (std::f64::consts::TAU / SCAN_STEP).round() as usize;
    let mut starts: [(f64, Option<Vector3<f64>>); 3] = [(f64::INFINITY, None); 3];
    for k in 0..steps {
        let heading = wrap_angle(k as f64 * SCAN_STEP);
        let Some(q) = position_for_heading(geom, heading, bearings, subset) else {
            continue;
        };
        let c = cost(geom, &q, bearings, subset);
        // Keep the three best starts that are at least 10 degrees apart.
        let near = starts.iter().position(|(_, s)| {
            s.is_some_and(|s| wrap_angle(s.z - heading).abs() < 10f64.to_radians())
        });
        match near {
            Some(j) if c < starts[j].0 => starts[j] = (c, Some(q)),
            Some(_) => {}
            None => {
                if c < starts[2].0 {
                    starts[2] = (c, Some(q));
                }
            }
        }
        starts.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    starts
        .iter()
        .filter_map(|(c, s)| s.filter(|_| *c < BEHIND_PENALTY))
        .map(|s| {
            let (q, c, _) = refine(geom, s, bearings, subset);
            (q, c)
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// Resection from `bearings`. `inlier` (same length) receives which bearings agree with the
/// fix under the chi-square `gate`; `None` if fewer than `min_inliers` agree on any pose.
pub(crate) fn resect(
    geom: &Geometry,
    bearings: &[Bearing],
    gate: f64,
    min_inliers: usize,
    inlier: &mut [bool],
) -> Option<Fix> {
    let n = bearings.len();
    debug_assert_eq!(inlier.len(), n);
    if n < min_inliers.max(2) {
        return None;
    }
    let all: Vec<usize> = (0..n).collect();
    // Minimal subsets: pairs (two beacons fix the pose through their elevations) while there
    // are few bearings, then triples.
    let mut subsets: Vec<Vec<usize>> = Vec::new();
    if (3..=MAX_PAIR_BEARINGS).contains(&n) {
        for i in 0..n {
            for j in i + 1..n {
                subsets.push(vec![i, j]);
            }
        }
    }
    if n >= 4 {
        'outer: for i in 0..n {
            for j in i + 1..n {
                for k in j + 1..n {
                    if subsets.len() >= MAX_SUBSETS {
                        break 'outer;
                    }
                    subsets.push(vec![i, j, k]);
                }
            }
        }
    }
    let mut hypotheses: Vec<(usize, f64, Vector3<f64>)> = Vec::new();
    let mut consider = |mut q: Vector3<f64>| {
        // Refit on the bearings that agree, so that hypotheses of the same consensus meet.
        let members: Vec<usize> = (0..n)
            .filter(|&i| chi2(geom, &q, &bearings[i]) < gate)
            .collect();
        if members.len() >= 2 {
            q = refine(geom, q, bearings, &members).0;
        }
        let mut count = 0;
        let mut total = 0.0;
        for b in bearings {
            let c = chi2(geom, &q, b);
            if c < gate {
                count += 1;
                total += c;
            }
        }
        hypotheses.push((count, total, q));
    };
    if let Some((q, _)) = solve(geom, bearings, &all) {
        consider(q);
    }
    for s in &subsets {
        if let Some((q, _)) = solve(geom, bearings, s) {
            consider(q);
        }
    }
    let best = hypotheses
        .iter()
        .copied()
        .max_by(|a, b| a.0.cmp(&b.0).then(b.1.total_cmp(&a.1)))?;
    // Two different poses that the same number of bearings agree with: some bearing is wrong
    // and there is no telling which. Better no fix than a wrong one.
    let rival = hypotheses.iter().any(|h| {
        h.0 == best.0
            && ((h.2.xy() - best.2.xy()).norm() > AMBIGUITY_M
                || wrap_angle(h.2.z - best.2.z).abs() > AMBIGUITY_RAD)
    });
    if rival {
        return None;
    }
    let best = Some(best);
    let (_, _, mut q) = best?;
    // Refine on the agreeing bearings, then re-select them once at the refined pose.
    let mut cov = Matrix3::identity();
    for _ in 0..2 {
        let members: Vec<usize> = (0..n)
            .filter(|&i| chi2(geom, &q, &bearings[i]) < gate)
            .collect();
        if members.len() < min_inliers.max(2) {
            return None;
        }
        let (refined, _, c) = refine(geom, q, bearings, &members);
        q = refined;
        cov = c;
    }
    let mut inliers = 0;
    for (flag, b) in inlier.iter_mut().zip(bearings) {
        *flag = chi2(geom, &q, b) < gate;
        inliers += usize::from(*flag);
    }
    if inliers < min_inliers.max(2) || !cov.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Fix {
        x: q.x,
        y: q.y,
        heading: q.z,
        covariance: cov,
        inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Distortion, Intrinsics, Mount};

    fn geometry() -> Geometry {
        let camera = Camera::new(
            1280,
            1024,
            Intrinsics {
                fx: 1200.0,
                fy: 1200.0,
                cx: 640.0,
                cy: 512.0,
            },
            Distortion::default(),
            Mount {
                translation: Vector3::new(1.5, 0.2, 1.4),
                roll: 0.0,
                pitch: 0.02,
                yaw: 0.0,
            },
        )
        .unwrap();
        Geometry::new(&camera, 0.5)
    }

    fn bearings(geom: &Geometry, truth: &Vector3<f64>, beacons: &[[f64; 3]]) -> Vec<Bearing> {
        let sigma = 0.5 / 1200.0;
        let information = Matrix2::identity() / (sigma * sigma);
        beacons
            .iter()
            .map(|&w| {
                let world = Vector3::from(w);
                let seen = geom
                    .project(&BodyPose::level(truth.x, truth.y, truth.z), &world)
                    .unwrap();
                Bearing {
                    world,
                    seen,
                    information,
                }
            })
            .collect()
    }

    const BEACONS: [[f64; 3]; 5] = [
        [140.0, 56.0, 3.0],
        [170.0, 66.0, 3.0],
        [200.0, 58.0, 2.5],
        [230.0, 70.0, 3.5],
        [260.0, 60.0, 3.0],
    ];

    #[test]
    fn recovers_the_pose_from_three_bearings_without_a_prior() {
        let geom = geometry();
        let truth = Vector3::new(100.0, 60.0, 0.1);
        let b = bearings(&geom, &truth, &BEACONS[..3]);
        let mut inlier = vec![false; 3];
        let fix = resect(&geom, &b, 13.8, 3, &mut inlier).unwrap();
        assert!(
            (fix.x - truth.x).abs() < 1e-4 && (fix.y - truth.y).abs() < 1e-4,
            "{fix:?}"
        );
        assert!(wrap_angle(fix.heading - truth.z).abs() < 1e-6, "{fix:?}");
        assert_eq!(inlier, [true; 3]);
    }

    #[test]
    fn two_bearings_suffice_when_heights_differ_from_the_camera() {
        let geom = geometry();
        let truth = Vector3::new(100.0, 60.0, -0.05);
        let b = bearings(&geom, &truth, &BEACONS[..2]);
        let mut inlier = vec![false; 2];
        let fix = resect(&geom, &b, 13.8, 2, &mut inlier).unwrap();
        assert!(
            (Vector2::new(fix.x, fix.y) - truth.xy()).norm() < 1e-3,
            "{fix:?}"
        );
    }

    #[test]
    fn a_wrong_identification_is_rejected() {
        let geom = geometry();
        let truth = Vector3::new(100.0, 60.0, 0.1);
        let mut b = bearings(&geom, &truth, &BEACONS);
        // Bearing 2 was really beacon 4: its map position is that of another beacon.
        b[2].world = Vector3::new(215.0, 50.0, 3.0);
        let mut inlier = vec![false; 5];
        let fix = resect(&geom, &b, 13.8, 3, &mut inlier).unwrap();
        assert_eq!(inlier, [true, true, false, true, true]);
        assert_eq!(fix.inliers, 4);
        assert!(
            (Vector2::new(fix.x, fix.y) - truth.xy()).norm() < 1e-3,
            "{fix:?}"
        );
    }

    #[test]
    fn three_bearings_with_a_wrong_one_give_no_fix_rather_than_a_wrong_one() {
        let geom = geometry();
        let truth = Vector3::new(100.0, 60.0, 0.1);
        for wrong in 0..3 {
            let mut b = bearings(&geom, &truth, &BEACONS[..3]);
            b[wrong].world = Vector3::new(215.0, 50.0, 3.0);
            let mut inlier = vec![false; 3];
            if let Some(fix) = resect(&geom, &b, 13.8, 2, &mut inlier) {
                assert!(
                    (Vector2::new(fix.x, fix.y) - truth.xy()).norm() < 0.5,
                    "{wrong}: {fix:?}"
                );
                assert!(!inlier[wrong]);
            }
        }
    }

    #[test]
    fn too_few_bearings_give_no_fix() {
        let geom = geometry();
        let truth = Vector3::new(100.0, 60.0, 0.1);
        let b = bearings(&geom, &truth, &BEACONS[..1]);
        assert!(resect(&geom, &b, 13.8, 2, &mut [false]).is_none());
        let b = bearings(&geom, &truth, &BEACONS[..2]);
        assert!(resect(&geom, &b, 13.8, 3, &mut [false; 2]).is_none());
    }
}
