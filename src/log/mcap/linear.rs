//! The sequential reader's walk over a file's records, in file order: for files without a
//! summary to trust (a recording cut short by a crash or a pulled cable, a damaged summary).
//! A chunk that cannot be read (a bit flipped in it, a bomb, an unknown compression) is left out
//! with a warning naming its time span, and the walk goes on with the next one, as the indexed
//! reader does. A record whose opcode is damaged is told by the CRC of the chunk it may be;
//! past damage to the records' own framing (a length that is not one) the walk goes on from the
//! next chunk whose CRC holds. Only a file that ends (or turns to zeros) before its data
//! section's end ends the walk early, keeping every complete message before it.

use std::io::{Read, Seek};
use std::path::Path;

use mcap::read::ChannelAccumulator;
use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::indexed::{
    MAX_CHUNK_BYTES, chunk_crc, chunk_cut_at, chunk_lost_at, for_each_record, le_u32, le_u64,
    message_parts,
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

/// What the sequential reader does after a chunk it could not read.
const GOES_ON: &str = "; the reading goes on after it";

/// Walks the MCAP records `source` (of `total` bytes; `file` the same file, searched where the
/// records are damaged) holds, handing every message of every readable chunk (and every
/// message outside chunks) to `to`, in file order, until the data section's end (or the damage
/// that ends the walk: a file that ends anywhere before it is damage too); `Err` when `to`
/// refused a message.
pub(super) fn walk(
    path: &Path,
    mut source: impl Read + Seek,
    file: &std::fs::File,
    total: u64,
    to: &mut dyn Messages,
) -> Result<Walked, LogError> {
    // A corrupt length field must not turn into a huge allocation: no record is longer than
    // the largest chunk believed (a gigabyte attachment or unknown record in a sparse file was
    // read whole, and skipped without a word; now it is damage, said, and the next whole chunk
    // is searched for).
    let options = LinearReaderOptions::default()
        .with_record_length_limit(RECORD_LIMIT)
        .with_emit_chunks(true);
    let mut reader = LinearReader::new_with_options(options.clone());
    let mut walker = Walker {
        path,
        file,
        total,
        channels: Channels::default(),
        plain: Vec::new(),
        zstd: zstd::bulk::Decompressor::new().map_err(|e| LogError::Io {
            path: path.display().to_string(),
            source: e,
        })?,
        lost_chunks: 0,
        index_reach: MAX_CHUNK_BYTES,
    };
    // The start magic, then each record's opcode, length and body.
    let mut at = 8u64;
    // Where the reading last began afresh: never twice at one byte.
    let mut restarted = None;
    // The walk until its end (`None`) or the damage that ends it; `Err` when `to` refused a
    // message, after what the walk had counted up to it is said.
    let mut walk = || -> Result<Option<String>, LogError> {
        loop {
            let next = match records(&mut reader, &mut source, &mut walker, &mut at, total, to)? {
                Next::End => return Ok(None),
                // A chunk marked as a record the reader ends a section at (a data end, a footer):
                // the reading goes on after it, afresh.
                Next::Restart => at,
                // A chunk record the reader could not read for its length (past the file's end,
                // past any record's): read by its own fields' length where its CRC holds.
                Next::Damage { judged: false, .. }
                    if let Some(end) = walker.chunk_here(at, to)? =>
                {
                    to.warn(format!(
                        "{}: the chunk record at byte {at} has a length its chunk does not (its length is damaged): read by the chunk's own length, whose CRC holds, and the reading goes on after it",
                        path.display(),
                    ));
                    end
                }
                Next::Damage { why, judged } => {
                    // Damage to the framing: the records go on with the next chunk whose CRC
                    // holds, within the longest record's reach (nothing after a file cut short);
                    // from the damaged record itself when the reader could not read it (it may
                    // be whole, the reader lost in what came before), else after it.
                    let from = if judged { at + 1 } else { at };
                    let found = (from < total)
                        .then(|| walker.next_chunk(from))
                        .flatten()
                        .filter(|n| restarted != Some(*n));
                    let Some(next) = found else {
                        return Ok(Some(why));
                    };
                    // What may be lost: from the last message read to the first of that chunk.
                    let between = match (walker.channels.last_ns, walker.span_at(next)) {
                        (Some(a), Some((b, _))) if b > a => format!(
                            "; the messages between {:.3} and {:.3} s, if there were any, are lost",
                            a as f64 * 1e-9,
                            b as f64 * 1e-9
                        ),
                        _ => String::new(),
                    };
                    to.warn(format!(
                        "{}: the records are damaged at byte {at} ({why}); the next chunk whose CRC holds begins at byte {next}, and the reading goes on from there{between}",
                        path.display(),
                    ));
                    next
                }
            };
            restarted = Some(next);
            source
                .seek(std::io::SeekFrom::Start(next))
                .map_err(|e| LogError::Io {
                    path: path.display().to_string(),
                    source: e,
                })?;
            reader = LinearReader::new_with_options(options.clone().with_skip_start_magic(true));
            at = next;
        }
    };
    let stopped = match walk() {
        Ok(stopped) => stopped,
        Err(e) => {
            walker.channels.warn(path, walker.lost_chunks, to);
            return Err(e);
        }
    };
    walker.channels.warn(path, walker.lost_chunks, to);
    Ok(Walked {
        stopped: stopped.map(|why| Stopped { at, why }),
        lost_chunks: walker.lost_chunks,
        undescribed: walker.channels.undescribed,
    })
}

/// The longest record believed, bytes: the largest chunk and its header.
const RECORD_LIMIT: usize = MAX_CHUNK_BYTES as usize + 4096;

/// Where a run of records ended.
enum Next {
    /// At the data section's end.
    End,
    /// After a chunk marked as a record that ends a section: the reading begins afresh there.
    Restart,
    /// At damage to the framing; `judged`: the record at the damage was read, and judged
    /// damaged (else the reader could not read it).
    Damage { why: String, judged: bool },
}

/// Walks the records from where `reader` stands (byte `at`, kept up to date: the end of the
/// last whole record) until the data section's end, damage or a restart.
fn records(
    reader: &mut LinearReader,
    source: &mut impl Read,
    walker: &mut Walker,
    at: &mut u64,
    total: u64,
    to: &mut dyn Messages,
) -> Result<Next, LogError> {
    let damage = |why: String| Ok(Next::Damage { why, judged: false });
    loop {
        let event = match reader.next_event() {
            None => return Ok(Next::End),
            Some(Ok(e)) => e,
            Some(Err(mcap::McapError::RecordTooLarge {
                opcode: op::CHUNK,
                len: u64::MAX,
            })) => return damage("a chunk its writer had not finished".to_string()),
            // A whole chunk larger than any gradcal reads (a camera's frames with the
            // fluxgates'): left out with a word, and the reading goes on after it.
            Some(Err(mcap::McapError::RecordTooLarge {
                opcode: op::CHUNK,
                len,
            })) if let Some(end) = walker.too_large_chunk(*at, len) => {
                *at = end;
                return Ok(Next::Restart);
            }
            Some(Err(mcap::McapError::UnexpectedEof)) if *at >= total => {
                return damage("the file ends there, before its data section's end".to_string());
            }
            Some(Err(mcap::McapError::UnexpectedEof)) => {
                return damage(
                    "the record there runs past the file's end: the file is cut short, or the record's length is damaged".to_string(),
                );
            }
            Some(Err(e)) => return damage(e.to_string()),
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
                    Err(e) => return damage(e.to_string()),
                }
                continue;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        let outcome = walker.record(*at, opcode, data, to)?;
        match outcome {
            Outcome::Damage(why) => return Ok(Next::Damage { why, judged: true }),
            Outcome::RestartAt(next) => {
                *at = next;
                return Ok(Next::Restart);
            }
            _ => {}
        }
        *at += 9 + data.len() as u64;
        match (opcode, outcome) {
            // (A footer in the data section is damage, passed over with a word.)
            (op::DATA_END, Outcome::AsChunk) | (op::FOOTER, _) => return Ok(Next::Restart),
            // The summary follows: it repeats what the data section said.
            (op::DATA_END, _) => return Ok(Next::End),
            _ => {}
        }
    }
}

/// What became of one record of the data section.
enum Outcome {
    /// Read as what it is marked as.
    Read,
    /// Marked as another record, read as the chunk it is.
    AsChunk,
    /// Read, and the records go on at this byte, afresh (its length was damaged).
    RestartAt(u64),
    /// Damage to the framing, and why.
    Damage(String),
}

/// The walk's state between records.
struct Walker<'p> {
    path: &'p Path,
    /// The file walked, read in place where a record's length is damaged, and its length.
    file: &'p std::fs::File,
    total: u64,
    channels: Channels,
    plain: Vec<u8>,
    zstd: zstd::bulk::Decompressor<'static>,
    lost_chunks: usize,
    /// The largest offset a message index after the last chunk may hold: that chunk's
    /// uncompressed size where it is past the chunks read (up to 4 GiB), else
    /// [`MAX_CHUNK_BYTES`].
    index_reach: u64,
}

/// What became of a chunk.
enum ChunkRead {
    /// Its messages were handed on.
    Read,
    /// Its records end in damage after this many messages, which were handed on.
    Cut(u64),
    /// Not readable, and why.
    Unreadable(String),
}

impl Walker<'_> {
    /// One record of the data section at byte `offset`, and what became of it.
    fn record(
        &mut self,
        offset: u64,
        opcode: u8,
        data: &[u8],
        to: &mut dyn Messages,
    ) -> Result<Outcome, LogError> {
        let path = self.path;
        // One bit can make a chunk look like any other record: its CRC tells.
        if opcode != op::CHUNK
            && let Some(outcome) = self.disguised_chunk(offset, opcode, data, to)?
        {
            return Ok(outcome);
        }
        let damage = |why: String| Ok(Outcome::Damage(why));
        match opcode {
            // No MCAP record has opcode 0: zeros (a file padded or overwritten) or damage.
            0x00 => return damage("a record of opcode 0, which no MCAP record has".into()),
            // A data end record is its CRC alone: one of another length is damage, not the end.
            op::DATA_END if data.len() != 4 => {
                return damage(format!(
                    "a data end record of {} bytes, where it has 4",
                    data.len()
                ));
            }
            op::DATA_END => {}
            // A header is two strings and no more: one longer has a damaged length, which
            // may swallow the chunks after it.
            op::HEADER if header_length(data) != Some(data.len()) => {
                return damage(format!(
                    "a header record {} bytes long, where its strings take {}",
                    data.len(),
                    header_length(data).map_or_else(|| "more".to_string(), |n| n.to_string())
                ));
            }
            // A record whose length is not its chunk's (one bit in it can swallow the records
            // after it whole, or cut the chunk short): the chunk read by its own length, and
            // the records go on after it.
            op::CHUNK
                if let Some(says) = chunk_length(data).filter(|n| *n != data.len() as u64) =>
            {
                let Some(end) = self.chunk_by_its_length(offset, says, to)? else {
                    // Or the record's length is right and the header's count of its records
                    // is what is damaged.
                    if let Some(mended) = with_records_length_mended(data)
                        && !matches!(self.chunk(&mended, to)?, ChunkRead::Unreadable(_))
                    {
                        to.warn(format!(
                            "{}: the chunk at byte {offset} counts its records as {says} bytes where its record holds {} (that count is damaged): read by its record's length, whose CRC holds",
                            path.display(),
                            data.len()
                        ));
                        return Ok(Outcome::Read);
                    }
                    self.lost_chunks += 1;
                    let why = format!(
                        "its record is {} bytes long where its chunk says {says}, and the chunk does not read at either",
                        data.len()
                    );
                    self.channels
                        .lost(chunk_lost_at(path, offset, chunk_span(data), &why) + GOES_ON);
                    return damage("a chunk record's length is damaged".to_string());
                };
                to.warn(format!(
                    "{}: the chunk record at byte {offset} is {} bytes long where its chunk says {says} (its length is damaged): read by the chunk's own length, whose CRC holds, and the reading goes on after it",
                    path.display(),
                    data.len()
                ));
                return Ok(Outcome::RestartAt(end));
            }
            op::CHUNK => {
                // A message index after this chunk may point as far into it as it unpacks to.
                self.index_reach = le_u64(data, 16)
                    .filter(|n| *n <= 1 << 32)
                    .map_or(MAX_CHUNK_BYTES, |n| n.max(MAX_CHUNK_BYTES));
                match self.chunk(data, to)? {
                ChunkRead::Read => {}
                ChunkRead::Cut(kept) => {
                    self.lost_chunks += 1;
                    let span = chunk_span(data).unwrap_or((0, 0));
                    self.channels
                        .lost(chunk_cut_at(path, offset, span, kept) + GOES_ON);
                }
                // One bit can make a message index look like a chunk: then nothing is lost.
                ChunkRead::Unreadable(_) if is_message_index(data, MAX_CHUNK_BYTES) => {
                    to.warn(format!(
                        "{}: a record at byte {offset} marked as a chunk reads as a message index (its opcode is damaged): passed over, no message was in it",
                        path.display()
                    ));
                }
                ChunkRead::Unreadable(why) => {
                    self.lost_chunks += 1;
                    self.channels
                        .lost(chunk_lost_at(path, offset, chunk_span(data), &why) + GOES_ON);
                }
                }
            }
            // ... or a message: its entries' offsets are no text's bytes.
            op::MESSAGE if is_message_index(data, MAX_CHUNK_BYTES) => to.warn(format!(
                "{}: a record at byte {offset} marked as a message reads as a message index (its opcode is damaged): passed over, no message was in it",
                path.display()
            )),
            op::MESSAGE => {
                if self.channels.record(opcode, data, to)?.is_none() {
                    return damage("a message record too short to be one".to_string());
                }
            }
            _ => {
                let kind = match opcode {
                    op::HEADER
                    | op::SCHEMA
                    | op::CHANNEL
                    | op::MESSAGE_INDEX
                    | op::ATTACHMENT
                    | op::METADATA => "does not read as one",
                    0x01..=op::DATA_END => "is one only a summary holds",
                    _ => "is one MCAP does not define",
                };
                let reads = match opcode {
                    // The commonest record after messages: checked by its layout, not parsed.
                    op::MESSAGE_INDEX => is_message_index(data, self.index_reach),
                    _ => !matches!(
                        mcap::parse_record(opcode, data),
                        Ok(Record::Unknown { .. }) | Err(_)
                    ),
                };
                if kind == "does not read as one" && reads {
                    self.channels.record(opcode, data, to)?;
                } else {
                    // Its length may be damaged as well, and swallow chunks after it: the
                    // records go on at the next whole chunk after its start.
                    return damage(format!(
                        "a record marked as opcode {opcode:#04x}, {} bytes long, {kind}",
                        data.len()
                    ));
                }
            }
        }
        Ok(Outcome::Read)
    }

    /// Whether the record at byte `offset`, marked as `opcode`, is a chunk (whose CRC holds,
    /// at its record's length or its own fields'); if so its messages are handed on, with a
    /// warning, and what became of it. A chunk whose data are damaged too is said as lost.
    fn disguised_chunk(
        &mut self,
        offset: u64,
        opcode: u8,
        data: &[u8],
        to: &mut dyn Messages,
    ) -> Result<Option<Outcome>, LogError> {
        let path = self.path;
        let what = format!("a record at byte {offset} marked as opcode {opcode:#04x}");
        let header = match mcap::parse_record(op::CHUNK, data) {
            Ok(Record::Chunk { header, .. }) => Some(header),
            _ => None,
        };
        let Some(header) = header.filter(|h| h.uncompressed_crc != 0) else {
            // Its length may be damaged too: the chunk its own fields make, if any.
            let says = chunk_length(data).filter(|n| *n != data.len() as u64);
            if let Some(says) = says
                && let Some(end) = self.chunk_by_its_length(offset, says, to)?
            {
                to.warn(format!(
                    "{}: {what} holds a chunk whose CRC matches at the length its own fields give (its opcode and length are damaged): read as that chunk",
                    path.display()
                ));
                return Ok(Some(Outcome::RestartAt(end)));
            }
            return Ok(None);
        };
        match self.chunk(data, to)? {
            ChunkRead::Read => to.warn(format!(
                "{}: {what} holds a chunk whose CRC matches (its opcode is damaged): read as that chunk",
                path.display()
            )),
            ChunkRead::Cut(kept) => {
                self.lost_chunks += 1;
                let span = chunk_span(data).unwrap_or((0, 0));
                self.channels.lost(format!(
                    "{}: {what} holds a chunk (its opcode is damaged); {}",
                    path.display(),
                    chunk_cut_at(path, offset, span, kept) + GOES_ON
                ));
            }
            // A chunk by its header (a compression gradcal knows, its times in order), damaged
            // within as well: lost, and said as a chunk.
            ChunkRead::Unreadable(why)
                if ["", "zstd", "lz4"].contains(&header.compression.as_str())
                    && header.message_start_time <= header.message_end_time =>
            {
                self.lost_chunks += 1;
                let span = Some((header.message_start_time, header.message_end_time));
                let why = format!("its opcode is damaged, and {why}");
                self.channels
                    .lost(chunk_lost_at(path, offset, span, &why) + GOES_ON);
            }
            ChunkRead::Unreadable(_) => return Ok(None),
        }
        Ok(Some(Outcome::AsChunk))
    }

    /// The chunk record at byte `at`, `len` bytes long, past the longest record read: when its
    /// header's own sizes say a chunk of that length (it is whole, not a damaged length) and it
    /// ends within the file, it is left out, said, and its end returned.
    fn too_large_chunk(&mut self, at: u64, len: u64) -> Option<u64> {
        use std::os::unix::fs::FileExt;
        let end = at.checked_add(9)?.checked_add(len)?;
        if end > self.total {
            return None;
        }
        // Times, uncompressed size and CRC, the compression's name, the records' length.
        let mut head = [0u8; 64];
        let got = self.file.read_at(&mut head, at + 9).ok()?;
        let head = &head[..got];
        let (start, stop) = (le_u64(head, 0)?, le_u64(head, 8)?);
        let name_len = usize::try_from(le_u32(head, 28)?)
            .ok()
            .filter(|n| *n <= 16)?;
        let name = head.get(32..32 + name_len)?;
        let records = le_u64(head, 32 + name_len)?;
        let whole = (32 + name_len as u64 + 8).checked_add(records) == Some(len);
        if start > stop || !whole || ![&b""[..], b"zstd", b"lz4"].contains(&name) {
            return None;
        }
        self.lost_chunks += 1;
        // Its message index, after it, points as far into it as it unpacks to.
        self.index_reach = le_u64(head, 16)
            .filter(|n| *n <= 1 << 32)
            .map_or(MAX_CHUNK_BYTES, |n| n.max(MAX_CHUNK_BYTES));
        let why = format!(
            "it is {len} bytes long, {}",
            super::indexed::PAST_CHUNK_LIMIT
        );
        self.channels
            .lost(chunk_lost_at(self.path, at, Some((start, stop)), &why) + GOES_ON);
        Some(end)
    }

    /// The time span of the chunk record at byte `at`.
    fn span_at(&self, at: u64) -> Option<(u64, u64)> {
        use std::os::unix::fs::FileExt;
        let mut head = [0u8; 16];
        self.file.read_exact_at(&mut head, at + 9).ok()?;
        chunk_span(&head)
    }

    /// Where the record at byte `at` is a chunk whose own fields give a length its record
    /// does not: the chunk read by [`Self::chunk_by_its_length`], and the byte after it.
    fn chunk_here(&mut self, at: u64, to: &mut dyn Messages) -> Result<Option<u64>, LogError> {
        use std::os::unix::fs::FileExt;
        let mut head = [0u8; 9 + 4096];
        let n = usize::try_from(self.total.saturating_sub(at))
            .map_or(head.len(), |r| r.min(head.len()));
        if n < 9 || self.file.read_exact_at(&mut head[..n], at).is_err() || head[0] != op::CHUNK {
            return Ok(None);
        }
        let recorded = le_u64(&head, 1).expect("9 bytes");
        match chunk_length(&head[9..n]) {
            Some(says) if says != recorded => self.chunk_by_its_length(at, says, to),
            _ => Ok(None),
        }
    }

    /// The chunk at byte `offset` read with a body of `says` bytes (what its own fields say)
    /// when that fits the file and its CRC holds: its messages handed on, and the byte after
    /// it.
    fn chunk_by_its_length(
        &mut self,
        offset: u64,
        says: u64,
        to: &mut dyn Messages,
    ) -> Result<Option<u64>, LogError> {
        let Some(body) = self
            .body_at(offset, says)
            .filter(|b| chunk_crc(b).is_some())
        else {
            return Ok(None);
        };
        Ok(match self.chunk(&body, to)? {
            ChunkRead::Unreadable(_) => None,
            _ => Some(offset + 9 + says),
        })
    }

    /// The first byte from `from` on where a chunk whose CRC holds begins, searched as far as
    /// the longest record reaches (the damaged record was no longer, so the one after it
    /// begins within that).
    fn next_chunk(&mut self, from: u64) -> Option<u64> {
        use std::os::unix::fs::FileExt;
        let end = self
            .total
            .min(from.saturating_add(RECORD_LIMIT as u64 + (1 << 20)));
        let mut buf = vec![0u8; 1 << 20];
        let mut pos = from;
        while pos < end {
            let n = usize::try_from(end - pos).map_or(buf.len(), |r| r.min(buf.len()));
            self.file.read_exact_at(&mut buf[..n], pos).ok()?;
            for (i, _) in buf[..n]
                .iter()
                .enumerate()
                .filter(|(_, b)| **b == op::CHUNK)
            {
                let p = pos + i as u64;
                if self.chunk_at(p) {
                    return Some(p);
                }
            }
            pos += n as u64;
        }
        None
    }

    /// Whether a chunk record whose CRC holds begins at byte `p` of the file.
    fn chunk_at(&mut self, p: u64) -> bool {
        use std::os::unix::fs::FileExt;
        let mut head = [0u8; 9];
        if self.file.read_exact_at(&mut head, p).is_err() || head[0] != op::CHUNK {
            return false;
        }
        let len = le_u64(&head, 1).expect("9 bytes");
        // The smallest chunk: its header (8 + 8 + 8 + 4 + 4 + 8 bytes) and no records.
        if len < 40 {
            return false;
        }
        let Some(body) = self.body_at(p, len) else {
            return false;
        };
        chunk_crc(&body).is_some()
            && super::indexed::unpack_body(&body, &mut self.plain, &mut self.zstd).is_ok()
    }

    /// The `len` bytes after the opcode and length of the record at byte `p`, when they are
    /// within the file and no longer than any record.
    fn body_at(&self, p: u64, len: u64) -> Option<Vec<u8>> {
        use std::os::unix::fs::FileExt;
        let end = p.checked_add(9)?.checked_add(len)?;
        if end > self.total || len > RECORD_LIMIT as u64 {
            return None;
        }
        let mut body = vec![0u8; usize::try_from(len).ok()?];
        self.file.read_exact_at(&mut body, p + 9).ok()?;
        Some(body)
    }

    /// Unpacks the chunk whose record body is `data` and hands on its messages.
    fn chunk(&mut self, data: &[u8], to: &mut dyn Messages) -> Result<ChunkRead, LogError> {
        let records = match super::indexed::unpack_body(data, &mut self.plain, &mut self.zstd) {
            Ok(records) => records,
            Err(why) => return Ok(ChunkRead::Unreadable(why.0)),
        };
        let channels = &mut self.channels;
        let (mut refused, mut damaged, mut kept) = (None, false, 0u64);
        let framed = for_each_record(records, |op, body| match channels.record(op, body, to) {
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
        Ok(if damaged || framed.is_none() {
            ChunkRead::Cut(kept)
        } else {
            ChunkRead::Read
        })
    }
}

/// Whether `body` is laid out as a message index record's: a channel id (u16), then the byte
/// length (u32) of what follows, pairs of log_time and offset (u64 each).
/// `reach`: the largest offset believed, [`MAX_CHUNK_BYTES`] or the size of the chunk before
/// (one too large to be read has its message indexes all the same).
fn is_message_index(body: &[u8], reach: u64) -> bool {
    let laid_out = le_u32(body, 2).is_some_and(|n| n as usize == body.len() - 6 && n % 16 == 0);
    // Each offset is into a chunk of at most that many bytes: text's bytes (0x20 and up) make
    // no such number.
    laid_out
        && body[6..]
            .chunks_exact(16)
            .all(|e| le_u64(e, 8).is_some_and(|offset| offset <= reach))
}

/// The length of a chunk record's body by its own fields (its header, then its records), read
/// from the first bytes of `body`: every writer makes the record exactly that long. `None`
/// where the fields themselves do not hold (fewer bytes than they need to say it, or a
/// compression gradcal does not read).
fn chunk_length(body: &[u8]) -> Option<u64> {
    let at = records_count_at(body)?;
    // Only a compression gradcal reads: the other records' bytes seldom look so.
    let name = body.get(32..at)?;
    if !matches!(name, b"" | b"zstd" | b"lz4") {
        return None;
    }
    (at as u64 + 8).checked_add(le_u64(body, at)?)
}

/// Where a chunk record's body gives the count of its records bytes: after its three times,
/// CRC and compression name (a u32 length and its bytes).
fn records_count_at(body: &[u8]) -> Option<usize> {
    32usize.checked_add(le_u32(body, 28)? as usize)
}

/// The length of a header record's body by its fields: the profile and the library, each a
/// u32 length and its bytes.
fn header_length(body: &[u8]) -> Option<usize> {
    let library = 4usize.checked_add(le_u32(body, 0)? as usize)?;
    library
        .checked_add(4)?
        .checked_add(le_u32(body, library)? as usize)
}

/// A channel record's topic, encoding and schema, in words.
fn described(topic: &str, encoding: &str, schema: u16) -> String {
    format!("{topic:?} ({encoding:?}, schema {schema})")
}

/// A chunk's time span (log_time ns) when its header can still be read.
fn chunk_span(body: &[u8]) -> Option<(u64, u64)> {
    match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, .. }) => {
            Some((header.message_start_time, header.message_end_time))
        }
        // The first two fields, read as they stand (what follows them may be what is damaged).
        _ => Some((le_u64(body, 0)?, le_u64(body, 8)?)).filter(|(a, b)| a <= b),
    }
}

/// A chunk record's body with its header's count of records bytes set to what the record
/// holds; `None` where the header does not reach that far.
fn with_records_length_mended(body: &[u8]) -> Option<Vec<u8>> {
    let at = records_count_at(body)?;
    let records = body.len().checked_sub(at.checked_add(8)?)?;
    let mut mended = body.to_vec();
    mended[at..at + 8].copy_from_slice(&(records as u64).to_le_bytes());
    Some(mended)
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
    /// The log_time of the latest message handed on.
    last_ns: Option<u64>,
    /// Warnings of chunks lost, each with the latest message's time before it, said once the
    /// next message read shows where the loss ends (a chunk's own times may be damaged too).
    pending: Vec<(String, Option<u64>)>,
    /// Channels read without their schema, which no record before them described (the id,
    /// its topic and schema id).
    schemaless: std::collections::BTreeMap<u16, (String, u16)>,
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
            op::MESSAGE => {
                let Some((id, log_time, data)) = message_parts(body) else {
                    return Ok(None);
                };
                if self.contested.contains_key(&id) {
                    self.after_contest += 1;
                    return Ok(Some(false));
                }
                match self.known.get(id) {
                    Some(channel) => {
                        if !self.pending.is_empty() {
                            self.said_lost(Some(log_time), to);
                        }
                        to.message(&channel, log_time, data)?;
                        self.last_ns = self.last_ns.max(Some(log_time));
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
                    let (id, topic, schema) =
                        (channel.id, channel.topic.clone(), channel.schema_id);
                    match self.known.add_channel(channel.clone()) {
                        Err(mcap::McapError::ConflictingChannels(_)) => {
                            let first = self.known.get(id).map_or_else(String::new, |c| {
                                described(
                                    &c.topic,
                                    &c.message_encoding,
                                    c.schema.as_ref().map_or(0, |s| s.id),
                                )
                            });
                            let second = described(&topic, &channel.message_encoding, schema);
                            self.contested.entry(id).or_insert((first, second));
                        }
                        // gradcal reads its topics by SPEC.md, not by their schemas.
                        Err(mcap::McapError::UnknownSchema(..)) => {
                            let without = mcap::records::Channel {
                                schema_id: 0,
                                ..channel
                            };
                            if self.known.add_channel(without).is_ok() {
                                self.schemaless.insert(id, (topic, schema));
                            }
                        }
                        _ => {}
                    }
                }
            }
            _ => {}
        }
        Ok(Some(false))
    }

    /// A warning of a chunk lost, said with the times read around it.
    fn lost(&mut self, warning: String) {
        self.pending.push((warning, self.last_ns));
    }

    /// The warnings of chunks lost since the last message read, now that the next one (at
    /// `next_ns`, or none: the end) shows where the loss ends.
    fn said_lost(&mut self, next_ns: Option<u64>, to: &mut dyn Messages) {
        for (warning, before) in std::mem::take(&mut self.pending) {
            let s = |ns: u64| ns as f64 * 1e-9;
            let read = match (before, next_ns) {
                (Some(a), Some(b)) => {
                    format!(
                        "; no message between {:.3} and {:.3} s was read",
                        s(a),
                        s(b)
                    )
                }
                (Some(a), None) => format!("; no message after {:.3} s was read", s(a)),
                (None, Some(b)) => format!("; no message before {:.3} s was read", s(b)),
                (None, None) => String::new(),
            };
            to.warn(warning + &read);
        }
    }

    /// The warnings for the messages left out without a channel.
    fn warn(&mut self, path: &Path, lost_chunks: usize, to: &mut dyn Messages) {
        self.said_lost(None, to);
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
        for (id, (topic, schema)) in &self.schemaless {
            to.warn(format!(
                "{}: channel id {id} ({topic}) names schema {schema}, which no record before it describes: its messages are read without it (gradcal reads its topics by SPEC.md)",
                path.display(),
            ));
        }
        for (id, (first, second)) in &self.contested {
            to.warn(format!(
                "{}: channel id {id} is described twice, as {first} and as {second}: which is right is not known, so its messages after the second description were left out",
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
