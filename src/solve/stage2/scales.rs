//! Where stage 2's scales come from: the reference fluxgates against the AHRS, the invariant
//! fit, the total field through the ellipsoids, or the fluxgates' tolerance; the choice among
//! them, and the offset change the chosen fit gives.

use super::*;

/// Fewest samples with a valid attitude for the frame fit.
pub const MIN_ATTITUDE_SAMPLES: usize = 400;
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

/// The full-tensor mixing from the reference fluxgates fitted against the attitude, and how its
/// common scale was fixed.
pub(super) fn ahrs_model(
    samples: &GroundSamples,
    total_field_nt: Option<f64>,
    f_sigma: f64,
    baseline_sigma: f64,
    settings: &Settings,
) -> Result<(MixingFit, CommonScale), AhrsFailure> {
    let scale = match total_field_nt {
        Some(f) => frame::Scale::TotalField(f),
        None => frame::Scale::FluxgateTolerance {
            stage1_inverse: samples.stage1_inverse,
        },
    };
    let fit = frame::fit(&samples.frame, scale).map_err(|why| {
        AhrsFailure::Unusable(format!("the attitude could not fix the frame ({why})").into())
    })?;
    if fit.attitude_noise_deg.is_nan() || fit.attitude_noise_deg > MAX_ATTITUDE_NOISE_DEG {
        return Err(AhrsFailure::Unusable(format!(
            "the attitude disagrees with the fluxgates by {:.1} degrees rms (an AHRS not fixed to the gradiometer, or not working?) and is not used",
            fit.attitude_noise_deg
        ).into()));
    }
    if !fit
        .matrix
        .as_flattened()
        .iter()
        .flatten()
        .all(|v| v.is_finite())
    {
        return Err(AhrsFailure::Unusable(
            "the fit of the reference fluxgates against the attitude gave no number".into(),
        ));
    }
    let deviation = [0, 1]
        .iter()
        .map(|&n| (fit.a(n) - Matrix3::identity()).abs().max())
        .fold(0.0, f64::max);
    if deviation.is_nan() || deviation > MAX_FRAME_DEVIATION {
        return Err(AhrsFailure::Unusable(format!(
            "the AHRS's axes are not the gradiometer's (a reference fluxgate's matrix against them is {:.0} % off the identity, as if the AHRS were mounted turned by some {:.0} degrees; SPEC.md takes the AHRS body frame as the instrument frame) and the attitude is not used",
            100.0 * deviation,
            deviation.to_degrees()
        ).into()));
    }
    let common = match total_field_nt {
        Some(f) => {
            let mean = frame::mean_axis_scale(&[fit.a(0), fit.a(1)], &samples.stage1_inverse).0;
            check_total_field(f, f_sigma, mean, settings).map_err(AhrsFailure::Refuse)?
        }
        None => tolerance_scale(settings),
    };
    let mixing = full_tensor::from_frame(samples, fit, common.sigma.hypot(baseline_sigma))
        .map_err(AhrsFailure::Unusable)?;
    Ok((mixing, common))
}

/// The common scale from the fluxgates' tolerance: the mean of twelve axis scales is 1.
pub(super) fn tolerance_scale(settings: &Settings) -> CommonScale {
    CommonScale {
        source: "fluxgate-tolerance",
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
        .map(|fluxgate| absolute::fluxgate_scales(&b, fluxgate, f))
        .into_iter()
        .collect()
}

/// The scale-only model's exported scales and where they come from.
pub(super) struct Chosen {
    pub(super) source: &'static str,
    pub(super) p: [f64; 6],
    pub(super) scales: Vec<Scale>,
    pub(super) offset_change: Vec<OffsetChange>,
    pub(super) common_scale: CommonScale,
    pub(super) reference_fluxgates: Vec<FluxgateScales>,
}

/// What the scale-only model can take its scales from, best first: the AHRS model's diagonal,
/// the total-field ellipsoids, the invariant fit with the fluxgates' tolerance.
pub(super) struct ScaleSource<'a> {
    pub(super) ahrs: Option<&'a (MixingFit, CommonScale)>,
    pub(super) invariant: Option<&'a InvariantFit>,
    pub(super) invariant_scales: &'a [Scale],
    pub(super) ellipsoids: Option<Result<Vec<FluxgateScales>, FitError>>,
    pub(super) total_field_nt: Option<f64>,
    pub(super) f_sigma: f64,
    pub(super) baseline_sigma: f64,
    pub(super) tolerance_scale: CommonScale,
}

impl ScaleSource<'_> {
    pub(super) fn choose(
        self,
        samples: &GroundSamples,
        settings: &Settings,
        warnings: &mut Vec<String>,
    ) -> Result<Chosen, FitError> {
        let invariant_offsets = self.invariant.map(|f| {
            let p: [f64; 6] = std::array::from_fn(|i| self.invariant_scales[i].p);
            offset_changes(f, &p)
        });
        if let Some((m, common_scale)) = self.ahrs {
            let p = m.mixing.diagonal();
            let sd = m.sigma.diagonal();
            let common_scale = common_scale.clone();
            // The invariant fit as the cross-check: the same scales up to one common factor.
            if !self.invariant_scales.is_empty() {
                let ratios: Vec<f64> = p
                    .iter()
                    .zip(self.invariant_scales)
                    .map(|(a, b)| a / b.p)
                    .collect();
                let (mean, _) = mean_and_std(&ratios);
                if let Some((i, _)) = ratios.iter().enumerate().find(|(i, r)| {
                    let s = &self.invariant_scales[*i];
                    ((*r / mean) - 1.0).abs() > 4.0 * (s.sigma / s.p).hypot(sd[*i] / p[*i])
                }) {
                    warnings.push(format!(
                        "the invariant fit disagrees with the attitude's scale of {} by {:.2} % beyond a common factor (more than four sigma): check that the rotation stayed about one point",
                        Component::ALL[i].name(),
                        100.0 * (ratios[i] / mean - 1.0)
                    ));
                }
            }
            return Ok(Chosen {
                source: "AHRS",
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
                common_scale,
                reference_fluxgates: Vec::new(),
            });
        }
        let fit = self
            .invariant
            .expect("without the AHRS model the invariant fit succeeded");
        let relative: [f64; 6] = std::array::from_fn(|i| fit.q[i]);
        let invariant_p: [f64; 6] = std::array::from_fn(|i| self.invariant_scales[i].p);
        let invariant_offsets = invariant_offsets.expect("the invariant fit succeeded");
        match (self.total_field_nt, self.ellipsoids) {
            (Some(f), Some(Ok(refs))) => {
                let p = total_field_scales(&refs);
                let common = check_total_field(
                    f,
                    self.f_sigma,
                    mean_axis_scale_of_scales(&p, &samples.stage1_inverse),
                    settings,
                )?;
                let ratios: Vec<f64> = p.iter().zip(&relative).map(|(a, b)| a / b).collect();
                let (mean, spread) = mean_and_std(&ratios);
                let worst_rel = (0..6).map(|i| fit.sigma(i) / fit.q[i]).fold(0.0, f64::max);
                if spread > 0.003_f64.max(3.0 * worst_rel) {
                    warnings.push(format!(
                        "the total-field scales and the invariant fit disagree by {:.2} % (beyond a common factor {mean:.4}): check that the rotation stayed about one point",
                        100.0 * spread
                    ));
                }
                let scales = Component::ALL
                    .iter()
                    .map(|c| {
                        let r = &refs[c.pair().0];
                        let i = c.index();
                        // The field is not uniform over the 5 cm sphere the fluxgate sweeps,
                        // which bends the ellipsoid (in simulation the error stays within
                        // three times the residual over the field).
                        let rel = common
                            .sigma
                            .hypot(3.0 * r.residual_rms_nt / f)
                            .hypot(AXIS_ANGLE_FLOOR)
                            .hypot(self.baseline_sigma);
                        Scale {
                            component: *c,
                            p: p[i],
                            sigma: p[i] * rel,
                        }
                    })
                    .collect();
                Ok(Chosen {
                    source: "total-field",
                    p,
                    scales,
                    offset_change: offset_changes(fit, &p),
                    common_scale: common,
                    reference_fluxgates: refs,
                })
            }
            (f, ellipsoids) => {
                match (f, ellipsoids) {
                    (Some(f), Some(Err(reason))) => warnings.push(format!(
                        "the total field {f} nT is known but {reason}: the common scale comes from the fluxgates' tolerance"
                    )),
                    _ => warnings.push(format!(
                        "absolute scale not fixed by a total-field reading: taken from the fluxgates' tolerance (their twelve axis scales average 1 within {:.2} %, which is in every sigma); give the total field at the rotation point to fix it",
                        100.0 * self.tolerance_scale.sigma
                    )),
                }
                Ok(Chosen {
                    source: "invariant",
                    p: invariant_p,
                    scales: self.invariant_scales.to_vec(),
                    offset_change: invariant_offsets,
                    common_scale: self.tolerance_scale,
                    reference_fluxgates: Vec::new(),
                })
            }
        }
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
                    .hypot(full_tensor::OFFSET_MODEL_SHARE * fit.ct_spread_nt_m),
            }
        })
        .collect()
}
