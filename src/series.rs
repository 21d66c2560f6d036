//! Series for plots: cut down to a min/max envelope before they are drawn (by the app's
//! egui_plot or the report's SVG), so a figure holds a few thousand points however long the
//! record, with every extreme kept and no gap bridged.

/// Points per series handed to one of the app's plots (two per bucket: the bucket's minimum and maximum).
pub const MAX_POINTS: usize = 2000;

/// The min/max envelope of `points` (x increasing) in at most `max_points` points, in x order;
/// short series come back unchanged. Non-finite values are left out.
pub fn decimate(points: &[[f64; 2]], max_points: usize) -> Vec<[f64; 2]> {
    if points.len() <= max_points {
        return points
            .iter()
            .copied()
            .filter(|p| p[1].is_finite())
            .collect();
    }
    let buckets = (max_points / 2).max(1);
    let per = points.len().div_ceil(buckets);
    let mut out = Vec::with_capacity(2 * buckets);
    for chunk in points.chunks(per) {
        let mut lo: Option<[f64; 2]> = None;
        let mut hi: Option<[f64; 2]> = None;
        for p in chunk.iter().filter(|p| p[1].is_finite()) {
            if lo.is_none_or(|l| p[1] < l[1]) {
                lo = Some(*p);
            }
            if hi.is_none_or(|h| p[1] > h[1]) {
                hi = Some(*p);
            }
        }
        match (lo, hi) {
            (Some(l), Some(h)) if l[0] <= h[0] => out.extend([l, h]),
            (Some(l), Some(h)) => out.extend([h, l]),
            _ => {}
        }
    }
    out
}

/// The runs of `points` (x increasing) between gaps, each decimated to its share of
/// `max_points`: a NaN value, or a step in x over `max_gap`, ends a run. Drawn as separate
/// lines, a gap is never bridged.
pub fn runs(points: &[[f64; 2]], max_gap: f64, max_points: usize) -> Vec<Vec<[f64; 2]>> {
    let mut pieces: Vec<&[[f64; 2]]> = Vec::new();
    let mut start = 0;
    for i in 0..=points.len() {
        let ends = i == points.len()
            || points[i][1].is_nan()
            || (i > start && points[i][0] - points[i - 1][0] > max_gap);
        if ends {
            if i > start {
                pieces.push(&points[start..i]);
            }
            start = if i < points.len() && points[i][1].is_nan() {
                i + 1
            } else {
                i
            };
        }
    }
    let total: usize = pieces.iter().map(|r| r.len()).sum::<usize>().max(1);
    pieces
        .into_iter()
        .map(|r| decimate(r, (max_points * r.len() / total).max(2)))
        .collect()
}

/// `(t - t0, y(i))` at the times `t_s` of a log sampled at `rate_hz`, run by run between gaps
/// (a NaN `y`, or a step over 1.5 sample periods: SPEC 2.1), each run cut as [`runs`] does.
pub fn over_time(
    t_s: &[f64],
    t0: f64,
    rate_hz: f64,
    y: impl Fn(usize) -> f64,
    max_points: usize,
) -> Vec<Vec<[f64; 2]>> {
    let points: Vec<[f64; 2]> = t_s
        .iter()
        .enumerate()
        .map(|(i, t)| [t - t0, y(i)])
        .collect();
    runs(&points, 1.5 / rate_hz, max_points)
}

/// Every `k`-th point of `points`, so that at most `max_points` remain (for a track, whose x
/// is not monotonic and so has no envelope).
pub fn thin<T: Copy>(points: &[T], max_points: usize) -> Vec<T> {
    let stride = points.len().div_ceil(max_points.max(1)).max(1);
    points.iter().step_by(stride).copied().collect()
}

/// The smallest step of the 1-2-5 series (..., 0.5, 1, 2, 5, 10, ...) at least `at_least`.
pub fn nice_step(at_least: f64) -> f64 {
    let at_least = at_least.max(f64::MIN_POSITIVE);
    let decade = 10f64.powf(at_least.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * decade)
        .find(|s| *s >= at_least * (1.0 - 1e-12))
        .unwrap_or(10.0 * decade)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_splits_the_trace_into_runs() {
        let points = [
            [0.0, 1.0],
            [1.0, 2.0],
            [2.0, f64::NAN],
            [3.0, 4.0],
            [4.0, 5.0],
        ];
        let r = runs(&points, f64::INFINITY, 100);
        assert_eq!(
            r,
            vec![vec![[0.0, 1.0], [1.0, 2.0]], vec![[3.0, 4.0], [4.0, 5.0]]]
        );
        // A step in x over the gap length ends a run too.
        let points = [[0.0, 1.0], [1.0, 2.0], [5.0, 3.0], [6.0, 4.0]];
        assert_eq!(runs(&points, 1.5, 100).len(), 2);
    }

    #[test]
    fn the_envelope_keeps_every_extreme_and_the_order() {
        let points: Vec<[f64; 2]> = (0..100_000)
            .map(|i| {
                [
                    i as f64,
                    ((i * 7919) % 1000) as f64 - if i == 54_321 { 5000.0 } else { 0.0 },
                ]
            })
            .collect();
        let d = decimate(&points, 1000);
        assert!(d.len() <= 1000);
        assert!(d.windows(2).all(|w| w[0][0] <= w[1][0]));
        let min = d.iter().map(|p| p[1]).fold(f64::MAX, f64::min);
        let max = d.iter().map(|p| p[1]).fold(f64::MIN, f64::max);
        assert_eq!(
            (min, max),
            (-5000.0 + ((54_321 * 7919) % 1000) as f64, 999.0)
        );
        assert_eq!(decimate(&points[..10], 1000).len(), 10);
    }

    #[test]
    fn steps_are_of_the_1_2_5_series_and_thinning_keeps_the_bound() {
        assert_eq!(nice_step(0.8), 1.0);
        assert_eq!(nice_step(1.0), 1.0);
        assert_eq!(nice_step(1.1), 2.0);
        assert_eq!(nice_step(3.0), 5.0);
        assert_eq!(nice_step(0.0031), 0.005);
        assert_eq!(nice_step(700.0), 1000.0);
        let points: Vec<u32> = (0..10_001).collect();
        let t = thin(&points, 1000);
        assert!(t.len() <= 1000 && t.len() > 900);
        assert_eq!(t[0], 0);
        assert_eq!(thin(&points[..5], 1000).len(), 5);
    }
}
