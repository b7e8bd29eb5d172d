//! Physically based simulator of what the irbeacon camera sees.
//!
//! A [`Scenario`] (TOML-able: camera, sensor, optics, LEDs, beacons, road, trajectory,
//! vibration, scene) and a seed make a [`Simulator`], which renders frame `i` of the run into
//! an 8-bit mono buffer with its [`FrameTruth`], deterministically in `(seed, i)`:
//!
//! - [`scenario`]: the data, TOML in and out;
//! - [`presets`]: the built-in scenarios ([`Scenario::standstill`], [`Scenario::drive`],
//!   [`Scenario::street`], [`Scenario::street_hard`]);
//! - [`road`]: straight/arc road centrelines and speed profiles;
//! - [`lens`]: pinhole projection with Brown-Conrady distortion;
//! - [`optics`]: radiometry and the pixel-integrated point-spread function;
//! - [`psf`]: the tabulated Airy and defocus point-spread functions;
//! - [`sensor`]: shot/read/dark noise, gain, black level, saturation, quantisation, the
//!   fixed patterns (PRNU, DSNU);
//! - [`emva`]: sensor presets from real sensors' EMVA 1288 figures;
//! - [`scene`]: background texture, sun, glints, street lamps, headlights;
//! - [`clutter`]: day clutter: car glints, headlights by day, signs, swaying foliage;
//! - [`occlusion`]: vehicles as boxes that cut lines of sight;
//! - [`render`]: the [`Simulator`] itself (global or rolling shutter, motion blur, defect
//!   pixels, blooming);
//! - [`sensors`]: odometry, IMU and GNSS samples and the camera calibration for a writer;
//! - [`stress`]: the stress cases of `irbeacon eval stress`;
//! - `validate`: the scenario's checks (one table of allowed ranges per section).
//!
//! ```
//! use beacon_sim::{Lighting, Scenario, Simulator};
//! let mut sc = Scenario::standstill(20.0, 0.02, Lighting::Night);
//! sc.camera.width = 320;
//! sc.camera.height = 240;
//! let sim = Simulator::new(sc, 1).unwrap();
//! let mut img = vec![0u8; 320 * 240];
//! let truth = sim.render(0, &mut img);
//! let [u, v] = truth.beacons[0].pixel.unwrap();
//! assert!(img[v.round() as usize * 320 + u.round() as usize] > 20);
//! ```
#![deny(missing_docs)]

pub mod clutter;
pub mod emva;
pub mod error;
pub mod lens;
pub mod occlusion;
pub mod optics;
pub mod presets;
pub mod psf;
pub mod render;
pub mod rng;
pub mod road;
pub mod scenario;
pub mod scene;
pub mod sensor;
pub mod sensors;
pub mod stress;
mod validate;

pub use error::SimError;
pub use render::{
    BeaconTruth, ClutterKind, ClutterTruth, FrameTruth, Pose, Scratch, SimFrames, Simulator,
};
pub use scenario::{Lighting, Scenario};
pub use sensors::{CameraCalibration, SensorTruth};
pub use stress::StressCase;
