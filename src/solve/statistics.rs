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
    let p = h_inv.ncols();
    let used = (0..scores.ncols())
        .filter(|&b| scores.column(b).norm() > 0.0)
        .count();
    let small_sample = if used > p {
        used as f64 / (used - p) as f64
    } else {
        2.0
    };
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
    let sandwich = |m: &DMatrix<f64>| h_inv * (m * small_sample + known) * h_inv;
    let mut cov = sandwich(&meat);
    let floor = sandwich(&lag0);
    // Keep each variance at least the no-lag one, scaling its row and column.
    for i in 0..p {
        if cov[(i, i)] < floor[(i, i)] && cov[(i, i)] > 0.0 {
            let k = (floor[(i, i)] / cov[(i, i)]).sqrt();
            for j in 0..p {
                cov[(i, j)] *= k;
                cov[(j, i)] *= k;
            }
        }
    }
    Some(cov)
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
