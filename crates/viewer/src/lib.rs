//! Inspection viewer of irbeacon: captures, detections, tracks and decoder state in egui.
//!
//! - [`model`]: plain structs built from the capture and the decoder's output (no drawing).
//! - [`session`]: the decoder running incrementally in a worker thread, the seeker, and the
//!   frame loader.
//! - [`seek`]: checkpoints of the decoder state and the seek engine that restores them.
//! - [`app`]: the egui drawing code (frame view, timeline, track panel, parameters).
//! - [`screenshot`]: rendering the viewer offscreen to a PNG.
#![deny(missing_docs)]

pub mod app;
pub mod model;
pub mod screenshot;
pub mod seek;
pub mod session;

use std::path::PathBuf;

pub use app::{ViewerApp, ViewerOptions};

/// Errors of the viewer library.
#[derive(Debug, thiserror::Error)]
pub enum ViewerError {
    /// The capture could not be opened.
    #[error("cannot open capture {path}")]
    Open {
        /// The capture.
        path: PathBuf,
        /// Why.
        #[source]
        source: beacon_capture::Error,
    },
    /// A frame could not be read.
    #[error("cannot read a frame of {path}")]
    Read {
        /// The capture.
        path: PathBuf,
        /// Why.
        #[source]
        source: beacon_capture::Error,
    },
    /// Decoding a capture failed.
    #[error("decoding failed")]
    Decode {
        /// Why.
        #[source]
        source: host_decoder::Error,
    },
    /// The capture has no frames.
    #[error("capture {path} has no image frames")]
    Empty {
        /// The capture.
        path: PathBuf,
    },
    /// A frame index past the end.
    #[error("frame {index} is not in {path} ({count} frames)")]
    NoFrame {
        /// The capture.
        path: PathBuf,
        /// The asked frame.
        index: usize,
        /// Frames in the capture.
        count: usize,
    },
    /// The decoder refused its configuration.
    #[error("invalid decoder parameters")]
    Config {
        /// Why.
        #[source]
        source: host_decoder::Error,
    },
    /// A file could not be read or written.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A decode report that is not valid JSON of contracts §3.
    #[error("{path} is not a decode report")]
    Report {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// Offscreen rendering failed.
    #[error("rendering failed: {reason}")]
    Render {
        /// Why.
        reason: String,
    },
    /// The PNG could not be written.
    #[error("cannot write {path}")]
    Png {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: image::ImageError,
    },
}

/// The error and its causes on one line (`a: b: c`), as the window shows it.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}
