//! The two correction stages (METHOD.md): [`stage1`] fits each component's static and
//! derivative coefficients on the high-altitude flight, [`stage2`] fits the six scale factors on
//! the ground rotation (absolute when the total field is known, [`absolute`]), and
//! [`full_tensor`] goes beyond one scale per component. [`savgol`] is the derivative estimator
//! they and the formula share; [`calibrate`] runs it all.

pub mod absolute;
pub mod full_tensor;
pub mod savgol;
pub mod stage1;
pub mod stage2;

use serde::Serialize;

use crate::coefficients::CoefficientFile;
use crate::geometry::Component;
use crate::log::Log;
use crate::progress::{Cancel, Progress};

/// Why a stage could not produce coefficients. Each says what the data lack.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    #[error("{0}")]
    Unsolvable(String),
    #[error("bad settings: {0}")]
    Settings(String),
    #[error("cancelled")]
    Cancelled,
}

/// Neighbouring samples of a smooth rotation are not independent: the factor by which the
/// variance of a least-squares estimate grows, `(1 + rho) / (1 - rho)` with `rho` the lag-1
/// autocorrelation of the residuals (clamped to 0..0.999).
pub(crate) fn correlation_inflation(residuals: &[f64]) -> f64 {
    let energy: f64 = residuals.iter().map(|r| r * r).sum();
    let lag1: f64 = residuals.windows(2).map(|w| w[0] * w[1]).sum();
    let rho = (lag1 / energy.max(1e-300)).clamp(0.0, 0.999);
    (1.0 + rho) / (1.0 - rho)
}

/// A few stage-1 component rows for the Jacobian tests of the ground stages.
#[cfg(test)]
pub(crate) fn test_components() -> Vec<[f64; 6]> {
    vec![
        [120.0, -35.0, 60.0, 61.0, 22.0, -80.0],
        [-40.0, 90.0, -10.0, -11.0, 150.0, 30.0],
        [10.0, 5.0, 200.0, 198.0, -60.0, 70.0],
    ]
}

/// Settings of both stages.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Settings {
    pub stage1: stage1::Settings,
    pub stage2: stage2::Settings,
}

/// The whole calibration: the coefficient file ready to write (ground model folded in,
/// `quality` and `inputs` filled), and the reports.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub coefficients: CoefficientFile,
    /// The same instrument with the scale-only ground model, for comparison.
    pub scale_only: CoefficientFile,
    /// `full-tensor` or `scale-only`: which one `coefficients` holds.
    pub ground_model: &'static str,
    pub stage1: stage1::Report,
    pub stage2: stage2::Report,
    pub full_tensor: Option<full_tensor::MixingFit>,
    pub warnings: Vec<String>,
}

/// Largest ratio of an off-diagonal mixing term's uncertainty to its prior's that still counts
/// as determined by the data.
pub const MAX_PRIOR_RATIO: f64 = 0.5;

/// Ground samples the full-tensor fit uses at most (evenly thinned beyond): a smooth rotation
/// at 40 Hz carries little more, and the fit's time grows with them.
const FULL_TENSOR_SAMPLES: usize = 6000;

/// Fits the full-tensor mixing, or says why the scale-only model stays.
fn full_tensor_stage(
    s1: &CoefficientFile,
    s2: &stage2::Stage2,
    model: stage2::GroundModel,
) -> Result<Option<(CoefficientFile, full_tensor::MixingFit)>, String> {
    if model == stage2::GroundModel::ScaleOnly {
        return Ok(None);
    }
    let step = s2.g_mid.len().div_ceil(FULL_TENSOR_SAMPLES).max(1);
    let g: Vec<[f64; 6]> = s2.g_mid.iter().step_by(step).copied().collect();
    let fit = full_tensor::fit(&g, &s2.p)?;
    if fit.worst_prior_ratio > MAX_PRIOR_RATIO {
        return Err(format!(
            "the ground rotation does not determine the cross-axis terms (an off-diagonal term's uncertainty is {:.0} % of its prior); rotate through more orientations",
            100.0 * fit.worst_prior_ratio
        ));
    }
    Ok(Some((full_tensor::fold(s1, &fit.mixing), fit)))
}

fn file_entry(log: &Log) -> serde_json::Value {
    let name = log
        .source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let sha = crate::fsutil::sha256_hex(&log.source).unwrap_or_default();
    serde_json::json!({ "file": name, "sha256": sha, "samples": log.t_s.len() })
}

/// Runs stage 1 on the flight, stage 2 on the ground rotation, and folds the scales in.
pub fn calibrate(
    flight: &Log,
    ground: &Log,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Calibration, SolveError> {
    // The input hashes are only needed at the end: compute them beside the solve.
    let (solved, hashes) = std::thread::scope(|scope| {
        let hashes = std::thread::Builder::new()
            .name("hash-inputs".into())
            .spawn_scoped(scope, || (file_entry(flight), file_entry(ground)))
            .expect("spawning a worker thread");
        let solved = stage1::solve(flight, &settings.stage1, progress, cancel).and_then(|s1| {
            let s2 = stage2::solve(ground, &s1.coefficients, &settings.stage2, progress, cancel)?;
            Ok((s1, s2))
        });
        (solved, hashes.join().expect("hashing does not panic"))
    });
    let (s1, s2) = solved?;
    let mut scale_only = s1.coefficients.clone();
    for c in Component::ALL {
        scale_only.components.get_mut(c).scale = s2.p[c.index()];
    }
    let mut warnings: Vec<String> = flight.warnings.clone();
    let model = settings.stage2.ground_model;
    let (coefficients, full_tensor, ground_model) =
        match full_tensor_stage(&s1.coefficients, &s2, model) {
            Ok(Some((c, fit))) => (c, Some(fit), "full-tensor"),
            Ok(None) => (scale_only.clone(), None, "scale-only"),
            Err(why) if model == stage2::GroundModel::FullTensor => {
                return Err(SolveError::Unsolvable(format!(
                    "{}: {why}",
                    ground.source.display()
                )));
            }
            Err(why) => {
                warnings.push(format!("kept the scale-only ground model: {why}"));
                (scale_only.clone(), None, "scale-only")
            }
        };
    let mut coefficients = coefficients;
    warnings.extend(ground.warnings.iter().cloned());
    warnings.extend(s1.report.warnings.iter().cloned());
    warnings.extend(s2.report.warnings.iter().cloned());
    if !ground.info.serial.is_empty()
        && !flight.info.serial.is_empty()
        && ground.info.serial != flight.info.serial
    {
        warnings.push(format!(
            "the flight is from instrument {} but the ground rotation from {}",
            flight.info.serial, ground.info.serial
        ));
    }
    coefficients.quality = Some(serde_json::json!({
        "ground_model": ground_model,
        "stage1": s1.report,
        "stage2": s2.report,
        "full_tensor": full_tensor,
        "warnings": warnings,
    }));
    coefficients.inputs = Some(serde_json::json!({
        "flight": hashes.0,
        "ground": hashes.1,
        "settings": settings,
        "software": { "name": "gradcal", "version": env!("CARGO_PKG_VERSION") },
    }));
    Ok(Calibration {
        coefficients,
        scale_only,
        ground_model,
        stage1: s1.report,
        stage2: s2.report,
        full_tensor,
        warnings,
    })
}
