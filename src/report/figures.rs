//! What the report draws, from the flight, the ground rotation and the calibration: the
//! paper's Fig. 3 for six components, altitude and track with the samples used, C_T over the
//! rotation before and after stage 2, and the coverage maps. The app draws the same.

use crate::coefficients::apply::{Corrector, Temperatures};
use crate::coverage::{self, Axis, Coverage};
use crate::geometry::{self, Component};
use crate::log::Log;
use crate::series;
use crate::solve::stage1::{self, Selection};
use crate::solve::{Calibration, SolveError};

/// Points per plotted series: about two per pixel column of a figure, and the page stays a few
/// hundred kB.
pub const POINTS: usize = 1500;

/// Runs of (x, y) points between gaps, each drawn as its own line.
pub type Runs = Vec<Vec<[f64; 2]>>;

/// One quantity before and after calibration.
#[derive(Debug, Clone, Default)]
pub struct BeforeAfter {
    pub before: Runs,
    pub after: Runs,
}

/// What the report draws, computed from the logs and the calibration.
#[derive(Debug, Clone, Default)]
pub struct Figures {
    /// Per component in [`Component::ALL`] order, over the flight samples stage 1 used
    /// (s since the flight's start, nT/m): the paper's Fig. 3. After: the file's formula at the
    /// heads' cores' temperatures as the fit found them (where the logs have them), as Table
    /// I's after-residual is.
    pub fig3: Vec<BeforeAfter>,
    /// Per component, the RMS over the same samples of the file's formula at the heads' sensor
    /// readings, as the survey logger applies it (SPEC 4), nT/m: where the heads cool or warm
    /// fast the cores lag the sensors and this departs from the floor (`None` without the
    /// heads' temperatures, where the two are the same).
    pub fig3_at_sensors_rms_nt_m: Option<[f64; 6]>,
    /// The heads' sensor readings over those samples, lowest and highest, degrees C.
    pub fig3_sensors_c: Option<[f64; 2]>,
    /// (s since the flight's start, altitude m) of every sample, and of the used ones.
    pub altitude: Runs,
    pub altitude_used: Runs,
    /// (longitude, latitude) degrees of every sample, and of the used ones.
    pub track: Runs,
    pub track_used: Runs,
    /// C_T over the ground rotation (s since its start, nT/m) with the stage-1 coefficients
    /// alone (before stage 2) and with the exported ones less the offset change.
    pub ground_ct: BeforeAfter,
    /// The coverage maps of the instrument's x and z axes ([`Coverage::grid`]).
    pub coverage: [Vec<bool>; 2],
    pub coverage_fractions: [f64; 2],
    /// Whether the coverage comes from the attitude (else from the field's direction).
    pub coverage_from_attitude: bool,
}

/// Why the figures could not be drawn (neither happens after a successful solve).
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("the flight samples of the report")]
    Selection(#[source] SolveError),
    #[error("the derivative filter of the coefficients")]
    Filter(#[source] crate::coefficients::savgol::SavgolError),
}

/// `(t - t0, y)` of the samples where `y` has a value, run by run between gaps (a NaN `y` or
/// a step over 1.5 sample periods), decimated to [`POINTS`].
fn time_runs(log: &Log, t_s: &[f64], y: impl Fn(usize) -> f64) -> Runs {
    let t0 = log.t_s.first().copied().unwrap_or(0.0);
    series::over_time(t_s, t0, log.sample_rate_hz, y, POINTS)
}

/// The track of the samples `keep` keeps, run by run, thinned to about [`POINTS`] in all.
fn track_runs(position: &[[f64; 3]], keep: impl Fn(usize) -> bool) -> Runs {
    let mut runs: Vec<Vec<[f64; 2]>> = Vec::new();
    let mut open = false;
    for (i, p) in position.iter().enumerate() {
        if keep(i) && p[0].is_finite() && p[1].is_finite() {
            if !open {
                runs.push(Vec::new());
            }
            runs.last_mut().expect("pushed").push([p[1], p[0]]);
            open = true;
        } else {
            open = false;
        }
    }
    let total: usize = runs.iter().map(Vec::len).sum::<usize>().max(1);
    runs.iter()
        .map(|r| series::thin(r, (POINTS * r.len() / total).max(2)))
        .collect()
}

/// Each component's RMS, nT/m, and the heads' sensors' lowest and highest reading, degrees C
/// ([`flight_at_sensors`]).
pub type AtSensors = ([f64; 6], Option<[f64; 2]>);

/// The file's formula over the flight's samples `used` at the heads' sensor readings, as the
/// survey logger applies it (SPEC 4): each component's RMS, nT/m, and the sensors' lowest and
/// highest reading there, degrees C ([`Figures::fig3_at_sensors_rms_nt_m`]).
fn at_sensors_of(
    flight: &Log,
    after: &Corrector,
    used: &(dyn Fn(usize) -> bool + Sync),
) -> AtSensors {
    let at_sensors = after.correct(flight, Temperatures::OfLog, Some(used));
    let rms: [f64; 6] = std::array::from_fn(|k| {
        let (s, n) = at_sensors
            .g
            .iter()
            .map(|g| g[k])
            .filter(|v| v.is_finite())
            .fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
        (s / n.max(1) as f64).sqrt()
    });
    let range = flight
        .temperature
        .as_ref()
        .and_then(|t| t.range_c(Some(used)))
        .map(|(a, b)| [a, b]);
    (rms, range)
}

/// The file's formula at the heads' sensor readings ([`Figures::fig3_at_sensors_rms_nt_m`]),
/// for a calibration of `flight` with the samples `selection` picks, without the other figures
/// (`--batch` says it without a report); `None` where the logs have no head temperatures (the
/// sensors' and the cores' are then the same).
pub fn flight_at_sensors(
    flight: &Log,
    cal: &Calibration,
    selection: &Selection,
) -> Result<Option<AtSensors>, ReportError> {
    if cal.flight_core_c.is_none() {
        return Ok(None);
    }
    let mask = stage1::select(flight, selection)
        .map_err(ReportError::Selection)?
        .mask;
    let after = Corrector::new(&cal.coefficients).map_err(ReportError::Filter)?;
    Ok(Some(at_sensors_of(flight, &after, &|i| mask[i])))
}

impl Figures {
    /// The figures of a calibration of `flight` (with the samples `selection` picks) and
    /// `ground`.
    pub fn new(
        flight: &Log,
        ground: &Log,
        cal: &Calibration,
        selection: &Selection,
    ) -> Result<Figures, ReportError> {
        let mask = stage1::select(flight, selection)
            .map_err(ReportError::Selection)?
            .mask;
        let after = Corrector::new(&cal.coefficients).map_err(ReportError::Filter)?;
        // Before stage 2: the stage-1 coefficients, every scale 1.
        let mut stage1_only = cal.scale_only.clone();
        for c in Component::ALL {
            stage1_only.components.get_mut(c).scale = 1.0;
        }
        let before = Corrector::new(&stage1_only).map_err(ReportError::Filter)?;

        let used = |i: usize| mask[i];
        let (corrected, at_sensors_rms, sensors_c) = match &cal.flight_core_c {
            Some(core) => {
                let (rms, range) = at_sensors_of(flight, &after, &used);
                (
                    after.correct(flight, Temperatures::PerSample(core), Some(&used)),
                    Some(rms),
                    range,
                )
            }
            None => (
                after.correct(flight, Temperatures::OfLog, Some(&used)),
                None,
                None,
            ),
        };
        let baselines = flight.info.baselines();
        let raw: Vec<[f64; 6]> = corrected
            .index
            .iter()
            .map(|&i| geometry::raw_components(&flight.b_nt[i], &baselines))
            .collect();
        let fig3 = Component::ALL
            .iter()
            .map(|c| BeforeAfter {
                before: time_runs(flight, &corrected.t_s, |i| raw[i][c.index()]),
                after: time_runs(flight, &corrected.t_s, |i| corrected.g[i][c.index()]),
            })
            .collect();
        let (altitude, altitude_used, track, track_used) = match &flight.position {
            Some(p) => (
                time_runs(flight, &flight.t_s, |i| p[i][2]),
                time_runs(flight, &flight.t_s, |i| {
                    if mask[i] { p[i][2] } else { f64::NAN }
                }),
                track_runs(p, |_| true),
                track_runs(p, |i| mask[i]),
            ),
            None => Default::default(),
        };

        // After: as stage 2 judged it, with the offset change since the flight (fitted on the
        // ground, not exported) taken out.
        let ct_of = |corrector: &Corrector, offset: &[f64; 6]| {
            let c = corrector.correct(ground, Temperatures::OfLog, None);
            time_runs(ground, &c.t_s, |i| {
                geometry::ct(&std::array::from_fn(|k| c.g[i][k] - offset[k]))
            })
        };
        let offset_change: [f64; 6] =
            std::array::from_fn(|k| cal.quality.offset_change.get(k).map_or(0.0, |o| o.nt_m));
        let mut cov = Coverage::new();
        for (i, b) in ground.b_nt.iter().enumerate() {
            if b.iter().flatten().all(|v| v.is_finite()) {
                let attitude = ground.attitude_deg.as_ref().and_then(|a| a[i]);
                cov.add(attitude, b, None);
            }
        }
        let grid = |axis| cov.grid(axis, coverage::MAP_ROWS, coverage::MAP_COLS);
        Ok(Figures {
            fig3,
            fig3_at_sensors_rms_nt_m: at_sensors_rms,
            fig3_sensors_c: sensors_c,
            altitude,
            altitude_used,
            track,
            track_used,
            ground_ct: BeforeAfter {
                before: ct_of(&before, &[0.0; 6]),
                after: ct_of(&after, &offset_change),
            },
            coverage: Axis::BOTH.map(grid),
            coverage_fractions: cov.fractions(),
            coverage_from_attitude: cov.from_attitude(),
        })
    }
}
