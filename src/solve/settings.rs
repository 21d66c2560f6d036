//! The settings of both stages together, as the solve takes them.

use serde::Serialize;

use super::{ground, joint, stage1};

/// Settings of both stages.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Settings {
    pub stage1: stage1::Settings,
    pub stage2: ground::Settings,
    /// The static coefficients and temperature terms from both logs.
    pub joint: joint::Settings,
}
