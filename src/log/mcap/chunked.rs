//! The records of `apply`'s MCAP output, chunk by chunk: an MCAP writer for one job, a long
//! stream of small messages, at the speed of its compression.
//!
//! The mcap crate's writer (the simulator's and the recorder's, [`super::McapLogWriter`])
//! compresses a chunk as a stream, one call into zstd per field of every record: on `apply`'s
//! millions of corrected samples those calls and the stream's window took as long as the
//! compression itself (by `perf`, 21 % of the whole process against 18 %). Here a chunk's
//! records are laid out in memory and compressed at once when it is full. What is written is
//! what that writer writes for the same calls (the mcap crate's reader, gradcal's and the
//! tests read it back): the header and its library, schemas and channels inside the chunk that
//! first needs them, zstd chunks of about `chunk_size` uncompressed bytes each followed by its
//! message indexes, the data section's CRC, and a summary with the schemas, channels,
//! statistics, chunk indexes and summary offsets.

use std::collections::BTreeMap;
use std::io::{self, Write};

use mcap::MAGIC;
use mcap::records::op;

/// A schema as the file holds it: id, name, encoding, data.
type Schema = (u16, String, String, Vec<u8>);

/// A channel as the file holds it: id, schema id, topic, message encoding, metadata.
type Channel = (u16, u16, String, String, BTreeMap<String, String>);

/// Writes an MCAP file to `W`, zstd-compressed chunks, in the order of the calls.
pub struct ChunkedWriter<W: Write> {
    out: W,
    /// Bytes written to `out`.
    position: u64,
    /// Of everything before the data section's end.
    data_crc: crc32fast::Hasher,
    chunk: Chunk,
    chunk_size: usize,
    compressor: zstd::bulk::Compressor<'static>,
    compressed: Vec<u8>,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    channel_counts: BTreeMap<u16, u64>,
    message_bounds: Option<(u64, u64)>,
    chunk_indexes: Vec<u8>,
    chunk_count: u32,
}

/// The chunk being filled: its records uncompressed, and each channel's messages in it.
#[derive(Default)]
struct Chunk {
    records: Vec<u8>,
    bounds: Option<(u64, u64)>,
    /// Per channel: each message's log time and where its record starts in `records`.
    indexes: BTreeMap<u16, Vec<(u64, u64)>>,
}

impl<W: Write> ChunkedWriter<W> {
    /// Starts the file: the magic and a header naming `library`. Chunks close once past
    /// `chunk_size` uncompressed bytes; zstd compresses them at `level`.
    pub fn new(out: W, library: &str, chunk_size: usize, level: i32) -> io::Result<Self> {
        let mut this = ChunkedWriter {
            out,
            position: 0,
            data_crc: crc32fast::Hasher::new(),
            chunk: Chunk::default(),
            chunk_size,
            compressor: zstd::bulk::Compressor::new(level)?,
            compressed: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            channel_counts: BTreeMap::new(),
            message_bounds: None,
            chunk_indexes: Vec::new(),
            chunk_count: 0,
        };
        let mut header = Vec::new();
        header.extend_from_slice(MAGIC);
        record(&mut header, op::HEADER, |r| {
            string(r, "");
            string(r, library);
        });
        this.emit(&header)?;
        Ok(this)
    }

    /// The id of a schema of this content, added (in the current chunk) if it is new; an
    /// error past the format's 65,535 schemas.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        if let Some(s) = self
            .schemas
            .iter()
            .find(|s| s.1 == name && s.2 == encoding && s.3 == data)
        {
            return Ok(s.0);
        }
        let id = next_id(self.schemas.len() + 1, "schemas")?;
        let schema = (id, name.to_string(), encoding.to_string(), data.to_vec());
        schema_record(&mut self.chunk.records, &schema);
        self.schemas.push(schema);
        Ok(id)
    }

    /// The id of a channel of this content, added (in the current chunk) if it is new; an
    /// error past the format's 65,535 channels, or for a schema not added (0: none).
    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> io::Result<u16> {
        if let Some(c) = self.channels.iter().find(|c| {
            c.1 == schema_id && c.2 == topic && c.3 == message_encoding && &c.4 == metadata
        }) {
            return Ok(c.0);
        }
        if usize::from(schema_id) > self.schemas.len() {
            return Err(io::Error::other(format!(
                "no schema {schema_id} in this MCAP file"
            )));
        }
        let id = next_id(self.channels.len() + 1, "channels")?;
        let channel = (
            id,
            schema_id,
            topic.to_string(),
            message_encoding.to_string(),
            metadata.clone(),
        );
        channel_record(&mut self.chunk.records, &channel);
        self.channels.push(channel);
        Ok(id)
    }

    /// One message on `channel` (an id [`Self::add_channel`] gave, else an error), log and
    /// publish time `t_ns`.
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        t_ns: u64,
        data: &[u8],
    ) -> io::Result<()> {
        if channel == 0 || usize::from(channel) > self.channels.len() {
            return Err(io::Error::other(format!(
                "no channel {channel} in this MCAP file"
            )));
        }
        if self.chunk.records.len() > self.chunk_size {
            self.finish_chunk()?;
        }
        let chunk = &mut self.chunk;
        chunk
            .indexes
            .entry(channel)
            .or_default()
            .push((t_ns, chunk.records.len() as u64));
        record(&mut chunk.records, op::MESSAGE, |r| {
            r.extend_from_slice(&channel.to_le_bytes());
            r.extend_from_slice(&sequence.to_le_bytes());
            r.extend_from_slice(&t_ns.to_le_bytes());
            r.extend_from_slice(&t_ns.to_le_bytes());
            r.extend_from_slice(data);
        });
        chunk.bounds = Some(widen(chunk.bounds, t_ns));
        self.message_bounds = Some(widen(self.message_bounds, t_ns));
        *self.channel_counts.entry(channel).or_insert(0) += 1;
        Ok(())
    }

    /// The chunk so far, compressed, and its message indexes, to the file.
    fn finish_chunk(&mut self) -> io::Result<()> {
        let chunk = std::mem::take(&mut self.chunk);
        if chunk.records.is_empty() {
            return Ok(());
        }
        let uncompressed_crc = crc32fast::hash(&chunk.records);
        self.compressed.clear();
        self.compressed
            .reserve(zstd::zstd_safe::compress_bound(chunk.records.len()));
        self.compressor
            .compress_to_buffer(&chunk.records, &mut self.compressed)?;
        let (start, end) = chunk.bounds.unwrap_or((0, 0));
        let mut out = Vec::with_capacity(self.compressed.len() + 1024);
        record(&mut out, op::CHUNK, |r| {
            r.extend_from_slice(&start.to_le_bytes());
            r.extend_from_slice(&end.to_le_bytes());
            r.extend_from_slice(&(chunk.records.len() as u64).to_le_bytes());
            r.extend_from_slice(&uncompressed_crc.to_le_bytes());
            string(r, "zstd");
            r.extend_from_slice(&(self.compressed.len() as u64).to_le_bytes());
            r.extend_from_slice(&self.compressed);
        });
        let chunk_length = out.len() as u64;
        let mut index_offsets = Vec::new();
        for (channel, entries) in &chunk.indexes {
            index_offsets.push((*channel, self.position + out.len() as u64));
            record(&mut out, op::MESSAGE_INDEX, |r| {
                r.extend_from_slice(&channel.to_le_bytes());
                r.extend_from_slice(&((entries.len() * 16) as u32).to_le_bytes());
                for (t, offset) in entries {
                    r.extend_from_slice(&t.to_le_bytes());
                    r.extend_from_slice(&offset.to_le_bytes());
                }
            });
        }
        let index_length = out.len() as u64 - chunk_length;
        record(&mut self.chunk_indexes, op::CHUNK_INDEX, |r| {
            r.extend_from_slice(&start.to_le_bytes());
            r.extend_from_slice(&end.to_le_bytes());
            r.extend_from_slice(&self.position.to_le_bytes());
            r.extend_from_slice(&chunk_length.to_le_bytes());
            r.extend_from_slice(&((index_offsets.len() * 10) as u32).to_le_bytes());
            for (channel, offset) in &index_offsets {
                r.extend_from_slice(&channel.to_le_bytes());
                r.extend_from_slice(&offset.to_le_bytes());
            }
            r.extend_from_slice(&index_length.to_le_bytes());
            string(r, "zstd");
            r.extend_from_slice(&(self.compressed.len() as u64).to_le_bytes());
            r.extend_from_slice(&(chunk.records.len() as u64).to_le_bytes());
        });
        self.chunk_count += 1;
        // The chunk's buffer is the next one's.
        self.chunk.records = chunk.records;
        self.chunk.records.clear();
        self.emit(&out)
    }

    /// The last chunk, the data section's end, the summary and the closing magic; the output
    /// is flushed and given back.
    pub fn finish(mut self) -> io::Result<W> {
        self.finish_chunk()?;
        let mut end = Vec::new();
        let crc = self.data_crc.clone().finalize();
        record(&mut end, op::DATA_END, |r| {
            r.extend_from_slice(&crc.to_le_bytes())
        });
        self.emit(&end)?;
        let summary_start = self.position;
        // The summary's groups, each with where it starts and its length.
        let mut summary = Vec::new();
        let mut groups = Vec::new();
        let mut group = |summary: &mut Vec<u8>, opcode: u8, fill: &dyn Fn(&mut Vec<u8>)| {
            let at = summary.len();
            fill(summary);
            if summary.len() > at {
                groups.push((
                    opcode,
                    summary_start + at as u64,
                    (summary.len() - at) as u64,
                ));
            }
        };
        group(&mut summary, op::SCHEMA, &|s| {
            for schema in &self.schemas {
                schema_record(s, schema);
            }
        });
        group(&mut summary, op::CHANNEL, &|s| {
            for channel in &self.channels {
                channel_record(s, channel);
            }
        });
        group(&mut summary, op::STATISTICS, &|s| {
            let (start, end) = self.message_bounds.unwrap_or((0, 0));
            record(s, op::STATISTICS, |r| {
                let count: u64 = self.channel_counts.values().sum();
                r.extend_from_slice(&count.to_le_bytes());
                r.extend_from_slice(&(self.schemas.len() as u16).to_le_bytes());
                r.extend_from_slice(&(self.channels.len() as u32).to_le_bytes());
                r.extend_from_slice(&0u32.to_le_bytes());
                r.extend_from_slice(&0u32.to_le_bytes());
                r.extend_from_slice(&self.chunk_count.to_le_bytes());
                r.extend_from_slice(&start.to_le_bytes());
                r.extend_from_slice(&end.to_le_bytes());
                r.extend_from_slice(&((self.channel_counts.len() * 10) as u32).to_le_bytes());
                for (channel, n) in &self.channel_counts {
                    r.extend_from_slice(&channel.to_le_bytes());
                    r.extend_from_slice(&n.to_le_bytes());
                }
            });
        });
        group(&mut summary, op::CHUNK_INDEX, &|s| {
            s.extend_from_slice(&self.chunk_indexes)
        });
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, start, length) in groups {
            record(&mut summary, op::SUMMARY_OFFSET, |r| {
                r.push(opcode);
                r.extend_from_slice(&start.to_le_bytes());
                r.extend_from_slice(&length.to_le_bytes());
            });
        }
        // The footer's CRC is of the summary and the footer up to the CRC itself.
        summary.push(op::FOOTER);
        summary.extend_from_slice(&20u64.to_le_bytes());
        summary.extend_from_slice(&summary_start.to_le_bytes());
        summary.extend_from_slice(&summary_offset_start.to_le_bytes());
        let crc = crc32fast::hash(&summary);
        summary.extend_from_slice(&crc.to_le_bytes());
        summary.extend_from_slice(MAGIC);
        self.out.write_all(&summary)?;
        self.out.flush()?;
        Ok(self.out)
    }

    /// Bytes of the data section, to the file.
    fn emit(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.data_crc.update(bytes);
        self.position += bytes.len() as u64;
        self.out.write_all(bytes)
    }
}

/// The id `n` (from 1), if the format has room for it.
fn next_id(n: usize, what: &str) -> io::Result<u16> {
    u16::try_from(n)
        .map_err(|_| io::Error::other(format!("more than {} {what} in one MCAP file", u16::MAX)))
}

fn widen(bounds: Option<(u64, u64)>, t: u64) -> (u64, u64) {
    bounds.map_or((t, t), |(a, b)| (a.min(t), b.max(t)))
}

/// A record: its opcode, its length and what `fill` puts in it.
fn record(out: &mut Vec<u8>, opcode: u8, fill: impl FnOnce(&mut Vec<u8>)) {
    out.push(opcode);
    let at = out.len();
    out.extend_from_slice(&[0; 8]);
    fill(out);
    let length = (out.len() - at - 8) as u64;
    out[at..at + 8].copy_from_slice(&length.to_le_bytes());
}

fn string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn schema_record(out: &mut Vec<u8>, (id, name, encoding, data): &Schema) {
    record(out, op::SCHEMA, |r| {
        r.extend_from_slice(&id.to_le_bytes());
        string(r, name);
        string(r, encoding);
        r.extend_from_slice(&(data.len() as u32).to_le_bytes());
        r.extend_from_slice(data);
    });
}

fn channel_record(out: &mut Vec<u8>, (id, schema, topic, encoding, metadata): &Channel) {
    record(out, op::CHANNEL, |r| {
        r.extend_from_slice(&id.to_le_bytes());
        r.extend_from_slice(&schema.to_le_bytes());
        string(r, topic);
        string(r, encoding);
        let mut map = Vec::new();
        for (k, v) in metadata {
            string(&mut map, k);
            string(&mut map, v);
        }
        r.extend_from_slice(&(map.len() as u32).to_le_bytes());
        r.extend_from_slice(&map);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A message as a reader gives it: topic, schema, encoding, metadata, sequence, times, body.
    type Read = (
        String,
        Option<(String, String, Vec<u8>)>,
        String,
        BTreeMap<String, String>,
        u32,
        u64,
        u64,
        Vec<u8>,
    );

    fn read(m: &mcap::Message) -> Read {
        (
            m.channel.topic.clone(),
            m.channel
                .schema
                .as_ref()
                .map(|s| (s.name.clone(), s.encoding.clone(), s.data.to_vec())),
            m.channel.message_encoding.clone(),
            m.channel.metadata.clone(),
            m.sequence,
            m.log_time,
            m.publish_time,
            m.data.to_vec(),
        )
    }

    /// The same calls to this writer and to the mcap crate's: a channel from the start,
    /// another with metadata and one without a schema added on the way (and added again, as
    /// each of `apply`'s pieces does), bodies of many sizes over several chunks.
    fn both() -> (Vec<u8>, Vec<u8>) {
        let mut ours = ChunkedWriter::new(Vec::new(), "gradcal test", 4096, 1).unwrap();
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(4096))
            .library("gradcal test");
        let mut theirs =
            mcap::Writer::with_options(std::io::Cursor::new(Vec::new()), options).unwrap();
        let none = BTreeMap::new();
        let meta: BTreeMap<String, String> = [("k".to_string(), "v".to_string())].into();
        let a = (
            ours.add_schema("gradcal.Tensor", "jsonschema", b"{}")
                .unwrap(),
            theirs
                .add_schema("gradcal.Tensor", "jsonschema", b"{}")
                .unwrap(),
        );
        let ca = (
            ours.add_channel(a.0, "/a", "json", &none).unwrap(),
            theirs.add_channel(a.1, "/a", "json", &none).unwrap(),
        );
        let mut sequence = 0u32;
        let mut copied = None;
        for k in 0..3000u64 {
            if k % 700 == 100 {
                let s = (
                    ours.add_schema("gradcal.Attitude", "jsonschema", b"{\"type\":1}")
                        .unwrap(),
                    theirs
                        .add_schema("gradcal.Attitude", "jsonschema", b"{\"type\":1}")
                        .unwrap(),
                );
                let with = (
                    ours.add_channel(s.0, "/b", "json", &meta).unwrap(),
                    theirs.add_channel(s.1, "/b", "json", &meta).unwrap(),
                );
                let without = (
                    ours.add_channel(0, "/c", "text", &none).unwrap(),
                    theirs.add_channel(0, "/c", "text", &none).unwrap(),
                );
                copied = Some([with, without]);
            }
            let body = format!(
                "{{\"k\":{k},\"pad\":\"{}\"}}",
                "x".repeat((k % 37) as usize)
            );
            let t = 1_000_000_000 + k * 5_000_000;
            let mut put = |(o, t_id): (u16, u16), t_ns: u64| {
                sequence = sequence.wrapping_add(1);
                ours.message(o, sequence, t_ns, body.as_bytes()).unwrap();
                let header = mcap::records::MessageHeader {
                    channel_id: t_id,
                    sequence,
                    log_time: t_ns,
                    publish_time: t_ns,
                };
                theirs
                    .write_to_known_channel(&header, body.as_bytes())
                    .unwrap();
            };
            put(ca, t);
            if let Some([with, without]) = copied {
                put(with, t + 1);
                if k % 3 == 0 {
                    put(without, t + 2);
                }
            }
        }
        theirs.finish().unwrap();
        (ours.finish().unwrap(), theirs.into_inner().into_inner())
    }

    #[test]
    fn what_it_writes_reads_back_as_what_the_mcap_crates_writer_writes() {
        let (ours, theirs) = both();
        let all = |bytes: &[u8]| -> Vec<Read> {
            mcap::MessageStream::new(bytes)
                .unwrap()
                .map(|m| read(&m.unwrap()))
                .collect()
        };
        let messages = all(&ours);
        assert_eq!(messages.len(), 3000 + 2900 + 966);
        assert_eq!(messages, all(&theirs));
        // The summary: the same statistics, schemas and channels, as many chunks, and each
        // chunk's message indexes lead to its messages.
        let summary = |bytes: &[u8]| mcap::Summary::read(bytes).unwrap().unwrap();
        let (s, t) = (summary(&ours), summary(&theirs));
        assert_eq!(s.stats, t.stats);
        assert_eq!(s.channels.len(), 3);
        let topics = |s: &mcap::Summary| {
            let mut v: Vec<(u16, String, u16)> = s
                .channels
                .values()
                .map(|c| (c.id, c.topic.clone(), c.schema.as_ref().map_or(0, |x| x.id)))
                .collect();
            v.sort();
            v
        };
        assert_eq!(topics(&s), topics(&t));
        assert_eq!(s.chunk_indexes.len(), t.chunk_indexes.len());
        assert!(s.chunk_indexes.len() > 10, "{}", s.chunk_indexes.len());
        let mut indexed = Vec::new();
        for (ci, ti) in s.chunk_indexes.iter().zip(&t.chunk_indexes) {
            assert_eq!(
                (
                    ci.message_start_time,
                    ci.message_end_time,
                    ci.uncompressed_size
                ),
                (
                    ti.message_start_time,
                    ti.message_end_time,
                    ti.uncompressed_size
                )
            );
            let mut entries: Vec<_> = s
                .read_message_indexes(&ours, ci)
                .unwrap()
                .into_values()
                .flatten()
                .collect();
            entries.sort_by_key(|e| e.offset);
            for e in entries {
                let m = s.seek_message(&ours, ci, &e).unwrap();
                assert_eq!(m.log_time, e.log_time);
                indexed.push(read(&m));
            }
        }
        assert_eq!(indexed, messages);
        // Every CRC holds: the chunks' (the crate's reader checks them when asked), the data
        // section's (in the data end record, just before the summary) and the summary's (in
        // the footer, of the summary and the footer up to it).
        let checked = mcap::MessageStream::new_with_options(
            &ours,
            mcap::read::Options::ValidateChunkCrcs.into(),
        )
        .unwrap()
        .map(|m| m.map(|m| read(&m)))
        .collect::<Result<Vec<_>, _>>()
        .unwrap();
        assert_eq!(checked, messages);
        let u64_at = |at: usize| u64::from_le_bytes(ours[at..at + 8].try_into().unwrap());
        let u32_at = |at: usize| u32::from_le_bytes(ours[at..at + 4].try_into().unwrap());
        let footer = ours.len() - 8 - 29;
        assert_eq!(ours[footer], op::FOOTER);
        let summary_start = u64_at(footer + 9) as usize;
        assert_eq!(
            u32_at(footer + 25),
            crc32fast::hash(&ours[summary_start..footer + 25])
        );
        let data_end = summary_start - 13;
        assert_eq!(ours[data_end], op::DATA_END);
        assert_eq!(u32_at(data_end + 9), crc32fast::hash(&ours[..data_end]));
        assert_eq!(&ours[..8], MAGIC);
        assert_eq!(&ours[ours.len() - 8..], MAGIC);
    }

    #[test]
    fn a_channel_or_schema_it_was_not_given_is_an_error_not_a_file_readers_refuse() {
        let mut w = ChunkedWriter::new(Vec::new(), "gradcal test", 4096, 1).unwrap();
        assert!(w.add_channel(1, "/a", "json", &BTreeMap::new()).is_err());
        let a = w.add_channel(0, "/a", "json", &BTreeMap::new()).unwrap();
        assert!(w.message(a + 1, 1, 0, b"{}").is_err());
        assert!(w.message(0, 1, 0, b"{}").is_err());
        w.message(a, 1, 0, b"{}").unwrap();
        let bytes = w.finish().unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 1);
    }
}
