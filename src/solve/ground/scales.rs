//! Where stage 2's scales come from: the fits, run side by side ([`Fits`]: the reference
//! fluxgates against the AHRS, the invariant fit, the total field through the ellipsoids), the
//! fluxgates' tolerance, the choice among them, and the offset change the chosen fit gives.

use nalgebra::{Matrix3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::attitude;
use super::ellipsoid::{self, FluxgateScales};
use super::invariant::{self, InvariantFit, Model};
use super::mixing::{self, MixingFit, OffsetChange};
use super::samples::{GroundSamples, MIN_ATTITUDE_SAMPLES};
use super::settings::Settings;
use crate::coefficients::CoefficientFile;
use crate::geometry::Component;
use crate::log::Log;
use crate::solve::error::{FitError, SolveError};
use crate::solve::statistics::mean_and_std;
use crate::solve::warning::Warning;

/// One fitted scale factor.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Scale {
    pub component: Component,
    pub p: f64,
    /// One-sigma uncertainty of p, the common scale's included.
    pub sigma: f64,
}

/// How the common scale of the gradients was fixed and how well.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct CommonScale {
    pub source: CommonScaleSource,
    /// Relative one-sigma uncertainty of the common scale: the field's or the tolerance's, and
    /// the baselines'.
    pub sigma: f64,
    /// The total field the fluxgates imply if their mean axis scale is 1, nT, with its sd.
    pub implied_total_field_nt: Option<f64>,
    pub implied_total_field_sigma_nt: Option<f64>,
}

/// An AHRS that disagrees with the fluxgates by more than this (rms, degrees) is not used.
pub(super) const MAX_ATTITUDE_NOISE_DEG: f64 = 3.0;

/// Why the AHRS model was not made.
#[derive(Debug)]
pub(super) enum AhrsFailure {
    /// The attitude cannot be used (warning; the invariants take over).
    Unusable(FitError),
    /// The data contradict something the operator gave (an error whatever the model).
    Refuse(FitError),
}

/// Largest difference of a reference fluxgate's fitted matrix from the identity that is still
/// an instrument whose AHRS is mounted with its axes (SPEC.md section 1): a fluxgate is within
/// a degree and a percent or so.
pub(super) const MAX_FRAME_DEVIATION: f64 = 0.05;

/// The reference fluxgates fitted against the attitude, when the attitude can be used: it
/// agrees with the fluxgates within [`MAX_ATTITUDE_NOISE_DEG`] and its axes are the
/// gradiometer's (within [`MAX_FRAME_DEVIATION`]).
pub(super) fn attitude_fit(
    samples: &GroundSamples,
    total_field_nt: Option<f64>,
) -> Result<attitude::FrameFit, FitError> {
    let scale = match total_field_nt {
        Some(f) => attitude::Gauge::TotalField(f),
        None => attitude::Gauge::FluxgateTolerance {
            stage1_inverse: samples.stage1_inverse,
        },
    };
    let fit = attitude::fit_frame(&samples.frame, scale)
        .map_err(|why| FitError::from(format!("the attitude could not fix the frame ({why})")))?;
    if fit.attitude_noise_deg.is_nan() || fit.attitude_noise_deg > MAX_ATTITUDE_NOISE_DEG {
        return Err(format!(
            "the attitude disagrees with the fluxgates by {:.1} degrees rms (an AHRS not fixed to the gradiometer, or not working?) and is not used",
            fit.attitude_noise_deg
        ).into());
    }
    if !fit
        .matrix
        .as_flattened()
        .iter()
        .flatten()
        .all(|v| v.is_finite())
    {
        return Err(
            "the fit of the reference fluxgates against the attitude gave no number".into(),
        );
    }
    let deviation = [0, 1]
        .iter()
        .map(|&n| (fit.a(n) - Matrix3::identity()).abs().max())
        .fold(0.0, f64::max);
    if deviation.is_nan() || deviation > MAX_FRAME_DEVIATION {
        return Err(format!(
            "the AHRS's axes are not the gradiometer's (a reference fluxgate's matrix against them is {:.0} % off the identity, as if the AHRS were mounted turned by some {:.0} degrees; SPEC.md takes the AHRS body frame as the instrument frame) and the attitude is not used",
            100.0 * deviation,
            deviation.to_degrees()
        ).into());
    }
    Ok(fit)
}

/// The full-tensor mixing from the reference fluxgates fitted against the attitude, and how its
/// common scale was fixed.
pub(super) fn ahrs_model(
    samples: &GroundSamples,
    total_field_nt: Option<f64>,
    f_sigma: f64,
    baseline_sigma: f64,
    settings: &Settings,
) -> Result<(MixingFit, CommonScale), AhrsFailure> {
    let fit = attitude_fit(samples, total_field_nt).map_err(AhrsFailure::Unusable)?;
    let common = match total_field_nt {
        Some(f) => {
            let mean = attitude::mean_axis_scale(&[fit.a(0), fit.a(1)], &samples.stage1_inverse).0;
            common_scale_from_total_field(f, f_sigma, mean, settings)
                .map_err(AhrsFailure::Refuse)?
        }
        None => tolerance_scale(settings),
    };
    let mixing = mixing::from_frame(samples, fit, common.sigma.hypot(baseline_sigma))
        .map_err(AhrsFailure::Unusable)?;
    Ok((mixing, common))
}

/// What the operator and the instrument give the scales: the total field (if read), its
/// uncertainty, and the baselines' share of the scales' uncertainty.
pub(super) struct Given {
    pub(super) total_field_nt: Option<f64>,
    pub(super) f_sigma: f64,
    pub(super) baseline_sigma: f64,
}

/// The fits the scales can come from, and what was said of those that failed.
pub(super) struct Fits {
    /// The AHRS model (with attitude).
    pub(super) ahrs: Option<(MixingFit, CommonScale)>,
    /// The invariant fit (without attitude it is the scales' source, with it the cross-check).
    pub(super) invariant: Option<InvariantFit>,
    /// The reference fluxgates' ellipsoids (a total field, no AHRS model).
    pub(super) ellipsoids: Option<Result<Vec<FluxgateScales>, FitError>>,
    pub(super) warnings: Vec<Warning>,
}

impl Fits {
    /// Runs the AHRS model, the invariant fit and the ellipsoids side by side (they are
    /// independent); a failure the others make up for becomes a warning.
    pub(super) fn run(
        log: &Log,
        samples: &GroundSamples,
        given: &Given,
        settings: &Settings,
    ) -> Result<Fits, SolveError> {
        let use_attitude = samples.frame.len() >= MIN_ATTITUDE_SAMPLES;
        let noise = samples.noise_nt_m;
        let (ahrs, fitted, ellipsoids) = std::thread::scope(|scope| {
            let ahrs = use_attitude.then(|| {
                std::thread::Builder::new()
                    .name("frame-fit".into())
                    .spawn_scoped(scope, move || {
                        let Given {
                            total_field_nt,
                            f_sigma,
                            baseline_sigma,
                        } = *given;
                        ahrs_model(samples, total_field_nt, f_sigma, baseline_sigma, settings)
                    })
                    .expect("spawning a worker thread")
            });
            let ellipsoids = given
                .total_field_nt
                .filter(|_| !use_attitude)
                .map(|f| ellipsoid_scales(log, samples, f));
            let fitted = invariant::fit_invariants(
                &Model::Scales,
                &invariant::Samples {
                    g_mid: &samples.g_mid,
                    t_s: &samples.t_s,
                    noise_floor_nt_m: Some(noise),
                },
                settings.curl_weight,
                noise,
            );
            let ahrs = ahrs.map(|h| h.join().expect("the frame fit does not panic"));
            (ahrs, fitted, ellipsoids)
        });
        let where_ = log.source.display();
        let mut warnings = Vec::new();
        if samples.frame.is_empty() {
            warnings.push(Warning::NoAttitude);
        } else if !use_attitude {
            warnings.push(Warning::FewAttitude {
                samples: samples.frame.len(),
                needed: MIN_ATTITUDE_SAMPLES,
            });
        }
        let ahrs = match ahrs {
            None => None,
            Some(Ok(m)) => Some(m),
            Some(Err(AhrsFailure::Refuse(why))) => {
                return Err(SolveError::failed_fit(&where_, why));
            }
            Some(Err(AhrsFailure::Unusable(why))) => {
                warnings.push(Warning::AttitudeUnusable {
                    why: why.to_string(),
                });
                None
            }
        };
        // Without the AHRS model, the total field fixes the scales through the ellipsoids.
        let ellipsoids = match (ellipsoids, &ahrs, given.total_field_nt) {
            (None, None, Some(f)) => Some(ellipsoid_scales(log, samples, f)),
            (e, _, _) => e,
        };
        let invariant = match (fitted, &ahrs) {
            (Ok(f), _) => Some(f),
            (Err(reason), None) => return Err(SolveError::failed_fit(&where_, reason)),
            (Err(reason), Some(_)) => {
                warnings.push(Warning::NoInvariantCheck {
                    why: reason.to_string(),
                });
                None
            }
        };
        Ok(Fits {
            ahrs,
            invariant,
            ellipsoids,
            warnings,
        })
    }
}

/// The invariant fit's scales, absolute through the fluxgates' tolerance (relative sd
/// `tolerance_sigma`) and the baselines'.
pub(super) fn invariant_scales(
    invariant: Option<&InvariantFit>,
    samples: &GroundSamples,
    tolerance_sigma: f64,
    baseline_sigma: f64,
) -> Vec<Scale> {
    let Some(fit) = invariant else {
        return Vec::new();
    };
    let relative: [f64; 6] = std::array::from_fn(|i| fit.q[i]);
    let factor = mean_axis_scale_of_scales(&relative, &samples.stage1_inverse);
    Component::ALL
        .iter()
        .map(|c| {
            let i = c.index();
            let p = relative[i] * factor;
            let rel = (fit.sigma(i) / fit.q[i])
                .hypot(tolerance_sigma)
                .hypot(baseline_sigma);
            Scale {
                component: *c,
                p,
                sigma: p * rel,
            }
        })
        .collect()
}

/// The mean axis scale of the four fluxgates implied by the scale-only model's p (the
/// reference fluxgates' axes are `1 / p`; fluxgates 2 and 3 follow through stage 1's maps).
pub(super) fn mean_axis_scale_of_scales(p: &[f64; 6], stage1_inverse: &[Matrix3<f64>; 2]) -> f64 {
    let a = [0, 1].map(|v| {
        Matrix3::from_diagonal(&Vector3::new(
            1.0 / p[3 * v],
            1.0 / p[3 * v + 1],
            1.0 / p[3 * v + 2],
        ))
    });
    super::attitude::mean_axis_scale(&a, stage1_inverse).0
}

/// The total field's effective one-sigma uncertainty, nT: the reading's and where it was taken.
pub fn total_field_sigma_nt(settings: &Settings, ct_nt_m: f64) -> f64 {
    settings
        .total_field_sigma_nt
        .hypot(ct_nt_m * settings.total_field_position_sd_m)
}

/// Relative sd of the gradients' common scale from the baselines.
pub fn baseline_scale_sigma(settings: &Settings, stage1: &CoefficientFile) -> f64 {
    baselines_sigma(settings, stage1.baselines())
}

fn baselines_sigma(settings: &Settings, b: crate::geometry::Baselines) -> f64 {
    0.5 * (settings.baseline_sd_m / b.x_m).hypot(settings.baseline_sd_m / b.z_m)
}

/// The relative sd every p carries from the common scale, as the stage computes it: the total
/// field's (when one is given; at a site of gradient `ct_nt_m`) or the fluxgates' tolerance,
/// and the baselines'. What a rotation cannot make smaller, for the guide's prediction.
pub fn common_scale_sigma(
    settings: &Settings,
    baselines: crate::geometry::Baselines,
    total_field_nt: Option<f64>,
    ct_nt_m: f64,
) -> f64 {
    let source = match total_field_nt {
        Some(f) => total_field_sigma_nt(settings, ct_nt_m) / f,
        None => tolerance_scale(settings).sigma,
    };
    source.hypot(baselines_sigma(settings, baselines))
}

/// Checks the operator's total field against the fluxgates: with their mean axis scale
/// `mean_axis_scale` fitted at that field (readings are scale times field, so it goes as
/// `1 / f`), the field at which their mean axis scale is 1 is `f * mean_axis_scale`, which
/// must agree within what the fluxgates' tolerance and the reading allow.
pub fn common_scale_from_total_field(
    f: f64,
    f_sigma: f64,
    mean_axis_scale: f64,
    settings: &Settings,
) -> Result<CommonScale, FitError> {
    let implied = f * mean_axis_scale;
    let tolerance = settings.fluxgate_scale_sd / 12f64.sqrt();
    let sd = implied * tolerance.hypot(f_sigma / f);
    if (implied - f).abs() > 5.0 * sd {
        return Err(format!(
            "the total field given, {f:.1} nT, disagrees with the fluxgates: with their axis scales within {:.2} % of 1 they imply {implied:.0} +- {sd:.0} nT at the rotation point; check the reading (a digit dropped or swapped?) or give none",
            100.0 * settings.fluxgate_scale_sd
        ).into());
    }
    Ok(CommonScale {
        source: CommonScaleSource::TotalField,
        sigma: f_sigma / f,
        implied_total_field_nt: Some(implied),
        implied_total_field_sigma_nt: Some(sd),
    })
}

/// The six p from the reference fluxgates' axis scales: `p_uv = 1 / scale of axis u of n`.
pub(super) fn total_field_scales(refs: &[FluxgateScales]) -> [f64; 6] {
    Component::ALL.map(|c| 1.0 / refs[c.pair().0].scale[c.field_axis()])
}

/// Relative scale uncertainty no total-field ellipsoid fit goes below: the row norm differs
/// from the diagonal term by the axis's misalignment (1 - cos 0.8 deg = 1e-4).
pub(super) const AXIS_ANGLE_FLOOR: f64 = 1e-4;

/// The common scale from the fluxgates' tolerance: the mean of twelve axis scales is 1.
pub(super) fn tolerance_scale(settings: &Settings) -> CommonScale {
    CommonScale {
        source: CommonScaleSource::FluxgateTolerance,
        sigma: settings.fluxgate_scale_sd / 12f64.sqrt(),
        implied_total_field_nt: None,
        implied_total_field_sigma_nt: None,
    }
}

/// The reference fluxgates' axis scales from their ellipsoids at the total field `f`.
pub(super) fn ellipsoid_scales(
    log: &Log,
    samples: &GroundSamples,
    f: f64,
) -> Result<Vec<FluxgateScales>, FitError> {
    let b: Vec<_> = samples.index.iter().map(|&i| log.b_nt[i]).collect();
    [0, 1]
        .map(|fluxgate| ellipsoid::fluxgate_scales(&b, fluxgate, f))
        .into_iter()
        .collect()
}

/// Where the scale-only model's scales come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum ScaleSource {
    /// The diagonal of the mixing fitted against the attitude.
    #[serde(rename = "AHRS")]
    Ahrs,
    /// Each reference axis's scale from its ellipsoid at the operator's total field.
    #[serde(rename = "total-field")]
    TotalField,
    /// The invariant fit, its common scale from the fluxgates' tolerance.
    #[serde(rename = "invariant")]
    Invariant,
}

impl ScaleSource {
    /// The name written in the file.
    pub fn name(self) -> &'static str {
        match self {
            ScaleSource::Ahrs => "AHRS",
            ScaleSource::TotalField => "total-field",
            ScaleSource::Invariant => "invariant",
        }
    }
}

/// What fixes the common scale of the gradients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum CommonScaleSource {
    /// The operator's total-field reading.
    #[serde(rename = "total-field")]
    TotalField,
    /// The fluxgates' tolerance: their mean axis scale is 1.
    #[serde(rename = "fluxgate-tolerance")]
    FluxgateTolerance,
}

/// The scale-only model's exported scales and where they come from.
pub(super) struct Chosen {
    pub(super) source: ScaleSource,
    pub(super) p: [f64; 6],
    pub(super) scales: Vec<Scale>,
    pub(super) offset_change: Vec<OffsetChange>,
    pub(super) common_scale: CommonScale,
    pub(super) reference_fluxgates: Vec<FluxgateScales>,
}

/// What the scale-only model can take its scales from, best first: the AHRS model's diagonal,
/// the total-field ellipsoids, the invariant fit with the fluxgates' tolerance.
pub(super) struct Candidates<'a> {
    pub(super) ahrs: Option<&'a (MixingFit, CommonScale)>,
    pub(super) invariant: Option<&'a InvariantFit>,
    pub(super) invariant_scales: &'a [Scale],
    pub(super) ellipsoids: Option<Result<Vec<FluxgateScales>, FitError>>,
    pub(super) total_field_nt: Option<f64>,
    pub(super) f_sigma: f64,
    pub(super) baseline_sigma: f64,
    pub(super) tolerance_scale: CommonScale,
}

/// The component whose AHRS scale `p` (sd `sd`) departs from the invariant fit's beyond one
/// common factor by more than four sigma, with the departure (relative): the invariant fit
/// as the AHRS model's cross-check.
fn ahrs_against_invariant(
    p: &[f64; 6],
    sd: &[f64; 6],
    invariant: &[Scale],
) -> Option<(Component, f64)> {
    if invariant.is_empty() {
        return None;
    }
    let ratios: Vec<f64> = p.iter().zip(invariant).map(|(a, b)| a / b.p).collect();
    let (mean, _) = mean_and_std(&ratios);
    ratios.iter().enumerate().find_map(|(i, r)| {
        let s = &invariant[i];
        let departure = r / mean - 1.0;
        (departure.abs() > 4.0 * (s.sigma / s.p).hypot(sd[i] / p[i]))
            .then_some((Component::ALL[i], departure))
    })
}

/// The spread of the total-field scales `p` over the invariant fit's relative ones
/// (`relative`, their worst relative sigma `worst_relative`) beyond one common factor, with
/// that factor, when it is more than 0.3 % and three sigma.
fn total_field_against_invariant(
    p: &[f64; 6],
    relative: &[f64; 6],
    worst_relative: f64,
) -> Option<(f64, f64)> {
    let ratios: Vec<f64> = p.iter().zip(relative).map(|(a, b)| a / b).collect();
    let (mean, spread) = mean_and_std(&ratios);
    (spread > 0.003_f64.max(3.0 * worst_relative)).then_some((spread, mean))
}

impl Candidates<'_> {
    /// The best source the fits allow, with what the others say against it as warnings.
    pub(super) fn choose(
        self,
        samples: &GroundSamples,
        settings: &Settings,
        warnings: &mut Vec<Warning>,
    ) -> Result<Chosen, FitError> {
        if let Some((m, common_scale)) = self.ahrs {
            return Ok(self.ahrs_diagonal(m, common_scale, warnings));
        }
        let fit = self
            .invariant
            .expect("without the AHRS model the invariant fit succeeded");
        match (self.total_field_nt, self.ellipsoids) {
            (Some(f), Some(Ok(refs))) => {
                let p = total_field_scales(&refs);
                let mean_axis_scale = mean_axis_scale_of_scales(&p, &samples.stage1_inverse);
                let common =
                    common_scale_from_total_field(f, self.f_sigma, mean_axis_scale, settings)?;
                Ok(total_field_axes(
                    fit,
                    p,
                    refs,
                    common,
                    f,
                    self.baseline_sigma,
                    warnings,
                ))
            }
            (f, ellipsoids) => {
                warnings.push(match (f, ellipsoids) {
                    (Some(f), Some(Err(reason))) => Warning::TotalFieldUnusable {
                        total_field_nt: f,
                        why: reason.to_string(),
                    },
                    _ => Warning::NoTotalField {
                        tolerance_sd: self.tolerance_scale.sigma,
                    },
                });
                let p: [f64; 6] = std::array::from_fn(|i| self.invariant_scales[i].p);
                Ok(Chosen {
                    source: ScaleSource::Invariant,
                    p,
                    scales: self.invariant_scales.to_vec(),
                    offset_change: offset_changes(fit, &p),
                    common_scale: self.tolerance_scale,
                    reference_fluxgates: Vec::new(),
                })
            }
        }
    }

    /// The AHRS model's diagonal, cross-checked against the invariant fit.
    fn ahrs_diagonal(
        &self,
        m: &MixingFit,
        common_scale: &CommonScale,
        warnings: &mut Vec<Warning>,
    ) -> Chosen {
        let p = m.mixing.diagonal();
        let sd = m.sigma.diagonal();
        if let Some((c, departure)) = ahrs_against_invariant(&p, &sd, self.invariant_scales) {
            warnings.push(Warning::InvariantAgainstAttitude {
                component: c,
                departure,
            });
        }
        Chosen {
            source: ScaleSource::Ahrs,
            p,
            scales: Component::ALL
                .iter()
                .map(|c| Scale {
                    component: *c,
                    p: p[c.index()],
                    sigma: sd[c.index()],
                })
                .collect(),
            offset_change: m.offset_change.clone(),
            common_scale: common_scale.clone(),
            reference_fluxgates: Vec::new(),
        }
    }
}

/// The reference axes' scales `p` ([`total_field_scales`] of `refs`, their ellipsoids at the
/// total field `f`; `common`, already checked against the fluxgates), cross-checked against
/// the invariant fit.
fn total_field_axes(
    fit: &InvariantFit,
    p: [f64; 6],
    refs: Vec<FluxgateScales>,
    common: CommonScale,
    f: f64,
    baseline_sigma: f64,
    warnings: &mut Vec<Warning>,
) -> Chosen {
    let relative: [f64; 6] = std::array::from_fn(|i| fit.q[i]);
    let worst_relative = (0..6).map(|i| fit.sigma(i) / fit.q[i]).fold(0.0, f64::max);
    if let Some((spread, mean)) = total_field_against_invariant(&p, &relative, worst_relative) {
        warnings.push(Warning::TotalFieldAgainstInvariant { spread, mean });
    }
    let scales = Component::ALL
        .iter()
        .map(|c| {
            let r = &refs[c.pair().0];
            let i = c.index();
            // The field is not uniform over the 5 cm sphere the fluxgate sweeps, which bends
            // the ellipsoid (in simulation the error stays within three times the residual
            // over the field).
            let rel = common
                .sigma
                .hypot(3.0 * r.residual_rms_nt / f)
                .hypot(AXIS_ANGLE_FLOOR)
                .hypot(baseline_sigma);
            Scale {
                component: *c,
                p: p[i],
                sigma: p[i] * rel,
            }
        })
        .collect();
    Chosen {
        source: ScaleSource::TotalField,
        p,
        scales,
        offset_change: offset_changes(fit, &p),
        common_scale: common,
        reference_fluxgates: refs,
    }
}

/// The fitted offset change in corrected components (`p beta` with the exported p), with its
/// sd.
pub(super) fn offset_changes(fit: &InvariantFit, p: &[f64; 6]) -> Vec<OffsetChange> {
    Component::ALL
        .iter()
        .map(|c| {
            let i = c.index();
            OffsetChange {
                component: *c,
                nt_m: p[i] * fit.beta[i],
                sigma: (p[i] * fit.beta_sigma(i))
                    .hypot(mixing::OFFSET_MODEL_SHARE * fit.ct_spread_nt_m),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scales(p: [f64; 6], relative_sigma: f64) -> Vec<Scale> {
        Component::ALL
            .iter()
            .map(|c| Scale {
                component: *c,
                p: p[c.index()],
                sigma: relative_sigma * p[c.index()],
            })
            .collect()
    }

    #[test]
    fn the_ahrs_scales_agree_with_the_invariant_fit_up_to_one_common_factor() {
        let invariant = scales([1.01, 0.99, 1.0, 1.02, 0.98, 1.0], 1e-3);
        // The same scales, 0.5 % larger all together: no disagreement.
        let p = invariant.iter().map(|s| 1.005 * s.p).collect::<Vec<_>>();
        let p: [f64; 6] = p.try_into().unwrap();
        assert_eq!(ahrs_against_invariant(&p, &[1e-3; 6], &invariant), None);
        // gzx 1 % off beyond the common factor, at sigmas of 0.1 %: named, with its departure.
        let mut off = p;
        off[Component::Gzx.index()] *= 1.01;
        let (c, departure) = ahrs_against_invariant(&off, &[1e-3; 6], &invariant).unwrap();
        assert_eq!(c, Component::Gzx);
        assert!((departure - 0.01 * 5.0 / 6.0).abs() < 1e-3, "{departure}");
        // ... at sigmas of 1 % it is within four of them: not named.
        let loose = scales([1.01, 0.99, 1.0, 1.02, 0.98, 1.0], 1e-2);
        assert_eq!(ahrs_against_invariant(&off, &[1e-2; 6], &loose), None);
        // Without an invariant fit there is nothing to check against.
        assert_eq!(ahrs_against_invariant(&off, &[1e-3; 6], &[]), None);
    }

    #[test]
    fn the_total_field_scales_are_checked_beyond_their_common_factor() {
        let relative = [1.0, 0.99, 1.01, 1.0, 1.02, 0.98];
        let p = relative.map(|q| 0.97 * q);
        assert_eq!(total_field_against_invariant(&p, &relative, 1e-4), None);
        let mut off = p;
        off[0] *= 1.01;
        let (spread, mean) = total_field_against_invariant(&off, &relative, 1e-4).unwrap();
        assert!(spread > 0.003 && (mean - 0.97 * (1.0 + 0.01 / 6.0)).abs() < 1e-6);
        // A loose invariant fit (2 % sigmas) tolerates what it cannot see.
        assert_eq!(total_field_against_invariant(&off, &relative, 2e-2), None);
    }

    #[test]
    fn a_total_field_the_fluxgates_contradict_is_refused_and_one_they_allow_fixes_the_scale() {
        let settings = Settings::default();
        let common = common_scale_from_total_field(50_000.0, 50.0, 1.0005, &settings).unwrap();
        assert_eq!(common.source, CommonScaleSource::TotalField);
        assert!((common.sigma - 1e-3).abs() < 1e-12);
        assert!((common.implied_total_field_nt.unwrap() - 50_025.0).abs() < 1e-6);
        // A digit swapped: 5,000 nT off where the fluxgates allow a few hundred.
        let refused = common_scale_from_total_field(45_000.0, 50.0, 1.1111, &settings);
        assert!(
            refused
                .unwrap_err()
                .to_string()
                .contains("disagrees with the fluxgates")
        );
    }
}
