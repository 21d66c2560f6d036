//! The sequential reader's walk over a file's records, in file order: for files without a
//! summary to trust (a recording cut short by a crash or a pulled cable, a damaged summary).
//! A chunk that cannot be read (a bit flipped in it, a bomb, an unknown compression) is left out
//! with a warning naming its time span, and the walk goes on with the next one, as the indexed
//! reader does; only damage to the records' own framing (a length that is not one, the file
//! ending inside a record) ends the walk, keeping every complete message before it.

use std::io::Read;
use std::path::Path;

use mcap::read::ChannelAccumulator;
use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::indexed::{
    MAX_CHUNK_BYTES, MESSAGE, chunk_cut_at, chunk_lost_at, for_each_record, message_parts,
};
use crate::log::LogError;

/// Where the walk hands its messages and warnings.
pub(super) trait Messages {
    /// One message, with its channel; `Err` refuses the file.
    fn message(
        &mut self,
        channel: &mcap::Channel,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), LogError>;
    /// A warning for the log (a chunk left out, messages of a channel never described).
    fn warn(&mut self, warning: String);
}

/// How a walk ended short of the file's end, in words for the warning ("after N bytes (...)").
pub(super) struct Stopped {
    /// Bytes of the file before the damage: the complete records walked over.
    pub at: u64,
    pub why: String,
}

/// What a walk came to.
pub(super) struct Walked {
    /// `None` when the data section was read to its end.
    pub stopped: Option<Stopped>,
    /// Chunks left out (or cut short) as damaged.
    pub lost_chunks: usize,
    /// Messages left out because no readable record described their channel.
    pub undescribed: u64,
}

/// Walks the MCAP records `source` holds, handing every message of every readable chunk (and
/// every message outside chunks) to `to`, in file order, until the data section's end (or the
/// damage that ends the walk: a file that ends anywhere before it is damage too); `Err` when
/// `to` refused a message.
pub(super) fn walk(
    path: &Path,
    mut source: impl Read,
    to: &mut dyn Messages,
) -> Result<Walked, LogError> {
    // A corrupt length field must not turn into a huge allocation: no record is longer than
    // the largest chunk believed (a gigabyte attachment or unknown record in a sparse file was
    // read whole, and skipped without a word; now the reading stops there, and says so).
    let limit = usize::try_from(MAX_CHUNK_BYTES + 4096).unwrap_or(usize::MAX);
    let options = LinearReaderOptions::default()
        .with_record_length_limit(limit)
        .with_emit_chunks(true);
    let mut reader = LinearReader::new_with_options(options);
    let mut channels = Channels::default();
    let mut plain = Vec::new();
    let mut zstd = zstd::bulk::Decompressor::new().map_err(|e| LogError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    let mut lost_chunks = 0;
    // The start magic, then each record's opcode, length and body.
    let mut at = 8u64;
    let stopped = loop {
        let event = match reader.next_event() {
            None => break None,
            Some(Ok(e)) => e,
            Some(Err(mcap::McapError::RecordTooLarge {
                opcode: op::CHUNK,
                len: u64::MAX,
            })) => break Some("a chunk its writer had not finished".to_string()),
            Some(Err(e)) => break Some(e.to_string()),
        };
        let (opcode, data) = match event {
            LinearReadEvent::ReadRequest(need) => {
                let read = loop {
                    match source.read(reader.insert(need)) {
                        Ok(n) => break Ok(n),
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => break Err(e),
                    }
                };
                match read {
                    Ok(n) => reader.notify_read(n),
                    Err(e) => break Some(e.to_string()),
                }
                continue;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        let offset = at;
        match opcode {
            // The summary follows: it repeats what the data section said. (A data end record
            // is its CRC alone: one of another length is damage, not the end.)
            op::DATA_END if data.len() == 4 => break None,
            op::DATA_END => {
                break Some(format!(
                    "a data end record of {} bytes, where it has 4",
                    data.len()
                ));
            }
            op::CHUNK => match super::indexed::unpack_body(data, &mut plain, &mut zstd) {
                Ok(records) => {
                    let (mut refused, mut damaged, mut kept) = (None, false, 0u64);
                    let framed =
                        for_each_record(records, |op, body| match channels.record(op, body, to) {
                            Ok(Some(handed)) => {
                                kept += u64::from(handed);
                                true
                            }
                            Ok(None) => {
                                damaged = true;
                                false
                            }
                            Err(e) => {
                                refused = Some(e);
                                false
                            }
                        });
                    if let Some(e) = refused {
                        return Err(e);
                    }
                    if damaged || framed.is_none() {
                        lost_chunks += 1;
                        let span = chunk_span(data).unwrap_or((0, 0));
                        to.warn(chunk_cut_at(path, offset, span, kept));
                    }
                }
                Err(why) => {
                    lost_chunks += 1;
                    to.warn(chunk_lost_at(path, offset, chunk_span(data), &why.0));
                }
            },
            op => {
                if channels.record(op, data, to)?.is_none() {
                    break Some("a message record too short to be one".to_string());
                }
            }
        }
        at += 9 + data.len() as u64;
    };
    channels.warn(path, lost_chunks, to);
    Ok(Walked {
        stopped: stopped.map(|why| Stopped { at, why }),
        lost_chunks,
        undescribed: channels.undescribed,
    })
}

/// A chunk's time span (log_time ns) when its header can still be read.
fn chunk_span(body: &[u8]) -> Option<(u64, u64)> {
    match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, .. }) => {
            Some((header.message_start_time, header.message_end_time))
        }
        _ => None,
    }
}

/// The schemas and channels the walk has read, and the messages it could not give a channel.
#[derive(Default)]
struct Channels {
    known: ChannelAccumulator<'static>,
    /// Channels described a second time otherwise than the first: which topic is right is
    /// not known, so their messages after that are left out (the id, both topics).
    contested: std::collections::BTreeMap<u16, (String, String)>,
    /// Messages on a channel no readable record describes, and on a contested one.
    undescribed: u64,
    undescribed_ids: std::collections::BTreeSet<u16>,
    after_contest: u64,
}

impl Channels {
    /// One record of the data section or of a chunk: schemas and channels are kept, messages
    /// handed on, the rest (indexes, attachments, metadata) passed over. A schema or channel
    /// record that does not parse, or a channel whose schema is not known, is passed over
    /// too: its messages are then counted as on a channel not described. `Ok(Some(true))`
    /// when a message was handed on, `Ok(None)` for a message record too short to be one.
    fn record(
        &mut self,
        opcode: u8,
        body: &[u8],
        to: &mut dyn Messages,
    ) -> Result<Option<bool>, LogError> {
        match opcode {
            MESSAGE => {
                let Some((id, log_time, data)) = message_parts(body) else {
                    return Ok(None);
                };
                if self.contested.contains_key(&id) {
                    self.after_contest += 1;
                    return Ok(Some(false));
                }
                match self.known.get(id) {
                    Some(channel) => {
                        to.message(&channel, log_time, data)?;
                        return Ok(Some(true));
                    }
                    None => {
                        self.undescribed += 1;
                        self.undescribed_ids.insert(id);
                    }
                }
            }
            op::SCHEMA => {
                if let Ok(Record::Schema { header, data }) = mcap::parse_record(opcode, body) {
                    let _ = self
                        .known
                        .add_schema(header, std::borrow::Cow::Owned(data.into_owned()));
                }
            }
            op::CHANNEL => {
                if let Ok(Record::Channel(channel)) = mcap::parse_record(opcode, body) {
                    let (id, topic) = (channel.id, channel.topic.clone());
                    if let Err(mcap::McapError::ConflictingChannels(_)) =
                        self.known.add_channel(channel)
                    {
                        let first = self.known.get(id).map(|c| c.topic.clone());
                        self.contested
                            .entry(id)
                            .or_insert((first.unwrap_or_default(), topic));
                    }
                }
            }
            _ => {}
        }
        Ok(Some(false))
    }

    /// The warnings for the messages left out without a channel.
    fn warn(&self, path: &Path, lost_chunks: usize, to: &mut dyn Messages) {
        if self.undescribed > 0 {
            let ids: Vec<String> = self.undescribed_ids.iter().map(u16::to_string).collect();
            let maybe = if lost_chunks > 0 {
                " (perhaps described in a chunk left out)"
            } else {
                ""
            };
            to.warn(format!(
                "{}: {} {} on channel id{} {}, which no readable record of the file describes{maybe}, {} left out",
                path.display(),
                self.undescribed,
                if self.undescribed == 1 { "message" } else { "messages" },
                if ids.len() == 1 { "" } else { "s" },
                ids.join(", "),
                if self.undescribed == 1 { "was" } else { "were" },
            ));
        }
        for (id, (first, second)) in &self.contested {
            to.warn(format!(
                "{}: channel id {id} is described twice, as {first:?} and as {second:?}: which is right is not known, so its messages after the second description were left out",
                path.display(),
            ));
        }
        if self.after_contest > 0 {
            let n = self.after_contest;
            let (noun, verb) = if n == 1 {
                ("message", "was")
            } else {
                ("messages", "were")
            };
            to.warn(format!(
                "{}: {n} {noun} on channels described twice {verb} left out",
                path.display(),
            ));
        }
    }
}
