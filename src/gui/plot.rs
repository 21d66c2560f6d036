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
        for (name, color) in items {
            let (rect, _) = ui.allocate_exact_size(egui::vec2(22.0, 14.0), egui::Sense::hover());
            ui.painter().line_segment(
                [rect.left_center(), rect.right_center()],
                egui::Stroke::new(3.0, *color),
            );
            ui.label(*name);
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

/// Grid marks at round numbers (egui_plot's default is powers of ten, which leaves a short
/// axis over a narrow range, like C_T's, with one number or none).
pub fn grid_1_2_5(input: egui_plot::GridInput) -> Vec<egui_plot::GridMark> {
    let (lo, hi) = input.bounds;
    let base = input.base_step_size.max(f64::MIN_POSITIVE);
    // The finest step of the 1-2-5 series and four coarser ones, each a multiple of the one
    // before (1, 2, 10, 20, 100 times it): egui_plot labels the marks of the steps that leave
    // room for a number, so a short axis over a wide range still gets a few (the step twice the
    // finest is the one usually labelled), and nested steps never put two labels side by side.
    let fine = crate::series::nice_step(base);
    let steps = [1.0, 2.0, 10.0, 20.0, 100.0].map(|m| m * fine);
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
        assert_eq!(at(164.0), Some(2.0));
        assert_eq!(at(165.0), Some(1.0));
        assert_eq!(at(170.0), Some(10.0));
        assert_eq!(at(161.0), None);
        let marks = grid_1_2_5(egui_plot::GridInput {
            bounds: (0.0, 100.0),
            base_step_size: 3.0,
        });
        let steps: std::collections::BTreeSet<u64> =
            marks.iter().map(|m| m.step_size as u64).collect();
        assert_eq!(
            steps.into_iter().collect::<Vec<_>>(),
            vec![5, 10, 50, 100, 500]
        );
    }
}
