//! Screen 2: the high-altitude rectangle flight. Import it in the background, see altitude over
//! time and the track, pick the at-altitude samples (automatic by altitude, or a time range),
//! plot the raw components, and optionally solve stage 1 alone for the live C_T of screen 1.

use eframe::egui;
use std::sync::Arc;

use egui::{Color32, RichText};

use super::files::{Mode, PathField};
use super::jobs::Job;
use super::{App, Tab, keys, plot};
use crate::error::Message;
use crate::geometry::{self, Component};
use crate::log::{self, Log};
use crate::series;
use crate::solve::stage1::{self, Selection};

/// An imported flight with its plots prepared.
pub struct FlightData {
    pub log: Arc<Log>,
    t0: f64,
    /// (time since start s, altitude m), decimated, run by run between gaps.
    altitude: Vec<Vec<[f64; 2]>>,
    /// (longitude, latitude), thinned.
    track: Vec<[f64; 2]>,
    /// Raw components (uncorrected differences over the baselines), decimated, run by run.
    raw: Vec<Vec<Vec<[f64; 2]>>>,
    /// Each head's temperature at the samples (its sensor's, degrees C), decimated, run by run
    /// (empty without the heads' temperatures).
    heads: Vec<Vec<Vec<[f64; 2]>>>,
    /// The baselines came from Settings (the log has no instrument info).
    baselines_from_settings: bool,
}

fn prepare(mut log: Log, settings_baselines: (f64, f64)) -> FlightData {
    let baselines_from_settings = log.baselines_when_missing(settings_baselines);
    let t0 = log.t_s.first().copied().unwrap_or(0.0);
    // Gaps (SPEC 2.1) end a line.
    let series = |y: &dyn Fn(usize) -> f64| {
        series::over_time(&log.t_s, t0, log.sample_rate_hz, y, series::MAX_POINTS)
    };
    let (altitude, track) = match &log.position {
        Some(p) => {
            let track: Vec<[f64; 2]> = p.iter().map(|q| [q[1], q[0]]).collect();
            (
                series(&|i| p[i][2]),
                series::thin(&track, series::MAX_POINTS),
            )
        }
        None => (Vec::new(), Vec::new()),
    };
    let baselines = log.info.baselines();
    let raw_all: Vec<[f64; 6]> = log
        .b_nt
        .iter()
        .map(|b| geometry::raw_components(b, &baselines))
        .collect();
    let raw = Component::ALL
        .iter()
        .map(|c| series(&|i| raw_all[i][c.index()]))
        .collect();
    let heads = match &log.temperature {
        Some(t) => (0..4).map(|h| series(&|i| t.at_sample[i][h])).collect(),
        None => Vec::new(),
    };
    FlightData {
        log: Arc::new(log),
        t0,
        altitude,
        track,
        raw,
        heads,
        baselines_from_settings,
    }
}

/// The samples a selection uses: the selection, the runs of used samples (s since the
/// start), and a description.
#[derive(Debug, Clone)]
struct Used {
    selection: Selection,
    runs: Vec<(f64, f64)>,
    description: String,
    /// What the selection found wrong (a flight that never left the ground).
    warnings: Vec<crate::solve::Warning>,
}

/// State of screen 2.
pub struct FlightPane {
    pub field: PathField,
    job: Option<Job<FlightData>>,
    pub data: Option<FlightData>,
    /// Automatic selection by altitude; otherwise `range` (s since the log's start).
    pub automatic: bool,
    pub range: (f64, f64),
    /// The used samples of the current selection (cached).
    selected: Option<Used>,
    stage1_job: Option<Job<stage1::Stage1>>,
    /// A log that stands still, not put in place of the flight already open: opened again, it
    /// is.
    kept_out: Option<std::path::PathBuf>,
}

impl FlightPane {
    pub fn new() -> FlightPane {
        FlightPane {
            field: PathField::new(Mode::Open, "Flight log", &["mcap", "csv"]),
            job: None,
            data: None,
            automatic: true,
            range: (0.0, 0.0),
            selected: None,
            stage1_job: None,
            kept_out: None,
        }
    }

    /// The stage-1 selection chosen on this screen.
    pub fn selection(&self) -> Selection {
        match (&self.data, self.automatic) {
            (Some(d), false) => Selection::TimeRange(d.t0 + self.range.0, d.t0 + self.range.1),
            _ => Selection::Auto,
        }
    }

    pub fn is_importing(&self) -> bool {
        self.job.is_some()
    }

    /// A time range in the words of its fields (seconds after the log's start, not the log's
    /// clock), or why it selects nothing.
    fn range_words(&self) -> Option<String> {
        let (a, b) = self.range;
        let s = stage1::millis;
        (!self.automatic).then(|| {
            if b < a {
                format!(
                    "the time range ends ({} s after the log's start) before it begins ({} s): set its end after its start",
                    s(b),
                    s(a)
                )
            } else {
                format!("{} s to {} s after the log's start", s(a), s(b))
            }
        })
    }

    /// Why the time range selects nothing (it ends before it begins), in its fields' words;
    /// `None` for a range that selects, or the automatic selection.
    pub(in crate::gui) fn range_problem(&self) -> Option<String> {
        let (a, b) = self.range;
        (!self.automatic && b < a)
            .then(|| self.range_words())
            .flatten()
    }

    /// The used runs of samples for the current selection (cached).
    fn used_runs(&mut self) -> Option<&Used> {
        let selection = self.selection();
        let data = self.data.as_ref()?;
        if self
            .selected
            .as_ref()
            .is_none_or(|u| u.selection != selection)
        {
            let (runs, description, warnings) = match stage1::select(&data.log, &selection) {
                Ok(stage1::Selected {
                    mask,
                    description,
                    warnings,
                }) => {
                    let mut runs = Vec::new();
                    let mut start = None;
                    for (i, used) in mask.iter().enumerate() {
                        let t = data.log.t_s[i] - data.t0;
                        match (used, start) {
                            (true, None) => start = Some(t),
                            (false, Some(a)) => {
                                runs.push((a, t));
                                start = None;
                            }
                            _ => {}
                        }
                    }
                    if let (Some(a), Some(t)) = (start, data.log.t_s.last()) {
                        runs.push((a, t - data.t0));
                    }
                    let used = mask.iter().filter(|&&u| u).count();
                    let description = self.range_words().unwrap_or(description);
                    (
                        runs,
                        format!("{description}: {used} of {} samples", mask.len()),
                        warnings,
                    )
                }
                Err(e) => (
                    Vec::new(),
                    self.range_words()
                        .unwrap_or_else(|| crate::error::chain(&e)),
                    Vec::new(),
                ),
            };
            self.selected = Some(Used {
                selection,
                runs,
                description,
                warnings,
            });
        }
        self.selected.as_ref()
    }
}

impl App {
    /// Imports the flight log named in the path field, in the background.
    pub fn open_flight(&mut self, ctx: &egui::Context) {
        let Some(path) = self.flight.field.path() else {
            self.fail(Tab::Flight, "type the flight log's path or browse for it");
            return;
        };
        if let Some(dir) = path.parent().filter(|d| d.is_dir()) {
            self.settings.flight_folder = dir.to_path_buf();
        }
        let baselines = (self.settings.baseline_x_m, self.settings.baseline_z_m);
        self.flight.job = Some(Job::spawn("import-flight", ctx, move |progress, _| {
            let log =
                log::bounded::import_to_solve(&path, progress).map_err(|e| Message::of(&e))?;
            Ok(prepare(log, baselines))
        }));
        self.flight.selected = None;
        self.news(Tab::Flight, "importing the flight log…");
    }

    /// Whether a newly imported log should not replace the flight already open: it stands
    /// still (a ground log opened by mistake), and was not kept out once already.
    fn keeps_the_flight_open(&self, new: &FlightData) -> bool {
        self.flight.data.is_some()
            && self.flight.kept_out.as_ref() != Some(&new.log.source)
            && stage1::ground_speed_m_s(&new.log).is_some_and(|v| v < stage1::MIN_FLIGHT_SPEED_M_S)
    }

    pub(super) fn poll_flight(&mut self) {
        if let Some(result) = self.flight.job.as_ref().and_then(Job::poll) {
            self.flight.job = None;
            match result {
                Ok(data) if self.keeps_the_flight_open(&data) => {
                    let (new, open) = (
                        &data.log.source,
                        self.flight.data.as_ref().map(|d| d.log.source.clone()),
                    );
                    let speed = stage1::ground_speed_m_s(&data.log).unwrap_or(0.0);
                    let msg = format!(
                        "{} stands still (at most {speed:.1} m/s in nine of ten seconds, where a flight moves at more than {:.0}): it looks like a ground log, not a flight, so the flight stays {}. Open it again to use it anyway.",
                        new.display(),
                        stage1::MIN_FLIGHT_SPEED_M_S,
                        open.map(|p| p.display().to_string()).unwrap_or_default()
                    );
                    self.flight.kept_out = Some(new.clone());
                    self.fail(Tab::Flight, msg);
                }
                Ok(data) => {
                    self.flight.kept_out = None;
                    let l = &data.log;
                    let duration = l.t_s.last().unwrap_or(&0.0) - l.t_s.first().unwrap_or(&0.0);
                    self.flight.range = (0.0, duration);
                    self.flight.automatic = true;
                    self.flight.selected = None;
                    let msg = format!(
                        "flight log {}: {} samples, {:.0} s at {:.0} Hz{}",
                        l.source.display(),
                        l.t_s.len(),
                        duration,
                        l.sample_rate_hz,
                        match l.warnings.len() {
                            0 => String::new(),
                            1 => " (a warning below)".to_string(),
                            n => format!(" ({n} warnings below)"),
                        }
                    );
                    self.flight.data = Some(data);
                    // Screen 3's "import the flight log first" is answered now.
                    if self.problems[Tab::Solve.index()]
                        .as_ref()
                        .is_some_and(|p| p.words.starts_with(NO_FLIGHT_YET))
                    {
                        self.problems[Tab::Solve.index()] = None;
                    }
                    self.news(Tab::Flight, msg);
                }
                Err(e) => self.fail(Tab::Flight, e.after("flight log not imported: ")),
            }
        }
        if let Some(result) = self.flight.stage1_job.as_ref().and_then(Job::poll) {
            self.flight.stage1_job = None;
            match result {
                Ok(s1) => {
                    let from = self
                        .flight
                        .data
                        .as_ref()
                        .map(|d| d.log.source.display().to_string())
                        .unwrap_or_default();
                    let ct = &s1.report.ct;
                    let msg = format!(
                        "stage 1: C_T RMS {:.3} -> {:.3} nT/m; live C_T on screen 1 uses it",
                        ct.rms_before_nt_m, ct.rms_after_nt_m
                    );
                    match self.ground.set_coefficients(s1.coefficients, from) {
                        Ok(()) => self.news(Tab::Flight, msg),
                        Err(e) => self.fail(
                            Tab::Flight,
                            Message::of(e.as_ref()).after("stage-1 coefficients not usable: "),
                        ),
                    }
                }
                Err(e) => self.fail(Tab::Flight, e.after("stage 1 failed: ")),
            }
        }
    }

    pub(super) fn flight_ui(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        self.open_flight_ui(ui, &ctx);
        let Some(data) = &self.flight.data else {
            ui.label(
                "No flight log yet: open the high-altitude rectangle flight (MCAP or CSV) above.",
            );
            return;
        };
        let log = data.log.clone();
        let duration = log.t_s.last().unwrap_or(&0.0) - data.t0;
        summary_ui(ui, data, duration);
        ui.separator();
        let runs = self.selection_ui(ui, duration);
        self.stage1_ui(ui, &ctx, &log);
        if let Some(data) = &self.flight.data {
            plots_ui(ui, data, runs.as_ref());
        }
    }

    /// The flight log's path field, its Open button and the import's progress.
    fn open_flight_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context) {
        let open_key = self.take_key(keys::OPEN_FLIGHT);
        ui.heading("High-altitude flight log (stage 1)");
        let folder = self.settings.flight_folder.clone();
        let picked = self
            .flight
            .field
            .show(ui, "Flight log file (MCAP or CSV)", &folder);
        let importing = self.flight.is_importing();
        let open = ui
            .add_enabled(
                !importing,
                egui::Button::new(RichText::new("Open flight log").size(18.0))
                    .shortcut_text(ctx.format_shortcut(&keys::OPEN_FLIGHT))
                    .min_size(egui::vec2(200.0, 44.0)),
            )
            .clicked();
        if (open || open_key || picked.is_some()) && !importing {
            self.open_flight(ctx);
        }
        if let Some(job) = &self.flight.job {
            job.show(ui, "importing");
        }
    }

    /// Which samples stage 1 uses (by altitude or a time range in `0..=duration` s), and what
    /// that selects; returns the selected runs.
    fn selection_ui(&mut self, ui: &mut egui::Ui, duration: f64) -> Option<Used> {
        ui.horizontal_wrapped(|ui| {
            // (Each text whole on its row: a text broken across the wrap lay over the row.)
            ui.add(
                egui::Label::new("Samples used for stage 1:").wrap_mode(egui::TextWrapMode::Extend),
            );
            ui.radio_value(&mut self.flight.automatic, true, "Automatic (by altitude)");
            ui.radio_value(&mut self.flight.automatic, false, "Time range");
            // (Each widget enabled by itself: a nested enabled ui does not wrap with the line.)
            let on = !self.flight.automatic;
            let (a, b) = &mut self.flight.range;
            for (name, v) in [("from", a), ("to", b)] {
                let l = ui.add_enabled(
                    on,
                    egui::Label::new(name).wrap_mode(egui::TextWrapMode::Extend),
                );
                ui.add_enabled(
                    on,
                    egui::DragValue::new(v)
                        .range(0.0..=duration)
                        .suffix(" s")
                        .speed(1.0),
                )
                .labelled_by(l.id);
            }
            ui.add_enabled(
                on,
                egui::Label::new("after the log's start").wrap_mode(egui::TextWrapMode::Extend),
            );
        });
        let runs = self.flight.used_runs().cloned();
        // Screen 3's "not solved" for a range that selected nothing is answered once the
        // selection is one (automatic again, or the range mended).
        if self.flight.range_problem().is_none()
            && self.problems[Tab::Solve.index()]
                .as_ref()
                .is_some_and(|p| p.words.starts_with(RANGE_NOT_SOLVED))
        {
            self.problems[Tab::Solve.index()] = None;
        }
        if let Some(u) = &runs {
            // A range that selects nothing (one that ends before it begins) is said as what
            // is wrong, not as a selection.
            if u.runs.is_empty() {
                ui.colored_label(ui.visuals().error_fg_color, &u.description);
            } else {
                ui.label(&u.description);
            }
            for w in &u.warnings {
                super::message(
                    ui,
                    &format!("Warning: {w}").into(),
                    ui.visuals().warn_fg_color,
                );
            }
        }
        runs
    }

    /// Solve stage 1 alone, for the live C_T of screen 1: with the app's solver settings (the
    /// filter, the orders, the heads' temperatures), as the solve on screen 3 takes them.
    fn stage1_ui(&mut self, ui: &mut egui::Ui, ctx: &egui::Context, log: &Arc<Log>) {
        let running = self.flight.stage1_job.is_some();
        let mut failed = None;
        ui.horizontal(|ui| {
            if ui
                .add_enabled(
                    !running,
                    egui::Button::new("Solve stage 1 now (for the live C_T)"),
                )
                .on_hover_text(STAGE1_ALONE)
                .clicked()
            {
                // (Made when pressed, not every frame.)
                let settings = self
                    .settings
                    .solver
                    .settings(self.flight.selection(), None)
                    .map(|s| s.stage1);
                match settings {
                    Ok(settings) => {
                        let log = log.clone();
                        self.flight.stage1_job =
                            Some(Job::spawn("stage1", ctx, move |progress, cancel| {
                                stage1::solve(&log, &settings, progress, cancel)
                                    .map_err(|e| Message::of(&e))
                            }));
                    }
                    Err(e) => failed = Some(e),
                }
            }
            if let Some(job) = &self.flight.stage1_job {
                ui.spinner();
                ui.label(job.progress().0);
            }
        });
        if let Some(e) = failed {
            self.fail(
                Tab::Flight,
                format!("stage 1 not solved: {}", super::setting_out_of_range(&e)),
            );
        }
    }
}

/// The log's name and size (`duration` s), its instrument, and its warnings.
fn summary_ui(ui: &mut egui::Ui, data: &FlightData, duration: f64) {
    let log = &data.log;
    ui.label(format!(
        "{}: {} samples, {:.0} s, {:.1} Hz, instrument {}{}",
        log.source.display(),
        log.t_s.len(),
        duration,
        log.sample_rate_hz,
        if log.info.serial.is_empty() {
            "?"
        } else {
            &log.info.serial
        },
        if data.baselines_from_settings {
            format!(
                " (no instrument info: baselines {:.3}/{:.3} m from the settings)",
                log.info.baseline_x_m, log.info.baseline_z_m
            )
        } else {
            String::new()
        }
    ));
    match &log.temperature {
        Some(t) => {
            ui.label(format!("Temperature: {}", t.words()));
        }
        None => {
            ui.colored_label(
                ui.visuals().warn_fg_color,
                "No head temperatures in this log: the calibration cannot follow the fluxgates' temperature (a warmer ground rotation then looks like an instrument that changed).",
            );
        }
    }
    for w in &log.warnings {
        ui.colored_label(ui.visuals().warn_fg_color, format!("Warning: {w}"));
    }
}

/// What screen 3 says when Solve is pressed before a flight is open.
pub(super) const NO_FLIGHT_YET: &str = "import the flight log first (screen 2)";

/// How screen 3 begins its refusal of a time range that selects nothing (screen 2 takes it
/// back once the range selects).
pub(super) const RANGE_NOT_SOLVED: &str = "not solved (screen 2)";

const STAGE1_ALONE: &str =
    "stage 1 alone, so the rotation guide can show C_T and the predicted uncertainty";

const NO_POSITION: &str = "No position topic: no altitude or track. Pick a time range to leave out the climb and descent.";

/// The narrowest screen (points) that puts the altitude and the track side by side.
const PLOTS_SIDE_BY_SIDE: f32 = 640.0;

/// Altitude and track with the used samples shaded, and the raw components.
fn plots_ui(ui: &mut egui::Ui, data: &FlightData, runs: Option<&Used>) {
    // Grey: no component's colour (the green was gzx's).
    let used = Color32::from_rgba_unmultiplied(110, 110, 110, 60);
    let spans = |p: &mut egui_plot::PlotUi| {
        if let Some(u) = runs {
            for (i, (a, b)) in u.runs.iter().take(50).enumerate() {
                p.span(egui_plot::Span::new(if i == 0 { "used" } else { "" }, *a..=*b).fill(used));
            }
        }
    };
    // Both rows of plots on screen when the window allows: a share of the scrolled view's
    // height (not of what is left below the cursor, which changes as it scrolls).
    let height = ((ui.clip_rect().height() - 330.0) / 2.0).clamp(150.0, 320.0);
    let altitude = |ui: &mut egui::Ui| {
        ui.label("Altitude (shaded grey: samples used)");
        plot::framed("altitude", height)
            .x_axis_label("time since start, s")
            .y_axis_label("altitude, m")
            .show(ui, |p| {
                spans(p);
                plot::lines(p, "altitude", plot::COMPONENT_COLORS[0], &data.altitude);
            });
    };
    let track = |ui: &mut egui::Ui| {
        ui.label("Track");
        // To scale: a degree of longitude is cos(latitude) of one of latitude on the ground.
        let lat = data.track.first().map_or(0.0, |p| p[1]);
        egui_plot::Plot::new("track")
            .y_axis_min_width(80.0)
            .y_grid_spacer(plot::grid_1_2_5)
            .height(height)
            .data_aspect(geometry::longitude_per_latitude_degree(lat) as f32)
            .allow_scroll(false)
            .x_axis_label("longitude, °")
            .y_axis_label("latitude, °")
            .show(ui, |p| {
                p.line(egui_plot::Line::new("track", data.track.clone()));
            });
    };
    if data.altitude.is_empty() {
        ui.label(NO_POSITION);
    } else if ui.available_width() >= PLOTS_SIDE_BY_SIDE {
        ui.columns(2, |cols| {
            altitude(&mut cols[0]);
            track(&mut cols[1]);
        });
    } else {
        // One under the other where half the width would wrap the altitude's title word by
        // word and leave its time axis one tick (800 px at 150 %).
        altitude(ui);
        track(ui);
    }
    ui.label("Raw components (fluxgate differences over the baseline, uncorrected)");
    let mut items: Vec<(&str, Color32)> = Component::ALL
        .iter()
        .map(|c| c.name())
        .zip(plot::COMPONENT_COLORS)
        .collect();
    items.push(("used (shaded)", Color32::from_rgb(150, 150, 150)));
    plot::key(ui, &items);
    plot::framed("raw", height)
        .x_axis_label("time since start, s")
        .y_axis_label("nT/m")
        .show(ui, |p| {
            spans(p);
            for ((c, runs), color) in Component::ALL
                .iter()
                .zip(&data.raw)
                .zip(plot::COMPONENT_COLORS)
            {
                plot::lines(p, c.name(), color, runs);
            }
        });
    if !data.heads.is_empty() {
        ui.label("The heads' temperatures (their sensors; the cores lag them by minutes)");
        let names = ["head 0", "head 1", "head 2", "head 3"];
        let items: Vec<(&str, Color32)> = names.into_iter().zip(plot::COMPONENT_COLORS).collect();
        plot::key(ui, &items);
        plot::framed("heads", (0.6 * height).max(120.0))
            .x_axis_label("time since start, s")
            .y_axis_label("degrees C")
            .show(ui, |p| {
                spans(p);
                for ((name, runs), color) in
                    names.iter().zip(&data.heads).zip(plot::COMPONENT_COLORS)
                {
                    plot::lines(p, name, color, runs);
                }
            });
    }
}
