//! Damaged files never panic the importer: random byte flips, insertions and cuts of a valid
//! MCAP and CSV log give either a log (with warnings) or an error naming the file.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[path = "support/memory.rs"]
mod memory;
use memory::peak_kb;
#[path = "support/mcap.rs"]
mod support_mcap;
#[path = "support/run.rs"]
mod support_run;

fn mutate(rng: &mut ChaCha8Rng, bytes: &[u8]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for _ in 0..rng.random_range(1..6) {
        if b.is_empty() {
            break;
        }
        let i = rng.random_range(0..b.len());
        match rng.random_range(0..4) {
            0 => b[i] = rng.random(),
            1 => b[i] ^= 1 << rng.random_range(0..8),
            2 => b.truncate(i),
            _ => {
                let junk: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random()).collect();
                b.splice(i..i, junk);
            }
        }
    }
    b
}

fn check_never_panics(original: &[u8], name: &str, rounds: usize) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let mut rng = ChaCha8Rng::seed_from_u64(2016);
    let (mut ok, mut err) = (0, 0);
    for _ in 0..rounds {
        std::fs::write(&path, mutate(&mut rng, original)).unwrap();
        match gradcal::log::import(&path) {
            Ok(log) => {
                assert_eq!(log.t_s.len(), log.b_nt.len());
                // Every sample a consumer may use is finite (gaps are out of the segments).
                assert!(
                    log.segments
                        .iter()
                        .flat_map(|s| s.clone())
                        .all(|i| { log.b_nt[i].as_flattened().iter().all(|v| v.is_finite()) })
                );
                ok += 1;
            }
            Err(e) => {
                assert!(e.to_string().contains(name), "{e}");
                err += 1;
            }
        }
    }
    println!("{name}: {ok} imported, {err} refused");
    assert!(ok > 0 && err > 0);
}

#[test]
fn damaged_mcap_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mcap");
    let mut s = gradcal::sim::Settings::new(gradcal::sim::Kind::Ground, 3);
    s.duration_s = 30.0;
    gradcal::sim::write(&s, &path).unwrap();
    check_never_panics(&std::fs::read(&path).unwrap(), "damaged.mcap", 300);
}

#[test]
fn damaged_csv_files_never_panic() {
    let text = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/python/python_written.csv"
    ))
    .unwrap();
    check_never_panics(&text[..20_000], "damaged.csv", 300);
}

#[test]
fn hostile_coefficient_files_are_refused_without_panic() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(["--batch", "--stage1-only", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success());
    let good = std::fs::read_to_string(&out).unwrap();
    let edits: [(&str, &str); 8] = [
        ("\"window\": 7", "\"window\": 1000000001"),
        ("\"window\": 7", "\"window\": -7"),
        ("\"polyorder\": 3", "\"polyorder\": 60"),
        ("\"polyorder\": 3", "\"polyorder\": 0"),
        ("\"sample_rate_hz\": ", "\"sample_rate_hz\": -"),
        ("\"baseline_m\": 0.1", "\"baseline_m\": 0"),
        ("\"scale\": 1.0", "\"scale\": 1e999"),
        (
            "\"format\": \"gradcal.coefficients\"",
            "\"format\": \"other\"",
        ),
    ];
    for (from, to) in edits {
        assert!(good.contains(from), "{from} not in the file");
        let bad = good.replacen(from, to, 1);
        match gradcal::coefficients::CoefficientFile::from_slice(bad.as_bytes(), "hostile.json") {
            Ok(file) => {
                // Whatever validates must also build a corrector.
                gradcal::coefficients::apply::Corrector::new(&file).expect("a valid file corrects");
            }
            Err(e) => assert!(e.to_string().contains("hostile.json"), "{e}"),
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        let bytes = mutate(&mut rng, good.as_bytes());
        if let Ok(file) = gradcal::coefficients::CoefficientFile::from_slice(&bytes, "m.json") {
            gradcal::coefficients::apply::Corrector::new(&file).expect("a valid file corrects");
        }
    }
}

/// The records of an MCAP file from `from`: `(offset, opcode, body offset, body length)`.
fn records(bytes: &[u8], from: usize, until_op: u8) -> Vec<(usize, u8, usize, usize)> {
    let mut out = Vec::new();
    let mut i = from;
    while i + 9 <= bytes.len() {
        let op = bytes[i];
        let len = u64::from_le_bytes(bytes[i + 1..i + 9].try_into().unwrap()) as usize;
        out.push((i, op, i + 9, len));
        if op == until_op {
            break;
        }
        i += 9 + len;
    }
    out
}

/// The chunk records of an MCAP file's data section, as [`records`] gives them.
fn chunks_of(bytes: &[u8]) -> Vec<(usize, u8, usize, usize)> {
    records(bytes, 8, 0x0F)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .collect()
}

/// One bit flipped in the compressed data of the chunk `c` (as [`records`] gives it): its CRC
/// no longer matches.
fn damage_data_of(bytes: &mut [u8], c: (usize, u8, usize, usize)) {
    bytes[c.2 + c.3 - 20] ^= 0x10;
}

/// A log's warnings of chunks left out.
fn left_out(log: &gradcal::log::Log) -> Vec<&String> {
    log.warnings
        .iter()
        .filter(|w| w.contains("left out"))
        .collect()
}

/// A four-minute simulated ground log (zstd chunks).
fn chunked_log(dir: &std::path::Path) -> Vec<u8> {
    let path = dir.join("ground.mcap");
    let mut s = gradcal::sim::Settings::new(gradcal::sim::Kind::Ground, 3);
    s.duration_s = 240.0;
    gradcal::sim::write(&s, &path).unwrap();
    std::fs::read(&path).unwrap()
}

fn summary_start(bytes: &[u8]) -> usize {
    let footer = bytes.len() - 8 - 29;
    assert_eq!(bytes[footer], 0x02, "the footer record");
    u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap()) as usize
}

/// Clears the footer's summary CRC, so a patched summary is read as it is.
fn without_summary_crc(bytes: &mut [u8]) {
    let footer = bytes.len() - 8 - 29;
    bytes[footer + 25..footer + 29].fill(0);
}

#[test]
fn counts_in_a_file_are_hints_and_bombs_are_refused_under_1_gb() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let path = dir.path().join("hostile.mcap");
    // Statistics claiming 2^61 messages on every channel.
    let mut bytes = good.clone();
    let stats = records(&bytes, summary_start(&bytes), 0x0E)
        .into_iter()
        .find(|r| r.1 == 0x0B)
        .expect("a statistics record");
    let body = stats.2;
    bytes[body..body + 8].copy_from_slice(&(1u64 << 61).to_le_bytes());
    // channel_message_counts: a u32 byte length, then (u16 id, u64 count) entries.
    let map = body + 8 + 2 + 4 * 4 + 16;
    let map_len = u32::from_le_bytes(bytes[map..map + 4].try_into().unwrap()) as usize;
    for e in (map + 4..map + 4 + map_len).step_by(10) {
        bytes[e + 2..e + 10].copy_from_slice(&(1u64 << 61).to_le_bytes());
    }
    without_summary_crc(&mut bytes);
    std::fs::write(&path, &bytes).unwrap();
    let log = gradcal::log::import(&path).expect("imports: the counts are only hints");
    assert_eq!(log.t_s.len(), 9600);
    // Chunks that claim 1 GiB uncompressed.
    let mut bytes = good.clone();
    let chunks: Vec<_> = records(&bytes, 8, 0x0F)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .collect();
    assert!(chunks.len() >= 4, "{} chunks", chunks.len());
    for c in &chunks[..2] {
        bytes[c.2 + 16..c.2 + 24].copy_from_slice(&(1u64 << 30).to_le_bytes());
    }
    std::fs::write(&path, &bytes).unwrap();
    let log = gradcal::log::import(&path).expect("the other chunks are kept");
    assert!(log.t_s.len() < 9600 && !log.t_s.is_empty());
    assert!(
        log.warnings
            .iter()
            .any(|w| w.contains("left out") && w.contains("no log compresses so well")),
        "{:?}",
        log.warnings
    );
    assert!(peak_kb() < 1_000_000, "peak {} kB", peak_kb());
}

/// A summary whose count of samples is wrong either way: the log is read in pieces, counting,
/// and thinned to the budget as its own samples need, with a warning (one that said 3,000 of
/// 2 M samples had the whole import take 1.1 GB).
#[test]
fn a_summary_that_miscounts_the_samples_costs_neither_the_budget_nor_the_thinning() {
    use gradcal::log::bounded::import_bounded;
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let path = dir.path().join("miscounted.mcap");
    let counted_as = |n: u64| {
        let mut bytes = good.clone();
        let stats = records(&bytes, summary_start(&bytes), 0x0E)
            .into_iter()
            .find(|r| r.1 == 0x0B)
            .expect("a statistics record");
        let map = stats.2 + 8 + 2 + 4 * 4 + 16;
        let map_len = u32::from_le_bytes(bytes[map..map + 4].try_into().unwrap()) as usize;
        for e in (map + 4..map + 4 + map_len).step_by(10) {
            bytes[e + 2..e + 10].copy_from_slice(&n.to_le_bytes());
        }
        without_summary_crc(&mut bytes);
        std::fs::write(&path, &bytes).unwrap();
    };
    let progress = gradcal::progress::Silent;
    for (said, one_in) in [(1_000, 4), (48_000, 3)] {
        counted_as(said);
        let (log, thinning) = import_bounded(&path, &progress, 4096).unwrap();
        let thinning = thinning.expect("thinned to the budget");
        assert_eq!(thinning.samples, 9600);
        assert!(log.t_s.len() <= 4096, "{said}: {}", log.t_s.len());
        // Undercounted: one in 1, 2, 4 as it goes; overcounted: read again at the fewest.
        assert_eq!(thinning.one_run_in, one_in, "{said}");
        let word = format!("its summary counts {said} fluxgate samples, 9600 were read");
        assert!(
            log.warnings.iter().any(|w| w.contains(&word)),
            "{said}: {:?}",
            log.warnings
        );
    }
}

#[test]
fn a_damaged_chunk_is_left_out_with_its_time_span_and_the_others_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let path = dir.path().join("flipped.mcap");
    let chunks = chunks_of(&good);
    // One bit flipped in the compressed data of chunk 1: its CRC no longer matches.
    let mut bytes = good.clone();
    let c = chunks[1];
    damage_data_of(&mut bytes, c);
    std::fs::write(&path, &bytes).unwrap();
    let log = gradcal::log::import(&path).expect("imports without the damaged chunk");
    let lost = left_out(&log);
    assert_eq!(lost.len(), 1, "{:?}", log.warnings);
    assert!(
        lost[0].contains(" s;") && lost[0].contains("-"),
        "{}",
        lost[0]
    );
    assert!(log.t_s.len() < 9600 && log.t_s.len() > 5000);
    // An unknown compression name in chunk 2: chunk 3 and the rest are kept.
    let mut bytes = good.clone();
    let c = chunks[2];
    let name = c.2 + 8 + 8 + 8 + 4 + 4;
    assert_eq!(&bytes[name..name + 4], b"zstd");
    bytes[name..name + 4].copy_from_slice(b"zzzz");
    std::fs::write(&path, &bytes).unwrap();
    let log = gradcal::log::import(&path).unwrap();
    assert!(
        log.warnings.iter().any(|w| w.contains("\"zzzz\"")),
        "{:?}",
        log.warnings
    );
    let last = *log.t_s.last().unwrap();
    let full = gradcal::log::import(&dir.path().join("ground.mcap")).unwrap();
    assert_eq!(
        last,
        *full.t_s.last().unwrap(),
        "the chunks after the bad one are kept"
    );
}

#[test]
fn a_recording_cut_short_keeps_the_chunks_after_a_damaged_one() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let chunks = chunks_of(&good);
    assert!(chunks.len() >= 6, "{} chunks", chunks.len());
    // Cut inside the last chunk: no summary, no footer, as a recorder that lost its power
    // leaves it; read by the sequential reader.
    let last = chunks[chunks.len() - 1];
    let mut cut = good[..last.2 + last.3 / 2].to_vec();
    let path = dir.path().join("cut.mcap");
    std::fs::write(&path, &cut).unwrap();
    let whole = gradcal::log::import(&path).expect("a cut recording keeps what it had");
    assert!(
        whole.warnings.iter().any(|w| w.contains("truncated")),
        "{:?}",
        whole.warnings
    );
    assert!(!whole.warnings.iter().any(|w| w.contains("left out")));
    // One bit flipped in the compressed data of chunk 2 as well: its CRC no longer matches.
    let c = chunks[2];
    damage_data_of(&mut cut, c);
    std::fs::write(&path, &cut).unwrap();
    let log = gradcal::log::import(&path).expect("the other chunks are kept");
    let lost = left_out(&log);
    assert_eq!(lost.len(), 1, "{:?}", log.warnings);
    assert!(lost[0].contains(&format!("at byte {}", c.0)), "{}", lost[0]);
    assert!(lost[0].contains(" s;"), "{}", lost[0]);
    // ... with the times read around it, which hold where the chunk's own may not.
    assert!(lost[0].contains("no message between"), "{}", lost[0]);
    assert!(log.warnings.iter().any(|w| w.contains("truncated")));
    // What is kept is the cut recording but one chunk's samples, up to its last sample.
    assert_eq!(
        log.t_s.last(),
        whole.t_s.last(),
        "the chunks after it are kept"
    );
    let lost_samples = whole.t_s.len() - log.t_s.len();
    assert!(
        lost_samples > 0 && lost_samples < whole.t_s.len() / (chunks.len() - 2),
        "{lost_samples} of {}",
        whole.t_s.len()
    );
    let kept: std::collections::HashSet<u64> = whole.t_s.iter().map(|t| t.to_bits()).collect();
    assert!(log.t_s.iter().all(|t| kept.contains(&t.to_bits())));
    // The channels are described once, in the first chunk: with it damaged, the error says
    // so rather than leave a log of nothing.
    let mut first = good[..last.2 + last.3 / 2].to_vec();
    let c = chunks[0];
    damage_data_of(&mut first, c);
    std::fs::write(&path, &first).unwrap();
    let e = gradcal::log::import(&path).unwrap_err().to_string();
    assert!(
        e.contains("1 chunk was left out") && e.contains("description of the channels"),
        "{e}"
    );
    // One bit in a chunk's opcode (a summary's opcode, or a message index's): its CRC says it
    // is the chunk, and it is read as one, with a word. One bit making a message index a
    // chunk costs nothing.
    // (The indexed reader, where the index says a chunk is, reads it as one all the same.)
    let all = records(&good, 8, 0x0F);
    let index = all.iter().find(|r| r.1 == 0x07).expect("message indexes");
    let data_end = all.last().unwrap().0;
    let chunk = chunks[2].0;
    let cases = [
        (chunk, 0x0E),
        (chunk, 0x07),
        (chunk, 0x05),
        (chunk, 0x0F),
        (chunk, 0x02),
        (index.0, 0x06),
        (index.0, 0x05),
        (index.0, 0x02),
    ];
    for (at, flipped) in cases {
        let mut bytes = good.clone();
        bytes[at] = flipped;
        std::fs::write(&path, &bytes).unwrap();
        let indexed = gradcal::log::import(&path).unwrap();
        assert_eq!(indexed.t_s.len(), 9600, "opcode {flipped:#04x} at {at}");
        bytes.truncate(data_end);
        std::fs::write(&path, &bytes).unwrap();
        let log = gradcal::log::import(&path).unwrap();
        assert_eq!(log.t_s.len(), 9600, "opcode {flipped:#04x} at {at}");
        assert!(
            log.warnings
                .iter()
                .any(|w| w.contains(&format!("at byte {at}")) && w.contains("opcode")),
            "{:?}",
            log.warnings
        );
    }
    // Zeros after the data (a file padded, or a sparse one): damage, said where it begins.
    let mut padded = good[..data_end].to_vec();
    padded.extend(std::iter::repeat_n(0u8, 1 << 20));
    std::fs::write(&path, &padded).unwrap();
    let log = gradcal::log::import(&path).unwrap();
    assert_eq!(log.t_s.len(), 9600);
    assert!(
        log.warnings
            .iter()
            .any(|w| w.contains(&format!("after {data_end} of")) && w.contains("opcode 0")),
        "{:?}",
        log.warnings
    );
    // The last chunk as the mcap crate's writer leaves it when killed: its length never
    // written.
    let mut unfinished = good[..last.2 + last.3 / 2].to_vec();
    unfinished[last.0 + 1..last.0 + 9].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&path, &unfinished).unwrap();
    let log = gradcal::log::import(&path).unwrap();
    assert_eq!(log.t_s, whole.t_s);
    assert!(
        log.warnings
            .iter()
            .any(|w| w.contains("a chunk its writer had not finished")),
        "{:?}",
        log.warnings
    );
}

#[test]
fn a_damaged_record_length_costs_at_most_its_own_record() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let all = records(&good, 8, 0x0F);
    let data_end = all.last().unwrap().0;
    let chunks: Vec<_> = all.iter().filter(|r| r.1 == 0x06).collect();
    let c = chunks[2];
    let path = dir.path().join("length.mcap");
    let whole = gradcal::log::import(&dir.path().join("ground.mcap")).unwrap();
    // No summary: the sequential reader, which follows the lengths. A length one short, one
    // long, long enough to swallow the next chunk, past the file's end or past any record's:
    // the chunk is read by its own fields' length (its CRC holds), and nothing is lost. With
    // its header's records length damaged as well, the chunk is lost and the walk goes on
    // from the next whole one.
    let past_end = (data_end - c.0) as i64;
    let cases = [
        (-1i64, false),
        (1, false),
        (100_000, false),
        (past_end, false),
        (1 << 40, false),
        (-1, true),
    ];
    for (delta, lost) in cases {
        let mut bytes = good[..data_end].to_vec();
        let len = (c.3 as i64 + delta) as u64;
        bytes[c.0 + 1..c.0 + 9].copy_from_slice(&len.to_le_bytes());
        if lost {
            // The records length, after the header's three times, CRC and compression name.
            let at = c.2 + 8 + 8 + 8 + 4 + 4 + 4;
            bytes[at + 2] ^= 0x01;
        }
        std::fs::write(&path, &bytes).unwrap();
        let log = gradcal::log::import(&path).unwrap();
        let said = log.warnings.join("\n");
        let word = if lost {
            "goes on from there"
        } else {
            "read by the chunk's own length"
        };
        assert!(said.contains(word), "{delta}: {said}");
        // Every chunk after it is read: the last sample is the file's.
        assert_eq!(log.t_s.last(), whole.t_s.last(), "{delta}: {said}");
        if lost {
            // Its own messages went with its length.
            assert!(
                log.t_s.len() < 9600 && log.t_s.len() > 9600 - 9600 / 4,
                "{delta}"
            );
        } else {
            assert_eq!(log.t_s.len(), 9600, "{delta}: {said}");
        }
    }
}

#[test]
fn damage_beside_a_chunk_costs_no_chunk_and_damage_in_one_is_said_with_its_times() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let all = records(&good, 8, 0x0F);
    let data_end = all.last().unwrap().0;
    let chunks = chunks_of(&good);
    let index = all.iter().find(|r| r.1 == 0x07).expect("message indexes");
    let path = dir.path().join("beside.mcap");
    let read = |bytes: &[u8]| {
        std::fs::write(&path, bytes).unwrap();
        let log = gradcal::log::import(&path).unwrap();
        let said = log.warnings.join("\n");
        (log.t_s.len(), said)
    };
    // A message index's length made 512 KiB longer: it would swallow the chunks after it.
    let mut bytes = good[..data_end].to_vec();
    bytes[index.0 + 3] ^= 0x08;
    let (n, said) = read(&bytes);
    assert!(n == 9600 && said.contains("damaged at byte"), "{n}: {said}");
    // The header's length made longer: it would swallow the first chunk, and with it every
    // channel's description.
    let mut bytes = good[..data_end].to_vec();
    bytes[10] ^= 0x01;
    let (n, said) = read(&bytes);
    assert!(n == 9600 && said.contains("a header record"), "{n}: {said}");
    // A chunk's count of its records bytes damaged, its record's length whole.
    let mut bytes = good[..data_end].to_vec();
    let count = chunks[2].2 + 8 + 8 + 8 + 4 + 4 + 4;
    bytes[count + 1] ^= 0x04;
    let (n, said) = read(&bytes);
    assert!(
        n == 9600 && said.contains("that count is damaged"),
        "{n}: {said}"
    );
    // A chunk with its opcode and its data damaged: lost, said as a chunk, with its times.
    let mut bytes = good[..data_end].to_vec();
    bytes[chunks[3].0] = 0x0E;
    damage_data_of(&mut bytes, chunks[3]);
    let (n, said) = read(&bytes);
    assert!(n < 9600 && n > 9600 - 9600 / 4, "{n}: {said}");
    assert!(
        said.contains("opcode is damaged") && said.contains(" s;"),
        "{said}"
    );
    // A summary without a CRC whose chunk index has lost its opcode: not trusted.
    let mut bytes = good.clone();
    without_summary_crc(&mut bytes);
    let chunk_index = records(&good, summary_start(&good), 0x02)
        .into_iter()
        .find(|r| r.1 == 0x08)
        .expect("chunk indexes");
    bytes[chunk_index.0] ^= 0x10;
    let (n, said) = read(&bytes);
    assert!(n == 9600 && !said.contains("left out"), "{n}: {said}");
}

#[test]
fn a_summary_without_a_crc_that_points_beside_a_chunk_is_not_trusted() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let mut bytes = good.clone();
    without_summary_crc(&mut bytes);
    // The third chunk index's chunk_start_offset, one byte on.
    let index = records(&good, summary_start(&good), 0x02)
        .into_iter()
        .filter(|r| r.1 == 0x08)
        .nth(2)
        .expect("chunk indexes");
    let at = index.2 + 16;
    let offset = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    bytes[at..at + 8].copy_from_slice(&(offset + 1).to_le_bytes());
    let path = dir.path().join("beside.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let log = gradcal::log::import(&path).unwrap();
    assert_eq!(log.t_s.len(), 9600, "{:?}", log.warnings);
    assert!(
        !log.warnings.iter().any(|w| w.contains("left out")),
        "{:?}",
        log.warnings
    );
}

/// The samples and warnings of `path` read in pieces of 1000 (the streaming reader: two
/// chunks in three inflated on a helper thread).
fn streamed(path: &std::path::Path) -> (Vec<u64>, Vec<String>) {
    use gradcal::log::stream::{Piece, Reading, stream};
    let mut t = Vec::new();
    let mut each = |p: Piece| {
        t.extend(p.log.t_s[p.own.clone()].iter().map(|v| v.to_bits()));
        Ok(())
    };
    let reading = Reading {
        piece: 1000,
        ..Reading::new(gradcal::log::glitch::CONTEXT)
    };
    let s = stream(path, &gradcal::progress::Silent, reading, &mut each).unwrap();
    (t, s.warnings)
}

#[test]
fn a_damaged_chunk_the_streaming_readers_helper_met_is_said_as_one_thread_says_it() {
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let chunks = chunks_of(&good);
    assert!(chunks.len() >= 6, "{} chunks", chunks.len());
    let path = dir.path().join("damaged.mcap");
    let whole_times = |p: &std::path::Path| -> Vec<u64> {
        let log = gradcal::log::import(p).unwrap();
        log.t_s.iter().map(|v| v.to_bits()).collect()
    };
    let (all, warnings) = streamed(&dir.path().join("ground.mcap"));
    assert_eq!(all, whole_times(&dir.path().join("ground.mcap")));
    assert!(
        !warnings.iter().any(|w| w.contains("left out")),
        "{warnings:?}"
    );
    // Chunks 1 and 2 are the helper's, 3 the reader's own: a CRC that fails and an unknown
    // compression, in each place.
    for k in [1, 2, 3] {
        let c = chunks[k];
        let mut flipped = good.clone();
        damage_data_of(&mut flipped, c);
        let mut unknown = good.clone();
        let name = c.2 + 8 + 8 + 8 + 4 + 4;
        unknown[name..name + 4].copy_from_slice(b"zzzz");
        for (bytes, says) in [(flipped, "left out"), (unknown, "\"zzzz\"")] {
            std::fs::write(&path, &bytes).unwrap();
            let (t, warnings) = streamed(&path);
            let lost: Vec<&String> = warnings.iter().filter(|w| w.contains(says)).collect();
            assert_eq!(lost.len(), 1, "chunk {k}: {warnings:?}");
            // The chunks around it are kept, in order, as the whole import keeps them.
            assert!(t.len() < all.len() && t.len() > all.len() / 2, "chunk {k}");
            assert_eq!(t, whole_times(&path), "chunk {k}");
            assert!(
                t.windows(2)
                    .all(|w| f64::from_bits(w[0]) < f64::from_bits(w[1]))
            );
        }
    }
}

/// A log streamed in pieces of 500 samples, nothing done with them.
fn streamed_in_pieces(
    path: &std::path::Path,
) -> Result<gradcal::log::stream::Streamed, gradcal::log::stream::Failed> {
    use gradcal::log::stream::{Reading, stream};
    let mut each = |_: gradcal::log::stream::Piece| Ok(());
    let reading = Reading {
        piece: 500,
        ..Reading::new(gradcal::log::glitch::CONTEXT)
    };
    stream(path, &gradcal::progress::Silent, reading, &mut each)
}

/// A consumer that stops mid-log (`apply` at a piece without temperatures, a full disk) still
/// learns what the reading had said until then: the damage that may be why.
#[test]
fn a_stream_that_stops_keeps_what_its_reading_had_said() {
    use gradcal::log::stream::{Reading, stream};
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = chunked_log(dir.path());
    let chunks = chunks_of(&bytes);
    damage_data_of(&mut bytes, chunks[1]);
    let path = dir.path().join("damaged.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let mut pieces = 0;
    let mut each = |_: gradcal::log::stream::Piece| {
        pieces += 1;
        if pieces == 3 {
            Err("the consumer stops".into())
        } else {
            Ok(())
        }
    };
    let reading = Reading {
        piece: 500,
        ..Reading::new(gradcal::log::glitch::CONTEXT)
    };
    let failed = stream(&path, &gradcal::progress::Silent, reading, &mut each).unwrap_err();
    assert_eq!(failed.to_string(), "the consumer stops");
    let lost: Vec<_> = failed
        .warnings
        .iter()
        .filter(|w| w.contains("left out"))
        .collect();
    assert_eq!(lost.len(), 1, "{:?}", failed.warnings);
    // The whole log says it the same way.
    let whole = gradcal::log::import(&path).unwrap();
    assert_eq!(left_out(&whole), lost);
}

/// A reading that fails before its next piece still says what it found since the last one: a
/// damaged chunk just before the time goes backwards.
#[test]
fn a_stream_that_fails_says_the_damage_it_read_just_before() {
    use gradcal::log::stream::{Reading, stream};
    let dir = tempfile::tempdir().unwrap();
    let good = chunked_log(dir.path());
    let chunks = chunks_of(&good);
    // Chunks 0-3 without the summary, chunk 2 damaged, then chunk 1 again.
    let mut bytes = good[..chunks[4].0].to_vec();
    damage_data_of(&mut bytes, chunks[2]);
    bytes.extend_from_slice(&good[chunks[1].0..chunks[1].2 + chunks[1].3]);
    let path = dir.path().join("backwards.mcap");
    std::fs::write(&path, &bytes).unwrap();
    let mut each = |_: gradcal::log::stream::Piece| Ok(());
    // One piece would be the whole log: none is cut before the failure.
    let reading = Reading::new(gradcal::log::glitch::CONTEXT);
    let failed = stream(&path, &gradcal::progress::Silent, reading, &mut each).unwrap_err();
    assert!(
        failed.to_string().contains("time goes backwards"),
        "{failed}"
    );
    assert!(
        failed.warnings.iter().any(|w| w.contains("left out")),
        "{:?}",
        failed.warnings
    );
}

/// Streamed, the log gives the whole import's error, or its samples (in time order) and
/// warnings.
fn said_as_the_whole_import_says_it(path: &std::path::Path, what: &str) {
    match (gradcal::log::import(path), streamed_in_pieces(path)) {
        (Err(whole), Err(pieces)) => assert_eq!(pieces.to_string(), whole.to_string(), "{what}"),
        (Ok(whole), Ok(pieces)) => {
            assert!(whole.t_s.windows(2).all(|w| w[0] < w[1]), "{what}");
            assert_eq!(pieces.samples, whole.t_s.len(), "{what}");
            assert_eq!(pieces.warnings, whole.warnings, "{what}");
        }
        (whole, pieces) => panic!(
            "{what}: the whole import {:?}, in pieces {:?}",
            whole.map(|l| l.warnings),
            pieces.map(|s| s.warnings)
        ),
    }
}

#[test]
fn a_bad_message_in_any_chunk_of_a_streamed_log_is_said_as_the_whole_import_says_it() {
    let dir = tempfile::tempdir().unwrap();
    // 3,000 samples at 40 Hz in chunks of about 4 kB: some 60 chunks, two in three of them
    // the streaming reader's helper's.
    let good: Vec<(u64, &str, String)> = (0..3000)
        .map(|k| {
            let (topic, body) = support_mcap::flux(k, "1000.5");
            (k as u64 * 25_000_000, topic, body)
        })
        .collect();
    let path = support_mcap::timed_mcap_in_chunks(dir.path(), "good.mcap", &good, 4096);
    let s = streamed_in_pieces(&path).unwrap();
    assert_eq!(s.samples, 3000);
    // Malformed JSON, a non-finite number and a message without its sequence number, each at
    // samples spread over three neighbouring chunks.
    for at in [1201, 1251, 1301, 1351] {
        for (what, body) in [
            ("malformed", support_mcap::flux(at, "1000.5,").1),
            ("non-finite", support_mcap::flux(at, "NaN").1),
            (
                "no seq",
                r#"{"b_nT": [[1000.5,2,3],[4,5,6],[7,8,9],[10,11,12]]}"#.to_string(),
            ),
        ] {
            let mut messages = good.clone();
            messages[at].2 = body;
            let path = support_mcap::timed_mcap_in_chunks(dir.path(), "bad.mcap", &messages, 4096);
            said_as_the_whole_import_says_it(&path, &format!("{what} at {at}"));
        }
    }
}

#[test]
fn a_helper_chunk_out_of_time_order_under_an_index_that_says_otherwise_is_read_as_one_thread_reads_it()
 {
    let dir = tempfile::tempdir().unwrap();
    let times = |shift: &dyn Fn(usize) -> u64| -> Vec<(u64, &str, String)> {
        (0..3000)
            .map(|k| {
                let (topic, body) = support_mcap::flux(k, "1000.5");
                (k as u64 * 25_000_000 - shift(k), topic, body)
            })
            .collect()
    };
    let good = support_mcap::timed_mcap_in_chunks(dir.path(), "good.mcap", &times(&|_| 0), 4096);
    let bytes = std::fs::read(&good).unwrap();
    // Each chunk's first and last message time, from its record: the same bodies make the
    // same chunks whatever their times.
    let chunks: Vec<(u64, u64)> = records(&bytes, 8, 0x0F)
        .into_iter()
        .filter(|r| r.1 == 0x06)
        .map(|r| {
            let at = |o: usize| u64::from_le_bytes(bytes[r.2 + o..r.2 + o + 8].try_into().unwrap());
            (at(0), at(8))
        })
        .collect();
    assert!(chunks.len() > 20, "{} chunks", chunks.len());
    // Chunks 10 and 11 are the helper's, 12 the reader's own: each one's messages moved to
    // before the chunk before's last, and the summary's chunk index made to say that they
    // still follow it (a writer that indexed the times it meant, not the ones it wrote).
    for k in [10, 11, 12] {
        let (first, _) = chunks[k];
        let back = 62_500_000;
        let late = |i: usize| {
            let t = i as u64 * 25_000_000;
            if t >= first && t <= chunks[k].1 {
                back
            } else {
                0
            }
        };
        let path =
            support_mcap::timed_mcap_in_chunks(dir.path(), "unordered.mcap", &times(&late), 4096);
        let mut bytes = std::fs::read(&path).unwrap();
        let index = records(&bytes, summary_start(&bytes), 0x0E)
            .into_iter()
            .filter(|r| r.1 == 0x08)
            .nth(k)
            .expect("the chunk's index");
        assert_eq!(
            u64::from_le_bytes(bytes[index.2..index.2 + 8].try_into().unwrap()),
            first - back,
            "chunk {k} is the one moved"
        );
        bytes[index.2..index.2 + 8].copy_from_slice(&chunks[k - 1].1.to_le_bytes());
        without_summary_crc(&mut bytes);
        std::fs::write(&path, &bytes).unwrap();
        said_as_the_whole_import_says_it(&path, &format!("chunk {k}"));
    }
}

/// Runs the binary and follows its peak resident memory (VmHWM, MiB) until it exits.
fn run_measuring_peak(dir: &std::path::Path, args: &[&str]) -> (std::process::Output, u64) {
    let mut peak = 0u64;
    let o = support_run::gradcal_within(dir, args, 120, |pid| {
        peak = peak.max(memory::peak_kb_of(pid));
    });
    (o, peak / 1024)
}

#[test]
fn one_huge_csv_line_is_refused_without_reading_it_into_memory() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A valid header and first row, then a 1.5 GB line (sparse: no disk is used). It took
    // 3.5 GB and ended with "0 fluxgate samples".
    let flux: Vec<String> = (0..4)
        .flat_map(|i| ["x", "y", "z"].map(|a| format!("b{i}{a}")))
        .collect();
    let head = format!("t_s,{}\n0.0,{}\n", flux.join(","), ["1.0"; 12].join(","));
    let path = d.join("huge.csv");
    std::fs::write(&path, &head).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(1_500_000_000)
        .unwrap();
    let c = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let (o, peak_mb) = run_measuring_peak(
        d,
        &[
            "--batch",
            "--flight",
            path.to_str().unwrap(),
            "--ground",
            c.join("ground.mcap").to_str().unwrap(),
            "--out",
            "c.json",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("line 3 is longer than 1 MiB"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    eprintln!("peak {peak_mb} MiB");
    assert!(peak_mb < 200, "{peak_mb} MiB");
}

#[test]
fn a_csv_log_with_cr_alone_ending_its_lines_reads_as_with_lf() {
    // Old Mac line ends: refused once as "first line longer than 64 KiB".
    let dir = tempfile::tempdir().unwrap();
    let csv =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/python/python_written.csv");
    let lf = std::fs::read(&csv).unwrap();
    let cr: Vec<u8> = lf
        .iter()
        .map(|&b| if b == b'\n' { b'\r' } else { b })
        .collect();
    let path = dir.path().join("cr.csv");
    std::fs::write(&path, cr).unwrap();
    let a = gradcal::log::import(&csv).unwrap();
    let b = gradcal::log::import(&path).expect("CR line ends read");
    assert_eq!(a.t_s, b.t_s);
    assert_eq!(a.b_nt, b.b_nt);
    assert_eq!(a.segments, b.segments);
}

#[test]
fn lengths_a_file_declares_never_size_a_buffer_over_1_gb() {
    use std::io::{Seek, SeekFrom, Write};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = chunked_log(d);
    let start = summary_start(&good);
    let hole: u64 = 2_100_000_000;
    // 1. An index declaring a 2 GB chunk in a 2.1 GB sparse file (a hole between the data and
    // the summary, the summary's offsets moved past it): it took 2 GB.
    let mut tail = good[start..].to_vec();
    let shift = |v: &mut [u8]| {
        let x = u64::from_le_bytes(v[..8].try_into().unwrap()) + hole;
        v[..8].copy_from_slice(&x.to_le_bytes());
    };
    let mut first_chunk_index = true;
    for (_, op, body, _) in records(&tail, 0, 0x02) {
        match op {
            // Summary offset: group_start after the opcode byte.
            0x0E => shift(&mut tail[body + 1..body + 9]),
            // Chunk index: message times, then chunk_start_offset, then chunk_length.
            0x08 if first_chunk_index => {
                tail[body + 24..body + 32].copy_from_slice(&2_000_000_000u64.to_le_bytes());
                first_chunk_index = false;
            }
            0x02 => {
                shift(&mut tail[body..body + 8]);
                shift(&mut tail[body + 8..body + 16]);
            }
            _ => {}
        }
    }
    assert!(!first_chunk_index, "a chunk index");
    // The summary's CRC made anew: a summary that holds together, which the indexed reader
    // trusts (one without a CRC has its chunks checked where it points first).
    let crc_at = tail.len() - 8 - 4;
    let crc = crc32fast::hash(&tail[..crc_at]);
    tail[crc_at..crc_at + 4].copy_from_slice(&crc.to_le_bytes());
    let path = d.join("declared.mcap");
    let mut f = std::fs::File::create(&path).unwrap();
    f.write_all(&good[..start]).unwrap();
    f.seek(SeekFrom::Start(start as u64 + hole)).unwrap();
    f.write_all(&tail).unwrap();
    drop(f);
    let (o, peak_mb) = run_measuring_peak(
        d,
        &[
            "--batch",
            "--stage1-only",
            "--flight",
            "declared.mcap",
            "--out",
            "x.json",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!("declared chunk: peak {peak_mb} MiB; {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(peak_mb < 300, "{peak_mb} MiB: {err}");
    assert!(
        err.contains("more than gradcal unpacks of one chunk"),
        "{err}"
    );
    std::fs::remove_file(&path).unwrap();
    // 2. A file without a summary whose data holds an unknown record declaring 1 GiB (sparse):
    // it was read whole and skipped without a word.
    let path = d.join("record.mcap");
    let mut f = std::fs::File::create(&path).unwrap();
    let data_end = records(&good, 8, 0x0F)
        .iter()
        .find(|r| r.1 == 0x0F)
        .map(|r| r.0)
        .unwrap();
    f.write_all(&good[..data_end]).unwrap();
    f.write_all(&[0x80]).unwrap();
    f.write_all(&(1u64 << 30).to_le_bytes()).unwrap();
    f.set_len(data_end as u64 + 9 + (1 << 30) + 64).unwrap();
    drop(f);
    let (o, peak_mb) = run_measuring_peak(
        d,
        &[
            "--batch",
            "--stage1-only",
            "--flight",
            "record.mcap",
            "--out",
            "y.json",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!("declared record: peak {peak_mb} MiB; {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(peak_mb < 300, "{peak_mb} MiB: {err}");
    assert!(err.contains("damaged or truncated"), "{err}");
}

#[test]
fn a_position_off_the_earth_is_left_out_with_a_warning() {
    // A latitude of 1e308 reached the report's track figure as -inf.
    let dir = tempfile::tempdir().unwrap();
    let csv =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/python/python_written.csv");
    let text = std::fs::read_to_string(csv).unwrap();
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let extra = match i {
            0 => "lat_deg,lon_deg,alt_m",
            5 => "1e308,8.5,1000",
            9 => "47.1,8.5,1e308",
            _ => "47.1,8.5,1000",
        };
        out += &format!("{line},{extra}\n");
    }
    let path = dir.path().join("odd.csv");
    std::fs::write(&path, out).unwrap();
    let log = gradcal::log::import(&path).unwrap();
    let position = log.position.expect("the other fixes are kept");
    assert!(
        position
            .iter()
            .all(|p| p[0] == 47.1 || (p[0] - 47.1).abs() < 1e-9)
    );
    assert!(position.iter().all(|p| (p[2] - 1000.0).abs() < 1e-9));
    assert!(
        log.warnings
            .iter()
            .any(|w| w.contains("2 position records off the Earth")),
        "{:?}",
        log.warnings
    );
}

#[path = "support/csv.rs"]
mod support_csv;

#[test]
fn one_reading_of_0_or_1e5_in_a_ground_log_is_a_gap_named_in_a_warning() {
    // Each made the ground stage refuse, "the instrument changed between the flight and the
    // ground" or "does not determine the scales": a wrong cause for one glitch.
    let dir = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let ground = gradcal::log::import(&root.join("fixtures/ground.mcap")).unwrap();
    let field = ground.site_total_field_nt.unwrap().to_string();
    let scales = |name: &str, glitch: Option<f64>| {
        let p = support_csv::log_as_csv(&ground, dir.path(), name, |i, b| {
            if let (Some(v), 3000) = (glitch, i) {
                b[1][2] = v;
            }
        });
        let out = dir.path().join(format!("{name}.json"));
        let o = support_run::gradcal(
            dir.path(),
            &[
                "--batch",
                "--flight",
                root.join("fixtures/flight.mcap").to_str().unwrap(),
                "--ground",
                p.to_str().unwrap(),
                "--total-field-nt",
                &field,
                "--out",
                out.to_str().unwrap(),
            ],
        );
        let stderr = support_run::stderr(&o);
        assert!(o.status.success(), "{name}: {stderr}");
        let file = gradcal::coefficients::CoefficientFile::read(&out).unwrap();
        let scales: Vec<f64> = gradcal::geometry::Component::ALL
            .iter()
            .map(|&c| file.components.get(c).scale)
            .collect();
        (scales, stderr)
    };
    let (clean, stderr) = scales("clean.csv", None);
    assert!(!stderr.contains("glitch"), "{stderr}");
    let t = ground.t_s[3000];
    for v in [0.0, 1e5] {
        let (glitched, stderr) = scales("glitch.csv", Some(v));
        let named = format!(
            "1 fluxgate sample holds a reading no fluxgate of the instrument can have given (a glitch: far from the other heads and from the samples around it), left out as gaps: fluxgate 1 z at t = {t:.3} s reads {v:.0} nT where about"
        );
        assert!(stderr.contains(&named), "{stderr}");
        // The stage then is as without it: the scales to far within their 0.07 % sigma.
        for (a, b) in clean.iter().zip(&glitched) {
            assert!((a / b - 1.0).abs() < 5e-5, "{clean:?} {glitched:?}");
        }
    }
    // A channel that glitches every other sample is a fault, and said to be one.
    let faulty = support_csv::log_as_csv(&ground, dir.path(), "faulty.csv", |i, b| {
        if i % 2 == 1 {
            b[2][0] = 0.0;
        }
    });
    let log = gradcal::log::import(&faulty).unwrap();
    let said = log.warnings.iter().find(|w| w.contains("glitch")).unwrap();
    assert!(
        said.contains("a fault rather than a glitch") && said.contains("most are fluxgate 2's"),
        "{said}"
    );
}

/// `bytes` letters that do not compress (a camera frame as far as zstd can tell).
fn camera_frame(bytes: usize, seed: u64) -> String {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..bytes)
        .map(|_| char::from(b'a' + rng.random_range(0..26u8)))
        .collect()
}

/// Fluxgate sample `k` at 40 Hz from 1 s, as a hand-made MCAP message.
fn sample(k: usize) -> (u64, &'static str, String) {
    let (topic, body) = support_mcap::flux(k, "1");
    (1_000_000_000 + 25_000_000 * k as u64, topic, body)
}

/// A valid file may hold a chunk larger than gradcal unpacks (a camera's frames written in one
/// chunk with the fluxgates'): it is left out, said as too large (not as damage, not as a file
/// that holds no fluxgates) with what to do, and the chunks after it are read where the summary
/// describes their channels (without one, the chunk left out held the description, and that is
/// said too).
#[test]
fn a_chunk_past_the_limit_is_said_as_too_large_and_the_others_are_read() {
    let dir = tempfile::tempdir().unwrap();
    // 65 MiB that do not compress: more than the 64 MiB gradcal unpacks of one chunk.
    let frame = camera_frame(65 << 20, 7);
    for fluxgates_after in [400usize, 0] {
        let mut messages: Vec<(u64, &str, String)> = (0..100).map(sample).collect();
        messages.push((3_500_000_000, "/camera/image", frame.clone()));
        messages.extend((100..100 + fluxgates_after).map(sample));
        let name = format!("camera-{fluxgates_after}.mcap");
        let path = support_mcap::timed_mcap_in_chunks(dir.path(), &name, &messages, 1 << 20);
        let bare = dir
            .path()
            .join(format!("camera-{fluxgates_after}-bare.mcap"));
        support_mcap::without_summary(&path, &bare);
        for file in [&path, &bare] {
            let said = |w: &str| {
                w.contains("more than gradcal unpacks of one chunk, 64 MiB")
                    && w.contains("write the log with smaller chunks")
                    && !w.contains("damaged")
            };
            match gradcal::log::import(file) {
                Ok(log) => {
                    assert!(fluxgates_after > 0 && file == &path, "{}", file.display());
                    assert_eq!(log.t_s.len(), fluxgates_after, "{}", file.display());
                    assert!(log.warnings.iter().any(|w| said(w)), "{:?}", log.warnings);
                }
                Err(e) => {
                    assert!(
                        fluxgates_after == 0 || file == &bare,
                        "{}: {e}",
                        file.display()
                    );
                    let e = e.to_string();
                    assert!(
                        said(&e) && e.contains("no messages on the required topic"),
                        "{e}"
                    );
                    if fluxgates_after > 0 {
                        assert!(e.contains("describe a channel once"), "{e}");
                    }
                }
            }
        }
    }
}

#[test]
fn the_message_index_after_a_too_large_chunk_is_not_taken_for_damage() {
    // Three camera frames of 34 MiB in one chunk: the last begins 68 MiB into it, past the
    // 64 MiB gradcal unpacks, and the chunk's message index after it points there: the
    // sequential reader (no summary) passes over the chunk and its index with no word of
    // damage.
    let dir = tempfile::tempdir().unwrap();
    let frame = camera_frame(34 << 20, 8);
    let mut messages: Vec<(u64, &str, String)> = Vec::new();
    for k in 0..3 {
        messages.push((900_000_000 + k, "/camera/image", frame.clone()));
    }
    messages.extend((0..400).map(sample));
    let path = support_mcap::timed_mcap_in_chunks(dir.path(), "frames.mcap", &messages, 70 << 20);
    let bare = dir.path().join("frames-bare.mcap");
    support_mcap::without_summary(&path, &bare);
    let log = gradcal::log::import(&path).unwrap();
    assert_eq!(log.t_s.len(), 400);
    let too_large = |w: &str| w.contains("more than gradcal unpacks of one chunk");
    assert!(
        log.warnings.iter().any(|w| too_large(w)),
        "{:?}",
        log.warnings
    );
    // Without the summary the fluxgates' channel is described in the chunk left out (the
    // writer described it there): refused for that, and not as damage.
    let e = gradcal::log::import(&bare).unwrap_err().to_string();
    assert!(
        too_large(&e) && e.contains("describe a channel once"),
        "{e}"
    );
    assert!(!e.contains("damaged"), "{e}");
}
