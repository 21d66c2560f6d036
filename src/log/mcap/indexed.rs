//! The indexed reader: an MCAP file's summary (its CRC checked) points at its chunks, which are
//! unpacked on two threads within bounds (64 MiB, 200x) and read in place; a damaged chunk is
//! left out with its time span and the rest kept.

use std::path::Path;

use super::super::{Log, LogError, TOPIC_FLUXGATES};
use super::Collector;

/// Whether the summary section matches the CRC in the footer (`None` when the writer left it
/// 0): a flipped bit in a channel record would otherwise file a topic's messages under another
/// name, and the indexed reader trusts the summary's channels. The outer `None`: no footer.
fn summary_crc_matches(file: &std::fs::File, len: u64) -> Option<Option<bool>> {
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
        return Some(None);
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
    Some(Some(hasher.finalize() == saved))
}

/// Reads the summary section, if the file has a complete one whose CRC matches, or none is
/// given (then the second value is false).
fn summary(file: &std::fs::File, len: u64) -> Option<(mcap::Summary, bool)> {
    use mcap::sans_io::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
    use std::os::unix::fs::FileExt;
    let verified = match summary_crc_matches(file, len)? {
        Some(false) => return None,
        Some(true) => true,
        None => false,
    };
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
    reader.finish().map(|s| (s, verified))
}

/// Whether the chunks the index names are the data section's chunks, each where and as long as
/// it says: checked when the summary has no CRC (a flipped bit in an offset would otherwise
/// leave out a whole chunk, one in a chunk index's opcode hide one, that the sequential reader
/// reads). The data section's records are walked by their headers alone (9 bytes each).
fn chunks_where_indexed(file: &std::fs::File, chunks: &[mcap::records::ChunkIndex]) -> bool {
    use std::os::unix::fs::FileExt;
    let len = match file.metadata() {
        Ok(m) => m.len(),
        Err(_) => return false,
    };
    let mut indexed = chunks
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length));
    let mut at = 8u64;
    loop {
        let mut head = [0u8; 9];
        if file.read_exact_at(&mut head, at).is_err() {
            return false;
        }
        let record = le_u64(&head, 1).and_then(|n| n.checked_add(9));
        let Some(end) = record.and_then(|r| at.checked_add(r)).filter(|e| *e <= len) else {
            return false;
        };
        match head[0] {
            0x06 if indexed.next() != Some((at, end - at)) => return false,
            // The data section's end: every chunk the index names was met.
            0x0F => return indexed.next().is_none(),
            0x00 => return false,
            _ => {}
        }
        at = end;
    }
}

/// Largest uncompressed chunk the indexed reader unpacks, bytes (a recorder's chunks are a
/// few hundred KiB): with two readers at once this keeps any file well under 1 GB.
pub(super) const MAX_CHUNK_BYTES: u64 = 64 << 20;

/// What is said of a chunk past [`MAX_CHUNK_BYTES`]: a valid file may hold one (a camera's
/// frames in one chunk with the fluxgates'), and the operator can write it otherwise.
pub(super) const PAST_CHUNK_LIMIT: &str = "more than gradcal unpacks of one chunk, 64 MiB (a recorder's chunks are a few hundred KiB: write the log with smaller chunks)";
/// Largest ratio of uncompressed to compressed size believed: JSON samples compress 5-20
/// times; a chunk that claims more is a decompression bomb.
const MAX_CHUNK_RATIO: u64 = 200;

/// Why one chunk was left out, and the time span it covered.
fn chunk_lost(path: &Path, index: &mcap::records::ChunkIndex, why: &str) -> String {
    let span = Some((index.message_start_time, index.message_end_time));
    chunk_lost_at(path, index.chunk_start_offset, span, why) + OTHERS_KEPT
}

/// What the indexed reader does after a chunk it could not read.
const OTHERS_KEPT: &str = "; the other chunks are kept";

/// Why the chunk at byte `offset` was left out, and the time span (log_time ns) it covered
/// when its header says.
pub(super) fn chunk_lost_at(
    path: &Path,
    offset: u64,
    span: Option<(u64, u64)>,
    why: &str,
) -> String {
    let messages = match span {
        Some((start, end)) => format!(
            "the messages of {:.3}-{:.3} s",
            start as f64 * 1e-9,
            end as f64 * 1e-9
        ),
        None => "its messages".to_string(),
    };
    format!(
        "{}: a chunk at byte {offset} ({why}) was left out with {messages}",
        path.display(),
    )
}

/// A chunk whose records end in damage after `kept` complete messages, which are kept.
pub(super) fn chunk_cut_at(path: &Path, offset: u64, span: (u64, u64), kept: u64) -> String {
    let plural = if kept == 1 { "" } else { "s" };
    if kept == 0 {
        return format!(
            "{}: a chunk at byte {offset} (messages of {:.3}-{:.3} s) is damaged before its first message: it was left out",
            path.display(),
            span.0 as f64 * 1e-9,
            span.1 as f64 * 1e-9
        );
    }
    format!(
        "{}: a chunk at byte {offset} (messages of {:.3}-{:.3} s) is damaged after its first {kept} message{plural}: those are kept, the rest of the chunk left out",
        path.display(),
        span.0 as f64 * 1e-9,
        span.1 as f64 * 1e-9
    )
}

/// Unpacks one chunk's records into `plain` (or borrows them when uncompressed); `Err` says why
/// the chunk cannot be read (damage, a bomb, an unknown compression).
fn unpack<'a>(
    buf: &'a [u8],
    plain: &'a mut Vec<u8>,
    zstd: &mut zstd::bulk::Decompressor<'static>,
) -> Result<&'a [u8], crate::error::Invalid> {
    if buf.len() < 9 {
        return Err("not a chunk record".into());
    }
    // Where the index points, a record whose opcode alone is not a chunk's is still read as
    // one if its CRC says its records are whole (one bit flipped in the opcode loses nothing).
    if buf[0] != 0x06 && chunk_crc(&buf[9..]).is_none() {
        return Err("not a chunk record".into());
    }
    unpack_body(&buf[9..], plain, zstd)
}

/// [`unpack`] for a chunk record's body (what follows its opcode and length).
pub(super) fn unpack_body<'a>(
    body: &'a [u8],
    plain: &'a mut Vec<u8>,
    zstd: &mut zstd::bulk::Decompressor<'static>,
) -> Result<&'a [u8], crate::error::Invalid> {
    let (header, data) = match mcap::parse_record(0x06, body) {
        Ok(mcap::records::Record::Chunk { header, data }) => (header, data),
        _ => return Err("a damaged chunk header".into()),
    };
    let limit = MAX_CHUNK_BYTES.min(
        (data.len() as u64)
            .saturating_mul(MAX_CHUNK_RATIO)
            .max(1 << 20),
    );
    if header.uncompressed_size > limit {
        let (claims, from) = (header.uncompressed_size, data.len());
        // A bomb or a damaged size first: a large chunk that compresses as logs do is valid.
        let bomb = claims > (from as u64).saturating_mul(MAX_CHUNK_RATIO).max(1 << 20);
        return Err(if bomb {
            format!(
                "it claims {claims} bytes uncompressed from {from}, more than {MAX_CHUNK_RATIO} times: no log compresses so well"
            )
        } else {
            format!("it claims {claims} bytes uncompressed from {from}, {PAST_CHUNK_LIMIT}")
        }
        .into());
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
        other => {
            return Err(format!("compression {other:?}, which gradcal cannot read").into());
        }
    };
    if records.len() as u64 != header.uncompressed_size {
        // (lz4 is read to one byte past the size it claims, so more is said as more.)
        let (got, says) = (records.len() as u64, header.uncompressed_size);
        return Err(if got > says {
            format!("more bytes uncompressed than the {says} it says")
        } else {
            format!("{got} bytes uncompressed where it says {says}")
        }
        .into());
    }
    if header.uncompressed_crc != 0 && crc32fast::hash(records) != header.uncompressed_crc {
        return Err("its CRC does not match: damaged".into());
    }
    Ok(records)
}

/// The buffers a chunk is read and inflated in, kept from chunk to chunk.
struct ChunkBuffers {
    buf: Vec<u8>,
    plain: Vec<u8>,
    zstd: zstd::bulk::Decompressor<'static>,
}

impl ChunkBuffers {
    fn new() -> Option<ChunkBuffers> {
        Some(ChunkBuffers {
            buf: Vec::new(),
            plain: Vec::new(),
            zstd: zstd::bulk::Decompressor::new().ok()?,
        })
    }
}

/// What became of one chunk.
enum Chunk {
    /// Its messages are in the collector.
    Read(u64),
    /// Left out, with the warning that says so.
    Lost(String),
    /// Its records end in damage after the messages now in the collector.
    Damaged(u64),
    /// A message the collector refused (the sequential reader says why in its own words).
    Refused(LogError),
}

/// Reads the chunk `index` points to into `collector`; `None` when the file cannot be read
/// there.
fn read_chunk(
    path: &Path,
    file: &std::fs::File,
    summary: &mcap::Summary,
    index: &mcap::records::ChunkIndex,
    bufs: &mut ChunkBuffers,
    collector: &mut Collector,
) -> Option<Chunk> {
    use std::os::unix::fs::FileExt;
    if index.chunk_length > MAX_CHUNK_BYTES + 4096 {
        let why = format!(
            "it is {} bytes long, {PAST_CHUNK_LIMIT}",
            index.chunk_length
        );
        return Some(Chunk::Lost(chunk_lost(path, index, &why)));
    }
    bufs.buf
        .resize(usize::try_from(index.chunk_length).ok()?, 0);
    file.read_exact_at(&mut bufs.buf, index.chunk_start_offset)
        .ok()?;
    let records = match unpack(&bufs.buf, &mut bufs.plain, &mut bufs.zstd) {
        Ok(records) => records,
        Err(why) => return Some(Chunk::Lost(chunk_lost(path, index, &why.0))),
    };
    let (mut messages, mut refused) = (0u64, None);
    let complete = for_each_message(records, |channel_id, log_time, data| {
        let Some(channel) = summary.channels.get(&channel_id) else {
            refused = Some(LogError::invalid(
                path,
                format!("a message on channel {channel_id}, which the file does not describe"),
            ));
            return false;
        };
        match collector.message(channel, log_time, data) {
            Ok(()) => {
                messages += 1;
                true
            }
            Err(e) => {
                refused = Some(e);
                false
            }
        }
    });
    Some(match (refused, complete) {
        (Some(e), _) => Chunk::Refused(e),
        (None, Some(())) => Chunk::Read(messages),
        (None, None) => Chunk::Damaged(messages),
    })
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
    let mut collector = Collector::new(path);
    if let Some(n) = reserve {
        collector.raw.t_s.reserve_exact(n);
        collector.raw.b_nt.reserve_exact(n);
        if let Some(seq) = collector.raw.seq.as_mut() {
            seq.reserve_exact(n);
        }
    }
    let mut bufs = ChunkBuffers::new()?;
    let (mut messages, mut lost) = (0u64, 0usize);
    let len = file.metadata().ok()?.len();
    for index in chunks {
        if index.chunk_start_offset.checked_add(index.chunk_length)? > len {
            return None;
        }
        match read_chunk(path, file, summary, index, &mut bufs, &mut collector)? {
            Chunk::Read(n) => messages += n,
            Chunk::Lost(warning) => {
                lost += 1;
                collector.raw.warnings.push(warning);
            }
            Chunk::Damaged(_) | Chunk::Refused(_) => return None,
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
    let mut damaged = false;
    for_each_record(records, |op, body| {
        if op != mcap::records::op::MESSAGE {
            return true;
        }
        match message_parts(body) {
            Some((channel_id, log_time, data)) => each(channel_id, log_time, data),
            None => {
                damaged = true;
                false
            }
        }
    })
    .filter(|_| !damaged)
}

/// A message record's channel id, log_time and data.
pub(super) fn message_parts(body: &[u8]) -> Option<(u16, u64, &[u8])> {
    let channel_id = u16::from_le_bytes(body.get(0..2)?.try_into().ok()?);
    Some((channel_id, le_u64(body, 6)?, body.get(22..)?))
}

/// The little-endian u32 at byte `i` of `b`, if `b` reaches that far.
pub(super) fn le_u32(b: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        b.get(i..i.checked_add(4)?)?.try_into().ok()?,
    ))
}

/// The little-endian u64 at byte `i` of `b`, if `b` reaches that far.
pub(super) fn le_u64(b: &[u8], i: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        b.get(i..i.checked_add(8)?)?.try_into().ok()?,
    ))
}

/// The CRC of the records of the chunk whose record body is `body`, when its header reads and
/// gives one (0: none given).
pub(super) fn chunk_crc(body: &[u8]) -> Option<u32> {
    match mcap::parse_record(0x06, body) {
        Ok(mcap::records::Record::Chunk { header, .. }) => {
            Some(header.uncompressed_crc).filter(|c| *c != 0)
        }
        _ => None,
    }
}

/// Calls `each(opcode, body)` for the records of an uncompressed chunk, in order, until it
/// returns false; `None` when the records end in damage.
pub(super) fn for_each_record<'a>(
    records: &'a [u8],
    mut each: impl FnMut(u8, &'a [u8]) -> bool,
) -> Option<()> {
    let mut i = 0;
    while i < records.len() {
        let op = *records.get(i)?;
        let len = u64::from_le_bytes(records.get(i + 1..i + 9)?.try_into().ok()?);
        let start = i + 9;
        let end = start.checked_add(usize::try_from(len).ok()?)?;
        let body = records.get(start..end)?;
        if !each(op, body) {
            return Some(());
        }
        i = end;
    }
    Some(())
}

/// A complete, indexed file: its summary, the number of messages it counts and its chunks in
/// file order; `None` when it has no summary (or no chunk) to trust.
struct Indexed {
    file: std::fs::File,
    len: u64,
    summary: mcap::Summary,
    /// Whether the summary's CRC was given (and matched).
    verified: bool,
    expected: u64,
    chunks: Vec<mcap::records::ChunkIndex>,
}

impl Indexed {
    fn open(path: &Path) -> Option<Indexed> {
        let file = std::fs::File::open(path).ok()?;
        let len = file.metadata().ok()?.len();
        let (mut summary, verified) = summary(&file, len)?;
        let expected = summary.stats.as_ref()?.message_count;
        // The chunks' index is the summary's largest part (a few hundred bytes a chunk): taken,
        // not copied.
        let mut chunks = std::mem::take(&mut summary.chunk_indexes);
        chunks.sort_by_key(|c| c.chunk_start_offset);
        if chunks.is_empty() || !(verified || chunks_where_indexed(&file, &chunks)) {
            return None;
        }
        Some(Indexed {
            file,
            len,
            summary,
            verified,
            expected,
            chunks,
        })
    }
}

/// The fluxgate messages the summary counts.
fn fluxgate_messages(summary: &mcap::Summary) -> Option<u64> {
    let stats = summary.stats.as_ref()?;
    Some(
        summary
            .channels
            .iter()
            .filter(|(_, c)| c.topic == TOPIC_FLUXGATES)
            .filter_map(|(id, _)| stats.channel_message_counts.get(id))
            .sum(),
    )
}

/// The fluxgate samples a complete, indexed file's summary counts, without reading its chunks;
/// `None` without one to trust. A count from the file, so a hint.
pub(crate) fn counted_samples(path: &Path) -> Option<u64> {
    fluxgate_messages(&Indexed::open(path)?.summary)
}

/// The parallel reader for complete, indexed files; `None` sends the file to the sequential
/// reader (no summary, messages outside chunks, or anything it would have to report).
pub(super) fn read_indexed(
    path: &Path,
    progress: &dyn crate::progress::Progress,
) -> Option<Result<Log, LogError>> {
    let Indexed {
        file,
        len,
        summary,
        expected,
        chunks,
        ..
    } = Indexed::open(path)?;
    progress.phase(&format!("reading {}", path.display()), len);
    let mid = chunks.len() / 2;
    // Room for every fluxgate sample in the first half's vectors, so joining does not copy.
    let fluxgate_count = fluxgate_messages(&summary)?;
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
    let mut collector = a.0;
    collector.append(b.0)?;
    Some(collector.finish())
}

/// The streaming reader's own thread inflates and parses one chunk in this many, and cuts the
/// pieces (about as much work as a third of the decoding); its helper thread the others.
const OWN_CHUNK_IN: usize = 3;

/// The indexed reader for [`super::read_streaming`]: the chunks of a complete, indexed file in
/// order, each decoded straight into the streams the cutter takes pieces from (a few chunks at
/// a time in memory: the one read here, and the helper's, [`OWN_CHUNK_IN`]). `None` sends the
/// file to the sequential reader, and is decided before the
/// first piece: no summary, a chunk beyond the file's end, or chunks whose times overlap (the
/// sequential reader checks the order message by message).
pub(super) fn read_indexed_streaming(
    path: &Path,
    progress: &dyn crate::progress::Progress,
    cutter: &mut super::Cutter,
) -> Option<Result<super::RawStreams, LogError>> {
    let Indexed {
        file,
        len,
        summary,
        verified,
        expected,
        chunks,
    } = Indexed::open(path)?;
    // A summary without its channels: the sequential reader finds them in the data.
    if summary.channels.is_empty() {
        return None;
    }
    let in_file = chunks.iter().all(|c| {
        c.chunk_start_offset
            .checked_add(c.chunk_length)
            .is_some_and(|e| e <= len)
    });
    let in_order = chunks
        .windows(2)
        .all(|w| w[1].message_start_time >= w[0].message_end_time);
    if !in_file || !in_order {
        return None;
    }
    progress.phase(&format!("reading {}", path.display()), len);
    let mut collector = Collector::streaming(path, cutter);
    let mut bufs = ChunkBuffers::new()?;
    let (mut messages, mut lost, mut done) = (0u64, 0usize, 0u64);
    // What became of a chunk read into `collector`, said there; `Err` to stop.
    let mut handle = |read: Option<Chunk>,
                      index: &mcap::records::ChunkIndex,
                      collector: &mut Collector|
     -> Result<(), LogError> {
        match read {
            Some(Chunk::Read(n)) => messages += n,
            Some(Chunk::Lost(warning)) => {
                lost += 1;
                collector.raw.warnings.push(warning);
            }
            Some(Chunk::Damaged(n)) => {
                messages += n;
                lost += 1;
                let span = (index.message_start_time, index.message_end_time);
                let warning = chunk_cut_at(path, index.chunk_start_offset, span, n) + OTHERS_KEPT;
                collector.raw.warnings.push(warning);
            }
            Some(Chunk::Refused(e)) => return Err(e),
            None => {
                return Err(LogError::invalid(
                    path,
                    format!("cannot read the chunk at byte {}", index.chunk_start_offset),
                ));
            }
        }
        Ok(())
    };
    // Two chunks in three are inflated and parsed on a helper thread, a round ahead, each into
    // a collector of its own, which joins this one's after the chunk before is offered: the
    // cutter sees the same streams after every chunk as from one thread. A chunk the helper
    // could not read cleanly (lost, damaged, refused, a sample without a sequence number, or
    // messages before the chunk before's end) is read again here, so that whatever it says is
    // said as one thread says it.
    let read = std::thread::scope(|scope| -> Result<(), LogError> {
        let (jobs, for_helper) = std::sync::mpsc::channel::<usize>();
        let (helper_done, done_by_helper) = std::sync::mpsc::channel();
        let chunks = &chunks;
        let (file, summary) = (&file, &summary);
        let empty = collector.empty_like();
        let helper = std::thread::Builder::new()
            .name("mcap-chunks".into())
            .spawn_scoped(scope, move || {
                let Some(mut bufs) = ChunkBuffers::new() else {
                    return;
                };
                for i in for_helper {
                    let mut c = empty.empty_like();
                    let read = read_chunk(path, file, summary, &chunks[i], &mut bufs, &mut c);
                    let clean = matches!(read, Some(Chunk::Read(_))) && !c.seq_missing;
                    if helper_done.send((i, c, clean.then_some(read))).is_err() {
                        return;
                    }
                }
            });
        let helper_up = helper.is_ok();
        // Whether the helper was asked for each chunk, asked for up to a round ahead.
        let mut asked = vec![false; chunks.len()];
        let mut next_ask = 0;
        for i in 0..chunks.len() {
            while next_ask < chunks.len() && next_ask <= i + OWN_CHUNK_IN {
                if !next_ask.is_multiple_of(OWN_CHUNK_IN) {
                    asked[next_ask] = helper_up && jobs.send(next_ask).is_ok();
                }
                next_ask += 1;
            }
            let index = &chunks[i];
            done += index.chunk_length;
            let theirs = if asked[i] {
                done_by_helper.recv().ok()
            } else {
                None
            };
            match theirs {
                Some((at, c, Some(read))) if at == i && collector.joins(&c) => {
                    collector.append(c).expect("checked that they join");
                    handle(read, index, &mut collector)?;
                }
                _ => {
                    let read = read_chunk(path, file, summary, index, &mut bufs, &mut collector);
                    handle(read, index, &mut collector)?;
                }
            }
            progress.advance(done);
            cutter.offer(&mut collector.raw)?;
        }
        drop(jobs);
        Ok(())
    });
    if let Err(e) = read {
        // What the reading had said since the last piece may be why.
        cutter.pending(std::mem::take(&mut collector.raw.warnings));
        return Some(Err(e));
    }
    if lost == 0 && messages < expected {
        let outside = expected - messages;
        collector.raw.warnings.push(if verified {
            format!(
                "{}: {outside} of the {expected} messages its summary counts are outside its chunks and were not read",
                path.display(),
            )
        } else {
            format!(
                "{}: its summary (which has no CRC) counts {expected} messages, its chunks hold {messages}: the count is damaged, or {outside} messages are outside the chunks and were not read",
                path.display(),
            )
        });
    }
    progress.advance(len);
    Some(collector.finish_raw())
}
