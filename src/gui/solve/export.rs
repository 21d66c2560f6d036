//! Screen 3's outputs: the coefficient file and the report written from the last solve (with
//! "Replace it?" for a file that exists), and an earlier coefficient file opened for the live
//! C_T of screen 1.

use eframe::egui;
use std::path::PathBuf;

use egui::RichText;

use super::super::{App, Tab, keys};
use crate::coefficients::CoefficientFile;
use crate::error::Message;
use crate::geometry::Component;
use crate::report;

/// What the screen writes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Output {
    Coefficients,
    Report,
}

impl Output {
    /// What the screen says when there is nothing to write yet.
    fn nothing_yet(self) -> &'static str {
        match self {
            Output::Coefficients => "nothing to export yet: solve first (F9)",
            Output::Report => "no report yet: solve first (F9)",
        }
    }

    fn noun(self) -> &'static str {
        match self {
            Output::Coefficients => "coefficient file",
            Output::Report => "report",
        }
    }
}

impl App {
    /// The export paths, their buttons and what was written.
    pub(super) fn export_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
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
        // Both on one row, so the screen's first view holds them (one under the other where
        // the row is narrower than the two: 800 px at 190 %).
        let big = egui::vec2(190.0, 50.0);
        let row = ui.horizontal_wrapped(|ui| {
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
        });
        if std::mem::take(&mut self.solve.confirm_to_view) {
            // (Only as far as needed: a row in view stays where it is.)
            row.response.scroll_to_me(None);
        }
        let (export, save) = row.inner;
        // A path picked in the save dialog was agreed to there.
        if export || (picked_file.is_some() && has_result) {
            self.write_output(Output::Coefficients, picked_file.is_some());
        }
        if save || (picked_report.is_some() && has_result) {
            self.write_output(Output::Report, picked_report.is_some());
        }
        // The lines are always there, so nothing below moves when they fill.
        let good = super::super::theme::good(ui.visuals());
        for (written, what, field) in [
            (&self.solve.exported, "Coefficient file", &self.solve.export),
            (&self.solve.report_saved, "Report", &self.solve.report),
        ] {
            // (A file already at the path is not this solve's: said, so it is not taken for it.)
            let earlier = field.path().filter(|p| p.is_file());
            match (written, earlier) {
                (Some(p), _) => ui.colored_label(good, format!("{what} written: {}", p.display())),
                (None, Some(_)) => ui.weak(format!(
                    "{what} not written yet: a file is already at that path (not this solve's)"
                )),
                (None, None) => ui.weak(format!("{what} not written yet")),
            };
        }
    }

    /// Opening an earlier coefficient file, and what it holds.
    pub(super) fn earlier_file_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Earlier coefficient file");
        let folder = self.settings.export_folder.clone();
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
        // A log is refused before any question (gradcal never overwrites one).
        if let Err(e) = crate::fsutil::not_a_log(&path, &format!("the {}", output.noun())) {
            self.solve.confirm = None;
            self.fail(Tab::Solve, e.to_string());
            return None;
        }
        if path.is_file() && !replace {
            self.solve.confirm = Some((output, path));
            self.solve.confirm_to_view = true;
            return None;
        }
        self.solve.confirm = None;
        Some(path)
    }

    /// Writes `output` of the last solve to its path field's file: the coefficient file, or the
    /// report page (the one `--batch --report` writes).
    pub(super) fn write_output(&mut self, output: Output, replace: bool) {
        if self.solve.result.is_none() {
            self.fail(Tab::Solve, output.nothing_yet());
            return;
        }
        let Some(path) = self.output_path(output, replace) else {
            return;
        };
        let Some(r) = &self.solve.result else {
            return;
        };
        let written = match output {
            Output::Coefficients => r.cal.coefficients.write(&path),
            Output::Report => report::write(&path, &report::html(&r.cal.coefficients, &r.figures)),
        };
        let shown = match output {
            Output::Coefficients => &mut self.solve.exported,
            Output::Report => &mut self.solve.report_saved,
        };
        *shown = written.is_ok().then(|| path.clone());
        match written {
            Ok(()) => {
                if output == Output::Coefficients
                    && let Some(dir) = path.parent().filter(|d| d.is_dir())
                {
                    self.settings.export_folder = dir.to_path_buf();
                }
                self.news(
                    Tab::Solve,
                    format!("wrote the {} {}", output.noun(), path.display()),
                );
            }
            Err(e) => self.fail(
                Tab::Solve,
                format!(
                    "the {} {} is not written: {e}",
                    output.noun(),
                    path.display()
                ),
            ),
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
        // The answer is for the file the question named: a path changed in the field since
        // is asked about afresh (Replace wrote over the new one, never asked about).
        let field = match output {
            Output::Coefficients => &self.solve.export,
            Output::Report => &self.solve.report,
        };
        let asked_of_this = field.path().as_deref() == Some(path.as_path());
        match answer {
            Some(true) if asked_of_this => self.write_output(output, true),
            Some(true) => self.write_output(output, false),
            Some(false) => self.solve.confirm = None,
            None => {}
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
                    Err(e) => self.fail(
                        Tab::Solve,
                        Message::of(e.as_ref()).after(&format!("{}: ", path.display())),
                    ),
                }
                self.solve.opened = Some((file, path));
            }
            Err(e) => self.fail(Tab::Solve, Message::of(&e)),
        }
    }
}
