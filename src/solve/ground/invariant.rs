//! The ground rotation's invariant fit, one problem for every ground model. Rotating the
//! instrument about its centre changes every component but not the tensor's invariants, and a
//! curl-free field has `g_zx = g_xz`. The corrected components of a sample are
//! `c_v = L_v(q) (g_mid_v - beta_v)` per baseline v, with `beta` the body-fixed gradient offset
//! the ground's fluxgate offsets add since the flight (six values, nT/m, fitted beside the model
//! and never exported: the survey is flown at the flight's offsets). `q` depends on the model:
//!
//! - [`Model::Scales`]: one scale per component (the paper's stage 2), `L_v = diag(p_v)`;
//! - [`Model::Mixing`]: a 3x3 mixing per baseline drawn towards a prior (the full tensor without
//!   attitude), with the determinant held constant as well.
//!
//! (With the attitude the frame fit does not need the invariants: [`super::mixing`].)
//!
//! Every invariant is blind to a common scale: the mean of the diagonal is held at 1 and the
//! caller fixes the absolute scale. Uncertainties are the time-block sandwich of
//! `solve::robust_covariance`, so residuals that are correlated along the rotation count for
//! what they are.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn, Matrix3};

use crate::geometry::{self, Component};
use crate::solve::error::{FitError, not_converged};
use crate::solve::statistics::{TimeBlocks, ct_spread, curl_rms, robust_covariance, sd};

/// Prior standard deviation of each of the model's terms about its prior value.
pub const PRIOR_SIGMA: f64 = 0.02;
/// Prior standard deviation of each offset change, nT/m: a fluxgate offset that moves by
/// 20 nT between flight and ground is already a broken instrument. Without a bound the fit can
/// trade a component's rotation for a constant (a huge offset and a scale near zero), which
/// keeps `C_T` constant too.
pub const OFFSET_PRIOR_NT_M: f64 = 300.0;
/// Weight of the common-scale gauge: in effect a constraint.
const GAUGE_WEIGHT: f64 = 1e6;

/// What the fit may change (see the module documentation).
#[derive(Debug, Clone)]
pub enum Model {
    Scales,
    /// Prior mixing per baseline (`x`, `z`), each term with sd [`PRIOR_SIGMA`].
    Mixing {
        prior: [Matrix3<f64>; 2],
    },
}

impl Model {
    fn q_len(&self) -> usize {
        match self {
            Model::Scales => 6,
            Model::Mixing { .. } => 18,
        }
    }

    fn uses_det(&self) -> bool {
        matches!(self, Model::Mixing { .. })
    }

    /// The linear map of each baseline for parameters `q`.
    fn maps(&self, q: &[f64]) -> [Matrix3<f64>; 2] {
        match self {
            Model::Scales => [0, 1].map(|v| {
                Matrix3::from_diagonal(&nalgebra::Vector3::new(
                    q[3 * v],
                    q[3 * v + 1],
                    q[3 * v + 2],
                ))
            }),
            Model::Mixing { .. } => [0, 1].map(|v| Matrix3::from_fn(|r, c| q[9 * v + 3 * r + c])),
        }
    }

    /// Adds `(d r / d c) . (d c / d q)` into `row`, for `h_v = g_mid_v - beta_v` (the
    /// components with the offset change taken off).
    fn add_q_derivative(&self, dr_dc: &[f64; 6], h: &[f64; 6], row: &mut [f64]) {
        match self {
            Model::Scales => {
                for i in 0..6 {
                    row[i] += dr_dc[i] * h[i];
                }
            }
            Model::Mixing { .. } => {
                for v in 0..2 {
                    for u in 0..3 {
                        for w in 0..3 {
                            row[9 * v + 3 * u + w] += dr_dc[3 * v + u] * h[3 * v + w];
                        }
                    }
                }
            }
        }
    }

    /// Indices in `q` of the terms whose mean the gauge holds at 1.
    fn diagonal(&self) -> Vec<usize> {
        match self {
            Model::Scales => (0..6).collect(),
            Model::Mixing { .. } => vec![0, 4, 8, 9, 13, 17],
        }
    }

    fn start(&self) -> Vec<f64> {
        match self {
            Model::Scales => vec![1.0; 6],
            Model::Mixing { prior } => prior
                .iter()
                .flat_map(|m| m.transpose().iter().copied().collect::<Vec<_>>())
                .collect(),
        }
    }
}

/// The fit's result.
#[derive(Debug, Clone)]
pub struct InvariantFit {
    /// The model's parameters, mean diagonal 1.
    pub q: Vec<f64>,
    /// The body-fixed offset change, nT/m, in the stage-1 components' axes (`g_mid`).
    pub beta: [f64; 6],
    /// Covariance of `(q, beta)`, time-block sandwich.
    pub cov: DMatrix<f64>,
    /// The same covariance had the residuals been white noise of the floor's size: what the
    /// orientations alone allow (tells "too few orientations" from "the data disagree").
    pub cov_at_floor: Option<DMatrix<f64>>,
    /// Standard deviation of `C_T` over the rotation after the fit, nT/m.
    pub ct_spread_nt_m: f64,
    /// RMS of `c_zx - c_xz` after the fit, nT/m.
    pub curl_rms_nt_m: f64,
    pub termination: String,
    pub evaluations: usize,
}

impl InvariantFit {
    /// The maps `L_v` of the fit.
    pub fn maps(&self, model: &Model) -> [Matrix3<f64>; 2] {
        model.maps(&self.q)
    }

    /// One-sigma uncertainty of parameter i of `(q, beta)`.
    pub fn sigma(&self, i: usize) -> f64 {
        sd(self.cov[(i, i)])
    }

    /// One-sigma uncertainty of the offset change of component i.
    pub fn beta_sigma(&self, i: usize) -> f64 {
        self.sigma(self.q.len() + i)
    }
}

/// The stage-1 components of the ground samples and what the fit needs to know of them.
pub struct Samples<'a> {
    pub g_mid: &'a [[f64; 6]],
    /// Time of each sample, s (for the covariance's time blocks).
    pub t_s: &'a [f64],
    /// White-noise level of a component, nT/m (for [`InvariantFit::cov_at_floor`]).
    pub noise_floor_nt_m: Option<f64>,
}

struct Problem<'a> {
    model: &'a Model,
    /// Where each of `q` is drawn to, with sd [`PRIOR_SIGMA`]: a fluxgate's scale is within a
    /// fraction of a percent of 1, and without this a free offset lets the fit shrink a
    /// component to a constant (which keeps `C_T` constant too).
    prior: Vec<f64>,
    g: &'a [[f64; 6]],
    curl_weight: f64,
    /// Weight of the `C_T` and determinant rows, 1 / their noise: the prior rows are in units
    /// of their own sd.
    data_weight: f64,
    det_scale: f64,
    x: DVector<f64>,
}

impl Problem<'_> {
    fn nq(&self) -> usize {
        self.model.q_len()
    }
    /// Offsets of beta, C_bar and det_bar in x.
    fn beta_at(&self) -> usize {
        self.nq()
    }
    fn c_bar_at(&self) -> usize {
        self.nq() + 6
    }
    fn det_at(&self) -> usize {
        self.nq() + 7
    }
    fn n_params(&self) -> usize {
        self.nq() + 7 + usize::from(self.model.uses_det())
    }
    fn rows_per_sample(&self) -> usize {
        2 + usize::from(self.model.uses_det())
    }
    fn prior_rows(&self) -> usize {
        self.nq() + 6
    }
    fn n_rows(&self) -> usize {
        self.rows_per_sample() * self.g.len() + self.prior_rows() + 1
    }

    fn beta(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.x[self.beta_at() + i])
    }

    /// `h = g_mid - beta` and the corrected components of one sample.
    fn corrected(&self, maps: &[Matrix3<f64>; 2], g: &[f64; 6]) -> ([f64; 6], [f64; 6]) {
        let beta = self.beta();
        let h: [f64; 6] = std::array::from_fn(|i| g[i] - beta[i]);
        let mut c = [0.0; 6];
        for v in 0..2 {
            for u in 0..3 {
                c[3 * v + u] = (0..3).map(|w| maps[v][(u, w)] * h[3 * v + w]).sum();
            }
        }
        (h, c)
    }

    fn gauge(&self) -> f64 {
        let d = self.model.diagonal();
        d.iter().map(|&i| self.x[i]).sum::<f64>() / d.len() as f64
    }
}

/// `d det(tensor(g)) / d g`.
fn det_gradient(g: &[f64; 6]) -> [f64; 6] {
    let t = geometry::tensor(g);
    let cof = Matrix3::from_fn(|r, s| {
        let rows: Vec<usize> = (0..3).filter(|&i| i != r).collect();
        let cols: Vec<usize> = (0..3).filter(|&i| i != s).collect();
        let minor = t[(rows[0], cols[0])] * t[(rows[1], cols[1])]
            - t[(rows[0], cols[1])] * t[(rows[1], cols[0])];
        if (r + s) % 2 == 0 { minor } else { -minor }
    });
    std::array::from_fn(|c| {
        let mut e = [0.0; 6];
        e[c] = 1.0;
        cof.dot(&geometry::tensor(&e))
    })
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
        let n = self.g.len();
        let maps = self.model.maps(&self.x.as_slice()[..self.nq()]);
        let mut r = DVector::zeros(self.n_rows());
        for (k, g) in self.g.iter().enumerate() {
            let (_, c) = self.corrected(&maps, g);
            r[k] = self.data_weight * (geometry::ct(&c) - self.x[self.c_bar_at()]);
            r[n + k] = self.data_weight * self.curl_weight * (c[2] - c[3]);
            if self.model.uses_det() {
                let det = geometry::tensor(&c).determinant();
                r[2 * n + k] = self.data_weight * (det - self.x[self.det_at()]) / self.det_scale;
            }
        }
        let base = self.rows_per_sample() * n;
        for (i, prior) in self.prior.iter().enumerate() {
            r[base + i] = (self.x[i] - prior) / PRIOR_SIGMA;
        }
        for i in 0..6 {
            r[base + self.nq() + i] = self.x[self.beta_at() + i] / OFFSET_PRIOR_NT_M;
        }
        r[base + self.prior_rows()] = GAUGE_WEIGHT * (self.gauge() - 1.0);
        Some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let n = self.g.len();
        let nq = self.nq();
        let maps = self.model.maps(&self.x.as_slice()[..nq]);
        let mut j = DMatrix::zeros(self.n_rows(), self.n_params());
        let mut row = vec![0.0; self.n_params()];
        for (k, g) in self.g.iter().enumerate() {
            let (h, c) = self.corrected(&maps, g);
            let ct = geometry::ct(&c).max(1e-12);
            let t = geometry::tensor(&c);
            let ct_grad: [f64; 6] = std::array::from_fn(|i| {
                let mut e = [0.0; 6];
                e[i] = 1.0;
                t.dot(&geometry::tensor(&e)) / ct
            });
            let mut curl = [0.0; 6];
            curl[2] = self.curl_weight;
            curl[3] = -self.curl_weight;
            let mut kinds: Vec<([f64; 6], usize, Option<usize>)> =
                vec![(ct_grad, k, Some(self.c_bar_at())), (curl, n + k, None)];
            if self.model.uses_det() {
                let dg = det_gradient(&c).map(|d| d / self.det_scale);
                kinds.push((dg, 2 * n + k, Some(self.det_at())));
            }
            for (dr_dc, r_index, constant) in kinds {
                row.iter_mut().for_each(|v| *v = 0.0);
                self.model.add_q_derivative(&dr_dc, &h, &mut row);
                // d c_v / d beta_v = -L_v
                for v in 0..2 {
                    for w in 0..3 {
                        let d: f64 = (0..3).map(|u| dr_dc[3 * v + u] * maps[v][(u, w)]).sum();
                        row[self.beta_at() + 3 * v + w] = -d;
                    }
                }
                if let Some(at) = constant {
                    row[at] = -1.0
                        / if at == self.det_at() {
                            self.det_scale
                        } else {
                            1.0
                        };
                }
                for (col, value) in row.iter().enumerate() {
                    j[(r_index, col)] = self.data_weight * value;
                }
            }
        }
        let base = self.rows_per_sample() * n;
        for i in 0..nq {
            j[(base + i, i)] = 1.0 / PRIOR_SIGMA;
        }
        for i in 0..6 {
            j[(base + nq + i, self.beta_at() + i)] = 1.0 / OFFSET_PRIOR_NT_M;
        }
        let d = self.model.diagonal();
        for &i in &d {
            j[(base + self.prior_rows(), i)] = GAUGE_WEIGHT / d.len() as f64;
        }
        Some(j)
    }
}

/// Fits `model` to the samples; `noise_nt_m` is the expected noise of a `C_T` residual (it
/// weighs the data against the prior of [`Model::Mixing`]).
pub fn fit_invariants(
    model: &Model,
    samples: &Samples,
    curl_weight: f64,
    noise_nt_m: f64,
) -> Result<InvariantFit, FitError> {
    let g = samples.g_mid;
    let n = g.len();
    if n < 50 {
        return Err(format!("{n} samples cannot determine the ground model").into());
    }
    let nq = model.q_len();
    let start_q = model.start();
    let maps = model.maps(&start_q);
    // The offset change starts at the mean over the rotation, where a rotation through all
    // orientations puts it (the rotating tensor averages out).
    let mut beta0 = [0.0; 6];
    for row in g {
        for i in 0..6 {
            beta0[i] += row[i] / n as f64;
        }
    }
    let first: Vec<[f64; 6]> = g.iter().map(|row| correct(&maps, &beta0, row)).collect();
    let c_bar = first.iter().map(geometry::ct).sum::<f64>() / n as f64;
    let det_bar = first
        .iter()
        .map(|c| geometry::tensor(c).determinant())
        .sum::<f64>()
        / n as f64;
    let mut x: Vec<f64> = start_q.clone();
    x.extend(beta0);
    x.push(c_bar);
    if model.uses_det() {
        x.push(det_bar);
    }
    // The data rows are weighed by how far they really scatter about the model, not by the
    // noise alone: when the rotation centre wanders, C_T varies by several nT/m, and data
    // weighed as if they were good to the noise would overrule the priors and trade a
    // component's rotation for a constant. First pass: the scatter before any fit; second:
    // the first pass's.
    let spread_before = ct_spread(&first);
    let mut problem = Problem {
        model,
        prior: start_q,
        g,
        curl_weight,
        data_weight: 1.0 / noise_nt_m.max(spread_before).max(1e-6),
        det_scale: c_bar * c_bar,
        x: DVector::from_vec(x),
    };
    let mut report = None;
    for pass in 0..2 {
        let (solved, r) = LevenbergMarquardt::new().minimize(problem);
        problem = solved;
        if !r.termination.was_successful() {
            return Err(not_converged("the ground fit", &r.termination));
        }
        report = Some(r);
        if pass == 0 {
            let res = problem.residuals().expect("residuals are always computed");
            let ct_rms = (res.rows(0, n).norm_squared() / n as f64).sqrt() / problem.data_weight;
            problem.data_weight = 1.0 / ct_rms.max(noise_nt_m).max(1e-6);
        }
    }
    let report = report.expect("two passes ran");
    let data_sigma = 1.0 / problem.data_weight;
    let r = problem.residuals().expect("residuals are always computed");
    let jac = problem.jacobian().expect("the Jacobian is always computed");
    let n_data = problem.rows_per_sample() * n;
    let blocks = TimeBlocks::new(samples.t_s);
    let block_of_row = |row: usize| (row < n_data).then(|| blocks.of(row % n));
    let cov_full = robust_covariance(&jac, &r, &block_of_row, blocks.count())
        .ok_or("the ground rotation does not determine the model: the orientations leave some combination unseen")?;
    let keep = nq + 6;
    let cov = cov_full.view((0, 0), (keep, keep)).into_owned();
    let cov_at_floor = samples.noise_floor_nt_m.and_then(|floor| {
        // White residuals of the floor's size: (J^T J)^-1 with the data rows at that noise.
        let mut scaled = jac.clone();
        let k = data_sigma / floor;
        for row in 0..n_data {
            scaled.row_mut(row).scale_mut(k);
        }
        (scaled.transpose() * &scaled)
            .try_inverse()
            .map(|c| c.view((0, 0), (keep, keep)).into_owned())
    });
    let q: Vec<f64> = problem.x.as_slice()[..nq].to_vec();
    if let Some(&far) = model
        .diagonal()
        .iter()
        .find(|&&i| (q[i] - problem.prior[i]).abs() > 0.1)
    {
        return Err(format!(
            "the invariants do not fit the model with sensible scales (one went to {:.3}): C_T varies for another reason than the scales; the instrument was likely not turned about its centre, or a source moved",
            q[far]
        ).into());
    }
    let beta = problem.beta();
    let maps = model.maps(&q);
    let corrected: Vec<[f64; 6]> = g.iter().map(|s| problem.corrected(&maps, s).1).collect();
    let spread = ct_spread(&corrected);
    let curl = curl_rms(&corrected);
    Ok(InvariantFit {
        q,
        beta,
        cov,
        cov_at_floor,
        ct_spread_nt_m: spread,
        curl_rms_nt_m: curl,
        termination: format!("{:?}", report.termination),
        evaluations: report.number_of_evaluations,
    })
}

/// The corrected components `L_v (g_mid_v - beta_v)` of one sample.
pub fn correct(maps: &[Matrix3<f64>; 2], beta: &[f64; 6], g_mid: &[f64; 6]) -> [f64; 6] {
    Component::ALL.map(|c| {
        let v = c.index() / 3;
        (0..3)
            .map(|w| maps[v][(c.field_axis(), w)] * (g_mid[3 * v + w] - beta[3 * v + w]))
            .sum()
    })
}

#[cfg(test)]
mod tests;
