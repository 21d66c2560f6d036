//! The command line: the desktop app (no arguments), `--batch` (both stages headless, and the
//! report), `apply`, `simulate`, `validate`, `emulate` and `record`. Parsing is clap; each
//! command calls into the library and returns an error for `main` to print.

use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::Corrector;
use crate::geometry::Component;
use crate::log::{self, Log};
use crate::progress::{Cancel, Progress};
use crate::sim;
use crate::solve::stage2::GroundModel;
use crate::solve::{self, Calibration, stage1};

/// Calibrates a towed airborne fluxgate magnetic tensor gradiometer.
#[derive(Debug, Parser)]
#[command(name = "gradcal", version, args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Run both correction stages headless and write the coefficient file.
    #[arg(long)]
    pub batch: bool,
    #[command(flatten)]
    pub batch_args: BatchArgs,
}

/// Options of `--batch`.
#[derive(Debug, Args)]
pub struct BatchArgs {
    /// High-altitude rectangle-flight log (MCAP or CSV) [default: fixtures/flight.mcap].
    #[arg(long, requires = "batch", value_name = "LOG")]
    pub flight: Option<PathBuf>,
    /// Ground-rotation log (MCAP or CSV) [default: fixtures/ground.mcap].
    #[arg(long, requires = "batch", value_name = "LOG")]
    pub ground: Option<PathBuf>,
    /// Coefficient file to write.
    #[arg(
        long,
        requires = "batch",
        value_name = "JSON",
        default_value = "coefficients.json"
    )]
    pub out: PathBuf,
    /// Use flight samples at or above this altitude, m [default: automatic from the position topic].
    #[arg(long, requires = "batch", value_name = "M", conflicts_with = "flight_time", value_parser = altitude_m, allow_negative_numbers = true)]
    pub min_alt_m: Option<f64>,
    /// Use flight samples with log time in START:END, seconds.
    #[arg(long, requires = "batch", value_name = "START:END")]
    pub flight_time: Option<String>,
    /// Highest derivative order tried per component (chosen from the data up to this).
    #[arg(long, requires = "batch", default_value_t = 2, value_parser = clap::value_parser!(u8).range(0..=10))]
    pub max_order: u8,
    /// Savitzky-Golay window, samples (odd).
    #[arg(long, requires = "batch", default_value_t = 7, value_parser = clap::value_parser!(u16).range(3..=1001))]
    pub sg_window: u16,
    /// Savitzky-Golay polynomial order.
    #[arg(long, requires = "batch", default_value_t = 3, value_parser = clap::value_parser!(u8).range(0..=10))]
    pub sg_polyorder: u8,
    /// Largest relative uncertainty (one sigma) of a scale factor p accepted for export.
    #[arg(long, requires = "batch", default_value_t = 0.005, value_parser = fraction)]
    pub max_p_uncertainty: f64,
    /// Total field at the ground rotation point, nT (fixes the absolute scales) [default: the
    /// value recorded in the ground log, if any].
    #[arg(long, requires = "batch", value_name = "NT", value_parser = crate::log::parse_total_field_nt)]
    pub total_field_nt: Option<f64>,
    /// Ignore any total field recorded in the ground log: relative scales only, as the paper.
    #[arg(long, requires = "batch", conflicts_with = "total_field_nt")]
    pub no_total_field: bool,
    /// One-sigma scale tolerance of a fluxgate axis (relative): fixes the common scale, with
    /// its uncertainty, when no total field is given.
    #[arg(long, requires = "batch", value_name = "SD", default_value_t = 0.005, value_parser = scale_sd)]
    pub fluxgate_scale_sd: f64,
    /// One-sigma uncertainty of each baseline in the info message, mm: no measurement here
    /// can see the baselines' common error, so it is part of every sigma.
    #[arg(long, requires = "batch", value_name = "MM", default_value_t = 0.1, value_parser = baseline_sd_mm)]
    pub baseline_sd_mm: f64,
    /// Ground model: full-tensor mixing when the data determine it (auto), always (full-tensor),
    /// or one scale per component as the paper (scale-only).
    #[arg(long, requires = "batch", value_enum, default_value_t = ModelArg::Auto)]
    pub ground_model: ModelArg,
    /// A simulated ground log of another site (its truth file beside it): report the error of
    /// both ground models against the true tensor there.
    #[arg(long, requires = "batch", value_name = "LOG")]
    pub validate: Option<PathBuf>,
    /// Only stage 1 (the flight): write its coefficients (all scales 1), e.g. for
    /// `record --coeffs` to show C_T live during the ground rotation.
    #[arg(long, requires = "batch", conflicts_with_all = ["ground", "validate"])]
    pub stage1_only: bool,
    /// Baselines (x, z), m, for a log without instrument info (a CSV log without an info
    /// row); a log's own info always wins. The app's Settings hold the same two.
    #[arg(long, requires = "batch", value_name = "M", default_value_t = 0.1, value_parser = baseline_m)]
    pub baseline_x_m: f64,
    #[arg(long, requires = "batch", value_name = "M", default_value_t = 0.1, value_parser = baseline_m)]
    pub baseline_z_m: f64,
    /// Also write the calibration report: one self-contained HTML page (tables, figures,
    /// warnings) to file with the survey.
    #[arg(
        long,
        requires = "batch",
        value_name = "HTML",
        conflicts_with = "stage1_only"
    )]
    pub report: Option<PathBuf>,
}

/// A number between `min` (excluded when `open`) and `max`, for clap.
fn number_in(text: &str, min: f64, open: bool, max: f64, what: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    let above = if open { v > min } else { v >= min };
    if v.is_finite() && above && v <= max {
        Ok(v)
    } else {
        let low = if open { "above" } else { "at least" };
        Err(format!(
            "{what} must be {low} {min} and at most {max}, got {text}"
        ))
    }
}

/// A probability or share: 0 to 1.
fn share(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, false, 1.0, "a fraction")
}

/// A duration, s: above 0, at most a year.
fn seconds(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 3.2e7, "a duration in seconds")
}

/// A sample rate, Hz: above 0, at most 10 kHz.
fn rate_hz(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 10_000.0, "a rate in Hz")
}

/// A speed-up: above 0, at most 1000 times real time.
fn speed(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 1000.0, "a speed")
}

/// An altitude, m: -500 to 20,000.
fn altitude_m(text: &str) -> Result<f64, String> {
    number_in(text, -500.0, false, 20_000.0, "an altitude in m")
}

/// A relative uncertainty: above 0, at most 1.
fn fraction(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 1.0, "a relative uncertainty")
}

/// A fluxgate axis's scale tolerance: above 0, at most 10 %.
fn scale_sd(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 0.1, "a scale tolerance")
}

/// A baseline, m (the one rule of [`crate::geometry::check_baseline_m`]).
fn baseline_m(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    crate::geometry::check_baseline_m(v)
}

/// A baseline's uncertainty, mm: 0 to 10.
fn baseline_sd_mm(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, false, 10.0, "a baseline uncertainty in mm")
}

/// The `--ground-model` choices.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModelArg {
    Auto,
    FullTensor,
    ScaleOnly,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Apply a coefficient file to a log: corrected components and C_T per sample, CSV.
    Apply {
        /// Coefficient file.
        #[arg(long, value_name = "JSON")]
        coeffs: PathBuf,
        /// Log to correct (MCAP or CSV).
        #[arg(long = "in", value_name = "LOG")]
        input: PathBuf,
        /// CSV to write: t_s,gxx,gyx,gzx,gxz,gyz,gzz,ct (nT/m).
        #[arg(long, value_name = "CSV")]
        out: PathBuf,
    },
    /// Write a simulated log (MCAP) and its truth file (OUT.truth.json).
    Simulate(SimulateArgs),
    /// Stream a simulated instrument on a pseudo-terminal (prints the device path).
    Emulate(EmulateArgs),
    /// Record a ground rotation from the instrument's serial port, with a live text view.
    Record(RecordArgs),
    /// Compare a coefficient file applied to a simulated ground log with its true tensor.
    Validate {
        /// Coefficient file.
        #[arg(long, value_name = "JSON")]
        coeffs: PathBuf,
        /// Simulated ground log.
        #[arg(long, value_name = "LOG")]
        log: PathBuf,
        /// Its truth file [default: LOG.truth.json].
        #[arg(long, value_name = "JSON")]
        truth: Option<PathBuf>,
    },
}

/// Options of `emulate`.
#[derive(Debug, Args)]
pub struct EmulateArgs {
    /// Instrument seed (the same instrument as `simulate --seed`).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Frames per second.
    #[arg(long, default_value_t = 40.0, value_parser = rate_hz)]
    pub rate_hz: f64,
    /// What to play.
    #[arg(long, value_enum, default_value_t = SimKind::Ground)]
    pub kind: SimKind,
    /// Fraction of bytes corrupted.
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub corrupt: f64,
    /// Fraction of sample frames dropped.
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub drop: f64,
    /// Fraction of frames preceded by 1-20 junk bytes.
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub junk: f64,
    /// Fraction of samples that report a fluxgate over range (status bit 2, a NaN reading).
    #[arg(long, default_value_t = 0.0, value_parser = share)]
    pub over_range: f64,
    /// Stall (send nothing) for STALL_S seconds every this many seconds.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub stall_every_s: Option<f64>,
    #[arg(long, default_value_t = 2.0, value_parser = seconds)]
    pub stall_s: f64,
    /// Hang up for HANGUP_S seconds every this many seconds, then come back on a new device.
    #[arg(long, value_name = "S", value_parser = seconds)]
    pub hangup_every_s: Option<f64>,
    #[arg(long, default_value_t = 3.0, value_parser = seconds)]
    pub hangup_s: f64,
    /// Keep this path (a symlink) pointing at the current device, to reconnect after hang-ups.
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    /// Stop after this many seconds.
    #[arg(long, value_parser = seconds)]
    pub duration_s: Option<f64>,
    /// Play this many times faster than real time (timestamps keep the instrument's rate).
    #[arg(long, value_name = "X", value_parser = speed)]
    pub speed: Option<f64>,
}

/// Options of `record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Serial port (a typed path works for devices that are not listed, e.g. /dev/pts/3).
    #[arg(long)]
    pub port: Option<String>,
    /// Baud rate.
    #[arg(long, default_value_t = crate::link::serial::DEFAULT_BAUD, value_parser = clap::value_parser!(u32).range(50..=4_000_000))]
    pub baud: u32,
    /// MCAP file to write.
    #[arg(long, value_name = "MCAP", default_value = "ground.mcap")]
    pub out: PathBuf,
    /// Stage-1 coefficients: show C_T live and predict how well stage 2 will be determined.
    #[arg(long, value_name = "JSON")]
    pub coeffs: Option<PathBuf>,
    /// Total field at the rotation point (proton magnetometer), nT, stored in the log.
    #[arg(long, value_name = "NT", value_parser = crate::log::parse_total_field_nt)]
    pub total_field_nt: Option<f64>,
    /// Stop after this many seconds (default: Ctrl-C or SIGTERM).
    #[arg(long, value_parser = seconds)]
    pub duration_s: Option<f64>,
    /// List the serial ports and exit.
    #[arg(long)]
    pub list: bool,
}

/// Which log to simulate.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SimKind {
    Flight,
    Ground,
}

/// Options of `simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    pub kind: SimKind,
    /// Instrument seed: the same seed gives the same instrument in flight and ground logs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Trajectory and noise seed [default: the instrument seed].
    #[arg(long)]
    pub trajectory_seed: Option<u64>,
    /// Duration, s [default: 900 flight, 300 ground].
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Sample rate, Hz.
    #[arg(long, default_value_t = 40.0)]
    pub rate_hz: f64,
    /// White noise per fluxgate axis, nT rms.
    #[arg(long, default_value_t = 0.05)]
    pub noise_nt: f64,
    /// Largest fluxgate delay, ms (each fluxgate's is uniform in 0..this).
    #[arg(long, default_value_t = 3.0)]
    pub max_delay_ms: f64,
    /// Scale of the bird's swings or the operator's rotation; 0 = none.
    #[arg(long, default_value_t = 1.0)]
    pub motion_scale: f64,
    /// Ground site (its buried sources) [default: the instrument seed].
    #[arg(long)]
    pub site: Option<u64>,
    /// Ground logs: leave out the operator's total-field reading at the rotation point.
    #[arg(long)]
    pub no_site_field: bool,
    /// Ground logs for validation: the site as the survey sees it (in the bird, at the
    /// flight's offsets).
    #[arg(long)]
    pub survey_conditions: bool,
    /// The ideal instrument: none of the real-world effects below (each can then be set alone).
    #[arg(long)]
    pub ideal: bool,
    /// Ground logs: sd of each fluxgate offset's change since the flight, nT [default: 2].
    #[arg(long, value_name = "NT")]
    pub ground_offset_change_nt: Option<f64>,
    /// AHRS white noise per sample, degrees sd [default: 0.3].
    #[arg(long, value_name = "DEG")]
    pub ahrs_noise_deg: Option<f64>,
    /// How late the AHRS attitude is, ms [default: 20].
    #[arg(long, value_name = "MS")]
    pub ahrs_lag_ms: Option<f64>,
    /// Fraction of samples whose attitude is invalid, in bursts [default: 0.02].
    #[arg(long, value_name = "FRACTION")]
    pub ahrs_invalid: Option<f64>,
    /// Ground logs: the rotation centre's wander with the operator's hands, cm rms [default: 2].
    #[arg(long, value_name = "CM")]
    pub centre_motion_cm: Option<f64>,
    /// Random-walk drift of every offset, sd after 15 minutes, nT [default: 0.01].
    #[arg(long, value_name = "NT")]
    pub offset_drift_nt: Option<f64>,
    /// Largest error of each true baseline against the info message's, mm [default: 0.1].
    #[arg(long, value_name = "MM")]
    pub baseline_error_mm: Option<f64>,
    /// Flight logs: the bird's own field at the cross centre, nT [default: 5].
    #[arg(long, value_name = "NT")]
    pub bird_field_nt: Option<f64>,
    /// MCAP file to write.
    #[arg(long, value_name = "MCAP")]
    pub out: PathBuf,
    /// Replace an existing --out (and its truth file); without it an existing file is refused.
    #[arg(long)]
    pub overwrite: bool,
}

/// Runs the parsed command line.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Some(Command::Apply { coeffs, input, out }) => apply(&coeffs, &input, &out),
        Some(Command::Simulate(args)) => simulate(&args),
        Some(Command::Emulate(a)) => {
            if let Some(x) = a.speed
                && !(x > 0.0 && x * a.rate_hz <= 10_000.0)
            {
                bail!("--speed must be above 0 and give at most 10000 frames/s, got {x}");
            }
            crate::terminal::emulate(&crate::terminal::EmulateOptions {
                seed: a.seed,
                rate_hz: a.rate_hz,
                kind: match a.kind {
                    SimKind::Flight => sim::Kind::Flight,
                    SimKind::Ground => sim::Kind::Ground,
                },
                faults: crate::link::emulator::Faults {
                    corrupt_bytes: a.corrupt,
                    drop_frames: a.drop,
                    junk: a.junk,
                    over_range: a.over_range,
                },
                run: crate::link::emulator::RunOptions {
                    duration_s: a.duration_s,
                    stall_every_s: a.stall_every_s,
                    stall_s: a.stall_s,
                    hangup_every_s: a.hangup_every_s,
                    hangup_s: a.hangup_s,
                    link: a.link,
                    speed: a.speed,
                },
            })
        }
        Some(Command::Record(a)) => {
            if a.list || a.port.is_none() {
                let ports = crate::link::serial::list_ports();
                if ports.is_empty() {
                    println!(
                        "no serial ports listed (pseudo-terminals never are: give --port PATH)"
                    );
                }
                for p in ports {
                    println!("{}\t{}", p.name, p.description);
                }
                if a.port.is_none() && !a.list {
                    bail!("give the serial port with --port");
                }
                return Ok(());
            }
            crate::terminal::record(&crate::terminal::RecordOptions {
                port: a.port.unwrap_or_default(),
                baud: a.baud,
                out: a.out,
                coeffs: a.coeffs,
                total_field_nt: a.total_field_nt,
                duration_s: a.duration_s,
            })
        }
        Some(Command::Validate { coeffs, log, truth }) => {
            let file = CoefficientFile::read(&coeffs)?;
            let (log, truth) = validation_data(&log, truth.as_deref())?;
            let v = sim::validate::validate(&file, &log, &truth).map_err(anyhow::Error::msg)?;
            print!(
                "{}",
                validation_table(&[(coeffs.display().to_string(), &v)])
            );
            Ok(())
        }
        None if cli.batch => batch(&cli.batch_args),
        #[cfg(feature = "gui")]
        None => crate::gui::run(),
        #[cfg(not(feature = "gui"))]
        None => {
            use clap::CommandFactory;
            Cli::command().print_help()?;
            println!("\n(no desktop app in this build: use --batch, apply or simulate)");
            Ok(())
        }
    }
}

/// A terminal progress bar on stderr; hidden when stderr is not a terminal.
struct Bar(indicatif::ProgressBar);

impl Bar {
    fn new() -> Bar {
        let bar = if std::io::stderr().is_terminal() {
            indicatif::ProgressBar::new(0)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{msg:40} [{bar:30}] {percent:>3}%")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        Bar(bar)
    }
}

impl Progress for Bar {
    fn phase(&self, name: &str, total: u64) {
        self.0.set_message(name.to_string());
        self.0.set_length(total);
        self.0.set_position(0);
    }
    fn advance(&self, done: u64) {
        self.0.set_position(done);
    }
}

/// A file of the repository's fixtures, found from the working folder or the source tree.
fn fixture(name: &str) -> PathBuf {
    let local = Path::new("fixtures").join(name);
    if local.exists() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn import(path: &Path, what: &str, progress: &dyn Progress) -> Result<Log> {
    let log =
        log::import_with(path, progress).with_context(|| format!("importing the {what} log"))?;
    for w in &log.warnings {
        eprintln!("warning: {w}");
    }
    Ok(log)
}

fn parse_range(text: &str) -> Result<(f64, f64)> {
    let (a, b) = text
        .split_once(':')
        .with_context(|| format!("--flight-time {text:?}: expected START:END in seconds"))?;
    let parse = |s: &str| -> Result<f64> {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .with_context(|| format!("--flight-time {text:?}: {s:?} is not a number of seconds"))
    };
    let (a, b) = (parse(a)?, parse(b)?);
    if b <= a {
        bail!("--flight-time {text:?}: END must be after START");
    }
    Ok((a, b))
}

fn batch_settings(args: &BatchArgs) -> Result<solve::Settings> {
    let mut settings = solve::Settings::default();
    let s1 = &mut settings.stage1;
    s1.window = usize::from(args.sg_window);
    s1.polyorder = usize::from(args.sg_polyorder);
    s1.max_order = usize::from(args.max_order);
    s1.selection = match (&args.flight_time, args.min_alt_m) {
        (Some(range), _) => {
            let (a, b) = parse_range(range)?;
            stage1::Selection::TimeRange(a, b)
        }
        (None, Some(h)) => stage1::Selection::MinAltitude(h),
        (None, None) => stage1::Selection::Auto,
    };
    settings.stage2.max_p_uncertainty = args.max_p_uncertainty;
    settings.stage2.fluxgate_scale_sd = args.fluxgate_scale_sd;
    settings.stage2.baseline_sd_m = args.baseline_sd_mm * 1e-3;
    settings.stage2.total_field_nt = args.total_field_nt;
    settings.stage2.ground_model = match args.ground_model {
        ModelArg::Auto => GroundModel::Auto,
        ModelArg::FullTensor => GroundModel::FullTensor,
        ModelArg::ScaleOnly => GroundModel::ScaleOnly,
    };
    Ok(settings)
}

/// Refuses an output path (given as `option`) that is one of the inputs, an existing log (MCAP
/// or CSV), not a regular file (gradcal never overwrites a log, nor a device) or in a folder
/// that does not exist.
fn check_output(out: &Path, option: &str, inputs: &[&Path]) -> Result<()> {
    crate::fsutil::refuse_non_regular(out)?;
    // Found out before the solve, not after it.
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty())
        && !dir.is_dir()
    {
        bail!(
            "the folder of {option} {} does not exist: give a file in an existing folder",
            out.display()
        );
    }
    let canonical = |p: &Path| std::fs::canonicalize(p).ok();
    if let Some(o) = canonical(out) {
        for i in inputs {
            if canonical(i).as_ref() == Some(&o) {
                bail!(
                    "the output {} is also an input: give another {option}",
                    out.display()
                );
            }
        }
        if crate::fsutil::is_log(out) {
            bail!(
                "{} is a log: gradcal never overwrites a log; give another {option}",
                out.display()
            );
        }
    }
    Ok(())
}

fn batch(args: &BatchArgs) -> Result<()> {
    let settings = batch_settings(args)?;
    // The fixtures are the default only when neither log is given.
    let (flight_path, ground_path) = match (&args.flight, &args.ground) {
        (None, None) => (fixture("flight.mcap"), fixture("ground.mcap")),
        (Some(f), Some(g)) => (f.clone(), g.clone()),
        (Some(f), None) if args.stage1_only => (f.clone(), fixture("ground.mcap")),
        (Some(_), None) => bail!("--flight needs --ground (or --stage1-only)"),
        (None, Some(_)) => bail!("--ground needs --flight"),
    };
    let mut inputs: Vec<&Path> = vec![&flight_path];
    if !args.stage1_only {
        inputs.push(&ground_path);
    }
    if let Some(v) = &args.validate {
        inputs.push(v);
    }
    check_output(&args.out, "--out", &inputs)?;
    if let Some(report) = &args.report {
        inputs.push(&args.out);
        check_output(report, "--report", &inputs)?;
        // Two names for one file would not be caught above while it does not exist yet.
        if report == &args.out {
            bail!("--report and --out name the same file: give the report another name");
        }
    }
    let bar = Bar::new();
    let no_info_baselines = (args.baseline_x_m, args.baseline_z_m);
    let mut flight = import(&flight_path, "flight", &bar)?;
    flight.baselines_when_missing(no_info_baselines);
    if args.stage1_only {
        let result = stage1::solve(&flight, &settings.stage1, &bar, &Cancel::default());
        bar.0.finish_and_clear();
        let mut s1 = result.context("no coefficient file written")?;
        for w in flight.warnings.iter().chain(&s1.report.warnings) {
            eprintln!("warning: {w}");
        }
        s1.coefficients.quality = Some(serde_json::json!({ "stage1": s1.report }));
        s1.coefficients
            .write(&args.out)
            .with_context(|| format!("writing {}", args.out.display()))?;
        print!("{}", stage1_table(&s1.report, &flight_path));
        println!(
            "wrote {} (stage 1 only: every scale is 1)",
            args.out.display()
        );
        return Ok(());
    }
    let mut ground = import(&ground_path, "ground", &bar)?;
    ground.baselines_when_missing(no_info_baselines);
    if args.no_total_field {
        ground.site_total_field_nt = None;
    }
    let result = solve::calibrate(&flight, &ground, &settings, &bar, &Cancel::default());
    bar.0.finish_and_clear();
    let mut cal = result.context("no coefficient file written")?;
    let validation = match &args.validate {
        None => None,
        Some(path) => {
            let (log, truth) = validation_data(path, None)?;
            let chosen = sim::validate::validate(&cal.coefficients, &log, &truth)
                .map_err(anyhow::Error::msg)
                .with_context(|| format!("validating on {}", path.display()))?;
            let scale_only = sim::validate::validate(&cal.scale_only, &log, &truth)
                .map_err(anyhow::Error::msg)?;
            if let Some(q) = cal.coefficients.quality.as_mut() {
                q["validation"] = serde_json::json!({
                    "log": path.file_name().map(|n| n.to_string_lossy().into_owned()),
                    cal.ground_model.name(): chosen,
                    "scale-only": scale_only,
                });
            }
            Some((path.clone(), chosen, scale_only))
        }
    };
    // Every warning of the calibration once (the logs' own were printed on import).
    for w in cal
        .warnings
        .iter()
        .filter(|w| !flight.warnings.contains(w) && !ground.warnings.contains(w))
    {
        eprintln!("warning: {w}");
    }
    cal.coefficients
        .write(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    if let Some(path) = &args.report {
        let figures =
            crate::report::Figures::new(&flight, &ground, &cal, &settings.stage1.selection)?;
        crate::report::write(path, &crate::report::html(&cal.coefficients, &figures))
            .with_context(|| {
                format!(
                    "writing the report {} (the coefficient file {} was written)",
                    path.display(),
                    args.out.display()
                )
            })?;
    }
    print!("{}", report(&cal, &flight_path, &ground_path));
    if let Some((path, chosen, scale_only)) = &validation {
        println!(
            "\nValidation against the true tensor of {}:",
            path.display()
        );
        let mut rows = vec![(cal.ground_model.to_string(), chosen)];
        if cal.ground_model != solve::ExportedModel::ScaleOnly {
            rows.push(("scale-only".to_string(), scale_only));
        }
        print!("{}", validation_table(&rows));
    }
    println!("wrote {}", args.out.display());
    if let Some(path) = &args.report {
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The batch report: a table laid out like Table I of the paper, then the scale factors.
pub fn report(cal: &Calibration, flight: &Path, ground: &Path) -> String {
    stage2_report(cal, ground, stage1_table(&cal.stage1, flight))
}

/// Stage 1's part of the report: Table I of the paper.
fn stage1_table(s1: &stage1::Report, flight: &Path) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Stage 1, high-altitude flight: {} ({} samples, {})",
        flight.display(),
        s1.samples_used,
        s1.selection
    );
    let _ = writeln!(
        out,
        "{:<9} {:>17} {:>16} {:>17} {:>12} {:>5} {:>10}",
        "component",
        "RMS before (nT/m)",
        "RMS after (nT/m)",
        "improvement ratio",
        "noise (nT/m)",
        "order",
        "condition"
    );
    for f in &s1.components {
        let _ = writeln!(
            out,
            "{:<9} {:>17.3} {:>16.3} {:>17.1} {:>12.3} {:>5} {:>10.3e}",
            f.component,
            f.rms_before_nt_m,
            f.rms_after_nt_m,
            f.improvement_ratio,
            f.noise_nt_m,
            f.order,
            f.condition_number
        );
    }
    let _ = writeln!(
        out,
        "{:<9} {:>17.3} {:>16.3} {:>17.1}",
        "C_T", s1.ct.rms_before_nt_m, s1.ct.rms_after_nt_m, s1.ct.improvement_ratio
    );
    out
}

/// The rest of the batch report: stage 2 and the ground model.
fn stage2_report(cal: &Calibration, ground: &Path, mut out: String) -> String {
    let s2 = &cal.stage2;
    let _ = writeln!(
        out,
        "\nStage 2, ground rotation: {} ({} samples, {} with attitude, turned up to {:.0} deg)",
        ground.display(),
        s2.samples_used,
        s2.attitude_samples,
        s2.rotation_deg,
    );
    let common = &s2.common_scale;
    let source = match (s2.total_field_nt, common.implied_total_field_nt) {
        (Some(f), Some(implied)) => format!(
            "common scale from the total field {f:.1} nT at the rotation point (the fluxgates imply {implied:.0} +- {:.0} nT)",
            common.implied_total_field_sigma_nt.unwrap_or(0.0)
        ),
        (given, _) => format!(
            "common scale from the fluxgates' tolerance (+- {:.2} %): {}",
            100.0 * common.sigma,
            if given.is_some() {
                "the total field given could not be used (see the warnings)"
            } else {
                "no total field given"
            }
        ),
    };
    let _ = writeln!(out, "  {source}");
    let _ = writeln!(
        out,
        "  scale-only model (one p per component), the invariant fit alongside as the cross-check:"
    );
    for (s, inv) in s2.scales.iter().zip(&s2.invariant_scales) {
        let _ = writeln!(
            out,
            "  {} = {:.5} +- {:.5}  ({:.3} %)   invariant {:.5} +- {:.5}",
            s.component.scale_name(),
            s.p,
            s.sigma,
            100.0 * s.sigma / s.p,
            inv.p,
            inv.sigma
        );
    }
    let _ = writeln!(
        out,
        "  C_T mean {:.2} nT/m, its sd over the rotation {:.3} -> {:.3} nT/m; curl g_zx - g_xz rms {:.3} -> {:.3} nT/m; noise {:.3} nT/m",
        s2.ct_mean_nt_m,
        s2.ct_spread_before_nt_m,
        s2.ct_spread_after_nt_m,
        s2.curl_rms_before_nt_m,
        s2.curl_rms_after_nt_m,
        s2.noise_nt_m
    );
    match &cal.full_tensor {
        Some(f) => {
            let how = match (&f.frame, f.worst_prior_ratio) {
                (Some(frame), _) => format!(
                    "frame from the AHRS: attitude noise {:.2} deg rms, AHRS {:.1} / {:.1} ms later than fluxgates 0 / 1{}",
                    frame.attitude_noise_deg,
                    1e3 * frame.ahrs_lag_s[0],
                    1e3 * frame.ahrs_lag_s[1],
                    f.baseline_ratio
                        .map(|(r, sd)| format!("; baselines' scale ratio {r:.5} +- {sd:.5}"))
                        .unwrap_or_default()
                ),
                (None, Some(worst)) => format!(
                    "frame of the reference fluxgates (no usable attitude); worst cross-term uncertainty {:.0} % of its prior",
                    100.0 * worst
                ),
                (None, None) => "frame of the reference fluxgates".to_string(),
            };
            let _ = writeln!(
                out,
                "Ground model: full-tensor (3x3 mixing per baseline; {how}; C_T spread {:.3} nT/m)",
                f.ct_spread_nt_m
            );
            for (name, m, sd) in [
                ("x", &f.mixing.x, &f.sigma.x),
                ("z", &f.mixing.z, &f.sigma.z),
            ] {
                for r in 0..3 {
                    let cells: Vec<String> = (0..3)
                        .map(|c| format!("{:+.5} +- {:.5}", m[r][c], sd[r][c]))
                        .collect();
                    let label = if r == 0 {
                        format!("  M_{name} =")
                    } else {
                        "       ".to_string()
                    };
                    let _ = writeln!(out, "{label} [{}]", cells.join(", "));
                }
            }
        }
        None => {
            let _ = writeln!(
                out,
                "Ground model: scale-only (one p per component; frame of the reference fluxgates)"
            );
        }
    }
    let _ = writeln!(
        out,
        "Offset change since the flight (body-fixed, fitted on the ground, not exported), nT/m:"
    );
    let cells: Vec<String> = cal
        .offset_change
        .iter()
        .map(|o| format!("{} {:+.2} +- {:.2}", o.component, o.nt_m, o.sigma))
        .collect();
    let _ = writeln!(out, "  {}", cells.join(", "));
    out
}

/// Reads a simulated log and its truth file (beside it unless given).
fn validation_data(log: &Path, truth: Option<&Path>) -> Result<(Log, sim::Truth)> {
    let truth_path = truth
        .map(Path::to_path_buf)
        .unwrap_or_else(|| sim::truth_path(log));
    let truth =
        sim::Truth::read(&truth_path).context("validation needs the simulator's truth file")?;
    let log = log::import(log).context("importing the validation log")?;
    Ok((log, truth))
}

/// Per-component error against the truth, one row per coefficient set.
fn validation_table(rows: &[(String, &sim::validate::Validation)]) -> String {
    let mut out = String::new();
    let Some((_, first)) = rows.first() else {
        return out;
    };
    let _ = writeln!(
        out,
        "  error against the true tensor, nT/m rms (x noise floor {:.3} nT/m), {} samples",
        first.noise_floor_nt_m, first.samples
    );
    let _ = write!(out, "  {:<12}", "model");
    for c in Component::ALL {
        let _ = write!(out, " {:>13}", c.name());
    }
    out.push('\n');
    for (name, v) in rows {
        let _ = write!(out, "  {name:<12}");
        for e in &v.components {
            let _ = write!(out, " {:>6.3} ({:>4.2}x)", e.rms_nt_m, e.ratio_to_floor);
        }
        out.push('\n');
    }
    out
}

fn apply(coeffs: &Path, input: &Path, out: &Path) -> Result<()> {
    check_output(out, "--out", &[coeffs, input])?;
    let file = CoefficientFile::read(coeffs)?;
    let bar = Bar::new();
    let log = import(input, "input", &bar)?;
    bar.0.finish_and_clear();
    if (log.sample_rate_hz / file.sample_rate_hz - 1.0).abs() > 0.01 {
        eprintln!(
            "warning: {} is sampled at {:.3} Hz but the coefficients were fitted at {:.3} Hz; derivatives use the file's rate",
            input.display(),
            log.sample_rate_hz,
            file.sample_rate_hz
        );
    }
    if !file.instrument.serial.is_empty()
        && !log.info.serial.is_empty()
        && file.instrument.serial != log.info.serial
    {
        eprintln!(
            "warning: {} is from instrument {} but the coefficients are for {}",
            input.display(),
            log.info.serial,
            file.instrument.serial
        );
    }
    let corrector = Corrector::new(&file).with_context(|| format!("{}", coeffs.display()))?;
    let corrected = corrector.correct(&log, None);
    if corrected.g.is_empty() {
        bail!(
            "no sample of {} gets a corrected value: its {} continuous runs are all shorter than the derivative filter's {} samples (gaps, repeated times or too short)",
            input.display(),
            log.segments.len(),
            file.derivative.window
        );
    }
    let mut csv = String::with_capacity(corrected.g.len() * 100 + 64);
    csv.push_str("t_s");
    for c in Component::ALL {
        csv.push(',');
        csv.push_str(c.name());
    }
    csv.push_str(",ct\n");
    for (t, g) in corrected.t_s.iter().zip(&corrected.g) {
        let _ = write!(csv, "{t:.6}");
        for v in g {
            let _ = write!(csv, ",{v:.4}");
        }
        let _ = writeln!(csv, ",{:.4}", crate::geometry::ct(g));
    }
    crate::fsutil::write_atomically(out, csv.as_bytes())
        .with_context(|| format!("writing {}", out.display()))?;
    eprintln!(
        "wrote {} corrected samples to {}",
        corrected.g.len(),
        out.display()
    );
    Ok(())
}

fn simulate(args: &SimulateArgs) -> Result<()> {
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
    for (name, value, target, unit) in [
        (
            "--ground-offset-change-nt",
            args.ground_offset_change_nt,
            &mut r.ground_offset_change_nt,
            1.0,
        ),
        (
            "--ahrs-noise-deg",
            args.ahrs_noise_deg,
            &mut r.ahrs_noise_deg,
            1.0,
        ),
        ("--ahrs-lag-ms", args.ahrs_lag_ms, &mut r.ahrs_lag_s, 1e-3),
        (
            "--centre-motion-cm",
            args.centre_motion_cm,
            &mut r.centre_motion_m,
            1e-2,
        ),
        (
            "--offset-drift-nt",
            args.offset_drift_nt,
            &mut r.offset_drift_nt,
            1.0,
        ),
        (
            "--baseline-error-mm",
            args.baseline_error_mm,
            &mut r.baseline_error_m,
            1e-3,
        ),
        (
            "--bird-field-nt",
            args.bird_field_nt,
            &mut r.bird_field_nt,
            1.0,
        ),
    ] {
        if let Some(v) = value {
            if !(v.is_finite() && (0.0..=1e6).contains(&v)) {
                bail!("{name} must be zero or positive, got {v}");
            }
            *target = v * unit;
        }
    }
    if let Some(f) = args.ahrs_invalid {
        if !(0.0..=0.9).contains(&f) {
            bail!("--ahrs-invalid must be a fraction between 0 and 0.9, got {f}");
        }
        r.ahrs_invalid_fraction = f;
    }
    for (name, v) in [("--duration-s", s.duration_s), ("--rate-hz", s.rate_hz)] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be positive, got {v}");
        }
    }
    for (name, v) in [
        ("--noise-nt", s.noise_nt),
        ("--max-delay-ms", s.max_delay_s),
        ("--motion-scale", s.motion_scale),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} must be zero or positive, got {v}");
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
    for path in [args.out.clone(), sim::truth_path(&args.out)] {
        crate::fsutil::refuse_non_regular(&path)?;
        if path.exists() && !args.overwrite {
            bail!(
                "{} exists: give --overwrite to replace it (gradcal never replaces a file unasked)",
                path.display()
            );
        }
    }
    let truth = sim::write(&s, &args.out)?;
    eprintln!("wrote {} and {}", args.out.display(), truth.display());
    Ok(())
}
