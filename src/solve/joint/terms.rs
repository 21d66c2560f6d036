//! One head's temperature terms: what the joint fit exports per head (the coefficient file's
//! `quality.joint.temperature.heads`) and what a head-terms file gives ([`super::measured`]).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// One head's temperature terms, per axis, with their one-sigma.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HeadTerms {
    pub head: usize,
    /// Relative change of the axis's scale per degree.
    #[serde(rename = "scale_per_C")]
    pub scale_per_c: [f64; 3],
    #[serde(rename = "scale_per_C_sigma")]
    pub scale_per_c_sigma: [f64; 3],
    /// Change of the axis's offset per degree, nT.
    #[serde(rename = "offset_nT_per_C")]
    pub offset_nt_per_c: [f64; 3],
    #[serde(rename = "offset_nT_per_C_sigma")]
    pub offset_nt_per_c_sigma: [f64; 3],
}
