//! What the app remembers between runs: a small JSON file in the user's config folder
//! (`$XDG_CONFIG_HOME/gradcal/settings.json`, or `~/.config/...`), written atomically when
//! something changes. A missing or unreadable file gives the defaults (with a note), never an
//! error that keeps the app from starting.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::link::serial::DEFAULT_BAUD;

/// Where the samples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Serial,
    /// The built-in instrument emulator on a pseudo-terminal.
    Emulator,
}

/// Light (high contrast, for sunlight) or dark.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThemeChoice {
    Sunlight,
    Dark,
}

/// The remembered settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Settings {
    pub source: Source,
    /// Last serial port (a listed one or a typed path).
    pub port: String,
    pub baud: u32,
    /// Emulator: speed over real time.
    pub emulator_speed: f64,
    /// Folder of new ground recordings.
    pub recording_folder: PathBuf,
    /// Folder the flight log was last opened from.
    pub flight_folder: PathBuf,
    /// Folder coefficient files were last saved to / opened from.
    pub export_folder: PathBuf,
    /// Baselines for logs with no instrument info (CSV logs), m.
    pub baseline_x_m: f64,
    pub baseline_z_m: f64,
    /// The total-field reading of the site being recorded, nT (text, as typed). It belongs to
    /// a site: not kept between runs, and asked about at the recording after the one it went
    /// into.
    #[serde(skip)]
    pub total_field_nt: String,
    pub theme: ThemeChoice,
    /// UI scale (1.0 = 100 %).
    pub ui_scale: f32,
    /// The solve's choices: the same type, and the same defaults, as `--batch`'s flags.
    pub solver: crate::solve::options::Options,
}

impl Default for Settings {
    fn default() -> Self {
        // The operator's home, not wherever the app happened to be started from.
        let here = std::env::var_os("HOME")
            .map(PathBuf::from)
            .filter(|h| h.is_dir())
            .or_else(|| std::env::current_dir().ok())
            .unwrap_or_default();
        Settings {
            source: Source::Serial,
            port: String::new(),
            baud: DEFAULT_BAUD,
            emulator_speed: 1.0,
            recording_folder: here.clone(),
            flight_folder: here.clone(),
            export_folder: here,
            baseline_x_m: 0.1,
            baseline_z_m: 0.1,
            total_field_nt: String::new(),
            theme: ThemeChoice::Sunlight,
            ui_scale: 1.0,
            solver: crate::solve::options::DEFAULTS,
        }
    }
}

/// Largest settings file read (one is about 2 KiB).
const MAX_SETTINGS_BYTES: u64 = 1 << 20;

/// The default settings file, when a config folder is known.
pub fn default_path() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CONFIG_HOME")
        .map(PathBuf::from)
        .filter(|p| p.is_absolute())
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
    Some(base.join("gradcal").join("settings.json"))
}

impl Settings {
    /// Reads the settings; the defaults (and why) when the file is missing or not readable.
    pub fn load(path: &Path) -> (Settings, Option<String>) {
        match crate::fsutil::read_small_input(path, MAX_SETTINGS_BYTES).and_then(|b| {
            b.ok_or_else(|| {
                std::io::Error::other(format!(
                    "it is over {} KiB, more than a settings file",
                    MAX_SETTINGS_BYTES >> 10
                ))
            })
        }) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (Settings::default(), None),
            Err(e) => (
                Settings::default(),
                Some(format!("settings not read from {}: {e}", path.display())),
            ),
            Ok(bytes) => match serde_json::from_slice::<Settings>(&bytes) {
                Ok(s) => (s.sanitised(), None),
                Err(e) => (
                    Settings::default(),
                    Some(format!(
                        "settings in {} not understood ({e}); using the defaults",
                        path.display()
                    )),
                ),
            },
        }
    }

    /// Values a hand-edited file could put out of range, brought back in.
    fn sanitised(mut self) -> Settings {
        let d = Settings::default();
        if !(self.ui_scale.is_finite() && (0.5..=3.0).contains(&self.ui_scale)) {
            self.ui_scale = d.ui_scale;
        }
        if !(self.emulator_speed.is_finite() && (0.1..=100.0).contains(&self.emulator_speed)) {
            self.emulator_speed = d.emulator_speed;
        }
        for b in [&mut self.baseline_x_m, &mut self.baseline_z_m] {
            if !(b.is_finite() && *b > 0.0 && *b < 10.0) {
                *b = 0.1;
            }
        }
        if self.baud == 0 {
            self.baud = d.baud;
        }
        // The window's field only takes odd counts in its range; one outside it in the file is
        // brought in, an even one taken as the next odd one, as the field would (the solve
        // refuses both).
        let range = crate::solve::options::SG_WINDOW;
        let w = &mut self.solver.sg_window;
        *w = (*w).clamp(*range.start(), *range.end());
        if w.is_multiple_of(2) {
            *w = if *w < *range.end() { *w + 1 } else { *w - 1 };
        }
        self
    }

    /// Writes the settings (atomically, creating the folder).
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let json = serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?;
        crate::fsutil::write_atomically(path, &json)
    }
}

/// The solve's choices in the Settings window: every one `--batch` has, in the same units and
/// ranges (`solve::options`), under names an operator reads.
pub fn solver_ui(
    ui: &mut eframe::egui::Ui,
    o: &mut crate::solve::options::Options,
    head_terms: HeadTermsField,
) {
    use crate::solve::options::{self as opt, Bounds};
    use eframe::egui::{self, DragValue};
    // A value kept in `scale` times its unit (a share shown in %).
    let number = |ui: &mut egui::Ui, name: &str, v: &mut f64, b: Bounds, scale: f64, unit: &str| {
        let l = ui.label(name);
        let mut shown = *v * scale;
        let low = if b.open {
            b.min * scale + 1e-3
        } else {
            b.min * scale
        };
        let changed = ui
            .add(
                DragValue::new(&mut shown)
                    .range(low..=b.max * scale)
                    .speed(0.01)
                    .max_decimals(4)
                    .suffix(unit),
            )
            .labelled_by(l.id)
            .changed();
        if changed {
            *v = shown / scale;
        }
        ui.end_row();
    };
    let count =
        |ui: &mut egui::Ui, name: &str, v: &mut usize, r: std::ops::RangeInclusive<usize>| {
            let l = ui.label(name);
            ui.add(DragValue::new(v).range(r)).labelled_by(l.id);
            ui.end_row();
        };
    egui::Grid::new("solver-grid")
        .num_columns(2)
        .show(ui, |ui| {
            count(
                ui,
                "Highest derivative order tried",
                &mut o.max_order,
                opt::MAX_ORDER,
            );
            // The window is odd: a step onto an even count goes on to the next odd one, in
            // the direction it went (typed 8 after 7 is 9; dragged down from 9, 7).
            // (Taken when the typing ends: "41" is not 5 after its first key.)
            let before = o.sg_window;
            let l = ui.label("Derivative filter window, samples (odd)");
            ui.add(
                DragValue::new(&mut o.sg_window)
                    .range(opt::SG_WINDOW)
                    .update_while_editing(false),
            )
            .labelled_by(l.id);
            ui.end_row();
            if o.sg_window.is_multiple_of(2) {
                o.sg_window = if o.sg_window < before {
                    o.sg_window - 1
                } else {
                    o.sg_window + 1
                };
            }
            count(
                ui,
                "Derivative filter polynomial order",
                &mut o.sg_polyorder,
                opt::SG_POLYORDER,
            );
            number(
                ui,
                "Largest p uncertainty exported",
                &mut o.max_p_uncertainty,
                opt::P_UNCERTAINTY,
                100.0,
                " %",
            );
            number(
                ui,
                "Fluxgate axis scale tolerance (1 sigma)",
                &mut o.fluxgate_scale_sd,
                opt::FLUXGATE_SCALE_SD,
                100.0,
                " %",
            );
            number(
                ui,
                "Baseline length uncertainty (1 sigma)",
                &mut o.baseline_sd_mm,
                opt::BASELINE_SD_MM,
                1.0,
                " mm",
            );
            let l = ui.label("Heads' temperatures");
            ui.checkbox(&mut o.use_temperature, "use them when the logs have them")
                .labelled_by(l.id);
            ui.end_row();
            ui.add_enabled_ui(o.use_temperature, |ui| {
                ui.label("Scale change per degree, datasheet range");
            });
            let mut ppm = o.temp_scale_sd_ppm;
            ui.add_enabled(
                o.use_temperature,
                DragValue::new(&mut ppm)
                    .range(0.1..=opt::TEMP_SCALE_SD_PPM.max)
                    .speed(0.1)
                    .suffix(" ppm/°C"),
            );
            o.temp_scale_sd_ppm = ppm;
            ui.end_row();
            ui.add_enabled_ui(o.use_temperature, |ui| {
                ui.label("Offset change per degree, datasheet range");
            });
            let mut nt = o.temp_offset_sd_nt;
            ui.add_enabled(
                o.use_temperature,
                DragValue::new(&mut nt)
                    .range(0.001..=opt::TEMP_OFFSET_SD_NT.max)
                    .speed(0.001)
                    .max_decimals(3)
                    .suffix(" nT/°C"),
            );
            o.temp_offset_sd_nt = nt;
            ui.end_row();
            let l = ui.label("Cores' lag behind their sensors");
            ui.horizontal(|ui| {
                let mut from_logs = o.core_lag_s.is_none();
                if ui
                    .checkbox(&mut from_logs, "from the logs")
                    .labelled_by(l.id)
                    .changed()
                {
                    o.core_lag_s = (!from_logs).then_some(crate::solve::temperature::TYPICAL_LAG_S);
                }
                if let Some(lag) = &mut o.core_lag_s {
                    ui.add(
                        DragValue::new(lag)
                            .range(opt::CORE_LAG_S.range())
                            .suffix(" s"),
                    );
                }
            });
            ui.end_row();
            let l = ui.label("Survey's head temperatures");
            ui.horizontal(|ui| {
                let mut set = o.survey_temp_c.is_some();
                if ui.checkbox(&mut set, "known").labelled_by(l.id).changed() {
                    o.survey_temp_c = set.then_some([5.0, 25.0]);
                }
                if let Some([a, b]) = &mut o.survey_temp_c {
                    ui.add(
                        DragValue::new(a)
                            .range(opt::SURVEY_TEMP_C.range())
                            .suffix(" °C"),
                    );
                    ui.label("to");
                    ui.add(
                        DragValue::new(b)
                            .range(opt::SURVEY_TEMP_C.range())
                            .suffix(" °C"),
                    );
                }
            });
            ui.end_row();
            let l = ui.label("Heads' difference may change by");
            ui.add(
                DragValue::new(&mut o.head_difference_sd_c)
                    .range(opt::HEAD_DIFFERENCE_SD_C.range())
                    .speed(0.01)
                    .suffix(" °C (sd)"),
            )
            .labelled_by(l.id);
            ui.end_row();
            let l = ui.label("Curvature beyond the linear terms");
            ui.add(
                DragValue::new(&mut o.temp_curvature_sd_nt)
                    .range(opt::TEMP_CURVATURE_SD_NT.range())
                    .speed(0.0001)
                    .max_decimals(4)
                    .suffix(" nT/°C² (sd)"),
            )
            .labelled_by(l.id);
            ui.end_row();
        });
    head_terms_ui(ui, o, head_terms);
    if let Err(e) = o.check() {
        ui.colored_label(ui.visuals().error_fg_color, format!("Not usable: {e}"));
    }
    if ui.button("Solver defaults").clicked() {
        *o = opt::DEFAULTS;
    }
}

/// The Settings window's head-terms file field, why the last file was not taken, and the
/// folder to browse from.
pub type HeadTermsField<'a> = (
    &'a mut super::files::PathField,
    &'a mut Option<String>,
    &'a Path,
);

/// Each head's measured temperature terms (`--head-terms`): a file loaded into the solver's
/// options (their values are what the settings keep), or the datasheet's range.
fn head_terms_ui(
    ui: &mut eframe::egui::Ui,
    o: &mut crate::solve::options::Options,
    (field, problem, folder): HeadTermsField,
) {
    ui.add_space(4.0);
    let picked = field.show(
        ui,
        "Each head's terms measured in a thermal chamber (a head-terms file, optional)",
        folder,
    );
    let load = ui
        .horizontal(|ui| {
            let load = ui
                .add_enabled(field.path().is_some(), eframe::egui::Button::new("Load"))
                .clicked();
            if o.head_terms.is_some() && ui.button("Use the datasheet's range").clicked() {
                o.head_terms = None;
                *problem = None;
            }
            load
        })
        .inner;
    if let Some(path) = picked.or_else(|| load.then(|| field.path()).flatten()) {
        match crate::solve::joint::measured::read(&path) {
            Ok(heads) => {
                o.head_terms = Some(heads);
                *problem = None;
            }
            Err(e) => *problem = Some(e.0),
        }
    }
    if let Some(p) = problem {
        ui.colored_label(ui.visuals().error_fg_color, format!("Not taken: {p}"));
    }
    ui.label(match &o.head_terms {
        Some(heads) if crate::solve::joint::measured::lags(heads).is_some() => {
            "The four heads' measured terms are the solve's priors, and their cores lag as their measured lags differ."
        }
        Some(_) => "The four heads' measured terms are the solve's priors.",
        None => "None: each term's prior is the datasheet's range above.",
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_survive_a_round_trip_and_bad_files_give_defaults() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a").join("settings.json");
        let s = Settings {
            port: "/dev/ttyUSB3".into(),
            baud: 230_400,
            theme: ThemeChoice::Dark,
            ui_scale: 1.5,
            ..Settings::default()
        };
        s.save(&path).unwrap();
        assert_eq!(Settings::load(&path), (s, None));
        std::fs::write(&path, b"{\"ui_scale\": 99, \"baud\": 9600}").unwrap();
        let (loaded, note) = Settings::load(&path);
        assert_eq!((loaded.ui_scale, loaded.baud, note), (1.0, 9600, None));
        // A hand-edited even window comes back odd, as the field would step it.
        std::fs::write(&path, b"{\"solver\": {\"sg_window\": 8}}").unwrap();
        let (loaded, note) = Settings::load(&path);
        assert_eq!((loaded.solver.sg_window, note), (9, None));
        assert!(loaded.solver.check().is_ok());
        for (given, read) in [(0, 3), (1002, 1001), (usize::MAX - 1, 1001)] {
            std::fs::write(&path, format!("{{\"solver\": {{\"sg_window\": {given}}}}}")).unwrap();
            assert_eq!(Settings::load(&path).0.solver.sg_window, read, "{given}");
        }
        std::fs::write(&path, b"not json").unwrap();
        let (loaded, note) = Settings::load(&path);
        assert_eq!(loaded, Settings::default());
        assert!(note.unwrap().contains("not understood"));
    }
}
