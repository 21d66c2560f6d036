//! Stage 2, ground rotation (METHOD.md): rotating the instrument changes every component but not
//! the invariant `C_T`. The six scale factors `p_uv` are fitted so that `C_T` of the stage-1
//! components stays at its mean `C_bar` (computed with all p = 1), plus the curl-free residual
//! `p_zx g_zx - p_xz g_xz` at every sample, without which `p_zx` and `p_xz` are not separable.
//! Nonlinear least squares by the levenberg-marquardt crate, from p = 1.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DVector, Dyn, Matrix6, OMatrix, U6, Vector3, Vector6};
use serde::Serialize;

use super::SolveError;
use super::absolute::{self, FluxgateScales};
use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::Corrector;
use crate::geometry::{self, Component};
use crate::log::Log;
use crate::progress::{Cancel, Progress};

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
    /// One-sigma uncertainty of that total field, nT.
    pub total_field_sigma_nt: f64,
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
            ground_model: GroundModel::Auto,
        }
    }
}

/// One fitted scale factor.
#[derive(Debug, Clone, Serialize)]
pub struct Scale {
    pub component: &'static str,
    pub p: f64,
    /// One-sigma uncertainty of p (formal, inflated for correlated residuals).
    pub sigma: f64,
}

/// What stage 2 did and how well.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Where the exported scales come from: `invariant` (the C_T + curl fit, relative scales
    /// only) or `total-field` (each reference axis's scale from the known total field).
    pub scale_source: &'static str,
    /// The total field used, nT, when there was one.
    pub total_field_nt: Option<f64>,
    pub samples_used: usize,
    /// `C_bar`: mean `C_T` with all p = 1, nT/m.
    pub ct_mean_nt_m: f64,
    /// Standard deviation of `C_T` over the rotation with all p = 1, nT/m.
    pub ct_spread_before_nt_m: f64,
    /// ... and with the fitted p.
    pub ct_spread_after_nt_m: f64,
    /// RMS of the curl-free residual `g_zx - g_xz` before and after, nT/m.
    pub curl_rms_before_nt_m: f64,
    pub curl_rms_after_nt_m: f64,
    /// Largest rotation of the instrument from its first orientation, degrees.
    pub rotation_deg: f64,
    /// The exported scales.
    pub scales: Vec<Scale>,
    /// The invariant fit's scales (the same as `scales` when `scale_source` is `invariant`).
    pub invariant_scales: Vec<Scale>,
    /// Axis scales of the reference fluxgates 0 and 1 from the total field, when known.
    pub reference_fluxgates: Vec<FluxgateScales>,
    /// What the user should know (absolute scale unknown, disagreement of the two methods).
    pub warnings: Vec<String>,
    /// Why the optimiser stopped.
    pub termination: String,
    pub evaluations: usize,
}

/// The fitted scales and the report.
#[derive(Debug, Clone)]
pub struct Stage2 {
    pub p: [f64; 6],
    pub report: Report,
    /// The stage-1 components of every ground sample used, for the full-tensor stage.
    pub g_mid: Vec<[f64; 6]>,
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

/// The C_T + curl least-squares problem.
struct Problem<'a> {
    g: &'a [[f64; 6]],
    c_bar: f64,
    w: f64,
    p: Vector6<f64>,
}

/// Relative scale uncertainty no total-field fit goes below (see `solve`).
const AXIS_ANGLE_FLOOR: f64 = 1e-4;

const ZX: usize = 2;
const XZ: usize = 3;

impl Problem<'_> {
    fn scaled(&self, g: &[f64; 6]) -> [f64; 6] {
        let mut s = *g;
        for (v, p) in s.iter_mut().zip(self.p.iter()) {
            *v *= p;
        }
        s
    }
}

impl LeastSquaresProblem<f64, Dyn, U6> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U6>;
    type ParameterStorage = Owned<f64, U6>;

    fn set_params(&mut self, x: &Vector6<f64>) {
        self.p = *x;
    }

    fn params(&self) -> Vector6<f64> {
        self.p
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let n = self.g.len();
        let mut r = DVector::zeros(2 * n);
        for (k, g) in self.g.iter().enumerate() {
            let s = self.scaled(g);
            r[k] = geometry::ct(&s) - self.c_bar;
            r[n + k] = self.w * (s[ZX] - s[XZ]);
        }
        Some(r)
    }

    fn jacobian(&self) -> Option<OMatrix<f64, Dyn, U6>> {
        let n = self.g.len();
        let mut j = OMatrix::<f64, Dyn, U6>::zeros(2 * n);
        let p: [f64; 6] = std::array::from_fn(|i| self.p[i]);
        for (k, g) in self.g.iter().enumerate() {
            let (ct_row, curl_row) = jacobian_rows(g, &p, self.w);
            for i in 0..6 {
                j[(k, i)] = ct_row[i];
                j[(n + k, i)] = curl_row[i];
            }
        }
        Some(j)
    }
}

/// One sample's rows of the stage-2 Jacobian: `d C_T / d p` and `d curl / d p` at `p`, for
/// stage-1 components `g` (also used to predict, while the operator rotates, how well the p
/// will be determined).
pub fn jacobian_rows(g: &[f64; 6], p: &[f64; 6], curl_weight: f64) -> ([f64; 6], [f64; 6]) {
    let s: [f64; 6] = std::array::from_fn(|i| g[i] * p[i]);
    let ct = geometry::ct(&s).max(1e-12);
    let yy = s[0] + s[5]; // -g_yy
    let ct_row = [
        (s[0] + yy) * g[0] / ct,
        2.0 * p[1] * g[1] * g[1] / ct,
        p[2] * g[2] * g[2] / ct,
        p[3] * g[3] * g[3] / ct,
        2.0 * p[4] * g[4] * g[4] / ct,
        (s[5] + yy) * g[5] / ct,
    ];
    let mut curl_row = [0.0; 6];
    curl_row[ZX] = curl_weight * g[ZX];
    curl_row[XZ] = -curl_weight * g[XZ];
    (ct_row, curl_row)
}

fn mean_and_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Largest angle the instrument turned from its first orientation, degrees: from the attitude
/// when the log has it, otherwise from the direction of the Earth's field in the instrument
/// frame (blind to turns about the field itself).
fn rotation_range_deg(log: &Log, index: &[usize]) -> f64 {
    let Some(&first) = index.first() else {
        return 0.0;
    };
    if let Some(att) = &log.attitude_deg {
        let r = |i: usize| {
            let [roll, pitch, yaw] = att[i].map(f64::to_radians);
            geometry::nav_from_body(roll, pitch, yaw)
        };
        let r0 = r(first).inverse();
        return index
            .iter()
            .map(|&i| (r0 * r(i)).angle().to_degrees())
            .fold(0.0, f64::max);
    }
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

/// The fitted scales of [`fit_scales`].
#[derive(Debug, Clone)]
pub struct FittedScales {
    pub p: [f64; 6],
    pub scales: Vec<Scale>,
    pub termination: String,
    pub evaluations: usize,
}

/// Fits the six p to stage-1 components `g` (one row per sample) so that `C_T` stays at
/// `c_bar` and the curl-free residual vanishes; returns an error in words when it cannot.
pub fn fit_scales(g: &[[f64; 6]], c_bar: f64, curl_weight: f64) -> Result<FittedScales, String> {
    let n = g.len();
    if n < 7 {
        return Err(format!("{n} samples cannot determine six scales"));
    }
    let problem = Problem {
        g,
        c_bar,
        w: curl_weight,
        p: Vector6::repeat(1.0),
    };
    let (problem, lm) = LevenbergMarquardt::new().minimize(problem);
    if !lm.termination.was_successful() {
        return Err(format!(
            "the stage-2 fit did not converge: {:?}",
            lm.termination
        ));
    }
    let p = problem.p;
    let r = problem.residuals().expect("residuals are always computed");
    let jac = problem.jacobian().expect("the Jacobian is always computed");
    let dof = (2 * n - 6) as f64;
    let s2 = r.norm_squared() / dof;
    // Inflated for the correlation of the C_T residuals along the rotation.
    let inflation = super::correlation_inflation(r.rows(0, n).as_slice());
    let jtj: Matrix6<f64> = jac.transpose() * &jac;
    let cov = jtj.try_inverse().ok_or_else(|| {
        "the scales are not determined: the rotation does not make the components vary relative to each other".to_string()
    })? * (s2 * inflation);
    let scales = Component::ALL
        .iter()
        .map(|c| Scale {
            component: c.name(),
            p: p[c.index()],
            sigma: cov[(c.index(), c.index())].max(0.0).sqrt(),
        })
        .collect();
    Ok(FittedScales {
        p: std::array::from_fn(|i| p[i]),
        scales,
        termination: format!("{:?}", lm.termination),
        evaluations: lm.number_of_evaluations,
    })
}

/// The six p from the reference fluxgates' axis scales: `p_uv = 1 / scale of axis u of n`.
fn total_field_scales(refs: &[FluxgateScales], f: f64, f_sigma: f64) -> Vec<Scale> {
    Component::ALL
        .iter()
        .map(|c| {
            let r = &refs[c.pair().0];
            let p = 1.0 / r.scale[c.field_axis()];
            // The field is not uniform over the 5 cm sphere the fluxgate sweeps, which bends
            // the ellipsoid (in simulation the error this leaves stays within three times the
            // residual over the field), and the row norm differs from the diagonal term by the
            // axis's misalignment (1 - cos 0.8 deg = 1e-4).
            let rel = ((f_sigma / f).powi(2)
                + (3.0 * r.residual_rms_nt / f).powi(2)
                + AXIS_ANGLE_FLOOR.powi(2))
            .sqrt();
            Scale {
                component: c.name(),
                p,
                sigma: p * rel,
            }
        })
        .collect()
}

/// Runs stage 2 on a ground log with the stage-1 coefficients (their scales are ignored).
pub fn solve(
    log: &Log,
    stage1: &CoefficientFile,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Stage2, SolveError> {
    let where_ = log.source.display();
    let corrector = Corrector::new(stage1).map_err(|e| SolveError::Settings(e.to_string()))?;
    if (log.sample_rate_hz / stage1.sample_rate_hz - 1.0).abs() > 0.01 {
        return Err(SolveError::Unsolvable(format!(
            "{where_} is sampled at {:.3} Hz but the flight at {:.3} Hz; the derivative terms need the same rate",
            log.sample_rate_hz, stage1.sample_rate_hz
        )));
    }
    progress.phase("stage 2: fitting the ground rotation", 3);
    let half = corrector.margin();
    let mut index = Vec::new();
    let mut g = Vec::new();
    for seg in &log.segments {
        if seg.len() <= 2 * half {
            continue;
        }
        let samples = &log.b_nt[seg.clone()];
        for k in half..seg.len() - half {
            index.push(seg.start + k);
            g.push(corrector.unscaled_components(samples, k));
        }
    }
    let n = g.len();
    if n < settings.min_samples {
        return Err(SolveError::Unsolvable(format!(
            "too few ground samples in {where_}: {n} usable, at least {} needed",
            settings.min_samples
        )));
    }
    let ct_before: Vec<f64> = g.iter().map(geometry::ct).collect();
    let (c_bar, spread_before) = mean_and_std(&ct_before);
    if c_bar < settings.min_ct_nt_m {
        return Err(SolveError::Unsolvable(format!(
            "the ground field in {where_} is too uniform: mean C_T is {c_bar:.1} nT/m, at least {:.0} nT/m is needed; rotate the instrument closer to a magnetic source",
            settings.min_ct_nt_m
        )));
    }
    let rotation_deg = rotation_range_deg(log, &index);
    if rotation_deg < settings.min_rotation_deg {
        return Err(SolveError::Unsolvable(format!(
            "too little rotation in {where_}: the instrument turned by at most {rotation_deg:.1} degrees (at least {:.0} needed); turn it through all orientations about its centre",
            settings.min_rotation_deg
        )));
    }
    if cancel.is_cancelled() {
        return Err(SolveError::Cancelled);
    }
    progress.advance(1);
    let total_field_nt = settings.total_field_nt.or(log.site_total_field_nt);
    // The invariant fit and the reference fluxgates' ellipsoids are independent: side by side.
    let (fitted, ellipsoids) = std::thread::scope(|scope| {
        let ellipsoids = total_field_nt.map(|f| {
            std::thread::Builder::new()
                .name("ellipsoids".into())
                .spawn_scoped(scope, move || {
                    let samples: Vec<_> = index.iter().map(|&i| log.b_nt[i]).collect();
                    [0, 1]
                        .map(|fluxgate| absolute::fluxgate_scales(&samples, fluxgate, f))
                        .into_iter()
                        .collect::<Result<Vec<_>, _>>()
                })
                .expect("spawning a worker thread")
        });
        let fitted = fit_scales(&g, c_bar, settings.curl_weight);
        let ellipsoids = ellipsoids.map(|h| h.join().expect("the ellipsoid fit does not panic"));
        (fitted, ellipsoids)
    });
    let fitted = fitted.map_err(|reason| SolveError::Unsolvable(format!("{where_}: {reason}")))?;
    progress.advance(2);
    let invariant_scales = fitted.scales;
    let mut warnings = Vec::new();
    let (scale_source, scales, reference_fluxgates) = match total_field_nt.zip(ellipsoids) {
        None => {
            warnings.push(
                "absolute scale not fixed: the invariant fit sees relative scales only, so all p share an unknown common factor (about 0.2 % on instruments with 0.4 % scale errors); give the total field at the rotation point to fix it".to_string(),
            );
            ("invariant", invariant_scales.clone(), Vec::new())
        }
        Some((f, refs)) => {
            match refs {
                Err(reason) => {
                    warnings.push(format!(
                        "the total field {f} nT is known but {reason}: used the invariant fit's relative scales"
                    ));
                    ("invariant", invariant_scales.clone(), Vec::new())
                }
                Ok(refs) => {
                    let scales = total_field_scales(&refs, f, settings.total_field_sigma_nt);
                    // The invariant fit should agree up to one common factor.
                    let ratios: Vec<f64> = scales
                        .iter()
                        .zip(&invariant_scales)
                        .map(|(a, b)| a.p / b.p)
                        .collect();
                    let (mean, spread) = mean_and_std(&ratios);
                    if spread > 0.003 {
                        warnings.push(format!(
                            "the total-field scales and the invariant fit disagree by {:.2} % (beyond a common factor {mean:.4}): check the total field given and that the rotation stayed about one point",
                            100.0 * spread
                        ));
                    }
                    ("total-field", scales, refs)
                }
            }
        }
    };
    let p: [f64; 6] = std::array::from_fn(|i| scales[i].p);
    let worst = scales
        .iter()
        .max_by(|a, b| (a.sigma / a.p).total_cmp(&(b.sigma / b.p)))
        .expect("six scales");
    let worst_rel = worst.sigma / worst.p;
    if worst_rel.is_nan() || worst_rel > settings.max_p_uncertainty {
        return Err(SolveError::Unsolvable(format!(
            "the ground rotation in {where_} does not determine the scales well enough: p_{} = {:.5} +- {:.3} % (at most {:.3} % accepted); rotate through more orientations",
            &worst.component[1..],
            worst.p,
            100.0 * worst.sigma / worst.p,
            100.0 * settings.max_p_uncertainty
        )));
    }
    let scaled = |row: &[f64; 6]| -> [f64; 6] { std::array::from_fn(|i| row[i] * p[i]) };
    let ct_after: Vec<f64> = g.iter().map(|row| geometry::ct(&scaled(row))).collect();
    let curl_rms = |f: &dyn Fn(&[f64; 6]) -> f64| {
        (g.iter().map(|row| f(row).powi(2)).sum::<f64>() / n as f64).sqrt()
    };
    let curl_before = curl_rms(&|row| row[ZX] - row[XZ]);
    let curl_after = curl_rms(&|row| row[ZX] * p[ZX] - row[XZ] * p[XZ]);
    progress.advance(3);
    Ok(Stage2 {
        p,
        g_mid: g.clone(),
        report: Report {
            scale_source,
            total_field_nt,
            samples_used: n,
            ct_mean_nt_m: c_bar,
            ct_spread_before_nt_m: spread_before,
            ct_spread_after_nt_m: mean_and_std(&ct_after).1,
            curl_rms_before_nt_m: curl_before,
            curl_rms_after_nt_m: curl_after,
            rotation_deg,
            scales,
            invariant_scales,
            reference_fluxgates,
            warnings,
            termination: fitted.termination,
            evaluations: fitted.evaluations,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use levenberg_marquardt::differentiate_numerically;

    #[test]
    fn analytic_jacobian_matches_numerical() {
        let g = crate::solve::test_components();
        let mut problem = Problem {
            g: &g,
            c_bar: 150.0,
            w: 1.0,
            p: Vector6::new(1.01, 0.99, 1.003, 0.997, 1.02, 0.98),
        };
        let numerical = differentiate_numerically(&mut problem).unwrap();
        let analytic = problem.jacobian().unwrap();
        assert!((numerical - analytic).abs().max() < 1e-6);
    }
}
