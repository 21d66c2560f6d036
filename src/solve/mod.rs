//! The two correction stages (METHOD.md): [`stage1`] fits each component's static and
//! derivative coefficients on the high-altitude flight, [`stage2`] fits the six scale factors on
//! the ground rotation. [`savgol`] is the derivative estimator both they and the formula use.

pub mod absolute;
pub mod savgol;
pub mod stage1;
pub mod stage2;

/// Why a stage could not produce coefficients. Each says what the data lack.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    #[error("{0}")]
    Unsolvable(String),
    #[error("bad settings: {0}")]
    Settings(String),
    #[error("cancelled")]
    Cancelled,
}

use serde::Serialize;

use crate::coefficients::CoefficientFile;
use crate::geometry::Component;
use crate::log::Log;
use crate::progress::{Cancel, Progress};

/// Settings of both stages.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Settings {
    pub stage1: stage1::Settings,
    pub stage2: stage2::Settings,
}

/// The whole calibration: the coefficient file ready to write (scales folded in, `quality` and
/// `inputs` filled), and both reports.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub coefficients: CoefficientFile,
    pub stage1: stage1::Report,
    pub stage2: stage2::Report,
    pub warnings: Vec<String>,
}

fn file_entry(log: &Log) -> serde_json::Value {
    let name = log
        .source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let sha = crate::fsutil::sha256_hex(&log.source).unwrap_or_default();
    serde_json::json!({ "file": name, "sha256": sha, "samples": log.t_s.len() })
}

/// Runs stage 1 on the flight, stage 2 on the ground rotation, and folds the scales in.
pub fn calibrate(
    flight: &Log,
    ground: &Log,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Calibration, SolveError> {
    // The input hashes are only needed at the end: compute them beside the solve.
    let (solved, hashes) = std::thread::scope(|scope| {
        let hashes = std::thread::Builder::new()
            .name("hash-inputs".into())
            .spawn_scoped(scope, || (file_entry(flight), file_entry(ground)))
            .expect("spawning a worker thread");
        let solved = stage1::solve(flight, &settings.stage1, progress, cancel).and_then(|s1| {
            let s2 = stage2::solve(ground, &s1.coefficients, &settings.stage2, progress, cancel)?;
            Ok((s1, s2))
        });
        (solved, hashes.join().expect("hashing does not panic"))
    });
    let (s1, s2) = solved?;
    let mut coefficients = s1.coefficients;
    for c in Component::ALL {
        coefficients.components.get_mut(c).scale = s2.p[c.index()];
    }
    let mut warnings: Vec<String> = flight.warnings.clone();
    warnings.extend(ground.warnings.iter().cloned());
    warnings.extend(s1.report.warnings.iter().cloned());
    warnings.extend(s2.report.warnings.iter().cloned());
    if !ground.info.serial.is_empty()
        && !flight.info.serial.is_empty()
        && ground.info.serial != flight.info.serial
    {
        warnings.push(format!(
            "the flight is from instrument {} but the ground rotation from {}",
            flight.info.serial, ground.info.serial
        ));
    }
    coefficients.quality = Some(serde_json::json!({
        "stage1": s1.report,
        "stage2": s2.report,
        "warnings": warnings,
    }));
    coefficients.inputs = Some(serde_json::json!({
        "flight": hashes.0,
        "ground": hashes.1,
        "settings": settings,
        "software": { "name": "gradcal", "version": env!("CARGO_PKG_VERSION") },
    }));
    Ok(Calibration {
        coefficients,
        stage1: s1.report,
        stage2: s2.report,
        warnings,
    })
}
