//! Validation against the simulator's truth: a coefficient file applied to a simulated ground
//! log (ideally a held-out site) and compared, component by component, with the tensor a
//! perfect cross would have measured there.

use super::Truth;
use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::{Corrector, Warming, survey_temperatures};
use crate::geometry::Component;
use crate::log::Log;

pub use crate::coefficients::validation::{ComponentError, Validation};

/// Why a validation cannot be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ValidateError {
    /// The truth is not the log's, or has no tensor to compare with.
    #[error(transparent)]
    Truth(#[from] crate::error::Invalid),
    #[error("the coefficients' derivative filter")]
    Filter(#[from] crate::coefficients::savgol::SavgolError),
    #[error(transparent)]
    Temperature(#[from] crate::coefficients::apply::TemperatureError),
}

impl From<String> for ValidateError {
    fn from(words: String) -> ValidateError {
        ValidateError::Truth(crate::error::Invalid(words))
    }
}

impl From<&str> for ValidateError {
    fn from(words: &str) -> ValidateError {
        ValidateError::Truth(words.into())
    }
}

/// The true tensor of `truth`, when it is one a validation can use (a simulated ground log's):
/// asked before the log is read, which may be long.
pub fn true_tensor(truth: &Truth) -> Result<&super::TensorTruth, ValidateError> {
    Ok(truth
        .tensor
        .as_ref()
        .ok_or("the truth file has no tensor: validation needs a simulated ground log")?)
}

/// Applies `coefficients` to `log` (at the heads' temperatures of the log, or `assume_c` for
/// every head) and compares with `truth` (which must be `log`'s).
pub fn validate(
    coefficients: &CoefficientFile,
    log: &Log,
    truth: &Truth,
    assume_c: Option<f64>,
) -> Result<Validation, ValidateError> {
    let tensor = true_tensor(truth)?;
    if tensor.t_s.len() != log.t_s.len() {
        return Err(format!(
            "the truth has {} samples but the log {}: not the log's truth file",
            tensor.t_s.len(),
            log.t_s.len()
        )
        .into());
    }
    let same_times = |a: Option<&f64>, b: Option<&f64>| match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() < 1e-6,
        _ => false,
    };
    if !same_times(tensor.t_s.first(), log.t_s.first())
        || !same_times(tensor.t_s.last(), log.t_s.last())
        || truth.settings.kind != super::Kind::Ground
        || truth.first_reading_nt.is_some_and(|first| {
            log.b_nt.first().is_none_or(|b| {
                b.as_flattened()
                    .iter()
                    .zip(first.as_flattened())
                    .any(|(a, t)| (a - t).abs() > 1e-3)
            })
        })
    {
        return Err(
            "the truth file's times, kind (ground) or first reading differ from the log's: not the log's truth file"
                .into(),
        );
    }
    for c in Component::ALL {
        match tensor.finite_difference.get(c.name()) {
            Some(v) if v.len() == log.t_s.len() => {}
            Some(v) => {
                return Err(format!(
                    "the truth's {} has {} values for the log's {} samples: not the log's truth file",
                    c.name(),
                    v.len(),
                    log.t_s.len()
                ).into());
            }
            None => return Err(format!("the truth file has no {} tensor", c.name()).into()),
        }
    }
    let corrector = Corrector::new(coefficients)?;
    let (temperatures, survey) = survey_temperatures(
        coefficients,
        log,
        assume_c,
        "--assume-temp-c",
        0..log.t_s.len(),
    )?;
    let corrected = corrector.correct(log, temperatures, None);
    let mut sums = [0.0; 6];
    let mut counts = [0usize; 6];
    for (g, &i) in corrected.g.iter().zip(&corrected.index) {
        for c in Component::ALL {
            // A component without a value (a head's temperature missing) is not compared.
            if g[c.index()].is_finite() {
                let d = g[c.index()] - tensor.finite_difference[c.name()][i];
                sums[c.index()] += d * d;
                counts[c.index()] += 1;
            }
        }
    }
    if counts.contains(&0) {
        return Err("no sample of the log gets a corrected value in every component".into());
    }
    let floor = truth.noise_floor_nt_m;
    Ok(Validation {
        samples: corrected.g.len(),
        noise_floor_nt_m: floor,
        components: Component::ALL
            .iter()
            .map(|c| {
                let rms = (sums[c.index()] / counts[c.index()] as f64).sqrt();
                ComponentError {
                    component: *c,
                    rms_nt_m: rms,
                    ratio_to_floor: rms / floor,
                }
            })
            .collect(),
        warnings: {
            let mut w = survey.warnings(coefficients, &log.source);
            if assume_c.is_none() {
                let mut warming = Warming::default();
                warming.add(log);
                w.extend(warming.warning(coefficients, &log.source));
            }
            w
        },
    })
}
