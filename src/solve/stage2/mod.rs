//! Stage 2, ground rotation (docs/METHOD.md): rotating the instrument changes every component but not
//! the invariant `C_T`. The six scale factors `p_uv` are fitted so that `C_T` of the stage-1
//! components stays constant, plus the curl-free residual `p_zx g_zx - p_xz g_xz` at every
//! sample, without which `p_zx` and `p_xz` are not separable ([`super::invariant`]). Beyond the
//! paper, the body-fixed gradient offset the ground's fluxgate offsets add since the flight is
//! fitted beside the scales, and the common scale no invariant sees comes from the operator's
//! total-field reading or, without one, from the fluxgates' own scale tolerance.
//!
//! This module also gathers the ground samples both ground models use ([`GroundSamples`]);
//! `scales.rs` holds where the scales come from (the AHRS, the invariant fit, the total field,
//! the tolerance) and the choice among them.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::absolute::{self, FluxgateScales};
use super::frame::{self, FrameSample};
use super::full_tensor::{self, MixingFit};
use super::invariant::{self, InvariantFit, Model};
use super::{FitError, SolveError};
use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::Corrector;
use crate::geometry::{self, Component};
use crate::log::Log;
use crate::progress::{Cancel, Progress};

mod scales;
use scales::*;
pub use scales::{baseline_scale_sigma, check_total_field, total_field_sigma_nt};

/// Settings of stage 2.
#[derive(Debug, Clone, Serialize)]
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

/// One fitted scale factor.
#[derive(Debug, Clone, Serialize)]
pub struct Scale {
    pub component: Component,
    pub p: f64,
    /// One-sigma uncertainty of p, the common scale's included.
    pub sigma: f64,
}

/// The body-fixed gradient offset of one component on the ground, relative to the flight.
#[derive(Debug, Clone, Serialize)]
pub struct OffsetChange {
    pub component: Component,
    #[serde(rename = "nT_m")]
    pub nt_m: f64,
    pub sigma: f64,
}

/// How the common scale of the gradients was fixed and how well.
#[derive(Debug, Clone, Serialize)]
pub struct CommonScale {
    /// `total-field` (the operator's reading) or `fluxgate-tolerance` (mean axis scale 1).
    pub source: &'static str,
    /// Relative one-sigma uncertainty of the common scale: the field's or the tolerance's, and
    /// the baselines'.
    pub sigma: f64,
    /// The total field the fluxgates imply if their mean axis scale is 1, nT, with its sd.
    pub implied_total_field_nt: Option<f64>,
    pub implied_total_field_sigma_nt: Option<f64>,
}

/// What stage 2 did and how well.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Where the scale-only model's scales come from: `AHRS` (the diagonal of the mixing fitted
    /// against the attitude), `total-field` (each reference axis's scale from the known total
    /// field) or `invariant` (the invariant fit, common scale from the fluxgates' tolerance).
    pub scale_source: &'static str,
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
    /// The invariant fit's scales (the same as `scales` when `scale_source` is `invariant`).
    pub invariant_scales: Vec<Scale>,
    /// The offset change in the corrected components: the AHRS model's when there is one, else
    /// the invariant fit's.
    pub offset_change: Vec<OffsetChange>,
    pub common_scale: CommonScale,
    /// Axis scales of the reference fluxgates 0 and 1 from the total field, when known.
    pub reference_fluxgates: Vec<FluxgateScales>,
    /// What the user should know (absolute scale unknown, disagreement of the two methods).
    pub warnings: Vec<String>,
    /// Why the optimiser stopped.
    pub termination: String,
    pub evaluations: usize,
}

/// The ground samples the ground models use.
#[derive(Debug, Clone, Default)]
pub struct GroundSamples {
    /// Index of each sample in the log.
    pub index: Vec<usize>,
    pub t_s: Vec<f64>,
    /// Stage-1 components.
    pub g_mid: Vec<[f64; 6]>,
    /// The samples with a valid attitude, as the frame fit needs them.
    pub frame: Vec<FrameSample>,
    /// The inverses of stage 1's maps `C_v` of fluxgate m into n's axes (rows of `C_v` = the
    /// m.static of the three components of baseline v): `A_m = C_v^-1 A_n`.
    pub stage1_inverse: [Matrix3<f64>; 2],
    /// White noise of one component, nT/m.
    pub noise_nt_m: f64,
}

/// The ground stage's result.
#[derive(Debug, Clone)]
pub struct Stage2 {
    /// The scale-only model's scales.
    pub p: [f64; 6],
    pub report: Report,
    pub samples: GroundSamples,
    /// The invariant fit of the scales (relative p, offsets), when it could be made.
    pub invariant: Option<InvariantFit>,
    /// The full-tensor mixing from the attitude, when the ground log has a usable one.
    pub ahrs: Option<MixingFit>,
}

/// Which ground model the calibration exports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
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

const ZX: usize = 2;
const XZ: usize = 3;

pub(crate) fn mean_and_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

fn rotation(att: &[f64; 3]) -> nalgebra::Rotation3<f64> {
    let [roll, pitch, yaw] = att.map(f64::to_radians);
    geometry::nav_from_body(roll, pitch, yaw)
}

/// Largest angle the instrument turned from its first orientation, degrees: from the attitude
/// when the log has enough of it, otherwise from the direction of the Earth's field in the
/// instrument frame (blind to turns about the field itself).
fn rotation_range_deg(log: &Log, index: &[usize], attitude_samples: usize) -> f64 {
    if let Some(att) = &log.attitude_deg
        && attitude_samples >= MIN_ATTITUDE_SAMPLES
    {
        let valid: Vec<nalgebra::Rotation3<f64>> = index
            .iter()
            .filter_map(|&i| att[i].as_ref().map(rotation))
            .collect();
        if let Some(first) = valid.first() {
            let r0 = first.inverse();
            return valid
                .iter()
                .map(|r| (r0 * r).angle().to_degrees())
                .fold(0.0, f64::max);
        }
    }
    let Some(&first) = index.first() else {
        return 0.0;
    };
    let dir = |i: usize| {
        let b = &log.b_nt[i];
        let v = (0..4).fold(Vector3::zeros(), |a, f| a + Vector3::from(b[f]));
        v.normalize()
    };
    let d0 = dir(first);
    index
        .iter()
        .map(|&i| d0.dot(&dir(i)).clamp(-1.0, 1.0).acos().to_degrees())
        .fold(0.0, f64::max)
}

/// White noise of one component (the mean over the six), nT/m.
fn white_noise_nt_m(g: &[[f64; 6]], index: &[usize]) -> f64 {
    let mut noise = super::WhiteNoise::default();
    for (&i, row) in index.iter().zip(g) {
        noise.push(i, *row);
    }
    noise
        .per_component()
        .map_or(1.0, |n| n.iter().sum::<f64>() / 6.0)
}

/// The inverses of stage 1's maps `C_v` (rows: the m.static rows of baseline v's components);
/// `None` when one is singular (no real stage 1 gives that).
fn stage1_inverse(stage1: &CoefficientFile) -> Option<[Matrix3<f64>; 2]> {
    let [x, z] = [0, 1].map(|v| {
        let rows: Vec<[f64; 3]> = Component::ALL[3 * v..3 * v + 3]
            .iter()
            .map(|c| stage1.components.get(*c).m.static_row)
            .collect();
        Matrix3::from_fn(|r, c| rows[r][c]).try_inverse()
    });
    Some([x?, z?])
}

/// Gathers the usable ground samples: stage-1 components of every sample that has them and,
/// where the attitude is valid, the reference fluxgates moved to the centre.
pub fn collect_samples(
    log: &Log,
    stage1: &CoefficientFile,
    corrector: &Corrector,
) -> Result<GroundSamples, FitError> {
    let half = corrector.margin().max(1);
    let baselines = stage1.baselines();
    let mut out = GroundSamples {
        stage1_inverse: stage1_inverse(stage1).ok_or(
            "the stage-1 coefficients map one fluxgate onto the other with a singular matrix",
        )?,
        ..GroundSamples::default()
    };
    let dt = 1.0 / log.sample_rate_hz;
    for seg in &log.segments {
        if seg.len() <= 2 * half {
            continue;
        }
        let samples = &log.b_nt[seg.clone()];
        for k in half..seg.len() - half {
            let i = seg.start + k;
            let g = corrector.unscaled_components(samples, k);
            out.index.push(i);
            out.t_s.push(log.t_s[i]);
            out.g_mid.push(g);
            let Some(Some(att)) = log.attitude_deg.as_ref().map(|a| a[i]) else {
                continue;
            };
            let b = &samples[k];
            let centred = [(0, 0, baselines.x_m), (1, 3, baselines.z_m)].map(|(n, base, d)| {
                Vector3::new(b[n][0], b[n][1], b[n][2])
                    - Vector3::new(g[base], g[base + 1], g[base + 2]) * (d / 2.0)
            });
            let rate = [0, 1].map(|n| {
                let (a, c) = (samples[k - 1][n], samples[k + 1][n]);
                Vector3::new(c[0] - a[0], c[1] - a[1], c[2] - a[2]) / (2.0 * dt)
            });
            out.frame.push(FrameSample {
                sample: out.g_mid.len() - 1,
                t_s: log.t_s[i],
                centred_nt: centred,
                rate_nt_s: rate,
                nav_from_body: rotation(&att),
            });
        }
    }
    out.noise_nt_m = white_noise_nt_m(&out.g_mid, &out.index);
    Ok(out)
}

/// Steps of stage 2 on the progress bar: this function takes the first three, the caller the
/// last (the ground model, [`crate::solve::calibrate`]).
pub const STEPS: u64 = 4;

/// Stage 2's step `k` of [`STEPS`] begins: the bar shows the ones done, the words this one.
fn step(progress: &dyn Progress, k: u64, what: &str) {
    progress.step(
        &format!("stage 2, step {k} of {STEPS}: {what}"),
        STEPS,
        k - 1,
    );
}

/// What the ground samples measured before any fit: the mean `C_T` and its spread, and how far
/// the instrument turned.
struct Gate {
    c_bar: f64,
    spread_before: f64,
    rotation_deg: f64,
}

/// The ground samples, refused when there are too few, the field is too uniform or the
/// instrument hardly turned.
fn gated_samples(
    log: &Log,
    stage1: &CoefficientFile,
    corrector: &Corrector,
    settings: &Settings,
) -> Result<(GroundSamples, Gate), SolveError> {
    let where_ = log.source.display();
    if (log.sample_rate_hz / stage1.sample_rate_hz - 1.0).abs() > 0.01 {
        return Err(SolveError::Unsolvable(format!(
            "{where_} is sampled at {:.3} Hz but the flight at {:.3} Hz; the derivative terms need the same rate",
            log.sample_rate_hz, stage1.sample_rate_hz
        )));
    }
    let samples =
        collect_samples(log, stage1, corrector).map_err(|e| SolveError::fit(&where_, e))?;
    let n = samples.g_mid.len();
    if n < settings.min_samples {
        return Err(SolveError::Unsolvable(format!(
            "too few ground samples in {where_}: {n} usable, at least {} needed",
            settings.min_samples
        )));
    }
    let ct_before: Vec<f64> = samples.g_mid.iter().map(geometry::ct).collect();
    let (c_bar, spread_before) = mean_and_std(&ct_before);
    if c_bar < settings.min_ct_nt_m {
        return Err(SolveError::Unsolvable(format!(
            "the ground field in {where_} is too uniform: mean C_T is {c_bar:.1} nT/m, at least {:.0} nT/m is needed; rotate the instrument closer to a magnetic source",
            settings.min_ct_nt_m
        )));
    }
    let rotation_deg = rotation_range_deg(log, &samples.index, samples.frame.len());
    if rotation_deg < settings.min_rotation_deg {
        return Err(SolveError::Unsolvable(format!(
            "too little rotation in {where_}: the instrument turned by at most {rotation_deg:.1} degrees (at least {:.0} needed); turn it through all orientations about its centre",
            settings.min_rotation_deg
        )));
    }
    let gate = Gate {
        c_bar,
        spread_before,
        rotation_deg,
    };
    Ok((samples, gate))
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
            let maps = full_tensor::Mixing::from_scales(&chosen.p).matrices();
            g.iter()
                .map(|row| invariant::correct(&maps, &fit.beta, row))
                .collect()
        }
        (None, None) => g.to_vec(),
    }
}

/// RMS of the curl `g_zx - g_xz` over the rows.
fn curl_rms(rows: &[[f64; 6]]) -> f64 {
    let sum: f64 = rows.iter().map(|row| (row[ZX] - row[XZ]).powi(2)).sum();
    (sum / rows.len().max(1) as f64).sqrt()
}

/// Runs stage 2 on a ground log with the stage-1 coefficients (their scales are ignored).
pub fn solve(
    log: &Log,
    stage1: &CoefficientFile,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Stage2, SolveError> {
    let corrector = Corrector::new(stage1)?;
    step(progress, 1, "the ground samples");
    let (samples, gate) = gated_samples(log, stage1, &corrector, settings)?;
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
    let mut fits = Fits::run(log, &samples, &given, settings)?;
    step(progress, 3, "the scales and their uncertainties");
    let tolerance_scale = tolerance_scale(settings);
    let invariant_scales = invariant_scales(
        fits.invariant.as_ref(),
        &samples,
        tolerance_scale.sigma,
        given.baseline_sigma,
    );
    let source = ScaleSource {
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
        .map_err(|e| SolveError::fit(log.source.display(), e))?;
    let after = corrected(&fits, &chosen, &samples.g_mid);
    let ct_after: Vec<f64> = after.iter().map(geometry::ct).collect();
    step(progress, STEPS, "the ground model");
    let (termination, evaluations) = fits
        .invariant
        .as_ref()
        .map_or(("linear".to_string(), 0), |f| {
            (f.termination.clone(), f.evaluations)
        });
    Ok(Stage2 {
        p: chosen.p,
        report: Report {
            scale_source: chosen.source,
            total_field_nt: given.total_field_nt,
            samples_used: samples.g_mid.len(),
            attitude_samples: samples.frame.len(),
            ct_mean_nt_m: gate.c_bar,
            ct_spread_before_nt_m: gate.spread_before,
            ct_spread_after_nt_m: mean_and_std(&ct_after).1,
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
