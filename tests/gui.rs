//! The desktop app driven headlessly by the labels a person sees (egui_kittest): connect the
//! built-in emulator, record a ground rotation until the guide says enough, import the fixture
//! flight, solve, export, save the report; the shown table and the report must equal the batch
//! mode's on the same inputs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use eframe::egui;
use eframe::egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT, Queryable};
use gradcal::coefficients::CoefficientFile;
use gradcal::gui::settings::{Settings, Source, ThemeChoice};
use gradcal::gui::{App, Tab};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

/// The status line's top in the harness's 1366x768: the screen ends there.
const STATUS_TOP: f32 = 768.0 - 40.0;

/// What a maximised window on a 1366x768 screen has less than the harness: its title bar (20
/// px under openbox). What is laid out from the top is that much nearer the screen's foot.
const TITLE_BAR: f32 = 20.0;

fn harness(app: App) -> Harness<'static, App> {
    Harness::builder()
        .with_size(egui::vec2(1366.0, 768.0))
        .with_max_steps(200)
        .build_ui_state(|ui, app: &mut App| app.show(ui), app)
}

/// An app whose settings live in `dir`, with the emulator as the source at `speed`.
fn app_in(dir: &Path, speed: f64) -> App {
    let path = dir.join("settings.json");
    Settings {
        source: Source::Emulator,
        emulator_speed: speed,
        recording_folder: dir.to_path_buf(),
        export_folder: dir.to_path_buf(),
        flight_folder: dir.to_path_buf(),
        ..Settings::default()
    }
    .save(&path)
    .unwrap();
    App::new(Some(path))
}

/// Steps the app (in real time) until `done` holds; panics with the status line after `limit`.
fn wait_until(
    h: &mut Harness<'_, App>,
    limit: Duration,
    what: &str,
    done: impl Fn(&Harness<'_, App>) -> bool,
) {
    let start = Instant::now();
    while !done(h) {
        assert!(
            start.elapsed() < limit,
            "gave up waiting for {what}; status: {:?}",
            h.state().status_text()
        );
        std::thread::sleep(Duration::from_millis(30));
        h.step();
    }
}

/// Clicks what is labelled `label` and lets the app draw the outcome.
fn click(h: &mut Harness<'_, App>, label: &str) {
    h.get_by_label(label).click();
    h.step();
    h.step();
}

/// The failure shown on screen `tab` (empty when none).
fn problem_on(h: &Harness<'_, App>, tab: Tab) -> String {
    h.state().problem(tab).unwrap_or_default().to_string()
}

fn shows(h: &Harness<'_, App>, text: &str) -> bool {
    h.query_all_by_label_contains(text).next().is_some()
}

/// The app in `dir`, its built-in emulator at 25 times real time, connected.
fn connected_to_the_emulator(dir: &Path) -> Harness<'static, App> {
    let mut h = harness(app_in(dir, 25.0));
    h.step();
    connect(&mut h);
    h
}

/// Connects the app's chosen source and waits until the built-in emulator is heard.
fn connect(h: &mut Harness<'_, App>) {
    click(h, "Connect");
    wait_until(h, Duration::from_secs(120), "the emulator", |h| {
        shows(h, "connected: built-in emulator")
    });
}

fn set_text(h: &mut Harness<'_, App>, label: &str, text: &str) {
    h.get_by_role_and_label(Role::TextInput, label)
        .set_text_value_accesskit(text);
    h.step();
    h.step();
}

#[test]
fn the_main_flow_from_emulator_to_exported_file() {
    let dir = tempfile::tempdir().unwrap();
    // 1. Connect to the built-in emulator.
    let mut h = connected_to_the_emulator(dir.path());
    wait_until(&mut h, Duration::from_secs(10), "an info frame", |h| {
        !shows(h, "(no info frame yet)")
    });
    let site_field = h
        .state()
        .ground
        .emulated_site_field_nt
        .expect("the emulator's site field");
    let total_field = "Total field at the rotation point, nT (optional: fixes the absolute scale)";
    set_text(&mut h, total_field, &format!("{site_field:.1}"));
    // The rate is the instrument's, by its clock, though the emulator runs 25 times faster.
    wait_until(&mut h, Duration::from_secs(10), "the rate", |h| {
        shows(h, "40.00 Hz (instrument clock)")
    });
    wait_until(
        &mut h,
        Duration::from_secs(10),
        "the heads' temperatures",
        |h| shows(h, "degrees C"),
    );
    // What is set before Start is in the first view once the link's figures are up (the
    // link's settings were shown above it, and pushed it below the window).
    let input = h.get_by_role_and_label(Role::TextInput, total_field).rect();
    assert!(
        input.bottom() < STATUS_TOP - TITLE_BAR,
        "the total field's input at {input:?} is below the view"
    );

    // 2. Record until the guide says enough. The file is named for when it starts.
    std::thread::sleep(Duration::from_millis(1100));
    let stamp = |t: &str| -> String { t.chars().filter(|c| c.is_ascii_digit()).collect() };
    let started = stamp(&gradcal::coefficients::now_utc());
    click(&mut h, "Start F5");
    assert!(shows(&h, "samples to"), "{:?}", h.state().status_text());
    wait_until(&mut h, Duration::from_secs(120), "enough coverage", |h| {
        shows(h, "Enough: stage 2 is well determined")
    });
    assert!(shows(&h, "100 % of a well-determined rotation"));
    click(&mut h, "Finish F7");
    // The session thread closes the file; the window goes on meanwhile.
    wait_until(
        &mut h,
        Duration::from_secs(30),
        "the recording to close",
        |h| h.state().ground.last_recording.is_some(),
    );
    let recording = h
        .state()
        .ground
        .last_recording
        .clone()
        .expect("a finished recording");
    assert!(recording.samples > 1000, "{recording:?}");
    let named = stamp(&recording.path.file_name().unwrap().to_string_lossy());
    assert!(
        named
            .parse::<u64>()
            .unwrap()
            .abs_diff(started.parse().unwrap())
            <= 1,
        "{named} vs the start {started}"
    );
    // The total-field reading went into that file; the next recording asks about it.
    assert!(shows(&h, "This reading was typed for the last recording"));
    assert!(shows(&h, "Clear the reading"));
    eprintln!(
        "enough after {} samples ({:.0} s of rotation)",
        recording.samples, recording.duration_s
    );
    assert!(shows(
        &h,
        &format!("recorded {} samples", recording.samples)
    ));
    // The heads' temperatures over the recording stay on the screen, not only in the status
    // line's news (its own label, apart from the status line's sentence).
    let heads = recording.temperature_words().expect("the emulator's heads");
    assert!(
        h.query_all_by_label(&heads).next().is_some(),
        "{heads:?} on the screen"
    );
    click(&mut h, "Disconnect");
    wait_until(&mut h, Duration::from_secs(30), "the link to close", |h| {
        shows(h, "Connect")
    });

    // 3. Import the fixture flight.
    click(&mut h, "2  Flight log");
    set_text(
        &mut h,
        "Flight log file (MCAP or CSV)",
        fixture("flight.mcap").to_str().unwrap(),
    );
    // Enter in the field opens it, as the button does.
    h.get_by_role_and_label(Role::TextInput, "Flight log file (MCAP or CSV)")
        .focus();
    h.step();
    h.key_press(egui::Key::Enter);
    h.step();
    h.step();
    assert!(
        h.state().flight.is_importing() || h.state().flight.data.is_some(),
        "Enter in the path field opened the flight"
    );
    wait_until(&mut h, Duration::from_secs(60), "the flight import", |h| {
        h.state().flight.data.is_some() && !h.state().flight.is_importing()
    });
    assert!(shows(&h, "samples, 900 s"), "flight summary");

    // 4. Solve: the ground log is the recording just made.
    click(&mut h, "3  Solve and export");
    assert_eq!(
        h.state().solve.ground.text,
        recording.path.display().to_string()
    );
    click(&mut h, "Solve F9");
    wait_until(&mut h, Duration::from_secs(300), "the solve", |h| {
        !h.state().solve.is_solving()
    });
    assert!(
        h.state().solve.result.is_some(),
        "{:?}",
        h.state().status_text()
    );

    // 5. Export, and check the file.
    let out = dir.path().join("from-the-app.json");
    set_text(
        &mut h,
        "Save the coefficient file as",
        out.to_str().unwrap(),
    );
    click(&mut h, "Export coefficients Ctrl+S");
    assert!(shows(
        &h,
        &format!("Coefficient file written: {}", out.display())
    ));
    let exported = CoefficientFile::read(&out).expect("the exported file validates");
    // Exporting again to the same file asks first, and keeps the file until Replace.
    std::fs::write(&out, b"an older file").unwrap();
    click(&mut h, "Export coefficients Ctrl+S");
    assert!(shows(
        &h,
        "exists already. Replace it with this coefficient file?"
    ));
    assert_eq!(std::fs::read(&out).unwrap(), b"an older file");
    // The question pushes the buttons down: the screen follows them (a short animation), so
    // they stay in view.
    for _ in 0..30 {
        h.step();
    }
    let export = h
        .get_by_role_and_label(Role::Button, "Export coefficients Ctrl+S")
        .rect();
    assert!(
        export.bottom() <= STATUS_TOP,
        "Export at {export:?} under the question"
    );
    click(&mut h, "Replace");
    assert_eq!(CoefficientFile::read(&out).unwrap(), exported);
    // The question pushed the buttons down and the screen followed them: back to its top,
    // as the operator would scroll, for the layout checks below.
    h.get_by_label("Inputs").scroll_to_me();
    h.step();
    h.step();
    // Plain words on the results; the technical parts behind Details.
    for jargon in ["Fig. 3", "LostPatience", "its prior"] {
        assert!(!shows(&h, jargon), "{jargon} on screen 3");
    }
    assert!(shows(&h, "Details: the full-tensor mixing per baseline"));
    let report = dir.path().join("from-the-app.html");
    set_text(
        &mut h,
        "Save the calibration report (HTML) as",
        report.to_str().unwrap(),
    );
    click(&mut h, "Save report");
    assert!(shows(&h, &format!("Report written: {}", report.display())));

    // The batch mode on the same inputs gives the same file and the table shows its figures.
    let batch_out = dir.path().join("batch.json");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(["--batch", "--flight"])
        .arg(fixture("flight.mcap"))
        .arg("--ground")
        .arg(&recording.path)
        .arg("--out")
        .arg(&batch_out)
        .arg("--report")
        .arg(dir.path().join("batch.html"))
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let batch = CoefficientFile::read(&batch_out).unwrap();
    assert_eq!(
        serde_json::to_value(&exported.components).unwrap(),
        serde_json::to_value(&batch.components).unwrap()
    );
    // The app's report is the page --batch --report writes, but for the time of the solve.
    let page = |path: &Path, file: &CoefficientFile| {
        std::fs::read_to_string(path)
            .unwrap()
            .replace(&file.created_utc, "(time)")
    };
    let app_page = page(&report, &exported);
    assert_eq!(app_page, page(&dir.path().join("batch.html"), &batch));
    assert!(app_page.contains("Table I") && app_page.contains("<svg"));
    let quality = batch.quality.as_ref().unwrap();
    let mut cells = Vec::new();
    for c in quality["stage1"]["components"].as_array().unwrap() {
        cells.push(format!("{:.3}", c["rms_before_nt_m"].as_f64().unwrap()));
        cells.push(format!("{:.3}", c["rms_after_nt_m"].as_f64().unwrap()));
        cells.push(format!("{:.1}", c["improvement_ratio"].as_f64().unwrap()));
    }
    let ct = &quality["stage1"]["ct"];
    cells.push(format!("{:.3}", ct["rms_after_nt_m"].as_f64().unwrap()));
    for s in quality["stage2"]["scales"].as_array().unwrap() {
        cells.push(format!("{:.5}", s["p"].as_f64().unwrap()));
        cells.push(format!("{:.5}", s["sigma"].as_f64().unwrap()));
    }
    for cell in &cells {
        assert!(
            h.query_all_by_label(cell).next().is_some(),
            "the table does not show {cell}"
        );
    }
    assert_eq!(cells.len(), 6 * 3 + 1 + 12);
    // Where the frame comes from, and the offsets' change since the flight with its sigmas.
    assert_eq!(quality["frame_source"], "AHRS");
    assert!(shows(&h, "Frame of the corrected tensor: AHRS"));
    for o in quality["offset_change"].as_array().unwrap() {
        let cell = format!(
            "{:+.2} ± {:.2}",
            o["nT_m"].as_f64().unwrap(),
            o["sigma"].as_f64().unwrap()
        );
        assert!(shows(&h, &cell), "the results do not show {cell}");
    }

    // 6. Every screen, filled, at every scale from 70 to 200 % in 10 % steps, in both themes,
    // on 1366x768.
    every_scale_is_clean(&mut h, &Tab::ALL);
}

/// `tabs` as they are now at every scale from 70 to 200 % in 10 % steps, in both themes, on
/// 1366x768: no [`layout_problems`]. Leaves the app at 100 %, Sunlight.
fn every_scale_is_clean(h: &mut Harness<'_, App>, tabs: &[Tab]) {
    let mut all = Vec::new();
    for theme in [ThemeChoice::Sunlight, ThemeChoice::Dark] {
        for step in 7..=20 {
            let scale = step as f32 / 10.0;
            h.state_mut().settings.theme = theme;
            h.state_mut().settings.ui_scale = scale;
            for &tab in tabs {
                h.state_mut().tab = tab;
                for _ in 0..4 {
                    h.step();
                }
                let mut problems = layout_problems(h);
                if step == 10 {
                    problems.extend(primary_buttons_out_of_view(h, tab));
                }
                for p in problems {
                    all.push(format!(
                        "{tab:?} at {:.0} % ({theme:?}): {p}",
                        100.0 * scale
                    ));
                }
            }
        }
    }
    h.state_mut().settings.theme = ThemeChoice::Sunlight;
    h.state_mut().settings.ui_scale = 1.0;
    for _ in 0..4 {
        h.step();
    }
    assert!(all.is_empty(), "{}", all.join("\n"));
}

/// The main buttons of `tab` that are not in view without scrolling (above the status line).
fn primary_buttons_out_of_view(h: &Harness<'_, App>, tab: Tab) -> Vec<String> {
    let buttons: &[&str] = match tab {
        Tab::Ground => &["Start F5", "Pause F6", "Finish F7"],
        Tab::Flight => &["Open flight log Ctrl+O"],
        Tab::Solve => &["Solve F9", "Export coefficients Ctrl+S", "Save report"],
    };
    let view_bottom = STATUS_TOP;
    buttons
        .iter()
        .filter_map(|b| {
            let r = h.get_by_role_and_label(Role::Button, b).rect();
            (r.bottom() > view_bottom).then(|| format!("{b} at {r:?} is below the view at 100 %"))
        })
        .collect()
}

/// What a person would see wrong on the current screen: two controls or texts over each
/// other, or a part of the top bar outside the window (it does not scroll). The screen below
/// it scrolls both ways, so its content may extend past the window; the status line is one
/// line cut with an ellipsis.
fn layout_problems(h: &Harness<'_, App>) -> Vec<String> {
    // (The harness's screen, in points at the scale.)
    let window = h.ctx.content_rect();
    let widgets = [
        Role::Button,
        Role::Label,
        Role::TextInput,
        Role::CheckBox,
        Role::RadioButton,
        Role::ComboBox,
        Role::SpinButton,
        Role::Slider,
    ];
    let nodes: Vec<(String, egui::Rect)> = h
        .root()
        .children_recursive()
        .filter(|n| widgets.contains(&n.accesskit_node().role()))
        .map(|n| {
            let label = n
                .accesskit_node()
                .label()
                .or_else(|| n.accesskit_node().value())
                .unwrap_or_default();
            (
                format!("{:?} {label:?}", n.accesskit_node().role()),
                n.rect(),
            )
        })
        .filter(|(_, r)| r.width() > 0.5 && r.height() > 0.5)
        .collect();
    // The top bar ends below the tabs; the status line begins at its "Clear" button or
    // shortcut list.
    let tab_bottom = nodes
        .iter()
        .filter(|(name, _)| name.contains("1  Ground") || name.contains("3  Solve"))
        .map(|(_, r)| r.bottom())
        .fold(0.0, f32::max);
    let top_bar_bottom = nodes
        .iter()
        .filter(|(_, r)| r.top() < tab_bottom + 2.0)
        .map(|(_, r)| r.bottom())
        .fold(tab_bottom, f32::max)
        + 12.0;
    // The status line: its Clear button and its one text.
    let status_start: String = h
        .state()
        .status_text()
        .unwrap_or("F5 start")
        .chars()
        .take(20)
        .collect();
    // The failure panel above the status line: from its text up.
    let problem_top = h
        .state()
        .problem(h.state().tab)
        .and_then(|p| {
            let words: String = p.chars().take(30).collect();
            nodes
                .iter()
                .filter(|(name, _)| name.contains(&words))
                .map(|(_, r)| r.top() - 12.0)
                .reduce(f32::min)
        })
        .unwrap_or(f32::INFINITY);
    let group = |name: &str, r: &egui::Rect| {
        if r.bottom() <= top_bar_bottom {
            0
        } else if name == "Button \"Clear\""
            || name.contains(&status_start)
            || name.contains("F7 finish)")
        {
            // (The status line says a recording's keys while one goes on.)
            2
        } else if r.top() >= problem_top {
            3
        } else {
            1
        }
    };
    let mut problems = Vec::new();
    // The top bar is at most two rows: the view controls sit right under the tabs at most,
    // and the screen's own work starts below them.
    let controls = nodes
        .iter()
        .find(|(name, _)| name == "Button \"Sunlight\"")
        .map_or(f32::INFINITY, |(_, r)| r.bottom());
    if controls > tab_bottom + 60.0 {
        problems.push(format!(
            "the view controls are at {controls:.0}, the tabs end at {tab_bottom:.0}"
        ));
    }
    for (name, r) in nodes.iter().filter(|(n, r)| group(n, r) != 1) {
        if !window.contains_rect(*r) {
            problems.push(format!("{name} at {r:?} is outside the window {window:?}"));
        }
    }
    // The screen scrolls down, not sideways: nothing of it may lie past the window's right
    // edge, where it would be cut off (a table losing its last columns).
    for (name, r) in nodes.iter().filter(|(n, r)| group(n, r) == 1) {
        if r.right() > window.right() + 0.5 {
            problems.push(format!(
                "{name} at {r:?} is cut off at the right edge {:.0}",
                window.right()
            ));
        }
    }
    for (i, (a, ra)) in nodes.iter().enumerate() {
        for (b, rb) in &nodes[i + 1..] {
            // The screen scrolls under the status line: only parts of one place can collide.
            if group(a, ra) != group(b, rb) {
                continue;
            }
            let overlap = ra.shrink(1.0).intersect(rb.shrink(1.0));
            let one_in_other = ra.contains_rect(*rb) || rb.contains_rect(*ra);
            if overlap.is_positive() && !one_in_other {
                problems.push(format!("{a} {ra:?} overlaps {b} {rb:?}"));
            }
        }
    }
    problems
}

#[test]
fn a_recording_goes_on_while_no_frame_is_drawn() {
    // A minimized window: eframe stops drawing it. 60 s of the emulated rotation (at 25 times
    // real time) go by without a single frame, and every sample is in the file.
    let dir = tempfile::tempdir().unwrap();
    let mut h = connected_to_the_emulator(dir.path());
    click(&mut h, "Start F5");
    let start = h.state().ground.session().unwrap().recorded();
    std::thread::sleep(Duration::from_secs_f64(60.0 / 25.0));
    let (recorded, missing) = {
        let s = h.state().ground.session().unwrap();
        (s.recorded(), s.stats.missing_samples)
    };
    assert!(
        recorded - start >= 2000,
        "{} samples recorded in 60 s of instrument time with no frame drawn",
        recorded - start
    );
    assert_eq!(missing, 0, "no sample missing");
    // On another screen the status line says a recording is going on, and the recording's
    // keys work there.
    click(&mut h, "3  Solve and export");
    assert!(shows(&h, "Recording: "), "{:?}", h.state().status_text());
    h.key_press(egui::Key::F6);
    h.step();
    assert!(shows(&h, "Paused at "), "F6 pauses on screen 3");
    // (Long enough for samples to go by unrecorded: the file has a break there.)
    std::thread::sleep(Duration::from_millis(300));
    h.step();
    h.key_press(egui::Key::F6);
    h.step();
    assert!(shows(&h, "Recording: "), "F6 resumes on screen 3");
    // The window's close button while recording asks first; keeping on records on.
    let close = |h: &mut Harness<'_, App>, on: bool| {
        let events = &mut h
            .input_mut()
            .viewports
            .entry(egui::ViewportId::ROOT)
            .or_default()
            .events;
        events.retain(|e| *e != egui::ViewportEvent::Close);
        if on {
            events.push(egui::ViewportEvent::Close);
        }
    };
    close(&mut h, true);
    h.step();
    close(&mut h, false);
    h.step();
    assert!(shows(&h, "A recording is going on"), "asked before closing");
    click(&mut h, "Keep recording");
    h.step();
    assert!(!shows(&h, "A recording is going on"));
    assert!(shows(&h, "Recording: "), "still recording");
    // F5 while recording starts nothing (nor leaves the screen).
    let recorded_before = h.state().ground.session().unwrap().recorded();
    h.key_press(egui::Key::F5);
    h.step();
    assert_eq!(h.state().tab, Tab::Solve);
    assert!(h.state().ground.session().unwrap().recorded() >= recorded_before);
    h.key_press(egui::Key::F7);
    h.step();
    wait_until(
        &mut h,
        Duration::from_secs(30),
        "the recording to close",
        |h| h.state().ground.last_recording.is_some(),
    );
    assert!(
        !shows(&h, "Recording: "),
        "the status line lets go when it closes"
    );
    let summary = h.state().ground.last_recording.clone().unwrap();
    let log = gradcal::log::import(&summary.path).unwrap();
    assert_eq!(log.t_s.len() as u64, summary.samples);
    // The pause is told as a pause, not as samples the instrument lost.
    assert_eq!((summary.pauses, summary.gaps), (1, 0), "{summary:?}");
    assert!(summary.lacks().is_empty(), "{:?}", summary.lacks());
    // No gap while no frame was drawn: the one break is the pause's.
    assert_eq!(
        log.segments.len(),
        2,
        "one break in the file, at the pause: {:?}",
        log.segments
    );
    assert!(log.segments[0].end as u64 >= recorded, "{:?}", log.segments);
    assert!(summary.samples >= recorded);
}

#[test]
fn settings_are_remembered_between_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("settings.json");
    {
        let mut h = harness(App::new(Some(path.clone())));
        h.step();
        click(&mut h, "Dark");
        // The scale is a list: each choice is one click, wherever the pointer was.
        click(&mut h, "Scale");
        click(&mut h, "110 %");
        set_text(&mut h, "Device path", "/dev/ttyFAKE7");
        click(&mut h, "Settings");
        h.get_by_role_and_label(Role::SpinButton, "x baseline (fluxgates 0 and 2)")
            .set_value_accesskit(0.125);
        h.step();
        h.step();
        // The filter's window is odd: a step onto 8 goes on to 9, a step down from 9 to 7.
        let window = "Derivative filter window, samples (odd)";
        for (typed, kept) in [(8.0, 9), (8.0, 7), (11.0, 11)] {
            h.get_by_role_and_label(Role::SpinButton, window)
                .set_value_accesskit(typed);
            h.step();
            h.step();
            assert_eq!(h.state().settings.solver.sg_window, kept, "typed {typed}");
        }
        drop(h);
    }
    let (s, note) = Settings::load(&path);
    assert_eq!(note, None);
    assert_eq!(s.port, "/dev/ttyFAKE7");
    assert_eq!(s.theme, gradcal::gui::settings::ThemeChoice::Dark);
    assert!((s.ui_scale - 1.1).abs() < 1e-6);
    assert_eq!(s.baseline_x_m, 0.125);
    let mut h = harness(App::new(Some(path)));
    h.step();
    assert_eq!(
        h.get_by_role_and_label(Role::TextInput, "Device path")
            .value()
            .as_deref(),
        Some("/dev/ttyFAKE7")
    );
}

#[test]
fn a_long_path_shows_its_file_name_until_the_field_is_clicked_into() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    let name = "ground-20261221T124936.mcap";
    let long = format!(
        "/home/operator/{}{name}",
        "calibration-2026-12-14/".repeat(4)
    );
    h.state_mut().ground.recording.text = long.clone();
    h.step();
    h.step();
    let field = || "Recording file";
    let shown = h
        .get_by_role_and_label(Role::TextInput, field())
        .value()
        .unwrap();
    // The end of the path, as much as fits: most of the file's name in a narrow column.
    let end = shown.strip_prefix('…').expect("shortened at its start");
    assert!(
        long.ends_with(end) && end.len() >= name.len() / 2 && end.len() < long.len() / 2,
        "{shown:?}"
    );
    // Clicked into, the whole path is there to edit; typing keeps it.
    h.get_by_role_and_label(Role::TextInput, field()).focus();
    h.step();
    h.step();
    let value = h.get_by_role_and_label(Role::TextInput, field()).value();
    assert_eq!(value.as_deref(), Some(long.as_str()));
    h.get_by_role_and_label(Role::TextInput, field())
        .type_text("x");
    h.step();
    h.step();
    assert!(
        h.state()
            .ground
            .recording
            .text
            .starts_with("/home/operator/")
    );
    assert_eq!(h.state().ground.recording.text.len(), long.len() + 1);
}

#[test]
fn bad_input_is_reported_not_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    // A serial device that does not exist.
    click(&mut h, "Serial port");
    set_text(&mut h, "Device path", "/dev/does-not-exist-42");
    click(&mut h, "Connect");
    assert!(
        shows(&h, "/dev/does-not-exist-42"),
        "{:?}",
        h.state().status_text()
    );
    assert!(shows(&h, "Connect"));
    // A flight log that is not a log.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"this is not an MCAP file at all").unwrap();
    click(&mut h, "2  Flight log");
    set_text(
        &mut h,
        "Flight log file (MCAP or CSV)",
        junk.to_str().unwrap(),
    );
    click(&mut h, "Open flight log Ctrl+O");
    wait_until(&mut h, Duration::from_secs(20), "the import to fail", |h| {
        !h.state().flight.is_importing()
            && h.state()
                .problem(Tab::Flight)
                .is_some_and(|s| s.contains("not imported"))
    });
    // The error is on the screen that failed, wrapped, in full, with Dismiss in the window.
    let problem = h.state().problem(Tab::Flight).unwrap().to_string();
    assert!(shows(&h, &problem));
    let window = egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1366.0, 768.0));
    assert!(window.contains_rect(h.get_by_label("Dismiss").rect()));
    // A ground log opened as the flight is named for what it is.
    set_text(
        &mut h,
        "Flight log file (MCAP or CSV)",
        fixture("ground.mcap").to_str().unwrap(),
    );
    click(&mut h, "Open flight log Ctrl+O");
    wait_until(
        &mut h,
        Duration::from_secs(60),
        "the ground log to import",
        |h| h.state().flight.data.is_some() && !h.state().flight.is_importing(),
    );
    assert!(shows(&h, "does not look like a flight: it hardly moves"));
    assert!(
        h.state().problem(Tab::Flight).is_none(),
        "the import went well"
    );
    // Solving without a ground log gives words on screen 3, not a crash; screen 1's error
    // stays on screen 1 and its tab says so.
    click(&mut h, "3  Solve and export");
    assert!(!shows(&h, "/dev/does-not-exist-42"));
    assert!(shows(&h, "1  Ground rotation (!)"));
    click(&mut h, "Solve F9");
    assert!(shows(&h, "record a ground rotation"));
    assert!(h.state().problem(Tab::Solve).is_some());
    // The failure's words at the foot of the screen leave the screen's buttons in view above
    // them, and their Dismiss in the window (both were pushed out once).
    let above_the_failure = |h: &Harness<'_, App>| {
        let dismiss = h.get_by_label("Dismiss").rect();
        assert!(dismiss.bottom() < STATUS_TOP, "Dismiss at {dismiss:?}");
        for b in ["Solve F9", "Export coefficients Ctrl+S", "Save report"] {
            let r = h.get_by_role_and_label(Role::Button, b).rect();
            // (The failure's words are at the foot, the buttons from the top.)
            assert!(
                r.bottom() + TITLE_BAR < dismiss.top(),
                "{b} at {r:?} is under the failure's words (Dismiss at {dismiss:?})"
            );
        }
    };
    above_the_failure(&h);
    // Exporting before solving: the button is disabled, the shortcut says why.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.step();
    h.step();
    assert!(shows(&h, "nothing to export yet"));
    // A coefficient file that is not JSON: its name and why, both (the reason was lost once).
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, b"{\"format\": ").unwrap();
    set_text(&mut h, "Coefficient file to open", bad.to_str().unwrap());
    h.get_by_label("Open coefficient file").click_accesskit();
    h.step();
    h.step();
    let problem = problem_on(&h, Tab::Solve);
    let words = "bad.json is not a coefficient file gradcal can read: it ends before its JSON does (cut off?) (open one gradcal wrote)";
    assert!(problem.contains(words), "{problem}");
    // The parser's own words only behind Details.
    assert!(shows(&h, words) && shows(&h, "Details"));
    assert!(!shows(&h, "EOF while parsing"));
    above_the_failure(&h);
}

#[path = "support/run.rs"]
mod support_run;

fn signal(child: &std::process::Child, sig: &str) {
    let ok = std::process::Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

#[test]
fn another_instrument_a_silent_link_and_an_unplug_are_said_where_the_operator_looks() {
    // Issue 19, items 1-3, on a pty with the instrument emulator: a rotation from another
    // instrument (SIM-0007) after the fixtures' flight (SIM-0001) guided on to 100 %; a link
    // that stopped sending stayed green and its empty recording replaced the ground log; an
    // unplug was said only in the link row.
    let dir = tempfile::tempdir().unwrap();
    let (mut emulate, port) = support_run::emulator(&["--seed", "7"]);
    let path = dir.path().join("settings.json");
    Settings {
        source: Source::Serial,
        port: port.clone(),
        recording_folder: dir.path().to_path_buf(),
        export_folder: dir.path().to_path_buf(),
        flight_folder: dir.path().to_path_buf(),
        ..Settings::default()
    }
    .save(&path)
    .unwrap();
    let mut h = harness(App::new(Some(path)));
    let flight = gradcal::log::import(&fixture("flight.mcap")).unwrap();
    let stage1 = gradcal::solve::stage1::solve(
        &flight,
        &Default::default(),
        &gradcal::progress::Silent,
        &Default::default(),
    )
    .unwrap();
    h.state_mut()
        .ground
        .set_coefficients(stage1.coefficients, "the fixtures' flight".into())
        .unwrap();
    let chosen = fixture("ground.mcap").display().to_string();
    h.state_mut().solve.ground.text = chosen.clone();
    h.step();
    click(&mut h, "Connect");
    wait_until(&mut h, Duration::from_secs(30), "the link", |h| {
        shows(h, "connected: ")
    });
    // 1. Said at once, before anything is recorded.
    wait_until(
        &mut h,
        Duration::from_secs(10),
        "the other instrument",
        |h| {
            shows(
                h,
                "The instrument on the link is not the one the stage-1 coefficients are for (SIM-0007, not SIM-0001)",
            )
        },
    );
    // Screen 1 connected, with its banner, maps and live C_T, at every scale.
    every_scale_is_clean(&mut h, &[Tab::Ground]);
    // 2. Silent: amber, in words, and Start does nothing.
    signal(&emulate, "-STOP");
    wait_until(&mut h, Duration::from_secs(10), "a silent link", |h| {
        shows(h, "SILENT: no frame for")
            && shows(h, "The link is silent: no frame from the instrument for")
    });
    click(&mut h, "Start F5");
    assert!(
        h.state().ground.session().unwrap().state() == gradcal::link::session::RecordState::Idle
    );
    // The link went silent just as a recording started: it got nothing, and is not kept.
    let empty = dir.path().join("empty.mcap");
    h.state()
        .ground
        .session()
        .unwrap()
        .start_recording(&empty, None)
        .unwrap();
    h.step();
    click(&mut h, "Finish F7");
    wait_until(
        &mut h,
        Duration::from_secs(10),
        "the empty recording",
        |h| {
            h.state()
                .problem(Tab::Ground)
                .is_some_and(|p| p.contains("was not kept"))
        },
    );
    assert!(!empty.exists());
    assert_eq!(
        h.state().solve.ground.text,
        chosen,
        "the chosen ground log stays"
    );
    // 3. Back, recording, then unplugged: a banner above the guide and the finish words.
    signal(&emulate, "-CONT");
    wait_until(&mut h, Duration::from_secs(10), "frames again", |h| {
        !shows(h, "SILENT")
    });
    click(&mut h, "Start F5");
    wait_until(&mut h, Duration::from_secs(20), "samples recorded", |h| {
        h.state().ground.session().unwrap().recorded() > 80
    });
    emulate.kill().unwrap();
    let _ = emulate.wait();
    wait_until(&mut h, Duration::from_secs(10), "the drop banner", |h| {
        shows(h, "The link dropped at") && shows(h, "Recording: the link dropped")
    });
    click(&mut h, "Finish F7");
    wait_until(
        &mut h,
        Duration::from_secs(20),
        "the recording to close",
        |h| h.state().ground.last_recording.is_some(),
    );
    let status = h.state().status_text().unwrap_or_default().to_string();
    assert!(
        status.contains("the link dropped at") && status.contains("UTC and has not come back"),
        "{status}"
    );
    let summary = h.state().ground.last_recording.clone().unwrap();
    assert!(summary.samples > 80 && summary.path.exists());
    assert_eq!(
        h.state().solve.ground.text,
        summary.path.display().to_string()
    );
}

/// Solves on screen 3 with the fixture ground log and waits for the solve to end.
fn solve_with_the_fixture_ground(h: &mut Harness<'_, App>) {
    click(h, "3  Solve and export");
    set_text(
        h,
        "Ground rotation log (the last recording, or an earlier one)",
        fixture("ground.mcap").to_str().unwrap(),
    );
    click(h, "Solve F9");
    wait_until(h, Duration::from_secs(300), "the solve", |h| {
        !h.state().solve.is_solving()
    });
}

/// Opens `path` as the flight on screen 2 and waits for the import to end.
fn open_flight(h: &mut Harness<'_, App>, path: &Path) {
    // "2  Flight log", or "2  Flight log (!)" after a failure there.
    h.query_all_by_label_contains("2  Flight log")
        .next()
        .unwrap()
        .click();
    h.step();
    h.step();
    set_text(h, "Flight log file (MCAP or CSV)", path.to_str().unwrap());
    click(h, "Open flight log Ctrl+O");
    wait_until(h, Duration::from_secs(60), "the flight import", |h| {
        !h.state().flight.is_importing()
    });
}

#[test]
fn results_and_the_flight_are_replaced_only_by_a_success() {
    // A failed solve wiped the good results not yet exported; a ground log opened as the
    // flight replaced the good flight with only an inline warning.
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    open_flight(&mut h, &fixture("flight.mcap"));
    let flight = fixture("flight.mcap");
    assert_eq!(h.state().flight.data.as_ref().unwrap().log.source, flight);
    solve_with_the_fixture_ground(&mut h);
    let solved = h.state().solve.result.as_ref().unwrap().solved_utc.clone();
    assert!(shows(
        &h,
        &format!("Solved at {solved} from flight flight.mcap, ground ground.mcap.")
    ));
    // Settings changed after the solve: the results say they are the earlier settings'.
    let stale = "The solver's settings, the total field or the flight's samples (screen 2) have changed since this solve";
    assert!(!shows(&h, stale));
    let before = h.state().settings.solver.clone();
    h.state_mut().settings.solver.max_order = 1;
    h.run();
    assert!(shows(&h, stale));
    h.state_mut().settings.solver = before;
    h.run();
    assert!(!shows(&h, stale));
    // A ground log that cannot be solved: the results stay, and the failure says so.
    let short = dir.path().join("short.mcap");
    let o = support_run::gradcal(
        dir.path(),
        &[
            "simulate",
            "ground",
            "--duration-s",
            "5",
            "--out",
            short.to_str().unwrap(),
        ],
    );
    assert!(o.status.success());
    set_text(
        &mut h,
        "Ground rotation log (the last recording, or an earlier one)",
        short.to_str().unwrap(),
    );
    let solve_at = h.get_by_label("Solve F9").rect();
    let export_at = h.get_by_label("Export coefficients Ctrl+S").rect();
    h.get_by_label("Solve F9").click();
    h.step();
    if h.state().solve.is_solving() {
        assert_eq!(
            h.get_by_label("Export coefficients Ctrl+S").rect(),
            export_at
        );
    }
    wait_until(&mut h, Duration::from_secs(300), "the failed solve", |h| {
        !h.state().solve.is_solving()
    });
    // Nothing moved under the pointer: not when the solve ran, not when its failure appeared.
    assert_eq!(h.get_by_label("Solve F9").rect(), solve_at);
    assert_eq!(
        h.get_by_label("Export coefficients Ctrl+S").rect(),
        export_at
    );
    let problem = problem_on(&h, Tab::Solve);
    assert!(
        problem.starts_with("not solved: ")
            && problem.contains(&format!("The results shown are still those of the solve at {solved} (flight flight.mcap, ground ground.mcap), and can be exported")),
        "{problem}"
    );
    assert_eq!(h.state().solve.result.as_ref().unwrap().solved_utc, solved);
    assert!(shows(
        &h,
        "is not the one these results come from: Solve again to use them"
    ));
    // The ground log opened as the flight: the flight stays, and says why; opened again, it is
    // taken.
    open_flight(&mut h, &fixture("ground.mcap"));
    assert_eq!(h.state().flight.data.as_ref().unwrap().log.source, flight);
    let problem = problem_on(&h, Tab::Flight);
    assert!(
        problem.contains("stands still (at most 0.0 m/s in nine of ten seconds, where a flight moves at more than 5): it looks like a ground log, not a flight, so the flight stays"),
        "{problem}"
    );
    open_flight(&mut h, &fixture("ground.mcap"));
    assert_eq!(
        h.state().flight.data.as_ref().unwrap().log.source,
        fixture("ground.mcap")
    );
    assert!(
        h.state().solve.result.is_some(),
        "the results stay with a new flight too"
    );
    // Solved as the flight, it is refused in the app's words: its controls, not flags.
    h.query_all_by_label_contains("3  Solve and export")
        .next()
        .unwrap()
        .click();
    h.step();
    h.step();
    click(&mut h, "Solve F9");
    wait_until(&mut h, Duration::from_secs(300), "the refused solve", |h| {
        !h.state().solve.is_solving()
    });
    let problem = problem_on(&h, Tab::Solve);
    assert!(
        problem.contains("(screen 2: the altitude threshold or a time range)")
            && !problem.contains("--"),
        "{problem}"
    );
}

#[test]
fn the_app_solves_with_the_settings_batch_has_and_the_file_says_which() {
    // The app built its own solver settings (four of them): the p gate, the tolerances and the
    // temperature priors could not be set, and nothing said which values it used.
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    click(&mut h, "Settings");
    for label in [
        "Highest derivative order tried",
        "Derivative filter window, samples (odd)",
        "Derivative filter polynomial order",
        "Largest p uncertainty exported",
        "Fluxgate axis scale tolerance (1 sigma)",
        "Baseline length uncertainty (1 sigma)",
        "Heads' temperatures",
        "Scale change per degree, datasheet range",
        "Offset change per degree, datasheet range",
        "Cores' lag behind their sensors",
        "Survey's head temperatures",
        "Heads' difference may change by",
    ] {
        assert!(shows(&h, label), "{label} in the Settings window");
    }
    {
        let o = &mut h.state_mut().settings.solver;
        o.max_order = 1;
        o.baseline_sd_mm = 0.5;
        o.temp_scale_sd_ppm = 10.0;
        o.core_lag_s = Some(120.0);
        o.survey_temp_c = Some([5.0, 25.0]);
        o.head_difference_sd_c = 0.3;
    }
    h.get_by_role_and_label(Role::Button, "Settings").click();
    h.step();
    open_flight(&mut h, &fixture("flight.mcap"));
    solve_with_the_fixture_ground(&mut h);
    let out = dir.path().join("app.json");
    set_text(
        &mut h,
        "Save the coefficient file as",
        out.to_str().unwrap(),
    );
    click(&mut h, "Export coefficients Ctrl+S");
    let app = CoefficientFile::read(&out).expect("exported");
    let batch_out = dir.path().join("batch.json");
    let o = support_run::gradcal(
        dir.path(),
        &[
            "--batch",
            "--flight",
            fixture("flight.mcap").to_str().unwrap(),
            "--ground",
            fixture("ground.mcap").to_str().unwrap(),
            "--max-order",
            "1",
            "--baseline-sd-mm",
            "0.5",
            "--temp-scale-sd-ppm",
            "10",
            "--core-lag-s",
            "120",
            "--survey-temp-c",
            "5:25",
            "--head-difference-sd-c",
            "0.3",
            "--out",
            batch_out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", support_run::stderr(&o));
    let batch = CoefficientFile::read(&batch_out).unwrap();
    let settings = |f: &CoefficientFile| f.inputs.as_ref().unwrap()["settings"].clone();
    assert_eq!(settings(&app), settings(&batch));
    assert_eq!(settings(&app)["stage2"]["baseline_sd_m"], 0.0005);
    assert_eq!(settings(&app)["stage1"]["max_order"], 1);
    assert_eq!(settings(&app)["joint"]["head_difference_sd_c"], 0.3);
    assert_eq!(
        serde_json::to_value(&app.components).unwrap(),
        serde_json::to_value(&batch.components).unwrap()
    );
}

#[test]
fn a_failure_that_an_action_elsewhere_answers_goes_away() {
    // Screen 3's "import the flight log first" stayed after the flight was imported.
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    click(&mut h, "3  Solve and export");
    click(&mut h, "Solve F9");
    assert!(
        h.state()
            .problem(Tab::Solve)
            .is_some_and(|p| p.starts_with("import the flight log first"))
    );
    open_flight(&mut h, &fixture("flight.mcap"));
    assert_eq!(h.state().problem(Tab::Solve), None);
}

#[test]
fn a_head_terms_file_loaded_in_settings_becomes_the_solves_priors_and_is_remembered() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("settings.json");
    let head = |h: usize| {
        format!(
            r#"{{"head": {h}, "scale_per_C": [1e-6, 0, 0], "scale_per_C_sigma": [2e-6, 2e-6, 2e-6],
                "offset_nT_per_C": [0, 0, 0], "offset_nT_per_C_sigma": [0.02, 0.02, 0.02]}}"#
        )
    };
    let sheet = dir.path().join("sheet.json");
    let heads: Vec<String> = (0..4).map(head).collect();
    std::fs::write(
        &sheet,
        format!(
            r#"{{"format": "gradcal.head-terms", "version": 1, "heads": [{}]}}"#,
            heads.join(",")
        ),
    )
    .unwrap();
    let three = dir.path().join("three.json");
    std::fs::write(
        &three,
        format!(
            r#"{{"format": "gradcal.head-terms", "version": 1, "heads": [{}]}}"#,
            heads[..3].join(",")
        ),
    )
    .unwrap();
    let field = "Each head's terms measured in a thermal chamber (a head-terms file, optional)";
    // (A screen tall enough that the Settings window shows the field without scrolling.)
    let tall = |app: App| {
        Harness::builder()
            .with_size(egui::vec2(1366.0, 1600.0))
            .with_max_steps(200)
            .build_ui_state(|ui, app: &mut App| app.show(ui), app)
    };
    {
        let mut h = tall(App::new(Some(path.clone())));
        h.step();
        click(&mut h, "Settings");
        // A file that is not one is said, and changes nothing.
        set_text(&mut h, field, three.to_str().unwrap());
        click(&mut h, "Load");
        h.get_by_label_contains("got heads [0, 1, 2]");
        assert_eq!(h.state().settings.solver.head_terms, None);
        set_text(&mut h, field, sheet.to_str().unwrap());
        click(&mut h, "Load");
        h.get_by_label_contains("The four heads' measured terms are the solve's priors");
        let taken = h.state().settings.solver.head_terms.clone().expect("taken");
        assert_eq!(taken[3].terms.scale_per_c[0], 1e-6);
        h.step();
        drop(h);
    }
    let (s, _) = Settings::load(&path);
    assert_eq!(s.solver.head_terms.map(|h| h.len()), Some(4));
    let mut h = tall(App::new(Some(path)));
    h.step();
    click(&mut h, "Settings");
    h.step();
    click(&mut h, "Use the datasheet's range");
    assert_eq!(h.state().settings.solver.head_terms, None);
    assert!(shows(
        &h,
        "None: each term's prior is the datasheet's range above."
    ));
}

#[test]
fn a_time_range_that_selects_nothing_is_refused_in_screen_2s_words_until_mended() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    open_flight(&mut h, &fixture("flight.mcap"));
    h.state_mut().flight.automatic = false;
    h.state_mut().flight.range = (500.0, 100.0);
    h.run();
    click(&mut h, "3  Solve and export");
    h.key_press(egui::Key::F9);
    h.run();
    let problem = problem_on(&h, Tab::Solve);
    // The fields' seconds after the log's start, not the log's clock.
    assert!(
        problem.starts_with(
            "not solved (screen 2): the time range ends (100 s after the log's start) before it begins (500 s)"
        ),
        "{problem}"
    );
    assert!(!h.state().solve.is_solving());
    // Automatic again on screen 2: screen 3's refusal is answered.
    click(&mut h, "2  Flight log");
    h.state_mut().flight.automatic = true;
    h.run();
    assert!(h.state().problem(Tab::Solve).is_none());
}

#[test]
fn f9_pressed_right_after_typing_solves_with_what_was_typed() {
    // The key came before the fields took the frame's typing: the solve ran with the value
    // before the last keys.
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    open_flight(&mut h, &fixture("flight.mcap"));
    click(&mut h, "3  Solve and export");
    let field = "Ground rotation log (the last recording, or an earlier one)";
    let typed = dir.path().join("nowhere-1");
    set_text(&mut h, field, typed.to_str().unwrap());
    h.get_by_role_and_label(Role::TextInput, field).focus();
    h.step();
    // The last key and F9 in the same frame (as a quick hand gives them; the harness's
    // own presses take a frame each).
    for event in [
        egui::Event::Text("2".into()),
        egui::Event::Key {
            key: egui::Key::F9,
            physical_key: None,
            pressed: true,
            repeat: false,
            modifiers: egui::Modifiers::NONE,
        },
    ] {
        h.input_mut().events.push(event);
    }
    h.step();
    h.run();
    wait_until(&mut h, Duration::from_secs(60), "the solve", |h| {
        !h.state().solve.is_solving()
    });
    let problem = problem_on(&h, Tab::Solve);
    assert!(problem.contains("nowhere-12"), "{problem}");
    // F9 on screen 2 (the status line names it on every screen) goes to screen 3 and solves.
    click(&mut h, "2  Flight log");
    h.key_press(egui::Key::F9);
    h.run();
    assert_eq!(h.state().tab, Tab::Solve);
}

#[test]
fn a_small_screen_at_a_large_scale_cuts_nothing_off_at_the_right() {
    // 800x600 at 150 % (533 points wide, narrower than 1366 at 200 %): the walk found a
    // screen cut at the right edge; and at 140 % and above, with a recording going on, the
    // coverage maps and the attitude dial in a row wider than the window, the tabs past it
    // at 180 %.
    let dir = tempfile::tempdir().unwrap();
    let mut h = Harness::builder()
        .with_size(egui::vec2(800.0, 600.0))
        .with_max_steps(200)
        .build_ui_state(|ui, app: &mut App| app.show(ui), app_in(dir.path(), 25.0));
    h.step();
    connect(&mut h);
    click(&mut h, "Start F5");
    open_flight(&mut h, &fixture("flight.mcap"));
    solve_with_the_fixture_ground(&mut h);
    assert!(h.state().solve.result.is_some(), "solved");
    let mut all = Vec::new();
    // Recording, then paused (the status line's longer words).
    for paused in [false, true] {
        if paused {
            h.key_press(egui::Key::F6);
            h.step();
            assert!(shows(&h, "Paused at "), "F6 pauses");
        }
        for step in 10..=20 {
            let scale = step as f32 / 10.0;
            h.state_mut().settings.ui_scale = scale;
            for tab in Tab::ALL {
                h.state_mut().tab = tab;
                for _ in 0..4 {
                    h.step();
                }
                all.extend(
                    layout_problems(&h).into_iter().map(|p| {
                        format!("{tab:?} at {:.0} % (paused {paused}): {p}", 100.0 * scale)
                    }),
                );
            }
        }
    }
    assert!(all.is_empty(), "{}", all.join("\n"));
}

#[test]
fn export_never_writes_over_a_log_and_replaces_only_the_file_it_asked_about() {
    // The walk: a ground log in the export field was met with "Replace it?", and Replace
    // wrote the coefficients over it; a question about x1 answered after the field said x2
    // wrote over x2, never asked about.
    let dir = tempfile::tempdir().unwrap();
    let mut h = harness(app_in(dir.path(), 1.0));
    h.step();
    open_flight(&mut h, &fixture("flight.mcap"));
    solve_with_the_fixture_ground(&mut h);
    assert!(h.state().solve.result.is_some(), "solved");
    let log = dir.path().join("a-log.mcap");
    std::fs::copy(fixture("ground.mcap"), &log).unwrap();
    let before = std::fs::read(&log).unwrap();
    set_text(
        &mut h,
        "Save the coefficient file as",
        log.to_str().unwrap(),
    );
    click(&mut h, "Export coefficients Ctrl+S");
    assert!(!shows(&h, "exists already"), "no question for a log");
    let problem = problem_on(&h, Tab::Solve);
    assert!(
        problem.contains("is a log: gradcal never overwrites a log"),
        "{problem}"
    );
    assert_eq!(std::fs::read(&log).unwrap(), before, "the log untouched");

    let (x1, x2) = (dir.path().join("x1.json"), dir.path().join("x2.json"));
    std::fs::write(&x1, b"x1 before").unwrap();
    std::fs::write(&x2, b"x2 before").unwrap();
    set_text(&mut h, "Save the coefficient file as", x1.to_str().unwrap());
    click(&mut h, "Export coefficients Ctrl+S");
    assert!(shows(&h, "x1.json exists already. Replace it"));
    set_text(&mut h, "Save the coefficient file as", x2.to_str().unwrap());
    click(&mut h, "Replace");
    // Asked again, of x2 now; neither file written yet.
    assert!(shows(&h, "x2.json exists already. Replace it"));
    assert_eq!(std::fs::read(&x1).unwrap(), b"x1 before");
    assert_eq!(std::fs::read(&x2).unwrap(), b"x2 before");
    click(&mut h, "Replace");
    assert!(CoefficientFile::read(&x2).is_ok(), "x2 replaced once asked");
    assert_eq!(std::fs::read(&x1).unwrap(), b"x1 before");
}
