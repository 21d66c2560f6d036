//! Stage 1's settings: the derivative filter, the order choice, which flight samples are used,
//! and what the fit refuses.

use serde::Serialize;

/// Which flight samples are used.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// Altitude threshold from the position topic (the top tenth of the altitude range, between its 1st and 99th percentiles, and at least its top 50 m); every
    /// sample when the log has no position.
    Auto,
    /// Samples at or above this altitude, m.
    MinAltitude(f64),
    /// Samples with `start <= t_s <= end` (log time, seconds).
    TimeRange(f64, f64),
    /// Every sample.
    All,
}

impl Selection {
    /// The time range it selects within, when it is one.
    pub fn time_range(&self) -> Option<(f64, f64)> {
        match *self {
            Selection::TimeRange(a, b) => Some((a, b)),
            _ => None,
        }
    }
}

/// Settings of stage 1.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    pub window: usize,
    pub polyorder: usize,
    /// Highest derivative order tried (at most `polyorder`).
    pub max_order: usize,
    pub selection: Selection,
    /// Length of the interleaved blocks of the held-out order choice, s.
    pub block_s: f64,
    /// A higher order is taken only if it lowers the held-out RMS by more than this fraction.
    pub order_gain: f64,
    /// Least rms variation of the field along any axis of fluxgate m, nT: below it the flight
    /// does not excite the fit.
    pub min_excitation_nt: f64,
    /// Blocks of this length, s, whose residual RMS exceeds `outlier_factor` times the median
    /// are left out and the fit repeated; 0 turns this off.
    pub outlier_factor: f64,
    pub outlier_block_s: f64,
    /// Whether the heads' temperatures are fitted when the flight has them.
    pub use_temperature: bool,
    /// What to do about a flight fitted without the heads' temperatures, in a refusal's words,
    /// where only one of the calibration's two logs has them (`None`: the flight's own case,
    /// [`crate::solve::temperature::unused_remedy`] of the flight alone).
    #[serde(skip)]
    pub temperature_remedy: Option<&'static str>,
    /// How long the heads' cores lag their sensors, s (the joint fit then chooses it).
    pub core_lag_s: f64,
    /// A residual after the fit above this many times the components' own sample-to-sample
    /// noise is refused (at altitude the two are equal; a ground log given as the flight is 55
    /// times, a flight with part of its climb left in 4 times).
    pub max_residual_over_noise: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            window: 7,
            polyorder: 3,
            max_order: 2,
            selection: Selection::Auto,
            block_s: 20.0,
            order_gain: 0.01,
            min_excitation_nt: 100.0,
            outlier_factor: 4.0,
            outlier_block_s: 10.0,
            max_residual_over_noise: 10.0,
            use_temperature: true,
            temperature_remedy: None,
            core_lag_s: crate::solve::temperature::TYPICAL_LAG_S,
        }
    }
}
