//! Command-line options shared by several commands: the decoder's (`decode`, `localize`,
//! `eval localize`) and the localizer's (`localize`, `eval localize`).

use beacon_localize::LocalizerConfig;

pub use host_decoder::args::DecoderArgs;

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
