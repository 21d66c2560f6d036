//! Screen 3: solve both stages on a background thread (progress, cancel), show the results laid
//! out like the paper's Table I with the p_uv and their uncertainties, warnings in words, and
//! before/after plots on two vertical scales like its Fig. 3; export the coefficient file and the
//! calibration report, or open an earlier coefficient file.

use eframe::egui;
use std::path::PathBuf;
use std::sync::Arc;

use egui::RichText;

use super::files::{Mode, PathField};
use super::jobs::Job;
use super::settings::Settings;
use super::{App, Tab, keys, plot};
use crate::coefficients::CoefficientFile;
use crate::geometry::Component;
use crate::log::{self, Log};
use crate::report;
use crate::solve::stage1::Selection;
use crate::solve::stage2::GroundModel;
use crate::solve::{self, Calibration};

/// A finished solve and its figures (the report's: the app draws the same).
pub struct SolveResult {
    pub cal: Calibration,
    pub flight: PathBuf,
    pub ground: PathBuf,
    pub figures: report::Figures,
}

/// Everything the solve thread needs.
struct Inputs {
    flight: Arc<Log>,
    ground: PathBuf,
    selection: Selection,
    ground_model: GroundModel,
    total_field_nt: Option<f64>,
    no_info_baselines: (f64, f64),
}

fn run(
    inputs: Inputs,
    progress: &dyn crate::progress::Progress,
    cancel: &crate::progress::Cancel,
) -> Result<SolveResult, String> {
    let mut ground = log::import_with(&inputs.ground, progress).map_err(|e| e.to_string())?;
    ground.baselines_when_missing(inputs.no_info_baselines);
    let mut settings = solve::Settings::default();
    settings.stage1.selection = inputs.selection.clone();
    settings.stage2.ground_model = inputs.ground_model;
    settings.stage2.total_field_nt = inputs.total_field_nt;
    let flight = &inputs.flight;
    let cal = solve::calibrate(flight, &ground, &settings, progress, cancel)
        .map_err(|e| e.to_string())?;
    progress.phase("the figures", 0);
    let figures = report::Figures::new(flight, &ground, &cal, &inputs.selection)
        .map_err(|e| e.to_string())?;
    Ok(SolveResult {
        cal,
        flight: flight.source.clone(),
        ground: inputs.ground,
        figures,
    })
}

/// State of screen 3.
pub struct SolvePane {
    pub ground: PathField,
    pub export: PathField,
    pub report: PathField,
    pub open_coefficients: PathField,
    pub ground_model: GroundModel,
    /// Total field override, nT (empty: the ground log's own reading).
    pub total_field: String,
    job: Option<Job<SolveResult>>,
    pub result: Option<SolveResult>,
    figure_component: usize,
    opened: Option<(CoefficientFile, PathBuf)>,
    pub exported: Option<PathBuf>,
    pub report_saved: Option<PathBuf>,
    /// An output whose file exists, waiting for the operator's "Replace".
    confirm: Option<(Output, PathBuf)>,
}

/// What the screen writes.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Output {
    Coefficients,
    Report,
}

impl Output {
    fn noun(self) -> &'static str {
        match self {
            Output::Coefficients => "coefficient file",
            Output::Report => "report",
        }
    }
}

impl SolvePane {
    pub fn new(settings: &Settings) -> SolvePane {
        let mut export = PathField::new(Mode::Save, "Coefficient file", &["json"]);
        export.text = settings
            .export_folder
            .join("coefficients.json")
            .display()
            .to_string();
        let mut report = PathField::new(Mode::Save, "Report", &["html"]);
        report.text = settings
            .export_folder
            .join("report.html")
            .display()
            .to_string();
        SolvePane {
            ground: PathField::new(Mode::Open, "Ground log", &["mcap", "csv"]),
            export,
            report,
            open_coefficients: PathField::new(Mode::Open, "Coefficient file", &["json"]),
            ground_model: GroundModel::Auto,
            total_field: String::new(),
            job: None,
            result: None,
            figure_component: 0,
            opened: None,
            exported: None,
            report_saved: None,
            confirm: None,
        }
    }

    pub fn is_solving(&self) -> bool {
        self.job.is_some()
    }
}

impl App {
    /// Solves both stages in the background on the imported flight and the named ground log.
    pub fn start_solve(&mut self, ctx: &egui::Context) {
        if self.solve.job.is_some() {
            return;
        }
        let Some(flight) = self.flight.data.as_ref().map(|d| d.log.clone()) else {
            self.fail(Tab::Solve, "import the flight log first (screen 2)");
            return;
        };
        let Some(ground) = self.solve.ground.path() else {
            self.fail(
                Tab::Solve,
                "record a ground rotation (screen 1) or give an earlier ground log",
            );
            return;
        };
        let total_field_nt = match self.solve.total_field.trim() {
            "" => None,
            t => match crate::log::parse_total_field_nt(t) {
                Ok(v) => Some(v),
                Err(e) => {
                    self.fail(Tab::Solve, format!("the total field override: {e}"));
                    return;
                }
            },
        };
        let inputs = Inputs {
            flight,
            ground,
            selection: self.flight.selection(),
            ground_model: self.solve.ground_model,
            total_field_nt,
            no_info_baselines: (self.settings.baseline_x_m, self.settings.baseline_z_m),
        };
        self.solve.result = None;
        self.solve.exported = None;
        self.solve.report_saved = None;
        self.solve.job = Some(Job::spawn("solver", ctx, move |progress, cancel| {
            run(inputs, progress, cancel)
        }));
        self.news(Tab::Solve, "solving…");
    }

    pub(super) fn poll_solve(&mut self) {
        let Some(result) = self.solve.job.as_ref().and_then(Job::poll) else {
            return;
        };
        let cancelled = self.solve.job.as_ref().is_some_and(Job::is_cancelling);
        self.solve.job = None;
        match result {
            Ok(r) => {
                let n = r.cal.warnings.len();
                self.news(
                    Tab::Solve,
                    format!(
                        "solved ({} ground model){}: export the coefficient file",
                        r.cal.ground_model,
                        match n {
                            0 => String::new(),
                            1 => ", 1 warning".into(),
                            _ => format!(", {n} warnings"),
                        }
                    ),
                );
                let from = r.flight.display().to_string();
                let _ = self
                    .ground
                    .set_coefficients(r.cal.coefficients.clone(), from);
                self.solve.result = Some(r);
            }
            Err(_) if cancelled => self.news(Tab::Solve, "solve cancelled"),
            Err(e) => self.fail(Tab::Solve, format!("not solved: {e}")),
        }
    }

    /// The path to write `output` to, unless it names an existing file the operator has not
    /// agreed to replace (then the screen asks, and nothing is written yet).
    fn output_path(&mut self, output: Output, replace: bool) -> Option<PathBuf> {
        let field = match output {
            Output::Coefficients => &self.solve.export,
            Output::Report => &self.solve.report,
        };
        let Some(path) = field.path() else {
            self.fail(Tab::Solve, format!("give the {} a name", output.noun()));
            return None;
        };
        if path.is_file() && !replace {
            self.solve.confirm = Some((output, path));
            return None;
        }
        self.solve.confirm = None;
        Some(path)
    }

    fn export(&mut self, replace: bool) {
        if self.solve.result.is_none() {
            self.fail(Tab::Solve, "nothing to export yet: solve first (F9)");
            return;
        }
        let Some(path) = self.output_path(Output::Coefficients, replace) else {
            return;
        };
        let Some(r) = &self.solve.result else {
            return;
        };
        match r.cal.coefficients.write(&path) {
            Ok(()) => {
                if let Some(dir) = path.parent().filter(|d| d.is_dir()) {
                    self.settings.export_folder = dir.to_path_buf();
                }
                self.news(Tab::Solve, format!("wrote {}", path.display()));
                self.solve.exported = Some(path);
            }
            Err(e) => {
                self.solve.exported = None;
                self.fail(
                    Tab::Solve,
                    format!(
                        "the coefficient file {} is not written: {e}",
                        path.display()
                    ),
                );
            }
        }
    }

    /// Writes the calibration report of the last solve: the page `--batch --report` writes.
    fn save_report(&mut self, replace: bool) {
        if self.solve.result.is_none() {
            self.fail(Tab::Solve, "no report yet: solve first (F9)");
            return;
        }
        let Some(path) = self.output_path(Output::Report, replace) else {
            return;
        };
        let Some(r) = &self.solve.result else {
            return;
        };
        let page = report::html(&r.cal.coefficients, &r.figures);
        match report::write(&path, &page) {
            Ok(()) => {
                self.news(Tab::Solve, format!("wrote the report {}", path.display()));
                self.solve.report_saved = Some(path);
            }
            Err(e) => {
                self.solve.report_saved = None;
                self.fail(Tab::Solve, format!("the report is not written: {e}"));
            }
        }
    }

    /// "Replace it?" under the button of an output whose file exists.
    fn confirm_ui(&mut self, ui: &mut egui::Ui, here: Output) {
        let Some((output, path)) = &self.solve.confirm else {
            return;
        };
        let output = *output;
        if output != here {
            return;
        }
        let warn = ui.visuals().warn_fg_color;
        let mut answer = None;
        egui::Frame::new()
            .stroke(egui::Stroke::new(2.0, warn))
            .inner_margin(6.0)
            .show(ui, |ui| {
                ui.add(
                    egui::Label::new(
                        RichText::new(format!(
                            "{} exists already. Replace it with this {}?",
                            path.display(),
                            output.noun()
                        ))
                        .color(warn),
                    )
                    .wrap(),
                );
                ui.horizontal(|ui| {
                    if ui.button("Replace").clicked() {
                        answer = Some(true);
                    }
                    if ui.button("Keep the old file").clicked() {
                        answer = Some(false);
                    }
                });
            });
        match (answer, output) {
            (Some(true), Output::Coefficients) => self.export(true),
            (Some(true), Output::Report) => self.save_report(true),
            (Some(false), _) => self.solve.confirm = None,
            (None, _) => {}
        }
    }

    fn open_coefficients(&mut self) {
        let Some(path) = self.solve.open_coefficients.path() else {
            self.fail(
                Tab::Solve,
                "type the coefficient file's path or browse for it",
            );
            return;
        };
        match CoefficientFile::read(&path) {
            Ok(file) => {
                let from = path.display().to_string();
                match self.ground.set_coefficients(file.clone(), from) {
                    Ok(()) => self.news(
                        Tab::Solve,
                        format!(
                            "opened {}: its coefficients give the live C_T on screen 1",
                            path.display()
                        ),
                    ),
                    Err(e) => self.fail(Tab::Solve, format!("{}: {e:#}", path.display())),
                }
                self.solve.opened = Some((file, path));
            }
            Err(e) => self.fail(Tab::Solve, format!("{e}")),
        }
    }

    pub(super) fn solve_ui(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        if self.take_key(keys::SOLVE) {
            self.start_solve(&ctx);
        }
        if self.take_key(keys::CANCEL)
            && let Some(job) = &self.solve.job
        {
            job.cancel();
        }
        if self.take_key(keys::EXPORT) {
            self.export(false);
        }
        // Side by side when there is room (1366 px up to about 125 %), else the results
        // below the inputs, so nothing needs a sideways scroll.
        if ui.available_width() >= super::SIDE_BY_SIDE {
            ui.horizontal_top(|ui| {
                ui.vertical(|ui| {
                    ui.set_width(400.0);
                    self.inputs_ui(ui, &ctx);
                });
                ui.separator();
                ui.vertical(|ui| self.results_ui(ui));
            });
        } else {
            self.inputs_ui(ui, &ctx);
            ui.separator();
            self.results_ui(ui);
        }
    }

    fn inputs_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        ui.heading("Inputs");
        match &self.flight.data {
            Some(d) => ui.label(format!("Flight: {}", d.log.source.display())),
            None => ui.colored_label(ui.visuals().warn_fg_color, "Flight: none yet (screen 2)"),
        };
        let folder = self.settings.recording_folder.clone();
        let solving = self.solve.is_solving();
        ui.add_enabled_ui(!solving, |ui| {
            self.solve.ground.show(
                ui,
                "Ground rotation log (the last recording, or an earlier one)",
                &folder,
            );
            ui.horizontal(|ui| {
                egui::ComboBox::from_label("Ground model")
                    .selected_text(match self.solve.ground_model {
                        GroundModel::Auto => "automatic",
                        GroundModel::FullTensor => "full tensor",
                        GroundModel::ScaleOnly => "scale only (the paper's)",
                    })
                    .show_ui(ui, |ui| {
                        let m = &mut self.solve.ground_model;
                        ui.selectable_value(m, GroundModel::Auto, "automatic");
                        ui.selectable_value(m, GroundModel::FullTensor, "full tensor");
                        ui.selectable_value(m, GroundModel::ScaleOnly, "scale only (the paper's)");
                    });
            });
            let l = ui.label("Total field override, nT (empty: the ground log's reading)");
            ui.add(
                egui::TextEdit::singleline(&mut self.solve.total_field)
                    .desired_width(f32::INFINITY),
            )
            .labelled_by(l.id);
        });
        ui.add_space(6.0);
        let big = egui::vec2(180.0, 50.0);
        ui.horizontal(|ui| {
            let solve = ui.add_enabled(
                !solving,
                egui::Button::new(RichText::new("Solve").size(20.0))
                    .shortcut_text(ctx.format_shortcut(&keys::SOLVE))
                    .min_size(big),
            );
            if solve.clicked() {
                self.start_solve(ctx);
            }
            if let Some(job) = &self.solve.job
                && ui
                    .add(
                        egui::Button::new(RichText::new("Cancel").size(20.0))
                            .shortcut_text(ctx.format_shortcut(&keys::CANCEL))
                            .min_size(big),
                    )
                    .clicked()
            {
                job.cancel();
            }
        });
        if let Some(job) = &self.solve.job {
            job.show(ui, "solving");
        }
        ui.separator();
        ui.heading("Export");
        let folder = self.settings.export_folder.clone();
        let picked_file = self
            .solve
            .export
            .show(ui, "Save the coefficient file as", &folder);
        let picked_report =
            self.solve
                .report
                .show(ui, "Save the calibration report (HTML) as", &folder);
        let has_result = self.solve.result.is_some();
        // "Replace it?" right above the buttons, where the eye is.
        self.confirm_ui(ui, Output::Coefficients);
        self.confirm_ui(ui, Output::Report);
        // Both on one row, so the screen's first view holds them.
        let big = egui::vec2(190.0, 50.0);
        let (export, save) = ui
            .horizontal(|ui| {
                let export = ui
                    .add_enabled(
                        has_result,
                        egui::Button::new(RichText::new("Export coefficients").size(17.0))
                            .shortcut_text(ctx.format_shortcut(&keys::EXPORT))
                            .min_size(big),
                    )
                    .clicked();
                let save = ui
                    .add_enabled(
                        has_result,
                        egui::Button::new(RichText::new("Save report").size(17.0)).min_size(big),
                    )
                    .on_hover_text(
                        "One HTML page with the tables, figures and warnings, to file with the survey",
                    )
                    .clicked();
                (export, save)
            })
            .inner;
        // A path picked in the save dialog was agreed to there.
        if export || (picked_file.is_some() && has_result) {
            self.export(picked_file.is_some());
        }
        if save || (picked_report.is_some() && has_result) {
            self.save_report(picked_report.is_some());
        }
        // The lines are always there, so nothing below moves when they fill.
        let good = super::theme::good(ui.visuals());
        for (written, what) in [
            (&self.solve.exported, "Coefficient file"),
            (&self.solve.report_saved, "Report"),
        ] {
            match written {
                Some(p) => ui.colored_label(good, format!("{what} written: {}", p.display())),
                None => ui.weak(format!("{what} not written yet")),
            };
        }
        ui.separator();
        ui.heading("Earlier coefficient file");
        let picked = self
            .solve
            .open_coefficients
            .show(ui, "Coefficient file to open", &folder);
        if ui.button("Open coefficient file").clicked() || picked.is_some() {
            self.open_coefficients();
        }
        if let Some((file, path)) = &self.solve.opened {
            ui.label(format!(
                "{}: instrument {}, created {}",
                path.display(),
                if file.instrument.serial.is_empty() {
                    "?"
                } else {
                    &file.instrument.serial
                },
                file.created_utc
            ));
            ui.label(format!(
                "scales {}",
                Component::ALL
                    .iter()
                    .map(|c| format!("{} {:.5}", c.name(), file.components.get(*c).scale))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }

    fn results_ui(&mut self, ui: &mut egui::Ui) {
        let Some(r) = &self.solve.result else {
            ui.heading("Results");
            ui.label("Solve to see the results: the flight (screen 2) gives stage 1, the ground rotation gives stage 2.");
            return;
        };
        let cal = &r.cal;
        ui.heading(format!("Results ({} ground model)", cal.ground_model));
        let s1 = &cal.stage1;
        let s2 = &cal.stage2;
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
                (Some(f), "total-field") => format!("from the total field {f:.1} nT"),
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
            match cal.frame_source {
                solve::full_tensor::FrameSource::Ahrs =>
                    "AHRS (the reference fluxgates fitted against the attitude)",
                solve::full_tensor::FrameSource::ReferenceFluxgates =>
                    "reference fluxgates (no usable attitude: may be turned a few tenths of a degree)",
            }
        ));
        ui.horizontal_top(|ui| {
            egui::Grid::new("table-1")
                .num_columns(4)
                .striped(true)
                .min_row_height(22.0)
                .min_col_width(80.0)
                .show(ui, |ui| {
                    for h in [
                        "Component",
                        "RMS before (nT/m)",
                        "RMS after (nT/m)",
                        "Improvement ratio",
                    ] {
                        ui.strong(h);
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
        ui.label(format!(
            "C_T on the ground: mean {:.2} nT/m; its standard deviation over the rotation {:.3} nT/m before stage 2, {:.3} nT/m after",
            s2.ct_mean_nt_m, s2.ct_spread_before_nt_m, s2.ct_spread_after_nt_m
        ));
        ui.label(
            "Offset change since the flight, nT/m (fitted on the ground and left out of the coefficients, which keep the flight's offsets; tens of nT/m are usual, above 100 you are warned):",
        );
        egui::Grid::new("offset-change")
            .num_columns(6)
            .striped(true)
            .spacing([24.0, 4.0])
            .min_col_width(120.0)
            .show(ui, |ui| {
                for o in &cal.offset_change {
                    ui.strong(o.component.name());
                }
                ui.end_row();
                for o in &cal.offset_change {
                    ui.monospace(format!("{:+.2} ± {:.2}", o.nt_m, o.sigma));
                }
                ui.end_row();
            });
        if cal.warnings.is_empty() {
            ui.colored_label(super::theme::good(ui.visuals()), "No warnings.");
        }
        for w in &cal.warnings {
            super::message(ui, &format!("Warning: {w}"), ui.visuals().warn_fg_color);
        }
        if let Some(f) = &cal.full_tensor {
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
        ui.add_space(6.0);
        ui.horizontal(|ui| {
            ui.label("Before and after calibration over the flight:");
            for (i, c) in Component::ALL.iter().enumerate() {
                ui.selectable_value(&mut self.solve.figure_component, i, c.name());
            }
        });
        // As the paper's Fig. 3, two vertical scales: the raw component (thousands of nT/m)
        // above, the corrected one (about the noise floor, dashed) below, time axes linked.
        let k = self.solve.figure_component.min(5);
        let name = Component::ALL[k].name();
        let report::BeforeAfter { before, after } = &r.figures.fig3[k];
        let floor = s1.components.get(k).map(|f| f.noise_nt_m);
        let height = ((ui.clip_rect().height() - 330.0) / 2.0).clamp(140.0, 260.0);
        let link = ui.scope_id().with("fig3-time");
        let ink = ui.visuals().text_color();
        let plot = |id: &str, label: String| {
            egui_plot::Plot::new(id)
                .y_axis_min_width(80.0)
                .x_grid_spacer(plot::grid_1_2_5)
                .y_grid_spacer(plot::grid_1_2_5)
                .height(height)
                .allow_scroll(false)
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
    }
}
