//! The events stream's lines (contracts §4) as serde types: what [`DecodeEvent`]s look like in
//! JSON, written by `decode --events`, the live view and the bindings, and read back by tests
//! and other tools.

use serde::{Deserialize, Serialize};

use crate::pipeline::DecodeEvent;

/// One line of the events stream (contracts §4).
///
/// ```
/// use beacon_core::Id;
/// use host_decoder::{events::EventLine, DecodeEvent};
/// let e = DecodeEvent::TrackEnd { t_ns: 3, track: 7, beacon: None };
/// let line = serde_json::to_string(&EventLine::from(&e))?;
/// assert_eq!(line, r#"{"type":"track_end","t_ns":3,"track":7,"beacon":null}"#);
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EventLine {
    /// A track recognised a full identifier.
    Recognition {
        /// Time of the frame whose detection completed the recognition.
        t_ns: u64,
        /// Track number.
        track: u64,
        /// The identifier, 12 characters `0`/`1`, first bit sent first.
        beacon: String,
        /// Its confidence.
        confidence: f64,
        /// Position of the track, pixels, to 0.01.
        x: f64,
        /// Position of the track, pixels, to 0.01.
        y: f64,
    },
    /// A track that had announced a recognition ended.
    TrackEnd {
        /// Time of the frame at which the decoder ended it.
        t_ns: u64,
        /// Track number.
        track: u64,
        /// What it is identified as at its end, if anything.
        beacon: Option<String>,
    },
}

impl From<&DecodeEvent> for EventLine {
    fn from(e: &DecodeEvent) -> EventLine {
        // Positions to a hundredth of a pixel: the centroid is not more precise, and the
        // lines stay short.
        let round2 = |v: f64| (v * 100.0).round() / 100.0;
        match *e {
            DecodeEvent::Recognition {
                t_ns,
                track,
                beacon,
                confidence,
                x,
                y,
            } => EventLine::Recognition {
                t_ns,
                track,
                beacon: beacon.to_string(),
                confidence,
                x: round2(x),
                y: round2(y),
            },
            DecodeEvent::TrackEnd {
                t_ns,
                track,
                beacon,
            } => EventLine::TrackEnd {
                t_ns,
                track,
                beacon: beacon.map(|b| b.to_string()),
            },
        }
    }
}

impl Serialize for DecodeEvent {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        EventLine::from(self).serialize(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beacon_core::Id;

    #[test]
    fn events_are_the_json_lines_of_the_contract() {
        let b = Id::parse("000100110010").unwrap();
        let r = serde_json::to_string(&DecodeEvent::Recognition {
            t_ns: 840_000_000,
            track: 7,
            beacon: b,
            confidence: 0.999,
            x: 812.4049,
            y: 604.1,
        })
        .unwrap();
        assert!(!r.contains('\n'));
        let line: serde_json::Value = serde_json::from_str(&r).unwrap();
        assert_eq!(line["type"], "recognition");
        assert_eq!(line["t_ns"], 840_000_000u64);
        assert_eq!(line["track"], 7);
        assert_eq!(line["beacon"], "000100110010");
        assert_eq!(line["confidence"], 0.999);
        assert_eq!(
            (line["x"].as_f64(), line["y"].as_f64()),
            (Some(812.4), Some(604.1))
        );
        let back: EventLine = serde_json::from_str(&r).unwrap();
        assert!(matches!(back, EventLine::Recognition { track: 7, .. }));
        let e = serde_json::to_value(DecodeEvent::TrackEnd {
            t_ns: 3,
            track: 7,
            beacon: None,
        })
        .unwrap();
        assert_eq!(e["type"], "track_end");
        assert!(e["beacon"].is_null());
    }
}
