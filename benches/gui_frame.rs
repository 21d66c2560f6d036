//! Frame cost of the desktop app with 10 minutes of live 40 Hz data on screen: the rotation
//! guide of a session that has recorded 24,000 samples (coverage, live C_T trace from the
//! fixture flight's stage-1 coefficients), fed more samples between frames as a live link would.
//! Each frame is laid out and tessellated headlessly (egui's CPU work; the GPU upload is not
//! included), at 1366x768. Also reports the flight and results screens.
//!
//! `cargo bench --bench gui_frame` prints the per-frame time distribution of each screen.

use std::path::Path;
use std::time::Instant;

use eframe::egui;
use gradcal::gui::{App, Tab};
use gradcal::link::emulator::{Faults, Stream};
use gradcal::link::serial::LinkEvent;
use gradcal::link::session::Session;
use gradcal::progress::{Cancel, Silent};
use gradcal::sim;
use gradcal::solve::stage1;

const RATE_HZ: f64 = 40.0;
const LIVE_S: f64 = 600.0;
const FRAMES: usize = 600;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn frame(ctx: &egui::Context, app: &mut App, t: f64) -> f64 {
    let input = egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(
            egui::Pos2::ZERO,
            egui::vec2(1366.0, 768.0),
        )),
        time: Some(t),
        ..Default::default()
    };
    let start = Instant::now();
    let out = ctx.run_ui(input, |ui| app.show(ui));
    let meshes = ctx.tessellate(out.shapes, out.pixels_per_point);
    std::hint::black_box(meshes);
    start.elapsed().as_secs_f64() * 1e3
}

/// Draws frames while a background job runs (at most `limit_s`).
fn wait_while(
    ctx: &egui::Context,
    app: &mut App,
    t: &mut f64,
    limit_s: u64,
    busy: impl Fn(&App) -> bool,
) {
    let start = Instant::now();
    while busy(app) && start.elapsed().as_secs() < limit_s {
        frame(ctx, app, *t);
        *t += 1.0 / 60.0;
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}

/// Times `n` frames of a still screen.
fn frames(ctx: &egui::Context, app: &mut App, t: &mut f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            *t += 1.0 / 60.0;
            frame(ctx, app, *t)
        })
        .collect()
}

fn report(name: &str, mut ms: Vec<f64>) {
    ms.sort_by(f64::total_cmp);
    println!(
        "{name:<34} frames {:>4}  median {:.2} ms  p95 {:.2} ms  p99 {:.2} ms  max {:.2} ms",
        ms.len(),
        percentile(&ms, 0.5),
        percentile(&ms, 0.95),
        percentile(&ms, 0.99),
        ms[ms.len() - 1]
    );
}

fn main() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let flight = gradcal::log::import(&fixtures.join("flight.mcap")).expect("fixture flight");
    let s1 = stage1::solve(
        &flight,
        &stage1::Settings::default(),
        &Silent,
        &Cancel::default(),
    )
    .expect("stage 1 on the fixture");
    let dir = tempfile::tempdir().expect("a temporary folder");
    let mut session = Session::new("benchmark", Some(&s1.coefficients)).expect("a session");
    let mut stream = Stream::new(
        sim::Kind::Ground,
        1,
        RATE_HZ,
        LIVE_S + 60.0,
        Faults::default(),
    );
    // The emulated site's own reading, as the operator would type it.
    session
        .start_recording(
            &dir.path().join("ground.mcap"),
            stream.site_total_field_nt(),
        )
        .expect("a recording");
    let mut feed = |session: &mut Session, n: usize| {
        let samples = (0..n).map(|_| stream.next_sample()).collect();
        session
            .handle(LinkEvent::Samples(samples, Instant::now()))
            .expect("recording");
    };
    for _ in 0..(LIVE_S as usize) {
        feed(&mut session, RATE_HZ as usize);
    }
    println!(
        "live data: {} samples recorded ({} s at {RATE_HZ} Hz), C_T trace of {} points",
        session.recorded(),
        LIVE_S,
        session.ct_trace.len()
    );
    let mut app = App::new(None);
    app.ground.attach_session(session);
    let ctx = egui::Context::default();
    let mut t = 0.0;
    // Warm-up: fonts, layout caches.
    for _ in 0..30 {
        frame(&ctx, &mut app, t);
        t += 1.0 / 60.0;
    }
    // Live: 40 samples a second at 60 frames a second, as they arrive.
    let mut owed = 0.0;
    let mut guide = Vec::with_capacity(FRAMES);
    for _ in 0..FRAMES {
        owed += RATE_HZ / 60.0;
        let n = owed as usize;
        owed -= n as f64;
        if let Some(mut s) = app.ground.session() {
            feed(&mut s, n);
        }
        guide.push(frame(&ctx, &mut app, t));
        t += 1.0 / 60.0;
    }
    report("rotation guide, live", guide);

    // The flight screen with the fixture flight imported.
    app.tab = Tab::Flight;
    app.flight.field.text = fixtures.join("flight.mcap").display().to_string();
    app.open_flight(&ctx);
    wait_while(&ctx, &mut app, &mut t, 60, |app| app.flight.is_importing());
    report(
        "flight screen (36,000 samples)",
        frames(&ctx, &mut app, &mut t, FRAMES / 2),
    );

    // The results screen after solving the fixtures.
    app.tab = Tab::Solve;
    app.solve.ground.text = fixtures.join("ground.mcap").display().to_string();
    app.start_solve(&ctx);
    wait_while(&ctx, &mut app, &mut t, 120, |app| app.solve.is_solving());
    assert!(app.solve.result.is_some(), "{:?}", app.status_text());
    report(
        "results screen (table, Fig. 3)",
        frames(&ctx, &mut app, &mut t, FRAMES / 2),
    );
}
