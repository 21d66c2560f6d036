//! A ground-rotation session: the reader's events turned into what the operator is shown (link
//! counts, rate, instrument, attitude, coverage, live C_T) and, while recording, into the MCAP
//! file. `gradcal record` and the desktop app both drive one of these, so the two show the same
//! figures from the same code.

use std::path::Path;
use std::time::Instant;

use super::frame::{LinkStats, STATUS_ATTITUDE_VALID, STATUS_OVER_RANGE, Sample};
use super::recorder::{Recorder, RecordingSummary};
use super::serial::LinkEvent;
use crate::coefficients::CoefficientFile;
use crate::coefficients::apply::Corrector;
use crate::coefficients::savgol::SavgolError;
use crate::coverage::{Coverage, Verdict};
use crate::geometry::{self, Fluxgates};

/// Whether a sample from the link has valid readings: no fluxgate over range (status bit 2)
/// and every reading finite.
fn sample_is_valid(s: &Sample) -> bool {
    s.status & STATUS_OVER_RANGE == 0 && s.b_nt.as_flattened().iter().all(|v| v.is_finite())
}

/// A connected link with no valid frame for this long is silent: the instrument stopped
/// sending, or nothing is on the port.
pub const SILENT_AFTER: std::time::Duration = std::time::Duration::from_secs(2);

/// The live C_T level beyond which the stage-1 coefficients cannot be this instrument's: a
/// ground site reads some hundreds of nT/m (the fixtures' about 200), another instrument's
/// coefficients give some 10,000.
pub const CT_MISFIT_NT_M: f64 = 3000.0;
/// How many of the latest live C_T points that level is judged on.
pub const CT_MISFIT_POINTS: usize = 200;

/// Longest C_T trace kept (an hour at 40 Hz); older points are dropped first.
pub const MAX_TRACE: usize = 144_000;

/// C_T of the samples as they come, when stage-1 coefficients are known.
struct LiveTensor {
    corrector: Corrector,
    window: Vec<(u32, Fluxgates)>,
    /// Running mean and sum of squares (Welford) over the recorded samples.
    count: u64,
    mean: f64,
    m2: f64,
    now: Option<f64>,
}

impl LiveTensor {
    fn new(corrector: Corrector) -> LiveTensor {
        LiveTensor {
            corrector,
            window: Vec::new(),
            count: 0,
            mean: 0.0,
            m2: 0.0,
            now: None,
        }
    }

    /// Takes a sample (with the heads' latest temperatures, for a file with temperature
    /// terms); returns the stage-1 components of the window's centre when the window holds
    /// consecutive samples.
    fn push(&mut self, s: &Sample, temp_c: Option<[f64; 4]>) -> Option<[f64; 6]> {
        let w = 2 * self.corrector.margin() + 1;
        // An over-range sample is a gap (SPEC.md section 2.1): the window starts again.
        if !sample_is_valid(s) {
            self.window.clear();
            return None;
        }
        if self
            .window
            .last()
            .is_some_and(|(seq, _)| s.seq != seq.wrapping_add(1))
        {
            self.window.clear();
        }
        self.window.push((s.seq, s.b_nt.map(|v| v.map(f64::from))));
        if self.window.len() > w {
            self.window.remove(0);
        }
        if self.window.len() < w {
            return None;
        }
        let segment: Vec<Fluxgates> = self.window.iter().map(|(_, b)| *b).collect();
        let g_mid =
            self.corrector
                .unscaled_components(&segment, self.corrector.margin(), temp_c.as_ref());
        if g_mid.iter().any(|v| v.is_nan()) {
            // A file with temperature terms before a head's temperature came.
            self.now = None;
            return None;
        }
        self.now = Some(geometry::ct(&self.corrector.scaled(&g_mid)));
        Some(g_mid)
    }

    fn count_now(&mut self) {
        if let Some(ct) = self.now {
            self.count += 1;
            let d = ct - self.mean;
            self.mean += d / self.count as f64;
            self.m2 += d * (ct - self.mean);
        }
    }
}

/// Whether samples go to the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordState {
    /// No file open.
    Idle,
    Recording,
    /// The file stays open; samples are not written and coverage does not grow.
    Paused,
}

/// Everything a live view shows, kept up to date from the reader's events.
pub struct Session {
    pub port: String,
    pub connected: bool,
    pub last_disconnect: Option<String>,
    /// When it went, UTC ("HH:MM:SS").
    pub last_disconnect_utc: Option<String>,
    pub stats: LinkStats,
    /// The instrument's serial number from its info frames (empty until one arrives).
    pub serial: String,
    /// Its baselines, from the same frames.
    pub baselines: Option<crate::geometry::Baselines>,
    /// When the last sample frame came (or the link connected): past [`SILENT_AFTER`] the
    /// link is silent (info and housekeeping frames alone record nothing).
    pub last_frame: Instant,
    last_info: Option<String>,
    /// The last sample decoded.
    pub latest: Option<Sample>,
    /// The heads' temperatures of the last housekeeping frame, degrees C (NaN: no reading),
    /// and when it came.
    pub temperature_c: Option<([f64; 4], Instant)>,
    /// The heads' temperatures at the recording's first housekeeping frame.
    pub recording_temperature_c: Option<[f64; 4]>,
    /// Coverage of the recorded samples.
    pub coverage: Coverage,
    /// (instrument time s, C_T nT/m) of every sample since connecting, when coefficients are
    /// known; a NaN value marks a gap.
    pub ct_trace: Vec<[f64; 2]>,
    /// The trace's clock: the instrument's, moved on past its restarts (a restart is a gap).
    trace_clock: super::recorder::Clock,
    last_seq: Option<u32>,
    /// Samples of the last finished recording: what its coverage and live C_T's spread are of
    /// until the next one starts.
    finished_samples: u64,
    /// The mean live C_T over the last finished recording, for its prediction once other
    /// coefficients came (their live C_T starts from nothing).
    finished_ct_mean: Option<f64>,
    live: Option<LiveTensor>,
    /// The stage-1 coefficients, for checking that the solve accepts the recording.
    stage1: Option<CoefficientFile>,
    /// The ground stage's settings the solve will use (the app's, or the defaults): the check
    /// and the prediction use them too.
    solver: crate::solve::ground::Settings,
    /// The total field the recording carries, nT.
    recording_field_nt: Option<f64>,
    /// The running check was made with settings changed since.
    check_stale: bool,
    check: Check,
    recorder: Option<Recorder>,
    /// When the recording began: a silence counts in it only from there.
    recording_since: Option<Instant>,
    paused: bool,
    /// (sequence number, instrument time) of the first sample since connecting or since the
    /// instrument restarted: its clock's rate is measured from there.
    clock_ref: Option<(u32, u64)>,
    pub started: Instant,
}

impl Session {
    /// A session on `port`, with stage-1 coefficients for live C_T and the predicted stage-2
    /// uncertainty when given.
    pub fn new(port: &str, coefficients: Option<&CoefficientFile>) -> Result<Session, SavgolError> {
        let stage1 = coefficients.cloned();
        let live = match coefficients {
            Some(file) => Some(LiveTensor::new(Corrector::new(file)?)),
            None => None,
        };
        Ok(Session {
            port: port.to_string(),
            connected: true,
            last_disconnect: None,
            last_disconnect_utc: None,
            stats: LinkStats::default(),
            serial: String::new(),
            baselines: None,
            last_frame: Instant::now(),
            last_info: None,
            latest: None,
            temperature_c: None,
            recording_temperature_c: None,
            coverage: Coverage::new(),
            ct_trace: Vec::new(),
            trace_clock: Default::default(),
            last_seq: None,
            finished_samples: 0,
            finished_ct_mean: None,
            live,
            stage1,
            solver: Default::default(),
            recording_field_nt: None,
            check_stale: false,
            check: Check::None,
            recorder: None,
            recording_since: None,
            paused: false,
            clock_ref: None,
            started: Instant::now(),
        })
    }

    /// The ground stage's settings the solve will use, for the check of the recording and the
    /// prediction (a total field in them is the one to be typed for the solve).
    pub fn set_solver(&mut self, settings: crate::solve::ground::Settings) {
        if settings != self.solver {
            self.solver = settings;
            // A check made with other settings says nothing now; one running is let finish
            // (not a thread more each time a setting moves) and then made again.
            match &self.check {
                Check::Running { .. } => self.check_stale = true,
                _ => self.check = Check::None,
            }
        }
    }

    /// The uncertainty of the p the solve would give now: the rotation's part (the coverage's
    /// prediction) and the common scale's, which no rotation makes smaller, with the total
    /// field the recording carries (or the one set for the solve), the same model and
    /// settings as the stage.
    pub fn prediction(&self) -> Option<Prediction> {
        let rotation = self.coverage.predicted_sigma()?;
        let baselines = self.stage1.as_ref()?.baselines();
        let ct = self
            .live
            .as_ref()
            .filter(|l| l.count > 0)
            .map(|l| l.mean)
            .or(self.finished_ct_mean.filter(|_| self.recorder.is_none()))
            .map_or(0.0, f64::abs);
        // The solve's order: a total field set for it (screen 3's override), else the one
        // the recording carries.
        let field = self.solver.total_field_nt.or(self.recording_field_nt);
        let common = |f| crate::solve::ground::common_scale_sigma(&self.solver, baselines, f, ct);
        let total = rotation.hypot(common(field));
        // What a typed total field would buy, at the site's field the instrument reads.
        let with_field = match field {
            Some(_) => None,
            None => self
                .latest
                .map(|s| {
                    s.b_nt[0]
                        .iter()
                        .map(|v| f64::from(*v).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .filter(|f| *f > 1000.0)
                .map(|f| rotation.hypot(common(Some(f)))),
        };
        Some(Prediction {
            rotation,
            common: common(field),
            total,
            with_field,
        })
    }

    /// The coefficients the live C_T goes through.
    pub fn coefficients(&self) -> Option<&CoefficientFile> {
        self.stage1.as_ref()
    }

    /// Whether live C_T is computed.
    pub fn has_coefficients(&self) -> bool {
        self.live.is_some()
    }

    /// Uses new coefficients from here on (a recording going on restarts the coverage's
    /// uncertainty prediction, since it depends on them; a finished one's stays).
    pub fn set_coefficients(&mut self, file: &CoefficientFile) -> Result<(), SavgolError> {
        self.live = Some(LiveTensor::new(Corrector::new(file)?));
        self.stage1 = Some(file.clone());
        self.check = Check::None;
        self.ct_trace.clear();
        // A recording going on rebuilds the prediction from its next samples, through these
        // coefficients. A finished one's stays as it was judged while recorded, maps and
        // prediction: its samples are not kept to judge again, and without the prediction
        // the guide judged its maps by the stricter fractions (a solve after Finish took it
        // from 98 % to 65 % of the same maps).
        if self.recorder.is_some() {
            self.coverage.forget_prediction();
        }
        Ok(())
    }

    pub fn state(&self) -> RecordState {
        match (&self.recorder, self.paused) {
            (None, _) => RecordState::Idle,
            (Some(_), false) => RecordState::Recording,
            (Some(_), true) => RecordState::Paused,
        }
    }

    /// Where a total field reading `given_nt` is further than
    /// [`crate::log::TOTAL_FIELD_SLIP`] from what the fluxgates read at the last sample
    /// ([`crate::log::field_read_nt`]), in words: a slip of the keyboard (a digit dropped),
    /// said while the operator is still at the rotation point rather than at the solve. `None`
    /// where it agrees, or before a full sample.
    pub fn total_field_slip(&self, given_nt: f64) -> Option<String> {
        let s = self
            .latest
            .as_ref()
            .filter(|s| s.status & super::frame::STATUS_OVER_RANGE == 0)?;
        let read = crate::log::field_read_nt(&s.b_nt.map(|b| b.map(f64::from)))?;
        crate::log::total_field_slip(given_nt, read, "now")
    }

    /// Opens a new recording (coverage starts from nothing).
    pub fn start_recording(
        &mut self,
        path: &Path,
        site_total_field_nt: Option<f64>,
    ) -> std::io::Result<()> {
        let mut recorder = Recorder::create(path, site_total_field_nt)?;
        if let Some(json) = &self.last_info {
            recorder.info(json)?;
        }
        self.recorder = Some(recorder);
        self.recording_field_nt = site_total_field_nt;
        self.recording_since = Some(Instant::now());
        self.paused = false;
        self.recording_temperature_c = None;
        self.coverage = Coverage::new();
        self.check = Check::None;
        if let Some(l) = &mut self.live {
            (l.count, l.mean, l.m2) = (0, 0.0, 0.0);
        }
        Ok(())
    }

    /// Pauses or resumes the recording; what was recorded is flushed to disk on pausing.
    pub fn set_paused(&mut self, paused: bool) -> std::io::Result<()> {
        if self.paused && !paused {
            // A silence while paused is none of the recording's.
            self.recording_since = Some(Instant::now());
        }
        let pausing = paused && !self.paused;
        self.paused = paused;
        match &mut self.recorder {
            Some(r) if pausing => {
                r.pause();
                r.flush()
            }
            _ => Ok(()),
        }
    }

    /// Closes the recording; `None` when none was open.
    pub fn finish_recording(&mut self) -> Option<std::io::Result<RecordingSummary>> {
        self.detach_recording().map(Recorder::finish)
    }

    /// Takes the recording out of the session (it records no more), for the caller to close
    /// where waiting for the disk does no harm.
    pub fn detach_recording(&mut self) -> Option<Recorder> {
        self.paused = false;
        // A silence the recording ends in is one it had.
        self.note_silence();
        self.recording_since = None;
        // How far the heads moved is the finished recording's summary's to say now.
        self.recording_temperature_c = None;
        // (A session without a recording keeps the last one's figures.)
        if let Some(r) = &self.recorder {
            self.finished_samples = r.samples();
            self.finished_ct_mean = self.live.as_ref().filter(|l| l.count > 0).map(|l| l.mean);
        }
        self.recorder.take()
    }

    /// How long a connected link has had no valid frame, once that is past [`SILENT_AFTER`].
    pub fn silent_for(&self) -> Option<std::time::Duration> {
        let quiet = self.last_frame.elapsed();
        (self.connected && quiet > SILENT_AFTER).then_some(quiet)
    }

    /// A frame came: a silence before it, while recording, is counted in the recording.
    fn heard(&mut self) {
        self.note_silence();
        self.last_frame = Instant::now();
    }

    /// Counts the silence now, as far as it falls in the recording, in the recording.
    fn note_silence(&mut self) {
        if self.paused {
            return;
        }
        let (Some(quiet), Some(r), Some(since)) =
            (self.silent_for(), &mut self.recorder, self.recording_since)
        else {
            return;
        };
        let quiet = quiet.min(since.elapsed());
        if quiet > SILENT_AFTER {
            r.note_silence(quiet.as_secs_f64());
        }
    }

    /// How the instrument on the link differs from the one the stage-1 coefficients are for
    /// (serial, baselines), in words: said before anything is recorded.
    pub fn instrument_mismatch(&self) -> Option<String> {
        let file = self.stage1.as_ref()?;
        let here = self.baselines.unwrap_or(file.component_baselines());
        crate::log::other_instrument(
            (&self.serial, here),
            (&file.instrument.serial, file.component_baselines()),
        )
        .map(|m| {
            format!(
                "The instrument on the link is not the one the stage-1 coefficients are for ({m}): its live C_T and the guide's checks mean nothing for it. Connect that instrument, or load the flight of this one on screen 2."
            )
        })
    }

    /// Whether the serial on the link is another than the stage-1 coefficients' (both known):
    /// recording on is of no use then. Baselines alone that differ are said
    /// ([`Session::instrument_mismatch`]) but the solve only warns of them.
    fn other_serial(&self) -> bool {
        self.stage1.as_ref().is_some_and(|f| {
            !self.serial.is_empty()
                && !f.instrument.serial.is_empty()
                && self.serial != f.instrument.serial
        })
    }

    /// When the live C_T is far beyond any ground site's (the median of the latest
    /// [`CT_MISFIT_POINTS`] points past [`CT_MISFIT_NT_M`]), the words that say the
    /// coefficients do not fit.
    pub fn coefficients_misfit(&self) -> Option<String> {
        let mut recent: Vec<f64> = self
            .ct_trace
            .iter()
            .rev()
            .map(|p| p[1])
            .filter(|v| v.is_finite())
            .take(CT_MISFIT_POINTS)
            .collect();
        if recent.len() < CT_MISFIT_POINTS {
            return None;
        }
        let mid = recent.len() / 2;
        let level = *recent.select_nth_unstable_by(mid, f64::total_cmp).1;
        (level > CT_MISFIT_NT_M).then(|| {
            format!(
                "These coefficients do not fit this instrument: the live C_T reads {level:.0} nT/m where a ground site gives some hundreds (the stage-1 coefficients are another instrument's, or something magnetic is within a metre of it). Recording on will not help: load the flight of this instrument on screen 2, or move away from the iron."
            )
        })
    }

    /// Samples in the current recording.
    pub fn recorded(&self) -> u64 {
        self.recorder.as_ref().map_or(0, Recorder::samples)
    }

    /// Samples of the recording going on, else of the last finished one (what the coverage
    /// and live C_T's spread are of).
    pub fn recorded_or_finished(&self) -> u64 {
        self.recorder
            .as_ref()
            .map_or(self.finished_samples, Recorder::samples)
    }

    /// The current recording so far.
    pub fn recording_summary(&self) -> Option<&RecordingSummary> {
        self.recorder.as_ref().map(Recorder::summary)
    }

    /// What the current recording lacks so far, one clause each (none when nothing).
    pub fn recording_gaps(&self) -> Vec<String> {
        self.recorder
            .as_ref()
            .map(|r| r.summary().lacks())
            .unwrap_or_default()
    }

    /// Takes one event of the reader.
    pub fn handle(&mut self, event: LinkEvent) -> std::io::Result<()> {
        let recording = self.state() == RecordState::Recording;
        match event {
            LinkEvent::Samples(samples, _) => {
                if !samples.is_empty() {
                    self.heard();
                }
                for s in &samples {
                    // A lost or over-range sample breaks the trace: a NaN point, which plots
                    // as a gap, never a line across it.
                    // The trace's time; none for a sample stamped before the one before.
                    use super::recorder::Stamp;
                    let (t_s, restarted) = match self.trace_clock.sample(s.t_us, s.seq) {
                        Stamp::Next(t) => (Some(t as f64 * 1e-6), false),
                        Stamp::Restart(t) => (Some(t as f64 * 1e-6), true),
                        Stamp::Back => (None, false),
                    };
                    let gap = restarted
                        || self
                            .last_seq
                            .is_some_and(|last| s.seq != last.wrapping_add(1))
                        || !sample_is_valid(s);
                    self.last_seq = Some(s.seq);
                    if let Some(t_s) = t_s
                        && gap
                        && self.ct_trace.last().is_some_and(|p| !p[1].is_nan())
                    {
                        self.ct_trace.push([t_s, f64::NAN]);
                    }
                    // Temperatures older than the SPEC's 5 s are none.
                    let temp = self
                        .temperature_c
                        .filter(|(_, at)| {
                            at.elapsed().as_secs_f64() <= crate::log::temperature::MAX_GAP_S
                        })
                        .map(|(t, _)| t);
                    let g_mid = self.live.as_mut().and_then(|l| l.push(s, temp));
                    if let Some(ct) = self.live.as_ref().and_then(|l| l.now)
                        && let Some(t_s) = t_s
                        && g_mid.is_some()
                    {
                        if self.ct_trace.len() >= MAX_TRACE {
                            self.ct_trace.drain(..MAX_TRACE / 4);
                        }
                        self.ct_trace.push([t_s, ct]);
                    }
                    if recording {
                        if let Some(r) = &mut self.recorder {
                            r.sample(s)?;
                        }
                        if g_mid.is_some()
                            && let Some(l) = &mut self.live
                        {
                            l.count_now();
                        }
                        // Over-range samples are in the file but say nothing of coverage.
                        if sample_is_valid(s) {
                            let attitude = (s.status & STATUS_ATTITUDE_VALID != 0
                                && s.attitude_deg.iter().all(|a| a.is_finite()))
                            .then(|| s.attitude_deg.map(f64::from));
                            self.coverage
                                .add(attitude, &s.b_nt.map(|v| v.map(f64::from)), g_mid);
                        }
                    }
                }
                if let Some(s) = samples.last() {
                    self.latest = Some(*s);
                    // A restarted instrument starts its count and clock again.
                    if self
                        .clock_ref
                        .is_none_or(|(seq0, t0)| s.seq < seq0 || s.t_us < t0)
                    {
                        self.clock_ref = Some((s.seq, s.t_us));
                    }
                }
                self.update_check();
            }
            LinkEvent::Info(json) => {
                if let Ok(info) = serde_json::from_str::<crate::log::InstrumentInfo>(&json) {
                    self.baselines = Some(info.baselines());
                    self.serial = info.serial;
                }
                if let Some(r) = &mut self.recorder {
                    r.info(&json)?;
                }
                self.last_info = Some(json);
            }
            LinkEvent::Housekeeping(h) => {
                // (Shown as the logs read it: a value out of range is no reading.)
                let temp = h
                    .temp_c
                    .map(|v| crate::log::temperature::reading(f64::from(v)));
                self.temperature_c = Some((temp, Instant::now()));
                if recording {
                    self.recording_temperature_c.get_or_insert(temp);
                    if let Some(r) = &mut self.recorder {
                        r.housekeeping(&h)?;
                    }
                }
            }
            LinkEvent::Stats(st) => self.stats = st,
            LinkEvent::Connected { .. } => {
                if let (false, Some(r)) = (self.connected, &mut self.recorder) {
                    r.note_reconnection();
                }
                self.connected = true;
                self.last_frame = Instant::now();
            }
            LinkEvent::Disconnected { reason } => {
                // A silence that ends in the drop is part of the drop.
                self.last_frame = Instant::now();
                if let (true, Some(r)) = (self.connected, &mut self.recorder) {
                    r.note_drop();
                }
                self.connected = false;
                if let Some(r) = &mut self.recorder {
                    r.flush()?;
                }
                // With the time of day (UTC): said after the link came back too.
                self.last_disconnect_utc = Some(super::recorder::time_of_day_utc());
                self.last_disconnect = Some(reason);
            }
        }
        Ok(())
    }

    /// The instrument's sample rate by its own clock (sequence numbers over instrument time,
    /// so neither gaps nor the speed the frames arrive at change it), Hz.
    pub fn instrument_rate_hz(&self) -> Option<f64> {
        let ((seq0, t0), last) = (self.clock_ref?, self.latest.as_ref()?);
        let samples = last.seq.wrapping_sub(seq0) as f64;
        let seconds = last.t_us.saturating_sub(t0) as f64 * 1e-6;
        (samples > 0.0 && seconds > 0.0).then(|| samples / seconds)
    }

    /// The heads' temperatures in words, when the instrument sends them: each head's last
    /// reading and, while recording, how far the heads moved since the recording began (a
    /// reading older than the SPEC's 5 s is said to be old).
    pub fn temperature_words(&self) -> Option<String> {
        let (now, at) = self.temperature_c?;
        let mut s = format!(
            "heads 0-3: {} degrees C",
            now.iter()
                .map(|v| reading_words(*v, 2))
                .collect::<Vec<_>>()
                .join(" ")
        );
        let age = at.elapsed().as_secs_f64();
        if age > crate::log::temperature::MAX_GAP_S {
            s += &format!(" ({age:.0} s ago: no reading since)");
        }
        if let Some(start) = self.recording_temperature_c {
            let moved = largest_change(&start, &now);
            s += &format!(", changed by up to {moved:+.2} since the recording began");
        }
        Some(s)
    }

    /// C_T of the last sample, nT/m.
    pub fn ct_now(&self) -> Option<f64> {
        self.live.as_ref().and_then(|l| l.now)
    }

    /// (standard deviation of C_T over the recorded samples, their count).
    pub fn ct_spread(&self) -> Option<(f64, u64)> {
        self.live.as_ref().map(|l| {
            let sd = if l.count < 2 {
                0.0
            } else {
                (l.m2 / (l.count - 1) as f64).sqrt()
            };
            (sd, l.count)
        })
    }

    /// Whether the recording is enough, or the next motion in words. With stage-1
    /// coefficients, "enough" is what the solve itself says of the recording so far
    /// ([`crate::solve::check_ground`]): the coverage asks for it, and until it answers, or
    /// when it refuses, the verdict says so.
    pub fn verdict(&self) -> Verdict {
        // What makes recording on useless comes first.
        let mismatch = self.instrument_mismatch().filter(|_| self.other_serial());
        if let Some(why) = mismatch.or_else(|| self.coefficients_misfit()) {
            return Verdict::NotYet(why);
        }
        if let Some(quiet) = self.silent_for() {
            return Verdict::NotYet(format!(
                "No frame from the instrument for {:.0} s: check the cable and that the instrument is on (the recording waits; what it has is kept).",
                quiet.as_secs_f64()
            ));
        }
        if !self.connected {
            return Verdict::NotYet(
                "The link dropped: reconnect the cable. What was recorded is kept, and the recording goes on when the instrument is back.".to_string(),
            );
        }
        match self.coverage.verdict() {
            Verdict::Enough if self.stage1.is_some() => match &self.check {
                Check::Done { result: Ok(()), .. } => Verdict::Enough,
                Check::Done {
                    result: Err(why), ..
                } => Verdict::NotYet(format!(
                    "The coverage looks enough, but the solve refuses the recording so far: {}",
                    crate::error::chain(why)
                )),
                _ => Verdict::NotYet(
                    "The coverage looks enough: checking that the solve accepts it…".to_string(),
                ),
            },
            v => v,
        }
    }

    /// Starts or collects the solve's check of the recording when the coverage says enough:
    /// once, and again after [`RECHECK_SAMPLES`] more samples when it refused.
    fn update_check(&mut self) {
        if let Check::Running { result, samples } = &self.check
            && let Ok(r) = result.try_recv()
        {
            self.check = if std::mem::take(&mut self.check_stale) {
                Check::None
            } else {
                Check::Done {
                    result: r,
                    samples: *samples,
                }
            };
        }
        let recorded = self.recorded();
        let due = match &self.check {
            Check::None => true,
            Check::Done {
                result: Err(_),
                samples,
            } => recorded >= samples + RECHECK_SAMPLES,
            _ => false,
        };
        if !due || self.state() != RecordState::Recording {
            return;
        }
        if self.coverage.verdict() != Verdict::Enough {
            return;
        }
        let (Some(stage1), Some(recorder)) = (self.stage1.clone(), self.recorder.as_mut()) else {
            return;
        };
        // What was recorded is in the file once flushed; the check reads it there.
        if recorder.flush().is_err() {
            return;
        }
        let path = recorder.summary().path.clone();
        let solver = self.solver.clone();
        let (tx, rx) = std::sync::mpsc::sync_channel(1);
        let spawned = std::thread::Builder::new()
            .name("check-recording".into())
            .spawn(move || {
                let result = crate::log::import(&path)
                    .map_err(Refusal::Read)
                    .and_then(|log| {
                        crate::solve::check_ground(&log, &stage1, &solver).map_err(Refusal::Solve)
                    });
                let _ = tx.send(result);
            });
        if spawned.is_ok() {
            self.check = Check::Running {
                result: rx,
                samples: recorded,
            };
        }
    }
}

/// The p uncertainty the solve would give now, relative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// From the rotation so far.
    pub rotation: f64,
    /// From the common scale (the total field or the fluxgates' tolerance, and the baselines).
    pub common: f64,
    pub total: f64,
    /// The total with a total-field reading, when there is none.
    pub with_field: Option<f64>,
}

impl Prediction {
    /// In words, for the guide and `record`'s view.
    pub fn words(&self) -> String {
        format!(
            "predicted p uncertainty {:.3} % ({:.3} % from the rotation, {:.3} % from the common scale)",
            100.0 * self.total,
            100.0 * self.rotation,
            100.0 * self.common
        )
    }

    /// What the site's total field buys, in words, when it is not given; `how` says where to
    /// give it.
    pub fn ask_for_the_field(&self, how: &str) -> Option<String> {
        let with = self.with_field?;
        (with < 0.9 * self.total).then(|| {
            format!(
                "The site's total field makes the scales {:.1}x tighter ({:.3} % -> {:.3} %): read it at the rotation point and {how}.",
                self.total / with,
                100.0 * self.total,
                100.0 * with
            )
        })
    }
}

/// After a refused check, the recording is checked again this many samples later.
const RECHECK_SAMPLES: u64 = 400;

/// The solve's check of the recording so far.
enum Check {
    None,
    Running {
        result: std::sync::mpsc::Receiver<Result<(), Refusal>>,
        samples: u64,
    },
    Done {
        result: Result<(), Refusal>,
        samples: u64,
    },
}

/// Why the check refused the recording so far.
#[derive(Debug, thiserror::Error)]
enum Refusal {
    #[error("the recording cannot be read back")]
    Read(#[source] crate::log::LogError),
    #[error(transparent)]
    Solve(crate::solve::SolveError),
}

/// A head's temperature reading in words, `decimals` after the point; "-" for none.
pub(crate) fn reading_words(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "-".to_string()
    }
}

/// The largest change of any head's reading from `from` to `to`, with its sign (0 where no head
/// has both).
pub(crate) fn largest_change(from: &[f64; 4], to: &[f64; 4]) -> f64 {
    (0..4)
        .map(|h| to[h] - from[h])
        .filter(|d| d.is_finite())
        .fold(0.0f64, |m, d| if d.abs() > m.abs() { d } else { m })
}

#[cfg(test)]
mod tests;
