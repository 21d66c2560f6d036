//! The absolute scale the invariants cannot see (docs/METHOD.md: `C_T` is blind to a common scale).
//! When the total field at the rotation point is known (a proton or Overhauser magnetometer
//! reading typed in by the operator), each reference fluxgate's axis scales follow from the
//! ground rotation itself: the readings lie on an ellipsoid `|L (T - o)| = F`, and the scale of
//! axis u is the norm of row u of `L^-1` (`C C^T = (L^T L)^-1`, whatever the misalignment).

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DVector, Dyn, Matrix3, OMatrix, SVector, U9, Vector3};

type Vector9<T> = SVector<T, 9>;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::geometry::Fluxgates;
use crate::solve::error::{FitError, not_converged};

/// Axis scales of one fluxgate from its readings and the known total field.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FluxgateScales {
    pub fluxgate: usize,
    /// Scale of each axis (reading / field along it).
    pub scale: [f64; 3],
    #[serde(rename = "offset_nT")]
    pub offset_nt: [f64; 3],
    /// RMS of `|L (T - o)| - F` over the samples, nT.
    pub residual_rms_nt: f64,
}

struct Ellipsoid<'a> {
    t: &'a [Vector3<f64>],
    f: f64,
    x: Vector9<f64>,
}

impl Ellipsoid<'_> {
    fn l(&self) -> Matrix3<f64> {
        let x = &self.x;
        Matrix3::new(x[0], 0.0, 0.0, x[1], x[2], 0.0, x[3], x[4], x[5])
    }
    fn o(&self) -> Vector3<f64> {
        Vector3::new(self.x[6], self.x[7], self.x[8])
    }
}

impl LeastSquaresProblem<f64, Dyn, U9> for Ellipsoid<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U9>;
    type ParameterStorage = Owned<f64, U9>;

    fn set_params(&mut self, x: &Vector9<f64>) {
        self.x = *x;
    }

    fn params(&self) -> Vector9<f64> {
        self.x
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let (l, o) = (self.l(), self.o());
        Some(DVector::from_iterator(
            self.t.len(),
            self.t.iter().map(|t| (l * (t - o)).norm() - self.f),
        ))
    }

    fn jacobian(&self) -> Option<OMatrix<f64, Dyn, U9>> {
        let (l, o) = (self.l(), self.o());
        let mut j = OMatrix::<f64, Dyn, U9>::zeros(self.t.len());
        const LOWER: [(usize, usize); 6] = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2)];
        for (k, t) in self.t.iter().enumerate() {
            let v = t - o;
            let w = l * v;
            let n = w.norm().max(1e-12);
            for (p, &(r, c)) in LOWER.iter().enumerate() {
                j[(k, p)] = w[r] * v[c] / n;
            }
            let d = -(l.transpose() * w) / n;
            for a in 0..3 {
                j[(k, 6 + a)] = d[a];
            }
        }
        Some(j)
    }
}

/// Fits fluxgate `fluxgate`'s ellipsoid to `samples` given the total field `total_field_nt`.
pub fn fluxgate_scales(
    samples: &[Fluxgates],
    fluxgate: usize,
    total_field_nt: f64,
) -> Result<FluxgateScales, FitError> {
    crate::log::plausible_total_field_nt(total_field_nt)?;
    let t: Vec<Vector3<f64>> = samples.iter().map(|b| Vector3::from(b[fluxgate])).collect();
    if t.len() < 50 {
        return Err(format!(
            "{} samples cannot fix the ellipsoid of fluxgate {fluxgate}",
            t.len()
        )
        .into());
    }
    let mean_norm = t.iter().map(|v| v.norm()).sum::<f64>() / t.len() as f64;
    let k = total_field_nt / mean_norm;
    let problem = Ellipsoid {
        t: &t,
        f: total_field_nt,
        x: Vector9::from([k, 0.0, k, 0.0, 0.0, k, 0.0, 0.0, 0.0]),
    };
    let (problem, report) = LevenbergMarquardt::new().minimize(problem);
    if !report.termination.was_successful() {
        return Err(not_converged(
            format!("the ellipsoid fit of fluxgate {fluxgate}"),
            &report.termination,
        ));
    }
    // Conditioning of the fit with the columns normalised (the shape terms and the offsets
    // have different units): a rotation that leaves some axis unexplored makes it singular.
    let jac = problem.jacobian().expect("the Jacobian is always computed");
    let mut jn = jac.clone();
    for mut col in jn.column_iter_mut() {
        let norm = col.norm();
        if norm > 0.0 {
            col /= norm;
        }
    }
    let eig = (jn.transpose() * &jn).symmetric_eigenvalues();
    if eig.min() <= eig.max() * 1e-10 {
        return Err(format!(
            "the rotation does not turn fluxgate {fluxgate} through enough orientations to fix its scales"
        ).into());
    }
    let l = problem.l();
    let c = l
        .try_inverse()
        .ok_or_else(|| format!("the ellipsoid of fluxgate {fluxgate} is degenerate"))?;
    let residuals = problem.residuals().expect("residuals are always computed");
    let o = problem.o();
    Ok(FluxgateScales {
        fluxgate,
        scale: [0, 1, 2].map(|u| c.row(u).norm()),
        offset_nt: [o.x, o.y, o.z],
        residual_rms_nt: (residuals.norm_squared() / t.len() as f64).sqrt(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use levenberg_marquardt::differentiate_numerically;

    #[test]
    fn analytic_jacobian_matches_numerical() {
        let t = vec![
            Vector3::new(20000.0, -3000.0, 50000.0),
            Vector3::new(-41000.0, 12000.0, 30000.0),
            Vector3::new(5000.0, 52000.0, -20000.0),
        ];
        let mut p = Ellipsoid {
            t: &t,
            f: 56000.0,
            x: Vector9::from([1.01, 0.002, 0.99, -0.001, 0.003, 1.004, 12.0, -30.0, 5.0]),
        };
        let numerical = differentiate_numerically(&mut p).unwrap();
        let analytic = p.jacobian().unwrap();
        assert!((&numerical - &analytic).abs().max() < 1e-6 * analytic.abs().max());
    }
}
