//! The two correction stages (docs/METHOD.md): [`stage1`] fits each component's static and
//! derivative coefficients on the high-altitude flight, [`stage2`] fits the six scale factors on
//! the ground rotation (absolute when the total field is known, [`absolute`]), and
//! [`full_tensor`] goes beyond one scale per component; [`calibrate`] runs it all. The
//! derivative estimator they share with the correction formula is the formula's own,
//! [`crate::coefficients::savgol`]; the statistics they share (noise, time blocks, the robust
//! covariance) are in `statistics.rs`.

pub mod absolute;
pub mod frame;
pub mod full_tensor;
pub mod invariant;
pub mod stage1;
pub mod stage2;
mod statistics;

#[cfg(test)]
pub(crate) use statistics::test_components;
pub(crate) use statistics::{TimeBlocks, WhiteNoise, robust_covariance, sd};

use serde::Serialize;

use crate::coefficients::CoefficientFile;
use crate::geometry::Component;
use crate::log::Log;
use crate::progress::{self, Cancel, Progress};

/// Why a stage could not produce coefficients. Each says what the data lack.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// What the data lack, in the stage's words.
    #[error("{0}")]
    Unsolvable(String),
    /// A fit in the stage on the log at `place` gave nothing.
    #[error("{place}")]
    Fit {
        place: String,
        #[source]
        source: FitError,
    },
    #[error("bad settings: {0}")]
    Settings(String),
    /// The coefficients' derivative filter cannot be built.
    #[error("bad settings: the derivative filter")]
    Filter(#[from] crate::coefficients::savgol::SavgolError),
    #[error("cancelled")]
    Cancelled,
}

impl SolveError {
    /// A fit on the log at `place` gave nothing.
    pub(crate) fn fit(place: impl std::fmt::Display, source: FitError) -> SolveError {
        let place = place.to_string();
        SolveError::Fit {
            place: if place.is_empty() {
                "the log".to_string()
            } else {
                place
            },
            source,
        }
    }
}

/// Where a message's technical detail begins: the app shows what comes before it and keeps the
/// rest behind a "Details" expander; the terminal prints it all.
pub const DETAILS: &str = " [details: ";

/// Why a fit inside a stage gave nothing. The stage says where ([`SolveError::Fit`]) or keeps
/// a weaker model with the words as a warning.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FitError {
    /// The data do not determine what is fitted; the words say what they lack.
    #[error("{0}")]
    Undetermined(String),
    /// A reading it was given breaks its rule.
    #[error(transparent)]
    Input(#[from] crate::error::Invalid),
    /// The Levenberg-Marquardt iteration of `what` stopped before it converged.
    /// `words` say why in plain words, `termination` is the solver's own reason.
    #[error(
        "{what} did not settle: {words}; record a rotation through more orientations, with the instrument still between turns{details}Levenberg-Marquardt {termination}]",
        details = DETAILS
    )]
    NotConverged {
        what: String,
        words: &'static str,
        termination: String,
    },
}

impl From<String> for FitError {
    fn from(words: String) -> FitError {
        FitError::Undetermined(words)
    }
}

impl From<&str> for FitError {
    fn from(words: &str) -> FitError {
        FitError::Undetermined(words.to_string())
    }
}

/// Why an iteration stopped, in words.
fn settle_words(why: &levenberg_marquardt::TerminationReason) -> &'static str {
    use levenberg_marquardt::TerminationReason as T;
    match why {
        T::LostPatience => "it ran out of steps before it settled",
        T::NoImprovementPossible(_) => "no step improved it any further",
        T::Numerical(_) | T::User(_) => "a number in it went out of range",
        _ => "the data do not determine it",
    }
}

/// Why a Levenberg-Marquardt fit stopped without converging, in words, with the solver's own
/// reason as the detail.
pub(crate) fn not_converged(
    what: impl Into<String>,
    why: &levenberg_marquardt::TerminationReason,
) -> FitError {
    FitError::NotConverged {
        what: what.into(),
        words: settle_words(why),
        termination: format!("{why:?}"),
    }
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
    /// Which ground model `coefficients` holds.
    pub ground_model: ExportedModel,
    /// Where the corrected tensor's frame comes from.
    pub frame_source: full_tensor::FrameSource,
    /// The offset change since the flight of the exported model, nT/m per component.
    pub offset_change: Vec<stage2::OffsetChange>,
    pub stage1: stage1::Report,
    pub stage2: stage2::Report,
    pub full_tensor: Option<full_tensor::MixingFit>,
    pub warnings: Vec<String>,
}

/// The ground model a calibration's coefficients hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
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

/// Largest ratio of an off-diagonal mixing term's uncertainty to its prior's that still counts
/// as determined by the data (the full tensor without attitude).
pub const MAX_PRIOR_RATIO: f64 = 0.5;

/// An offset change above this (nT/m) is worth a word to the operator.
const LARGE_OFFSET_CHANGE_NT_M: f64 = 100.0;

/// The full-tensor mixing: from the attitude when stage 2 made it, else fitted on the
/// invariants. `Err` says why the scale-only model stays.
fn full_tensor_stage(
    s2: &stage2::Stage2,
    settings: &stage2::Settings,
    baseline_sigma: f64,
) -> Result<full_tensor::MixingFit, FitError> {
    if let Some(m) = &s2.ahrs {
        return Ok(m.clone());
    }
    let common = s2.report.common_scale.sigma.hypot(baseline_sigma);
    let fit = full_tensor::fit(&s2.samples, &s2.p, settings.curl_weight, common)?;
    let worst = fit.worst_prior_ratio.unwrap_or(0.0);
    if worst > MAX_PRIOR_RATIO {
        return Err(format!(
            "the ground rotation does not determine the cross-axis terms (an off-diagonal term's uncertainty is {:.0} % of its prior); rotate through more orientations",
            100.0 * worst
        ).into());
    }
    Ok(fit)
}

/// Why the scales are not determined well enough, in words: with the attitude, how far the
/// AHRS disagrees with the fluxgates; without it, too few orientations (the invariant fit would
/// be poor even with residuals at the noise level) or data that disagree with the model.
fn diagnose_refusal(
    s2: &stage2::Stage2,
    full: Option<&full_tensor::MixingFit>,
    component: usize,
    settings: &stage2::Settings,
) -> String {
    if let Some(frame) = full.and_then(|f| f.frame.as_ref()) {
        return format!(
            "the reference fluxgates' fit against the attitude is too loose ({} samples with a valid attitude, the AHRS disagreeing with the fluxgates by {:.2} degrees rms); record longer with the AHRS valid, through more orientations",
            frame.samples_used, frame.attitude_noise_deg
        );
    }
    let at_floor = s2.invariant.as_ref().and_then(|fit| {
        fit.cov_at_floor
            .as_ref()
            .map(|c| sd(c[(component, component)]) / fit.q[component])
    });
    let r = &s2.report;
    match at_floor {
        Some(s) if s.is_nan() || s > settings.max_p_uncertainty => format!(
            "too few orientations: even with noise-level residuals {} would be +- {:.2} %; rotate through more orientations (each axis up, down and level)",
            Component::ALL[component].scale_name(),
            100.0 * s
        ),
        _ => format!(
            "the data disagree with the model, not too few orientations: C_T still varies by {:.2} nT/m rms over the rotation, {:.0} times what the noise ({:.2} nT/m) explains; the instrument was likely not turned about its centre, moved during the recording, or a source nearby moved",
            r.ct_spread_after_nt_m,
            r.ct_spread_after_nt_m / r.noise_nt_m.max(1e-9),
            r.noise_nt_m
        ),
    }
}

fn file_entry(log: &Log) -> serde_json::Value {
    let name = log
        .source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    serde_json::json!({ "file": name, "sha256": log.sha256, "samples": log.t_s.len() })
}

/// The one decision on a ground rotation: which ground model it gives (the full-tensor mixing
/// when the data determine it), and whether its scales are known well enough to export. The
/// calibration and the recording's check ([`check_ground`]) both come here.
fn ground_model(
    ground: &Log,
    s2: &stage2::Stage2,
    settings: &stage2::Settings,
    baseline_sigma: f64,
) -> Result<(Option<full_tensor::MixingFit>, Vec<String>), SolveError> {
    let where_ = ground.source.display();
    let model = settings.ground_model;
    let mut model_warnings = Vec::new();
    let full = if model == stage2::GroundModel::ScaleOnly {
        None
    } else {
        match full_tensor_stage(s2, settings, baseline_sigma) {
            Ok(fit) => Some(fit),
            Err(why) if model == stage2::GroundModel::FullTensor => {
                return Err(SolveError::fit(&where_, why));
            }
            Err(why) => {
                model_warnings.push(format!("kept the scale-only ground model: {why}"));
                None
            }
        }
    };
    // The gate: the exported scales must be known well enough, and every exported number
    // must be one (a NaN anywhere refuses, whatever its sign).
    let (exported_p, exported_sigma) = match &full {
        Some(f) => (f.mixing.diagonal(), f.sigma.diagonal()),
        None => (s2.p, std::array::from_fn(|i| s2.report.scales[i].sigma)),
    };
    let max = settings.max_p_uncertainty;
    let relative: [f64; 6] = std::array::from_fn(|i| exported_sigma[i] / exported_p[i]);
    let failing = (0..6)
        .filter(|&i| !(exported_p[i] > 0.0 && relative[i] <= max))
        .max_by(|&a, &b| relative[a].abs().total_cmp(&relative[b].abs()));
    if let Some(worst) = failing {
        return Err(SolveError::Unsolvable(format!(
            "the ground rotation in {where_} does not determine the scales well enough: {} = {:.5} +- {:.3} % (at most {:.3} % accepted): {}",
            Component::ALL[worst].scale_name(),
            exported_p[worst],
            100.0 * relative[worst],
            100.0 * max,
            diagnose_refusal(s2, full.as_ref(), worst, settings)
        )));
    }
    if let Some(f) = &full {
        let all_finite = [&f.mixing, &f.sigma]
            .iter()
            .flat_map(|m| m.x.iter().chain(m.z.iter()).flatten())
            .all(|v| v.is_finite());
        if !all_finite {
            return Err(SolveError::Unsolvable(format!(
                "{where_}: the full-tensor fit gave a term that is not a number; the data do not determine it"
            )));
        }
    }
    Ok((full, model_warnings))
}

/// Whether a ground rotation (a recording so far) would be accepted with these stage-1
/// coefficients: the same decision as [`calibrate`]'s, so a guide that says "enough" after
/// this says what the solve will do.
pub fn check_ground(
    ground: &Log,
    stage1: &CoefficientFile,
    settings: &stage2::Settings,
) -> Result<(), SolveError> {
    let s2 = stage2::solve(
        ground,
        stage1,
        settings,
        &progress::Silent,
        &Cancel::default(),
    )?;
    let baseline_sigma = stage2::baseline_scale_sigma(settings, stage1);
    ground_model(ground, &s2, settings, baseline_sigma).map(|_| ())
}

/// Runs stage 1 on the flight, stage 2 on the ground rotation, and folds the scales in.
pub fn calibrate(
    flight: &Log,
    ground: &Log,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Calibration, SolveError> {
    let s1 = stage1::solve(flight, &settings.stage1, progress, cancel)?;
    let s2 = stage2::solve(ground, &s1.coefficients, &settings.stage2, progress, cancel)?;
    let mut scale_only = s1.coefficients.clone();
    for c in Component::ALL {
        scale_only.components.get_mut(c).scale = s2.p[c.index()];
    }
    let mut warnings: Vec<String> = flight.warnings.clone();
    let baseline_sigma = stage2::baseline_scale_sigma(&settings.stage2, &s1.coefficients);
    let (full, mut model_warnings) = ground_model(ground, &s2, &settings.stage2, baseline_sigma)?;
    progress.advance(stage2::STEPS);
    let (coefficients, ground_model, frame_source, offset_change) = match &full {
        Some(f) => (
            full_tensor::with_mixing(&s1.coefficients, &f.mixing),
            ExportedModel::FullTensor,
            f.frame_source,
            f.offset_change.clone(),
        ),
        None => (
            scale_only.clone(),
            ExportedModel::ScaleOnly,
            full_tensor::FrameSource::ReferenceFluxgates,
            s2.report.offset_change.clone(),
        ),
    };
    if let Some(big) = offset_change
        .iter()
        .filter(|o| o.nt_m.abs() > LARGE_OFFSET_CHANGE_NT_M)
        .max_by(|a, b| a.nt_m.abs().total_cmp(&b.nt_m.abs()))
    {
        model_warnings.push(format!(
            "the fluxgate offsets changed a lot since the flight: {} carries {:+.0} nT/m of body-fixed offset on the ground (fitted and left out of the coefficients, which keep the flight's offsets); if the instrument was taken apart or a fluxgate replaced, fly the calibration again",
            big.component, big.nt_m
        ));
    }
    let mut coefficients = coefficients;
    warnings.extend(ground.warnings.iter().cloned());
    warnings.extend(s1.report.warnings.iter().cloned());
    warnings.extend(s2.report.warnings.iter().cloned());
    warnings.extend(model_warnings);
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
        "frame_source": frame_source.name(),
        "offset_change": offset_change,
        "stage1": s1.report,
        "stage2": s2.report,
        "full_tensor": full,
        "warnings": warnings,
    }));
    coefficients.inputs = Some(serde_json::json!({
        "flight": file_entry(flight),
        "ground": file_entry(ground),
        "settings": settings,
        "software": { "name": "gradcal", "version": env!("CARGO_PKG_VERSION") },
    }));
    Ok(Calibration {
        coefficients,
        scale_only,
        ground_model,
        frame_source,
        offset_change,
        stage1: s1.report,
        stage2: s2.report,
        full_tensor: full,
        warnings,
    })
}
