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

/// Lines of one series drawn run by run, in one colour and under one name.
pub fn lines(
    plot: &mut egui_plot::PlotUi<'_>,
    name: &str,
    color: eframe::egui::Color32,
    runs: &[Vec<[f64; 2]>],
) {
    for run in runs {
        plot.line(egui_plot::Line::new(name, run.clone()).color(color));
    }
}

/// Colours of the six components' lines, told apart in both themes.
pub const COMPONENT_COLORS: [eframe::egui::Color32; 6] = [
    eframe::egui::Color32::from_rgb(31, 119, 180),
    eframe::egui::Color32::from_rgb(230, 110, 0),
    eframe::egui::Color32::from_rgb(44, 160, 44),
    eframe::egui::Color32::from_rgb(214, 39, 40),
    eframe::egui::Color32::from_rgb(148, 103, 189),
    eframe::egui::Color32::from_rgb(140, 86, 75),
];

/// Grid marks at round numbers of a 1-2-5 series (egui_plot's default is powers of ten, which leaves a short
/// axis over a narrow range, like C_T's, with one number or none).
pub fn grid_1_2_5(input: egui_plot::GridInput) -> Vec<egui_plot::GridMark> {
    let (lo, hi) = input.bounds;
    let base = input.base_step_size.max(f64::MIN_POSITIVE);
    let nice = |at_least: f64| {
        let decade = 10f64.powf(at_least.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * decade)
            .find(|s| *s >= at_least)
            .unwrap_or(10.0 * decade)
    };
    // The finest step and two coarser ones, each a multiple of the finer: lines of three
    // weights (1, 5, 10 / 2, 10, 20 / 5, 10, 50).
    let fine = nice(base);
    let mantissa = (fine / 10f64.powf(fine.log10().floor())).round();
    let steps = match mantissa as u32 {
        1 | 2 => [fine, 5.0 * fine, 10.0 * fine],
        _ => [fine, 2.0 * fine, 10.0 * fine],
    };
    let mut marks: Vec<egui_plot::GridMark> = Vec::new();
    for step in steps {
        let first = (lo / step).ceil() as i64;
        let last = (hi / step).floor() as i64;
        if last - first > 2000 {
            continue;
        }
        for k in first..=last {
            let value = k as f64 * step;
            match marks
                .iter_mut()
                .find(|m| (m.value - value).abs() < step * 1e-6)
            {
                Some(m) => m.step_size = step,
                None => marks.push(egui_plot::GridMark {
                    value,
                    step_size: step,
                }),
            }
        }
    }
    marks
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
    fn grid_marks_are_round_numbers_with_the_coarsest_step_winning() {
        let marks = grid_1_2_5(egui_plot::GridInput {
            bounds: (161.3, 170.2),
            base_step_size: 0.8,
        });
        let at = |v: f64| {
            marks
                .iter()
                .find(|m| (m.value - v).abs() < 1e-9)
                .map(|m| m.step_size)
        };
        assert_eq!(at(163.0), Some(1.0));
        assert_eq!(at(165.0), Some(5.0));
        assert_eq!(at(170.0), Some(10.0));
        assert_eq!(at(161.0), None);
        let marks = grid_1_2_5(egui_plot::GridInput {
            bounds: (0.0, 100.0),
            base_step_size: 3.0,
        });
        let steps: std::collections::BTreeSet<u64> =
            marks.iter().map(|m| m.step_size as u64).collect();
        assert_eq!(steps.into_iter().collect::<Vec<_>>(), vec![5, 10, 50]);
    }
}
