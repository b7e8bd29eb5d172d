//! Absolute localization of a ground vehicle from identified infrared beacons.
//!
//! The decoder says which beacon it sees where in the image; this crate knows where the beacons
//! are ([`BeaconMap`], from GeoJSON or local TOML/CSV), how the camera images the world
//! ([`Camera`], pinhole with radial distortion, mounted on the vehicle), and turns a stream of
//! such observations into vehicle poses with covariances ([`Localizer`]): an extended Kalman
//! filter with a constant velocity and yaw rate model, started and recovered by a robust
//! multi-beacon resection, with chi-square gating against wrong identifications and
//! reflections.
//!
//! ```
//! use beacon_core::Id;
//! use beacon_localize::{BeaconMap, Camera, Localizer, LocalizerConfig, MapOptions, Observation};
//!
//! let map = BeaconMap::from_csv_str(
//!     "id,x,y,z\n000100110010,40,6,3\n010100100110,80,-6,3\n000101010100,120,6,3\n",
//!     &MapOptions::default(),
//! )?;
//! let camera = Camera::from_toml_str(
//!     "[image]\nwidth = 1280\nheight = 1024\n\
//!      [intrinsics]\nfx = 1400.0\nfy = 1400.0\ncx = 640.0\ncy = 512.0\n\
//!      [mount]\ntranslation = [0.0, 0.0, 1.5]\n",
//! )?;
//! let mut localizer = Localizer::new(map, camera, LocalizerConfig::default())?;
//! // The vehicle at the origin heading east sees the three beacons here:
//! let seen = [
//!     ("000100110010", [640.0 - 1400.0 * 6.0 / 40.0, 512.0 - 1400.0 * 1.5 / 40.0]),
//!     ("010100100110", [640.0 + 1400.0 * 6.0 / 80.0, 512.0 - 1400.0 * 1.5 / 80.0]),
//!     ("000101010100", [640.0 - 1400.0 * 6.0 / 120.0, 512.0 - 1400.0 * 1.5 / 120.0]),
//! ];
//! let observations: Vec<Observation> = seen
//!     .iter()
//!     .map(|(id, pixel)| Observation::new(Id::parse(id).unwrap(), *pixel))
//!     .collect();
//! let pose = localizer.update(0, &observations).expect("three beacons give a fix");
//! assert!(pose.x.abs() < 0.01 && pose.y.abs() < 0.01 && pose.heading.abs() < 1e-3);
//! # Ok::<(), beacon_localize::LocalizeError>(())
//! ```
#![deny(missing_docs)]

pub mod camera;
pub mod error;
pub mod geo;
pub mod localizer;
pub mod map;
mod model;
mod resection;
mod start;

pub use camera::{Camera, Distortion, Intrinsics, Mount};
pub use error::{LocalizeError, Location};
pub use geo::{EnuFrame, Geodetic};
pub use localizer::{Localizer, LocalizerConfig, Mode, Observation, Outcome, PoseEstimate};
pub use map::{BeaconMap, MapBeacon, MapOptions};
pub use model::wrap_angle;
