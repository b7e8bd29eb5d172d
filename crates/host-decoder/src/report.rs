//! The decode report of `contracts.md` section 3 (serde), plus extra fields.

use serde::{Deserialize, Serialize};

/// One decode report: a capture's tracks and what they were identified as.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Report {
    /// File name of the capture.
    pub capture: String,
    /// `paper` or `robust` (or `custom` for a non-standard switch set).
    pub mode: String,
    /// Frames decoded (skipped frames not included).
    pub frames: u64,
    /// Detections over all frames.
    pub detections: u64,
    /// Tracks in creation order.
    pub tracks: Vec<TrackReport>,
    /// Known identifiers used for matching (extra field).
    #[serde(default)]
    pub ids: Vec<String>,
    /// Tracks left out of `tracks` because they never named an identifier (contracts §3;
    /// `decode --all-tracks` lists every track).
    #[serde(default)]
    pub tracks_omitted: u64,
    /// Frames skipped: unreadable or malformed frames, and frames whose time is not after the
    /// previous frame's (duplicates, small steps back).
    #[serde(default)]
    pub frames_skipped: u64,
    /// The first [`MAX_LISTED_SKIPS`] skipped frames with the reason.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skipped_frames: Vec<SkippedFrame>,
    /// Times the frame clock jumped back by more than the gap limit: taken as a new clock,
    /// every track ended (extra field).
    #[serde(default)]
    pub time_resets: u64,
    /// Time gaps between frames longer than the gap limit: every track ended (extra field).
    #[serde(default)]
    pub time_gaps: u64,
}

/// At most this many skipped frames are listed in [`Report::skipped_frames`] (all are counted).
pub const MAX_LISTED_SKIPS: usize = 100;

/// One skipped frame of [`Report::skipped_frames`].
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SkippedFrame {
    /// Position of the frame in the capture.
    pub index: u64,
    /// Its time (as read; 0 when unknown).
    pub t_ns: u64,
    /// Why it was skipped.
    pub reason: String,
}

/// One track of the report.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct TrackReport {
    /// Track number, unique within the report.
    pub track: u64,
    /// Time of the first detection.
    pub first_t_ns: u64,
    /// Time of the last detection.
    pub last_t_ns: u64,
    /// Number of detections.
    pub detections: u64,
    /// `[t_ns, x, y]` per matched frame.
    pub path: Vec<(u64, f64, f64)>,
    /// Bits appended by the signal reconstruction, oldest first.
    pub bits: String,
    /// Frame time at which each bit was appended.
    pub bit_t_ns: Vec<u64>,
    /// The known identifier the bits were matched to, or `None`.
    pub beacon: Option<String>,
    /// Frame times at which a full identifier was recognised.
    pub recognitions_t_ns: Vec<u64>,
    /// Confidence of the identification in `[0, 1]` (extra field; 1 for an exact paper match).
    #[serde(default)]
    pub confidence: f64,
    /// Estimated bit period of the beacon's clock in ns (extra field; robust mode).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bit_period_ns: Option<f64>,
    /// Times this track was lost and re-linked (extra field; predictive tracker): the
    /// detections after each gap continue its path, bits and evidence.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub relinks: u32,
}

fn is_zero(v: &u32) -> bool {
    *v == 0
}

impl Report {
    /// Tracks identified as `id`.
    pub fn tracks_of<'a>(&'a self, id: &'a str) -> impl Iterator<Item = &'a TrackReport> + 'a {
        self.tracks
            .iter()
            .filter(move |t| t.beacon.as_deref() == Some(id))
    }
}
