//! Ground truth of a capture and the one association of what the decoder saw (a track's
//! centroids, an observation's pixel) with the beacon it lies on.
//!
//! Ground truth comes as [`TruthFrame`]s, the subset of the simulator's
//! `/irbeacon/ground_truth` JSON that evaluation needs, so that recorded captures with such a
//! channel are scored exactly like streamed simulations.
//!
//! ```
//! use beacon_eval::truth::{TruthBeacon, TruthFrame, TruthVehicle};
//!
//! let frame = TruthFrame {
//!     t_ns: 0,
//!     vehicle: TruthVehicle::default(),
//!     beacons: vec![TruthBeacon::at("000100110010", [100.0, 50.0], 60.0)],
//! };
//! let (k, d) = frame.nearest_beacon([103.0, 54.0], 6.0).unwrap();
//! assert_eq!((k, d), (0, 5.0));
//! assert!(frame.nearest_beacon([110.0, 50.0], 6.0).is_none());
//! ```

use std::collections::BTreeMap;

use crate::accuracy::TruthPose;
use beacon_capture::{McapCapture, GROUND_TRUTH_TOPIC};
use beacon_sim::FrameTruth;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Association radius between what the decoder saw and a projected beacon centre, pixels.
pub const ASSOC_RADIUS_PX: f64 = 6.0;

/// Vehicle state in one frame of ground truth.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct TruthVehicle {
    /// Position, metres (world x: forward along the road at the start).
    pub x: f64,
    /// Position, metres (world y: left).
    pub y: f64,
    /// Heading, radians counter-clockwise from the world x axis (0 when the truth has none).
    #[serde(default)]
    pub yaw: f64,
}

/// One beacon in one frame of ground truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TruthBeacon {
    /// Its identifier.
    pub id: String,
    /// Projected centre in the image, if in front of the camera and inside the image.
    pub pixel: Option<[f64; 2]>,
    /// Distance from the camera, metres.
    pub distance_m: f64,
    /// Whether it can be seen (front towards the camera, centre in the image); a beacon not
    /// in view is never associated with anything the decoder saw.
    #[serde(default = "yes")]
    pub in_view: bool,
    /// The bit it shows (`None`: dark or not given).
    #[serde(default)]
    pub bit: Option<u8>,
    /// Whether its identifier is in the deployment list (true when the truth does not say).
    #[serde(default = "yes")]
    pub listed: bool,
    /// Whether it shows the unconfigured pattern instead of an identifier.
    #[serde(default)]
    pub unconfigured: bool,
}

fn yes() -> bool {
    true
}

impl TruthBeacon {
    /// A beacon in view at `pixel`, `distance_m` away, showing no particular bit.
    pub fn at(id: &str, pixel: [f64; 2], distance_m: f64) -> TruthBeacon {
        TruthBeacon {
            id: id.to_string(),
            pixel: Some(pixel),
            distance_m,
            in_view: true,
            bit: None,
            listed: true,
            unconfigured: false,
        }
    }

    /// The projected centre if the beacon is in view.
    pub fn visible_pixel(&self) -> Option<[f64; 2]> {
        self.pixel.filter(|_| self.in_view)
    }
}

/// One frame of ground truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TruthFrame {
    /// Frame time.
    pub t_ns: u64,
    /// The vehicle (all zero when the truth has none).
    #[serde(default)]
    pub vehicle: TruthVehicle,
    /// Every beacon of the scenario, in scenario order.
    pub beacons: Vec<TruthBeacon>,
}

impl TruthFrame {
    /// Reads one frame of ground truth from the JSON the simulator writes (extra fields
    /// ignored).
    pub fn from_json(v: &serde_json::Value) -> Result<TruthFrame, serde_json::Error> {
        TruthFrame::deserialize(v)
    }

    /// The evaluation's view of the simulator's truth of one frame.
    pub fn from_sim(t: &FrameTruth) -> TruthFrame {
        TruthFrame {
            t_ns: t.t_ns,
            vehicle: TruthVehicle {
                x: t.vehicle.x,
                y: t.vehicle.y,
                yaw: t.vehicle.yaw,
            },
            beacons: t
                .beacons
                .iter()
                .map(|b| TruthBeacon {
                    id: b.id.clone(),
                    pixel: b.pixel,
                    distance_m: b.distance_m,
                    in_view: b.in_view,
                    bit: b.bit,
                    listed: b.listed,
                    unconfigured: b.unconfigured,
                })
                .collect(),
        }
    }

    /// The in-view beacon whose projected centre is nearest to `pixel`, if it lies within
    /// `radius_px`: its index and the distance in pixels. This is the one association rule
    /// of the evaluation (tracks, observations, the viewer).
    pub fn nearest_beacon(&self, pixel: [f64; 2], radius_px: f64) -> Option<(usize, f64)> {
        self.beacons
            .iter()
            .enumerate()
            .filter_map(|(k, b)| {
                let p = b.visible_pixel()?;
                Some((k, (p[0] - pixel[0]).hypot(p[1] - pixel[1])))
            })
            .filter(|(_, d)| *d <= radius_px)
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Whether any beacon is in view (the map covers the road here).
    pub fn any_in_view(&self) -> bool {
        self.beacons.iter().any(|b| b.in_view)
    }

    /// The true vehicle pose, for pose accuracy.
    pub fn pose(&self) -> TruthPose {
        TruthPose {
            t_ns: self.t_ns,
            x: self.vehicle.x,
            y: self.vehicle.y,
            heading: self.vehicle.yaw,
        }
    }
}

/// The beacon a track follows: the one its centroids fall on (within `radius_px`, see
/// [`TruthFrame::nearest_beacon`]) most often, if that is at least half of its points;
/// `None` for tracks on glints and other distractors. `truth_at` gives the truth of a
/// frame time.
pub fn track_owner<'t>(
    path: &[(u64, f64, f64)],
    truth_at: impl Fn(u64) -> Option<&'t TruthFrame>,
    radius_px: f64,
) -> Option<&'t str> {
    let mut votes: BTreeMap<&'t str, usize> = BTreeMap::new();
    for &(t, x, y) in path {
        let Some(f) = truth_at(t) else { continue };
        if let Some((k, _)) = f.nearest_beacon([x, y], radius_px) {
            *votes.entry(f.beacons[k].id.as_str()).or_default() += 1;
        }
    }
    let (id, n) = votes.into_iter().max_by_key(|&(_, n)| n)?;
    (n * 2 >= path.len()).then_some(id)
}

/// Frames of ground truth by time.
pub fn by_time(truth: &[TruthFrame]) -> BTreeMap<u64, &TruthFrame> {
    truth.iter().map(|f| (f.t_ns, f)).collect()
}

/// The ground truth of a capture, in time order (empty if it has no ground-truth channel).
pub fn read_capture_truth(capture: &McapCapture) -> Result<Vec<TruthFrame>> {
    if !capture
        .channels()
        .iter()
        .any(|c| c.topic == GROUND_TRUTH_TOPIC)
    {
        return Ok(Vec::new());
    }
    let mut out = Vec::new();
    for (index, (t_ns, text)) in capture
        .json_messages(GROUND_TRUTH_TOPIC)?
        .into_iter()
        .enumerate()
    {
        let f: TruthFrame = serde_json::from_str(&text).map_err(|source| Error::Truth {
            index,
            t_ns,
            source,
        })?;
        out.push(f);
    }
    out.sort_by_key(|f| f.t_ns);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(t_ns: u64, beacons: Vec<TruthBeacon>) -> TruthFrame {
        TruthFrame {
            t_ns,
            vehicle: TruthVehicle::default(),
            beacons,
        }
    }

    #[test]
    fn nearest_beacon_takes_the_closest_in_view_one_within_the_radius() {
        let mut hidden = TruthBeacon::at("010100100110", [101.0, 50.0], 80.0);
        hidden.in_view = false;
        let f = frame(
            0,
            vec![
                TruthBeacon::at("000100110010", [100.0, 50.0], 60.0),
                hidden,
                TruthBeacon::at("000101010100", [104.0, 50.0], 90.0),
            ],
        );
        // The hidden beacon is nearer but cannot be seen.
        assert_eq!(f.nearest_beacon([101.0, 50.0], 6.0), Some((0, 1.0)));
        assert_eq!(f.nearest_beacon([103.5, 50.0], 6.0), Some((2, 0.5)));
        assert_eq!(f.nearest_beacon([120.0, 50.0], 6.0), None);
        assert!(f.any_in_view());
        assert!(!frame(0, vec![]).any_in_view());
    }

    #[test]
    fn a_track_belongs_to_the_beacon_under_at_least_half_its_points() {
        let b1 = TruthBeacon::at("000100110010", [100.0, 100.0], 60.0);
        let b2 = TruthBeacon::at("010100100110", [300.0, 100.0], 80.0);
        let truth: Vec<TruthFrame> = (0..10)
            .map(|i| frame(i, vec![b1.clone(), b2.clone()]))
            .collect();
        let idx = by_time(&truth);
        let at = |t: u64| idx.get(&t).copied();
        let on =
            |x: f64, n: u64| -> Vec<(u64, f64, f64)> { (0..n).map(|t| (t, x, 100.5)).collect() };
        assert_eq!(track_owner(&on(100.0, 10), at, 6.0), Some("000100110010"));
        assert_eq!(track_owner(&on(700.0, 10), at, 6.0), None);
        // Five of ten points on B2, five on nothing: still B2's.
        let mut half = on(300.0, 5);
        half.extend((5..10).map(|t| (t, 700.0, 100.0)));
        assert_eq!(track_owner(&half, at, 6.0), Some("010100100110"));
        // Four of ten: a distractor.
        half[4].1 = 700.0;
        assert_eq!(track_owner(&half, at, 6.0), None);
        // Frames without truth give no vote.
        assert_eq!(track_owner(&[(99, 100.0, 100.0)], at, 6.0), None);
    }

    #[test]
    fn json_truth_fills_defaults_and_matches_the_simulator() {
        let v = serde_json::json!({
            "t_ns": 10, "vehicle": {"x": 1.0, "y": 2.0, "z": 0.0},
            "beacons": [{"id": "000100110010", "pixel": [5.0, 6.0], "distance_m": 30.0, "peak_dn": 4.0}]
        });
        let f = TruthFrame::from_json(&v).unwrap();
        assert_eq!(
            f.vehicle,
            TruthVehicle {
                x: 1.0,
                y: 2.0,
                yaw: 0.0
            }
        );
        assert!(f.beacons[0].in_view && f.beacons[0].bit.is_none());
        assert_eq!(f.pose().x, 1.0);

        let sim = beacon_sim::Simulator::new(
            beacon_sim::Scenario::standstill(50.0, 0.05, beacon_sim::Lighting::Night),
            1,
        )
        .unwrap();
        let mut buf = vec![0u8; sim.width() as usize * sim.height() as usize];
        let t = sim.render(2, &mut buf);
        let via_json = TruthFrame::from_json(&serde_json::to_value(&t).unwrap()).unwrap();
        assert_eq!(TruthFrame::from_sim(&t), via_json);
        assert!(via_json.beacons[0].in_view && via_json.beacons[0].bit.is_some());
    }
}
