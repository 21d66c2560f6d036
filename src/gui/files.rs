//! Choosing a file: a path field that is always there, a "Browse…" button for the native dialog
//! (rfd, through the desktop portal or zenity, on its own thread), and an in-app folder browser
//! for when no native dialog exists (rfd then returns nothing at once) — the app says so instead
//! of silently doing nothing.

use eframe::egui;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::{Duration, Instant};

/// A dialog that answers "nothing" faster than this was never shown.
const NO_DIALOG_WITHIN: Duration = Duration::from_millis(400);

/// Open an existing file or choose where to save.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Open,
    Save,
}

/// What a shortened path begins with.
const ELLIPSIS: char = '…';
/// The text edit's inner margins together, points.
const FIELD_MARGIN_PT: f32 = 12.0;

/// When `text` is wider than `width` points in the body font: the part it leaves out and the
/// shortest "…" + end of `text` that fits (at least the last character).
fn tail_that_fits(ui: &egui::Ui, text: &str, width: f32) -> Option<(String, String)> {
    let font = egui::TextStyle::Body.resolve(ui.style());
    let wide = |s: String| {
        ui.painter()
            .layout_no_wrap(s, font.clone(), egui::Color32::PLACEHOLDER)
            .size()
            .x
            > width
    };
    if !wide(text.to_owned()) {
        return None;
    }
    let starts: Vec<usize> = text.char_indices().map(|(i, _)| i).collect();
    // The first start whose tail fits; tails only get narrower further on.
    let (mut lo, mut hi) = (1, starts.len() - 1);
    while lo < hi {
        let mid = (lo + hi) / 2;
        if wide(format!("{ELLIPSIS}{}", &text[starts[mid]..])) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let cut = starts[hi];
    Some((
        text[..cut].to_owned(),
        format!("{ELLIPSIS}{}", &text[cut..]),
    ))
}

/// A path field with its dialogs.
pub struct PathField {
    pub text: String,
    mode: Mode,
    /// File name endings offered (without dots), e.g. `["mcap", "csv"]`.
    extensions: &'static [&'static str],
    filter_name: &'static str,
    dialog: Option<(Receiver<Option<PathBuf>>, Instant)>,
    browser: Option<PathBuf>,
    pub note: Option<String>,
}

fn has_display() -> bool {
    std::env::var_os("DISPLAY").is_some() || std::env::var_os("WAYLAND_DISPLAY").is_some()
}

impl PathField {
    pub fn new(
        mode: Mode,
        filter_name: &'static str,
        extensions: &'static [&'static str],
    ) -> PathField {
        PathField {
            text: String::new(),
            mode,
            extensions,
            filter_name,
            dialog: None,
            browser: None,
            note: None,
        }
    }

    /// The typed path, when there is one.
    pub fn path(&self) -> Option<PathBuf> {
        let t = self.text.trim();
        (!t.is_empty()).then(|| PathBuf::from(t))
    }

    /// The folder to start browsing in.
    fn start_folder(&self, fallback: &Path) -> PathBuf {
        let typed = self.path();
        match typed {
            Some(p) if p.is_dir() => p,
            Some(p) => match p.parent() {
                Some(d) if d.is_dir() => d.to_path_buf(),
                _ => fallback.to_path_buf(),
            },
            None => fallback.to_path_buf(),
        }
    }

    fn open_browser(&mut self, folder: PathBuf) {
        self.browser = Some(folder);
    }

    fn spawn_dialog(&mut self, ctx: &egui::Context, folder: PathBuf) {
        let (tx, rx) = sync_channel(1);
        let (mode, filter_name, extensions) = (self.mode, self.filter_name, self.extensions);
        let file_name = self
            .path()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
        let ctx = ctx.clone();
        let start = folder.clone();
        let spawned = std::thread::Builder::new()
            .name("file-dialog".into())
            .spawn(move || {
                let mut d = rfd::FileDialog::new()
                    .set_directory(&start)
                    .add_filter(filter_name, extensions);
                let picked = match mode {
                    Mode::Open => d.pick_file(),
                    Mode::Save => {
                        if let Some(name) = file_name {
                            d = d.set_file_name(name);
                        }
                        d.save_file()
                    }
                };
                let _ = tx.send(picked);
                ctx.request_repaint();
            });
        match spawned {
            Ok(_) => self.dialog = Some((rx, Instant::now())),
            Err(e) => {
                self.note = Some(format!("no file dialog ({e}): pick below or type the path"));
                self.open_browser(folder);
            }
        }
    }

    /// Shows the field (labelled `label`) with its Browse button; returns a path the person
    /// picked in a dialog or the browser this frame.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        label: &str,
        fallback_folder: &Path,
    ) -> Option<PathBuf> {
        let mut picked = None;
        if let Some((rx, since)) = &self.dialog {
            if let Ok(answer) = rx.try_recv() {
                let quick = since.elapsed() < NO_DIALOG_WITHIN;
                self.dialog = None;
                match answer {
                    Some(p) => {
                        self.text = p.display().to_string();
                        self.note = None;
                        picked = Some(p);
                    }
                    None if quick => {
                        self.note = Some(
                            "No native file dialog here (no desktop portal or zenity): pick below or type the path."
                                .into(),
                        );
                        let folder = self.start_folder(fallback_folder);
                        self.open_browser(folder);
                    }
                    None => {}
                }
            } else {
                ui.ctx().request_repaint_after(Duration::from_millis(100));
            }
        }
        let label_response = ui.label(label);
        ui.horizontal(|ui| {
            let field_width = (ui.available_width() - 110.0).max(120.0);
            // A long path shows its end (the file's name) until the field is clicked into.
            let id = ui.make_persistent_id(("path field", label));
            let focused = ui.memory(|m| m.has_focus(id));
            let mut tail = (!focused)
                .then(|| tail_that_fits(ui, &self.text, field_width - FIELD_MARGIN_PT))
                .flatten();
            let response = ui
                .add(
                    egui::TextEdit::singleline(tail.as_mut().map_or(&mut self.text, |t| &mut t.1))
                        .id(id)
                        .desired_width(field_width)
                        .hint_text(match self.mode {
                            Mode::Open => "type a path or browse",
                            Mode::Save => "where to save",
                        }),
                )
                .labelled_by(label_response.id)
                .on_hover_text(self.text.clone());
            // Enter in a field that opens a file opens what was typed, as its button does.
            if self.mode == Mode::Open
                && response.lost_focus()
                && ui.input(|i| i.key_pressed(egui::Key::Enter))
            {
                picked = self.path();
            }
            if let Some((hidden, shown)) = tail
                && response.changed()
            {
                // Typed into the shortened text in the frame that focused it: keep what it hid.
                self.text = match shown.strip_prefix(ELLIPSIS) {
                    Some(rest) => format!("{hidden}{rest}"),
                    None => shown,
                };
            }
            let browsing = self.dialog.is_some();
            if ui
                .add_enabled(!browsing, egui::Button::new("Browse…"))
                .on_hover_text("choose with the system's file dialog")
                .clicked()
            {
                let folder = self.start_folder(fallback_folder);
                if has_display() {
                    self.spawn_dialog(ui.ctx(), folder);
                } else {
                    self.note =
                        Some("No display for a native dialog: pick below or type the path.".into());
                    self.open_browser(folder);
                }
            }
        });
        if let Some(note) = &self.note {
            ui.colored_label(ui.visuals().warn_fg_color, note);
        }
        if let Some(p) = self.browser_ui(ui) {
            picked = Some(p);
        }
        picked
    }

    /// The in-app browser: folders to go into, files to pick.
    fn browser_ui(&mut self, ui: &mut egui::Ui) -> Option<PathBuf> {
        let folder = self.browser.clone()?;
        let mut picked = None;
        let mut go = None;
        let mut close = false;
        egui::Frame::group(ui.style()).show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.strong(format!("Folder {}", folder.display()));
                if ui.button("Close browser").clicked() {
                    close = true;
                }
            });
            let mut entries: Vec<(bool, PathBuf)> = match std::fs::read_dir(&folder) {
                Ok(rd) => rd
                    .filter_map(Result::ok)
                    .map(|e| e.path())
                    .filter(|p| {
                        !p.file_name()
                            .is_some_and(|n| n.to_string_lossy().starts_with('.'))
                    })
                    .map(|p| (p.is_dir(), p))
                    .filter(|(dir, p)| {
                        *dir || p.extension().is_some_and(|e| {
                            self.extensions.iter().any(|x| e.eq_ignore_ascii_case(x))
                        })
                    })
                    .collect(),
                Err(e) => {
                    ui.colored_label(ui.visuals().error_fg_color, format!("cannot list it: {e}"));
                    Vec::new()
                }
            };
            entries.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
            egui::ScrollArea::vertical()
                .max_height(180.0)
                .id_salt(("browser", self.filter_name))
                .show(ui, |ui| {
                    if let Some(parent) = folder.parent()
                        && ui.button(".. (parent folder)").clicked()
                    {
                        go = Some(parent.to_path_buf());
                    }
                    for (dir, p) in &entries {
                        let name = p
                            .file_name()
                            .map(|n| n.to_string_lossy().into_owned())
                            .unwrap_or_default();
                        if *dir {
                            if ui.button(format!("{name}/")).clicked() {
                                go = Some(p.clone());
                            }
                        } else if ui.button(name).clicked() {
                            picked = Some(p.clone());
                        }
                    }
                    if entries.is_empty() {
                        ui.label(format!(
                            "no folders or .{} files here",
                            self.extensions.join(" / .")
                        ));
                    }
                });
        });
        if let Some(d) = go {
            if self.mode == Mode::Save {
                let name = self
                    .path()
                    .and_then(|p| p.file_name().map(|n| n.to_os_string()))
                    .unwrap_or_default();
                self.text = d.join(name).display().to_string();
            }
            self.browser = Some(d);
        }
        if close {
            self.browser = None;
        }
        if let Some(p) = &picked {
            self.text = p.display().to_string();
            self.browser = None;
            self.note = None;
        }
        picked
    }
}
