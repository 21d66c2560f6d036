//! The cutter of a streamed log ([`super::stream`]): the readers hand it their raw streams as
//! they go, and it cuts them into [`Piece`]s of about [`PIECE_SAMPLES`] samples, each with
//! `context` samples of the pieces before and after it, and hands each to its consumer. Apart
//! from the driver in `stream.rs`, so that the readers it serves and the driver that calls the
//! readers import it one way.

use std::ops::Range;
use std::path::Path;

use super::{Log, LogError, Passed, RawStreams, Tally};

/// Samples a piece owns, apart from its context: about 4 MB of readings, temperatures,
/// corrected values and passed messages (three pieces are in memory at a time: being read,
/// waiting, being used). Four times as many took four times the memory, and a log of a quarter
/// million samples did not fill the pipeline (docs/ACCURACY.md, "A survey day").
pub const PIECE_SAMPLES: usize = 1 << 14;

/// A head without a reading for this long, s, is taken as silent: a piece neither waits for its
/// next reading nor keeps its last one. Only where such a head speaks again, the samples within
/// [`super::temperature::MAX_GAP_S`] of its new reading get another value than in the whole log
/// (there they lie between a reading long ago and the new one; here only the new one is known).
const SILENT_HEAD_S: f64 = 60.0;

/// Other topics' message bodies a piece may gather before it goes on however few fluxgate
/// samples it has, bytes (about twice a piece's own, for a log with attitude at every sample).
const PASSED_BYTES: usize = 8 << 20;

/// A piece waits this many pieces' worth for the temperature records that follow its last
/// sample (a log whose housekeeping falls behind), then is cut without them: 196,608 samples,
/// as long as when the pieces were four times larger.
const TEMPERATURE_PATIENCE: usize = 12;

/// Part of a streamed log: a log of its own, of which the samples `own` are this piece's; the
/// rest are context from the pieces before and after it.
pub struct Piece {
    pub log: Log,
    pub own: Range<usize>,
    /// A piece a thinning consumer does not keep ([`super::stream::Reading::thinning`]): its
    /// log has no samples, only the heads' temperature records, the instrument's description
    /// and the site's total field; its count in the warnings has its samples, gaps and repeated
    /// times, not its glitches.
    pub skimmed: bool,
    /// An MCAP log's messages of every other topic read since the piece before, when asked
    /// for ([`super::stream::Reading::pass_on`]).
    pub passed: Option<Passed>,
}

/// Why a streamed log stopped: the log, or what was done with a piece.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    #[error(transparent)]
    Log(#[from] LogError),
    /// The consumer of a piece failed (writing its output, a setting the log contradicts).
    #[error(transparent)]
    Stopped(Box<dyn std::error::Error + Send + Sync>),
}

/// A streamed log that did not end: why, and what its reading had said until then (the
/// warnings of the pieces already handed on: the damage or the gaps that may explain it).
#[derive(Debug, thiserror::Error)]
#[error("{error}")]
pub struct Failed {
    pub error: StreamError,
    pub warnings: Vec<String>,
}

impl From<LogError> for Failed {
    fn from(e: LogError) -> Failed {
        Failed {
            error: StreamError::Log(e),
            warnings: Vec::new(),
        }
    }
}

/// What one piece's consumer may fail with.
pub type Stop = Box<dyn std::error::Error + Send + Sync>;

/// What a whole streamed log said: its warnings (as [`super::import`] gives them) and the
/// number of fluxgate samples.
#[derive(Debug)]
pub struct Streamed {
    pub samples: usize,
    /// Continuous runs of samples (one more than the gaps).
    pub runs: usize,
    pub warnings: Vec<String>,
}

/// Cuts the raw streams a reader collects into pieces and hands each to its consumer.
pub(crate) struct Cutter<'a> {
    path: &'a Path,
    context: usize,
    pub(super) piece: usize,
    /// Samples of the buffer that earlier pieces owned (the context before the next).
    owned_before: usize,
    tally: Tally,
    each: &'a mut dyn FnMut(Piece) -> Result<(), Stop>,
    /// The consumer's failure, kept while the reader is stopped with a plain error.
    stopped: Option<Stop>,
    /// The time of the log's first sample, once a piece is cut.
    first_t_s: Option<f64>,
    /// Whether the pieces carry the other topics' messages.
    pub(super) pass_on: bool,
    /// Whether the pieces keep attitude and position (interpolated to their samples).
    pub(super) navigation: bool,
    /// The log's sample rate, from its first piece: every piece finds its gaps by it.
    rate_hz: Option<f64>,
    /// Pieces handed on so far.
    pieces: usize,
    /// Which pieces a thinning consumer keeps (the others are skimmed), and the glitches of
    /// those kept so far, by piece: only theirs are counted.
    pub(super) thinning: Option<super::bounded::KeptRuns>,
    kept_glitches: Vec<(usize, super::Glitches)>,
    /// The log's housekeeping records, each once, within [`STEP_CONTEXT_S`] of its samples'
    /// time, and the time of the last taken: its steps ([`super::temperature::Step`]) and
    /// glitches are counted over them all at the end, as the whole log's are. A piece's records reach only
    /// a reading or so past its samples, and a step near its end had its readings after it
    /// taken as glitches against those before.
    records: Vec<(f64, [f64; 4])>,
    records_until: Option<f64>,
    /// The time of the last sample handed on.
    last_t_s: Option<f64>,
}

/// How far beyond the samples' time the records for the steps are taken, s: the glitch
/// window's half, what a reading at the samples' edge is judged against.
const STEP_CONTEXT_S: f64 = super::temperature::SPIKE_WINDOW_S / 2.0;

impl<'a> Cutter<'a> {
    pub fn new(
        path: &'a Path,
        context: usize,
        each: &'a mut dyn FnMut(Piece) -> Result<(), Stop>,
    ) -> Cutter<'a> {
        Cutter {
            path,
            context,
            piece: PIECE_SAMPLES,
            owned_before: 0,
            tally: Tally::default(),
            each,
            stopped: None,
            first_t_s: None,
            pass_on: false,
            navigation: false,
            rate_hz: None,
            pieces: 0,
            thinning: None,
            kept_glitches: Vec::new(),
            records: Vec::new(),
            records_until: None,
            last_t_s: None,
        }
    }

    /// Takes the records of `piece` (whose own samples are `own`) not taken before, but for
    /// its last (which a record of the next piece may still be merged into) unless it is the
    /// log's `last` piece.
    fn take_records(&mut self, piece: &RawStreams, own: &Range<usize>, last: bool) {
        let (Some(first), Some(&end)) = (
            self.first_t_s,
            own.end.checked_sub(1).and_then(|i| piece.t_s.get(i)),
        ) else {
            return;
        };
        self.last_t_s = Some(end);
        let records = &piece.temperature;
        let settled = if last {
            records.len()
        } else {
            records.len().saturating_sub(1)
        };
        for &(t, r) in &records[..settled] {
            if !last && t > end + STEP_CONTEXT_S {
                // The next piece has it again.
                break;
            }
            if t >= first - STEP_CONTEXT_S && self.records_until.is_none_or(|u| t > u) {
                self.records.push((t, r));
                self.records_until = Some(t);
            }
        }
    }

    /// The steps and glitches in the heads' temperatures within the samples' time, judged over
    /// the whole log's records, in place of the pieces' own counts.
    fn judge_steps(&mut self) {
        let (Some(lo), Some(hi)) = (self.first_t_s, self.last_t_s) else {
            return;
        };
        let records = std::mem::take(&mut self.records);
        let judged = super::HeadTemperatures::new(records, &[]);
        let steps: Vec<super::temperature::Step> = judged
            .steps
            .into_iter()
            .filter(|s| (lo..=hi).contains(&s.t_s))
            .collect();
        self.tally.housekeeping.steps = steps.len();
        self.tally.housekeeping.largest_step = super::temperature::Step::largest(&steps);
        // The glitches alike (a piece judged a reading near its edge by those on one side).
        self.tally.housekeeping.spikes = judged
            .spikes
            .iter()
            .filter(|(t, _)| (lo..=hi).contains(t))
            .count();
    }

    /// Whether the reader keeps the other topics' messages for the pieces.
    pub fn passes_on(&self) -> bool {
        self.pass_on
    }

    /// Fluxgate samples read so far, given the reader's streams, and the first one's time.
    pub fn read_so_far(&self, raw: &RawStreams) -> (usize, Option<f64>) {
        (
            self.tally.samples + raw.t_s.len() - self.owned_before,
            self.first_t_s.or(raw.t_s.first().copied()),
        )
    }

    /// Takes a reader's streams so far: cuts pieces while they hold one and its context after
    /// it (a reader may offer a whole chunk of many pieces at once). A sample's temperature
    /// lies between the heads' readings around it, so a piece ends where every head has a
    /// reading after its last sample (an instrument's housekeeping comes about once a second),
    /// and, when the pieces keep attitude and position, where each has a record after it; it
    /// waits [`TEMPERATURE_PATIENCE`] pieces for one that falls behind, then cuts without it.
    pub fn offer(&mut self, raw: &mut RawStreams) -> Result<(), LogError> {
        loop {
            let n = raw.t_s.len();
            // Other topics' messages heavier than a piece's worth of readings go on with what
            // samples there are (a log of few fluxgate samples among much else).
            let heavy = raw
                .passed
                .as_ref()
                .is_some_and(|p| p.data.len() > PASSED_BYTES)
                && n > self.owned_before + self.context + 1;
            if n < self.owned_before + self.piece + self.context && !heavy {
                return Ok(());
            }
            let mut own_end = (n - self.context).min(self.owned_before + self.piece);
            if heavy && n < self.owned_before + self.piece + self.context {
                return self.cut(raw, n - self.context);
            }
            if let Some(covered) = self.covered(raw).filter(|&c| c < own_end) {
                if covered > self.owned_before + self.piece / 2 {
                    own_end = covered;
                } else if n < self.owned_before + TEMPERATURE_PATIENCE * self.piece + self.context {
                    return Ok(());
                }
            }
            self.cut(raw, own_end)?;
        }
    }

    /// The samples of the buffer whose values the records read so far determine: those up to
    /// every head's last temperature reading (and the last attitude and position record, when
    /// the pieces keep them). A stream silent for longer than [`SILENT_HEAD_S`] does not hold
    /// the cut back (its samples have no value, or keep its last).
    fn covered(&self, raw: &RawStreams) -> Option<usize> {
        let n = raw.t_s.len();
        let recent = raw.t_s[n - 1] - SILENT_HEAD_S;
        let upto = |t: f64| raw.t_s.partition_point(|s| *s <= t);
        let heads = (0..4).filter_map(|head| {
            let (t, _) = raw
                .temperature
                .iter()
                .rev()
                .take_while(|(t, _)| *t >= recent)
                .find(|(_, r)| is_reading(r[head]))?;
            Some(upto(*t))
        });
        let navigation = [
            raw.attitude.last().map(|r| r.0),
            raw.position.last().map(|r| r.0),
        ]
        .into_iter()
        .flatten()
        .filter(|t| self.navigation && *t >= recent)
        .map(upto);
        heads.chain(navigation).min()
    }

    /// Cuts the piece that owns the buffer's samples up to `own_end` and keeps what the next
    /// needs.
    fn cut(&mut self, raw: &mut RawStreams, own_end: usize) -> Result<(), LogError> {
        let n = raw.t_s.len();
        let keep_from = own_end.saturating_sub(self.context);
        let t0 = raw.t_s[keep_from];
        let kept = self.navigation;
        let navigation = |series: &[(f64, [f64; 3])]| {
            if kept {
                records_around(series, t0)
            } else {
                Vec::new()
            }
        };
        let next = RawStreams {
            t_s: raw.t_s[keep_from..].to_vec(),
            seq: raw
                .seq
                .as_ref()
                .filter(|s| s.len() == n)
                .map(|s| s[keep_from..].to_vec()),
            b_nt: raw.b_nt[keep_from..].to_vec(),
            temperature: records_from(&raw.temperature, t0),
            // The last record's quarter second may go on in the next records.
            last_range: raw.last_range,
            // From the last record before the next piece's first sample: its samples are
            // interpolated between the records around them, as in the whole log.
            attitude: navigation(&raw.attitude),
            position: navigation(&raw.position),
            info: raw.info.clone(),
            site_total_field_nt: raw.site_total_field_nt,
            passed: raw.passed.as_ref().map(|_| Passed::default()),
            ..RawStreams::default()
        };
        let mut piece = std::mem::replace(raw, next);
        if !self.navigation {
            // Not kept: the consumers of pieces correct the fluxgates.
            piece.attitude = Vec::new();
            piece.position = Vec::new();
        }
        let own = self.owned_before..own_end;
        self.owned_before = own_end - keep_from;
        self.first_t_s = self.first_t_s.or(piece.t_s.first().copied());
        self.hand_on(piece, own, false)
    }

    fn hand_on(
        &mut self,
        mut piece: RawStreams,
        own: Range<usize>,
        last: bool,
    ) -> Result<(), LogError> {
        self.first_t_s = self.first_t_s.or(piece.t_s.first().copied());
        self.take_records(&piece, &own, last);
        // A log of which some sample has no sequence number has none (as a whole log).
        if piece
            .seq
            .as_ref()
            .is_some_and(|s| s.len() != piece.t_s.len())
        {
            piece.seq = None;
        }
        let passed = piece.passed.take();
        // (The first piece is always kept: it gives the rate.)
        let index = self.pieces;
        self.pieces += 1;
        let skimmed = self
            .thinning
            .as_mut()
            .is_some_and(|k| !k.offer(index, own.len()));
        let (log, mut tally) = if skimmed {
            piece.into_skimmed_within(self.path, own.clone(), self.rate_hz)?
        } else {
            piece.into_log_within(self.path, own.clone(), self.rate_hz)?
        };
        if let Some(keep) = &self.thinning {
            let glitches = std::mem::take(&mut tally.glitches);
            if !skimmed {
                self.kept_glitches.push((index, glitches));
            }
            self.kept_glitches.retain(|(i, _)| keep.keeps(*i));
        }
        self.rate_hz = Some(log.sample_rate_hz);
        self.tally.add(tally);
        (self.each)(Piece {
            log,
            own,
            skimmed,
            passed,
        })
        .map_err(|e| {
            self.stopped = Some(e);
            LogError::invalid(self.path, "stopped")
        })
    }

    /// The reader's warnings since the last piece, when it stops with an error: said with the
    /// failure ([`Failed::warnings`]).
    pub fn pending(&mut self, warnings: Vec<String>) {
        self.tally.reader.extend(warnings);
    }

    /// The last piece: everything the reader has left.
    pub fn finish(&mut self, raw: RawStreams) -> Result<(), LogError> {
        let n = raw.t_s.len();
        let own = self.owned_before..n;
        self.hand_on(raw, own, true)
    }

    /// What the whole log said, once the reader is done; the consumer's failure first.
    pub fn end(mut self, read: Result<(), LogError>) -> Result<Streamed, Failed> {
        self.judge_steps();
        for (_, glitches) in std::mem::take(&mut self.kept_glitches) {
            self.tally.glitches.add(glitches);
        }
        let error = match (self.stopped, read) {
            (Some(stop), _) => Some(StreamError::Stopped(stop)),
            (None, Err(e)) => Some(StreamError::Log(e)),
            (None, Ok(())) => None,
        };
        if let Some(error) = error {
            return Err(Failed {
                error,
                warnings: self.tally.words(self.path),
            });
        }
        Ok(Streamed {
            samples: self.tally.samples,
            runs: self.tally.segment_starts,
            warnings: self.tally.words(self.path),
        })
    }
}

/// Whether a head's record holds a reading (one in the range a sensor gives, as the import
/// takes it).
fn is_reading(c: f64) -> bool {
    super::temperature::READING_RANGE_C.contains(&c)
}

/// The records of `series` (time first, in order) a piece starting at `t0` interpolates from:
/// the last before `t0` and all from it on.
fn records_around(series: &[(f64, [f64; 3])], t0: f64) -> Vec<(f64, [f64; 3])> {
    let from = series.partition_point(|(t, _)| *t < t0).saturating_sub(1);
    series[from..].to_vec()
}

/// The temperature records a piece starting at `t0` needs: those from `t0` on, and each head's
/// last reading before it (a sample's value lies between the readings around it) unless that
/// head has been silent for [`SILENT_HEAD_S`].
fn records_from(records: &[(f64, [f64; 4])], t0: f64) -> Vec<(f64, [f64; 4])> {
    let first_after = records.partition_point(|(t, _)| *t < t0);
    let recent = records.partition_point(|(t, _)| *t < t0 - SILENT_HEAD_S);
    let from = (0..4)
        .filter_map(|head| {
            records[recent..first_after]
                .iter()
                .rposition(|(_, r)| is_reading(r[head]))
                .map(|i| recent + i)
        })
        .min()
        .unwrap_or(first_after);
    records[from..].to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_piece_keeps_each_heads_last_reading_before_it() {
        let nan = f64::NAN;
        let records = vec![
            (0.0, [1.0, 1.0, nan, 1.0]),
            (1.0, [2.0, nan, nan, 2.0]),
            (5.0, [nan, nan, 3.0, nan]),
            (9.0, [4.0, 4.0, 4.0, 4.0]),
        ];
        // Head 1's last before t = 6 is at 0, head 2's at 5: from the record at 0.
        let kept = records_from(&records, 6.0);
        assert_eq!(kept.len(), 4);
        // After every head's reading at 9, only that and what follows.
        assert_eq!(records_from(&records, 9.5).len(), 1);
        assert_eq!(records_from(&records, -1.0).len(), 4);
        // A head silent for over a minute is not waited for: from its fellows' last reading.
        let records = vec![(0.0, [1.0; 4]), (100.0, [2.0, 2.0, 2.0, nan])];
        assert_eq!(records_from(&records, 150.0).len(), 1);
        // A value no sensor gives is no reading (as the import takes it): the one before it is.
        let records = vec![(100.0, [20.0; 4]), (100.5, [999.0; 4]), (101.0, [21.0; 4])];
        assert_eq!(records_from(&records, 100.8).len(), 3);
    }
}
