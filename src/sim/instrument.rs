//! The simulated fluxgates: each reads `T = C B(t - delay) + offset + noise`, with
//! `C = scale * non-orthogonality * misalignment`, drawn per fluxgate from the instrument seed
//! at the magnitudes docs/METHOD.md gives for Mag629-class sensors.

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::field::EarthField;

/// The error parameters of one fluxgate.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FluxgateErrors {
    /// Scale factor of each axis (1 = perfect).
    pub scale: [f64; 3],
    /// Non-orthogonality: y axis tilted towards x; z axis tilted towards x and towards y.
    pub nonorthogonality_deg: [f64; 3],
    /// Misalignment to the AHRS frame, as a small rotation vector.
    pub misalignment_deg: [f64; 3],
    #[serde(rename = "offset_nT")]
    pub offset_nt: [f64; 3],
    /// Time delay of the fluxgate's response, s.
    pub delay_s: f64,
}

impl FluxgateErrors {
    /// A perfect fluxgate.
    pub fn ideal() -> Self {
        FluxgateErrors {
            scale: [1.0; 3],
            nonorthogonality_deg: [0.0; 3],
            misalignment_deg: [0.0; 3],
            offset_nt: [0.0; 3],
            delay_s: 0.0,
        }
    }

    /// The matrix `C` of `T = C B + offset`: row `i` is axis `i`'s sensing direction, scaled.
    pub fn matrix(&self) -> Matrix3<f64> {
        let [a, b, c] = self.nonorthogonality_deg.map(|d| d.to_radians().sin());
        let n = Matrix3::new(
            1.0,
            0.0,
            0.0,
            a,
            (1.0 - a * a).sqrt(),
            0.0,
            b,
            c,
            (1.0 - b * b - c * c).sqrt(),
        );
        let misalign = Rotation3::new(Vector3::from(self.misalignment_deg.map(f64::to_radians)));
        Matrix3::from_diagonal(&Vector3::from(self.scale)) * n * misalign.matrix().transpose()
    }
}

/// Draws the four fluxgates of the instrument with serial `seed`.
pub fn draw(seed: u64, max_delay_s: f64) -> Vec<FluxgateErrors> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1A57_2016);
    let scale = Normal::new(1.0, 0.004).expect("valid sigma");
    let angle = |sigma: f64| Normal::new(0.0, sigma).expect("valid sigma");
    let nonorth = angle(0.2);
    let misalign = angle(0.3);
    let offset = angle(30.0);
    (0..4)
        .map(|_| FluxgateErrors {
            scale: [0; 3].map(|_| scale.sample(&mut rng)),
            nonorthogonality_deg: [0; 3].map(|_| nonorth.sample(&mut rng)),
            misalignment_deg: [0; 3].map(|_| misalign.sample(&mut rng)),
            offset_nt: [0; 3].map(|_| offset.sample(&mut rng)),
            delay_s: rng.random_range(0.0..=max_delay_s.max(0.0)),
        })
        .collect()
}

/// The paper's site (Wudalianchi, mid-2016, IGRF) with a diurnal change and a weak regional
/// gradient drawn from `rng`.
pub fn site_field(rng: &mut ChaCha8Rng) -> EarthField {
    let g = Normal::new(0.0, 0.003).expect("valid sigma");
    let (a, b, c, d, e) = (
        g.sample(rng),
        g.sample(rng),
        g.sample(rng),
        g.sample(rng),
        g.sample(rng),
    );
    EarthField {
        total_nt: 56_666.0,
        inclination_deg: 66.3,
        declination_deg: -11.5,
        diurnal_nt: rng.random_range(10.0..30.0),
        diurnal_period_s: 6.0 * 3600.0,
        diurnal_phase_rad: rng.random_range(0.0..std::f64::consts::TAU),
        regional_gradient_nt_m: [[a, b, c], [b, d, e], [c, e, -(a + d)]],
    }
}
