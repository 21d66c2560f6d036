//! Plot helpers: series are cut down to a min/max envelope before they reach egui_plot, so a
//! frame draws a few thousand points however long the record.

/// Points per series handed to a plot (two per bucket: the bucket's minimum and maximum).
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

/// `decimate` of the series `(x[i], y(i))`.
pub fn decimated(x: &[f64], y: impl Fn(usize) -> f64, max_points: usize) -> Vec<[f64; 2]> {
    let points: Vec<[f64; 2]> = x.iter().enumerate().map(|(i, &x)| [x, y(i)]).collect();
    decimate(&points, max_points)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
