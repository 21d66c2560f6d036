//! Screen 1 as drawn: the instrument and recording column, and the guide (coverage maps, the
//! attitude, the next motion, progress, live C_T), top to bottom; `paint.rs` draws the maps and
//! the attitude dial.

use eframe::egui;

use egui::{RichText, vec2};

use super::super::settings::Source;
use super::super::{App, keys, plot, theme};
use super::paint::{attitude_view, coverage_map};
use super::{BAUDS, Link};
use crate::coverage::{self, Axis, Coverage, Verdict};
use crate::link::serial;
use crate::link::session::{RecordState, Session};
use crate::series;

impl App {
    pub(in crate::gui) fn ground_ui(&mut self, ui: &mut egui::Ui) {
        if ui.available_width() >= super::super::SIDE_BY_SIDE {
            ui.horizontal_top(|ui| {
                ui.vertical(|ui| {
                    // A fixed width: the column does not creep as its numbers grow.
                    ui.set_width(370.0);
                    ui.set_max_width(370.0);
                    self.connection_ui(ui);
                    ui.add_space(8.0);
                    self.recording_ui(ui);
                });
                ui.separator();
                ui.vertical(|ui| self.guide_ui(ui));
            });
        } else if matches!(self.ground.link, Link::Connected(_)) {
            // Narrow (a large scale), connected: the actions and the guide first, where the
            // operator looks while turning; the instrument and the recording below.
            self.guide_ui(ui);
            ui.separator();
            self.connection_ui(ui);
            ui.add_space(8.0);
            self.recording_ui(ui);
        } else {
            // Narrow, not connected yet: Connect first.
            self.connection_ui(ui);
            ui.add_space(8.0);
            self.recording_ui(ui);
            ui.separator();
            self.guide_ui(ui);
        }
    }

    fn connection_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Instrument");
        let idle = matches!(self.ground.link, Link::Idle);
        // Once a link is up, the link's own line in the figures below says what it is: its
        // settings are not shown, so the recording's inputs stay in the first view.
        if idle {
            ui.horizontal(|ui| {
                ui.radio_value(&mut self.settings.source, Source::Serial, "Serial port");
                ui.radio_value(
                    &mut self.settings.source,
                    Source::Emulator,
                    "Built-in emulator",
                );
            });
            match self.settings.source {
                Source::Serial => {
                    ui.horizontal(|ui| {
                        egui::ComboBox::from_label("Listed ports")
                            .width(150.0)
                            .selected_text(if self.ground.ports.is_empty() {
                                "none".to_string()
                            } else {
                                format!("{} found", self.ground.ports.len())
                            })
                            .show_ui(ui, |ui| {
                                for p in &self.ground.ports {
                                    ui.selectable_value(
                                        &mut self.settings.port,
                                        p.name.clone(),
                                        format!("{}  {}", p.name, p.description),
                                    );
                                }
                            });
                        if ui.button("Refresh").clicked() {
                            self.ground.ports = serial::list_ports();
                        }
                    });
                    let l = ui.label("Device path");
                    ui.add(
                        egui::TextEdit::singleline(&mut self.settings.port)
                            .hint_text("/dev/ttyUSB0")
                            .desired_width(f32::INFINITY),
                    )
                    .labelled_by(l.id);
                    ui.horizontal(|ui| {
                        egui::ComboBox::from_label("Baud")
                            .selected_text(self.settings.baud.to_string())
                            .show_ui(ui, |ui| {
                                for b in BAUDS {
                                    ui.selectable_value(&mut self.settings.baud, b, b.to_string());
                                }
                            });
                    });
                }
                Source::Emulator => {
                    ui.label("A simulated gradiometer turned on the ground (the fixtures' instrument), streamed over a pseudo-terminal through the same reader as a real port.");
                    ui.horizontal(|ui| {
                        let l = ui.label("Speed");
                        ui.add(
                            egui::DragValue::new(&mut self.settings.emulator_speed)
                                .range(0.5..=50.0)
                                .speed(0.1)
                                .suffix(" × real time"),
                        )
                        .labelled_by(l.id);
                    });
                }
            }
        }
        ui.add_space(4.0);
        let big = vec2(170.0, 44.0);
        match &self.ground.link {
            Link::Idle => {
                if ui
                    .add(egui::Button::new(RichText::new("Connect").size(18.0)).min_size(big))
                    .clicked()
                {
                    self.connect(ui.ctx());
                }
            }
            Link::Starting { .. } => {
                ui.horizontal(|ui| {
                    ui.spinner();
                    ui.label("starting the emulator…");
                });
            }
            Link::Closing(_) => {
                ui.horizontal(|ui| {
                    ui.spinner();
                    ui.label("disconnecting (closing the recording)…");
                });
            }
            Link::Connected(_) => {
                if ui
                    .add(egui::Button::new(RichText::new("Disconnect").size(18.0)).min_size(big))
                    .clicked()
                {
                    self.disconnect();
                }
            }
        }
        if let Link::Connected(c) = &self.ground.link {
            link_status(ui, &mut c.live.session());
        }
    }

    fn recording_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading("Recording");
        let idle = self
            .ground
            .session()
            .is_none_or(|s| s.state() == RecordState::Idle);
        ui.add_enabled_ui(idle, |ui| {
            let folder = self.settings.recording_folder.clone();
            self.ground.recording.show(ui, "Recording file", &folder);
            let l = ui.label(
                "Total field at the rotation point, nT (optional: fixes the absolute scale)",
            );
            ui.add(
                egui::TextEdit::singleline(&mut self.settings.total_field_nt)
                    .hint_text("e.g. 50213.4")
                    .desired_width(f32::INFINITY),
            )
            .labelled_by(l.id);
            // A reading belongs to a site: asked again at the next recording.
            if let Some((value, file)) = &self.ground.total_field_used
                && *value == self.settings.total_field_nt
            {
                let name = file.file_name().map(|n| n.to_string_lossy().into_owned());
                ui.add(
                    egui::Label::new(
                        RichText::new(format!(
                            "This reading was typed for the last recording ({}). Is this the same site? If not, clear it or type the new site's reading.",
                            name.unwrap_or_default()
                        ))
                        .color(ui.visuals().warn_fg_color),
                    )
                    .wrap(),
                );
                if ui.button("Clear the reading").clicked() {
                    self.settings.total_field_nt.clear();
                }
            }
            if let (Some(f), Some(c)) = (self.ground.emulated_site_field_nt, self.ground.session())
                && c.port.starts_with("built-in emulator")
            {
                ui.weak(format!(
                    "(the emulated site's magnetometer reading: {f:.1} nT)"
                ));
            }
        });
        if let Some(last) = &self.ground.last_recording {
            ui.label(format!(
                "Last recording: {} samples, {:.0} s, {}",
                last.samples,
                last.duration_s,
                last.path.display()
            ));
            // The summary stays here after the status line has gone on to other news: what
            // the recording lacks in the warning colour, then the heads' temperatures.
            let warn = ui.visuals().warn_fg_color;
            for lack in last.lacks() {
                ui.add(egui::Label::new(RichText::new(lack).color(warn)).wrap());
            }
            if let Some(p) = last.paused_words() {
                ui.add(egui::Label::new(p).wrap());
            }
            if let Some(t) = last.temperature_words() {
                ui.add(egui::Label::new(t).wrap());
            }
        }
        match &self.ground.coefficients {
            Some((file, from)) => {
                ui.label(format!(
                    "Live C_T from the {} of {from}",
                    coefficients_kind(file)
                ));
            }
            None => {
                ui.weak("Live C_T and the predicted uncertainty appear once stage-1 coefficients are known: solve stage 1 on screen 2, or open a coefficient file on screen 3.");
            }
        }
    }

    /// The recording's main actions: big, at the top of the guide, on F5/F6/F7.
    fn actions_ui(&mut self, ui: &mut egui::Ui) {
        let (state, hearing) = match self.ground.session() {
            Some(s) => (Some(s.state()), s.connected && s.silent_for().is_none()),
            None => (None, false),
        };
        // Start wants a link that is sending: a recording of nothing is no recording.
        let connected = state.is_some() && hearing;
        let idle = state.is_none_or(|s| s == RecordState::Idle);
        let big = vec2(150.0, 54.0);
        let shortcut = |k| ui.ctx().format_shortcut(&k);
        let (start, pause, finish) = (
            shortcut(keys::START),
            shortcut(keys::PAUSE),
            shortcut(keys::FINISH),
        );
        let mut clicked = [false; 3];
        ui.horizontal_wrapped(|ui| {
            clicked[0] = ui
                .add_enabled(
                    connected && idle,
                    egui::Button::new(RichText::new("Start").size(19.0))
                        .shortcut_text(start)
                        .min_size(big),
                )
                .clicked();
            let paused = state == Some(RecordState::Paused);
            clicked[1] = ui
                .add_enabled(
                    !idle,
                    egui::Button::new(
                        RichText::new(if paused { "Resume" } else { "Pause" }).size(19.0),
                    )
                    .shortcut_text(pause)
                    .min_size(big),
                )
                .clicked();
            clicked[2] = ui
                .add_enabled(
                    !idle,
                    egui::Button::new(RichText::new("Finish").size(19.0))
                        .shortcut_text(finish)
                        .min_size(big),
                )
                .clicked();
        });
        if clicked[0] {
            self.start_recording();
        }
        if clicked[1] {
            self.toggle_pause();
        }
        if clicked[2] {
            self.finish_recording();
        }
    }

    fn guide_ui(&mut self, ui: &mut egui::Ui) {
        self.actions_ui(ui);
        let Link::Connected(c) = &self.ground.link else {
            ui.heading("Rotation guide");
            ui.label("Connect the instrument (or the built-in emulator) to begin. Then press Start, and turn the instrument slowly through as many orientations as you can: the maps fill where its axes have pointed, and the guide says which way to turn next.");
            return;
        };
        let mut session = c.live.session();
        let s = &mut *session;
        let recording = s.state();
        link_banners(ui, s);
        let quiet = s.silent_for().map(|q| q.as_secs_f64());
        ui.heading(recording_heading(
            recording,
            s.connected,
            quiet,
            s.recorded(),
            &self.ground.recording.text,
        ));
        let gaps = s.recording_gaps();
        if !gaps.is_empty() {
            ui.colored_label(
                ui.visuals().warn_fg_color,
                RichText::new(format!("So far: {}.", gaps.join("; "))).strong(),
            );
        }
        let progress = s.coverage.progress() as f32;
        let verdict = s.verdict();
        // Full coverage is not yet enough where the solve's check has not accepted it.
        let covered = if progress >= 1.0 && !matches!(verdict, Verdict::Enough) {
            "orientations covered: the solve's check decides (below)".to_string()
        } else {
            format!("{:.0} % of a well-determined rotation", 100.0 * progress)
        };
        ui.label(RichText::new(covered).size(18.0));
        theme::progress_bar(ui, progress, 30.0);
        let (text, enough) = next_step(
            verdict,
            recording,
            s.coverage.samples() > 0,
            &ui.ctx().format_shortcut(&keys::FINISH),
        );
        let color = if enough {
            theme::good(ui.visuals())
        } else {
            ui.visuals().text_color()
        };
        ui.label(RichText::new(text).size(20.0).color(color).strong());
        let [fx, fz] = s.coverage.fractions();
        ui.label(format!(
            "Sections visited: x axis {:.0} %, z axis {:.0} %",
            100.0 * fx,
            100.0 * fz
        ));
        if let Some(p) = s.prediction() {
            ui.label(format!(
                "{}; the rotation's part needs < {:.2} %",
                p.words().replacen("predicted", "Predicted", 1),
                100.0 * coverage::ENOUGH_SIGMA
            ));
            // (While recording the Total field is shut: the recording's reading is set.)
            let how = if recording == RecordState::Idle {
                "type it under Total field before Start, or as the override on screen 3 before solving"
            } else {
                "type it as the override on screen 3 before solving (the Total field here is set when a recording starts)"
            };
            if let Some(ask) = p.ask_for_the_field(how) {
                ui.colored_label(ui.visuals().warn_fg_color, RichText::new(ask).strong());
            }
        }
        maps_ui(ui, s);
        ui.add_space(6.0);
        if s.has_coefficients() {
            live_ct_ui(ui, s);
        }
    }
}

/// The guide's heading: what is being recorded, or why nothing is.
fn recording_heading(
    state: RecordState,
    connected: bool,
    quiet_s: Option<f64>,
    recorded: u64,
    name: &str,
) -> String {
    match state {
        RecordState::Idle => "Rotation guide: not recording (Start, F5)".to_string(),
        RecordState::Recording if !connected => {
            format!("Recording: the link dropped ({recorded} samples kept in {name})")
        }
        RecordState::Recording if quiet_s.is_some() => format!(
            "Recording: no frame for {:.0} s ({recorded} samples so far in {name})",
            quiet_s.unwrap_or_default()
        ),
        RecordState::Recording => format!("Recording {recorded} samples to {name}"),
        RecordState::Paused => format!("Paused at {recorded} samples ({name})"),
    }
}

/// What the operator does next, and whether the rotation is enough (`finish_key`: the
/// shortcut that finishes a recording; `covered`: whether any sample is in the coverage).
fn next_step(
    verdict: Verdict,
    state: RecordState,
    covered: bool,
    finish_key: &str,
) -> (String, bool) {
    match (verdict, state) {
        (_, RecordState::Idle) if covered => (
            "Recording finished: the maps show what it covered. Solve on screen 3, or Start a new one.".to_string(),
            false,
        ),
        (_, RecordState::Idle) => (
            "Press Start to record; the guide counts recorded samples only.".to_string(),
            false,
        ),
        (Verdict::Enough, _) => (
            format!("Enough: stage 2 is well determined. Finish the recording ({finish_key})."),
            true,
        ),
        (Verdict::NotYet(hint), _) => (hint, false),
    }
}

/// The coverage maps of both axes (one without attitude) and the attitude dial.
fn maps_ui(ui: &mut egui::Ui, s: &Session) {
    // Now: not the last attitude before the link dropped or went silent.
    let live = s.connected && s.silent_for().is_none();
    let attitude = s
        .latest
        .filter(|l| live && l.status & crate::link::frame::STATUS_ATTITUDE_VALID != 0)
        .map(|l| l.attitude_deg.map(f64::from));
    let titles = if s.coverage.from_attitude() {
        [
            "Where the x axis has pointed",
            "Where the z axis has pointed",
        ]
    } else {
        [
            "Field direction seen by the instrument",
            "(no attitude: one map)",
        ]
    };
    let maps = if s.coverage.from_attitude() { 2 } else { 1 };
    let layout = MapsLayout::for_width(ui.available_width(), maps);
    let map_size = vec2(layout.map_width, layout.map_width * 0.6);
    let draw_maps = |ui: &mut egui::Ui| {
        for (axis, title) in Axis::BOTH.into_iter().zip(titles).take(maps) {
            ui.vertical(|ui| {
                // The title wraps within its map's column, which the layout counted.
                ui.set_max_width(map_size.x + 62.0);
                ui.label(title);
                let dir = attitude.map(|a| Coverage::axis_direction(&a, axis));
                coverage_map(ui, &s.coverage, axis, dir, map_size);
            });
        }
    };
    let dial = |ui: &mut egui::Ui| {
        ui.vertical(|ui| {
            ui.set_max_width(170.0);
            ui.label(if live {
                "Attitude now"
            } else {
                "Attitude now: none (link lost or silent)"
            });
            attitude_view(ui, attitude, 150.0);
        });
    };
    if layout.maps_in_a_row {
        ui.horizontal_top(|ui| {
            draw_maps(ui);
            if layout.dial_beside {
                dial(ui);
            }
        });
    } else {
        draw_maps(ui);
    }
    if !layout.dial_beside {
        dial(ui);
    }
    ui.label(
        "Maps: filled, visited; orange edge, still to visit; blank, not needed (the z axis need not point up). The ring: where the axis points now.",
    );
}

/// How the coverage maps and the attitude dial share the column: the maps shrink to it (down
/// to 140 points each), the dial goes below them when even that does not fit, and the maps
/// stack when two side by side do not: nothing is cut off at the right (an egui row does not
/// wrap a group that is wider than what is left of it).
#[derive(Debug, Clone, Copy, PartialEq)]
struct MapsLayout {
    map_width: f32,
    maps_in_a_row: bool,
    dial_beside: bool,
}

impl MapsLayout {
    /// Each map's labels take 62 points beside it, the dial 170, the spacing 24.
    fn for_width(available: f32, maps: usize) -> Self {
        let n = maps as f32;
        let width = |n: f32, dial: f32| ((available - dial - n * 62.0 - 24.0) / n).min(250.0);
        let (map_width, maps_in_a_row, dial_beside) = if width(n, 170.0) >= 140.0 {
            (width(n, 170.0), true, true)
        } else if width(n, 0.0) >= 140.0 {
            (width(n, 0.0), true, false)
        } else {
            (width(1.0, 0.0).max(100.0), false, false)
        };
        Self {
            map_width,
            maps_in_a_row,
            dial_beside,
        }
    }
}

/// What a coefficient file the live C_T goes through holds: stage 1's alone (every scale 1),
/// or both stages'.
fn coefficients_kind(file: &crate::coefficients::CoefficientFile) -> &'static str {
    if crate::geometry::Component::ALL
        .iter()
        .all(|&c| file.components.get(c).scale == 1.0)
    {
        "stage-1 coefficients"
    } else {
        "coefficients (both stages)"
    }
}

/// The live C_T through the coefficients, with its spread over the recording.
fn live_ct_ui(ui: &mut egui::Ui, s: &Session) {
    let spread = s
        .ct_spread()
        .filter(|(_, n)| *n > 1)
        // (Of the recording's samples, those since the coefficients came whose filter
        // window is whole: fewer than recorded where they came late.)
        .map(|(sd, n)| {
            let of = s.recorded_or_finished().max(n);
            format!(" · spread {sd:.3} nT/m over {n} of {of} recorded samples")
        })
        .unwrap_or_default();
    ui.label(format!(
        "Live C_T (through the {}){}{spread}",
        s.coefficients().map_or("coefficients", coefficients_kind),
        s.ct_now()
            .map(|c| format!(": {c:.2} nT/m"))
            .unwrap_or_default()
    ));
    // Decimated first, so only the plotted points are shifted to start at 0; each run
    // between gaps is its own line.
    let t0 = s.ct_trace.first().map_or(0.0, |p| p[0]);
    let mut runs = series::runs(&s.ct_trace, f64::INFINITY, series::MAX_POINTS);
    runs.iter_mut().flatten().for_each(|p| p[0] -= t0);
    let color = ui.visuals().text_color();
    plot::framed("live-ct", 170.0)
        .x_axis_label("instrument clock since the trace began, s (gaps left blank)")
        .y_axis_label("C_T, nT/m")
        .show(ui, |p| plot::lines(p, "C_T", color, &runs));
}

/// What stops a recording from being any use, above the guide where the operator looks: the
/// wrong instrument, coefficients that do not fit it, a link that dropped or went silent.
fn link_banners(ui: &mut egui::Ui, s: &Session) {
    let banner = |ui: &mut egui::Ui, text: String, color: egui::Color32| {
        egui::Frame::new()
            .stroke(egui::Stroke::new(2.0, color))
            .inner_margin(8.0)
            .corner_radius(4.0)
            .show(ui, |ui| {
                ui.add(egui::Label::new(RichText::new(text).color(color).strong()).wrap());
            });
    };
    let error = ui.visuals().error_fg_color;
    let warn = ui.visuals().warn_fg_color;
    if let Some(why) = s.instrument_mismatch().or_else(|| s.coefficients_misfit()) {
        banner(ui, why, error);
    }
    let recorded = s.recording_summary();
    if !s.connected {
        let kept = match recorded {
            Some(r) => format!(
                " {} samples are kept in the recording, which goes on when it is back.",
                r.samples
            ),
            None => String::new(),
        };
        let when = recorded
            .and_then(|r| r.drops.last())
            .map(|t| format!(" at {t} UTC"))
            .unwrap_or_default();
        banner(
            ui,
            format!(
                "The link dropped{when}: {}. Plug the cable back in; the link reconnects by itself.{kept}",
                s.last_disconnect.as_deref().unwrap_or("the port went away")
            ),
            error,
        );
    } else if let Some(quiet) = s.silent_for() {
        banner(
            ui,
            format!(
                "The link is silent: no frame from the instrument for {:.0} s. Check that it is on and the cable is in; the port is still open.",
                quiet.as_secs_f64()
            ),
            warn,
        );
    } else if let Some(r) = recorded.filter(|r| !r.drops.is_empty()) {
        banner(
            ui,
            format!(
                "The link dropped during this recording (at {} UTC) and came back: every sample received is kept, the time it was out is a gap.",
                r.drops.join(", ")
            ),
            warn,
        );
    }
}

/// Link figures: state, instrument, rate, errors.
fn link_status(ui: &mut egui::Ui, s: &mut Session) {
    let rate = s
        .instrument_rate_hz()
        .map_or("–".to_string(), |r| format!("{r:.2} Hz"));
    // Values wrap within the column rather than widen it as their numbers grow.
    let value = |ui: &mut egui::Ui, text: RichText| {
        ui.add(egui::Label::new(text).wrap());
    };
    let width = (ui.available_width() - LINK_NAME_WIDTH).max(120.0);
    egui::Grid::new("link-status")
        .num_columns(2)
        .striped(true)
        .min_col_width(LINK_NAME_WIDTH - 8.0)
        .max_col_width(width)
        .show(ui, |ui| {
            ui.label("Link");
            if let Some(quiet) = s.silent_for() {
                value(
                    ui,
                    RichText::new(format!(
                        "SILENT: no frame for {:.0} s on {} (is the instrument on, the baud right?)",
                        quiet.as_secs_f64(),
                        s.port
                    ))
                    .color(ui.visuals().warn_fg_color),
                );
            } else if s.connected {
                let good = theme::good(ui.visuals());
                value(
                    ui,
                    RichText::new(format!("connected: {}", s.port)).color(good),
                );
            } else {
                let error = ui.visuals().error_fg_color;
                value(
                    ui,
                    RichText::new("DISCONNECTED: waiting for it to come back").color(error),
                );
            }
            ui.end_row();
            if let Some(why) = &s.last_disconnect {
                ui.label("Last drop");
                let at = s.last_disconnect_utc.as_deref().unwrap_or("?");
                value(ui, RichText::new(format!("{at} UTC: {why}")));
                ui.end_row();
            }
            ui.label("Instrument");
            ui.label(if s.serial.is_empty() {
                "(no info frame yet)"
            } else {
                &s.serial
            });
            ui.end_row();
            ui.label("Rate");
            value(ui, RichText::new(format!("{rate} (instrument clock)")));
            ui.end_row();
            ui.label("Samples");
            ui.label(s.stats.samples.to_string());
            ui.end_row();
            if let Some(t) = s.temperature_words() {
                ui.label("Heads");
                value(
                    ui,
                    RichText::new(t.trim_start_matches("heads ").to_string()),
                );
                ui.end_row();
            }
            ui.label("Errors");
            value(
                ui,
                RichText::new(format!(
                    "{} CRC, {} ({} missing), {} junk bytes",
                    s.stats.crc_errors,
                    match s.stats.seq_gaps {
                        1 => "1 gap".to_string(),
                        n => format!("{n} gaps"),
                    },
                    s.stats.missing_samples,
                    s.stats.junk_bytes
                )),
            );
            ui.end_row();
        });
}

/// The width of the link grid's name column, points ("Instrument" and the spacing).
const LINK_NAME_WIDTH: f32 = 95.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_maps_and_the_dial_fit_the_column_they_are_given() {
        // What each layout takes: the maps with their labels, the dial beside them or not.
        let used = |l: MapsLayout, maps: usize| {
            let row = if l.maps_in_a_row { maps as f32 } else { 1.0 };
            row * (l.map_width + 62.0) + if l.dial_beside { 170.0 } else { 0.0 } + 24.0
        };
        for maps in [1, 2] {
            for available in [
                300.0, 384.0, 420.0, 470.0, 533.0, 571.0, 640.0, 900.0, 1300.0,
            ] {
                let l = MapsLayout::for_width(available, maps);
                assert!(
                    used(l, maps) <= available.max(100.0 + 62.0 + 24.0) + 0.01,
                    "{available}, {maps}: {l:?}"
                );
                assert!(l.map_width >= 100.0 && l.map_width <= 250.0, "{l:?}");
            }
        }
        // A wide column keeps one row; 150 % at 800x600 puts the dial below two maps.
        let wide = MapsLayout::for_width(1300.0, 2);
        assert!(wide.maps_in_a_row && wide.dial_beside && wide.map_width == 250.0);
        let narrow = MapsLayout::for_width(533.0, 2);
        assert!(narrow.maps_in_a_row && !narrow.dial_beside, "{narrow:?}");
        let tiny = MapsLayout::for_width(384.0, 2);
        assert!(!tiny.maps_in_a_row && !tiny.dial_beside, "{tiny:?}");
    }

    #[test]
    fn the_heading_says_why_a_recording_gets_no_samples() {
        let name = "round.mcap";
        assert_eq!(
            recording_heading(RecordState::Recording, true, None, 1200, name),
            "Recording 1200 samples to round.mcap"
        );
        // A dropped link comes before a silent one: the cable, not the instrument.
        assert_eq!(
            recording_heading(RecordState::Recording, false, Some(4.0), 1200, name),
            "Recording: the link dropped (1200 samples kept in round.mcap)"
        );
        assert_eq!(
            recording_heading(RecordState::Recording, true, Some(3.6), 1200, name),
            "Recording: no frame for 4 s (1200 samples so far in round.mcap)"
        );
        assert_eq!(
            recording_heading(RecordState::Paused, false, None, 7, name),
            "Paused at 7 samples (round.mcap)"
        );
        assert!(recording_heading(RecordState::Idle, true, None, 0, name).contains("Start, F5"));
    }

    #[test]
    fn the_next_step_is_enough_only_while_recording() {
        let hint = || Verdict::NotYet("turn the x axis down".into());
        assert_eq!(
            next_step(Verdict::Enough, RecordState::Recording, true, "F6"),
            (
                "Enough: stage 2 is well determined. Finish the recording (F6).".into(),
                true
            )
        );
        assert_eq!(
            next_step(hint(), RecordState::Paused, true, "F6"),
            ("turn the x axis down".into(), false)
        );
        // Not recording: what the maps show, or how to begin, whatever the verdict.
        let (done, enough) = next_step(Verdict::Enough, RecordState::Idle, true, "F6");
        assert!(done.starts_with("Recording finished") && !enough);
        let (begin, _) = next_step(hint(), RecordState::Idle, false, "F6");
        assert!(begin.starts_with("Press Start"));
    }
}
