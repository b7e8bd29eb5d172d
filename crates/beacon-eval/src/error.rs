//! The one error type of the evaluation library.

use std::path::PathBuf;

/// What can go wrong while simulating, decoding, localizing, scoring or writing results.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The simulator refused a scenario.
    #[error("invalid scenario: {0}")]
    Scenario(#[from] beacon_sim::SimError),

    /// The decoder refused its configuration or identifier list.
    #[error(transparent)]
    Decoder(#[from] host_decoder::Error),

    /// The localizer refused a map, a camera or its configuration.
    #[error(transparent)]
    Localize(#[from] beacon_localize::LocalizeError),

    /// Reading or writing a capture failed.
    #[error(transparent)]
    Capture(#[from] beacon_capture::Error),

    /// A file could not be created or written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },

    /// A plot could not be drawn.
    #[error("cannot draw {}: {reason}", path.display())]
    Plot {
        /// The SVG file.
        path: PathBuf,
        /// What the plotting library said.
        reason: String,
    },

    /// A ground-truth message of a capture is not the simulator's frame truth.
    #[error("ground truth message {index} at {t_ns} ns is not a frame truth: {source}")]
    Truth {
        /// Index of the message on the ground-truth channel.
        index: usize,
        /// Its log time.
        t_ns: u64,
        /// The JSON error.
        source: serde_json::Error,
    },

    /// An identifier of a scenario or a list is not a valid identifier.
    #[error("{what}: identifier '{id}' is invalid: {source}")]
    Id {
        /// Where it stands (e.g. `scenario beacon 3`).
        what: String,
        /// The text.
        id: String,
        /// Why.
        source: beacon_core::IdError,
    },

    /// An experiment parameter is out of its range.
    #[error("{name} {value} is outside {range}")]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The accepted range, in words.
        range: &'static str,
    },

    /// A simulated sensor message could not be encoded or decoded.
    #[error("simulated sensor message: {0}")]
    SensorMessage(String),

    /// A bench or a peer comparison could not run.
    #[error("{0}")]
    Bench(String),
}

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// The result type of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;
