//! Host-side decoder of irbeacon: from camera captures to identified beacons.
//!
//! - [`capture`]: reading MCAP captures and frame folders as borrowed [`capture::Frame`]s,
//!   and writing captures with ground truth and overlays.
#![deny(missing_docs)]

pub mod capture;
pub mod error;

pub use error::Error;
