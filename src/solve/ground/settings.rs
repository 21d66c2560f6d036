//! The ground stage's settings, and which ground model the calibration exports.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Settings of stage 2.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Settings {
    /// Weight of the curl-free residual relative to the `C_T` residual.
    pub curl_weight: f64,
    /// Fewest usable ground samples.
    pub min_samples: usize,
    /// Least mean `C_T`, nT/m: below it the field is too uniform to fix the scales.
    pub min_ct_nt_m: f64,
    /// Least rotation of the instrument over the log, degrees.
    pub min_rotation_deg: f64,
    /// Largest relative uncertainty of any p accepted for export.
    pub max_p_uncertainty: f64,
    /// Total field at the rotation point, nT (overrides the ground log's own reading): fixes
    /// the absolute scales, which the invariant fit cannot see.
    pub total_field_nt: Option<f64>,
    /// One-sigma uncertainty of that total-field reading, nT.
    pub total_field_sigma_nt: f64,
    /// How far from the cross centre the total field may have been read, m: at a site of
    /// gradient `C_T` it adds `C_T` times this to the reading's uncertainty.
    pub total_field_position_sd_m: f64,
    /// One-sigma scale tolerance of a fluxgate axis (relative): without a total field, the mean
    /// of the twelve axis scales is taken as 1 with `sd / sqrt(12)`.
    pub fluxgate_scale_sd: f64,
    /// One-sigma uncertainty of each baseline of the info message, m: the gradients' common
    /// scale is known no better than the baselines' mean (no measurement here can see it).
    pub baseline_sd_m: f64,
    pub ground_model: GroundModel,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            curl_weight: 1.0,
            min_samples: 400,
            min_ct_nt_m: 20.0,
            min_rotation_deg: 30.0,
            max_p_uncertainty: 0.005,
            total_field_nt: None,
            total_field_sigma_nt: 1.0,
            total_field_position_sd_m: 0.02,
            fluxgate_scale_sd: 0.005,
            baseline_sd_m: 0.0001,
            ground_model: GroundModel::Auto,
        }
    }
}

/// Which ground model the calibration exports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum GroundModel {
    /// The full-tensor mixing when the data determine it, else scale-only with a warning.
    #[default]
    Auto,
    /// One scale per component (the paper's model).
    ScaleOnly,
    /// The full-tensor mixing, or an error.
    FullTensor,
}

/// The ground model a calibration's coefficients hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ExportedModel {
    /// A 3x3 mixing per baseline.
    FullTensor,
    /// One scale per component (the paper's).
    ScaleOnly,
}

impl ExportedModel {
    /// The name the coefficient file and the reports use.
    pub fn name(self) -> &'static str {
        match self {
            ExportedModel::FullTensor => "full-tensor",
            ExportedModel::ScaleOnly => "scale-only",
        }
    }
}

impl std::fmt::Display for ExportedModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
