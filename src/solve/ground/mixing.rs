//! The full-tensor ground stage (beyond the paper). After stage 1 each baseline's three
//! components are its reference fluxgate's error matrix applied to the true column, `g_mid[:, v]
//! = A_n g[:, v]`, so one scale per component cannot undo n's misalignment and
//! non-orthogonality. Here each baseline gets a 3x3 mixing matrix `M_v` (18 terms), in one of two
//! ways:
//!
//! - **With the attitude** (frame source `AHRS`): [`super::attitude`] fits `A_n` against the AHRS,
//!   and `M_v = s_v A_n^-1`, with the two baseline scales `s_v` (their ratio; the baselines'
//!   mean is the info message's, their ratio from the curl-free condition) and the offset change
//!   from the tensor seen through the attitude. The corrected tensor is then in the AHRS body
//!   frame, as SPEC.md section 1 defines the instrument frame.
//! - **Without it** (frame source `reference fluxgates`): the 18 terms are fitted on the
//!   invariants (`C_T`, the determinant and the curl-free condition) with a weak prior towards
//!   the scale-only stage's `diag(p)`. No invariant sees how the reference fluxgates are turned
//!   against the AHRS, so the frame is then theirs; when the off-diagonal terms are not much
//!   better determined than the prior, the caller keeps the scale-only result.

use nalgebra::{DMatrix, DVector, Matrix3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::attitude::FrameFit;
use super::invariant::{self, InvariantFit, Model, PRIOR_SIGMA};
use super::samples::GroundSamples;
use crate::coefficients::{CoefficientFile, Row};
use crate::geometry::{self, Baseline, Component};
use crate::solve::error::FitError;
use crate::solve::statistics::{TimeBlocks, ct_spread, curl_rms, robust_covariance, sd};

/// The two mixing matrices: `g[:, v] = M_v g_mid[:, v]` for v = x (fluxgates 0, 2) and z (1, 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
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

    fn from_matrices(m: &[Matrix3<f64>; 2]) -> Mixing {
        let a = |m: &Matrix3<f64>| [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]));
        Mixing {
            x: a(&m[0]),
            z: a(&m[1]),
        }
    }

    /// The two matrices, x and z.
    pub fn matrices(&self) -> [Matrix3<f64>; 2] {
        [self.x, self.z].map(|m| Matrix3::from_fn(|r, c| m[r][c]))
    }

    fn of(&self, b: Baseline) -> &[[f64; 3]; 3] {
        match b {
            Baseline::X => &self.x,
            Baseline::Z => &self.z,
        }
    }

    /// Corrected components from stage-1 components.
    pub fn apply(&self, g_mid: &[f64; 6]) -> [f64; 6] {
        invariant::correct(&self.matrices(), &[0.0; 6], g_mid)
    }

    /// Corrected components with a fitted offset change (in corrected components) removed.
    pub fn correct_with(&self, g_mid: &[f64; 6], offset: &[OffsetChange]) -> [f64; 6] {
        let mut c = self.apply(g_mid);
        for (v, o) in c.iter_mut().zip(offset) {
            *v -= o.nt_m;
        }
        c
    }

    /// The six diagonal terms, in component order (the exported `scale`s).
    pub fn diagonal(&self) -> [f64; 6] {
        Component::ALL.map(|c| self.of(c.baseline())[c.field_axis()][c.field_axis()])
    }
}

/// The body-fixed gradient offset of one component on the ground, relative to the flight.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct OffsetChange {
    pub component: Component,
    #[serde(rename = "nT_m")]
    pub nt_m: f64,
    pub sigma: f64,
}

/// Where the frame of the corrected tensor comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum FrameSource {
    /// The reference fluxgates fitted against the attitude: the AHRS body frame.
    #[serde(rename = "AHRS")]
    Ahrs,
    /// No attitude: the reference fluxgates' own axes (up to their small rotation).
    #[serde(rename = "reference fluxgates")]
    ReferenceFluxgates,
}

impl FrameSource {
    /// The name shown to the user and written in the file.
    pub fn name(self) -> &'static str {
        match self {
            FrameSource::Ahrs => "AHRS",
            FrameSource::ReferenceFluxgates => "reference fluxgates",
        }
    }
}

/// The fitted mixing, its uncertainties and how well the data determine it.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct MixingFit {
    pub frame_source: FrameSource,
    pub mixing: Mixing,
    /// One-sigma uncertainty of each term, in the layout of `mixing`, the common scale's
    /// included.
    pub sigma: Mixing,
    /// The body-fixed gradient offset the ground's fluxgate offsets add since the flight, in
    /// corrected components (not exported into the coefficients).
    pub offset_change: Vec<OffsetChange>,
    /// Without the attitude: largest ratio of an off-diagonal term's uncertainty to the
    /// prior's (near 1: the data say nothing about it).
    pub worst_prior_ratio: Option<f64>,
    /// With the attitude: the ratio of the two baselines' scales, `s_x / s_z`, and its sd.
    pub baseline_ratio: Option<(f64, f64)>,
    /// Standard deviation of `C_T` over the rotation after the fit, nT/m.
    pub ct_spread_nt_m: f64,
    /// RMS of `g_zx - g_xz` after the fit, nT/m.
    pub curl_rms_nt_m: f64,
    /// The reference fluxgates against the AHRS, when they were fitted.
    pub frame: Option<FrameFit>,
    pub termination: String,
}

/// The offset change `M_v beta_v` of a fit, with sd from beta's covariance.
fn offset_change(maps: &[Matrix3<f64>; 2], fit: &InvariantFit, nq: usize) -> Vec<OffsetChange> {
    let model = OFFSET_MODEL_SHARE * fit.ct_spread_nt_m;
    let mut out = Vec::new();
    for c in Component::ALL {
        let v = c.index() / 3;
        let u = c.field_axis();
        let row: Vec<f64> = (0..3).map(|w| maps[v][(u, w)]).collect();
        let value: f64 = (0..3).map(|w| row[w] * fit.beta[3 * v + w]).sum();
        let mut var = 0.0;
        for a in 0..3 {
            for b in 0..3 {
                var += row[a] * row[b] * fit.cov[(nq + 3 * v + a, nq + 3 * v + b)];
            }
        }
        out.push(OffsetChange {
            component: c,
            nt_m: value,
            sigma: sd(var).hypot(model),
        });
    }
    out
}

fn summary(maps: &[Matrix3<f64>; 2], fit: &InvariantFit, g: &[[f64; 6]]) -> (f64, f64) {
    let corrected: Vec<[f64; 6]> = g
        .iter()
        .map(|row| invariant::correct(maps, &fit.beta, row))
        .collect();
    (ct_spread(&corrected), curl_rms(&corrected))
}

/// The five symmetric traceless basis tensors.
pub(crate) fn traceless_basis() -> [Matrix3<f64>; 5] {
    let e = |r: usize, c: usize| {
        let mut m = Matrix3::zeros();
        m[(r, c)] = 1.0;
        m[(c, r)] = 1.0;
        m
    };
    let mut xx = Matrix3::zeros();
    xx[(0, 0)] = 1.0;
    xx[(1, 1)] = -1.0;
    let mut zz = Matrix3::zeros();
    zz[(2, 2)] = 1.0;
    zz[(1, 1)] = -1.0;
    [xx, zz, e(0, 1), e(0, 2), e(1, 2)]
}

/// The six measured components of a tensor `t[(u, v)] = dB_u / dv`.
fn components_of(t: &Matrix3<f64>) -> [f64; 6] {
    geometry::components_of_jacobian(t)
}

/// A linear least-squares fit `J x = y` with the time-block covariance and the residuals' rms.
fn linear_fit(
    jac: DMatrix<f64>,
    y: DVector<f64>,
    block_of_row: &dyn Fn(usize) -> Option<usize>,
    blocks: usize,
) -> Option<(DVector<f64>, DMatrix<f64>, f64)> {
    let jt = jac.transpose();
    let x = (&jt * &jac).try_inverse()? * (&jt * &y);
    let r = &jac * &x - y;
    let cov = robust_covariance(&jac, &r, block_of_row, blocks)?;
    let rms = (r.norm_squared() / r.len().max(1) as f64).sqrt();
    Some((x, cov, rms))
}

/// The part of a ground fit's residual that does not average out over a rotation, as a share
/// of the residual's rms: the cross's finite-difference error turns with the instrument but is
/// not a turned tensor, and its mean over the orientations looks like a body-fixed offset (in
/// simulation up to a third of the residual of an ideal instrument).
pub(crate) const OFFSET_MODEL_SHARE: f64 = 1.0 / 3.0;

/// How much larger the baselines' scale ratio's sigma may come out with the field's leakage
/// fitted beside it than without, for the leakage to be fitted ([`from_frame`]): 1.6 on the
/// fixtures' rotation over the whole sphere, thousands about one body axis alone.
const LEAKAGE_SIGMA_GROWTH: f64 = 3.0;

/// The mixing from the reference fluxgates fitted against the AHRS: `M_v = s_v A_n^-1`, with
/// `common_sigma` the relative sd of the common scale (field or tolerance, and baselines).
///
/// Both remaining fits are linear and neither relies on `C_T` staying constant: the baselines'
/// scale ratio from the curl-free condition (`g_zx` of the x baseline equals `g_xz` of the z
/// baseline at any position, so the rotation centre's wander does not touch it; beside a
/// constant, a leakage of the field is fitted, what the static rows leave in the curl), and the
/// offset change from the corrected tensor being one tensor of the local level frame seen
/// through the attitude, plus a body-fixed offset (the wander and the AHRS's lag change that
/// tensor along the rotation; both average out of a constant and widen its sigma instead).
pub fn from_frame(
    samples: &GroundSamples,
    frame: FrameFit,
    common_sigma: f64,
) -> Result<MixingFit, FitError> {
    let inverse = [0, 1].map(|n| frame.a(n).try_inverse());
    let [Some(fx), Some(fz)] = inverse else {
        return Err("a reference fluxgate's fitted matrix is singular".into());
    };
    let f = [fx, fz];
    // s_x a - s_z b = k + l . B with s_x + s_z = 2: s_x (a + b) - k - l . B = 2 b, over the
    // samples with attitude (those the frame was fitted on). `l . B` is what the two
    // baselines' static rows leave of the field itself in `g_zx - g_xz` (the joint fit's
    // rows are not exact: its temperature terms, the heads' split); left out, that leakage,
    // which turns with the instrument as the site's tensor does, went into the ratio: 1.6 %
    // (16 sigma) on one instrument of 30, a few sigma on four more, with every effect of
    // docs/ACCURACY.md on.
    let (zx, xz) = (Component::Gzx.index(), Component::Gxz.index());
    let frame_samples = &samples.frame;
    // The components in the AHRS frame, at the samples with attitude.
    let in_frame: Vec<[f64; 6]> = frame_samples
        .iter()
        .map(|s| invariant::correct(&f, &[0.0; 6], &samples.g_mid[s.sample]))
        .collect();
    let jac = DMatrix::from_fn(frame_samples.len(), 5, |k, c| {
        let (sample, g) = (&frame_samples[k], &in_frame[k]);
        // The field at the centre, in units of 50,000 nT (the fit's columns of one size).
        let field = (sample.centred_nt[0] + sample.centred_nt[1]) * (0.5 / 50_000.0);
        match c {
            0 => g[zx] + g[xz],
            1 => -1.0,
            _ => field[c - 2],
        }
    });
    let y = DVector::from_fn(frame_samples.len(), |k, _| 2.0 * in_frame[k][xz]);
    let frame_blocks = TimeBlocks::new(&frame_samples.iter().map(|s| s.t_s).collect::<Vec<_>>());
    let block_of = |row| Some(frame_blocks.of(row));
    let undetermined =
        "the rotation does not make g_zx vary: the baselines' scale ratio is not determined";
    let constant_only = linear_fit(
        jac.columns(0, 2).into_owned(),
        y.clone(),
        &block_of,
        frame_blocks.count(),
    )
    .ok_or(undetermined)?;
    // A rotation about one body axis alone turns g_zx (or g_xz) as it turns the field: the
    // leakage then cannot be told from the ratio, whose sigma shows it. There the constant
    // alone, as before the leakage.
    let (x, cov, _) = match linear_fit(jac, y, &block_of, frame_blocks.count()) {
        Some(fit)
            if fit.1[(0, 0)].sqrt() <= LEAKAGE_SIGMA_GROWTH * constant_only.1[(0, 0)].sqrt() =>
        {
            fit
        }
        _ => constant_only,
    };
    let s = [x[0], 2.0 - x[0]];
    let s_sigma = sd(cov[(0, 0)]);
    let maps = [f[0] * s[0], f[1] * s[1]];
    // The offset change: c(t) = R^T G R + beta over the samples with attitude.
    let basis = traceless_basis();
    let m = frame_samples.len();
    let mut jac = DMatrix::zeros(6 * m, 11);
    let mut y = DVector::zeros(6 * m);
    for (k, fs) in frame_samples.iter().enumerate() {
        let r = fs.nav_from_body.matrix();
        let c = invariant::correct(&maps, &[0.0; 6], &samples.g_mid[fs.sample]);
        for (b, e) in basis.iter().enumerate() {
            let body = components_of(&(r.transpose() * e * r));
            for i in 0..6 {
                jac[(6 * k + i, b)] = body[i];
            }
        }
        for i in 0..6 {
            jac[(6 * k + i, 5 + i)] = 1.0;
            y[6 * k + i] = c[i];
        }
    }
    let (x, beta_cov, residual_rms) = linear_fit(
        jac,
        y,
        &|row| Some(frame_blocks.of(row / 6)),
        frame_blocks.count(),
    )
    .ok_or("the attitude does not turn enough to tell the offset change from the tensor")?;
    let offset_change = Component::ALL
        .iter()
        .map(|c| OffsetChange {
            component: *c,
            nt_m: x[5 + c.index()],
            sigma: sd(beta_cov[(5 + c.index(), 5 + c.index())])
                .hypot(OFFSET_MODEL_SHARE * residual_rms),
        })
        .collect();
    let beta_g_mid: [f64; 6] = {
        // beta in g_mid units, for the C_T summary.
        let b: [f64; 6] = std::array::from_fn(|i| x[5 + i]);
        let inv = maps.map(|m| m.try_inverse().unwrap_or_else(Matrix3::identity));
        invariant::correct(&inv, &[0.0; 6], &b)
    };
    let mut sigma = [Matrix3::zeros(); 2];
    for v in 0..2 {
        let inv = f[v];
        for r in 0..3 {
            for c in 0..3 {
                // d M[r][c] / d A[i][j] = -s inv[r][i] inv[j][c]
                let jrow: Vec<f64> = (0..9)
                    .map(|ij| -s[v] * inv[(r, ij / 3)] * inv[(ij % 3, c)])
                    .collect();
                let mut var = 0.0;
                for a in 0..9 {
                    for b in 0..9 {
                        var += jrow[a] * jrow[b] * frame.cov[(9 * v + a, 9 * v + b)];
                    }
                }
                let value = maps[v][(r, c)];
                var += (value * s_sigma / s[v]).powi(2) + (value * common_sigma).powi(2);
                sigma[v][(r, c)] = sd(var);
            }
        }
    }
    let corrected: Vec<[f64; 6]> = samples
        .g_mid
        .iter()
        .map(|g| invariant::correct(&maps, &beta_g_mid, g))
        .collect();
    let curl = curl_rms(&corrected);
    let ratio = s[0] / s[1];
    Ok(MixingFit {
        frame_source: FrameSource::Ahrs,
        mixing: Mixing::from_matrices(&maps),
        sigma: Mixing::from_matrices(&sigma),
        offset_change,
        worst_prior_ratio: None,
        baseline_ratio: Some((ratio, ratio * s_sigma * (1.0 / s[0] + 1.0 / s[1]))),
        ct_spread_nt_m: ct_spread(&corrected),
        curl_rms_nt_m: curl,
        frame: Some(frame),
        termination: "linear".to_string(),
    })
}

/// Fits the mixing on the invariants alone, drawn towards the scale-only `p` (absolute), with
/// `common_sigma` the relative sd of their common scale.
pub fn from_invariants(
    samples: &GroundSamples,
    p: &[f64; 6],
    curl_weight: f64,
    common_sigma: f64,
) -> Result<MixingFit, FitError> {
    let mean_p = p.iter().sum::<f64>() / 6.0;
    let relative = p.map(|v| v / mean_p);
    let prior = Mixing::from_scales(&relative).matrices();
    let model = Model::Mixing { prior };
    // At most this many samples: a smooth rotation at 40 Hz carries little more.
    const MAX_SAMPLES: usize = 6000;
    let step = samples.g_mid.len().div_ceil(MAX_SAMPLES).max(1);
    let g: Vec<[f64; 6]> = samples.g_mid.iter().step_by(step).copied().collect();
    let t: Vec<f64> = samples.t_s.iter().step_by(step).copied().collect();
    let fit = invariant::fit_invariants(
        &model,
        &invariant::Samples {
            g_mid: &g,
            t_s: &t,
            noise_floor_nt_m: None,
        },
        curl_weight,
        samples.noise_nt_m,
    )?;
    let maps = fit.maps(&model).map(|m| m * mean_p);
    let mut worst: f64 = 0.0;
    let mut sigma = [Matrix3::zeros(); 2];
    for v in 0..2 {
        for r in 0..3 {
            for c in 0..3 {
                let i = 9 * v + 3 * r + c;
                let s = fit.sigma(i);
                if r != c {
                    worst = worst.max(s / PRIOR_SIGMA);
                }
                sigma[v][(r, c)] = (s * mean_p).hypot(maps[v][(r, c)] * common_sigma);
            }
        }
    }
    let (spread, curl) = summary(&maps, &fit, &samples.g_mid);
    Ok(MixingFit {
        frame_source: FrameSource::ReferenceFluxgates,
        mixing: Mixing::from_matrices(&maps),
        sigma: Mixing::from_matrices(&sigma),
        offset_change: offset_change(&maps, &fit, 18),
        worst_prior_ratio: Some(worst),
        baseline_ratio: None,
        ct_spread_nt_m: spread,
        curl_rms_nt_m: curl,
        frame: None,
        termination: fit.termination,
    })
}

/// Stage-1 coefficients (all scales 1) with a mixing folded in: component uv becomes
/// `sum_w M_v[u][w] g_mid_wv`, written in SPEC.md section 4's form with `scale = M_v[u][u]`.
/// Every term is linear in the stage-1 components, temperature terms included, so each is
/// the same weighted sum.
pub fn with_mixing(stage1: &CoefficientFile, mixing: &Mixing) -> CoefficientFile {
    let mut out = stage1.clone();
    for c in Component::ALL {
        let m = mixing.of(c.baseline())[c.field_axis()];
        let scale = m[c.field_axis()];
        let same_baseline: Vec<(f64, &crate::coefficients::ComponentCoefficients)> = Component::ALL
            .into_iter()
            .filter(|o| o.baseline() == c.baseline())
            .map(|o| (m[o.field_axis()] / scale, stage1.components.get(o)))
            .collect();
        for (_, e) in &same_baseline {
            debug_assert!(
                e.n.derivatives.is_empty(),
                "stage 1 keeps n without derivatives"
            );
        }
        let rows = |which: fn(&crate::coefficients::ComponentCoefficients) -> &Row| {
            weighted_row(same_baseline.iter().map(|(w, e)| (*w, which(e))))
        };
        let entry = out.components.get_mut(c);
        entry.n = rows(|e| &e.n);
        entry.m = rows(|e| &e.m);
        entry.offset_nt = same_baseline.iter().map(|(w, e)| w * e.offset_nt).sum();
        entry.scale = scale;
    }
    out
}

/// `sum_k w_k row_k`, term by term: derivative orders up to the longest, temperature terms
/// where any row has them.
fn weighted_row<'a>(rows: impl Iterator<Item = (f64, &'a Row)> + Clone) -> Row {
    let order = rows
        .clone()
        .map(|(_, r)| r.derivatives.len())
        .max()
        .unwrap_or(0);
    let mut out = Row::new([0.0; 3], vec![[0.0; 3]; order]);
    let add = |sum: &mut [f64; 3], w: f64, row: &[f64; 3]| {
        for (s, v) in sum.iter_mut().zip(row) {
            *s += w * v;
        }
    };
    for (w, r) in rows {
        add(&mut out.static_row, w, &r.static_row);
        for (sum, d) in out.derivatives.iter_mut().zip(&r.derivatives) {
            add(sum, w, d);
        }
        if let Some(t) = r.static_per_c {
            add(out.static_per_c.get_or_insert([0.0; 3]), w, &t);
        }
        if let Some(t) = r.offset_nt_per_c {
            *out.offset_nt_per_c.get_or_insert(0.0) += w * t;
        }
    }
    out
}

#[cfg(test)]
mod tests;
