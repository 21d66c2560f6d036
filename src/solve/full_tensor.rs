//! The full-tensor ground stage (beyond the paper). After stage 1 each baseline's three
//! components are fluxgate n's error matrix applied to the true column, `g_mid[:, v] =
//! C_n g[:, v]`, so one scale per component cannot undo n's misalignment and
//! non-orthogonality. Here each baseline gets a 3x3 mixing matrix `M_v` (18 terms), fitted on the
//! ground rotation so that `C_T` and the determinant (cubic, so it carries what the Frobenius
//! norm does not) stay constant and the curl-free condition `g_zx = g_xz` holds at every sample.
//!
//! Invariants cannot see a common scale of both matrices; it is held, with a weak prior on every
//! term, at the scale-only stage's values (`M_v = diag(p)`): what the data do not determine
//! stays where the scale-only stage put it instead of drifting. When the off-diagonal terms are
//! not much better determined than that prior, the caller keeps the scale-only result.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn, Matrix3, OMatrix, SVector, U20};
use serde::Serialize;

use crate::coefficients::{CoefficientFile, Row};
use crate::geometry::{self, Baseline, Component};

type Params = SVector<f64, 20>;

/// Prior standard deviation of each mixing term about `diag(p)`.
pub const PRIOR_SIGMA: f64 = 0.02;
/// Weight of the common-scale anchor: in effect a constraint.
const ANCHOR_WEIGHT: f64 = 1e7;
/// Parameter indices of the six diagonal terms.
/// Relative uncertainty given to the anchored common scale in the covariance (that of the
/// scale-only stage's p, a total-field fit).
const SCALE_ANCHOR_SIGMA: f64 = 1e-4;
const DIAGONAL: [usize; 6] = [0, 4, 8, 9, 13, 17];

fn diagonal_mean(x: &Params) -> f64 {
    DIAGONAL.iter().map(|&i| x[i]).sum::<f64>() / 6.0
}

/// The two mixing matrices: `g[:, v] = M_v g_mid[:, v]` for v = x (fluxgates 0, 2) and z (1, 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mixing {
    pub x: [[f64; 3]; 3],
    pub z: [[f64; 3]; 3],
}

impl Mixing {
    /// The scale-only model as a mixing: `diag(p)` per baseline.
    pub fn from_scales(p: &[f64; 6]) -> Mixing {
        let diag = |a: f64, b: f64, c: f64| [[a, 0.0, 0.0], [0.0, b, 0.0], [0.0, 0.0, c]];
        Mixing {
            x: diag(p[0], p[1], p[2]),
            z: diag(p[3], p[4], p[5]),
        }
    }

    fn of(&self, b: Baseline) -> &[[f64; 3]; 3] {
        match b {
            Baseline::X => &self.x,
            Baseline::Z => &self.z,
        }
    }

    /// Corrected components from stage-1 components.
    pub fn apply(&self, g_mid: &[f64; 6]) -> [f64; 6] {
        Component::ALL.map(|c| {
            let m = self.of(c.baseline());
            let base = if c.baseline() == Baseline::X { 0 } else { 3 };
            (0..3).map(|w| m[c.field_axis()][w] * g_mid[base + w]).sum()
        })
    }

    fn to_params(self, c_t: f64, det: f64) -> Params {
        let mut x = Params::zeros();
        for (k, v) in self.x.iter().chain(self.z.iter()).flatten().enumerate() {
            x[k] = *v;
        }
        x[18] = c_t;
        x[19] = det;
        x
    }

    fn from_params(x: &Params) -> Mixing {
        let m = |o: usize| std::array::from_fn(|r| std::array::from_fn(|c| x[o + 3 * r + c]));
        Mixing { x: m(0), z: m(9) }
    }
}

/// `d T / d g_c`: where each component enters the assembled tensor (SPEC.md section 1).
fn tensor_slots() -> [Matrix3<f64>; 6] {
    let mut e = [Matrix3::zeros(); 6];
    for (c, slot) in e.iter_mut().enumerate() {
        let mut g = [0.0; 6];
        g[c] = 1.0;
        *slot = geometry::tensor(&g);
    }
    e
}

struct Problem<'a> {
    g: &'a [[f64; 6]],
    prior: Params,
    /// Mean of the six diagonal terms the fit must keep (the common scale, which every residual
    /// would otherwise shrink towards zero).
    scale_anchor: f64,
    prior_weight: f64,
    /// Scale of the determinant residual: `C_bar^2`, so both invariants are in nT/m.
    det_scale: f64,
    x: Params,
    slots: [Matrix3<f64>; 6],
}

impl LeastSquaresProblem<f64, Dyn, U20> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U20>;
    type ParameterStorage = Owned<f64, U20>;

    fn set_params(&mut self, x: &Params) {
        self.x = *x;
    }

    fn params(&self) -> Params {
        self.x
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let n = self.g.len();
        let m = Mixing::from_params(&self.x);
        let mut r = DVector::zeros(3 * n + 19);
        for (k, g) in self.g.iter().enumerate() {
            let c = m.apply(g);
            let t = geometry::tensor(&c);
            r[k] = t.norm() - self.x[18];
            r[n + k] = (t.determinant() - self.x[19]) / self.det_scale;
            r[2 * n + k] = c[2] - c[3];
        }
        for i in 0..18 {
            r[3 * n + i] = self.prior_weight * (self.x[i] - self.prior[i]);
        }
        r[3 * n + 18] = ANCHOR_WEIGHT * (diagonal_mean(&self.x) - self.scale_anchor);
        Some(r)
    }

    fn jacobian(&self) -> Option<OMatrix<f64, Dyn, U20>> {
        let n = self.g.len();
        let m = Mixing::from_params(&self.x);
        let mut j = OMatrix::<f64, Dyn, U20>::zeros(3 * n + 19);
        for (k, g) in self.g.iter().enumerate() {
            let c = m.apply(g);
            let t = geometry::tensor(&c);
            let norm = t.norm().max(1e-12);
            // Adjugate transposed = d det / d T.
            let cof = Matrix3::from_fn(|r, s| {
                let rows: Vec<usize> = (0..3).filter(|&i| i != r).collect();
                let cols: Vec<usize> = (0..3).filter(|&i| i != s).collect();
                let minor = t[(rows[0], cols[0])] * t[(rows[1], cols[1])]
                    - t[(rows[0], cols[1])] * t[(rows[1], cols[0])];
                if (r + s) % 2 == 0 { minor } else { -minor }
            });
            for comp in Component::ALL {
                let ci = comp.index();
                let d_ct = t.dot(&self.slots[ci]) / norm;
                let d_det = cof.dot(&self.slots[ci]) / self.det_scale;
                let d_curl = match comp {
                    Component::Gzx => 1.0,
                    Component::Gxz => -1.0,
                    _ => 0.0,
                };
                // g_c = sum_w M_v[u][w] g_mid[base + w]
                let (offset, base) = if comp.baseline() == Baseline::X {
                    (0, 0)
                } else {
                    (9, 3)
                };
                for w in 0..3 {
                    let p = offset + 3 * comp.field_axis() + w;
                    let gm = g[base + w];
                    j[(k, p)] += d_ct * gm;
                    j[(n + k, p)] += d_det * gm;
                    j[(2 * n + k, p)] += d_curl * gm;
                }
            }
            j[(k, 18)] = -1.0;
            j[(n + k, 19)] = -1.0 / self.det_scale;
        }
        for i in 0..18 {
            j[(3 * n + i, i)] = self.prior_weight;
        }
        for i in DIAGONAL {
            j[(3 * n + 18, i)] = ANCHOR_WEIGHT / 6.0;
        }
        Some(j)
    }
}

/// The fitted mixing, its uncertainties and how well the data determine it.
#[derive(Debug, Clone, Serialize)]
pub struct MixingFit {
    pub mixing: Mixing,
    /// One-sigma uncertainty of each term, in the layout of `mixing`.
    pub sigma: Mixing,
    /// Largest ratio of an off-diagonal term's uncertainty to the prior's: near 1 means the
    /// data say nothing about it.
    pub worst_prior_ratio: f64,
    /// Standard deviation of `C_T` over the rotation after the fit, nT/m.
    pub ct_spread_nt_m: f64,
    pub termination: String,
}

/// Fits the mixing to stage-1 components `g_mid` starting from (and regularised towards) the
/// scale-only `p`.
pub fn fit(g_mid: &[[f64; 6]], p: &[f64; 6]) -> Result<MixingFit, String> {
    let n = g_mid.len();
    if n < 50 {
        return Err(format!("{n} samples cannot determine 18 mixing terms"));
    }
    let start = Mixing::from_scales(p);
    let corrected: Vec<[f64; 6]> = g_mid.iter().map(|g| start.apply(g)).collect();
    let c_bar = corrected.iter().map(geometry::ct).sum::<f64>() / n as f64;
    let det_bar = corrected
        .iter()
        .map(|g| geometry::tensor(g).determinant())
        .sum::<f64>()
        / n as f64;
    let prior = start.to_params(c_bar, det_bar);
    // The prior rows are in units of PRIOR_SIGMA; the data rows in nT/m, about their noise.
    let problem = Problem {
        g: g_mid,
        prior,
        scale_anchor: p.iter().sum::<f64>() / 6.0,
        prior_weight: 1.0 / PRIOR_SIGMA,
        det_scale: c_bar * c_bar,
        x: prior,
        slots: tensor_slots(),
    };
    let (problem, report) = LevenbergMarquardt::new().minimize(problem);
    if !report.termination.was_successful() {
        return Err(format!(
            "the full-tensor fit did not converge: {:?}",
            report.termination
        ));
    }
    let r = problem.residuals().expect("residuals are always computed");
    let jac = problem.jacobian().expect("the Jacobian is always computed");
    let data_rows = 3 * n;
    let s2 = (r.rows(0, data_rows).norm_squared() / (data_rows - 20) as f64).max(1e-12);
    let inflation = super::correlation_inflation(r.rows(0, n).as_slice());
    // Covariance: data rows divided by their noise; the prior rows already are (x - prior) /
    // PRIOR_SIGMA.
    let mut weighted = DMatrix::from_iterator(jac.nrows(), 20, jac.iter().copied());
    let data_scale = 1.0 / (s2 * inflation).sqrt();
    for row in 0..data_rows {
        for c in 0..20 {
            weighted[(row, c)] *= data_scale;
        }
    }
    // The anchor row stands for the uncertainty of the common scale it holds: that of p.
    for c in 0..20 {
        weighted[(data_rows + 18, c)] *= 1.0 / (ANCHOR_WEIGHT * SCALE_ANCHOR_SIGMA);
    }
    let info = weighted.transpose() * &weighted;
    let cov = info
        .try_inverse()
        .ok_or("the full-tensor problem is singular")?;
    let sigma = Mixing::from_params(&Params::from_fn(|i, _| cov[(i, i)].max(0.0).sqrt()));
    let mixing = Mixing::from_params(&problem.x);
    let mut worst: f64 = 0.0;
    for m in [&sigma.x, &sigma.z] {
        for (r, row) in m.iter().enumerate() {
            for (c, s) in row.iter().enumerate() {
                if r != c {
                    worst = worst.max(s / PRIOR_SIGMA);
                }
            }
        }
    }
    let cts: Vec<f64> = g_mid
        .iter()
        .map(|g| geometry::ct(&mixing.apply(g)))
        .collect();
    let mean = cts.iter().sum::<f64>() / n as f64;
    let spread = (cts.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    Ok(MixingFit {
        mixing,
        sigma,
        worst_prior_ratio: worst,
        ct_spread_nt_m: spread,
        termination: format!("{:?}", report.termination),
    })
}

/// Folds a mixing into stage-1 coefficients (all scales 1): component uv becomes
/// `sum_w M_v[u][w] g_mid_wv`, written in SPEC.md section 4's form with `scale = M_v[u][u]`.
pub fn fold(stage1: &CoefficientFile, mixing: &Mixing) -> CoefficientFile {
    let mut out = stage1.clone();
    for c in Component::ALL {
        let m = mixing.of(c.baseline())[c.field_axis()];
        let scale = m[c.field_axis()];
        let same_baseline: Vec<Component> = Component::ALL
            .into_iter()
            .filter(|o| o.baseline() == c.baseline())
            .collect();
        let order = same_baseline
            .iter()
            .map(|o| stage1.components.get(*o).m.derivatives.len())
            .max()
            .unwrap_or(0);
        let mut n_static = [0.0; 3];
        let mut m_static = [0.0; 3];
        let mut m_derivs = vec![[0.0; 3]; order];
        let mut offset = 0.0;
        for o in &same_baseline {
            let w = m[o.field_axis()] / scale;
            let e = stage1.components.get(*o);
            for a in 0..3 {
                n_static[a] += w * e.n.static_row[a];
                m_static[a] += w * e.m.static_row[a];
            }
            for (j, row) in e.m.derivatives.iter().enumerate() {
                for a in 0..3 {
                    m_derivs[j][a] += w * row[a];
                }
            }
            debug_assert!(
                e.n.derivatives.is_empty(),
                "stage 1 keeps n without derivatives"
            );
            offset += w * e.offset_nt;
        }
        let entry = out.components.get_mut(c);
        entry.n = Row {
            static_row: n_static,
            derivatives: Vec::new(),
        };
        entry.m = Row {
            static_row: m_static,
            derivatives: m_derivs,
        };
        entry.offset_nt = offset;
        entry.scale = scale;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use levenberg_marquardt::differentiate_numerically;

    #[test]
    fn analytic_jacobian_matches_numerical() {
        let g = crate::solve::test_components();
        let mut start = Mixing::from_scales(&[1.01, 0.99, 1.003, 0.997, 1.02, 0.98]);
        start.x[0][1] = 0.004;
        start.z[2][0] = -0.003;
        let prior = Mixing::from_scales(&[1.0; 6]).to_params(150.0, 1e5);
        let mut p = Problem {
            g: &g,
            prior,
            scale_anchor: 1.0,
            prior_weight: 50.0,
            det_scale: 150.0 * 150.0,
            x: start.to_params(160.0, 2e5),
            slots: tensor_slots(),
        };
        let numerical = differentiate_numerically(&mut p).unwrap();
        let analytic = p.jacobian().unwrap();
        let err = (&numerical - &analytic).abs().max();
        assert!(err < 1e-5 * analytic.abs().max(), "{err}");
    }

    #[test]
    fn a_rotation_that_shows_one_tensor_only_leaves_the_cross_terms_to_the_prior() {
        // One tensor seen from one orientation, with noise of 0.7 nT/m.
        let g: Vec<[f64; 6]> = (0..400)
            .map(|k| {
                let wiggle = |i: usize| 0.7 * ((k * 7 + i * 13) as f64 * 0.37).sin();
                let base = [120.0, -35.0, 60.0, 60.0, 22.0, -80.0];
                std::array::from_fn(|i| base[i] + wiggle(i))
            })
            .collect();
        let f = fit(&g, &[1.0; 6]).unwrap();
        assert!(
            f.worst_prior_ratio > crate::solve::MAX_PRIOR_RATIO,
            "{}",
            f.worst_prior_ratio
        );
    }

    #[test]
    fn folding_reproduces_the_mixing_through_the_formula() {
        use crate::coefficients::apply::Corrector;
        let (log, _) = crate::sim::simulate(&crate::sim::Settings {
            duration_s: 20.0,
            ..crate::sim::Settings::new(crate::sim::Kind::Ground, 5)
        });
        let stage1 = crate::solve::stage1::solve(
            &crate::sim::simulate(&crate::sim::Settings::new(crate::sim::Kind::Flight, 5)).0,
            &Default::default(),
            &crate::progress::Silent,
            &Default::default(),
        )
        .unwrap()
        .coefficients;
        let mut mixing = Mixing::from_scales(&[1.01, 0.99, 1.002, 0.998, 1.004, 0.996]);
        mixing.x[0][2] = 0.003;
        mixing.z[1][0] = -0.002;
        mixing.z[2][1] = 0.001;
        let folded = fold(&stage1, &mixing);
        folded.validate().unwrap();
        let mid = Corrector::new(&stage1).unwrap();
        let out = Corrector::new(&folded).unwrap();
        let seg = &log.b_nt[..];
        for k in [10, 200, 700] {
            let want = mixing.apply(&mid.unscaled_components(seg, k));
            let got = out.components(seg, k);
            for c in 0..6 {
                assert!((want[c] - got[c]).abs() < 1e-6, "{k} {c}: {want:?} {got:?}");
            }
        }
    }
}
