//! The real binary on files in a temporary folder: the batch job on the fixtures, `apply`
//! checked against an independent implementation of SPEC.md section 4 and against the
//! simulator's true tensor, and every kind of bad input.

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use gradcal::coefficients::CoefficientFile;
use gradcal::sim::Truth;

#[path = "support/mcap.rs"]
mod support_mcap;
use support_mcap::{flux, timed_mcap};
#[path = "support/run.rs"]
mod support_run;
use support_run::{gradcal, stderr};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn apply(dir: &Path, coeffs: &Path, input: &Path, out: &Path) -> Output {
    apply_with(dir, coeffs, input, out, &[])
}

/// `apply` with more options (a log without the heads' temperatures needs a temperature).
fn apply_with(dir: &Path, coeffs: &Path, input: &Path, out: &Path, more: &[&str]) -> Output {
    let path = |p: &Path| p.to_str().expect("temporary paths are UTF-8").to_string();
    let args = [
        "apply",
        "--coeffs",
        &path(coeffs),
        "--in",
        &path(input),
        "--out",
        &path(out),
    ]
    .map(String::from);
    Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(args)
        .args(more)
        .current_dir(dir)
        .output()
        .expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Runs a command that must fail: non-zero exit, one `error:` line naming `needles`.
fn fails_with(dir: &Path, args: &[&str], needles: &[&str]) -> String {
    let o = gradcal(dir, args);
    let err = stderr(&o);
    assert!(!o.status.success(), "{args:?} succeeded: {err}");
    assert_eq!(
        o.status.code(),
        Some(1),
        "{args:?}: exit status 1 on any failure"
    );
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "one error line expected: {err}");
    for n in needles {
        assert!(errors[0].contains(n), "{:?} lacks {n:?}", errors[0]);
    }
    assert!(!err.contains("panicked"), "{err}");
    // An error and its sources each say their part once (src/error.rs).
    let parts: Vec<&str> = errors[0].split(": ").filter(|p| p.len() > 12).collect();
    for (i, p) in parts.iter().enumerate() {
        assert!(!parts[..i].contains(p), "{:?} says {p:?} twice", errors[0]);
    }
    errors[0].to_string()
}

/// A temporary folder with the fixtures' coefficient file in it (`c.json`).
fn calibrated_folder() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let (_, coeffs) = batch_on_fixtures(dir.path());
    (dir, coeffs)
}

/// A named pipe at `path` (an input that would hang a reader, an output that never ends).
fn fifo_at(path: &Path) -> PathBuf {
    assert!(Command::new("mkfifo").arg(path).status().unwrap().success());
    path.to_path_buf()
}

fn batch_on_fixtures(dir: &Path) -> (Output, PathBuf) {
    let out = dir.join("c.json");
    let o = gradcal(dir, &["--batch", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    (o, out)
}

#[test]
fn an_installed_gradcal_started_away_from_a_checkout_names_the_options_not_a_build_path() {
    let dir = tempfile::tempdir().unwrap();
    // As on a field laptop: no fixtures/ in the working folder.
    let o = Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(["--batch", "--out", "c.json"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{err}");
    assert!(
        errors[0].contains("--flight") && errors[0].contains("--ground"),
        "{err}"
    );
    assert!(
        !err.contains(env!("CARGO_MANIFEST_DIR")),
        "a build-machine path: {err}"
    );
    assert!(!dir.path().join("c.json").exists());
}

#[test]
fn batch_without_inputs_runs_the_whole_job_on_the_fixtures() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = batch_on_fixtures(dir.path());
    let text = stdout(&o);
    for needle in [
        "RMS before (nT/m)",
        "improvement ratio",
        "gxx",
        "gzz",
        "C_T",
        "p_xx",
        "p_zz",
        "+-",
    ] {
        assert!(text.contains(needle), "{needle} missing from:\n{text}");
    }
    let file = CoefficientFile::read(&out).expect("the written file validates");
    let quality = file.quality.as_ref().expect("quality section");
    let inputs = file.inputs.as_ref().expect("inputs section");
    let sha = gradcal::fsutil::sha256_hex(&repo("fixtures/flight.mcap")).unwrap();
    assert_eq!(inputs["flight"]["sha256"], sha);
    assert_eq!(inputs["software"]["version"], env!("CARGO_PKG_VERSION"));
    // The table shows the file's figures.
    let gxx = &quality["stage1"]["components"][0];
    assert_eq!(gxx["component"], "gxx");
    let after = gxx["rms_after_nt_m"].as_f64().unwrap();
    assert!(text.contains(&format!("{after:.3}")), "{text}");
    assert!(
        after < 0.75,
        "stage 1 on the fixture flight reaches the floor: {after}"
    );
    // The fixture ground log has the AHRS: the frame and the scales come from it.
    assert_eq!(quality["stage2"]["scale_source"], "AHRS");
    assert_eq!(quality["frame_source"], "AHRS");
    assert!(text.contains("Offset change since the flight"), "{text}");
    // The fixture flight's heads cool fast after take-off: applied at their sensors' readings
    // (the cores lag them), the file leaves the flight far above the floor, and says so.
    assert!(
        text.contains("Note: Applied as the survey logger applies it, at the heads' sensor readings (SPEC 4), the file leaves up to ")
            && text.contains("the noise floor on this flight"),
        "{text}"
    );
    // Scales agree with the simulator's truth.
    let truth = Truth::read(&repo("fixtures/ground.truth.json")).unwrap();
    for c in gradcal::geometry::Component::ALL {
        let p = file.components.get(c).scale;
        assert!((p / truth.p_of(c) - 1.0).abs() < 0.003, "{}: {p}", c.name());
    }
}

/// Savitzky-Golay derivative weights written from the definition, independently of the crate:
/// least-squares polynomial by normal equations solved with Gauss-Jordan elimination.
#[allow(clippy::needless_range_loop)] // index loops read like the algebra
fn sg_weights(window: usize, polyorder: usize, order: usize, rate_hz: f64) -> Vec<f64> {
    let half = (window / 2) as f64;
    let p = polyorder + 1;
    // Normal matrix N = A^T A and, for each tap i, the solution of N c = A_i^T.
    let mut n = vec![vec![0.0; p]; p];
    for i in 0..window {
        let x = i as f64 - half;
        for r in 0..p {
            for c in 0..p {
                n[r][c] += x.powi((r + c) as i32);
            }
        }
    }
    // Invert N by Gauss-Jordan.
    let mut inv = vec![vec![0.0; p]; p];
    for (r, row) in inv.iter_mut().enumerate() {
        row[r] = 1.0;
    }
    for col in 0..p {
        let pivot = (col..p)
            .max_by(|&a, &b| n[a][col].abs().total_cmp(&n[b][col].abs()))
            .unwrap();
        n.swap(col, pivot);
        inv.swap(col, pivot);
        let d = n[col][col];
        for c in 0..p {
            n[col][c] /= d;
            inv[col][c] /= d;
        }
        for r in 0..p {
            if r != col {
                let f = n[r][col];
                for c in 0..p {
                    n[r][c] -= f * n[col][c];
                    inv[r][c] -= f * inv[col][c];
                }
            }
        }
    }
    let factorial: f64 = (1..=order).map(|k| k as f64).product();
    (0..window)
        .map(|i| {
            let x = i as f64 - half;
            let coef: f64 = (0..p).map(|c| inv[order][c] * x.powi(c as i32)).sum();
            coef * factorial * rate_hz.powi(order as i32)
        })
        .collect()
}

#[test]
fn apply_follows_the_spec_formula_and_reproduces_the_true_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let (_, coeffs) = batch_on_fixtures(dir.path());
    let csv = dir.path().join("ground.csv");
    let ground = repo("fixtures/ground.mcap");
    let o = apply(dir.path(), &coeffs, &ground, &csv);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t_s,gxx,gyx,gzx,gxz,gyz,gzz,ct"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();

    // SPEC section 4, from the JSON as text, on the raw samples.
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&coeffs).unwrap()).unwrap();
    let log = gradcal::log::import(&ground).unwrap();
    let rate = json["sample_rate_hz"].as_f64().unwrap();
    let window = json["derivative"]["window"].as_u64().unwrap() as usize;
    let polyorder = json["derivative"]["polyorder"].as_u64().unwrap() as usize;
    let half = window / 2;
    assert_eq!(log.segments.len(), 1);
    assert_eq!(rows.len(), log.t_s.len() - 2 * half);
    let weights: Vec<Vec<f64>> = (1..=polyorder)
        .map(|j| sg_weights(window, polyorder, j, rate))
        .collect();
    let vec3 = |v: &serde_json::Value| -> [f64; 3] { [0, 1, 2].map(|i| v[i].as_f64().unwrap()) };
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let names = ["gxx", "gyx", "gzx", "gxz", "gyz", "gzz"];
    // Version 2 on a log with the heads' temperatures: every term per degree of its head.
    assert_eq!(json["version"], 2, "the fixtures carry head temperatures");
    let reference = json["temperature"]["reference_C"].as_f64().unwrap();
    let temperature = log
        .temperature
        .as_ref()
        .expect("the fixture has temperatures");
    let mut worst: f64 = 0.0;
    for (r, row) in rows.iter().enumerate().step_by(97) {
        let k = r + half;
        assert!((row[0] - log.t_s[k]).abs() < 1e-6);
        for (c, name) in names.iter().enumerate() {
            let e = &json["components"][name];
            let side = |which: &str, fluxgate: usize| -> f64 {
                let d_t = temperature.at_sample[k][fluxgate] - reference;
                let mut statics = vec3(&e[which]["static"]);
                if let Some(per_c) = e[which].get("static_per_C") {
                    let per_c = vec3(per_c);
                    for a in 0..3 {
                        statics[a] += per_c[a] * d_t;
                    }
                }
                let mut v = dot(statics, log.b_nt[k][fluxgate]);
                if let Some(per_c) = e[which].get("offset_nT_per_C") {
                    v += per_c.as_f64().unwrap() * d_t;
                }
                for (j, row) in e[which]["derivatives"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .enumerate()
                {
                    let d = [0, 1, 2].map(|a| {
                        (0..window)
                            .map(|i| weights[j][i] * log.b_nt[k - half + i][fluxgate][a])
                            .sum::<f64>()
                    });
                    v += dot(vec3(row), d);
                }
                v
            };
            let n = e["pair"][0].as_u64().unwrap() as usize;
            let m = e["pair"][1].as_u64().unwrap() as usize;
            let g = e["scale"].as_f64().unwrap()
                * (side("n", n) - side("m", m) + e["offset_nT"].as_f64().unwrap())
                / e["baseline_m"].as_f64().unwrap();
            // Relative, beyond the CSV's seven decimals.
            worst = worst.max(((g - row[1 + c]).abs() - 6e-8).max(0.0) / g.abs().max(1.0));
        }
    }
    assert!(
        worst < 1e-9,
        "apply differs from SPEC by {worst} (relative)"
    );

    // Against the simulator's true tensor (what a perfect cross measures), at another site as
    // the survey sees it: in the bird, at the flight's offsets, the heads at the survey's
    // temperature (the calibration's own rotation, the heads warming fast while their cores lag,
    // is no survey: the formula takes the sensors' temperature).
    let site = dir.path().join("site.mcap");
    let o = gradcal(
        dir.path(),
        &[
            "simulate",
            "ground",
            "--seed",
            "1",
            "--site",
            "101",
            "--trajectory-seed",
            "201",
            "--survey-conditions",
            "--out",
            site.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let site_csv = dir.path().join("site.csv");
    let o = apply(dir.path(), &coeffs, &site, &site_csv);
    assert!(o.status.success(), "{}", stderr(&o));
    let truth = Truth::read(&site.with_extension("truth.json")).unwrap();
    let tensor = truth.tensor.unwrap();
    let index: std::collections::HashMap<i64, usize> = tensor
        .t_s
        .iter()
        .enumerate()
        .map(|(k, t)| ((t * 1e4).round() as i64, k))
        .collect();
    let text = std::fs::read_to_string(&site_csv).unwrap();
    let site_rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    for (c, name) in names.iter().enumerate() {
        let err = (site_rows
            .iter()
            .map(|row| {
                let k = index[&((row[0] * 1e4).round() as i64)];
                (row[1 + c] - tensor.finite_difference[*name][k]).powi(2)
            })
            .sum::<f64>()
            / site_rows.len() as f64)
            .sqrt();
        println!(
            "{name}: {err:.3} nT/m vs truth ({:.2} x floor)",
            err / truth.noise_floor_nt_m
        );
        assert!(err < 3.0 * truth.noise_floor_nt_m, "{name}: {err} nT/m");
    }
}

#[test]
fn simulate_is_deterministic_and_writes_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["a.mcap", "b.mcap"] {
        let o = gradcal(
            dir.path(),
            &[
                "simulate",
                "ground",
                "--seed",
                "7",
                "--duration-s",
                "20",
                "--out",
                name,
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let a = std::fs::read(dir.path().join("a.mcap")).unwrap();
    assert_eq!(a, std::fs::read(dir.path().join("b.mcap")).unwrap());
    let truth = Truth::read(&dir.path().join("a.truth.json")).unwrap();
    assert_eq!(truth.fluxgates.len(), 4);
    assert_eq!(truth.tensor.as_ref().unwrap().t_s.len(), 800);
    let log = gradcal::log::import(&dir.path().join("a.mcap")).unwrap();
    assert_eq!(log.t_s.len(), 800);
    assert_eq!(log.info.serial, "SIM-0007");
    assert!(log.site_total_field_nt.is_some());
    assert!((log.sample_rate_hz - 40.0).abs() < 1e-6);
}

#[test]
fn a_file_written_by_pythons_mcap_package_imports_like_its_csv() {
    let mcap = gradcal::log::import(&repo("fixtures/python/python_written.mcap")).unwrap();
    let csv = gradcal::log::import(&repo("fixtures/python/python_written.csv")).unwrap();
    assert_eq!(mcap.t_s.len(), 1200);
    assert_eq!(
        mcap.b_nt, csv.b_nt,
        "values differ between the MCAP and CSV imports"
    );
    for (a, b) in mcap.t_s.iter().zip(&csv.t_s) {
        assert!((a - b).abs() < 1e-9);
    }
    assert!(mcap.warnings.is_empty(), "{:?}", mcap.warnings);
    assert_eq!(mcap.info.serial, "PY-0001");
    assert_eq!(mcap.segments, vec![0..1200]);
    // Attitude came at 20 Hz, 3 ms late: aligned to the fluxgate times by interpolation.
    let att = mcap.attitude_deg.as_ref().unwrap();
    let t: f64 = 600.0 / 40.0;
    let roll = att[600].expect("attitude at every sample")[0];
    assert!((roll - 2.0 * t.sin()).abs() < 0.01, "{:?}", att[600]);
    assert!(mcap.position.is_some());
}

fn write_text(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The Python fixture's CSV with line `line` (1-based, header is 1) changed by `edit`.
fn edited_csv(dir: &Path, name: &str, line: usize, edit: impl Fn(&str) -> String) -> PathBuf {
    let text = std::fs::read_to_string(repo("fixtures/python/python_written.csv")).unwrap();
    let out: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i + 1 == line {
                edit(l)
            } else {
                l.to_string()
            }
        })
        .collect();
    write_text(dir, name, &(out.join("\n") + "\n"))
}

fn batch_fails(dir: &Path, flight: &Path, ground: &Path, needles: &[&str]) {
    let out = dir.join("never.json");
    fails_with(
        dir,
        &[
            "--batch",
            "--flight",
            flight.to_str().unwrap(),
            "--ground",
            ground.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        needles,
    );
    assert!(!out.exists(), "no coefficient file may be written");
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bad_csv_cells_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let ground = repo("fixtures/ground.mcap");
    let text = edited_csv(dir.path(), "text.csv", 10, |l| {
        let mut cells: Vec<&str> = l.split(',').collect();
        cells[2] = "abc";
        cells.join(",")
    });
    batch_fails(
        dir.path(),
        &text,
        &ground,
        &["text.csv", "line 10", "\"abc\" is not a number"],
    );
    let inf = edited_csv(dir.path(), "inf.csv", 12, |l| {
        let mut cells: Vec<&str> = l.split(',').collect();
        cells[3] = "inf";
        cells.join(",")
    });
    batch_fails(
        dir.path(),
        &inf,
        &ground,
        &["inf.csv", "line 12", "non-finite"],
    );
    let back = edited_csv(dir.path(), "back.csv", 20, |l| {
        let (head, _) = l.rsplit_once(',').unwrap();
        format!("{head},1.0")
    });
    batch_fails(
        dir.path(),
        &back,
        &ground,
        &["back.csv", "line 20", "time goes backwards"],
    );
    let no_columns = write_text(dir.path(), "cols.csv", "t_s,b0x\n1,2\n");
    batch_fails(
        dir.path(),
        &no_columns,
        &ground,
        &["cols.csv", "missing: b0y"],
    );
    let ragged = edited_csv(dir.path(), "ragged.csv", 7, |l| format!("{l},1"));
    batch_fails(
        dir.path(),
        &ragged,
        &ground,
        &["ragged.csv", "line 7 has 15 cells, the header 14"],
    );
    batch_fails(
        dir.path(),
        &dir.path().join("absent.mcap"),
        &ground,
        &["absent.mcap", "cannot read"],
    );
}

/// Writes an MCAP whose messages are `(topic, body)` pairs, 25 ms apart.
fn raw_mcap(dir: &Path, name: &str, messages: &[(&str, String)]) -> PathBuf {
    let timed: Vec<(u64, &str, String)> = messages
        .iter()
        .enumerate()
        .map(|(k, (topic, body))| (1_000_000_000 + k as u64 * 25_000_000, *topic, body.clone()))
        .collect();
    timed_mcap(dir, name, &timed)
}

#[test]
fn over_range_samples_stay_in_the_log_as_gaps() {
    // SPEC 2.1: a `null` reading, or status bit 2, is a gap for every consumer; a `null`
    // attitude is no attitude there.
    let dir = tempfile::tempdir().unwrap();
    let mut messages: Vec<_> = (0..20).map(|k| flux(k, "1.5")).collect();
    messages[5] = flux(5, "null");
    messages[12] = (
        "/gradiometer/fluxgates",
        r#"{"seq": 12, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[10,11,12]], "status": 4}"#.to_string(),
    );
    messages.push((
        "/ahrs/attitude",
        r#"{"roll_deg": null, "pitch_deg": 2, "yaw_deg": 3}"#.to_string(),
    ));
    let path = raw_mcap(dir.path(), "over.mcap", &messages);
    let log = gradcal::log::import(&path).expect("a file with over-range samples imports");
    assert_eq!(log.t_s.len(), 20, "every sample stays");
    assert_eq!(log.segments, vec![0..5, 6..12, 13..20]);
    assert!(log.b_nt[5][0][0].is_nan() && log.b_nt[12][1][1].is_nan());
    assert!(log.attitude_deg.is_none(), "no finite attitude at all");
    for needle in [
        "2 of 20 fluxgate samples have no valid reading",
        "1 attitude records",
    ] {
        assert!(
            log.warnings.iter().any(|w| w.contains(needle)),
            "{needle}: {:?}",
            log.warnings
        );
    }
    // The same in CSV: an empty or `nan` cell in a b column, status bit 2.
    let csv = write_text(
        dir.path(),
        "over.csv",
        &format!(
            "t_s,b0x,b0y,b0z,b1x,b1y,b1z,b2x,b2y,b2z,b3x,b3y,b3z,status\n{}",
            (0..10)
                .map(|k| {
                    let b0x = match k {
                        3 => "",
                        6 => "nan",
                        _ => "1.5",
                    };
                    let status = if k == 8 { 4 } else { 1 };
                    format!(
                        "{},{b0x},2,3,4,5,6,7,8,9,10,11,12,{status}\n",
                        k as f64 * 0.025
                    )
                })
                .collect::<String>()
        ),
    );
    let log = gradcal::log::import(&csv).unwrap();
    assert_eq!(log.segments, vec![0..3, 4..6, 7..8, 9..10]);
    assert!(
        log.warnings.iter().any(|w| w.contains("3 of 10")),
        "{:?}",
        log.warnings
    );
}

#[test]
fn bad_mcap_contents_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let ground = repo("fixtures/ground.mcap");
    let mut messages: Vec<_> = (0..10).map(|k| flux(k, "1.5")).collect();
    messages[4] = flux(4, "NaN");
    let nan = raw_mcap(dir.path(), "nan.mcap", &messages);
    batch_fails(
        dir.path(),
        &nan,
        &ground,
        &[
            "nan.mcap",
            "NaN",
            "message 5 on topic /gradiometer/fluxgates",
        ],
    );
    messages[4] = ("/gradiometer/fluxgates", "{oops".to_string());
    let broken = raw_mcap(dir.path(), "broken.mcap", &messages);
    batch_fails(
        dir.path(),
        &broken,
        &ground,
        &["broken.mcap", "malformed JSON in message 5"],
    );
    let no_flux = raw_mcap(
        dir.path(),
        "noflux.mcap",
        &[(
            "/ahrs/attitude",
            r#"{"roll_deg": 1, "pitch_deg": 2, "yaw_deg": 3}"#.to_string(),
        )],
    );
    batch_fails(
        dir.path(),
        &no_flux,
        &ground,
        &[
            "noflux.mcap",
            "no messages on the required topic /gradiometer/fluxgates",
        ],
    );
    let mut timed: Vec<(u64, &str, String)> = (0..10)
        .map(|k| {
            let (topic, body) = flux(k, "1.5");
            (1_000_000_000 + k as u64 * 25_000_000, topic, body)
        })
        .collect();
    timed[6].0 = 1_000_000_000;
    let back = timed_mcap(dir.path(), "back.mcap", &timed);
    batch_fails(
        dir.path(),
        &back,
        &ground,
        &["back.mcap", "time goes backwards at message 7"],
    );
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"\x89MCAP0\r\n this is not mcap").unwrap();
    batch_fails(
        dir.path(),
        &junk,
        &ground,
        &["junk.mcap", "not a readable MCAP file"],
    );
}

#[test]
fn a_truncated_recording_keeps_every_complete_message_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let whole = std::fs::read(repo("fixtures/ground.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &whole[..whole.len() * 6 / 10]).unwrap();
    let log = gradcal::log::import(&cut).expect("a truncated file still imports");
    let full = gradcal::log::import(&repo("fixtures/ground.mcap")).unwrap();
    assert!(
        log.warnings
            .iter()
            .any(|w| w.contains("truncated") && w.contains("bytes")),
        "{:?}",
        log.warnings
    );
    // Chunks of about 256 kB: all but the damaged one are kept.
    let kept = log.t_s.len() as f64 / full.t_s.len() as f64;
    assert!(kept > 0.45 && kept < 0.61, "kept {kept}");
    assert_eq!(log.b_nt[..], full.b_nt[..log.b_nt.len()]);
    // And `apply` works on it, saying so.
    let (_, coeffs) = batch_on_fixtures(dir.path());
    let out = dir.path().join("cut.csv");
    let o = apply(dir.path(), &coeffs, &cut, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning:") && stderr(&o).contains("truncated"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn unsolvable_data_gives_a_reason_and_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (kind, name) in [("flight", "level.mcap"), ("ground", "still.mcap")] {
        let o = gradcal(
            d,
            &[
                "simulate",
                kind,
                "--motion-scale",
                "0",
                "--duration-s",
                "240",
                "--out",
                name,
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    batch_fails(
        d,
        &d.join("level.mcap"),
        &repo("fixtures/ground.mcap"),
        &["level.mcap", "does not excite"],
    );
    batch_fails(
        d,
        &repo("fixtures/flight.mcap"),
        &d.join("still.mcap"),
        &["still.mcap", "too little rotation"],
    );
    // A ground rotation given as the flight: stage 1 cannot bring it near its own noise.
    batch_fails(
        d,
        &repo("fixtures/ground.mcap"),
        &repo("fixtures/ground.mcap"),
        &["does not look like a high-altitude flight", "times its own"],
    );
    // The flight given as the ground rotation: said for what it is, not "too uniform" with
    // advice to turn it near a magnet.
    batch_fails(
        d,
        &repo("fixtures/flight.mcap"),
        &repo("fixtures/flight.mcap"),
        &[
            "flight.mcap moves",
            "looks like a flight log, not the ground rotation",
        ],
    );
}

#[test]
fn a_total_field_with_a_dropped_digit_is_an_error_naming_both_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.json");
    let e = fails_with(
        dir.path(),
        &[
            "--batch",
            "--total-field-nt",
            "5678.08",
            "--out",
            out.to_str().unwrap(),
        ],
        &[
            "the total field reading, 5678.1 nT, is 90.0 % from the",
            "a digit dropped or swapped?",
            "it is the one given for the solve (--total-field-nt)",
        ],
    );
    // ... and the field the fluxgates read, near the fixture site's 56,780 nT whatever was
    // typed (it once said 567 nT here: the typed field divided by the scale, not times it),
    // before any fit (the app's walk had it refused for "not turned about its centre").
    let read: f64 = e
        .split("% from the ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no field read in {e}"));
    assert!((read / 56_780.8 - 1.0).abs() < 0.03, "{e}");
    assert!(!out.exists());
    // On the fixtures as they are, the file says the same field.
    let good = dir.path().join("good.json");
    let o = gradcal(dir.path(), &["--batch", "--out", good.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&good).unwrap()).unwrap();
    let common = &json["quality"]["stage2"]["common_scale"];
    let implied = common["implied_total_field_nt"].as_f64().unwrap();
    // The fixture's fluxgates at the site's true 56,780.8 nT read as a field of about 56,833.
    assert!(
        (implied - 56_833.0).abs() < 3.0 * common["implied_total_field_sigma_nt"].as_f64().unwrap(),
        "{common}"
    );
    assert!(implied > 56_780.8, "{common}");
}

#[test]
fn a_total_field_the_fluxgates_doubt_is_warned_about_with_both_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // 57,100 nT where the fluxgates imply 56,829 +- 82: 3.3 sigma, under the refusal's 5. It
    // once passed without a word, the scales following the reading.
    let o = gradcal(
        d,
        &["--batch", "--total-field-nt", "57100", "--out", "c.json"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    let warning = err
        .lines()
        .find(|l| l.starts_with("warning: the total field given, 57100.0 nT"))
        .unwrap_or_else(|| panic!("no warning in {err}"));
    assert!(warning.contains("sigma from the 568"), "{warning}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c.json")).unwrap()).unwrap();
    assert!(
        json["quality"]["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w
                .as_str()
                .unwrap()
                .starts_with("the total field given, 57100.0 nT")),
        "the file's warnings carry it"
    );
    // The fixture's own reading: no such warning.
    let o = gradcal(d, &["--batch", "--out", "c2.json"]);
    assert!(o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("the total field given"));
}

#[test]
fn a_bad_coefficient_file_is_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bad = write_text(
        d,
        "bad.json",
        r#"{"format": "gradcal.coefficients", "version": 2}"#,
    );
    let out = d.join("out.csv");
    let ground = repo("fixtures/ground.mcap");
    fails_with(
        d,
        &[
            "apply",
            "--coeffs",
            bad.to_str().unwrap(),
            "--in",
            ground.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &["bad.json"],
    );
    assert!(!out.exists());
}

#[test]
fn derivatives_never_straddle_a_gap() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Drop ten samples in the middle of the Python fixture's CSV: a 0.275 s gap.
    let text = std::fs::read_to_string(repo("fixtures/python/python_written.csv")).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .enumerate()
        .filter(|(i, _)| !(500..510).contains(i))
        .map(|(_, l)| l)
        .collect();
    let gappy = write_text(d, "gappy.csv", &(kept.join("\n") + "\n"));
    let log = gradcal::log::import(&gappy).unwrap();
    assert_eq!(log.segments, vec![0..499, 499..1190]);
    assert!(
        log.warnings
            .iter()
            .any(|w| w.contains("1 gap in the fluxgate samples")),
        "{:?}",
        log.warnings
    );
    let (_, coeffs) = batch_on_fixtures(d);
    let out = d.join("gappy-out.csv");
    // The Python fixture has no head temperatures.
    let o = apply_with(d, &coeffs, &gappy, &out, &["--assume-temp-c", "15"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows: Vec<f64> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    // Three samples at each end of each segment get no value (window 7).
    assert_eq!(rows.len(), 1190 - 4 * 3);
    let gap_start = log.t_s[498];
    let gap_end = log.t_s[499];
    assert!(
        rows.iter()
            .all(|&t| t < gap_start - 0.07 || t > gap_end + 0.07),
        "a value within 3 samples of the gap"
    );
}

#[test]
fn stage1_only_writes_the_flight_coefficients_for_the_recorder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s1.json");
    let o = gradcal(
        dir.path(),
        &["--batch", "--stage1-only", "--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("improvement ratio"));
    let file = CoefficientFile::read(&out).unwrap();
    for c in gradcal::geometry::Component::ALL {
        assert_eq!(file.components.get(c).scale, 1.0);
    }
    assert!(file.quality.unwrap()["stage1"]["components"].is_array());
    // A log's warnings are said once (thinned to a budget: one warning at least).
    let o = gradcal(
        dir.path(),
        &[
            "--batch",
            "--stage1-only",
            "--max-log-samples",
            "20000",
            "--out",
            out.to_str().unwrap(),
            "--overwrite",
        ],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
    assert!(!warnings.is_empty(), "{err}");
    let mut once = warnings.clone();
    once.sort_unstable();
    once.dedup();
    assert_eq!(once.len(), warnings.len(), "each warning once: {err}");
}

#[test]
fn mistyped_command_lines_are_usage_errors_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let flight = repo("fixtures/flight.mcap");
    let ground = repo("fixtures/ground.mcap");
    let f = flight.to_str().unwrap();
    let g = ground.to_str().unwrap();
    let out = d.join("never.json");
    let o = out.to_str().unwrap();
    // One log without the other: not the fixtures' for the missing one.
    fails_with(
        d,
        &["--batch", "--flight", f, "--out", o],
        &["--flight needs --ground"],
    );
    fails_with(
        d,
        &["--batch", "--ground", g, "--out", o],
        &["--ground needs --flight"],
    );
    // A file that is not there: the reason once, after the file's name.
    fails_with(
        d,
        &[
            "--batch",
            "--flight",
            "absent.mcap",
            "--ground",
            g,
            "--out",
            o,
        ],
        &["importing the flight log: cannot read absent.mcap: No such file"],
    );
    // Batch options without --batch do not open the window.
    fails_with(
        d,
        &["--flight", f, "--out", o],
        &["required arguments were not provided"],
    );
    // Numbers out of range, each named.
    for (args, needle) in [
        (
            vec!["--batch", "--max-p-uncertainty", "NaN"],
            "relative uncertainty",
        ),
        (
            vec!["--batch", "--total-field-nt=-5"],
            "between 1000 and 100000",
        ),
        (
            vec!["--batch", "--sg-window", "100000"],
            "100000 is not in 3..=1001",
        ),
        (
            vec!["--batch", "--baseline-z-m", "-1"],
            "a baseline must be between",
        ),
        (vec!["emulate", "--hangup-s=-1"], "a duration in seconds"),
        (vec!["emulate", "--corrupt", "2"], "a fraction"),
        (
            vec!["record", "--port", "/dev/null", "--total-field-nt", "5e9"],
            "between 1000",
        ),
    ] {
        fails_with(d, &args, &[needle]);
    }
    // An output that is an input, or an existing log, is refused.
    let copy = d.join("ground.mcap");
    std::fs::copy(&ground, &copy).unwrap();
    let before = std::fs::read(&copy).unwrap();
    fails_with(
        d,
        &[
            "--batch",
            "--flight",
            f,
            "--ground",
            copy.to_str().unwrap(),
            "--out",
            copy.to_str().unwrap(),
        ],
        &["is also an input"],
    );
    let (_, coeffs) = batch_on_fixtures(d);
    let o = gradcal(
        d,
        &[
            "apply",
            "--coeffs",
            coeffs.to_str().unwrap(),
            "--in",
            f,
            "--out",
            copy.to_str().unwrap(),
        ],
    );
    assert!(
        stderr(&o).contains("never overwrites a log"),
        "{}",
        stderr(&o)
    );
    assert_eq!(
        std::fs::read(&copy).unwrap(),
        before,
        "the log is untouched"
    );
    assert!(!out.exists());
}

#[test]
fn hostile_files_are_one_error_line() {
    let (dir, coeffs) = calibrated_folder();
    let d = dir.path();
    let c = coeffs.to_str().unwrap();
    let ground = repo("fixtures/ground.mcap");
    let g = ground.to_str().unwrap();
    let out = d.join("out.csv");
    let o = out.to_str().unwrap();
    // A CSV whose "header" is 100 MB of commas.
    let bomb = d.join("bomb.csv");
    std::fs::write(&bomb, ",".repeat(100_000_000) + "\n1\n").unwrap();
    fails_with(
        d,
        &[
            "apply",
            "--coeffs",
            c,
            "--in",
            bomb.to_str().unwrap(),
            "--out",
            o,
        ],
        &["longer than 64 KiB"],
    );
    // Coefficient files with numbers no instrument has.
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&coeffs).unwrap()).unwrap();
    for (pointer, value, needle) in [
        (
            "/components/gxx/scale",
            serde_json::json!(1e308),
            "gxx.scale",
        ),
        (
            "/components/gzz/offset_nT",
            serde_json::json!(1e308),
            "gzz.offset_nT",
        ),
        (
            "/sample_rate_hz",
            serde_json::json!(1e300),
            "sample_rate_hz",
        ),
        (
            "/components/gyx/m/static/1",
            serde_json::json!(-1e300),
            "gyx.m holds",
        ),
    ] {
        let mut bad = json.clone();
        *bad.pointer_mut(pointer).unwrap() = value;
        let path = d.join("bad.json");
        std::fs::write(&path, serde_json::to_vec(&bad).unwrap()).unwrap();
        fails_with(
            d,
            &[
                "apply",
                "--coeffs",
                path.to_str().unwrap(),
                "--in",
                g,
                "--out",
                o,
            ],
            &[needle],
        );
    }
    // Every timestamp twice: no sample gets a value, and that is an error, not an empty file.
    let text = std::fs::read_to_string(repo("fixtures/python/python_written.csv")).unwrap();
    let mut lines = text.lines();
    let mut doubled = format!("{}\n", lines.next().unwrap());
    for l in lines {
        doubled.push_str(&format!("{l}\n{l}\n"));
    }
    let twice = write_text(d, "twice.csv", &doubled);
    fails_with(
        d,
        &[
            "apply",
            "--coeffs",
            c,
            "--in",
            twice.to_str().unwrap(),
            "--out",
            o,
            "--assume-temp-c",
            "15",
        ],
        &["no sample of", "gets a corrected value"],
    );
    assert!(!out.exists());
    // A truth file without a component, or with a short one.
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(repo("fixtures/ground.truth.json")).unwrap())
            .unwrap();
    let mut missing = truth.clone();
    missing["tensor"]["finite_difference"]
        .as_object_mut()
        .unwrap()
        .remove("gyz");
    let mut short = truth;
    short["tensor"]["finite_difference"]["gxx"] = serde_json::json!([1.0, 2.0]);
    for (name, t, needle) in [
        ("missing.json", missing, "no gyz tensor"),
        ("short.json", short, "has 2 values"),
    ] {
        let path = d.join(name);
        std::fs::write(&path, serde_json::to_vec(&t).unwrap()).unwrap();
        fails_with(
            d,
            &[
                "validate",
                "--coeffs",
                c,
                "--log",
                g,
                "--truth",
                path.to_str().unwrap(),
            ],
            &[needle],
        );
    }
    // A flight's truth (no tensor) is said before its log is read, and before --batch
    // solves: here the log is not one at all, and the flight to solve is not either.
    let flight_truth = repo("fixtures/flight.truth.json");
    let not_a_log = write_text(d, "not_a_log.mcap", "not a log");
    fails_with(
        d,
        &[
            "validate",
            "--coeffs",
            c,
            "--log",
            not_a_log.to_str().unwrap(),
            "--truth",
            flight_truth.to_str().unwrap(),
        ],
        &["not_a_log.mcap", "no tensor", "simulated ground log"],
    );
    let flight = repo("fixtures/flight.mcap");
    let beside = d.join("flight_copy.mcap");
    std::fs::copy(&flight, &beside).unwrap();
    std::fs::copy(&flight_truth, d.join("flight_copy.truth.json")).unwrap();
    fails_with(
        d,
        &[
            "--batch",
            "--flight",
            not_a_log.to_str().unwrap(),
            "--ground",
            g,
            "--validate",
            beside.to_str().unwrap(),
            "--out",
            d.join("never.json").to_str().unwrap(),
        ],
        &["flight_copy.mcap", "no tensor"],
    );
}

#[test]
fn outputs_never_replace_a_log_a_device_or_an_unasked_file() {
    let (dir, coeffs) = calibrated_folder();
    let d = dir.path();
    let c = coeffs.to_str().unwrap();
    let g = repo("fixtures/ground.mcap");
    let g = g.to_str().unwrap();
    // A CSV log as apply's output: refused, untouched.
    let csv = d.join("log.csv");
    std::fs::copy(repo("fixtures/python/python_written.csv"), &csv).unwrap();
    let before = std::fs::read(&csv).unwrap();
    let csv_s = csv.to_str().unwrap();
    fails_with(
        d,
        &["apply", "--coeffs", c, "--in", g, "--out", csv_s],
        &["is a log", "never overwrites a log"],
    );
    fails_with(
        d,
        &["--batch", "--out", csv_s],
        &["is a log", "never overwrites a log"],
    );
    assert_eq!(std::fs::read(&csv).unwrap(), before, "the log is untouched");
    // A pipe (it would hang) and a folder: refused before any work.
    let fifo = fifo_at(&d.join("pipe"));
    for target in [fifo.as_path(), d] {
        let t = target.to_str().unwrap();
        fails_with(
            d,
            &["apply", "--coeffs", c, "--in", g, "--out", t],
            &["is not a regular file"],
        );
        fails_with(d, &["--batch", "--out", t], &["is not a regular file"]);
    }
    assert!(
        std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo()
    );
    // simulate replaces an existing file only when asked.
    let sim = d.join("sim.mcap");
    let s = sim.to_str().unwrap();
    let short = ["simulate", "ground", "--duration-s", "5"];
    let first = gradcal(d, &[&short[..], &["--seed", "3", "--out", s]].concat());
    assert!(first.status.success(), "{}", stderr(&first));
    let written = std::fs::read(&sim).unwrap();
    fails_with(
        d,
        &[&short[..], &["--seed", "4", "--out", s]].concat(),
        &["sim.mcap exists", "--overwrite"],
    );
    assert_eq!(std::fs::read(&sim).unwrap(), written, "kept unasked");
    let again = gradcal(d, &[&short[..], &["--overwrite", "--out", s]].concat());
    assert!(again.status.success(), "{}", stderr(&again));
    // A log simulate did not write (no truth file beside it: a recording, a survey, a CSV log)
    // it never replaces, --overwrite or not.
    std::fs::remove_file(d.join("sim.truth.json")).unwrap();
    let csv = d.join("real.csv");
    std::fs::write(&csv, "t_s,b0x,b0y,b0z\n0.0,1,2,3\n").unwrap();
    for (path, kept) in [
        (&sim, std::fs::read(&sim).unwrap()),
        (&csv, std::fs::read(&csv).unwrap()),
    ] {
        let out = path.to_str().unwrap();
        fails_with(
            d,
            &[&short[..], &["--overwrite", "--out", out]].concat(),
            &[
                "is a log without a truth file beside it",
                "never overwrites a log",
            ],
        );
        assert_eq!(&std::fs::read(path).unwrap(), &kept, "{out} kept");
    }
    // Effects beyond what an instrument could do are refused: they wrote a log of nulls, or
    // negative baselines, with exit 0.
    for (option, value, words) in [
        (
            "--noise-nt",
            "1e308",
            "--noise-nt must be between 0 and 10000, got 1e308",
        ),
        (
            "--baseline-error-mm",
            "1e6",
            "--baseline-error-mm must be between 0 and 10",
        ),
        (
            "--ahrs-noise-deg",
            "720",
            "--ahrs-noise-deg must be between 0 and 90",
        ),
    ] {
        fails_with(
            d,
            &[&short[..], &[option, value, "--out", "odd.mcap"]].concat(),
            &[words],
        );
        assert!(!d.join("odd.mcap").exists());
    }
}

#[test]
fn a_csv_column_named_twice_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let twice = edited_csv(dir.path(), "twice.csv", 1, |l| l.replace("b1x", "b0x"));
    batch_fails(
        dir.path(),
        &twice,
        &repo("fixtures/ground.mcap"),
        &["twice.csv", "b0x"],
    );
}

/// Every attribute value of `doc` that could fetch something (`src`, `href`, any `url(...)`),
/// for the report's self-containedness.
fn references(doc: &roxmltree::Document) -> Vec<String> {
    let mut refs = Vec::new();
    for node in doc.descendants() {
        for a in node.attributes() {
            let name = a.name().to_ascii_lowercase();
            if name == "src" || name.ends_with("href") || a.value().contains("url(") {
                refs.push(format!("{name}={}", a.value()));
            }
        }
        if let Some(text) = node.text()
            && (text.contains("url(") || text.contains("@import"))
        {
            refs.push(text.chars().take(80).collect());
        }
    }
    refs
}

/// The cells of the rows of the table with `id`, as text.
fn table(doc: &roxmltree::Document, id: &str) -> Vec<Vec<String>> {
    let t = doc
        .descendants()
        .find(|n| n.attribute("id") == Some(id))
        .unwrap_or_else(|| panic!("no table {id}"));
    t.descendants()
        .filter(|n| n.has_tag_name("tbody"))
        .flat_map(|b| b.children().filter(|r| r.has_tag_name("tr")))
        .map(|r| {
            r.children()
                .filter(|c| c.has_tag_name("td"))
                .map(|c| {
                    c.descendants()
                        .filter(|d| d.is_text())
                        .filter_map(|d| d.text())
                        .collect::<String>()
                })
                .collect()
        })
        .collect()
}

/// The shown `cell` is `value` rounded to the cell's decimals.
fn shows_value(cell: &str, value: &serde_json::Value) -> bool {
    let (Ok(shown), Some(v)) = (cell.trim().parse::<f64>(), value.as_f64()) else {
        return false;
    };
    let decimals = cell.trim().split('.').nth(1).map_or(0, str::len) as i32;
    (shown - v).abs() <= 0.5 * 10f64.powi(-decimals) * (1.0 + 1e-9)
}

#[test]
fn the_report_is_one_self_contained_page_with_the_files_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = gradcal(
        d,
        &["--batch", "--out", "c.json", "--report", "report.html"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("wrote report.html"), "{}", stdout(&o));
    let file = CoefficientFile::read(&d.join("c.json")).unwrap();
    let q = file.quality.as_ref().unwrap();
    let page = std::fs::read_to_string(d.join("report.html")).unwrap();
    assert!(page.len() < 1_000_000, "{} bytes", page.len());
    // Well-formed (as XML, which is stricter than HTML), nothing fetched, no script.
    let doc = roxmltree::Document::parse_with_options(
        &page,
        roxmltree::ParsingOptions {
            allow_dtd: true,
            ..Default::default()
        },
    )
    .expect("the page is well-formed");
    assert_eq!(references(&doc), Vec::<String>::new());
    for tag in ["script", "link", "img", "iframe", "object", "embed"] {
        assert!(
            !doc.descendants().any(|n| n.has_tag_name(tag)),
            "a <{tag}> in the report"
        );
    }
    assert!(page.contains("@media print") && page.contains("break-before:page"));
    assert!(page.contains(r#"name="viewport""#));
    // Table I is the file's quality: six components and C_T.
    let rows = table(&doc, "table-1");
    let components = q["stage1"]["components"].as_array().unwrap();
    assert_eq!(rows.len(), components.len() + 1);
    for (row, c) in rows.iter().zip(components) {
        assert_eq!(row[0], c["component"].as_str().unwrap());
        for (cell, key) in row[1..].iter().zip([
            "rms_before_nt_m",
            "rms_after_nt_m",
            "improvement_ratio",
            "noise_nt_m",
        ]) {
            assert!(shows_value(cell, &c[key]), "{key} {cell} vs {}", c[key]);
        }
    }
    let ct = rows.last().unwrap();
    assert_eq!(ct[0], "C_T");
    for (cell, key) in
        ct[1..]
            .iter()
            .zip(["rms_before_nt_m", "rms_after_nt_m", "improvement_ratio"])
    {
        assert!(
            shows_value(cell, &q["stage1"]["ct"][key]),
            "C_T {key} {cell}"
        );
    }
    // The p with their sigmas, the offset change, the inputs with their hashes, every setting.
    for (row, s) in table(&doc, "scales")
        .iter()
        .zip(q["stage2"]["scales"].as_array().unwrap())
    {
        assert!(shows_value(&row[1], &s["p"]) && shows_value(&row[2], &s["sigma"]));
    }
    assert_eq!(table(&doc, "offset-change").len(), 6);
    let inputs = file.inputs.as_ref().unwrap();
    for log in ["flight", "ground"] {
        assert!(page.contains(inputs[log]["sha256"].as_str().unwrap()));
    }
    let settings = table(&doc, "settings");
    for stage in ["stage1", "stage2"] {
        for key in inputs["settings"][stage].as_object().unwrap().keys() {
            assert!(
                settings.iter().any(|r| r[0] == stage && &r[1] == key),
                "setting {stage}.{key} missing"
            );
        }
    }
    // The figures: Fig. 3 before and after for six components, altitude, track, C_T over the
    // rotation, two coverage maps.
    let svgs = doc.descendants().filter(|n| n.has_tag_name("svg")).count();
    assert_eq!(svgs, 12 + 2 + 2 + 1);
    assert!(page.contains(&file.instrument.serial) && page.contains(&file.created_utc));
    for w in q["warnings"].as_array().unwrap() {
        assert!(page.contains(w.as_str().unwrap()), "warning {w} missing");
    }

    // The report never replaces the coefficient file, an input or a log.
    fails_with(
        d,
        &["--batch", "--out", "x.json", "--report", "x.json"],
        &["name the same file"],
    );
    // ... by any other name of it (the paths were compared as typed: c.json then held the HTML).
    std::fs::create_dir_all(d.join("sub")).unwrap();
    let absolute = d.join("x.json");
    for other in ["./x.json", "sub/../x.json", absolute.to_str().unwrap()] {
        fails_with(
            d,
            &["--batch", "--out", "x.json", "--report", other],
            &["name the same file"],
        );
        assert!(!d.join("x.json").exists(), "{other}");
    }
    // ... nor the truth file --validate reads beside its log.
    let o = gradcal(d, &["simulate", "ground", "--seed", "3", "--out", "v.mcap"]);
    assert!(o.status.success());
    let truth_before = std::fs::read(d.join("v.truth.json")).unwrap();
    for option in ["--out", "--report"] {
        let mut args = vec!["--batch", "--validate", "v.mcap"];
        if option == "--out" {
            args.extend(["--out", "v.truth.json"]);
        } else {
            args.extend(["--out", "z.json", "--report", "v.truth.json"]);
        }
        fails_with(d, &args, &["also an input"]);
        assert_eq!(std::fs::read(d.join("v.truth.json")).unwrap(), truth_before);
    }
    std::fs::copy(repo("fixtures/ground.mcap"), d.join("g.mcap")).unwrap();
    fails_with(
        d,
        &["--batch", "--out", "y.json", "--report", "g.mcap"],
        &["never overwrites a log"],
    );
    fails_with(
        d,
        &[
            "--batch",
            "--stage1-only",
            "--flight",
            "g.mcap",
            "--report",
            "r.html",
        ],
        &["cannot be used with"],
    );
    // A folder that does not exist is found before the solve: nothing is written.
    fails_with(
        d,
        &[
            "--batch",
            "--out",
            "z.json",
            "--report",
            "no/such/folder/r.html",
        ],
        &["--report", "does not exist"],
    );
    assert!(!d.join("x.json").exists() && !d.join("y.json").exists());
    assert!(!d.join("z.json").exists());
}

#[test]
fn words_from_outside_cannot_drive_the_terminal() {
    // An instrument serial with a terminal's clear-screen command and a forged error line, in
    // a coefficient file: `apply` names it in its warning, written out, on one line.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = gradcal(d, &["--batch", "--out", "c.json"]);
    assert!(o.status.success());
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("c.json")).unwrap()).unwrap();
    json["instrument"]["serial"] = "EVIL\u{1b}[2J\u{1b}[H\nerror: forged".into();
    std::fs::write(d.join("evil.json"), json.to_string()).unwrap();
    let o = apply(
        d,
        &d.join("evil.json"),
        &repo("fixtures/ground.mcap"),
        &d.join("out.csv"),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains('\u{1b}'), "{err:?}");
    assert!(!err.lines().any(|l| l.starts_with("error:")), "{err:?}");
    assert!(
        err.lines()
            .any(|l| l.starts_with("warning:") && l.contains("EVIL\\u{1b}[2J")),
        "{err:?}"
    );
}

#[test]
fn a_full_disk_on_standard_output_or_error_is_said_not_a_panic() {
    let full = || {
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .expect("/dev/full on Linux")
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    support_run::with_fixtures(d);
    let run = |args: &[&str], stdout_full: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_gradcal"));
        c.args(args).current_dir(d);
        if stdout_full {
            c.stdout(Stdio::from(full())).stderr(Stdio::piped());
        } else {
            c.stdout(Stdio::piped()).stderr(Stdio::from(full()));
        }
        c.output().unwrap()
    };
    // --batch >/dev/full: the files are written, and standard error says the output was not.
    let o = run(&["--batch", "--out", "c.json", "--report", "r.html"], true);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        err.contains("standard output could not be written")
            && err.contains("c.json and r.html written"),
        "{err}"
    );
    assert!(d.join("c.json").exists() && d.join("r.html").exists());
    // validate >/dev/full: its table is its output, so that is an error.
    let o = gradcal(d, &["simulate", "ground", "--seed", "3", "--out", "v.mcap"]);
    assert!(o.status.success());
    let o = run(&["validate", "--coeffs", "c.json", "--log", "v.mcap"], true);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "{err}");
    assert!(errors[0].contains("standard output"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // apply 2>/dev/full: the warnings are lost, the corrected samples are not.
    let ground = repo("fixtures/ground.mcap");
    let o = run(
        &[
            "apply",
            "--coeffs",
            "c.json",
            "--in",
            ground.to_str().unwrap(),
            "--out",
            "a.csv",
        ],
        false,
    );
    assert_eq!(o.status.code(), Some(0));
    assert!(d.join("a.csv").exists());
}

#[test]
fn inputs_that_are_not_regular_files_are_refused_up_front() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = gradcal(d, &["--batch", "--out", "c.json"]);
    assert!(o.status.success());
    fifo_at(&d.join("fifo"));
    let ground = repo("fixtures/ground.mcap");
    let ground = ground.to_str().unwrap();
    // Each once never ended: /dev/zero read on forever, a pipe without a writer blocked the open.
    let cases: [&[&str]; 5] = [
        &[
            "apply",
            "--coeffs",
            "c.json",
            "--in",
            "/dev/zero",
            "--out",
            "a.csv",
        ],
        &[
            "apply", "--coeffs", "c.json", "--in", "fifo", "--out", "a.csv",
        ],
        &[
            "apply", "--coeffs", "fifo", "--in", ground, "--out", "a.csv",
        ],
        &[
            "--batch",
            "--flight",
            "/dev/urandom",
            "--ground",
            ground,
            "--out",
            "b.json",
        ],
        &[
            "--batch", "--flight", ground, "--ground", "fifo", "--out", "b.json",
        ],
    ];
    for args in cases {
        let o = support_run::gradcal_within(d, args, 30, |_| {});
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("not a regular file"), "{args:?}: {err}");
        assert!(!d.join("a.csv").exists() && !d.join("b.json").exists());
    }
}

#[test]
fn an_existing_file_gradcal_did_not_write_is_kept_unless_overwrite_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ground = repo("fixtures/ground.mcap");
    let ground = ground.to_str().unwrap();
    std::fs::write(d.join("notes.txt"), "the operator's notes\n").unwrap();
    // Logs the importer reads, with a quoted header and with a first column name of 5 KiB:
    // they were not known as logs, and apply --out replaced them.
    let quoted = "\"t_s\",\"b0x\",\"b0y\",\"b0z\"\n0.0,1,2,3\n";
    std::fs::write(d.join("quoted.csv"), quoted).unwrap();
    let long = format!("{},t_s,b0x\n1,0.0,1\n", "x".repeat(5000));
    std::fs::write(d.join("long.csv"), &long).unwrap();
    fails_with(
        d,
        &["--batch", "--out", "notes.txt"],
        &[
            "notes.txt exists and is not a coefficient file gradcal wrote",
            "--overwrite",
        ],
    );
    fails_with(
        d,
        &["--batch", "--out", "c.json", "--report", "notes.txt"],
        &["not a calibration report gradcal wrote"],
    );
    for (out, words) in [
        ("notes.txt", "not a file of corrected samples gradcal wrote"),
        ("quoted.csv", "is a log"),
        ("long.csv", "is a log"),
    ] {
        fails_with(
            d,
            &["apply", "--coeffs", "c.json", "--in", ground, "--out", out],
            &[words],
        );
    }
    assert_eq!(
        std::fs::read_to_string(d.join("notes.txt")).unwrap(),
        "the operator's notes\n"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("quoted.csv")).unwrap(),
        quoted
    );
    assert_eq!(std::fs::read_to_string(d.join("long.csv")).unwrap(), long);
    // What gradcal wrote it replaces (a second run), and with --overwrite anything but a log.
    for _ in 0..2 {
        let o = gradcal(d, &["--batch", "--out", "c.json", "--report", "r.html"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let o = gradcal(
            d,
            &[
                "apply", "--coeffs", "c.json", "--in", ground, "--out", "a.csv",
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = gradcal(d, &["--batch", "--out", "notes.txt", "--overwrite"]);
    assert!(o.status.success(), "{}", stderr(&o));
    fails_with(
        d,
        &[
            "apply",
            "--coeffs",
            "c.json",
            "--in",
            ground,
            "--out",
            "quoted.csv",
            "--overwrite",
        ],
        &["is a log"],
    );
}

#[test]
fn baselines_in_a_log_that_contradict_the_flight_or_the_file_are_warned_about() {
    // A ground log or a survey whose info says 1.0 m where the flight and the file say 0.1 m
    // passed without a word.
    let dir = tempfile::tempdir().unwrap();
    let mut ground = gradcal::log::import(&repo("fixtures/ground.mcap")).unwrap();
    ground.info.baseline_x_m = 1.0;
    let wide = dir.path().join("wide.mcap");
    gradcal::log::mcap::write(&wide, &ground, 40).unwrap();
    let out = dir.path().join("c.json");
    let o = gradcal(
        dir.path(),
        &[
            "--batch",
            "--flight",
            repo("fixtures/flight.mcap").to_str().unwrap(),
            "--ground",
            wide.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let said = "its instrument info gives baselines of 1.0000 m (x) and 0.1000 m (z) but the flight has 0.1000 m and 0.1000 m; the flight's are used";
    assert!(err.contains(said), "{err}");
    let file = CoefficientFile::read(&out).unwrap();
    let quality = serde_json::to_string(&file.quality).unwrap();
    assert!(
        quality.contains("1.0000 m (x)"),
        "the file's warnings say it too"
    );
    assert_eq!(file.baselines().x_m, 0.1);

    let o = gradcal(
        dir.path(),
        &[
            "apply",
            "--coeffs",
            out.to_str().unwrap(),
            "--in",
            wide.to_str().unwrap(),
            "--out",
            dir.path().join("g.csv").to_str().unwrap(),
        ],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains(
            "but the coefficient file has 0.1000 m and 0.1000 m; the coefficient file's are used"
        ),
        "{err}"
    );
    // The fixtures agree with each other: no such warning.
    let o = gradcal(
        dir.path(),
        &[
            "apply",
            "--coeffs",
            out.to_str().unwrap(),
            "--in",
            repo("fixtures/ground.mcap").to_str().unwrap(),
            "--out",
            dir.path().join("h.csv").to_str().unwrap(),
        ],
    );
    assert!(!stderr(&o).contains("baselines"), "{}", stderr(&o));
}

#[test]
fn a_refusal_with_logs_of_two_instruments_says_so_first() {
    // It said "the instrument changed between the flight and the ground" (or "record longer"),
    // and named the two serials only after a success.
    let dir = tempfile::tempdir().unwrap();
    let other = dir.path().join("other.mcap");
    let o = gradcal(
        dir.path(),
        &[
            "simulate",
            "ground",
            "--seed",
            "7",
            "--duration-s",
            "200",
            "--out",
            other.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let flight = repo("fixtures/flight.mcap");
    fails_with(
        dir.path(),
        &[
            "--batch",
            "--flight",
            flight.to_str().unwrap(),
            "--ground",
            other.to_str().unwrap(),
            "--out",
            dir.path().join("c.json").to_str().unwrap(),
        ],
        &[
            "error: no coefficient file written: the ground rotation is from another instrument than the flight (SIM-0007, not SIM-0001): the coefficients of one instrument do not fit another. The solve refused: ",
        ],
    );
}

#[test]
fn a_file_that_is_no_log_is_named_for_what_it_is() {
    // "cannot read a CSV header line (CSV parse error: ... invalid utf-8 ...)" for a damaged
    // .mcap; the parser's words are now the details after what happened.
    let dir = tempfile::tempdir().unwrap();
    let junk: Vec<u8> = (0..4000u32)
        .map(|i| (i * 7919 % 251) as u8 | 0x80)
        .collect();
    std::fs::write(dir.path().join("junk.mcap"), &junk).unwrap();
    std::fs::write(dir.path().join("junk.bin"), &junk).unwrap();
    for (name, words) in [
        (
            "junk.mcap",
            "junk.mcap: is named .mcap but does not begin as an MCAP file does (damaged at its start, or another kind of file) [details: cannot read a CSV header line: ",
        ),
        (
            "junk.bin",
            "junk.bin: is neither an MCAP log nor a CSV log (its first line is not text): another kind of file, or damaged [details: ",
        ),
    ] {
        let e = gradcal::log::import(&dir.path().join(name)).unwrap_err();
        assert!(
            gradcal::error::chain(&e).contains(words),
            "{}",
            gradcal::error::chain(&e)
        );
    }
}

/// The second round of hostile inputs (an independent probe's findings): each is one `error:`
/// line before any work, or a warning where the work is right but the user should know.
#[test]
fn a_truth_file_a_report_path_and_a_selection_that_cannot_be_are_said_before_the_work() {
    let (dir, coeffs) = calibrated_folder();
    let d = dir.path();
    let c = coeffs.to_str().unwrap();
    let g = repo("fixtures/ground.mcap");
    let g = g.to_str().unwrap();
    // A truth file that is a pipe (it would hang), one larger than any (/dev/zero took the
    // machine's memory), one of another format or without a floor.
    let fifo = fifo_at(&d.join("pipe.truth.json"));
    let validate = |truth: &Path| {
        [
            "validate",
            "--coeffs",
            c,
            "--log",
            g,
            "--truth",
            truth.to_str().unwrap(),
        ]
        .map(String::from)
    };
    fn run(args: &[String]) -> Vec<&str> {
        args.iter().map(String::as_str).collect()
    }
    fails_with(d, &run(&validate(&fifo)), &["not a regular file"]);
    let big = d.join("big.truth.json");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(gradcal::sim::MAX_TRUTH_BYTES + 1)
        .unwrap();
    fails_with(d, &run(&validate(&big)), &["big.truth.json is over 96 MiB"]);
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(repo("fixtures/ground.truth.json")).unwrap())
            .unwrap();
    for (key, value, says) in [
        (
            "noise_floor_nt_m",
            serde_json::json!(-1.0),
            "its noise_floor_nt_m is -1",
        ),
        (
            "format",
            serde_json::json!("other.truth"),
            "its format is \"other.truth\"",
        ),
    ] {
        let mut t = truth.clone();
        t[key] = value;
        let p = d.join("edited.truth.json");
        std::fs::write(&p, t.to_string()).unwrap();
        fails_with(
            d,
            &run(&validate(&p)),
            &["not a truth file of gradcal's simulator", says],
        );
    }
    // A report that cannot be written is found before the solve, and no coefficient file is
    // left behind.
    fails_with(
        d,
        &["--batch", "--out", "r.json", "--report", "/proc/r.html"],
        &["cannot write --report /proc/r.html"],
    );
    assert!(!d.join("r.json").exists());
    // A selection without samples is said as one, not as the heads' temperatures.
    let e = fails_with(
        d,
        &["--batch", "--out", "s.json", "--min-alt-m", "5000"],
        &[],
    );
    assert!(
        e.contains("no usable flight samples in") && e.contains("(altitude >= 5000 m)"),
        "{e}"
    );
    // Temperatures left out by the option: the option is named, not the log blamed.
    let e = fails_with(d, &["--batch", "--out", "t.json", "--no-temperature"], &[]);
    assert!(
        e.contains("were left out (--no-temperature, or the app"),
        "{e}"
    );
    assert!(!e.contains("carries no head temperatures"), "{e}");
    // validate says what apply says of a survey outside the calibrated range.
    let hot = d.join("hot.mcap");
    let sim = gradcal(
        d,
        &[
            "simulate",
            "ground",
            "--seed",
            "1",
            "--duration-s",
            "30",
            "--head-temp-c",
            "60",
            "--head-env-c",
            "60",
            "--out",
            hot.to_str().unwrap(),
        ],
    );
    assert!(sim.status.success(), "{}", stderr(&sim));
    let o = gradcal(
        d,
        &["validate", "--coeffs", c, "--log", hot.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).lines().any(|l| l.starts_with("warning:")
            && l.contains("but the calibration saw")
            && l.contains("extrapolated")),
        "{}",
        stderr(&o)
    );
    // A temperature assumed for a file without temperature terms is said to change nothing.
    let mut v1: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&coeffs).unwrap()).unwrap();
    v1["version"] = 1.into();
    v1.as_object_mut().unwrap().remove("temperature");
    for (_, comp) in v1["components"].as_object_mut().unwrap() {
        for row in ["n", "m"] {
            let r = comp[row].as_object_mut().unwrap();
            r.remove("static_per_C");
            r.remove("offset_nT_per_C");
        }
    }
    let v1_path = d.join("v1.json");
    std::fs::write(&v1_path, v1.to_string()).unwrap();
    let o = apply_with(
        d,
        &v1_path,
        Path::new(g),
        &d.join("v1.csv"),
        &["--assume-temp-c", "-5"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("no temperature terms (version 1): --assume-temp-c changes nothing"),
        "{}",
        stderr(&o)
    );
    // The emulator's link path that holds a folder: the one error line, before it starts.
    let o = gradcal(d, &["emulate", "--link", d.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error:") && err.contains("exists and is not a link"),
        "{err}"
    );
}
