//! A number as fixed-point decimal text, exactly as `format!("{v:.N}")` writes it, for the
//! corrected survey's millions of values (`apply`'s CSV and MCAP): integer arithmetic where
//! the rounding is unambiguous, the standard library's formatter where it is not (within a
//! thousandth of a tie, numbers of a million and more, anything not finite), so the text is
//! the same to the byte and only the time differs.

use std::fmt::Write as _;

/// The most decimals the fast path takes.
const MAX_DIGITS: usize = 9;

/// Appends `v` with `digits` decimals, as `write!(out, "{v:.digits$}")` does.
pub fn push_fixed(out: &mut String, v: f64, digits: usize) {
    if !(digits <= MAX_DIGITS && v.is_finite() && v.abs() < 1e6) {
        let _ = write!(out, "{v:.digits$}");
        return;
    }
    let scale = 10f64.powi(digits as i32);
    let a = v.abs();
    // `a * scale` is `p + e` exactly (the product's rounding error, by a fused multiply-add),
    // and under 1e15, so `p`, its floor and `p - floor` are exact.
    let p = a * scale;
    let e = a.mul_add(scale, -p);
    let floor = p.floor();
    let frac = (p - floor) + e;
    if (frac - 0.5).abs() < 1e-3 {
        let _ = write!(out, "{v:.digits$}");
        return;
    }
    let n = floor as u64 + u64::from(frac > 0.5);
    // Digits from the last: the decimals, the point, then at least one integer digit.
    let mut buf = [0u8; 32];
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
        out.push('-');
    }
    out.push_str(std::str::from_utf8(&buf[at..]).expect("ASCII digits"));
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn same(v: f64, digits: usize) {
        let mut out = String::new();
        push_fixed(&mut out, v, digits);
        assert_eq!(out, format!("{v:.digits$}"), "{v:e} to {digits} decimals");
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
