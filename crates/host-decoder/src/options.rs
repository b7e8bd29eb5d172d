//! The decoder's user options (those of `irbeacon decode`) made into a checked
//! [`DecoderConfig`]: an option that the chosen mode ignores is refused, and every range is
//! checked once, by the configuration's own `validate`; plus the identifier-list parser.

use beacon_core::Id;

use crate::clock::ClockParams;
use crate::pipeline::{DecoderConfig, Mode, Switches};
use crate::reference::Reference;
use crate::Error;

/// The decoder options a user sets, in the units of the command line. `None` is "not
/// given": the mode's default, and never an error for an option the mode ignores.
#[derive(Debug, Clone, Default)]
pub struct DecoderOptions {
    /// The pipeline the switches start from.
    pub mode: Mode,
    /// Switches turned on ([`Switches::NAMES`]), applied before `disable`.
    pub enable: Vec<String>,
    /// Switches turned off.
    pub disable: Vec<String>,
    /// Binarisation threshold of the paper's detector (default 5).
    pub threshold: Option<u8>,
    /// Largest Hu-moment shape distance of the paper's detector (default 0.2).
    pub max_shape_distance: Option<f64>,
    /// Reference patch of the Hu shape test (default: rendered).
    pub reference: Option<Reference>,
    /// Largest centroid distance of the paper's tracker, pixels (default 20).
    pub max_distance: Option<f64>,
    /// Nominal bit period, milliseconds (default 70).
    pub bit_period_ms: Option<f64>,
    /// Clock range of clock recovery, percent (default [`crate::clock::DEFAULT_RANGE`]).
    pub clock_range_percent: Option<f64>,
    /// Largest tolerated bit error rate of a likelihood identification (default 0.1).
    pub tolerance: Option<f64>,
    /// Smallest confidence of a likelihood identification.
    pub min_confidence: Option<f64>,
    /// Smallest posterior of a likelihood identification among beacons (open-set margin).
    pub min_among_beacons: Option<f64>,
}

/// An option that one switch's state makes the decoder ignore.
struct Ignored {
    option: &'static str,
    given: bool,
    switch: &'static str,
    /// The state of `switch` under which the option is ignored.
    ignored_when_on: bool,
    why: &'static str,
}

impl DecoderOptions {
    /// The switches of the mode with `enable` and `disable` applied.
    pub fn switches(&self) -> Result<Switches, Error> {
        let mut switches = match self.mode {
            Mode::Paper => Switches::default(),
            Mode::Robust => Switches::ALL,
        };
        for s in &self.enable {
            switches.set(s, true)?;
        }
        for s in &self.disable {
            switches.set(s, false)?;
        }
        Ok(switches)
    }

    /// The decoder configuration: an error for an option the switches make the decoder
    /// ignore ([`Error::IgnoredOption`]) and for a value out of range ([`Error::BadOption`]).
    pub fn config(&self) -> Result<DecoderConfig, Error> {
        let switches = self.switches()?;
        let mut cfg = DecoderConfig::with_switches(switches);
        self.check_used(&cfg)?;
        if let Some(t) = self.threshold {
            cfg.threshold = t;
        }
        if let Some(d) = self.max_shape_distance {
            cfg.max_shape_distance = d;
        }
        if let Some(r) = &self.reference {
            cfg.reference = Some(r.clone());
        }
        if let Some(d) = self.max_distance {
            cfg.track.max_distance = d;
        }
        if let Some(ms) = self.bit_period_ms {
            // `as` saturates: a negative or NaN period is 0 ns, which the check refuses.
            cfg.schmitt.bit_period_ns = (ms * 1e6).round() as u64;
        }
        let range = self
            .clock_range_percent
            .map_or(crate::clock::DEFAULT_RANGE, |p| p / 100.0);
        // `with_range` clamps, so the range given is checked before it.
        ClockParams::check_range(range)
            .map_err(|e| bad("--clock-range", self.clock_range_percent, e))?;
        cfg.clock = ClockParams::with_range(cfg.schmitt.bit_period_ns, range);
        if let Some(t) = self.tolerance {
            cfg.id.tolerance = t;
        }
        if let Some(p) = self.min_confidence {
            cfg.id.min_confidence = p;
        }
        if let Some(p) = self.min_among_beacons {
            cfg.id.min_among_beacons = p;
        }
        cfg.validate().map_err(|e| self.named(e))?;
        Ok(cfg)
    }

    /// The error of a configuration check, with the user option that set the field.
    fn named(&self, e: Error) -> Error {
        let Error::OutOfRange { field, .. } = &e else {
            return e;
        };
        let (option, value) = match *field {
            "max_shape_distance" => ("--max-shape-distance", self.max_shape_distance),
            "track.max_distance" => ("--max-distance", self.max_distance),
            "schmitt.bit_period_ns" => ("--bit-period-ms", self.bit_period_ms),
            "id.tolerance" => ("--tolerance", self.tolerance),
            "id.min_confidence" => ("--min-confidence", self.min_confidence),
            "id.min_among_beacons" => ("--min-among-beacons", self.min_among_beacons),
            _ => return e,
        };
        bad(option, value, e)
    }

    /// Refuses an option given that `cfg`'s switches make the decoder ignore.
    fn check_used(&self, cfg: &DecoderConfig) -> Result<(), Error> {
        const OWN_THRESHOLD: &str = "which sets its own detection threshold from each frame's \
                                     background and runs no Hu shape test";
        const NO_LIKELIHOOD: &str = "which identifies by the exact match of 12 bits";
        let ignored = [
            Ignored {
                option: "--threshold",
                given: self.threshold.is_some(),
                switch: "adaptive-threshold",
                ignored_when_on: true,
                why: OWN_THRESHOLD,
            },
            Ignored {
                option: "--max-shape-distance",
                given: self.max_shape_distance.is_some(),
                switch: "adaptive-threshold",
                ignored_when_on: true,
                why: OWN_THRESHOLD,
            },
            Ignored {
                option: "--reference",
                given: self.reference.is_some(),
                switch: "adaptive-threshold",
                ignored_when_on: true,
                why: OWN_THRESHOLD,
            },
            Ignored {
                option: "--max-distance",
                given: self.max_distance.is_some(),
                switch: "predictive-tracker",
                ignored_when_on: true,
                why: "which gates around each track's predicted position instead",
            },
            Ignored {
                option: "--clock-range",
                given: self.clock_range_percent.is_some(),
                switch: "clock-recovery",
                ignored_when_on: false,
                why: "which counts bits from the nominal period",
            },
            Ignored {
                option: "--tolerance",
                given: self.tolerance.is_some(),
                switch: "likelihood-id",
                ignored_when_on: false,
                why: NO_LIKELIHOOD,
            },
            Ignored {
                option: "--min-confidence",
                given: self.min_confidence.is_some(),
                switch: "likelihood-id",
                ignored_when_on: false,
                why: NO_LIKELIHOOD,
            },
            Ignored {
                option: "--min-among-beacons",
                given: self.min_among_beacons.is_some(),
                switch: "likelihood-id",
                ignored_when_on: false,
                why: NO_LIKELIHOOD,
            },
        ];
        let sw = cfg.switches;
        for i in ignored {
            let on = match i.switch {
                "adaptive-threshold" => sw.adaptive_threshold,
                "predictive-tracker" => sw.predictive_tracker,
                "clock-recovery" => sw.clock_recovery,
                _ => sw.likelihood_id,
            };
            if i.given && on == i.ignored_when_on {
                return Err(Error::IgnoredOption {
                    option: i.option,
                    mode: cfg.mode_name(),
                    switch: i.switch,
                    switch_on: on,
                    why: i.why,
                });
            }
        }
        Ok(())
    }
}

/// An [`Error::BadOption`] of `option` given as `value`.
fn bad(option: &'static str, value: Option<f64>, reason: Error) -> Error {
    Error::BadOption {
        option,
        value: value.map_or_else(|| "(default)".into(), |v| v.to_string()),
        reason: Box::new(reason),
    }
}

/// Parses a comma-separated list of 12-bit identifiers (`--ids`; empty entries skipped),
/// refusing an entry that is not an identifier, two entries that are rotations of each other
/// (the same beacon) and an empty list. Errors name the entry's position.
pub fn parse_id_list(list: &str) -> Result<Vec<Id>, Error> {
    let mut ids: Vec<Id> = Vec::new();
    for (i, s) in list
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .enumerate()
    {
        let id = Id::parse_len(s, beacon_core::DEFAULT_BITS).map_err(|source| Error::BadId {
            position: i + 1,
            text: s.to_string(),
            source,
        })?;
        if let Some(prev) = ids.iter().find(|p| p.same_beacon(&id)) {
            return Err(Error::RotatedIds {
                first: prev.to_string(),
                second: s.to_string(),
            });
        }
        ids.push(id);
    }
    if ids.is_empty() {
        return Err(Error::EmptyIdList);
    }
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robust() -> DecoderOptions {
        DecoderOptions::default()
    }

    fn paper() -> DecoderOptions {
        DecoderOptions {
            mode: Mode::Paper,
            ..DecoderOptions::default()
        }
    }

    #[test]
    fn no_options_give_the_modes_configurations() {
        assert_eq!(robust().config().unwrap(), DecoderConfig::robust());
        assert_eq!(paper().config().unwrap(), DecoderConfig::paper());
    }

    #[test]
    fn an_option_the_mode_ignores_is_an_error_naming_mode_and_option() {
        let cases: [(DecoderOptions, &str, &str); 8] = [
            (
                DecoderOptions {
                    threshold: Some(40),
                    ..robust()
                },
                "--threshold",
                "robust",
            ),
            (
                DecoderOptions {
                    max_shape_distance: Some(0.3),
                    ..robust()
                },
                "--max-shape-distance",
                "robust",
            ),
            (
                DecoderOptions {
                    reference: Some(Reference::render(&Default::default())),
                    ..robust()
                },
                "--reference",
                "robust",
            ),
            (
                DecoderOptions {
                    max_distance: Some(9.0),
                    ..robust()
                },
                "--max-distance",
                "robust",
            ),
            (
                DecoderOptions {
                    clock_range_percent: Some(3.0),
                    ..paper()
                },
                "--clock-range",
                "paper",
            ),
            (
                DecoderOptions {
                    tolerance: Some(0.2),
                    ..paper()
                },
                "--tolerance",
                "paper",
            ),
            (
                DecoderOptions {
                    min_confidence: Some(0.9),
                    ..paper()
                },
                "--min-confidence",
                "paper",
            ),
            (
                DecoderOptions {
                    min_among_beacons: Some(0.9),
                    ..paper()
                },
                "--min-among-beacons",
                "paper",
            ),
        ];
        for (opts, option, mode) in cases {
            let e = opts.config().unwrap_err();
            assert!(
                matches!(&e, Error::IgnoredOption { option: o, mode: m, .. } if *o == option && *m == mode),
                "{option}: {e:?}"
            );
            let text = e.to_string();
            assert!(
                text.starts_with(&format!("{option} has no effect in {mode} mode")),
                "{text}"
            );
        }
    }

    #[test]
    fn an_option_is_used_once_its_switch_allows_it() {
        let mut o = DecoderOptions {
            threshold: Some(40),
            ..robust()
        };
        o.disable.push("adaptive-threshold".into());
        assert_eq!(o.config().unwrap().threshold, 40);
        let mut o = DecoderOptions {
            tolerance: Some(0.2),
            ..paper()
        };
        o.enable.push("likelihood-id".into());
        assert_eq!(o.config().unwrap().id.tolerance, 0.2);
        let o = DecoderOptions {
            threshold: Some(40),
            max_distance: Some(9.0),
            ..paper()
        };
        let cfg = o.config().unwrap();
        assert_eq!((cfg.threshold, cfg.track.max_distance), (40, 9.0));
        // The mode of a mixed set of switches is named as such.
        let mut o = DecoderOptions {
            threshold: Some(40),
            ..paper()
        };
        o.enable.push("adaptive-threshold".into());
        let e = o.config().unwrap_err().to_string();
        assert!(e.contains("custom mode (adaptive-threshold on)"), "{e}");
    }

    #[test]
    fn values_out_of_range_are_refused_naming_the_option() {
        let cases: [(DecoderOptions, &str); 9] = [
            (
                DecoderOptions {
                    clock_range_percent: Some(60.0),
                    ..robust()
                },
                "--clock-range 60: ",
            ),
            (
                DecoderOptions {
                    clock_range_percent: Some(-1.0),
                    ..robust()
                },
                "--clock-range -1: ",
            ),
            (
                DecoderOptions {
                    tolerance: Some(0.6),
                    ..robust()
                },
                "--tolerance 0.6: ",
            ),
            (
                DecoderOptions {
                    min_confidence: Some(1.0),
                    ..robust()
                },
                "--min-confidence 1: ",
            ),
            (
                DecoderOptions {
                    min_among_beacons: Some(0.0),
                    ..robust()
                },
                "--min-among-beacons 0: ",
            ),
            (
                DecoderOptions {
                    bit_period_ms: Some(0.0),
                    ..robust()
                },
                "--bit-period-ms 0: ",
            ),
            (
                DecoderOptions {
                    bit_period_ms: Some(1e4),
                    ..robust()
                },
                "--bit-period-ms 10000: ",
            ),
            (
                DecoderOptions {
                    max_distance: Some(-1.0),
                    ..paper()
                },
                "--max-distance -1: ",
            ),
            (
                DecoderOptions {
                    max_shape_distance: Some(f64::NAN),
                    ..paper()
                },
                "--max-shape-distance NaN: ",
            ),
        ];
        for (opts, start) in cases {
            let e = opts.config().unwrap_err();
            let text = e.to_string();
            assert!(
                text.starts_with(start) && text.contains("is outside"),
                "{text}"
            );
            let Error::BadOption { reason, .. } = e else {
                panic!("{text}");
            };
            assert!(matches!(*reason, Error::OutOfRange { .. }), "{text}");
        }
        let e = DecoderOptions {
            enable: vec!["warp".into()],
            ..robust()
        }
        .config()
        .unwrap_err();
        assert!(e.to_string().contains("unknown switch 'warp'"), "{e}");
    }

    #[test]
    fn decoder_new_refuses_what_validate_refuses() {
        let mut cfg = DecoderConfig::robust();
        cfg.id.tolerance = 0.7;
        let e = crate::Decoder::new(cfg, &[]).unwrap_err();
        assert!(
            matches!(e, Error::OutOfRange { field: "id.tolerance", value, .. } if value == 0.7),
            "{e:?}"
        );
    }

    #[test]
    fn identifier_lists_are_parsed_with_positions_and_rotations_refused() {
        let ids = parse_id_list(" 000100110010, ,001001100101,").unwrap();
        assert_eq!(ids.len(), 2);
        assert_eq!(ids[1].to_string(), "001001100101");
        let e = parse_id_list("000100110010,0010011001x1").unwrap_err();
        assert!(matches!(e, Error::BadId { position: 2, .. }), "{e:?}");
        assert!(matches!(
            parse_id_list("000100110010,001001100100").unwrap_err(),
            Error::RotatedIds { first, second } if first == "000100110010" && second == "001001100100"
        ));
        assert!(matches!(
            parse_id_list(" , ").unwrap_err(),
            Error::EmptyIdList
        ));
        let e = parse_id_list("010101010101").unwrap_err();
        assert!(matches!(
            e,
            Error::BadId {
                source: beacon_core::IdError::Periodic { .. },
                ..
            }
        ));
    }
}
