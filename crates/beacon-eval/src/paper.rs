//! The paper's reference deployment and the figures of Kampmann et al. that the issues quote,
//! printed beside our measurements.

use beacon_core::Id;
use beacon_sim::Lighting;

/// The reference deployment's identifiers (B1, B2, B3), from `beacon_core::PAPER_IDS`.
pub fn ids() -> Vec<Id> {
    beacon_core::PAPER_IDS
        .iter()
        .filter_map(|s| Id::parse(s).ok())
        .collect()
}

/// What the paper's Table I reports at a standstill distance (metres), in words.
pub fn standstill_note(distance_m: f64) -> &'static str {
    match distance_m {
        d if d <= 100.0 + 1e-9 => "0 error bits",
        d if (d - 120.0).abs() < 1e-9 => "first errors, missed detections",
        _ => "-",
    }
}

/// B1's first recognition distance in the paper's drive (Table II), metres.
pub fn drive_b1_first_m(lighting: Lighting) -> f64 {
    match lighting {
        Lighting::Day => 99.0,
        Lighting::Night => 115.0,
    }
}

/// The name of a lighting as the tables and JSON write it.
pub fn lighting_name(l: Lighting) -> &'static str {
    match l {
        Lighting::Day => "day",
        Lighting::Night => "night",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_figures() {
        let ids = ids();
        assert_eq!(ids.len(), 3);
        assert_eq!(ids[0].to_string(), "000100110010");
        assert_eq!(standstill_note(40.0), "0 error bits");
        assert_eq!(standstill_note(100.0), "0 error bits");
        assert_eq!(standstill_note(120.0), "first errors, missed detections");
        assert_eq!(standstill_note(140.0), "-");
        assert_eq!(drive_b1_first_m(Lighting::Night), 115.0);
        assert_eq!(lighting_name(Lighting::Day), "day");
    }
}
