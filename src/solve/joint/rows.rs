//! The rows of the joint fit: which samples of each log it uses, and for one baseline the
//! vector `z` of every quantity a row's model is a linear combination of ([`Layout`]); the
//! fit only ever needs the sums `z z^T` per log and held-out fold ([`Grams`]), and once, for
//! the uncertainties, the residuals' sums per second ([`Scores`]).

use nalgebra::{DMatrix, DVector, Matrix3};

use crate::coefficients::savgol::SavitzkyGolay;
use crate::geometry::{Baseline, Fluxgates};
use crate::log::Log;
use crate::solve::ground::mixing::traceless_basis;
use crate::solve::statistics::BLOCK_S;

/// Which log a row comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// The high-altitude flight: the true gradient is zero.
    Flight = 0,
    /// The ground rotation: the site's gradient, one tensor of the level frame.
    Ground = 1,
}

/// Where each quantity sits in a row's vector `z` (one baseline, fluxgate n the reference, m
/// the other). Readings are shifted by a reference sample, for precision in the sums.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// Highest derivative order.
    pub h: usize,
}

impl Layout {
    /// `T_m[a]`.
    pub fn tm(&self, a: usize) -> usize {
        a
    }
    /// `D^j T_m[a]`, j = 1..=h.
    pub fn deriv(&self, j: usize, a: usize) -> usize {
        3 * j + a
    }
    /// The constant.
    pub fn one(&self) -> usize {
        3 + 3 * self.h
    }
    /// 1 on the ground, 0 in the flight: the ground's own offset change.
    pub fn ground(&self) -> usize {
        self.one() + 1
    }
    /// `tau_n`, the reference head's core temperature from the reference.
    pub fn tau_n(&self) -> usize {
        self.one() + 2
    }
    /// `tau_m`.
    pub fn tau_m(&self) -> usize {
        self.one() + 3
    }
    /// `T_n[u] tau_n`.
    pub fn tn_tau(&self, u: usize) -> usize {
        self.one() + 4 + u
    }
    /// `T_m[a] tau_m`.
    pub fn tm_tau(&self, a: usize) -> usize {
        self.one() + 7 + a
    }
    /// The site's gradient basis tensor `k` seen by component `u` (ground rows).
    pub fn target(&self, u: usize, k: usize) -> usize {
        self.one() + 10 + 5 * u + k
    }
    /// The row's left side, `T_n[u]`.
    pub fn y(&self, u: usize) -> usize {
        self.one() + 25 + u
    }
    pub fn len(&self) -> usize {
        self.one() + 28
    }
    /// The entries that are zero in every flight row (the ground's own).
    fn ground_only(&self, i: usize) -> bool {
        i == self.ground() || (self.target(0, 0)..self.y(0)).contains(&i)
    }
    /// The entries that are the heads' cores (zero in rows without them).
    fn is_core(&self, i: usize) -> bool {
        (self.tau_n()..self.target(0, 0)).contains(&i)
    }
}

/// One used sample.
#[derive(Debug, Clone)]
pub struct Used {
    /// Index in the log.
    pub i: usize,
    /// Its segment, and its place in it.
    pub segment: std::ops::Range<usize>,
    pub k: usize,
    /// Held-out fold (interleaved time blocks), and its one-second block.
    pub fold: usize,
    pub block: usize,
}

/// The used samples of one log and what their rows need beyond the readings.
pub struct LogRows<'a> {
    pub which: Which,
    pub log: &'a Log,
    pub used: Vec<Used>,
    /// Each head's core temperature at every sample of the log, when the fit uses them.
    pub core_c: Option<&'a [[f64; 4]]>,
    /// Ground rows: the attitude at each used sample (`nav_from_body`), lag corrected.
    pub attitude: Vec<Matrix3<f64>>,
    /// One-second blocks the used samples fall into.
    pub blocks: usize,
}

impl<'a> LogRows<'a> {
    /// The samples of `log` that `keep` keeps, at least the filter's half-window from a
    /// segment's end, with finite readings and (when `core_c` is given) a temperature for
    /// every head; `attitude(i)` gives a ground row's attitude (`None`: not used).
    pub fn new(
        which: Which,
        log: &'a Log,
        half: usize,
        keep: &dyn Fn(usize) -> bool,
        core_c: Option<&'a [[f64; 4]]>,
        fold_block_s: f64,
        attitude: &dyn Fn(usize) -> Option<Matrix3<f64>>,
    ) -> LogRows<'a> {
        let t_first = log.t_s.first().copied().unwrap_or(0.0);
        let mut used = Vec::new();
        let mut att = Vec::new();
        let (mut blocks, mut last_block) = (0usize, None);
        for seg in &log.segments {
            if seg.len() <= 2 * half {
                continue;
            }
            for k in half..seg.len() - half {
                let i = seg.start + k;
                if !keep(i) {
                    continue;
                }
                if core_c.is_some_and(|c| c[i].iter().any(|v| !v.is_finite())) {
                    continue;
                }
                let r = match which {
                    Which::Flight => None,
                    Which::Ground => match attitude(i) {
                        Some(r) => Some(r),
                        None => continue,
                    },
                };
                let t = log.t_s[i] - t_first;
                let fold = ((t / fold_block_s).floor() as i64).rem_euclid(2) as usize;
                let b = (t / BLOCK_S).floor() as i64;
                if last_block != Some(b) {
                    blocks += 1;
                    last_block = Some(b);
                }
                used.push(Used {
                    i,
                    segment: seg.clone(),
                    k,
                    fold,
                    block: blocks - 1,
                });
                if let Some(r) = r {
                    att.push(r);
                }
            }
        }
        LogRows {
            which,
            log,
            used,
            core_c,
            attitude: att,
            blocks,
        }
    }

    /// The same rows with other core temperatures: which samples take part does not depend on
    /// the lags or the starts, since a core is finite exactly where its sensor reads.
    pub fn with_cores<'b>(&self, core_c: Option<&'b [[f64; 4]]>) -> LogRows<'b>
    where
        'a: 'b,
    {
        LogRows {
            which: self.which,
            log: self.log,
            used: self.used.clone(),
            core_c,
            attitude: self.attitude.clone(),
            blocks: self.blocks,
        }
    }

    /// Every `stride`-th used sample (for a quick search).
    pub fn thinned(&self, stride: usize) -> LogRows<'a> {
        let keep: Vec<usize> = (0..self.used.len()).step_by(stride.max(1)).collect();
        LogRows {
            which: self.which,
            log: self.log,
            used: keep.iter().map(|&j| self.used[j].clone()).collect(),
            core_c: self.core_c,
            attitude: if self.attitude.is_empty() {
                Vec::new()
            } else {
                keep.iter().map(|&j| self.attitude[j]).collect()
            },
            blocks: self.blocks,
        }
    }
}

/// What a baseline's rows are made with.
pub struct Pair {
    pub baseline: Baseline,
    /// `(n, m)`.
    pub pair: (usize, usize),
    pub baseline_m: f64,
    /// The readings rows are shifted by: `T_n` and `T_m` of a reference sample.
    pub shift_n: [f64; 3],
    pub shift_m: [f64; 3],
    /// The temperature the terms refer to, degrees C.
    pub reference_c: f64,
    /// Ground rows: the map of the true column into stage 1's components (`M_v^-1`).
    pub frame_map: Matrix3<f64>,
}

impl Pair {
    /// The column of the body tensor this baseline measures (x: 0, z: 2).
    fn column(&self) -> usize {
        match self.baseline {
            Baseline::X => 0,
            Baseline::Z => 2,
        }
    }

    /// The row vector of used sample `j` of `rows` into `z` (of length `layout.len()`).
    pub fn fill(
        &self,
        layout: &Layout,
        sg: &SavitzkyGolay,
        rows: &LogRows,
        j: usize,
        basis: &[Matrix3<f64>; 5],
        z: &mut [f64],
    ) {
        let u = &rows.used[j];
        let samples: &[Fluxgates] = &rows.log.b_nt[u.segment.clone()];
        let b = &samples[u.k];
        let (n, m) = self.pair;
        z.fill(0.0);
        for a in 0..3 {
            z[layout.tm(a)] = b[m][a] - self.shift_m[a];
        }
        for jj in 1..=layout.h {
            let d = sg.derivative(samples, m, jj, u.k);
            for a in 0..3 {
                z[layout.deriv(jj, a)] = d[a];
            }
        }
        z[layout.one()] = 1.0;
        self.core_entries(layout, rows, j, z);
        if rows.which == Which::Ground {
            z[layout.ground()] = 1.0;
            let r = &rows.attitude[j];
            let col = self.column();
            for (k, e) in basis.iter().enumerate() {
                let body = r.transpose() * e * r;
                let t = self.frame_map * body.column(col);
                for uu in 0..3 {
                    z[layout.target(uu, k)] = self.baseline_m * t[uu];
                }
            }
        }
        for a in 0..3 {
            z[layout.y(a)] = b[n][a] - self.shift_n[a];
        }
    }

    /// The entries of `z` that are the heads' cores, for used sample `j` of `rows` (none
    /// without cores; the others untouched).
    fn core_entries(&self, layout: &Layout, rows: &LogRows, j: usize, z: &mut [f64]) {
        if let Some(core) = rows.core_c {
            let u = &rows.used[j];
            let (n, m) = self.pair;
            let tau_n = core[u.i][n] - self.reference_c;
            let tau_m = core[u.i][m] - self.reference_c;
            self.temperature_entries(layout, &rows.log.b_nt[u.i], tau_n, tau_m, z);
        }
    }

    /// The entries of `z` that are the heads' cores, `tau_n` and `tau_m` from the reference
    /// temperature, for readings `b` (the others untouched).
    fn temperature_entries(
        &self,
        layout: &Layout,
        b: &Fluxgates,
        tau_n: f64,
        tau_m: f64,
        z: &mut [f64],
    ) {
        let (n, m) = self.pair;
        z[layout.tau_n()] = tau_n;
        z[layout.tau_m()] = tau_m;
        for a in 0..3 {
            z[layout.tn_tau(a)] = (b[n][a] - self.shift_n[a]) * tau_n;
            z[layout.tm_tau(a)] = (b[m][a] - self.shift_m[a]) * tau_m;
        }
    }
}

/// One baseline's rows of one log made once, for a search that changes only the cores: each
/// used sample's `z` (as [`Pair::fill`] makes it) without its cores' entries, which a trial's
/// cores fill in. The same bits as filling each row anew.
pub struct Filled {
    len: usize,
    z: Vec<f64>,
}

impl Filled {
    pub fn new(layout: &Layout, baseline: &Pair, sg: &SavitzkyGolay, rows: &LogRows) -> Filled {
        let len = layout.len();
        let basis = traceless_basis();
        let without = rows.with_cores(None);
        let mut z = vec![0.0; len * rows.used.len()];
        for (j, row) in z.chunks_exact_mut(len).enumerate() {
            baseline.fill(layout, sg, &without, j, &basis, row);
        }
        Filled { len, z }
    }

    /// Used sample `j`'s row with the cores of `rows` (the rows it was made from, or the same
    /// with other cores) into `z`.
    fn row(&self, baseline: &Pair, layout: &Layout, rows: &LogRows, j: usize, z: &mut [f64]) {
        z.copy_from_slice(&self.z[j * self.len..(j + 1) * self.len]);
        baseline.core_entries(layout, rows, j, z);
    }
}

/// The sums `z z^T` of one baseline per log and fold: `s[log][fold]`.
pub struct Grams {
    pub s: [[DMatrix<f64>; 2]; 2],
    pub counts: [[usize; 2]; 2],
}

impl Grams {
    /// Sums over the rows of both logs.
    pub fn accumulate(
        layout: &Layout,
        baseline: &Pair,
        sg: &SavitzkyGolay,
        logs: &[&LogRows],
    ) -> Grams {
        Self::accumulate_with(layout, baseline, sg, logs, None, None).0
    }

    /// [`Grams::accumulate`], and with `per_start` (per log, each head's core per unit of
    /// where the cores start, at every sample of the log: the cores are `core_c + s
    /// per_start`) the sums' terms in `s` and `s^2`; with `filled` (per log), the rows made
    /// from it.
    fn accumulate_with(
        layout: &Layout,
        baseline: &Pair,
        sg: &SavitzkyGolay,
        logs: &[&LogRows],
        per_start: Option<&[&[[f64; 4]]]>,
        filled: Option<&[&Filled]>,
    ) -> (Grams, Option<[Sums; 2]>) {
        let len = layout.len();
        let cores: Vec<usize> = (0..len).filter(|&i| layout.is_core(i)).collect();
        let zeros = || -> Sums {
            std::array::from_fn(|_| std::array::from_fn(|_| DMatrix::zeros(len, len)))
        };
        let mut s = zeros();
        // `z_s`: the row's change per unit of the start, non-zero only in the cores' entries;
        // `linear` sums `z_s z^T + z z_s^T`, `square` sums `z_s z_s^T`.
        let (mut linear, mut square) = (zeros(), zeros());
        let mut z_s = vec![0.0; len];
        let basis = traceless_basis();
        let mut counts = [[0usize; 2]; 2];
        let mut z = vec![0.0; len];
        for (l, rows) in logs.iter().enumerate() {
            let w = rows.which as usize;
            // The entries that can be non-zero in this log's rows.
            let live: Vec<usize> = (0..len)
                .filter(|&i| rows.which == Which::Ground || !layout.ground_only(i))
                .filter(|&i| rows.core_c.is_some() || !cores.contains(&i))
                .collect();
            let per_start = per_start.map(|p| p[l]);
            let filled = filled.map(|f| f[l]);
            let with_start = per_start.is_some();
            // Per fold: the rows waiting to be summed as one matrix product (a row each, the
            // live entries), their change per unit of the start (the cores' entries), and the
            // sums so far over the live entries.
            let mut block: [Block; 2] = std::array::from_fn(|_| {
                Block::new(live.len(), if with_start { cores.len() } else { 0 })
            });
            for j in 0..rows.used.len() {
                match filled {
                    Some(filled) => filled.row(baseline, layout, rows, j, &mut z),
                    None => baseline.fill(layout, sg, rows, j, &basis, &mut z),
                }
                let f = rows.used[j].fold;
                let b = &mut block[f];
                let k = b.filled;
                for (x, &r) in live.iter().enumerate() {
                    b.z[(k, x)] = z[r];
                }
                if let Some(per_start) = per_start {
                    let u = &rows.used[j];
                    let (n, m) = baseline.pair;
                    let d = &per_start[u.i];
                    baseline.temperature_entries(layout, &rows.log.b_nt[u.i], d[n], d[m], &mut z_s);
                    for (x, &r) in cores.iter().enumerate() {
                        b.z_s[(k, x)] = z_s[r];
                    }
                }
                counts[w][f] += 1;
                b.filled += 1;
                if b.filled == BLOCK_ROWS {
                    b.sum();
                }
            }
            for (f, mut b) in block.into_iter().enumerate() {
                b.sum();
                for (x, &r) in live.iter().enumerate() {
                    for (y, &c) in live.iter().enumerate() {
                        s[w][f][(r, c)] += b.zz[(x, y)];
                    }
                }
                if with_start {
                    for (x, &r) in cores.iter().enumerate() {
                        for (y, &c) in live.iter().enumerate() {
                            linear[w][f][(r, c)] += b.sz[(x, y)];
                            linear[w][f][(c, r)] += b.sz[(x, y)];
                        }
                        for (y, &c) in cores.iter().enumerate() {
                            square[w][f][(r, c)] += b.ss[(x, y)];
                        }
                    }
                }
            }
        }
        // (A product's two triangles may differ in the last bits.)
        for m in s.iter_mut().flatten() {
            m.fill_lower_triangle_with_upper_triangle();
        }
        let start = per_start.map(|_| [linear, square]);
        (Grams { s, counts }, start)
    }
}

/// Rows a [`Block`] sums at a time.
const BLOCK_ROWS: usize = 256;

/// Rows of one log and fold waiting to be summed, and their sums so far: a matrix product
/// per [`BLOCK_ROWS`] rows rather than a sum per row (the rows' vectors are a few dozen
/// entries, and the product runs at several times the speed).
struct Block {
    /// The rows' live entries, one row each.
    z: DMatrix<f64>,
    /// Their change per unit of the start, in the cores' entries (no columns without one).
    z_s: DMatrix<f64>,
    filled: usize,
    /// `sum z z^T`, `sum z_s z^T`, `sum z_s z_s^T`.
    zz: DMatrix<f64>,
    sz: DMatrix<f64>,
    ss: DMatrix<f64>,
}

impl Block {
    fn new(live: usize, cores: usize) -> Block {
        Block {
            z: DMatrix::zeros(BLOCK_ROWS, live),
            z_s: DMatrix::zeros(BLOCK_ROWS, cores),
            filled: 0,
            zz: DMatrix::zeros(live, live),
            sz: DMatrix::zeros(cores, live),
            ss: DMatrix::zeros(cores, cores),
        }
    }

    /// Adds the rows waiting to the sums.
    fn sum(&mut self) {
        let k = self.filled;
        if k == 0 {
            return;
        }
        let z = self.z.rows(0, k);
        let zt = z.transpose();
        self.zz.gemm(1.0, &zt, &z, 1.0);
        if self.z_s.ncols() > 0 {
            let st = self.z_s.rows(0, k).transpose();
            self.sz.gemm(1.0, &st, &z, 1.0);
            self.ss.gemm(1.0, &st, &self.z_s.rows(0, k), 1.0);
        }
        self.filled = 0;
    }
}

/// Sums per log and fold, as [`Grams::s`].
type Sums = [[DMatrix<f64>; 2]; 2];

/// A baseline's sums as a function of where the heads' cores start (`s`, as
/// [`crate::solve::temperature::Sensors::cores`] takes it). A core is a first-order lag of its
/// sensor, so it is linear in where it starts: `core(s) = core(0) + s d` at every sample, and
/// the sums are `G(0) + s L + s^2 Q`. A search over starts needs one pass over the rows, not
/// one per start.
pub struct StartGrams {
    at_zero: Grams,
    linear: Sums,
    square: Sums,
}

impl StartGrams {
    /// The sums over `rows` (its cores at a start of 0) with `per_start`, each head's core per
    /// unit of the start at every sample of the log; the rows made from `filled` (made from
    /// `rows` with any cores).
    pub fn accumulate(
        layout: &Layout,
        baseline: &Pair,
        sg: &SavitzkyGolay,
        rows: &LogRows,
        filled: &Filled,
        per_start: &[[f64; 4]],
    ) -> StartGrams {
        let (at_zero, start) = Grams::accumulate_with(
            layout,
            baseline,
            sg,
            &[rows],
            Some(&[per_start]),
            Some(&[filled]),
        );
        let [linear, square] = start.expect("asked for with a start");
        StartGrams {
            at_zero,
            linear,
            square,
        }
    }

    /// The sums with the cores starting at `s`.
    pub fn at(&self, s: f64) -> Grams {
        let mut out = Grams {
            s: self.at_zero.s.clone(),
            counts: self.at_zero.counts,
        };
        for (log, sums) in out.s.iter_mut().enumerate() {
            for (fold, g) in sums.iter_mut().enumerate() {
                *g += &self.linear[log][fold] * s + &self.square[log][fold] * (s * s);
                // (`square` is a product: its two triangles may differ in the last bits.)
                g.fill_lower_triangle_with_upper_triangle();
            }
        }
        out
    }
}

impl Grams {
    /// The flight's sums from `flight` and the ground's from `ground` (each accumulated over
    /// its own log alone: the two never mix, so this is what both together give).
    pub fn of_each(flight: &Grams, ground: &Grams) -> Grams {
        Grams {
            s: [flight.s[0].clone(), ground.s[1].clone()],
            counts: [flight.counts[0], ground.counts[1]],
        }
    }
}

/// A residual's linear form over `z`, and the parameters' columns of `z` (for the scores).
pub struct ResidualForm {
    /// `r = c . z`.
    pub c: Vec<f64>,
    /// Per parameter of the fit, the combination of `z` that multiplies it in this
    /// component's rows.
    pub columns: Vec<Vec<(usize, f64)>>,
    /// The row weight.
    pub weight: [f64; 2],
}

/// The residuals' sums per one-second block, for the time-block covariance, and their sums of
/// squares per log.
pub struct Scores {
    /// Per block (flight blocks first, then the ground's): the score vector.
    pub scores: DMatrix<f64>,
    /// Per log and component: sum of squared residuals, the number of rows, and the sum over
    /// groups of blocks of the squared group sums (for the residuals' correlation).
    pub sum_sq: [[f64; 3]; 2],
    pub rows: [usize; 2],
    pub block_sq: [[f64; 3]; 2],
}

impl Scores {
    /// One pass over the rows with each component's residual form. A block's score is
    /// `sum_rows w r M z`, `M` the parameters' columns of `z`: linear in `z`, so the rows' `w r z`
    /// are summed over the block and the columns applied once to the sum. With `params`
    /// `None` only the residuals' sums are made (`scores` is empty): a pass that only
    /// reweighs.
    pub fn run(
        layout: &Layout,
        baseline: &Pair,
        sg: &SavitzkyGolay,
        logs: &[&LogRows],
        forms: &[ResidualForm; 3],
        params: Option<usize>,
        group: usize,
    ) -> Scores {
        let basis = traceless_basis();
        let with_scores = params.is_some();
        let params = params.unwrap_or(0);
        let total_blocks: usize = logs.iter().map(|r| r.blocks).sum();
        let mut scores = DMatrix::zeros(params, if with_scores { total_blocks.max(1) } else { 0 });
        let mut sum_sq = [[0.0; 3]; 2];
        let mut block_sq = [[0.0; 3]; 2];
        let mut rows_n = [0usize; 2];
        let len = layout.len();
        let mut z = vec![0.0; len];
        // Each component's columns as one map from z to the parameters.
        let columns: [DMatrix<f64>; 3] = std::array::from_fn(|u| {
            let mut m = DMatrix::zeros(params, len);
            for (p, c) in forms[u].columns.iter().enumerate().take(params) {
                for &(i, w) in c {
                    m[(p, i)] += w;
                }
            }
            m
        });
        // The current block's sums of w r z, per component.
        let mut weighted: [DVector<f64>; 3] = std::array::from_fn(|_| DVector::zeros(len));
        let mut score_block = None;
        let add_scores =
            |scores: &mut DMatrix<f64>, weighted: &mut [DVector<f64>; 3], at: Option<usize>| {
                if let Some(b) = at {
                    let mut col = scores.column_mut(b);
                    for (m, v) in columns.iter().zip(weighted.iter_mut()) {
                        col.gemv(1.0, m, v, 1.0);
                        v.fill(0.0);
                    }
                }
            };
        let mut offset = 0;
        for rows in logs {
            let w = rows.which as usize;
            // The entries that can be non-zero in this log's rows: the others add exact zeros
            // to the residual and the sums, so leaving them out changes no bit.
            let live: Vec<usize> = (0..len)
                .filter(|&i| rows.which == Which::Ground || !layout.ground_only(i))
                .filter(|&i| rows.core_c.is_some() || !layout.is_core(i))
                .collect();
            let c_live: [Vec<f64>; 3] =
                std::array::from_fn(|u| live.iter().map(|&i| forms[u].c[i]).collect());
            let mut z_live = vec![0.0; live.len()];
            let mut current = usize::MAX;
            let mut block_sum = [0.0; 3];
            for j in 0..rows.used.len() {
                baseline.fill(layout, sg, rows, j, &basis, &mut z);
                let b = rows.used[j].block;
                if b / group.max(1) != current {
                    for u in 0..3 {
                        block_sq[w][u] += block_sum[u] * block_sum[u];
                    }
                    block_sum = [0.0; 3];
                    current = b / group.max(1);
                }
                if with_scores && score_block != Some(offset + b) {
                    add_scores(&mut scores, &mut weighted, score_block);
                    score_block = Some(offset + b);
                }
                for (x, &i) in live.iter().enumerate() {
                    z_live[x] = z[i];
                }
                for (u, form) in forms.iter().enumerate() {
                    let r: f64 = c_live[u].iter().zip(&z_live).map(|(c, v)| c * v).sum();
                    sum_sq[w][u] += r * r;
                    block_sum[u] += r;
                    if !with_scores {
                        continue;
                    }
                    let wr = form.weight[w] * r;
                    let acc = &mut weighted[u];
                    for (&i, v) in live.iter().zip(&z_live) {
                        acc[i] += wr * v;
                    }
                }
                rows_n[w] += 1;
            }
            for u in 0..3 {
                block_sq[w][u] += block_sum[u] * block_sum[u];
            }
            offset += rows.blocks;
        }
        add_scores(&mut scores, &mut weighted, score_block);
        Scores {
            scores,
            sum_sq,
            rows: rows_n,
            block_sq,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::temperature::Sensors;

    /// The x baseline's pair, its readings shifted by `log`'s first.
    fn x_pair(log: &Log) -> Pair {
        Pair {
            baseline: Baseline::X,
            pair: (0, 2),
            baseline_m: 0.1,
            shift_n: log.b_nt[0][0],
            shift_m: log.b_nt[0][2],
            reference_c: 12.0,
            frame_map: Matrix3::identity(),
        }
    }

    #[test]
    fn the_scores_are_each_rows_weighted_residual_times_its_columns_summed_per_block() {
        let sg = SavitzkyGolay::new(7, 3, 40.0).expect("a valid filter");
        let layout = Layout { h: 2 };
        let (flight, _) = crate::sim::simulate(&crate::sim::Settings {
            duration_s: 120.0,
            ..crate::sim::Settings::new(crate::sim::Kind::Flight, 3)
        });
        let (ground, _) = crate::sim::simulate(&crate::sim::Settings {
            duration_s: 60.0,
            ..crate::sim::Settings::new(crate::sim::Kind::Ground, 3)
        });
        let cores = |log: &Log| {
            Sensors::of(log)
                .expect("the simulator logs the heads")
                .cores_by_start(&log.t_s, [150.0; 4])
                .0
        };
        let (flight_cores, ground_cores) = (cores(&flight), cores(&ground));
        let rows_of = |which, log, zero| {
            LogRows::new(
                which,
                log,
                sg.half(),
                &|i| i % 2 == 0,
                Some(zero),
                10.0,
                &|_| Some(Matrix3::identity()),
            )
        };
        let logs = [
            rows_of(Which::Flight, &flight, &flight_cores),
            rows_of(Which::Ground, &ground, &ground_cores),
        ];
        let pair = x_pair(&flight);
        let len = layout.len();
        let params = 23;
        // Forms of no particular fit: a residual that mixes every entry of z, and parameters
        // that each take one to three entries (one none).
        let forms: [ResidualForm; 3] = std::array::from_fn(|u| ResidualForm {
            c: (0..len)
                .map(|i| 1e-3 * ((i * 7 + u * 3) % 11) as f64 - 5e-3)
                .collect(),
            columns: (0..params)
                .map(|p| {
                    (0..(p + u) % 4)
                        .map(|k| ((p * 5 + k * 13 + u) % len, 0.5 + k as f64))
                        .collect()
                })
                .collect(),
            weight: [1.0 + u as f64, 0.25],
        });
        let refs = [&logs[0], &logs[1]];
        let got = Scores::run(&layout, &pair, &sg, &refs, &forms, Some(params), 3);
        // Without scores, the same residual sums.
        let sums = Scores::run(&layout, &pair, &sg, &refs, &forms, None, 3);
        assert_eq!(
            (sums.sum_sq, sums.block_sq, sums.rows),
            (got.sum_sq, got.block_sq, got.rows)
        );
        assert_eq!(sums.scores.len(), 0);
        let basis = traceless_basis();
        let mut z = vec![0.0; len];
        let mut want = DMatrix::<f64>::zeros(params, got.scores.ncols());
        let mut sum_sq = [[0.0; 3]; 2];
        let mut offset = 0;
        for rows in refs {
            let w = rows.which as usize;
            for j in 0..rows.used.len() {
                pair.fill(&layout, &sg, rows, j, &basis, &mut z);
                for (u, form) in forms.iter().enumerate() {
                    let r: f64 = form.c.iter().zip(&z).map(|(c, v)| c * v).sum();
                    sum_sq[w][u] += r * r;
                    for (p, c) in form.columns.iter().enumerate() {
                        let x: f64 = c.iter().map(|&(i, cw)| cw * z[i]).sum();
                        want[(p, offset + rows.used[j].block)] += form.weight[w] * r * x;
                    }
                }
            }
            offset += rows.blocks;
        }
        assert!(got.rows[0] > 1000 && got.rows[1] > 500, "{:?}", got.rows);
        assert!(want.iter().filter(|v| **v != 0.0).count() > params * 50);
        let scale = want.amax();
        for (x, y) in got.scores.iter().zip(want.iter()) {
            assert!((x - y).abs() <= 1e-12 * scale, "{x} against {y}");
        }
        for (x, y) in got.sum_sq.iter().flatten().zip(sum_sq.iter().flatten()) {
            assert!((x - y).abs() <= 1e-12 * y, "{x} against {y}");
        }
    }

    #[test]
    fn the_sums_at_any_start_are_the_sums_of_the_cores_started_there() {
        let sg = SavitzkyGolay::new(7, 3, 40.0).expect("a valid filter");
        let layout = Layout { h: 2 };
        for kind in [crate::sim::Kind::Flight, crate::sim::Kind::Ground] {
            let (log, _) = crate::sim::simulate(&crate::sim::Settings {
                duration_s: 240.0,
                ..crate::sim::Settings::new(kind, 3)
            });
            let which = match kind {
                crate::sim::Kind::Flight => Which::Flight,
                crate::sim::Kind::Ground => Which::Ground,
            };
            let sensors = Sensors::of(&log).expect("the simulator logs the heads");
            let lags = [150.0, 140.0, 160.0, 120.0];
            let cores = |s: f64| sensors.cores(&log.t_s, lags, s);
            let (zero, per_start) = sensors.cores_by_start(&log.t_s, lags);
            let tilted = Matrix3::new(0.8, -0.6, 0.0, 0.6, 0.8, 0.0, 0.0, 0.0, 1.0);
            let rows = LogRows::new(
                which,
                &log,
                sg.half(),
                &|i| i % 3 == 0,
                Some(&zero),
                10.0,
                &|_| Some(tilted),
            );
            let pair = x_pair(&log);
            // The rows made once, from other cores: each trial's fill in their own.
            let other = sensors.cores(&log.t_s, [60.0; 4], 0.2);
            let filled = Filled::new(&layout, &pair, &sg, &rows.with_cores(Some(&other)));
            let sums = StartGrams::accumulate(&layout, &pair, &sg, &rows, &filled, &per_start);
            // At a start of 0, the same bits as the rows filled anew.
            let anew = Grams::accumulate(&layout, &pair, &sg, &[&rows]);
            assert_eq!(sums.at(0.0).s, anew.s);
            for s in [0.0, 0.3, 0.75, 1.0] {
                let at = cores(s);
                let direct = Grams::accumulate(&layout, &pair, &sg, &[&rows.with_cores(Some(&at))]);
                let got = sums.at(s);
                // The direct sums against a plain sum over the rows, one at a time.
                let at_rows = rows.with_cores(Some(&at));
                let basis = traceless_basis();
                let mut z = vec![0.0; layout.len()];
                let mut plain = [
                    DMatrix::<f64>::zeros(layout.len(), layout.len()),
                    DMatrix::<f64>::zeros(layout.len(), layout.len()),
                ];
                for j in 0..at_rows.used.len() {
                    pair.fill(&layout, &sg, &at_rows, j, &basis, &mut z);
                    let v = nalgebra::DVector::from_column_slice(&z);
                    plain[at_rows.used[j].fold] += &v * v.transpose();
                }
                for (f, y) in plain.iter().enumerate() {
                    let x = &direct.s[which as usize][f];
                    for i in 0..x.nrows() {
                        for j in 0..x.ncols() {
                            let scale = (y[(i, i)] * y[(j, j)]).abs().sqrt();
                            assert!((x[(i, j)] - y[(i, j)]).abs() <= 1e-12 * scale);
                        }
                    }
                }
                let w = which as usize;
                assert_eq!(got.counts, direct.counts);
                assert!(direct.counts[w][0] > 100 && direct.counts[w][1] > 100);
                for f in 0..2 {
                    let (x, y) = (&got.s[w][f], &direct.s[w][f]);
                    // Against the entries' own scale (the diagonal): the sums are of products
                    // of readings of tens of thousands of nT.
                    for i in 0..x.nrows() {
                        for j in 0..x.ncols() {
                            let scale = (y[(i, i)] * y[(j, j)]).abs().sqrt();
                            assert!(
                                (x[(i, j)] - y[(i, j)]).abs() <= 1e-12 * scale,
                                "{kind:?} start {s}: entry ({i}, {j}) {} against {}",
                                x[(i, j)],
                                y[(i, j)]
                            );
                        }
                    }
                }
            }
        }
    }
}
