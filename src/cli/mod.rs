//! The command line: the desktop app (no arguments), `--batch` (both stages headless, and the
//! report), `apply`, `simulate`, `validate`, `emulate` and `record`. Parsing is clap; each
//! command calls into the library and returns an error for `main` to print. Here: the
//! arguments, the dispatch and what the commands share; `batch.rs` is the batch job and its
//! printed tables, `commands.rs` `apply` and `simulate`, `values.rs` the numbers' ranges.

mod batch;
mod commands;
mod output;

use batch::{batch, validation_log, validation_table, validation_truth};
use commands::{apply, simulate};
mod values;
use values::{
    altitude_m, baseline_m, baseline_sd_mm, celsius_range, curvature_nt, fraction,
    head_difference_c, lag_s, rate_hz, scale_sd, seconds, seconds_range, share, speed,
    temperature_offset_nt, temperature_scale_ppm,
};

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use crate::solve::options::DEFAULTS;
use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::coefficients::CoefficientFile;
use crate::log::{self, Log};
use crate::progress::Progress;
use crate::sim;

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
    /// Replace an existing --out or --report that is not a coefficient file or report gradcal
    /// wrote (a log never).
    #[arg(long, requires = "batch")]
    pub overwrite: bool,
    /// Use flight samples at or above this altitude, m [default: automatic from the position topic].
    #[arg(long, requires = "batch", value_name = "M", conflicts_with = "flight_time", value_parser = altitude_m, allow_negative_numbers = true)]
    pub min_alt_m: Option<f64>,
    /// Use flight samples with log time in START:END, seconds.
    #[arg(long, requires = "batch", value_name = "START:END", value_parser = seconds_range, allow_hyphen_values = true)]
    pub flight_time: Option<(f64, f64)>,
    /// Highest derivative order tried per component (chosen from the data up to this).
    #[arg(long, requires = "batch", default_value_t = DEFAULTS.max_order as u8, value_parser = clap::value_parser!(u8).range(0..=10))]
    pub max_order: u8,
    /// Savitzky-Golay window, samples (odd).
    #[arg(long, requires = "batch", default_value_t = DEFAULTS.sg_window as u16, value_parser = clap::value_parser!(u16).range(3..=1001))]
    pub sg_window: u16,
    /// Savitzky-Golay polynomial order.
    #[arg(long, requires = "batch", default_value_t = DEFAULTS.sg_polyorder as u8, value_parser = clap::value_parser!(u8).range(0..=10))]
    pub sg_polyorder: u8,
    /// Largest relative uncertainty (one sigma) of a scale factor p accepted for export.
    #[arg(long, requires = "batch", default_value_t = DEFAULTS.max_p_uncertainty, value_parser = fraction)]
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
    #[arg(long, requires = "batch", value_name = "SD", default_value_t = DEFAULTS.fluxgate_scale_sd, value_parser = scale_sd)]
    pub fluxgate_scale_sd: f64,
    /// One-sigma uncertainty of each baseline in the info message, mm: no measurement here
    /// can see the baselines' common error, so it is part of every sigma.
    #[arg(long, requires = "batch", value_name = "MM", default_value_t = DEFAULTS.baseline_sd_mm, value_parser = baseline_sd_mm)]
    pub baseline_sd_mm: f64,
    /// Ground model: full-tensor mixing when the data determine it (auto), always (full-tensor),
    /// or one scale per component as the paper (scale-only).
    #[arg(long, requires = "batch", value_enum, default_value_t = ModelArg::Auto)]
    pub ground_model: ModelArg,
    /// A simulated ground log of another site (its truth file beside it): report the error of
    /// both ground models against the true tensor there.
    #[arg(long, requires = "batch", value_name = "LOG")]
    pub validate: Option<PathBuf>,
    /// The most fluxgate samples the solver keeps of one log: a longer log is thinned to runs
    /// of consecutive samples evenly over it (and a warning says so), so that memory stays
    /// bounded whatever its length.
    #[arg(long, requires = "batch", value_name = "N", default_value_t = crate::log::bounded::MAX_SAMPLES as u64, value_parser = clap::value_parser!(u64).range(crate::log::bounded::MIN_SAMPLES as u64..=crate::log::bounded::MAX_BUDGET as u64))]
    pub max_log_samples: u64,
    /// Only stage 1 (the flight): write its coefficients (all scales 1), e.g. for
    /// `record --coeffs` to show C_T live during the ground rotation.
    #[arg(long, requires = "batch", conflicts_with_all = ["ground", "validate"])]
    pub stage1_only: bool,
    /// Baselines (x, z), m, for a log without instrument info (a CSV log without an info
    /// row); a log's own info always wins. The app's Settings hold the same two.
    #[arg(long, requires = "batch", value_name = "M", default_value_t = 0.1, value_parser = baseline_m, allow_negative_numbers = true)]
    pub baseline_x_m: f64,
    #[arg(long, requires = "batch", value_name = "M", default_value_t = 0.1, value_parser = baseline_m, allow_negative_numbers = true)]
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
    /// The fluxgates' datasheet range of each axis's scale temperature coefficient (one
    /// sigma), ppm per degree: the prior that holds a term the logs do not determine.
    #[arg(long, requires = "batch", value_name = "PPM", default_value_t = DEFAULTS.temp_scale_sd_ppm, value_parser = temperature_scale_ppm)]
    pub temp_scale_sd_ppm: f64,
    /// ... and of each axis's offset temperature coefficient, nT per degree.
    #[arg(long, requires = "batch", value_name = "NT", default_value_t = DEFAULTS.temp_offset_sd_nt, value_parser = temperature_offset_nt)]
    pub temp_offset_sd_nt: f64,
    /// Each head's temperature terms as measured in a thermal chamber or by the maker, with
    /// their sigmas (a JSON file, docs/FORMATS.md): the priors in place of the datasheet's
    /// range (the logs tell a pair's two heads apart only weakly).
    #[arg(
        long,
        requires = "batch",
        value_name = "JSON",
        conflicts_with_all = ["no_temperature", "stage1_only"]
    )]
    pub head_terms: Option<PathBuf>,
    /// How long the heads' cores lag their temperature sensors, s [default: chosen from the
    /// logs].
    #[arg(long, requires = "batch", value_name = "S", value_parser = lag_s)]
    pub core_lag_s: Option<f64>,
    /// The heads' temperatures the survey expects, degrees C, LO:HI: the report says how much
    /// of it the calibration covers.
    #[arg(
        long,
        requires = "batch",
        value_name = "LO:HI",
        value_parser = celsius_range,
        allow_hyphen_values = true
    )]
    pub survey_temp_c: Option<(f64, f64)>,
    /// How far each head may stand otherwise to the others in the survey than in the
    /// calibration, degrees (sd): the survey's sigmas of the temperature terms assume it.
    #[arg(long, requires = "batch", value_name = "C", default_value_t = DEFAULTS.head_difference_sd_c, value_parser = head_difference_c)]
    pub head_difference_sd_c: f64,
    /// How far each axis's reading may curve with its head's temperature beyond the linear
    /// terms, nT per degree squared (sd): linear terms fitted on a cold flight and a warm
    /// ground miss a curve in between, and the survey's, the static rows' and the offset
    /// change's sigmas assume this much of one (0: heads known not to curve).
    #[arg(long, requires = "batch", value_name = "NT", default_value_t = DEFAULTS.temp_curvature_sd_nt, value_parser = curvature_nt)]
    pub temp_curvature_sd_nt: f64,
    /// Fit no temperature terms even when the logs have the heads' temperatures (a version 1
    /// file).
    #[arg(long, requires = "batch")]
    pub no_temperature: bool,
}

/// The `--ground-model` choices.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModelArg {
    Auto,
    FullTensor,
    ScaleOnly,
}

/// The subcommands (parsed once: the simulator's many options make one variant large, which
/// costs nothing here).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Apply a coefficient file to a log: corrected components and C_T per sample, CSV or MCAP.
    Apply {
        /// Coefficient file.
        #[arg(long, value_name = "JSON")]
        coeffs: PathBuf,
        /// Log to correct (MCAP or CSV).
        #[arg(long = "in", value_name = "LOG")]
        input: PathBuf,
        /// File to write: CSV (t_s,gxx,gyx,gzx,gxz,gyz,gzz,ct, nT/m), or for a name ending in
        /// .mcap an MCAP with the topic /gradiometer/tensor beside the input's own topics.
        #[arg(long, value_name = "CSV")]
        out: PathBuf,
        /// With a version 2 file on a log without head temperatures: take this one, degrees C,
        /// for every head.
        #[arg(long, value_name = "C", allow_hyphen_values = true)]
        assume_temp_c: Option<f64>,
        /// Replace an existing --out that is not corrected samples gradcal wrote (a log never).
        #[arg(long)]
        overwrite: bool,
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
        /// With a version 2 file on a log without head temperatures: take this one, degrees C,
        /// for every head.
        #[arg(long, value_name = "C", allow_hyphen_values = true)]
        assume_temp_c: Option<f64>,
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
    /// Each fluxgate axis's scale temperature coefficient, ppm per degree sd [default: 10].
    #[arg(long, value_name = "PPM")]
    pub temp_scale_ppm: Option<f64>,
    /// Each fluxgate axis's offset temperature coefficient, nT per degree sd [default: 0.1].
    #[arg(long, value_name = "NT")]
    pub temp_offset_nt: Option<f64>,
    /// Each axis's quadratic scale term, ppm per degree squared sd [default: 0.01].
    #[arg(long, value_name = "PPM")]
    pub temp_quadratic_ppm: Option<f64>,
    /// Each axis's quadratic offset term, nT per degree squared sd [default: 0.0005].
    #[arg(long, value_name = "NT")]
    pub temp_quadratic_offset_nt: Option<f64>,
    /// How long each head's core lags its temperature sensor, s [default: 150].
    #[arg(long, value_name = "S")]
    pub core_lag_s: Option<f64>,
    /// How much each head's core lag differs from the others', relative sd [default: 0.05].
    #[arg(long, value_name = "FRACTION")]
    pub core_lag_spread: Option<f64>,
    /// Each head's own departure from the instrument's temperature where it is mounted,
    /// degrees sd [default: 0.2] (it also changes by 0.1 from log to log, and by 0.4 in the
    /// sun on the ground).
    #[arg(long, value_name = "C")]
    pub head_spread_c: Option<f64>,
    /// What each head's temperature sensor reads to, degrees [default: 0.01] (a DS18B20-like
    /// sensor 0.0625, many 0.1).
    #[arg(long, value_name = "C")]
    pub temp_resolution_c: Option<f64>,
    /// Through how many equal first-order stages each head's core follows its sensor's
    /// housing [default: 1, the solver's model]; more: the same mean delay, a later and steeper
    /// start.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=8))]
    pub core_stages: Option<u32>,
    /// Every head at the instrument's one temperature, warming alike, its core at one lag (no
    /// spread between heads of any kind: a diagnostic of what the split of a pair's terms
    /// between its heads costs).
    #[arg(long, conflicts_with_all = ["head_spread_c", "core_lag_spread"])]
    pub heads_alike: bool,
    /// Each head's sensor reads its core's temperature, not its housing's (no real sensor
    /// does: a diagnostic of what SPEC 4's formula, taking the sensors' temperature, cannot
    /// follow while the heads warm or cool; the fluxgates' samples are the same).
    #[arg(long)]
    pub sensors_read_cores: bool,
    /// The heads' temperature at the start of the log, degrees C [default: 10 flight, 16
    /// ground, 10.5 with --survey-conditions].
    #[arg(long, value_name = "C", allow_negative_numbers = true)]
    pub head_temp_c: Option<f64>,
    /// The temperature the heads move towards, degrees C [default: -2 flight, 26 ground in
    /// the sun, 11.5 with --survey-conditions].
    #[arg(long, value_name = "C", allow_negative_numbers = true)]
    pub head_env_c: Option<f64>,
    /// How fast they move there, time constant s [default: 900 flight, 600 ground, 1800 with
    /// --survey-conditions].
    #[arg(long, value_name = "S")]
    pub head_time_constant_s: Option<f64>,
    /// An instrument without head temperature sensors: the log has no temperature (the
    /// effects stay).
    #[arg(long)]
    pub no_temperature_log: bool,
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
        Some(Command::Apply {
            coeffs,
            input,
            out,
            assume_temp_c,
            overwrite,
        }) => apply(&coeffs, &input, &out, assume_temp_c, overwrite),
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
                let mut text = String::new();
                if ports.is_empty() {
                    text.push_str(
                        "no serial ports listed (pseudo-terminals never are: give --port PATH)\n",
                    );
                }
                for p in ports {
                    text.push_str(&format!(
                        "{}\t{}\n",
                        crate::error::printable(&p.name),
                        crate::error::printable(&p.description)
                    ));
                }
                say(&text).context("writing the ports to standard output")?;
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
        Some(Command::Validate {
            coeffs,
            log,
            truth,
            assume_temp_c,
        }) => {
            let file = CoefficientFile::read(&coeffs)?;
            let log_path = log;
            let truth = validation_truth(&log_path, truth.as_deref())?;
            let log = validation_log(&log_path)?;
            let v = sim::validate::validate(&file, &log, &truth, assume_temp_c)
                .with_context(|| format!("validating on {}", log_path.display()))?;
            for w in &v.warnings {
                warn(w);
            }
            say(&validation_table(&[(coeffs.display().to_string(), &v)]))
                .context("writing the table to standard output")?;
            Ok(())
        }
        None if cli.batch => batch(&cli.batch_args),
        #[cfg(feature = "gui")]
        None => crate::gui::run(),
        #[cfg(not(feature = "gui"))]
        None => {
            use clap::CommandFactory;
            Cli::command().print_help()?;
            say("\n(no desktop app in this build: use --batch, apply or simulate)\n")?;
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

/// A file of the repository's fixtures, from the `fixtures/` folder in the working folder (as
/// `cargo run` and a checkout have it). Never a path of the machine the binary was built on: an
/// installed gradcal started elsewhere is told which options to give.
fn fixture(name: &str) -> Result<PathBuf> {
    let local = Path::new("fixtures").join(name);
    if local.is_file() {
        return Ok(local);
    }
    bail!(
        "no logs given and no {} here to fall back on: give --flight FILE --ground FILE (or run in a checkout of gradcal, whose fixtures/ are the default)",
        local.display()
    )
}

pub(crate) use crate::error::warn;

/// A command's output on standard output, written and flushed: the error when it cannot take
/// it (a full disk, a closed pipe), never a panic.
pub(crate) fn say(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes())?;
    out.flush()
}

/// The output of a command whose files are written: a standard output that cannot take it is
/// said on standard error, and the files stay.
pub(crate) fn say_after_writing(text: &str, written: &[&Path]) {
    if let Err(e) = say(text) {
        let files: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
        warn(&format!(
            "standard output could not be written ({e}); {} written",
            files.join(" and ")
        ));
    }
}

fn import(path: &Path, what: &str, max_samples: u64, progress: &dyn Progress) -> Result<Log> {
    let max = usize::try_from(max_samples).unwrap_or(usize::MAX);
    let (log, _) = log::bounded::import_bounded(path, progress, max)
        .with_context(|| format!("importing the {what} log"))?;
    for w in &log.warnings {
        warn(w);
    }
    Ok(log)
}
