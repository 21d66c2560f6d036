//! The MCAP writer of the simulator and the recorder: one message per stream and sample, a
//! reading that is not finite written as `null`.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::Path;

use super::super::{
    InstrumentInfo, Log, LogError, TOPIC_ATTITUDE, TOPIC_FLUXGATES, TOPIC_INFO, TOPIC_POSITION,
    TOPIC_SITE_FIELD, TOPIC_TEMPERATURE, TOPIC_TENSOR,
};
use super::{AttitudeMsg, FluxgatesMsg, PositionMsg, SiteFieldMsg, TemperatureMsg};
use crate::geometry::Fluxgates;

const FLUXGATES_SCHEMA: &str = r#"{"type":"object","properties":{"seq":{"type":"integer"},"b_nT":{"type":"array","minItems":4,"maxItems":4,"items":{"type":"array","minItems":3,"maxItems":3,"items":{"type":["number","null"]}}},"status":{"type":"integer"}},"required":["b_nT"]}"#;
const ATTITUDE_SCHEMA: &str = r#"{"type":"object","properties":{"roll_deg":{"type":"number"},"pitch_deg":{"type":"number"},"yaw_deg":{"type":"number"}},"required":["roll_deg","pitch_deg","yaw_deg"]}"#;
const POSITION_SCHEMA: &str = r#"{"type":"object","properties":{"lat_deg":{"type":"number"},"lon_deg":{"type":"number"},"alt_m":{"type":"number"}},"required":["lat_deg","lon_deg","alt_m"]}"#;
const SITE_FIELD_SCHEMA: &str = r#"{"type":"object","properties":{"total_field_nT":{"type":"number"}},"required":["total_field_nT"]}"#;
const TEMPERATURE_SCHEMA: &str = r#"{"type":"object","properties":{"temp_C":{"type":"array","minItems":4,"maxItems":4,"items":{"type":["number","null"]}}},"required":["temp_C"]}"#;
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
    channels: [u16; 6],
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
        let mut channels = [0u16; 6];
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

    /// Writes `msg` as JSON on the channel in `slot`.
    fn put_json(
        &mut self,
        slot: usize,
        t_ns: u64,
        msg: &impl serde::Serialize,
    ) -> mcap::McapResult<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, msg).expect("serialising a plain struct to memory");
        self.put(slot, t_ns)
    }

    /// Writes an instrument info message.
    pub fn write_info(&mut self, info: &InstrumentInfo, t_ns: u64) -> mcap::McapResult<()> {
        self.put_json(3, t_ns, info)
    }

    /// Writes the total field at the rotation point, measured by the operator.
    pub fn write_site_field(&mut self, total_field_nt: f64, t_ns: u64) -> mcap::McapResult<()> {
        self.put_json(4, t_ns, &SiteFieldMsg { total_field_nt })
    }

    /// Writes a housekeeping record: each head's temperature, degrees Celsius (a value that is
    /// not finite is written as `null`). The topic is added with the first record, so a log of
    /// an instrument without head sensors has none.
    pub fn write_temperature(&mut self, temp_c: [f64; 4], t_ns: u64) -> mcap::McapResult<()> {
        if self.channels[5] == 0 {
            let schema_id = self.writer.add_schema(
                "gradcal.Temperature",
                "jsonschema",
                TEMPERATURE_SCHEMA.as_bytes(),
            )?;
            self.channels[5] =
                self.writer
                    .add_channel(schema_id, TOPIC_TEMPERATURE, "json", &BTreeMap::new())?;
        }
        let msg = TemperatureMsg {
            temp_c: temp_c.map(|v| v.is_finite().then_some(v)),
        };
        self.put_json(5, t_ns, &msg)
    }

    /// Writes one fluxgate sample and, when given, attitude and position at the same time.
    pub fn write_sample(&mut self, s: &SampleRecord) -> mcap::McapResult<()> {
        let msg = FluxgatesMsg {
            seq: Some(s.seq),
            b_nt: s.b_nt,
            status: s.status,
        };
        self.put_json(0, s.t_ns, &msg)?;
        if let Some([roll_deg, pitch_deg, yaw_deg]) = s.attitude_deg {
            let msg = AttitudeMsg {
                roll_deg,
                pitch_deg,
                yaw_deg,
            };
            self.put_json(1, s.t_ns, &msg)?;
        }
        if let Some([lat_deg, lon_deg, alt_m]) = s.position {
            let msg = PositionMsg {
                lat_deg,
                lon_deg,
                alt_m,
            };
            self.put_json(2, s.t_ns, &msg)?;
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
    let fail = |source: mcap::McapError| LogError::WriteMcap {
        path: path.display().to_string(),
        source,
    };
    let file = std::fs::File::create(path).map_err(|source| LogError::Write {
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
    let mut records = log
        .temperature
        .iter()
        .flat_map(|t| t.records.iter())
        .peekable();
    for (k, b) in log.b_nt.iter().enumerate() {
        // Housekeeping in time order among the samples.
        while let Some((t, temp)) = records.next_if(|(t, _)| *t <= log.t_s[k]) {
            w.write_temperature(*temp, t_ns(*t)).map_err(fail)?;
        }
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
    for (t, temp) in records {
        w.write_temperature(*temp, t_ns(*t)).map_err(fail)?;
    }
    let mut inner = w.finish().map_err(fail)?;
    inner.flush().map_err(|source| LogError::Write {
        path: path.display().to_string(),
        source,
    })
}

const TENSOR_SCHEMA: &str = r#"{"type":"object","description":"gradcal apply: the corrected gradient tensor components and C_T, nT/m (null: no value, a head's temperature missing)","properties":{"gxx":{"type":["number","null"]},"gyx":{"type":["number","null"]},"gzx":{"type":["number","null"]},"gxz":{"type":["number","null"]},"gyz":{"type":["number","null"]},"gzz":{"type":["number","null"]},"ct":{"type":["number","null"]}},"required":["gxx","gyx","gzx","gxz","gyz","gzz","ct"]}"#;

/// The library an MCAP of corrected samples names in its header: how `apply` knows its own
/// output (which it may replace) from a log (which it never does).
pub const CORRECTED_LIBRARY: &str = concat!("gradcal ", env!("CARGO_PKG_VERSION"), " apply");

/// `apply`'s MCAP output: the corrected samples on [`TOPIC_TENSOR`], and the input log's other
/// messages (all but the raw fluxgate readings, which stay in the input) copied beside them, so
/// a viewer shows the corrected survey with its attitude, position and the heads' temperatures.
///
/// The records are written on a thread of their own ("mcap-writer": the compression, most of
/// `apply`'s time), fed in batches of messages already formatted here, so the formatting and
/// the correction run beside the compression. The records, their order and their chunks are
/// what one thread writes (`log/mcap/chunked.rs`: the mcap crate's writer took 1.5 times the
/// CPU for the same records).
pub struct CorrectedMcapWriter<W: Write + Send + 'static> {
    batch: Batch,
    to_writer: Option<std::sync::mpsc::SyncSender<Op>>,
    writer: Option<std::thread::JoinHandle<mcap::McapResult<W>>>,
}

/// Corrected samples formatted: their text one after the other, and each one's time and end.
#[derive(Default)]
struct Batch {
    text: Vec<u8>,
    messages: Vec<(u64, usize)>,
}

/// A batch this big goes to the writer, bytes.
const BATCH_BYTES: usize = 256 * 1024;

/// What the writer's thread is given, in order.
enum Op {
    Passed(crate::log::Passed),
    Tensors(Batch),
    /// The summary and the end magic: without it the file is left unfinished.
    Finish,
}

impl<W: Write + Send + 'static> CorrectedMcapWriter<W> {
    pub fn new(w: W) -> mcap::McapResult<Self> {
        // Chunks of 1 MiB at zstd's fastest level: the output is written at about the speed
        // it is read (the default level took three quarters of the time, lz4 wrote twice the
        // bytes).
        let mut writer = super::chunked::ChunkedWriter::new(w, CORRECTED_LIBRARY, 1 << 20, 1)?;
        let schema = writer.add_schema("gradcal.Tensor", "jsonschema", TENSOR_SCHEMA.as_bytes())?;
        let channel = writer.add_channel(schema, TOPIC_TENSOR, "json", &BTreeMap::new())?;
        // Two batches (256 kB) or pieces' copied messages (a few MB) waiting beside the one
        // being written.
        let (to_writer, ops) = std::sync::mpsc::sync_channel(2);
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || write_records(writer, channel, ops))
            .map_err(mcap::McapError::Io)?;
        Ok(CorrectedMcapWriter {
            batch: Batch::default(),
            to_writer: Some(to_writer),
            writer: Some(thread),
        })
    }

    /// One corrected sample at `t_s`: the six components and `C_T` (not finite: `null`).
    pub fn write(&mut self, t_s: f64, g: &[f64; 6], ct: f64) -> mcap::McapResult<()> {
        let text = &mut self.batch.text;
        for (k, (key, v)) in TENSOR_KEYS.iter().zip(g.iter().chain([&ct])).enumerate() {
            text.extend_from_slice(if k == 0 { b"{" } else { b"," });
            text.extend_from_slice(key.as_bytes());
            if v.is_finite() {
                crate::decimal::push_fixed_bytes(text, *v, 7);
            } else {
                text.extend_from_slice(b"null");
            }
        }
        text.push(b'}');
        let t_ns = (t_s * 1e9).round().max(0.0) as u64;
        self.batch.messages.push((t_ns, text.len()));
        if text.len() >= BATCH_BYTES {
            self.send_batch()?;
        }
        Ok(())
    }

    /// Copies messages of the input log (its other topics), on channels and schemas like
    /// theirs, at their log time, after the corrected samples written before.
    pub fn write_passed(&mut self, passed: crate::log::Passed) -> mcap::McapResult<()> {
        self.send_batch()?;
        self.send(Op::Passed(passed))
    }

    fn send_batch(&mut self) -> mcap::McapResult<()> {
        if self.batch.messages.is_empty() {
            return Ok(());
        }
        let batch = std::mem::take(&mut self.batch);
        self.send(Op::Tensors(batch))
    }

    /// Gives the writer its next work; when it has stopped, its error.
    fn send(&mut self, op: Op) -> mcap::McapResult<()> {
        let sent = self.to_writer.as_ref().is_some_and(|w| w.send(op).is_ok());
        if sent {
            return Ok(());
        }
        self.to_writer = None;
        Err(self
            .join()
            .err()
            .unwrap_or(mcap::McapError::AttemptedWriteAfterFailure))
    }

    fn join(&mut self) -> mcap::McapResult<W> {
        match self.writer.take().map(|t| t.join()) {
            Some(Ok(result)) => result,
            Some(Err(panic)) => std::panic::resume_unwind(panic),
            None => Err(mcap::McapError::AttemptedWriteAfterFailure),
        }
    }

    /// Writes the summary and the end magic.
    pub fn finish(mut self) -> mcap::McapResult<W> {
        self.send_batch()?;
        self.send(Op::Finish)?;
        self.to_writer = None;
        self.join()
    }
}

impl<W: Write + Send + 'static> Drop for CorrectedMcapWriter<W> {
    /// An output given up (an error, Ctrl-C): its writer stops without finishing the file,
    /// and is waited for, so whatever it owns (a temporary file) is gone when this returns.
    fn drop(&mut self) {
        self.to_writer = None;
        if let Some(t) = self.writer.take() {
            let _ = t.join();
        }
    }
}

/// The keys of a corrected sample's JSON, each with its colon.
const TENSOR_KEYS: [&str; 7] = [
    "\"gxx\":", "\"gyx\":", "\"gzx\":", "\"gxz\":", "\"gyz\":", "\"gzz\":", "\"ct\":",
];

/// The writer's thread: the records in the order given, one sequence over all of them.
fn write_records<W: Write>(
    mut writer: super::chunked::ChunkedWriter<W>,
    channel: u16,
    ops: std::sync::mpsc::Receiver<Op>,
) -> mcap::McapResult<W> {
    let mut sequence = 0u32;
    // The output's channel of each input channel copied.
    let mut copied = std::collections::HashMap::<u16, u16>::new();
    let mut message =
        |writer: &mut super::chunked::ChunkedWriter<W>, channel_id, t_ns, data: &[u8]| {
            sequence = sequence.wrapping_add(1);
            writer.message(channel_id, sequence, t_ns, data)
        };
    for op in ops {
        match op {
            Op::Tensors(batch) => {
                let mut start = 0;
                for &(t_ns, end) in &batch.messages {
                    message(&mut writer, channel, t_ns, &batch.text[start..end])?;
                    start = end;
                }
            }
            Op::Passed(passed) => {
                for c in &passed.channels {
                    let schema = match &c.schema {
                        Some((name, encoding, data)) => writer.add_schema(name, encoding, data)?,
                        None => 0,
                    };
                    let id = writer.add_channel(
                        schema,
                        &c.topic,
                        &c.message_encoding,
                        &c.metadata.iter().cloned().collect(),
                    )?;
                    copied.insert(c.id, id);
                }
                for (input, t_ns, data) in passed.iter() {
                    if let Some(&id) = copied.get(&input) {
                        message(&mut writer, id, t_ns, data)?;
                    }
                }
            }
            Op::Finish => return Ok(writer.finish()?),
        }
    }
    Err(mcap::McapError::AttemptedWriteAfterFailure)
}
