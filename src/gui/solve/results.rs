//! Screen 3's results: Table I, the p with their uncertainties, the frame, the offset change,
//! the warnings, the mixing under Details, and Fig. 3 on two vertical scales.

use eframe::egui;

use super::super::{App, plot};
use crate::geometry::Component;
use crate::report;
use crate::solve::{self, Calibration};

impl App {
    pub(super) fn results_ui(&mut self, ui: &mut egui::Ui) {
        let Some(r) = &self.solve.result else {
            ui.heading("Results");
            ui.label("Solve to see the results: the flight (screen 2) gives stage 1, the ground rotation gives stage 2.");
            return;
        };
        let cal = &r.cal;
        ui.heading(format!(
            "Results ({} ground model)",
            cal.quality.ground_model
        ));
        ui.label(format!(
            "Solved at {} from {}.",
            r.solved_utc,
            r.inputs_words()
        ));
        let flight_now = self.flight.data.as_ref().map(|d| &d.log.source);
        let ground_now = self.solve.ground.path();
        if flight_now != Some(&r.flight) || ground_now.as_ref() != Some(&r.ground) {
            ui.colored_label(
                ui.visuals().warn_fg_color,
                "The flight or the ground log chosen now is not the one these results come from: Solve again to use them (what is shown, and exported, is this solve's).",
            );
        }
        if self.settings.solver != r.options
            || self.solve.total_field != r.total_field
            || self.flight.selection() != r.selection
        {
            ui.colored_label(
                ui.visuals().warn_fg_color,
                "The solver's settings, the total field or the flight's samples (screen 2) have changed since this solve: Solve again for them to take effect (what is shown, and exported, is this solve's).",
            );
        }
        summary_ui(ui, cal);
        temperature_ui(ui, cal);
        tables_ui(ui, cal);
        offset_change_ui(ui, cal);
        warnings_ui(
            ui,
            cal,
            report::page::at_sensors_headline(
                &cal.quality.stage1.components,
                r.figures.fig3_at_sensors_rms_nt_m,
                r.figures.fig3_sensors_c,
            ),
        );
        if let Some(f) = &cal.quality.full_tensor {
            mixing_ui(ui, f);
        }
        ui.add_space(6.0);
        self.fig3_ui(ui);
    }

    /// Fig. 3 of one component, chosen above it.
    fn fig3_ui(&mut self, ui: &mut egui::Ui) {
        // (Wrapped: on a small screen at a large scale the last components went past the
        // right edge.)
        ui.horizontal_wrapped(|ui| {
            ui.add(
                egui::Label::new("Before and after calibration over the flight:")
                    .wrap_mode(egui::TextWrapMode::Extend),
            );
            for (i, c) in Component::ALL.iter().enumerate() {
                ui.selectable_value(&mut self.solve.figure_component, i, c.name());
            }
        });
        // As the paper's Fig. 3, two vertical scales: the raw component (thousands of nT/m)
        // above, the corrected one (about the noise floor, dashed) below, time axes linked.
        let k = self.solve.figure_component.min(5);
        let name = Component::ALL[k].name();
        let Some(r) = &self.solve.result else {
            return;
        };
        let report::BeforeAfter { before, after } = &r.figures.fig3[k];
        let floor = r.cal.quality.stage1.components.get(k).map(|f| f.noise_nt_m);
        let height = ((ui.clip_rect().height() - 330.0) / 2.0).clamp(140.0, 260.0);
        let link = ui.scope_id().with("fig3-time");
        let ink = ui.visuals().text_color();
        let plot = |id: &str, label: String| {
            plot::framed(id, height)
                .link_axis(link, [true, false])
                .y_axis_label(label)
        };
        plot("fig3-before", format!("{name} before, nT/m")).show(ui, |p| {
            plot::lines(p, "before calibration", plot::COMPONENT_COLORS[0], before);
        });
        plot("fig3-after", format!("{name} after, nT/m"))
            .x_axis_label("flight time, s (dashed: ± the noise floor)")
            .show(ui, |p| {
                plot::lines(p, "after calibration", plot::COMPONENT_COLORS[1], after);
                for y in floor.into_iter().flat_map(|f| [f, -f]) {
                    p.hline(
                        egui_plot::HLine::new("noise floor", y)
                            .color(ink)
                            .style(egui_plot::LineStyle::dashed_loose()),
                    );
                }
            });
        if let Some(note) =
            report::page::at_sensors_words(&r.cal.quality.stage1.components, &r.figures)
        {
            ui.add(egui::Label::new(egui::RichText::new(note).small()).wrap());
        }
    }
}

/// The heads' temperatures: the range the survey can trust, and each head's terms under
/// Details.
fn temperature_ui(ui: &mut egui::Ui, cal: &Calibration) {
    let j = &cal.quality.joint;
    let Some(t) = &j.temperature else {
        ui.colored_label(
            ui.visuals().warn_fg_color,
            "No temperature terms (version 1 file): the logs carry no head temperatures, so the coefficients hold at the calibration's temperature only.",
        );
        return;
    };
    ui.label(format!(
        "Temperature: terms at {:.1} degrees C; {}.",
        t.reference_c,
        solve::joint::coverage_words(t.calibrated_c, cal.survey_c)
    ));
    if let Some(words) = solve::joint::survey_words(j, cal.survey_c) {
        ui.label(super::super::for_operator(&words));
    }
    if let Some(words) = solve::joint::warming_words(j) {
        ui.label(super::super::for_operator(&words));
    }
    egui::CollapsingHeader::new("Temperature terms per head (Details)")
        .id_salt("temperature-terms")
        .show(ui, |ui| {
            ui.label(format!(
                "Flight {:.1} to {:.1} degrees C{}; {}.",
                t.flight_c[0],
                t.flight_c[1],
                t.ground_c
                    .map(|[a, b]| format!(", ground {a:.1} to {b:.1} degrees C"))
                    .unwrap_or_default(),
                t.lag_words()
            ));
            if let Some(words) = t.priors_words() {
                ui.label(format!("{words}."));
            }
            egui::Grid::new("temperature-heads")
                .striped(true)
                .show(ui, |ui| {
                    ui.label("head");
                    ui.label("scale x, y, z (ppm/°C)");
                    ui.label("offset x, y, z (nT/°C)");
                    ui.end_row();
                    for h in &t.heads {
                        ui.label(h.head.to_string());
                        ui.label(
                            (0..3)
                                .map(|a| {
                                    format!(
                                        "{:+.1} ± {:.1}",
                                        1e6 * h.scale_per_c[a],
                                        1e6 * h.scale_per_c_sigma[a]
                                    )
                                })
                                .collect::<Vec<_>>()
                                .join(", "),
                        );
                        ui.label(
                            (0..3)
                                .map(|a| {
                                    format!(
                                        "{:+.3} ± {:.3}",
                                        h.offset_nt_per_c[a], h.offset_nt_per_c_sigma[a]
                                    )
                                })
                                .collect::<Vec<_>>()
                                .join(", "),
                        );
                        ui.end_row();
                    }
                });
        });
}

/// What each stage used, the common scale's source and the corrected tensor's frame.
fn summary_ui(ui: &mut egui::Ui, cal: &Calibration) {
    let (s1, s2) = (&cal.quality.stage1, &cal.quality.stage2);
    ui.label(format!(
        "Stage 1, high-altitude flight: {} samples, {}",
        s1.samples_used, s1.selection
    ));
    ui.label(format!(
        "Stage 2, ground rotation: {} samples ({} with attitude), turned up to {:.0}°; common scale {}",
        s2.samples_used,
        s2.attitude_samples,
        s2.rotation_deg,
        match (s2.total_field_nt, s2.common_scale.source) {
            (Some(f), solve::ground::CommonScaleSource::TotalField) => format!("from the total field {f:.1} nT"),
            (Some(_), _) => format!(
                "from the fluxgates' tolerance (± {:.2} %: the total field could not be used, see the warnings)",
                100.0 * s2.common_scale.sigma
            ),
            (None, _) => format!(
                "from the fluxgates' tolerance (± {:.2} %: no total field given)",
                100.0 * s2.common_scale.sigma
            ),
        }
    ));
    ui.label(format!(
        "Frame of the corrected tensor: {}",
        match cal.quality.frame_source {
            solve::ground::mixing::FrameSource::Ahrs =>
                "AHRS (the reference fluxgates fitted against the attitude)",
            solve::ground::mixing::FrameSource::ReferenceFluxgates =>
                "reference fluxgates (no usable attitude: may be turned a few tenths of a degree)",
        }
    ));
}

/// Table I (stage 1) beside the scales with their uncertainties (stage 2).
/// Table I and the p side by side need this width, points; narrower, the p go below.
const TABLES_SIDE_BY_SIDE: f32 = 900.0;

fn tables_ui(ui: &mut egui::Ui, cal: &Calibration) {
    let (s1, s2) = (&cal.quality.stage1, &cal.quality.stage2);
    let layout = if ui.available_width() >= TABLES_SIDE_BY_SIDE {
        egui::Layout::left_to_right(egui::Align::Min)
    } else {
        egui::Layout::top_down(egui::Align::Min)
    };
    ui.with_layout(layout, |ui| {
        // Its headers on two lines where narrow: a grid does not wrap, and one wider than the
        // column (800 px at 180 %) would widen the whole screen past the window, cutting every
        // paragraph.
        table_1(ui, s1);
        ui.add_space(16.0);
        egui::Grid::new("scales")
            .num_columns(4)
            .striped(true)
            .min_row_height(22.0)
            .show(ui, |ui| {
                for h in ["Scale", "p", "± (1σ)", "± %"] {
                    ui.strong(h);
                }
                ui.end_row();
                for s in &s2.scales {
                    ui.label(s.component.scale_name());
                    ui.monospace(format!("{:.5}", s.p));
                    ui.monospace(format!("{:.5}", s.sigma));
                    ui.monospace(format!("{:.3}", 100.0 * s.sigma / s.p));
                    ui.end_row();
                }
            });
    });
}

/// The narrowest column (points) in which Table I's headers stand on one line.
const TABLE_1_ONE_LINE: f32 = 560.0;

/// Table I: stage 1's residuals before and after, per component and for C_T.
fn table_1(ui: &mut egui::Ui, s1: &crate::solve::stage1::Report) {
    // (Two lines each only where one would not fit: the wide table reads as before. Measured
    // before the grid: inside it, the width left is its first column's.)
    let narrow = ui.available_width() < TABLE_1_ONE_LINE;
    egui::Grid::new("table-1")
        .num_columns(4)
        .striped(true)
        .min_row_height(22.0)
        .min_col_width(80.0)
        .show(ui, |ui| {
            for h in [
                "Component",
                "RMS before\n(nT/m)",
                "RMS after\n(nT/m)",
                "Improvement\nratio",
            ] {
                ui.strong(if narrow {
                    h.to_string()
                } else {
                    h.replace('\n', " ")
                });
            }
            ui.end_row();
            for f in &s1.components {
                ui.label(f.component.name());
                ui.monospace(format!("{:.3}", f.rms_before_nt_m));
                ui.monospace(format!("{:.3}", f.rms_after_nt_m));
                ui.monospace(format!("{:.1}", f.improvement_ratio));
                ui.end_row();
            }
            ui.label("C_T");
            ui.monospace(format!("{:.3}", s1.ct.rms_before_nt_m));
            ui.monospace(format!("{:.3}", s1.ct.rms_after_nt_m));
            ui.monospace(format!("{:.1}", s1.ct.improvement_ratio));
            ui.end_row();
        });
}

/// C_T on the ground before and after, and the offset change since the flight.
fn offset_change_ui(ui: &mut egui::Ui, cal: &Calibration) {
    let s2 = &cal.quality.stage2;
    ui.label(format!(
        "C_T on the ground: mean {:.2} nT/m; its standard deviation over the rotation {:.3} nT/m before stage 2, {:.3} nT/m after",
        s2.ct_mean_nt_m, s2.ct_spread_before_nt_m, s2.ct_spread_after_nt_m
    ));
    ui.label(
        "Offset change since the flight, nT/m (fitted on the ground and left out of the coefficients, which keep the flight's offsets; tens of nT/m are usual, above 100 you are warned):",
    );
    // Six columns where they fit, else rows of three, else of two (800 px at 180 %).
    let per_row = match ui.available_width() {
        w if w >= 6.0 * 144.0 => 6,
        w if w >= 3.0 * 144.0 => 3,
        _ => 2,
    };
    egui::Grid::new("offset-change")
        .num_columns(per_row)
        .striped(true)
        .spacing([24.0, 4.0])
        .min_col_width(120.0)
        .show(ui, |ui| {
            for row in cal.quality.offset_change.chunks(per_row) {
                for o in row {
                    ui.strong(o.component.name());
                }
                ui.end_row();
                for o in row {
                    ui.monospace(format!("{:+.2} ± {:.2}", o.nt_m, o.sigma));
                }
                ui.end_row();
            }
        });
}

/// The solve's warnings, and the flight at the sensors' readings where it is far above the
/// floor (`at_sensors`: [`report::page::at_sensors_headline`]).
fn warnings_ui(ui: &mut egui::Ui, cal: &Calibration, at_sensors: Option<String>) {
    if cal.quality.warnings.is_empty() {
        match at_sensors {
            None => ui.colored_label(super::super::theme::good(ui.visuals()), "No warnings."),
            Some(_) => ui.label("No warnings from the solve's checks; but note:"),
        };
    }
    for w in &cal.quality.warnings {
        super::super::message(
            ui,
            &format!("Warning: {w}").into(),
            ui.visuals().warn_fg_color,
        );
    }
    if let Some(note) = at_sensors {
        super::super::message(ui, &note.into(), ui.visuals().warn_fg_color);
    }
}

/// The full-tensor mixing per baseline with its uncertainties, under Details.
fn mixing_ui(ui: &mut egui::Ui, f: &solve::ground::mixing::MixingFit) {
    egui::CollapsingHeader::new("Details: the full-tensor mixing per baseline")
        .id_salt("mixing")
        .show(ui, |ui| {
            ui.label(match f.worst_prior_ratio {
                Some(worst) => format!(
                    "Fitted on the invariants without attitude; the least determined cross-axis term's uncertainty is {:.0} % of its prior.",
                    100.0 * worst
                ),
                None => "Fitted against the attitude.".to_string(),
            });
            for (name, m, sd) in [
                ("M_x", &f.mixing.x, &f.sigma.x),
                ("M_z", &f.mixing.z, &f.sigma.z),
            ] {
                ui.label(name);
                for r in 0..3 {
                    let cells: Vec<String> = (0..3)
                        .map(|c| format!("{:+.5} ± {:.5}", m[r][c], sd[r][c]))
                        .collect();
                    ui.monospace(cells.join("   "));
                }
            }
        });
}
