//! The fluxgate heads' temperatures (SPEC.md section 2): housekeeping records about once a
//! second, with their own timestamps, interpolated linearly to the fluxgate samples head by
//! head. A sample more than [`MAX_GAP_S`] from a head's nearest reading has no temperature for
//! that head (NaN): nothing that needs one may use it there.

/// A sample farther than this from a head's nearest reading has no temperature for it, s.
pub const MAX_GAP_S: f64 = 5.0;

/// The range a head temperature must lie in to be a reading, degrees Celsius: a sensor that
/// reports beyond it is broken (or the value is not in Celsius) and counts as no reading.
pub const READING_RANGE_C: std::ops::RangeInclusive<f64> = -80.0..=150.0;

/// A head's value as a reading: itself within [`READING_RANGE_C`], else NaN (no reading).
pub fn reading(v: f64) -> f64 {
    if READING_RANGE_C.contains(&v) {
        v
    } else {
        f64::NAN
    }
}

/// Number of fluxgate heads.
pub const HEADS: usize = 4;

/// A head's reading this far from the median of the same head's other readings within
/// [`SPIKE_WINDOW_S`] is a glitch of its sensor, degrees, and no reading: a head's temperature
/// moves by tenths of a degree in that time (the sun on the apron: about 0.3), and a reading
/// 150 degrees off for a few seconds, through a core lagging by minutes, would pass for a
/// warming long after it.
pub const SPIKE_C: f64 = 3.0;

/// The span of readings around one that it is judged against, s (centred; at least
/// [`SPIKE_NEIGHBOURS`] of them, else it is kept).
pub const SPIKE_WINDOW_S: f64 = 30.0;
/// The fewest readings around one that it is judged against.
pub const SPIKE_NEIGHBOURS: usize = 4;
/// How many readings away [`despike`]'s quick look compares a reading with.
const FAR_READINGS: usize = 8;

/// The heads' temperatures of one log.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeadTemperatures {
    /// The housekeeping records as logged: time, s, and each head's temperature, degrees
    /// Celsius (NaN: no reading of that head in that record).
    pub records: Vec<(f64, [f64; HEADS])>,
    /// Each head's temperature at every fluxgate sample (NaN: none within [`MAX_GAP_S`]).
    pub at_sample: Vec<[f64; HEADS]>,
    /// The readings taken as glitches ([`SPIKE_C`]): time, s, and head.
    pub spikes: Vec<(f64, usize)>,
    /// Where a head's readings step ([`Step`]), time order.
    pub steps: Vec<Step>,
}

/// Two consecutive readings of one head (glitches left out) more than [`SPIKE_C`] apart within
/// [`SPIKE_WINDOW_S`]: no head warms or cools that fast (a few tenths of a degree in that
/// time), so its readings there are not one history of its housing (a log joined from two
/// recordings, an emulator's replay, a sensor moved or failing). A core lagging by minutes
/// cannot be modelled across it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The time of the reading after the step, s.
    pub t_s: f64,
    pub head: usize,
    /// The readings before and after it, degrees Celsius, and the time between them, s.
    pub from_c: f64,
    pub to_c: f64,
    pub within_s: f64,
}

impl Step {
    /// The step in words: "head 1's temperature steps from 18.8 to 26.9 degrees C within 2.0 s
    /// at t = 1150.4 s".
    pub fn words(&self) -> String {
        format!(
            "head {}'s temperature steps from {:.1} to {:.1} degrees C within {:.1} s at t = {:.1} s",
            self.head, self.from_c, self.to_c, self.within_s, self.t_s
        )
    }

    /// Its size, degrees.
    pub fn size_c(&self) -> f64 {
        (self.to_c - self.from_c).abs()
    }

    /// The largest of `steps`.
    pub fn largest<'a>(steps: impl IntoIterator<Item = &'a Step>) -> Option<Step> {
        steps
            .into_iter()
            .copied()
            .max_by(|a, b| a.size_c().total_cmp(&b.size_c()))
    }
}

/// Why a step matters, for the warning and a refusal that may come of it.
pub const STEP_WHY: &str = "no head warms or cools that fast, so the readings there are not one history of the head (a log joined from two recordings, an emulator's replay, a sensor moved or failing), and a core's lag cannot be followed across it";

/// One head's temperatures over a log: where it started, ended and the range it covered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadSummary {
    pub first_c: f64,
    pub last_c: f64,
    pub min_c: f64,
    pub max_c: f64,
}

impl HeadTemperatures {
    /// The records interpolated to the sample times `t_s` (non-decreasing), values out of
    /// range and a sensor's glitches ([`SPIKE_C`]) taken as none.
    pub fn new(records: Vec<(f64, [f64; HEADS])>, t_s: &[f64]) -> HeadTemperatures {
        Self::of(records, t_s, true)
    }

    /// [`HeadTemperatures::new`] of records already judged (smoothed ones): no glitch is looked
    /// for.
    pub fn judged(records: Vec<(f64, [f64; HEADS])>, t_s: &[f64]) -> HeadTemperatures {
        Self::of(records, t_s, false)
    }

    fn of(mut records: Vec<(f64, [f64; HEADS])>, t_s: &[f64], glitches: bool) -> HeadTemperatures {
        // A reading out of range is no reading.
        for (_, r) in records.iter_mut() {
            *r = r.map(reading);
        }
        records.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (spikes, steps) = if glitches {
            let spikes = despike(&mut records);
            (spikes, steps(&records))
        } else {
            (Vec::new(), Vec::new())
        };
        let mut at_sample = vec![[f64::NAN; HEADS]; t_s.len()];
        for head in 0..HEADS {
            let series = head_series(&records, head);
            for (out, v) in at_sample.iter_mut().zip(interpolate(&series, t_s)) {
                out[head] = v;
            }
        }
        HeadTemperatures {
            records,
            at_sample,
            spikes,
            steps,
        }
    }

    /// Each head's temperatures over the samples `keep` selects (all when `None`); `None` for a
    /// head without a reading there.
    pub fn summary(&self, keep: Option<&dyn Fn(usize) -> bool>) -> [Option<HeadSummary>; HEADS] {
        std::array::from_fn(|head| {
            let mut out: Option<HeadSummary> = None;
            for (i, t) in self.at_sample.iter().enumerate() {
                let v = t[head];
                if !v.is_finite() || keep.is_some_and(|k| !k(i)) {
                    continue;
                }
                let s = out.get_or_insert(HeadSummary {
                    first_c: v,
                    last_c: v,
                    min_c: v,
                    max_c: v,
                });
                s.last_c = v;
                s.min_c = s.min_c.min(v);
                s.max_c = s.max_c.max(v);
            }
            out
        })
    }

    /// The heads' temperatures over the log in words: where each started and ended, and the
    /// range all covered.
    pub fn words(&self) -> String {
        let s = self.summary(None);
        let list = |f: &dyn Fn(&HeadSummary) -> f64| {
            s.iter()
                .map(|h| {
                    h.as_ref()
                        .map_or("-".to_string(), |h| format!("{:.1}", f(h)))
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        let range = self
            .range_c(None)
            .map(|(lo, hi)| format!(" ({lo:.1} to {hi:.1} over the log)"))
            .unwrap_or_default();
        format!(
            "heads 0-3 from {} to {} degrees C{range}",
            list(&|h| h.first_c),
            list(&|h| h.last_c)
        )
    }

    /// The lowest and highest temperature of any head over the samples `keep` selects.
    pub fn range_c(&self, keep: Option<&dyn Fn(usize) -> bool>) -> Option<(f64, f64)> {
        self.summary(keep)
            .iter()
            .flatten()
            .fold(None, |acc: Option<(f64, f64)>, s| match acc {
                None => Some((s.min_c, s.max_c)),
                Some((lo, hi)) => Some((lo.min(s.min_c), hi.max(s.max_c))),
            })
    }
}

/// The [`Step`]s in `records` (time order, glitches taken out), time order.
fn steps(records: &[(f64, [f64; HEADS])]) -> Vec<Step> {
    let mut out = Vec::new();
    for head in 0..HEADS {
        let series = head_series(records, head);
        for w in series.windows(2) {
            let ((t0, a), (t1, b)) = (w[0], w[1]);
            if (b - a).abs() > SPIKE_C && t1 - t0 <= SPIKE_WINDOW_S {
                out.push(Step {
                    t_s: t1,
                    head,
                    from_c: a,
                    to_c: b,
                    within_s: t1 - t0,
                });
            }
        }
    }
    out.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    out
}

/// One head's readings of `records`: `(t, value)` where both are finite.
pub fn head_series(records: &[(f64, [f64; HEADS])], head: usize) -> Vec<(f64, f64)> {
    records
        .iter()
        .filter(|(t, r)| t.is_finite() && r[head].is_finite())
        .map(|(t, r)| (*t, r[head]))
        .collect()
}

/// Takes the readings of `records` (time order) that stand more than [`SPIKE_C`] from the
/// median of the same head's others within [`SPIKE_WINDOW_S`] as none; their times and heads.
/// The median of the readings around, not the one before and after: a glitch of a few
/// readings in a row is found too, and a reading on either side of a gap in the records is
/// judged by those on its side.
fn despike(records: &mut [(f64, [f64; HEADS])]) -> Vec<(f64, usize)> {
    let mut spikes = Vec::new();
    for head in 0..HEADS {
        let series = head_series(records, head);
        let mut around = Vec::new();
        for (i, &(t, v)) in series.iter().enumerate() {
            // Within a glitch's size of the readings just before and after it, and of those
            // eight away (past any glitch of up to eight readings it could be in): none, and
            // most readings are, so the median is seldom needed.
            let near = |j: Option<usize>| {
                j.and_then(|j| series.get(j))
                    .is_some_and(|p| (p.1 - v).abs() <= SPIKE_C)
            };
            if [1, FAR_READINGS]
                .iter()
                .all(|&k| near(i.checked_sub(k)) && near(Some(i + k)))
            {
                continue;
            }
            let lo = series.partition_point(|p| p.0 < t - SPIKE_WINDOW_S / 2.0);
            let hi = series.partition_point(|p| p.0 <= t + SPIKE_WINDOW_S / 2.0);
            around.clear();
            around.extend((lo..hi).filter(|&j| j != i).map(|j| series[j].1));
            if around.len() < SPIKE_NEIGHBOURS {
                continue;
            }
            around.sort_by(f64::total_cmp);
            let median = around[around.len() / 2];
            if (v - median).abs() > SPIKE_C {
                spikes.push((t, head));
            }
        }
    }
    // (Marked after every head's judgement: each against the readings as logged.)
    for &(t, head) in &spikes {
        let at = records.partition_point(|r| r.0 < t);
        if let Some(r) = records[at..].iter_mut().take_while(|r| r.0 == t).next() {
            r.1[head] = f64::NAN;
        }
    }
    spikes.sort_by(|a, b| a.0.total_cmp(&b.0));
    spikes
}

/// One head's readings `(t, value)` (time order, finite) at the times `at`: linear between
/// the two readings around a time, the nearest one's value before the first and after the last,
/// NaN where the nearest reading is more than [`MAX_GAP_S`] away.
fn interpolate(series: &[(f64, f64)], at: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(at.len());
    let mut j = 0;
    for &t in at {
        if series.is_empty() {
            out.push(f64::NAN);
            continue;
        }
        while j + 1 < series.len() && series[j + 1].0 <= t {
            j += 1;
        }
        let (t0, a) = series[j];
        let next = series.get(j + 1).copied();
        let nearest = match next {
            Some((t1, _)) if t >= t0 => (t - t0).min(t1 - t),
            _ => (t - t0).abs(),
        };
        if nearest > MAX_GAP_S {
            out.push(f64::NAN);
            continue;
        }
        let v = match next {
            Some((t1, b)) if t > t0 && t1 > t0 => a + (b - a) * (t - t0) / (t1 - t0),
            _ => a,
        };
        out.push(v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sensors_glitch_is_no_reading_and_a_warming_or_a_step_stays() {
        // Once a second for ten minutes: the heads warm at 0.02 degrees a second (faster than
        // the sun on the apron), with 0.02 degrees of noise.
        let mut records: Vec<(f64, [f64; HEADS])> = (0..600)
            .map(|k| {
                let t = k as f64;
                let noise = 0.02 * ((k * 7 % 5) as f64 - 2.0);
                (t, [10.0 + 0.02 * t + noise, 11.0, 12.0 + 0.02 * t, 13.0])
            })
            .collect();
        // Head 0 glitches to 149 degrees for three readings; head 3 steps by 5 degrees for
        // good at 400 s (a sensor moved, or a real step: kept but where it is judged against
        // both sides).
        for r in &mut records[200..203] {
            r.1[0] = 149.0;
        }
        for r in &mut records[400..] {
            r.1[3] = 18.0;
        }
        let t_s: Vec<f64> = (0..6000).map(|k| k as f64 * 0.1).collect();
        let h = HeadTemperatures::new(records, &t_s);
        let head0: Vec<f64> = h.spikes.iter().filter(|s| s.1 == 0).map(|s| s.0).collect();
        assert_eq!(head0, vec![200.0, 201.0, 202.0]);
        assert!(
            (h.at_sample[2010][0] - (10.0 + 0.02 * 201.0)).abs() < 0.1,
            "bridged"
        );
        assert!(
            h.spikes.iter().all(|s| s.1 != 1 && s.1 != 2),
            "{:?}",
            h.spikes
        );
        // The step: only readings within a few seconds of it, where half the window is on
        // either side.
        let step: Vec<f64> = h.spikes.iter().filter(|s| s.1 == 3).map(|s| s.0).collect();
        assert!(step.iter().all(|t| (393.0..407.0).contains(t)), "{step:?}");
        // ... and the step itself is told, once, between the readings left around it; the
        // warming (0.02 a second) and the glitch (taken out) are not.
        assert_eq!(h.steps.len(), 1, "{:?}", h.steps);
        let s = h.steps[0];
        assert_eq!((s.head, s.from_c, s.to_c), (3, 13.0, 18.0));
        assert!(
            (393.0..407.0).contains(&s.t_s) && s.within_s <= 15.0,
            "{s:?}"
        );
        assert_eq!(h.at_sample[5000][3], 18.0);
        assert_eq!(h.at_sample[3000][3], 13.0);
    }

    #[test]
    fn readings_interpolate_per_head_and_leave_far_samples_without() {
        let nan = f64::NAN;
        let records = vec![
            (10.0, [20.0, 21.0, nan, 500.0]),
            (11.0, [21.0, nan, 30.0, 25.0]),
            (30.0, [23.0, 22.0, 30.0, 25.0]),
        ];
        let t = [9.0, 4.0 + 0.5, 10.5, 12.0, 20.5, 26.0, 30.0, 36.0];
        let mut times = t.to_vec();
        times.sort_by(f64::total_cmp);
        let h = HeadTemperatures::new(records, &times);
        // times: 4.5, 9, 10.5, 12, 20.5, 26, 30, 36
        let head0: Vec<f64> = h.at_sample.iter().map(|r| r[0]).collect();
        assert!(head0[0].is_nan(), "5.5 s before the first reading: none");
        assert_eq!(head0[1], 20.0, "before the first reading: its value");
        assert!((head0[2] - 20.5).abs() < 1e-12);
        assert!((head0[3] - (21.0 + 2.0 * 1.0 / 19.0)).abs() < 1e-12);
        assert!(head0[4].is_nan(), "9.5 s from either reading: none");
        assert!((head0[5] - (21.0 + 2.0 * 15.0 / 19.0)).abs() < 1e-12);
        assert_eq!(head0[6], 23.0);
        assert!(head0[7].is_nan(), "6 s after the last: none");
        // Head 1 skips the record without its reading; head 3's 500 degrees is no reading.
        assert!((h.at_sample[2][1] - (21.0 + 0.5 / 20.0)).abs() < 1e-12);
        assert_eq!(h.at_sample[2][3], 25.0);
        let s = h.summary(None);
        assert_eq!(s[0].unwrap().min_c, 20.0);
        assert_eq!(s[0].unwrap().max_c, 23.0);
        assert_eq!(h.range_c(None), Some((20.0, 30.0)));
    }
}
