//! Stage 1, high altitude (docs/METHOD.md): the true gradient is ~0, so each component is fitted to
//! zero by linear least squares. The reference fluxgate n keeps `n.static = e_u` and no
//! derivative terms (the identifiability fix: the literal problem has a null space); fluxgate m's
//! static row, its derivative rows of order 1..h and the offset are fitted. The order h is chosen
//! per component by a two-fold held-out residual over interleaved time blocks. `fit.rs` holds
//! the least squares (Gram matrices per fold, fits, residual figures, outlier blocks).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::coefficients::apply::Temperatures;
use crate::coefficients::savgol::SavitzkyGolay;
use crate::coefficients::{
    self, CoefficientFile, Components, Derivative, Instrument, TemperatureRange,
};
use crate::geometry::Component;
use crate::log::Log;
use crate::progress::{Cancel, Progress};
use crate::solve::error::SolveError;
use crate::solve::warning::Warning;

mod fit;
mod settings;
use fit::{Pass, Sums, Thermal, figures, outlier_blocks};
pub use settings::{Selection, Settings};

/// A residual below this, nT/m, is never a reason to refuse (data with almost no noise, such
/// as synthetic logs, have a tiny one).
pub const MEANINGFUL_RESIDUAL_NT_M: f64 = 1.0;

/// A flight whose altitude varies by less than this, m, climbed to no altitude (a climb to
/// survey height is hundreds of metres).
pub const MIN_CLIMB_M: f64 = 100.0;

/// A log whose position moves slower than this, m/s, in nine of ten of its seconds is no
/// flight: a towed bird flies at 25 m/s and more, a ground rotation stands (a flight with a
/// long wait on the apron, or without GPS for a part, still moves in more than one second of
/// ten). The automatic selection says
/// so; a level flight at a constant altitude is a flight. The ground stage refuses a ground
/// log that moves faster, far from one point, as a flight.
pub const MIN_FLIGHT_SPEED_M_S: f64 = 5.0;
/// The automatic selection takes the top tenth of the altitude range flown, but never a band
/// narrower than this, m: a flight logged at altitude only (1185-1215 m) would otherwise keep its
/// top 3 m, a fifth of its samples, and nothing in the field changes over 50 m up there.
pub const MIN_ALTITUDE_BAND_M: f64 = 50.0;

/// The ground speed a log with positions stays under in nine of ten of its seconds, m/s (the
/// 90th percentile, from the positions one second apart; `None` without positions, or shorter
/// than two seconds).
pub fn ground_speed_m_s(log: &Log) -> Option<f64> {
    let p = log.position.as_ref()?;
    let step = (log.sample_rate_hz.round() as usize).max(1);
    let mut speeds: Vec<f64> = (step..p.len())
        .step_by(step)
        .filter_map(|i| {
            let dt = log.t_s[i] - log.t_s[i - step];
            (dt > 0.0).then(|| crate::log::horizontal_distance_m(p[i - step], p[i]) / dt)
        })
        .collect();
    if speeds.is_empty() {
        return None;
    }
    let k = (speeds.len() - 1) * 9 / 10;
    Some(*speeds.select_nth_unstable_by(k, f64::total_cmp).1)
}

/// The fit of one component.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ComponentFit {
    pub component: Component,
    pub rms_before_nt_m: f64,
    pub rms_after_nt_m: f64,
    pub improvement_ratio: f64,
    /// Derivative order chosen.
    pub order: usize,
    /// The corrected component's own sample-to-sample (white) noise, nT/m: at altitude, where
    /// the gradient is zero, the residual after the fit comes down to it.
    pub noise_nt_m: f64,
    /// Held-out RMS for each order tried, nT/m.
    pub heldout_rms_nt_m: Vec<f64>,
    /// Condition number of the standardised design matrix of the chosen order.
    pub condition_number: f64,
}

/// RMS of `C_T` before and after.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct CtFit {
    pub rms_before_nt_m: f64,
    pub rms_after_nt_m: f64,
    pub improvement_ratio: f64,
}

/// What stage 1 did and how well.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "Stage1Report")]
pub struct Report {
    /// Which samples were used, in words.
    pub selection: String,
    pub samples_used: usize,
    /// Seconds of the selection left out as outliers.
    pub excluded_s: f64,
    pub components: Vec<ComponentFit>,
    pub ct: CtFit,
    pub warnings: Vec<Warning>,
}

/// Coefficients with all `scale = 1`, and the report.
#[derive(Debug, Clone)]
pub struct Stage1 {
    pub coefficients: CoefficientFile,
    pub report: Report,
    /// The flight samples the fit used (the selection, outlier blocks left out).
    pub mask: Vec<bool>,
    /// The heads' core temperatures at every flight sample, when the flight has them.
    pub core_c: Option<Vec<[f64; 4]>>,
}

/// The reference temperature (the mean of the cores over the samples `mask` keeps, to 0.1
/// degree) and the cores stage 1 fits with; refused when no kept sample has them.
fn thermal_of<'a>(
    log: &Log,
    core_c: &'a [[f64; 4]],
    mask: &[bool],
    selection: &str,
) -> Result<Thermal<'a>, SolveError> {
    let (mut sum, mut n) = (0.0, 0usize);
    let mut per_head = [0usize; 4];
    let mut selected = 0usize;
    for (i, c) in core_c.iter().enumerate() {
        if !mask[i] {
            continue;
        }
        selected += 1;
        for (count, v) in per_head.iter_mut().zip(c) {
            *count += usize::from(v.is_finite());
        }
        if c.iter().all(|v| v.is_finite()) {
            sum += c.iter().sum::<f64>();
            n += 4;
        }
    }
    if selected == 0 {
        return Err(fit::no_usable_samples(log, selection));
    }
    if n == 0 {
        let heads: Vec<String> = per_head
            .iter()
            .enumerate()
            .map(|(h, k)| format!("head {h} at {k}"))
            .collect();
        return Err(SolveError::Unsolvable(format!(
            "{} has head temperatures, but not one of its {selected} selected samples has all four heads' (a sample needs every head's: {}); a head without readings there, or readings taken as none (see the warnings)",
            log.source.display(),
            heads.join(", ")
        )));
    }
    Ok(Thermal {
        core_c,
        reference_c: (sum / n as f64 * 10.0).round() / 10.0,
    })
}

/// The flight samples a [`Selection`] picks.
#[derive(Debug, Clone)]
pub struct Selected {
    /// Whether each sample of the log is used.
    pub mask: Vec<bool>,
    /// The selection in words ("altitude >= 1150 m (automatic: ...)").
    pub description: String,
    /// What the selection found wrong (no position; a flight that never left the ground).
    pub warnings: Vec<Warning>,
}

/// A time as given, to the millisecond: `1001.0000000000001` is `1001`, `12.5` stays.
pub(crate) fn millis(t: f64) -> String {
    let s = format!("{t:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Picks the flight samples to use.
pub fn select(log: &Log, selection: &Selection) -> Result<Selected, SolveError> {
    let n = log.t_s.len();
    let mut warnings = Vec::new();
    let by_altitude = |min_alt: f64, alts: &[[f64; 3]]| -> Vec<bool> {
        alts.iter().map(|p| p[2] >= min_alt).collect()
    };
    match selection {
        Selection::All => Ok(Selected {
            mask: vec![true; n],
            description: "all samples".into(),
            warnings,
        }),
        Selection::TimeRange(a, b) if b < a => Err(SolveError::Settings(format!(
            "the time range ends (log time {} s) before it begins ({} s)",
            millis(*b),
            millis(*a)
        ))),
        // (To the millisecond: a range set as an offset from the log's start is a sum.)
        Selection::TimeRange(a, b) => Ok(Selected {
            mask: log.t_s.iter().map(|t| t >= a && t <= b).collect(),
            description: format!("log time {} s to {} s", millis(*a), millis(*b)),
            warnings,
        }),
        Selection::MinAltitude(h) => match &log.position {
            Some(p) => Ok(Selected {
                mask: by_altitude(*h, p),
                description: format!("altitude >= {h:.0} m"),
                warnings,
            }),
            None => Err(SolveError::Settings(format!(
                "an altitude threshold needs the {} topic, which {} does not have; give a time range instead",
                crate::log::TOPIC_POSITION,
                log.source.display()
            ))),
        },
        Selection::Auto => match &log.position {
            Some(p) => {
                let mut alts: Vec<f64> = p.iter().map(|p| p[2]).collect();
                alts.sort_by(f64::total_cmp);
                let q = |f: f64| alts[((alts.len() - 1) as f64 * f).round() as usize];
                let (lo, hi) = (q(0.01), q(0.99));
                let tenth = 0.1 * (hi - lo);
                let threshold = hi - tenth.max(MIN_ALTITUDE_BAND_M);
                if let Some(speed) = ground_speed_m_s(log)
                    && speed < MIN_FLIGHT_SPEED_M_S
                {
                    warnings.push(Warning::NotAFlight {
                        log: log.source.display().to_string(),
                        speed_m_s: speed,
                        flight_m_s: MIN_FLIGHT_SPEED_M_S,
                        altitude_m: [lo, hi],
                    });
                }
                Ok(Selected {
                    mask: by_altitude(threshold, p),
                    description: if tenth >= MIN_ALTITUDE_BAND_M {
                        format!(
                            "altitude >= {threshold:.0} m (automatic: the top tenth of {lo:.0}-{hi:.0} m)"
                        )
                    } else {
                        format!(
                            "altitude >= {threshold:.0} m (automatic: within {MIN_ALTITUDE_BAND_M:.0} m of the top of {lo:.0}-{hi:.0} m)"
                        )
                    },
                    warnings,
                })
            }
            None => {
                warnings.push(Warning::NoPosition {
                    log: log.source.display().to_string(),
                });
                Ok(Selected {
                    mask: vec![true; n],
                    description: "all samples (no position topic)".into(),
                    warnings,
                })
            }
        },
    }
}

/// Runs stage 1 on a flight log. Time blocks whose residual stands far above the rest (climb
/// or descent left in, interference, spikes) are left out and the fit repeated, with a warning.
pub fn solve(
    log: &Log,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Stage1, SolveError> {
    // A refusal of a flight whose heads' temperatures step names the step first: the model's
    // cores cannot follow it, and the refusal's own advice may not mend it.
    solve_as_is(log, settings, progress, cancel).map_err(|e| {
        e.of_temperature_step(crate::solve::temperature::largest_step_words(&[(
            log,
            settings.selection.time_range(),
        )]))
    })
}

fn solve_as_is(
    log: &Log,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Stage1, SolveError> {
    if settings.max_order > settings.polyorder {
        return Err(SolveError::Settings(format!(
            "derivative order {} needs a Savitzky-Golay polyorder of at least that, got {}",
            settings.max_order, settings.polyorder
        )));
    }
    let Selected {
        mut mask,
        description: selection,
        mut warnings,
    } = select(log, &settings.selection)?;
    let t0 = log.t_s.first().copied().unwrap_or(0.0);
    // With the heads' temperatures: each core's, at a typical lag (the joint fit chooses it).
    let core_c = settings
        .use_temperature
        .then(|| {
            crate::solve::temperature::estimate(
                log,
                [settings.core_lag_s; 4],
                crate::solve::temperature::TYPICAL_START,
            )
        })
        .flatten();
    let fit_and_score = |mask: &[bool], warnings: &mut Vec<Warning>| {
        let thermal = match &core_c {
            Some(core) => Some(thermal_of(log, core, mask, &selection)?),
            None => None,
        };
        let pass = fit_pass(
            log, mask, settings, progress, cancel, &selection, warnings, thermal,
        )?;
        let temps = match &core_c {
            Some(c) => Temperatures::PerSample(c),
            None => Temperatures::OfLog,
        };
        let f = figures(
            log,
            &pass.coefficients,
            temps,
            mask,
            t0,
            settings.outlier_block_s,
        )?;
        Ok::<_, SolveError>((pass, f))
    };
    let (mut pass, mut f) = fit_and_score(&mask, &mut warnings)?;
    let mut excluded = 0usize;
    if settings.outlier_factor > 0.0 {
        for _ in 0..3 {
            let bad = outlier_blocks(&f, settings.outlier_factor);
            if bad.is_empty() {
                break;
            }
            let mut trial = mask.clone();
            let mut dropped = 0;
            for (i, t) in log.t_s.iter().enumerate() {
                let b = ((t - t0) / settings.outlier_block_s).floor().max(0.0) as usize;
                if trial[i] && bad.binary_search(&b).is_ok() {
                    trial[i] = false;
                    dropped += 1;
                }
            }
            if 2 * (excluded + dropped) > pass.used + excluded {
                warnings.push(Warning::ResidualVaries {
                    standing_out: bad.len(),
                    blocks: f.blocks.len(),
                });
                break;
            }
            excluded += dropped;
            mask = trial;
            (pass, f) = fit_and_score(&mask, &mut warnings)?;
        }
        let excluded_s = excluded as f64 / log.sample_rate_hz;
        if excluded_s > 0.0 {
            warnings.push(Warning::LeftOut {
                seconds: excluded_s,
                log: log.source.display().to_string(),
                outlier_factor: settings.outlier_factor,
            });
        }
    }
    let count = f.count.max(1) as f64;
    let rms = |s: f64| (s / count).sqrt();
    let estimated = f.noise.per_component();
    let noise = estimated.unwrap_or([f64::NAN; 6]);
    // At altitude the gradient is zero and the residual comes down to the noise; a residual
    // far above it is a flight that is not at altitude (or not a flight).
    if let Some(c) = Component::ALL.into_iter().find(|c| {
        let after = rms(f.after[c.index()]);
        estimated.is_some()
            && after > MEANINGFUL_RESIDUAL_NT_M
            && after > settings.max_residual_over_noise * noise[c.index()]
    }) {
        // Most of it slow, on a log without the heads' temperatures: the fluxgates' scales and
        // offsets following their temperature through the flight look like that.
        let climbs = log.position.as_ref().is_some_and(|p| {
            let (lo, hi) = p.iter().fold((f64::MAX, f64::MIN), |(lo, hi), q| {
                (lo.min(q[2]), hi.max(q[2]))
            });
            hi - lo >= MIN_CLIMB_M
        });
        if core_c.is_none() && f.slow_share(c.index()) > 0.5 && climbs {
            let remedy = settings.temperature_remedy.unwrap_or_else(|| {
                crate::solve::temperature::unused_remedy(log, None, settings.use_temperature)
            });
            return Err(SolveError::Unsolvable(format!(
                "after the fit {} still varies by {:.2} nT/m rms in {}, {:.0} times its own sample-to-sample noise ({:.3} nT/m), and most of it slowly, over minutes: the fluxgates' scales and offsets follow their heads' temperature, which changes through a flight at altitude, and {remedy}, or check that the samples are at altitude (--min-alt-m or --flight-time)",
                c.name(),
                rms(f.after[c.index()]),
                log.source.display(),
                rms(f.after[c.index()]) / noise[c.index()].max(1e-12),
                noise[c.index()]
            )));
        }
        return Err(SolveError::Unsolvable(format!(
            "{} does not look like a high-altitude flight: after the fit {} still varies by {:.2} nT/m rms, {:.0} times its own sample-to-sample noise ({:.3} nT/m; at altitude, where the gradient is zero, the two are equal); select the samples at altitude (--min-alt-m or --flight-time), check that this is the flight log, or allow a higher derivative order",
            log.source.display(),
            c.name(),
            rms(f.after[c.index()]),
            rms(f.after[c.index()]) / noise[c.index()].max(1e-12),
            noise[c.index()]
        )));
    }
    let components = pass
        .fits
        .into_iter()
        .map(|(c, order, heldout_rms_nt_m, condition_number)| {
            let (b, a) = (rms(f.before[c.index()]), rms(f.after[c.index()]));
            ComponentFit {
                component: c,
                rms_before_nt_m: b,
                rms_after_nt_m: a,
                improvement_ratio: b / a,
                order,
                noise_nt_m: noise[c.index()],
                heldout_rms_nt_m,
                condition_number,
            }
        })
        .collect();
    let ct = CtFit {
        rms_before_nt_m: rms(f.before[6]),
        rms_after_nt_m: rms(f.after[6]),
        improvement_ratio: rms(f.before[6]) / rms(f.after[6]),
    };
    Ok(Stage1 {
        mask,
        core_c,
        coefficients: pass.coefficients,
        report: Report {
            selection,
            samples_used: pass.used,
            excluded_s: excluded as f64 / log.sample_rate_hz,
            components,
            ct,
            warnings,
        },
    })
}

/// Table I again for other coefficients of the same flight (the joint fit's, at the heads'
/// temperatures `temperatures`): the residuals before and after on the samples stage 1 used,
/// each component's order as the coefficients have it; the held-out figures stay stage 1's.
pub fn refigure(
    log: &Log,
    stage1: &Stage1,
    coefficients: &CoefficientFile,
    temperatures: Temperatures,
    settings: &Settings,
) -> Result<Report, SolveError> {
    let t0 = log.t_s.first().copied().unwrap_or(0.0);
    let f = figures(
        log,
        coefficients,
        temperatures,
        &stage1.mask,
        t0,
        settings.outlier_block_s,
    )?;
    let count = f.count.max(1) as f64;
    let rms = |s: f64| (s / count).sqrt();
    let noise = f.noise.per_component().unwrap_or([f64::NAN; 6]);
    let mut report = stage1.report.clone();
    for c in report.components.iter_mut() {
        let i = c.component.index();
        let (b, a) = (rms(f.before[i]), rms(f.after[i]));
        c.rms_before_nt_m = b;
        c.rms_after_nt_m = a;
        c.improvement_ratio = b / a;
        c.noise_nt_m = noise[i];
        c.order = coefficients.components.get(c.component).m.derivatives.len();
    }
    report.ct = CtFit {
        rms_before_nt_m: rms(f.before[6]),
        rms_after_nt_m: rms(f.after[6]),
        improvement_ratio: rms(f.before[6]) / rms(f.after[6]),
    };
    Ok(report)
}

/// One least-squares pass over the samples `mask` keeps.
#[allow(clippy::too_many_arguments)]
fn fit_pass(
    log: &Log,
    mask: &[bool],
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
    selection: &str,
    warnings: &mut Vec<Warning>,
    thermal: Option<Thermal>,
) -> Result<Pass, SolveError> {
    let sg = SavitzkyGolay::new(settings.window, settings.polyorder, log.sample_rate_hz)?;
    let sums = Sums::accumulate(
        log,
        mask,
        settings,
        &sg,
        (progress, cancel),
        selection,
        thermal,
    )?;
    sums.check_excitation(log, settings, warnings)?;
    let baselines = log.info.baselines();
    let mut entries = Vec::with_capacity(6);
    let mut fits = Vec::with_capacity(6);
    for c in Component::ALL {
        let (entry, order, heldout, cond) = sums.component(c, baselines.of(c), settings)?;
        entries.push(entry);
        fits.push((c, order, heldout, cond));
    }
    let used = sums.used;
    let coefficients = CoefficientFile {
        format: coefficients::FORMAT.to_string(),
        version: coefficients::VERSION,
        created_utc: coefficients::now_utc(),
        instrument: Instrument {
            serial: log.info.serial.clone(),
            baseline_x_m: baselines.x_m,
            baseline_z_m: baselines.z_m,
        },
        sample_rate_hz: log.sample_rate_hz,
        derivative: Derivative {
            method: coefficients::SAVITZKY_GOLAY.to_string(),
            window: settings.window,
            polyorder: settings.polyorder,
        },
        temperature: thermal.map(|t| {
            let range = log
                .temperature
                .as_ref()
                .and_then(|h| h.range_c(Some(&|i| mask[i])))
                .unwrap_or((t.reference_c, t.reference_c));
            TemperatureRange {
                reference_c: t.reference_c,
                calibrated_c: [range.0, range.1],
            }
        }),
        components: Components::from_array(entries.try_into().expect("one entry per component")),
        quality: None,
        inputs: None,
    };
    let mut coefficients = coefficients;
    coefficients.version = coefficients.version_of_content();

    Ok(Pass {
        coefficients,
        fits,
        used,
    })
}
