//! The desktop app driven headlessly by the labels a person sees (egui_kittest): connect the
//! built-in emulator, record a ground rotation until the guide says enough, import the fixture
//! flight, solve, export, save the report; the shown table and the report must equal the batch
//! mode's on the same inputs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use eframe::egui;
use eframe::egui::accesskit::Role;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use gradcal::coefficients::CoefficientFile;
use gradcal::gui::App;
use gradcal::gui::settings::{Settings, Source};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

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

fn shows(h: &Harness<'_, App>, text: &str) -> bool {
    h.query_all_by_label_contains(text).next().is_some()
}

/// The app in `dir`, its built-in emulator at 25 times real time, connected.
fn connected_to_the_emulator(dir: &Path) -> Harness<'static, App> {
    let mut h = harness(app_in(dir, 25.0));
    h.step();
    click(&mut h, "Connect");
    wait_until(&mut h, Duration::from_secs(120), "the emulator", |h| {
        shows(h, "connected: built-in emulator")
    });
    h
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
    set_text(
        &mut h,
        "Total field at the rotation point, nT (optional: fixes the absolute scale)",
        &format!("{site_field:.1}"),
    );

    // 2. Record until the guide says enough.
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
    eprintln!(
        "enough after {} samples ({:.0} s of rotation)",
        recording.samples, recording.duration_s
    );
    assert!(shows(
        &h,
        &format!("recorded {} samples", recording.samples)
    ));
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
    click(&mut h, "Open flight log Ctrl+O");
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
    assert!(shows(&h, &format!("Written: {}", out.display())));
    let exported = CoefficientFile::read(&out).expect("the exported file validates");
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
    click(&mut h, "Finish F7");
    wait_until(
        &mut h,
        Duration::from_secs(30),
        "the recording to close",
        |h| h.state().ground.last_recording.is_some(),
    );
    let summary = h.state().ground.last_recording.clone().unwrap();
    let log = gradcal::log::import(&summary.path).unwrap();
    assert_eq!(log.t_s.len() as u64, summary.samples);
    assert_eq!(
        log.segments.len(),
        1,
        "no gap in the file: {:?}",
        log.segments
    );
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
        click(&mut h, "A+");
        set_text(&mut h, "Device path", "/dev/ttyFAKE7");
        click(&mut h, "Settings");
        h.get_by_role_and_label(Role::SpinButton, "x baseline (fluxgates 0-1)")
            .set_value_accesskit(0.125);
        h.step();
        h.step();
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
                .status_text()
                .is_some_and(|s| s.contains("not imported"))
    });
    // Solving with nothing gives words, not a crash.
    click(&mut h, "3  Solve and export");
    click(&mut h, "Solve F9");
    assert!(shows(&h, "import the flight log first"));
    // Exporting before solving: the button is disabled, the shortcut says why.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.step();
    h.step();
    assert!(shows(&h, "nothing to export yet"));
}
