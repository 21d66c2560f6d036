//! A number as fixed-point decimal text, exactly as `format!("{v:.N}")` writes it, for the
//! corrected survey's millions of values (`apply`'s CSV and MCAP): exact integer arithmetic on
//! the number's bits, the standard library's formatter where that would have to settle a
//! rounding (an exact tie) or the number is out of its way (a million and more, anything not
//! finite), so the text is the same to the byte and only the time differs.

/// The most decimals the fast path takes.
const MAX_DIGITS: usize = 9;

/// Appends `v` with `digits` decimals, as `write!(out, "{v:.digits$}")` does.
pub fn push_fixed(out: &mut String, v: f64, digits: usize) {
    let mut buf = [0u8; 32];
    match fixed(v, digits, &mut buf) {
        Some(at) => out.push_str(std::str::from_utf8(&buf[at..]).expect("ASCII digits")),
        None => {
            use std::fmt::Write as _;
            let _ = write!(out, "{v:.digits$}");
        }
    }
}

/// [`push_fixed`] onto bytes (a message being built).
pub fn push_fixed_bytes(out: &mut Vec<u8>, v: f64, digits: usize) {
    let mut buf = [0u8; 32];
    match fixed(v, digits, &mut buf) {
        Some(at) => out.extend_from_slice(&buf[at..]),
        None => {
            use std::io::Write as _;
            let _ = write!(out, "{v:.digits$}");
        }
    }
}

/// The text of `v` with `digits` decimals at the end of `buf`, from the index returned;
/// `None` where the standard formatter must say it.
fn fixed(v: f64, digits: usize, buf: &mut [u8; 32]) -> Option<usize> {
    if !(digits <= MAX_DIGITS && v.is_finite() && v.abs() < 1e6) {
        return None;
    }
    // |v| is m 2^-s exactly (s > 0 below 2^52), so |v| 10^digits is m 10^digits 2^-s: its
    // integer part and remainder in integers, rounded to the nearest. An exact tie is left to
    // the standard formatter, which settles it its own way.
    let bits = v.to_bits();
    let exponent = ((bits >> 52) & 0x7ff) as u32;
    let fraction = bits & ((1 << 52) - 1);
    let (m, s) = match exponent {
        0 => (fraction, 1074),
        e => (fraction | (1 << 52), 1075 - e),
    };
    let p = u128::from(m) * u128::from(10u64.pow(digits as u32));
    // Below 2^83 and shifted by 128 or more: under 2^-45, nearest to 0.
    let n = if s >= 128 {
        0
    } else {
        let (whole, rest, half) = (p >> s, p & ((1 << s) - 1), 1u128 << (s - 1));
        if rest == half {
            return None;
        }
        u64::try_from(whole).ok()? + u64::from(rest > half)
    };
    // Digits from the last: the decimals, the point, at least one integer digit, the sign.
    let mut at = buf.len();
    let mut rest = n;
    let mut k = 0;
    loop {
        if k == digits && digits > 0 {
            at -= 1;
            buf[at] = b'.';
        }
        at -= 1;
        buf[at] = b'0' + (rest % 10) as u8;
        rest /= 10;
        k += 1;
        if k > digits && rest == 0 {
            break;
        }
    }
    if v.is_sign_negative() {
        at -= 1;
        buf[at] = b'-';
    }
    Some(at)
}

/// A number as an error message quotes it: as Rust writes it when of ordinary size, else in
/// e-notation (1e308 is not 309 digits).
pub fn given(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e7).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(v: f64, digits: usize) {
        let mut out = String::new();
        push_fixed(&mut out, v, digits);
        assert_eq!(out, format!("{v:.digits$}"), "{v:e} to {digits} decimals");
        let mut bytes = b"x".to_vec();
        push_fixed_bytes(&mut bytes, v, digits);
        assert_eq!(
            bytes,
            format!("x{v:.digits$}").into_bytes(),
            "{v:e} to {digits} decimals"
        );
    }

    #[test]
    fn the_text_is_the_standard_formatters() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            1e-9,
            -1e-9,
            4e-8,
            5e-8,
            6e-8,
            0.00390625,
            -0.00390625,
            123.45678905,
            999_999.999_999_9,
            1e6,
            -1e6,
            1e300,
            f64::MIN_POSITIVE,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.1 + 0.2,
        ] {
            for digits in 0..=10 {
                same(v, digits);
            }
        }
        // Ties: multiples of 2^-k have exact halves at some number of decimals.
        for k in 0..4000 {
            let v = k as f64 / 256.0 - 7.0;
            for digits in [0, 1, 2, 6, 7, 8] {
                same(v, digits);
                same(v / 1024.0, digits);
            }
        }
    }

    #[test]
    fn next_to_a_half_and_at_the_edges() {
        // Decimal halves are never exact in binary: the nearest numbers either side of one,
        // and of a whole decimal, at every number of decimals.
        for d in 0..=10i32 {
            for k in (0..3000u64).chain([999_999_999, 123_456_789_012]) {
                for base in [(k as f64 + 0.5) / 10f64.powi(d), k as f64 / 10f64.powi(d)] {
                    for v in [base, base.next_up(), base.next_down()] {
                        for digits in [d as usize, d as usize + 1] {
                            same(v, digits);
                            same(-v, digits);
                        }
                    }
                }
            }
        }
        for v in [
            9.999_999_999_5,
            0.999_999_999_5,
            999_999.999_999_95,
            1e6f64.next_down(),
            5e-324,
            -5e-324,
            f64::MIN_POSITIVE.next_down(),
            4.999_999_9e-8,
            -4.999_999_9e-8,
        ] {
            for digits in 0..=10 {
                same(v, digits);
            }
        }
    }

    proptest! {
        #[test]
        fn any_number_to_six_or_seven_decimals(m in -1.0e7f64..1.0e7, e in -12i32..3) {
            let v = m * 10f64.powi(e);
            same(v, 6);
            same(v, 7);
        }

        #[test]
        fn any_bits(bits in any::<u64>()) {
            let v = f64::from_bits(bits);
            same(v, 7);
            same(v % 1e6, 7);
        }
    }
}
