//! Survey-day scale. `gradcal apply` on survey logs of 0.25, 1, 2 and 4 million samples (200 Hz,
//! with attitude, position and the heads' temperatures), MCAP in and MCAP out and CSV out; and
//! `gradcal --batch` with calibration flights of as many samples (200 Hz, and a 5-minute ground
//! rotation at 200 Hz). For each: the median wall time of a few runs, samples per second and
//! the peak memory of the process. Memory must stay flat (the largest within 1.2x of the
//! smallest, under 200 MB) and the time linear (`apply`) or bounded (`--batch`, which thins a
//! log past its budget). `cargo bench --bench survey` prints both tables; the logs are kept in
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
        .stdout(std::process::Stdio::null())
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

/// The smallest and the largest of `peaks`.
fn spread(peaks: &[f64]) -> (f64, f64) {
    peaks.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &p| {
        (lo.min(p), hi.max(p))
    })
}

/// Runs `args` [`RUNS`] times: the median wall seconds and the largest peak, MB.
fn median_and_peak(args: &[&str]) -> (f64, f64) {
    let (mut wall, mut peak) = (Vec::new(), 0.0f64);
    for _ in 0..RUNS {
        let (w, p) = measure(args);
        wall.push(w);
        peak = peak.max(p);
    }
    (median(&mut wall), peak)
}

/// `gradcal simulate` to `out` unless it is there.
fn simulate(out: &Path, args: &[&str]) {
    if out.exists() {
        return;
    }
    let o = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .arg("simulate")
        .args(args)
        .args(["--out", out.to_str().unwrap()])
        .output()
        .expect("running the simulator");
    assert!(o.status.success(), "simulate {args:?} failed");
}

/// A flight of `samples` at 200 Hz. The simulator makes at most 2 million: a longer one is two
/// flights of the same instrument one after the other (other trajectories; the second's times
/// follow the first's after a minute, its sequence numbers start again: a gap).
fn flight(dir: &Path, samples: usize) -> PathBuf {
    let out = dir.join(format!("flight-{samples}-200hz.mcap"));
    if out.exists() {
        return out;
    }
    let part = |p: &Path, samples: usize, trajectory: u64| {
        let duration = (samples as f64 / 200.0).to_string();
        let seed = trajectory.to_string();
        let args = ["flight", "--rate-hz", "200", "--duration-s", &duration];
        simulate(p, &[&args[..], &["--trajectory-seed", &seed]].concat());
    };
    if samples <= 2_000_000 {
        part(&out, samples, 1);
        return out;
    }
    let halves = [1, 2].map(|t| {
        let p = dir.join(format!("flight-{samples}-200hz-part{t}.mcap"));
        part(&p, samples / 2, t);
        p
    });
    let tmp = out.with_extension("partial");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&tmp).expect("the joined flight"),
    ))
    .expect("an MCAP writer");
    // The last time written so far, ns.
    let mut end: Option<u64> = None;
    for half in &halves {
        let bytes = std::fs::read(half).expect("a half of the flight");
        let mut shift = None;
        for m in mcap::MessageStream::new(&bytes).expect("an MCAP log") {
            let mut m = m.expect("a message");
            let by = *shift
                .get_or_insert(end.map_or(0, |e| (e + 60_000_000_000).saturating_sub(m.log_time)));
            m.log_time += by;
            m.publish_time += by;
            end = Some(end.unwrap_or(0).max(m.log_time));
            w.write(&m).expect("writing the joined flight");
        }
    }
    w.finish().expect("finishing the joined flight");
    std::fs::rename(&tmp, &out).expect("naming the joined flight");
    for half in halves {
        let _ = std::fs::remove_file(half.with_extension("truth.json"));
        let _ = std::fs::remove_file(half);
    }
    out
}

fn main() {
    let dir = data_dir();
    // `cargo bench --bench survey -- apply` (or `-- batch`): that table alone.
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a == "apply" || a == "batch")
        .collect();
    if only.is_empty() || only.iter().any(|a| a == "apply") {
        apply(&dir);
    }
    if only.is_empty() || only.iter().any(|a| a == "batch") {
        batch(&dir);
    }
}

/// `apply` on survey logs of each size, to MCAP and to CSV.
fn apply(dir: &Path) {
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
    // Peak memory by output: each must be flat over the sizes.
    let mut peaks: [Vec<f64>; 2] = Default::default();
    for samples in SIZES {
        let log = dir.join(format!("survey-{samples}.mcap"));
        if !log.exists() {
            survey::write_survey(&log, samples, 200.0);
        }
        for (k, out) in ["mcap", "csv"].into_iter().enumerate() {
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
            let (w, peak) = median_and_peak(&args);
            let _ = std::fs::remove_file(&target);
            println!(
                "| {samples} | {out} | {w:.2} | {:.0} | {peak:.0} |",
                samples as f64 / w
            );
            peaks[k].push(peak);
        }
    }
    for (out, peaks) in ["MCAP", "CSV"].iter().zip(&peaks) {
        let (lo, hi) = spread(peaks);
        println!(
            "peak memory to {out} {lo:.0}-{hi:.0} MB over 0.25-4 M samples ({:.2}x)",
            hi / lo
        );
    }
    println!("target: each flat within 1.2x and < 200 MB; >= 400,000 samples/s MCAP in and out");
}

/// `--batch` with flights of each size.
fn batch(dir: &Path) {
    let ground = dir.join("ground-5min-200hz.mcap");
    simulate(&ground, &["ground", "--rate-hz", "200"]);
    println!();
    println!(
        "--batch, a flight of N samples at 200 Hz and a 5-minute ground at 200 Hz (median of {RUNS} runs; peak memory the largest)"
    );
    println!("| flight samples | wall s | peak MB |");
    println!("|---|---|---|");
    let out = dir.join("batch-coefficients.json");
    let mut peaks = Vec::new();
    for samples in SIZES {
        let flight = flight(dir, samples);
        let args = [
            "--batch",
            "--overwrite",
            "--flight",
            flight.to_str().unwrap(),
            "--ground",
            ground.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        let (w, peak) = median_and_peak(&args);
        println!("| {samples} | {w:.2} | {peak:.0} |");
        peaks.push(peak);
    }
    let (lo, hi) = spread(&peaks);
    println!(
        "peak memory {lo:.0}-{hi:.0} MB over 0.25-4 M samples ({:.2}x); target flat within 1.2x and < 200 MB",
        hi / lo
    );
}
