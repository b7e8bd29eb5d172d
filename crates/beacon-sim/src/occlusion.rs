//! Occlusion: boxes moving along the road (other vehicles) that cut lines of sight.

use nalgebra::Vector3;

use crate::road::{Motion, Road};
use crate::scenario::OccluderConfig;

/// An occluder placed at one instant: a box standing on the ground, aligned with the road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedBox {
    /// Centre of the box's footprint on the ground (world, m).
    pub centre: [f64; 2],
    /// Heading of its length axis (rad).
    pub heading: f64,
    /// Half length, half width (m).
    pub half: [f64; 2],
    /// Height (m).
    pub height: f64,
}

impl PlacedBox {
    /// Where occluder `o`, moving by `motion` (its speed profile), is at time `t` (s);
    /// `None` while it is not active.
    pub fn of(o: &OccluderConfig, motion: &Motion, road: &Road, t: f64) -> Option<PlacedBox> {
        if let Some([a, b]) = o.active_s {
            if t < a || t > b {
                return None;
            }
        }
        let s = o.start_s_m + motion.at(t).1;
        let [x, y] = road.point(s, o.lane_offset_m);
        Some(PlacedBox {
            centre: [x, y],
            heading: road.at(s).heading,
            half: [0.5 * o.length_m, 0.5 * o.width_m],
            height: o.height_m,
        })
    }

    /// Whether the segment from `a` to `b` passes through the box (slab test in the box's
    /// frame; touching the surface counts as passing).
    pub fn cuts(&self, a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        let (c, s) = (self.heading.cos(), self.heading.sin());
        let local = |p: &Vector3<f64>| {
            let (dx, dy) = (p.x - self.centre[0], p.y - self.centre[1]);
            [c * dx + s * dy, -s * dx + c * dy, p.z - 0.5 * self.height]
        };
        let (pa, pb) = (local(a), local(b));
        let half = [self.half[0], self.half[1], 0.5 * self.height];
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for k in 0..3 {
            let d = pb[k] - pa[k];
            if d.abs() < 1e-12 {
                if pa[k].abs() > half[k] {
                    return false;
                }
                continue;
            }
            let (mut ta, mut tb) = ((-half[k] - pa[k]) / d, (half[k] - pa[k]) / d);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
            if t0 > t1 {
                return false;
            }
        }
        true
    }
}

/// Whether any of `boxes` cuts the segment from `a` to `b`.
pub fn blocked(boxes: &[PlacedBox], a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
    boxes.iter().any(|bx| bx.cuts(a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{RoadConfig, SpeedProfile};

    #[test]
    fn a_truck_ahead_hides_what_is_behind_it_only() {
        let road = Road::new(&RoadConfig::default());
        let truck = OccluderConfig {
            start_s_m: 20.0,
            speed: SpeedProfile::Constant { speed_mps: 5.0 },
            ..OccluderConfig::default()
        };
        let motion = Motion::new(&truck.speed);
        let bx = PlacedBox::of(&truck, &motion, &road, 2.0).unwrap();
        assert_eq!(bx.centre, [30.0, 0.0]);
        let cam = Vector3::new(0.0, 0.0, 1.4);
        // Straight ahead behind the truck, low enough: hidden.
        assert!(bx.cuts(&cam, &Vector3::new(80.0, 0.0, 3.0)));
        // High above it: the line clears the roof (3.6 m at 26 m, the line is at 3.9 m there).
        assert!(!bx.cuts(&cam, &Vector3::new(80.0, 0.0, 9.0)));
        // Beside it: clear.
        assert!(!bx.cuts(&cam, &Vector3::new(80.0, 8.0, 3.0)));
        // In front of it: the segment ends before the box.
        assert!(!bx.cuts(&cam, &Vector3::new(20.0, 0.0, 3.0)));
        let timed = OccluderConfig {
            active_s: Some([1.0, 3.0]),
            ..truck
        };
        assert!(PlacedBox::of(&timed, &motion, &road, 0.5).is_none());
        assert!(PlacedBox::of(&timed, &motion, &road, 2.5).is_some());
        assert!(blocked(&[bx], &cam, &Vector3::new(80.0, 0.5, 2.0)));
        assert!(!blocked(&[], &cam, &Vector3::new(80.0, 0.5, 2.0)));
    }
}
