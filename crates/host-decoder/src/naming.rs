//! The naming rule of a track: when its bits (the paper's exact match) or its posterior
//! (likelihood identification) name an identifier, when a naming is recorded as a
//! recognition (at most once a loop), and what the track is identified as now.

use beacon_core::Id;

use crate::identify::{exact_match, Decision};
use crate::shared::SharedVec;

/// The leading identifier of a track and its posterior: a best guess for displays, not an
/// identification (see [`crate::signal::TrackSignal::identification`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leader {
    /// The identifier (as listed, or its least rotation).
    pub id: Id,
    /// Its index in the listed identifiers.
    pub listed: Option<usize>,
    /// Its posterior (1 for the paper's exact match).
    pub confidence: f64,
}

/// What a track is identified as now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Identification {
    /// The identifier named, when the identification criterion is met.
    pub id: Option<Id>,
    /// Its index in the listed identifiers.
    pub listed: Option<usize>,
    /// Confidence of the identification (of the leading identifier when none is named).
    pub confidence: f64,
}

/// One recognition: a full identifier recognised on the track, and what was decided then.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recognition {
    /// Frame time.
    pub t_ns: u64,
    /// The identifier named (as listed, or its least rotation without a list).
    pub id: Id,
    /// Its index in the listed identifiers.
    pub listed: Option<usize>,
    /// Posterior probability of the identification (1 for the paper's exact match).
    pub confidence: f64,
}

/// Something a [`crate::signal::TrackSignal::push`] decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SignalEvent {
    /// An identifier was recognised.
    Recognition(Recognition),
    /// The track was first found to show the unconfigured pattern.
    Unconfigured {
        /// Frame time.
        t_ns: u64,
        /// Posterior probability of the unconfigured pattern.
        confidence: f64,
    },
}

/// Most recent bits the paper's exact match looks at (longer than any identifier).
const EXACT_MATCH_BITS: usize = 64;

/// The paper's exact match on a track's most recent bits: the index of the listed identifier
/// among `ids` that the last `since` bits (the bits since the previous recognition, an
/// identifier's length at most being looked at) end with.
pub(crate) fn exact_naming(bits: &SharedVec<u8>, since: usize, ids: &[Id]) -> Option<usize> {
    let mut last = [0u8; EXACT_MATCH_BITS];
    let k = since.min(EXACT_MATCH_BITS);
    exact_match(bits.copy_last(&mut last[..k]), ids)
}

/// Whether a naming of `id` at `now` is recorded as a recognition after the track's `last`
/// one: at most once a loop of `id` (bit period `period_ns`), or at once for another beacon.
pub(crate) fn recognition_due(
    last: Option<&Recognition>,
    id: &Id,
    now: u64,
    period_ns: u64,
) -> bool {
    let loop_ns = period_ns.saturating_mul(u64::from(id.len()));
    last.is_none_or(|r| now >= r.t_ns + loop_ns - period_ns / 2 || !r.id.same_beacon(id))
}

/// What a likelihood-identification track is identified as: the current posterior's naming
/// (a track whose evidence faded after a recognition is unidentified again).
pub(crate) fn likelihood_identification(decision: Option<Decision>) -> Identification {
    match decision {
        Some(d) => match d.named {
            Some(c) => Identification {
                id: Some(c.id),
                listed: c.listed,
                confidence: c.confidence,
            },
            None => Identification {
                id: None,
                listed: None,
                confidence: d.best.map_or(0.0, |b| b.confidence),
            },
        },
        None => Identification::default(),
    }
}

/// What an exact-match track is identified as: the listed identifier among `ids` recognised
/// most often (ties go to the first in the list).
pub(crate) fn exact_identification(
    recognitions: &SharedVec<Recognition>,
    ids: &[Id],
) -> Identification {
    let mut best: Option<(usize, usize)> = None;
    for i in 0..ids.len() {
        let c = recognitions.iter().filter(|r| r.listed == Some(i)).count();
        if c > 0 && best.is_none_or(|(_, bc)| c > bc) {
            best = Some((i, c));
        }
    }
    match best {
        Some((i, _)) => Identification {
            id: Some(ids[i]),
            listed: Some(i),
            confidence: 1.0,
        },
        None => Identification::default(),
    }
}
