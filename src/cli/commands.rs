//! `apply` (the correction formula on a log, to CSV) and `simulate` (a log and its truth).

use std::path::Path;

use anyhow::{Context, Result, bail};

use std::io::Write as _;

use super::output::{CORRECTED_HEADER, Output, check_output};
use super::{Bar, SimKind, SimulateArgs};
use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::{
    self, Corrector, SurveyTemperatures, TemperatureError, Temperatures, survey_temperatures,
};
use crate::fsutil::AtomicFile;
use crate::log::Log;
use crate::log::mcap::CorrectedMcapWriter;
use crate::log::stream::{Piece, Reading, Stop, StreamError};
use crate::sim;

pub(super) fn apply(
    coeffs: &Path,
    input: &Path,
    out: &Path,
    assume_temp_c: Option<f64>,
    overwrite: bool,
) -> Result<()> {
    check_output(out, "--out", &[coeffs, input], Output::Corrected, overwrite)?;
    let file = CoefficientFile::read(coeffs)?;
    let corrector = Corrector::new(&file).with_context(|| format!("{}", coeffs.display()))?;
    // Ctrl-C ends the run between two pieces, leaving no part of the output.
    let interrupted = crate::terminal::stop_on_signals()?;
    let mut output =
        Corrected::create(out).with_context(|| format!("writing {}", out.display()))?;
    let copies = output.copies_other_topics();
    let bar = Bar::new();
    let mut survey = SurveyTemperatures::default();
    let mut warming = apply::Warming::default();
    let (mut checked, mut written) = (false, 0usize);
    let mut text = String::new();
    let mut each = |mut piece: Piece| -> Result<(), Stop> {
        if interrupted.load(std::sync::atomic::Ordering::Relaxed) {
            return Err(
                format!("interrupted (Ctrl-C): nothing written to {}", out.display()).into(),
            );
        }
        let log = &piece.log;
        if !checked {
            checked = true;
            for w in instrument_warnings(&file, log, input) {
                bar.0.suspend(|| super::warn(&w));
            }
        }
        let (temperatures, here) = match survey_temperatures(
            &file,
            log,
            assume_temp_c,
            "--assume-temp-c",
            piece.own.clone(),
        ) {
            Ok(t) => t,
            // A piece without a single head reading (the housekeeping silent for minutes, or
            // not begun): its samples get no value, as SPEC 4 says of a sample without its
            // heads' temperatures, and are counted. A log without any is refused at its end.
            Err(TemperatureError::Missing { .. }) => (
                Temperatures::OfLog,
                SurveyTemperatures {
                    samples: piece.own.len(),
                    samples_without: piece.own.len(),
                    ..SurveyTemperatures::default()
                },
            ),
            Err(e) => return Err(e.into()),
        };
        survey.add(&here);
        if assume_temp_c.is_none() {
            warming.add(log);
        }
        let own = piece.own.clone();
        let corrected = corrector.correct(log, temperatures, Some(&move |i| own.contains(&i)));
        written += corrected.g.len();
        output
            .write(&corrected, piece.passed.take(), &mut text)
            .map_err(|e| format!("writing {}: {e}", out.display()))?;
        Ok(())
    };
    let reading = Reading {
        pass_on: copies,
        ..Reading::new(corrector.stream_context())
    };
    let streamed = crate::log::stream::stream(input, &bar, reading, &mut each);
    bar.0.finish_and_clear();
    let streamed = match streamed {
        Ok(s) => s,
        Err(failed) => {
            // What the log had said until then may be why (a chunk lost, a head gone silent).
            for w in &failed.warnings {
                super::warn(w);
            }
            return Err(match failed.error {
                StreamError::Log(e) => anyhow::Error::new(e).context("importing the input log"),
                StreamError::Stopped(e) => anyhow::anyhow!(e),
            });
        }
    };
    // A version 2 file on a log with no head temperature reading at all.
    let no_readings =
        file.temperature.is_some() && assume_temp_c.is_none() && survey.range_c.is_none();
    let survey_words = if no_readings {
        Vec::new()
    } else {
        let mut w = survey.warnings(&file, input);
        w.extend(warming.warning(&file, input));
        w
    };
    for w in streamed.warnings.iter().chain(&survey_words) {
        super::warn(w);
    }
    if interrupted.load(std::sync::atomic::Ordering::Relaxed) {
        bail!("interrupted (Ctrl-C): nothing written to {}", out.display());
    }
    if no_readings {
        return Err(TemperatureError::Missing {
            log: input.display().to_string(),
            topic: crate::log::TOPIC_TEMPERATURE,
            option: "--assume-temp-c",
        }
        .into());
    }
    if written == 0 {
        // Most samples without some head's temperature: no component has both its heads'
        // there, and the few with all of them (if any) make no run the filter can take. (A
        // few without, as most logs have where the housekeeping begins late, are no cause.)
        if survey.samples_without > 0 && 2 * survey.samples_without >= survey.samples {
            let (at, rest) = if survey.samples_without == survey.samples {
                ("at every sample".to_string(), String::new())
            } else {
                (
                    format!(
                        "at {} of its {} samples",
                        survey.samples_without, survey.samples
                    ),
                    format!(
                        ", and the others give no run as long as the derivative filter's {} samples",
                        file.derivative.window
                    ),
                )
            };
            bail!(
                "no sample of {} gets a corrected value: {at} some head has no temperature (none within {} s of a reading), and each component needs both its heads'{rest} (the warning above counts them); give --assume-temp-c T to take one temperature for every head",
                input.display(),
                crate::log::temperature::MAX_GAP_S
            );
        }
        bail!(
            "no sample of {} gets a corrected value: its {} continuous runs are all shorter than the derivative filter's {} samples (gaps, repeated times or too short)",
            input.display(),
            streamed.runs,
            file.derivative.window
        );
    }
    output
        .finish()
        .with_context(|| format!("writing {}", out.display()))?;
    // Said where the warnings go (the corrected samples are the file); a standard error that
    // cannot take it changes nothing.
    let _ = writeln!(
        std::io::stderr(),
        "wrote {written} corrected samples to {}",
        out.display()
    );
    Ok(())
}

/// What a log's first piece says against the coefficient file: another rate, instrument or
/// baselines.
fn instrument_warnings(file: &CoefficientFile, log: &Log, input: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if (log.sample_rate_hz / file.sample_rate_hz - 1.0).abs() > 0.01 {
        out.push(format!(
            "{} is sampled at {:.3} Hz but the coefficients were fitted at {:.3} Hz; derivatives use the file's rate",
            input.display(),
            log.sample_rate_hz,
            file.sample_rate_hz
        ));
    }
    if !file.instrument.serial.is_empty()
        && !log.info.serial.is_empty()
        && file.instrument.serial != log.info.serial
    {
        out.push(format!(
            "{} is from instrument {} but the coefficients are for {}",
            input.display(),
            log.info.serial,
            file.instrument.serial
        ));
    }
    out.extend(log.baselines_contradict(file.component_baselines(), "the coefficient file"));
    out
}

/// `apply`'s output as it is written: CSV, or MCAP for a path ending in `.mcap`.
enum Corrected {
    Csv(AtomicFile),
    Mcap(Box<CorrectedMcapWriter<AtomicFile>>),
}

impl Corrected {
    fn create(path: &Path) -> Result<Corrected> {
        let file = AtomicFile::create(path)?;
        let mcap = path
            .extension()
            .is_some_and(|x| x.eq_ignore_ascii_case("mcap"));
        Ok(if mcap {
            Corrected::Mcap(Box::new(CorrectedMcapWriter::new(file)?))
        } else {
            let mut file = file;
            writeln!(file, "{CORRECTED_HEADER}")?;
            Corrected::Csv(file)
        })
    }

    /// Whether the input's other topics go with the corrected samples.
    fn copies_other_topics(&self) -> bool {
        matches!(self, Corrected::Mcap(_))
    }

    /// Writes a piece's corrected samples (`text`: room for the CSV rows), and into an MCAP the
    /// input's messages read with them.
    fn write(
        &mut self,
        c: &apply::Corrected,
        passed: Option<crate::log::Passed>,
        text: &mut String,
    ) -> Result<(), Stop> {
        if let (Corrected::Mcap(w), Some(passed)) = (&mut *self, passed) {
            w.write_passed(passed)?;
        }
        match self {
            Corrected::Csv(file) => {
                text.clear();
                for (t, g) in c.t_s.iter().zip(&c.g) {
                    corrected_row(text, *t, g);
                }
                file.write_all(text.as_bytes())?;
            }
            Corrected::Mcap(w) => {
                for (t, g) in c.t_s.iter().zip(&c.g) {
                    w.write(*t, g, crate::geometry::ct(g))?;
                }
            }
        }
        Ok(())
    }

    /// Completes the file (an MCAP's summary) and puts it in place.
    fn finish(self) -> Result<()> {
        match self {
            Corrected::Csv(file) => {
                file.commit()?;
                Ok(())
            }
            Corrected::Mcap(w) => {
                w.finish()?.commit()?;
                Ok(())
            }
        }
    }
}

/// One row of `apply`'s CSV: a component without a value (a head's temperature missing) is an
/// empty cell.
fn corrected_row(csv: &mut String, t: f64, g: &[f64; 6]) {
    crate::decimal::push_fixed(csv, t, 6);
    for v in g {
        csv.push(',');
        if v.is_finite() {
            crate::decimal::push_fixed(csv, *v, 7);
        }
    }
    csv.push(',');
    let ct = crate::geometry::ct(g);
    if ct.is_finite() {
        crate::decimal::push_fixed(csv, ct, 7);
    }
    csv.push('\n');
}

/// A number as typed, or in exponent form when it is huge (1e308 is not 309 digits).
fn number(v: f64) -> String {
    if v.is_finite() && v.abs() < 1e6 {
        v.to_string()
    } else {
        format!("{v:e}")
    }
}

pub(super) fn simulate(args: &SimulateArgs) -> Result<()> {
    let kind = match args.kind {
        SimKind::Flight => sim::Kind::Flight,
        SimKind::Ground => sim::Kind::Ground,
    };
    let mut s = sim::Settings::new(kind, args.seed);
    s.trajectory_seed = args.trajectory_seed.unwrap_or(args.seed);
    if let Some(d) = args.duration_s {
        s.duration_s = d;
    }
    s.rate_hz = args.rate_hz;
    s.noise_nt = args.noise_nt;
    s.max_delay_s = args.max_delay_ms * 1e-3;
    s.motion_scale = args.motion_scale;
    s.site = args.site.unwrap_or(args.seed);
    if args.no_site_field {
        s.site_field_error_nt = None;
    }
    if args.ideal {
        s.real = sim::RealWorld::none();
    }
    s.survey_conditions = args.survey_conditions;
    let r = &mut s.real;
    // Each effect up to what an instrument could do (a baseline off by more than 10 mm is
    // another instrument, a noise of 1e308 nT writes nulls).
    for (name, value, target, unit, max) in [
        (
            "--ground-offset-change-nt",
            args.ground_offset_change_nt,
            &mut r.ground_offset_change_nt,
            1.0,
            1e4,
        ),
        (
            "--ahrs-noise-deg",
            args.ahrs_noise_deg,
            &mut r.ahrs_noise_deg,
            1.0,
            90.0,
        ),
        (
            "--ahrs-lag-ms",
            args.ahrs_lag_ms,
            &mut r.ahrs_lag_s,
            1e-3,
            1e4,
        ),
        (
            "--centre-motion-cm",
            args.centre_motion_cm,
            &mut r.centre_motion_m,
            1e-2,
            100.0,
        ),
        (
            "--offset-drift-nt",
            args.offset_drift_nt,
            &mut r.offset_drift_nt,
            1.0,
            1e4,
        ),
        (
            "--baseline-error-mm",
            args.baseline_error_mm,
            &mut r.baseline_error_m,
            1e-3,
            10.0,
        ),
        (
            "--bird-field-nt",
            args.bird_field_nt,
            &mut r.bird_field_nt,
            1.0,
            1e4,
        ),
        (
            "--temp-scale-ppm",
            args.temp_scale_ppm,
            &mut r.thermal.scale_ppm_per_c,
            1.0,
            1e4,
        ),
        (
            "--temp-offset-nt",
            args.temp_offset_nt,
            &mut r.thermal.offset_nt_per_c,
            1.0,
            100.0,
        ),
        (
            "--temp-quadratic-ppm",
            args.temp_quadratic_ppm,
            &mut r.thermal.scale_ppm_per_c2,
            1.0,
            100.0,
        ),
        (
            "--temp-quadratic-offset-nt",
            args.temp_quadratic_offset_nt,
            &mut r.thermal.offset_nt_per_c2,
            1.0,
            10.0,
        ),
        (
            "--core-lag-s",
            args.core_lag_s,
            &mut r.thermal.core_lag_s,
            1.0,
            1e4,
        ),
        (
            "--core-lag-spread",
            args.core_lag_spread,
            &mut r.thermal.core_lag_spread,
            1.0,
            0.5,
        ),
        (
            "--head-spread-c",
            args.head_spread_c,
            &mut r.thermal.head_spread_c,
            1.0,
            20.0,
        ),
    ] {
        if let Some(v) = value {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                bail!("{name} must be between 0 and {max}, got {}", number(v));
            }
            *target = v * unit;
        }
    }
    if let Some(c) = args.temp_resolution_c {
        if !(1e-4..=1.0).contains(&c) {
            bail!(
                "--temp-resolution-c must be between 0.0001 and 1 degrees C, got {}",
                crate::decimal::given(c)
            );
        }
        r.thermal.sensor_resolution_c = c;
    }
    if let Some(n) = args.core_stages {
        r.thermal.core_stages = n;
    }
    if args.no_temperature_log {
        r.thermal.logged = false;
    }
    if args.heads_alike {
        r.thermal = r.thermal.clone().alike();
    }
    r.thermal.sensors_read_cores = args.sensors_read_cores;
    if args.head_temp_c.is_some()
        || args.head_env_c.is_some()
        || args.head_time_constant_s.is_some()
    {
        let usual = s.profile();
        let p = sim::thermal::Profile {
            start_c: args.head_temp_c.unwrap_or(usual.start_c),
            environment_c: args.head_env_c.unwrap_or(usual.environment_c),
            time_constant_s: args.head_time_constant_s.unwrap_or(usual.time_constant_s),
        };
        for (name, v) in [
            ("--head-temp-c", p.start_c),
            ("--head-env-c", p.environment_c),
        ] {
            if !(-60.0..=80.0).contains(&v) {
                bail!(
                    "{name} must be a temperature between -60 and 80 degrees C, got {}",
                    crate::decimal::given(v)
                );
            }
        }
        if !(p.time_constant_s.is_finite() && p.time_constant_s > 0.0) {
            bail!(
                "--head-time-constant-s must be positive, got {}",
                p.time_constant_s
            );
        }
        s.temperature = Some(p);
    }
    let r = &mut s.real;
    if let Some(f) = args.ahrs_invalid {
        if !(0.0..=0.9).contains(&f) {
            bail!("--ahrs-invalid must be a fraction between 0 and 0.9, got {f}");
        }
        r.ahrs_invalid_fraction = f;
    }
    for (name, v) in [("--duration-s", s.duration_s), ("--rate-hz", s.rate_hz)] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be positive, got {}", crate::decimal::given(v));
        }
    }
    for (name, v, max, shown) in [
        ("--noise-nt", s.noise_nt, 1e4, 1.0),
        ("--max-delay-ms", s.max_delay_s, 1.0, 1e3),
        ("--motion-scale", s.motion_scale, 10.0, 1.0),
    ] {
        if !(v.is_finite() && (0.0..=max).contains(&v)) {
            bail!(
                "{name} must be between 0 and {}, got {}",
                max * shown,
                number(v * shown)
            );
        }
    }
    let samples = s.duration_s * s.rate_hz;
    if samples < 2.0 {
        bail!("the log would have fewer than 2 samples");
    }
    if samples > 2e6 {
        bail!(
            "the log would have {samples:.0} samples; at most 2 million (14 hours at 40 Hz) are simulated, which stays within 1 GB"
        );
    }
    let truth = sim::truth_path(&args.out);
    // A log is replaced only where it is one `simulate` wrote: its truth file beside it (a
    // recording or a survey never has one).
    for (path, beside) in [(&args.out, Some(&truth)), (&truth, None)] {
        if path.exists() && crate::fsutil::is_log(path) && !beside.is_some_and(|t| t.is_file()) {
            bail!(
                "{} is a log without a truth file beside it, so not one simulate wrote: gradcal never overwrites a log; give another --out",
                path.display()
            );
        }
    }
    for path in [args.out.clone(), truth] {
        crate::fsutil::refuse_non_regular(&path)?;
        if path.exists() && !args.overwrite {
            bail!(
                "{} exists: give --overwrite to replace it (gradcal never replaces a file unasked)",
                path.display()
            );
        }
    }
    let truth = sim::write(&s, &args.out)?;
    let _ = writeln!(
        std::io::stderr(),
        "wrote {} and {}",
        args.out.display(),
        truth.display()
    );
    if std::fs::metadata(&truth).is_ok_and(|m| m.len() > sim::MAX_TRUTH_BYTES) {
        super::warn(&format!(
            "{} is over {} MiB, more than validate reads: validate with a shorter log (a ground log's truth takes about 250 bytes a sample)",
            truth.display(),
            sim::MAX_TRUTH_BYTES >> 20
        ));
    }
    Ok(())
}
