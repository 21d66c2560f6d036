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

use super::indexed::{MAX_CHUNK_BYTES, MESSAGE, chunk_lost_at, for_each_record, message_parts};
use crate::log::LogError;

/// What the walk hands on: each message with its channel, and whether to go on.
pub(super) trait Messages {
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
    /// Bytes of the file walked over up to the damage.
    pub at: u64,
    pub why: String,
}

/// Walks the MCAP records `source` holds, handing every message of every readable chunk (and
/// every message outside chunks) to `to`, in file order. `Ok(None)` when the data section was
/// read to its end (or the file ended between records); `Ok(Some(stopped))` when damage ended
/// the walk early; `Err` when `to` refused a message.
pub(super) fn walk(
    path: &Path,
    mut source: impl Read,
    to: &mut dyn Messages,
) -> Result<Option<Stopped>, LogError> {
    // A corrupt length field must not turn into a huge allocation: no record is longer than
    // the largest chunk believed (a gigabyte attachment or unknown record in a sparse file was
    // read whole, and skipped without a word; now the reading stops there, and says so).
    let limit = usize::try_from(MAX_CHUNK_BYTES + 4096).unwrap_or(usize::MAX);
    let options = LinearReaderOptions::default()
        .with_record_length_limit(limit)
        .with_emit_chunks(true);
    let mut reader = LinearReader::new_with_options(options);
    let mut channels = ChannelAccumulator::default();
    let mut plain = Vec::new();
    let mut zstd = zstd::bulk::Decompressor::new().map_err(|e| LogError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    let mut unknown = Unknown::default();
    // The start magic, then each record's opcode, length and body.
    let mut at = 8u64;
    let stopped = loop {
        let event = match reader.next_event() {
            None => break None,
            Some(Ok(e)) => e,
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
        at += 9 + data.len() as u64;
        match opcode {
            // The summary follows: it repeats what the data section said.
            op::DATA_END => break None,
            op::CHUNK => match super::indexed::unpack_body(data, &mut plain, &mut zstd) {
                Ok(records) => {
                    let (mut refused, mut damaged) = (None, false);
                    let framed = for_each_record(records, |op, body| {
                        match record(op, body, &mut channels, &mut unknown, to) {
                            Ok(true) => true,
                            Ok(false) => {
                                damaged = true;
                                false
                            }
                            Err(e) => {
                                refused = Some(e);
                                false
                            }
                        }
                    });
                    if let Some(e) = refused {
                        return Err(e);
                    }
                    if damaged || framed.is_none() {
                        to.warn(chunk_lost_at(
                            path,
                            offset,
                            chunk_span(data),
                            "its records end in damage: the messages before it are kept",
                        ));
                    }
                }
                Err(why) => to.warn(chunk_lost_at(path, offset, chunk_span(data), &why.0)),
            },
            op => {
                if !record(op, data, &mut channels, &mut unknown, to)? {
                    break Some("a message record too short to be one".to_string());
                }
            }
        }
    };
    unknown.warn(path, to);
    Ok(stopped.map(|why| Stopped { at, why }))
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

/// Messages on channels no readable record described (their description was in a chunk left
/// out, or nowhere): counted, left out, and said once.
#[derive(Default)]
struct Unknown {
    messages: u64,
    channels: std::collections::BTreeSet<u16>,
}

impl Unknown {
    fn warn(&self, path: &Path, to: &mut dyn Messages) {
        if self.messages > 0 {
            let ids: Vec<String> = self.channels.iter().map(|c| c.to_string()).collect();
            to.warn(format!(
                "{}: {} messages on channel {}, which no readable record of the file describes (its description was in a chunk left out), were left out",
                path.display(),
                self.messages,
                ids.join(", ")
            ));
        }
    }
}

/// One record of the data section or of a chunk: schemas and channels are kept, messages
/// handed on, the rest (indexes, attachments, metadata) passed over. A schema or channel
/// record that does not parse or contradicts an earlier one is passed over too: the messages
/// that need it are then counted as on an unknown channel. `Ok(false)` for a message record
/// too short to be one (damage).
fn record(
    opcode: u8,
    body: &[u8],
    channels: &mut ChannelAccumulator<'static>,
    unknown: &mut Unknown,
    to: &mut dyn Messages,
) -> Result<bool, LogError> {
    match opcode {
        MESSAGE => {
            let Some((id, log_time, data)) = message_parts(body) else {
                return Ok(false);
            };
            match channels.get(id) {
                Some(channel) => to.message(&channel, log_time, data)?,
                None => {
                    unknown.messages += 1;
                    unknown.channels.insert(id);
                }
            }
        }
        op::SCHEMA => {
            if let Ok(Record::Schema { header, data }) = mcap::parse_record(opcode, body) {
                let _ = channels.add_schema(header, std::borrow::Cow::Owned(data.into_owned()));
            }
        }
        op::CHANNEL => {
            if let Ok(Record::Channel(channel)) = mcap::parse_record(opcode, body) {
                let _ = channels.add_channel(channel);
            }
        }
        _ => {}
    }
    Ok(true)
}
