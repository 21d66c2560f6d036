//! Screen 3: solve both stages on a background thread (progress, cancel), show the results laid
//! out like the paper's Table I with the p_uv and their uncertainties, warnings in words, and
//! before/after plots on two vertical scales like its Fig. 3; export the coefficient file and the
//! calibration report, or open an earlier coefficient file. Here: the solve and its inputs;
//! `results.rs` draws the results, `export.rs` the outputs and the earlier file.

mod export;
mod results;

use export::Output;

use eframe::egui;
use std::path::PathBuf;
use std::sync::Arc;

use egui::RichText;

use super::files::{Mode, PathField};
use super::jobs::Job;
use super::settings::Settings;
use super::{App, Tab, keys};
use crate::coefficients::CoefficientFile;
use crate::error::Message;
use crate::log::{self, Log};
use crate::report;
use crate::solve::ground::GroundModel;
use crate::solve::stage1::Selection;
use crate::solve::{self, Calibration};

/// The inputs' column beside the results: wide enough for the ground log's and the total
/// field's labels on one line each at 100 %.
const INPUTS_WIDTH: f32 = 440.0;

/// A finished solve and its figures (the report's: the app draws the same).
pub struct SolveResult {
    pub cal: Calibration,
    pub flight: PathBuf,
    pub ground: PathBuf,
    pub figures: report::Figures,
    /// When it was solved (UTC, RFC 3339): results stay until a solve succeeds, so the screen
    /// says which solve they are.
    pub solved_utc: String,
    /// The solver's settings and the total-field override it was solved with (the screen says
    /// when they have changed since).
    pub options: crate::solve::options::Options,
    pub total_field: String,
    pub selection: Selection,
}

/// Everything the solve thread needs.
struct Inputs {
    flight: Arc<Log>,
    ground: PathBuf,
    settings: solve::Settings,
    selection: Selection,
    no_info_baselines: (f64, f64),
    options: crate::solve::options::Options,
    total_field: String,
}

fn run(
    inputs: Inputs,
    progress: &dyn crate::progress::Progress,
    cancel: &crate::progress::Cancel,
) -> Result<SolveResult, Message> {
    let mut ground =
        log::bounded::import_to_solve(&inputs.ground, progress).map_err(|e| Message::of(&e))?;
    ground.baselines_when_missing(inputs.no_info_baselines);
    let flight = &inputs.flight;
    let cal = solve::calibrate(flight, &ground, &inputs.settings, progress, cancel)
        .map_err(|e| Message::of(&e))?;
    progress.phase("the figures", 0);
    let figures = report::Figures::new(flight, &ground, &cal, &inputs.selection)
        .map_err(|e| Message::of(&e))?;
    Ok(SolveResult {
        cal,
        flight: flight.source.clone(),
        ground: inputs.ground,
        figures,
        solved_utc: crate::coefficients::now_utc(),
        options: inputs.options,
        total_field: inputs.total_field,
        selection: inputs.selection,
    })
}

/// State of screen 3.
pub struct SolvePane {
    pub ground: PathField,
    pub export: PathField,
    pub report: PathField,
    pub open_coefficients: PathField,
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
    /// Whether the buttons are to be scrolled into view below a question just asked (it
    /// pushes them down, off a 768-line screen).
    confirm_to_view: bool,
}

impl SolvePane {
    pub fn new(settings: &Settings) -> SolvePane {
        // Each output's field starts with its usual name in the export folder.
        let output = |label: &'static str, ext: &'static [&'static str], name: &str| {
            let mut field = PathField::new(Mode::Save, label, ext);
            field.text = settings.export_folder.join(name).display().to_string();
            field
        };
        let export = output("Coefficient file", &["json"], "coefficients.json");
        let report = output("Report", &["html"], "report.html");
        SolvePane {
            ground: PathField::new(Mode::Open, "Ground log", &["mcap", "csv"]),
            export,
            report,
            open_coefficients: PathField::new(Mode::Open, "Coefficient file", &["json"]),
            total_field: String::new(),
            job: None,
            result: None,
            figure_component: 0,
            opened: None,
            exported: None,
            report_saved: None,
            confirm: None,
            confirm_to_view: false,
        }
    }

    pub fn is_solving(&self) -> bool {
        self.job.is_some()
    }

    /// What a failed or cancelled solve left in place, in words ("" when there were no
    /// results).
    fn kept_words(&self) -> String {
        match &self.result {
            Some(r) => format!(
                ". The results shown are still those of the solve at {} ({}), and can be exported",
                r.solved_utc,
                r.inputs_words()
            ),
            None => String::new(),
        }
    }
}

impl SolveResult {
    /// The logs it was solved from, by file name.
    pub fn inputs_words(&self) -> String {
        let name = |p: &PathBuf| {
            p.file_name().map_or_else(
                || p.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        };
        format!(
            "flight {}, ground {}",
            name(&self.flight),
            name(&self.ground)
        )
    }
}

impl App {
    /// Solves both stages in the background on the imported flight and the named ground log.
    pub fn start_solve(&mut self, ctx: &egui::Context) {
        if self.solve.job.is_some() {
            return;
        }
        let Some(flight) = self.flight.data.as_ref().map(|d| d.log.clone()) else {
            self.fail(Tab::Solve, super::flight::NO_FLIGHT_YET);
            return;
        };
        // In the words of screen 2's fields (seconds after the log's start), not the log's
        // clock the solver would name.
        if let Some(why) = self.flight.range_problem() {
            self.fail(
                Tab::Solve,
                format!("{}: {why}", super::flight::RANGE_NOT_SOLVED),
            );
            return;
        }
        let Some(ground) = self.solve.ground.path() else {
            self.fail(
                Tab::Solve,
                "record a ground rotation (screen 1) or give an earlier ground log",
            );
            return;
        };
        let total_field_nt =
            match crate::log::parse_optional_total_field_nt(&self.solve.total_field) {
                Ok(v) => v,
                Err(e) => {
                    self.fail(Tab::Solve, format!("the total field override: {e}"));
                    return;
                }
            };
        let selection = self.flight.selection();
        let settings = match self
            .settings
            .solver
            .settings(selection.clone(), total_field_nt)
        {
            Ok(s) => s,
            Err(e) => {
                self.fail(
                    Tab::Solve,
                    format!("not solved: {}", super::setting_out_of_range(&e)),
                );
                return;
            }
        };
        let inputs = Inputs {
            flight,
            ground,
            settings,
            selection,
            no_info_baselines: (self.settings.baseline_x_m, self.settings.baseline_z_m),
            options: self.settings.solver.clone(),
            total_field: self.solve.total_field.clone(),
        };
        // What is shown stays until a solve succeeds: a failed one loses nothing.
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
                let n = r.cal.quality.warnings.len();
                self.news(
                    Tab::Solve,
                    format!(
                        "solved ({} ground model){}; export the coefficient file (Ctrl+S)",
                        r.cal.quality.ground_model,
                        match n {
                            0 => String::new(),
                            1 => " with 1 warning (in the results)".into(),
                            _ => format!(" with {n} warnings (in the results)"),
                        }
                    ),
                );
                let from = r.flight.display().to_string();
                let _ = self
                    .ground
                    .set_coefficients(r.cal.coefficients.clone(), from);
                self.solve.result = Some(r);
                self.solve.exported = None;
                self.solve.report_saved = None;
            }
            Err(_) if cancelled => self.news(
                Tab::Solve,
                format!("solve cancelled{}", self.solve.kept_words()),
            ),
            Err(e) => {
                let kept = self.solve.kept_words();
                self.fail(
                    Tab::Solve,
                    Message {
                        words: format!("not solved: {}{kept}", e.words),
                        ..e
                    },
                );
            }
        }
    }

    /// Screen 3's keys (F9 solve, Ctrl+S export), taken after the frame's fields
    /// ([`App::show`]). They work on every screen, as the status line says, and go to screen
    /// 3, where the solve's progress, a question or a failure is (on screens 1 and 2 they did
    /// nothing).
    pub(super) fn solve_keys(&mut self, ctx: &egui::Context) {
        if self.take_key(keys::SOLVE) {
            self.tab = Tab::Solve;
            self.start_solve(ctx);
        }
        if self.take_key(keys::EXPORT) {
            self.tab = Tab::Solve;
            self.write_output(Output::Coefficients, false);
        }
    }

    pub(super) fn solve_ui(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        if self.take_key(keys::CANCEL)
            && let Some(job) = &self.solve.job
        {
            job.cancel();
        }
        // Side by side when there is room (1366 px up to about 125 %), else the results
        // below the inputs, so nothing needs a sideways scroll.
        if ui.available_width() >= super::SIDE_BY_SIDE {
            ui.horizontal_top(|ui| {
                ui.vertical(|ui| {
                    // The Export buttons stay in the first view above a failure's words.
                    ui.set_width(INPUTS_WIDTH);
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
                    .selected_text(match self.settings.solver.ground_model {
                        GroundModel::Auto => "automatic",
                        GroundModel::FullTensor => "full tensor",
                        GroundModel::ScaleOnly => "scale only (the paper's)",
                    })
                    .show_ui(ui, |ui| {
                        let m = &mut self.settings.solver.ground_model;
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
        // The progress has its place whether or not a solve runs: nothing below it moves
        // when one starts.
        let slot = egui::vec2(
            ui.available_width(),
            2.0 * ui.spacing().interact_size.y + 12.0,
        );
        ui.allocate_ui_with_layout(slot, egui::Layout::top_down(egui::Align::Min), |ui| {
            ui.set_min_size(slot);
            if let Some(job) = &self.solve.job {
                job.show(ui, "solving");
            }
        });
        ui.separator();
        self.export_ui(ui, ctx);
        ui.separator();
        self.earlier_file_ui(ui);
    }
}
