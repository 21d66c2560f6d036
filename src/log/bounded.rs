//! A log for the solver in bounded memory: a calibration log is minutes to an hour, but nothing
//! stops an operator from handing the solver a survey day (hours at 100-200 Hz, millions of
//! samples), and whole it would take gigabytes. Such a log is read piece by piece
//! ([`super::stream`]) and thinned as it goes: it keeps runs of [`RUN_SAMPLES`] consecutive
//! samples, one run in `k` (the fewest that fit when the samples are counted beforehand: by the
//! MCAP summary, or a CSV log's lines; else 2, 4, 8, ..., doubled whenever the kept samples pass
//! the budget), so that what is kept lies evenly over the whole log and is never more than
//! `max_samples`.
//!
//! Within a run the samples are as logged: at the log's own rate, so the derivative filter,
//! the fluxgates' lags and the noise figures are the log's. The runs left out are only
//! skimmed ([`super::stream::Piece::skimmed`]): counted, their glitches not looked for, their
//! samples' values not worked out (a quarter less time for a 4-hour flight). Each run is a continuous segment of
//! its own. The heads' temperature records are kept whole (about one a second: a day is
//! 30,000): a core lags its sensor by minutes, and between two runs it follows the readings
//! the runs did not keep (the solver's `solve::temperature`).
//!
//! A log of at most [`WHOLE_SAMPLES`] is imported whole, as [`super::import_with`] gives it, to
//! the bit: at once when its samples are counted (an MCAP summary, a CSV log's lines), else
//! after the pass in pieces found it that short (an MCAP log without a summary: read twice). A longer one
//! within the budget keeps every piece, joined where they run on: it is the whole log but where
//! the pieces' import differs from the whole one ([`super::stream`]: the glitch statistics are
//! per piece, the rate is the first piece's).

use std::path::Path;

use super::stream::{Reading, StreamError, stream};
use super::{AttitudeDeg, HeadTemperatures, Log, LogError, Position};
use crate::geometry::Fluxgates;

/// The most samples of one log the solver keeps: a calibration flight of 100 minutes at 40 Hz
/// is 240,000 samples; this is about 80 MB of readings, attitude and position, and the fits'
/// own rows on top.
pub const MAX_SAMPLES: usize = 250_000;

/// A log of at most this many samples is imported whole ([`super::import_with`], to the bit);
/// a longer one is read in pieces and joined, even within the budget: the whole import holds
/// the raw streams beside the log (a quarter-million samples at 200 Hz took `--batch` to
/// 201 MB whole, 144 MB in pieces).
pub const WHOLE_SAMPLES: usize = 100_000;

/// The smallest budget `--max-log-samples` takes: a few runs.
pub const MIN_SAMPLES: usize = 4 * RUN_SAMPLES;

/// The largest budget `--max-log-samples` takes: about 600 MB of `--batch` (2 M samples kept
/// took it to 1.1 GB, past what any input may take).
pub const MAX_BUDGET: usize = 1_000_000;

/// A summary's count of at most [`WHOLE_SAMPLES`] is believed for reading the log whole at once
/// only if the file is no longer than this many bytes a sample and [`WHOLE_SLACK_BYTES`] (a
/// zstd log takes about 150 bytes a sample, an uncompressed one about 600: such a log goes
/// through the pass in pieces first, which counts for itself).
const WHOLE_BYTES_PER_SAMPLE: u64 = 400;
const WHOLE_SLACK_BYTES: u64 = 8 << 20;

/// Consecutive samples a thinned log keeps together: 25 s at 40 Hz, 5 s at 200 Hz, short enough
/// that the runs sample the log's manoeuvres evenly, long enough that the derivative filter's
/// margins cost under one per cent.
pub const RUN_SAMPLES: usize = 1024;

/// How a log was thinned ([`import_bounded`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Thinning {
    /// Fluxgate samples in the log.
    pub samples: usize,
    /// One run in this many was kept.
    pub one_run_in: usize,
    /// Samples kept.
    pub kept: usize,
    /// The budget.
    pub max_samples: usize,
}

impl Thinning {
    /// What the thinning did, for the user.
    pub fn words(&self, path: &Path) -> String {
        format!(
            "{} has {} fluxgate samples, more than the solver keeps of one log ({}): it takes one run of {RUN_SAMPLES} consecutive samples in {} ({} samples, evenly over the log), as logged (glitches are looked for only in these)",
            path.display(),
            self.samples,
            self.max_samples,
            self.one_run_in,
            self.kept
        )
    }
}

/// The log at `path` (MCAP or CSV): whole when it has at most [`WHOLE_SAMPLES`] (or
/// `max_samples`, when fewer) fluxgate samples, else read in pieces, and thinned to at most
/// `max_samples` when it has more (see the module); the thinning, if there was one, is the
/// log's last warning and is returned beside it.
pub fn import_bounded(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    max_samples: usize,
) -> Result<(Log, Option<Thinning>), LogError> {
    let whole = WHOLE_SAMPLES.min(max_samples) as u64;
    // An indexed MCAP log counts its samples in its summary, a CSV log's lines are counted
    // (a row a sample, a pass at the speed of the disk): a short log is read whole at once, a
    // long one is thinned by as much as it needs from the start (doubling as it goes, one
    // run in 16 where 9 fit kept little more than half the budget). The count is a hint: a
    // file longer than so many samples take is not read whole on it (a summary that said
    // 50,000 of 2 M samples took the whole import to 1.1 GB).
    let mcap = super::starts_as_mcap(path)?;
    let counted = if mcap {
        super::mcap::counted_samples(path)
    } else {
        super::csv::counted_rows(path)
    };
    let len = std::fs::metadata(path).map_or(u64::MAX, |m| m.len());
    let plausible = |n: u64| len <= n.saturating_mul(WHOLE_BYTES_PER_SAMPLE) + WHOLE_SLACK_BYTES;
    if counted.is_some_and(|n| n <= whole && plausible(n)) {
        let log = super::import_with(path, progress)?;
        if log.t_s.len() as u64 <= whole {
            return Ok((log, None));
        }
        // More than the count said: read in pieces, counting.
    }
    let believed = counted.filter(|&n| n > whole && plausible_as_long(n, len));
    let (read, sha256) = super::hashed_beside(path, || thin(path, progress, max_samples, believed));
    let (mut log, mut thinning, mut samples) = read?;
    if let (Some(said), Some(t)) = (believed, thinning)
        && (samples as u64) < said
        && one_in_for(samples as u64, max_samples) < t.one_run_in
    {
        // A count over the samples (a damaged summary, a CSV log's blank lines): read again
        // at the thinning the samples need.
        (log, thinning, samples) = thin(path, progress, max_samples, Some(samples as u64))?;
    }
    if let Some(said) = counted.filter(|&n| mcap && n != samples as u64) {
        log.warnings.insert(
            0,
            format!(
                "{}: its summary counts {said} fluxgate samples, {samples} were read: a damaged summary, or chunks left out (said apart); the thinning is the samples' own",
                path.display(),
            ),
        );
    }
    if samples as u64 <= whole {
        // A short log without a count (an MCAP log without a summary), or one a count said
        // was longer: whole, exactly as the import gives it.
        return Ok((super::import_with(path, progress)?, None));
    }
    log.sha256 = sha256?;
    Ok((log, thinning))
}

/// [`import_bounded`] at the solver's budget, [`MAX_SAMPLES`]: how `--batch` and the app read
/// the logs they solve from.
pub fn import_to_solve(
    path: &Path,
    progress: &dyn crate::progress::Progress,
) -> Result<Log, LogError> {
    Ok(import_bounded(path, progress, MAX_SAMPLES)?.0)
}

/// Which pieces of a thinned log are kept: one in `one_in`, doubled whenever the kept samples
/// pass the budget. The reader, which skims the pieces left out, and the consumer, which keeps
/// the others, each hold one and offer it the same pieces, so that they choose alike with
/// nothing shared between their threads.
#[derive(Debug, Clone)]
pub struct KeptRuns {
    one_in: usize,
    max_samples: usize,
    /// The pieces kept so far and their samples.
    kept: Vec<(usize, usize)>,
    samples: usize,
}

impl KeptRuns {
    pub(crate) fn new(one_in: usize, max_samples: usize) -> KeptRuns {
        KeptRuns {
            one_in: one_in.max(1),
            max_samples,
            kept: Vec::new(),
            samples: 0,
        }
    }

    /// Offers the next piece, `index`, of `len` samples: whether it is kept now (a later
    /// doubling may leave it out again, and leaves out some of those before it).
    pub(crate) fn offer(&mut self, index: usize, len: usize) -> bool {
        if !index.is_multiple_of(self.one_in) {
            return false;
        }
        self.kept.push((index, len));
        self.samples += len;
        // (One run alone is never dropped: pieces are far shorter than any budget.)
        while self.samples > self.max_samples && self.kept.len() > 1 {
            self.one_in *= 2;
            let one_in = self.one_in;
            self.kept.retain(|(i, _)| i.is_multiple_of(one_in));
            self.samples = self.kept.iter().map(|k| k.1).sum();
        }
        self.keeps(index)
    }

    /// Whether a piece offered before is kept (so far).
    pub(crate) fn keeps(&self, index: usize) -> bool {
        index.is_multiple_of(self.one_in)
    }
}

/// Whether a summary's count of `n` samples can be those of a file of `len` bytes: a sample
/// takes a few tens of bytes at the least (a count of 2^61 would make the thinning keep one
/// run in a million million).
fn plausible_as_long(n: u64, len: u64) -> bool {
    n <= len / 16
}

/// The fewest `k` for which one run in `k` of a log of `n` samples fits in `max_samples`
/// (1 when it all fits).
fn one_in_for(n: u64, max_samples: usize) -> usize {
    if n <= max_samples as u64 {
        return 1;
    }
    let pieces = n.div_ceil(RUN_SAMPLES as u64);
    let room = (max_samples / RUN_SAMPLES).max(1) as u64;
    usize::try_from(pieces.div_ceil(room))
        .unwrap_or(usize::MAX)
        .max(1)
}

/// One kept run: the samples a piece owned.
struct Run {
    /// Which piece of the log it was.
    piece: usize,
    t_s: Vec<f64>,
    b_nt: Vec<Fluxgates>,
    attitude: Option<Vec<Option<AttitudeDeg>>>,
    position: Option<Vec<Position>>,
    /// Its continuous stretches (a gap inside a piece splits it), relative to its first sample.
    segments: Vec<std::ops::Range<usize>>,
    /// Whether its first stretch goes on from the piece before (no gap between them).
    continues: bool,
}

/// The log read in pieces, thinned to at most `max_samples` when it has more; and its number
/// of fluxgate samples. With the samples `counted` beforehand, one run in `k` from the start,
/// the fewest that fit; else `k` starts at 1 and doubles as the log passes the budget.
fn thin(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    max_samples: usize,
    counted: Option<u64>,
) -> Result<(Log, Option<Thinning>, usize), LogError> {
    let mut runs: Vec<Run> = Vec::new();
    let one_in = counted.map_or(1, |n| one_in_for(n, max_samples));
    let mut keep = KeptRuns::new(one_in, max_samples);
    // The reader skims the pieces that will not be kept, choosing as `keep` does.
    let reading = Reading {
        piece: RUN_SAMPLES,
        navigation: true,
        thinning: Some(keep.clone()),
        ..Reading::new(super::glitch::CONTEXT)
    };
    let mut pieces = 0usize;
    let mut records: Vec<(f64, [f64; 4])> = Vec::new();
    let mut first: Option<Log> = None;
    let mut site_total_field_nt = None;
    let mut info = None;
    let mut each = |p: super::stream::Piece| -> Result<(), super::stream::Stop> {
        let index = pieces;
        pieces += 1;
        let log = p.log;
        if let Some(t) = &log.temperature {
            let last = records.last().map_or(f64::NEG_INFINITY, |r| r.0);
            records.extend(t.records.iter().filter(|r| r.0 > last));
        }
        site_total_field_nt = log.site_total_field_nt.or(site_total_field_nt);
        if log.info_in_log {
            info = Some(log.info.clone());
        }
        if keep.offer(index, p.own.len()) {
            debug_assert!(!p.skimmed, "the reader chooses as `keep` does");
            let own = p.own.clone();
            let segments = log
                .segments
                .iter()
                .filter(|s| s.start < own.end && s.end > own.start)
                .map(|s| s.start.max(own.start) - own.start..s.end.min(own.end) - own.start)
                .collect();
            let continues = log
                .segments
                .iter()
                .any(|s| s.start < own.start && s.end > own.start);
            runs.push(Run {
                piece: index,
                t_s: log.t_s[own.clone()].to_vec(),
                b_nt: log.b_nt[own.clone()].to_vec(),
                attitude: log.attitude_deg.as_ref().map(|a| a[own.clone()].to_vec()),
                position: log.position.as_ref().map(|a| a[own.clone()].to_vec()),
                segments,
                continues,
            });
        }
        runs.retain(|r| keep.keeps(r.piece));
        if first.is_none() {
            first = Some(Log {
                t_s: Vec::new(),
                b_nt: Vec::new(),
                attitude_deg: None,
                position: None,
                temperature: None,
                segments: Vec::new(),
                ..log
            });
        }
        Ok(())
    };
    let streamed = match stream(path, progress, reading, &mut each) {
        Ok(s) => s,
        Err(f) => {
            return Err(match f.error {
                StreamError::Log(e) => e,
                StreamError::Stopped(e) => LogError::invalid(path, e.to_string()),
            });
        }
    };
    let first = first.expect("a streamed log has pieces");
    let kept: usize = runs.iter().map(|r| r.t_s.len()).sum();
    let has_attitude = runs.iter().any(|r| r.attitude.is_some());
    let has_position = runs.iter().any(|r| r.position.is_some());
    let mut t_s = Vec::with_capacity(kept);
    let mut b_nt = Vec::with_capacity(kept);
    let mut attitude = Vec::with_capacity(if has_attitude { kept } else { 0 });
    let mut position = Vec::with_capacity(if has_position { kept } else { 0 });
    let mut segments = Vec::new();
    let mut previous = None;
    for run in runs {
        if has_position && run.position.is_none() {
            // A run before the log's first fix: the altitude selection needs a position at
            // every sample, and this one has none.
            continue;
        }
        let at = t_s.len();
        let n = run.t_s.len();
        let mut own = run.segments.iter().map(|s| at + s.start..at + s.end);
        // Within the budget every piece is kept, and a stretch goes on across pieces.
        let joined = run.continues
            && run.piece == previous.map_or(usize::MAX, |p| p + 1)
            && segments
                .last()
                .is_some_and(|s: &std::ops::Range<usize>| s.end == at);
        if joined && let Some(next) = own.next() {
            if next.start == at {
                segments.last_mut().expect("checked").end = next.end;
            } else {
                segments.push(next);
            }
        }
        segments.extend(own);
        previous = Some(run.piece);
        t_s.extend(run.t_s);
        b_nt.extend(run.b_nt);
        if has_attitude {
            match run.attitude {
                Some(a) => attitude.extend(a),
                None => attitude.extend(std::iter::repeat_n(None, n)),
            }
        }
        position.extend(run.position.into_iter().flatten());
    }
    let temperature = (!records.is_empty()).then(|| HeadTemperatures::new(records, &t_s));
    let thinning = (keep.one_in > 1).then_some(Thinning {
        samples: streamed.samples,
        one_run_in: keep.one_in,
        kept: t_s.len(),
        max_samples,
    });
    let mut warnings = streamed.warnings;
    warnings.extend(thinning.map(|t| t.words(path)));
    let log = Log {
        t_s,
        b_nt,
        attitude_deg: has_attitude.then_some(attitude),
        position: has_position.then_some(position),
        temperature,
        segments,
        site_total_field_nt,
        warnings,
        info_in_log: info.is_some(),
        info: info.unwrap_or_default(),
        ..first
    };
    Ok((log, thinning, streamed.samples))
}
