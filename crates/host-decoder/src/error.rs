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

    /// A decode window that cannot be ([`crate::session::TimeWindow`]).
    #[error("invalid time window: {reason}")]
    Window {
        /// What is wrong.
        reason: String,
    },

    /// A frame that could not be read or decoded, in a strict run.
    #[error("frame {index} (t {t_ns} ns): {reason}")]
    BadFrame {
        /// Its index in the capture.
        index: usize,
        /// Its time.
        t_ns: u64,
        /// Why it could not be decoded.
        reason: String,
    },

    /// An input of which every frame was skipped.
    #[error("none of the {skipped} frames could be decoded (the first: {first})")]
    NothingDecoded {
        /// Frames skipped.
        skipped: u64,
        /// Why the first was.
        first: String,
    },

    /// A caller's hook of a decode session failed.
    #[error(transparent)]
    Hook {
        /// The hook's error.
        source: crate::session::HookError,
    },
}
