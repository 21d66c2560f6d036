//! Survey-day scale: `gradcal apply` on survey logs of 0.25, 1, 2 and 4 million samples (200 Hz,
//! with attitude, position and the heads' temperatures), MCAP in and MCAP out and CSV out: the
//! median wall time of a few runs, samples per second and the peak memory of the process.
//! Memory must stay flat (the largest within 1.2x of the smallest, under 200 MB) and the time
//! linear. `cargo bench --bench survey` prints the table; the logs are kept in
//! `target/bench-data/` between runs.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[path = "../tests/support/memory.rs"]
mod memory;
#[path = "../tests/support/survey.rs"]
mod survey;

const SIZES: [usize; 4] = [250_000, 1_000_000, 2_000_000, 4_000_000];
const RUNS: usize = 3;

fn data_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-data");
    std::fs::create_dir_all(&dir).expect("a folder for the benchmark's logs");
    dir
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `args` to its end: wall seconds and peak resident memory, MB.
fn measure(args: &[&str]) -> (f64, f64) {
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("running gradcal");
    let mut peak = 0;
    while child.try_wait().expect("waiting for gradcal").is_none() {
        peak = peak.max(memory::peak_kb_of(child.id()));
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    assert!(
        child.wait().expect("its status").success(),
        "{args:?} failed"
    );
    (start.elapsed().as_secs_f64(), peak as f64 / 1024.0)
}

fn main() {
    let dir = data_dir();
    let coeffs = dir.join("survey-coefficients.json");
    if !coeffs.exists() {
        let ok = Command::new(env!("CARGO_BIN_EXE_gradcal"))
            .args(["--batch", "--overwrite", "--out", coeffs.to_str().unwrap()])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("running the batch job");
        assert!(ok.status.success(), "the batch job on the fixtures failed");
    }
    println!("apply, MCAP in (median of {RUNS} runs; peak memory the largest)");
    println!("| samples | out | wall s | samples/s | peak MB |");
    println!("|---|---|---|---|---|");
    let mut peaks = Vec::new();
    for samples in SIZES {
        let log = dir.join(format!("survey-{samples}.mcap"));
        if !log.exists() {
            survey::write_survey(&log, samples, 200.0);
        }
        for out in ["mcap", "csv"] {
            let target = dir.join(format!("corrected-{samples}.{out}"));
            let args = [
                "apply",
                "--overwrite",
                "--coeffs",
                coeffs.to_str().unwrap(),
                "--in",
                log.to_str().unwrap(),
                "--out",
                target.to_str().unwrap(),
            ];
            let (mut wall, mut peak) = (Vec::new(), 0.0f64);
            for _ in 0..RUNS {
                let (w, p) = measure(&args);
                wall.push(w);
                peak = peak.max(p);
            }
            let _ = std::fs::remove_file(&target);
            let w = median(&mut wall);
            println!(
                "| {samples} | {out} | {w:.2} | {:.0} | {peak:.0} |",
                samples as f64 / w
            );
            peaks.push(peak);
        }
    }
    let (lo, hi) = peaks.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &p| {
        (lo.min(p), hi.max(p))
    });
    println!(
        "peak memory {lo:.0}-{hi:.0} MB over 0.25-4 M samples ({:.2}x); target flat within 1.2x and < 200 MB, >= 400,000 samples/s MCAP in and out",
        hi / lo
    );
}
