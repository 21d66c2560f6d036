//! The reference fluxgates against the AHRS (beyond the paper; docs/METHOD.md, "What real
//! instruments add"). After stage 1 each baseline's components are in its reference fluxgate's raw
//! axes, `g_mid[:, v] = A_n g[:, v]`, and no invariant sees the rotation part of `A_n`. The
//! attitude does: while the instrument turns about its centre, the field there is one constant
//! vector `b` of the local level frame, so the reading of fluxgate n moved to the centre obeys
//!
//! ```text
//! T_n - (d_v / 2) g_mid[:, v] + tau_n dT_n/dt = A_n R^T b + o_n
//! ```
//!
//! with `R` the AHRS's `nav_from_body`, `o_n` the ground offset and `tau_n` how much later the
//! fluxgate's reading is than the AHRS's attitude. The half-baseline term moves the reading from the fluxgate to the
//! centre (the field's gradient over those 5 cm), so the sources' field does not bend the fit.
//! Both reference fluxgates share `b`; `|b|` is the total field when the operator measured it,
//! otherwise the common scale is held by the fluxgates' own tolerance (the mean of the twelve
//! axis scales of the four fluxgates is 1, see [`mean_axis_scale`]). The AHRS's noise is what
//! limits the fit; its uncertainties are the time-block sandwich of
//! `solve::robust_covariance`.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn, Matrix3, Rotation3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::solve::error::{FitError, not_converged};
use crate::solve::statistics::{TimeBlocks, robust_covariance, sd};

/// Parameters: per reference fluxgate n (0 and 1), `A_n` (9, row-major), `o_n` (3), `tau_n`;
/// then `b` (3).
const PARAMS: usize = 29;
const B_AT: usize = 26;
const GAUGE_WEIGHT: f64 = 1e6;

/// Samples the fit uses at most (evenly thinned beyond).
const MAX_SAMPLES: usize = 24_000;
/// Samples the Levenberg-Marquardt search uses before the Gauss-Newton steps on all of them.
const COARSE_SAMPLES: usize = 1_000;

/// One ground sample as the frame fit sees it.
#[derive(Debug, Clone, Copy)]
pub struct FrameSample {
    /// Which ground sample it is (index into the stage-1 components).
    pub sample: usize,
    pub t_s: f64,
    /// Readings of the reference fluxgates 0 and 1, moved to the centre, nT.
    pub centred_nt: [Vector3<f64>; 2],
    /// Their time derivatives, nT/s.
    pub rate_nt_s: [Vector3<f64>; 2],
    pub nav_from_body: Rotation3<f64>,
}

/// How the common scale is fixed.
#[derive(Debug, Clone, Copy)]
pub enum Gauge {
    /// `|b|` is the measured total field, nT.
    TotalField(f64),
    /// The mean axis scale of the four fluxgates is 1; `stage1_inverse` are the inverses of
    /// the matrices `C_v` that map fluxgate m's reading into n's axes (`A_m = C_v^-1 A_n`).
    FluxgateTolerance { stage1_inverse: [Matrix3<f64>; 2] },
}

/// The fitted reference fluxgates.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FrameFit {
    /// `A_0` and `A_1`: each reference fluxgate's full matrix against the AHRS body frame.
    pub matrix: [[[f64; 3]; 3]; 2],
    /// One-sigma uncertainty of each term of `matrix` (without the common scale).
    pub sigma: [[[f64; 3]; 3]; 2],
    /// Ground offsets of fluxgates 0 and 1, nT.
    #[serde(rename = "offset_nT")]
    pub offset_nt: [[f64; 3]; 2],
    /// How much later the AHRS is than each reference fluxgate, s.
    pub ahrs_lag_s: [f64; 2],
    /// The field at the rotation centre, local level frame (NED), nT.
    #[serde(rename = "field_ned_nT")]
    pub field_ned_nt: [f64; 3],
    /// RMS of the fit's residual vector, nT, and as an attitude error, degrees.
    pub residual_rms_nt: f64,
    pub attitude_noise_deg: f64,
    pub samples_used: usize,
    pub termination: String,
    /// Covariance of `(vec A_0, vec A_1)`, row-major, 18 x 18.
    #[serde(skip, default = "no_covariance")]
    pub cov: DMatrix<f64>,
}

/// A frame fit read back from a file has no covariance (the file does not keep it).
fn no_covariance() -> DMatrix<f64> {
    DMatrix::zeros(0, 0)
}

impl FrameFit {
    /// `A_n` as a matrix.
    pub fn a(&self, n: usize) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| self.matrix[n][r][c])
    }

    /// `|b|`, nT.
    pub fn total_field_nt(&self) -> f64 {
        Vector3::from(self.field_ned_nt).norm()
    }
}

/// The mean of the twelve axis scales (row norms) of the four fluxgates, with `A_2 = C_x^-1
/// A_0` and `A_3 = C_z^-1 A_1`, and its gradient with respect to `A_0` and `A_1` (row-major).
pub fn mean_axis_scale(
    a: &[Matrix3<f64>; 2],
    stage1_inv: &[Matrix3<f64>; 2],
) -> (f64, [[f64; 9]; 2]) {
    let mut value = 0.0;
    let mut grad = [[0.0; 9]; 2];
    for v in 0..2 {
        let other = stage1_inv[v] * a[v];
        for u in 0..3 {
            let row = a[v].row(u);
            let norm = row.norm();
            value += norm;
            for w in 0..3 {
                grad[v][3 * u + w] += row[w] / norm;
            }
            let orow = other.row(u);
            let onorm = orow.norm();
            value += onorm;
            // d |sum_s Cinv[u][s] a_s| / d a_s[w] = Cinv[u][s] orow[w] / onorm
            for s in 0..3 {
                for w in 0..3 {
                    grad[v][3 * s + w] += stage1_inv[v][(u, s)] * orow[w] / onorm;
                }
            }
        }
    }
    for g in grad.iter_mut().flatten() {
        *g /= 12.0;
    }
    (value / 12.0, grad)
}

struct Problem<'a> {
    samples: &'a [FrameSample],
    scale: Gauge,
    stage1_inv: [Matrix3<f64>; 2],
    x: DVector<f64>,
}

impl Problem<'_> {
    fn a(&self, n: usize) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| self.x[13 * n + 3 * r + c])
    }
    fn o(&self, n: usize) -> Vector3<f64> {
        Vector3::new(self.x[13 * n + 9], self.x[13 * n + 10], self.x[13 * n + 11])
    }
    fn tau(&self, n: usize) -> f64 {
        self.x[13 * n + 12]
    }
    fn b(&self) -> Vector3<f64> {
        Vector3::new(self.x[B_AT], self.x[B_AT + 1], self.x[B_AT + 2])
    }
    fn residual(&self, s: &FrameSample, n: usize) -> Vector3<f64> {
        let u = s.nav_from_body.inverse() * self.b();
        s.centred_nt[n] + self.tau(n) * s.rate_nt_s[n] - self.a(n) * u - self.o(n)
    }
    fn gauge(&self) -> (f64, DVector<f64>) {
        let mut grad = DVector::zeros(PARAMS);
        match self.scale {
            Gauge::TotalField(f) => {
                let b = self.b();
                let norm = b.norm().max(1e-12);
                for i in 0..3 {
                    grad[B_AT + i] = b[i] / norm;
                }
                ((norm - f) / f, grad / f)
            }
            Gauge::FluxgateTolerance { .. } => {
                let (value, g) = mean_axis_scale(&[self.a(0), self.a(1)], &self.stage1_inv);
                for n in 0..2 {
                    for i in 0..9 {
                        grad[13 * n + i] = g[n][i];
                    }
                }
                (value - 1.0, grad)
            }
        }
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let mut r = DVector::zeros(6 * self.samples.len() + 1);
        for (k, s) in self.samples.iter().enumerate() {
            for n in 0..2 {
                let e = self.residual(s, n);
                for a in 0..3 {
                    r[6 * k + 3 * n + a] = e[a];
                }
            }
        }
        r[6 * self.samples.len()] = GAUGE_WEIGHT * self.gauge().0;
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let rows = 6 * self.samples.len();
        let mut j = DMatrix::zeros(rows + 1, PARAMS);
        let b = self.b();
        for (k, s) in self.samples.iter().enumerate() {
            let body_from_nav = s.nav_from_body.inverse();
            let u = body_from_nav * b;
            for n in 0..2 {
                let a = self.a(n);
                // d r / d b = -A R^T
                let drdb = -(a * body_from_nav.matrix());
                for i in 0..3 {
                    let row = 6 * k + 3 * n + i;
                    for w in 0..3 {
                        j[(row, 13 * n + 3 * i + w)] = -u[w];
                        j[(row, B_AT + w)] = drdb[(i, w)];
                    }
                    j[(row, 13 * n + 9 + i)] = -1.0;
                    j[(row, 13 * n + 12)] = s.rate_nt_s[n][i];
                }
            }
        }
        let grad = self.gauge().1;
        for c in 0..PARAMS {
            j[(rows, c)] = GAUGE_WEIGHT * grad[c];
        }
        Some(j)
    }
}

/// A first guess with `A = I` and no lag: `R_k (T_k - o) = b` is linear in `o_0`, `o_1`, `b`.
fn linear_start(samples: &[FrameSample]) -> Option<(Vector3<f64>, [Vector3<f64>; 2])> {
    // Unknowns: o_0 (3), o_1 (3), b (3). Rows: R_k o_n + b = R_k T_n.
    let mut ata = nalgebra::SMatrix::<f64, 9, 9>::zeros();
    let mut atb = nalgebra::SVector::<f64, 9>::zeros();
    for s in samples {
        let r = s.nav_from_body.matrix();
        for n in 0..2 {
            let y = r * s.centred_nt[n];
            let mut row_block = nalgebra::SMatrix::<f64, 3, 9>::zeros();
            row_block.fixed_view_mut::<3, 3>(0, 3 * n).copy_from(r);
            row_block
                .fixed_view_mut::<3, 3>(0, 6)
                .copy_from(&Matrix3::identity());
            ata += row_block.transpose() * row_block;
            atb += row_block.transpose() * y;
        }
    }
    let x = ata.try_inverse()? * atb;
    Some((
        Vector3::new(x[6], x[7], x[8]),
        [
            Vector3::new(x[0], x[1], x[2]),
            Vector3::new(x[3], x[4], x[5]),
        ],
    ))
}

/// Fits the reference fluxgates to `samples` (those with a valid attitude).
pub fn fit_frame(samples: &[FrameSample], scale: Gauge) -> Result<FrameFit, FitError> {
    if samples.len() < 200 {
        return Err(format!(
            "{} samples with a valid attitude cannot fix the reference fluxgates' frames",
            samples.len()
        )
        .into());
    }
    let step = samples.len().div_ceil(MAX_SAMPLES).max(1);
    let used: Vec<FrameSample> = samples.iter().step_by(step).copied().collect();
    let stage1_inv = match scale {
        Gauge::FluxgateTolerance { stage1_inverse } => stage1_inverse,
        Gauge::TotalField(_) => [Matrix3::identity(); 2],
    };
    let (b0, o0) = linear_start(&used)
        .ok_or("the attitude does not turn enough to fix the field at the rotation centre")?;
    let b0 = match scale {
        Gauge::TotalField(f) => b0 * (f / b0.norm().max(1e-9)),
        Gauge::FluxgateTolerance { .. } => b0,
    };
    let mut x = DVector::zeros(PARAMS);
    for n in 0..2 {
        for i in 0..3 {
            x[13 * n + 4 * i] = 1.0;
            x[13 * n + 9 + i] = o0[n][i];
        }
    }
    for i in 0..3 {
        x[B_AT + i] = b0[i];
    }
    // Levenberg-Marquardt on an evenly thinned share of the samples finds the minimum; the
    // problem is nearly linear there, so Gauss-Newton steps on every sample finish it at a
    // fraction of the cost.
    let coarse: Vec<FrameSample> = used
        .iter()
        .step_by(used.len().div_ceil(COARSE_SAMPLES).max(1))
        .copied()
        .collect();
    let problem = Problem {
        samples: &coarse,
        scale,
        stage1_inv,
        x,
    };
    let (coarse_fit, report) = LevenbergMarquardt::new().minimize(problem);
    if !report.termination.was_successful() {
        return Err(not_converged(
            "the fit of the reference fluxgates to the attitude",
            &report.termination,
        ));
    }
    let mut problem = Problem {
        samples: &used,
        scale,
        stage1_inv,
        x: coarse_fit.x,
    };
    for _ in 0..2 {
        let r = problem.residuals().expect("residuals are always computed");
        let jac = problem.jacobian().expect("the Jacobian is always computed");
        let step = crate::solve::statistics::normal_matrix(&jac)
            .cholesky()
            .map(|c| c.solve(&jac.tr_mul(&r)))
            .ok_or("the rotation does not turn the reference fluxgates through enough orientations to fix their frames")?;
        problem.x -= step;
    }
    let r = problem.residuals().expect("residuals are always computed");
    let jac = problem.jacobian().expect("the Jacobian is always computed");
    let rows = 6 * used.len();
    let t: Vec<f64> = used.iter().map(|s| s.t_s).collect();
    let blocks = TimeBlocks::new(&t);
    let block_of_row = |row: usize| (row < rows).then(|| blocks.of(row / 6));
    let cov_full = robust_covariance(&jac, &r, &block_of_row, blocks.count()).ok_or(
        "the rotation does not turn the reference fluxgates through enough orientations to fix their frames",
    )?;
    let index: Vec<usize> = (0..9).chain(13..22).collect();
    let cov = DMatrix::from_fn(18, 18, |i, j| cov_full[(index[i], index[j])]);
    let residual_rms_nt = (r.rows(0, rows).norm_squared() / used.len() as f64 / 2.0).sqrt();
    let total = problem.b().norm();
    let matrix = [0, 1].map(|n| {
        let a = problem.a(n);
        [0, 1, 2].map(|r| [0, 1, 2].map(|c| a[(r, c)]))
    });
    let sigma = [0, 1].map(|n| {
        [0, 1, 2].map(|r| [0, 1, 2].map(|c| sd(cov[(9 * n + 3 * r + c, 9 * n + 3 * r + c)])))
    });
    Ok(FrameFit {
        matrix,
        sigma,
        offset_nt: [0, 1].map(|n| {
            let o = problem.o(n);
            [o.x, o.y, o.z]
        }),
        ahrs_lag_s: [-problem.tau(0), -problem.tau(1)],
        field_ned_nt: {
            let b = problem.b();
            [b.x, b.y, b.z]
        },
        residual_rms_nt,
        // The residual of an attitude error of sd s per axis is |b| s sqrt(2) in rms.
        attitude_noise_deg: (residual_rms_nt / (total * std::f64::consts::SQRT_2)).to_degrees(),
        samples_used: used.len(),
        termination: format!("{:?}", report.termination),
        cov,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use levenberg_marquardt::differentiate_numerically;

    fn samples() -> Vec<FrameSample> {
        (0..40)
            .map(|k| {
                let t = k as f64 * 0.3;
                FrameSample {
                    sample: k,
                    t_s: t,
                    centred_nt: [
                        Vector3::new(20000.0 + 100.0 * t, -3000.0, 50000.0 - 50.0 * t),
                        Vector3::new(-41000.0, 12000.0 + 30.0 * t, 30000.0),
                    ],
                    rate_nt_s: [
                        Vector3::new(100.0, 20.0, -50.0),
                        Vector3::new(-7.0, 30.0, 4.0),
                    ],
                    nav_from_body: crate::geometry::nav_from_body(0.3 * t, 0.7 - 0.1 * t, 1.1 * t),
                }
            })
            .collect()
    }

    #[test]
    fn analytic_jacobian_matches_numerical() {
        let s = samples();
        let tilt = Matrix3::new(
            1.01, 0.004, -0.002, -0.003, 0.998, 0.001, 0.002, -0.001, 1.003,
        );
        for scale in [
            Gauge::TotalField(56000.0),
            Gauge::FluxgateTolerance {
                stage1_inverse: [
                    tilt.try_inverse().unwrap(),
                    tilt.transpose().try_inverse().unwrap(),
                ],
            },
        ] {
            let mut x = DVector::zeros(PARAMS);
            for (i, v) in x.iter_mut().enumerate() {
                *v = 0.01 * ((i * 7 % 11) as f64 - 5.0);
            }
            for n in 0..2 {
                for i in 0..3 {
                    x[13 * n + 4 * i] += 1.0;
                }
                x[13 * n + 9] = 30.0;
                x[13 * n + 12] = 0.02;
            }
            x[B_AT] = 20000.0;
            x[B_AT + 1] = -4000.0;
            x[B_AT + 2] = 51000.0;
            let mut p = Problem {
                samples: &s,
                scale,
                stage1_inv: [
                    tilt.try_inverse().unwrap(),
                    tilt.transpose().try_inverse().unwrap(),
                ],
                x,
            };
            let numerical = differentiate_numerically(&mut p).unwrap();
            let analytic = p.jacobian().unwrap();
            let err = (&numerical - &analytic).abs().max();
            assert!(err < 1e-6 * analytic.abs().max(), "{scale:?}: {err}");
        }
    }

    #[test]
    fn an_exact_instrument_is_recovered() {
        // Readings made by known matrices from one field, with a lag: the fit returns them.
        let a = [
            Matrix3::new(
                1.004, 0.003, -0.004, -0.002, 0.996, 0.005, 0.004, -0.003, 1.002,
            ),
            Matrix3::new(
                0.997, -0.004, 0.002, 0.003, 1.003, -0.001, -0.005, 0.002, 0.999,
            ),
        ];
        let b = Vector3::new(22000.0, -4500.0, 51900.0);
        let o = [
            Vector3::new(12.0, -30.0, 4.0),
            Vector3::new(-8.0, 2.0, 25.0),
        ];
        let tau = [0.021, 0.018];
        let att = |t: f64| {
            crate::geometry::nav_from_body(1.1 * (0.2 * t).sin(), 0.9 * (0.13 * t).sin(), 0.4 * t)
        };
        let samples: Vec<FrameSample> = (0..3000)
            .map(|k| {
                let t = k as f64 * 0.025;
                let reading = |n: usize, t: f64| a[n] * (att(t).inverse() * b) + o[n];
                let rate = |n: usize| (reading(n, t + 1e-4) - reading(n, t - 1e-4)) / 2e-4;
                FrameSample {
                    sample: k,
                    t_s: t,
                    // The fluxgates are tau later than the AHRS: they read the field of t - tau.
                    centred_nt: [reading(0, t - tau[0]), reading(1, t - tau[1])],
                    rate_nt_s: [rate(0), rate(1)],
                    nav_from_body: att(t),
                }
            })
            .collect();
        let f = fit_frame(&samples, Gauge::TotalField(b.norm())).unwrap();
        for n in 0..2 {
            // The lag enters to first order: at 20 ms and these rates the second-order term
            // leaves a few 1e-5.
            assert!((f.a(n) - a[n]).abs().max() < 5e-5, "{n}: {}", f.a(n) - a[n]);
            assert!(
                (f.ahrs_lag_s[n] + tau[n]).abs() < 1e-3,
                "{:?}",
                f.ahrs_lag_s
            );
        }
    }
}
