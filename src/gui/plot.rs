//! Plot helpers for egui_plot: lines run by run, the components' colours, round grid marks.
//! Series are cut down first ([`crate::series`]), so a frame draws a few thousand points.

/// A plot of a series: the y axis wide enough for its numbers, round grid marks on both axes,
/// `height` points tall, no scroll zoom (the page scrolls under the pointer).
pub fn framed(id: &str, height: f32) -> egui_plot::Plot<'static> {
    egui_plot::Plot::new(id)
        .y_axis_min_width(80.0)
        .x_grid_spacer(grid_1_2_5)
        .y_grid_spacer(grid_1_2_5)
        .height(height)
        .allow_scroll(false)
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

/// A key to a plot's lines on one row above it (a legend inside the plot covers the data):
/// a short line in each colour and its name in the text colour.
pub fn key(ui: &mut eframe::egui::Ui, items: &[(&str, eframe::egui::Color32)]) {
    use eframe::egui;
    ui.horizontal_wrapped(|ui| {
        for (i, (name, color)) in items.iter().enumerate() {
            // An item whole on the next row where it does not fit ("used (shaded)" split).
            let text = egui::WidgetText::from(*name).into_galley(
                ui,
                Some(egui::TextWrapMode::Extend),
                f32::INFINITY,
                egui::TextStyle::Body,
            );
            if i > 0
                && ui.available_width() < 22.0 + 2.0 * ui.spacing().item_spacing.x + text.size().x
            {
                ui.end_row();
            }
            let (rect, _) = ui.allocate_exact_size(egui::vec2(22.0, 14.0), egui::Sense::hover());
            ui.painter().line_segment(
                [rect.left_center(), rect.right_center()],
                egui::Stroke::new(3.0, *color),
            );
            ui.add(egui::Label::new(text));
            ui.add_space(6.0);
        }
    });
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

/// egui_plot's finest grid spacing, points: a spacer's `base_step_size` is this many points.
const GRID_MIN_PT: f64 = 8.0;
/// The spacing from which egui_plot writes a number on a vertical axis, points.
const Y_LABEL_PT: f64 = 20.0;

/// A 1-2-5 step's leading digit.
fn mantissa(step: f64) -> f64 {
    (step / 10f64.powf(step.log10().floor())).round()
}

/// The next coarser step of the 1-2-5 series that `step` divides (1 -> 2 -> 10 -> 20 -> 100,
/// 5 -> 10): nested steps never put two labels side by side.
fn coarser(step: f64) -> f64 {
    if mantissa(step) == 2.0 {
        step * 5.0
    } else {
        step * 2.0
    }
}

/// The next finer step of the series that divides `step`.
fn finer(step: f64) -> f64 {
    if mantissa(step) == 5.0 {
        step / 5.0
    } else {
        step / 2.0
    }
}

/// Grid marks at round numbers (egui_plot's default is powers of ten, which leaves a short
/// axis over a narrow range, like C_T's, with one number or none). The labelled step is the
/// smallest round step far enough apart for a number on a vertical axis (20 to 50 points), so
/// a plot 100 points tall shows at least two; finer lines divide it, coarser ones are its
/// multiples (egui_plot labels a horizontal axis from 60 points: one of those).
pub fn grid_1_2_5(input: egui_plot::GridInput) -> Vec<egui_plot::GridMark> {
    let (lo, hi) = input.bounds;
    // Units per GRID_MIN_PT points.
    let base = input.base_step_size.max(f64::MIN_POSITIVE);
    let label = crate::series::nice_step(base * Y_LABEL_PT / GRID_MIN_PT * (1.0 + 1e-9));
    let mut steps = Vec::new();
    let mut fine = finer(label);
    while fine >= base * (1.0 - 1e-9) {
        steps.insert(0, fine);
        fine = finer(fine);
    }
    let mut step = label;
    for _ in 0..5 {
        steps.push(step);
        step = coarser(step);
    }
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

    /// The points per unit a spacer is asked for, as egui_plot asks.
    fn input(bounds: (f64, f64), points_per_unit: f64) -> egui_plot::GridInput {
        egui_plot::GridInput {
            bounds,
            base_step_size: GRID_MIN_PT / points_per_unit,
        }
    }

    /// The marks egui_plot writes a number at on a vertical axis.
    fn labelled(marks: &[egui_plot::GridMark], points_per_unit: f64) -> Vec<f64> {
        let mut v: Vec<f64> = marks
            .iter()
            .filter(|m| m.step_size * points_per_unit > Y_LABEL_PT)
            .map(|m| m.value)
            .collect();
        v.sort_by(f64::total_cmp);
        v
    }

    #[test]
    fn a_short_axis_gets_at_least_two_round_numbers_never_side_by_side() {
        // Fig. 3's "after" plot: -3.5..3.5 nT/m over 110 points (it showed only "0").
        let ppu = 110.0 / 7.0;
        let marks = grid_1_2_5(input((-3.5, 3.5), ppu));
        assert_eq!(labelled(&marks, ppu), vec![-2.0, 0.0, 2.0]);
        // Every axis 100 to 400 points long over any range: two numbers or more, round, and
        // the labelled ones evenly spaced (nested steps: no 4 beside 5).
        for points in [100.0, 150.0, 260.0, 400.0] {
            for range in [0.37, 1.0, 3.3, 7.0, 12.0, 55.0, 480.0, 9000.0, 2.5e4] {
                let ppu = points / range;
                let marks = grid_1_2_5(input((-0.3 * range, 0.7 * range), ppu));
                let v = labelled(&marks, ppu);
                assert!(v.len() >= 2, "{points} pt over {range}: {v:?}");
                let gaps: Vec<f64> = v.windows(2).map(|w| w[1] - w[0]).collect();
                assert!(
                    gaps.iter().all(|g| (g / gaps[0] - 1.0).abs() < 1e-6),
                    "{points} pt over {range}: {v:?}"
                );
                assert!(
                    gaps[0] * ppu <= 50.0 + 1e-6,
                    "{points} pt over {range}: {v:?}"
                );
            }
        }
    }

    #[test]
    fn steps_nest_with_the_coarsest_winning() {
        let marks = grid_1_2_5(input((0.0, 100.0), 4.0));
        let steps: std::collections::BTreeSet<u64> =
            marks.iter().map(|m| m.step_size as u64).collect();
        // Labelled 10 (40 pt), finer 5 (20 pt; 1 would be 4 pt, under egui_plot's 8), coarser
        // 20, 100, 200 and 1000 (0 takes the coarsest, so 200 marks nothing here).
        assert_eq!(
            steps.into_iter().collect::<Vec<_>>(),
            vec![5, 10, 20, 100, 1000]
        );
        let at = |v: f64| marks.iter().find(|m| (m.value - v).abs() < 1e-9);
        assert_eq!(at(100.0).map(|m| m.step_size), Some(100.0));
        assert_eq!(at(40.0).map(|m| m.step_size), Some(20.0));
        assert_eq!(at(35.0).map(|m| m.step_size), Some(5.0));
        assert!(at(36.0).is_none());
    }
}
