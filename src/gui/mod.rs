//! The desktop app (egui/eframe): connect the gradiometer, be guided through the ground rotation
//! while it is recorded, import the high-altitude flight, solve both stages in the background,
//! export the coefficient file. It calls the same import, link, coverage, solver and coefficient
//! code as the batch and terminal modes; nothing here computes anything of its own.
//!
//! [`App::show`] draws one frame into a `Ui`, so eframe, the kittest tests and the frame
//! benchmark all run the same code.

use eframe::egui;
mod files;
mod flight;
mod ground;
mod jobs;
pub mod plot;
pub mod settings;
mod solve;
mod theme;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use egui::{Key, KeyboardShortcut, Modifiers};

pub use ground::Connection;
use settings::Settings;

/// The app's screens, in the order of the work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    Ground,
    Flight,
    Solve,
}

impl Tab {
    const ALL: [Tab; 3] = [Tab::Ground, Tab::Flight, Tab::Solve];

    fn title(self) -> &'static str {
        match self {
            Tab::Ground => "1  Ground rotation",
            Tab::Flight => "2  Flight log",
            Tab::Solve => "3  Solve and export",
        }
    }
}

/// Keyboard shortcuts of the main actions (shown on their buttons).
pub mod keys {
    use super::*;
    pub const START: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::F5);
    pub const PAUSE: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::F6);
    pub const FINISH: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::F7);
    pub const SOLVE: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::F9);
    pub const CANCEL: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::Escape);
    pub const EXPORT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::S);
    pub const OPEN_FLIGHT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::O);
    pub const TABS: [KeyboardShortcut; 3] = [
        KeyboardShortcut::new(Modifiers::COMMAND, Key::Num1),
        KeyboardShortcut::new(Modifiers::COMMAND, Key::Num2),
        KeyboardShortcut::new(Modifiers::COMMAND, Key::Num3),
    ];
}

/// A message in the status line.
#[derive(Debug, Clone)]
struct Status {
    text: String,
    error: bool,
}

/// The whole app.
pub struct App {
    pub settings: Settings,
    settings_path: Option<PathBuf>,
    saved_settings: Settings,
    last_settings_check: Instant,
    pub tab: Tab,
    status: Option<Status>,
    /// Actions asked for by keyboard this frame.
    pressed: Vec<KeyboardShortcut>,
    pub ground: ground::GroundPane,
    pub flight: flight::FlightPane,
    pub solve: solve::SolvePane,
    applied_style: Option<(settings::ThemeChoice, f32)>,
    settings_open: bool,
}

impl App {
    /// The app with settings from `settings_path` (none: defaults, not saved).
    pub fn new(settings_path: Option<PathBuf>) -> App {
        let (settings, note) = match &settings_path {
            Some(p) => Settings::load(p),
            None => (Settings::default(), None),
        };
        let mut app = App {
            ground: ground::GroundPane::new(&settings),
            flight: flight::FlightPane::new(),
            solve: solve::SolvePane::new(&settings),
            saved_settings: settings.clone(),
            settings,
            settings_path,
            last_settings_check: Instant::now(),
            tab: Tab::Ground,
            status: None,
            pressed: Vec::new(),
            applied_style: None,
            settings_open: false,
        };
        if let Some(n) = note {
            app.error(n);
        }
        app
    }

    fn info(&mut self, text: impl Into<String>) {
        self.status = Some(Status {
            text: text.into(),
            error: false,
        });
    }

    fn error(&mut self, text: impl Into<String>) {
        self.status = Some(Status {
            text: text.into(),
            error: true,
        });
    }

    /// The status line's text (for tests and the benchmark).
    pub fn status_text(&self) -> Option<&str> {
        self.status.as_ref().map(|s| s.text.as_str())
    }

    /// Whether a keyboard shortcut was pressed this frame (and takes it).
    fn take_key(&mut self, k: KeyboardShortcut) -> bool {
        match self.pressed.iter().position(|p| *p == k) {
            Some(i) => {
                self.pressed.remove(i);
                true
            }
            None => false,
        }
    }

    fn save_settings_if_changed(&mut self) {
        if self.last_settings_check.elapsed() < Duration::from_millis(500) {
            return;
        }
        self.last_settings_check = Instant::now();
        if self.settings == self.saved_settings {
            return;
        }
        self.saved_settings = self.settings.clone();
        if let Some(p) = &self.settings_path
            && let Err(e) = self.settings.save(p)
        {
            let msg = format!("settings not saved to {}: {e}", p.display());
            self.error(msg);
        }
    }

    /// Draws one frame.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        // egui's own Ctrl +/- zoom changes the scale too: keep the setting in step.
        let zoom = ctx.zoom_factor();
        if let Some((theme, applied)) = self.applied_style
            && (zoom - applied).abs() > 1e-3
        {
            self.settings.ui_scale = zoom;
            self.applied_style = Some((theme, zoom));
        }
        let choice = (self.settings.theme, self.settings.ui_scale);
        if self.applied_style != Some(choice) {
            theme::apply(&ctx, choice.0, choice.1);
            self.applied_style = Some(choice);
        }
        self.pressed = ctx.input_mut(|i| {
            let mut all = vec![
                keys::START,
                keys::PAUSE,
                keys::FINISH,
                keys::SOLVE,
                keys::CANCEL,
                keys::EXPORT,
                keys::OPEN_FLIGHT,
            ];
            all.extend(keys::TABS);
            all.into_iter().filter(|k| i.consume_shortcut(k)).collect()
        });
        for (k, tab) in keys::TABS.into_iter().zip(Tab::ALL) {
            if self.take_key(k) {
                self.tab = tab;
            }
        }
        // Background work first: the link's samples, finished jobs.
        self.poll_ground(&ctx);
        self.poll_flight();
        self.poll_solve();

        egui::Panel::top("top").show(ui, |ui| self.top_bar(ui));
        egui::Panel::bottom("status").show(ui, |ui| self.status_bar(ui));
        egui::CentralPanel::default().show(ui, |ui| {
            egui::ScrollArea::both()
                .auto_shrink([false, false])
                .show(ui, |ui| match self.tab {
                    Tab::Ground => self.ground_ui(ui),
                    Tab::Flight => self.flight_ui(ui),
                    Tab::Solve => self.solve_ui(ui),
                });
        });
        self.settings_window(&ctx);
        self.save_settings_if_changed();
    }

    /// The settings that have no place on a screen.
    fn settings_window(&mut self, ctx: &egui::Context) {
        let mut open = self.settings_open;
        egui::Window::new("Settings")
            .open(&mut open)
            .resizable(false)
            .show(ctx, |ui| {
                let s = &mut self.settings;
                ui.label("Baselines for logs without instrument info (CSV logs):");
                egui::Grid::new("settings-grid")
                    .num_columns(2)
                    .show(ui, |ui| {
                        for (name, value) in [
                            ("x baseline (fluxgates 0-1)", &mut s.baseline_x_m),
                            ("z baseline (fluxgates 2-3)", &mut s.baseline_z_m),
                        ] {
                            let l = ui.label(name);
                            ui.add(
                                egui::DragValue::new(value)
                                    .range(0.01..=2.0)
                                    .speed(0.001)
                                    .fixed_decimals(3)
                                    .suffix(" m"),
                            )
                            .labelled_by(l.id);
                            ui.end_row();
                        }
                    });
                ui.separator();
                for (name, folder) in [
                    ("New recordings go to", &s.recording_folder),
                    ("Flight logs from", &s.flight_folder),
                    ("Coefficient files to", &s.export_folder),
                ] {
                    ui.label(format!("{name} {}", folder.display()));
                }
                ui.separator();
                ui.weak(match &self.settings_path {
                    Some(p) => format!("Kept in {}", p.display()),
                    None => "Not kept: no config folder is known".to_string(),
                });
            });
        self.settings_open = open;
    }

    fn top_bar(&mut self, ui: &mut egui::Ui) {
        ui.add_space(4.0);
        ui.horizontal(|ui| {
            ui.heading("gradcal");
            ui.add_space(12.0);
            for (tab, key) in Tab::ALL.into_iter().zip(keys::TABS) {
                let button = egui::Button::selectable(
                    self.tab == tab,
                    egui::RichText::new(tab.title()).size(17.0),
                )
                .min_size(egui::vec2(0.0, 40.0));
                if ui
                    .add(button)
                    .on_hover_text(ui.ctx().format_shortcut(&key))
                    .clicked()
                {
                    self.tab = tab;
                }
            }
            ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                let s = &mut self.settings;
                if ui
                    .button("A+")
                    .on_hover_text("larger text and controls")
                    .clicked()
                {
                    s.ui_scale = (s.ui_scale + 0.1).min(2.5);
                }
                ui.label(format!("{:.0} %", 100.0 * s.ui_scale));
                if ui
                    .button("A−")
                    .on_hover_text("smaller text and controls")
                    .clicked()
                {
                    s.ui_scale = (s.ui_scale - 0.1).max(0.6);
                }
                ui.label("Scale");
                ui.separator();
                ui.toggle_value(&mut self.settings_open, "Settings");
                ui.separator();
                ui.selectable_value(&mut s.theme, settings::ThemeChoice::Dark, "Dark");
                ui.selectable_value(&mut s.theme, settings::ThemeChoice::Sunlight, "Sunlight");
            });
        });
        ui.add_space(4.0);
    }

    fn status_bar(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            match &self.status {
                Some(s) if s.error => {
                    ui.colored_label(ui.visuals().error_fg_color, &s.text);
                }
                Some(s) => {
                    ui.label(&s.text);
                }
                None => {
                    ui.weak("F5 start · F6 pause · F7 finish recording · F9 solve · Ctrl+S export · Ctrl+1/2/3 screens");
                }
            }
            if self.status.is_some() && ui.small_button("Dismiss").on_hover_text("dismiss").clicked() {
                self.status = None;
            }
        });
    }
}

impl Drop for App {
    fn drop(&mut self) {
        // Whatever is being recorded is closed properly.
        self.ground.disconnect();
        if let Some(p) = &self.settings_path
            && self.settings != self.saved_settings
        {
            let _ = self.settings.save(p);
        }
    }
}

/// eframe's side: the window calls [`App::show`].
struct Window(App);

impl eframe::App for Window {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.0.show(ui);
    }
}

/// Opens the desktop window and runs it until it is closed.
pub fn run() -> anyhow::Result<()> {
    // Without a terminal, the log file is where a failure's details go.
    if let Some(path) = crate::logfile::default_path()
        && let Err(e) = crate::logfile::start(&path)
    {
        eprintln!("warning: no log file: {e}");
    }
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("gradcal — gradiometer calibration")
            .with_inner_size([1366.0, 768.0])
            .with_min_inner_size([1024.0, 640.0]),
        ..Default::default()
    };
    eframe::run_native(
        "gradcal",
        options,
        Box::new(|_cc| Ok(Box::new(Window(App::new(settings::default_path()))))),
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "cannot open the window ({e}): no display? `gradcal --batch`, `gradcal record` and the other subcommands run in a terminal"
        )
    })
}
