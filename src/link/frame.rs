//! The serial frame codec of SPEC.md section 3, pure (no I/O): [`encode`] writes a frame, the
//! incremental [`Decoder`] takes bytes as they come, resynchronises on the sync word after
//! garbage, and counts what it had to throw away. No byte sequence makes it panic (property
//! tests below and in `tests/link.rs`).

use serde::Serialize;

/// The sync word that starts every frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// Frame type of a sample.
pub const TYPE_SAMPLE: u8 = 0x01;
/// Frame type of the instrument info (JSON).
pub const TYPE_INFO: u8 = 0x02;
/// Payload length of a sample frame.
pub const SAMPLE_LEN: usize = 94;
/// Frame type of a housekeeping record (each head's temperature, about once a second).
pub const TYPE_HOUSEKEEPING: u8 = 0x03;
/// Payload length of a housekeeping frame.
pub const HOUSEKEEPING_LEN: usize = 24;

/// Status bit: the attitude is valid.
pub const STATUS_ATTITUDE_VALID: u16 = 1;
/// Status bit: the position is valid.
pub const STATUS_POSITION_VALID: u16 = 2;
/// Status bit: a fluxgate is over range (logs carry the same bits).
pub use crate::log::STATUS_OVER_RANGE;

/// One sample frame's payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub seq: u32,
    pub t_us: u64,
    pub b_nt: [[f32; 3]; 4],
    pub attitude_deg: [f32; 3],
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f32,
    pub status: u16,
}

/// One housekeeping frame's payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Housekeeping {
    /// Instrument clock, microseconds (the samples' clock).
    pub t_us: u64,
    /// Each fluxgate head's temperature, degrees Celsius (NaN: no reading).
    pub temp_c: [f32; 4],
}

/// A decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Frame {
    Sample(Sample),
    /// The info frame's JSON text.
    Info(String),
    Housekeeping(Housekeeping),
}

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final xor.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn put_frame(kind: u8, payload: &[u8], out: &mut Vec<u8>) {
    let len = u8::try_from(payload.len()).expect("payloads of this protocol fit in 255 bytes");
    let start = out.len();
    out.extend_from_slice(&SYNC);
    out.push(kind);
    out.push(len);
    out.extend_from_slice(payload);
    let crc = crc16(&out[start + 2..]);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Why a frame cannot be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    #[error("info frame text is {0} bytes, at most 255 fit")]
    InfoTooLong(usize),
}

/// Appends the encoded frame to `out`. Info text longer than 255 bytes is an error.
pub fn encode(frame: &Frame, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    match frame {
        Frame::Sample(s) => {
            let mut p = Vec::with_capacity(SAMPLE_LEN);
            p.extend_from_slice(&s.seq.to_le_bytes());
            p.extend_from_slice(&s.t_us.to_le_bytes());
            for v in s.b_nt.as_flattened() {
                p.extend_from_slice(&v.to_le_bytes());
            }
            for v in &s.attitude_deg {
                p.extend_from_slice(&v.to_le_bytes());
            }
            p.extend_from_slice(&s.lat_deg.to_le_bytes());
            p.extend_from_slice(&s.lon_deg.to_le_bytes());
            p.extend_from_slice(&s.alt_m.to_le_bytes());
            p.extend_from_slice(&s.status.to_le_bytes());
            debug_assert_eq!(p.len(), SAMPLE_LEN);
            put_frame(TYPE_SAMPLE, &p, out);
        }
        Frame::Info(text) => {
            if text.len() > 255 {
                return Err(EncodeError::InfoTooLong(text.len()));
            }
            put_frame(TYPE_INFO, text.as_bytes(), out);
        }
        Frame::Housekeeping(h) => {
            let mut p = Vec::with_capacity(HOUSEKEEPING_LEN);
            p.extend_from_slice(&h.t_us.to_le_bytes());
            for v in &h.temp_c {
                p.extend_from_slice(&v.to_le_bytes());
            }
            debug_assert_eq!(p.len(), HOUSEKEEPING_LEN);
            put_frame(TYPE_HOUSEKEEPING, &p, out);
        }
    }
    Ok(())
}

fn parse_housekeeping(p: &[u8]) -> Housekeeping {
    let f32_at = |o: usize| f32::from_le_bytes(p[o..o + 4].try_into().expect("4 bytes"));
    Housekeeping {
        t_us: u64::from_le_bytes(p[0..8].try_into().expect("8 bytes")),
        temp_c: [f32_at(8), f32_at(12), f32_at(16), f32_at(20)],
    }
}

fn parse_sample(p: &[u8]) -> Sample {
    let f32_at = |o: usize| f32::from_le_bytes(p[o..o + 4].try_into().expect("4 bytes"));
    let f64_at = |o: usize| f64::from_le_bytes(p[o..o + 8].try_into().expect("8 bytes"));
    let mut b_nt = [[0.0; 3]; 4];
    for (i, v) in b_nt.as_flattened_mut().iter_mut().enumerate() {
        *v = f32_at(12 + 4 * i);
    }
    Sample {
        seq: u32::from_le_bytes(p[0..4].try_into().expect("4 bytes")),
        t_us: u64::from_le_bytes(p[4..12].try_into().expect("8 bytes")),
        b_nt,
        attitude_deg: [f32_at(60), f32_at(64), f32_at(68)],
        lat_deg: f64_at(72),
        lon_deg: f64_at(80),
        alt_m: f32_at(88),
        status: u16::from_le_bytes(p[92..94].try_into().expect("2 bytes")),
    }
}

/// What the decoder saw and threw away.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    pub bytes: u64,
    pub samples: u64,
    pub info_frames: u64,
    /// Housekeeping frames (the heads' temperatures).
    pub housekeeping_frames: u64,
    /// Frames whose CRC failed (dropped).
    pub crc_errors: u64,
    /// Sample or housekeeping frames with a length other than 94 or 24 (dropped).
    pub bad_lengths: u64,
    /// Frames of an unknown type with a good CRC (skipped).
    pub unknown_types: u64,
    /// Info frames whose text is not UTF-8 (dropped).
    pub bad_info: u64,
    /// Jumps in the sample sequence number.
    pub seq_gaps: u64,
    /// Samples missing in those jumps.
    pub missing_samples: u64,
    /// Samples that repeated the last sequence number (dropped).
    pub duplicates: u64,
    /// Bytes skipped while looking for a sync word.
    pub junk_bytes: u64,
}

/// The incremental decoder.
#[derive(Debug, Default, Clone)]
pub struct Decoder {
    buf: Vec<u8>,
    last_seq: Option<u32>,
    stats: LinkStats,
}

impl Decoder {
    /// A decoder with nothing seen yet.
    pub fn new() -> Decoder {
        Decoder::default()
    }

    /// What has been counted so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Drops a partial frame (after a reconnect its rest never comes); the sequence history is
    /// kept, so what was lost while the port was away counts as a gap.
    pub fn discard_partial(&mut self) {
        self.buf.clear();
    }

    /// Takes the next bytes and appends every complete frame to `out`.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        self.stats.bytes += bytes.len() as u64;
        self.buf.extend_from_slice(bytes);
        let mut p = 0;
        loop {
            // Find the sync word.
            let Some(offset) = self.buf[p..].windows(2).position(|w| w == SYNC) else {
                // Keep a trailing 0xA5: it may start a sync word.
                let keep = usize::from(self.buf.last() == Some(&SYNC[0]) && self.buf.len() > p);
                let skipped = self.buf.len() - p - keep;
                self.stats.junk_bytes += skipped as u64;
                p = self.buf.len() - keep;
                break;
            };
            self.stats.junk_bytes += offset as u64;
            p += offset;
            if self.buf.len() < p + 4 {
                break;
            }
            let kind = self.buf[p + 2];
            let len = usize::from(self.buf[p + 3]);
            if (kind == TYPE_SAMPLE && len != SAMPLE_LEN)
                || (kind == TYPE_HOUSEKEEPING && len != HOUSEKEEPING_LEN)
            {
                self.stats.bad_lengths += 1;
                p += 1;
                continue;
            }
            let need = 4 + len + 2;
            if self.buf.len() < p + need {
                break;
            }
            let body = &self.buf[p + 2..p + 4 + len];
            let crc = u16::from_le_bytes([self.buf[p + 4 + len], self.buf[p + 5 + len]]);
            if crc16(body) != crc {
                self.stats.crc_errors += 1;
                p += 1;
                continue;
            }
            let payload = &self.buf[p + 4..p + 4 + len];
            match kind {
                TYPE_SAMPLE => {
                    let s = parse_sample(payload);
                    if let Some(frame) = self.sequence(s) {
                        out.push(frame);
                    }
                }
                TYPE_HOUSEKEEPING => {
                    self.stats.housekeeping_frames += 1;
                    out.push(Frame::Housekeeping(parse_housekeeping(payload)));
                }
                TYPE_INFO => match std::str::from_utf8(payload) {
                    Ok(text) => {
                        self.stats.info_frames += 1;
                        out.push(Frame::Info(text.to_string()));
                    }
                    Err(_) => self.stats.bad_info += 1,
                },
                _ => self.stats.unknown_types += 1,
            }
            p += need;
        }
        self.buf.drain(..p);
    }

    /// Sequence bookkeeping of a good sample; `None` drops a repeat.
    fn sequence(&mut self, s: Sample) -> Option<Frame> {
        if let Some(last) = self.last_seq {
            let expected = last.wrapping_add(1);
            if s.seq == last {
                self.stats.duplicates += 1;
                return None;
            }
            if s.seq != expected {
                self.stats.seq_gaps += 1;
                let missing = s.seq.wrapping_sub(expected);
                // A jump backwards is a restart, not 4 billion missing samples.
                if missing < u32::MAX / 2 {
                    self.stats.missing_samples += u64::from(missing);
                }
            }
        }
        self.last_seq = Some(s.seq);
        self.stats.samples += 1;
        Some(Frame::Sample(s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample(seq: u32) -> Sample {
        Sample {
            seq,
            t_us: 1_000_000 + u64::from(seq) * 25_000,
            b_nt: [[seq as f32, -2.5, 51000.25]; 4],
            attitude_deg: [1.0, -2.0, 359.5],
            lat_deg: 48.7,
            lon_deg: 126.2,
            alt_m: 251.0,
            status: STATUS_ATTITUDE_VALID | STATUS_POSITION_VALID,
        }
    }

    fn stream(seqs: impl IntoIterator<Item = u32>) -> Vec<u8> {
        let mut out = Vec::new();
        encode(
            &Frame::Info(r#"{"serial":"GT-0042","rate_hz":40}"#.into()),
            &mut out,
        )
        .unwrap();
        for s in seqs {
            encode(&Frame::Sample(sample(s)), &mut out).unwrap();
        }
        out
    }

    #[test]
    fn housekeeping_round_trips_and_a_bad_length_is_counted() {
        let h = Housekeeping {
            t_us: 123_456_789,
            temp_c: [21.5, -3.25, f32::NAN, 40.0],
        };
        let mut bytes = Vec::new();
        encode(&Frame::Housekeeping(h), &mut bytes).unwrap();
        assert_eq!(bytes.len(), 4 + HOUSEKEEPING_LEN + 2);
        bytes.extend([0xA5, 0x5A, TYPE_HOUSEKEEPING, 20]); // too short for housekeeping
        bytes.extend(stream(0..2));
        let mut d = Decoder::new();
        let mut out = Vec::new();
        for c in bytes.chunks(5) {
            d.feed(c, &mut out);
        }
        let Frame::Housekeeping(got) = out[0] else {
            panic!("{out:?}")
        };
        assert_eq!(got.t_us, h.t_us);
        assert_eq!(got.temp_c[..2], h.temp_c[..2]);
        assert!(got.temp_c[2].is_nan());
        assert_eq!(d.stats().housekeeping_frames, 1);
        assert_eq!(d.stats().bad_lengths, 1);
        assert_eq!(d.stats().samples, 2);
    }

    #[test]
    fn crc_of_the_check_string_is_0x29b1() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn round_trips_in_any_split() {
        let bytes = stream(0..50);
        for chunk in [1, 2, 7, 96, 1000] {
            let mut d = Decoder::new();
            let mut out = Vec::new();
            for c in bytes.chunks(chunk) {
                d.feed(c, &mut out);
            }
            assert_eq!(out.len(), 51);
            assert_eq!(
                out[0],
                Frame::Info(r#"{"serial":"GT-0042","rate_hz":40}"#.into())
            );
            assert_eq!(out[7], Frame::Sample(sample(6)));
            assert_eq!(d.stats().samples, 50);
            assert_eq!(d.stats().junk_bytes, 0);
        }
    }

    #[test]
    fn resynchronises_after_junk_and_counts_what_it_drops() {
        let mut bytes = b"\xA5garbage\xA5\x5A\x01".to_vec();
        bytes.extend(stream(0..3));
        let mut bad = stream(3..4);
        let n = bad.len();
        bad[n - 10] ^= 0xFF; // CRC failure
        bytes.extend(&bad[34..]); // only the sample, not the info
        bytes.extend([0xA5, 0x5A, 0x01, 12]); // bad length
        bytes.extend([0xA5, 0x5A, 0x07, 1, 0x00]); // unknown type ...
        let crc = crc16(&[0x07, 1, 0x00]);
        bytes.extend(crc.to_le_bytes()); // ... with a good CRC
        bytes.extend(&stream(5..6)[34..]);
        bytes.extend(&stream(5..6)[34..]); // a repeat
        let mut d = Decoder::new();
        let mut out = Vec::new();
        d.feed(&bytes, &mut out);
        let seqs: Vec<u32> = out
            .iter()
            .filter_map(|f| match f {
                Frame::Sample(s) => Some(s.seq),
                _ => None,
            })
            .collect();
        assert_eq!(seqs, vec![0, 1, 2, 5]);
        let s = d.stats();
        assert_eq!(
            (s.crc_errors, s.bad_lengths, s.unknown_types),
            (1, 2, 1),
            "{s:?}"
        );
        assert_eq!(
            (s.seq_gaps, s.missing_samples, s.duplicates),
            (1, 2, 1),
            "{s:?}"
        );
        assert!(s.junk_bytes > 0);
    }

    proptest! {
        // A fixed seed: a CRC can pass by chance (2^-16), so the same cases run every time.
        #![proptest_config(ProptestConfig {
            cases: 512,
            rng_seed: proptest::test_runner::RngSeed::Fixed(2016),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn never_panics_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2000), split in 1usize..300) {
            let mut d = Decoder::new();
            let mut out = Vec::new();
            for c in bytes.chunks(split) {
                d.feed(c, &mut out);
            }
            prop_assert!(d.buf.len() < 262);
        }

        #[test]
        fn mutated_streams_lose_only_what_was_hit(flips in proptest::collection::vec((0usize..5000, any::<u8>()), 0..20)) {
            let mut bytes = stream(0..50);
            for (at, v) in &flips {
                let i = at % bytes.len();
                bytes[i] ^= v | 1;
            }
            let mut d = Decoder::new();
            let mut out = Vec::new();
            d.feed(&bytes, &mut out);
            // Every sample that comes out is one that went in, unchanged, in order.
            let mut last = None;
            for f in &out {
                if let Frame::Sample(s) = f {
                    prop_assert_eq!(*s, sample(s.seq));
                    prop_assert!(last.is_none_or(|l| s.seq > l));
                    last = Some(s.seq);
                }
            }
            prop_assert!(d.stats().samples + flips.len() as u64 >= 50);
        }
    }
}
