//! The error type of the simulator.

/// Everything that can go wrong when building or loading a simulation.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// The scenario TOML does not parse or has fields of the wrong type.
    #[error("scenario TOML: {0}")]
    Toml(#[from] toml::de::Error),
    /// A scenario value is out of range.
    #[error("scenario field `{field}` = {value}: {reason}")]
    Invalid {
        /// Dotted path of the field (`camera.fps`, `beacons[2].position`).
        field: String,
        /// The offending value as written.
        value: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A scenario number is outside the values its field allows.
    #[error(
        "scenario field `{field}` = {value}: must be {allowed}{}",
        why_suffix(why)
    )]
    OutOfRange {
        /// Dotted path of the field (`camera.fps`, `beacons[2].position[0]`).
        field: String,
        /// The offending value.
        value: f64,
        /// The values allowed (`a positive number`, `within 0 ..= 1000`).
        allowed: String,
        /// What the value means or why its limits are there (may be empty).
        why: &'static str,
    },
    /// A beacon identifier is not a valid identifier.
    #[error("scenario field `beacons[{index}].id` = \"{id}\": {source}")]
    BadId {
        /// Index of the beacon in the scenario.
        index: usize,
        /// The identifier as written.
        id: String,
        /// Why it is invalid.
        source: beacon_core::IdError,
    },
}

impl SimError {
    pub(crate) fn invalid(
        field: impl Into<String>,
        value: impl ToString,
        reason: &'static str,
    ) -> Self {
        SimError::Invalid {
            field: field.into(),
            value: value.to_string(),
            reason,
        }
    }
}

fn why_suffix(why: &str) -> String {
    if why.is_empty() {
        String::new()
    } else {
        format!(" ({why})")
    }
}
