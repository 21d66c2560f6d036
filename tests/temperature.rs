//! Temperature (SPEC.md sections 2-4, METHOD.md's last section): the heads' temperatures read,
//! recorded and carried through; the coefficient file's version 2 fitted on instruments whose
//! heads do what real ones do and the solver does not model (each head at its own temperature,
//! changing between and within logs, a core that lags its sensor by minutes, curvature beyond
//! the linear terms), judged against the simulator's truth; and without temperatures, a refusal
//! that names the cause.

use std::path::Path;
use std::process::Output;
use std::time::Duration;

use gradcal::coefficients::CoefficientFile;
use gradcal::progress::{Cancel, Silent};
use gradcal::sim::{self, Kind, validate};
use gradcal::solve;
use gradcal::solve::joint::measured::MeasuredHead;

#[path = "support/mcap.rs"]
mod support_mcap;
use support_mcap::{flux, timed_mcap};
#[path = "support/csv.rs"]
mod support_csv;
#[path = "support/run.rs"]
mod support_run;
use support_run::{gradcal, record_from_emulator, stderr};

/// The one `error:` line of a command that must fail, and no panic.
fn one_error(o: &Output) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(errors.len(), 1, "one error line expected: {err}");
    errors[0].to_string()
}

/// `--batch` on `flight` and `ground` in `dir` is refused with one error line naming every
/// needle, and writes no file.
/// The refusal's one line, which has every one of `needles`.
fn refused(dir: &Path, flight: &str, ground: &str, needles: &[&str]) -> String {
    let o = gradcal(
        dir,
        &[
            "--batch", "--flight", flight, "--ground", ground, "--out", "c.json",
        ],
    );
    let e = one_error(&o);
    for needle in needles {
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
    }
    assert!(!dir.join("c.json").exists(), "a refusal writes no file");
    e
}

/// A folder with the fixtures' coefficient file, `c.json` (version 2), written by `--batch`.
fn calibrated_fixtures() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let o = gradcal(dir.path(), &["--batch", "--out", "c.json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    dir
}

/// `simulate` options of an instrument whose heads' temperatures change nothing.
const WITHOUT_TEMPERATURE_EFFECTS: [&str; 8] = [
    "--temp-scale-ppm",
    "0",
    "--temp-offset-nt",
    "0",
    "--temp-quadratic-ppm",
    "0",
    "--temp-quadratic-offset-nt",
    "0",
];

fn simulate(dir: &Path, kind: &str, seed: &str, out: &str, more: &[&str]) {
    let mut args = vec!["simulate", kind, "--seed", seed, "--out", out];
    args.extend_from_slice(more);
    let o = gradcal(dir, &args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

#[test]
fn without_head_temperatures_a_temperature_change_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The usual day (a flight cooling at altitude) from an instrument without head sensors: the
    // flight's own residual drifts with the heads, and the refusal says so.
    simulate(d, "flight", "2", "f.mcap", &["--no-temperature-log"]);
    simulate(d, "ground", "2", "g.mcap", &["--no-temperature-log"]);
    refused(
        d,
        "f.mcap",
        "g.mcap",
        &["slowly", "head temperatures", "SPEC.md section 2"],
    );
    // Each log at one temperature, the ground 25 degrees warmer than the flight: nothing drifts
    // within a log, but the instrument the ground saw is not the flight's.
    simulate(
        d,
        "flight",
        "2",
        "fi.mcap",
        &[
            "--no-temperature-log",
            "--head-temp-c",
            "0",
            "--head-env-c",
            "0",
        ],
    );
    simulate(
        d,
        "ground",
        "2",
        "gi.mcap",
        &[
            "--no-temperature-log",
            "--head-temp-c",
            "25",
            "--head-env-c",
            "25",
        ],
    );
    refused(
        d,
        "fi.mcap",
        "gi.mcap",
        &[
            "instrument changed between the flight and the ground",
            "a temperature difference does this",
            "these logs carry no head temperatures: log them",
        ],
    );
    // Instruments whose flight alone fits near its noise and whose change between the logs
    // stays under the refusal's sigmas only because fitting both logs at once is so bad (the
    // misfit inflates them). Seed 16: one set of coefficients leaves the flight at 12x its
    // noise and the ground at 59x (the refusal names the ground, where gyz moved most); it
    // once got a file, 27x the floor in the survey. Seed 7: the ground at 34x, the rows 3
    // sigma apart, while its own row would bring it down; an independent simulator's
    // instrument like it got a file 15-54x the floor in the survey.
    for (seed, misfit) in [
        ("16", "one set of coefficients for both leaves the"),
        (
            "7",
            "one set of coefficients for both leaves the ground rotation at",
        ),
    ] {
        let (f, g) = (format!("f{seed}.mcap"), format!("g{seed}.mcap"));
        simulate(d, "flight", seed, &f, &["--no-temperature-log"]);
        simulate(d, "ground", seed, &g, &["--no-temperature-log"]);
        let needles = [
            "instrument changed between the flight and the ground",
            misfit,
            "a temperature difference does this",
        ];
        refused(d, &f, &g, &needles);
    }
}

#[test]
fn temperatures_in_one_log_only_are_refused_naming_the_log_without_them() {
    // One set of terms must describe both logs, so one log's temperatures alone are not used:
    // the flight's drift with the heads is then the refusal, and it names the log that lacks
    // them (once it was stage 2's "record longer ... through more orientations", the flight's
    // coefficients having terms the ground could not be corrected with).
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    simulate(d, "flight", "2", "f.mcap", &[]);
    simulate(d, "ground", "2", "g.mcap", &[]);
    simulate(d, "flight", "2", "fn.mcap", &["--no-temperature-log"]);
    simulate(d, "ground", "2", "gn.mcap", &["--no-temperature-log"]);
    for (flight, ground, words) in [
        (
            "f.mcap",
            "gn.mcap",
            "the ground rotation carries no head temperatures, so the flight's could not be used either",
        ),
        (
            "fn.mcap",
            "g.mcap",
            "the flight carries no head temperatures, so the ground rotation's could not be used either",
        ),
    ] {
        let e = refused(d, flight, ground, &[words, "SPEC.md section 2"]);
        assert!(!e.contains("orientations"), "{e}");
    }
}

#[test]
fn a_ground_its_model_cannot_fit_is_no_instrument_that_changed() {
    // A strong site (400 nT/m: the site model leaves 6-11 nT/m on the ground whatever the rows)
    // under a flight of small swings: the ground alone puts a static row 99 nT/m from the
    // flight's, 9 sigma, but its own row removes a few per cent of its misfit. Not refused; the
    // file holds the survey's site.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let still = WITHOUT_TEMPERATURE_EFFECTS;
    let mut flight = still.to_vec();
    flight.extend(["--motion-scale", "0.3"]);
    simulate(d, "flight", "2", "f.mcap", &flight);
    simulate(d, "ground", "2", "g.mcap", &still);
    let mut site = still.to_vec();
    site.extend([
        "--site",
        "102",
        "--trajectory-seed",
        "202",
        "--survey-conditions",
    ]);
    simulate(d, "ground", "2", "site.mcap", &site);
    let o = gradcal(
        d,
        &[
            "--batch", "--flight", "f.mcap", "--ground", "g.mcap", "--out", "c.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = gradcal(d, &["validate", "--coeffs", "c.json", "--log", "site.mcap"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let ratios: Vec<f64> = out
        .split('(')
        .skip(1)
        .filter_map(|p| p.split_once("x)").and_then(|(v, _)| v.parse().ok()))
        .collect();
    assert_eq!(ratios.len(), 6, "{out}");
    assert!(ratios.iter().all(|&r| r < 1.3), "site x floor {ratios:?}");
}

/// A survey whose housekeeping falls silent for minutes mid-log: the samples without their
/// heads' temperatures get no value (SPEC 4) and are counted; the rest are corrected. Only a
/// log without any is refused (above).
#[test]
fn a_survey_whose_heads_fall_silent_for_minutes_is_corrected_around_the_silence() {
    let dir = calibrated_fixtures();
    let d = dir.path();
    // 20 minutes at 40 Hz: the streamed pieces' second, 410-819 s, lies in the silence, over
    // a minute from its last reading (a head silent that long is not waited for).
    simulate(
        d,
        "ground",
        "1",
        "s.mcap",
        &["--survey-conditions", "--duration-s", "1200"],
    );
    let mut log = gradcal::log::import(&d.join("s.mcap")).unwrap();
    let (quiet_from, quiet_to) = (300.0, 900.0);
    let t0 = log.t_s[0];
    log.temperature
        .as_mut()
        .expect("the survey logs its heads")
        .records
        .retain(|r| r.0 - t0 < quiet_from || r.0 - t0 > quiet_to);
    let csv = support_csv::log_as_csv(&log, d, "s.csv", |_, _| {});
    let o = gradcal(
        d,
        &[
            "apply",
            "--coeffs",
            "c.json",
            "--in",
            csv.to_str().unwrap(),
            "--out",
            "out.csv",
        ],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.lines()
            .any(|l| l.starts_with("warning:") && l.contains("have no temperature for some head")),
        "{err}"
    );
    let text = std::fs::read_to_string(d.join("out.csv")).unwrap();
    let t: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let t0 = log.t_s[0];
    assert!(
        t.iter().any(|&t| t - t0 < quiet_from - 10.0),
        "before the silence"
    );
    assert!(t.iter().any(|&t| t - t0 > quiet_to + 10.0), "after it");
    assert!(
        !t.iter()
            .any(|&t| t - t0 > quiet_from + 10.0 && t - t0 < quiet_to - 10.0),
        "no value within it"
    );
    // Housekeeping that begins only after the first piece read (16,384 samples): the same.
    let mut late = gradcal::log::import(&d.join("s.mcap")).unwrap();
    late.temperature
        .as_mut()
        .expect("the survey logs its heads")
        .records
        .retain(|r| r.0 - t0 > 500.0);
    let csv = support_csv::log_as_csv(&late, d, "late.csv", |_, _| {});
    let apply = |input: &str, more: &[&str]| {
        let mut args = vec![
            "apply", "--coeffs", "c.json", "--in", input, "--out", "o.csv",
        ];
        args.extend_from_slice(more);
        args.push("--overwrite");
        gradcal(d, &args)
    };
    let o = apply(csv.to_str().unwrap(), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("have no temperature for some head"),
        "{}",
        stderr(&o)
    );
    // An assumed temperature on a log with its own: said, with how many samples it replaces.
    let o = apply("s.mcap", &["--assume-temp-c", "11"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.lines().any(|l| l.starts_with("warning:")
            && l.contains(
                "heads' own temperatures (of some heads or all) at 48000 of its 48000 samples"
            )
            && l.contains("--assume-temp-c")),
        "{err}"
    );
}

#[test]
fn a_version_2_file_takes_the_surveys_head_temperatures_or_an_assumed_one() {
    let dir = calibrated_fixtures();
    let d = dir.path();
    let file = CoefficientFile::read(&d.join("c.json")).unwrap();
    let t = file
        .temperature
        .as_ref()
        .expect("the fixtures give version 2");
    assert_eq!(file.version, 2);
    assert!(
        t.calibrated_c[0] < 5.0 && t.calibrated_c[1] > 20.0,
        "a cold flight and a warm ground: {:?}",
        t.calibrated_c
    );
    // A survey from an instrument without head sensors: one error naming the way out.
    simulate(
        d,
        "ground",
        "1",
        "s.mcap",
        &["--survey-conditions", "--no-temperature-log"],
    );
    let apply = |more: &[&str]| {
        let mut args = vec![
            "apply", "--coeffs", "c.json", "--in", "s.mcap", "--out", "s.csv",
        ];
        args.extend_from_slice(more);
        gradcal(d, &args)
    };
    let e = one_error(&apply(&[]));
    for needle in ["version 2", "/gradiometer/temperature", "--assume-temp-c"] {
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
    }
    assert!(!d.join("s.csv").exists(), "nothing written");
    let e = one_error(&apply(&["--assume-temp-c", "900"]));
    assert!(e.contains("--assume-temp-c must be a temperature"), "{e}");
    // Readings that reach no sample (a housekeeping clock far from the samples'), and readings
    // of one head only: each refused for what it is.
    let (survey, _) = sim::simulate(&sim::Settings {
        duration_s: 60.0,
        ..sim::Settings::new(Kind::Ground, 1)
    });
    type Record = (f64, [f64; 4]);
    // The survey edited, written as `name` and applied: refused, with one error line.
    let refused = |name: &str, edit: &dyn Fn(&mut gradcal::log::Log)| {
        let mut log = survey.clone();
        edit(&mut log);
        gradcal::log::mcap::write(&d.join(name), &log, 8).unwrap();
        let o = gradcal(
            d,
            &[
                "apply", "--coeffs", "c.json", "--in", name, "--out", "e.csv",
            ],
        );
        assert!(!d.join("e.csv").exists(), "nothing written");
        one_error(&o)
    };
    let edited = |name: &str, edit: &dyn Fn(&mut Record)| {
        refused(name, &|log| {
            log.temperature
                .as_mut()
                .unwrap()
                .records
                .iter_mut()
                .for_each(edit)
        })
    };
    let e = edited("far.mcap", &|r| r.0 += 1e5);
    assert!(
        e.contains("has no head temperature reading within 5 s of a fluxgate sample")
            && e.contains("--assume-temp-c"),
        "{e}"
    );
    let e = edited("one.mcap", &|r| {
        r.1 = [r.1[0], f64::NAN, f64::NAN, f64::NAN]
    });
    assert!(
        e.contains("at every sample some head has no temperature")
            && e.contains("each component needs both its heads'"),
        "{e}"
    );
    // Heads 1-3 read once, 30 s in, and the fluxgates there lose every fifth sample: the
    // samples with all four heads' temperatures make no run the filter can take. The error
    // blamed the runs alone ("its 1 continuous runs are all shorter than ...").
    let every_fifth_lost = |log: &mut gradcal::log::Log| {
        for (i, b) in log.b_nt.iter_mut().enumerate() {
            if i % 5 == 0 {
                *b = [[f64::NAN; 3]; 4];
            }
        }
    };
    let e = refused("apart.mcap", &|log| {
        let t0 = log.t_s[0];
        for (t, r) in &mut log.temperature.as_mut().unwrap().records {
            if (*t - t0 - 30.0).abs() > 0.5 {
                r[1..].iter_mut().for_each(|v| *v = f64::NAN);
            }
        }
        every_fifth_lost(log);
    });
    assert!(
        e.contains("of its 2400 samples some head has no temperature")
            && e.contains("and the others give no run as long as the derivative filter's"),
        "{e}"
    );
    // The same gaps with every head read throughout: the runs are the cause, and said.
    let e = refused("gappy.mcap", &every_fifth_lost);
    assert!(
        e.contains("continuous runs are all shorter than the derivative filter's")
            && !e.contains("--assume-temp-c"),
        "{e}"
    );
    let o = apply(&["--assume-temp-c", "11"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let e = one_error(&gradcal(
        d,
        &[
            "validate",
            "--coeffs",
            "c.json",
            "--log",
            "s.mcap",
            "--truth",
            "s.truth.json",
        ],
    ));
    assert!(e.contains("--assume-temp-c"), "{e}");
    // A survey far warmer than anything the calibration saw: applied, with a warning.
    simulate(
        d,
        "ground",
        "1",
        "hot.mcap",
        &[
            "--survey-conditions",
            "--head-temp-c",
            "45",
            "--head-env-c",
            "45",
        ],
    );
    let o = gradcal(
        d,
        &[
            "apply", "--coeffs", "c.json", "--in", "hot.mcap", "--out", "hot.csv",
        ],
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.lines()
            .any(|l| l.starts_with("warning:") && l.contains("extrapolated")),
        "{err}"
    );
}

#[test]
fn head_temperatures_are_read_per_head_and_a_bad_reading_is_none() {
    let dir = tempfile::tempdir().unwrap();
    let t0 = 1_000_000_000u64;
    let mut messages: Vec<(u64, &str, String)> = (0..80)
        .map(|k| {
            let (topic, body) = flux(k, "1.5");
            (t0 + k as u64 * 25_000_000, topic, body)
        })
        .collect();
    let temp = "/gradiometer/temperature";
    // Head 0 from 10 to 11 over a second; head 1 without a sensor; head 2's sensor broken
    // (900 is no temperature); head 3 read once only.
    messages.push((t0, temp, r#"{"temp_C": [10, null, 900, 12]}"#.into()));
    messages.push((
        t0 + 1_000_000_000,
        temp,
        r#"{"temp_C": [11, null, 900, null]}"#.into(),
    ));
    messages.sort_by_key(|m| m.0);
    let path = timed_mcap(dir.path(), "t.mcap", &messages);
    let log = gradcal::log::import(&path).unwrap();
    let t = log.temperature.as_ref().expect("temperatures read");
    assert_eq!(t.records.len(), 2);
    assert_eq!(t.at_sample.len(), 80);
    for (k, r) in t.at_sample.iter().enumerate() {
        let expected = 10.0 + (k as f64 * 0.025).min(1.0);
        assert!((r[0] - expected).abs() < 1e-9, "sample {k}: {r:?}");
        assert!(r[1].is_nan() && r[2].is_nan(), "sample {k}: {r:?}");
        assert_eq!(r[3], 12.0, "one reading holds within 5 s");
    }
    // A message that is not four temperatures is an error naming it.
    messages.push((t0 + 2_000_000_000, temp, r#"{"temp_C": [1, 2, 3]}"#.into()));
    let path = timed_mcap(dir.path(), "bad.mcap", &messages);
    let e = gradcal::log::import(&path).unwrap_err().to_string();
    assert!(e.contains("bad.mcap") && e.contains(temp), "{e}");

    // What the simulator writes comes back as it was.
    let (sim_log, _) = sim::simulate(&sim::Settings {
        duration_s: 60.0,
        ..sim::Settings::new(Kind::Ground, 4)
    });
    let path = dir.path().join("sim.mcap");
    gradcal::log::mcap::write(&path, &sim_log, 8).unwrap();
    let back = gradcal::log::import(&path).unwrap();
    let (a, b) = (sim_log.temperature.unwrap(), back.temperature.unwrap());
    assert_eq!(a.records.len(), b.records.len());
    assert!(a.records.len() >= 59, "about one record a second");
    for (x, y) in a.records.iter().zip(&b.records) {
        assert!((x.0 - y.0).abs() < 1e-9);
        assert_eq!(x.1, y.1);
    }
}

#[test]
fn the_recorder_keeps_the_heads_temperatures_the_instrument_sends() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r.mcap");
    let record = record_from_emulator(
        &["--seed", "3", "--speed", "4", "--duration-s", "30"],
        &out,
        &["--duration-s", "4"],
    );
    let said = String::from_utf8_lossy(&record.stdout).into_owned() + &stderr(&record);
    assert!(record.status.success(), "{said}");
    assert!(
        said.contains("heads "),
        "the summary names the heads: {said}"
    );
    std::thread::sleep(Duration::from_millis(100));
    let log = gradcal::log::import(&out).unwrap();
    let t = log
        .temperature
        .as_ref()
        .expect("the recording has temperatures");
    // Four seconds at four times the instrument's speed: a record per instrument second.
    assert!(t.records.len() >= 10, "{} records", t.records.len());
    // Each record is what the instrument measured at that sample (the emulator plays the
    // simulated ground log of the same seed from its start, its clock at 1 s there; the
    // recording begins where the connection did, what the port held before is not read).
    let (sim_log, _) = sim::simulate(&sim::Settings {
        duration_s: 600.0,
        ..sim::Settings::new(Kind::Ground, 3)
    });
    let sim_t = sim_log.temperature.unwrap();
    let t0 = sim_log.t_s[0];
    for (time, temps) in &t.records {
        let k = ((time - 1.0) * 40.0).round() as usize;
        assert!((sim_log.t_s[k] - t0 - (time - 1.0)).abs() < 1e-3);
        for head in 0..4 {
            let sent = sim_t.at_sample[k][head] as f32;
            assert!(
                (temps[head] - f64::from(sent)).abs() < 1e-4,
                "at {time} s head {head}: {temps:?} vs {sent}"
            );
        }
    }
}

/// A site the calibration never saw, as the survey sees it (in the bird, at the survey's
/// temperature), with its truth.
fn held_out_site(seed: u64) -> (gradcal::log::Log, sim::Truth) {
    held_out_site_of(sim::Settings::new(Kind::Ground, seed))
}

/// The held-out site of the instrument whose ground rotation `ground` simulates: other buried
/// sources, another rotation, as the survey sees it.
fn held_out_site_of(mut site: sim::Settings) -> (gradcal::log::Log, sim::Truth) {
    site.site = 100 + site.seed;
    site.trajectory_seed = 200 + site.seed;
    site.survey_conditions = true;
    sim::simulate(&site)
}

/// A 15-minute flight and a ground rotation of instrument `seed` as `settings` makes them
/// (both logging the heads' temperatures), solved; and the flight's truth.
fn calibrated_on(
    settings: &dyn Fn(Kind, u64) -> sim::Settings,
    seed: u64,
) -> (solve::Calibration, sim::Truth) {
    calibrated_with(settings, seed, &solve::Settings::default())
}

/// [`calibrated_on`] with the solver's settings `solve_settings`.
fn calibrated_with(
    settings: &dyn Fn(Kind, u64) -> sim::Settings,
    seed: u64,
    solve_settings: &solve::Settings,
) -> (solve::Calibration, sim::Truth) {
    let (flight, truth) = sim::simulate(&sim::Settings {
        duration_s: 900.0,
        ..settings(Kind::Flight, seed)
    });
    let (ground, _) = sim::simulate(&settings(Kind::Ground, seed));
    assert!(flight.temperature.is_some() && ground.temperature.is_some());
    let cal = solve::calibrate(
        &flight,
        &ground,
        solve_settings,
        &Silent,
        &Cancel::default(),
    )
    .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
    (cal, truth)
}

/// Each component of that site corrected by `file`, its error over the floor (printed).
fn site_ratios(file: &gradcal::coefficients::CoefficientFile, ground: sim::Settings) -> Vec<f64> {
    let (held_out, truth) = held_out_site_of(ground);
    let v = validate::validate(file, &held_out, &truth, None).unwrap();
    let ratios: Vec<f64> = v.components.iter().map(|c| c.ratio_to_floor).collect();
    println!("site {ratios:.2?} of the floor");
    ratios
}

/// Flight and ground rotation of instrument `seed` on the usual day, everything the simulator
/// does switched on, solved; and a held-out site as the survey sees it.
fn calibrate_usual_day(seed: u64) -> (solve::Calibration, sim::Truth, validate::Validation) {
    let (cal, flight_truth) = calibrated_on(&sim::Settings::new, seed);
    let (held_out, truth) = held_out_site(seed);
    let v = validate::validate(&cal.coefficients, &held_out, &truth, None).unwrap();
    (cal, flight_truth, v)
}

#[test]
fn temperature_terms_fitted_on_flight_and_ground_bring_the_survey_near_the_floor() {
    let seeds = [1u64, 4];
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = seeds
            .iter()
            .map(|&seed| scope.spawn(move || (seed, calibrate_usual_day(seed))))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut z = Vec::new();
    for (seed, (cal, truth, v)) in &results {
        let file = &cal.coefficients;
        assert_eq!(file.version, 2, "seed {seed}");
        // Cores 150 s behind: a lag within the search, and no word of the longest.
        assert!(
            !cal.quality
                .joint
                .warnings
                .iter()
                .any(|w| matches!(w, solve::Warning::LongestLag { .. })),
            "seed {seed}"
        );
        let report = cal
            .quality
            .joint
            .temperature
            .as_ref()
            .expect("temperature terms");
        let ratios: Vec<f64> = v.components.iter().map(|c| c.ratio_to_floor).collect();
        println!(
            "seed {seed}: site {ratios:.2?} of the floor; lags {:.0?} s (true {:.0?})",
            report.core_lag_s,
            truth
                .thermal
                .iter()
                .map(|h| h.core_lag_s)
                .collect::<Vec<_>>()
        );
        // Issue 18's target is 1.5 times the floor; the median is there, the worst component
        // of an instrument not yet (docs/ACCURACY.md's accuracy table has the figures).
        let mut sorted = ratios.clone();
        sorted.sort_by(f64::total_cmp);
        assert!(
            sorted[2] <= 2.0 && sorted[5] <= 6.0,
            "seed {seed}: the survey stays within a few times the floor: {ratios:?}"
        );
        // The same static terms without the temperature terms: the heads' few degrees from the
        // file's reference, and their cores lagging, are what the terms take out.
        let mut stripped = file.clone();
        stripped.version = 1;
        stripped.temperature = None;
        for c in gradcal::geometry::Component::ALL {
            let e = stripped.components.get_mut(c);
            for row in [&mut e.n, &mut e.m] {
                row.static_per_c = None;
                row.offset_nt_per_c = None;
            }
        }
        let (held_out, site_truth) = held_out_site(*seed);
        let without = validate::validate(&stripped, &held_out, &site_truth, None).unwrap();
        let worst = |v: &validate::Validation| {
            v.components
                .iter()
                .map(|c| c.ratio_to_floor)
                .fold(0.0, f64::max)
        };
        println!(
            "seed {seed}: without the terms {:.0} times the floor (reference {:.1} C)",
            worst(&without),
            report.reference_c
        );
        assert!(worst(&without) > 3.0 * worst(v), "seed {seed}");
        // What the fit's uncertainty leaves in the survey: given in the middle of the
        // calibrated range, per component, the split between a pair's heads a part of it.
        let at = report.survey_at_c.expect("the survey's sigmas are given");
        let [lo, hi] = report.calibrated_c;
        assert!((at - 0.5 * (lo + hi)).abs() < 1e-9, "seed {seed}: {at}");
        assert_eq!(report.head_difference_sd_c, Some(0.2));
        // The curvature between the logs' mean cores: in the middle of the calibrated range,
        // between them, it is never zero.
        let [t_f, t_g] = report.logs_mean_core_c.expect("both logs' cores");
        assert!(t_f < at && at < t_g, "seed {seed}: {t_f} {at} {t_g}");
        assert_eq!(report.curvature_nt_per_c2_sd, Some(0.0007));
        for c in &cal.quality.joint.components {
            let (total, split, curvature) = (
                c.survey_sigma_nt_m.expect("a survey sigma"),
                c.survey_split_sigma_nt_m.expect("its split"),
                c.survey_curvature_sigma_nt_m.expect("its curvature"),
            );
            assert!(
                total.is_finite()
                    && split > 0.0
                    && curvature > 0.0
                    && split.hypot(curvature) <= total * (1.0 + 1e-12)
                    && total < 50.0,
                "seed {seed} {}: {total} ({split}, {curvature})",
                c.component
            );
        }
        // Each head's terms against the truth, linearised at the file's reference temperature.
        for h in &report.heads {
            let th = &truth.thermal[h.head];
            let (a, b) = th.linear_at(
                report.reference_c,
                &truth.fluxgates[h.head].errors.offset_nt,
            );
            for axis in 0..3 {
                z.push((h.scale_per_c[axis] - a[axis]) / h.scale_per_c_sigma[axis]);
                z.push((h.offset_nt_per_c[axis] - b[axis]) / h.offset_nt_per_c_sigma[axis]);
            }
        }
    }
    let inside = z.iter().filter(|z| z.abs() <= 3.0).count();
    let rms = (z.iter().map(|z| z * z).sum::<f64>() / z.len() as f64).sqrt();
    println!(
        "{inside} of {} head terms within 3 sigma, rms error / sigma {rms:.2}",
        z.len()
    );
    assert!(
        inside as f64 >= 0.85 * z.len() as f64,
        "{inside} of {}: {z:.1?}",
        z.len()
    );
}

#[test]
fn heads_whose_temperature_does_not_show_get_no_terms_fitted_to_the_noise() {
    // The heads' temperatures logged and changing as usual, but fluxgates without any
    // temperature coefficient: terms fitted anyway would carry the noise degrees away to the
    // survey (seed 14 of the accuracy table: 2.0x the floor at the site instead of 1.2x).
    let settings = |kind, seed| {
        let mut s = sim::Settings::new(kind, seed);
        let t = &mut s.real.thermal;
        t.scale_ppm_per_c = 0.0;
        t.offset_nt_per_c = 0.0;
        t.scale_ppm_per_c2 = 0.0;
        t.offset_nt_per_c2 = 0.0;
        s
    };
    let seed = 14;
    let (cal, _) = calibrated_on(&settings, seed);
    let t = cal
        .quality
        .joint
        .temperature
        .as_ref()
        .expect("a temperature report");
    assert_eq!(t.terms_fitted, [false, false]);
    assert_eq!(cal.coefficients.version, 2, "the logs carry temperatures");
    for c in gradcal::geometry::Component::ALL {
        let e = cal.coefficients.components.get(c);
        assert_eq!(e.m.static_per_c, Some([0.0; 3]));
        assert_eq!(e.m.offset_nt_per_c, Some(0.0));
    }
    let ratios = site_ratios(&cal.coefficients, settings(Kind::Ground, seed));
    assert!(ratios.iter().all(|&r| r <= 1.3), "{ratios:?}");
}

#[test]
fn the_static_rows_and_offset_changes_sigmas_carry_what_curving_terms_leave() {
    // Heads whose scales and offsets curve with temperature by the datasheet's (the accuracy
    // table's "quadratic terms only"): SPEC 4's linear terms fitted between a cold flight and
    // a warm ground are the secant, so each static row's diagonal at the reference
    // temperature is off the curve there, and the ground's offset change takes what the
    // offsets curve between the logs. Before their sigmas carried it these seeds had rows
    // 5-13 sigma off and offset changes 4-5 sigma off.
    let settings = |kind, seed| {
        let mut s = sim::Settings::new(kind, seed);
        s.real = sim::RealWorld::none();
        s.real.thermal.scale_ppm_per_c2 = 0.01;
        s.real.thermal.offset_nt_per_c2 = 0.0005;
        s
    };
    let results: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = [1u64, 2]
            .iter()
            .map(|&seed| {
                scope.spawn(move || {
                    let (cal, flight) = calibrated_on(&settings, seed);
                    let (_, ground) = sim::simulate(&settings(Kind::Ground, seed));
                    (seed, cal, flight, ground)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut z = Vec::new();
    for (seed, cal, flight, ground) in &results {
        let t = cal.quality.joint.temperature.as_ref().expect("a report");
        // Cores that follow their sensors, curving terms: where the search ends at its
        // longest lag, the operator is told that curving terms look like one.
        let longest = cal
            .quality
            .joint
            .warnings
            .iter()
            .any(|w| matches!(w, solve::Warning::LongestLag { .. }));
        println!("seed {seed}: lag {:.0} s", t.core_lag_s[0]);
        assert_eq!(longest, t.core_lag_s[0] >= 300.0, "seed {seed}");
        // The truth's matrices at the reference temperature, each axis scaled by its curve.
        let at = |i: usize| {
            let s = flight.thermal[i].scale_change(t.reference_c);
            let m = &flight.fluxgates[i].matrix;
            nalgebra::Matrix3::from_fn(|r, c| m[r][c] * (1.0 + s[r]))
        };
        for c in &cal.quality.joint.components {
            let (n, m) = c.component.pair();
            let axis = c.component.field_axis();
            let row = at(n) * at(m).try_inverse().unwrap();
            let (e, sigma) = (c.m_static[axis] - row[(axis, axis)], c.m_static_sigma[axis]);
            println!("seed {seed} {}: row {e:+.2e} +- {sigma:.2e}", c.component);
            // Not wider than the secant's miss needs (about 1e-6 here).
            assert!(sigma < 2e-6, "seed {seed} {}: {sigma}", c.component);
            z.push(e / sigma);
        }
        let truth = ground.offset_change_since(flight);
        for (o, t) in cal.quality.offset_change.iter().zip(truth) {
            println!(
                "seed {seed} {}: change {:+.2} +- {:.2} nT/m, truth {t:+.2}",
                o.component, o.nt_m, o.sigma
            );
            // Nor the change's (about 2.5-2.9 nT/m for logs 16-17 degrees apart).
            assert!(o.sigma < 4.0, "seed {seed} {}: {}", o.component, o.sigma);
            z.push((o.nt_m - t) / o.sigma);
        }
    }
    let worst = z.iter().fold(0.0_f64, |a, z| a.max(z.abs()));
    assert!(worst <= 3.0, "worst {worst:.1} sigma: {z:.1?}");
}

#[test]
fn cores_that_follow_their_sensors_are_given_no_lag() {
    // Offsets that move with the heads' temperature, cores without a lag (the accuracy table's
    // "offset 0.1 nT/degC per axis"): by its residual alone the search took 84 s on this
    // instrument, which each log's start turns into a fit as good, and the offsets' terms came
    // out smaller by `1 + lag / tau` (the site 1.56x the floor in the median, 4.6x the worst).
    let settings = |kind, seed| {
        let mut s = sim::Settings::new(kind, seed);
        s.real = sim::RealWorld::none();
        s.real.thermal.offset_nt_per_c = 0.1;
        s
    };
    let seed = 2;
    let (cal, truth) = calibrated_on(&settings, seed);
    assert!(truth.thermal.iter().all(|h| h.core_lag_s == 0.0));
    let t = cal.quality.joint.temperature.as_ref().expect("a report");
    assert_eq!(t.core_lag_s, [0.0; 4]);
    let ratios = site_ratios(&cal.coefficients, settings(Kind::Ground, seed));
    assert!(ratios.iter().all(|&r| r <= 1.25), "{ratios:?}");
}

#[test]
fn cores_that_lag_alike_give_terms_that_hold_where_the_cores_temperature_is_what_is_read() {
    // Scale and offset terms, every core 150 s behind its sensor and nothing else (the
    // accuracy table's "cores 150 s behind, equal"). The lag was found (150 s) but each log's
    // start, chosen on a grid with the other log's where it stood, was 0.04 off the flight's:
    // a held-out site with its heads steady at 11 degrees (their cores at their sensors, so
    // SPEC 4's formula is exact) stayed at 1.37x the floor in gzz. The starts searched
    // together bring it to the floor.
    let settings = |kind, seed| {
        let mut s = sim::Settings::new(kind, seed);
        s.real = sim::RealWorld::none();
        s.real.thermal.scale_ppm_per_c = 10.0;
        s.real.thermal.offset_nt_per_c = 0.1;
        s.real.thermal.core_lag_s = 150.0;
        s
    };
    let seed = 1;
    let (cal, truth) = calibrated_on(&settings, seed);
    assert!(truth.thermal.iter().all(|h| h.core_lag_s == 150.0));
    let t = cal.quality.joint.temperature.as_ref().expect("a report");
    assert!((t.core_lag_s[0] - 150.0).abs() < 10.0, "{:?}", t.core_lag_s);
    let mut steady = settings(Kind::Ground, seed);
    steady.temperature = Some(sim::thermal::Profile {
        start_c: 11.0,
        environment_c: 11.0,
        time_constant_s: 1800.0,
    });
    let ratios = site_ratios(&cal.coefficients, steady.clone());
    assert!(ratios.iter().all(|&r| r <= 1.2), "{ratios:?}");
    // The same file at a site where the heads warm as a survey's do (a degree in half an hour),
    // its sensors reading the cores (which no real sensor does): the terms, the lag and the
    // starts hold while the heads warm too, and what a warming survey shows beyond this is
    // SPEC 4's formula taking the sensors' temperature (docs/METHOD.md).
    // (With the sensors as they are, the same site is at 1.31x in gzz: the warming is enough
    // for the cores' lag to show.)
    let usual = site_ratios(&cal.coefficients, settings(Kind::Ground, seed));
    assert!(usual.iter().any(|&r| r > 1.2), "{usual:?}");
    // ... which `validate` and `apply` tell, with what it costs; where the heads are steady,
    // nothing.
    let told = |site: sim::Settings| {
        let (held_out, truth) = held_out_site_of(site);
        let v = validate::validate(&cal.coefficients, &held_out, &truth, None).unwrap();
        v.warnings
            .iter()
            .any(|w| w.contains("warmed at up to") && w.contains("let the heads settle"))
    };
    assert!(told(settings(Kind::Ground, seed)));
    assert!(!told(steady.clone()));
    let mut warming = settings(Kind::Ground, seed);
    warming.real.thermal.sensors_read_cores = true;
    let ratios = site_ratios(&cal.coefficients, warming);
    assert!(ratios.iter().all(|&r| r <= 1.1), "{ratios:?}");
    // What the file says a survey costs per degree an hour of its heads' warming
    // (`survey_warming_nt_m_per_c_per_h`), times a held-out flight's own warming, is what the
    // sensors as they are add to it against the sensors reading the cores.
    let flight = |cores: bool| {
        let mut s = settings(Kind::Flight, seed);
        s.trajectory_seed = 1000 + seed;
        s.duration_s = 600.0;
        s.survey_conditions = true;
        s.real.thermal.sensors_read_cores = cores;
        s
    };
    // The same samples (the sensors' readings differ only), corrected as SPEC 4 says, at
    // altitude (the held-out flight climbs for 75 s and descends in its last 75 s).
    let corrector = gradcal::coefficients::apply::Corrector::new(&cal.coefficients).unwrap();
    let corrected = |cores: bool| {
        let (log, _) = sim::simulate(&flight(cores));
        let t0 = log.t_s[0];
        let keep = |i: usize| (100.0..500.0).contains(&(log.t_s[i] - t0));
        let c = corrector.correct(
            &log,
            gradcal::coefficients::apply::Temperatures::OfLog,
            Some(&keep),
        );
        let t = log.temperature.as_ref().unwrap();
        let within: Vec<_> = t
            .records
            .iter()
            .filter(|r| (100.0..500.0).contains(&(r.0 - t0)))
            .collect();
        let (first, last) = (within[0], within[within.len() - 1]);
        let rate = (last.1.iter().sum::<f64>() - first.1.iter().sum::<f64>())
            / 4.0
            / ((last.0 - first.0) / 3600.0);
        (c, rate)
    };
    let ((as_applied, rate), (read_through, _)) = (corrected(false), corrected(true));
    assert_eq!(as_applied.index, read_through.index);
    for (u, c) in cal.quality.joint.components.iter().enumerate() {
        let n = as_applied.g.len() as f64;
        let added = (as_applied
            .g
            .iter()
            .zip(&read_through.g)
            .map(|(a, b)| (a[u] - b[u]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let said = c.survey_warming_nt_m_per_c_per_h.expect("a figure") * rate;
        println!(
            "{:?}: added {added:.3} said {said:.3} nT/m at {rate:.2} degrees an hour",
            c.component
        );
        // (Said for a steady ramp: in the survey's exponential approach, and with each core
        // still settling from its start, the cores are a little further behind: 1.2x here.)
        assert!(
            added > 0.7 * said && added < 1.4 * said,
            "{:?}: added {added} said {said}",
            c.component
        );
    }
}

/// A head whose temperature is missing for minutes in the flight costs its pair those samples,
/// not the other pair's fit: each baseline's figures are over its own rows.
#[test]
fn a_head_silent_for_minutes_in_the_flight_costs_its_pair_those_samples_only() {
    let (mut flight, _) = sim::simulate(&sim::Settings::new(Kind::Flight, 2));
    let t0 = flight.t_s[0];
    let t = flight
        .temperature
        .as_mut()
        .expect("the simulator logs its heads");
    let mut records = t.records.clone();
    for r in records.iter_mut() {
        if (250.0..625.0).contains(&(r.0 - t0)) {
            r.1[2] = f64::NAN;
        }
    }
    *t = gradcal::log::HeadTemperatures::new(records, &flight.t_s);
    let s1 = solve::stage1::solve(&flight, &Default::default(), &Silent, &Cancel::default())
        .expect("stage 1 solves with head 2 silent for six minutes");
    for c in &s1.report.components {
        assert!(
            c.rms_after_nt_m < 1.5 * c.noise_nt_m,
            "{:?}: {} against a noise of {}",
            c.component,
            c.rms_after_nt_m,
            c.noise_nt_m
        );
    }
}

#[test]
fn head_readings_that_contradict_each_other_are_none_and_said() {
    // Every housekeeping record of the flight twice at its time, head 1's second reading
    // 50 degrees off: which is right is not known. Before, `--batch` wrote a file whose terms
    // took the flight for 57 degrees, 456 nT/m off in the survey, without a word.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    simulate(d, "ground", "1", "g.mcap", &[]);
    let (mut flight, _) = sim::simulate(&sim::Settings::new(Kind::Flight, 1));
    let t = flight
        .temperature
        .as_mut()
        .expect("the simulator logs its heads");
    let records: Vec<(f64, [f64; 4])> = t
        .records
        .iter()
        .flat_map(|&(time, r)| {
            let mut off = r;
            off[1] += 50.0;
            [(time, r), (time, off)]
        })
        .collect();
    // As logged (the import's own rules are what is tested).
    t.records = records;
    gradcal::log::mcap::write(&d.join("f.mcap"), &flight, 10).unwrap();
    let o = gradcal(
        d,
        &[
            "--batch", "--flight", "f.mcap", "--ground", "g.mcap", "--out", "c.json",
        ],
    );
    let err = stderr(&o);
    assert!(
        err.contains("times a head's temperature readings in the same 0.25 s contradict each other (by up to 50.0 degrees)"),
        "{err}"
    );
    one_error(&o);
    assert!(
        err.contains("not one of its") && err.contains("head 1 at 0"),
        "{err}"
    );
    assert!(
        !d.join("c.json").exists(),
        "no file from contradicted readings"
    );
}

#[test]
fn a_step_in_the_heads_temperatures_within_a_log_is_said() {
    // The ground rotation's heads 8 degrees warmer from its middle on, as an emulator's replay
    // jumps back to its start or two recordings joined would give: no head's housing moves so
    // fast, and the cores' lag fitted across it was 0 s, 4x worse, without a word (stop 44).
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    simulate(d, "flight", "1", "f.mcap", &[]);
    let (mut ground, _) = sim::simulate(&sim::Settings::new(Kind::Ground, 1));
    let mid = 0.5 * (ground.t_s[0] + ground.t_s[ground.t_s.len() - 1]);
    let t = ground
        .temperature
        .as_mut()
        .expect("the simulator logs its heads");
    for (time, r) in &mut t.records {
        if *time >= mid {
            r.iter_mut().for_each(|v| *v += 8.0);
        }
    }
    gradcal::log::mcap::write(&d.join("g.mcap"), &ground, 10).unwrap();
    let o = gradcal(
        d,
        &[
            "--batch", "--flight", "f.mcap", "--ground", "g.mcap", "--out", "c.json",
        ],
    );
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    let said: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("warning:") && l.contains("steps from"))
        .collect();
    assert_eq!(said.len(), 1, "the ground's step once: {err}");
    let line = said[0];
    assert!(
        line.contains("g.mcap") && line.contains("(4 steps of over 3 degrees in all)"),
        "{line}"
    );
    // Said at the step (within the glitch window's half, where the readings beside it are
    // taken as glitches), and by how much.
    let at: f64 = line
        .split("at t = ")
        .nth(1)
        .and_then(|r| r.split(" s").next())
        .and_then(|v| v.parse().ok())
        .expect("the step's time");
    assert!((at - mid).abs() <= 16.0, "{at} against {mid}: {line}");
    let from_to: Vec<f64> = line
        .split("steps from ")
        .nth(1)
        .unwrap()
        .split(" degrees")
        .next()
        .unwrap()
        .split(" to ")
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (from_to[1] - from_to[0] - 8.0).abs() < 1.0,
        "{from_to:?}: {line}"
    );
    // The flight, whose heads cool by the simulator's course, has none.
    assert!(!err.contains("f.mcap: head"), "{err}");
    // The rotation's scales are then not determined, and the refusal names the step before
    // its own advice (more orientations, the AHRS), which would not mend it.
    if !o.status.success() {
        let e = one_error(&o);
        assert!(
            e.contains("g.mcap: head ")
                && e.contains("steps from")
                && e.contains("the solve refused, perhaps for that: "),
            "{e}"
        );
    }
}

/// Each head's terms error against the truth linearised at the file's reference, in units of
/// the datasheet's sd (15 ppm, 0.15 nT per degree), rms; and the share within 3 of their sigmas.
fn head_terms_error(cal: &solve::Calibration, truth: &sim::Truth) -> (f64, f64) {
    let report = cal
        .quality
        .joint
        .temperature
        .as_ref()
        .expect("temperature terms");
    let (mut sq, mut n, mut inside) = (0.0, 0, 0);
    for h in &report.heads {
        let (a, b) = truth.thermal[h.head].linear_at(
            report.reference_c,
            &truth.fluxgates[h.head].errors.offset_nt,
        );
        for axis in 0..3 {
            for (e, sigma, sd) in [
                (
                    h.scale_per_c[axis] - a[axis],
                    h.scale_per_c_sigma[axis],
                    15e-6,
                ),
                (
                    h.offset_nt_per_c[axis] - b[axis],
                    h.offset_nt_per_c_sigma[axis],
                    0.15,
                ),
            ] {
                sq += (e / sd).powi(2);
                n += 1;
                inside += usize::from(e.abs() <= 3.0 * sigma);
            }
        }
    }
    ((sq / n as f64).sqrt(), inside as f64 / n as f64)
}

#[test]
fn each_heads_terms_measured_in_a_chamber_hold_the_split_the_logs_hardly_see() {
    // Instrument 9: its x pair's z scale terms split between the heads as the logs cannot
    // tell (plain: +3.7 and +30 ppm per degree for a truth of -16.8 and +8.2), and its held-out
    // site is the table's worst.
    let seed = 9;
    let (plain, truth) = calibrated_on(&sim::Settings::new, seed);
    // A chamber's sheet: each axis's slope at 15 degrees (the middle of -10..40), off by
    // errors of 2 ppm and 0.02 nT per degree (a fixed draw), and each head's core lag (the
    // solver takes their differences about the lag it chooses) off by a few seconds.
    let draws = [
        0.6, -1.3, 0.2, 1.1, -0.4, -0.9, 1.6, 0.3, -0.7, 0.8, -1.5, 0.1,
    ];
    let measured: Vec<MeasuredHead> = (0..4)
        .map(|i| {
            let (a, b) = truth.thermal[i].linear_at(15.0, &truth.fluxgates[i].errors.offset_nt);
            let d = |k: usize| draws[(3 * i + k) % draws.len()];
            MeasuredHead {
                terms: gradcal::solve::joint::HeadTerms {
                    head: i,
                    scale_per_c: std::array::from_fn(|k| a[k] + 2e-6 * d(k)),
                    scale_per_c_sigma: [2e-6; 3],
                    offset_nt_per_c: std::array::from_fn(|k| b[k] + 0.02 * d(k + 1)),
                    offset_nt_per_c_sigma: [0.02; 3],
                },
                core_lag_s: Some(truth.thermal[i].core_lag_s + 2.0 * d(i + 2)),
            }
        })
        .collect();
    let mut settings = solve::Settings::default();
    settings.joint.measured_heads = Some(measured.clone());
    let (chamber, _) = calibrated_with(&sim::Settings::new, seed, &settings);
    let report = chamber.quality.joint.temperature.as_ref().unwrap();
    // The cores lag as the sheet's lags differ, about the lag the logs choose.
    let sheet: Vec<f64> = measured.iter().map(|m| m.core_lag_s.unwrap()).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    for (fitted, given) in report.core_lag_s.iter().zip(&sheet) {
        let (d_fit, d_given) = (fitted - mean(&report.core_lag_s), given - mean(&sheet));
        assert!(
            (d_fit - d_given).abs() < 1e-9,
            "{:?} {sheet:?}",
            report.core_lag_s
        );
    }
    assert!(report.core_lag_from_data);
    assert_eq!(report.terms_fitted, [true, true]);
    // The file says what it was given.
    let given =
        &chamber.coefficients.inputs.as_ref().unwrap()["settings"]["joint"]["measured_heads"];
    assert_eq!(given.as_array().map(Vec::len), Some(4), "{given}");
    let (plain_err, plain_inside) = head_terms_error(&plain, &truth);
    let (chamber_err, chamber_inside) = head_terms_error(&chamber, &truth);
    println!(
        "head terms' rms error / datasheet sd: {plain_err:.2} from the logs, {chamber_err:.2} with the chamber's; within 3 sigma {:.0} % and {:.0} %",
        100.0 * plain_inside,
        100.0 * chamber_inside
    );
    assert!(chamber_err < 0.4 * plain_err, "{chamber_err} {plain_err}");
    assert!(chamber_inside >= 0.95, "{chamber_inside}");
    // And the survey: the held-out site's worst component.
    let worst = |cal: &solve::Calibration| {
        site_ratios(&cal.coefficients, sim::Settings::new(Kind::Ground, seed))
            .into_iter()
            .fold(0.0, f64::max)
    };
    let (w_plain, w_chamber) = (worst(&plain), worst(&chamber));
    assert!(
        w_chamber < 0.7 * w_plain,
        "site {w_chamber} against {w_plain}"
    );
}

#[test]
fn a_head_terms_file_is_taken_recorded_and_refused_in_one_line_when_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The fixture instrument's own terms (its truth, at a chamber's 15 degrees), to 3 ppm and
    // 0.03 nT; and the same sheet with its signs reversed.
    let truth: sim::Truth = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/flight.truth.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let sheet = |sign: f64| {
        let heads: Vec<serde_json::Value> = (0..4)
            .map(|h| {
                let (a, b) = truth.thermal[h].linear_at(15.0, &truth.fluxgates[h].errors.offset_nt);
                serde_json::json!({
                    "head": h, "scale_per_C": a.map(|v| sign * v), "scale_per_C_sigma": [3e-6, 3e-6, 3e-6],
                    "offset_nT_per_C": b.map(|v| sign * v), "offset_nT_per_C_sigma": [0.03, 0.03, 0.03]
                })
            })
            .collect();
        serde_json::json!({"format": "gradcal.head-terms", "version": 1, "heads": heads})
    };
    let right = sheet(1.0);
    std::fs::write(d.join("heads.json"), right.to_string()).unwrap();
    std::fs::write(d.join("reversed.json"), sheet(-1.0).to_string()).unwrap();
    let o = gradcal(
        d,
        &[
            "--batch",
            "--head-terms",
            "heads.json",
            "--out",
            "c.json",
            "--report",
            "r.html",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("Priors: each head's terms as measured (--head-terms)"),
        "{out}"
    );
    // The report says so too, and shows the file's terms beside the fitted ones.
    let page = std::fs::read_to_string(d.join("r.html")).unwrap();
    assert!(page.contains("<p>Priors: each head&#39;s terms as measured"));
    assert_eq!(page.matches("(head-terms file)</td>").count(), 4);
    let file = CoefficientFile::read(&d.join("c.json")).unwrap();
    let given = &file.inputs.as_ref().unwrap()["settings"]["joint"]["measured_heads"];
    assert_eq!(given[2]["offset_nT_per_C_sigma"][1], 0.03, "{given}");
    // The sheet pulls the heads' terms towards it: nearer the truth than the datasheet's
    // range leaves them (their rms error in the datasheet's sds).
    let plain = calibrated_fixtures();
    let plain = CoefficientFile::read(&plain.path().join("c.json")).unwrap();
    let error = |f: &CoefficientFile| -> f64 {
        let t = &f.quality.as_ref().unwrap()["joint"]["temperature"];
        let reference = t["reference_C"].as_f64().unwrap();
        let mut sq = Vec::new();
        for h in t["heads"].as_array().unwrap() {
            let i = h["head"].as_u64().unwrap() as usize;
            let (a, b) =
                truth.thermal[i].linear_at(reference, &truth.fluxgates[i].errors.offset_nt);
            for k in 0..3 {
                sq.push(((h["scale_per_C"][k].as_f64().unwrap() - a[k]) / 15e-6).powi(2));
                sq.push(((h["offset_nT_per_C"][k].as_f64().unwrap() - b[k]) / 0.15).powi(2));
            }
        }
        (sq.iter().sum::<f64>() / sq.len() as f64).sqrt()
    };
    println!(
        "terms' rms error / datasheet sd: {:.2} with the sheet, {:.2} without",
        error(&file),
        error(&plain)
    );
    assert!(error(&file) < 0.5 * error(&plain));
    // A sheet of the narrowest sigmas comes back as it is: its means are on the exported
    // terms themselves; and its cores' lags, with --core-lag-s, lag as they differ about it.
    let mut narrow = right.clone();
    for (i, h) in narrow["heads"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .enumerate()
    {
        h["scale_per_C_sigma"] = serde_json::json!([1e-8, 1e-8, 1e-8]);
        h["offset_nT_per_C_sigma"] = serde_json::json!([1e-4, 1e-4, 1e-4]);
        h["core_lag_s"] = (140.0 + 4.0 * i as f64).into();
    }
    std::fs::write(d.join("narrow.json"), narrow.to_string()).unwrap();
    let o = gradcal(
        d,
        &[
            "--batch",
            "--head-terms",
            "narrow.json",
            "--core-lag-s",
            "150",
            "--out",
            "n.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let n = CoefficientFile::read(&d.join("n.json")).unwrap();
    let t = &n.quality.as_ref().unwrap()["joint"]["temperature"];
    for h in t["heads"].as_array().unwrap() {
        let given = &narrow["heads"][h["head"].as_u64().unwrap() as usize];
        for k in 0..3 {
            for (key, sigma) in [("scale_per_C", 1e-8), ("offset_nT_per_C", 1e-4)] {
                let (got, want) = (h[key][k].as_f64().unwrap(), given[key][k].as_f64().unwrap());
                assert!(
                    (got - want).abs() < 3.0 * sigma,
                    "{key}: {got} against {want}"
                );
            }
        }
    }
    let lags: Vec<f64> = t["core_lag_s"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(
        lags,
        [144.0, 148.0, 152.0, 156.0],
        "the sheet's 140-152 s moved to a mean of 150"
    );
    // A sheet the logs contradict (its signs reversed), a file that is not one, a head
    // missing, the output over it: one line each, nothing written.
    std::fs::write(d.join("three.json"), {
        let mut s = right.clone();
        s["heads"].as_array_mut().unwrap().pop();
        s.to_string()
    })
    .unwrap();
    std::fs::write(d.join("table.csv"), "t_s,b0x_nT\n0,1\n").unwrap();
    for (file, needle) in [
        (
            "reversed.json",
            "the logs say the file is not of these heads",
        ),
        (
            "fixtures/flight.mcap",
            "is over 1 MiB: a head-terms file is a few kB",
        ),
        ("table.csv", "is not a head-terms file"),
        ("three.json", "got heads [0, 1, 2]"),
        ("none.json", "cannot read the head-terms file none.json"),
    ] {
        let o = gradcal(d, &["--batch", "--head-terms", file, "--out", "x.json"]);
        let e = one_error(&o);
        assert!(e.contains(needle), "{e}");
        assert!(!d.join("x.json").exists());
    }
    let o = gradcal(
        d,
        &[
            "--batch",
            "--head-terms",
            "heads.json",
            "--out",
            "heads.json",
            "--overwrite",
        ],
    );
    assert!(one_error(&o).contains("is also an input"));
    assert_eq!(
        std::fs::read_to_string(d.join("heads.json")).unwrap(),
        right.to_string()
    );
}

#[test]
fn a_head_terms_file_the_logs_cannot_use_is_said_not_to_be_used() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // An instrument without head sensors (and without temperature effects, so that it
    // calibrates): the file's terms have no temperatures to go with.
    let mut quiet = WITHOUT_TEMPERATURE_EFFECTS.to_vec();
    quiet.push("--no-temperature-log");
    simulate(d, "flight", "3", "f.mcap", &quiet);
    simulate(d, "ground", "3", "g.mcap", &quiet);
    let head = |h: usize| {
        serde_json::json!({
            "head": h, "scale_per_C": [0.0, 0.0, 0.0], "scale_per_C_sigma": [3e-6, 3e-6, 3e-6],
            "offset_nT_per_C": [0.0, 0.0, 0.0], "offset_nT_per_C_sigma": [0.03, 0.03, 0.03]
        })
    };
    let sheet = serde_json::json!({
        "format": "gradcal.head-terms", "version": 1, "heads": (0..4).map(head).collect::<Vec<_>>()
    });
    std::fs::write(d.join("heads.json"), sheet.to_string()).unwrap();
    let o = gradcal(
        d,
        &[
            "--batch",
            "--flight",
            "f.mcap",
            "--ground",
            "g.mcap",
            "--head-terms",
            "heads.json",
            "--out",
            "c.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let said = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(said.contains("the head-terms file was not used"), "{said}");
    let file = CoefficientFile::read(&d.join("c.json")).unwrap();
    assert_eq!(file.version, 1);
}
