//! The instrument emulator: streams a simulated ground rotation (or flight) as SPEC.md
//! section 3 frames in real time, with info frames at start-up and once a second, and the
//! faults a field link shows: corrupted bytes, dropped frames, junk between frames, stalls,
//! and (in `gradcal emulate`) hang-ups.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::frame::{
    self, Frame, Housekeeping, STATUS_ATTITUDE_VALID, STATUS_POSITION_VALID, Sample,
};
use crate::log::Log;
use crate::sim;

/// Fault settings; all fractions are probabilities in 0..1.
#[derive(Debug, Clone, Default)]
pub struct Faults {
    /// Probability that any one byte of a frame is corrupted.
    pub corrupt_bytes: f64,
    /// Probability that a sample frame is not sent at all.
    pub drop_frames: f64,
    /// Probability of 1-20 junk bytes before a frame.
    pub junk: f64,
    /// Probability that a sample reports a fluxgate over range (status bit 2, one reading NaN).
    pub over_range: f64,
}

/// What became of one sample frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    Sent,
    /// Sent with at least one byte changed.
    Corrupted,
    Dropped,
}

/// The frames of a simulated log, looped, with faults.
pub struct Stream {
    log: Log,
    info: String,
    k: usize,
    seq: u32,
    t0_us: u64,
    period_us: f64,
    faults: Faults,
    rng: ChaCha8Rng,
}

impl Stream {
    /// Simulates the log the emulator plays (`duration_s` of it, looped).
    pub fn new(
        kind: sim::Kind,
        seed: u64,
        rate_hz: f64,
        duration_s: f64,
        faults: Faults,
    ) -> Stream {
        let mut s = sim::Settings::new(kind, seed);
        s.rate_hz = rate_hz;
        s.duration_s = duration_s.max(2.0 / rate_hz);
        let (log, _) = sim::simulate(&s);
        let mut info = serde_json::to_value(&log.info).expect("info serialises");
        info["rate_hz"] = serde_json::json!(rate_hz);
        Stream {
            info: info.to_string(),
            log,
            k: 0,
            seq: 0,
            t0_us: 1_000_000,
            period_us: 1e6 / rate_hz,
            faults,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xE3E3),
        }
    }

    /// The info frame's text (`gradcal.InstrumentInfo` and `rate_hz`, JSON).
    pub fn info_json(&self) -> String {
        self.info.clone()
    }

    /// The info frame, encoded.
    pub fn info_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        frame::encode(&Frame::Info(self.info_json()), &mut out).expect("the info text is short");
        out
    }

    /// The next sample as the instrument measured it (before faults).
    pub fn next_sample(&mut self) -> Sample {
        let k = self.k;
        let n = self.log.t_s.len();
        self.k = (self.k + 1) % n;
        let b = self.log.b_nt[k];
        let att = self.log.attitude_deg.as_ref().and_then(|a| a[k]);
        let pos = self.log.position.as_ref().map(|p| p[k]).unwrap_or_default();
        let s = Sample {
            seq: self.seq,
            t_us: self.t0_us + (f64::from(self.seq) * self.period_us).round() as u64,
            b_nt: b.map(|v| v.map(|x| x as f32)),
            attitude_deg: att.unwrap_or_default().map(|x| x as f32),
            lat_deg: pos[0],
            lon_deg: pos[1],
            alt_m: pos[2] as f32,
            status: if att.is_some() {
                STATUS_ATTITUDE_VALID | STATUS_POSITION_VALID
            } else {
                STATUS_POSITION_VALID
            },
        };
        self.seq = self.seq.wrapping_add(1);
        // The simulated log plays again from its start: the field and attitude jump there, so
        // one sequence number is skipped, a gap that starts a new segment as a real
        // instrument's lost sample would (nothing is taken across it).
        if self.k == 0 {
            self.seq = self.seq.wrapping_add(1);
        }
        s
    }

    /// The heads' temperatures at sample `k` of the log, as a housekeeping frame about once a
    /// second (instruments with head sensors; the simulated one warms in the sun).
    fn housekeeping(&self, k: usize, t_us: u64) -> Option<Housekeeping> {
        let per_second = self.rate_hz().round().max(1.0) as usize;
        let t = self.log.temperature.as_ref()?;
        k.is_multiple_of(per_second).then(|| Housekeeping {
            t_us,
            temp_c: t.at_sample[k].map(|v| v as f32),
        })
    }

    /// The next sample, the bytes to send for it (junk, a housekeeping frame about once a
    /// second, the sample frame with faults), and the sample frame's fate.
    pub fn next_bytes(&mut self) -> (Sample, Vec<u8>, Fate) {
        let k = self.k;
        let mut s = self.next_sample();
        if self.faults.over_range > 0.0
            && self.rng.random_bool(self.faults.over_range.clamp(0.0, 1.0))
        {
            s.status |= frame::STATUS_OVER_RANGE;
            s.b_nt[0][0] = f32::NAN;
        }
        let mut out = Vec::with_capacity(160);
        if self.rng.random_bool(self.faults.junk.clamp(0.0, 1.0)) {
            let n = self.rng.random_range(1..=20);
            out.extend((0..n).map(|_| self.rng.random::<u8>()));
        }
        if let Some(h) = self.housekeeping(k, s.t_us) {
            frame::encode(&Frame::Housekeeping(h), &mut out).expect("housekeeping encodes");
        }
        if self
            .rng
            .random_bool(self.faults.drop_frames.clamp(0.0, 1.0))
        {
            return (s, out, Fate::Dropped);
        }
        let start = out.len();
        frame::encode(&Frame::Sample(s), &mut out).expect("samples always encode");
        let mut fate = Fate::Sent;
        if self.faults.corrupt_bytes > 0.0 {
            for b in &mut out[start..] {
                if self
                    .rng
                    .random_bool(self.faults.corrupt_bytes.clamp(0.0, 1.0))
                {
                    *b ^= self.rng.random_range(1..=255u8);
                    fate = Fate::Corrupted;
                }
            }
        }
        (s, out, fate)
    }

    /// The total-field reading an operator would take at the simulated rotation point, nT
    /// (ground streams).
    pub fn site_total_field_nt(&self) -> Option<f64> {
        self.log.site_total_field_nt
    }

    /// Samples per second.
    pub fn rate_hz(&self) -> f64 {
        1e6 / self.period_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_back_to_the_start_is_a_gap_not_a_jump() {
        let mut stream = Stream::new(sim::Kind::Ground, 3, 40.0, 5.0, Faults::default());
        let n = (5.0 * 40.0) as usize;
        let seqs: Vec<u32> = (0..n + 3).map(|_| stream.next_sample().seq).collect();
        assert_eq!(seqs[n - 1], (n - 1) as u32);
        assert_eq!(
            seqs[n],
            n as u32 + 1,
            "one sequence number skipped at the loop"
        );
        assert_eq!(seqs[n + 1], n as u32 + 2);
    }

    #[test]
    fn a_run_with_a_duration_plays_its_whole_log_once() {
        let run = |duration_s, speed| RunOptions {
            duration_s,
            speed,
            ..RunOptions::default()
        };
        // Until stopped: ten minutes, looped.
        assert_eq!(run(None, None).played_s(40.0), MIN_PLAYED_S);
        assert!(run(None, None).loops(40.0));
        // A short run plays the start of the ten minutes.
        assert_eq!(run(Some(30.0), None).played_s(40.0), MIN_PLAYED_S);
        assert!(!run(Some(30.0), None).loops(40.0));
        // An hour, or ten minutes at six times real time: the whole of it, once.
        assert_eq!(run(Some(3600.0), None).played_s(40.0), 3601.0);
        assert!(!run(Some(3600.0), None).loops(40.0));
        assert_eq!(run(Some(600.0), Some(6.0)).played_s(40.0), 3601.0);
        assert!(!run(Some(600.0), Some(6.0)).loops(40.0));
        // A day: as much as memory allows, looped.
        let day = run(Some(86_400.0), None);
        assert_eq!(day.played_s(200.0), MAX_PLAYED_SAMPLES / 200.0);
        assert!(day.loops(200.0));
    }

    #[test]
    fn a_clean_stream_decodes_to_the_simulated_samples() {
        let mut stream = Stream::new(sim::Kind::Ground, 3, 40.0, 5.0, Faults::default());
        let mut bytes = stream.info_bytes();
        let mut sent = Vec::new();
        for _ in 0..300 {
            let (s, b, fate) = stream.next_bytes();
            assert_eq!(fate, Fate::Sent);
            sent.push(s);
            bytes.extend(b);
        }
        let mut d = frame::Decoder::new();
        let mut out = Vec::new();
        d.feed(&bytes, &mut out);
        let got: Vec<Sample> = out
            .into_iter()
            .filter_map(|f| match f {
                Frame::Sample(s) => Some(s),
                _ => None,
            })
            .collect();
        assert_eq!(got, sent);
        assert_eq!(d.stats().info_frames, 1);
        // The heads' temperatures once a second (300 samples at 40 Hz: 8 of them).
        assert_eq!(d.stats().housekeeping_frames, 8);
    }
}

/// How `gradcal emulate` runs a stream on a pseudo-terminal.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop after this long (default: until stopped).
    pub duration_s: Option<f64>,
    /// Every so many seconds, send nothing for `stall_s`.
    pub stall_every_s: Option<f64>,
    pub stall_s: f64,
    /// Every so many seconds, hang up for `hangup_s` and come back on a new pseudo-terminal.
    pub hangup_every_s: Option<f64>,
    pub hangup_s: f64,
    /// A stable path kept pointing at the current pseudo-terminal (a symlink), for readers to
    /// reconnect to after a hang-up.
    pub link: Option<std::path::PathBuf>,
    /// Send this many times faster than real time (the instrument's clock still advances by
    /// one sample period per frame): for demonstrations and tests of a whole rotation.
    pub speed: Option<f64>,
}

/// The most samples the emulator simulates before its log plays again from the start (about
/// 200 bytes each in memory: 3.5 hours at 40 Hz).
pub const MAX_PLAYED_SAMPLES: f64 = 500_000.0;

/// The shortest log the emulator plays, s (a short run plays the start of it).
pub const MIN_PLAYED_S: f64 = 600.0;

impl RunOptions {
    /// How many times faster than real time the run plays (1 unless a speed above 0 is given).
    pub fn speed(&self) -> f64 {
        self.speed.filter(|s| *s > 0.0).unwrap_or(1.0)
    }

    /// Seconds of log a run at `rate_hz` simulates: the whole run when it has a duration (at
    /// its speed: nothing loops, no jump in the field or the heads' temperatures), else
    /// [`MIN_PLAYED_S`], looped; at most [`MAX_PLAYED_SAMPLES`].
    pub fn played_s(&self, rate_hz: f64) -> f64 {
        let speed = self.speed();
        let wanted = self
            .duration_s
            .filter(|d| d.is_finite())
            .map_or(MIN_PLAYED_S, |d| (d * speed + 1.0).max(MIN_PLAYED_S));
        wanted.min(MAX_PLAYED_SAMPLES / rate_hz).max(2.0 / rate_hz)
    }

    /// Whether a run plays its log more than once.
    pub fn loops(&self, rate_hz: f64) -> bool {
        let speed = self.speed();
        self.duration_s
            .is_none_or(|d| !d.is_finite() || d * speed >= self.played_s(rate_hz))
    }
}

/// What an emulator run sent.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunStats {
    pub sent: u64,
    pub corrupted: u64,
    pub dropped: u64,
    /// Frames the pseudo-terminal would not take (no reader, or a reader too slow).
    pub unread: u64,
    pub hangups: u64,
}

/// Why the emulator cannot stream.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EmulatorError {
    #[error(transparent)]
    Terminal(#[from] super::serial::LinkError),
    #[error("{0} exists and is not a link: give --link a path that is free or a link")]
    NotALink(String),
    #[error("cannot link {link} to {device}")]
    Link {
        link: String,
        device: String,
        source: std::io::Error,
    },
}

/// Refuses a `--link` path that holds something other than a link (only a link of ours is
/// replaced, never a file); asked before the emulator starts, and again at each attach.
pub fn check_link(link: &std::path::Path) -> Result<(), EmulatorError> {
    match std::fs::symlink_metadata(link) {
        Ok(m) if !m.file_type().is_symlink() => {
            Err(EmulatorError::NotALink(link.display().to_string()))
        }
        _ => Ok(()),
    }
}

fn attach(
    link: Option<&std::path::Path>,
    announce: &mut dyn FnMut(&str),
) -> Result<super::serial::PseudoTerminal, EmulatorError> {
    let pty = super::serial::pseudo_terminal()?;
    if let Some(link) = link {
        // (A link of ours, or nothing: `check_link`.)
        check_link(link)?;
        let _ = std::fs::remove_file(link);
        std::os::unix::fs::symlink(&pty.slave_path, link).map_err(|source| {
            EmulatorError::Link {
                link: link.display().to_string(),
                device: pty.slave_path.clone(),
                source,
            }
        })?;
    }
    announce(&pty.slave_path);
    Ok(pty)
}

/// Streams `stream` in real time on a pseudo-terminal until `stop` is set or the duration is
/// over; `announce` gets each device path to connect to.
pub fn run(
    stream: &mut Stream,
    options: &RunOptions,
    stop: &std::sync::atomic::AtomicBool,
    announce: &mut dyn FnMut(&str),
) -> Result<RunStats, EmulatorError> {
    use std::io::Write;
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};
    let mut pty = Some(attach(options.link.as_deref(), announce)?);
    let mut stats = RunStats::default();
    let start = Instant::now();
    let speed = options.speed();
    let period = Duration::from_secs_f64(1.0 / (stream.rate_hz() * speed));
    let mut due = start;
    let mut next_info = start;
    let mut hangup_until: Option<Instant> = None;
    let mut next_hangup = options
        .hangup_every_s
        .map(|s| start + Duration::from_secs_f64(s));
    let write = |pty: &mut Option<super::serial::PseudoTerminal>, bytes: &[u8]| -> bool {
        match pty {
            Some(p) => p.master.write_all(bytes).is_ok(),
            None => false,
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        let t = (now - start).as_secs_f64();
        if options.duration_s.is_some_and(|d| t >= d) {
            break;
        }
        if next_hangup.is_some_and(|h| now >= h) {
            pty = None;
            stats.hangups += 1;
            hangup_until = Some(now + Duration::from_secs_f64(options.hangup_s));
            next_hangup = options
                .hangup_every_s
                .map(|s| now + Duration::from_secs_f64(s + options.hangup_s));
        }
        if hangup_until.is_some_and(|u| now >= u) {
            hangup_until = None;
            pty = Some(attach(options.link.as_deref(), announce)?);
            next_info = now;
        }
        if now >= next_info {
            next_info += Duration::from_secs(1);
            let info = stream.info_bytes();
            write(&mut pty, &info);
        }
        if now < due {
            std::thread::sleep((due - now).min(Duration::from_millis(5)));
            continue;
        }
        due += period;
        let stalled = options
            .stall_every_s
            .is_some_and(|every| every > 0.0 && t % (every + options.stall_s) >= every);
        let (_, bytes, fate) = stream.next_bytes();
        match fate {
            Fate::Dropped => stats.dropped += 1,
            _ if stalled || pty.is_none() => stats.dropped += 1,
            Fate::Corrupted => {
                stats.corrupted += 1;
                if !write(&mut pty, &bytes) {
                    stats.unread += 1;
                }
            }
            Fate::Sent => {
                if write(&mut pty, &bytes) {
                    stats.sent += 1;
                } else {
                    stats.unread += 1;
                }
            }
        }
    }
    Ok(stats)
}
