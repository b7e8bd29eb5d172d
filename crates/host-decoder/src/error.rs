//! The error type of the host decoder.

use std::path::PathBuf;

/// An error from a caller's hook of a decode session, passed through [`Error::Hook`].
pub type HookError = Box<dyn std::error::Error + Send + Sync>;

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

    /// A configuration value outside the range that the decoder accepts.
    #[error("invalid decoder configuration: {field} {value} is outside {range}")]
    OutOfRange {
        /// The configuration field ([`crate::DecoderConfig`]'s path to it).
        field: &'static str,
        /// The value given.
        value: f64,
        /// The accepted range.
        range: &'static str,
    },

    /// A user option ([`crate::options::DecoderOptions`]) whose value the decoder refuses.
    #[error("{option} {value}: {reason}")]
    BadOption {
        /// The option, as the command line spells it.
        option: &'static str,
        /// The value given, as given.
        value: String,
        /// Why the decoder refuses it.
        reason: Box<Error>,
    },

    /// A user option that the chosen switches make the decoder ignore.
    #[error(
        "{option} has no effect in {mode} mode ({switch} {}), {why}; use {} or drop it",
        if *switch_on { "on" } else { "off" },
        fix_for(*switch_on, switch)
    )]
    IgnoredOption {
        /// The option, as the command line spells it.
        option: &'static str,
        /// The mode: `paper`, `robust` or `custom` ([`crate::DecoderConfig::mode_name`]).
        mode: &'static str,
        /// The switch that makes the decoder ignore it.
        switch: &'static str,
        /// Whether the switch is on (the option is ignored with it on) or off.
        switch_on: bool,
        /// What the decoder does instead.
        why: &'static str,
    },

    /// An entry of an identifier list that is not an identifier.
    #[error("identifier {position} ('{text}') is invalid")]
    BadId {
        /// One-based position in the list.
        position: usize,
        /// The entry as given.
        text: String,
        /// Why it is not an identifier.
        #[source]
        source: beacon_core::IdError,
    },

    /// Two entries of an identifier list that are rotations of each other.
    #[error("identifiers '{first}' and '{second}' are rotations of each other (the same beacon)")]
    RotatedIds {
        /// The entry listed first.
        first: String,
        /// The later entry, a rotation of the first.
        second: String,
    },

    /// An identifier list without identifiers.
    #[error("the identifier list is empty")]
    EmptyIdList,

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

    /// An identifier file (`--ids-file`) that cannot be used.
    #[error("identifier file {path}: {reason}")]
    IdsFile {
        /// The file.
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
        source: HookError,
    },
}

/// What to do about an option that a switch in state `on` makes the decoder ignore.
pub(crate) fn fix_for(on: bool, switch: &str) -> String {
    if on {
        format!("--mode paper or --disable {switch}")
    } else {
        format!("--mode robust or --enable {switch}")
    }
}

/// [`Error::OutOfRange`] unless `ok(value)`.
pub(crate) fn check(
    field: &'static str,
    value: f64,
    range: &'static str,
    ok: impl Fn(f64) -> bool,
) -> Result<(), Error> {
    if ok(value) {
        Ok(())
    } else {
        Err(Error::OutOfRange {
            field,
            value,
            range,
        })
    }
}
