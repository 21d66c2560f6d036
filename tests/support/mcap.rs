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
