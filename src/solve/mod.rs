//! The two correction stages (docs/METHOD.md): [`stage1`] fits each component's static and
//! derivative coefficients on the high-altitude flight, [`ground`] (stage 2 and beyond it) fits
//! the scales or the full-tensor mixing on the ground rotation; [`calibrate`] runs it all. The
//! derivative estimator they share with the correction formula is the formula's own,
//! [`crate::coefficients::savgol`]; the statistics they share (noise, time blocks, the robust
//! covariance) are in `statistics.rs`, the errors in [`error`]. Files inside `solve/` import
//! each other one way only (`tests/layers.rs`): this file uses them all and none uses it.

pub mod error;
pub mod ground;
pub mod joint;
pub mod options;
pub mod quality;
mod settings;
pub mod stage1;
mod statistics;
pub mod temperature;
pub mod warning;

pub use error::{FitError, SolveError};

use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::Temperatures;
use crate::geometry::Component;
use crate::log::Log;
use crate::progress::{Cancel, Progress};

pub use ground::ExportedModel;
pub use settings::Settings;
pub use warning::Warning;

/// The whole calibration: the coefficient file ready to write (ground model folded in,
/// `quality` and `inputs` filled), and the reports.
#[derive(Debug, Clone)]
pub struct Calibration {
    pub coefficients: CoefficientFile,
    /// The same instrument with the scale-only ground model, for comparison.
    pub scale_only: CoefficientFile,
    /// The figures of both stages: what the file's `quality` section is written from (the
    /// ground model it holds, the frame, the offset change, each stage's report, the warnings).
    pub quality: quality::Quality,
    /// The heads' temperatures the survey expects, as set.
    pub survey_c: Option<[f64; 2]>,
    /// The heads' cores' temperatures at every flight sample, as the fit found them (they lag
    /// the sensors by minutes), when the logs have the heads' temperatures.
    pub flight_core_c: Option<Vec<[f64; 4]>>,
}

/// An offset change above this (nT/m) is worth a word to the operator.
const LARGE_OFFSET_CHANGE_NT_M: f64 = 100.0;

/// Whether a ground rotation (a recording so far) would be accepted with these stage-1
/// coefficients (a flight's, at its temperature): the ground's own static rows at its own
/// temperature first, when its attitude can fix them, then [`ground::check`], the decision of
/// the calibration, so a guide that says "enough" says what the solve will do.
pub fn check_ground(
    ground: &Log,
    stage1: &CoefficientFile,
    settings: &ground::Settings,
) -> Result<(), SolveError> {
    let at_ground = ground_frame(ground, stage1, settings)
        .and_then(|frame| joint::ground_rows_only(ground, stage1, frame));
    match &at_ground {
        Some((coefficients, core)) => ground::solve(
            ground,
            coefficients,
            at(core),
            settings,
            &crate::progress::Silent,
            &Cancel::default(),
        )
        .map(|_| ()),
        None => ground::check(ground, stage1, settings),
    }
    .map_err(|e| {
        let mismatch =
            log_instrument_differs(ground, (&stage1.instrument.serial, stage1.baselines()));
        e.of_instruments(mismatch.map(|m| {
            format!(
                "the ground rotation is from another instrument than the stage-1 coefficients ({m})"
            )
        }))
    })
}

/// How the instrument of `log` differs from `expected` (serial, baselines), in words; the
/// log's baselines count only where it says them itself (a CSV's are a setting).
fn log_instrument_differs(
    log: &Log,
    expected: (&str, crate::geometry::Baselines),
) -> Option<String> {
    let baselines = match log.info_in_log {
        true => log.info.baselines(),
        false => expected.1,
    };
    crate::log::other_instrument((&log.info.serial, baselines), expected)
}

/// The heads' temperatures the coefficients are applied at inside the solve: the cores'
/// estimate when the joint fit made one.
fn at(core: &Option<Vec<[f64; 4]>>) -> Temperatures<'_> {
    match core {
        Some(c) => Temperatures::PerSample(c),
        None => Temperatures::OfLog,
    }
}

fn file_entry(log: &Log) -> serde_json::Value {
    let name = log
        .source
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    serde_json::json!({ "file": name, "sha256": log.sha256, "samples": log.t_s.len() })
}

/// The ground's frame for the joint fit: the reference fluxgates against its attitude.
fn ground_frame(
    ground: &Log,
    stage1: &CoefficientFile,
    settings: &ground::Settings,
) -> Option<joint::GroundFrame> {
    ground::attitude_frame(ground, stage1, settings).map(|f| joint::GroundFrame {
        maps: [f.a(0), f.a(1)],
        ahrs_lag_s: 0.5 * (f.ahrs_lag_s[0] + f.ahrs_lag_s[1]),
    })
}

/// Runs stage 1 on the flight, the static coefficients and temperature terms on both logs,
/// stage 2 on the ground rotation, and folds the ground model in.
pub fn calibrate(
    flight: &Log,
    ground: &Log,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Calibration, SolveError> {
    // The flight alone first: its refusals are the flight's, whatever the ground log is. (Its
    // temperatures only where the ground has them too: one set of terms must describe both
    // logs, and the ground's frame and rows are taken with the flight's coefficients.)
    let one_sided = settings.stage1.use_temperature
        && flight.temperature.is_some()
        && ground.temperature.is_none();
    let stage1_settings = stage1::Settings {
        use_temperature: settings.stage1.use_temperature && !one_sided,
        temperature_remedy: (flight.temperature.is_some() != ground.temperature.is_some()).then(
            || temperature::unused_remedy(flight, Some(ground), settings.stage1.use_temperature),
        ),
        ..settings.stage1.clone()
    };
    // (Stage 1's refusals name a step in the flight's heads' temperatures itself.)
    let first = stage1::solve(flight, &stage1_settings, progress, cancel)?;
    with_stage1(flight, ground, first, settings, progress, cancel).map_err(|e| {
        let mismatch =
            log_instrument_differs(ground, (&flight.info.serial, flight.info.baselines()));
        match mismatch {
            Some(m) => e.of_instruments(Some(format!(
                "the ground rotation is from another instrument than the flight ({m})"
            ))),
            None => e.of_temperature_step(temperature::largest_step_words(&[
                (flight, settings.stage1.selection.time_range()),
                (ground, None),
            ])),
        }
    })
}

/// [`calibrate`] once stage 1 has solved the flight.
fn with_stage1(
    flight: &Log,
    ground: &Log,
    first: stage1::Stage1,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Calibration, SolveError> {
    let frame = ground_frame(ground, &first.coefficients, &settings.stage2);
    let j = joint::solve(
        &joint::Inputs {
            flight,
            ground,
            frame,
            stage1: &first,
            stage1_settings: &settings.stage1,
        },
        &settings.joint,
        progress,
        cancel,
    )?;
    let s1 = stage1::Stage1 {
        report: stage1::refigure(
            flight,
            &first,
            &j.coefficients,
            at(&j.core_flight),
            &settings.stage1,
        )?,
        coefficients: j.coefficients.clone(),
        mask: first.mask,
        core_c: j.core_flight.clone(),
    };
    let ground::Ground {
        fitted: mut s2,
        mut full,
        warnings: mut model_warnings,
    } = ground::solve(
        ground,
        &s1.coefficients,
        at(&j.core_ground),
        &settings.stage2,
        progress,
        cancel,
    )?;
    let mut scale_only = s1.coefficients.clone();
    for c in Component::ALL {
        scale_only.components.get_mut(c).scale = s2.p[c.index()];
    }
    let mut warnings: Vec<Warning> = flight.warnings.iter().cloned().map(Warning::Log).collect();
    let (coefficients, ground_model, frame_source, offset_change) = match &full {
        Some(f) => (
            ground::mixing::with_mixing(&s1.coefficients, &f.mixing),
            ExportedModel::FullTensor,
            f.frame_source,
            f.offset_change.clone(),
        ),
        None => (
            scale_only.clone(),
            ExportedModel::ScaleOnly,
            ground::mixing::FrameSource::ReferenceFluxgates,
            s2.report.offset_change.clone(),
        ),
    };
    // The ground stage fits the offset change on the ground corrected at its cores'
    // temperatures: how well the temperature terms predict the ground's offsets is part of
    // its uncertainty.
    let mut offset_change = offset_change;
    for o in &mut offset_change {
        if let Some(s) = j
            .report
            .components
            .iter()
            .find(|r| r.component == o.component)
            .and_then(|r| r.ground_offset_sigma_nt_m)
        {
            o.sigma = o.sigma.hypot(s);
        }
    }
    // One offset change in the file, wherever it shows.
    if let Some(f) = full.as_mut() {
        f.offset_change = offset_change.clone();
    }
    if full.is_none() {
        s2.report.offset_change = offset_change.clone();
    }
    if let Some(big) = offset_change
        .iter()
        .filter(|o| o.nt_m.abs() > LARGE_OFFSET_CHANGE_NT_M)
        .max_by(|a, b| a.nt_m.abs().total_cmp(&b.nt_m.abs()))
    {
        model_warnings.push(Warning::LargeOffsetChange {
            component: big.component,
            nt_m: big.nt_m,
        });
    }
    let mut coefficients = coefficients;
    warnings.extend(ground.warnings.iter().cloned().map(Warning::Log));
    warnings.extend(s1.report.warnings.iter().cloned());
    warnings.extend(j.report.warnings.iter().cloned());
    warnings.extend(s2.report.warnings.iter().cloned());
    warnings.extend(model_warnings);
    if !ground.info.serial.is_empty()
        && !flight.info.serial.is_empty()
        && ground.info.serial != flight.info.serial
    {
        warnings.push(Warning::TwoInstruments {
            flight: flight.info.serial.clone(),
            ground: ground.info.serial.clone(),
        });
    }
    warnings.extend(
        ground
            .baselines_contradict(flight.info.baselines(), "the flight")
            .map(Warning::Baselines),
    );
    coefficients.inputs = Some(serde_json::json!({
        "flight": file_entry(flight),
        "ground": file_entry(ground),
        "settings": settings,
        "software": { "name": "gradcal", "version": env!("CARGO_PKG_VERSION") },
    }));
    let quality = quality::Quality {
        ground_model,
        frame_source,
        offset_change,
        stage1: s1.report,
        joint: j.report,
        stage2: s2.report,
        full_tensor: full,
        warnings,
        validation: None,
    };
    coefficients.quality = Some(quality.to_value());
    Ok(Calibration {
        coefficients,
        scale_only,
        quality,
        survey_c: settings.joint.survey_c,
        flight_core_c: s1.core_c,
    })
}
