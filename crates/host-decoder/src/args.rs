//! The decoder's command-line options (`clap`, feature `cli`), shared by every program that
//! decodes (`irbeacon decode`, `localize`, the viewer), so that they decode alike: the options
//! are read into [`DecoderOptions`], which checks them.

use std::io::Read;
use std::path::{Path, PathBuf};

use beacon_core::Id;

use crate::options::{parse_id_list, DecoderOptions};
use crate::pipeline::{DecoderConfig, Mode};
use crate::reference::Reference;
use crate::Error;

/// Largest identifier file read (`--ids-file`): 1 MiB.
pub const MAX_IDS_FILE_BYTES: u64 = 1 << 20;
/// Largest reference patch read (`--reference`): 16 MiB (a crop is a few KB).
pub const MAX_REFERENCE_BYTES: u64 = 16 << 20;

/// Decoder options shared by the commands that decode.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct DecoderArgs {
    /// Listed identifiers, comma separated. Without a list the likelihood identification
    /// (robust mode) names any admissible identifier it reads; the paper's exact match needs
    /// a list and uses the paper's three.
    #[arg(long, value_name = "ID,ID,...", conflicts_with = "ids_file")]
    pub ids: Option<String>,
    /// File with one identifier per line (# comments allowed).
    #[arg(long, value_name = "FILE")]
    pub ids_file: Option<PathBuf>,
    /// Pipeline: the paper's or the robust one.
    #[arg(long, default_value = "robust", value_parser = ["paper", "robust"])]
    pub mode: String,
    /// Turn one improvement on (repeatable): adaptive-threshold, background-window, soft-bits,
    /// clock-recovery, track-end-guard, likelihood-id, predictive-tracker.
    #[arg(long = "enable", value_name = "SWITCH")]
    pub enable: Vec<String>,
    /// Turn one improvement off (repeatable).
    #[arg(long = "disable", value_name = "SWITCH")]
    pub disable: Vec<String>,
    /// Binarisation threshold of the paper's detector (pixels above it are foreground; default
    /// 5). Only without adaptive-threshold (paper mode).
    #[arg(long)]
    pub threshold: Option<u8>,
    /// Largest Hu-moment shape distance of the paper's detector (default 0.2). Only without
    /// adaptive-threshold (paper mode).
    #[arg(long)]
    pub max_shape_distance: Option<f64>,
    /// Reference crop (8-bit grayscale PNG/PGM) for the Hu shape test. Only without
    /// adaptive-threshold (paper mode).
    #[arg(long, value_name = "PNG")]
    pub reference: Option<PathBuf>,
    /// Largest centroid distance of the paper's tracker, pixels (default 20). Only without
    /// predictive-tracker (paper mode).
    #[arg(long)]
    pub max_distance: Option<f64>,
    /// Nominal bit period in milliseconds (default 70).
    #[arg(long, alias = "bit-period")]
    pub bit_period_ms: Option<f64>,
    /// How far each beacon's bit period may be from the nominal one, in percent (clock
    /// recovery searches this range; default 6). Only with clock-recovery (robust mode).
    #[arg(long, value_name = "PERCENT")]
    pub clock_range: Option<f64>,
    /// Largest tolerated bit error rate of a likelihood identification (default 0.1). Only
    /// with likelihood-id (robust mode).
    #[arg(long)]
    pub tolerance: Option<f64>,
    /// Smallest confidence of a likelihood identification: its posterior against every
    /// alternative, random bits (a track that repeats no word) included (default 0.99). Only
    /// with likelihood-id (robust mode).
    #[arg(long, value_name = "P")]
    pub min_confidence: Option<f64>,
    /// Smallest posterior of a likelihood identification against every other identifier,
    /// listed or not, and pattern (random bits left out): the open-set margin (default
    /// 0.999). Only with likelihood-id (robust mode).
    #[arg(long, value_name = "P")]
    pub min_among_beacons: Option<f64>,
}

impl DecoderArgs {
    /// The listed identifiers: as given, else none for the likelihood identification (open
    /// set) and the paper's three for the exact match.
    pub fn ids_for(&self, cfg: &DecoderConfig) -> Result<Vec<Id>, Error> {
        if self.ids.is_none() && self.ids_file.is_none() && cfg.switches.likelihood_id {
            return Ok(Vec::new());
        }
        self.ids()
    }

    /// The listed identifiers (default: the paper's three).
    pub fn ids(&self) -> Result<Vec<Id>, Error> {
        if let Some(f) = &self.ids_file {
            let bad = |reason: String| Error::IdsFile {
                path: f.clone(),
                reason,
            };
            let text = read_bounded(f, MAX_IDS_FILE_BYTES).map_err(bad)?;
            let list: Vec<&str> = text
                .lines()
                .map(|l| l.split('#').next().unwrap_or("").trim())
                .filter(|l| !l.is_empty())
                .collect();
            return parse_id_list(&list.join(",")).map_err(|e| bad(e.to_string()));
        }
        match &self.ids {
            Some(s) => parse_id_list(s),
            None => parse_id_list(&beacon_core::PAPER_IDS.join(",")),
        }
    }

    /// The decoder configuration (checked by [`DecoderOptions::config`]).
    pub fn config(&self) -> Result<DecoderConfig, Error> {
        let mode: Mode = self
            .mode
            .parse()
            .map_err(|reason: String| Error::Config { reason })?;
        let reference = match &self.reference {
            Some(r) => Some(load_reference(r)?),
            None => None,
        };
        let options = DecoderOptions {
            mode,
            enable: self.enable.clone(),
            disable: self.disable.clone(),
            threshold: self.threshold,
            max_shape_distance: self.max_shape_distance,
            reference,
            max_distance: self.max_distance,
            bit_period_ms: self.bit_period_ms,
            clock_range_percent: self.clock_range,
            tolerance: self.tolerance,
            min_confidence: self.min_confidence,
            min_among_beacons: self.min_among_beacons,
        };
        options.config()
    }
}

/// The reference patch at `path`: only a regular file of a sensible size is read.
fn load_reference(path: &Path) -> Result<Reference, Error> {
    let bad = |reason: String| Error::Reference {
        path: path.to_path_buf(),
        reason,
    };
    let m = std::fs::metadata(path).map_err(|e| bad(format!("cannot read it: {e}")))?;
    if !m.is_file() || m.len() > MAX_REFERENCE_BYTES {
        return Err(bad(format!(
            "a reference patch is a PNG or PGM file of at most {MAX_REFERENCE_BYTES} bytes"
        )));
    }
    Reference::load(path)
}

/// The UTF-8 text of the file at `path`, of at most `max` bytes: a larger file, or a stream
/// that does not end (`/dev/zero`, a FIFO), is an error once `max + 1` bytes have come.
fn read_bounded(path: &Path, max: u64) -> Result<String, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read it: {e}"))?;
    let mut bytes = Vec::new();
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read it: {e}"))?;
    if bytes.len() as u64 > max {
        return Err(format!(
            "larger than {max} bytes, the most an identifier file may have"
        ));
    }
    String::from_utf8(bytes).map_err(|_| "not UTF-8 text".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        decoder: DecoderArgs,
    }

    fn args(a: &[&str]) -> DecoderArgs {
        Cli::try_parse_from(std::iter::once("t").chain(a.iter().copied()))
            .unwrap()
            .decoder
    }

    #[test]
    fn the_options_make_the_configuration_and_the_identifiers() {
        let a = args(&[
            "--mode",
            "paper",
            "--threshold",
            "9",
            "--ids",
            "000100110010",
        ]);
        let cfg = a.config().unwrap();
        assert_eq!((cfg.mode_name(), cfg.threshold), ("paper", 9));
        assert_eq!(a.ids_for(&cfg).unwrap().len(), 1);
        // Robust without a list: the open set.
        let r = args(&[]);
        assert!(r.ids_for(&r.config().unwrap()).unwrap().is_empty());
        assert_eq!(r.ids().unwrap().len(), 3, "the paper's three");
        let e = args(&["--threshold", "40"]).config().unwrap_err();
        assert!(e.to_string().contains("robust"), "{e}");
    }

    #[test]
    fn an_identifier_file_is_read_bounded_and_named_in_its_errors() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("ids.txt");
        std::fs::write(&f, "# ours\n000100110010\n001001100101 # second\n").unwrap();
        let a = args(&["--ids-file", f.to_str().unwrap()]);
        assert_eq!(a.ids().unwrap().len(), 2);
        std::fs::write(&f, "000100110010\n100110010000\n").unwrap();
        let e = a.ids().unwrap_err().to_string();
        assert!(e.contains("ids.txt") && e.contains("rotations"), "{e}");
        std::fs::write(&f, vec![b'0'; (MAX_IDS_FILE_BYTES + 5) as usize]).unwrap();
        let e = a.ids().unwrap_err().to_string();
        assert!(e.contains("identifier file") && e.contains("larger"), "{e}");
    }
}
