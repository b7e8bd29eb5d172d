//! Command-line options shared by several commands: the decoder's (`decode`, `localize`,
//! `eval localize`) and the localizer's (`localize`, `eval localize`).

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use beacon_core::Id;
use beacon_localize::LocalizerConfig;
use host_decoder::pipeline::{DecoderConfig, Mode};
use host_decoder::reference::Reference;
use host_decoder::{parse_id_list, DecoderOptions};

/// Decoder options shared by the commands that decode.
#[derive(Debug, Clone, clap::Args)]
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
    pub fn ids_for(&self, cfg: &DecoderConfig) -> Result<Vec<Id>> {
        if self.ids.is_none() && self.ids_file.is_none() && cfg.switches.likelihood_id {
            return Ok(Vec::new());
        }
        self.ids()
    }

    /// The listed identifiers (default: the paper's three).
    pub fn ids(&self) -> Result<Vec<Id>> {
        if let Some(f) = &self.ids_file {
            let text = super::read_side_file(f, "identifier file", super::MAX_IDS_FILE_BYTES)?;
            let list: Vec<&str> = text
                .lines()
                .map(|l| l.split('#').next().unwrap_or("").trim())
                .filter(|l| !l.is_empty())
                .collect();
            return parse_id_list(&list.join(","))
                .with_context(|| format!("in identifier file {}", f.display()));
        }
        match &self.ids {
            Some(s) => Ok(parse_id_list(s)?),
            None => Ok(parse_id_list(&beacon_core::PAPER_IDS.join(","))?),
        }
    }

    /// The decoder configuration (the library checks the options: [`DecoderOptions::config`]).
    pub fn config(&self) -> Result<DecoderConfig> {
        let mode: Mode = self.mode.parse().map_err(anyhow::Error::msg)?;
        let reference = match &self.reference {
            Some(r) => {
                // The loader reads what it is given: only a regular file of a sensible size.
                let m = std::fs::metadata(r)
                    .with_context(|| format!("cannot read the reference patch {}", r.display()))?;
                if !m.is_file() || m.len() > super::MAX_REFERENCE_BYTES {
                    bail!(
                        "--reference {}: a reference patch is a PNG or PGM file of at most {} bytes",
                        r.display(),
                        super::MAX_REFERENCE_BYTES
                    );
                }
                Some(Reference::load(r)?)
            }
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
        Ok(options.config()?)
    }
}

/// Localizer options shared by `localize` and `eval localize`.
#[derive(Debug, Clone, clap::Args)]
pub struct FilterArgs {
    /// Standard deviation of a beacon centroid, pixels, where the track's own centroid scatter
    /// is not known yet (young tracks, gaps).
    #[arg(long, default_value_t = LocalizerConfig::default().pixel_sigma)]
    pixel_sigma: f64,
    /// White-noise longitudinal acceleration of the vehicle model, m/s^2.
    #[arg(long, default_value_t = LocalizerConfig::default().accel_sigma)]
    accel_sigma: f64,
    /// Stationary standard deviation of the body pitch and roll, radians.
    #[arg(long, default_value_t = LocalizerConfig::default().attitude_sigma)]
    attitude_sigma: f64,
    /// Chi-square gate on a bearing innovation (2 degrees of freedom).
    #[arg(long, default_value_t = LocalizerConfig::default().gate_chi2)]
    gate: f64,
    /// Fewest agreeing beacons for a resection (start and recovery).
    #[arg(long, default_value_t = LocalizerConfig::default().min_resection_beacons)]
    min_resection_beacons: usize,
    /// Seconds without a used beacon before the estimate is no longer a fix.
    #[arg(long, default_value_t = LocalizerConfig::default().max_coast_s)]
    max_coast_s: f64,
    /// Learn the scale of the pixel and motion noise from the innovations, instead of using
    /// them as stated (each observation's pixel noise is its track's centroid scatter where
    /// that is known; this is for sources whose noise is a guess).
    #[arg(long)]
    adapt_noise: bool,
    /// Rolling shutter of the camera: delay between the exposure starts of consecutive rows,
    /// microseconds (0: global shutter; `eval localize` takes the simulated camera's).
    #[arg(long, value_name = "US")]
    line_time_us: Option<f64>,
}

impl FilterArgs {
    /// Whether `--line-time-us` was given.
    pub fn line_time_given(&self) -> bool {
        self.line_time_us.is_some()
    }

    /// The localizer configuration.
    pub fn config(&self) -> LocalizerConfig {
        LocalizerConfig {
            pixel_sigma: self.pixel_sigma,
            accel_sigma: self.accel_sigma,
            attitude_sigma: self.attitude_sigma,
            gate_chi2: self.gate,
            min_resection_beacons: self.min_resection_beacons,
            max_coast_s: self.max_coast_s,
            adapt_noise: self.adapt_noise,
            line_time_s: self.line_time_us.unwrap_or(0.0) * 1e-6,
            ..LocalizerConfig::default()
        }
    }
}
