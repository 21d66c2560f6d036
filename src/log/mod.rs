//! Flight and ground logs (SPEC.md section 2) in one in-memory form: fluxgate samples with
//! times, attitude and position aligned to them, instrument info, and the continuous segments
//! that derivatives may not straddle. [`import`] reads MCAP or CSV; [`mcap::write`] writes MCAP.

pub mod bounded;
pub mod csv;
mod cutter;
mod fastjson;
pub mod glitch;
pub mod mcap;
pub mod stream;
pub mod temperature;

pub use temperature::HeadTemperatures;

use std::fmt::Write as _;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::Invalid;
use crate::geometry::{Baselines, Fluxgates};

/// Topic of the fluxgate samples.
pub const TOPIC_FLUXGATES: &str = "/gradiometer/fluxgates";
/// Topic of the AHRS attitude.
pub const TOPIC_ATTITUDE: &str = "/ahrs/attitude";
/// The altitudes a position may have, m: the Dead Sea shore to well above any survey aircraft.
const MIN_ALTITUDE_M: f64 = -1_000.0;
const MAX_ALTITUDE_M: f64 = 20_000.0;

/// Topic of the GNSS position.
pub const TOPIC_POSITION: &str = "/gnss/position";
/// Topic of the instrument info.
pub const TOPIC_INFO: &str = "/gradiometer/info";
/// Topic of the heads' temperatures (housekeeping, about once a second).
pub const TOPIC_TEMPERATURE: &str = "/gradiometer/temperature";
/// gradcal's extension topic: the total field at the ground rotation point, measured by the
/// operator (e.g. with a proton magnetometer), `{"total_field_nT": F}`.
pub const TOPIC_SITE_FIELD: &str = "/site/total_field";
/// gradcal's extension topic (docs/SPEC.md): `apply`'s corrected components and `C_T`, one
/// message per corrected sample at the sample's time.
pub const TOPIC_TENSOR: &str = "/gradiometer/tensor";

/// The range a total-field reading must lie in, nT: the Earth's field is 22,000-67,000 nT,
/// and local sources move it, but a value outside this is a typing or unit mistake.
pub const TOTAL_FIELD_RANGE_NT: std::ops::RangeInclusive<f64> = 1_000.0..=100_000.0;

/// The one rule for a total-field reading, wherever it comes from (the command line, the app,
/// the ground log's topic): a finite number of nT in [`TOTAL_FIELD_RANGE_NT`].
pub fn plausible_total_field_nt(value: f64) -> Result<f64, Invalid> {
    if value.is_finite() && TOTAL_FIELD_RANGE_NT.contains(&value) {
        Ok(value)
    } else {
        Err(Invalid(format!(
            "a total field must be a number of nT between {:.0} and {:.0}, not {}",
            TOTAL_FIELD_RANGE_NT.start(),
            TOTAL_FIELD_RANGE_NT.end(),
            crate::decimal::given(value)
        )))
    }
}

/// A total field reading further than this share from the fluxgates' own is a slip
/// ([`total_field_slip`]): their scales are within a few per cent of 1, a nearby car moves the
/// field by a few hundred nT, and a digit dropped moves it ninefold.
pub const TOTAL_FIELD_SLIP: f64 = 0.05;

/// What one sample's fluxgates read of the total field, nT: the median of the heads'
/// magnitudes that read (a dead head reading zeros, a clamped one: none decides it alone);
/// `None` without any.
pub fn field_read_nt(b_nt: &crate::geometry::Fluxgates) -> Option<f64> {
    let mut heads: Vec<f64> = b_nt
        .iter()
        .map(|b| b.iter().map(|v| v * v).sum::<f64>().sqrt())
        .filter(|m| m.is_finite() && *m > 0.0)
        .collect();
    heads.sort_by(f64::total_cmp);
    match heads.len() {
        0 => None,
        n if n % 2 == 1 => Some(heads[n / 2]),
        n => Some(0.5 * (heads[n / 2 - 1] + heads[n / 2])),
    }
}

/// Where a total field reading `given_nt` is further than [`TOTAL_FIELD_SLIP`] from the
/// `read_nt` the fluxgates read `when` ("now", "in ground.mcap"), in words: a slip of the
/// keyboard (a digit dropped). `None` where it agrees.
pub fn total_field_slip(given_nt: f64, read_nt: f64, when: &str) -> Option<String> {
    let off = given_nt / read_nt - 1.0;
    (off.abs() > TOTAL_FIELD_SLIP).then(|| {
        format!(
            "the total field reading, {given_nt:.1} nT, is {:.1} % from the {read_nt:.0} nT the fluxgates read {when} (their scales are within a few per cent of 1): check it (a digit dropped or swapped?)",
            100.0 * off.abs()
        )
    })
}

/// [`plausible_total_field_nt`] for typed text.
pub fn parse_total_field_nt(text: &str) -> Result<f64, Invalid> {
    let value: f64 = text.trim().parse().map_err(|_| {
        Invalid(format!(
            "a total field must be a number of nT, not {text:?}"
        ))
    })?;
    plausible_total_field_nt(value)
}

/// [`parse_total_field_nt`] for a field that may be left empty: empty (or blanks) is no
/// reading.
pub fn parse_optional_total_field_nt(text: &str) -> Result<Option<f64>, Invalid> {
    match text.trim() {
        "" => Ok(None),
        t => parse_total_field_nt(t).map(Some),
    }
}

/// Instrument identity and geometry (`gradcal.InstrumentInfo`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstrumentInfo {
    #[serde(default)]
    pub serial: String,
    #[serde(default)]
    pub firmware: String,
    #[serde(default = "default_baseline")]
    pub baseline_x_m: f64,
    #[serde(default = "default_baseline")]
    pub baseline_z_m: f64,
    /// Nominal rate, sent in the serial info frame; not part of the MCAP schema.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
}

fn default_baseline() -> f64 {
    0.1
}

impl Default for InstrumentInfo {
    fn default() -> Self {
        InstrumentInfo {
            serial: String::new(),
            firmware: String::new(),
            baseline_x_m: default_baseline(),
            baseline_z_m: default_baseline(),
            rate_hz: None,
        }
    }
}

impl InstrumentInfo {
    /// The two baselines.
    pub fn baselines(&self) -> Baselines {
        Baselines {
            x_m: self.baseline_x_m,
            z_m: self.baseline_z_m,
        }
    }
}

/// Attitude in degrees, roll, pitch, yaw (SPEC.md section 1).
pub type AttitudeDeg = [f64; 3];
/// Position: latitude and longitude in degrees, altitude in metres.
pub type Position = [f64; 3];

/// The horizontal distance between two positions, m (a flat earth around `a`: for the metres
/// to kilometres a log's positions move between neighbours or about their middle; across the
/// antimeridian the short way round).
pub fn horizontal_distance_m(a: Position, b: Position) -> f64 {
    let metres_per_degree = 111_320.0;
    let north = (b[0] - a[0]) * metres_per_degree;
    let east_deg = (b[1] - a[1] + 180.0).rem_euclid(360.0) - 180.0;
    let east = east_deg * metres_per_degree * a[0].to_radians().cos();
    north.hypot(east)
}

/// One imported log.
#[derive(Debug, Clone, Default)]
pub struct Log {
    /// Where it came from, for messages.
    pub source: PathBuf,
    /// SHA-256 of the file as it was imported (hex); empty for a log made in memory.
    pub sha256: String,
    /// Sample times, seconds, non-decreasing.
    pub t_s: Vec<f64>,
    /// Raw readings per sample.
    pub b_nt: Vec<Fluxgates>,
    /// Attitude interpolated to every sample, when the log has attitude; `None` at samples
    /// where the AHRS gave none (marked invalid, or a hole in its topic).
    pub attitude_deg: Option<Vec<Option<AttitudeDeg>>>,
    /// Position interpolated to every sample, when the log has position.
    pub position: Option<Vec<Position>>,
    /// The fluxgate heads' temperatures, when the log has them (SPEC.md section 2).
    pub temperature: Option<HeadTemperatures>,
    pub info: InstrumentInfo,
    /// Whether `info` came from the log (an info record); otherwise it is the default.
    pub info_in_log: bool,
    /// Continuous runs of samples: no gap in `seq` or time inside one.
    pub segments: Vec<Range<usize>>,
    /// Sample rate from the timestamps ([`sample_rate_hz`]).
    pub sample_rate_hz: f64,
    /// Total field at the rotation point, nT, when the log carries it ([`TOPIC_SITE_FIELD`]).
    pub site_total_field_nt: Option<f64>,
    /// Things the user should know that did not stop the import (truncation, gaps).
    pub warnings: Vec<String>,
}

impl Log {
    /// Gives the log these baselines (x, z, m) when it carries no instrument info (a CSV log
    /// without an info row); returns whether it did. The app passes its settings, `--batch`
    /// its `--baseline-x-m` / `--baseline-z-m`.
    pub fn baselines_when_missing(&mut self, baselines_m: (f64, f64)) -> bool {
        if self.info_in_log {
            return false;
        }
        (self.info.baseline_x_m, self.info.baseline_z_m) = baselines_m;
        true
    }
}

/// How far a log's baselines may be from those used before they are said to contradict them,
/// m: the info message gives nominal lengths, so anything beyond rounding is another
/// instrument or a mistyped setting.
pub const BASELINE_TOLERANCE_M: f64 = 1e-4;

/// How instrument `this` (serial, baselines) differs from `expected`, in words ("EMU-7, not
/// SIM-0001"; "baselines of 1.0000 and 0.1000 m, not 0.1000 and 0.1000 m"); `None` when they
/// agree as far as both are known (an empty serial is unknown).
pub fn other_instrument(this: (&str, Baselines), expected: (&str, Baselines)) -> Option<String> {
    let mut differences = Vec::new();
    if !this.0.is_empty() && !expected.0.is_empty() && this.0 != expected.0 {
        differences.push(format!("{}, not {}", this.0, expected.0));
    }
    let (a, b) = (this.1, expected.1);
    if (a.x_m - b.x_m).abs().max((a.z_m - b.z_m).abs()) > BASELINE_TOLERANCE_M {
        differences.push(format!(
            "baselines of {:.4} and {:.4} m, not {:.4} and {:.4} m",
            a.x_m, a.z_m, b.x_m, b.z_m
        ));
    }
    (!differences.is_empty()).then(|| differences.join("; "))
}

impl Log {
    /// The warning when the log's own instrument info gives other baselines than `used`, the
    /// ones the computation takes from `used_from` ("the flight", "the coefficient file");
    /// `None` when they agree or the log carries no info.
    pub fn baselines_contradict(&self, used: Baselines, used_from: &str) -> Option<String> {
        let own = self.info.baselines();
        let apart = (own.x_m - used.x_m).abs().max((own.z_m - used.z_m).abs());
        (self.info_in_log && apart > BASELINE_TOLERANCE_M).then(|| {
            format!(
                "{}: its instrument info gives baselines of {:.4} m (x) and {:.4} m (z) but {used_from} has {:.4} m and {:.4} m; {used_from}'s are used: if the log's are right, it is from another instrument or {used_from} was made with the wrong baselines",
                self.source.display(),
                own.x_m,
                own.z_m,
                used.x_m,
                used.z_m
            )
        })
    }
}

/// Why a log could not be imported. Every message names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    #[error("cannot read {path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot write {path}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot write {path} as MCAP")]
    WriteMcap {
        path: String,
        source: ::mcap::McapError,
    },
    #[error("{path}: {reason}")]
    Invalid { path: String, reason: String },
    /// As `Invalid`, with a reader's own words as the details.
    #[error("{path}: {reason}")]
    Unreadable {
        path: String,
        reason: String,
        #[source]
        details: crate::error::Details,
    },
}

impl LogError {
    pub(crate) fn invalid(path: &Path, reason: impl Into<String>) -> LogError {
        LogError::Invalid {
            path: path.display().to_string(),
            reason: reason.into(),
        }
    }
}

/// Reads a log, MCAP or CSV, told apart by the file's first bytes.
pub fn import(path: &Path) -> Result<Log, LogError> {
    import_with(path, &crate::progress::Silent)
}

/// [`import`], reporting bytes read to `progress`.
pub fn import_with(path: &Path, progress: &dyn crate::progress::Progress) -> Result<Log, LogError> {
    let is_mcap = starts_as_mcap(path)?;
    let (log, sha256) = hashed_beside(path, || {
        if is_mcap {
            mcap::read(path, progress)
        } else {
            csv::read(path, progress)
        }
    });
    let mut log = log?;
    log.sha256 = sha256?;
    Ok(log)
}

/// What `read` gives, and the SHA-256 (hex) of the file at `path` taken beside it on a thread
/// of its own: the coefficient file names its inputs by it, and taken while the log is read it
/// is the hash of what was read, not of what the file holds later.
pub(crate) fn hashed_beside<T>(
    path: &Path,
    read: impl FnOnce() -> T,
) -> (T, Result<String, LogError>) {
    let (read, sha256) = std::thread::scope(|scope| {
        let hash = std::thread::Builder::new()
            .name("hash-log".into())
            .spawn_scoped(scope, || crate::fsutil::sha256_hex(path))
            .expect("spawning a worker thread");
        let read = read();
        (read, hash.join().expect("hashing does not panic"))
    });
    let sha256 = sha256.map_err(|source| LogError::Io {
        path: path.display().to_string(),
        source,
    });
    (read, sha256)
}

/// Whether the log at `path` is MCAP (its first bytes) rather than CSV; an error for a path that
/// is not a regular file or cannot be read.
pub fn starts_as_mcap(path: &Path) -> Result<bool, LogError> {
    use std::io::Read;
    let io = |source| LogError::Io {
        path: path.display().to_string(),
        source,
    };
    crate::fsutil::require_regular_input(path).map_err(io)?;
    let mut head = Vec::with_capacity(5);
    std::fs::File::open(path)
        .map_err(io)?
        .take(5)
        .read_to_end(&mut head)
        .map_err(io)?;
    Ok(head == b"\x89MCAP")
}

/// Raw streams as a reader collects them, before alignment.
#[derive(Debug, Default)]
pub(crate) struct RawStreams {
    pub t_s: Vec<f64>,
    pub seq: Option<Vec<u64>>,
    pub b_nt: Vec<Fluxgates>,
    pub attitude: Vec<(f64, AttitudeDeg)>,
    pub position: Vec<(f64, Position)>,
    /// Housekeeping records: time and each head's temperature (NaN: none).
    pub temperature: Vec<(f64, [f64; 4])>,
    pub info: Option<InstrumentInfo>,
    pub site_total_field_nt: Option<f64>,
    pub warnings: Vec<String>,
    /// Attitude records without a finite value, left out.
    pub skipped_attitude: usize,
    /// What became of the housekeeping records ([`RawStreams::push_temperature`]).
    pub housekeeping: Housekeeping,
    /// The range of each head's readings in the first and the last temperature record's
    /// quarter second ([`RawStreams::push_temperature`]; `None`: only the record's own).
    first_range: Option<Ranges>,
    last_range: Option<Ranges>,
    /// The MCAP messages of every topic but the fluxgates', as read, when a streamed log's
    /// consumer copies them (`None`: not kept).
    pub passed: Option<Passed>,
}

/// MCAP messages handed on untouched, and the channels they are on (each channel with the
/// first of its messages).
#[derive(Debug, Default)]
pub struct Passed {
    pub channels: Vec<PassedChannel>,
    /// Channel id, log time (ns) and where its body is in `data`, of each message in file order.
    pub messages: Vec<(u16, u64, Range<usize>)>,
    /// The messages' bodies, one after the other.
    pub data: Vec<u8>,
}

impl Passed {
    /// The messages: channel id, log time (ns) and body.
    pub fn iter(&self) -> impl Iterator<Item = (u16, u64, &[u8])> {
        self.messages
            .iter()
            .map(|(c, t, r)| (*c, *t, &self.data[r.clone()]))
    }
}

/// A channel of passed messages as its file describes it.
#[derive(Debug, Clone)]
pub struct PassedChannel {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// Its metadata, key and value.
    pub metadata: Vec<(String, String)>,
    /// Name, encoding and data of its schema.
    pub schema: Option<(String, String, Vec<u8>)>,
}

/// The largest reading any fluxgate gives, nT (ten times the Earth's field): beyond it a
/// reading is over range.
pub const MAX_READING_NT: f64 = 1e6;

/// Status bit 2 of a sample (SPEC.md section 3): a fluxgate over range.
pub const STATUS_OVER_RANGE: u16 = 1 << 2;

/// Housekeeping records in one quarter second of the log's clock (`floor(t / this)`) are
/// merged into its first, s: SPEC 2's heads' temperatures come about once a second, and a
/// log of thousands a second (or millions at one time) must not cost memory and time without
/// end. (A grid, not a distance from the last record: where a reader's threads split the log
/// makes no difference.)
pub const TEMPERATURE_SPACING_S: f64 = 0.25;

/// Two readings of one head in one quarter second that differ by more than this, degrees,
/// contradict each other: that head has no reading there (which of them is right is not
/// known; a sensor's noise is hundredths of a degree).
pub const TEMPERATURE_CONTRADICTION_C: f64 = 1.0;

/// Tenths of the records that must have been merged into others before a warning says so.
const MERGED_WORTH_A_WORD: usize = 9;

/// Each head's lowest and highest reading in a record's quarter second (NaN: none).
pub(crate) type Ranges = [(f64, f64); 4];

/// What became of a log's housekeeping records, counted (a log's pieces' add up).
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub(crate) struct Housekeeping {
    /// Records taken, and merged into the one before ([`TEMPERATURE_SPACING_S`]).
    pub records: usize,
    pub merged: usize,
    /// Quarter seconds in which a head's readings contradict each other (per head), and the
    /// largest difference, degrees.
    pub contradicted: usize,
    pub contradiction_c: f64,
    /// Head readings outside [`temperature::READING_RANGE_C`] (a finite number no sensor
    /// gives), taken as none.
    pub out_of_range: usize,
    /// Head readings taken as a sensor's glitches ([`temperature::SPIKE_C`]) within the
    /// samples' time.
    pub spikes: usize,
    /// Steps in a head's readings ([`temperature::Step`]) within the samples' time, and the
    /// largest.
    pub steps: usize,
    pub largest_step: Option<temperature::Step>,
}

impl Housekeeping {
    pub fn add(&mut self, next: Housekeeping) {
        self.records += next.records;
        self.merged += next.merged;
        self.contradicted += next.contradicted;
        self.contradiction_c = self.contradiction_c.max(next.contradiction_c);
        self.out_of_range += next.out_of_range;
        self.spikes += next.spikes;
        self.steps += next.steps;
        self.note_largest(next.largest_step);
    }

    fn note_largest(&mut self, step: Option<temperature::Step>) {
        self.largest_step = temperature::Step::largest(self.largest_step.iter().chain(&step));
    }

    /// The warnings, in words.
    fn words(&self, path: &Path) -> Vec<String> {
        let mut out = Vec::new();
        let (lo, hi) = (
            temperature::READING_RANGE_C.start(),
            temperature::READING_RANGE_C.end(),
        );
        if self.out_of_range > 0 {
            out.push(format!(
                "{}: {} head temperature readings outside {lo:.0} to {hi:.0} degrees C were taken as no reading (a broken sensor, or not degrees Celsius)",
                path.display(),
                self.out_of_range
            ));
        }
        if self.spikes > 0 {
            out.push(format!(
                "{}: {} head temperature readings stood more than {:.0} degrees from the same head's readings within {:.0} s around them and were taken as a sensor's glitches (no reading)",
                path.display(),
                self.spikes,
                temperature::SPIKE_C,
                temperature::SPIKE_WINDOW_S / 2.0
            ));
        }
        if let Some(s) = self.largest_step {
            let others = match self.steps {
                1 => String::new(),
                n => format!(
                    " ({n} steps of over {:.0} degrees in all)",
                    temperature::SPIKE_C
                ),
            };
            out.push(format!(
                "{}: {}{others}: {}; a fit of the cores' lag may be off: look at the heads' temperatures there, and record a ground rotation again in one go, or give a flight a time range on one side of it",
                path.display(),
                s.words(),
                temperature::STEP_WHY
            ));
        }
        // Merging loses nothing worth a word at a few records a second (10 Hz housekeeping,
        // each head in a frame of its own): only where they come by the dozen.
        if self.merged > MERGED_WORTH_A_WORD * self.records / 10 {
            out.push(format!(
                "{}: {} housekeeping records came in the same {TEMPERATURE_SPACING_S} s as the one before and were merged into it (the heads' temperatures come about once a second)",
                path.display(),
                self.merged
            ));
        }
        if self.contradicted > 0 {
            out.push(format!(
                "{}: {} times a head's temperature readings in the same {TEMPERATURE_SPACING_S} s contradict each other (by up to {:.1} degrees): which is right is not known, so that head has no temperature there",
                path.display(),
                self.contradicted,
                self.contradiction_c
            ));
        }
        out
    }
}

/// The quarter second a housekeeping record's time falls in.
fn temperature_cell(t_s: f64) -> f64 {
    (t_s / TEMPERATURE_SPACING_S).floor()
}

/// Merges the readings `new` of a quarter second, whose ranges are `new_range` (the
/// readings themselves when `None`), into the record `value` of the same quarter second with
/// the ranges `range`: each head keeps its first reading unless its readings there contradict
/// each other (then none), and `counts` counts the quarter seconds newly contradicted.
fn merge_readings(
    value: &mut [f64; 4],
    range: &mut Ranges,
    new: [f64; 4],
    new_range: Option<&Ranges>,
    counts: &mut Housekeeping,
) {
    let contradicted = |(lo, hi): (f64, f64)| hi - lo > TEMPERATURE_CONTRADICTION_C;
    for h in 0..4 {
        let theirs = new_range.map_or((new[h], new[h]), |r| r[h]);
        if theirs.0.is_nan() {
            continue;
        }
        let (was, was_theirs) = (contradicted(range[h]), contradicted(theirs));
        let (lo, hi) = range[h];
        range[h] = if lo.is_nan() {
            theirs
        } else {
            (lo.min(theirs.0), hi.max(theirs.1))
        };
        let now = contradicted(range[h]);
        // Each quarter second and head counted once, wherever its readings were first joined.
        counts.contradicted = (counts.contradicted + usize::from(now))
            .saturating_sub(usize::from(was) + usize::from(was_theirs));
        if now {
            counts.contradiction_c = counts.contradiction_c.max(range[h].1 - range[h].0);
            value[h] = f64::NAN;
        } else if value[h].is_nan() {
            value[h] = new[h];
        }
    }
}

impl RawStreams {
    /// Takes one housekeeping record at `t_s`: each head's temperature, NaN where it has no
    /// reading. A value outside [`temperature::READING_RANGE_C`] is none (counted); a record in
    /// the same quarter second as the last ([`TEMPERATURE_SPACING_S`]) is merged into it
    /// ([`merge_readings`]).
    pub fn push_temperature(&mut self, t_s: f64, mut temp_c: [f64; 4]) {
        for v in &mut temp_c {
            if v.is_finite() && !temperature::READING_RANGE_C.contains(v) {
                self.housekeeping.out_of_range += 1;
            }
            if !temperature::READING_RANGE_C.contains(v) {
                *v = f64::NAN;
            }
        }
        self.housekeeping.records += 1;
        self.join_temperature(vec![(t_s, temp_c)], None, None);
    }

    /// Appends the housekeeping records of `next`, read after these (a reader's helper
    /// thread's chunk), as if they had been read one after the other here.
    pub(crate) fn append_temperature(&mut self, next: &mut RawStreams) {
        self.housekeeping
            .add(std::mem::take(&mut next.housekeeping));
        let (first, last) = (next.first_range.take(), next.last_range.take());
        self.join_temperature(std::mem::take(&mut next.temperature), first, last);
    }

    /// Appends the housekeeping `records` (time order, each in a quarter second of its own)
    /// with the ranges of their first and last record's quarter seconds: the first merged into
    /// the last record here where they share one, as if read one after the other.
    fn join_temperature(
        &mut self,
        records: Vec<(f64, [f64; 4])>,
        first_range: Option<Ranges>,
        last_range: Option<Ranges>,
    ) {
        let n = records.len();
        let mut records = records.into_iter();
        let Some((t, first)) = records.next() else {
            return;
        };
        // (A time past any quarter second's number, or none, joins nothing.)
        let cell = temperature_cell(t);
        let joins = cell.is_finite()
            && self
                .temperature
                .last()
                .is_some_and(|(t_last, _)| temperature_cell(*t_last) == cell);
        let own_range = |r: &[f64; 4]| r.map(|v| (v, v));
        if joins {
            let (_, last) = self.temperature.last_mut().expect("a last record");
            let range = self.last_range.get_or_insert_with(|| own_range(last));
            let theirs = if n == 1 {
                last_range.or(first_range)
            } else {
                first_range
            };
            merge_readings(last, range, first, theirs.as_ref(), &mut self.housekeeping);
            self.housekeeping.merged += 1;
        } else {
            if self.temperature.len() == 1 {
                self.first_range = self.last_range.take();
            }
            self.temperature.push((t, first));
            self.last_range = if n == 1 {
                last_range.or(first_range)
            } else {
                first_range
            };
        }
        if n > 1 {
            if self.temperature.len() == 1 {
                self.first_range = self.last_range.take();
            }
            self.temperature.extend(records);
            self.last_range = last_range;
        }
    }

    /// Takes one fluxgate sample: a reading that is not a finite number or beyond
    /// [`MAX_READING_NT`], or a sample whose status says a fluxgate is over range, stays in the
    /// log as a gap (every value NaN).
    pub fn push_fluxgates(&mut self, t_s: f64, mut b_nt: Fluxgates, status: Option<u16>) {
        if status.is_some_and(|s| s & STATUS_OVER_RANGE != 0)
            || !b_nt
                .as_flattened()
                .iter()
                .all(|v| v.is_finite() && v.abs() <= MAX_READING_NT)
        {
            b_nt = [[f64::NAN; 3]; 4];
        }
        self.t_s.push(t_s);
        self.b_nt.push(b_nt);
    }

    /// Aligns attitude and position to the fluxgate times and finds the segments.
    pub fn into_log(self, path: &Path) -> Result<Log, LogError> {
        let n = self.t_s.len();
        let (mut log, tally) = self.into_log_within(path, 0..n, None)?;
        log.warnings = tally.words(path);
        Ok(log)
    }

    /// [`RawStreams::into_log`] without the warnings: what they count, counted over the samples
    /// `own` (a piece of a streamed log counts only its own, not the context around them).
    /// `rate_hz` is the log's rate when known (a streamed log's, from its first piece); else it
    /// is found from these samples.
    pub(crate) fn into_log_within(
        self,
        path: &Path,
        own: Range<usize>,
        rate_hz: Option<f64>,
    ) -> Result<(Log, Tally), LogError> {
        self.into_log_as(path, own, rate_hz, true)
    }

    /// A piece of a streamed log its consumer will not keep (a thinned log's,
    /// [`stream::Piece::skimmed`]): counted as [`RawStreams::into_log_within`] counts it, but
    /// for the glitches, which are not looked for; its log has the heads' temperature records,
    /// the instrument's description and the site's total field, and no samples.
    pub(crate) fn into_skimmed_within(
        self,
        path: &Path,
        own: Range<usize>,
        rate_hz: Option<f64>,
    ) -> Result<(Log, Tally), LogError> {
        self.into_log_as(path, own, rate_hz, false)
    }

    fn into_log_as(
        mut self,
        path: &Path,
        own: Range<usize>,
        rate_hz: Option<f64>,
        whole: bool,
    ) -> Result<(Log, Tally), LogError> {
        let n = self.t_s.len();
        if n < 2 {
            return Err(LogError::invalid(
                path,
                format!("has {n} fluxgate samples; at least 2 are needed"),
            ));
        }
        let sample_rate_hz = match rate_hz {
            Some(r) => r,
            None => sample_rate_hz(&self.t_s).ok_or_else(|| {
                LogError::invalid(path, "all fluxgate samples have the same time")
            })?,
        };
        let mut segments = without_gap_samples(
            find_segments(&self.t_s, self.seq.as_deref(), sample_rate_hz),
            &self.b_nt,
        );
        let mut tally = Tally {
            reader: std::mem::take(&mut self.warnings),
            samples: own.len(),
            gap_samples: self.b_nt[own.clone()]
                .iter()
                .filter(|b| b[0][0].is_nan())
                .count(),
            skipped_attitude: self.skipped_attitude,
            housekeeping: self.housekeeping,
            ..Tally::default()
        };
        let glitches = if whole {
            glitch::find(&self.b_nt, &segments)
        } else {
            Vec::new()
        };
        if !glitches.is_empty() {
            for g in &glitches {
                self.b_nt[g.sample] = [[f64::NAN; 3]; 4];
            }
            segments = without_gap_samples(segments, &self.b_nt);
        }
        if whole {
            tally.glitches.checked = own.len();
        }
        for g in glitches.into_iter().filter(|g| own.contains(&g.sample)) {
            tally.glitches.note(self.t_s[g.sample], g);
        }
        tally.repeated = (own.start.max(1)..own.end)
            .filter(|&i| self.t_s[i] == self.t_s[i - 1])
            .count();
        // Every start of a segment after the log's first is a gap (a piece's first sample is
        // the start of its context, not a segment's of its own).
        tally.segment_starts = segments.iter().filter(|s| own.contains(&s.start)).count();
        // This piece's own samples' time (its context's are the pieces' around it).
        let own_time = self
            .t_s
            .get(own.start)
            .zip(own.end.checked_sub(1).and_then(|i| self.t_s.get(i)))
            .map(|(a, b)| *a..=*b);
        if !whole {
            // Nothing of its samples is kept.
            self.t_s.clear();
            self.b_nt.clear();
            segments.clear();
        }
        let attitude_deg = (!self.attitude.is_empty() && whole)
            .then(|| interpolate_where_sampled(&self.attitude, &self.t_s, &[true, false, true]));
        // A fix off the Earth (a latitude beyond 90 degrees, an altitude of 1e308 m) is no
        // position: it would reach the altitude selection and the report's track.
        let mut positions = self.position;
        let before = positions.len();
        positions.retain(|(_, p)| {
            (-90.0..=90.0).contains(&p[0])
                && (-360.0..=360.0).contains(&p[1])
                && (MIN_ALTITUDE_M..=MAX_ALTITUDE_M).contains(&p[2])
        });
        tally.positions_off = before - positions.len();
        let position = (!positions.is_empty() && whole)
            .then(|| interpolate(&positions, &self.t_s, &[false, true, false]));
        let temperature = (!self.temperature.is_empty())
            .then(|| HeadTemperatures::new(self.temperature, &self.t_s));
        // The glitches among the readings of this piece's own samples' time.
        if let (Some(t), Some(own_time)) = (&temperature, own_time) {
            tally.housekeeping.spikes += t
                .spikes
                .iter()
                .filter(|(at, _)| own_time.contains(at))
                .count();
            for step in t.steps.iter().filter(|s| own_time.contains(&s.t_s)) {
                tally.housekeeping.steps += 1;
                tally.housekeeping.note_largest(Some(*step));
            }
        }
        let log = Log {
            source: path.to_path_buf(),
            // Set by the import, which hashes the file beside the parse.
            sha256: String::new(),
            t_s: self.t_s,
            b_nt: self.b_nt,
            attitude_deg,
            position,
            temperature,
            info_in_log: self.info.is_some(),
            info: self.info.unwrap_or_default(),
            segments,
            sample_rate_hz,
            site_total_field_nt: self.site_total_field_nt,
            warnings: Vec::new(),
        };
        Ok((log, tally))
    }
}

/// What an import says to the user, counted: the reader's own warnings (damage, truncation),
/// then glitches, repeated times, samples without a reading, attitude left out, gaps and
/// positions off the Earth. Counts of a log's pieces add up to the whole log's.
#[derive(Debug, Default)]
pub(crate) struct Tally {
    pub reader: Vec<String>,
    /// Fluxgate samples counted.
    pub samples: usize,
    pub glitches: Glitches,
    pub repeated: usize,
    pub gap_samples: usize,
    pub skipped_attitude: usize,
    pub housekeeping: Housekeeping,
    /// Starts of continuous runs: one more than the gaps.
    pub segment_starts: usize,
    pub positions_off: usize,
}

/// The glitches the check found, counted; a log's pieces' add up to the whole log's.
#[derive(Debug, Default, Clone)]
pub(crate) struct Glitches {
    pub count: usize,
    /// The first ones (up to [`NAMED_GLITCHES`]) with their samples' times.
    pub first: Vec<(f64, glitch::Glitch)>,
    /// Per head.
    pub heads: [usize; 4],
    /// Samples the check looked at (a thinned log's skimmed runs are not looked at).
    pub checked: usize,
}

/// Glitches named in the warning; the rest are counted.
const NAMED_GLITCHES: usize = 3;

impl Glitches {
    fn note(&mut self, t_s: f64, g: glitch::Glitch) {
        self.count += 1;
        self.heads[g.head] += 1;
        if self.first.len() < NAMED_GLITCHES {
            self.first.push((t_s, g));
        }
    }

    /// Adds those of the piece after this one's.
    pub fn add(&mut self, next: Glitches) {
        self.count += next.count;
        for (a, b) in self.heads.iter_mut().zip(next.heads) {
            *a += b;
        }
        let room = NAMED_GLITCHES - self.first.len();
        self.first.extend(next.first.into_iter().take(room));
        self.checked += next.checked;
    }
}

impl Tally {
    /// Adds the counts of the piece after this one's.
    pub fn add(&mut self, next: Tally) {
        self.reader.extend(next.reader);
        self.samples += next.samples;
        self.glitches.add(next.glitches);
        self.repeated += next.repeated;
        self.gap_samples += next.gap_samples;
        self.skipped_attitude += next.skipped_attitude;
        self.housekeeping.add(next.housekeeping);
        self.segment_starts += next.segment_starts;
        self.positions_off += next.positions_off;
    }

    /// The gaps between continuous runs.
    pub fn gaps(&self) -> usize {
        self.segment_starts.saturating_sub(1)
    }

    /// The warnings, in words, in the order above.
    pub fn words(mut self, path: &Path) -> Vec<String> {
        let mut warnings = std::mem::take(&mut self.reader);
        if self.glitches.count > 0 {
            warnings.push(glitches_words(path, &self.glitches));
        }
        if self.repeated > 0 {
            warnings.push(format!(
                "{}: {} fluxgate samples repeat the time of the one before: each starts a new segment",
                path.display(),
                self.repeated
            ));
        }
        if self.gap_samples > 0 {
            warnings.push(format!(
                "{}: {} of {} fluxgate samples have no valid reading (over range, a failed channel): kept as gaps",
                path.display(),
                self.gap_samples,
                self.samples
            ));
        }
        if self.skipped_attitude > 0 {
            warnings.push(format!(
                "{}: {} attitude records without a finite value were left out (no attitude there)",
                path.display(),
                self.skipped_attitude
            ));
        }
        warnings.extend(self.housekeeping.words(path));
        if self.gaps() > 0 {
            let gaps = self.gaps();
            let (noun, them) = if gaps == 1 {
                ("gap", "it")
            } else {
                ("gaps", "them")
            };
            warnings.push(format!(
                "{}: {gaps} {noun} in the fluxgate samples; derivatives are not taken across {them}",
                path.display(),
            ));
        }
        if self.positions_off > 0 {
            warnings.push(format!(
                "{}: {} position records off the Earth (latitude beyond 90 degrees, longitude beyond 360, altitude outside {MIN_ALTITUDE_M:.0} to {MAX_ALTITUDE_M:.0} m) were left out",
                path.display(),
                self.positions_off
            ));
        }
        warnings
    }
}

/// The warning for the readings [`glitch::find`] found that `tally` counts: how many, and the
/// first few by time, head, axis and value.
fn glitches_words(path: &Path, glitches: &Glitches) -> String {
    let named: Vec<String> = glitches
        .first
        .iter()
        .map(|(t, g)| {
            format!(
                "fluxgate {} {} at t = {:.3} s reads {:.0} nT where about {:.0} nT was due",
                g.head,
                ["x", "y", "z"][g.axis],
                t,
                g.value_nt,
                g.expected_nt
            )
        })
        .collect();
    let (count, samples) = (glitches.count, glitches.checked);
    let mut more = match count {
        n if n > NAMED_GLITCHES => format!("; and {} more", n - NAMED_GLITCHES),
        _ => String::new(),
    };
    // Past one in a hundred they are a fault, and the check finds only the large ones.
    if count * 100 > samples {
        let heads = glitches.heads;
        let head = (0..4).max_by_key(|&h| heads[h]).unwrap_or(0);
        let _ = write!(
            more,
            ". That is {:.1} % of the samples, a fault rather than a glitch: smaller ones the check cannot see remain (most are fluxgate {head}'s, whose channel or cable needs a look)",
            100.0 * count as f64 / samples as f64
        );
    }
    let count = match count {
        1 => "1 fluxgate sample holds".to_string(),
        n => format!("{n} fluxgate samples hold"),
    };
    format!(
        "{}: {count} a reading no fluxgate of the instrument can have given (a glitch: far from the other heads and from the samples around it), left out as gaps: {}{more}",
        path.display(),
        named.join("; ")
    )
}

/// The rate the samples were taken at: over the runs between gaps (an interval beyond 1.5 of
/// the median one ends a run, and so does one under half of it: a sample stamped late by more
/// than half a period makes a long interval and a short one, and counting the short one alone
/// would read the rate high), their intervals over their lengths. The median
/// interval alone is quantised to the resolution of the timestamps in seconds (0.24 us at a
/// 2026 epoch: a log at 40 Hz read as 39.99985 Hz, or as 40.0000000004, by where its samples
/// fell); `None` when no interval is positive.
pub fn sample_rate_hz(t_s: &[f64]) -> Option<f64> {
    let period = 1.0 / median_rate_hz(t_s)?;
    let (mut span, mut intervals, mut start) = (0.0, 0usize, 0usize);
    for k in 1..=t_s.len() {
        let ends = k == t_s.len() || {
            let dt = t_s[k] - t_s[k - 1];
            dt <= 0.5 * period || dt > 1.5 * period
        };
        if ends {
            if k - 1 > start {
                span += t_s[k - 1] - t_s[start];
                intervals += k - 1 - start;
            }
            start = k;
        }
    }
    Some(if span > 0.0 {
        intervals as f64 / span
    } else {
        1.0 / period
    })
}

/// The rate from the median sample interval; `None` when no interval is positive.
pub fn median_rate_hz(t_s: &[f64]) -> Option<f64> {
    let mut dt: Vec<f64> = t_s
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| *d > 0.0)
        .collect();
    if dt.is_empty() {
        return None;
    }
    let mid = dt.len() / 2;
    let (_, median, _) = dt.select_nth_unstable_by(mid, f64::total_cmp);
    Some(1.0 / *median)
}

/// Splits samples into continuous runs: a jump in `seq` other than +1 (mod 2^32), or a time
/// step over 1.5 periods or not positive, starts a new run (SPEC.md section 2.1).
pub fn find_segments(t_s: &[f64], seq: Option<&[u64]>, rate_hz: f64) -> Vec<Range<usize>> {
    let period = 1.0 / rate_hz;
    let mut segments = Vec::new();
    let mut start = 0;
    for k in 1..t_s.len() {
        let dt = t_s[k] - t_s[k - 1];
        let seq_break = seq.is_some_and(|s| {
            let next = s[k - 1].wrapping_add(1);
            s[k] != next && s[k] != next % (1 << 32)
        });
        if seq_break || dt > 1.5 * period || dt <= 0.0 {
            segments.push(start..k);
            start = k;
        }
    }
    segments.push(start..t_s.len());
    segments
}

/// [`interpolate`], but `None` at times not bracketed by two samples at most 1.5 of the series'
/// median intervals apart (or within half an interval of an end): the AHRS sends no attitude
/// while it marks it invalid, and such a hole must not be bridged.
fn interpolate_where_sampled(
    series: &[(f64, [f64; 3])],
    at: &[f64],
    wrap_deg: &[bool; 3],
) -> Vec<Option<[f64; 3]>> {
    let times: Vec<f64> = series.iter().map(|s| s.0).collect();
    // One record alone covers only its own instant.
    let period = median_rate_hz(&times).map_or(0.0, |r| 1.0 / r);
    let values = interpolate(series, at, wrap_deg);
    let mut j = 0;
    at.iter()
        .zip(values)
        .map(|(&t, v)| {
            while j + 1 < times.len() && times[j + 1] <= t {
                j += 1;
            }
            let before = times[j];
            let covered = if t < before {
                before - t <= 0.5 * period
            } else if j + 1 < times.len() {
                times[j + 1] - before <= 1.5 * period
            } else {
                t - before <= 0.5 * period
            };
            covered.then_some(v)
        })
        .collect()
}

/// Splits segments at the samples that have no valid reading (NaN, see
/// `RawStreams::push_fluxgates`) and leaves those samples out: nothing that needs
/// neighbouring samples uses them.
pub fn without_gap_samples(segments: Vec<Range<usize>>, b_nt: &[Fluxgates]) -> Vec<Range<usize>> {
    let mut out = Vec::with_capacity(segments.len());
    for seg in segments {
        let mut start = seg.start;
        for i in seg.clone() {
            if b_nt[i][0][0].is_nan() {
                if i > start {
                    out.push(start..i);
                }
                start = i + 1;
            }
        }
        if seg.end > start {
            out.push(start..seg.end);
        }
    }
    if out.is_empty() {
        out.push(0..0);
    }
    out
}

/// Linear interpolation of timed vectors to the times `at` (clamped at the ends); components
/// flagged in `wrap_deg` are angles in degrees interpolated the short way round.
fn interpolate(series: &[(f64, [f64; 3])], at: &[f64], wrap_deg: &[bool; 3]) -> Vec<[f64; 3]> {
    let mut out = Vec::with_capacity(at.len());
    let mut j = 0;
    for &t in at {
        while j + 1 < series.len() && series[j + 1].0 <= t {
            j += 1;
        }
        let (t0, a) = series[j];
        if j + 1 >= series.len() || t <= t0 {
            out.push(a);
            continue;
        }
        let (t1, b) = series[j + 1];
        let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
        let mut v = [0.0; 3];
        for i in 0..3 {
            let mut d = b[i] - a[i];
            if wrap_deg[i] {
                d = (d + 180.0).rem_euclid(360.0) - 180.0;
            }
            v[i] = a[i] + f * d;
        }
        out.push(v);
    }
    out
}

#[cfg(test)]
mod tests;
