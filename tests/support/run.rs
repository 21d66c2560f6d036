//! Running the gradcal binary from a test: a command and its output, and an emulator on a
//! pseudo-terminal with the device path it prints.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};

/// Gives `dir` the repository's `fixtures/` (a link), as a checkout has them: the batch job's
/// default inputs are found there, never in the tree the binary was built from.
pub fn with_fixtures(dir: &Path) {
    let link = dir.join("fixtures");
    if !link.exists() {
        std::os::unix::fs::symlink(Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures"), link)
            .expect("a link in a temporary folder");
    }
}

/// Runs `gradcal args` in `dir` (with the fixtures) to its end.
pub fn gradcal(dir: &Path, args: &[&str]) -> Output {
    with_fixtures(dir);
    Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Starts `gradcal emulate` with `args` and reads the device path it prints first.
pub fn emulator(args: &[&str]) -> (Child, String) {
    let mut emulate = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .arg("emulate")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(emulate.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    (emulate, line.trim().to_string())
}

/// `gradcal record --port <the emulator's> --out out` and `more`, from an emulator started
/// with `emulate`, which is stopped after.
pub fn record_from_emulator(emulate: &[&str], out: &Path, more: &[&str]) -> Output {
    let (mut emulator, port) = emulator(emulate);
    let record = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(["record", "--port", &port, "--out", out.to_str().unwrap()])
        .args(more)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let _ = emulator.kill();
    let _ = emulator.wait();
    record
}

/// Runs `gradcal args` in `dir`, its output piped, calling `each` with its process id every
/// few milliseconds while it runs; fails the test when it runs longer than `limit_s`.
pub fn gradcal_within(
    dir: &Path,
    args: &[&str],
    limit_s: u64,
    mut each: impl FnMut(u32),
) -> Output {
    with_fixtures(dir);
    let mut child = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        each(child.id());
        if start.elapsed().as_secs() >= limit_s {
            let _ = child.kill();
            panic!("{args:?} did not end within {limit_s} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.wait_with_output().unwrap()
}
