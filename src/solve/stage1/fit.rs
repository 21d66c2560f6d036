//! Stage 1's least squares: the Gram matrices of each baseline accumulated per held-out fold
//! in one pass over the flight ([`Sums`]), each component's fit at the order its held-out
//! residual chooses, and the per-block residual figures that find outlier blocks.

use nalgebra::{DMatrix, DVector};

use super::settings::Settings;
use crate::coefficients::apply::{Corrector, Temperatures};
use crate::coefficients::savgol::SavitzkyGolay;
use crate::coefficients::{CoefficientFile, ComponentCoefficients, Row};
use crate::geometry::{self, Baseline, Component, Fluxgates};
use crate::log::Log;
use crate::progress::{Cancel, Progress, Silent};
use crate::solve::error::SolveError;
use crate::solve::warning::Warning;

/// The refusal of a selection that leaves the fit no sample (`selection` in words).
pub(super) fn no_usable_samples(log: &Log, selection: &str) -> SolveError {
    SolveError::Unsolvable(format!(
        "no usable flight samples in {} ({selection})",
        log.source.display()
    ))
}

/// Gram matrices of one baseline: features of fluxgate m (static, derivatives), an intercept,
/// then the three targets `T_n[u]`, all shifted by a reference sample.
pub(super) struct Gram {
    pub(super) folds: [DMatrix<f64>; 2],
    pub(super) counts: [usize; 2],
}

/// Number of feature columns (static + derivatives) for derivative order h.
pub(super) fn features(h: usize) -> usize {
    3 * (1 + h)
}

/// With the heads' temperatures, the Gram's last columns (after the three targets): `tau_n`,
/// `tau_m`, `T_n[a] tau_n` and `T_m[a] tau_m` (readings shifted), each head's core temperature
/// `tau` from the reference.
const TEMPERATURE_COLUMNS: usize = 8;

/// The temperature columns of component `u` for a Gram of `nf` features.
fn temperature_columns(nf: usize, u: usize) -> [usize; 4] {
    let base = nf + 4;
    [base, base + 1, base + 2 + u, base + 5 + u]
}

/// The heads' core temperatures stage 1 fits with, and the temperature they refer to.
#[derive(Debug, Clone, Copy)]
pub(super) struct Thermal<'a> {
    pub(super) core_c: &'a [[f64; 4]],
    pub(super) reference_c: f64,
}

/// Ridge on the temperature terms, in standardised units: it holds what heads that move
/// together leave undetermined (their split) near zero and leaves the rest untouched.
const TEMPERATURE_RIDGE: f64 = 1e-3;

impl Gram {
    pub(super) fn total(&self) -> DMatrix<f64> {
        &self.folds[0] + &self.folds[1]
    }

    /// The rows summed (a baseline's own: fewer than the other's where one of its heads has no
    /// temperature).
    pub(super) fn rows(&self) -> usize {
        self.counts[0] + self.counts[1]
    }
}

/// Solves the least-squares fit of target `y` (a column of the Gram) on the first `p` feature
/// columns plus the intercept, and the columns `extra` (held by a small ridge); returns beta
/// with the intercept after the features and `extra` last (`None` when the normal matrix is
/// not positive definite).
pub(super) fn least_squares(
    g: &DMatrix<f64>,
    max_features: usize,
    p: usize,
    y: usize,
    extra: &[usize],
) -> Option<DVector<f64>> {
    let cols: Vec<usize> = (0..p)
        .chain(std::iter::once(max_features))
        .chain(extra.iter().copied())
        .collect();
    let k = cols.len();
    let a = DMatrix::from_fn(k, k, |i, j| g[(cols[i], cols[j])]);
    let b = DVector::from_fn(k, |i, _| g[(cols[i], y)]);
    let d = DVector::from_fn(k, |i, _| 1.0 / a[(i, i)].sqrt().max(1e-300));
    let ridge = |i: usize| if i > p { TEMPERATURE_RIDGE } else { 0.0 };
    let scaled = DMatrix::from_fn(k, k, |i, j| {
        a[(i, j)] * d[i] * d[j] + if i == j { ridge(i) } else { 0.0 }
    });
    let rhs = DVector::from_fn(k, |i, _| b[i] * d[i]);
    let chol = scaled.cholesky()?;
    let z = chol.solve(&rhs);
    Some(DVector::from_fn(k, |i, _| z[i] * d[i]))
}

/// Residual sum of squares of `beta` (features, intercept, `extra`) for target `y` under Gram
/// `g`.
pub(super) fn rss(
    g: &DMatrix<f64>,
    max_features: usize,
    beta: &DVector<f64>,
    y: usize,
    extra: &[usize],
) -> f64 {
    let p = beta.len() - 1 - extra.len();
    let cols: Vec<usize> = (0..p)
        .chain(std::iter::once(max_features))
        .chain(extra.iter().copied())
        .collect();
    // r = y - sum beta_i x_i: w = [-beta, +1 on y].
    let mut w: Vec<(usize, f64)> = cols
        .iter()
        .zip(beta.iter())
        .map(|(&c, &b)| (c, -b))
        .collect();
    w.push((y, 1.0));
    let mut s = 0.0;
    for &(i, wi) in &w {
        for &(j, wj) in &w {
            s += wi * wj * g[(i, j)];
        }
    }
    s.max(0.0)
}

/// Condition number of the centred, standardised design of the first `p` feature columns.
pub(super) fn condition_number(g: &DMatrix<f64>, max_features: usize, p: usize, n: usize) -> f64 {
    let n = n as f64;
    let mean = |i: usize| g[(i, max_features)] / n;
    let c = DMatrix::from_fn(p, p, |i, j| g[(i, j)] - n * mean(i) * mean(j));
    let d: Vec<f64> = (0..p).map(|i| 1.0 / c[(i, i)].max(1e-300).sqrt()).collect();
    let corr = DMatrix::from_fn(p, p, |i, j| c[(i, j)] * d[i] * d[j]);
    let eig = corr.symmetric_eigenvalues();
    let max = eig.max();
    let min = eig.min().max(max * 1e-32);
    (max / min).sqrt()
}

/// Smallest rms variation of fluxgate m's field along any direction, nT (the excitation).
pub(super) fn excitation_nt(g: &DMatrix<f64>, max_features: usize, n: usize) -> f64 {
    let nf = n as f64;
    let mean = |i: usize| g[(i, max_features)] / nf;
    let c = DMatrix::from_fn(3, 3, |i, j| (g[(i, j)] - nf * mean(i) * mean(j)) / nf);
    c.symmetric_eigenvalues().min().max(0.0).sqrt()
}

/// The pass over the flight that sums one baseline's Gram matrices.
pub(super) struct Accumulation<'a> {
    pub(super) log: &'a Log,
    pub(super) mask: &'a [bool],
    pub(super) sg: &'a SavitzkyGolay,
    pub(super) hmax: usize,
    pub(super) t_first: f64,
    pub(super) block_s: f64,
    pub(super) cancel: &'a Cancel,
    pub(super) thermal: Option<Thermal<'a>>,
}

impl Accumulation<'_> {
    /// Sums `z z^T` per fold for the pair `(n, m)`; `None` when cancelled. Also returns the
    /// number of samples used.
    pub(super) fn run(
        &self,
        (n, m): (usize, usize),
        shift: &[f64],
        progress: &dyn Progress,
    ) -> Option<(Gram, usize)> {
        let nf = features(self.hmax);
        let dim = nf
            + 4
            + if self.thermal.is_some() {
                TEMPERATURE_COLUMNS
            } else {
                0
            };
        let half = self.sg.half();
        let mut sums = [vec![0.0; dim * dim], vec![0.0; dim * dim]];
        let mut counts = [0usize; 2];
        let mut z = vec![0.0; dim];
        let mut done = 0u64;
        for seg in &self.log.segments {
            done += seg.len() as u64;
            if seg.len() <= 2 * half {
                continue;
            }
            let samples: &[Fluxgates] = &self.log.b_nt[seg.clone()];
            for k in half..seg.len() - half {
                let i = seg.start + k;
                if k % 65536 == 0 {
                    if self.cancel.is_cancelled() {
                        return None;
                    }
                    progress.advance(done - seg.len() as u64 + k as u64);
                }
                if !self.mask[i] {
                    continue;
                }
                if let Some(t) = &self.thermal
                    && !(t.core_c[i][n].is_finite() && t.core_c[i][m].is_finite())
                {
                    continue;
                }
                let fold = (((self.log.t_s[i] - self.t_first) / self.block_s).floor() as i64)
                    .rem_euclid(2) as usize;
                z[..3].copy_from_slice(&samples[k][m]);
                for j in 1..=self.hmax {
                    z[3 * j..3 * j + 3].copy_from_slice(&self.sg.derivative(samples, m, j, k));
                }
                z[nf] = 1.0;
                z[nf + 1..nf + 4].copy_from_slice(&samples[k][n]);
                if let Some(t) = &self.thermal {
                    let tau_n = t.core_c[i][n] - t.reference_c;
                    let tau_m = t.core_c[i][m] - t.reference_c;
                    z[nf + 4] = tau_n;
                    z[nf + 5] = tau_m;
                    for a in 0..3 {
                        z[nf + 6 + a] = (samples[k][n][a] - shift[nf + 1 + a]) * tau_n;
                        z[nf + 9 + a] = (samples[k][m][a] - shift[a]) * tau_m;
                    }
                }
                for (v, s) in z.iter_mut().zip(shift) {
                    *v -= s;
                }
                let g = &mut sums[fold];
                for r in 0..dim {
                    let zr = z[r];
                    let row = &mut g[r * dim..(r + 1) * dim];
                    for c in r..dim {
                        row[c] += zr * z[c];
                    }
                }
                counts[fold] += 1;
            }
            progress.advance(done);
        }
        let folds = sums.map(|s| {
            let mut g = DMatrix::from_row_slice(dim, dim, &s);
            g.fill_lower_triangle_with_upper_triangle();
            g
        });
        Some((Gram { folds, counts }, counts[0] + counts[1]))
    }
}

/// Both baselines' Gram matrices over the selected flight, and what they were summed from.
pub(super) struct Sums {
    /// Per baseline (x, z).
    pub(super) grams: [Gram; 2],
    /// The pairs `(n, m)` of the baselines.
    pub(super) pairs: [(usize, usize); 2],
    /// Per baseline, the first used sample's values the data were shifted by (features,
    /// intercept, targets), for precision in the sums.
    pub(super) shift: [Vec<f64>; 2],
    pub(super) used: usize,
    /// Highest derivative order tried.
    pub(super) hmax: usize,
    /// The temperature the terms refer to, when the flight has the heads' temperatures.
    pub(super) reference_c: Option<f64>,
}

impl Sums {
    /// One pass over the samples `mask` keeps, the two baselines on two threads; refused when
    /// too few samples are usable.
    pub(super) fn accumulate(
        log: &Log,
        mask: &[bool],
        settings: &Settings,
        sg: &SavitzkyGolay,
        (progress, cancel): (&dyn Progress, &Cancel),
        selection: &str,
        thermal: Option<Thermal>,
    ) -> Result<Sums, SolveError> {
        let hmax = settings.max_order;
        let nf = features(hmax);
        // Features, intercept, three targets, and the temperature columns (never shifted).
        let dim = nf
            + 1
            + 3
            + if thermal.is_some() {
                TEMPERATURE_COLUMNS
            } else {
                0
            };
        let half = sg.half();
        // The reference sample the data are shifted by, for precision in the Gram sums.
        let first = log
            .segments
            .iter()
            .filter(|s| s.len() > 2 * half)
            .flat_map(|s| s.start + half..s.end - half)
            .find(|&i| mask[i]);
        let Some(first) = first else {
            return Err(no_usable_samples(log, selection));
        };
        let pairs = [Component::Gxx.pair(), Component::Gxz.pair()];
        let shift = pairs.map(|(n, m)| {
            let mut s = vec![0.0; dim];
            s[..3].copy_from_slice(&log.b_nt[first][m]);
            s[nf + 1..nf + 4].copy_from_slice(&log.b_nt[first][n]);
            s
        });
        let total: usize = log.segments.iter().map(|s| s.len()).sum();
        progress.phase("stage 1: fitting the flight", total as u64);
        let job = Accumulation {
            log,
            mask,
            sg,
            hmax,
            t_first: log.t_s[first],
            block_s: settings.block_s,
            cancel,
            thermal,
        };
        // One thread per baseline: the two Gram matrices are independent.
        let (x, z) = std::thread::scope(|scope| {
            let other = std::thread::Builder::new()
                .name("stage1-z".into())
                .spawn_scoped(scope, || job.run(pairs[1], &shift[1], &Silent))
                .expect("spawning a worker thread");
            let x = job.run(pairs[0], &shift[0], progress);
            (x, other.join().expect("the stage-1 worker does not panic"))
        });
        let (Some((gx, used)), Some((gz, used_z))) = (x, z) else {
            return Err(SolveError::Cancelled);
        };
        let needed = 20 * (nf + 1);
        // (A baseline uses fewer where one of its heads has no temperature.)
        let used = used.min(used_z);
        if used < needed {
            return Err(SolveError::Unsolvable(format!(
                "only {used} usable flight samples in {} ({selection}); at least {needed} are needed",
                log.source.display()
            )));
        }
        Ok(Sums {
            grams: [gx, gz],
            pairs,
            shift,
            used,
            hmax,
            reference_c: thermal.map(|t| t.reference_c),
        })
    }

    /// Refuses a flight that does not move the field at a fluxgate along some axis; warns when
    /// a fold is empty (the order is then chosen without held-out data).
    pub(super) fn check_excitation(
        &self,
        log: &Log,
        settings: &Settings,
        warnings: &mut Vec<Warning>,
    ) -> Result<(), SolveError> {
        let nf = features(self.hmax);
        for (b, g) in self.grams.iter().enumerate() {
            let e = excitation_nt(&g.total(), nf, g.rows());
            if e < settings.min_excitation_nt {
                return Err(SolveError::Unsolvable(format!(
                    "the flight in {} does not excite the fit: the field at fluxgate {} varies by only {e:.1} nT rms along its least-varied axis (at least {:.0} nT is needed); fly the rectangle with turns and let the bird swing",
                    log.source.display(),
                    self.pairs[b].1,
                    settings.min_excitation_nt
                )));
            }
            if g.counts.contains(&0)
                && !warnings
                    .iter()
                    .any(|w| matches!(w, Warning::NoHeldOut { .. }))
            {
                warnings.push(Warning::NoHeldOut {
                    block_s: settings.block_s,
                });
            }
        }
        Ok(())
    }

    /// Held-out RMS (nT/m) of each derivative order 0..=hmax for target `y` of baseline `b`:
    /// fit on one fold, score on the other, both ways (infinite where a fold is empty or the
    /// fit singular).
    fn heldout(&self, b: usize, y: usize, baseline_m: f64, extra: &[usize]) -> Vec<f64> {
        let g = &self.grams[b];
        let nf = features(self.hmax);
        (0..=self.hmax)
            .map(|h| {
                let p = features(h);
                let mut s = 0.0;
                for (train, test) in [(0, 1), (1, 0)] {
                    if g.counts[train] == 0 || g.counts[test] == 0 {
                        return f64::INFINITY;
                    }
                    match least_squares(&g.folds[train], nf, p, y, extra) {
                        Some(beta) => s += rss(&g.folds[test], nf, &beta, y, extra),
                        None => return f64::INFINITY,
                    }
                }
                (s / g.rows() as f64).sqrt() / baseline_m
            })
            .collect()
    }

    /// Component `c`'s coefficients at the order the held-out residual chooses, with that
    /// order, the held-out RMS per order and the condition number.
    pub(super) fn component(
        &self,
        c: Component,
        baseline_m: f64,
        settings: &Settings,
    ) -> Result<(ComponentCoefficients, usize, Vec<f64>, f64), SolveError> {
        let b = match c.baseline() {
            Baseline::X => 0,
            Baseline::Z => 1,
        };
        let nf = features(self.hmax);
        let u = c.field_axis();
        let y = nf + 1 + u;
        let extra: Vec<usize> = match self.reference_c {
            Some(_) => temperature_columns(nf, u).to_vec(),
            None => Vec::new(),
        };
        let heldout = self.heldout(b, y, baseline_m, &extra);
        let mut order = 0;
        for h in 1..=self.hmax {
            if heldout[h] < heldout[order] * (1.0 - settings.order_gain) {
                order = h;
            }
        }
        let total = self.grams[b].total();
        let p = features(order);
        let beta = least_squares(&total, nf, p, y, &extra).ok_or_else(|| {
            SolveError::Unsolvable(format!(
                "{}: the least-squares problem is singular (the flight lacks excitation)",
                c.name()
            ))
        })?;
        let cond = condition_number(&total, nf, p, self.grams[b].rows());
        let s = &self.shift[b];
        let static_row = [beta[0], beta[1], beta[2]];
        let derivatives: Vec<[f64; 3]> = (1..=order)
            .map(|j| [beta[3 * j], beta[3 * j + 1], beta[3 * j + 2]])
            .collect();
        // Undo the shift: y - beta.x - c0 with c0 = intercept + s_y - beta.s_x.
        let mut c0 = beta[p] + s[y];
        for i in 0..p {
            c0 -= beta[i] * s[i];
        }
        let mut n = Row::unit(u);
        let mut m = Row::new(static_row, derivatives);
        if !extra.is_empty() {
            // The temperature terms, unshifted: T_n[u] = ... + alpha T_n[u] tau_n + beta tau_n
            // + kappa T_m[u] tau_m + nu tau_m (SPEC.md section 4, version 2).
            // In the order of `temperature_columns`: tau_n, tau_m, T_n[u] tau_n, T_m[u] tau_m.
            let [beta_t, nu, alpha, kappa] = [1, 2, 3, 4].map(|k| beta[p + k]);
            let (s_n, s_m) = (s[y], s[u]);
            let mut per_c = [0.0; 3];
            per_c[u] = -alpha;
            n.static_per_c = Some(per_c);
            n.offset_nt_per_c = Some(-(beta_t - alpha * s_n));
            let mut per_c = [0.0; 3];
            per_c[u] = kappa;
            m.static_per_c = Some(per_c);
            m.offset_nt_per_c = Some(nu - kappa * s_m);
        }
        let entry = ComponentCoefficients {
            pair: [c.pair().0, c.pair().1],
            field_axis: c.field_axis_name().to_string(),
            baseline_m,
            n,
            m,
            offset_nt: -c0,
            scale: 1.0,
        };
        Ok((entry, order, heldout, cond))
    }
}

/// What one least-squares pass gives.
pub(super) struct Pass {
    pub(super) coefficients: CoefficientFile,
    /// Per component: order, held-out RMS per order, condition number.
    pub(super) fits: Vec<(Component, usize, Vec<f64>, f64)>,
    pub(super) used: usize,
}

/// Residual figures of a coefficient set over the selected samples, from the formula itself.
pub(super) struct Figures {
    pub(super) before: [f64; 7],
    pub(super) after: [f64; 7],
    pub(super) count: usize,
    /// Per time block (by index from the log's start): sums of squared residuals per
    /// component, and the sample count.
    pub(super) blocks: std::collections::BTreeMap<usize, ([f64; 6], usize)>,
    /// Per time block, the sums of the residuals (how much of them is slow).
    pub(super) block_sums: std::collections::BTreeMap<usize, [f64; 6]>,
    /// The corrected components' own sample-to-sample noise.
    pub(super) noise: crate::solve::statistics::WhiteNoise,
}

pub(super) fn figures(
    log: &Log,
    coefficients: &CoefficientFile,
    temperatures: Temperatures,
    mask: &[bool],
    t0: f64,
    block_s: f64,
) -> Result<Figures, SolveError> {
    let corrector = Corrector::new(coefficients)?;
    let baselines = log.info.baselines();
    let t_end = log.t_s.last().copied().unwrap_or(t0);
    let n_blocks = (((t_end - t0) / block_s).floor().max(0.0) as usize) + 1;
    let block_of =
        |i: usize| (((log.t_s[i] - t0) / block_s).floor().max(0.0) as usize).min(n_blocks - 1);
    let keep = |i: usize| mask[i];
    Ok(corrector.fold(
        log,
        temperatures,
        Some(&keep),
        || Figures {
            before: [0.0; 7],
            after: [0.0; 7],
            count: 0,
            blocks: Default::default(),
            block_sums: Default::default(),
            noise: Default::default(),
        },
        |f, i, row| {
            let raw = geometry::raw_components(&log.b_nt[i], &baselines);
            let block = f.blocks.entry(block_of(i)).or_insert(([0.0; 6], 0));
            let sums = f.block_sums.entry(block_of(i)).or_insert([0.0; 6]);
            for c in 0..6 {
                f.before[c] += raw[c] * raw[c];
                f.after[c] += row[c] * row[c];
                block.0[c] += row[c] * row[c];
                sums[c] += row[c];
            }
            block.1 += 1;
            f.noise.push(i, row);
            f.before[6] += geometry::ct(&raw).powi(2);
            f.after[6] += geometry::ct(&row).powi(2);
            f.count += 1;
        },
        |a, b| {
            for c in 0..7 {
                a.before[c] += b.before[c];
                a.after[c] += b.after[c];
            }
            a.count += b.count;
            a.noise.merge(&b.noise);
            for (k, y) in b.blocks {
                let x = a.blocks.entry(k).or_insert(([0.0; 6], 0));
                for c in 0..6 {
                    x.0[c] += y.0[c];
                }
                x.1 += y.1;
            }
            for (k, y) in b.block_sums {
                let x = a.block_sums.entry(k).or_insert([0.0; 6]);
                for c in 0..6 {
                    x[c] += y[c];
                }
            }
        },
    ))
}

impl Figures {
    /// The share of component `c`'s residual that is slow: the blocks' means' part of its sum
    /// of squares.
    pub(super) fn slow_share(&self, c: usize) -> f64 {
        let slow: f64 = self
            .blocks
            .iter()
            .filter_map(|(k, b)| {
                let s = self.block_sums.get(k)?;
                (b.1 > 0).then(|| s[c] * s[c] / b.1 as f64)
            })
            .sum();
        slow / self.after[c].max(1e-300)
    }
}

/// Blocks whose residual RMS in some component is over `factor` times that component's median
/// block RMS (blocks with at least half the usual samples take part).
pub(super) fn outlier_blocks(f: &Figures, factor: f64) -> Vec<usize> {
    let full = f.blocks.values().map(|b| b.1).max().unwrap_or(0);
    let judged: Vec<&([f64; 6], usize)> = f
        .blocks
        .values()
        .filter(|b| b.1 * 2 >= full.max(1))
        .collect();
    if judged.len() < 4 {
        return Vec::new();
    }
    let rms = |b: &([f64; 6], usize), c: usize| (b.0[c] / b.1 as f64).sqrt();
    let medians: Vec<f64> = (0..6)
        .map(|c| {
            let mut v: Vec<f64> = judged.iter().map(|b| rms(b, c)).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    f.blocks
        .iter()
        .filter(|(_, b)| b.1 > 0 && (0..6).any(|c| rms(b, c) > factor * medians[c]))
        .map(|(&k, _)| k)
        .collect()
}
