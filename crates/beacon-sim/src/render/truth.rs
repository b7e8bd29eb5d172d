//! The ground truth written beside every frame: poses, beacons, clutter.

use serde::{Deserialize, Serialize};

/// A pose in the world frame (`x` forward along the road at the start, `y` left, `z` up).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position x (m).
    pub x: f64,
    /// Position y (m).
    pub y: f64,
    /// Position z (m).
    pub z: f64,
    /// Yaw about z (rad, counter-clockwise from x).
    pub yaw: f64,
    /// Pitch about y (rad, positive nose down).
    pub pitch: f64,
    /// Roll about x (rad).
    pub roll: f64,
    /// Speed (m/s).
    pub speed: f64,
}

/// Ground truth of one beacon in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeaconTruth {
    /// Index of the beacon in the scenario.
    pub index: usize,
    /// Its identifier as a `0`/`1` string.
    pub id: String,
    /// Centre of the LED square (world, m).
    pub position: [f64; 3],
    /// Distance from the camera centre (m).
    pub distance_m: f64,
    /// Projected centre in pixels (pixel centres at integer coordinates); `None` if behind
    /// the camera or outside the image.
    pub pixel: Option<[f64; 2]>,
    /// Whether the beacon can be seen: centre in the image and its front towards the camera.
    pub in_view: bool,
    /// The bit shown for the larger part of the exposure (`None` if the beacon is dark:
    /// brightness 0).
    pub bit: Option<u8>,
    /// Noise-free DN at the brightest pixel of the beacon's image (including the background
    /// and any overlapping source); 0 if not rendered.
    pub peak_dn: f64,
    /// Whether its identifier is in the deployment list (`listed` in the scenario; never for
    /// an unconfigured beacon).
    #[serde(default = "yes")]
    pub listed: bool,
    /// Whether it shows the unconfigured pattern (no identifier) instead of `id`.
    #[serde(default)]
    pub unconfigured: bool,
    /// Whether an occluder or a hidden window blocks its centre's line of sight (then it is
    /// not `in_view` either).
    #[serde(default)]
    pub occluded: bool,
}

fn yes() -> bool {
    true
}

/// Ground truth of one frame (written as JSON on `/irbeacon/ground_truth`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct FrameTruth {
    /// Frame index.
    pub frame: usize,
    /// Frame time (start of the exposure) in ns.
    pub t_ns: u64,
    /// Vehicle reference point (on the ground) and attitude, with its speed.
    pub vehicle: Pose,
    /// Camera centre and attitude of the camera body (x forward, y left, z up), vibration
    /// included.
    pub camera: Pose,
    /// Every beacon of the scenario, in scenario order.
    pub beacons: Vec<BeaconTruth>,
    /// The day clutter rendered in this frame (car glints while they flash, headlights by
    /// day, signs, tree crowns), apart from the beacons; empty (and absent from the JSON)
    /// without clutter.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clutter: Vec<ClutterTruth>,
}

/// What a piece of clutter is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClutterKind {
    /// A sun glint flashing on a car.
    CarGlint,
    /// An oncoming vehicle's headlights by day (the pair).
    DayHeadlights,
    /// A reflective sign or plate.
    Sign,
    /// A tree crown (its leaves sway, flutter and sparkle).
    Tree,
}

/// Ground truth of one piece of clutter in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClutterTruth {
    /// What it is.
    pub kind: ClutterKind,
    /// Image position of its centre (pixel centres at integers).
    pub pixel: [f64; 2],
    /// Radius of its image (px; 0 for a point).
    pub radius_px: f64,
}
