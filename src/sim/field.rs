//! Magnetic field sources of the simulator: the Earth's main field with a slow diurnal change and
//! a weak regional gradient, and buried magnetic dipoles. All vectors are North-East-Down, nT.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// `mu0 / (4 pi)` in nT m^3 / (A m^2).
const MU0_OVER_4PI_NT: f64 = 100.0;

/// The Earth's field at a site.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EarthField {
    pub total_nt: f64,
    pub inclination_deg: f64,
    pub declination_deg: f64,
    /// Amplitude of the diurnal change along the main field, nT.
    pub diurnal_nt: f64,
    /// Period of the diurnal change, s.
    pub diurnal_period_s: f64,
    pub diurnal_phase_rad: f64,
    /// Regional gradient (symmetric, traceless), nT/m, NED.
    pub regional_gradient_nt_m: [[f64; 3]; 3],
}

impl EarthField {
    /// The main field vector.
    pub fn main(&self) -> Vector3<f64> {
        let inc = self.inclination_deg.to_radians();
        let dec = self.declination_deg.to_radians();
        self.total_nt * Vector3::new(inc.cos() * dec.cos(), inc.cos() * dec.sin(), inc.sin())
    }

    /// The field at position `p_ned_m` (from the site origin) and time `t_s`.
    pub fn at(&self, p_ned_m: &Vector3<f64>, t_s: f64) -> Vector3<f64> {
        let main = self.main();
        let diurnal = self.diurnal_nt
            * (std::f64::consts::TAU * t_s / self.diurnal_period_s + self.diurnal_phase_rad).sin();
        let g = Matrix3::from_fn(|i, j| self.regional_gradient_nt_m[i][j]);
        main * (1.0 + diurnal / self.total_nt) + g * p_ned_m
    }
}

/// A point magnetic dipole.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Dipole {
    /// Position, NED, m.
    pub position_m: [f64; 3],
    /// Moment, NED, A m^2.
    pub moment_am2: [f64; 3],
}

impl Dipole {
    fn r_and_m(&self, p: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let q = Vector3::from(self.position_m);
        (p - q, Vector3::from(self.moment_am2))
    }

    /// Field at `p`, nT.
    pub fn field(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let (r, m) = self.r_and_m(p);
        let d = r.norm();
        let rhat = r / d;
        MU0_OVER_4PI_NT * (3.0 * m.dot(&rhat) * rhat - m) / (d * d * d)
    }

    /// Field Jacobian `J[(u, v)] = dB_u / dp_v` at `p`, nT/m.
    pub fn jacobian(&self, p: &Vector3<f64>) -> Matrix3<f64> {
        let (r, m) = self.r_and_m(p);
        let d2 = r.norm_squared();
        let d = d2.sqrt();
        let d5 = d2 * d2 * d;
        let mr = m.dot(&r);
        Matrix3::from_fn(|i, j| {
            let delta = if i == j { 1.0 } else { 0.0 };
            MU0_OVER_4PI_NT
                * (3.0 * (m[j] * r[i] + mr * delta + m[i] * r[j]) / d5
                    - 15.0 * mr * r[i] * r[j] / (d5 * d2))
        })
    }
}

/// A magnetised layer under the airfield, as a single harmonic of the potential: its gradient is
/// `gradient_at_ground_nt_m` at the ground and decays as `exp(-2 pi h / wavelength)` with the
/// height h, so it matters in climb and descent and vanishes at altitude.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Layer {
    pub wavelength_m: f64,
    /// Direction of the wave vector, degrees from North.
    pub strike_deg: f64,
    pub phase_rad: f64,
    /// Depth of the layer below the ground, m.
    pub depth_m: f64,
    pub gradient_at_ground_nt_m: f64,
}

impl Layer {
    /// Field at `p` (NED from the site origin on the ground), nT: `B = -grad(phi)` with
    /// `phi = A cos(k x + phase) exp(k (z - depth))`, harmonic above the layer.
    pub fn field(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let k = std::f64::consts::TAU / self.wavelength_m;
        let s = self.strike_deg.to_radians();
        let h = Vector3::new(s.cos(), s.sin(), 0.0);
        let a = self.gradient_at_ground_nt_m / (k * k * (-k * self.depth_m).exp());
        let x = k * h.dot(p) + self.phase_rad;
        let e = (k * (p.z - self.depth_m)).min(0.0).exp();
        a * k * e * (x.sin() * h - x.cos() * Vector3::z())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dipole_jacobian_matches_numerical_difference_and_is_curl_and_divergence_free() {
        let d = Dipole {
            position_m: [0.3, -0.2, 1.8],
            moment_am2: [2.0, -1.0, 3.0],
        };
        let p = Vector3::new(0.1, 0.2, -0.1);
        let j = d.jacobian(&p);
        let h = 1e-5;
        for v in 0..3 {
            let mut dp = Vector3::zeros();
            dp[v] = h;
            let num = (d.field(&(p + dp)) - d.field(&(p - dp))) / (2.0 * h);
            for u in 0..3 {
                assert!((num[u] - j[(u, v)]).abs() < 1e-6 * j.norm(), "{u}{v}");
            }
        }
        assert!((j - j.transpose()).norm() < 1e-9 * j.norm());
        assert!(j.trace().abs() < 1e-9 * j.norm());
    }

    #[test]
    fn layer_is_curl_and_divergence_free_and_fades_with_height() {
        let layer = Layer {
            wavelength_m: 300.0,
            strike_deg: 30.0,
            phase_rad: 0.4,
            depth_m: 10.0,
            gradient_at_ground_nt_m: 20.0,
        };
        let jac = |p: Vector3<f64>| {
            let h = 1e-3;
            Matrix3::from_fn(|u, v| {
                let mut dp = Vector3::zeros();
                dp[v] = h;
                (layer.field(&(p + dp))[u] - layer.field(&(p - dp))[u]) / (2.0 * h)
            })
        };
        let j = jac(Vector3::new(40.0, -25.0, -2.0));
        assert!((j - j.transpose()).norm() < 1e-5 * j.norm(), "{j}");
        assert!(j.trace().abs() < 1e-5 * j.norm());
        assert!(j.norm() > 5.0 && j.norm() < 60.0, "{}", j.norm());
        assert!(jac(Vector3::new(40.0, -25.0, -1000.0)).norm() < 1e-6);
    }
}
