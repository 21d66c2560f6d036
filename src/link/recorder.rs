//! The crash-safe recorder: samples go to an MCAP file (SPEC.md section 2.1, with attitude,
//! position and instrument info) as they arrive, in chunks closed and flushed at least once a
//! second, so killing the process or pulling the plug loses at most the last second; the
//! importer reads such a file (it warns that it was cut off and keeps every complete chunk).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;

use super::frame::{STATUS_ATTITUDE_VALID, STATUS_POSITION_VALID, Sample};
use crate::log::InstrumentInfo;
use crate::log::mcap::{McapLogWriter, SampleRecord};

/// Longest time between flushes.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// What a finished recording holds.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RecordingSummary {
    pub path: PathBuf,
    pub samples: u64,
    /// Times the instrument restarted (its clock went back): the samples after a restart are
    /// kept as a new segment, their times moved on past the ones before.
    pub restarts: u64,
    /// Breaks in the instrument's sequence numbers while recording, and the samples they miss.
    pub gaps: u64,
    pub missing_samples: u64,
    /// Times the operator paused the recording, and the instrument's samples not recorded
    /// while paused (a gap in the log, as intended: no sample lost).
    pub pauses: u64,
    pub paused_samples: u64,
    /// Samples that report a fluxgate over range (kept as gaps).
    pub over_range: u64,
    /// Frames stamped before the last of their kind with no restart to explain it (a sample
    /// whose sequence number goes on; a housekeeping frame, which never shows a restart by
    /// itself): left out, so that the log's times never go back.
    pub samples_back_in_time: u64,
    pub housekeeping_back_in_time: u64,
    /// Housekeeping frames stamped over [`crate::log::temperature::MAX_GAP_S`] from the last
    /// sample (recorded; the instrument's clocks disagree, and their readings reach no sample).
    pub housekeeping_off_clock: u64,
    pub duration_s: f64,
    /// Each head's temperature at the recording's first and last housekeeping frame, degrees
    /// C (NaN: no reading), when the instrument sends them.
    pub temperature_first_c: Option<[f64; 4]>,
    pub temperature_last_c: Option<[f64; 4]>,
    /// Each head's lowest and highest reading during the recording (NaN: none): a
    /// temperature that went up and came back moved further than its first and last say.
    pub temperature_low_c: Option<[f64; 4]>,
    pub temperature_high_c: Option<[f64; 4]>,
    /// Times the link went silent (no frame for over [`super::session::SILENT_AFTER`]) while
    /// recording, and how long in all, s.
    pub silences: u64,
    pub silent_s: f64,
    /// When the cable or device dropped while recording (UTC, "HH:MM:SS"), and how often it
    /// came back.
    pub drops: Vec<String>,
    pub reconnections: u64,
    /// The recording held no sample, so its file was removed: an empty recording is no log.
    pub discarded: bool,
}

impl RecordingSummary {
    /// How far the heads' temperatures moved during the recording, in words (`None` without
    /// them): each head's start and end, and the largest change.
    pub fn temperature_words(&self) -> Option<String> {
        let (Some(a), Some(b)) = (self.temperature_first_c, self.temperature_last_c) else {
            return None;
        };
        let moved = super::session::largest_change(&a, &b);
        // The widest any head went, where that is more than its change from first to last.
        let spanned = self
            .temperature_low_c
            .zip(self.temperature_high_c)
            .map(|(lo, hi)| {
                (0..4)
                    .map(|h| hi[h] - lo[h])
                    .filter(|d| d.is_finite())
                    .fold(0.0f64, f64::max)
            })
            .filter(|s| *s >= moved.abs() + 0.05);
        let on_the_way = spanned
            .map(|s| format!(", over {s:.1} degrees on the way"))
            .unwrap_or_default();
        let heads: Vec<String> = (0..4)
            .map(|h| {
                format!(
                    "{} to {}",
                    super::session::reading_words(a[h], 1),
                    super::session::reading_words(b[h], 1)
                )
            })
            .collect();
        Some(format!(
            "heads {} degrees C (changed by up to {moved:+.1}{on_the_way})",
            heads.join(", ")
        ))
    }

    /// What the recording lacks, one clause each (none when nothing): gaps in the
    /// instrument's samples, over-range samples, silences, drops, restarts.
    pub fn lacks(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.gaps > 0 {
            out.push(format!(
                "{} in the instrument's samples ({} missing)",
                match self.gaps {
                    1 => "1 gap".to_string(),
                    n => format!("{n} gaps"),
                },
                self.missing_samples
            ));
        }
        if self.over_range > 0 {
            out.push(format!(
                "{} samples over range (kept as gaps)",
                self.over_range
            ));
        }
        if self.silences > 0 {
            out.push(format!(
                "the link was silent {} ({:.0} s in all with no frame: the samples on either side are kept, a gap between them)",
                match self.silences {
                    1 => "once".to_string(),
                    n => format!("{n} times"),
                },
                self.silent_s
            ));
        }
        if !self.drops.is_empty() {
            out.push(format!(
                "the link dropped at {} UTC and {} (every sample received is kept)",
                self.drops.join(", "),
                match self.reconnections {
                    0 => "has not come back".to_string(),
                    1 => "came back once".to_string(),
                    n => format!("came back {n} times"),
                }
            ));
        }
        if self.samples_back_in_time > 0 {
            out.push(format!(
                "{} samples stamped before the one before them by the instrument's clock, with their sequence numbers going on (no restart), were left out",
                self.samples_back_in_time
            ));
        }
        if self.housekeeping_back_in_time > 0 {
            out.push(format!(
                "{} housekeeping frames (the heads' temperatures) stamped before the last one (as a restart's first ones are, until a sample shows it) were left out",
                self.housekeeping_back_in_time
            ));
        }
        if self.housekeeping_off_clock > 0 {
            out.push(format!(
                "{} housekeeping frames (the heads' temperatures) were stamped over {} s from every sample by the instrument's clock: recorded, but their readings reach no sample (the instrument's clocks disagree, or its samples stopped)",
                self.housekeeping_off_clock,
                crate::log::temperature::MAX_GAP_S
            ));
        }
        match self.restarts {
            0 => {}
            1 => out.push(
                "the instrument restarted once: the samples after it are a new segment".into(),
            ),
            n => out.push(format!(
                "the instrument restarted {n} times: each restart begins a new segment"
            )),
        }
        out
    }

    /// The operator's pauses, in words (`None` without any): said apart from what the
    /// recording lacks, since nothing was lost.
    pub fn paused_words(&self) -> Option<String> {
        (self.pauses > 0).then(|| {
            let times = match self.pauses {
                1 => "once".to_string(),
                n => format!("{n} times"),
            };
            // (A recording finished while paused has no later sample to count the last
            // pause's by.)
            match self.paused_samples {
                0 => format!("paused {times} (a gap in the log, as asked)"),
                n => format!(
                    "paused {times} ({n} of the instrument's samples not recorded meanwhile: a gap in the log, as asked)"
                ),
            }
        })
    }

    /// The summary line's clauses after its first ("; " before each): what the recording
    /// lacks, its pauses and how far the heads' temperatures moved.
    pub fn clauses(&self) -> String {
        self.lacks()
            .into_iter()
            .chain(self.paused_words())
            .chain(self.temperature_words())
            .map(|c| format!("; {c}"))
            .collect()
    }
}

/// An MCAP recording in progress.
pub struct Recorder {
    writer: McapLogWriter<BufWriter<File>>,
    summary: RecordingSummary,
    info: Option<InstrumentInfo>,
    first_t_us: Option<u64>,
    /// The instrument's clock since its last restart, and what is added to it so that log
    /// times never go back.
    clock: Clock,
    last_seq: Option<u32>,
    /// Paused since the last sample recorded: the next one's jump in seq is the pause's.
    resuming: bool,
    /// Log times of housekeeping frames stamped far from the last sample, to be judged
    /// against the next ([`far_from`]).
    far_housekeeping_us: Vec<u64>,
    last_flush: Instant,
}

impl Recorder {
    /// Creates the file; `site_total_field_nt` is the operator's total-field reading at the
    /// rotation point, when known (gradcal's `/site/total_field` topic).
    pub fn create(path: &Path, site_total_field_nt: Option<f64>) -> std::io::Result<Recorder> {
        // A recording never overwrites a file.
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| {
                if e.kind() == std::io::ErrorKind::AlreadyExists {
                    std::io::Error::new(
                        e.kind(),
                        format!(
                            "{} exists already: a recording never overwrites a file, give another name",
                            path.display()
                        ),
                    )
                } else {
                    e
                }
            })?;
        let mut writer =
            McapLogWriter::new(BufWriter::new(file), None, 0).map_err(std::io::Error::other)?;
        if let Some(f) = site_total_field_nt {
            writer
                .write_site_field(f, 0)
                .map_err(std::io::Error::other)?;
        }
        writer.flush().map_err(std::io::Error::other)?;
        Ok(Recorder {
            writer,
            summary: RecordingSummary {
                path: path.to_path_buf(),
                ..RecordingSummary::default()
            },
            info: None,
            first_t_us: None,
            clock: Clock::default(),
            last_seq: None,
            resuming: false,
            far_housekeeping_us: Vec::new(),
            last_flush: Instant::now(),
        })
    }

    /// Records an info frame's JSON (written when it differs from the last one).
    pub fn info(&mut self, json: &str) -> std::io::Result<()> {
        let Ok(info) = serde_json::from_str::<InstrumentInfo>(json) else {
            return Ok(());
        };
        if self.info.as_ref() != Some(&info) {
            let t_ns = self.clock.sample_log_us.unwrap_or(0) * 1000;
            self.writer
                .write_info(&info, t_ns)
                .map_err(std::io::Error::other)?;
            self.info = Some(info);
        }
        Ok(())
    }

    /// The instrument info seen so far.
    pub fn instrument(&self) -> Option<&InstrumentInfo> {
        self.info.as_ref()
    }

    /// Records a sample; flushes when the last flush is older than [`FLUSH_EVERY`].
    pub fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        // An instrument that restarts begins its clock (and seq) again: keep its samples as a
        // new segment, moved on in time past the last ones (log times must not go back; the
        // jump in seq and a gap of seconds mark the segment).
        let t_us = match self.clock.sample(s.t_us, s.seq) {
            Stamp::Next(t) => t,
            Stamp::Restart(t) => {
                self.summary.restarts += 1;
                self.last_seq = None;
                t
            }
            Stamp::Back => {
                self.summary.samples_back_in_time += 1;
                // Left out, not lost: no gap in the sequence.
                self.last_seq = Some(s.seq);
                return Ok(());
            }
        };
        // The housekeeping stamped far from the sample before: off clock if far from this one
        // too.
        for h in std::mem::take(&mut self.far_housekeeping_us) {
            if far_from(h, t_us) {
                self.summary.housekeeping_off_clock += 1;
            }
        }
        if let Some(prev) = self.last_seq
            && s.seq != prev.wrapping_add(1)
        {
            let missing = u64::from(s.seq.wrapping_sub(prev).wrapping_sub(1));
            if self.resuming {
                self.summary.paused_samples += missing;
            } else {
                self.summary.gaps += 1;
                self.summary.missing_samples += missing;
            }
        }
        self.resuming = false;
        self.last_seq = Some(s.seq);
        if s.status & super::frame::STATUS_OVER_RANGE != 0 {
            self.summary.over_range += 1;
        }
        self.first_t_us.get_or_insert(t_us);
        let record = SampleRecord {
            t_ns: t_us.saturating_mul(1000),
            seq: u64::from(s.seq),
            b_nt: s.b_nt.map(|v| v.map(f64::from)),
            status: Some(s.status),
            // An attitude marked valid but not finite is no attitude.
            attitude_deg: (s.status & STATUS_ATTITUDE_VALID != 0
                && s.attitude_deg.iter().all(|a| a.is_finite()))
            .then(|| s.attitude_deg.map(f64::from)),
            position: (s.status & STATUS_POSITION_VALID != 0).then_some([
                s.lat_deg,
                s.lon_deg,
                f64::from(s.alt_m),
            ]),
        };
        self.writer
            .write_sample(&record)
            .map_err(std::io::Error::other)?;
        self.summary.samples += 1;
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Records a housekeeping frame (the heads' temperatures) on the samples' clock.
    pub fn housekeeping(&mut self, h: &super::frame::Housekeeping) -> std::io::Result<()> {
        let Some(t_us) = self.clock.housekeeping(h.t_us) else {
            self.summary.housekeeping_back_in_time += 1;
            return Ok(());
        };
        self.writer
            .write_temperature(h.temp_c.map(f64::from), t_us.saturating_mul(1000))
            .map_err(std::io::Error::other)?;
        // Stamped seconds from the last sample: judged again at the next one (after a pause
        // or a drop the last sample is long past, and the reader may hand on a housekeeping
        // frame before the samples that came with it).
        if self.clock.sample_log_us.is_some_and(|s| far_from(s, t_us)) {
            if self.far_housekeeping_us.len() < MAX_FAR_HOUSEKEEPING {
                self.far_housekeeping_us.push(t_us);
            } else {
                self.summary.housekeeping_off_clock += 1;
            }
        }
        // The summary as the logs read it: a value out of range is no reading.
        let temp = h
            .temp_c
            .map(|v| crate::log::temperature::reading(f64::from(v)));
        self.summary.temperature_first_c.get_or_insert(temp);
        self.summary.temperature_last_c = Some(temp);
        // (`min` and `max` pass over NaN: a head without a reading keeps what it had.)
        let low = self.summary.temperature_low_c.get_or_insert([f64::NAN; 4]);
        *low = std::array::from_fn(|h| low[h].min(temp[h]));
        let high = self.summary.temperature_high_c.get_or_insert([f64::NAN; 4]);
        *high = std::array::from_fn(|h| high[h].max(temp[h]));
        Ok(())
    }

    /// The operator paused the recording: the samples until it resumes are not recorded, and
    /// the jump in seq they leave is the pause's, not a gap in the instrument's samples.
    pub fn pause(&mut self) {
        self.summary.pauses += 1;
        self.resuming = true;
    }

    /// Closes the current chunk and hands it to the operating system.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.last_flush = Instant::now();
        self.writer.flush().map_err(std::io::Error::other)
    }

    /// Samples so far.
    pub fn samples(&self) -> u64 {
        self.summary.samples
    }

    /// The recording so far (samples, gaps, restarts).
    pub fn summary(&self) -> &RecordingSummary {
        &self.summary
    }

    /// The link said nothing for `seconds` while recording.
    pub fn note_silence(&mut self, seconds: f64) {
        self.summary.silences += 1;
        self.summary.silent_s += seconds;
    }

    /// The link dropped while recording (it may come back: [`Recorder::note_reconnection`]).
    pub fn note_drop(&mut self) {
        self.summary.drops.push(time_of_day_utc());
    }

    pub fn note_reconnection(&mut self) {
        self.summary.reconnections += 1;
    }

    /// Writes the summary section and closes the file; a recording without a sample is
    /// removed instead (`discarded`), so it can never stand in for a log.
    pub fn finish(mut self) -> std::io::Result<RecordingSummary> {
        use std::io::Write;
        // Far from the last sample, and no sample came after.
        self.summary.housekeeping_off_clock += self.far_housekeeping_us.len() as u64;
        let mut inner = self.writer.finish().map_err(std::io::Error::other)?;
        inner.flush()?;
        if self.summary.samples == 0 {
            drop(inner);
            std::fs::remove_file(&self.summary.path)?;
            self.summary.discarded = true;
            return Ok(self.summary);
        }
        inner.get_ref().sync_all()?;
        if let (Some(a), Some(b)) = (self.first_t_us, self.clock.sample_log_us) {
            self.summary.duration_s = (b - a) as f64 * 1e-6;
        }
        Ok(self.summary)
    }
}

/// The time of day now, UTC, "HH:MM:SS": when a link dropped.
pub(super) fn time_of_day_utc() -> String {
    let now = crate::coefficients::now_utc();
    // "2026-12-18T01:02:03Z": the time of day.
    now.get(11..19).unwrap_or(&now).to_string()
}

/// Whether two log times are further apart than SPEC 2's 5 s (a head's reading reaches no
/// sample further than that).
fn far_from(a_us: u64, b_us: u64) -> bool {
    a_us.abs_diff(b_us) as f64 * 1e-6 > crate::log::temperature::MAX_GAP_S
}

/// Housekeeping frames held for judging at the next sample, at most (a day at 1 Hz is 86,400;
/// past this a frame far from the last sample is off clock at once).
const MAX_FAR_HOUSEKEEPING: usize = 100_000;

/// Where a sample stands on the log's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Stamp {
    /// At this log time, after the sample before.
    Next(u64),
    /// At this log time, the first after a restart (its clock went back, its sequence numbers
    /// began again).
    Restart(u64),
    /// Stamped before the sample before with its sequence number going on: no restart, a
    /// clock that cannot be believed there.
    Back,
}

/// A restart's shift moves the log's clock this far past every log time given out, beyond its
/// second's gap: a housekeeping frame measured a little before the restart's first sample
/// (SPEC 2 allows a reading up to 5 s from a sample) goes on too.
const RESTART_MARGIN_US: u64 = 6_000_000;

/// The instrument's clock as its frames show it, and the shift that keeps log times going on
/// across its restarts. The samples say when it restarted (their clock back and their
/// sequence numbers begun again); a housekeeping frame takes their shift, and is left out
/// where its time would go back before the last housekeeping frame's (so a restart's first
/// frames, on the old shift until a sample shows the restart, are left out).
#[derive(Debug, Default)]
pub(super) struct Clock {
    /// The last sample's instrument time and sequence number.
    last_sample: Option<(u64, u32)>,
    /// The last log times given to a sample (the last sample written) and to a housekeeping
    /// frame.
    sample_log_us: Option<u64>,
    housekeeping_log_us: Option<u64>,
    /// Added to the instrument's clock.
    shift_us: u64,
}

impl Clock {
    /// The log time of a sample at instrument time `t_us` with sequence number `seq`.
    pub(super) fn sample(&mut self, t_us: u64, seq: u32) -> Stamp {
        let stamp = match self.last_sample {
            // (A sample at the time of the one before, its sequence going on, is as little
            // believed: the log would start a new segment at a repeated time.)
            Some((t, last_seq)) if t_us < t || (t_us == t && seq == last_seq.wrapping_add(1)) => {
                if seq == last_seq.wrapping_add(1) {
                    // The clock is not believed here, the sequence goes on: the next sample is
                    // judged against this one's number and the last time believed.
                    self.last_sample = Some((t, seq));
                    return Stamp::Back;
                }
                // Past every log time given out, with a gap of seconds.
                let latest = self
                    .sample_log_us
                    .max(self.housekeeping_log_us)
                    .unwrap_or(0);
                self.shift_us = (latest + RESTART_MARGIN_US + 1_000_000).saturating_sub(t_us);
                Stamp::Restart(t_us.saturating_add(self.shift_us))
            }
            _ => Stamp::Next(t_us.saturating_add(self.shift_us)),
        };
        self.last_sample = Some((t_us, seq));
        if let Stamp::Next(t) | Stamp::Restart(t) = stamp {
            self.sample_log_us = Some(t);
        }
        stamp
    }

    /// The log time of a housekeeping frame at instrument time `t_us`; `None` where it would go
    /// back (before the last housekeeping frame's).
    pub(super) fn housekeeping(&mut self, t_us: u64) -> Option<u64> {
        let t = t_us.saturating_add(self.shift_us);
        if self.housekeeping_log_us.is_some_and(|h| t < h) {
            return None;
        }
        self.housekeeping_log_us = Some(t);
        Some(t)
    }
}

#[cfg(test)]
mod tests {
    use super::super::frame::Housekeeping;
    use super::*;
    use crate::link::emulator::{Faults, Stream};
    use crate::sim;

    #[test]
    fn a_head_without_readings_is_a_dash_in_the_summary_not_nan() {
        let summary = RecordingSummary {
            temperature_first_c: Some([f64::NAN, 17.04, 18.0, 19.0]),
            temperature_last_c: Some([f64::NAN, 18.46, 18.0, 18.9]),
            ..RecordingSummary::default()
        };
        assert_eq!(
            summary.temperature_words().unwrap(),
            "heads - to -, 17.0 to 18.5, 18.0 to 18.0, 19.0 to 18.9 degrees C (changed by up to +1.4)"
        );
        // A head that went up and came back: how far, beside the change.
        let summary = RecordingSummary {
            temperature_low_c: Some([f64::NAN, 17.04, 18.0, 18.9]),
            temperature_high_c: Some([f64::NAN, 18.46, 21.7, 19.0]),
            ..summary
        };
        assert_eq!(
            summary.temperature_words().unwrap(),
            "heads - to -, 17.0 to 18.5, 18.0 to 18.0, 19.0 to 18.9 degrees C (changed by up to +1.4, over 3.7 degrees on the way)"
        );
    }

    /// A recording into a fresh folder (kept while the folder is), and its path.
    fn recording() -> (tempfile::TempDir, PathBuf, Recorder) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("g.mcap");
        let rec = Recorder::create(&path, None).unwrap();
        (dir, path, rec)
    }

    /// A housekeeping frame at `t_us` with the heads at `temp_c`.
    fn heads_at(t_us: u64, temp_c: [f32; 4]) -> Housekeeping {
        Housekeeping { t_us, temp_c }
    }

    #[test]
    fn a_recording_never_overwrites_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ground.mcap");
        std::fs::write(&path, b"an earlier log").unwrap();
        let e = Recorder::create(&path, None).err().expect("refused");
        assert!(e.to_string().contains("never overwrites"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"an earlier log");
    }

    #[test]
    fn an_instrument_restart_mid_recording_keeps_every_sample_as_a_new_segment() {
        let (_dir, path, mut rec) = recording();
        let mut before = Stream::new(sim::Kind::Ground, 2, 40.0, 10.0, Faults::default());
        for _ in 0..300 {
            rec.sample(&before.next_sample()).unwrap();
        }
        // Power cycled: seq and clock start again at 0.
        let mut after = Stream::new(sim::Kind::Ground, 2, 40.0, 10.0, Faults::default());
        for _ in 0..200 {
            rec.sample(&after.next_sample()).unwrap();
        }
        let summary = rec.finish().unwrap();
        assert_eq!(summary.samples, 500);
        assert_eq!(summary.restarts, 1);
        assert!(
            summary
                .clauses()
                .contains("; the instrument restarted once")
        );
        let log = crate::log::import(&path).expect("the recording imports");
        assert_eq!(log.t_s.len(), 500);
        assert_eq!(log.segments, vec![0..300, 300..500]);
        assert!(
            log.t_s.windows(2).all(|w| w[1] >= w[0]),
            "times never go back"
        );
    }

    #[test]
    fn a_restart_the_heads_temperature_shows_first_moves_both_topics_on() {
        let (_dir, path, mut rec) = recording();
        let heads = |t_us| heads_at(t_us, [20.0, 20.1, 20.2, 20.3]);
        let mut before = Stream::new(sim::Kind::Ground, 2, 40.0, 10.0, Faults::default());
        for k in 0..300 {
            let s = before.next_sample();
            if k % 40 == 0 {
                rec.housekeeping(&heads(s.t_us)).unwrap();
            }
            // A housekeeping frame stamped a little before the sample it follows is no restart.
            if k == 110 {
                rec.housekeeping(&heads(s.t_us - 200_000)).unwrap();
            }
            rec.sample(&s).unwrap();
        }
        // Power cycled: the housekeeping frame comes before the first sample.
        let mut after = Stream::new(sim::Kind::Ground, 2, 40.0, 10.0, Faults::default());
        for k in 0..200 {
            let s = after.next_sample();
            if k % 40 == 0 {
                rec.housekeeping(&heads(s.t_us)).unwrap();
            }
            rec.sample(&s).unwrap();
        }
        let summary = rec.finish().unwrap();
        assert_eq!(summary.restarts, 1);
        assert_eq!(summary.gaps, 0, "a restart is no gap in the samples");
        // The frame before the restart's first sample is on the old shift, far behind: left
        // out (its clock is the samples', and they had not yet shown the restart).
        assert_eq!(summary.housekeeping_back_in_time, 1);
        let log = crate::log::import(&path).expect("the recording imports");
        assert_eq!(log.t_s.len(), 500);
        assert_eq!(log.segments, vec![0..300, 300..500]);
        let records = &log.temperature.as_ref().expect("temperatures").records;
        assert_eq!(records.len(), 8 + 1 + 4);
        assert!(records.windows(2).all(|w| w[1].0 >= w[0].0));
        // The heads' readings after the restart stand with the samples after it.
        assert_eq!(records[9].0, log.t_s[340]);
    }

    #[test]
    fn a_clock_set_back_once_is_no_restart_and_late_housekeeping_is_kept() {
        let (_dir, path, mut rec) = recording();
        let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 20.0, Faults::default());
        for k in 0..600u64 {
            let mut s = stream.next_sample();
            // The clock set back by 0.175 s at sample 300 (re-synced), for good.
            if k >= 300 {
                s.t_us -= 175_000;
            }
            // Each heads' reading stamped 4 s before it is sent (a slow conversion).
            if k % 40 == 0 && s.t_us > 4_000_000 {
                rec.housekeeping(&heads_at(s.t_us - 4_000_000, [20.0; 4]))
                    .unwrap();
            }
            rec.sample(&s).unwrap();
        }
        let summary = rec.finish().unwrap();
        assert_eq!(summary.restarts, 0, "a clock set back is no restart");
        assert_eq!(summary.gaps, 0);
        // The samples stamped before the last believed one (0.175 s of them) are left out.
        assert_eq!(summary.samples_back_in_time, 7);
        assert_eq!(summary.housekeeping_back_in_time, 0, "late, not back");
        assert_eq!(
            summary.housekeeping_off_clock, 0,
            "4 s late is within SPEC 2's 5 s"
        );
        let log = crate::log::import(&path).expect("the recording imports");
        assert_eq!(log.t_s.len(), 593);
        assert_eq!(log.temperature.as_ref().unwrap().records.len(), 11);
    }

    #[test]
    fn housekeeping_far_from_the_samples_and_readings_out_of_range_are_told_as_the_logs_read_them()
    {
        let (_dir, path, mut rec) = recording();
        let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 400.0, Faults::default());
        for k in 0..400u64 {
            let s = stream.next_sample();
            if k % 40 == 0 {
                // Head 0 reads 1e30 (a broken channel), head 1 -300; the last three frames
                // stamped a minute late.
                let late = if k >= 280 { 60_000_000 } else { 0 };
                let at = 20.0 + k as f32 / 400.0;
                rec.housekeeping(&heads_at(s.t_us + late, [1e30, -300.0, at, 18.0]))
                    .unwrap();
            }
            rec.sample(&s).unwrap();
        }
        // A pause of a minute: the first frame after it, handed on before the samples that
        // came with it, is far from the sample before the pause but not from the next.
        for _ in 0..12_000 {
            stream.next_sample();
        }
        let s = stream.next_sample();
        rec.pause();
        rec.housekeeping(&heads_at(s.t_us, [1e30, -300.0, 20.9, 18.0]))
            .unwrap();
        rec.sample(&s).unwrap();
        let summary = rec.finish().unwrap();
        assert_eq!(summary.housekeeping_off_clock, 3);
        let clauses = summary.clauses();
        assert!(
            clauses.contains("3 housekeeping frames (the heads' temperatures) were stamped over 5 s from every sample"),
            "{clauses}"
        );
        // The broken heads are no reading, as the logs read them: not 1e30, not -300.
        assert!(
            clauses.contains(
                "heads - to -, - to -, 20.0 to 20.9, 18.0 to 18.0 degrees C (changed by up to +0.9)"
            ),
            "{clauses}"
        );
        // Recorded as sent: nothing lost.
        let log = crate::log::import(&path).expect("the recording imports");
        assert_eq!(log.temperature.as_ref().unwrap().records.len(), 11);
        assert_eq!((summary.pauses, summary.paused_samples), (1, 12_000));
    }

    #[test]
    fn frames_whose_clock_goes_back_without_a_restart_are_left_out() {
        let (_dir, path, mut rec) = recording();
        let mut stream = Stream::new(sim::Kind::Ground, 2, 40.0, 10.0, Faults::default());
        for k in 0..300u64 {
            let mut s = stream.next_sample();
            // Every tenth sample stamped a second early, its sequence number going on.
            if k % 10 == 9 {
                s.t_us -= 1_000_000;
            }
            // The housekeeping clock running backwards.
            if k % 40 == 0 {
                rec.housekeeping(&heads_at(100_000_000 - k * 25_000, [20.0; 4]))
                    .unwrap();
            }
            rec.sample(&s).unwrap();
        }
        let summary = rec.finish().unwrap();
        assert_eq!(summary.restarts, 0);
        assert_eq!(summary.gaps, 0, "left out, not lost");
        assert_eq!(summary.samples_back_in_time, 30);
        assert!(summary.housekeeping_back_in_time >= 6);
        assert!(
            summary
                .clauses()
                .contains("30 samples stamped before the one before them")
        );
        let log = crate::log::import(&path).expect("the recording imports");
        assert_eq!(log.t_s.len(), 270);
        assert!(
            (log.sample_rate_hz - 40.0).abs() < 0.1,
            "{}",
            log.sample_rate_hz
        );
    }
}
