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
}

impl Default for Settings {
    fn default() -> Self {
        let here = std::env::current_dir().unwrap_or_default();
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
        }
    }
}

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
        match std::fs::read(path) {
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
        std::fs::write(&path, b"not json").unwrap();
        let (loaded, note) = Settings::load(&path);
        assert_eq!(loaded, Settings::default());
        assert!(note.unwrap().contains("not understood"));
    }
}
