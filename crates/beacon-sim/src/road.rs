//! Road centreline geometry (straights and arcs) and the vehicle's motion along it.

use crate::scenario::{RoadConfig, RoadSegment, SpeedProfile};

/// A piece of the centreline with its start state.
#[derive(Debug, Clone, Copy)]
struct Piece {
    s0: f64,
    length: f64,
    x0: f64,
    y0: f64,
    heading0: f64,
    /// Signed curvature (1/m, positive left); 0 for a straight.
    curvature: f64,
}

/// The road centreline as a function of arc length `s` (straight beyond both ends).
#[derive(Debug, Clone)]
pub struct Road {
    pieces: Vec<Piece>,
}

/// A point on the road: position and heading of the centreline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadPoint {
    /// World x (m).
    pub x: f64,
    /// World y (m).
    pub y: f64,
    /// Heading of the centreline (rad, counter-clockwise from x).
    pub heading: f64,
    /// Signed curvature (1/m).
    pub curvature: f64,
}

impl Road {
    /// Builds the centreline from its segments (non-finite or non-positive lengths are skipped;
    /// the scenario validation rejects them first).
    pub fn new(cfg: &RoadConfig) -> Road {
        let mut pieces = Vec::new();
        let (mut s, mut x, mut y, mut h) = (0.0, 0.0, 0.0, 0.0f64);
        for seg in &cfg.segments {
            let (length, curvature) = match *seg {
                RoadSegment::Straight { length_m } => (length_m, 0.0),
                RoadSegment::Arc { length_m, radius_m } => (length_m, 1.0 / radius_m),
            };
            if !(length.is_finite() && length > 0.0 && curvature.is_finite()) {
                continue;
            }
            let p = Piece {
                s0: s,
                length,
                x0: x,
                y0: y,
                heading0: h,
                curvature,
            };
            let end = p.at(length);
            pieces.push(p);
            s += length;
            (x, y, h) = (end.x, end.y, end.heading);
        }
        if pieces.is_empty() {
            pieces.push(Piece {
                s0: 0.0,
                length: 1.0,
                x0: 0.0,
                y0: 0.0,
                heading0: 0.0,
                curvature: 0.0,
            });
        }
        Road { pieces }
    }

    /// Total length of the defined segments.
    pub fn length(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.s0 + p.length)
    }

    /// The centreline at arc length `s`.
    pub fn at(&self, s: f64) -> RoadPoint {
        let first = &self.pieces[0];
        if s < 0.0 {
            let p = first.at(0.0);
            return RoadPoint {
                x: p.x + s * p.heading.cos(),
                y: p.y + s * p.heading.sin(),
                curvature: 0.0,
                ..p
            };
        }
        let i = self.pieces.partition_point(|p| p.s0 <= s).saturating_sub(1);
        let piece = &self.pieces[i];
        let ds = s - piece.s0;
        if ds <= piece.length {
            return piece.at(ds);
        }
        let p = piece.at(piece.length);
        let extra = ds - piece.length;
        RoadPoint {
            x: p.x + extra * p.heading.cos(),
            y: p.y + extra * p.heading.sin(),
            curvature: 0.0,
            ..p
        }
    }

    /// World `[x, y]` of the point `lateral` metres left of the centreline at `s`.
    pub fn point(&self, s: f64, lateral: f64) -> [f64; 2] {
        let p = self.at(s);
        [
            p.x - lateral * p.heading.sin(),
            p.y + lateral * p.heading.cos(),
        ]
    }

    /// Arc length of the centreline point nearest to world `(x, y)` (coarse search, then
    /// refinement; exact for the straight and arc pieces used here to a few millimetres).
    pub fn project(&self, x: f64, y: f64) -> f64 {
        let len = self.length();
        let d2 = |s: f64| {
            let p = self.at(s);
            (p.x - x).powi(2) + (p.y - y).powi(2)
        };
        let mut best = 0.0;
        let mut best_d = f64::INFINITY;
        let step = 1.0;
        let mut s = -50.0;
        while s <= len + 50.0 {
            let d = d2(s);
            if d < best_d {
                best_d = d;
                best = s;
            }
            s += step;
        }
        // Golden-section refinement on [best - step, best + step].
        let (mut a, mut b) = (best - step, best + step);
        for _ in 0..40 {
            let m1 = b - (b - a) * 0.618_033_988_75;
            let m2 = a + (b - a) * 0.618_033_988_75;
            if d2(m1) < d2(m2) {
                b = m2;
            } else {
                a = m1;
            }
        }
        0.5 * (a + b)
    }
}

impl Piece {
    fn at(&self, ds: f64) -> RoadPoint {
        let k = self.curvature;
        let h = self.heading0 + k * ds;
        let (x, y) = if k.abs() < 1e-12 {
            (
                self.x0 + ds * self.heading0.cos(),
                self.y0 + ds * self.heading0.sin(),
            )
        } else {
            (
                self.x0 + (h.sin() - self.heading0.sin()) / k,
                self.y0 - (h.cos() - self.heading0.cos()) / k,
            )
        };
        RoadPoint {
            x,
            y,
            heading: h,
            curvature: k,
        }
    }
}

/// Speed as a piecewise-linear function of time, integrated exactly.
#[derive(Debug, Clone)]
pub struct Motion {
    /// `(t, v, s)` knots: time, speed, distance travelled since `t = 0`.
    knots: Vec<(f64, f64, f64)>,
}

impl Motion {
    /// The motion for a speed profile (validated by the scenario first).
    pub fn new(profile: &SpeedProfile) -> Motion {
        let pts: Vec<(f64, f64)> = match profile {
            SpeedProfile::Constant { speed_mps } => vec![(0.0, *speed_mps)],
            SpeedProfile::Accelerate {
                start_mps,
                accel_mps2,
                max_mps,
            } => {
                if *accel_mps2 > 0.0 && max_mps > start_mps {
                    vec![
                        (0.0, *start_mps),
                        ((max_mps - start_mps) / accel_mps2, *max_mps),
                    ]
                } else {
                    vec![(0.0, *start_mps)]
                }
            }
            SpeedProfile::Points { points } => {
                let mut v: Vec<(f64, f64)> = points.iter().map(|p| (p[0], p[1])).collect();
                if v.is_empty() {
                    v.push((0.0, 0.0));
                }
                if v[0].0 > 0.0 {
                    v.insert(0, (0.0, v[0].1));
                }
                v
            }
        };
        let mut knots = Vec::with_capacity(pts.len());
        let mut s = 0.0;
        for (i, &(t, v)) in pts.iter().enumerate() {
            if i > 0 {
                let (t0, v0, _) = knots[i - 1];
                s += 0.5 * (v0 + v) * (t - t0);
            }
            knots.push((t, v, s));
        }
        // Rebase so that s(0) = 0 even if the profile starts before t = 0.
        let s_at_0 = Self::eval(&knots, 0.0).1;
        for k in &mut knots {
            k.2 -= s_at_0;
        }
        Motion { knots }
    }

    fn eval(knots: &[(f64, f64, f64)], t: f64) -> (f64, f64) {
        let i = knots.partition_point(|k| k.0 <= t);
        if i == 0 {
            let (t0, v0, s0) = knots[0];
            return (v0, s0 + v0 * (t - t0));
        }
        let (t0, v0, s0) = knots[i - 1];
        if i == knots.len() {
            return (v0, s0 + v0 * (t - t0));
        }
        let (t1, v1, _) = knots[i];
        let a = if t1 > t0 { (v1 - v0) / (t1 - t0) } else { 0.0 };
        let dt = t - t0;
        (v0 + a * dt, s0 + v0 * dt + 0.5 * a * dt * dt)
    }

    /// Speed (m/s) and distance travelled (m) at time `t` (s).
    pub fn at(&self, t: f64) -> (f64, f64) {
        Self::eval(&self.knots, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_geometry_is_exact() {
        let road = Road::new(&RoadConfig {
            segments: vec![
                RoadSegment::Straight { length_m: 100.0 },
                RoadSegment::Arc {
                    length_m: std::f64::consts::PI * 50.0,
                    radius_m: 100.0,
                },
                RoadSegment::Straight { length_m: 10.0 },
            ],
        });
        // A quarter circle of radius 100 starting at (100, 0) heading +x ends at (200, 100).
        let p = road.at(100.0 + std::f64::consts::PI * 50.0);
        assert!(
            (p.x - 200.0).abs() < 1e-9 && (p.y - 100.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!((p.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let q = road.at(road.length() + 5.0);
        assert!(
            (q.x - 200.0).abs() < 1e-9 && (q.y - 115.0).abs() < 1e-9,
            "{q:?}"
        );
        let left = road.point(50.0, 2.0);
        assert_eq!(left, [50.0, 2.0]);
        let s = road.project(150.0, 20.0);
        let back = road.at(s);
        // Nearest point on the arc: on the ray from the centre (100, 100).
        let (dx, dy) = (back.x - 100.0, back.y - 100.0);
        assert!(((dx * dx + dy * dy).sqrt() - 100.0).abs() < 1e-6);
        assert!((dy / dx - (20.0 - 100.0) / 50.0).abs() < 1e-4);
    }

    #[test]
    fn acceleration_integrates() {
        let m = Motion::new(&SpeedProfile::Accelerate {
            start_mps: 0.0,
            accel_mps2: 1.0,
            max_mps: 8.0,
        });
        assert_eq!(m.at(4.0), (4.0, 8.0));
        assert_eq!(m.at(8.0), (8.0, 32.0));
        assert_eq!(m.at(10.0), (8.0, 48.0));
        let still = Motion::new(&SpeedProfile::Constant { speed_mps: 0.0 });
        assert_eq!(still.at(100.0), (0.0, 0.0));
    }
}
