//! MCAP logs (SPEC.md section 2.1): a streaming reader that keeps every complete message of a
//! damaged or truncated file, and the writer used by the simulator and the recorder.

use std::collections::BTreeMap;
use std::io::{BufReader, Read, Seek, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::fastjson;
use super::{
    InstrumentInfo, Log, LogError, RawStreams, TOPIC_ATTITUDE, TOPIC_FLUXGATES, TOPIC_INFO,
    TOPIC_POSITION, TOPIC_SITE_FIELD,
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

const TOPICS: [&str; 5] = [
    TOPIC_FLUXGATES,
    TOPIC_ATTITUDE,
    TOPIC_POSITION,
    TOPIC_INFO,
    TOPIC_SITE_FIELD,
];

/// Turns messages, in file order, into raw streams; shared by the sequential and the parallel
/// reader so both accept exactly the same files.
struct Collector<'p> {
    path: &'p Path,
    raw: RawStreams,
    states: [TopicState; 5],
    seq_missing: bool,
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
        }
    }

    fn message(
        &mut self,
        channel: &mcap::Channel,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), LogError> {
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
                    _ => self.seq_missing = true,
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
                    Some(v) => raw.attitude.push((t_s, v)),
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
                if let Some(v) = v {
                    raw.position.push((t_s, v));
                }
            }
            4 => {
                let m: SiteFieldMsg = parse(path, topic, index, data)?;
                let f = super::check_total_field_nt(m.total_field_nt).map_err(|e| {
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

    /// Appends a collector of the messages that follow this one's in the file; `None` when
    /// the two do not join in time order.
    fn append(mut self, next: Collector<'p>) -> Option<Collector<'p>> {
        for (a, b) in self.states.iter_mut().zip(&next.states) {
            if let (Some(last), Some(first)) = (a.last_ns, b.first_ns)
                && first < last
            {
                return None;
            }
            a.count += b.count;
            if b.last_ns.is_some() {
                a.last_ns = b.last_ns;
            }
        }
        let r = &mut self.raw;
        let n = next.raw;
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
        self.seq_missing |= next.seq_missing;
        Some(self)
    }

    fn finish(mut self) -> Result<Log, LogError> {
        if self.raw.t_s.is_empty() {
            let seen: Vec<&str> = TOPICS
                .iter()
                .zip(&self.states)
                .filter(|(_, s)| s.count > 0)
                .map(|(t, _)| *t)
                .collect();
            return Err(LogError::invalid(
                self.path,
                format!(
                    "no messages on the required topic {TOPIC_FLUXGATES} (gradcal topics found: {})",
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
        self.raw.into_log(self.path)
    }
}

/// Reads an MCAP log. Every complete message before damage is kept, with a warning. A complete,
/// indexed file is read on two threads, chunk by chunk; anything unusual is read sequentially.
pub fn read(path: &Path, progress: &dyn crate::progress::Progress) -> Result<Log, LogError> {
    if let Some(log) = read_indexed(path, progress) {
        return log;
    }
    read_sequential(path, progress)
}

/// The sequential reader: streams the file in order, stops at the first damage.
fn read_sequential(path: &Path, progress: &dyn crate::progress::Progress) -> Result<Log, LogError> {
    let io_err = |source| LogError::Io {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let total = file.metadata().map_err(io_err)?.len();
    let read_bytes = std::rc::Rc::new(std::cell::Cell::new(0u64));
    let source = Counting {
        inner: BufReader::with_capacity(1 << 20, file),
        read: read_bytes.clone(),
    };
    let mut collector = Collector::new(path);
    progress.phase(&format!("reading {}", path.display()), total);
    // A corrupt length field must not turn into a huge allocation: no record may be longer
    // than the file could plausibly unpack to.
    let limit =
        usize::try_from(total.saturating_mul(16).clamp(16 << 20, 1 << 30)).unwrap_or(1 << 30);
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_record_length_limit(limit)
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true);
    for message in mcap::io::MessageReader::new_with_options(source, options) {
        let message = match message {
            Ok(m) => m,
            Err(e) => {
                let raw = &mut collector.raw;
                if raw.t_s.is_empty() {
                    return Err(LogError::invalid(
                        path,
                        format!("not a readable MCAP file ({e}); no fluxgate sample could be read"),
                    ));
                }
                let span = raw.t_s.last().unwrap_or(&0.0) - raw.t_s.first().unwrap_or(&0.0);
                let (count, read) = (raw.t_s.len(), read_bytes.get());
                raw.warnings.push(format!(
                    "{}: damaged or truncated after {read} of {total} bytes ({e}); kept the {count} complete fluxgate samples before it ({span:.1} s)",
                    path.display(),
                ));
                break;
            }
        };
        collector.message(&message.channel, message.log_time, &message.data)?;
        if collector.raw.t_s.len().is_multiple_of(8192) {
            progress.advance(read_bytes.get());
        }
    }
    collector.finish()
}

/// Whether the summary section matches the CRC in the footer (true when the writer left it 0):
/// a flipped bit in a channel record would otherwise file a topic's messages under another
/// name, and the indexed reader trusts the summary's channels.
fn summary_crc_matches(file: &std::fs::File, len: u64) -> Option<bool> {
    use std::os::unix::fs::FileExt;
    // Footer record: opcode, length 20, summary start, summary offset start, CRC; then the magic.
    const FOOTER: u64 = 1 + 8 + 20;
    let footer_at = len.checked_sub(8 + FOOTER)?;
    let mut footer = [0u8; FOOTER as usize];
    file.read_exact_at(&mut footer, footer_at).ok()?;
    let le = |b: &[u8]| u64::from_le_bytes(b.try_into().expect("8 bytes"));
    if footer[0] != 0x02 || le(&footer[1..9]) != 20 {
        return None;
    }
    let summary_start = le(&footer[9..17]);
    let saved = u32::from_le_bytes(footer[25..29].try_into().expect("4 bytes"));
    if saved == 0 || summary_start == 0 {
        return Some(true);
    }
    // The CRC covers the summary section and the footer up to the CRC itself.
    let end = footer_at + 25;
    if summary_start > end {
        return None;
    }
    let mut hasher = crc32fast::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut pos = summary_start;
    while pos < end {
        let n = usize::try_from((end - pos).min(buf.len() as u64)).ok()?;
        file.read_exact_at(&mut buf[..n], pos).ok()?;
        hasher.update(&buf[..n]);
        pos += n as u64;
    }
    Some(hasher.finalize() == saved)
}

/// Reads the summary section, if the file has a complete one whose CRC matches.
fn summary(file: &std::fs::File, len: u64) -> Option<mcap::Summary> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::os::unix::fs::FileExt;
    if !summary_crc_matches(file, len)? {
        return None;
    }
    let mut reader =
        SummaryReader::new_with_options(SummaryReaderOptions::default().with_file_size(len));
    let mut pos = 0u64;
    while let Some(event) = reader.next_event() {
        match event.ok()? {
            SummaryReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n);
                let read = file.read_at(buf, pos).ok()?;
                pos += read as u64;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                pos = match to {
                    std::io::SeekFrom::Start(p) => p,
                    std::io::SeekFrom::End(d) => len.checked_add_signed(d)?,
                    std::io::SeekFrom::Current(d) => pos.checked_add_signed(d)?,
                };
                reader.notify_seeked(pos);
            }
        }
    }
    reader.finish()
}

/// Largest uncompressed chunk the indexed reader unpacks, bytes (a recorder's chunks are a
/// few hundred KiB): with two readers at once this keeps any file well under 1 GB.
const MAX_CHUNK_BYTES: u64 = 64 << 20;
/// Largest ratio of uncompressed to compressed size believed: JSON samples compress 5-20
/// times; a chunk that claims more is a decompression bomb.
const MAX_CHUNK_RATIO: u64 = 200;

/// Why one chunk was left out, and the time span it covered.
fn chunk_lost(path: &Path, index: &mcap::records::ChunkIndex, why: &str) -> String {
    format!(
        "{}: a chunk at byte {} ({why}) was left out with the messages of {:.3}-{:.3} s; the other chunks are kept",
        path.display(),
        index.chunk_start_offset,
        index.message_start_time as f64 * 1e-9,
        index.message_end_time as f64 * 1e-9
    )
}

/// Unpacks one chunk's records into `plain` (or borrows them when uncompressed); `Err` says why
/// the chunk cannot be read (damage, a bomb, an unknown compression).
fn unpack<'a>(
    buf: &'a [u8],
    plain: &'a mut Vec<u8>,
    zstd: &mut zstd::bulk::Decompressor<'static>,
) -> Result<&'a [u8], String> {
    if buf.len() < 9 || buf[0] != 0x06 {
        return Err("not a chunk record".into());
    }
    let (header, data) = match mcap::parse_record(0x06, &buf[9..]) {
        Ok(mcap::records::Record::Chunk { header, data }) => (header, data),
        _ => return Err("a damaged chunk header".into()),
    };
    let limit = MAX_CHUNK_BYTES.min(
        (data.len() as u64)
            .saturating_mul(MAX_CHUNK_RATIO)
            .max(1 << 20),
    );
    if header.uncompressed_size > limit {
        return Err(format!(
            "it claims {} bytes uncompressed from {}, more than any log holds",
            header.uncompressed_size,
            data.len()
        ));
    }
    let size = usize::try_from(header.uncompressed_size).map_err(|_| "too large")?;
    let records: &[u8] = match header.compression.as_str() {
        "" => match data {
            std::borrow::Cow::Borrowed(d) => d,
            std::borrow::Cow::Owned(d) => {
                *plain = d;
                plain
            }
        },
        "zstd" => {
            plain.clear();
            plain.reserve(size);
            zstd.decompress_to_buffer(&data, plain)
                .map_err(|e| format!("zstd: {e}"))?;
            plain
        }
        "lz4" => {
            use std::io::Read;
            plain.clear();
            lz4::Decoder::new(&data[..])
                .map_err(|e| format!("lz4: {e}"))?
                .take(header.uncompressed_size + 1)
                .read_to_end(plain)
                .map_err(|e| format!("lz4: {e}"))?;
            plain
        }
        other => return Err(format!("compression {other:?}, which gradcal cannot read")),
    };
    if records.len() as u64 != header.uncompressed_size {
        return Err(format!(
            "{} bytes uncompressed where it says {}",
            records.len(),
            header.uncompressed_size
        ));
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(records) != header.uncompressed_crc {
        return Err("its CRC does not match: damaged".into());
    }
    Ok(records)
}

/// Messages of a run of chunks, in file order, into a collector. A chunk that cannot be read
/// is left out with a warning naming its time span; `None` sends the file to the sequential
/// reader (message contents it would have to report, an index that points outside the file).
fn read_chunks<'p>(
    path: &'p Path,
    file: &std::fs::File,
    summary: &mcap::Summary,
    chunks: &[mcap::records::ChunkIndex],
    reserve: Option<usize>,
    progress: (
        &dyn crate::progress::Progress,
        &std::sync::atomic::AtomicU64,
    ),
) -> Option<(Collector<'p>, u64, usize)> {
    use std::os::unix::fs::FileExt;
    let mut collector = Collector::new(path);
    if let Some(n) = reserve {
        collector.raw.t_s.reserve_exact(n);
        collector.raw.b_nt.reserve_exact(n);
        if let Some(seq) = collector.raw.seq.as_mut() {
            seq.reserve_exact(n);
        }
    }
    let mut buf = Vec::new();
    let mut plain = Vec::new();
    let mut zstd = zstd::bulk::Decompressor::new().ok()?;
    let (mut messages, mut lost) = (0u64, 0usize);
    let len = file.metadata().ok()?.len();
    for index in chunks {
        // The index comes from the file: check it before trusting a length.
        if index.chunk_start_offset.checked_add(index.chunk_length)? > len {
            return None;
        }
        buf.resize(usize::try_from(index.chunk_length).ok()?, 0);
        file.read_exact_at(&mut buf, index.chunk_start_offset)
            .ok()?;
        match unpack(&buf, &mut plain, &mut zstd) {
            Ok(records) => {
                let mut failed = false;
                for_each_message(records, |channel_id, log_time, data| {
                    match summary.channels.get(&channel_id) {
                        Some(channel) if collector.message(channel, log_time, data).is_ok() => {
                            messages += 1;
                            true
                        }
                        _ => {
                            failed = true;
                            false
                        }
                    }
                })?;
                if failed {
                    return None;
                }
            }
            Err(why) => {
                lost += 1;
                collector.raw.warnings.push(chunk_lost(path, index, &why));
            }
        }
        let (bar, done) = progress;
        let before = done.fetch_add(index.chunk_length, std::sync::atomic::Ordering::Relaxed);
        bar.advance(before + index.chunk_length);
    }
    Some((collector, messages, lost))
}

/// Calls `each(channel id, log_time, data)` for the message records of an uncompressed chunk,
/// in order, until it returns false. MCAP records are `opcode u8, length u64, body`; a message
/// body is `channel_id u16, sequence u32, log_time u64, publish_time u64, data`. `None` on any
/// damage.
fn for_each_message<'a>(
    records: &'a [u8],
    mut each: impl FnMut(u16, u64, &'a [u8]) -> bool,
) -> Option<()> {
    const MESSAGE: u8 = 0x05;
    let mut i = 0;
    while i < records.len() {
        let op = *records.get(i)?;
        let len = u64::from_le_bytes(records.get(i + 1..i + 9)?.try_into().ok()?);
        let start = i + 9;
        let end = start.checked_add(usize::try_from(len).ok()?)?;
        let body = records.get(start..end)?;
        if op == MESSAGE {
            let channel_id = u16::from_le_bytes(body.get(0..2)?.try_into().ok()?);
            let log_time = u64::from_le_bytes(body.get(6..14)?.try_into().ok()?);
            if !each(channel_id, log_time, body.get(22..)?) {
                return Some(());
            }
        }
        i = end;
    }
    Some(())
}

/// The parallel reader for complete, indexed files; `None` sends the file to the sequential
/// reader (no summary, messages outside chunks, or anything it would have to report).
fn read_indexed(
    path: &Path,
    progress: &dyn crate::progress::Progress,
) -> Option<Result<Log, LogError>> {
    let file = std::fs::File::open(path).ok()?;
    let len = file.metadata().ok()?.len();
    let summary = summary(&file, len)?;
    let expected = summary.stats.as_ref()?.message_count;
    let mut chunks = summary.chunk_indexes.clone();
    if chunks.is_empty() {
        return None;
    }
    chunks.sort_by_key(|c| c.chunk_start_offset);
    progress.phase(&format!("reading {}", path.display()), len);
    let mid = chunks.len() / 2;
    // Room for every fluxgate sample in the first half's vectors, so joining does not copy.
    let stats = summary.stats.as_ref()?;
    let fluxgate_count: u64 = summary
        .channels
        .iter()
        .filter(|(_, c)| c.topic == TOPIC_FLUXGATES)
        .filter_map(|(id, _)| stats.channel_message_counts.get(id))
        .sum();
    // A hint, never an allocation size: counts come from the file. No sample takes less than
    // 8 bytes of it.
    let reserve = usize::try_from(fluxgate_count.min(len / 8).min(100_000_000)).ok();
    let (first, second) = chunks.split_at(mid);
    let done = std::sync::atomic::AtomicU64::new(0);
    let (a, b) = std::thread::scope(|scope| {
        let other = std::thread::Builder::new()
            .name("mcap-reader".into())
            .spawn_scoped(scope, || {
                read_chunks(path, &file, &summary, second, None, (progress, &done))
            })
            .ok()?;
        let a = read_chunks(path, &file, &summary, first, reserve, (progress, &done));
        let b = other.join().ok()?;
        Some((a?, b?))
    })?;
    // Every message is in a chunk, unless chunks were left out (each says so).
    if a.2 + b.2 == 0 && a.1 + b.1 != expected {
        return None;
    }
    progress.advance(len);
    let collector = a.0.append(b.0)?;
    Some(collector.finish())
}

const FLUXGATES_SCHEMA: &str = r#"{"type":"object","properties":{"seq":{"type":"integer"},"b_nT":{"type":"array","minItems":4,"maxItems":4,"items":{"type":"array","minItems":3,"maxItems":3,"items":{"type":["number","null"]}}},"status":{"type":"integer"}},"required":["b_nT"]}"#;
const ATTITUDE_SCHEMA: &str = r#"{"type":"object","properties":{"roll_deg":{"type":"number"},"pitch_deg":{"type":"number"},"yaw_deg":{"type":"number"}},"required":["roll_deg","pitch_deg","yaw_deg"]}"#;
const POSITION_SCHEMA: &str = r#"{"type":"object","properties":{"lat_deg":{"type":"number"},"lon_deg":{"type":"number"},"alt_m":{"type":"number"}},"required":["lat_deg","lon_deg","alt_m"]}"#;
const SITE_FIELD_SCHEMA: &str = r#"{"type":"object","properties":{"total_field_nT":{"type":"number"}},"required":["total_field_nT"]}"#;
const INFO_SCHEMA: &str = r#"{"type":"object","properties":{"serial":{"type":"string"},"firmware":{"type":"string"},"baseline_x_m":{"type":"number"},"baseline_z_m":{"type":"number"}}}"#;

/// One sample as the writer takes it.
#[derive(Debug, Clone, Copy)]
pub struct SampleRecord {
    pub t_ns: u64,
    pub seq: u64,
    pub b_nt: Fluxgates,
    /// The serial sample's status bits, when it came from the instrument.
    pub status: Option<u16>,
    pub attitude_deg: Option<[f64; 3]>,
    pub position: Option<[f64; 3]>,
}

/// Writes SPEC-conformant MCAP logs, zstd-compressed chunks.
pub struct McapLogWriter<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: [u16; 5],
    sequence: u32,
    buf: Vec<u8>,
}

impl<W: Write + Seek> McapLogWriter<W> {
    /// Starts a log and writes the instrument info, when known, at `t_ns`.
    pub fn new(w: W, info: Option<&InstrumentInfo>, t_ns: u64) -> mcap::McapResult<Self> {
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(256 * 1024))
            .library(concat!("gradcal ", env!("CARGO_PKG_VERSION")));
        let mut writer = mcap::Writer::with_options(w, options)?;
        let no_metadata = BTreeMap::new();
        let mut channels = [0u16; 5];
        for (slot, (topic, schema_name, schema)) in [
            (TOPIC_FLUXGATES, "gradcal.Fluxgates", FLUXGATES_SCHEMA),
            (TOPIC_ATTITUDE, "gradcal.Attitude", ATTITUDE_SCHEMA),
            (TOPIC_POSITION, "gradcal.Position", POSITION_SCHEMA),
            (TOPIC_INFO, "gradcal.InstrumentInfo", INFO_SCHEMA),
            (
                TOPIC_SITE_FIELD,
                "gradcal.SiteTotalField",
                SITE_FIELD_SCHEMA,
            ),
        ]
        .into_iter()
        .enumerate()
        {
            let schema_id = writer.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
            channels[slot] = writer.add_channel(schema_id, topic, "json", &no_metadata)?;
        }
        let mut this = McapLogWriter {
            writer,
            channels,
            sequence: 0,
            buf: Vec::with_capacity(512),
        };
        if let Some(info) = info {
            this.write_info(info, t_ns)?;
        }
        Ok(this)
    }

    fn put(&mut self, slot: usize, t_ns: u64) -> mcap::McapResult<()> {
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[slot],
            sequence: self.sequence,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, &self.buf)
    }

    /// Writes an instrument info message.
    pub fn write_info(&mut self, info: &InstrumentInfo, t_ns: u64) -> mcap::McapResult<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, info).expect("serialising a plain struct to memory");
        self.put(3, t_ns)
    }

    /// Writes the total field at the rotation point, measured by the operator.
    pub fn write_site_field(&mut self, total_field_nt: f64, t_ns: u64) -> mcap::McapResult<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &SiteFieldMsg { total_field_nt })
            .expect("serialising a plain struct to memory");
        self.put(4, t_ns)
    }

    /// Writes one fluxgate sample and, when given, attitude and position at the same time.
    pub fn write_sample(&mut self, s: &SampleRecord) -> mcap::McapResult<()> {
        self.buf.clear();
        let msg = FluxgatesMsg {
            seq: Some(s.seq),
            b_nt: s.b_nt,
            status: s.status,
        };
        serde_json::to_writer(&mut self.buf, &msg).expect("serialising a plain struct to memory");
        self.put(0, s.t_ns)?;
        if let Some([roll_deg, pitch_deg, yaw_deg]) = s.attitude_deg {
            self.buf.clear();
            let msg = AttitudeMsg {
                roll_deg,
                pitch_deg,
                yaw_deg,
            };
            serde_json::to_writer(&mut self.buf, &msg).expect("serialising a plain struct");
            self.put(1, s.t_ns)?;
        }
        if let Some([lat_deg, lon_deg, alt_m]) = s.position {
            self.buf.clear();
            let msg = PositionMsg {
                lat_deg,
                lon_deg,
                alt_m,
            };
            serde_json::to_writer(&mut self.buf, &msg).expect("serialising a plain struct");
            self.put(2, s.t_ns)?;
        }
        Ok(())
    }

    /// Closes the current chunk and flushes it to the file, so a crash loses nothing before it.
    pub fn flush(&mut self) -> mcap::McapResult<()> {
        self.writer.flush()
    }

    /// Writes the summary and the end magic.
    pub fn finish(mut self) -> mcap::McapResult<W> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}

/// Writes a whole log to `path` as MCAP (used for simulated logs); position goes with every
/// `position_every`-th sample, as a GNSS receiver slower than the fluxgates would give it.
pub fn write(path: &Path, log: &Log, position_every: usize) -> Result<(), LogError> {
    let fail = |e: mcap::McapError| LogError::invalid(path, format!("writing MCAP: {e}"));
    let file = std::fs::File::create(path).map_err(|source| LogError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let t_ns = |t: f64| (t * 1e9).round().max(0.0) as u64;
    let start = log.t_s.first().copied().unwrap_or(0.0);
    let mut w = McapLogWriter::new(std::io::BufWriter::new(file), Some(&log.info), t_ns(start))
        .map_err(fail)?;
    if let Some(f) = log.site_total_field_nt {
        w.write_site_field(f, t_ns(start)).map_err(fail)?;
    }
    let mut seq = 0u64;
    let mut starts = log.segments.iter().map(|s| s.start).peekable();
    for (k, b) in log.b_nt.iter().enumerate() {
        // A new segment skips a sequence number so the gap survives a round trip.
        while starts.next_if(|&s| s <= k).is_some_and(|s| s == k && k > 0) {
            seq += 1;
        }
        w.write_sample(&SampleRecord {
            t_ns: t_ns(log.t_s[k]),
            seq: seq % (1 << 32),
            b_nt: *b,
            status: None,
            attitude_deg: log.attitude_deg.as_ref().and_then(|a| a[k]),
            position: log
                .position
                .as_ref()
                .filter(|_| k % position_every.max(1) == 0)
                .map(|p| p[k]),
        })
        .map_err(fail)?;
        seq += 1;
    }
    let mut inner = w.finish().map_err(fail)?;
    inner.flush().map_err(|source| LogError::Io {
        path: path.display().to_string(),
        source,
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
            let fast = read_indexed(&path, &Silent)
                .expect("an indexed file")
                .unwrap();
            let slow = read_sequential(&path, &Silent).unwrap();
            assert_eq!(fast.t_s, slow.t_s, "{name}");
            assert_eq!(fast.b_nt, slow.b_nt, "{name}");
            assert_eq!(fast.attitude_deg, slow.attitude_deg, "{name}");
            assert_eq!(fast.position, slow.position, "{name}");
            assert_eq!(fast.info, slow.info, "{name}");
            assert_eq!(fast.segments, slow.segments, "{name}");
            assert_eq!(fast.site_total_field_nt, slow.site_total_field_nt, "{name}");
        }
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
        assert!(read_indexed(&flipped, &Silent).is_none());
        let log = read(&flipped, &Silent).unwrap();
        let good = read(&path, &Silent).unwrap();
        assert_eq!(log.t_s, good.t_s);
        assert_eq!(log.b_nt, good.b_nt);
        assert_eq!(log.attitude_deg, good.attitude_deg);
    }
}
