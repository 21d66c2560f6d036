//! One calibration from both logs (docs/METHOD.md, "Temperature, and the directions the flight
//! never saw"). Stage 1 fits each component's static and derivative coefficients on the flight
//! alone, at the flight's temperature and only along the field directions the flight excites.
//! Here the same coefficients are fitted on the flight and the ground rotation together: on the
//! ground the true gradient is the site's, one tensor of the level frame (a nuisance, degree 2
//! in the attitude, five numbers per baseline), the static leakage is degree 1 and the ground's
//! own offset change degree 0, so the ground fixes the leakage in every direction; and with
//! the heads' temperatures each fluxgate's scales and offsets get a term per degree of its own
//! head (SPEC.md section 4, version 2), from the difference between the logs' temperatures and
//! from the temperature changing within each, drawn towards zero by the datasheet's ranges
//! where the data do not determine them (two heads that move together: only their difference
//! shows).
//!
//! - `rows.rs`: the samples used and their sums;
//! - `model.rs`: one baseline's parameters, the normal equations with the priors.
//!
//! The derivative order of each component is chosen on both logs' held-out residual (the
//! flight cannot see an order-1 fit's trade of a barely excited direction against the offset;
//! the ground can); each log's rows are weighted by their own residual (the operator's hands
//! make the ground's larger, and correlated); the uncertainties are the time-block sandwich.
//! A static row that the flight and the ground disagree on beyond their uncertainties is an
//! instrument that changed between them: the calibration is refused, saying so.

pub mod measured;
mod model;
mod rows;
mod terms;

use nalgebra::{DMatrix, DVector, Matrix3, Rotation3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::coefficients::savgol::SavitzkyGolay;
use crate::coefficients::{self, CoefficientFile, ComponentCoefficients, Row, TemperatureRange};
use crate::geometry::{self, Baseline, Component};
use crate::log::Log;
use crate::progress::{Cancel, Progress};
use crate::solve::error::SolveError;
use crate::solve::stage1;
use crate::solve::statistics::{covariance_of_scores, sd, weighed_against_priors};
use crate::solve::temperature::Sensors;
use crate::solve::warning::Warning;
use model::{Model, Normal, Prior, Quadratic};
use rows::{Filled, Grams, Layout, LogRows, Pair, Scores, StartGrams, Which};
pub use terms::HeadTerms;

/// Settings of the joint fit.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// Prior sd of each axis's scale temperature coefficient, per degree (datasheets: 5-20
    /// ppm).
    pub scale_per_c_sd: f64,
    /// Prior sd of each axis's offset temperature coefficient, nT per degree (datasheets:
    /// 0.05-0.2).
    pub offset_nt_per_c_sd: f64,
    /// Each head's terms as measured elsewhere ([`measured`], each head once): the priors in
    /// place of the two above, and the terms always fitted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured_heads: Option<Vec<measured::MeasuredHead>>,
    /// How long the heads' cores lag their sensors, s; `None`: chosen from the data.
    pub core_lag_s: Option<f64>,
    /// How well a lag chosen from the data is known, s (sd): the logs determine it weakly (a
    /// lagged exponential course is an exponential one with a larger swing, so the lag trades
    /// with the temperature terms), and its uncertainty goes into every sigma of the fit.
    pub core_lag_sd_s: f64,
    /// Whether the ground rotation's rows take part (they need its attitude).
    pub use_ground: bool,
    /// Whether the heads' temperatures are used when both logs have them.
    pub use_temperature: bool,
    /// The heads' temperatures the survey expects, degrees C (lowest, highest): what the
    /// calibrated range is judged against.
    pub survey_c: Option<[f64; 2]>,
    /// How far two heads' temperatures may stand to each other otherwise in the survey than
    /// in the calibration, degrees (sd): the logs see how a pair's terms split between its
    /// heads only through their difference, so the survey's error from the terms is judged
    /// with it ([`ComponentReport::survey_sigma_nt_m`]).
    pub head_difference_sd_c: f64,
    /// How far each axis's reading may curve with its head's temperature beyond the linear
    /// terms, nT per degree squared (sd; the scale's and the offset's together): SPEC 4's terms
    /// are linear, and between a cold flight and a warm ground they are about the secant of
    /// the curve, which the survey between them pays for ([`ComponentReport::survey_sigma_nt_m`]),
    /// and so do the static rows at the reference temperature and the ground's offset change
    /// ([`ComponentReport::m_static_sigma`], [`ComponentReport::ground_offset_sigma_nt_m`]):
    /// each of those takes the whole of it, the scale's part for the one and the offset's for
    /// the other unknown (a bound).
    pub curvature_nt_per_c2_sd: f64,
    /// A static row the flight and the ground disagree on by more than this many sigma ...
    pub max_change_sigma: f64,
    /// ... and by more than this many times the component's noise (at the flight's field) is
    /// an instrument that changed between them.
    pub max_change_noise: f64,
}

impl Settings {
    /// The head-terms file's `(mean, sigma)` of head `h`'s term on axis `a` (its offset term
    /// when `offset`), where a file was given.
    fn measured_term(&self, h: usize, a: usize, offset: bool) -> Option<(f64, f64)> {
        let m = &measured::head(self.measured_heads.as_deref()?, h).terms;
        Some(if offset {
            (m.offset_nt_per_c[a], m.offset_nt_per_c_sigma[a])
        } else {
            (m.scale_per_c[a], m.scale_per_c_sigma[a])
        })
    }

    /// The datasheet's sd of a term (an offset term's when `offset`).
    fn datasheet_sd(&self, offset: bool) -> f64 {
        if offset {
            self.offset_nt_per_c_sd
        } else {
            self.scale_per_c_sd
        }
    }
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            scale_per_c_sd: 15e-6,
            offset_nt_per_c_sd: 0.15,
            measured_heads: None,
            core_lag_s: None,
            core_lag_sd_s: 30.0,
            use_ground: true,
            use_temperature: true,
            survey_c: None,
            head_difference_sd_c: 0.2,
            curvature_nt_per_c2_sd: 0.0007,
            max_change_sigma: 8.0,
            max_change_noise: 10.0,
        }
    }
}

/// What the heads' cores are estimated with: each head's lag and where each log's cores start.
#[derive(Debug, Clone)]
struct Cores {
    lags: [f64; 4],
    flight_start: f64,
    ground_start: f64,
}

impl Cores {
    fn start_mut(&mut self, ground: bool) -> &mut f64 {
        if ground {
            &mut self.ground_start
        } else {
            &mut self.flight_start
        }
    }
}

/// A change of a static row between the logs is only an instrument that changed when fitting
/// that row on one log alone removes at least this share of the log's residual.
const MIN_EXPLAINED_BY_CHANGE: f64 = 0.5;

/// The core lags tried, s, before a parabola through the best three refines the choice.
/// (The first is none: [`lag_of`].)
const LAG_CANDIDATES_S: [f64; 9] = [0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0, 240.0, 300.0];
/// Where a log's cores start (`f` of [`crate::solve::temperature`]), tried before a parabola
/// refines the choice: from a change that only began to one going on for long. A flight's
/// climb leaves the lag some minutes to settle before the samples at altitude, not always
/// enough; a ground rotation starts as the heads begin to warm.
const START_CANDIDATES: [f64; 5] = [0.0, 0.25, 0.5, 0.75, 1.0];
/// Every this many samples take part in the search for the lag.
const SEARCH_STRIDE: usize = 8;
/// The residuals' correlation is measured over blocks of this many seconds.
const CORRELATION_BLOCKS: usize = 60;
/// ... and the time-block covariance sums the scores over this many seconds: the residuals of
/// the temperature model (a core's lag, a head's own drift) are slow, and a covariance of
/// one-second blocks would take them for information.
const COVARIANCE_BLOCKS: usize = 30;

/// The ground's frame, from the reference fluxgates fitted against the AHRS.
#[derive(Debug, Clone, Copy)]
pub struct GroundFrame {
    /// Per baseline, the map of the true tensor's column into stage 1's components (`A_n`).
    pub maps: [Matrix3<f64>; 2],
    /// How much later the AHRS's attitude is than the fluxgates, s.
    pub ahrs_lag_s: f64,
}

/// What the joint fit takes.
pub struct Inputs<'a> {
    pub flight: &'a Log,
    pub ground: &'a Log,
    /// The ground's frame; `None` without a usable attitude (the flight alone then).
    pub frame: Option<GroundFrame>,
    /// Stage 1 on the flight: its selection, its orders and residuals.
    pub stage1: &'a stage1::Stage1,
    pub stage1_settings: &'a stage1::Settings,
}

/// Where the static coefficients come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Source {
    /// The flight and the ground rotation.
    FlightAndGround,
    /// The flight alone (the ground log has no usable attitude).
    Flight,
}

/// The largest change of a component's static coefficients between the logs that is refused.
#[derive(Clone, Copy)]
struct Change {
    component: Component,
    /// How far the ground alone puts the row from the flight's, nT/m at the flight's field,
    /// its rms over the flight's field variation, nT/m, and in sigmas.
    moved: f64,
    seen: f64,
    chi: f64,
    /// Where the joint fit leaves a log far above the component's noise: which log, that
    /// residual, the log's with its own (the flight's: stage 1's, on the flight alone; the
    /// ground's: its own static row), and the noise, nT/m.
    misfit: Option<(Which, f64, f64, f64)>,
}

/// One component's fit.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ComponentReport {
    pub component: Component,
    /// The derivative order chosen (on both logs' held-out residual).
    pub order: usize,
    /// Held-out RMS per order tried, nT/m: the flight's and the ground's.
    pub heldout_flight_nt_m: Vec<f64>,
    pub heldout_ground_nt_m: Vec<f64>,
    /// RMS of the fit's residual, nT/m, over each log's rows.
    pub flight_rms_nt_m: f64,
    pub ground_rms_nt_m: Option<f64>,
    /// Fluxgate m's static row in fluxgate n's axes at the reference temperature (stage 1's
    /// static coefficients), and its one-sigma. With temperature terms the diagonal entry's
    /// sigma also holds what linear terms miss at the reference temperature of heads whose
    /// scales curve by `curvature_sd_nT_per_C2` over the flight's field.
    pub m_static: [f64; 3],
    pub m_static_sigma: [f64; 3],
    /// How far the static row the ground alone gives is from the flight's, nT/m at the
    /// flight's field, and in sigma.
    pub change_nt_m: Option<f64>,
    pub change_sigma: Option<f64>,
    /// The one-sigma of the ground's own offset change (the nuisance beside the temperature
    /// terms), nT/m: how well the flight's offsets and the temperature terms (the core lag's
    /// uncertainty included) predict the ground's, and what the offsets curving by
    /// `curvature_sd_nT_per_C2` leave between the logs; the ground stage's offset change
    /// carries it too.
    pub ground_offset_sigma_nt_m: Option<f64>,
    /// The one-sigma of the survey's gradient from the fit's uncertainty, nT/m, at the
    /// temperature's `survey_at_C` over the flight's field directions: the component's offset
    /// and static row with the temperature terms that carry them from the flight's temperature
    /// to the survey's (the ground's own offset change being a nuisance, the offset at the
    /// survey is the flight's moved by the terms), with both heads there, and with each head `head_difference_sd_C` off where the calibration's heads stood
    /// to each other (how the pair's terms split between its heads, which the logs see only
    /// through the heads' difference; an assumed change), and with each axis curving by
    /// `curvature_sd_nT_per_C2` between the logs' temperatures (which linear terms cannot
    /// follow) ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub survey_sigma_nt_m: Option<f64>,
    /// ... the split's part of it ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub survey_split_sigma_nt_m: Option<f64>,
    /// ... and the curvature's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub survey_curvature_sigma_nt_m: Option<f64>,
    /// What a survey whose heads warm or cool alike at one degree an hour gets wrong, nT/m
    /// (rms over the flight's field directions), with no uncertainty in it: each head's core
    /// lags its sensor by `core_lag_s`, and SPEC 4's formula takes the sensor's temperature, so
    /// the terms are applied `lag / 3600` degrees ahead of the cores (a steady ramp's; in an
    /// exponential approach of time constant `tau` the cores are `tau / (tau - lag)` of it
    /// behind). It grows with the rate (two degrees an hour, twice this) and vanishes where
    /// the heads are steady.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub survey_warming_nt_m_per_c_per_h: Option<f64>,
}

/// What the temperature part found.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct TemperatureReport {
    #[serde(rename = "reference_C")]
    pub reference_c: f64,
    /// The lowest and highest head temperature the fit's samples saw, degrees C.
    #[serde(rename = "calibrated_C")]
    pub calibrated_c: [f64; 2],
    #[serde(rename = "flight_C")]
    pub flight_c: [f64; 2],
    #[serde(rename = "ground_C")]
    pub ground_c: Option<[f64; 2]>,
    /// How long each head's core lags its sensor, s, and whether the data chose them.
    pub core_lag_s: [f64; 4],
    pub core_lag_from_data: bool,
    /// Whether the x and the z baseline's heads got temperature terms: not where both logs'
    /// held-out residual did not improve with them (their terms are then zero, with their
    /// priors as sigmas).
    pub terms_fitted: [bool; 2],
    /// Where the flight's and the ground rotation's cores started: the fraction of a steady
    /// ramp's lag behind their sensors.
    pub flight_core_start: f64,
    pub ground_core_start: f64,
    pub heads: Vec<HeadTerms>,
    /// Whether the heads' terms had measured priors (`--head-terms`) in place of the
    /// datasheet's range.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub measured_priors: bool,
    /// The heads' temperature the components' survey sigmas are given at (the middle of the
    /// survey's expected range, else of the calibrated range), degrees C.
    #[serde(
        default,
        rename = "survey_at_C",
        skip_serializing_if = "Option::is_none"
    )]
    pub survey_at_c: Option<f64>,
    /// How far each head is taken to stand otherwise to the others in the survey than in the
    /// calibration for those sigmas, degrees (sd; an assumption, not measured).
    #[serde(
        default,
        rename = "head_difference_sd_C",
        skip_serializing_if = "Option::is_none"
    )]
    pub head_difference_sd_c: Option<f64>,
    /// How far each axis is taken to curve beyond the linear terms for those sigmas and for
    /// the static rows' and the ground offset's, nT per degree squared (sd; an assumption,
    /// not measured) ...
    #[serde(
        default,
        rename = "curvature_sd_nT_per_C2",
        skip_serializing_if = "Option::is_none"
    )]
    pub curvature_nt_per_c2_sd: Option<f64>,
    /// ... between the flight's and the ground's mean core temperature, degrees C (over the
    /// fit's rows) ...
    #[serde(
        default,
        rename = "logs_mean_core_C",
        skip_serializing_if = "Option::is_none"
    )]
    pub logs_mean_core_c: Option<[f64; 2]>,
    /// ... and mean sensor temperature (over the samples the reference temperature is the
    /// mean of), degrees C: the static rows and the ground's offset change take the wider.
    #[serde(
        default,
        rename = "logs_mean_sensor_C",
        skip_serializing_if = "Option::is_none"
    )]
    pub logs_mean_sensor_c: Option<[f64; 2]>,
}

/// What the joint fit did.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(rename = "JointReport")]
pub struct Report {
    pub source: Source,
    pub flight_rows: usize,
    pub ground_rows: usize,
    pub components: Vec<ComponentReport>,
    pub temperature: Option<TemperatureReport>,
    pub warnings: Vec<Warning>,
}

/// The joint fit's result.
#[derive(Debug, Clone)]
pub struct Joint {
    /// Stage-1 form (n fixed to `e_u`, every scale 1), version 2 with temperature terms.
    pub coefficients: CoefficientFile,
    pub report: Report,
    /// The cores' temperatures per sample of the flight and the ground (the lag chosen), for
    /// the ground stage and the figures.
    pub core_flight: Option<Vec<[f64; 4]>>,
    pub core_ground: Option<Vec<[f64; 4]>>,
}

/// The two baselines.
const BASELINES: [Baseline; 2] = [Baseline::X, Baseline::Z];

fn components_of(b: Baseline) -> [Component; 3] {
    match b {
        Baseline::X => [Component::Gxx, Component::Gyx, Component::Gzx],
        Baseline::Z => [Component::Gxz, Component::Gyz, Component::Gzz],
    }
}

/// The ground's attitude at sample `i`, moved on by the AHRS's lag (slerp between samples).
fn attitude_at(log: &Log, i: usize, lag_s: f64) -> Option<Matrix3<f64>> {
    let att = log.attitude_deg.as_ref()?;
    let rot = |a: &[f64; 3]| {
        let [r, p, y] = a.map(f64::to_radians);
        geometry::nav_from_body(r, p, y)
    };
    let here = rot(att[i].as_ref()?);
    let at = i as f64 + lag_s * log.sample_rate_hz;
    let j = at.floor();
    if j < 0.0 || j as usize + 1 >= att.len() {
        return Some(*here.matrix());
    }
    let j = j as usize;
    let period = 1.0 / log.sample_rate_hz;
    let continuous = (log.t_s[j + 1] - log.t_s[j] - period).abs() < 0.5 * period;
    match (att[j].as_ref(), att[j + 1].as_ref()) {
        (Some(a), Some(b)) if continuous => {
            let (ra, rb): (Rotation3<f64>, Rotation3<f64>) = (rot(a), rot(b));
            Some(*ra.slerp(&rb, at - j as f64).matrix())
        }
        _ => Some(*here.matrix()),
    }
}

/// What both logs' rows are made from.
struct RowSource<'a> {
    flight: &'a Log,
    ground: &'a Log,
    mask: &'a [bool],
    half: usize,
    block_s: f64,
    frame: Option<GroundFrame>,
}

impl RowSource<'_> {
    /// The rows of both logs with these core temperatures (the ground's only with a frame).
    fn build<'b>(
        &'b self,
        core_flight: Option<&'b [[f64; 4]]>,
        core_ground: Option<&'b [[f64; 4]]>,
    ) -> (LogRows<'b>, Option<LogRows<'b>>) {
        let mask = self.mask;
        let flight = LogRows::new(
            Which::Flight,
            self.flight,
            self.half,
            &|i| mask[i],
            core_flight,
            self.block_s,
            &|_| None,
        );
        // A ground log far longer than a rotation is thinned evenly, as the ground stage's
        // fits take it (which says so in a warning).
        let stride = crate::solve::ground::samples::stride(self.ground);
        let ground = self.frame.map(|f| {
            LogRows::new(
                Which::Ground,
                self.ground,
                self.half,
                &|i| i.is_multiple_of(stride),
                core_ground,
                self.block_s,
                &|i| attitude_at(self.ground, i, f.ahrs_lag_s),
            )
        });
        (flight, ground)
    }
}

/// Both logs' rows, and what is shared by them, for one core lag.
struct Setup<'a> {
    layout: Layout,
    pairs: [Pair; 2],
    flight: LogRows<'a>,
    ground: Option<LogRows<'a>>,
}

impl Setup<'_> {
    fn logs(&self) -> Vec<&LogRows<'_>> {
        std::iter::once(&self.flight)
            .chain(self.ground.as_ref())
            .collect()
    }
}

/// The weights of the rows: per log and component (index in [`Component::ALL`]), one over
/// the residual's variance and its correlation.
type Weights = [[f64; 6]; 2];

/// One baseline's fit.
#[derive(Debug, Clone)]
struct Fitted {
    model: Model,
    x: DVector<f64>,
    normal: Normal,
    priors: Normal,
}

/// What one pass of the joint fit gives for one baseline.
struct Pass {
    /// The orders the pass chose (its components', in the baseline's order).
    orders: [usize; 3],
    fit: Fitted,
    scores: Scores,
    /// Per component: the held-out residual at each order, flight and ground.
    heldout: [(Vec<f64>, Vec<f64>); 3],
    terms_fitted: bool,
}

/// How far one head may stand otherwise to the other three in one log than in the other,
/// degrees (the median over each log's samples of its temperature less the others' mean),
/// before it is a word: heads mounted together seldom move so far apart, and a sensor that
/// reads wrong in one log does this (over 30 of the simulator's instruments, each head at its
/// own rate in the sun, 0.25-1.5 degrees and once 2.5). A warning, not a refusal: a head near
/// warm electronics in still air on the ground, cooled by the airflow in flight, may do it
/// for real, and its own terms then follow it.
pub const HEAD_APART_C: f64 = 5.0;

/// Each head's median departure from the other three's mean over `log`'s samples (every
/// 40th, where all four have a temperature).
fn head_departures(log: &Log) -> Option<[f64; 4]> {
    let t = log.temperature.as_ref()?;
    let all: Vec<&[f64; 4]> = t
        .at_sample
        .iter()
        .step_by(40)
        .filter(|r| r.iter().all(|v| v.is_finite()))
        .collect();
    if all.is_empty() {
        return None;
    }
    Some(std::array::from_fn(|h| {
        let mut d: Vec<f64> = all
            .iter()
            .map(|r| r[h] - (r.iter().sum::<f64>() - r[h]) / 3.0)
            .collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    }))
}

/// The head that stood otherwise to the other three in the flight than on the ground by more
/// than [`HEAD_APART_C`] (the farthest), as a warning.
fn heads_moved_apart(flight: &Log, ground: &Log) -> Option<Warning> {
    let (f, g) = (head_departures(flight)?, head_departures(ground)?);
    let (head, moved) = (0..4)
        .map(|h| (h, f[h] - g[h]))
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    (moved.abs() > HEAD_APART_C).then(|| Warning::HeadApart {
        head,
        flight: (flight.source.display().to_string(), f[head]),
        ground: (ground.source.display().to_string(), g[head]),
    })
}

/// A head's sensor that reads one value to the last digit for this long, s, while another
/// head's moves by more than [`FROZEN_OTHERS_MOVE_C`] (or all four read that one value), has
/// stopped, or its housekeeping repeats an old reading. (A steady instrument's sensors at a
/// tenth of a degree may hold one value for minutes: alone, that is no sign.)
pub const FROZEN_S: f64 = 120.0;
/// How far another head must move meanwhile, degrees ([`FROZEN_S`]).
pub const FROZEN_OTHERS_MOVE_C: f64 = 0.5;
/// Or: in the [`FROZEN_S`] before it held, the head's own reading changed from one record to
/// the next in at least this share of at least [`FROZEN_LIVELY_READINGS`] records (the
/// simulator's 0.01-degree sensors with 0.02 degrees of noise change in nine of ten; a
/// tenth-of-a-degree sensor warming half a degree a minute in one of twelve).
pub const FROZEN_LIVELY_SHARE: f64 = 0.5;
/// The fewest records before the held value that [`FROZEN_LIVELY_SHARE`] is judged on.
pub const FROZEN_LIVELY_READINGS: usize = 30;

/// Each head of `log` whose readings stood at one value for [`FROZEN_S`] or more (its longest
/// such run) where the others' did not, as a warning.
fn frozen_heads(log: &Log) -> Vec<Warning> {
    let Some(t) = &log.temperature else {
        return Vec::new();
    };
    let records = &t.records;
    (0..4)
        .filter_map(|head| {
            let readings = crate::log::temperature::head_series(records, head);
            let ((from_s, value_c), seconds) = readings
                .chunk_by(|a, b| a.1 == b.1)
                .filter(|run| run.len() > 2)
                .map(|run| (run[0], run[run.len() - 1].0 - run[0].0))
                .max_by(|a, b| a.1.total_cmp(&b.1))?;
            if seconds < FROZEN_S {
                return None;
            }
            let (mut lo, mut hi) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
            for (_, r) in records
                .iter()
                .filter(|(time, _)| (from_s..=from_s + seconds).contains(time))
            {
                for h in 0..4 {
                    if r[h].is_finite() {
                        (lo[h], hi[h]) = (lo[h].min(r[h]), hi[h].max(r[h]));
                    }
                }
            }
            let mut others = (0..4).filter(|&h| h != head);
            let moved = others.clone().any(|h| hi[h] - lo[h] > FROZEN_OTHERS_MOVE_C);
            let all_one = others.all(|h| lo[h] == value_c && hi[h] == value_c);
            // A sensor whose last digit changed with most of its readings before (its noise,
            // or a warming) does not hold one for minutes: it stopped, whatever the others
            // did (all four stopped at once, each at its own value, is said this way).
            let before: Vec<f64> = readings
                .iter()
                .filter(|(time, _)| (from_s - FROZEN_S..from_s).contains(time))
                .map(|r| r.1)
                .collect();
            let changes = before.windows(2).filter(|w| w[0] != w[1]).count();
            let went_quiet = before.len() >= FROZEN_LIVELY_READINGS
                && changes as f64 >= FROZEN_LIVELY_SHARE * (before.len() - 1) as f64;
            (moved || all_one || went_quiet).then(|| Warning::FrozenHead {
                log: log.source.display().to_string(),
                head,
                value_c,
                from_s,
                seconds,
            })
        })
        .collect()
}

/// A temperature term this many of its datasheet prior's sigmas from zero is no fluxgate's:
/// the heads' temperatures as logged do not describe the instrument (a sensor that spikes,
/// sticks or reads degrees off, readings at the wrong time). Over the simulator's instruments
/// with every effect the terms stay within about 3.
pub const BEYOND_PRIOR_SIGMAS: f64 = 8.0;

/// The term of `heads` farthest from `(mean, sd) = from(head, axis, offset)` in those sds,
/// when it is beyond `limit` of them: how far, the head, the axis and whether the offset's.
fn farthest_term(
    heads: &[HeadTerms],
    limit: f64,
    from: impl Fn(usize, usize, bool) -> (f64, f64),
) -> Option<(f64, &HeadTerms, usize, bool)> {
    let from = &from;
    heads
        .iter()
        .flat_map(|h| {
            (0..3).flat_map(move |a| {
                [false, true].map(|offset| {
                    let value = if offset {
                        h.offset_nt_per_c[a]
                    } else {
                        h.scale_per_c[a]
                    };
                    let (mean, sd) = from(h.head, a, offset);
                    (((value - mean) / sd).abs(), h, a, offset)
                })
            })
        })
        .filter(|(z, ..)| z.is_finite() && *z > limit)
        .max_by(|a, b| a.0.total_cmp(&b.0))
}

/// Why the heads' terms cannot be a fluxgate's (the term farthest beyond its prior, when one
/// is beyond [`BEYOND_PRIOR_SIGMAS`]), in words; `None` when none is.
fn beyond_any_fluxgate(heads: &[HeadTerms], settings: &Settings) -> Option<String> {
    let axes = ["x", "y", "z"];
    let (scale_sd, offset_sd) = (settings.scale_per_c_sd, settings.offset_nt_per_c_sd);
    // Where the heads were measured, how far the terms came out from the measurement (a head
    // measured beyond the datasheet is no sign of a wrong reading).
    let (z, h, a, offset) = farthest_term(heads, BEYOND_PRIOR_SIGMAS, |h, a, offset| {
        let mean = settings.measured_term(h, a, offset).map_or(0.0, |m| m.0);
        (mean, settings.datasheet_sd(offset))
    })?;
    let from = match settings.measured_term(h.head, a, offset) {
        Some((mean, _)) if offset => format!(" from the head-terms file's {mean:+.2}"),
        Some((mean, _)) => format!(" from the head-terms file's {:+.0}", mean * 1e6),
        None => String::new(),
    };
    let term = if offset {
        format!(
            "offset term on {} came out {:+.2} nT per degree, {z:.0} times the datasheet's sigma ({offset_sd:.2} nT, --temp-offset-sd-nt){from}",
            axes[a], h.offset_nt_per_c[a]
        )
    } else {
        format!(
            "scale term on {} came out {:+.0} ppm per degree, {z:.0} times the datasheet's sigma ({:.0} ppm, --temp-scale-sd-ppm){from}",
            axes[a],
            h.scale_per_c[a] * 1e6,
            scale_sd * 1e6
        )
    };
    Some(format!(
        "head {}'s {term}: beyond any fluxgate of that datasheet, so the heads' temperatures as logged do not describe the instrument (a sensor that spikes, sticks or reads degrees off, or readings stamped at the wrong time), or the datasheet is another's (give its figure); look at each head's temperature in both logs, or fit without them (--no-temperature) at the survey's temperature",
        h.head
    ))
}

/// How far a head's term may come out from a head-terms file's, in the file's own sigmas,
/// before the file is taken for another instrument's or other heads': on 12 simulated
/// instruments with right sheets (2 and 5 ppm, 0.02 and 0.05 nT; tools/accuracy.py's
/// `chamber_sheet`) the farthest of each instrument's 24 terms came out 1.2-3.4 of them away,
/// and a review's sheets of another head numbering or reversed signs 11-15.
pub const BEYOND_SHEET_SIGMAS: f64 = 6.0;

/// Why the heads' terms say the head-terms file is not this instrument's (the term farthest
/// from the file's, when one is beyond [`BEYOND_SHEET_SIGMAS`] of its sigmas), in words.
fn far_from_the_sheet(heads: &[HeadTerms], settings: &Settings) -> Option<String> {
    let sheet = settings.measured_heads.as_deref()?;
    let axes = ["x", "y", "z"];
    let (z, h, a, offset) = farthest_term(heads, BEYOND_SHEET_SIGMAS, |h, a, offset| {
        settings
            .measured_term(h, a, offset)
            .expect("a sheet of every head")
    })?;
    let m = &measured::head(sheet, h.head).terms;
    let term = if offset {
        format!(
            "offset term on {} came out {:+.3} nT per degree where the head-terms file gives {:+.3} +- {:.3}",
            axes[a], h.offset_nt_per_c[a], m.offset_nt_per_c[a], m.offset_nt_per_c_sigma[a]
        )
    } else {
        format!(
            "scale term on {} came out {:+.1} ppm per degree where the head-terms file gives {:+.1} +- {:.1}",
            axes[a],
            h.scale_per_c[a] * 1e6,
            m.scale_per_c[a] * 1e6,
            m.scale_per_c_sigma[a] * 1e6
        )
    };
    Some(format!(
        "head {}'s {term}, {z:.0} of its sigmas away: the logs say the file is not of these heads (another instrument's, its heads numbered otherwise, or its signs reversed), or the heads' temperatures as logged do not describe them; look at the file against the instrument (SPEC.md section 1 numbers the heads), or calibrate without --head-terms",
        h.head
    ))
}

/// The priors of a baseline's temperature terms (on the unshifted terms: an offset term in
/// shifted readings is `k_o + k s`): each head's measured terms where they are given, else
/// the datasheet's range about zero.
fn priors(model: &Model, pair: &Pair, settings: &Settings) -> Vec<Prior> {
    let Some(t) = model.thermal() else {
        return Vec::new();
    };
    // (mean, sigma) of head `h`'s scale term and offset term on axis `a`.
    let of = |h: usize, a: usize| {
        [false, true].map(|offset| {
            settings
                .measured_term(h, a, offset)
                .unwrap_or((0.0, settings.datasheet_sd(offset)))
        })
    };
    let (n, m) = pair.pair;
    let mut out = Vec::new();
    for a in 0..3 {
        let ([scale_n, offset_n], [scale_m, offset_m]) = (of(n, a), of(m, a));
        for (k, (mean, sigma)) in [(t.k_n + a, scale_n), (t.k_m + a, scale_m)] {
            out.push(Prior {
                g: vec![(k, 1.0)],
                mean,
                sigma,
            });
        }
        out.push(Prior {
            g: vec![(t.k_on + a, 1.0), (t.k_n + a, -pair.shift_n[a])],
            mean: offset_n.0,
            sigma: offset_n.1,
        });
        out.push(Prior {
            g: om_unshift(model, pair, a),
            mean: offset_m.0,
            sigma: offset_m.1,
        });
    }
    out
}

/// Head m's offset term of axis `a` unshifted, as a combination of the parameters: the shifted
/// one less what the scale terms of component `a` took from the shift,
/// `k_om[a] = k~_om[a] - sum_b row_a[b] k_m[b] s_m[b]`.
fn om_unshift(model: &Model, pair: &Pair, a: usize) -> Vec<(usize, f64)> {
    let t = model.thermal().expect("temperature terms");
    let mut g = vec![(t.k_om + a, 1.0)];
    for b in 0..3 {
        g.push((t.k_m + b, -model.rows[a][b] * pair.shift_m[b]));
    }
    g
}

/// The normal equations of `model` on the folds `folds` of both logs.
fn normal(
    grams: &Grams,
    layout: &Layout,
    model: &Model,
    comps: &[Component; 3],
    weights: &Weights,
    folds: &[usize],
) -> Normal {
    let mut n = Normal::new(model.len());
    for (log, w) in weights.iter().enumerate() {
        for &f in folds {
            if grams.counts[log][f] == 0 {
                continue;
            }
            for (u, c) in comps.iter().enumerate() {
                let q = Quadratic::of(&grams.s[log][f], layout, model, u);
                n.add(&q, w[c.index()]);
            }
        }
    }
    n
}

/// Fits `model` to the folds `folds` of one baseline's sums.
fn fit_baseline(
    grams: &Grams,
    layout: &Layout,
    pair: &Pair,
    model: &Model,
    weights: &Weights,
    folds: &[usize],
    settings: &Settings,
) -> Option<Fitted> {
    let comps = components_of(pair.baseline);
    let mut n = normal(grams, layout, model, &comps, weights, folds);
    let mut p = Normal::new(model.len());
    for prior in priors(model, pair, settings) {
        n.add_prior(&prior);
        p.add_prior(&prior);
    }
    let x = n.solve()?;
    Some(Fitted {
        model: model.clone(),
        x,
        normal: n,
        priors: p,
    })
}

/// Component `u`'s held-out sums of squares (unweighted), per log, of the model fitted on
/// each fold and scored on the other; `None` where a fold is empty or a fit singular.
fn heldout(
    grams: &Grams,
    layout: &Layout,
    pair: &Pair,
    model: &Model,
    weights: &Weights,
    u: usize,
    settings: &Settings,
) -> Option<[f64; 2]> {
    let mut out = [0.0; 2];
    for (train, test) in [(0, 1), (1, 0)] {
        if grams.counts[0][train] == 0 || grams.counts[0][test] == 0 {
            return None;
        }
        let f = fit_baseline(grams, layout, pair, model, weights, &[train], settings)?;
        for (log, o) in out.iter_mut().enumerate() {
            if grams.counts[log][test] > 0 {
                *o += Quadratic::of(&grams.s[log][test], layout, model, u).at(&f.x);
            }
        }
    }
    Some(out)
}

/// Component `u`'s terms from a fit, unshifted: its row, derivative rows and offset.
struct Terms {
    row: [f64; 3],
    derivs: Vec<[f64; 3]>,
    c0: f64,
}

fn terms(f: &Fitted, pair: &Pair, u: usize) -> Terms {
    let p = f.model.named(u);
    let x = &f.x;
    let row = [x[p.row], x[p.row + 1], x[p.row + 2]];
    let derivs = (0..f.model.orders[u])
        .map(|j| [0, 1, 2].map(|a| x[p.derivs + 3 * j + a]))
        .collect();
    let c0 = x[p.c0] + pair.shift_n[u] - (0..3).map(|a| row[a] * pair.shift_m[a]).sum::<f64>();
    Terms { row, derivs, c0 }
}

/// A baseline's temperature terms from a fit, unshifted, per axis: `(k_n, k_on, k_m, k_om)`.
fn thermal_terms(f: &Fitted, pair: &Pair) -> Option<[[f64; 3]; 4]> {
    let t = f.model.thermal()?;
    let x = &f.x;
    Some([
        [0, 1, 2].map(|a| x[t.k_n + a]),
        [0, 1, 2].map(|a| x[t.k_on + a] - x[t.k_n + a] * pair.shift_n[a]),
        [0, 1, 2].map(|a| x[t.k_m + a]),
        [0, 1, 2].map(|a| {
            om_unshift(&f.model, pair, a)
                .iter()
                .map(|&(i, w)| w * x[i])
                .sum()
        }),
    ])
}

/// Each component's fitted static row (for the next pass's weights of head m's terms).
fn rows_of(f: &Fitted) -> [[f64; 3]; 3] {
    std::array::from_fn(|u| {
        let p = f.model.named(u);
        [0, 1, 2].map(|a| f.x[p.row + a])
    })
}

/// Per log and component: residual variance and correlation, from a pass over the rows.
fn residual_weights(scores: &Scores, comps: &[Component; 3], into: &mut Weights) {
    for (log, weights) in into.iter_mut().enumerate() {
        let n = scores.rows[log];
        if n == 0 {
            continue;
        }
        for (u, c) in comps.iter().enumerate() {
            let var = scores.sum_sq[log][u] / n as f64;
            let correlation =
                (scores.block_sq[log][u] / scores.sum_sq[log][u].max(1e-300)).clamp(1.0, 1e4);
            if var > 0.0 {
                weights[c.index()] = 1.0 / (var * correlation);
            }
        }
    }
}

/// The residual forms of a fit, for the scores pass.
fn forms(
    f: &Fitted,
    layout: &Layout,
    comps: &[Component; 3],
    weights: &Weights,
) -> [rows::ResidualForm; 3] {
    std::array::from_fn(|u| rows::ResidualForm {
        c: f.model.residual_form(layout, u, &f.x),
        columns: f.model.columns(layout, u),
        weight: [weights[0][comps[u].index()], weights[1][comps[u].index()]],
    })
}

/// The static row of component `u` as one log alone gives it, the rest held at the fit's:
/// the row and its covariance.
fn row_from_one_log(
    grams: &Grams,
    layout: &Layout,
    f: &Fitted,
    u: usize,
    log: usize,
    weight: f64,
) -> Option<OneLog> {
    let p = f.model.named(u);
    let mut free = vec![p.row, p.row + 1, p.row + 2];
    match log {
        0 => free.push(p.c0),
        _ => {
            free.extend(p.delta);
            if let Some(g) = f.model.g_start() {
                free.extend(g..g + 5);
            }
        }
    }
    let mut n = Normal::new(f.model.len());
    for fold in 0..2 {
        if grams.counts[log][fold] > 0 {
            n.add(
                &Quadratic::of(&grams.s[log][fold], layout, &f.model, u),
                weight,
            );
        }
    }
    // Minimise over the free parameters from the fit's solution: N_ff d = b_f - (N x)_f.
    let k = free.len();
    let nx = &n.n * &f.x;
    let sub = DMatrix::from_fn(k, k, |i, j| n.n[(free[i], free[j])]);
    let rhs = DVector::from_fn(k, |i, _| n.b[free[i]] - nx[free[i]]);
    let inv = (Normal {
        n: sub,
        b: rhs.clone(),
    })
    .inverse()?;
    let d = &inv * &rhs;
    let row = [0, 1, 2].map(|a| f.x[p.row + a] + d[a]);
    let cov = nalgebra::Matrix3::from_fn(|i, j| inv[(i, j)]);
    // The share of the log's residual at the joint solution that its own row removes.
    let rss: f64 = (0..2)
        .filter(|&fold| grams.counts[log][fold] > 0)
        .map(|fold| weight * Quadratic::of(&grams.s[log][fold], layout, &f.model, u).at(&f.x))
        .sum();
    let explained = if rss > 0.0 {
        (rhs.dot(&d) / rss).clamp(0.0, 1.0)
    } else {
        0.0
    };
    Some(OneLog {
        row,
        cov,
        explained,
    })
}

/// A static row fitted on one log alone (the other parameters at the joint solution).
struct OneLog {
    row: [f64; 3],
    cov: nalgebra::Matrix3<f64>,
    /// The share of that log's residual at the joint solution that its own row removes.
    explained: f64,
}

/// Runs the joint fit.
pub fn solve(
    inputs: &Inputs,
    settings: &Settings,
    progress: &dyn Progress,
    cancel: &Cancel,
) -> Result<Joint, SolveError> {
    let (flight, ground) = (inputs.flight, inputs.ground);
    if let Some(heads) = &settings.measured_heads {
        measured::check(heads).map_err(|e| SolveError::Unsolvable(e.0))?;
    }
    let s1 = inputs.stage1;
    let stage1 = &s1.coefficients;
    let mut warnings = Vec::new();
    let sg = SavitzkyGolay::new(
        stage1.derivative.window,
        stage1.derivative.polyorder,
        stage1.sample_rate_hz,
    )?;
    let half = sg.half();
    let h = inputs.stage1_settings.max_order;
    let layout = Layout { h };
    let same_rate = (ground.sample_rate_hz / flight.sample_rate_hz - 1.0).abs() <= 0.01;
    let frame = inputs.frame.filter(|_| settings.use_ground && same_rate);
    let temperature =
        settings.use_temperature && flight.temperature.is_some() && ground.temperature.is_some();
    if settings.use_temperature && flight.temperature.is_some() != ground.temperature.is_some() {
        let (with, without) = if flight.temperature.is_some() {
            ("flight", "ground rotation")
        } else {
            ("ground rotation", "flight")
        };
        warnings.push(Warning::TemperatureInOneLog { with, without });
    }
    if !temperature && settings.measured_heads.is_some() {
        warnings.push(Warning::HeadTermsUnused);
    }
    if temperature {
        warnings.extend(heads_moved_apart(flight, ground));
        warnings.extend([flight, ground].into_iter().flat_map(frozen_heads));
    }
    progress.step("the static coefficients from both logs", 4, 0);
    let baselines = stage1.baselines();
    let mask = &s1.mask;
    // The reference sample the readings are shifted by: the first the flight uses.
    let first = LogRows::new(
        Which::Flight,
        flight,
        half,
        &|i| mask[i],
        None,
        1e9,
        &|_| None,
    )
    .used
    .first()
    .map(|u| u.i)
    .ok_or_else(|| {
        SolveError::Unsolvable(format!(
            "no usable flight samples in {}",
            flight.source.display()
        ))
    })?;
    // The reference temperature: the mean of the heads' over the samples both logs use.
    let sensor_range = |log: &Log, keep: &dyn Fn(usize) -> bool| {
        log.temperature.as_ref().and_then(|t| t.range_c(Some(keep)))
    };
    let flight_range = sensor_range(flight, &|i| mask[i]);
    let ground_range = frame.and_then(|_| sensor_range(ground, &|_| true));
    // Each log's mean sensor temperature where both logs take part, over the samples the
    // reference is the mean of.
    let mut logs_mean_sensor_c = None;
    let reference_c = if temperature {
        let mean = |log: &Log, keep: &dyn Fn(usize) -> bool| {
            let t = log.temperature.as_ref()?;
            let (mut s, mut n) = (0.0, 0usize);
            for (i, r) in t.at_sample.iter().enumerate() {
                if keep(i) && r.iter().all(|v| v.is_finite()) {
                    s += r.iter().sum::<f64>();
                    n += 4;
                }
            }
            (n > 0).then_some((s, n))
        };
        let parts: Vec<(f64, usize)> = [mean(flight, &|i| mask[i])]
            .into_iter()
            .chain(frame.map(|_| mean(ground, &|_| true)))
            .flatten()
            .collect();
        if let [(sf, nf), (sg, ng)] = parts[..] {
            logs_mean_sensor_c = Some([sf / nf as f64, sg / ng as f64]);
        }
        let (s, n) = parts.iter().fold((0.0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        if n == 0 {
            return Err(SolveError::Unsolvable(
                "no sample has a temperature for every head".into(),
            ));
        }
        (s / n as f64 * 10.0).round() / 10.0
    } else {
        0.0
    };
    let pairs = BASELINES.map(|b| {
        let c = components_of(b)[0];
        let (n, m) = c.pair();
        let v = match b {
            Baseline::X => 0,
            Baseline::Z => 1,
        };
        Pair {
            baseline: b,
            pair: (n, m),
            baseline_m: baselines.of(c),
            shift_n: flight.b_nt[first][n],
            shift_m: flight.b_nt[first][m],
            reference_c,
            frame_map: frame.map_or_else(Matrix3::identity, |f| f.maps[v]),
        }
    });
    let source = RowSource {
        flight,
        ground,
        mask,
        half,
        block_s: inputs.stage1_settings.block_s,
        frame,
    };
    // Initial weights: the flight's residual from stage 1, the ground's five times it.
    let mut weights: Weights = [[0.0; 6]; 2];
    for c in &s1.report.components {
        let var = (c.rms_after_nt_m * baselines.of(c.component))
            .powi(2)
            .max(1e-12);
        weights[0][c.component.index()] = 1.0 / var;
        weights[1][c.component.index()] = 1.0 / (25.0 * var);
    }
    let stage1_orders: [usize; 6] = std::array::from_fn(|i| s1.report.components[i].order.min(h));
    let stage1_rows: [[[f64; 3]; 3]; 2] = std::array::from_fn(|b| {
        std::array::from_fn(|u| {
            stage1
                .components
                .get(Component::ALL[3 * b + u])
                .m
                .static_row
        })
    });
    let base_model = |b: usize, ground_rows: bool| Model {
        orders: std::array::from_fn(|u| stage1_orders[3 * b + u]),
        temperature,
        ground: ground_rows,
        flight: true,
        rows: stage1_rows[b],
    };
    // How the cores are estimated is chosen by the weighted residual of both logs, on a share
    // of the samples. The sensors' courses and the search's rows are made once (which samples
    // take part does not depend on the cores), and each log's cores and sums are kept for the
    // next trial, which mostly changes the other log's start only.
    let sensors = temperature.then(|| [Sensors::of(flight), Sensors::of(ground)]);
    let cores_of = |ground_log: bool, lags: [f64; 4], start: f64| -> Option<Vec<[f64; 4]>> {
        let log = if ground_log { ground } else { flight };
        sensors.as_ref()?[usize::from(ground_log)]
            .as_ref()
            .map(|s| s.cores(&log.t_s, lags, start))
    };
    let typical_cores = [
        cores_of(
            false,
            [crate::solve::temperature::TYPICAL_LAG_S; 4],
            crate::solve::temperature::TYPICAL_START,
        ),
        cores_of(
            true,
            [crate::solve::temperature::TYPICAL_LAG_S; 4],
            crate::solve::temperature::TYPICAL_START,
        ),
    ];
    // (Only when there is a lag to search for.)
    let search = temperature.then(|| {
        let (fr, gr) = source.build(typical_cores[0].as_deref(), typical_cores[1].as_deref());
        (
            fr.thinned(SEARCH_STRIDE),
            gr.map(|g| g.thinned(SEARCH_STRIDE)),
        )
    });
    // Per log: the trial's lags and its cores, at a start of 0 and per unit of the start (a
    // core is linear in where it starts: [`StartGrams`]), which both baselines' threads use
    // (the first to ask makes them, the other waits for them).
    type StartCores = Option<(Vec<[f64; 4]>, Vec<[f64; 4]>)>;
    type KeptCores = std::sync::Mutex<Option<([f64; 4], std::sync::Arc<StartCores>)>>;
    let kept_cores: [KeptCores; 2] = Default::default();
    let same =
        |a: &[f64; 4], b: &[f64; 4]| a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits());
    let shared_cores = |ground_log: bool, lags: [f64; 4]| {
        let mut cell = kept_cores[usize::from(ground_log)]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if let Some((k, cores)) = &*cell
            && same(k, &lags)
        {
            return cores.clone();
        }
        let log = if ground_log { ground } else { flight };
        let cores = std::sync::Arc::new(
            sensors
                .as_ref()
                .and_then(|s| s[usize::from(ground_log)].as_ref())
                .map(|s| s.cores_by_start(&log.t_s, lags)),
        );
        *cell = Some((lags, cores.clone()));
        cores
    };
    // Per log and baseline: the search's rows but for their cores, made once.
    let filled: [[std::sync::OnceLock<Filled>; 2]; 2] = Default::default();
    // Per log and baseline: the trial's lags and its sums as a function of the start. (A
    // baseline's are made on its own thread: see `score`.)
    type Kept = std::sync::Mutex<Option<([f64; 4], std::sync::Arc<Option<StartGrams>>)>>;
    let kept: [[Kept; 2]; 2] = Default::default();
    let sums_of = |ground_log: bool, b: usize, c: &Cores| -> Grams {
        let start = if ground_log {
            c.ground_start
        } else {
            c.flight_start
        };
        let sums = {
            let mut cell = kept[usize::from(ground_log)][b]
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            match &*cell {
                Some((k, g)) if same(k, &c.lags) => g.clone(),
                _ => {
                    let cores = shared_cores(ground_log, c.lags);
                    let (search_flight, search_ground) = search
                        .as_ref()
                        .expect("the lag is searched for with temperatures");
                    let rows = if ground_log {
                        search_ground.as_ref()
                    } else {
                        Some(search_flight)
                    };
                    let g = std::sync::Arc::new(rows.zip(cores.as_ref().as_ref()).map(
                        |(rows, (at_zero, per_start))| {
                            let filled = filled[usize::from(ground_log)][b]
                                .get_or_init(|| Filled::new(&layout, &pairs[b], &sg, rows));
                            let rows = rows.with_cores(Some(at_zero));
                            StartGrams::accumulate(
                                &layout, &pairs[b], &sg, &rows, filled, per_start,
                            )
                        },
                    ));
                    *cell = Some((c.lags, g.clone()));
                    g
                }
            }
        };
        match &*sums {
            Some(g) => g.at(start),
            None => Grams::accumulate(&layout, &pairs[b], &sg, &[]),
        }
    };
    // A baseline's terms of the weighted residual, in the order they are summed (`None`: its
    // fit failed).
    let residual_terms = |c: &Cores, b: usize| -> Option<Vec<f64>> {
        let pair = &pairs[b];
        let grams = Grams::of_each(&sums_of(false, b, c), &sums_of(true, b, c));
        let model = base_model(b, frame.is_some());
        let comps = components_of(pair.baseline);
        let f = fit_baseline(&grams, &layout, pair, &model, &weights, &[0, 1], settings)?;
        let mut out = Vec::new();
        for (log, w) in weights.iter().enumerate() {
            for fold in 0..2 {
                for (u, c) in comps.iter().enumerate() {
                    out.push(
                        w[c.index()]
                            * Quadratic::of(&grams.s[log][fold], &layout, &model, u).at(&f.x),
                    );
                }
            }
        }
        Some(out)
    };
    // Both baselines' weighted residual: the x baseline's on this thread, the z baseline's on
    // another, summed in one order as one thread would.
    let score = |c: &Cores| -> Result<f64, SolveError> {
        if cancel.is_cancelled() {
            return Err(SolveError::Cancelled);
        }
        let (x, z) = crate::parallel::join(|| residual_terms(c, 0), || residual_terms(c, 1));
        let (Some(x), Some(z)) = (x, z) else {
            return Ok(f64::INFINITY);
        };
        Ok(x.iter().chain(&z).fold(0.0, |total, t| total + t))
    };
    // The lag on a grid, each with where each log's cores start best for it (a start trades
    // with the lag: a core assumed to start further behind looks like a longer lag for
    // minutes); then the best lag refined, and the starts again for it.
    let typical = crate::solve::temperature::TYPICAL_START;
    // Where a chamber measured each head's lag, the heads lag by their lags' differences
    // about the lag that is searched or set (a chamber's step times the four heads alike, so
    // their differences are what it measures best, and a few seconds of error in the lag
    // itself cost the survey more than the logs' own choice: docs/METHOD.md).
    let lag_shape: [f64; 4] = match settings.measured_heads.as_deref().and_then(measured::lags) {
        Some(lags) => {
            let mean = lags.iter().sum::<f64>() / 4.0;
            lags.map(|l| l - mean)
        }
        None => [0.0; 4],
    };
    // (No head's lag below zero: the common lag is at least the largest of the heads'
    // shortfalls below the mean, so the heads keep the sheet's differences whatever the logs
    // choose.)
    let least_lag = lag_shape.iter().fold(0.0_f64, |a, &d| a.max(-d));
    let lags_at = |lag: f64| -> [f64; 4] { lag_shape.map(|d| (lag.max(least_lag) + d).max(0.0)) };
    // The lag about which the heads differ (their one lag without a chamber's).
    let mut common_lag = settings
        .core_lag_s
        .unwrap_or(crate::solve::temperature::TYPICAL_LAG_S)
        .max(least_lag);
    let mut cores = Cores {
        lags: lags_at(common_lag),
        flight_start: typical,
        ground_start: typical,
    };
    let lag_from_data = temperature && settings.core_lag_s.is_none();
    if temperature {
        // Whose starts are chosen: the flight's, and the ground's where it takes part.
        let logs: &[bool] = if frame.is_some() {
            &[false, true]
        } else {
            &[false]
        };
        let starts = |base: &Cores| -> Result<(Cores, f64), SolveError> {
            let mut c = base.clone();
            let mut best_rss = f64::INFINITY;
            for &ground_log in logs {
                let mut rss = Vec::new();
                for &v in &START_CANDIDATES {
                    let mut trial = c.clone();
                    *trial.start_mut(ground_log) = v;
                    rss.push(score(&trial)?);
                }
                *c.start_mut(ground_log) = best_of(&START_CANDIDATES, &rss);
                best_rss = rss.iter().copied().fold(f64::INFINITY, f64::min);
            }
            Ok((c, best_rss))
        };
        if lag_from_data {
            let mut rss = Vec::new();
            for &lag in &LAG_CANDIDATES_S {
                let trial = Cores {
                    lags: lags_at(lag),
                    ..cores.clone()
                };
                rss.push(starts(&trial)?.1);
            }
            common_lag = lag_of(&rss).max(least_lag);
            cores.lags = lags_at(common_lag);
            let longest = LAG_CANDIDATES_S[LAG_CANDIDATES_S.len() - 1];
            if common_lag >= longest {
                warnings.push(Warning::LongestLag { lag_s: common_lag });
            }
        }
        cores = starts(&cores)?.0;
        // At the lag chosen, the two starts to where the residual is least for both: the grid
        // chose each with the other where it stood, and a start off by a few hundredths of a
        // ramp's lag moves the terms the survey pays for (docs/METHOD.md).
        cores = converged_starts(cores, logs, &score)?;
    }
    // The search's rows, cores and sums are done with.
    drop(kept);
    drop(filled);
    drop(kept_cores);
    drop(search);
    drop(typical_cores);
    progress.step("the static coefficients from both logs", 4, 1);
    let core_flight = cores_of(false, cores.lags, cores.flight_start);
    let core_ground = cores_of(true, cores.lags, cores.ground_start);
    let (flight_rows, ground_rows) = source.build(core_flight.as_deref(), core_ground.as_deref());
    let setup = Setup {
        layout,
        pairs,
        flight: flight_rows,
        ground: ground_rows,
    };
    let logs = setup.logs();
    let with_ground = setup.ground.is_some();
    if cancel.is_cancelled() {
        return Err(SolveError::Cancelled);
    }
    // The sums of both baselines, on two threads.
    let grams: [Grams; 2] = std::thread::scope(|scope| {
        let other = std::thread::Builder::new()
            .name("joint-z".into())
            .spawn_scoped(scope, || {
                Grams::accumulate(&setup.layout, &setup.pairs[1], &sg, &logs)
            })
            .expect("spawning a worker thread");
        let x = Grams::accumulate(&setup.layout, &setup.pairs[0], &sg, &logs);
        [x, other.join().expect("the joint worker does not panic")]
    });
    progress.step("the static coefficients from both logs", 4, 2);
    // Passes: weights and rows from the residuals, then the orders on both logs' held-out
    // residual, then the final fit and its uncertainties.
    let mut fits: Vec<Fitted> = Vec::new();
    let mut orders_out = [0usize; 6];
    let mut heldout_out: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); 6];
    let mut rows_now = stage1_rows;
    let mut last_scores: Vec<Scores> = Vec::new();
    // Whether each baseline's temperature terms are fitted: chosen with the orders.
    let mut terms_fitted = [temperature; 2];
    for pass in 0..3 {
        fits.clear();
        last_scores.clear();
        // One baseline's pass (the two are independent within a pass: each on its own
        // thread, the same bits as one after the other).
        let one = |b: usize| -> Result<Pass, SolveError> {
            let pair = &setup.pairs[b];
            let comps = components_of(pair.baseline);
            let mut heldout_b: [(Vec<f64>, Vec<f64>); 3] = Default::default();
            let mut terms_b = terms_fitted[b];
            let mut model = base_model(b, with_ground);
            model.rows = rows_now[b];
            model.temperature = terms_b;
            if pass >= 1 {
                // Each component's order on both logs' held-out residual, the others at the
                // highest order.
                for (u, c) in comps.iter().enumerate() {
                    let mut scores = Vec::new();
                    for order in 0..=h {
                        let mut trial = model.clone();
                        trial.orders = [h; 3];
                        trial.orders[u] = order;
                        scores.push(heldout(
                            &grams[b],
                            &setup.layout,
                            pair,
                            &trial,
                            &weights,
                            u,
                            settings,
                        ));
                    }
                    let weighted: Vec<f64> = scores
                        .iter()
                        .map(|s| {
                            s.map_or(f64::INFINITY, |[f, g]| {
                                weights[0][c.index()] * f + weights[1][c.index()] * g
                            })
                        })
                        .collect();
                    let mut order = 0;
                    if weighted.iter().all(|w| w.is_finite()) {
                        for o in 1..=h {
                            let gain = inputs.stage1_settings.order_gain;
                            // The sums are of squares: a gain in RMS of g is one of about 2g.
                            if weighted[o] < weighted[order] * (1.0 - gain).powi(2) {
                                order = o;
                            }
                        }
                    } else {
                        order = stage1_orders[c.index()];
                    }
                    if pass == 1 {
                        model.orders[u] = order;
                    } else {
                        model.orders[u] = orders_out[c.index()];
                    }
                    let rms = |s: &Option<[f64; 2]>, log: usize| {
                        let count = grams[b].counts[log][0] + grams[b].counts[log][1];
                        s.map_or(f64::INFINITY, |v| {
                            (v[log] / count.max(1) as f64).sqrt() / pair.baseline_m
                        })
                    };
                    heldout_b[u] = (
                        scores.iter().map(|s| rms(s, 0)).collect(),
                        if with_ground {
                            scores.iter().map(|s| rms(s, 1)).collect()
                        } else {
                            Vec::new()
                        },
                    );
                }
                // The temperature terms, as a higher order is: only if both logs' held-out
                // residual says they help. An instrument whose heads' temperature does not
                // show in its readings would otherwise get terms fitted to the noise, which
                // the survey, degrees away, pays for.
                // (Measured terms are priors as narrow as their measurement: they hold the
                // terms, and zero terms would throw them away.)
                if pass == 1 && temperature && settings.measured_heads.is_none() {
                    let gain = inputs.stage1_settings.order_gain;
                    let total = |m: &Model| -> Option<f64> {
                        let mut sum = 0.0;
                        for (u, c) in comps.iter().enumerate() {
                            let [f, g] =
                                heldout(&grams[b], &setup.layout, pair, m, &weights, u, settings)?;
                            sum += weights[0][c.index()] * f + weights[1][c.index()] * g;
                        }
                        Some(sum)
                    };
                    let without = Model {
                        temperature: false,
                        ..model.clone()
                    };
                    if let (Some(with), Some(plain)) = (total(&model), total(&without))
                        && with >= plain * (1.0 - gain).powi(2)
                    {
                        terms_b = false;
                        model = without;
                    }
                }
            }
            let f = fit_baseline(&grams[b], &setup.layout, pair, &model, &weights, &[0, 1], settings)
                .ok_or_else(|| {
                    SolveError::Unsolvable(format!(
                        "the static coefficients of the {} baseline are not determined by {} and {} together (a singular fit)",
                        match pair.baseline {
                            Baseline::X => "x",
                            Baseline::Z => "z",
                        },
                        flight.source.display(),
                        ground.source.display()
                    ))
                })?;
            let scores = Scores::run(
                &setup.layout,
                pair,
                &sg,
                &logs,
                &forms(&f, &setup.layout, &comps, &weights),
                // (The block scores only for the final fit's uncertainties.)
                (pass == 2).then(|| f.model.len()),
                CORRELATION_BLOCKS,
            );
            Ok(Pass {
                orders: model.orders,
                fit: f,
                scores,
                heldout: heldout_b,
                terms_fitted: terms_b,
            })
        };
        let (x, z) = crate::parallel::join(|| one(0), || one(1));
        for (b, out) in [x?, z?].into_iter().enumerate() {
            for (u, c) in components_of(setup.pairs[b].baseline).iter().enumerate() {
                if pass == 1 {
                    orders_out[c.index()] = out.orders[u];
                }
            }
            for (c, h) in components_of(setup.pairs[b].baseline)
                .iter()
                .zip(out.heldout)
            {
                heldout_out[c.index()] = h;
            }
            terms_fitted[b] = out.terms_fitted;
            rows_now[b] = rows_of(&out.fit);
            fits.push(out.fit);
            last_scores.push(out.scores);
        }
        if pass < 2 {
            for (b, pair) in setup.pairs.iter().enumerate() {
                residual_weights(&last_scores[b], &components_of(pair.baseline), &mut weights);
            }
        }
        if cancel.is_cancelled() {
            return Err(SolveError::Cancelled);
        }
    }
    progress.step("the static coefficients from both logs", 4, 3);
    // The final estimate, the data weighed against the priors by what the time blocks say
    // they are worth, and its time-block sandwich. (The residuals' figures, the orders and
    // the held-out choices stay the plain fit's: the weighed estimate is still the
    // least-squares one in the other parameters, and moves the sums of squares only to
    // second order.)
    let mut covs = Vec::new();
    let mut naive = Vec::new();
    // Per baseline, the scores it was weighed with (`None`: the plain fit kept).
    let mut groups_of = Vec::new();
    for (b, f) in fits.iter_mut().enumerate() {
        let h_inv = f.normal.inverse().ok_or_else(|| {
            SolveError::Unsolvable("the joint fit's normal matrix is singular".into())
        })?;
        naive.push(h_inv.clone());
        let scores = &last_scores[b].scores;
        let groups = scores.ncols().div_ceil(COVARIANCE_BLOCKS);
        let grouped = DMatrix::from_fn(scores.nrows(), groups, |r, g| {
            (g * COVARIANCE_BLOCKS..((g + 1) * COVARIANCE_BLOCKS).min(scores.ncols()))
                .map(|c| scores[(r, c)])
                .sum()
        });
        // The estimate itself with the data weighed by what they are worth against the
        // priors, and its sandwich; the plain fit and its sandwich where that cannot be made.
        match weighed_against_priors(
            (&f.normal.n, &f.normal.b),
            (&f.priors.n, &f.priors.b),
            &grouped,
        ) {
            Some((x, cov)) => {
                f.x = x;
                covs.push(cov);
                groups_of.push(Some(grouped));
            }
            None => {
                covs.push(
                    covariance_of_scores(&h_inv, &grouped, &f.priors.n)
                        .unwrap_or_else(|| h_inv.clone()),
                );
                groups_of.push(None);
            }
        }
    }
    // The lag's own uncertainty, through the fit's change over +-1 sd of it (the starts kept;
    // each refit weighed as the fit was, with its scores).
    if lag_from_data && settings.core_lag_sd_s > 0.0 {
        let sd = settings.core_lag_sd_s;
        let refit = |lag: f64| -> Option<Vec<DVector<f64>>> {
            let lags = lags_at(lag);
            let cf = cores_of(false, lags, cores.flight_start);
            let cg = cores_of(true, lags, cores.ground_start);
            let (fr, gr) = source.build(cf.as_deref(), cg.as_deref());
            let logs: Vec<&LogRows> = std::iter::once(&fr).chain(gr.as_ref()).collect();
            (0..2)
                .map(|b| {
                    let pair = &setup.pairs[b];
                    let g = Grams::accumulate(&setup.layout, pair, &sg, &logs);
                    let f = &fits[b];
                    fit_baseline(
                        &g,
                        &setup.layout,
                        pair,
                        &f.model,
                        &weights,
                        &[0, 1],
                        settings,
                    )
                    .map(|f| match &groups_of[b] {
                        // (The plain refit where the weighed one cannot be made: the
                        // lag's part is not dropped from every sigma.)
                        Some(grouped) => weighed_against_priors(
                            (&f.normal.n, &f.normal.b),
                            (&f.priors.n, &f.priors.b),
                            grouped,
                        )
                        .map_or(f.x, |(x, _)| x),
                        None => f.x,
                    })
                })
                .collect()
        };
        let (lo, hi) = ((common_lag - sd).max(least_lag), common_lag + sd);
        // (The two refits on two threads.)
        if let (Some(a), Some(b)) = crate::parallel::join(|| refit(lo), || refit(hi)) {
            for (k, cov) in covs.iter_mut().enumerate() {
                let d = (&b[k] - &a[k]) * (sd / (hi - lo));
                *cov += &d * d.transpose();
            }
        }
    }
    // The coefficients, the report, and the check that both logs agree.
    let mut entries: Vec<ComponentCoefficients> = Vec::new();
    let mut components = Vec::new();
    let mut heads: Vec<HeadTerms> = (0..4)
        .map(|head| HeadTerms {
            head,
            scale_per_c: [0.0; 3],
            scale_per_c_sigma: [0.0; 3],
            offset_nt_per_c: [0.0; 3],
            offset_nt_per_c_sigma: [0.0; 3],
        })
        .collect();
    let mut worst_change: Option<Change> = None;
    // The range of head temperatures the logs covered, and where the survey's sigmas are
    // given: the middle of its expected range, else of the calibrated one.
    let calibrated = [flight_range, ground_range].into_iter().flatten().fold(
        None,
        |acc: Option<(f64, f64)>, (lo, hi)| match acc {
            None => Some((lo, hi)),
            Some((a, b)) => Some((a.min(lo), b.max(hi))),
        },
    );
    let survey_at_c = settings
        .survey_c
        .map(|[a, b]| (a, b))
        .or(calibrated)
        .map(|(a, b)| 0.5 * (a + b));
    // Where the flight's and the ground's cores stood on average: the linear terms are about
    // the secant between them.
    let logs_mean_core_c = setup
        .ground
        .as_ref()
        .and_then(|g| Some([mean_core(&setup.flight)?, mean_core(g)?]));
    // What a curvature leaves as `miss` of the logs' two temperatures: the larger over their
    // mean cores and over their mean sensors (a core lag the logs choose trades with the
    // curvature, below); none without the cores.
    let larger_of_the_spreads = |miss: &dyn Fn([f64; 2]) -> f64| {
        logs_mean_core_c.map(|cores| miss(cores).max(logs_mean_sensor_c.map_or(0.0, miss)))
    };
    for (b, pair) in setup.pairs.iter().enumerate() {
        let f = &fits[b];
        let cov = &covs[b];
        let comps = components_of(pair.baseline);
        let var_of = |g: &[(usize, f64)]| sd(variance(cov, g));
        let survey: [Option<(f64, f64, f64)>; 3] = match survey_at_c {
            Some(at) => survey_sigmas(
                f,
                cov,
                pair,
                &setup.layout,
                &setup.flight,
                at - pair.reference_c,
                settings.head_difference_sd_c,
                cores.lags,
            ),
            None => [None; 3],
        };
        let curvature = survey_at_c.zip(logs_mean_core_c).map(|(at, [t_f, t_g])| {
            curvature_sigma(settings.curvature_nt_per_c2_sd, t_f, t_g, at) / pair.baseline_m
        });
        // A static row's diagonal entry is the ratio of the heads' scales along the
        // component's field axis. Where each curves by the assumed curvature (relative: over
        // the flight's field), linear terms fitted on logs at two temperatures give the
        // secant's value at the reference temperature, not the curve's there (which is what
        // the row is of). The larger of two secants' misses: between the logs' mean core
        // temperatures and between their mean sensor temperatures, since a core lag the logs
        // choose trades with the curvature (on the simulator, cores that followed their
        // sensors were taken to lag 300 s, and a row was off by five times the cores' secant
        // and 1.75 times the sensors'). The survey sigma keeps the cores' secant: it held the
        // held-out air in 180 of 180 components, and widened it would say less.
        let field = nalgebra::Vector3::from(pair.shift_m).norm().max(1.0);
        let static_curvature = larger_of_the_spreads(&|[t_f, t_g]| {
            curvature_sigma(
                settings.curvature_nt_per_c2_sd / field,
                t_f,
                t_g,
                pair.reference_c,
            )
        });
        // The ground's own offset change takes what the offsets' curvature leaves between
        // the logs (again the larger of the two spreads').
        let change_curvature = larger_of_the_spreads(&|[t_f, t_g]| {
            change_curvature_sigma(settings.curvature_nt_per_c2_sd, t_f, t_g) / pair.baseline_m
        });
        for (u, c) in comps.iter().enumerate() {
            let t = terms(f, pair, u);
            let p = f.model.named(u);
            let axis = c.field_axis();
            let sc = &last_scores[b];
            let rms = |log: usize| {
                (sc.rows[log] > 0)
                    .then(|| (sc.sum_sq[log][u] / sc.rows[log] as f64).sqrt() / pair.baseline_m)
            };
            let (change_nt_m, change_sigma, change_seen, ground_explained) = if with_ground {
                let one = |log: usize| {
                    row_from_one_log(&grams[b], &setup.layout, f, u, log, weights[log][c.index()])
                };
                match (one(0), one(1)) {
                    (Some(fl), Some(gr)) => {
                        let (rf, cf, rg, cg) = (fl.row, fl.cov, gr.row, gr.cov);
                        let d = nalgebra::Vector3::from(rg) - nalgebra::Vector3::from(rf);
                        let field = nalgebra::Vector3::from(pair.shift_m).norm();
                        // The one-log rows' covariances are the normal matrix's, as if the
                        // residuals were white; the joint fit's sandwich says by how much
                        // their slow part (the site, the hands, the temperature model) makes
                        // that too small.
                        let p = f.model.named(u);
                        let trace = |m: &DMatrix<f64>| {
                            (0..3).map(|a| m[(p.row + a, p.row + a)]).sum::<f64>()
                        };
                        let inflation = (trace(cov) / trace(&naive[b]).max(1e-300)).max(1.0);
                        let chi = (cf + cg).try_inverse().map(|inv| {
                            ((d.transpose() * inv * d)[(0, 0)].max(0.0) / inflation).sqrt()
                        });
                        let moved = d.norm() * field / pair.baseline_m;
                        // What the flight itself sees of the change: its rms over the field's
                        // variation along the flight (the flight row's information is that
                        // variation times the log's weight, the offset profiled out).
                        let rows = (grams[b].counts[0][0] + grams[b].counts[0][1]) as f64;
                        let seen = cf.try_inverse().map(|info| {
                            ((d.transpose() * info * d)[(0, 0)].max(0.0)
                                / (weights[0][c.index()] * rows).max(1e-300))
                            .sqrt()
                                / pair.baseline_m
                        });
                        // A change of the instrument is what one log's misfit is about:
                        // its own row removes most of it. A ground whose model does not fit
                        // (a strong site's curvature, the hands) keeps its misfit with any row.
                        let seen = seen
                            .filter(|_| fl.explained.max(gr.explained) >= MIN_EXPLAINED_BY_CHANGE);
                        (Some(moved), chi, seen, Some(gr.explained))
                    }
                    _ => (None, None, None, None),
                }
            } else {
                (None, None, None, None)
            };
            let noise = s1.report.components[c.index()].noise_nt_m;
            // A flight no longer near its noise once the ground must be fitted too: one set of
            // coefficients does not describe both logs, and the misfit itself inflates the
            // uncertainty the change is measured against.
            // Or a ground rotation left far above it, which its own row would bring down (a
            // ground whose model does not fit keeps its misfit with any row): the flight's
            // coefficients do not describe the instrument on the ground.
            let far = |r: &f64| {
                *r > stage1::MEANINGFUL_RESIDUAL_NT_M
                    && *r > inputs.stage1_settings.max_residual_over_noise * noise
            };
            let misfit = rms(0)
                .filter(far)
                .map(|r| {
                    (
                        Which::Flight,
                        r,
                        s1.report.components[c.index()].rms_after_nt_m,
                    )
                })
                .or_else(|| {
                    let explained = ground_explained?;
                    rms(1)
                        .filter(far)
                        .filter(|_| explained >= MIN_EXPLAINED_BY_CHANGE)
                        .map(|r| (Which::Ground, r, r * (1.0 - explained).sqrt()))
                });
            // A change the flight does not see (along a field direction its manoeuvres hardly
            // vary, where its row traded with the offset) is what the ground is for, not an
            // instrument that changed.
            if let (Some(moved), Some(chi), Some(seen)) = (change_nt_m, change_sigma, change_seen)
                && (chi > settings.max_change_sigma || misfit.is_some())
                && seen > settings.max_change_noise * noise
                && worst_change.is_none_or(|w| moved > w.moved)
            {
                worst_change = Some(Change {
                    component: *c,
                    moved,
                    seen,
                    chi,
                    misfit: misfit.map(|(log, r, alone)| (log, r, alone, noise)),
                });
            }
            components.push(ComponentReport {
                component: *c,
                order: f.model.orders[u],
                heldout_flight_nt_m: heldout_out[c.index()].0.clone(),
                heldout_ground_nt_m: heldout_out[c.index()].1.clone(),
                flight_rms_nt_m: rms(0).unwrap_or(f64::NAN),
                ground_rms_nt_m: rms(1),
                m_static: t.row,
                m_static_sigma: [0, 1, 2].map(|a| {
                    let fit = sd(cov[(p.row + a, p.row + a)]);
                    match static_curvature.filter(|_| a == axis) {
                        Some(curving) => fit.hypot(curving),
                        None => fit,
                    }
                }),
                change_nt_m,
                change_sigma,
                ground_offset_sigma_nt_m: p.delta.map(|d| {
                    (sd(cov[(d, d)]) / pair.baseline_m).hypot(change_curvature.unwrap_or(0.0))
                }),
                survey_sigma_nt_m: survey[u]
                    .map(|(at, split, _)| at.hypot(split).hypot(curvature.unwrap_or(0.0))),
                survey_split_sigma_nt_m: survey[u].map(|(_, split, _)| split),
                survey_curvature_sigma_nt_m: survey[u].and(curvature),
                survey_warming_nt_m_per_c_per_h: survey[u].map(|(_, _, warming)| warming),
            });
            let (n, m) = pair.pair;
            // A baseline whose terms were not fitted has them zero, within their priors.
            let thermal = thermal_terms(f, pair).or_else(|| temperature.then_some([[0.0; 3]; 4]));
            if temperature && !terms_fitted[b] && u == 0 {
                for head in [n, m] {
                    heads[head].scale_per_c_sigma = [settings.scale_per_c_sd; 3];
                    heads[head].offset_nt_per_c_sigma = [settings.offset_nt_per_c_sd; 3];
                }
            }
            if let (Some([k_n, k_on, k_m, k_om]), Some(tp)) = (thermal, f.model.thermal())
                && u == 0
            {
                for a in 0..3 {
                    heads[n].scale_per_c[a] = k_n[a];
                    heads[n].scale_per_c_sigma[a] = sd(cov[(tp.k_n + a, tp.k_n + a)]);
                    heads[n].offset_nt_per_c[a] = k_on[a];
                    heads[n].offset_nt_per_c_sigma[a] =
                        var_of(&[(tp.k_on + a, 1.0), (tp.k_n + a, -pair.shift_n[a])]);
                    heads[m].scale_per_c[a] = k_m[a];
                    heads[m].scale_per_c_sigma[a] = sd(cov[(tp.k_m + a, tp.k_m + a)]);
                    heads[m].offset_nt_per_c[a] = k_om[a];
                    heads[m].offset_nt_per_c_sigma[a] = var_of(&om_unshift(&f.model, pair, a));
                }
            }
            let n_row = Row {
                static_per_c: thermal.map(|[k_n, ..]| {
                    let mut v = [0.0; 3];
                    v[axis] = -k_n[axis];
                    v
                }),
                offset_nt_per_c: thermal.map(|[_, k_on, ..]| -k_on[axis]),
                ..Row::unit(axis)
            };
            let m_row = Row {
                static_per_c: thermal.map(|[_, _, k_m, _]| [0, 1, 2].map(|a| -t.row[a] * k_m[a])),
                offset_nt_per_c: thermal.map(|[_, _, _, k_om]| -k_om[axis]),
                ..Row::new(t.row, t.derivs.clone())
            };
            entries.push(ComponentCoefficients {
                pair: [n, m],
                field_axis: c.field_axis_name().to_string(),
                baseline_m: pair.baseline_m,
                n: n_row,
                m: m_row,
                offset_nt: -t.c0,
                scale: 1.0,
            });
        }
    }
    if temperature && let Some(why) = far_from_the_sheet(&heads, settings) {
        return Err(SolveError::Unsolvable(why));
    }
    if let Some(Change {
        component: c,
        moved,
        seen,
        chi,
        misfit,
    }) = worst_change
    {
        let f_field = nalgebra::Vector3::from(setup.pairs[0].shift_m).norm();
        let cause = if temperature {
            format!(
                "beyond what the heads' temperatures explain (the heads were at {} in the flight and {} on the ground, the temperature terms within {}); if the instrument was taken apart or mounted on another jig between them, fly the calibration again with it as it flies",
                range_words(flight_range),
                range_words(ground_range),
                match settings.measured_heads {
                    Some(_) => "the head-terms file's sigmas of them (is it this instrument's?)",
                    None => "their datasheet priors",
                }
            )
        } else {
            format!(
                "; a temperature difference does this, and {}, or calibrate at the survey's temperature",
                crate::solve::temperature::unused_remedy(
                    flight,
                    Some(ground),
                    settings.use_temperature
                )
            )
        };
        return Err(SolveError::Unsolvable(format!(
            "the instrument changed between the flight and the ground: the static coefficients of {c} moved by {moved:.1} nT/m (at the flight's {f_field:.0} nT; {seen:.1} nT/m rms over the field directions the flight flew through) between {} and {}, {chi:.0} times their uncertainty{}{}{cause}",
            flight.source.display(),
            ground.source.display(),
            misfit.map_or(String::new(), |(log, joint, alone, noise)| {
                let (name, fitted) = match log {
                    Which::Flight => ("flight", "on the flight alone"),
                    Which::Ground => ("ground rotation", "with its own static row"),
                };
                format!(
                    ", and one set of coefficients for both leaves the {name} at {joint:.2} nT/m rms in {c} ({alone:.2} nT/m {fitted}), {:.0} times the component's noise",
                    joint / noise.max(1e-12)
                )
            }),
            if temperature { ", " } else { "" }
        )));
    }
    if temperature && let Some(why) = beyond_any_fluxgate(&heads, settings) {
        return Err(SolveError::Unsolvable(why));
    }
    // Entries in component order.
    let mut ordered: Vec<ComponentCoefficients> = Vec::with_capacity(6);
    for c in Component::ALL {
        let i = components
            .iter()
            .position(|r: &ComponentReport| r.component == c)
            .expect("every component fitted");
        ordered.push(entries[i].clone());
    }
    components.sort_by_key(|r| r.component);
    let temperature_report = (temperature).then(|| TemperatureReport {
        reference_c,
        calibrated_c: calibrated.map_or([reference_c; 2], |(a, b)| [a, b]),
        flight_c: flight_range.map_or([f64::NAN; 2], |(a, b)| [a, b]),
        ground_c: ground_range.map(|(a, b)| [a, b]),
        core_lag_s: cores.lags,
        core_lag_from_data: lag_from_data,
        terms_fitted,
        flight_core_start: cores.flight_start,
        ground_core_start: cores.ground_start,
        heads,
        measured_priors: settings.measured_heads.is_some(),
        survey_at_c,
        head_difference_sd_c: survey_at_c.map(|_| settings.head_difference_sd_c),
        curvature_nt_per_c2_sd: logs_mean_core_c.map(|_| settings.curvature_nt_per_c2_sd),
        logs_mean_core_c,
        logs_mean_sensor_c: logs_mean_core_c.and(logs_mean_sensor_c),
    });
    let mut coefficients = stage1.clone();
    coefficients.components =
        coefficients::Components::from_array(ordered.try_into().expect("six components"));
    coefficients.temperature = temperature_report.as_ref().map(|t| TemperatureRange {
        reference_c: t.reference_c,
        calibrated_c: t.calibrated_c,
    });
    coefficients.version = coefficients.version_of_content();
    progress.step("the static coefficients from both logs", 4, 4);
    Ok(Joint {
        coefficients,
        report: Report {
            source: if with_ground {
                Source::FlightAndGround
            } else {
                Source::Flight
            },
            flight_rows: setup.flight.used.len(),
            ground_rows: setup.ground.as_ref().map_or(0, |g| g.used.len()),
            components,
            temperature: temperature_report,
            warnings,
        },
        core_flight,
        core_ground,
    })
}

/// What the fit's uncertainty (offsets, rows and temperature terms) leaves in the survey, in words with the figures
/// (`None` without them), `survey_c` the survey's expected range as given: "What the fit's
/// uncertainty leaves in the survey at 11.7 degrees C, ...: gxx 0.38 (0.24), ...".
pub fn survey_words(j: &Report, survey_c: Option<[f64; 2]>) -> Option<String> {
    let t = j.temperature.as_ref()?;
    let (at, sd_d) = (t.survey_at_c?, t.head_difference_sd_c?);
    let figures: Vec<String> = j
        .components
        .iter()
        .filter_map(|c| {
            let curvature = c
                .survey_curvature_sigma_nt_m
                .map_or(String::new(), |v| format!(", curvature {v:.2}"));
            Some(format!(
                "{} {:.2} (split {:.2}{curvature})",
                c.component.name(),
                c.survey_sigma_nt_m?,
                c.survey_split_sigma_nt_m?,
            ))
        })
        .collect();
    let unfitted: Vec<&str> = t
        .terms_fitted
        .iter()
        .zip(["x", "z"])
        .filter(|(fitted, _)| !**fitted)
        .map(|(_, name)| name)
        .collect();
    let curvature = match (t.curvature_nt_per_c2_sd, t.logs_mean_core_c) {
        (Some(sd), Some([f, g])) => format!(
            "; the curvature, each axis curving by {sd} nT per degree squared (assumed), which linear terms fitted between the flight's {f:.1} and the ground's {g:.1} degrees cannot follow"
        ),
        _ => String::new(),
    };
    // Without the survey's expected range the middle of the calibrated one stands for it.
    let at_words = if survey_c.is_none() {
        format!(
            "{at:.1} degrees C (the middle of the calibrated range: no survey range was given, --survey-temp-c or Settings)"
        )
    } else {
        format!("{at:.1} degrees C")
    };
    (!figures.is_empty()).then(|| {
        format!(
            "What the fit's uncertainty (the offsets and static rows, carried from the flight's temperature by the temperature terms, and the terms) leaves in the survey at {at_words} if each head stands {sd_d:.1} degrees otherwise to the others than in the calibration (assumed), nT/m one sigma: {}{}. The split is how a pair's terms divide between its heads, which the logs see only through the heads' difference{curvature}.",
            figures.join(", "),
            if unfitted.is_empty() {
                String::new()
            } else {
                format!(
                    "; the {} baseline's terms were not fitted, and its components have no figure",
                    unfitted.join(" and ")
                )
            }
        )
    })
}

/// What a survey whose heads warm or cool costs, in words (`quality.joint.components`'
/// `survey_warming_nt_m_per_c_per_h`), for `--batch`, screen 3 and the report: a paragraph of
/// its own after [`survey_words`]. `None` without the figures or where the cores do not lag.
pub fn warming_words(j: &Report) -> Option<String> {
    let t = j.temperature.as_ref()?;
    let warming: Vec<String> = j
        .components
        .iter()
        .filter_map(|c| {
            Some(format!(
                "{} {:.2}",
                c.component.name(),
                c.survey_warming_nt_m_per_c_per_h?
            ))
        })
        .collect();
    let lag = t.core_lag_s.iter().sum::<f64>() / 4.0;
    (!warming.is_empty() && lag > 0.0).then(|| {
        format!(
            "A survey whose heads warm or cool at one degree an hour is off by, nT/m: {} (each core {lag:.0} s behind its sensor, which SPEC 4's formula, taking the sensors' temperature, cannot follow; twice that at two degrees an hour): let the heads settle before the survey.",
            warming.join(", ")
        )
    })
}

/// `g' C g` for a combination `g` of the parameters of covariance `cov`.
fn variance(cov: &DMatrix<f64>, g: &[(usize, f64)]) -> f64 {
    let mut v = 0.0;
    for &(i, gi) in g {
        for &(j, gj) in g {
            v += gi * gj * cov[(i, j)];
        }
    }
    v
}

/// How far the survey's gradient may be off from the uncertainty of a baseline's fit (its
/// covariance `cov`), nT/m (one sigma) per component, averaged over the field directions of
/// the flight rows `flight`: `(at, split, warming)`, with both heads `tau` degrees from the
/// reference, and from each head's temperature `sd_d` off where the calibration's heads stood
/// to each other. `at` is the component's offset, static row and temperature terms together: the
/// offset at the reference is the flight's carried there by the terms (the ground's own offset
/// change is a nuisance), so at a survey far from the flight's temperature it is as uncertain
/// as the terms, and with them it is what the survey's gradient is off by. And `warming`,
/// what the fitted terms leave in a survey whose heads warm alike at one degree an hour while
/// each core lags its sensor by its `lags` (SPEC 4 takes the sensors' temperature): no
/// uncertainty, a rate's systematic error (rms over the same directions). `None` where the
/// baseline has no terms fitted.
#[allow(clippy::too_many_arguments)]
fn survey_sigmas(
    f: &Fitted,
    cov: &DMatrix<f64>,
    pair: &Pair,
    layout: &Layout,
    flight: &LogRows,
    tau: f64,
    sd_d: f64,
    lags: [f64; 4],
) -> [Option<(f64, f64, f64)>; 3] {
    let Some(tp) = f.model.thermal() else {
        return [None; 3];
    };
    let (n, m) = pair.pair;
    let stride = (flight.used.len() / 2_000).max(1);
    let of_n =
        |zi: usize| zi == layout.tau_n() || (layout.tn_tau(0)..=layout.tn_tau(2)).contains(&zi);
    let of_m =
        |zi: usize| zi == layout.tau_m() || (layout.tm_tau(0)..=layout.tm_tau(2)).contains(&zi);
    std::array::from_fn(|u| {
        // The model's own columns: what each temperature parameter multiplies in the rows.
        let columns = f.model.columns(layout, u);
        let mut z = vec![0.0; layout.len()];
        let (mut at, mut split, mut warming, mut count) = (0.0, 0.0, 0.0, 0usize);
        for used in flight.used.iter().step_by(stride) {
            let b = &flight.log.b_nt[used.i];
            // One degree of each head: the component's change per degree of head n and of
            // head m (shifted readings, as the parameters are).
            z[layout.tau_n()] = 1.0;
            z[layout.tau_m()] = 1.0;
            for a in 0..3 {
                z[layout.tn_tau(a)] = b[n][a] - pair.shift_n[a];
                z[layout.tm_tau(a)] = b[m][a] - pair.shift_m[a];
            }
            let per = |of: &dyn Fn(usize) -> bool| -> Vec<(usize, f64)> {
                (tp.k_n..tp.k_n + model::THERMAL_PARAMS)
                    .map(|k| {
                        let v = columns[k]
                            .iter()
                            .filter(|(zi, _)| of(*zi))
                            .map(|(zi, c)| c * z[*zi])
                            .sum::<f64>();
                        (k, v)
                    })
                    .filter(|(_, v)| *v != 0.0)
                    .collect()
            };
            let (per_n, per_m) = (per(&of_n), per(&of_m));
            // The offset and the static row (as the parameters are: on the shifted readings),
            // and the terms at the survey's temperature.
            let p = f.model.named(u);
            let both: Vec<(usize, f64)> = std::iter::once((p.c0, 1.0))
                .chain((0..3).map(|a| (p.row + a, b[m][a] - pair.shift_m[a])))
                .chain(per_n.iter().chain(&per_m).map(|&(k, v)| (k, v * tau)))
                .collect();
            at += variance(cov, &both);
            split += (variance(cov, &per_n) + variance(cov, &per_m)) * sd_d * sd_d;
            // The heads warming alike at one degree an hour, each core `lag` behind its
            // sensor: SPEC 4 takes the sensors' temperature, so the terms are applied
            // `lag / 3600` degrees ahead of the cores.
            let value = |per: &[(usize, f64)]| per.iter().map(|&(k, v)| v * f.x[k]).sum::<f64>();
            let ahead = value(&per_n) * lags[n] + value(&per_m) * lags[m];
            warming += (ahead / 3600.0).powi(2);
            count += 1;
        }
        (count > 0).then(|| {
            let c = count as f64;
            (
                sd(at / c) / pair.baseline_m,
                sd(split / c) / pair.baseline_m,
                (warming / c).sqrt() / pair.baseline_m,
            )
        })
    })
}

/// The four heads' mean core temperature over a log's used rows, degrees C (`None`: no
/// cores).
fn mean_core(rows: &LogRows) -> Option<f64> {
    let core = rows.core_c?;
    let (mut sum, mut count) = (0.0, 0usize);
    for u in &rows.used {
        sum += core[u.i].iter().sum::<f64>();
        count += 4;
    }
    (count > 0).then(|| sum / count as f64)
}

/// What linear temperature terms cannot follow: a component's error at `at` degrees from each
/// axis of both heads curving by `sd` nT per degree squared (one sigma, the heads'
/// independent), nT, with the terms fitted on logs at `t_f` and `t_g` degrees. Linear terms
/// fitted at two temperatures are the secant of a curve `c T^2`, which misses it by
/// `c (T - t_f) (T - t_g)`; between the logs the miss is largest in the middle, outside them it
/// grows with the square of the distance.
fn curvature_sigma(sd: f64, t_f: f64, t_g: f64, at: f64) -> f64 {
    std::f64::consts::SQRT_2 * sd * ((at - t_f) * (at - t_g)).abs()
}

/// What the ground's own offset change takes of the offsets curving by `sd` nT per degree
/// squared (one sigma, the heads' independent), nT, with the logs at `t_f` and `t_g` degrees.
/// The offsets' temperature terms come from the temperature changing within each log (the
/// change between the logs is the nuisance itself), so they are the curve's slope at some
/// temperature `t` between the logs, and the ground's offset carried from the flight's along
/// it misses the curve `c T^2` there by `c (t_g - t_f) (t_g + t_f - 2 t)`: at most
/// `c (t_g - t_f)^2`, with `t` at either log's temperature. The most is taken: where `t` lies
/// is not known, and the flight's longer log holds most of what the slope is from (on the
/// simulator the change took 0.87 of it).
fn change_curvature_sigma(sd: f64, t_f: f64, t_g: f64) -> f64 {
    std::f64::consts::SQRT_2 * sd * (t_g - t_f).powi(2)
}

/// The largest start [`converged_starts`] takes: a core that has followed an exponential
/// course of time constant `tau` for long is `tau / (tau - lag)` of a ramp's lag behind (1.2
/// for a flight's 900 s and a lag of 150 s), beyond the grid's steady ramp.
const START_MAX: f64 = 1.5;
/// How far about its place a start is searched first, and once it has settled.
const START_SPAN: [f64; 2] = [0.15, 0.05];
/// Where the search stops: starts this close (a start 0.04 off moved a steady survey from 1.05x
/// to 1.37x the floor on one instrument).
const START_TOLERANCE: f64 = 0.004;
/// The most sweeps over the logs' starts.
const START_SWEEPS: usize = 8;
/// A start moves only for a residual less by this share of it (not for its rounding).
const START_GAIN: f64 = 1e-10;

/// The starts of `logs` (`false` the flight's, `true` the ground's) at `c`'s lags searched
/// together: each log's in turn by a golden-section
/// search of `score` about where it stands (wider again when it moved to the edge), until
/// neither moves by more than [`START_TOLERANCE`]. (The grid of [`START_CANDIDATES`] chooses
/// each log's start with the other's where it stood, once: on an instrument whose cores lag
/// by 150 s it left the flight's 0.04 and the ground's 0.02 from where the residual of both
/// is least, and the truth.)
fn converged_starts(
    mut c: Cores,
    logs: &[bool],
    score: &dyn Fn(&Cores) -> Result<f64, SolveError>,
) -> Result<Cores, SolveError> {
    let golden = 0.5 * (5f64.sqrt() - 1.0);
    let mut span = [START_SPAN[0]; 2];
    // The residual at `c` as it stands, once a search has left it there (the next search
    // begins where the last ended).
    let mut here: Option<f64> = None;
    for _ in 0..START_SWEEPS {
        let mut moved: f64 = 0.0;
        for &ground_log in logs {
            let standing = *c.start_mut(ground_log);
            let at = standing.clamp(0.0, START_MAX);
            let half = span[usize::from(ground_log)];
            let (mut lo, mut hi) = ((at - half).max(0.0), (at + half).min(START_MAX));
            let score_at = |v: f64| -> Result<f64, SolveError> {
                let mut trial = c.clone();
                *trial.start_mut(ground_log) = v;
                score(&trial)
            };
            // The least residual seen, the place it stands included: a fit that fails at
            // some start (an infinite residual) never moves it there, nor does a residual
            // as flat as its rounding.
            let at_here = match here {
                Some(f) if at == standing => f,
                _ => score_at(at)?,
            };
            let mut least = (at_here, at);
            let mut seen = |f: f64, v: f64| {
                if f < least.0 - START_GAIN * least.0.abs() {
                    least = (f, v);
                }
            };
            let (mut a, mut b) = (hi - golden * (hi - lo), lo + golden * (hi - lo));
            let (mut fa, mut fb) = (score_at(a)?, score_at(b)?);
            seen(fa, a);
            seen(fb, b);
            while hi - lo > START_TOLERANCE {
                if fa < fb {
                    (hi, b, fb) = (b, a, fa);
                    a = hi - golden * (hi - lo);
                    fa = score_at(a)?;
                    seen(fa, a);
                } else {
                    (lo, a, fa) = (a, b, fb);
                    b = lo + golden * (hi - lo);
                    fb = score_at(b)?;
                    seen(fb, b);
                }
            }
            let v = least.1;
            // (At the edge of the span the least may lie beyond it: the next sweep looks as
            // widely again.)
            span[usize::from(ground_log)] = if (v - at).abs() > 0.8 * half {
                START_SPAN[0]
            } else {
                START_SPAN[1]
            };
            moved = moved.max((v - at).abs());
            *c.start_mut(ground_log) = v;
            here = Some(least.0);
        }
        if moved < START_TOLERANCE {
            break;
        }
    }
    Ok(c)
}

/// A residual within this share of the best is one the logs cannot tell from it. Where the
/// heads' cores follow their sensors, lag 0's residual came out 0-9e-5 of itself above the
/// best lag's (four instruments); where they lag by 150 s, 0.02-1.8 above it (30 instruments).
const LAG_INDIFFERENCE: f64 = 1e-3;

/// The lag the residuals `rss` of [`LAG_CANDIDATES_S`] choose: none where the logs cannot
/// tell none from the best ([`LAG_INDIFFERENCE`]), else the best, refined by [`best_of`]. A
/// lag the logs do not need is not taken: each log's start (which does nothing at lag 0)
/// absorbs a little of the noise at any other, and the temperature terms then come out
/// smaller by `1 + lag / tau`, which a survey at another temperature pays (with no lag in the
/// heads the search took 23-84 s, and the offsets' terms 10 % small).
fn lag_of(rss: &[f64]) -> f64 {
    let best = rss.iter().copied().fold(f64::INFINITY, f64::min);
    if rss[0] <= best * (1.0 + LAG_INDIFFERENCE) {
        LAG_CANDIDATES_S[0]
    } else {
        best_of(&LAG_CANDIDATES_S, rss)
    }
}

/// The `x` of the least `y`, refined by a parabola through it and its neighbours (unevenly
/// spaced, `x` increasing).
fn best_of(x: &[f64], y: &[f64]) -> f64 {
    let best = (0..y.len())
        .min_by(|&a, &b| y[a].total_cmp(&y[b]))
        .expect("candidates");
    if best == 0 || best + 1 >= y.len() || !y.iter().all(|v| v.is_finite()) {
        return x[best];
    }
    let (x0, x1, x2) = (x[best - 1], x[best], x[best + 1]);
    let d1 = (y[best] - y[best - 1]) / (x1 - x0);
    let d2 = (y[best + 1] - y[best]) / (x2 - x1);
    let curvature = (d2 - d1) / (x2 - x0);
    if curvature > 0.0 {
        (0.5 * (x0 + x1) - d1 / (2.0 * curvature)).clamp(x0, x2)
    } else {
        x1
    }
}

/// The static rows and offsets the ground rotation alone gives at its own temperature, the
/// derivative rows and orders kept from `stage1` (a fit made on a flight at another
/// temperature): what the recording's check needs, so that a guide does not take the heads'
/// warming since the flight for a rotation that is not enough; with the cores' temperatures
/// they refer to. `None` when the ground does not determine them (no usable attitude, a
/// singular fit).
pub fn ground_rows_only(
    ground: &Log,
    stage1: &CoefficientFile,
    frame: GroundFrame,
) -> Option<(CoefficientFile, Option<Vec<[f64; 4]>>)> {
    let settings = Settings::default();
    // The heads warm while the operator turns the instrument: their temperature terms too,
    // within the datasheet's priors (what one log can say of them).
    let core = crate::solve::temperature::estimate(
        ground,
        [crate::solve::temperature::TYPICAL_LAG_S; 4],
        crate::solve::temperature::TYPICAL_START,
    );
    let sg = SavitzkyGolay::new(
        stage1.derivative.window,
        stage1.derivative.polyorder,
        stage1.sample_rate_hz,
    )
    .ok()?;
    let orders: [usize; 6] =
        std::array::from_fn(|i| stage1.components.get(Component::ALL[i]).m.derivatives.len());
    let layout = Layout {
        h: orders.iter().copied().max().unwrap_or(0),
    };
    let rows = LogRows::new(
        Which::Ground,
        ground,
        sg.half(),
        &|_| true,
        core.as_deref(),
        20.0,
        &|i| attitude_at(ground, i, frame.ahrs_lag_s),
    );
    let first = rows.used.first()?.i;
    let reference_c = match &core {
        Some(c) => {
            let (s, n) = rows.used.iter().fold((0.0, 0usize), |(s, n), u| {
                (s + c[u.i].iter().sum::<f64>(), n + 4)
            });
            (s / n.max(1) as f64 * 10.0).round() / 10.0
        }
        None => 0.0,
    };
    let baselines = stage1.baselines();
    let mut out = stage1.clone();
    for (v, b) in BASELINES.iter().enumerate() {
        let comps = components_of(*b);
        let (n, m) = comps[0].pair();
        let pair = Pair {
            baseline: *b,
            pair: (n, m),
            baseline_m: baselines.of(comps[0]),
            shift_n: ground.b_nt[first][n],
            shift_m: ground.b_nt[first][m],
            reference_c,
            frame_map: frame.maps[v],
        };
        let model = Model {
            orders: std::array::from_fn(|u| orders[3 * v + u]),
            temperature: core.is_some(),
            ground: true,
            flight: false,
            rows: std::array::from_fn(|u| stage1.components.get(comps[u]).m.static_row),
        };
        let grams = Grams::accumulate(&layout, &pair, &sg, &[&rows]);
        let mut normal = Normal::new(model.len());
        for fold in 0..2 {
            for u in 0..3 {
                normal.add(&Quadratic::of(&grams.s[1][fold], &layout, &model, u), 1.0);
            }
        }
        for prior in priors(&model, &pair, &settings) {
            normal.add_prior(&prior);
        }
        let x = normal.solve()?;
        let fitted = Fitted {
            model: model.clone(),
            x,
            normal: normal.clone(),
            priors: Normal::new(0),
        };
        let thermal = thermal_terms(&fitted, &pair);
        for (u, c) in comps.iter().enumerate() {
            let p = model.named(u);
            let x = &fitted.x;
            let row = [0, 1, 2].map(|a| x[p.row + a]);
            let delta = p.delta.map_or(0.0, |d| x[d]);
            let c0 =
                delta + pair.shift_n[u] - (0..3).map(|a| row[a] * pair.shift_m[a]).sum::<f64>();
            let axis = c.field_axis();
            let e = out.components.get_mut(*c);
            e.m = Row {
                static_per_c: thermal.map(|[_, _, k_m, _]| [0, 1, 2].map(|a| -row[a] * k_m[a])),
                offset_nt_per_c: thermal.map(|[_, _, _, k_om]| -k_om[axis]),
                ..Row::new(
                    row,
                    (0..model.orders[u])
                        .map(|j| [0, 1, 2].map(|a| x[p.derivs + 3 * j + a]))
                        .collect(),
                )
            };
            e.n = Row {
                static_per_c: thermal.map(|[k_n, ..]| {
                    let mut s = [0.0; 3];
                    s[axis] = -k_n[axis];
                    s
                }),
                offset_nt_per_c: thermal.map(|[_, k_on, ..]| -k_on[axis]),
                ..Row::unit(axis)
            };
            e.offset_nt = -c0;
        }
    }
    out.temperature = core.as_ref().map(|_| {
        let range = ground
            .temperature
            .as_ref()
            .and_then(|t| t.range_c(None))
            .unwrap_or((reference_c, reference_c));
        TemperatureRange {
            reference_c,
            calibrated_c: [range.0, range.1],
        }
    });
    out.version = out.version_of_content();
    Some((out, core))
}

impl TemperatureReport {
    /// What the heads' terms had as priors, in words, where they were measured ones.
    pub fn priors_words(&self) -> Option<&'static str> {
        self.measured_priors.then_some(
            "Priors: each head's terms as measured (--head-terms), in place of the datasheet's range",
        )
    }

    /// The cores' lag in words: "cores 134 s behind their sensors (from the logs)", or that the
    /// logs show none.
    pub fn lag_words(&self) -> String {
        let lag = self.core_lag_s[0];
        let (lo, hi) = self
            .core_lag_s
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &l| {
                (a.min(l), b.max(l))
            });
        let how = if self.core_lag_from_data {
            "from the logs"
        } else {
            "as set"
        };
        if hi > lo {
            // Each head's own, as the head-terms file's lags differ.
            let mean = self.core_lag_s.iter().sum::<f64>() / 4.0;
            return format!(
                "cores {lo:.0}-{hi:.0} s behind their sensors ({mean:.0} s on average {how}, apart as the head-terms file's lags)"
            );
        }
        if self.core_lag_from_data && lag == 0.0 {
            return "cores at their sensors (the logs show no lag behind them)".to_string();
        }
        format!("cores {lag:.0} s behind their sensors ({how})")
    }
}

/// What the calibrated range of head temperatures means for the survey, in words: the range
/// it can trust and, against the survey's expected range when given, how much of it that
/// covers and what would widen it.
pub fn coverage_words(calibrated_c: [f64; 2], survey_c: Option<[f64; 2]>) -> String {
    let [lo, hi] = calibrated_c;
    let mut s = format!(
        "the survey can trust head temperatures of {lo:.1} to {hi:.1} degrees C (more than {} degrees beyond them the temperature terms are extrapolated)",
        crate::coefficients::OUTSIDE_CALIBRATED_C
    );
    if let Some([a, b]) = survey_c {
        let width = (b - a).max(1e-9);
        let inside = (b.min(hi) - a.max(lo)).max(0.0);
        let share = if b > a {
            inside / width
        } else if (lo..=hi).contains(&a) {
            1.0
        } else {
            0.0
        };
        s += &format!(
            "; the survey's expected {a:.1} to {b:.1} degrees C is {:.0} % inside",
            100.0 * share
        );
        if a < lo {
            s += &format!(
                "; a ground rotation while the heads are still at {a:.0} degrees (early, or in the shade) would widen it downwards"
            );
        }
        if b > hi {
            s += &format!(
                "; a rotation with the heads at {b:.0} degrees (in the sun) would widen it upwards"
            );
        }
    }
    s
}

/// A temperature range in words.
fn range_words(r: Option<(f64, f64)>) -> String {
    match r {
        Some((a, b)) => format!("{a:.1} to {b:.1} degrees C"),
        None => "no recorded temperature".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_starts_are_searched_together_to_where_both_fit_best() {
        // Two starts that trade with each other (one set of terms for both logs: correlated
        // by 0.3 here, about as the measured instrument moved them), the grid's
        // choice of each with the other where it stood as the place to begin.
        let residual = |best: (f64, f64)| {
            move |c: &Cores| -> Result<f64, SolveError> {
                let (a, b) = (c.flight_start - best.0, c.ground_start - best.1);
                Ok(1e4 + a * a + b * b + 0.6 * a * b)
            }
        };
        let begun = Cores {
            lags: [150.0; 4],
            flight_start: 0.835,
            ground_start: 0.831,
        };
        let near = |c: &Cores, best: (f64, f64)| {
            (c.flight_start - best.0).abs() < 2.0 * START_TOLERANCE
                && (c.ground_start - best.1).abs() < 2.0 * START_TOLERANCE
        };
        // (The first least is where one pass over each start, as the grid makes, is 0.036
        // off: only sweeps again reach it.)
        for best in [(0.787, 0.952), (1.3, 0.2)] {
            let c = converged_starts(begun.clone(), &[false, true], &residual(best)).unwrap();
            assert!(near(&c, best), "{best:?}: {c:?}");
            assert_eq!(c.lags, begun.lags);
        }
        // A residual that fails (infinite) away from where the starts stand, or everywhere:
        // they stay.
        let failing = |c: &Cores| -> Result<f64, SolveError> {
            Ok(if c.flight_start == 0.835 && c.ground_start == 0.831 {
                1.0
            } else {
                f64::INFINITY
            })
        };
        let c = converged_starts(begun.clone(), &[false, true], &failing).unwrap();
        assert_eq!((c.flight_start, c.ground_start), (0.835, 0.831));
        let c = converged_starts(begun.clone(), &[false, true], &|_: &Cores| Ok(f64::NAN)).unwrap();
        assert_eq!((c.flight_start, c.ground_start), (0.835, 0.831));
        // A least beyond what a core can be: at the largest start. Without a ground rotation
        // only the flight's start moves.
        let c = converged_starts(begun.clone(), &[false, true], &residual((2.5, 0.5))).unwrap();
        assert!(c.flight_start > START_MAX - 2.0 * START_TOLERANCE, "{c:?}");
        let c = converged_starts(begun.clone(), &[false], &residual((0.6, 0.2))).unwrap();
        assert!((c.flight_start - 0.6).abs() > 0.01 && c.ground_start == begun.ground_start);
        let along = |c: &Cores| residual((0.6, 0.2))(c).unwrap();
        let mut better = begun.clone();
        better.flight_start = c.flight_start + 0.01;
        assert!(along(&c) <= along(&better));
        better.flight_start = c.flight_start - 0.01;
        assert!(along(&c) <= along(&better));
    }

    #[test]
    fn no_lag_is_taken_that_the_logs_cannot_tell_from_none() {
        // Residuals over the grid, relative to the best, as measured: seed 2 of cores without
        // a lag (the best at 90 s, lag 0 8.5e-5 above it), seed 7 of cores 150 s behind.
        let of = |rel: [f64; 9]| lag_of(&rel.map(|r| 1e4 * (1.0 + r)));
        let none = [
            8.5e-5, 1.2e-4, 3.3e-5, 0.0, 7.4e-5, 3.8e-4, 9.3e-4, 2.5e-3, 4.5e-3,
        ];
        assert_eq!(of(none), 0.0);
        let lagged = [
            2.25e-2, 1.35e-2, 5.08e-3, 1.71e-3, 3.17e-4, 0.0, 6.58e-4, 4.2e-3, 1.09e-2,
        ];
        let lag = of(lagged);
        assert_eq!(
            lag,
            best_of(&LAG_CANDIDATES_S, &lagged.map(|r| 1e4 * (1.0 + r)))
        );
        assert!(lag > 120.0 && lag < 180.0, "{lag}");
        // Just beyond the indifference: the best, refined.
        let mut told = none;
        told[0] = 1.1 * LAG_INDIFFERENCE;
        assert!((of(told) - 90.0).abs() < 30.0, "{}", of(told));
    }

    #[test]
    fn the_offset_changes_curvature_is_the_most_a_slope_between_the_logs_misses() {
        // Offsets curving by c T^2, their terms the curve's slope at some t between the logs
        // (where the within-log changes put it), the ground's offset carried from the
        // flight's along that slope: the change takes the miss at the ground, most with t at
        // the flight's temperature, none with t in the middle.
        let (c, t_f, t_g) = (0.0007, 3.5, 20.0);
        let curve = |t: f64| c * t * t;
        let miss = |t: f64| curve(t_g) - (curve(t_f) + 2.0 * c * t * (t_g - t_f));
        let most = (0..=100)
            .map(|k| miss(t_f + (t_g - t_f) * f64::from(k) / 100.0).abs())
            .fold(0.0, f64::max);
        let got = change_curvature_sigma(c, t_f, t_g);
        assert!(
            (got - std::f64::consts::SQRT_2 * most).abs() <= 1e-12,
            "{got} {most}"
        );
        assert!((miss(t_f) - most).abs() <= 1e-12 && miss(0.5 * (t_f + t_g)).abs() <= 1e-12);
        assert!((change_curvature_sigma(c, t_g, t_f) - got).abs() <= 1e-12);
    }

    #[test]
    fn the_curvature_sigma_is_what_the_secant_between_the_logs_misses() {
        // Each of the two heads' axis curves by c T^2 (c one sigma); linear terms through the
        // flight's and the ground's temperature are the secant, and the component carries
        // the difference of the two heads' misses: sqrt(2) c |miss| for independent heads.
        let (c, t_f, t_g) = (0.0007, 3.5, 20.0);
        let curve = |t: f64| c * t * t;
        let secant = |t: f64| curve(t_f) + (curve(t_g) - curve(t_f)) / (t_g - t_f) * (t - t_f);
        for at in [-5.0, 3.5, 8.0, 11.75, 15.0, 20.0, 30.0] {
            let miss = curve(at) - secant(at);
            let want = std::f64::consts::SQRT_2 * miss.abs();
            let got = curvature_sigma(c, t_f, t_g, at);
            assert!((got - want).abs() <= 1e-12, "{at}: {got} {want}");
            // The same whatever the temperature it is counted from.
            assert!((curvature_sigma(c, t_f - 7.0, t_g - 7.0, at - 7.0) - got).abs() <= 1e-12);
        }
        // The middle is where the survey pays most between the logs: at 11.75 degrees, 0.07
        // nT a pair, 0.67 nT/m over 0.1 m.
        let middle = curvature_sigma(c, t_f, t_g, 11.75) / 0.1;
        assert!((middle - 0.674).abs() < 1e-3, "{middle}");
    }

    /// A log of ten minutes of housekeeping only, once a second: `head(h, t)` each head's.
    fn heads_log(name: &str, head: impl Fn(usize, f64) -> f64) -> Log {
        let records: Vec<(f64, [f64; 4])> = (0..600)
            .map(|k| (k as f64, std::array::from_fn(|h| head(h, k as f64))))
            .collect();
        let t_s: Vec<f64> = (0..600).map(|k| k as f64).collect();
        Log {
            source: name.into(),
            temperature: Some(crate::log::HeadTemperatures::new(records, &t_s)),
            t_s,
            ..Log::default()
        }
    }

    #[test]
    fn a_head_that_moved_apart_from_the_others_between_the_logs_is_said() {
        // Noise enough that no reading repeats for long; head 1 two degrees warmer throughout.
        let noise = |h: usize, t: f64| 0.01 * (((t as usize) * 7 + h * 3) % 5) as f64;
        let warm = |h: usize| if h == 1 { 2.0 } else { 0.2 * h as f64 };
        let flight = heads_log("f.mcap", |h, t| 5.0 + warm(h) + noise(h, t));
        let ground = heads_log("g.mcap", |h, t| 20.0 + 0.01 * t + warm(h) + noise(h, t));
        assert!(
            heads_moved_apart(&flight, &ground).is_none(),
            "a constant difference"
        );
        assert!(frozen_heads(&flight).is_empty());
        // Head 0 reads 10 degrees high in the flight alone.
        let off = heads_log("f.mcap", |h, t| {
            5.0 + warm(h) + noise(h, t) + if h == 0 { 10.0 } else { 0.0 }
        });
        let why = heads_moved_apart(&off, &ground).expect("said").to_string();
        assert!(
            why.starts_with("head 0's temperature sensor stood +9.0 degrees from the other three heads' mean in f.mcap and -1.0 in g.mcap: heads mounted together seldom move 10.0 degrees apart"),
            "{why}"
        );
    }

    #[test]
    fn four_sensors_that_stop_at_once_each_at_its_own_value_are_said() {
        let live = |h: usize, t: f64| {
            20.0 + 0.1 * h as f64 + 0.01 * (((t as usize) * 7 + h * 3) % 5) as f64
        };
        let stuck = heads_log("g.mcap", |h, t| live(h, t.min(300.0)));
        let said: Vec<String> = frozen_heads(&stuck).iter().map(|w| w.to_string()).collect();
        assert_eq!(said.len(), 4, "{said:?}");
        assert!(
            said[1].starts_with("head 1's temperature sensor in g.mcap read 20.1"),
            "{}",
            said[1]
        );
    }

    #[test]
    fn a_sensor_that_reads_one_value_for_minutes_is_said() {
        let ground = heads_log("g.mcap", |h, t| {
            if h == 2 && t >= 300.0 {
                21.5
            } else {
                20.0 + 0.005 * t + 0.01 * (((t as usize) * 7 + h * 3) % 5) as f64
            }
        });
        let said: Vec<String> = frozen_heads(&ground)
            .iter()
            .map(|w| w.to_string())
            .collect();
        assert_eq!(said.len(), 1, "{said:?}");
        assert!(
            said[0].starts_with("head 2's temperature sensor in g.mcap read 21.50 degrees C to the last digit for 299 s from 300.0 s, where a working sensor's reading changes"),
            "{}",
            said[0]
        );
        // A steady instrument's sensors at a tenth of a degree hold their values for minutes:
        // no sign of a stopped one.
        let steady = heads_log("s.mcap", |h, t| {
            (10.0 * (18.0 + 0.1 * h as f64 + 0.0004 * t)).round() / 10.0
        });
        assert!(frozen_heads(&steady).is_empty());
    }

    #[test]
    fn a_term_no_fluxgate_has_is_named_and_one_within_its_prior_is_not() {
        let settings = Settings::default();
        let mut heads: Vec<HeadTerms> = (0..4)
            .map(|head| HeadTerms {
                head,
                scale_per_c: [20e-6, -30e-6, 10e-6],
                scale_per_c_sigma: [5e-6; 3],
                offset_nt_per_c: [0.2, -0.3, 0.1],
                offset_nt_per_c_sigma: [0.05; 3],
            })
            .collect();
        // Within 2 of the datasheet's sigmas (15 ppm, 0.15 nT): a fluxgate's.
        assert_eq!(beyond_any_fluxgate(&heads, &settings), None);
        heads[2].scale_per_c[1] = 300e-6;
        heads[3].offset_nt_per_c[0] = -1.8;
        let why = beyond_any_fluxgate(&heads, &settings).expect("named");
        assert!(
            why.starts_with("head 2's scale term on y came out +300 ppm per degree, 20 times the datasheet's sigma (15 ppm, --temp-scale-sd-ppm)"),
            "{why}"
        );
        assert!(why.contains("do not describe the instrument"), "{why}");
        // A wider datasheet accepts it.
        let wide = Settings {
            scale_per_c_sd: 50e-6,
            offset_nt_per_c_sd: 0.3,
            ..Settings::default()
        };
        assert_eq!(beyond_any_fluxgate(&heads, &wide), None);
        // So does a chamber that measured them so: the distance is from its measurement.
        let sheet = |h: &HeadTerms| measured::MeasuredHead {
            terms: HeadTerms {
                scale_per_c_sigma: [2e-6; 3],
                offset_nt_per_c_sigma: [0.02; 3],
                ..h.clone()
            },
            core_lag_s: None,
        };
        let chamber = Settings {
            measured_heads: Some(heads.iter().map(sheet).collect()),
            ..Settings::default()
        };
        assert_eq!(beyond_any_fluxgate(&heads, &chamber), None);
        assert_eq!(far_from_the_sheet(&heads, &chamber), None);
        // Off the sheet by more than 6 of its sigmas: the sheet is not of these heads.
        heads[3].offset_nt_per_c[2] += 0.16;
        let why = far_from_the_sheet(&heads, &chamber).expect("named");
        assert!(
            why.starts_with("head 3's offset term on z came out +0.260 nT per degree where the head-terms file gives +0.100 +- 0.020, 8 of its sigmas away: the logs say the file is not of these heads"),
            "{why}"
        );
        assert_eq!(far_from_the_sheet(&heads, &Settings::default()), None);
        heads[1].scale_per_c[0] += 200e-6;
        let why = beyond_any_fluxgate(&heads, &chamber).expect("named");
        assert!(
            why.contains("13 times the datasheet's sigma (15 ppm, --temp-scale-sd-ppm) from the head-terms file's +20:"),
            "{why}"
        );
    }

    #[test]
    fn the_survey_sigma_is_the_offset_row_and_terms_covariance_through_one_degree_of_each_head() {
        // Two flight samples; the x pair (heads 0 and 2), no derivative terms.
        let b_nt: Vec<crate::geometry::Fluxgates> = vec![
            [[20_000.0, 0.0, 50_000.0]; 4],
            [[-20_000.0, 10_000.0, 50_000.0]; 4],
        ];
        let log = Log {
            t_s: vec![0.0, 0.025],
            b_nt,
            segments: std::iter::once(0..2).collect(),
            sample_rate_hz: 40.0,
            ..Log::default()
        };
        let layout = Layout { h: 0 };
        let rows_m = [[0.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let model = Model {
            orders: [0; 3],
            temperature: true,
            ground: false,
            flight: true,
            rows: rows_m,
        };
        let len = model.len();
        let mut f = Fitted {
            model: model.clone(),
            x: DVector::zeros(len),
            normal: Normal::new(len),
            priors: Normal::new(len),
        };
        let pair = Pair {
            baseline: Baseline::X,
            pair: (0, 2),
            baseline_m: 0.1,
            shift_n: [0.0; 3],
            shift_m: [1000.0, 0.0, 0.0],
            reference_c: 10.0,
            frame_map: Matrix3::identity(),
        };
        let flight = LogRows::new(Which::Flight, &log, 0, &|_| true, None, 20.0, &|_| None);
        // Independent terms: each head's scale terms 1e-5 per degree, offsets 0.1 nT.
        let tp = model.thermal().unwrap();
        // The terms fitted (for the warming's figure): 10 and 20 ppm, 0.1 and 0.05 nT per degree.
        f.x[tp.k_n] = 1e-5;
        f.x[tp.k_on] = 0.1;
        f.x[tp.k_m] = 2e-5;
        f.x[tp.k_om] = 0.05;
        let lags = [100.0, 0.0, 200.0, 0.0];
        let mut cov = DMatrix::zeros(len, len);
        for a in 0..3 {
            cov[(tp.k_n + a, tp.k_n + a)] = 1e-10;
            cov[(tp.k_m + a, tp.k_m + a)] = 1e-10;
            cov[(tp.k_on + a, tp.k_on + a)] = 0.01;
            cov[(tp.k_om + a, tp.k_om + a)] = 0.01;
        }
        // gxx's offset (0.3 nT) and its row's x term (1e-6), each covarying with a term: the
        // offset with head n's offset term, the row with head m's x scale term.
        let p = model.named(0);
        cov[(p.c0, p.c0)] = 0.09;
        cov[(p.c0, tp.k_on)] = -0.02;
        cov[(tp.k_on, p.c0)] = -0.02;
        cov[(p.row, p.row)] = 1e-12;
        cov[(p.row, tp.k_m)] = 3e-12;
        cov[(tp.k_m, p.row)] = 3e-12;
        let (tau, sd_d) = (3.0, 0.2);
        let s = survey_sigmas(&f, &cov, &pair, &layout, &flight, tau, sd_d, lags);
        // Component gxx (u = 0): the offset, the row's x term times head m's shifted x
        // reading `s`, and per degree of head n `k_n[0] T_n[0] + k_on[0]`, of head m `-(0.5
        // k_m[0] s) - k_om[0]`, averaged over the two samples' variances.
        let mut at = 0.0;
        let mut split = 0.0;
        let mut warming = 0.0;
        for t in [20_000.0f64, -20_000.0] {
            let s = t - 1000.0;
            let n = 1e-10 * t * t + 0.01;
            let m = 0.25 * 1e-10 * s * s + 0.01;
            let own = 0.09 + 1e-12 * s * s + 2.0 * tau * -0.02;
            let row_with_k_m = 2.0 * s * (-0.5 * s * tau) * 3e-12;
            at += (n + m) * tau * tau + own + row_with_k_m;
            split += (n + m) * sd_d * sd_d;
            // At a degree an hour each head's terms act `lag / 3600` degrees ahead.
            let ahead = (1e-5 * t + 0.1) * 100.0 + (-0.5 * 2e-5 * s - 0.05) * 200.0;
            warming += (ahead / 3600.0).powi(2);
        }
        let (got_at, got_split, got_warming) = s[0].unwrap();
        let want_warming = (warming / 2.0).sqrt() / 0.1;
        assert!(
            (got_warming - want_warming).abs() < 1e-9 * want_warming,
            "{got_warming} {want_warming}"
        );
        let want_at = (at / 2.0).sqrt() / 0.1;
        let want_split = (split / 2.0).sqrt() / 0.1;
        assert!(
            (got_at - want_at).abs() < 1e-9 * want_at,
            "{got_at} {want_at}"
        );
        assert!(
            (got_split - want_split).abs() < 1e-9 * want_split,
            "{got_split} {want_split}"
        );
        // Without terms, no figure.
        let plain = Fitted {
            model: Model {
                temperature: false,
                ..model
            },
            ..f
        };
        assert_eq!(
            survey_sigmas(&plain, &cov, &pair, &layout, &flight, tau, sd_d, lags),
            [None; 3]
        );
    }
}
