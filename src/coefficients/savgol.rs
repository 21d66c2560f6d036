//! Savitzky-Golay time derivatives, the one derivative estimator the fit and the correction
//! formula (SPEC.md section 4) share: the least-squares polynomial of degree `polyorder` over a
//! centred window of `window` samples, differentiated at the centre.

use nalgebra::DMatrix;

use crate::geometry::Fluxgates;

/// A Savitzky-Golay derivative filter at a fixed sample rate.
#[derive(Debug, Clone, PartialEq)]
pub struct SavitzkyGolay {
    window: usize,
    polyorder: usize,
    /// `weights[j - 1][i]`: tap `i` of the j-th derivative, already divided by `dt^j`.
    weights: Vec<Vec<f64>>,
}

/// Why a filter cannot be built.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum SavgolError {
    #[error("Savitzky-Golay window must be odd, from 3 to 1001, got {0}")]
    Window(usize),
    #[error(
        "Savitzky-Golay polyorder must be between 1 and the smaller of window - 1 and 10 (here {max}), got {got}"
    )]
    Polyorder { got: usize, max: usize },
    #[error("sample rate must be positive and finite, got {0} Hz")]
    Rate(f64),
    #[error(
        "Savitzky-Golay window {window} with polyorder {polyorder} is numerically singular; use a polyorder of at most {MAX_POLYORDER}"
    )]
    Singular { window: usize, polyorder: usize },
}

/// Longest window accepted (25 s at 40 Hz).
pub const MAX_WINDOW: usize = 1001;

/// Highest polynomial order accepted: beyond it the normal equations lose all precision.
pub const MAX_POLYORDER: usize = 10;

impl SavitzkyGolay {
    /// Builds the filter for derivatives of order 1..=polyorder.
    pub fn new(window: usize, polyorder: usize, rate_hz: f64) -> Result<Self, SavgolError> {
        if !(3..=MAX_WINDOW).contains(&window) || window.is_multiple_of(2) {
            return Err(SavgolError::Window(window));
        }
        if polyorder == 0 || polyorder >= window || polyorder > MAX_POLYORDER {
            return Err(SavgolError::Polyorder {
                got: polyorder,
                max: (window - 1).min(MAX_POLYORDER),
            });
        }
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(SavgolError::Rate(rate_hz));
        }
        let half = (window / 2) as f64;
        let a = DMatrix::from_fn(window, polyorder + 1, |i, p| {
            (i as f64 - half).powi(p as i32)
        });
        // (A^T A)^-1 A^T: row p gives the p-th polynomial coefficient; A^T A is small and
        // well-conditioned for the windows used here.
        let ata = a.transpose() * &a;
        let pinv = ata
            .try_inverse()
            .filter(|inv| inv.iter().all(|v| v.is_finite()))
            .ok_or(SavgolError::Singular { window, polyorder })?
            * a.transpose();
        let dt = 1.0 / rate_hz;
        let mut weights = Vec::with_capacity(polyorder);
        let mut factorial = 1.0;
        for j in 1..=polyorder {
            factorial *= j as f64;
            let scale = factorial / dt.powi(j as i32);
            weights.push((0..window).map(|i| pinv[(j, i)] * scale).collect());
        }
        Ok(SavitzkyGolay {
            window,
            polyorder,
            weights,
        })
    }

    /// Number of samples in the window (odd).
    pub fn window(&self) -> usize {
        self.window
    }

    /// Degree of the fitted polynomial, the highest derivative order available.
    pub fn polyorder(&self) -> usize {
        self.polyorder
    }

    /// Samples at each end of a segment that get no derivative: `(window - 1) / 2`.
    pub fn half(&self) -> usize {
        self.window / 2
    }

    /// The `order`-th derivative of one fluxgate's three axes at sample `k` of `segment`, in
    /// nT/s^order. `k` must be at least `half()` from either end of the segment.
    pub fn derivative(
        &self,
        segment: &[Fluxgates],
        fluxgate: usize,
        order: usize,
        k: usize,
    ) -> [f64; 3] {
        let w = &self.weights[order - 1];
        let start = k - self.half();
        let mut d = [0.0; 3];
        for (tap, sample) in w.iter().zip(&segment[start..start + self.window]) {
            for (axis, value) in d.iter_mut().enumerate() {
                *value += tap * sample[fluxgate][axis];
            }
        }
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(f: impl Fn(f64) -> f64, rate_hz: f64, n: usize) -> Vec<Fluxgates> {
        (0..n)
            .map(|k| {
                let v = f(k as f64 / rate_hz);
                [[v, 2.0 * v, -v]; 4]
            })
            .collect()
    }

    #[test]
    fn derivatives_of_a_cubic_are_exact() {
        let rate = 40.0;
        let sg = SavitzkyGolay::new(7, 3, rate).unwrap();
        let s = series(|t| 3.0 + 2.0 * t - 5.0 * t * t + 0.5 * t * t * t, rate, 50);
        let k = 20;
        let t = k as f64 / rate;
        let d1 = sg.derivative(&s, 1, 1, k);
        let d2 = sg.derivative(&s, 1, 2, k);
        let d3 = sg.derivative(&s, 1, 3, k);
        assert!(
            (d1[0] - (2.0 - 10.0 * t + 1.5 * t * t)).abs() < 1e-9,
            "{d1:?}"
        );
        assert!((d1[1] - 2.0 * (2.0 - 10.0 * t + 1.5 * t * t)).abs() < 1e-9);
        assert!((d2[2] + (-10.0 + 3.0 * t)).abs() < 1e-7, "{d2:?}");
        assert!((d3[0] - 3.0).abs() < 1e-5, "{d3:?}");
    }

    #[test]
    fn bad_settings_are_errors() {
        assert_eq!(SavitzkyGolay::new(6, 3, 40.0), Err(SavgolError::Window(6)));
        assert!(SavitzkyGolay::new(5, 5, 40.0).is_err());
        assert!(SavitzkyGolay::new(7, 3, f64::NAN).is_err());
        assert!(SavitzkyGolay::new(1001, 60, 40.0).is_err());
        assert!(SavitzkyGolay::new(1001, 10, 40.0).is_ok());
        assert!(SavitzkyGolay::new(1_000_001, 3, 40.0).is_err());
    }
}
