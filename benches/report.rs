//! Benchmark of the calibration report on the fixtures: the figures (both logs corrected, the
//! coverage maps) and the page, after the solve. Target: well under 100 ms on the 2-core
//! reference machine. Also times the whole `--batch` run on the fixtures with and without
//! `--report` through the release binary.
//!
//! `cargo bench --bench report`.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use gradcal::progress::{Cancel, Silent};
use gradcal::report::{self, Figures};
use gradcal::solve::stage1::Selection;

const RUNS: usize = 15;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let fixture = |name: &str| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("fixtures")
            .join(name)
    };
    let flight = gradcal::log::import(&fixture("flight.mcap")).expect("the fixture flight");
    let ground = gradcal::log::import(&fixture("ground.mcap")).expect("the fixture ground log");
    let cal = gradcal::solve::calibrate(
        &flight,
        &ground,
        &Default::default(),
        &Silent,
        &Cancel::default(),
    )
    .expect("calibrating the fixtures");
    let (mut figures_ms, mut page_ms) = (Vec::new(), Vec::new());
    let mut size = 0;
    for _ in 0..RUNS {
        let t0 = Instant::now();
        let figures = Figures::new(&flight, &ground, &cal, &Selection::Auto).expect("figures");
        let t1 = Instant::now();
        let page = report::html(&cal.coefficients, &figures);
        let t2 = Instant::now();
        size = page.len();
        std::hint::black_box(&page);
        figures_ms.push((t1 - t0).as_secs_f64() * 1e3);
        page_ms.push((t2 - t1).as_secs_f64() * 1e3);
    }
    let mut total: Vec<f64> = figures_ms
        .iter()
        .zip(&page_ms)
        .map(|(a, b)| a + b)
        .collect();
    println!(
        "report on the fixtures ({RUNS} runs): median {:.1} ms (figures {:.1} ms, page {:.1} ms), page {} kB",
        median(&mut total),
        median(&mut figures_ms),
        median(&mut page_ms),
        size / 1000
    );

    // The whole batch job, with and without the report (each run a fresh process).
    let dir = tempfile::tempdir().expect("a temporary folder");
    let run = |report: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_gradcal"));
        cmd.args(["--batch", "--out"])
            .arg(dir.path().join("c.json"));
        if report {
            cmd.arg("--report").arg(dir.path().join("report.html"));
        }
        let t0 = Instant::now();
        let o = cmd.output().expect("the binary runs");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        t0.elapsed().as_secs_f64() * 1e3
    };
    let (mut without, mut with) = (Vec::new(), Vec::new());
    for _ in 0..7 {
        without.push(run(false));
        with.push(run(true));
    }
    let (a, b) = (median(&mut without), median(&mut with));
    println!(
        "--batch on the fixtures (7 runs): median {a:.0} ms, with --report {b:.0} ms ({:+.0} ms)",
        b - a
    );
}
