//! The correction formula of SPEC.md section 4, the only place it is written: batch reports,
//! stage 2, `apply` and the GUI all call [`Corrector`].

use super::savgol::{SavgolError, SavitzkyGolay};
use super::{CoefficientFile, Components};
use crate::geometry::{self, Component, Fluxgates};
use crate::log::Log;

/// Applies a coefficient file to raw fluxgate samples.
#[derive(Debug, Clone)]
pub struct Corrector {
    components: Components,
    filter: SavitzkyGolay,
    /// Highest derivative order each fluxgate needs, and over all.
    orders: [usize; 4],
    max_order: usize,
}

/// Corrected components of a log: only samples at least `margin` from a segment end.
#[derive(Debug, Clone, Default)]
pub struct Corrected {
    /// Index of each corrected sample in the log.
    pub index: Vec<usize>,
    pub t_s: Vec<f64>,
    /// The six components, nT/m, in [`Component::ALL`] order.
    pub g: Vec<[f64; 6]>,
}

impl Corrected {
    /// `C_T` of every corrected sample, nT/m.
    pub fn ct(&self) -> Vec<f64> {
        self.g.iter().map(geometry::ct).collect()
    }
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Corrector {
    /// Builds the derivative filter the file names. The file is assumed validated.
    pub fn new(file: &CoefficientFile) -> Result<Corrector, SavgolError> {
        let mut orders = [0; 4];
        for c in Component::ALL {
            let e = file.components.get(c);
            let (n, m) = c.pair();
            orders[n] = orders[n].max(e.n.derivatives.len());
            orders[m] = orders[m].max(e.m.derivatives.len());
        }
        Ok(Corrector {
            orders,
            max_order: orders.into_iter().max().unwrap_or(0),
            components: file.components.clone(),
            filter: SavitzkyGolay::new(
                file.derivative.window,
                file.derivative.polyorder,
                file.sample_rate_hz,
            )?,
        })
    }

    /// Samples at each end of a segment that get no corrected value.
    pub fn margin(&self) -> usize {
        self.filter.half()
    }

    /// SPEC.md section 4 before `scale`, for one component at one sample, with `derivative(i, j)`
    /// the j-th time derivative of fluxgate i's three axes there.
    fn formula(
        &self,
        c: Component,
        b: &Fluxgates,
        derivative: impl Fn(usize, usize) -> [f64; 3],
    ) -> f64 {
        let e = self.components.get(c);
        let (n, m) = c.pair();
        let mut v = dot(&e.n.static_row, &b[n]) - dot(&e.m.static_row, &b[m]) + e.offset_nt;
        for (j, row) in e.n.derivatives.iter().enumerate() {
            v += dot(row, &derivative(n, j + 1));
        }
        for (j, row) in e.m.derivatives.iter().enumerate() {
            v -= dot(row, &derivative(m, j + 1));
        }
        v / e.baseline_m
    }

    /// The component before its `scale`: what stage 1 alone gives (`g_mid`).
    pub fn unscaled(&self, c: Component, segment: &[Fluxgates], k: usize) -> f64 {
        self.formula(c, &segment[k], |i, j| {
            self.filter.derivative(segment, i, j, k)
        })
    }

    /// One corrected component at sample `k` of a continuous `segment`, nT/m.
    pub fn component(&self, c: Component, segment: &[Fluxgates], k: usize) -> f64 {
        self.components.get(c).scale * self.unscaled(c, segment, k)
    }

    /// All six corrected components at sample `k` of `segment`.
    pub fn components(&self, segment: &[Fluxgates], k: usize) -> [f64; 6] {
        self.scaled(&self.unscaled_components(segment, k))
    }

    /// Applies each component's `scale` to stage-1 components (`g_mid`).
    pub fn scaled(&self, g_mid: &[f64; 6]) -> [f64; 6] {
        Component::ALL.map(|c| self.components.get(c).scale * g_mid[c.index()])
    }

    /// All six before their scales (`g_mid`). Each fluxgate's derivatives are computed once
    /// for the components that share it.
    pub fn unscaled_components(&self, segment: &[Fluxgates], k: usize) -> [f64; 6] {
        const CACHED: usize = 4;
        if self.max_order > CACHED {
            return Component::ALL.map(|c| self.unscaled(c, segment, k));
        }
        let mut d = [[[0.0; 3]; CACHED]; 4];
        for (i, orders) in d.iter_mut().enumerate() {
            for (j, slot) in orders.iter_mut().enumerate().take(self.orders[i]) {
                *slot = self.filter.derivative(segment, i, j + 1, k);
            }
        }
        Component::ALL.map(|c| self.formula(c, &segment[k], |i, j| d[i][j - 1]))
    }

    /// Corrects every sample of `log` that has a value (those `selected` keeps, when given).
    pub fn correct(
        &self,
        log: &Log,
        selected: Option<&(dyn Fn(usize) -> bool + Sync)>,
    ) -> Corrected {
        self.fold(
            log,
            selected,
            Corrected::default,
            |out, i, g| {
                out.index.push(i);
                out.t_s.push(log.t_s[i]);
                out.g.push(g);
            },
            |a, b| {
                a.index.extend(b.index);
                a.t_s.extend(b.t_s);
                a.g.extend(b.g);
            },
        )
    }

    /// Folds the corrected components of every sample that has a value, in log order, on two
    /// threads: each half starts from `init()`, `step(acc, index, g)` takes one sample, and
    /// `merge(first, second)` joins the halves.
    pub fn fold<A: Send>(
        &self,
        log: &Log,
        selected: Option<&(dyn Fn(usize) -> bool + Sync)>,
        init: impl Fn() -> A + Sync,
        step: impl Fn(&mut A, usize, [f64; 6]) + Sync,
        merge: impl FnOnce(&mut A, A),
    ) -> A {
        type Run = (std::ops::Range<usize>, std::ops::Range<usize>);
        let half = self.margin();
        // Every sample that gets a value, as (segment, k) runs, split into two equal halves.
        let runs: Vec<Run> = log
            .segments
            .iter()
            .filter(|seg| seg.len() > 2 * half)
            .map(|seg| (seg.clone(), half..seg.len() - half))
            .collect();
        let total: usize = runs.iter().map(|(_, k)| k.len()).sum();
        let mut parts: [Vec<Run>; 2] = Default::default();
        let mut seen = 0;
        for (seg, ks) in runs {
            let cut = (total / 2).saturating_sub(seen).min(ks.len());
            seen += ks.len();
            if cut > 0 {
                parts[0].push((seg.clone(), ks.start..ks.start + cut));
            }
            if cut < ks.len() {
                parts[1].push((seg, ks.start + cut..ks.end));
            }
        }
        let work = |runs: &[Run]| {
            let mut acc = init();
            for (seg, ks) in runs {
                let samples = &log.b_nt[seg.clone()];
                for k in ks.clone() {
                    let i = seg.start + k;
                    if selected.is_some_and(|keep| !keep(i)) {
                        continue;
                    }
                    step(&mut acc, i, self.components(samples, k));
                }
            }
            acc
        };
        let [first, second] = &parts;
        let (mut a, b) = std::thread::scope(|scope| {
            let other = std::thread::Builder::new()
                .name("correct".into())
                .spawn_scoped(scope, || work(second))
                .expect("spawning a worker thread");
            (
                work(first),
                other.join().expect("the correction worker does not panic"),
            )
        });
        merge(&mut a, b);
        a
    }
}
