//! Survey-day scale: a log read piece by piece corrects exactly as the whole log does (MCAP and
//! CSV, with gaps, glitches and repeated times), `apply` on a 2 M-sample survey stays in bounded
//! memory, and its MCAP output reads back as the SPEC extension says.

use std::path::{Path, PathBuf};

use gradcal::coefficients::CoefficientFile;
use gradcal::coefficients::apply::{Corrector, Temperatures, survey_temperatures};
use gradcal::log::stream::{Piece, Reading, stream};

#[path = "support/csv.rs"]
mod support_csv;
#[path = "support/mcap.rs"]
mod support_mcap;
#[path = "support/memory.rs"]
mod support_memory;
#[path = "support/run.rs"]
mod support_run;
#[path = "support/survey.rs"]
mod support_survey;
#[path = "support/truth.rs"]
mod support_truth;
use support_run::{gradcal, gradcal_within, stderr};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// The coefficient file `--batch` makes of the fixtures (version 2: temperature terms).
fn fixture_coefficients(dir: &Path) -> PathBuf {
    let out = dir.join("c.json");
    let o = gradcal(dir, &["--batch", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// `gradcal apply` of `coeffs` to `input`, written to `out`.
fn apply_args<'a>(coeffs: &'a Path, input: &'a Path, out: &'a Path) -> [&'a str; 7] {
    let s = |p: &'a Path| p.to_str().expect("temporary paths are UTF-8");
    [
        "apply",
        "--coeffs",
        s(coeffs),
        "--in",
        s(input),
        "--out",
        s(out),
    ]
}

type Rows = Vec<(f64, [f64; 6])>;

fn bits(rows: &Rows) -> Vec<(u64, [u64; 6])> {
    rows.iter()
        .map(|(t, g)| (t.to_bits(), g.map(f64::to_bits)))
        .collect()
}

/// Every corrected sample of the whole log, and its warnings.
fn whole(file: &CoefficientFile, path: &Path) -> (Rows, Vec<String>) {
    let log = gradcal::log::import(path).unwrap();
    let corrector = Corrector::new(file).unwrap();
    // A log without head temperatures is corrected at an assumed one, in pieces as whole.
    let temps = match survey_temperatures(file, &log, None, "x", 0..log.t_s.len()) {
        Ok((t, _)) => t,
        Err(_) => Temperatures::Assumed(20.0),
    };
    let c = corrector.correct(&log, temps, None);
    (c.t_s.into_iter().zip(c.g).collect(), log.warnings)
}

/// The same, read in pieces of `piece` samples.
fn in_pieces(file: &CoefficientFile, path: &Path, piece: usize) -> (Rows, Vec<String>, usize) {
    let corrector = Corrector::new(file).unwrap();
    let (mut rows, mut pieces) = (Rows::new(), 0);
    let mut each = |p: Piece| {
        pieces += 1;
        let temps = match survey_temperatures(file, &p.log, None, "x", p.own.clone()) {
            Ok((t, _)) => t,
            Err(_) => Temperatures::Assumed(20.0),
        };
        let own = p.own.clone();
        let c = corrector.correct(&p.log, temps, Some(&move |i| own.contains(&i)));
        rows.extend(c.t_s.into_iter().zip(c.g));
        Ok(())
    };
    let reading = Reading {
        piece,
        ..Reading::new(corrector.stream_context())
    };
    let streamed = stream(path, &gradcal::progress::Silent, reading, &mut each).unwrap();
    (rows, streamed.warnings, pieces)
}

#[test]
fn a_log_read_in_pieces_corrects_exactly_as_the_whole_log_does() {
    let dir = tempfile::tempdir().unwrap();
    let coeffs = CoefficientFile::read(&fixture_coefficients(dir.path())).unwrap();
    let ground = gradcal::log::import(&repo("fixtures/ground.mcap")).unwrap();
    // The ground log as CSV with what a real one has: runs of samples without a reading, a
    // glitch, a stretch cut out (a gap in time) and a repeated time.
    let damaged = support_csv::log_as_csv(&ground, dir.path(), "damaged.csv", |i, b| {
        if (3000..3004).contains(&i) || (7000..7010).contains(&i) {
            *b = [[f64::NAN; 3]; 4];
        }
        if i == 5000 {
            b[2][1] = 1e5;
        }
    });
    let text = std::fs::read_to_string(&damaged).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines.drain(9000..9100);
    let repeated = lines[10_500].to_string();
    lines.insert(10_501, &repeated);
    let damaged_text = lines.join("\n") + "\n";
    std::fs::write(&damaged, damaged_text).unwrap();

    for path in [
        repo("fixtures/ground.mcap"),
        repo("fixtures/flight.mcap"),
        repo("fixtures/python/python_written.mcap"),
        damaged.clone(),
    ] {
        let (expected, warnings) = whole(&coeffs, &path);
        assert!(expected.len() > 1000, "{}", path.display());
        for piece in [997, 4096] {
            let (rows, streamed_warnings, pieces) = in_pieces(&coeffs, &path, piece);
            // Pieces about the size asked for (the fixtures' housekeeping never falls behind).
            assert!(
                pieces * piece * 4 >= rows.len(),
                "{} in {pieces} pieces",
                path.display()
            );
            assert_eq!(
                rows.len(),
                expected.len(),
                "{} in pieces of {piece}",
                path.display()
            );
            assert!(
                bits(&rows) == bits(&expected),
                "{} in pieces of {piece}: values differ",
                path.display()
            );
            assert_eq!(streamed_warnings, warnings, "{}", path.display());
        }
        if path == damaged {
            assert!(
                warnings.iter().any(|w| w.contains("a glitch")),
                "{warnings:?}"
            );
            assert!(
                warnings.iter().any(|w| w.contains("repeat the time")),
                "{warnings:?}"
            );
            assert!(
                warnings
                    .iter()
                    .any(|w| w.contains("in the fluxgate samples; derivatives")),
                "{warnings:?}"
            );
        }
    }
}

#[test]
fn steps_in_the_heads_temperatures_are_said_alike_whole_and_in_pieces() {
    let dir = tempfile::tempdir().unwrap();
    let coeffs = CoefficientFile::read(&fixture_coefficients(dir.path())).unwrap();
    let ground = gradcal::log::import(&repo("fixtures/ground.mcap")).unwrap();
    // The ground log with its heads' temperatures stepping, one step close to where pieces
    // of 997 samples are cut and one close to a cut of 4096 (a piece's records reach only a
    // reading past its samples: judged piece by piece, the readings after a step at a piece's
    // end were glitches against those before, and the step went unsaid).
    let mut stepped_log = ground.clone();
    let t0 = stepped_log.t_s[0];
    let rate = stepped_log.sample_rate_hz;
    for (t, r) in &mut stepped_log.temperature.as_mut().unwrap().records {
        let at = (*t - t0) * rate;
        let by = [990.0, 4093.0, 6000.0]
            .iter()
            .zip([5.0, 5.0, -12.0])
            .filter(|(s, _)| at >= **s)
            .map(|(_, d)| d)
            .sum::<f64>();
        r.iter_mut().for_each(|v| *v += by);
    }
    let stepped = dir.path().join("stepped.mcap");
    gradcal::log::mcap::write(&stepped, &stepped_log, 8).unwrap();

    let (_, warnings) = whole(&coeffs, &stepped);
    let said: Vec<&String> = warnings
        .iter()
        .filter(|w| w.contains("steps from"))
        .collect();
    assert_eq!(said.len(), 1, "{warnings:?}");
    // Three steps of each of the four heads.
    assert!(
        said[0].contains("(12 steps of over 3 degrees in all)"),
        "{}",
        said[0]
    );
    for piece in [997, 4096, 1500] {
        let (_, streamed_warnings, _) = in_pieces(&coeffs, &stepped, piece);
        assert_eq!(streamed_warnings, warnings, "in pieces of {piece}");
    }
}

#[test]
fn apply_writes_an_mcap_of_the_corrected_tensor_beside_the_inputs_other_topics() {
    let dir = tempfile::tempdir().unwrap();
    let coeffs = fixture_coefficients(dir.path());
    let input = repo("fixtures/ground.mcap");
    let (csv, mcap_out) = (dir.path().join("g.csv"), dir.path().join("g.mcap"));
    for out in [&csv, &mcap_out] {
        let o = gradcal(dir.path(), &apply_args(&coeffs, &input, out));
        assert!(o.status.success(), "{}", stderr(&o));
    }
    // The CSV's rows, to compare with the messages.
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<Vec<Option<f64>>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|c| c.parse().ok()).collect())
        .collect();
    let bytes = std::fs::read(&mcap_out).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("an indexed file");
    let (mut tensor, mut fluxgates, mut attitude, mut temperature) = (Vec::new(), 0, 0, 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/gradiometer/tensor" => {
                let schema = m.channel.schema.as_ref().expect("a schema");
                assert_eq!(schema.name, "gradcal.Tensor");
                assert_eq!(schema.encoding, "jsonschema");
                assert_eq!(m.channel.message_encoding, "json");
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                tensor.push((m.log_time, v));
            }
            "/gradiometer/fluxgates" => fluxgates += 1,
            "/ahrs/attitude" => attitude += 1,
            "/gradiometer/temperature" => temperature += 1,
            _ => {}
        }
    }
    // The other topics copied, message for message; the raw readings stay in the input.
    let input_bytes = std::fs::read(&input).unwrap();
    let (mut input_attitude, mut input_temperature) = (0, 0);
    for m in mcap::MessageStream::new(&input_bytes).unwrap() {
        match m.unwrap().channel.topic.as_str() {
            "/ahrs/attitude" => input_attitude += 1,
            "/gradiometer/temperature" => input_temperature += 1,
            _ => {}
        }
    }
    assert_eq!(fluxgates, 0);
    assert!(input_attitude > 1000 && input_temperature > 100);
    assert_eq!((attitude, temperature), (input_attitude, input_temperature));
    assert!(summary.channels.len() >= 5, "the input's topics copied");
    assert_eq!(tensor.len(), rows.len(), "one message per corrected sample");
    for ((t_ns, v), row) in tensor.iter().zip(&rows) {
        let t = row[0].unwrap();
        assert!(
            (*t_ns as f64 * 1e-9 - t).abs() < 1e-6,
            "time is the sample's"
        );
        for (k, name) in ["gxx", "gyx", "gzx", "gxz", "gyz", "gzz", "ct"]
            .iter()
            .enumerate()
        {
            let value = v[name].as_f64();
            match (value, row[k + 1]) {
                (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-6, "{name}: {a} vs {b}"),
                (None, None) => {}
                other => panic!("{name}: {other:?}"),
            }
        }
    }
    // Its own output may be replaced.
    let again = gradcal(dir.path(), &apply_args(&coeffs, &input, &mcap_out));
    assert!(again.status.success(), "{}", stderr(&again));
}

#[test]
fn a_2m_sample_survey_goes_through_apply_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    let coeffs = fixture_coefficients(dir.path());
    let survey = dir.path().join("survey.mcap");
    const SAMPLES: usize = 2_000_000;
    support_survey::write_survey(&survey, SAMPLES, 200.0);
    let out = dir.path().join("corrected.mcap");
    let mut peak_kb = 0;
    let o = gradcal_within(
        dir.path(),
        &apply_args(&coeffs, &survey, &out),
        900,
        |pid| peak_kb = peak_kb.max(support_memory::peak_kb_of(pid)),
    );
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let written: usize = err
        .lines()
        .find_map(|l| l.strip_prefix("wrote ")?.split(' ').next()?.parse().ok())
        .expect("the count of corrected samples");
    // One run, every sample but the filter's ends.
    assert!(written > SAMPLES - 10, "{written} of {SAMPLES}");
    let peak_mb = peak_kb / 1024;
    println!("apply on {SAMPLES} samples: peak {peak_mb} MB");
    assert!(peak_mb > 0 && peak_mb < 256, "peak {peak_mb} MB");

    // Ctrl-C half way leaves nothing: no output, no temporary file beside it.
    let stopped = dir.path().join("stopped.mcap");
    let mut interrupted = false;
    let start = std::time::Instant::now();
    let o = gradcal_within(
        dir.path(),
        &apply_args(&coeffs, &survey, &stopped),
        900,
        |pid| {
            if !interrupted && start.elapsed() > std::time::Duration::from_millis(1500) {
                interrupted = true;
                let _ = std::process::Command::new("kill")
                    .args(["-INT", &pid.to_string()])
                    .status();
            }
        },
    );
    let err = stderr(&o);
    assert!(interrupted, "apply ended before it could be interrupted");
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("stopped"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_log_past_the_solvers_budget_keeps_runs_as_logged_evenly_over_it() {
    use gradcal::log::bounded::import_bounded;
    let path = repo("fixtures/flight.mcap");
    let whole = gradcal::log::import(&path).unwrap();
    let n = whole.t_s.len();
    let progress = gradcal::progress::Silent;
    // Within the budget: the whole log, to the bit.
    let (same, thinning) = import_bounded(&path, &progress, n).unwrap();
    assert!(thinning.is_none());
    assert_eq!(bits_of(&same), bits_of(&whole));
    assert_eq!(same.sha256, whole.sha256);
    assert_eq!(same.warnings, whole.warnings);
    // A CSV log's rows are counted (its lines) as an MCAP summary counts its samples: within
    // the budget it is the whole import, past it one run in the fewest that fit.
    let dir = tempfile::tempdir().unwrap();
    let csv = support_csv::log_as_csv(&whole, dir.path(), "flight.csv", |_, _| {});
    let whole_csv = gradcal::log::import(&csv).unwrap();
    let (same, thinning) = import_bounded(&csv, &progress, n).unwrap();
    assert!(thinning.is_none());
    assert_eq!(bits_of(&same), bits_of(&whole_csv));
    assert_eq!(same.warnings, whole_csv.warnings);
    // An MCAP log without a summary counts its samples nowhere: the thinning pass keeps every
    // run, and then the whole import is what comes out.
    let bare = dir.path().join("flight-without-summary.mcap");
    support_mcap::without_summary(&path, &bare);
    let whole_bare = gradcal::log::import(&bare).unwrap();
    assert_eq!(bits_of(&whole_bare), bits_of(&whole));
    let (same, thinning) = import_bounded(&bare, &progress, n).unwrap();
    assert!(thinning.is_none());
    assert_eq!(bits_of(&same), bits_of(&whole_bare));
    assert_eq!(same.warnings, whole_bare.warnings);
    // 36 runs in 12 runs' room (and some to spare: a piece may own a few samples more): one
    // in 3 where the samples are counted, one in 4 (1, 2, 4) where they are found as the log
    // goes, which kept little more than half the budget.
    let room = 12 * gradcal::log::bounded::RUN_SAMPLES + 512;
    for (log, one_in) in [(&path, 3), (&csv, 3), (&bare, 4)] {
        let (thin, thinning) = import_bounded(log, &progress, room).unwrap();
        let thinning = thinning.expect("thinned");
        assert_eq!(thinning.one_run_in, one_in, "{}", log.display());
        assert_eq!((thinning.samples, thinning.kept), (n, thin.t_s.len()));
        assert!(thinning.kept <= room, "{thinning:?}");
        assert!(
            !thin
                .warnings
                .iter()
                .any(|w| w.contains("its summary counts")),
            "{:?}",
            thin.warnings
        );
    }
    // Thinned to a third (one run in 4: counted, or as it goes, 1, 2, then 4, the reader
    // skimming the runs left out as it learns of them), each kept sample is still the whole
    // log's.
    thinned_as_logged(&csv, &whole_csv);
    thinned_as_logged(&path, &whole);
    thinned_as_logged(&bare, &whole_bare);
    // 200 Hz with a position fix every 20 samples: a piece waits for the fix after its last
    // sample, as it does for the heads' readings.
    let mut f = gradcal::sim::Settings::new(gradcal::sim::Kind::Flight, 3);
    (f.rate_hz, f.duration_s) = (200.0, 150.0);
    for logged in [true, false] {
        // Without housekeeping records, nothing else holds a piece's end back to a fix.
        f.real.thermal.logged = logged;
        let path = dir.path().join(format!("f200-{logged}.mcap"));
        gradcal::sim::write(&f, &path).unwrap();
        let whole = gradcal::log::import(&path).unwrap();
        thinned_as_logged(&path, &whole);
    }
    // Longer than is imported whole, within the budget: every piece, joined where they run on,
    // is the whole log.
    f.duration_s = 1.2 * gradcal::log::bounded::WHOLE_SAMPLES as f64 / f.rate_hz;
    let path = dir.path().join("f200-long.mcap");
    gradcal::sim::write(&f, &path).unwrap();
    let whole = gradcal::log::import(&path).unwrap();
    let (joined, thinning) = import_bounded(&path, &progress, whole.t_s.len()).unwrap();
    assert!(thinning.is_none());
    assert_eq!(joined.segments, whole.segments);
    assert_eq!(bits_of(&joined), bits_of(&whole));
    assert_eq!(joined.attitude_deg, whole.attitude_deg);
    assert_eq!(joined.position, whole.position);
    assert_eq!(joined.warnings, whole.warnings);
    assert_eq!(joined.sha256, whole.sha256);
}

/// A thinned log counts the glitches of the runs it keeps in the end, also where it is thinned
/// as it goes and the reader looked at some runs a later doubling left out: so many and no
/// more, the same every time, and their share of the samples looked at.
#[test]
fn a_thinned_log_counts_the_glitches_of_the_runs_it_keeps() {
    let whole = gradcal::log::import(&repo("fixtures/flight.mcap")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // Head 1 reads nothing at every 997th sample.
    let glitched = |i: usize| i % 997 == 500;
    let csv = support_csv::log_as_csv(&whole, dir.path(), "glitched.csv", |i, b| {
        if glitched(i) {
            b[1] = [0.0; 3];
        }
    });
    // The same without a count: an MCAP log without a summary, thinned as it goes.
    let mut edited = whole.clone();
    for (i, b) in edited.b_nt.iter_mut().enumerate() {
        if glitched(i) {
            b[1] = [0.0; 3];
        }
    }
    let summarised = dir.path().join("glitched.mcap");
    gradcal::log::mcap::write(&summarised, &edited, 10).unwrap();
    let bare = dir.path().join("glitched-without-summary.mcap");
    support_mcap::without_summary(&summarised, &bare);
    for log in [csv, bare] {
        glitches_of_the_kept_runs(&log, &whole, glitched);
    }
}

fn glitches_of_the_kept_runs(
    log: &Path,
    whole: &gradcal::log::Log,
    glitched: impl Fn(usize) -> bool,
) {
    use gradcal::log::bounded::import_bounded;
    let progress = gradcal::progress::Silent;
    let budget = whole.t_s.len() / 3;
    let (thin, thinning) = import_bounded(log, &progress, budget).unwrap();
    assert_eq!(thinning.map(|t| t.one_run_in), Some(4));
    let kept = (0..whole.t_s.len())
        .filter(|&i| glitched(i))
        .filter(|&i| {
            // (The CSV gives the times to the microsecond.)
            let t = whole.t_s[i];
            let j = thin.t_s.partition_point(|s| *s < t - 1e-5);
            thin.t_s.get(j).is_some_and(|s| (s - t).abs() < 1e-5)
        })
        .count();
    assert!(kept > 3, "{kept}");
    let words = thin
        .warnings
        .iter()
        .find(|w| w.contains("a glitch"))
        .expect("the glitches are said");
    assert!(
        words.contains(&format!("{kept} fluxgate samples hold")),
        "{kept}: {words}"
    );
    assert!(!words.contains("a fault"), "one in 997: {words}");
    let (again, _) = import_bounded(log, &progress, budget).unwrap();
    assert_eq!(again.warnings, thin.warnings);
}

/// `path` (whose whole import is `whole`) thinned to a third: one run of at most
/// [`RUN_SAMPLES`] in four, each sample as in the whole log.
fn thinned_as_logged(path: &Path, whole: &gradcal::log::Log) {
    use gradcal::log::bounded::{RUN_SAMPLES, import_bounded};
    let progress = gradcal::progress::Silent;
    let n = whole.t_s.len();
    let budget = n / 3;
    let (thin, thinning) = import_bounded(path, &progress, budget).unwrap();
    let thinning = thinning.expect("the log is thinned");
    assert_eq!(thinning.samples, n);
    assert_eq!(thinning.one_run_in, 4, "{thinning:?}");
    assert_eq!(thin.t_s.len(), thinning.kept);
    assert!(
        thinning.kept <= budget && thinning.kept > budget / 2,
        "{thinning:?}"
    );
    assert_eq!(thin.sha256, whole.sha256);
    assert!(
        thin.warnings
            .last()
            .unwrap()
            .contains("one run of 1024 consecutive samples in 4"),
        "{:?}",
        thin.warnings
    );
    // The first piece's rate, not the whole log's: the same to a part in 1e9.
    assert!((thin.sample_rate_hz / whole.sample_rate_hz - 1.0).abs() < 1e-9);
    assert_eq!(thin.info.serial, whole.info.serial);
    // Each kept sample is the whole log's at its time: readings, attitude, position and the
    // heads' temperatures; each segment lies within one of the whole log's.
    let at = |t: f64| whole.t_s.partition_point(|&s| s < t);
    let (wa, wp, wt) = (
        whole.attitude_deg.as_ref().unwrap(),
        whole.position.as_ref(),
        whole.temperature.as_ref(),
    );
    let (ta, tp, tt) = (
        thin.attitude_deg.as_ref().unwrap(),
        thin.position.as_ref(),
        thin.temperature.as_ref(),
    );
    assert_eq!(
        tt.map(|t| &t.records),
        wt.map(|t| &t.records),
        "every housekeeping record is kept"
    );
    let same_bits = |a: &[f64], b: &[f64]| {
        a.iter()
            .map(|v| v.to_bits())
            .eq(b.iter().map(|v| v.to_bits()))
    };
    let mut runs = 0;
    for seg in &thin.segments {
        assert!(seg.len() <= RUN_SAMPLES, "a run of {}", seg.len());
        let first = at(thin.t_s[seg.start]);
        assert!(
            whole
                .segments
                .iter()
                .any(|w| w.contains(&first) && w.contains(&(first + seg.len() - 1))),
            "a kept segment spans a gap of the whole log"
        );
        for i in seg.clone() {
            let j = first + (i - seg.start);
            assert_eq!(thin.t_s[i].to_bits(), whole.t_s[j].to_bits());
            assert_eq!(thin.b_nt[i], whole.b_nt[j]);
            assert_eq!(ta[i], wa[j]);
            assert_eq!(tp.map(|p| p[i]), wp.map(|p| p[j]));
            if let (Some(tt), Some(wt)) = (tt, wt) {
                assert!(same_bits(&tt.at_sample[i], &wt.at_sample[j]));
            }
        }
        // The runs start a whole number of pieces apart: one in four, from the first.
        if seg.start == 0 || thin.t_s[seg.start] - thin.t_s[seg.start - 1] > 1.0 {
            runs += 1;
        }
    }
    assert!(runs >= thinning.kept / RUN_SAMPLES / 2, "{runs} runs");
    // They lie over the whole log: the last within five runs of its end.
    let span = whole.t_s[n - 1] - whole.t_s[0];
    let kept_span = thin.t_s[thin.t_s.len() - 1] - thin.t_s[0];
    assert!(kept_span > span - 5.0 * 4.0 * RUN_SAMPLES as f64 / whole.sample_rate_hz);
}

#[test]
fn a_log_reads_the_same_to_the_bit_whatever_its_layout() {
    // Other writers cut chunks elsewhere and write a slow topic later (buffered): where the
    // reader's first piece ends follows the file's chunks and order (it waits for the heads'
    // temperatures), and nothing read may: the rate (the median step, which rounds to two
    // values about equally often at 600 s), the samples, the segments, the temperatures. (An
    // independent check saw 40.00000000003638 and 39.99999999985448 Hz from two writers' files
    // of one long log; these layouts do not reproduce it, and guard what they can.)
    let path = repo("fixtures/flight.mcap");
    let dir = tempfile::tempdir().unwrap();
    let read = |chunk_bytes: u64, late_s: f64| {
        let other = dir
            .path()
            .join(format!("flight-{chunk_bytes}-{late_s}.mcap"));
        let late = ("/gradiometer/temperature", late_s);
        support_mcap::rechunked(&path, &other, chunk_bytes, late, &|t| t + 600_000_000_000);
        [
            gradcal::log::import(&other).unwrap(),
            gradcal::log::bounded::import_to_solve(&other, &gradcal::progress::Silent).unwrap(),
        ]
    };
    let [first, _] = read(256 << 10, 0.0);
    assert!(
        first.t_s.len() > 2 * gradcal::log::stream::PIECE_SAMPLES,
        "the fixture is read in several pieces"
    );
    for (chunk_bytes, late_s) in [(8 << 10, 0.0), (100 << 10, 20.0), (3 << 20, 45.0)] {
        for log in read(chunk_bytes, late_s) {
            let said = format!("chunks of {chunk_bytes} bytes, temperatures {late_s} s late");
            assert_eq!(
                log.sample_rate_hz.to_bits(),
                first.sample_rate_hz.to_bits(),
                "{said}: {} Hz, as written {} Hz",
                log.sample_rate_hz,
                first.sample_rate_hz
            );
            assert!(bits_of(&log) == bits_of(&first), "{said}: the samples");
            assert_eq!(log.segments, first.segments, "{said}");
            assert_eq!(
                format!("{:?}", log.temperature),
                format!("{:?}", first.temperature),
                "{said}: the heads' temperatures"
            );
        }
    }
}

/// A log's times and readings, bit for bit.
fn bits_of(log: &gradcal::log::Log) -> Vec<(u64, Vec<u64>)> {
    log.t_s
        .iter()
        .zip(&log.b_nt)
        .map(|(t, b)| {
            (
                t.to_bits(),
                b.iter().flatten().map(|v| v.to_bits()).collect(),
            )
        })
        .collect()
}

#[test]
fn a_flight_thinned_to_a_quarter_still_calibrates_within_its_sigmas_of_the_truth() {
    use gradcal::progress::{Cancel, Silent};
    use gradcal::sim::{self, Kind};
    let dir = tempfile::tempdir().unwrap();
    let mut all = Vec::new();
    for seed in 1..=3 {
        // Every effect, temperature's too: the cores cross the gaps between the runs.
        let f = sim::Settings::new(Kind::Flight, seed);
        let (flight, flight_truth) = sim::simulate(&f);
        let path = dir.path().join(format!("f{seed}.mcap"));
        let position_every = (f.rate_hz / f.gnss_rate_hz).round().max(1.0) as usize;
        gradcal::log::mcap::write(&path, &flight, position_every).unwrap();
        let budget = flight.t_s.len() / 3;
        let (thin, thinning) =
            gradcal::log::bounded::import_bounded(&path, &Silent, budget).unwrap();
        assert_eq!(thinning.map(|t| t.one_run_in), Some(4), "seed {seed}");
        let (ground, ground_truth) = sim::simulate(&sim::Settings::new(Kind::Ground, seed));
        let cal = gradcal::solve::calibrate(
            &thin,
            &ground,
            &Default::default(),
            &Silent,
            &Cancel::default(),
        )
        .unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        all.extend(support_truth::errors(&cal, &flight_truth, &ground_truth));
    }
    let inside = all.iter().filter(|(e, s)| e.abs() <= 3.0 * s).count();
    println!("{inside} of {} coefficients within 3 sigma", all.len());
    assert!(
        inside as f64 >= 0.95 * all.len() as f64,
        "{inside} of {} within 3 sigma",
        all.len()
    );
}
