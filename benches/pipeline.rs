//! Benchmark of the whole batch job: import of a 4-hour flight at 40 Hz (576,000 samples, JSON
//! MCAP) and a 5-minute ground rotation as `--batch` and the app read them (the flight past the
//! solver's budget, so thinned: [`gradcal::log::bounded`]), then both stages. Target (issue 21):
//! 0.3 s wall and under 200 MB peak memory on the 2-core reference machine.
//!
//! `cargo bench --bench pipeline` (first run simulates the logs into target/bench-data). Each
//! measurement runs in a fresh child process so that its peak memory (VmHWM) is its own.
//! `GRADCAL_BENCH_PHASES=1` has each child print, on standard error, how long each phase of
//! the job took (the progress reports' phases and steps), for finding where the time goes.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use gradcal::progress::{Cancel, Progress};

#[path = "../tests/support/memory.rs"]
mod memory;
use memory::peak_kb;

const RUNS: usize = 7;

fn data_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target"));
    target.join("bench-data")
}

fn ensure_logs(dir: &Path) -> (PathBuf, PathBuf) {
    std::fs::create_dir_all(dir).expect("creating the bench data folder");
    let flight = dir.join("flight-4h.mcap");
    let ground = dir.join("ground-5min.mcap");
    if !flight.exists() {
        eprintln!(
            "simulating a 4-hour flight at 40 Hz into {} ...",
            flight.display()
        );
        let mut s = gradcal::sim::Settings::new(gradcal::sim::Kind::Flight, 1);
        s.duration_s = 4.0 * 3600.0;
        gradcal::sim::write(&s, &flight).expect("writing the bench flight");
    }
    if !ground.exists() {
        let s = gradcal::sim::Settings::new(gradcal::sim::Kind::Ground, 1);
        gradcal::sim::write(&s, &ground).expect("writing the bench ground log");
    }
    (flight, ground)
}

/// Progress that notes when each phase and step starts (`GRADCAL_BENCH_PHASES`).
#[derive(Default)]
struct Phases(std::sync::Mutex<Vec<(String, Instant)>>);

impl Progress for Phases {
    fn phase(&self, name: &str, _: u64) {
        let mut v = self.0.lock().expect("phase list");
        if v.last().is_none_or(|(last, _)| last != name) {
            v.push((name.to_string(), Instant::now()));
        }
    }
    fn advance(&self, _: u64) {}
    fn step(&self, name: &str, total: u64, done: u64) {
        let mut v = self.0.lock().expect("phase list");
        v.push((format!("{name} ({done} of {total} done)"), Instant::now()));
    }
}

/// The measured job, in the child.
fn child(flight: &Path, ground: &Path) {
    let phases = Phases::default();
    let t0 = Instant::now();
    let read = |p: &Path| gradcal::log::bounded::import_to_solve(p, &phases);
    let f = read(flight).expect("importing the flight");
    let t1 = Instant::now();
    let g = read(ground).expect("importing the ground log");
    let cal = gradcal::solve::calibrate(&f, &g, &Default::default(), &phases, &Cancel::default())
        .expect("calibrating");
    let t2 = Instant::now();
    if std::env::var_os("GRADCAL_BENCH_PHASES").is_some() {
        let v = phases.0.into_inner().expect("phase list");
        for (i, (name, start)) in v.iter().enumerate() {
            let end = v.get(i + 1).map_or(t2, |(_, s)| *s);
            eprintln!("{:7.1} ms  {name}", (end - *start).as_secs_f64() * 1e3);
        }
    }
    // One run of 1024 samples in four.
    assert!((140_000..=gradcal::log::bounded::MAX_SAMPLES).contains(&f.t_s.len()));
    std::hint::black_box(&cal);
    println!(
        "wall_ms={:.1} flight_import_ms={:.1} ground_and_solve_ms={:.1} peak_kb={}",
        (t2 - t0).as_secs_f64() * 1e3,
        (t1 - t0).as_secs_f64() * 1e3,
        (t2 - t1).as_secs_f64() * 1e3,
        peak_kb()
    );
}

fn field(line: &str, name: &str) -> f64 {
    line.split_whitespace()
        .find_map(|kv| kv.strip_prefix(name)?.strip_prefix('=')?.parse().ok())
        .unwrap_or(f64::NAN)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let (flight, ground) = ensure_logs(&data_dir());
    if std::env::var_os("GRADCAL_BENCH_CHILD").is_some() {
        child(&flight, &ground);
        return;
    }
    let exe = std::env::current_exe().expect("own path");
    let (mut wall, mut import, mut solve, mut peak) = (vec![], vec![], vec![], vec![]);
    for run in 0..RUNS {
        let mut child = Command::new(&exe);
        child.env("GRADCAL_BENCH_CHILD", "1");
        if std::env::var_os("GRADCAL_BENCH_PHASES").is_some() {
            child.stderr(std::process::Stdio::inherit());
        }
        let out = child.output().expect("running the measured child");
        let line = String::from_utf8_lossy(&out.stdout).trim().to_string();
        assert!(
            out.status.success(),
            "child failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        println!("run {run}: {line}");
        wall.push(field(&line, "wall_ms"));
        import.push(field(&line, "flight_import_ms"));
        solve.push(field(&line, "ground_and_solve_ms"));
        peak.push(field(&line, "peak_kb"));
    }
    let max_peak_mb = peak.iter().copied().fold(0.0, f64::max) / 1024.0;
    println!(
        "pipeline (4 h flight at 40 Hz + 5 min ground, {RUNS} runs): median wall {:.0} ms (flight import {:.0} ms, ground import + both stages {:.0} ms), peak memory {max_peak_mb:.0} MB; target < 300 ms, < 200 MB",
        median(&mut wall),
        median(&mut import),
        median(&mut solve)
    );
}
