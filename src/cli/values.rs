//! The command line's numbers, checked as clap parses them: each says its range when refused.

use crate::solve::options::{self, Bounds};

/// A number between `min` (excluded when `open`) and `max`, for clap.
fn number_in(
    text: &str,
    min: f64,
    open: bool,
    max: f64,
    what: &'static str,
) -> Result<f64, String> {
    Bounds::new(what, min, open, max)
        .parse(text)
        .map_err(|e| e.0)
}

/// A probability or share: 0 to 1.
pub(super) fn share(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, false, 1.0, "a fraction")
}

/// A duration, s: above 0, at most a year.
pub(super) fn seconds(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 3.2e7, "a duration in seconds")
}

/// A sample rate, Hz: above 0, at most 10 kHz.
pub(super) fn rate_hz(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 10_000.0, "a rate in Hz")
}

/// A speed-up: above 0, at most 1000 times real time.
pub(super) fn speed(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, true, 1000.0, "a speed")
}

/// An altitude, m: -500 to 20,000.
pub(super) fn altitude_m(text: &str) -> Result<f64, String> {
    number_in(text, -500.0, false, 20_000.0, "an altitude in m")
}

/// A relative uncertainty: above 0, at most 1.
pub(super) fn fraction(text: &str) -> Result<f64, String> {
    options::P_UNCERTAINTY.parse(text).map_err(|e| e.0)
}

/// A fluxgate axis's scale tolerance: above 0, at most 10 %.
pub(super) fn scale_sd(text: &str) -> Result<f64, String> {
    options::FLUXGATE_SCALE_SD.parse(text).map_err(|e| e.0)
}

/// A baseline, m (the one rule of [`crate::geometry::check_baseline_m`]).
pub(super) fn baseline_m(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number"))?;
    crate::geometry::check_baseline_m(v).map_err(|e| e.0)
}

/// A scale temperature coefficient's prior sd, ppm per degree: above 0, at most 1000.
pub(super) fn temperature_scale_ppm(text: &str) -> Result<f64, String> {
    options::TEMP_SCALE_SD_PPM.parse(text).map_err(|e| e.0)
}

/// An offset temperature coefficient's prior sd, nT per degree: above 0, at most 100.
pub(super) fn temperature_offset_nt(text: &str) -> Result<f64, String> {
    options::TEMP_OFFSET_SD_NT.parse(text).map_err(|e| e.0)
}

/// A core's lag behind its sensor, s: 0 to an hour.
pub(super) fn lag_s(text: &str) -> Result<f64, String> {
    options::CORE_LAG_S.parse(text).map_err(|e| e.0)
}

/// A change of the heads' difference, degrees: 0 to 10.
pub(super) fn head_difference_c(text: &str) -> Result<f64, String> {
    options::HEAD_DIFFERENCE_SD_C.parse(text).map_err(|e| e.0)
}

/// A curvature with temperature, nT per degree squared: 0 to 1.
pub(super) fn curvature_nt(text: &str) -> Result<f64, String> {
    options::TEMP_CURVATURE_SD_NT.parse(text).map_err(|e| e.0)
}

/// A baseline's uncertainty, mm: 0 to 10.
pub(super) fn baseline_sd_mm(text: &str) -> Result<f64, String> {
    options::BASELINE_SD_MM.parse(text).map_err(|e| e.0)
}

/// `LOW:HIGH`, two finite numbers of `unit` with the second above the first.
fn range(text: &str, unit: &str) -> Result<(f64, f64), String> {
    let (a, b) = text
        .split_once(':')
        .ok_or_else(|| format!("expected LOW:HIGH in {unit}"))?;
    let number = |s: &str| {
        s.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{s:?} is not a number of {unit}"))
    };
    let (a, b) = (number(a)?, number(b)?);
    if b <= a {
        return Err("the second number must be above the first".into());
    }
    Ok((a, b))
}

/// A span of log time, s: `START:END`.
pub(super) fn seconds_range(text: &str) -> Result<(f64, f64), String> {
    range(text, "seconds")
}

/// A span of temperatures, degrees C: `LO:HI`.
pub(super) fn celsius_range(text: &str) -> Result<(f64, f64), String> {
    let (a, b) = range(text, "degrees C")?;
    let bounds = crate::solve::options::SURVEY_TEMP_C;
    bounds.check(a).and(bounds.check(b)).map_err(|e| e.0)?;
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_range_is_two_numbers_the_second_above_the_first() {
        assert_eq!(seconds_range("100:2500"), Ok((100.0, 2500.0)));
        assert_eq!(celsius_range(" -5 : 12.5"), Ok((-5.0, 12.5)));
        assert_eq!(
            seconds_range("100"),
            Err("expected LOW:HIGH in seconds".into())
        );
        assert_eq!(
            celsius_range("4:warm"),
            Err("\"warm\" is not a number of degrees C".into())
        );
        assert_eq!(
            celsius_range("-1e308:20"),
            Err(
                "a head temperature in degrees C must be at least -80 and at most 150, got -1e308"
                    .into()
            )
        );
        assert_eq!(
            seconds_range("nan:5"),
            Err("\"nan\" is not a number of seconds".into())
        );
        assert_eq!(
            seconds_range("9:3"),
            Err("the second number must be above the first".into())
        );
    }
}
