//! How a coefficient file did on a log whose true tensor is known (the simulator's, or a
//! held-out site's): the figures `gradcal validate` prints and a calibration's `quality`
//! keeps.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::geometry::Component;

/// Error of one component against the truth.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ComponentError {
    pub component: Component,
    pub rms_nt_m: f64,
    /// `rms_nt_m / (sqrt(2) sigma / baseline)`.
    pub ratio_to_floor: f64,
}

/// Errors of a coefficient file on a simulated log.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Validation {
    pub samples: usize,
    pub noise_floor_nt_m: f64,
    pub components: Vec<ComponentError>,
    /// What `apply` would say of the log's heads against the file (outside the calibrated
    /// range, samples without a head's temperature), for the user; not kept in a file.
    #[serde(skip)]
    pub warnings: Vec<String>,
}
