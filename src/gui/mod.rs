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

use crate::error::Message;

/// Width (points) from which screens 1 and 3 put their two columns side by side; below it
/// (1366 px above about 125 %) the second column goes under the first.
const SIDE_BY_SIDE: f32 = 1060.0;

/// The narrowest top bar (points) that has room for the app's name beside the tabs.
const NAMED_TOP_BAR: f32 = 640.0;

/// The least room (points) the status line's news takes beside a recording's words.
const NEWS_BESIDE_RECORDING: f32 = 160.0;

/// The size of the tabs' titles, points.
const TAB_TEXT_SIZE: f32 = 17.0;

/// The most height a failure's words take at the foot of a screen before they scroll: about
/// five lines, so a long refusal leaves the screen above it usable.
const PROBLEM_HEIGHT: f32 = 110.0;

/// The app's screens, in the order of the work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    Ground,
    Flight,
    Solve,
}

impl Tab {
    pub const ALL: [Tab; 3] = [Tab::Ground, Tab::Flight, Tab::Solve];

    fn index(self) -> usize {
        self as usize
    }

    fn title(self) -> &'static str {
        match self {
            Tab::Ground => "1  Ground rotation",
            Tab::Flight => "2  Flight log",
            Tab::Solve => "3  Solve and export",
        }
    }

    /// The title where the full ones do not fit in the top bar (800 px at 180 %).
    fn short_title(self) -> &'static str {
        match self {
            Tab::Ground => "1  Ground",
            Tab::Flight => "2  Flight",
            Tab::Solve => "3  Solve",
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

/// The whole app.
pub struct App {
    pub settings: Settings,
    settings_path: Option<PathBuf>,
    saved_settings: Settings,
    last_settings_check: Instant,
    pub tab: Tab,
    /// Short news of the last thing that went well, in the status line.
    status: Option<String>,
    /// The last failure on each screen, shown on that screen (wrapped, in full) until it is
    /// dismissed or the next thing done there goes well.
    problems: [Option<Message>; 3],
    /// Actions asked for by keyboard this frame.
    pressed: Vec<KeyboardShortcut>,
    pub ground: ground::GroundPane,
    pub flight: flight::FlightPane,
    pub solve: solve::SolvePane,
    applied_style: Option<(settings::ThemeChoice, f32)>,
    settings_open: bool,
    /// Where the top bar ends, points (one row or two, with the scale): the Settings window
    /// opens below it.
    top_bar_bottom: f32,
    /// The Settings window's head-terms file, and why the last one was not taken.
    head_terms_field: files::PathField,
    head_terms_problem: Option<String>,
    /// The window was asked to close while recording: whether the operator is being asked,
    /// and whether they said to finish and quit.
    close_asked: bool,
    close_confirmed: bool,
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
            problems: Default::default(),
            pressed: Vec::new(),
            applied_style: None,
            settings_open: false,
            top_bar_bottom: 64.0,
            head_terms_field: files::PathField::new(files::Mode::Open, "head terms", &["json"]),
            head_terms_problem: None,
            close_asked: false,
            close_confirmed: false,
        };
        if let Some(n) = note {
            app.fail(Tab::Ground, n);
        }
        app
    }

    /// Something done on `tab` went well: short news in the status line, and the screen's
    /// last failure is over.
    fn news(&mut self, tab: Tab, text: impl Into<String>) {
        self.problems[tab.index()] = None;
        self.status = Some(text.into());
    }

    /// Something done on `tab` failed: the screen shows it until dismissed or the next success
    /// there; the status line says where when it is another screen.
    fn fail(&mut self, tab: Tab, message: impl Into<Message>) {
        let message = message.into();
        self.problems[tab.index()] = Some(Message {
            words: for_operator(&message.words),
            ..message
        });
        self.status = (tab != self.tab).then(|| {
            format!(
                "something went wrong on screen {} ({}): see there",
                tab.index() + 1,
                &tab.title()[3..]
            )
        });
    }

    /// The status line's text (for tests and the benchmark).
    pub fn status_text(&self) -> Option<&str> {
        self.status.as_deref()
    }

    /// The words of the failure a screen shows, if any (for tests).
    pub fn problem(&self, tab: Tab) -> Option<&str> {
        self.problems[tab.index()]
            .as_ref()
            .map(|m| m.words.as_str())
    }

    /// The screen's last failure, wrapped, in the error colour, with a Dismiss button at its
    /// top right: in view however long the words (only they scroll, under it).
    fn problem_ui(&mut self, ui: &mut egui::Ui) {
        let i = self.tab.index();
        let Some(problem) = &self.problems[i] else {
            return;
        };
        let visuals = ui.visuals();
        let color = visuals.error_fg_color;
        let mut dismiss = false;
        egui::Frame::new()
            .fill(theme::problem_fill(visuals))
            .stroke(egui::Stroke::new(2.0, color))
            .inner_margin(8.0)
            .show(ui, |ui| {
                ui.set_width(ui.available_width());
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Min), |ui| {
                    dismiss = ui.button("Dismiss").clicked();
                    ui.with_layout(egui::Layout::top_down(egui::Align::Min), |ui| {
                        egui::ScrollArea::vertical()
                            .max_height(PROBLEM_HEIGHT)
                            .show(ui, |ui| {
                                ui.set_width(ui.available_width());
                                message(ui, problem, color);
                            });
                    });
                });
            });
        if dismiss {
            self.problems[i] = None;
        }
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
            self.fail(self.tab, msg);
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
            // Within the scales every screen is laid out for (the list's): past them, the
            // zoom is set back.
            let kept = zoom.clamp(MIN_SCALE, MAX_SCALE);
            self.settings.ui_scale = kept;
            self.applied_style = (kept == zoom).then_some((theme, zoom));
        }
        self.settings.ui_scale = self.settings.ui_scale.clamp(MIN_SCALE, MAX_SCALE);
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
        // The recording's keys work on every screen (the status line names them there): pause
        // and finish where the operator is, start (below) on screen 1, where the guide is.
        if self.take_key(keys::PAUSE) {
            self.toggle_pause();
        }
        if self.take_key(keys::FINISH) {
            self.finish_recording();
        }
        // Background work first: the link's samples, finished jobs.
        self.poll_ground(&ctx);
        self.poll_flight();
        self.poll_solve();

        self.top_bar_bottom = egui::Panel::top("top")
            .show(ui, |ui| self.top_bar(ui))
            .response
            .rect
            .bottom();
        egui::Panel::bottom("status").show(ui, |ui| self.status_bar(ui));
        // Above the status line, so a failure is in view however far the screen is scrolled,
        // and nothing on the screen moves when one appears.
        if self.problems[self.tab.index()].is_some() {
            egui::Panel::bottom("problem")
                .frame(egui::Frame::new().inner_margin(4.0))
                .show(ui, |ui| self.problem_ui(ui));
        }
        egui::CentralPanel::default().show(ui, |ui| {
            // Scroll bars always drawn: at a large scale the operator sees there is more. Down
            // only: each screen fits its width (a test checks every scale), so nothing hides
            // past the right edge. Each screen keeps its own scroll position.
            egui::ScrollArea::vertical()
                .id_salt(("screen", self.tab.index()))
                .auto_shrink([false, false])
                .scroll_bar_visibility(egui::scroll_area::ScrollBarVisibility::AlwaysVisible)
                .show(ui, |ui| match self.tab {
                    Tab::Ground => self.ground_ui(ui),
                    Tab::Flight => self.flight_ui(ui),
                    Tab::Solve => self.solve_ui(ui),
                });
        });
        self.settings_window(&ctx);
        // The keys that act on what was typed, once every field has taken this frame's
        // typing: a value typed just before the key (the total field, a path, a setting) is
        // the one acted on, not the one before (F9 solved with the path less its last key).
        if self.take_key(keys::START) && self.recording_now().is_none() {
            self.tab = Tab::Ground;
            self.start_recording();
        }
        self.solve_keys(&ctx);
        self.close_while_recording(&ctx);
        self.save_settings_if_changed();
    }

    /// The window's close button while recording asks first: closing would end the recording
    /// (it is closed properly either way, nothing recorded is lost), and a click meant for
    /// another window should not end a rotation half done.
    fn close_while_recording(&mut self, ctx: &egui::Context) {
        let recording = self.recording_now();
        if ctx.input(|i| i.viewport().close_requested())
            && recording.is_some()
            && !self.close_confirmed
        {
            ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
            self.close_asked = true;
        }
        let Some((_, recorded)) = recording.filter(|_| self.close_asked) else {
            self.close_asked = false;
            return;
        };
        let asked = egui::Modal::new(egui::Id::unique("close-while-recording")).show(ctx, |ui| {
            ui.set_max_width(420.0);
            ui.heading("A recording is going on");
            ui.label(format!(
                "{recorded} samples so far. Quitting finishes the recording (the file keeps every sample received) and closes gradcal."
            ));
            ui.horizontal(|ui| {
                if ui.button("Keep recording").clicked() {
                    self.close_asked = false;
                }
                if ui.button("Finish and quit").clicked() {
                    self.close_asked = false;
                    self.close_confirmed = true;
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
            });
        });
        // Escape or a click beside the question: keep recording.
        if asked.should_close() && !self.close_confirmed {
            self.close_asked = false;
        }
    }

    /// The settings that have no place on a screen.
    fn settings_window(&mut self, ctx: &egui::Context) {
        let mut open = self.settings_open;
        egui::Window::new("Settings")
            .open(&mut open)
            .resizable(false)
            // Below the top bar, at the right: the tabs and the view controls stay in view
            // (the bar is two rows on a narrow screen).
            .anchor(
                egui::Align2::RIGHT_TOP,
                egui::vec2(-8.0, self.top_bar_bottom + 4.0),
            )
            .vscroll(true)
            .min_height(ctx.content_rect().height() - self.top_bar_bottom - 76.0)
            .max_height(ctx.content_rect().height() - self.top_bar_bottom - 76.0)
            .show(ctx, |ui| {
                let s = &mut self.settings;
                ui.label("Baselines for logs without instrument info (CSV logs):");
                egui::Grid::new("settings-grid")
                    .num_columns(2)
                    .show(ui, |ui| {
                        for (name, value) in [
                            ("x baseline (fluxgates 0 and 2)", &mut s.baseline_x_m),
                            ("z baseline (fluxgates 1 and 3)", &mut s.baseline_z_m),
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
                ui.strong("Solver (the ground model is on screen 3)");
                settings::solver_ui(
                    ui,
                    &mut s.solver,
                    (
                        &mut self.head_terms_field,
                        &mut self.head_terms_problem,
                        &s.flight_folder,
                    ),
                );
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
        // The tabs and the view controls on one row when they fit (1366 px at up to about
        // 125 %), the controls on a row of their own otherwise.
        let one_row = ui.available_width() >= SIDE_BY_SIDE;
        // The name only where it leaves room for the tabs (the window's title has it too):
        // 800 px at 150 % has 533 points, and the last tab went past the window's edge.
        let named = ui.available_width() >= NAMED_TOP_BAR;
        ui.horizontal(|ui| {
            if named {
                ui.heading("gradcal");
                ui.add_space(12.0);
            }
            self.tabs(ui);
            if one_row {
                ui.with_layout(egui::Layout::right_to_left(egui::Align::Center), |ui| {
                    self.view_controls(ui);
                });
            }
        });
        if !one_row {
            // A row of its own, as tall as its controls (a bare right-to-left layout would
            // take the whole window's height).
            let height = ui.spacing().interact_size.y + 4.0;
            ui.allocate_ui_with_layout(
                egui::vec2(ui.available_width(), height),
                egui::Layout::right_to_left(egui::Align::Center),
                |ui| self.view_controls(ui),
            );
        }
        ui.add_space(4.0);
    }

    fn tabs(&mut self, ui: &mut egui::Ui) {
        // A recording whose link is lost is a problem of screen 1's while it lasts.
        let link_lost = self
            .ground
            .session()
            .is_some_and(|s| !s.connected && s.state() != crate::link::session::RecordState::Idle);
        // A screen with a failure on it says so on its tab.
        let titles = |short: bool| {
            Tab::ALL.map(|tab| {
                let problem =
                    self.problems[tab.index()].is_some() || (tab == Tab::Ground && link_lost);
                let title = if short {
                    tab.short_title()
                } else {
                    tab.title()
                };
                if problem {
                    format!("{title} (!)")
                } else {
                    title.to_string()
                }
            })
        };
        let font = egui::FontId::proportional(TAB_TEXT_SIZE);
        let width: f32 = titles(false)
            .into_iter()
            .map(|t| {
                let text = ui
                    .painter()
                    .layout_no_wrap(t, font.clone(), egui::Color32::PLACEHOLDER);
                text.size().x + 2.0 * ui.spacing().button_padding.x + ui.spacing().item_spacing.x
            })
            .sum();
        let short = width > ui.available_width();
        for ((tab, key), title) in Tab::ALL.into_iter().zip(keys::TABS).zip(titles(short)) {
            let button = egui::Button::selectable(
                self.tab == tab,
                egui::RichText::new(title).size(TAB_TEXT_SIZE),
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
    }

    /// Theme, settings and the UI scale, laid out right to left.
    fn view_controls(&mut self, ui: &mut egui::Ui) {
        let s = &mut self.settings;
        // A list rather than A+/A- buttons: a button moves from under the pointer when the
        // scale changes, and egui would not see a second click until the pointer moves.
        egui::ComboBox::from_label("Scale")
            .selected_text(format!("{:.0} %", 100.0 * s.ui_scale))
            // As wide as "200 %" needs: the default left the row past the window at 200 %
            // on 800 px.
            .width(76.0)
            .height(600.0)
            .show_ui(ui, |ui| {
                for percent in (70..=200).step_by(10) {
                    debug_assert!((MIN_SCALE..=MAX_SCALE).contains(&(percent as f32 / 100.0)));
                    let scale = percent as f32 / 100.0;
                    let chosen = (s.ui_scale - scale).abs() < 0.005;
                    if ui
                        .selectable_label(chosen, format!("{percent} %"))
                        .clicked()
                    {
                        s.ui_scale = scale;
                    }
                }
            })
            .response
            .on_hover_text("size of text and controls (also Ctrl + / Ctrl −)");
        ui.separator();
        ui.toggle_value(&mut self.settings_open, "Settings");
        ui.separator();
        ui.selectable_value(&mut s.theme, settings::ThemeChoice::Dark, "Dark");
        ui.selectable_value(&mut s.theme, settings::ThemeChoice::Sunlight, "Sunlight");
    }

    /// One line of short news (cut with an ellipsis, in full on hover), or the shortcuts.
    fn status_bar(&mut self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            // A recording going on is in view on every screen.
            if let Some((state, recorded)) = self.recording_now() {
                // A link that dropped or went silent is said here too: the operator may be on
                // another screen when the cable is pulled.
                let link = self.ground.session().and_then(|s| {
                    if !s.connected {
                        Some("link lost, waiting for the instrument".to_string())
                    } else {
                        s.silent_for()
                            .map(|q| format!("no frame for {:.0} s", q.as_secs_f64()))
                    }
                });
                let (words, color) = match (state, link) {
                    (crate::link::session::RecordState::Paused, link) => (
                        format!(
                            "Paused at {recorded} samples{} (F6 resume, F7 finish)",
                            link.map(|l| format!(", {l}")).unwrap_or_default()
                        ),
                        ui.visuals().warn_fg_color,
                    ),
                    (_, Some(link)) => (
                        format!("Recording, {link}: {recorded} samples kept (F7 finish)"),
                        ui.visuals().warn_fg_color,
                    ),
                    _ => (
                        format!("Recording: {recorded} samples (F6 pause, F7 finish)"),
                        ui.visuals().error_fg_color,
                    ),
                };
                let wide = ui
                    .painter()
                    .layout_no_wrap(
                        words.clone(),
                        egui::TextStyle::Body.resolve(ui.style()),
                        egui::Color32::PLACEHOLDER,
                    )
                    .size()
                    .x;
                let words = egui::RichText::new(words).strong().color(color);
                if wide + NEWS_BESIDE_RECORDING > ui.available_width() {
                    // No room for news beside it (800 px at 200 %, or a lost link's longer
                    // words at 150 %): the recording alone, cut with an ellipsis, the news on
                    // hover; the news comes back when the line has room again.
                    let label = ui.add(egui::Label::new(words).truncate());
                    if let Some(news) = &self.status {
                        label.on_hover_text(news.as_str());
                    }
                    return;
                }
                ui.label(words);
                ui.separator();
            }
            if self.status.is_some() && ui.small_button("Clear").clicked() {
                self.status = None;
            }
            match &self.status {
                Some(text) => ui.add(egui::Label::new(text.as_str()).truncate()),
                None => ui.add(
                    egui::Label::new(
                        egui::RichText::new("F5 start · F6 pause · F7 finish recording · F9 solve · Ctrl+S export · Ctrl+1/2/3 screens")
                            .weak(),
                    )
                    .truncate(),
                ),
            };
        });
    }
}

/// The UI scales every screen is laid out for (a test checks each 10 % step); Ctrl +/- stays
/// within them.
pub const MIN_SCALE: f32 = 0.7;
pub const MAX_SCALE: f32 = 2.0;

/// The command line's words in a domain message, and what the app calls the same thing: the
/// operator has controls, not flags.
const FLAG_WORDS: [(&str, &str); 9] = [
    (
        "--survey-temp-c or Settings",
        "in Settings: Survey's head temperatures",
    ),
    (
        "(--min-alt-m or --flight-time)",
        "(screen 2: the altitude threshold or a time range)",
    ),
    ("--min-alt-m", "screen 2's altitude threshold"),
    ("--flight-time", "screen 2's time range"),
    (
        "--max-p-uncertainty",
        "Settings: Largest p uncertainty exported",
    ),
    (
        "--fluxgate-scale-sd",
        "Settings: Fluxgate axis scale tolerance",
    ),
    ("--core-lag-s", "Settings: Cores' lag"),
    ("--total-field-nt", "screen 3's total field override"),
    ("--no-temperature", "Settings: Heads' temperatures"),
];

/// `text` with the command line's flags named as the app's controls ([`FLAG_WORDS`]).
pub(crate) fn for_operator(text: &str) -> String {
    FLAG_WORDS
        .iter()
        .fold(text.to_string(), |t, (flag, control)| {
            t.replace(flag, control)
        })
}

/// A message from the domain in plain words, wrapped; its technical detail behind a
/// "Details" expander.
pub(crate) fn message(ui: &mut egui::Ui, message: &Message, color: egui::Color32) {
    ui.add(egui::Label::new(egui::RichText::new(&message.words).color(color)).wrap());
    if let Some(d) = &message.details {
        egui::CollapsingHeader::new("Details")
            .id_salt(&message.words)
            .show(ui, |ui| {
                ui.add(egui::Label::new(egui::RichText::new(d).weak()).wrap());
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
struct Window {
    app: App,
    /// Frames drawn: the first ones ask the window manager to maximize the window.
    frames: u32,
}

impl eframe::App for Window {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        // Asked again once the window is mapped: some window managers ignore the request made
        // at creation, and a 1366x768 window with a title bar does not fit a 1366x768 screen.
        if self.frames < 3 {
            self.frames += 1;
            ui.ctx()
                .send_viewport_cmd(egui::ViewportCommand::Maximized(true));
        }
        self.app.show(ui);
    }
}

/// Why a solve did not start: a solver setting out of range, and where to change it (screens
/// 2 and 3 say it alike).
fn setting_out_of_range(e: &dyn std::fmt::Display) -> String {
    format!("a solver setting is out of range ({e}); change it under Settings")
}

/// Opens the desktop window and runs it until it is closed.
pub fn run() -> anyhow::Result<()> {
    // Without a terminal, the log file is where a failure's details go.
    if let Some(path) = crate::logfile::default_path()
        && let Err(e) = crate::logfile::start(&path)
    {
        eprintln!("warning: no log file: {}", crate::error::chain(&e));
    }
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("gradcal — gradiometer calibration")
            // Fits a 1366x768 screen with a title bar and a panel when it is not maximized.
            .with_inner_size([1366.0, 700.0])
            // The monitor's work area: under a window manager the title bar and panels would
            // push a 1366x768 window's status line off a 1366x768 screen.
            .with_maximized(true)
            // Small enough for a 1024x600 netbook's screen with its title bar (the screens
            // scroll down; narrower, their columns go below each other).
            .with_min_inner_size([800.0, 480.0]),
        ..Default::default()
    };
    eframe::run_native(
        "gradcal",
        options,
        Box::new(|_cc| {
            Ok(Box::new(Window {
                app: App::new(settings::default_path()),
                frames: 0,
            }))
        }),
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "cannot open the window ({e}): no display? `gradcal --batch`, `gradcal record` and the other subcommands run in a terminal"
        )
    })
}
