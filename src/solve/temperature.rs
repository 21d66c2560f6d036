//! The heads' cores, as the fits see them: a fluxgate's reading follows the temperature of its
//! core, which lags the head's sensor (on its housing) by minutes, so the sensor's readings are
//! passed through a first-order lag of time constant `lag_s`. At a log's start the core is
//! `sensor - f lag rate`: with `f = 1` where a ramp going on for long would have left it, with
//! `f = 0` where one that only began would; the joint fit chooses the lag and each log's `f`
//! ([`super::joint`]); stage 1 takes typical values.
//!
//! Before that the readings are smoothed without delay (a local straight line): the four
//! heads' mean over half a minute, each head's departure from it over five minutes. A sensor's
//! noise is not in the fluxgates' readings; left in, the difference between two heads'
//! readings, times a 50,000 nT field, would look like information on how a pair's terms split
//! between its heads, which the logs do not have. Real differences between heads move slowly
//! (the sun on one side, a head warming faster), and a straight line follows a steady ramp
//! without lag.

use crate::log::Log;
use crate::log::temperature::HEADS;

/// What to do about a calibration without temperature terms, in a refusal's words: the log
/// that carries no head temperatures (one model must span both logs, so one log's alone are not
/// used either, whatever the option), or the option that left them out (`use_temperature`
/// off), or that neither log has them.
pub fn unused_remedy(flight: &Log, ground: Option<&Log>, use_temperature: bool) -> &'static str {
    let flight_has = flight.temperature.is_some();
    match ground.map(|g| g.temperature.is_some()) {
        Some(false) if flight_has => {
            "the ground rotation carries no head temperatures, so the flight's could not be used either (one set of terms must describe both logs): log them on the ground too (SPEC.md section 2)"
        }
        Some(true) if !flight_has => {
            "the flight carries no head temperatures, so the ground rotation's could not be used either (one set of terms must describe both logs): log them in the flight too (SPEC.md section 2)"
        }
        None if !use_temperature && flight_has => {
            "this log's head temperatures were left out (--no-temperature, or the app's Settings with \"Heads' temperatures: use them\" unticked): use them so that the calibration takes them into account"
        }
        Some(ground_has) if !use_temperature && (flight_has || ground_has) => {
            "the logs' head temperatures were left out (--no-temperature, or the app's Settings with \"Heads' temperatures: use them\" unticked): use them so that the calibration takes them into account"
        }
        None => {
            "this log carries no head temperatures: log them (SPEC.md section 2) so that the calibration can take them into account"
        }
        Some(_) => {
            "these logs carry no head temperatures: log them (SPEC.md section 2) so that the calibration can take them into account"
        }
    }
}

/// The largest step in the heads' temperatures ([`crate::log::temperature::Step`]) of the
/// logs, each within the samples it can give (the log's samples' time, or within a time range,
/// log time, s, where the step's readings reach into it), in words with the log and why it
/// matters: for a refusal that may come of it ([`crate::solve::SolveError::TemperatureStep`]).
pub(crate) fn largest_step_words(logs: &[(&Log, Option<(f64, f64)>)]) -> Option<String> {
    use crate::log::temperature::{STEP_WHY, Step};
    let (log, step) = logs
        .iter()
        .filter_map(|&(log, range)| {
            let (first, last) = (*log.t_s.first()?, *log.t_s.last()?);
            let (a, b) = range.map_or((first, last), |(a, b)| (a.max(first), b.min(last)));
            let steps = log.temperature.as_ref()?.steps.iter();
            let within = steps.filter(|s| s.t_s >= a && s.t_s - s.within_s <= b);
            Some((log, Step::largest(within)?))
        })
        .max_by(|a, b| a.1.size_c().total_cmp(&b.1.size_c()))?;
    Some(format!(
        "{}: {}: {STEP_WHY}",
        log.source.display(),
        step.words()
    ))
}

/// Seconds of sensor readings the start's rate is fitted over.
const START_RATE_S: f64 = 120.0;
/// The window of the smoothing of the heads' mean, s.
pub const MEAN_WINDOW_S: f64 = 31.0;
/// The window of the smoothing of each head's departure from the heads' mean, s.
pub const DEPARTURE_WINDOW_S: f64 = 31.0;

/// The value at `t` of the straight line fitted to the finite points of `series` within
/// `window / 2` of it (their mean when the line is not determined); NaN without any.
fn local_line(series: &[(f64, f64)], t: f64, window: f64) -> f64 {
    let lo = series.partition_point(|p| p.0 < t - window / 2.0);
    let hi = series.partition_point(|p| p.0 <= t + window / 2.0);
    let (mut n, mut st, mut sv, mut stt, mut stv) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(ti, v) in &series[lo..hi] {
        if v.is_finite() {
            let d = ti - t;
            n += 1.0;
            st += d;
            sv += v;
            stt += d * d;
            stv += d * v;
        }
    }
    if n == 0.0 {
        return f64::NAN;
    }
    let var = stt - st * st / n;
    if n < 3.0 || var <= 1e-9 {
        return sv / n;
    }
    let slope = (stv - st * sv / n) / var;
    sv / n - slope * st / n
}

/// The housekeeping records smoothed: the heads' mean over [`MEAN_WINDOW_S`], each head's
/// departure from it over [`DEPARTURE_WINDOW_S`]; a head without a reading in a record keeps
/// none there.
pub fn smoothed(records: &[(f64, [f64; HEADS])]) -> Vec<(f64, [f64; HEADS])> {
    let mean: Vec<(f64, f64)> = records
        .iter()
        .map(|(t, r)| {
            let (s, n) = r
                .iter()
                .filter(|v| v.is_finite())
                .fold((0.0, 0), |(s, n), v| (s + v, n + 1));
            (*t, if n == HEADS { s / n as f64 } else { f64::NAN })
        })
        .collect();
    let departure: [Vec<(f64, f64)>; HEADS] = std::array::from_fn(|h| {
        records
            .iter()
            .zip(&mean)
            .map(|((t, r), (_, m))| (*t, r[h] - m))
            .collect()
    });
    // A head missing from a record leaves the mean undefined there: the head's own series
    // then gives its value.
    let own: [Vec<(f64, f64)>; HEADS] =
        std::array::from_fn(|h| records.iter().map(|(t, r)| (*t, r[h])).collect());
    records
        .iter()
        .map(|(t, r)| {
            let m = local_line(&mean, *t, MEAN_WINDOW_S);
            let v = std::array::from_fn(|h| {
                if !r[h].is_finite() {
                    return f64::NAN;
                }
                let d = local_line(&departure[h], *t, DEPARTURE_WINDOW_S);
                if m.is_finite() && d.is_finite() {
                    m + d
                } else {
                    local_line(&own[h], *t, MEAN_WINDOW_S)
                }
            });
            (*t, v)
        })
        .collect()
}

/// A step between samples longer than this, s, is a gap: the cores follow the readings
/// within it (the housekeeping comes about once a second; a log's sample steps are far shorter).
const GAP_S: f64 = 2.0;

/// The lag stage 1 takes (the joint fit then chooses one from the data), s.
pub const TYPICAL_LAG_S: f64 = 120.0;
/// How far behind its steady ramp's place a core starts, as stage 1 takes it.
pub const TYPICAL_START: f64 = 0.5;

/// Each head's core temperature at every sample of `log` for core lags `lag_s` (per head; NaN
/// where the sensor has no reading), starting `start` of a steady ramp's lag behind; `None`
/// when the log has no temperature.
pub fn estimate(log: &Log, lag_s: [f64; HEADS], start: f64) -> Option<Vec<[f64; HEADS]>> {
    Some(Sensors::of(log)?.cores(&log.t_s, lag_s, start))
}

/// What the cores are estimated from, whatever their lags: each head's smoothed sensor
/// reading at every sample, and where and how fast it begins (a search over lags computes
/// this once).
pub struct Sensors {
    at_sample: Vec<[f64; HEADS]>,
    /// The smoothed readings themselves: across a gap in the samples (a thinned log's runs
    /// lie minutes apart) a core follows the readings between.
    smoothed: Vec<(f64, [f64; HEADS])>,
    /// Per head: its first sample with a reading, the sensor's value there on the line fitted
    /// to its first readings, and that line's rate, degrees per second.
    starts: [Option<(usize, f64, f64)>; HEADS],
}

impl Sensors {
    /// `None` when the log has no temperature.
    pub fn of(log: &Log) -> Option<Sensors> {
        let t = log.temperature.as_ref()?;
        let smoothed = smoothed(&t.records);
        let sensor = crate::log::HeadTemperatures::judged(smoothed.clone(), &log.t_s).at_sample;
        let starts = std::array::from_fn(|head| {
            let first = (0..sensor.len()).find(|&i| sensor[i][head].is_finite())?;
            // The sensor's rate over its first readings: a least-squares line, through the
            // samples; through the smoothed readings themselves when the samples have a gap
            // there (a thinned log's runs lie minutes apart).
            let t0 = log.t_s[first];
            let end = first + log.t_s[first..].partition_point(|t| t - t0 <= START_RATE_S);
            let gapped = log.t_s[first..end].windows(2).any(|w| w[1] - w[0] > GAP_S);
            let points: Box<dyn Iterator<Item = (f64, f64)>> = if gapped {
                Box::new(
                    smoothed
                        .iter()
                        .filter(|r| r.0 >= t0 && r.0 - t0 <= START_RATE_S)
                        .map(|r| (r.0 - t0, r.1[head])),
                )
            } else {
                Box::new(
                    log.t_s[first..end]
                        .iter()
                        .zip(&sensor[first..end])
                        .map(|(t, s)| (t - t0, s[head])),
                )
            };
            let (mut n, mut st, mut sv, mut stt, mut stv) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (dt, v) in points {
                if v.is_finite() {
                    n += 1.0;
                    st += dt;
                    sv += v;
                    stt += dt * dt;
                    stv += dt * v;
                }
            }
            let var = stt - st * st / n;
            let (rate, at_start) = if n >= 3.0 && var > 0.0 {
                let rate = (stv - st * sv / n) / var;
                (rate, sv / n - rate * st / n)
            } else {
                (0.0, sensor[first][head])
            };
            Some((first, at_start, rate))
        });
        Some(Sensors {
            at_sample: sensor,
            smoothed,
            starts,
        })
    }

    /// The cores at every sample (`t_s`: the log's sample times) for lags `lag_s`, starting
    /// `start` of a steady ramp's lag behind. A core is finite exactly where its sensor has a
    /// reading, whatever the lag.
    pub fn cores(&self, t_s: &[f64], lag_s: [f64; HEADS], start: f64) -> Vec<[f64; HEADS]> {
        let sensor = &self.at_sample;
        let mut out = vec![[f64::NAN; HEADS]; sensor.len()];
        // Each head's core follows its sensor through a first-order lag from its first reading.
        // The samples are walked once for all heads (in memory order); the steps are mostly
        // even (they differ in the last bits), so each head keeps the decay over the last few
        // distinct steps.
        let mut core = [f64::NAN; HEADS];
        let mut decays = [[(f64::NAN, f64::NAN); 4]; HEADS];
        let mut next = [0usize; HEADS];
        for head in 0..HEADS {
            if let Some((_, at_start, rate)) = self.starts[head] {
                core[head] = at_start - start * lag_s[head] * rate;
            }
        }
        let from = self.starts.iter().flatten().map(|s| s.0).min();
        for i in from.unwrap_or(sensor.len())..sensor.len() {
            for head in 0..HEADS {
                let Some((first, _, _)) = self.starts[head] else {
                    continue;
                };
                if i < first {
                    continue;
                }
                let v = sensor[i][head];
                if !v.is_finite() {
                    continue;
                }
                let lag = lag_s[head];
                core[head] = if lag > 0.0 {
                    // From the head's first reading, or the sample before.
                    let dt = if i == first {
                        0.0
                    } else {
                        (t_s[i] - t_s[i - 1]).max(0.0)
                    };
                    if dt > GAP_S {
                        // Across a gap, through the readings within it, each stretch between
                        // two of them a straight line.
                        let (from, to) = (t_s[i - 1], t_s[i]);
                        let lo = self.smoothed.partition_point(|r| r.0 <= from);
                        let hi = self.smoothed.partition_point(|r| r.0 < to);
                        let within = self.smoothed[lo..hi]
                            .iter()
                            .map(|r| (r.0, r.1[head]))
                            .filter(|r| r.1.is_finite());
                        let mut before =
                            Some((from, sensor[i - 1][head])).filter(|p| p.1.is_finite());
                        let mut c = core[head];
                        for point in within.chain([(to, v)]) {
                            c = match before {
                                Some(a) => along_a_line(c, a, point, lag),
                                None => point.1 + (c - point.1) * (-(point.0 - from) / lag).exp(),
                            };
                            before = Some(point);
                        }
                        c
                    } else {
                        let kept = &mut decays[head];
                        let decay = match kept.iter().find(|d| d.0.to_bits() == dt.to_bits()) {
                            Some(d) => d.1,
                            None => {
                                let d = (-dt / lag).exp();
                                kept[next[head]] = (dt, d);
                                next[head] = (next[head] + 1) % kept.len();
                                d
                            }
                        };
                        v + (core[head] - v) * decay
                    }
                } else {
                    v
                };
                out[i][head] = core[head];
            }
        }
        out
    }

    /// The cores for lags `lag_s` at a start of 0, and each core's change per unit of the
    /// start (a core is linear in where it starts: the cores at start `s` are the first plus
    /// `s` times the second). The two walks run on two threads (the lag search asks for these
    /// while the other baseline's thread waits for them).
    pub fn cores_by_start(
        &self,
        t_s: &[f64],
        lag_s: [f64; HEADS],
    ) -> (Vec<[f64; HEADS]>, Vec<[f64; HEADS]>) {
        let (zero, one) = crate::parallel::join(
            || self.cores(t_s, lag_s, 0.0),
            || self.cores(t_s, lag_s, 1.0),
        );
        let per_start = zero
            .iter()
            .zip(&one)
            .map(|(z, o)| std::array::from_fn(|h| o[h] - z[h]))
            .collect();
        (zero, per_start)
    }
}

/// A core at `c` when its sensor reads `a` (time, value), after the sensor has gone in a
/// straight line to `b`: the first-order lag's exact answer to a ramp.
fn along_a_line(c: f64, a: (f64, f64), b: (f64, f64), lag: f64) -> f64 {
    let span = b.0 - a.0;
    if span <= 0.0 {
        return c;
    }
    let behind = lag * (b.1 - a.1) / span;
    b.1 - behind + (c - a.1 + behind) * (-span / lag).exp()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::HeadTemperatures;

    /// Housekeeping once a second for ten minutes: every head warming 1 degree a minute.
    fn ramp() -> Vec<(f64, [f64; 4])> {
        (0..600)
            .map(|s| (s as f64, [20.0 + s as f64 / 60.0; 4]))
            .collect()
    }

    #[test]
    fn a_ramp_is_followed_at_lag_times_rate_behind() {
        // A sensor warming 1 degree a minute for ten minutes.
        let t_s: Vec<f64> = (0..24_000).map(|k| k as f64 / 40.0).collect();
        let records = ramp();
        let log = Log {
            temperature: Some(HeadTemperatures::new(records, &t_s)),
            t_s,
            ..Log::default()
        };
        let core = estimate(&log, [120.0; 4], 1.0).unwrap();
        for i in [0, 8_000, 20_000] {
            let sensor = log.temperature.as_ref().unwrap().at_sample[i][2];
            assert!(
                (sensor - core[i][2] - 2.0).abs() < 0.02,
                "{i}: sensor {sensor} core {}",
                core[i][2]
            );
        }
        let same = estimate(&log, [0.0; 4], 1.0).unwrap();
        let sensor = log.temperature.as_ref().unwrap().at_sample[100][1];
        assert!(
            (same[100][1] - sensor).abs() < 1e-9,
            "{} {sensor}",
            same[100][1]
        );
    }

    #[test]
    fn across_the_gaps_of_a_thinned_log_a_core_follows_the_readings_it_did_not_keep() {
        // The same ramp, its samples kept in runs of 10 s, one every 100 s (the housekeeping
        // whole): the cores and their starts as in the whole log.
        let whole_t: Vec<f64> = (0..24_000).map(|k| k as f64 / 40.0).collect();
        let records = ramp();
        let log_of = |t_s: Vec<f64>| Log {
            temperature: Some(HeadTemperatures::new(records.clone(), &t_s)),
            t_s,
            ..Log::default()
        };
        let whole = log_of(whole_t.clone());
        let kept: Vec<usize> = (0..whole_t.len()).filter(|k| k % 4000 < 400).collect();
        let thinned = log_of(kept.iter().map(|&k| whole_t[k]).collect());
        let starts = |log: &Log| Sensors::of(log).unwrap().starts[0].unwrap();
        let (w, t) = (starts(&whole), starts(&thinned));
        assert!(
            (w.2 - t.2).abs() < 1e-4 && (w.1 - t.1).abs() < 1e-3,
            "{w:?} {t:?}"
        );
        let (cw, ct) = (
            estimate(&whole, [120.0; 4], 0.5).unwrap(),
            estimate(&thinned, [120.0; 4], 0.5).unwrap(),
        );
        for (i, &k) in kept.iter().enumerate().step_by(97) {
            assert!(
                (cw[k][0] - ct[i][0]).abs() < 2e-3,
                "{k}: {} {}",
                cw[k][0],
                ct[i][0]
            );
        }
    }
}
