//! One baseline's model in the joint fit: its parameters and where each sits in a row's `z`
//! ([`Model`]), the normal equations assembled from the sums of `rows.rs` with each log's and
//! component's weight and the datasheet priors, their solution, and the residual's sum of
//! squares of any solution on any fold.
//!
//! Component `u` of the baseline (pair n, m), in readings shifted by a reference sample:
//!
//! ```text
//! T_n[u] = row_u . T_m + sum_j d_j . D^j T_m + c0 + delta [ground] + G . f_u [ground]
//!        + k_n[u] T_n[u] tau_n + k_on[u] tau_n
//!        - sum_a row_u[a] k_m[a] T_m[a] tau_m - k_om[u] tau_m
//! ```
//!
//! with `tau` a head's core temperature from the reference, `f_u` the site's gradient basis
//! tensors seen by the component on the ground (degree 2 in the attitude, shared by the three
//! components), `delta` the ground's own offset change, and `k` each head's scale and offset
//! change per degree on each axis: twelve numbers per baseline that all three components share
//! (so heads that move together leave only their difference to the data, and the priors keep
//! the rest). The rows that weight head m's scale terms are the previous pass's
//! ([`Model::rows`]). Its offset terms take the row as `e_u`: the row's departure from it
//! (a few thousandths) times an offset term is a few pT, but as a lever it would let the slow
//! drift of the offsets decide what the heads' temperatures leave to the priors.

use nalgebra::{DMatrix, DVector};

use super::rows::Layout;

/// The parameters of one baseline and their order.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Each component's derivative order.
    pub orders: [usize; 3],
    /// Whether the temperature terms are fitted.
    pub temperature: bool,
    /// Whether ground rows take part (the offset change and the site's gradient).
    pub ground: bool,
    /// Whether flight rows take part (without them the ground's offset is the only one).
    pub flight: bool,
    /// Each component's static row as far as it is known (weights head m's terms).
    pub rows: [[f64; 3]; 3],
}

/// Where one component's own parameters are.
#[derive(Debug, Clone, Copy)]
pub struct Named {
    pub row: usize,
    pub derivs: usize,
    pub c0: usize,
    pub delta: Option<usize>,
}

/// Where the baseline's shared temperature parameters are (each three, one per axis): the
/// scale and offset terms of head n and head m, the offsets in shifted readings.
#[derive(Debug, Clone, Copy)]
pub struct Thermal {
    pub k_n: usize,
    pub k_on: usize,
    pub k_m: usize,
    pub k_om: usize,
}

/// The temperature parameters of one baseline.
pub const THERMAL_PARAMS: usize = 12;

impl Model {
    fn own_len(&self, u: usize) -> usize {
        3 + 3 * self.orders[u] + 1 + usize::from(self.ground)
    }

    fn own_total(&self) -> usize {
        (0..3).map(|u| self.own_len(u)).sum()
    }

    /// The parameters of component `u`.
    pub fn named(&self, u: usize) -> Named {
        let start: usize = (0..u).map(|v| self.own_len(v)).sum();
        let c0 = start + 3 + 3 * self.orders[u];
        Named {
            row: start,
            derivs: start + 3,
            c0,
            delta: self.ground.then_some(c0 + 1),
        }
    }

    /// The shared temperature parameters.
    pub fn thermal(&self) -> Option<Thermal> {
        let t = self.own_total();
        self.temperature.then_some(Thermal {
            k_n: t,
            k_on: t + 3,
            k_m: t + 6,
            k_om: t + 9,
        })
    }

    /// The first of the five site-gradient parameters.
    pub fn g_start(&self) -> Option<usize> {
        self.ground
            .then(|| self.own_total() + if self.temperature { THERMAL_PARAMS } else { 0 })
    }

    pub fn len(&self) -> usize {
        self.own_total()
            + if self.temperature { THERMAL_PARAMS } else { 0 }
            + if self.ground { 5 } else { 0 }
    }

    /// For each parameter, the combination of `z` it multiplies in component `u`'s rows
    /// (empty: not in them).
    pub fn columns(&self, layout: &Layout, u: usize) -> Vec<Vec<(usize, f64)>> {
        let mut out = vec![Vec::new(); self.len()];
        let p = self.named(u);
        for a in 0..3 {
            out[p.row + a] = vec![(layout.tm(a), 1.0)];
        }
        for j in 1..=self.orders[u] {
            for a in 0..3 {
                out[p.derivs + 3 * (j - 1) + a] = vec![(layout.deriv(j, a), 1.0)];
            }
        }
        if self.flight {
            out[p.c0] = vec![(layout.one(), 1.0)];
        }
        if let Some(d) = p.delta {
            out[d] = vec![(layout.ground(), 1.0)];
        }
        if let Some(t) = self.thermal() {
            out[t.k_n + u] = vec![(layout.tn_tau(u), 1.0)];
            out[t.k_on + u] = vec![(layout.tau_n(), 1.0)];
            for a in 0..3 {
                out[t.k_m + a] = vec![(layout.tm_tau(a), -self.rows[u][a])];
            }
            out[t.k_om + u] = vec![(layout.tau_m(), -1.0)];
        }
        if let Some(g) = self.g_start() {
            for k in 0..5 {
                out[g + k] = vec![(layout.target(u, k), 1.0)];
            }
        }
        out
    }

    /// The residual `T_n[u] - params . columns` of component `u` as a form over `z`.
    pub fn residual_form(&self, layout: &Layout, u: usize, x: &DVector<f64>) -> Vec<f64> {
        let mut c = vec![0.0; layout.len()];
        c[layout.y(u)] = 1.0;
        for (p, col) in self.columns(layout, u).iter().enumerate() {
            for &(i, w) in col {
                c[i] -= x[p] * w;
            }
        }
        c
    }
}

/// Component `u`'s unweighted sum of squares over one Gram `s` as a quadratic in the
/// parameters: `yy - 2 x.b + x^T n x`.
#[derive(Debug, Clone)]
pub struct Quadratic {
    pub n: DMatrix<f64>,
    pub b: DVector<f64>,
    pub yy: f64,
}

impl Quadratic {
    pub fn of(s: &DMatrix<f64>, layout: &Layout, model: &Model, u: usize) -> Quadratic {
        let p = model.len();
        let cols = model.columns(layout, u);
        let y = layout.y(u);
        let used: Vec<usize> = (0..p).filter(|&i| !cols[i].is_empty()).collect();
        let mut n = DMatrix::zeros(p, p);
        let mut b = DVector::zeros(p);
        for &pa in &used {
            for &pb in &used {
                let mut v = 0.0;
                for &(i, wi) in &cols[pa] {
                    for &(j, wj) in &cols[pb] {
                        v += wi * wj * s[(i, j)];
                    }
                }
                n[(pa, pb)] = v;
            }
            b[pa] = cols[pa].iter().map(|&(i, w)| w * s[(i, y)]).sum();
        }
        Quadratic {
            n,
            b,
            yy: s[(y, y)],
        }
    }

    /// The sum of squares at `x`.
    pub fn at(&self, x: &DVector<f64>) -> f64 {
        (self.yy - 2.0 * x.dot(&self.b) + x.dot(&(&self.n * x))).max(0.0)
    }
}

/// A Gaussian prior on a linear combination of the parameters: `g . x ~ N(mean, sigma^2)`.
#[derive(Debug, Clone)]
pub struct Prior {
    pub g: Vec<(usize, f64)>,
    pub mean: f64,
    pub sigma: f64,
}

/// The normal equations of a weighted sum of quadratics plus priors.
#[derive(Debug, Clone)]
pub struct Normal {
    pub n: DMatrix<f64>,
    pub b: DVector<f64>,
}

impl Normal {
    pub fn new(p: usize) -> Normal {
        Normal {
            n: DMatrix::zeros(p, p),
            b: DVector::zeros(p),
        }
    }

    pub fn add(&mut self, q: &Quadratic, weight: f64) {
        for (a, b) in self.n.iter_mut().zip(q.n.iter()) {
            *a += weight * b;
        }
        self.b.axpy(weight, &q.b, 1.0);
    }

    pub fn add_prior(&mut self, prior: &Prior) {
        let w = 1.0 / (prior.sigma * prior.sigma);
        for &(i, gi) in &prior.g {
            self.b[i] += w * gi * prior.mean;
            for &(j, gj) in &prior.g {
                self.n[(i, j)] += w * gi * gj;
            }
        }
    }

    /// Each parameter's scaling for precision, `1 / sqrt` of its diagonal (0 where nothing
    /// touches it).
    fn scaling(&self) -> Vec<f64> {
        (0..self.n.nrows())
            .map(|i| {
                let v = self.n[(i, i)];
                if v > 0.0 { 1.0 / v.sqrt() } else { 0.0 }
            })
            .collect()
    }

    /// The solution, scaled for precision; `None` when singular. Parameters no row and no
    /// prior touches (an empty diagonal) stay at zero.
    pub fn solve(&self) -> Option<DVector<f64>> {
        let p = self.n.nrows();
        let d = self.scaling();
        let live: Vec<usize> = (0..p).filter(|&i| d[i] > 0.0).collect();
        let k = live.len();
        let scaled = DMatrix::from_fn(k, k, |i, j| {
            self.n[(live[i], live[j])] * d[live[i]] * d[live[j]]
        });
        let rhs = DVector::from_fn(k, |i, _| self.b[live[i]] * d[live[i]]);
        let y = scaled.cholesky()?.solve(&rhs);
        let mut x = DVector::zeros(p);
        for (i, &l) in live.iter().enumerate() {
            x[l] = y[i] * d[l];
        }
        x.iter().all(|v| v.is_finite()).then_some(x)
    }

    /// The inverse of the normal matrix (the parameters' covariance for unit weights).
    pub fn inverse(&self) -> Option<DMatrix<f64>> {
        let p = self.n.nrows();
        let d = self.scaling();
        let scaled = DMatrix::from_fn(p, p, |i, j| {
            if d[i] == 0.0 || d[j] == 0.0 {
                if i == j { 1.0 } else { 0.0 }
            } else {
                self.n[(i, j)] * d[i] * d[j]
            }
        });
        let inv = scaled.cholesky()?.inverse();
        Some(DMatrix::from_fn(p, p, |i, j| inv[(i, j)] * d[i] * d[j]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_and_names_agree() {
        let layout = Layout { h: 2 };
        for (temperature, ground) in [(false, false), (true, false), (true, true)] {
            let model = Model {
                orders: [1, 2, 0],
                temperature,
                ground,
                flight: true,
                rows: [[1.0, 0.01, 0.0], [0.0, 1.0, 0.0], [0.0, -0.02, 1.0]],
            };
            for u in 0..3 {
                let cols = model.columns(&layout, u);
                let p = model.named(u);
                assert_eq!(cols[p.c0], vec![(layout.one(), 1.0)]);
                assert_eq!(cols[p.row + 2], vec![(layout.tm(2), 1.0)]);
                if let Some(t) = model.thermal() {
                    assert_eq!(cols[t.k_n + u], vec![(layout.tn_tau(u), 1.0)]);
                    assert!(cols[t.k_n + (u + 1) % 3].is_empty());
                    assert_eq!(cols[t.k_m + 1], vec![(layout.tm_tau(1), -model.rows[u][1])]);
                }
            }
            assert_eq!(
                model.len(),
                model.own_total()
                    + if temperature { THERMAL_PARAMS } else { 0 }
                    + if ground { 5 } else { 0 }
            );
        }
    }

    #[test]
    fn the_quadratic_is_the_sum_of_squares() {
        // Rows of z with known residuals: the quadratic form gives their sum of squares.
        let layout = Layout { h: 1 };
        let model = Model {
            orders: [1, 1, 1],
            temperature: true,
            ground: true,
            flight: true,
            rows: [[0.99, 1e-3, -2e-3], [3e-3, 1.01, 0.0], [0.0, 0.0, 1.0]],
        };
        let len = layout.len();
        let mut s = DMatrix::zeros(len, len);
        let rows: Vec<Vec<f64>> = (0..50)
            .map(|r| {
                (0..len)
                    .map(|i| ((r * 31 + i * 17) % 13) as f64 - 6.0)
                    .collect()
            })
            .collect();
        for z in &rows {
            let v = DVector::from_vec(z.clone());
            s += &v * v.transpose();
        }
        let x = DVector::from_fn(model.len(), |i, _| 0.01 * (i as f64 - 7.0));
        for u in 0..3 {
            let q = Quadratic::of(&s, &layout, &model, u);
            let c = model.residual_form(&layout, u, &x);
            let direct: f64 = rows
                .iter()
                .map(|z| c.iter().zip(z).map(|(a, b)| a * b).sum::<f64>().powi(2))
                .sum();
            assert!((q.at(&x) - direct).abs() < 1e-9 * direct.max(1.0), "{u}");
        }
    }
}
