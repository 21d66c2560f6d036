//! A fast path for the three fixed message shapes of SPEC.md section 2.1: the flat JSON
//! objects of fluxgates, attitude and position, keys in any order. It accepts a subset of what
//! serde_json accepts and answers `None` for anything else, so the reader then parses the
//! message with serde_json, which gives the same values or the error to report.

use crate::geometry::Fluxgates;

/// Powers of ten exact in f64.
const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

struct Cursor<'a> {
    s: &'a [u8],
    i: usize,
}

/// `m / 10^k` correctly rounded (to nearest, ties to even, as the standard parser), for the
/// mantissas of up to 19 digits that Clinger's fast path cannot take: a shortest round-trip
/// text has 16 or 17 digits, as every reading of a log written from f64 does. In integers: the
/// quotient of `m 2^s` by `10^k` to 55 or 56 bits, whose last bits and remainder say the
/// rounding. `None` (the standard parser then) for a zero mantissa, `k` beyond 19 or a
/// number with so few decimals for its digits that the quotient would need `s` below zero.
fn long_decimal(m: u64, k: u32) -> Option<f64> {
    if m == 0 || k > 19 {
        return None;
    }
    let p = 10u128.pow(k);
    let (bits_m, bits_p) = (128 - u128::from(m).leading_zeros(), 128 - p.leading_zeros());
    // m < 2^bits_m, 2^(bits_p - 1) <= p: the quotient is in (2^54, 2^56), m 2^s below 2^119.
    let s = (55 + bits_p).checked_sub(bits_m)?;
    let num = u128::from(m) << s;
    let (q, sticky) = (num / p, num % p != 0);
    let extra = (128 - q.leading_zeros()) - 53;
    let mut mantissa = (q >> extra) as u64;
    let (guard, half) = (q & ((1 << extra) - 1), 1u128 << (extra - 1));
    if guard > half || (guard == half && (sticky || mantissa & 1 == 1)) {
        mantissa += 1;
    }
    // The value is mantissa 2^(extra - s), mantissa below 2^53 or just 2^53: exact in f64, and
    // a power of two (s at most 119 - 54, so within 2^-65 and 2^3) multiplies it exactly.
    let e = extra as i32 - s as i32;
    let scale = f64::from_bits(((1023 + e) as u64) << 52);
    Some(mantissa as f64 * scale)
}

/// The digits of `s` from `i` on, appended to `m` (wrapping: a caller that takes at most 19
/// digits checks their count); where they end. Eight at a time while there are eight: a chain
/// of one multiplication per digit was most of a reading's parse.
fn digits(s: &[u8], mut i: usize, m: &mut u64) -> usize {
    while let Some(v) = s
        .get(i..i + 8)
        .and_then(|b| eight_digits(u64::from_le_bytes(b.try_into().expect("eight bytes"))))
    {
        *m = m.wrapping_mul(100_000_000).wrapping_add(v);
        i += 8;
    }
    while let Some(d) = s.get(i).map(|c| c.wrapping_sub(b'0')).filter(|d| *d <= 9) {
        *m = m.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    i
}

/// The value of eight ASCII digits, the first in the lowest byte of `chunk`; `None` if a byte
/// is no digit. (Each byte's high nibble is 3 and its low one at most 9, checked for all eight
/// at once; then pairs, fours and the eight are combined by three multiplications.)
fn eight_digits(chunk: u64) -> Option<u64> {
    const HIGH: u64 = 0xF0F0_F0F0_F0F0_F0F0;
    let above_nine = chunk.wrapping_add(0x0606_0606_0606_0606) & HIGH;
    if (chunk & HIGH) | (above_nine >> 4) != 0x3333_3333_3333_3333 {
        return None;
    }
    let v = chunk - 0x3030_3030_3030_3030;
    let v = v.wrapping_mul(10).wrapping_add(v >> 8);
    let low = (v & 0x0000_00FF_0000_00FF).wrapping_mul(100 + (1_000_000 << 32));
    let high = ((v >> 16) & 0x0000_00FF_0000_00FF).wrapping_mul(1 + (10_000 << 32));
    Some(low.wrapping_add(high) >> 32)
}

impl<'a> Cursor<'a> {
    fn ws(&mut self) {
        while self.i < self.s.len() && matches!(self.s[self.i], b' ' | b'\t' | b'\n' | b'\r') {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> Option<()> {
        self.ws();
        (self.s.get(self.i) == Some(&c)).then(|| self.i += 1)
    }

    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.i).copied()
    }

    /// A key without escapes.
    fn key(&mut self) -> Option<&'a [u8]> {
        self.eat(b'"')?;
        let start = self.i;
        while *self.s.get(self.i)? != b'"' {
            if self.s[self.i] == b'\\' {
                return None;
            }
            self.i += 1;
        }
        let k = &self.s[start..self.i];
        self.i += 1;
        self.eat(b':')?;
        Some(k)
    }

    /// A JSON number: optional minus, digits without a leading zero, optional fraction and
    /// exponent. Returns the text and, when it fits Clinger's fast path (mantissa below 2^53,
    /// power of ten within 10^22, both exact in f64, so one correctly rounded operation), the
    /// value.
    fn number(&mut self) -> Option<(&'a [u8], Option<f64>)> {
        self.ws();
        let start = self.i;
        let mut mantissa: u64 = 0;
        let mut mantissa_digits = 0u32;
        let mut exp10: i32 = 0;
        let digits =
            |c: &mut Self, mantissa: &mut u64, count: &mut u32, frac: bool, exp10: &mut i32| {
                let from = c.i;
                while c.i < c.s.len() && c.s[c.i].is_ascii_digit() {
                    if *count < 19 {
                        *mantissa = *mantissa * 10 + u64::from(c.s[c.i] - b'0');
                        if *mantissa != 0 {
                            *count += 1;
                        }
                        if frac {
                            *exp10 -= 1;
                        }
                    } else if !frac {
                        *exp10 += 1;
                    }
                    c.i += 1;
                }
                c.i - from
            };
        let negative = self.s.get(self.i) == Some(&b'-');
        if negative {
            self.i += 1;
        }
        let int_start = self.i;
        let n = digits(self, &mut mantissa, &mut mantissa_digits, false, &mut exp10);
        if n == 0 || (n > 1 && self.s[int_start] == b'0') {
            return None;
        }
        if self.s.get(self.i) == Some(&b'.') {
            self.i += 1;
            if digits(self, &mut mantissa, &mut mantissa_digits, true, &mut exp10) == 0 {
                return None;
            }
        }
        let mut explicit_exp: i64 = 0;
        if matches!(self.s.get(self.i), Some(b'e' | b'E')) {
            self.i += 1;
            let neg = match self.s.get(self.i) {
                Some(b'-') => {
                    self.i += 1;
                    true
                }
                Some(b'+') => {
                    self.i += 1;
                    false
                }
                _ => false,
            };
            let from = self.i;
            while self.i < self.s.len() && self.s[self.i].is_ascii_digit() {
                explicit_exp = (explicit_exp * 10 + i64::from(self.s[self.i] - b'0')).min(100_000);
                self.i += 1;
            }
            if self.i == from {
                return None;
            }
            if neg {
                explicit_exp = -explicit_exp;
            }
        }
        let text = &self.s[start..self.i];
        let e = i64::from(exp10) + explicit_exp;
        let fast = (mantissa < (1 << 53) && mantissa_digits < 19 && e.abs() <= 22).then(|| {
            let m = mantissa as f64;
            let v = if e >= 0 {
                m * POW10[e as usize]
            } else {
                m / POW10[(-e) as usize]
            };
            if negative { -v } else { v }
        });
        Some((text, fast))
    }

    fn f64(&mut self) -> Option<f64> {
        if let Some(v) = self.plain_decimal() {
            return Some(v);
        }
        let (text, fast) = self.number()?;
        let v = match fast {
            Some(v) => v,
            None => std::str::from_utf8(text).ok()?.parse().ok()?,
        };
        v.is_finite().then_some(v)
    }

    /// The common case in one tight loop: `-?digits(.digits)?` with at most 19 digits and no
    /// exponent, exact by Clinger's fast path. Leaves the cursor alone when it does not apply.
    fn plain_decimal(&mut self) -> Option<f64> {
        self.ws();
        let s = self.s;
        let mut i = self.i;
        let negative = s.get(i) == Some(&b'-');
        if negative {
            i += 1;
        }
        let int_start = i;
        let mut m: u64 = 0;
        i = digits(s, i, &mut m);
        let int_len = i - int_start;
        if int_len == 0 || (int_len > 1 && s[int_start] == b'0') {
            return None;
        }
        let mut frac_len = 0;
        if s.get(i) == Some(&b'.') {
            i += 1;
            let frac_start = i;
            i = digits(s, i, &mut m);
            frac_len = i - frac_start;
            if frac_len == 0 {
                return None;
            }
        }
        if int_len + frac_len > 19 || matches!(s.get(i), Some(b'e' | b'E')) {
            return None;
        }
        // At most 19 digits, so 10^frac_len is exact in f64 (Clinger's fast path, below 2^53).
        let v = if m < (1 << 53) {
            m as f64 / POW10[frac_len]
        } else {
            long_decimal(m, frac_len as u32)?
        };
        self.i = i;
        Some(if negative { -v } else { v })
    }

    fn u64(&mut self) -> Option<u64> {
        let (text, _) = self.number()?;
        std::str::from_utf8(text).ok()?.parse().ok()
    }

    /// A number, or `null` as NaN (a reading that is not a finite number, SPEC.md 2.1).
    fn f64_or_null(&mut self) -> Option<f64> {
        if self.peek()? == b'n' {
            let rest = self.s.get(self.i..self.i + 4)?;
            if rest != b"null" {
                return None;
            }
            self.i += 4;
            return Some(f64::NAN);
        }
        self.f64()
    }

    /// `[a, b, c]` where each may be `null` (NaN).
    fn triple_or_nulls(&mut self) -> Option<[f64; 3]> {
        self.eat(b'[')?;
        let a = self.f64_or_null()?;
        self.eat(b',')?;
        let b = self.f64_or_null()?;
        self.eat(b',')?;
        let c = self.f64_or_null()?;
        self.eat(b']')?;
        Some([a, b, c])
    }

    /// After a value: `,` (more keys, true) or `}` (end, false).
    fn next_member(&mut self) -> Option<bool> {
        match self.peek()? {
            b',' => {
                self.i += 1;
                Some(true)
            }
            b'}' => {
                self.i += 1;
                self.ws();
                (self.i == self.s.len()).then_some(false)
            }
            _ => None,
        }
    }
}

/// `{"seq": n, "b_nT": [[x,y,z] x4], "status": s}`; `seq` and `status` may be absent, a
/// reading may be `null` (NaN).
pub fn fluxgates(data: &[u8]) -> Option<(Option<u64>, Fluxgates, Option<u16>)> {
    let mut c = Cursor { s: data, i: 0 };
    c.eat(b'{')?;
    let (mut seq, mut b, mut status) = (None, None, None);
    loop {
        match c.key()? {
            b"seq" if seq.is_none() => seq = Some(c.u64()?),
            b"status" if status.is_none() => status = Some(u16::try_from(c.u64()?).ok()?),
            b"b_nT" if b.is_none() => {
                c.eat(b'[')?;
                let mut v = [[0.0; 3]; 4];
                for (i, row) in v.iter_mut().enumerate() {
                    if i > 0 {
                        c.eat(b',')?;
                    }
                    *row = c.triple_or_nulls()?;
                }
                c.eat(b']')?;
                b = Some(v);
            }
            _ => return None,
        }
        if !c.next_member()? {
            break;
        }
    }
    Some((seq, b?, status))
}

/// A flat object of exactly three numeric members named `keys`, in any order.
pub fn three(data: &[u8], keys: [&str; 3]) -> Option<[f64; 3]> {
    let mut c = Cursor { s: data, i: 0 };
    c.eat(b'{')?;
    let mut v = [None; 3];
    loop {
        let k = c.key()?;
        let slot = keys.iter().position(|name| name.as_bytes() == k)?;
        if v[slot].is_some() {
            return None;
        }
        v[slot] = Some(c.f64()?);
        if !c.next_member()? {
            break;
        }
    }
    Some([v[0]?, v[1]?, v[2]?])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eight_digits_are_read_at_once_and_anything_else_is_declined() {
        let naive = |b: &[u8; 8]| -> Option<u64> {
            b.iter().try_fold(0u64, |m, &c| {
                c.is_ascii_digit().then(|| m * 10 + u64::from(c - b'0'))
            })
        };
        let read = |b: &[u8; 8]| eight_digits(u64::from_le_bytes(*b));
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for k in 0..200_000u32 {
            // Digits, each with a chance of any byte at all in one place.
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let mut b = [0u8; 8];
            for (j, c) in b.iter_mut().enumerate() {
                *c = b'0' + ((x >> (5 * j)) % 10) as u8;
            }
            if k % 2 == 1 {
                b[(k as usize / 2) % 8] = (x >> 56) as u8;
            }
            assert_eq!(read(&b), naive(&b), "{b:?}");
        }
        // Every byte in every place, the others digits: the bytes either side of '0'..'9' and
        // those whose carry would reach the next byte.
        for place in 0..8 {
            for c in 0..=255u8 {
                let mut b = *b"91827364";
                b[place] = c;
                assert_eq!(read(&b), naive(&b), "{b:?}");
            }
        }
        assert_eq!(read(b"00000000"), Some(0));
        assert_eq!(read(b"99999999"), Some(99_999_999));
        assert_eq!(read(b"12345678"), Some(12_345_678));
    }

    #[test]
    fn parses_the_spec_shapes_and_declines_the_rest() {
        let (seq, b, _) = fluxgates(
            br#" {"seq": 123, "b_nT": [[1,2,3],[4.5,-5e2,6E-1],[7,8,9],[10,11,12.25]]} "#,
        )
        .unwrap();
        assert_eq!(seq, Some(123));
        assert_eq!(b[1], [4.5, -500.0, 0.6]);
        assert_eq!(b[3][2], 12.25);
        let (seq, _, status) = fluxgates(br#"{"b_nT":[[1,2,3],[4,5,6],[7,8,9],[1,1,1]]}"#).unwrap();
        assert_eq!(status, None);
        // Over range: a null reading and the status of the serial sample.
        let (_, b, status) =
            fluxgates(br#"{"seq":3,"b_nT":[[1,null,3],[4,5,6],[7,8,9],[1,1,1]],"status":7}"#)
                .unwrap();
        assert!(b[0][1].is_nan() && b[0][0] == 1.0);
        assert_eq!(status, Some(7));
        assert_eq!(seq, None);
        for bad in [
            &br#"{"seq": 1, "b_nT": [[1,2,3],[4,5,6],[7,8,9]]}"#[..],
            br#"{"seq": 1, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[1,1,NaN]]}"#,
            br#"{"seq": 1, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[1,1,01]]}"#,
            br#"{"seq": 1, "seq": 2, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[1,1,1]]}"#,
            br#"{"seq": 1, "extra": 0, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[1,1,1]]}"#,
            br#"{"seq": 1, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[1,1,1]]} x"#,
            br#"{"seq": 1, "b_nT": [[1,2,3],[4,5,6],[7,8,9],[1,1,1e999]]}"#,
        ] {
            assert_eq!(fluxgates(bad), None, "{}", String::from_utf8_lossy(bad));
        }
        let keys = ["roll_deg", "pitch_deg", "yaw_deg"];
        assert_eq!(
            three(br#"{"yaw_deg": 3, "roll_deg": 1.5, "pitch_deg": -2}"#, keys),
            Some([1.5, -2.0, 3.0])
        );
        assert_eq!(three(br#"{"yaw_deg": 3, "roll_deg": 1.5}"#, keys), None);
    }

    #[test]
    fn numbers_match_the_standard_parser_exactly() {
        for text in [
            "0",
            "-0",
            "54321.1234",
            "-12345.6789",
            "0.0001",
            "1e-7",
            "123456789012345678901234",
            "0.1",
            "0.30000000000000004",
            "9007199254740993",
            "1.7976931348623157e308",
            "5e-324",
            "2.2250738585072014e-308",
            "12.3456789012345678",
            "-0.000123E+3",
            "100000000000000000000000",
            "17999.989390766907",
            "-1002.9772573275776",
            "50009.003670674225",
            "0.0021485917261452963",
            "9999999999999999999",
            "0.9999999999999999999",
            "9007199254740992.5",
            "9007199254740993.5",
            "900719925474099.25",
            "1.0000000000000002",
            "1.00000000000000011102230246251565404",
            "4503599627370496.75",
            "4503599627370496.5",
            "4503599627370497.5",
            "-9007199254740995.0",
        ] {
            let got = parsed(text).unwrap();
            let want: f64 = text.parse().unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "{text}");
        }
    }

    fn parsed(text: &str) -> Option<f64> {
        Cursor {
            s: text.as_bytes(),
            i: 0,
        }
        .f64()
    }

    proptest::proptest! {
        /// A log written from f64 carries each reading's shortest round-trip text.
        #[test]
        fn a_numbers_shortest_text_reads_back_as_it(v in -1e7f64..1e7, e in -6i32..2) {
            let v = v * 10f64.powi(e);
            let text = v.to_string();
            proptest::prop_assert_eq!(parsed(&text).map(f64::to_bits), Some(v.to_bits()), "{}", text);
        }

        /// Any plain decimal of up to 19 digits (and a few more) as the standard parser reads it.
        #[test]
        fn any_digits_as_the_standard_parser(
            int in "-?(0|[1-9][0-9]{0,9})",
            frac in "[0-9]{1,19}",
        ) {
            let text = format!("{int}.{frac}");
            let want: f64 = text.parse().unwrap();
            proptest::prop_assert_eq!(parsed(&text).map(f64::to_bits), Some(want.to_bits()), "{}", text);
        }
    }
}
