//! Hand-made MCAP files for the tests of bad input: any messages on any topics, in any order.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// Writes an MCAP of `(log_time_ns, topic, body)` messages.
pub fn timed_mcap(dir: &Path, name: &str, messages: &[(u64, &str, String)]) -> PathBuf {
    timed_mcap_in_chunks(dir, name, messages, mcap::WriteOptions::DEFAULT_CHUNK_SIZE)
}

/// [`timed_mcap`] with chunks of about `chunk_bytes` (uncompressed) each.
pub fn timed_mcap_in_chunks(
    dir: &Path,
    name: &str,
    messages: &[(u64, &str, String)],
    chunk_bytes: u64,
) -> PathBuf {
    let path = dir.join(name);
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(chunk_bytes))
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let mut channels = std::collections::HashMap::new();
    for (k, (t, topic, body)) in messages.iter().enumerate() {
        let id = *channels.entry(*topic).or_insert_with(|| {
            let schema = w.add_schema("x", "jsonschema", b"{}").unwrap();
            w.add_channel(schema, topic, "json", &Default::default())
                .unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: k as u32,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&header, body.as_bytes()).unwrap();
    }
    w.finish().unwrap();
    path
}

/// One fluxgate message, sequence `seq`, the first axis reading `v` (any JSON text).
pub fn flux(seq: usize, v: &str) -> (&'static str, String) {
    (
        "/gradiometer/fluxgates",
        format!(r#"{{"seq": {seq}, "b_nT": [[{v},2,3],[4,5,6],[7,8,9],[10,11,12]]}}"#),
    )
}

/// A copy of the MCAP file `from` at `to` without its summary (a recorder's that could not
/// write one, a writer that leaves it out): its data section as it was, then a footer that
/// points at no summary. Nothing in it counts the samples.
pub fn without_summary(from: &Path, to: &Path) {
    let bytes = std::fs::read(from).unwrap();
    // The footer: opcode, length 20, summary start, summary offset start, summary CRC; then
    // the magic.
    let footer = bytes.len() - 8 - 29;
    assert_eq!(bytes[footer], 0x02, "an MCAP file ends with its footer");
    let at = |k: usize| u64::from_le_bytes(bytes[k..k + 8].try_into().unwrap()) as usize;
    let summary_start = at(footer + 9);
    assert!(summary_start > 0, "{} has a summary", from.display());
    let mut out = bytes[..summary_start].to_vec();
    out.push(0x02);
    out.extend(20u64.to_le_bytes());
    out.extend([0u8; 20]);
    out.extend(b"\x89MCAP0\r\n");
    std::fs::write(to, out).unwrap();
}

/// A copy of the MCAP file `from` at `to` with chunks of about `chunk_bytes` (uncompressed),
/// and the messages on `late_topic` written `late_s` after their log time (a writer that
/// buffers a slow topic): the same messages on the same channels, laid out as another writer
/// would; each message's time `retime`d (another clock's start, the same in every layout).
pub fn rechunked(
    from: &Path,
    to: &Path,
    chunk_bytes: u64,
    (late_topic, late_s): (&str, f64),
    retime: &dyn Fn(u64) -> u64,
) {
    let bytes = std::fs::read(from).unwrap();
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(chunk_bytes))
        .create(std::io::BufWriter::new(std::fs::File::create(to).unwrap()))
        .unwrap();
    let mut channels = std::collections::HashMap::new();
    let mut late: std::collections::VecDeque<mcap::Message> = Default::default();
    let late_ns = (late_s * 1e9) as u64;
    let mut write = |w: &mut mcap::Writer<_>, message: &mcap::Message| {
        let c = &message.channel;
        let id = *channels.entry(c.id).or_insert_with(|| {
            let schema = c
                .schema
                .as_ref()
                .map_or(0, |s| w.add_schema(&s.name, &s.encoding, &s.data).unwrap());
            w.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                .unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: message.sequence,
            log_time: retime(message.log_time),
            publish_time: retime(message.publish_time),
        };
        w.write_to_known_channel(&header, &message.data).unwrap();
    };
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        while late
            .front()
            .is_some_and(|m| m.log_time + late_ns <= message.log_time)
        {
            write(&mut w, &late.pop_front().unwrap());
        }
        if message.channel.topic == late_topic {
            late.push_back(message);
        } else {
            write(&mut w, &message);
        }
    }
    for message in late {
        write(&mut w, &message);
    }
    w.finish().unwrap();
}
