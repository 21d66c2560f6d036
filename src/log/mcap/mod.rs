//! MCAP logs (SPEC.md section 2.1): the messages, and a streaming reader that keeps every
//! complete message of a damaged or truncated file; `indexed.rs` reads an indexed file's chunks
//! on two threads (bounded against bombs), `writer.rs` is the writer the simulator and the
//! recorder use (and `apply`'s, whose records `chunked.rs` writes).

mod chunked;
mod indexed;
pub(crate) use indexed::counted_samples;
mod linear;
mod writer;

pub use writer::{CORRECTED_LIBRARY, CorrectedMcapWriter, McapLogWriter, SampleRecord, write};

use std::io::{BufReader, Read};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::cutter::Cutter;
use super::fastjson;
use super::{
    InstrumentInfo, Log, LogError, RawStreams, TOPIC_ATTITUDE, TOPIC_FLUXGATES, TOPIC_INFO,
    TOPIC_POSITION, TOPIC_SITE_FIELD, TOPIC_TEMPERATURE,
};
use crate::geometry::Fluxgates;

/// A fluxgate message as written: a reading that is not finite is written as `null`.
#[derive(Serialize)]
struct FluxgatesMsg {
    #[serde(skip_serializing_if = "Option::is_none")]
    seq: Option<u64>,
    #[serde(rename = "b_nT")]
    b_nt: Fluxgates,
    #[serde(skip_serializing_if = "Option::is_none")]
    status: Option<u16>,
}

/// A fluxgate message as read: `null` readings (over range, a failed channel) are gaps.
#[derive(Deserialize)]
struct FluxgatesIn {
    #[serde(default)]
    seq: Option<u64>,
    #[serde(rename = "b_nT")]
    b_nt: [[Option<f64>; 3]; 4],
    #[serde(default)]
    status: Option<u16>,
}

#[derive(Serialize)]
struct AttitudeMsg {
    roll_deg: f64,
    pitch_deg: f64,
    yaw_deg: f64,
}

/// An attitude or position record as read: a `null` value means none at that time.
#[derive(Deserialize)]
struct AttitudeIn {
    roll_deg: Option<f64>,
    pitch_deg: Option<f64>,
    yaw_deg: Option<f64>,
}

#[derive(Serialize, Deserialize)]
struct SiteFieldMsg {
    #[serde(rename = "total_field_nT")]
    total_field_nt: f64,
}

/// The heads' temperatures: `null` where a head's sensor has no reading.
#[derive(Serialize, Deserialize)]
struct TemperatureMsg {
    #[serde(rename = "temp_C")]
    temp_c: [Option<f64>; 4],
}

#[derive(Serialize)]
struct PositionMsg {
    lat_deg: f64,
    lon_deg: f64,
    alt_m: f64,
}

#[derive(Deserialize)]
struct PositionIn {
    lat_deg: Option<f64>,
    lon_deg: Option<f64>,
    alt_m: Option<f64>,
}

/// Three values that are all there and finite, or none.
fn all_finite(v: [Option<f64>; 3]) -> Option<[f64; 3]> {
    match v {
        [Some(a), Some(b), Some(c)] if a.is_finite() && b.is_finite() && c.is_finite() => {
            Some([a, b, c])
        }
        _ => None,
    }
}

/// Counts the bytes pulled from the file, to say how far a damaged file was read.
struct Counting<R> {
    inner: R,
    read: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<R: std::io::Seek> std::io::Seek for Counting<R> {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(to)
    }
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.set(self.read.get() + n as u64);
        Ok(n)
    }
}

/// Per-topic bookkeeping: message count and last log_time, for ordering checks and messages.
#[derive(Default, Clone)]
struct TopicState {
    count: u64,
    first_ns: Option<u64>,
    last_ns: Option<u64>,
}

impl TopicState {
    fn next(&mut self, path: &Path, topic: &str, log_time: u64) -> Result<u64, LogError> {
        self.count += 1;
        if let Some(last) = self.last_ns
            && log_time < last
        {
            return Err(LogError::invalid(
                path,
                format!(
                    "time goes backwards at message {} on topic {topic}: log_time {log_time} ns after {last} ns",
                    self.count
                ),
            ));
        }
        self.first_ns.get_or_insert(log_time);
        self.last_ns = Some(log_time);
        Ok(self.count)
    }
}

fn parse<'a, T: Deserialize<'a>>(
    path: &Path,
    topic: &str,
    index: u64,
    data: &'a [u8],
) -> Result<T, LogError> {
    serde_json::from_slice(data).map_err(|e| {
        let text = String::from_utf8_lossy(data);
        let reason = if text.contains("NaN") || text.contains("Infinity") {
            format!("non-finite number (NaN or Infinity) in message {index} on topic {topic}")
        } else {
            format!("malformed JSON in message {index} on topic {topic}: {e}")
        };
        LogError::invalid(path, reason)
    })
}

const TOPICS: [&str; 6] = [
    TOPIC_FLUXGATES,
    TOPIC_ATTITUDE,
    TOPIC_POSITION,
    TOPIC_INFO,
    TOPIC_SITE_FIELD,
    TOPIC_TEMPERATURE,
];

/// Turns messages, in file order, into raw streams; shared by the sequential and the parallel
/// reader so both accept exactly the same files.
struct Collector<'p> {
    path: &'p Path,
    raw: RawStreams,
    states: [TopicState; 6],
    seq_missing: bool,
    /// Channels whose messages were passed on already (when `raw.passed` keeps them).
    passed_channels: std::collections::HashSet<u16>,
    /// Whether attitude and position are kept (a streamed log's pieces carry them only when
    /// asked to).
    navigation: bool,
}

impl<'p> Collector<'p> {
    fn new(path: &'p Path) -> Self {
        Collector {
            path,
            raw: RawStreams {
                seq: Some(Vec::new()),
                ..RawStreams::default()
            },
            states: Default::default(),
            seq_missing: false,
            passed_channels: Default::default(),
            navigation: true,
        }
    }

    /// A collector for a streamed log: checks attitude and position as the whole log's
    /// import does, and keeps them only when the pieces carry them.
    fn streaming(path: &'p Path, cutter: &Cutter) -> Self {
        Collector::new(path).keeping_as(cutter.navigation, cutter.passes_on())
    }

    /// An empty collector that keeps what this one keeps (attitude and position, passed
    /// messages), for the messages that follow.
    fn empty_like(&self) -> Self {
        Collector::new(self.path).keeping_as(self.navigation, self.raw.passed.is_some())
    }

    fn keeping_as(mut self, navigation: bool, passes_on: bool) -> Self {
        self.navigation = navigation;
        if passes_on {
            self.raw.passed = Some(super::Passed::default());
        }
        self
    }

    /// Keeps a message of any topic but the fluxgates' (and an earlier corrected tensor) in
    /// `raw.passed`, when the consumer copies them.
    fn pass_on(&mut self, channel: &mcap::Channel, log_time: u64, data: &[u8]) {
        let Some(passed) = self.raw.passed.as_mut() else {
            return;
        };
        if channel.topic == TOPIC_FLUXGATES || channel.topic == super::TOPIC_TENSOR {
            return;
        }
        if self.passed_channels.insert(channel.id) {
            passed.channels.push(super::PassedChannel {
                id: channel.id,
                topic: channel.topic.clone(),
                message_encoding: channel.message_encoding.clone(),
                metadata: channel
                    .metadata
                    .iter()
                    .map(|(k, v)| (k.clone(), v.clone()))
                    .collect(),
                schema: channel
                    .schema
                    .as_ref()
                    .map(|s| (s.name.clone(), s.encoding.clone(), s.data.to_vec())),
            });
        }
        let at = passed.data.len();
        passed.data.extend_from_slice(data);
        passed
            .messages
            .push((channel.id, log_time, at..passed.data.len()));
    }

    fn message(
        &mut self,
        channel: &mcap::Channel,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        self.pass_on(channel, log_time, data);
        let path = self.path;
        let topic = channel.topic.as_str();
        let Some(slot) = TOPICS.iter().position(|t| *t == topic) else {
            return Ok(());
        };
        if channel.message_encoding != "json" {
            return Err(LogError::invalid(
                path,
                format!(
                    "topic {topic} has message encoding {:?}; SPEC requires \"json\"",
                    channel.message_encoding
                ),
            ));
        }
        let index = self.states[slot].next(path, topic, log_time)?;
        let t_s = log_time as f64 * 1e-9;
        let raw = &mut self.raw;
        match slot {
            0 => {
                let (seq, b_nt, status) = match fastjson::fluxgates(data) {
                    Some(v) => v,
                    None => {
                        let m: FluxgatesIn = parse(path, topic, index, data)?;
                        (
                            m.seq,
                            m.b_nt.map(|f| f.map(|v| v.unwrap_or(f64::NAN))),
                            m.status,
                        )
                    }
                };
                match (seq, raw.seq.as_mut()) {
                    (Some(s), Some(v)) => v.push(s),
                    // A log of which a sample has none has no sequence numbers.
                    _ => {
                        self.seq_missing = true;
                        raw.seq = None;
                    }
                }
                raw.push_fluxgates(t_s, b_nt, status);
            }
            1 => {
                let v = match fastjson::three(data, ["roll_deg", "pitch_deg", "yaw_deg"]) {
                    Some(v) => Some(v),
                    None => {
                        let m: AttitudeIn = parse(path, topic, index, data)?;
                        all_finite([m.roll_deg, m.pitch_deg, m.yaw_deg])
                    }
                };
                match v {
                    Some(v) if self.navigation => raw.attitude.push((t_s, v)),
                    Some(_) => {}
                    None => raw.skipped_attitude += 1,
                }
            }
            2 => {
                let v = match fastjson::three(data, ["lat_deg", "lon_deg", "alt_m"]) {
                    Some(v) => Some(v),
                    None => {
                        let m: PositionIn = parse(path, topic, index, data)?;
                        all_finite([m.lat_deg, m.lon_deg, m.alt_m])
                    }
                };
                if let Some(v) = v
                    && self.navigation
                {
                    raw.position.push((t_s, v));
                }
            }
            5 => {
                let m: TemperatureMsg = parse(path, topic, index, data)?;
                raw.push_temperature(t_s, m.temp_c.map(|v| v.unwrap_or(f64::NAN)));
            }
            4 => {
                let m: SiteFieldMsg = parse(path, topic, index, data)?;
                let f = super::plausible_total_field_nt(m.total_field_nt).map_err(|e| {
                    LogError::invalid(path, format!("message {index} on topic {topic}: {e}"))
                })?;
                raw.site_total_field_nt = Some(f);
            }
            _ => {
                let m: InstrumentInfo = parse(path, topic, index, data)?;
                for b in [m.baseline_x_m, m.baseline_z_m] {
                    crate::geometry::check_baseline_m(b).map_err(|e| {
                        LogError::invalid(path, format!("message {index} on topic {topic}: {e}"))
                    })?;
                }
                raw.info.get_or_insert(m);
            }
        }
        Ok(())
    }

    /// Appends a collector of the messages that follow this one's in the file; `None` (and
    /// nothing appended) when the two do not join in time order.
    fn append(&mut self, next: Collector<'p>) -> Option<()> {
        if !self.joins(&next) {
            return None;
        }
        for (a, b) in self.states.iter_mut().zip(&next.states) {
            a.count += b.count;
            a.first_ns = a.first_ns.or(b.first_ns);
            if b.last_ns.is_some() {
                a.last_ns = b.last_ns;
            }
        }
        let r = &mut self.raw;
        let mut n = next.raw;
        // As one thread would have taken them (the helper's chunk began with none before it
        // to merge into).
        r.append_temperature(&mut n);
        r.t_s.extend(n.t_s);
        r.b_nt.extend(n.b_nt);
        if let (Some(a), Some(b)) = (r.seq.as_mut(), n.seq) {
            a.extend(b);
        }
        r.attitude.extend(n.attitude);
        r.position.extend(n.position);
        r.skipped_attitude += n.skipped_attitude;
        if r.info.is_none() {
            r.info = n.info;
        }
        if n.site_total_field_nt.is_some() {
            r.site_total_field_nt = n.site_total_field_nt;
        }
        r.warnings.extend(n.warnings);
        if let (Some(mine), Some(theirs)) = (r.passed.as_mut(), n.passed) {
            for c in theirs.channels {
                if self.passed_channels.insert(c.id) {
                    mine.channels.push(c);
                }
            }
            let at = mine.data.len();
            mine.data.extend(theirs.data);
            mine.messages.extend(
                theirs
                    .messages
                    .into_iter()
                    .map(|(c, t, b)| (c, t, at + b.start..at + b.end)),
            );
        }
        self.seq_missing |= next.seq_missing;
        Some(())
    }

    /// Whether `next`'s messages follow this one's in time on every topic.
    fn joins(&self, next: &Collector<'p>) -> bool {
        self.states.iter().zip(&next.states).all(
            |(a, b)| !matches!((a.last_ns, b.first_ns), (Some(last), Some(first)) if first < last),
        )
    }

    fn finish(self) -> Result<Log, LogError> {
        let path = self.path;
        self.finish_raw()?.into_log(path)
    }

    /// The streams collected, once the file is read; an error when it held no fluxgate sample.
    fn finish_raw(mut self) -> Result<RawStreams, LogError> {
        if self.raw.t_s.is_empty() {
            let seen: Vec<&str> = TOPICS
                .iter()
                .zip(&self.states)
                .filter(|(_, s)| s.count > 0)
                .map(|(t, _)| *t)
                .collect();
            // What the reading said (chunks left out) is why, when it said anything.
            let said = match self.raw.warnings.as_slice() {
                [] => String::new(),
                [one] => format!("; the reading said: {one}"),
                [first, rest] => {
                    format!("; the reading said: {first} (and one more warning: {rest})")
                }
                [first, rest @ ..] => format!(
                    "; the reading said: {first} (and {} more warnings)",
                    rest.len()
                ),
            };
            return Err(LogError::invalid(
                self.path,
                format!(
                    "no messages on the required topic {TOPIC_FLUXGATES} (gradcal topics found: {}){said}",
                    if seen.is_empty() {
                        "none".to_string()
                    } else {
                        seen.join(", ")
                    }
                ),
            ));
        }
        if self.seq_missing {
            self.raw.seq = None;
        }
        Ok(self.raw)
    }
}

/// Reads an MCAP log. Every complete message before damage is kept, with a warning. A complete,
/// indexed file is read on two threads, chunk by chunk; anything unusual is read sequentially.
pub fn read(path: &Path, progress: &dyn crate::progress::Progress) -> Result<Log, LogError> {
    if let Some(log) = indexed::read_indexed(path, progress) {
        return log;
    }
    read_sequential(path, progress)
}

/// Reads an MCAP log piece by piece into `cutter`: a complete, indexed file chunk by chunk,
/// decoded on two threads; anything unusual sequentially.
pub(crate) fn read_streaming(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    cutter: &mut Cutter,
) -> Result<(), LogError> {
    let raw = match indexed::read_indexed_streaming(path, progress, cutter) {
        Some(raw) => raw?,
        None => messages_in_order(path, progress, Some(&mut *cutter))?,
    };
    cutter.finish(raw)
}

/// The sequential reader: streams the file in order, leaving out the chunks it cannot read
/// (`linear.rs`).
fn read_sequential(path: &Path, progress: &dyn crate::progress::Progress) -> Result<Log, LogError> {
    messages_in_order(path, progress, None)?.into_log(path)
}

/// Where the sequential walk's messages go: the collector, and the cutter when there is one.
struct Sequential<'a, 'p, 'c> {
    collector: Collector<'p>,
    cutter: Option<&'a mut Cutter<'c>>,
    progress: &'a dyn crate::progress::Progress,
    read_bytes: std::rc::Rc<std::cell::Cell<u64>>,
}

impl linear::Messages for Sequential<'_, '_, '_> {
    fn message(
        &mut self,
        channel: &mcap::Channel,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
        self.collector.message(channel, log_time, data)?;
        if self.collector.raw.t_s.len().is_multiple_of(8192) {
            self.progress.advance(self.read_bytes.get());
        }
        if let Some(c) = self.cutter.as_deref_mut() {
            c.offer(&mut self.collector.raw)?;
        }
        Ok(())
    }

    fn warn(&mut self, warning: String) {
        self.collector.raw.warnings.push(warning);
    }
}

/// The sequential reader's streams, offered to `cutter` as they come when there is one.
fn messages_in_order(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    cutter: Option<&mut Cutter>,
) -> Result<RawStreams, LogError> {
    let io_err = |source| LogError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let total = file.metadata().map_err(io_err)?.len();
    // The walk searches for the next whole chunk through this handle where the records are
    // damaged.
    let search = file.try_clone().map_err(io_err)?;
    let read_bytes = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let source = Counting {
        inner: BufReader::with_capacity(1 << 20, file),
        read: read_bytes.clone(),
    };
    let collector = match cutter.as_ref() {
        Some(c) => Collector::streaming(path, c),
        None => Collector::new(path),
    };
    progress.phase(&format!("reading {}", path.display()), total);
    let mut to = Sequential {
        collector,
        cutter,
        progress,
        read_bytes,
    };
    let walked = match linear::walk(path, source, &search, total, &mut to) {
        Ok(w) => w,
        Err(e) => {
            // What the reading had said since the last piece may be why.
            if let Some(c) = to.cutter.as_deref_mut() {
                c.pending(std::mem::take(&mut to.collector.raw.warnings));
            }
            return Err(e);
        }
    };
    // Where nothing is left, how many chunks were left out is part of why.
    let chunks = match walked.lost_chunks {
        0 => String::new(),
        1 => "1 chunk was left out".to_string(),
        n => format!("{n} chunks were left out"),
    };
    let lost = match (walked.lost_chunks, walked.undescribed) {
        (0, 0) => String::new(),
        (_, 0) => format!("; {chunks}"),
        (0, m) => format!("; {m} messages are on channels no record of the file describes"),
        (_, m) => format!(
            "; {chunks}, and with it the description of the channels of the {m} messages after it (gradcal's writers, like most, describe a channel once, in the first chunk that uses it)"
        ),
    };
    if let Some(stopped) = walked.stopped {
        let raw = &mut to.collector.raw;
        if raw.t_s.is_empty() {
            return Err(LogError::invalid(
                path,
                format!(
                    "not a readable MCAP file ({}); no fluxgate sample could be read{lost}",
                    stopped.why
                ),
            ));
        }
        let (count, first) = match to.cutter.as_deref() {
            Some(c) => c.read_so_far(raw),
            None => (raw.t_s.len(), raw.t_s.first().copied()),
        };
        let span = raw.t_s.last().unwrap_or(&0.0) - first.unwrap_or(0.0);
        raw.warnings.push(format!(
            "{}: damaged or truncated after {} of {total} bytes ({}); kept the {count} complete fluxgate samples before it (its first and last {span:.1} s apart)",
            path.display(),
            stopped.at,
            stopped.why,
        ));
    }
    // (A log without samples whose one lost chunk is the reading's first word, which its
    // error quotes, has the count in it already; more chunks, or other words first, do not.)
    let said = walked.undescribed == 0
        && walked.lost_chunks == 1
        && to
            .collector
            .raw
            .warnings
            .first()
            .is_some_and(|w| w.contains("was left out"));
    to.collector.finish_raw().map_err(|e| match e {
        LogError::Invalid { path, reason } if !lost.is_empty() && !said => LogError::Invalid {
            path,
            reason: format!("{reason}{lost}"),
        },
        e => e,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::Silent;

    #[test]
    fn the_parallel_reader_reads_exactly_what_the_sequential_one_does() {
        for name in [
            "fixtures/flight.mcap",
            "fixtures/ground.mcap",
            "fixtures/python/python_written.mcap",
        ] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(name);
            let fast = indexed::read_indexed(&path, &Silent)
                .expect("an indexed file")
                .unwrap();
            let slow = read_sequential(&path, &Silent).unwrap();
            assert_eq!(fast.t_s, slow.t_s, "{name}");
            assert_eq!(fast.b_nt, slow.b_nt, "{name}");
            assert_eq!(fast.attitude_deg, slow.attitude_deg, "{name}");
            assert_eq!(fast.position, slow.position, "{name}");
            assert_eq!(fast.temperature, slow.temperature, "{name}");
            assert_eq!(fast.info, slow.info, "{name}");
            assert_eq!(fast.segments, slow.segments, "{name}");
            assert_eq!(fast.site_total_field_nt, slow.site_total_field_nt, "{name}");
        }
    }

    /// An MCAP record: opcode, length, body.
    fn record(op: u8, body: &[u8]) -> Vec<u8> {
        let mut r = vec![op];
        r.extend((body.len() as u64).to_le_bytes());
        r.extend(body);
        r
    }

    fn string(s: &str) -> Vec<u8> {
        let mut b = (s.len() as u32).to_le_bytes().to_vec();
        b.extend(s.as_bytes());
        b
    }

    fn channel(id: u16, topic: &str) -> Vec<u8> {
        let mut b = id.to_le_bytes().to_vec();
        b.extend(0u16.to_le_bytes());
        b.extend(string(topic));
        b.extend(string("json"));
        b.extend(0u32.to_le_bytes());
        record(0x04, &b)
    }

    fn message(id: u16, k: u64) -> Vec<u8> {
        let mut b = id.to_le_bytes().to_vec();
        b.extend((k as u32).to_le_bytes());
        let t = 1_000_000_000 + k * 25_000_000;
        b.extend(t.to_le_bytes());
        b.extend(t.to_le_bytes());
        b.extend(br#"{"b_nT":[[1,2,3],[4,5,6],[7,8,9],[10,11,12]]}"#);
        record(0x05, &b)
    }

    #[test]
    fn a_channel_described_twice_otherwise_is_not_guessed_at() {
        let mut file = b"\x89MCAP0\r\n".to_vec();
        file.extend(record(0x01, &[string(""), string("test")].concat()));
        file.extend(channel(1, TOPIC_FLUXGATES));
        file.extend((0..10).flat_map(|k| message(1, k)));
        file.extend(channel(1, TOPIC_ATTITUDE));
        file.extend((10..15).flat_map(|k| message(1, k)));
        // A message on a channel nothing describes.
        file.extend(message(7, 15));
        file.extend(record(0x0F, &0u32.to_le_bytes()));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("twice.mcap");
        std::fs::write(&path, &file).unwrap();
        let raw = messages_in_order(&path, &Silent, None).unwrap();
        assert_eq!(raw.t_s.len(), 10);
        let said = raw.warnings.join("\n");
        assert!(
            said.contains("channel id 1 is described twice")
                && said.contains("5 messages on channels described twice"),
            "{said}"
        );
        assert!(
            said.contains("1 message on channel id 7, which no readable record"),
            "{said}"
        );
        assert!(!said.contains("truncated"), "{said}");
    }

    #[test]
    fn a_log_refused_midway_says_what_its_walk_had_counted() {
        let mut file = b"\x89MCAP0\r\n".to_vec();
        file.extend(record(0x01, &[string(""), string("test")].concat()));
        file.extend(channel(1, TOPIC_FLUXGATES));
        file.extend((0..10).flat_map(|k| message(1, k)));
        // A message on a channel nothing describes, then time going backwards.
        file.extend(message(7, 10));
        file.extend(message(1, 3));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("backwards.mcap");
        std::fs::write(&path, &file).unwrap();
        let mut each = |_: crate::log::stream::Piece| Ok(());
        let reading = crate::log::stream::Reading::new(crate::log::glitch::CONTEXT);
        let failed = crate::log::stream::stream(&path, &Silent, reading, &mut each).unwrap_err();
        assert!(
            failed.to_string().contains("time goes backwards"),
            "{failed}"
        );
        assert!(
            failed
                .warnings
                .iter()
                .any(|w| w.contains("1 message on channel id 7, which no readable record")),
            "{:?}",
            failed.warnings
        );
    }

    #[test]
    fn a_flipped_bit_in_the_summary_sends_the_file_to_the_sequential_reader() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/ground.mcap");
        let mut bytes = std::fs::read(&path).unwrap();
        // The last copy of the fluxgate topic's name is the summary's channel record.
        let name = TOPIC_FLUXGATES.as_bytes();
        let at = bytes
            .windows(name.len())
            .rposition(|w| w == name)
            .expect("the summary names the topic");
        bytes[at + name.len() - 1] ^= 0x01;
        let dir = tempfile::tempdir().unwrap();
        let flipped = dir.path().join("flipped.mcap");
        std::fs::write(&flipped, &bytes).unwrap();
        assert!(indexed::read_indexed(&flipped, &Silent).is_none());
        let log = read(&flipped, &Silent).unwrap();
        let good = read(&path, &Silent).unwrap();
        assert_eq!(log.t_s, good.t_s);
        assert_eq!(log.b_nt, good.b_nt);
        assert_eq!(log.attitude_deg, good.attitude_deg);
    }
}
