//! The statistics the stages share: the white noise of the components, time blocks, and the
//! covariance of a least-squares estimate that stays honest when the residuals are correlated
//! or of another size than assumed ([`robust_covariance`]).

use nalgebra::{DMatrix, DVector};

/// White noise of the six components, estimated from fourth differences of consecutive samples
/// (a smooth signal cancels in them; white noise of sd s gives 70 s^2). Fed in log order.
#[derive(Debug, Clone, Default)]
pub(crate) struct WhiteNoise {
    recent: std::collections::VecDeque<(usize, [f64; 6])>,
    sum: [f64; 6],
    count: usize,
}

impl WhiteNoise {
    const TAPS: [f64; 5] = [1.0, -4.0, 6.0, -4.0, 1.0];

    /// Takes sample `index` (consecutive indices continue a run; any other starts a new one).
    pub fn push(&mut self, index: usize, g: [f64; 6]) {
        if self.recent.back().is_some_and(|(i, _)| *i + 1 != index) {
            self.recent.clear();
        }
        self.recent.push_back((index, g));
        if self.recent.len() > 5 {
            self.recent.pop_front();
        }
        if self.recent.len() == 5 {
            for c in 0..6 {
                let d: f64 = Self::TAPS
                    .iter()
                    .zip(&self.recent)
                    .map(|(t, (_, row))| t * row[c])
                    .sum();
                self.sum[c] += d * d;
            }
            self.count += 1;
        }
    }

    /// Adds another estimate's sums (the run at the seam is not bridged).
    pub fn merge(&mut self, other: &WhiteNoise) {
        for c in 0..6 {
            self.sum[c] += other.sum[c];
        }
        self.count += other.count;
    }

    /// The noise sd of each component, nT/m (`None` before five consecutive samples).
    pub fn per_component(&self) -> Option<[f64; 6]> {
        (self.count > 0).then(|| self.sum.map(|s| (s / self.count as f64 / 70.0).sqrt()))
    }
}

/// RMS over rows of the six components of the curl `g_zx - g_xz` (zero for a true gradient
/// tensor, which is symmetric); 0 for no rows.
pub(crate) fn curl_rms(rows: &[[f64; 6]]) -> f64 {
    use crate::geometry::Component;
    let (zx, xz) = (Component::Gzx.index(), Component::Gxz.index());
    let sum: f64 = rows.iter().map(|row| (row[zx] - row[xz]).powi(2)).sum();
    (sum / rows.len().max(1) as f64).sqrt()
}

/// How much `C_T` varies over rows of the six components (its population standard deviation),
/// nT/m: zero where the instrument turns in a uniform gradient with perfect coefficients.
pub(crate) fn ct_spread(rows: &[[f64; 6]]) -> f64 {
    let cts: Vec<f64> = rows.iter().map(crate::geometry::ct).collect();
    mean_and_std(&cts).1
}

/// Mean and standard deviation (population) of the values.
pub(crate) fn mean_and_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// One sigma from a variance: NaN stays NaN (a covariance that failed must not read as 0).
pub(crate) fn sd(variance: f64) -> f64 {
    if variance.is_nan() {
        f64::NAN
    } else {
        variance.max(0.0).sqrt()
    }
}

/// Length of the time blocks of [`robust_covariance`], s.
pub(crate) const BLOCK_S: f64 = 1.0;
/// Samples grouped into consecutive [`BLOCK_S`] blocks of time.
pub(crate) struct TimeBlocks {
    block: Vec<usize>,
    count: usize,
}

impl TimeBlocks {
    /// Blocks of the samples at times `t_s` (non-decreasing); only blocks that hold samples
    /// are counted, so a jump in time costs nothing.
    pub fn new(t_s: &[f64]) -> TimeBlocks {
        let t0 = t_s.first().copied().unwrap_or(0.0);
        let mut block = Vec::with_capacity(t_s.len());
        let (mut count, mut last) = (0usize, None);
        for t in t_s {
            let b = ((t - t0) / BLOCK_S).floor();
            if last != Some(b) {
                count += 1;
                last = Some(b);
            }
            block.push(count - 1);
        }
        TimeBlocks { block, count }
    }
    pub fn of(&self, sample: usize) -> usize {
        self.block[sample]
    }
    pub fn count(&self) -> usize {
        self.count
    }
}

/// Covariance of a least-squares estimate whose residuals are correlated along the
/// recording: `H^-1 S H^-1` with `H = J^T J` and `S` the Newey-West sum of the time blocks'
/// scores `J_b^T r_b`, with Bartlett weights over a bandwidth chosen from the scores' own
/// correlation ([`bandwidth`]), times `G / (G - p)` for `G` blocks and `p` parameters; each
/// variance is at least what the blocks alone (no lags) give. Rows for which `block_of_row` is
/// `None` (priors, constraints) carry information of known variance and enter `S` as `J^T J`.
/// With white residuals of the right size this is the usual `(J^T J)^-1`; with residuals that
/// are correlated or of another size it is what the estimate's scatter really is. `None` when
/// `H` is singular.
pub(crate) fn robust_covariance(
    jac: &DMatrix<f64>,
    residuals: &DVector<f64>,
    block_of_row: &dyn Fn(usize) -> Option<usize>,
    blocks: usize,
) -> Option<DMatrix<f64>> {
    let p = jac.ncols();
    let h = normal_matrix(jac);
    let h_inv = h.clone().try_inverse()?;
    if !h_inv.iter().all(|v| v.is_finite()) {
        return None;
    }
    let last = blocks.saturating_sub(1);
    let block: Vec<Option<usize>> = (0..jac.nrows())
        .map(|row| block_of_row(row).map(|b| b.min(last)))
        .collect();
    // Each run of consecutive rows in one block as one product (`J_run^T r_run`).
    let mut scores = DMatrix::<f64>::zeros(p, blocks.max(1));
    let mut start = 0;
    for run in block.chunk_by(|a, b| a == b) {
        if let Some(b) = run[0] {
            let n = run.len();
            scores
                .column_mut(b)
                .gemv_tr(1.0, &jac.rows(start, n), &residuals.rows(start, n), 1.0);
        }
        start += run.len();
    }
    let mut known = DMatrix::<f64>::zeros(p, p);
    for (row, b) in block.iter().enumerate() {
        if b.is_none() {
            let j = jac.row(row);
            known += j.transpose() * j;
        }
    }
    covariance_of_scores(&h_inv, &scores, &known)
}

/// `J^T J` for a tall Jacobian (tens of MB for a long rotation): a few thousand rows at a
/// time, each block's transpose (in the cache) times the block as one matrix product, at
/// several times the speed of a dot product per entry and without a transposed copy of it all.
pub(crate) fn normal_matrix(jac: &DMatrix<f64>) -> DMatrix<f64> {
    const ROWS: usize = 2048;
    let mut h = DMatrix::zeros(jac.ncols(), jac.ncols());
    for start in (0..jac.nrows()).step_by(ROWS) {
        let block = jac.rows(start, ROWS.min(jac.nrows() - start));
        h.gemm(1.0, &block.transpose(), &block, 1.0);
    }
    // (A product's two triangles may differ in the last bits.)
    h.fill_lower_triangle_with_upper_triangle();
    h
}

/// [`robust_covariance`] from its parts: `h_inv` the inverse of the (weighted) normal matrix,
/// `scores` one column per time block (`sum over its rows of w r x`), `known` the normal
/// matrix's part of known variance (priors).
pub(crate) fn covariance_of_scores(
    h_inv: &DMatrix<f64>,
    scores: &DMatrix<f64>,
    known: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let (meat, lag0) = meats(scores, h_inv.ncols());
    let sandwich = |m: &DMatrix<f64>| h_inv * (m + known) * h_inv;
    let mut cov = sandwich(&meat);
    floor_variances(&mut cov, &sandwich(&lag0));
    Some(cov)
}

/// The scores' covariance with their lags (Bartlett weights over the bandwidth the scores
/// show) and without, both scaled for `p` parameters fitted on few blocks: the sandwich's
/// meat.
fn meats(scores: &DMatrix<f64>, p: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let used = used_blocks(scores);
    let small_sample = if used > p {
        used as f64 / (used - p) as f64
    } else {
        2.0
    };
    let (meat, lag0) = block_covariances(scores);
    (meat * small_sample, lag0 * small_sample)
}

/// The blocks that have a score.
fn used_blocks(scores: &DMatrix<f64>) -> usize {
    (0..scores.ncols())
        .filter(|&b| scores.column(b).norm() > 0.0)
        .count()
}

/// The scores' covariance with their lags (Bartlett weights over the bandwidth the scores
/// show) and without, as they are.
fn block_covariances(scores: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>) {
    let lag0 = scores * scores.transpose();
    let mut meat = lag0.clone();
    let g = scores.ncols();
    let l = bandwidth(scores);
    for lag in 1..=(l.floor() as usize).min(g.saturating_sub(1)) {
        let w = 1.0 - lag as f64 / (l + 1.0);
        let a = scores.columns(0, g - lag);
        let b = scores.columns(lag, g - lag);
        let cross = a * b.transpose();
        meat += (&cross + cross.transpose()) * w;
    }
    (meat, lag0)
}

/// Keeps each variance of `cov` at least `floor`'s (the no-lag sandwich's), scaling its row
/// and column.
fn floor_variances(cov: &mut DMatrix<f64>, floor: &DMatrix<f64>) {
    let p = cov.ncols();
    for i in 0..p {
        if cov[(i, i)] < floor[(i, i)] && cov[(i, i)] > 0.0 {
            let k = (floor[(i, i)] / cov[(i, i)]).sqrt();
            for j in 0..p {
                cov[(i, j)] *= k;
                cov[(j, i)] *= k;
            }
        }
    }
}

/// The most sweeps an eigen-decomposition may take before [`weighed_against_priors`] gives up.
const EIGEN_ITERATIONS: usize = 10_000;

/// A least-squares fit with priors, the data weighed by what they are worth: the estimate
/// and its covariance.
///
/// The normal equations `(D + P) x = b_D + b_P` (`normal`, with the priors' part `priors`)
/// trust the data as if their residuals were white once weighted. Where the residuals are
/// slow (a temperature model's misfit over minutes) and so are the regressors (temperature
/// terms), the data's information overstates what they determine, by as much as the scores'
/// covariance (the sandwich's meat, from `scores`) exceeds it; such a fit moves a term its
/// data hardly determine far from its prior. Here the parameters the priors touch (`t`) are
/// weighed: the data's information on them with the others (`f`) profiled out, `I =
/// D_tt - D_tf D_ff^-1 D_ft`, and the same profiled scores' meat `M_t`, give the data's
/// honest information `I M_t^-1 I` (generalised least squares in the scores: in whitened
/// coordinates `I^1/2 R^-1 I^1/2`, `R = I^-1/2 M_t I^-1/2` with its eigenvalues kept at least
/// 1, so that no direction counts for more than white data would, nor one the few blocks'
/// meat happens to miss), and that is what meets the priors. `M_t` is taken as it is: a
/// small-sample factor for the parameters fitted is the sigmas' business, and here it would
/// jump with the blocks' count (twice at as many blocks as parameters, forty times at one
/// more). A few dozen blocks' meat is rough: on white data its eigenvalues spread about 1 (up
/// to `(1 + sqrt(n / G))^2` for `n` directions and `G` blocks), so white data too are weighed
/// down a little at random towards the priors; counting only what passes that edge was
/// measured, and gave most of the gain away (docs/METHOD.md). The other parameters follow
/// from the weighed ones, `x_f = D_ff^-1 (b_f - D_ft x_t)`: weighing them too would mix the blocks'
/// sampling noise into terms white data determine. The covariance is the sandwich of that
/// estimator (`A M A^T` for `x = A b_D + ...`) plus the priors' own part, each variance at
/// least the no-lag sandwich's. Where no eigenvalue of `R` is above 1 this is the plain fit
/// and its sandwich (`(D + P)^-1 (M + P) (D + P)^-1`); so it is without priors. `None` when
/// a matrix is singular or an eigen-decomposition does not converge.
pub(crate) fn weighed_against_priors(
    normal: (&DMatrix<f64>, &DVector<f64>),
    priors: (&DMatrix<f64>, &DVector<f64>),
    scores: &DMatrix<f64>,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let p = normal.0.ncols();
    // Scaled for precision by the full normal matrix's diagonal; parameters nothing touches
    // stay at zero.
    let scale: Vec<f64> = (0..p)
        .map(|i| {
            let v = normal.0[(i, i)];
            if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }
        })
        .collect();
    let free: Vec<usize> = (0..p)
        .filter(|&i| scale[i] > 0.0 && priors.0[(i, i)] == 0.0)
        .collect();
    let held: Vec<usize> = (0..p)
        .filter(|&i| scale[i] > 0.0 && priors.0[(i, i)] > 0.0)
        .collect();
    let k = free.len() + held.len();
    let block = |m: &DMatrix<f64>, rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |i, j| {
            m[(rows[i], cols[j])] * scale[rows[i]] * scale[cols[j]]
        })
    };
    let part = |v: &DVector<f64>, rows: &[usize]| {
        DVector::from_fn(rows.len(), |i, _| v[rows[i]] * scale[rows[i]])
    };
    let data = normal.0 - priors.0;
    let data_b = normal.1 - priors.1;
    let (d_ff, d_ft, d_tt) = (
        block(&data, &free, &free),
        block(&data, &free, &held),
        block(&data, &held, &held),
    );
    let (b_f, b_t) = (part(&data_b, &free), part(&data_b, &held));
    let prior_tt = block(priors.0, &held, &held);
    let prior_b = part(priors.1, &held);
    let scores_of = |rows: &[usize]| {
        DMatrix::from_fn(rows.len(), scores.ncols(), |i, c| {
            scores[(rows[i], c)] * scale[rows[i]]
        })
    };
    let (s_f, s_t) = (scores_of(&free), scores_of(&held));
    // The others profiled out.
    let d_ff_inv = if free.is_empty() {
        DMatrix::zeros(0, 0)
    } else {
        d_ff.cholesky()?.inverse()
    };
    let g = &d_ff_inv * &d_ft;
    let mut info = &d_tt - d_ft.transpose() * &g;
    info.fill_lower_triangle_with_upper_triangle();
    let profiled_scores = &s_t - g.transpose() * &s_f;
    let (meat_t, _) = block_covariances(&profiled_scores);
    // The profiled information's range, and its square roots there; R there, each
    // eigenvalue kept at least 1.
    let (values, vectors) = if held.is_empty() {
        (DVector::zeros(0), DMatrix::zeros(0, 0))
    } else {
        let eig = info.try_symmetric_eigen(f64::EPSILON, EIGEN_ITERATIONS)?;
        (eig.eigenvalues, eig.eigenvectors)
    };
    let top = values.iter().copied().fold(0.0, f64::max);
    let range: Vec<usize> = (0..held.len())
        .filter(|&i| values[i] > top * 1e-12)
        .collect();
    let r = range.len();
    let v = DMatrix::from_fn(held.len(), r, |i, j| vectors[(i, range[j])]);
    let root = DVector::from_fn(r, |j, _| values[range[j]].sqrt());
    let mut ratio = v.transpose() * &meat_t * &v;
    for i in 0..r {
        for j in 0..r {
            ratio[(i, j)] /= root[i] * root[j];
        }
    }
    ratio.fill_lower_triangle_with_upper_triangle();
    let r_inv = if r == 0 {
        DMatrix::zeros(0, 0)
    } else {
        let re = ratio.try_symmetric_eigen(f64::EPSILON, EIGEN_ITERATIONS)?;
        let kept = DVector::from_fn(r, |i, _| 1.0 / re.eigenvalues[i].max(1.0));
        &re.eigenvectors * DMatrix::from_diagonal(&kept) * re.eigenvectors.transpose()
    };
    let left = &v * DMatrix::from_diagonal(&root);
    let through = &left * &r_inv * DMatrix::from_diagonal(&root.map(|x| 1.0 / x)) * v.transpose();
    let mut h = &left * &r_inv * left.transpose() + &prior_tt;
    h.fill_lower_triangle_with_upper_triangle();
    let h_inv = if held.is_empty() {
        DMatrix::zeros(0, 0)
    } else {
        h.cholesky()?.inverse()
    };
    // x = A b_D + c, in the order free, held.
    let (nf, nt) = (free.len(), held.len());
    let mut a = DMatrix::zeros(k, k);
    let a_t = &h_inv * &through;
    // x_t = a_t (b_t - g^T b_f) + h_inv b_P
    a.view_mut((nf, 0), (nt, nf))
        .copy_from(&(-&a_t * g.transpose()));
    a.view_mut((nf, nf), (nt, nt)).copy_from(&a_t);
    // x_f = d_ff^-1 b_f - g x_t
    let a_tf = a.view((nf, 0), (nt, k)).clone_owned();
    let mut a_f = -&g * a_tf;
    {
        let mut lead = a_f.view_mut((0, 0), (nf, nf));
        lead += &d_ff_inv;
    }
    a.view_mut((0, 0), (nf, k)).copy_from(&a_f);
    let c_t = &h_inv * &prior_b;
    let c = DVector::from_iterator(k, (-&g * &c_t).iter().chain(c_t.iter()).copied());
    let b_all = DVector::from_iterator(k, b_f.iter().chain(b_t.iter()).copied());
    let x_scaled = &a * b_all + c;
    // The priors' own part, through the map from the priors' information to x.
    let mut lift = DMatrix::zeros(k, nt);
    lift.view_mut((0, 0), (nf, nt)).copy_from(&(-&g));
    lift.view_mut((nf, 0), (nt, nt)).fill_with_identity();
    let known = &lift * &h_inv * &prior_tt * &h_inv * lift.transpose();
    let order: Vec<usize> = free.iter().chain(&held).copied().collect();
    let (meat, lag0) = meats(&scores_of(&order), k);
    let mut cov_scaled = &a * meat * a.transpose() + &known;
    floor_variances(&mut cov_scaled, &(&a * lag0 * a.transpose() + &known));
    let mut x = DVector::zeros(p);
    let mut cov = DMatrix::zeros(p, p);
    for (i, &li) in order.iter().enumerate() {
        x[li] = x_scaled[i] * scale[li];
        for (j, &lj) in order.iter().enumerate() {
            cov[(li, lj)] = cov_scaled[(i, j)] * scale[li] * scale[lj];
        }
    }
    (x.iter().chain(cov.iter()).all(|v| v.is_finite())).then_some((x, cov))
}

/// Andrews' (1991) bandwidth for Bartlett weights from an AR(1) fit to each parameter's
/// standardised block scores, in blocks, between 1 and a quarter of the blocks.
fn bandwidth(scores: &DMatrix<f64>) -> f64 {
    let g = scores.ncols();
    if g < 8 {
        return 1.0;
    }
    let (mut num, mut den) = (0.0, 0.0);
    for row in scores.row_iter() {
        let energy: f64 = row.iter().map(|x| x * x).sum();
        if energy <= 0.0 {
            continue;
        }
        let lag1: f64 = (0..g - 1).map(|b| row[b] * row[b + 1]).sum();
        let rho = (lag1 / energy).clamp(-0.97, 0.97);
        let s4 = (1.0 - rho * rho).powi(2);
        num += 4.0 * rho * rho * s4 / ((1.0 - rho).powi(6) * (1.0 + rho).powi(2));
        den += s4 / (1.0 - rho).powi(4);
    }
    if den <= 0.0 {
        return 1.0;
    }
    (1.1447 * (num / den * g as f64).cbrt()).clamp(1.0, g as f64 / 4.0)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A fit of `y = a u + c s` with `u` fast, `s` slow, `c` drawn from its prior, and the
    /// noise white plus a slow misfit: its normal equations (the prior on `c`), the scores of
    /// its residual in blocks of 100 samples, and the truth.
    fn slow_misfit(
        rng: &mut rand_chacha::ChaCha8Rng,
        misfit: f64,
        prior_sd: f64,
    ) -> (Normal2, DMatrix<f64>, [f64; 2]) {
        use rand::Rng;
        use rand_distr::{Distribution, Normal};
        let (n, block) = (3600, 100);
        let white = Normal::new(0.0, 1.0).unwrap();
        let truth = [1.0, prior_sd * white.sample(rng)];
        let (k, phase) = (
            rng.random_range(1..=3) as f64,
            rng.random_range(0.0..std::f64::consts::TAU),
        );
        let rows: Vec<([f64; 2], f64)> = (0..n)
            .map(|i| {
                let t = i as f64 / n as f64;
                let x = [white.sample(rng), (std::f64::consts::TAU * 1.5 * t).sin()];
                let slow = misfit * (std::f64::consts::TAU * k * t + phase).sin();
                (
                    x,
                    truth[0] * x[0] + truth[1] * x[1] + slow + white.sample(rng),
                )
            })
            .collect();
        let mut data = DMatrix::zeros(2, 2);
        let mut b = DVector::zeros(2);
        for (x, y) in &rows {
            let x = DVector::from_column_slice(x);
            data += &x * x.transpose();
            b += &x * *y;
        }
        let mut priors = DMatrix::zeros(2, 2);
        priors[(1, 1)] = 1.0 / (prior_sd * prior_sd);
        let plain = (&data + &priors).cholesky().unwrap().solve(&b);
        let scores = DMatrix::from_fn(2, n / block, |r, c| {
            rows[c * block..(c + 1) * block]
                .iter()
                .map(|(x, y)| x[r] * (y - x[0] * plain[0] - x[1] * plain[1]))
                .sum()
        });
        ((&data + &priors, b, priors), scores, truth)
    }

    type Normal2 = (DMatrix<f64>, DVector<f64>, DMatrix<f64>);

    #[test]
    fn data_weighed_by_their_worth_give_a_slow_term_back_to_its_prior() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let prior_sd = 0.1;
        let trials = 200;
        // Squared errors of the slow term, plain and weighed; the same of the fast one; how
        // often each is within 3 of its sigma; the fast term's largest move.
        let (mut slow, mut fast, mut within) = ([0.0; 2], [0.0; 2], [0; 2]);
        let mut fast_moved: f64 = 0.0;
        for _ in 0..trials {
            let ((n, b, priors), scores, truth) = slow_misfit(&mut rng, 1.0, prior_sd);
            let plain = n.clone().cholesky().unwrap().solve(&b);
            let plain_cov =
                covariance_of_scores(&n.clone().try_inverse().unwrap(), &scores, &priors).unwrap();
            let zero = DVector::zeros(2);
            let (x, cov) = weighed_against_priors((&n, &b), (&priors, &zero), &scores).unwrap();
            for (k, (x, cov)) in [(&plain, &plain_cov), (&x, &cov)].into_iter().enumerate() {
                slow[k] += (x[1] - truth[1]).powi(2);
                fast[k] += (x[0] - truth[0]).powi(2);
                if (x[1] - truth[1]).abs() < 3.0 * cov[(1, 1)].sqrt() {
                    within[k] += 1;
                }
            }
            fast_moved = fast_moved.max((x[0] - plain[0]).abs() / cov[(0, 0)].sqrt());
        }
        let rms = |sq: f64| (sq / trials as f64).sqrt();
        // The misfit's projection on the slow regressor: the plain fit takes it all, more
        // than three times the prior's own error, and its sandwich sigma misses it often.
        assert!(rms(slow[0]) > 3.0 * prior_sd, "plain {}", rms(slow[0]));
        assert!(
            within[0] < 180,
            "plain: {} of {trials} within 3 sigma",
            within[0]
        );
        // Weighed, the term stays near its prior (under half the plain error), with a sigma
        // that holds it clearly more often (a sandwich of 36 blocks is short of 99.7 % either
        // way).
        assert!(rms(slow[1]) < 1.5 * prior_sd, "weighed {}", rms(slow[1]));
        assert!(
            rms(slow[1]) < 0.5 * rms(slow[0]),
            "weighed {}",
            rms(slow[1])
        );
        assert!(
            within[1] >= 184 && within[1] >= within[0] + 8,
            "weighed: {} of {trials} within 3 sigma, plain {}",
            within[1],
            within[0]
        );
        // The fast term, which white data determine, keeps its estimate.
        assert!(rms(fast[1]) < 1.05 * rms(fast[0]), "fast {fast:?}");
        assert!(
            fast_moved < 1.0,
            "the fast term moved by {fast_moved} sigma"
        );
    }

    #[test]
    fn where_the_scores_say_the_data_are_white_the_weighed_fit_is_the_plain_one() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let ((n, b, priors), scores, _) = slow_misfit(&mut rng, 1.0, 0.1);
        // Scores far smaller than the normal matrix says: no direction is worth less than
        // white data, so nothing is weighed.
        let scores = scores * 1e-3;
        let zero = DVector::zeros(2);
        let plain = n.clone().cholesky().unwrap().solve(&b);
        let (x, cov) = weighed_against_priors((&n, &b), (&priors, &zero), &scores).unwrap();
        assert!(
            (&x - &plain).norm() < 1e-9 * plain.norm(),
            "{x} against {plain}"
        );
        let sandwich =
            covariance_of_scores(&n.clone().try_inverse().unwrap(), &scores, &priors).unwrap();
        assert!(
            (&cov - &sandwich).norm() < 1e-9 * sandwich.norm(),
            "{cov} against {sandwich}"
        );
    }

    #[test]
    fn without_priors_the_weighed_fit_is_the_plain_one() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let ((n, b, priors), scores, _) = slow_misfit(&mut rng, 0.3, 0.1);
        let data = &n - &priors;
        let zero = (DMatrix::zeros(2, 2), DVector::zeros(2));
        let plain = data.clone().cholesky().unwrap().solve(&b);
        let (x, cov) = weighed_against_priors((&data, &b), (&zero.0, &zero.1), &scores).unwrap();
        assert!(
            (&x - &plain).norm() < 1e-9 * plain.norm(),
            "{x} against {plain}"
        );
        // ... and its covariance the plain fit's sandwich.
        let h_inv = data.try_inverse().unwrap();
        let sandwich = covariance_of_scores(&h_inv, &scores, &zero.0).unwrap();
        assert!((&cov - &sandwich).norm() < 1e-9 * sandwich.norm());
    }

    #[test]
    fn mean_and_std_is_the_population_one_and_nothing_is_zero() {
        let (mean, std) = mean_and_std(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(mean, 2.5);
        assert!((std - 1.25f64.sqrt()).abs() < 1e-15);
        assert_eq!(mean_and_std(&[]), (0.0, 0.0));
    }

    #[test]
    fn a_sigma_from_a_variance_keeps_a_failure_visible() {
        assert!(sd(f64::NAN).is_nan());
        assert_eq!(sd(-1e-18), 0.0);
        assert_eq!(sd(4.0), 2.0);
    }

    #[test]
    fn the_curl_of_a_symmetric_tensor_is_zero_and_of_others_its_rms() {
        // Order gxx, gyx, gzx, gxz, gyz, gzz: the curl is gzx - gxz.
        let symmetric = [[1.0, 2.0, 3.0, 3.0, 5.0, 6.0]; 4];
        assert_eq!(curl_rms(&symmetric), 0.0);
        let rows = [
            [0.0, 0.0, 3.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 5.0, 0.0, 0.0],
        ];
        assert!((curl_rms(&rows) - 17f64.sqrt()).abs() < 1e-15);
        assert_eq!(curl_rms(&[]), 0.0);
    }

    #[test]
    fn the_ct_spread_is_how_far_ct_varies() {
        // C_T of a tensor with only gzx is |gzx|: 3 and 5 spread by 1.
        let rows = [
            [0.0, 0.0, 3.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, -5.0, 0.0, 0.0, 0.0],
        ];
        assert!((ct_spread(&rows) - 1.0).abs() < 1e-15);
        // Two tensors of the same C_T (8.5 squared, with gyy = -(gxx + gzz)): no spread.
        let turned = [
            [2.0, 0.5, 1.0, 1.0, 0.0, -1.0],
            [-1.0, -0.5, 0.0, 0.0, 1.0, -1.0],
        ];
        assert!(ct_spread(&turned) < 1e-12);
    }
}
