//! The error type of the host decoder.

use std::path::PathBuf;

/// Everything that can go wrong in the host decoder.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing a capture failed.
    #[error(transparent)]
    Capture(#[from] beacon_capture::Error),

    /// Invalid decoder configuration.
    #[error("invalid decoder configuration: {reason}")]
    Config {
        /// What is wrong.
        reason: String,
    },

    /// Bulk state given back to a packed checkpoint that is not what it wrote.
    #[error("checkpoint bulk state, byte {at}: {reason}")]
    Checkpoint {
        /// Offset in the bulk state.
        at: usize,
        /// What is wrong.
        reason: String,
    },

    /// A reference patch that cannot be used.
    #[error("reference patch {path}: {reason}")]
    Reference {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}
