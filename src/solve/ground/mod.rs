//! The ground stage (stage 2 of docs/METHOD.md, and beyond it): one home for everything the
//! ground rotation determines. Reading order, each file using only those before it:
//!
//! - `settings.rs`: what the operator and the command line set;
//! - `attitude.rs`: the reference fluxgates fitted against the AHRS (the frame no invariant sees);
//! - `invariant.rs`: the fit of the invariants (`C_T`, the determinant, the curl-free condition);
//! - `ellipsoid.rs`: each reference fluxgate's axis scales from the known total field;
//! - `samples.rs`: the ground samples all of them use, and the gate before any fit;
//! - `mixing.rs`: the full-tensor mixing per baseline, from the attitude or the invariants, and
//!   its folding into the coefficient file;
//! - `scales.rs`: where the scale-only model's scales come from, and the choice among them;
//! - this file: the stage's report, [`measure`] (the fits) and [`solve`] (the fits and the one
//!   decision on which ground model is exported, if any), which the calibration and the
//!   recording's check ([`check`]) share.
//!
//! The six scale factors `p_uv` are fitted so that `C_T` of the stage-1 components stays
//! constant, plus the curl-free residual `p_zx g_zx - p_xz g_xz` at every sample, without which
//! `p_zx` and `p_xz` are not separable. Beyond the paper, the body-fixed gradient offset the
//! ground's fluxgate offsets add since the flight is fitted beside the scales, and the common
//! scale no invariant sees comes from the operator's total-field reading or, without one, from
//! the fluxgates' own scale tolerance.

pub mod attitude;
pub mod ellipsoid;
pub mod invariant;
pub mod mixing;
pub mod samples;
mod scales;
pub mod settings;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::{Corrector, Temperatures};
use crate::geometry::Component;
use crate::log::Log;
use crate::progress::{self, Cancel, Progress};
use crate::solve::error::{FitError, SolveError};
use crate::solve::statistics::{ct_spread, curl_rms, sd};
use crate::solve::warning::Warning;
use ellipsoid::FluxgateScales;
use invariant::InvariantFit;
use mixing::{MixingFit, OffsetChange};
use samples::GroundSamples;
use scales::{Candidates, Chosen, Fits, Given};
pub use scales::{
    CommonScale, CommonScaleSource, Scale, ScaleSource, baseline_scale_sigma,
    common_scale_from_total_field, common_scale_sigma, total_field_sigma_nt,
};
pub use settings::{ExportedModel, GroundModel, Settings};

/// What stage 2 did and how well.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "GroundReport")]
pub struct Report {
    /// Where the scale-only model's scales come from.
    pub scale_source: ScaleSource,
    /// The total field used, nT, when there was one.
    pub total_field_nt: Option<f64>,
    pub samples_used: usize,
    /// Samples with a valid attitude.
    pub attitude_samples: usize,
    /// `C_bar`: mean `C_T` with all p = 1, nT/m.
    pub ct_mean_nt_m: f64,
    /// Standard deviation of `C_T` over the rotation with all p = 1, nT/m.
    pub ct_spread_before_nt_m: f64,
    /// ... and with the fitted p and offset change.
    pub ct_spread_after_nt_m: f64,
    /// RMS of the curl-free residual `g_zx - g_xz` before and after, nT/m.
    pub curl_rms_before_nt_m: f64,
    pub curl_rms_after_nt_m: f64,
    /// White noise of one component estimated from the ground samples, nT/m.
    pub noise_nt_m: f64,
    /// Largest rotation of the instrument from its first orientation, degrees.
    pub rotation_deg: f64,
    /// The exported scales of the scale-only model.
    pub scales: Vec<Scale>,
    /// The invariant fit's scales (the same as `scales` when `scale_source` is [`ScaleSource::Invariant`]).
    pub invariant_scales: Vec<Scale>,
    /// The offset change in the corrected components: the AHRS model's when there is one, else
    /// the invariant fit's.
    pub offset_change: Vec<OffsetChange>,
    pub common_scale: CommonScale,
    /// Axis scales of the reference fluxgates 0 and 1 from the total field, when known.
    pub reference_fluxgates: Vec<FluxgateScales>,
    /// What the user should know (absolute scale unknown, disagreement of the two methods).
    pub warnings: Vec<Warning>,
    /// Why the optimiser stopped.
    pub termination: String,
    pub evaluations: usize,
}

/// What the ground stage's fits gave, before the decision on the exported model.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The scale-only model's scales.
    pub p: [f64; 6],
    pub report: Report,
    pub samples: GroundSamples,
    /// The invariant fit of the scales (relative p, offsets), when it could be made.
    pub invariant: Option<InvariantFit>,
    /// The full-tensor mixing from the attitude, when the ground log has a usable one.
    pub ahrs: Option<MixingFit>,
}

/// The ground stage's result: its fits and the ground model they give.
#[derive(Debug, Clone)]
pub struct Ground {
    pub fitted: Fitted,
    /// The full-tensor mixing when it is exported; `None` for the scale-only model.
    pub full: Option<MixingFit>,
    /// What the decision on the model says (a full-tensor fit kept out, and why).
    pub warnings: Vec<Warning>,
}

/// Steps of stage 2 on the progress bar: [`measure`] takes the first three, [`solve`] the
/// last (the ground model).
pub const STEPS: u64 = 4;

/// Stage 2's step `k` of [`STEPS`] begins: the bar shows the ones done, the words this one.
fn step(progress: &dyn Progress, k: u64, what: &str) {
    progress.step(
        &format!("stage 2, step {k} of {STEPS}: {what}"),
        STEPS,
        k - 1,
    );
}

/// The ground samples corrected with the chosen scales and offset change: by the AHRS model's
/// mixing when there is one, else by the invariant fit's.
fn corrected(fits: &Fits, chosen: &Chosen, g: &[[f64; 6]]) -> Vec<[f64; 6]> {
    match (&fits.ahrs, &fits.invariant) {
        (Some((m, _)), _) => g
            .iter()
            .map(|row| m.mixing.correct_with(row, &chosen.offset_change))
            .collect(),
        (None, Some(fit)) => {
            let maps = mixing::Mixing::from_scales(&chosen.p).matrices();
            g.iter()
                .map(|row| invariant::correct(&maps, &fit.beta, row))
                .collect()
        }
        (None, None) => g.to_vec(),
    }
}

/// Stage 2's fits on a ground log with the stage-1 coefficients (their scales are ignored),
/// without the decision on the model ([`solve`] makes it).
pub fn measure(
    log: &Log,
    stage1: &CoefficientFile,
    temperatures: Temperatures,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Fitted, SolveError> {
    let corrector = Corrector::new(stage1)?;
    step(progress, 1, "the ground samples");
    let (samples, gate) = samples::gated_samples(log, stage1, &corrector, temperatures, settings)?;
    if cancel.is_cancelled() {
        return Err(SolveError::Cancelled);
    }
    step(
        progress,
        2,
        "the fit against the attitude and the invariant fit (their length cannot be measured)",
    );
    let given = Given {
        total_field_nt: settings.total_field_nt.or(log.site_total_field_nt),
        f_sigma: total_field_sigma_nt(settings, gate.c_bar),
        baseline_sigma: baseline_scale_sigma(settings, stage1),
    };
    total_field_as_read(log, settings.total_field_nt)?;
    let mut fits = Fits::run(log, &samples, &given, settings)?;
    fits.warnings.extend(samples.thinned_warning());
    step(progress, 3, "the scales and their uncertainties");
    let tolerance_scale = scales::tolerance_scale(settings);
    let invariant_scales = scales::invariant_scales(
        fits.invariant.as_ref(),
        &samples,
        tolerance_scale.sigma,
        given.baseline_sigma,
    );
    let source = Candidates {
        ahrs: fits.ahrs.as_ref(),
        invariant: fits.invariant.as_ref(),
        invariant_scales: &invariant_scales,
        ellipsoids: fits.ellipsoids.take(),
        total_field_nt: given.total_field_nt,
        f_sigma: given.f_sigma,
        baseline_sigma: given.baseline_sigma,
        tolerance_scale,
    };
    let chosen = source
        .choose(&samples, settings, &mut fits.warnings)
        .map_err(|e| SolveError::failed_fit(log.source.display(), e))?;
    // A reading beyond what the fluxgates allow is refused ([`common_scale_from_total_field`]); one
    // between is said, with both numbers.
    if let (Some(f), Some(implied), Some(sd)) = (
        given.total_field_nt,
        chosen.common_scale.implied_total_field_nt,
        chosen.common_scale.implied_total_field_sigma_nt,
    ) && (implied - f).abs() > TOTAL_FIELD_WARN_SIGMA * sd
    {
        fits.warnings.push(Warning::TotalFieldOff {
            given_nt: f,
            implied_nt: implied,
            sd_nt: sd,
        });
    }
    let after = corrected(&fits, &chosen, &samples.g_mid);
    let (termination, evaluations) = fits
        .invariant
        .as_ref()
        .map_or(("linear".to_string(), 0), |f| {
            (f.termination.clone(), f.evaluations)
        });
    Ok(Fitted {
        p: chosen.p,
        report: Report {
            scale_source: chosen.source,
            total_field_nt: given.total_field_nt,
            samples_used: samples.g_mid.len(),
            attitude_samples: samples.frame.len(),
            ct_mean_nt_m: gate.c_bar,
            ct_spread_before_nt_m: gate.spread_before,
            ct_spread_after_nt_m: ct_spread(&after),
            curl_rms_before_nt_m: curl_rms(&samples.g_mid),
            curl_rms_after_nt_m: curl_rms(&after),
            noise_nt_m: samples.noise_nt_m,
            rotation_deg: gate.rotation_deg,
            scales: chosen.scales,
            invariant_scales,
            offset_change: chosen.offset_change,
            common_scale: chosen.common_scale,
            reference_fluxgates: chosen.reference_fluxgates,
            warnings: fits.warnings,
            termination,
            evaluations,
        },
        samples,
        invariant: fits.invariant,
        ahrs: fits.ahrs.map(|(m, _)| m),
    })
}

/// A total field this many sigma from the one the fluxgates imply is warned about (beyond the
/// refusal's 5 it is refused). At 2 one right reading in twenty was told to look for a dropped
/// digit (an independent simulator's exact total field at 2.2 sigma); a dropped digit, or a
/// swap among the leading ones, is hundreds of nT or more (the sigma is 70-80 nT).
pub const TOTAL_FIELD_WARN_SIGMA: f64 = 3.0;

/// Largest ratio of an off-diagonal mixing term's uncertainty to its prior's that still counts
/// as determined by the data (the full tensor without attitude).
pub const MAX_PRIOR_RATIO: f64 = 0.5;

/// The full-tensor mixing: from the attitude when stage 2 made it, else fitted on the
/// invariants. `Err` says why the scale-only model stays.
fn full_tensor_stage(
    s2: &Fitted,
    settings: &Settings,
    baseline_sigma: f64,
) -> Result<MixingFit, FitError> {
    if let Some(m) = &s2.ahrs {
        return Ok(m.clone());
    }
    let common = s2.report.common_scale.sigma.hypot(baseline_sigma);
    let fit = mixing::from_invariants(&s2.samples, &s2.p, settings.curl_weight, common)?;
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
    s2: &Fitted,
    full: Option<&MixingFit>,
    component: usize,
    settings: &Settings,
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

/// Refuses a total field reading far from what the ground log's fluxgates read (the median over
/// its samples of [`crate::log::field_read_nt`]): a slip of the keyboard, in words that say so
/// and where it came from (`override_nt`, the solve's, else the log's own). The fits refused it
/// later, for causes it did not have ("not turned about its centre").
fn total_field_as_read(log: &Log, override_nt: Option<f64>) -> Result<(), SolveError> {
    let Some(given) = override_nt.or(log.site_total_field_nt) else {
        return Ok(());
    };
    // (A few thousand samples evenly over the log say it as well as all.)
    let every = (log.b_nt.len() / 4096).max(1);
    let mut read: Vec<f64> = log
        .b_nt
        .iter()
        .step_by(every)
        .filter_map(crate::log::field_read_nt)
        .collect();
    if read.is_empty() {
        return Ok(());
    }
    read.sort_by(f64::total_cmp);
    let median = read[read.len() / 2];
    let where_ = format!("in {}", log.source.display());
    match crate::log::total_field_slip(given, median, &where_) {
        None => Ok(()),
        Some(slip) => Err(SolveError::Unsolvable(match override_nt {
            Some(_) => format!("{slip}: it is the one given for the solve (--total-field-nt)"),
            None => format!(
                "{slip}: it is the one the ground log carries (typed when the recording began); give the right one with --total-field-nt, which takes its place"
            ),
        })),
    }
}

/// The one decision on a ground rotation: which ground model it gives (the full-tensor mixing
/// when the data determine it), and whether its scales are known well enough to export. The
/// calibration and the recording's check ([`check`]) both come here.
fn ground_model(
    ground: &Log,
    s2: &Fitted,
    settings: &Settings,
    baseline_sigma: f64,
) -> Result<(Option<MixingFit>, Vec<Warning>), SolveError> {
    let where_ = ground.source.display();
    let model = settings.ground_model;
    let mut model_warnings = Vec::new();
    let full = if model == GroundModel::ScaleOnly {
        None
    } else {
        match full_tensor_stage(s2, settings, baseline_sigma) {
            Ok(fit) => Some(fit),
            Err(why) if model == GroundModel::FullTensor => {
                return Err(SolveError::failed_fit(&where_, why));
            }
            Err(why) => {
                model_warnings.push(Warning::KeptScaleOnly {
                    why: why.to_string(),
                });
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

/// The reference fluxgates against the AHRS alone, when the ground log's attitude can fix
/// them (with the checks of the AHRS model): the frame in which the joint fit reads the
/// ground's gradient ([`crate::solve::joint`]). `None` without a usable attitude.
pub fn attitude_frame(
    log: &Log,
    stage1: &CoefficientFile,
    settings: &Settings,
) -> Option<attitude::FrameFit> {
    let corrector = Corrector::new(stage1).ok()?;
    let samples = samples::collect_samples(log, stage1, &corrector, Temperatures::OfLog).ok()?;
    if samples.frame.len() < samples::MIN_ATTITUDE_SAMPLES {
        return None;
    }
    scales::attitude_fit(
        &samples,
        settings.total_field_nt.or(log.site_total_field_nt),
    )
    .ok()
}

/// Stage 2 on a ground log with the stage-1 coefficients: its fits ([`measure`]) and the one
/// decision on which ground model is exported, refused when its scales are not known well
/// enough.
pub fn solve(
    log: &Log,
    stage1: &CoefficientFile,
    temperatures: Temperatures,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Ground, SolveError> {
    let fitted = measure(log, stage1, temperatures, settings, progress, cancel)?;
    step(progress, STEPS, "the ground model");
    let baseline_sigma = baseline_scale_sigma(settings, stage1);
    let (full, warnings) = ground_model(log, &fitted, settings, baseline_sigma)?;
    progress.advance(STEPS);
    Ok(Ground {
        fitted,
        full,
        warnings,
    })
}

/// Whether a ground rotation (a recording so far) would be accepted with these stage-1
/// coefficients: [`solve`]'s decision, the calibration's, so a guide that says "enough" after
/// this says what the solve will do.
pub fn check(
    ground: &Log,
    stage1: &CoefficientFile,
    settings: &Settings,
) -> Result<(), SolveError> {
    solve(
        ground,
        stage1,
        Temperatures::OfLog,
        settings,
        &progress::Silent,
        &Cancel::default(),
    )
    .map(|_| ())
}
