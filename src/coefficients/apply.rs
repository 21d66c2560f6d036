//! The correction formula of SPEC.md section 4, the only place it is written: batch reports,
//! stage 2, `apply` and the GUI all call [`Corrector`]. With a version 2 file each fluxgate's
//! terms move with its head's temperature ([`Temperatures`] says where those come from).

use super::savgol::{SavgolError, SavitzkyGolay};
use super::{CoefficientFile, Components};
use crate::geometry::{self, Component, Fluxgates};
use crate::log::Log;

/// Applies a coefficient file to raw fluxgate samples.
#[derive(Debug, Clone)]
pub struct Corrector {
    components: Components,
    filter: SavitzkyGolay,
    /// Highest derivative order each fluxgate needs, and over all.
    orders: [usize; 4],
    max_order: usize,
    /// The reference temperature of a version 2 file's terms, degrees Celsius: then every
    /// component needs its two heads' temperatures.
    reference_c: Option<f64>,
}

/// Where the heads' temperatures at the samples come from, for a file with temperature terms.
#[derive(Debug, Clone, Copy)]
pub enum Temperatures<'a> {
    /// The log's own (SPEC.md section 2); none when it has no temperature.
    OfLog,
    /// Given per sample of the log (the solver's estimate of the cores').
    PerSample(&'a [[f64; 4]]),
    /// One temperature for every head and sample (the operator's assumption).
    Assumed(f64),
}

/// Why a log cannot be corrected with a file's temperature terms.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TemperatureError {
    /// A version 2 file on a log without head temperatures.
    #[error(
        "the coefficient file's terms move with the heads' temperatures (version 2) but {log} has no head temperature reading within {} s of a fluxgate sample (none on a {topic} topic or in temp0_C..temp3_C columns, or none at the samples' times); give {option} T to take one temperature, degrees C, for every head",
        crate::log::temperature::MAX_GAP_S
    )]
    Missing {
        log: String,
        topic: &'static str,
        option: &'static str,
    },
    /// An assumed temperature that is not one.
    #[error("{option} must be a temperature between {} and {} degrees C, got {}", crate::log::temperature::READING_RANGE_C.start(), crate::log::temperature::READING_RANGE_C.end(), crate::decimal::given(*value))]
    Assumed { option: &'static str, value: f64 },
}

/// What a survey's head temperatures say against a file's calibrated range.
#[derive(Debug, Clone, Default)]
pub struct SurveyTemperatures {
    /// The lowest and highest head temperature of the log (or the assumed one), degrees C.
    pub range_c: Option<(f64, f64)>,
    /// Samples of which some head has no temperature (those components get no value).
    pub samples_without: usize,
    /// Samples looked at.
    pub samples: usize,
    /// Samples where an assumed temperature replaced the own readings of some head or all, and
    /// the option that assumed it.
    pub overridden: usize,
    pub option: Option<&'static str>,
    /// A temperature was assumed for a file without temperature terms (it changes nothing).
    pub assumed_unused: bool,
}

/// The heads' temperatures `log` is corrected at with `file`: its own, or `assume_c` for every
/// head (the command line's `option`); an error for a version 2 file on a log without them.
/// What they say is taken over the samples `within` (a streamed piece's own).
pub fn survey_temperatures<'a>(
    file: &CoefficientFile,
    log: &'a Log,
    assume_c: Option<f64>,
    option: &'static str,
    within: std::ops::Range<usize>,
) -> Result<(Temperatures<'a>, SurveyTemperatures), TemperatureError> {
    let mut out = SurveyTemperatures {
        samples: within.len(),
        ..SurveyTemperatures::default()
    };
    if file.temperature.is_none() {
        out.assumed_unused = assume_c.is_some();
        out.option = assume_c.map(|_| option);
        return Ok((Temperatures::OfLog, out));
    }
    let temps = match (assume_c, &log.temperature) {
        (Some(c), own) => {
            if !crate::log::temperature::READING_RANGE_C.contains(&c) {
                return Err(TemperatureError::Assumed { option, value: c });
            }
            out.range_c = Some((c, c));
            out.option = Some(option);
            out.overridden = own.as_ref().map_or(0, |t| {
                t.at_sample[within.clone()]
                    .iter()
                    .filter(|r| r.iter().any(|v| v.is_finite()))
                    .count()
            });
            Temperatures::Assumed(c)
        }
        (None, Some(t)) => {
            out.range_c = t.range_c(Some(&|i| within.contains(&i)));
            out.samples_without = t.at_sample[within.clone()]
                .iter()
                .filter(|r| r.iter().any(|v| !v.is_finite()))
                .count();
            Temperatures::OfLog
        }
        (None, None) => {
            return Err(TemperatureError::Missing {
                log: log.source.display().to_string(),
                topic: crate::log::TOPIC_TEMPERATURE,
                option,
            });
        }
    };
    Ok((temps, out))
}

impl SurveyTemperatures {
    /// Adds what the next piece of the same log says.
    pub fn add(&mut self, next: &SurveyTemperatures) {
        self.range_c = match (self.range_c, next.range_c) {
            (Some((a, b)), Some((c, d))) => Some((a.min(c), b.max(d))),
            (a, b) => a.or(b),
        };
        self.samples_without += next.samples_without;
        self.samples += next.samples;
        self.overridden += next.overridden;
        self.option = self.option.or(next.option);
        self.assumed_unused |= next.assumed_unused;
    }

    /// What the user should know of the log `source` against `file`, in words: where the
    /// survey leaves the calibrated range by more than [`super::OUTSIDE_CALIBRATED_C`] (SPEC.md
    /// section 4) and how many samples lack a head's temperature.
    pub fn warnings(&self, file: &CoefficientFile, source: &std::path::Path) -> Vec<String> {
        let mut out = Vec::new();
        let Some(cal) = &file.temperature else {
            if self.assumed_unused {
                out.push(format!(
                    "the coefficient file has no temperature terms (version {}): {} changes nothing",
                    file.version,
                    self.option.unwrap_or("the assumed temperature")
                ));
            }
            return out;
        };
        let [lo, hi] = cal.calibrated_c;
        // (A file another tool wrote: gradcal's reference is the logs' mean temperature.)
        let reference = cal.reference_c;
        let off = (lo - reference).max(reference - hi);
        if off > super::OUTSIDE_CALIBRATED_C {
            out.push(format!(
                "the coefficient file's reference temperature, {reference:.1} degrees C, is {off:.1} degrees outside what its calibration saw ({lo:.1} to {hi:.1}): its static coefficients and offsets are said to hold where no log measured them; check the tool that wrote it"
            ));
        }
        if let Some((a, b)) = self.range_c {
            let beyond = (lo - a).max(b - hi);
            if beyond > super::OUTSIDE_CALIBRATED_C {
                out.push(format!(
                    "the heads are at {a:.1} to {b:.1} degrees C in {} but the calibration saw {lo:.1} to {hi:.1}: up to {beyond:.1} degrees beyond it the temperature terms are extrapolated; calibrate nearer the survey's temperature",
                    source.display()
                ));
            }
        }
        if self.overridden > 0 {
            out.push(format!(
                "{} has its heads' own temperatures (of some heads or all) at {} of its {} samples, and {} replaced them with one for every head: the terms take that one, not what the sensors read",
                source.display(),
                self.overridden,
                self.samples,
                self.option.unwrap_or("the assumed temperature"),
            ));
        }
        if self.samples_without > 0 {
            out.push(format!(
                "{} of {} samples of {} have no temperature for some head (none within {} s): the components of that head get no value there",
                self.samples_without,
                self.samples,
                source.display(),
                crate::log::temperature::MAX_GAP_S
            ));
        }
        out
    }
}

/// The span over which [`Warming`] takes the heads' rate of change, s: a couple of the cores'
/// lags, and long enough that the sensors' noise (0.02 degrees a reading) moves a slope fitted
/// over it by a few hundredths of a degree an hour.
pub const WARMING_WINDOW_S: f64 = 300.0;

/// A survey's heads warming or cooling faster than this share of a component's noise in what
/// the file says that costs is told ([`Warming::warning`]).
const WARMING_NOISE_SHARE: f64 = 0.5;

/// How fast a survey's heads warm or cool, from their records as they come (over the pieces of
/// a streamed log, each record once): the steepest least-squares slope of the four heads' mean
/// over any [`WARMING_WINDOW_S`], degrees an hour. SPEC 4's formula takes the sensors'
/// temperature while each core lags its sensor, so the file's
/// `survey_warming_nt_m_per_c_per_h` times this is what the survey gets wrong there.
#[derive(Debug, Clone, Default)]
pub struct Warming {
    /// The records of the last window: time, s, and the heads' mean, degrees.
    window: std::collections::VecDeque<(f64, f64)>,
    first_t: Option<f64>,
    last_t: Option<f64>,
    /// The steepest slope, degrees an hour (signed), and when its window ended, s after the
    /// log's first complete head record (not its first sample).
    pub steepest: Option<(f64, f64)>,
}

impl Warming {
    /// Takes the records of `log` (a piece of the survey) not seen before.
    pub fn add(&mut self, log: &Log) {
        if let Some(t) = &log.temperature {
            self.add_records(&t.records);
        }
    }

    /// Takes the housekeeping records (time, s; each head's temperature) later than the last
    /// taken; a record without every head's reading is left out.
    pub fn add_records(&mut self, records: &[(f64, [f64; 4])]) {
        for &(ts, r) in records {
            if !ts.is_finite()
                || self.last_t.is_some_and(|last| ts <= last)
                || !r.iter().all(|v| v.is_finite())
            {
                continue;
            }
            self.last_t = Some(ts);
            let first = *self.first_t.get_or_insert(ts);
            self.window
                .push_back((ts - first, r.iter().sum::<f64>() / 4.0));
            let now = ts - first;
            while self
                .window
                .front()
                .is_some_and(|&(t0, _)| now - t0 > WARMING_WINDOW_S)
            {
                self.window.pop_front();
            }
            let span = now - self.window.front().map_or(now, |w| w.0);
            if span < 0.9 * WARMING_WINDOW_S || self.window.len() < 10 {
                continue;
            }
            let n = self.window.len() as f64;
            let (mt, my) = self
                .window
                .iter()
                .fold((0.0, 0.0), |(a, b), &(t, y)| (a + t / n, b + y / n));
            let (sty, stt) = self.window.iter().fold((0.0, 0.0), |(a, b), &(t, y)| {
                (a + (t - mt) * (y - my), b + (t - mt) * (t - mt))
            });
            let slope = sty / stt * 3600.0;
            if slope.is_finite() && self.steepest.is_none_or(|(s, _)| slope.abs() > s.abs()) {
                self.steepest = Some((slope, now));
            }
        }
    }

    /// What the user should know of the survey `source`'s warming against `file`: where the
    /// file's own figure (`quality.joint.components[].survey_warming_nt_m_per_c_per_h`) at the
    /// steepest rate comes to more than half a component's noise (`quality.stage1`), the rate,
    /// when, and what it costs. Nothing for a file without those figures.
    pub fn warning(&self, file: &CoefficientFile, source: &std::path::Path) -> Option<String> {
        let (rate, at) = self.steepest?;
        let q = file.quality.as_ref()?;
        let number = |v: Option<&serde_json::Value>| {
            v.and_then(serde_json::Value::as_f64)
                .filter(|x| x.is_finite() && *x >= 0.0)
        };
        let of = |section: &str, name: &str, key: &str| {
            q.get(section)?
                .get("components")?
                .as_array()?
                .iter()
                .find(|c| c.get("component").and_then(serde_json::Value::as_str) == Some(name))
                .and_then(|c| number(c.get(key)))
        };
        let costs: Vec<(&str, f64, f64)> = Component::ALL
            .iter()
            .filter_map(|c| {
                let name = c.name();
                // (No calibration gives a thousand nT/m per degree an hour.)
                let per =
                    of("joint", name, "survey_warming_nt_m_per_c_per_h").filter(|p| *p < 1e3)?;
                let noise = of("stage1", name, "noise_nt_m").filter(|n| *n > 0.0)?;
                Some((name, per * rate.abs(), noise))
            })
            .collect();
        let (worst, cost, noise) = costs
            .iter()
            .copied()
            .max_by(|a, b| (a.1 / a.2).total_cmp(&(b.1 / b.2)))?;
        if cost <= WARMING_NOISE_SHARE * noise {
            return None;
        }
        let all: Vec<String> = costs
            .iter()
            .map(|(name, cost, _)| format!("{name} {cost:.2}"))
            .collect();
        Some(format!(
            "the heads {} at up to {:.1} degrees an hour in {} (over the {:.0} minutes to minute {:.0}): SPEC 4's formula takes the sensors' temperature while each core lags its sensor, so there {worst} is off by about {cost:.2} nT/m, {:.1} times its noise (nT/m: {}; the file's survey_warming_nt_m_per_c_per_h times the rate): let the heads settle before the survey, or leave those minutes out",
            if rate > 0.0 { "warmed" } else { "cooled" },
            rate.abs(),
            source.display(),
            WARMING_WINDOW_S / 60.0,
            at / 60.0,
            cost / noise,
            all.join(", ")
        ))
    }
}

impl Temperatures<'_> {
    /// The heads' temperatures at sample `i` of `log`.
    pub fn at(&self, log: &Log, i: usize) -> Option<[f64; 4]> {
        match self {
            Temperatures::OfLog => log.temperature.as_ref().map(|t| t.at_sample[i]),
            Temperatures::PerSample(t) => t.get(i).copied(),
            Temperatures::Assumed(c) => Some([*c; 4]),
        }
    }
}

/// Corrected components of a log: only samples at least `margin` from a segment end.
#[derive(Debug, Clone, Default)]
pub struct Corrected {
    /// Index of each corrected sample in the log.
    pub index: Vec<usize>,
    pub t_s: Vec<f64>,
    /// The six components, nT/m, in [`Component::ALL`] order.
    pub g: Vec<[f64; 6]>,
}

impl Corrected {
    /// `C_T` of every corrected sample, nT/m.
    pub fn ct(&self) -> Vec<f64> {
        self.g.iter().map(geometry::ct).collect()
    }
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Corrector {
    /// Builds the derivative filter the file names. The file is assumed validated.
    pub fn new(file: &CoefficientFile) -> Result<Corrector, SavgolError> {
        let mut orders = [0; 4];
        for c in Component::ALL {
            let e = file.components.get(c);
            let (n, m) = c.pair();
            orders[n] = orders[n].max(e.n.derivatives.len());
            orders[m] = orders[m].max(e.m.derivatives.len());
        }
        Ok(Corrector {
            orders,
            max_order: orders.into_iter().max().unwrap_or(0),
            reference_c: file.temperature.as_ref().map(|t| t.reference_c),
            components: file.components.clone(),
            filter: SavitzkyGolay::new(
                file.derivative.window,
                file.derivative.polyorder,
                file.sample_rate_hz,
            )?,
        })
    }

    /// Samples at each end of a segment that get no corrected value.
    pub fn margin(&self) -> usize {
        self.filter.half()
    }

    /// Samples of context a streamed log's pieces need around their own for this correction:
    /// the derivative filter's and the glitch check's ([`crate::log::stream`]).
    pub fn stream_context(&self) -> usize {
        self.margin() + crate::log::glitch::CONTEXT
    }

    /// Whether the file's terms need the heads' temperatures (a version 2 file).
    pub fn needs_temperature(&self) -> bool {
        self.reference_c.is_some()
    }

    /// SPEC.md section 4 before `scale`, for one component at one sample, with `derivative(i, j)`
    /// the j-th time derivative of fluxgate i's three axes there and `temp_c` the heads'
    /// temperatures (NaN when a file with temperature terms has none for a head it needs).
    fn formula(
        &self,
        c: Component,
        b: &Fluxgates,
        temp_c: Option<&[f64; 4]>,
        derivative: impl Fn(usize, usize) -> [f64; 3],
    ) -> f64 {
        let e = self.components.get(c);
        let (n, m) = c.pair();
        let mut v = e.offset_nt;
        for (i, row, sign) in [(n, &e.n, 1.0), (m, &e.m, -1.0)] {
            let mut s = row.static_row;
            let mut offset = 0.0;
            if let Some(reference) = self.reference_c {
                let d = temp_c.map_or(f64::NAN, |t| t[i] - reference);
                if !d.is_finite() {
                    return f64::NAN;
                }
                for (a, per_c) in row.static_per_c.unwrap_or_default().iter().enumerate() {
                    s[a] += per_c * d;
                }
                offset = row.offset_nt_per_c.unwrap_or(0.0) * d;
            }
            v += sign * (dot(&s, &b[i]) + offset);
        }
        for (j, row) in e.n.derivatives.iter().enumerate() {
            v += dot(row, &derivative(n, j + 1));
        }
        for (j, row) in e.m.derivatives.iter().enumerate() {
            v -= dot(row, &derivative(m, j + 1));
        }
        v / e.baseline_m
    }

    /// The component before its `scale`: what stage 1 alone gives (`g_mid`).
    pub fn unscaled(
        &self,
        c: Component,
        segment: &[Fluxgates],
        k: usize,
        temp_c: Option<&[f64; 4]>,
    ) -> f64 {
        self.formula(c, &segment[k], temp_c, |i, j| {
            self.filter.derivative(segment, i, j, k)
        })
    }

    /// All six corrected components at sample `k` of `segment`, with the heads' temperatures
    /// there (a component that needs one that is missing is NaN).
    pub fn components(
        &self,
        segment: &[Fluxgates],
        k: usize,
        temp_c: Option<&[f64; 4]>,
    ) -> [f64; 6] {
        self.scaled(&self.unscaled_components(segment, k, temp_c))
    }

    /// Applies each component's `scale` to stage-1 components (`g_mid`).
    pub fn scaled(&self, g_mid: &[f64; 6]) -> [f64; 6] {
        Component::ALL.map(|c| self.components.get(c).scale * g_mid[c.index()])
    }

    /// All six before their scales (`g_mid`). Each fluxgate's derivatives are computed once
    /// for the components that share it.
    pub fn unscaled_components(
        &self,
        segment: &[Fluxgates],
        k: usize,
        temp_c: Option<&[f64; 4]>,
    ) -> [f64; 6] {
        const CACHED: usize = 4;
        if self.max_order > CACHED {
            return Component::ALL.map(|c| self.unscaled(c, segment, k, temp_c));
        }
        let mut d = [[[0.0; 3]; CACHED]; 4];
        for (i, orders) in d.iter_mut().enumerate() {
            for (j, slot) in orders.iter_mut().enumerate().take(self.orders[i]) {
                *slot = self.filter.derivative(segment, i, j + 1, k);
            }
        }
        Component::ALL.map(|c| self.formula(c, &segment[k], temp_c, |i, j| d[i][j - 1]))
    }

    /// Corrects every sample of `log` that has a value in some component (those `selected`
    /// keeps, when given); a component without one (a head's temperature missing) is NaN.
    pub fn correct(
        &self,
        log: &Log,
        temperatures: Temperatures,
        selected: Option<&(dyn Fn(usize) -> bool + Sync)>,
    ) -> Corrected {
        self.fold_rows(
            log,
            temperatures,
            selected,
            false,
            Corrected::default,
            |out, i, g| {
                out.index.push(i);
                out.t_s.push(log.t_s[i]);
                out.g.push(g);
            },
            |a, b| {
                a.index.extend(b.index);
                a.t_s.extend(b.t_s);
                a.g.extend(b.g);
            },
        )
    }

    /// Folds the corrected components of every sample where all six have a value, in log
    /// order, on two threads: each half starts from `init()`, `step(acc, index, g)` takes one
    /// sample, and `merge(first, second)` joins the halves.
    pub fn fold<A: Send>(
        &self,
        log: &Log,
        temperatures: Temperatures,
        selected: Option<&(dyn Fn(usize) -> bool + Sync)>,
        init: impl Fn() -> A + Sync,
        step: impl Fn(&mut A, usize, [f64; 6]) + Sync,
        merge: impl FnOnce(&mut A, A),
    ) -> A {
        self.fold_rows(log, temperatures, selected, true, init, step, merge)
    }

    /// [`Corrector::fold`], with the rows of which only some components have a value too
    /// unless `complete_only`.
    #[allow(clippy::too_many_arguments)]
    fn fold_rows<A: Send>(
        &self,
        log: &Log,
        temperatures: Temperatures,
        selected: Option<&(dyn Fn(usize) -> bool + Sync)>,
        complete_only: bool,
        init: impl Fn() -> A + Sync,
        step: impl Fn(&mut A, usize, [f64; 6]) + Sync,
        merge: impl FnOnce(&mut A, A),
    ) -> A {
        type Run = (std::ops::Range<usize>, std::ops::Range<usize>);
        let half = self.margin();
        // Every sample that gets a value, as (segment, k) runs, split into two equal halves.
        let runs: Vec<Run> = log
            .segments
            .iter()
            .filter(|seg| seg.len() > 2 * half)
            .map(|seg| (seg.clone(), half..seg.len() - half))
            .collect();
        let total: usize = runs.iter().map(|(_, k)| k.len()).sum();
        let mut parts: [Vec<Run>; 2] = Default::default();
        let mut seen = 0;
        for (seg, ks) in runs {
            let cut = (total / 2).saturating_sub(seen).min(ks.len());
            seen += ks.len();
            if cut > 0 {
                parts[0].push((seg.clone(), ks.start..ks.start + cut));
            }
            if cut < ks.len() {
                parts[1].push((seg, ks.start + cut..ks.end));
            }
        }
        let work = |runs: &[Run]| {
            let mut acc = init();
            for (seg, ks) in runs {
                let samples = &log.b_nt[seg.clone()];
                for k in ks.clone() {
                    let i = seg.start + k;
                    if selected.is_some_and(|keep| !keep(i)) {
                        continue;
                    }
                    let temp = if self.needs_temperature() {
                        temperatures.at(log, i)
                    } else {
                        None
                    };
                    let g = self.components(samples, k, temp.as_ref());
                    let missing = g.iter().filter(|v| v.is_nan()).count();
                    if missing == 6 || (complete_only && missing > 0) {
                        continue;
                    }
                    step(&mut acc, i, g);
                }
            }
            acc
        };
        let [first, second] = &parts;
        let (mut a, b) = std::thread::scope(|scope| {
            let other = std::thread::Builder::new()
                .name("correct".into())
                .spawn_scoped(scope, || work(second))
                .expect("spawning a worker thread");
            (
                work(first),
                other.join().expect("the correction worker does not panic"),
            )
        });
        merge(&mut a, b);
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records once a second for `minutes`, the heads at `start` and moving by `per_hour`
    /// after `steady_s`, each head 0.1 degrees from the next and read to 0.01 degrees.
    fn records(minutes: f64, steady_s: f64, per_hour: f64) -> Vec<(f64, [f64; 4])> {
        (0..(minutes * 60.0) as usize)
            .map(|k| {
                let t = 1000.0 + k as f64;
                let moved = ((k as f64 - steady_s).max(0.0)) * per_hour / 3600.0;
                let r = [0.0, 0.1, 0.2, 0.3].map(|d| ((11.0 + d + moved) * 100.0).round() / 100.0);
                (t, r)
            })
            .collect()
    }

    fn with_figures(warming: f64, noise: f64) -> CoefficientFile {
        let mut file = crate::coefficients::tests::example_file();
        let joint: Vec<serde_json::Value> = Component::ALL
            .iter()
            .map(|c| {
                serde_json::json!({"component": c.name(),
                    "survey_warming_nt_m_per_c_per_h": if *c == Component::Gzz { warming } else { 0.1 }})
            })
            .collect();
        let stage1: Vec<serde_json::Value> = Component::ALL
            .iter()
            .map(|c| serde_json::json!({"component": c.name(), "noise_nt_m": noise}))
            .collect();
        file.quality = Some(serde_json::json!({
            "joint": {"components": joint},
            "stage1": {"components": stage1},
        }));
        file
    }

    #[test]
    fn the_steepest_warming_is_found_across_pieces_and_told_with_what_it_costs() {
        // Steady for ten minutes, then two degrees an hour, handed on in pieces that overlap
        // (a record twice is taken once).
        let all = records(30.0, 600.0, 2.0);
        let mut w = Warming::default();
        for piece in all.chunks(100).zip(all.chunks(100).skip(1)) {
            let mut both = piece.0.to_vec();
            both.extend_from_slice(piece.1);
            w.add_records(&both);
        }
        let (rate, at) = w.steepest.unwrap();
        assert!((rate - 2.0).abs() < 0.05, "{rate}");
        assert!(at >= 900.0, "{at}");
        // gzz 0.5 nT/m per degree an hour: 1 nT/m, over half its noise of 0.7.
        let path = std::path::Path::new("survey.mcap");
        let words = w.warning(&with_figures(0.5, 0.7), path).expect("a warning");
        assert!(
            words.contains("warmed at up to 2.0 degrees an hour"),
            "{words}"
        );
        assert!(words.contains("gzz is off by about 1.00 nT/m"), "{words}");
        // Under half the noise, or a file without the figures: nothing.
        assert!(w.warning(&with_figures(0.1, 0.7), path).is_none());
        assert!(
            w.warning(&crate::coefficients::tests::example_file(), path)
                .is_none()
        );
        // Heads that stay put: no rate worth telling, whatever the sensors' rounding.
        let mut steady = Warming::default();
        steady.add_records(&records(30.0, 1e9, 0.0));
        assert!(steady.steepest.unwrap().0.abs() < 0.01);
        assert!(steady.warning(&with_figures(0.5, 0.7), path).is_none());
        // Cooling is told as cooling; records missing a head are left out.
        let mut cooling = Warming::default();
        let mut down = records(20.0, 0.0, -3.0);
        down[50].1[2] = f64::NAN;
        cooling.add_records(&down);
        let words = cooling.warning(&with_figures(0.5, 0.7), path).unwrap();
        assert!(words.contains("cooled at up to 3.0"), "{words}");
    }

    #[test]
    fn a_reference_temperature_no_log_measured_at_is_told() {
        let file_at = |reference: f64| {
            let mut v = crate::coefficients::tests::example_version_2();
            v["temperature"]["reference_C"] = reference.into();
            CoefficientFile::from_slice(&serde_json::to_vec(&v).unwrap(), "c.json").unwrap()
        };
        let survey = SurveyTemperatures {
            range_c: Some((10.0, 12.0)),
            samples: 100,
            ..SurveyTemperatures::default()
        };
        let path = std::path::Path::new("survey.mcap");
        // Calibrated 2.5 to 21: a reference within 5 degrees of it is a file's own choice.
        assert!(survey.warnings(&file_at(12.0), path).is_empty());
        assert!(survey.warnings(&file_at(25.0), path).is_empty());
        let words = survey.warnings(&file_at(100.0), path).join("\n");
        assert!(
            words.contains("reference temperature, 100.0 degrees C, is 79.0 degrees outside what its calibration saw (2.5 to 21.0)"),
            "{words}"
        );
    }
}
