//! What a calibration warns about: one variant per cause, its figures as fields, its words in
//! [`Display`](std::fmt::Display). The reports keep them as values, so code that asks "was the
//! order chosen without held-out data?" matches a variant instead of searching the words, and
//! a calibration tells the logs' own warnings (printed on import) from its own by their variant.
//! A coefficient file keeps the words; read back, a warning is [`Warning::Read`].

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::geometry::Component;

#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Warning {
    /// A log's own warning, in its reader's words (said when the log was imported).
    Log(String),
    /// A warning as a coefficient file holds it: its words only.
    Read(String),

    // Stage 1.
    /// The flight hardly moves: it may be a ground log.
    NotAFlight {
        log: String,
        speed_m_s: f64,
        /// The speed a flight moves at more than.
        flight_m_s: f64,
        altitude_m: [f64; 2],
    },
    /// The flight log has no position, so every sample is used.
    NoPosition { log: String },
    /// Blocks whose residual stands out were kept: leaving them out would drop half the flight.
    ResidualVaries { standing_out: usize, blocks: usize },
    /// Blocks whose residual stood out were left out.
    LeftOut {
        seconds: f64,
        log: String,
        outlier_factor: f64,
    },
    /// The flight is too short for held-out blocks: the derivative order was chosen without.
    NoHeldOut { block_s: f64 },

    // The joint fit.
    /// One log has the heads' temperatures and the other not.
    TemperatureInOneLog {
        with: &'static str,
        without: &'static str,
    },
    /// Each head's measured terms were given, but no temperature terms were fitted (the logs
    /// carry no heads' temperatures, or they are not to be used).
    HeadTermsUnused,
    /// A head stood otherwise to the other three in the flight than on the ground by degrees
    /// (its median departure from their mean in each log: log and degrees).
    HeadApart {
        head: usize,
        flight: (String, f64),
        ground: (String, f64),
    },
    /// The logs chose the longest core lag the search tries (s): cores seldom lag that long,
    /// and heads whose terms curve with temperature look like a long lag.
    LongestLag { lag_s: f64 },
    /// A head's sensor read one value, to the last digit, for minutes.
    FrozenHead {
        log: String,
        head: usize,
        value_c: f64,
        from_s: f64,
        seconds: f64,
    },

    // The ground stage.
    /// The ground log has many more samples than a rotation needs: its fits thin them.
    Thinned {
        usable: usize,
        stride: usize,
        kept: usize,
    },
    /// The ground log has no attitude.
    NoAttitude,
    /// Too few ground samples have a valid attitude.
    FewAttitude { samples: usize, needed: usize },
    /// The attitude could not be used (the fit's reason).
    AttitudeUnusable { why: String },
    /// The invariant cross-check could not be made.
    NoInvariantCheck { why: String },
    /// A total field was given but its ellipsoids could not be used.
    TotalFieldUnusable { total_field_nt: f64, why: String },
    /// No total field: the common scale is the fluxgates' tolerance.
    NoTotalField { tolerance_sd: f64 },
    /// The invariant fit and the attitude disagree on a scale.
    InvariantAgainstAttitude {
        component: Component,
        departure: f64,
    },
    /// The total-field scales and the invariant fit disagree.
    TotalFieldAgainstInvariant { spread: f64, mean: f64 },
    /// The total field given is far from what the fluxgates imply.
    TotalFieldOff {
        given_nt: f64,
        implied_nt: f64,
        sd_nt: f64,
    },

    // The calibration.
    /// The full-tensor fit was kept out (its reason).
    KeptScaleOnly { why: String },
    /// The fluxgates' offsets moved a lot since the flight.
    LargeOffsetChange { component: Component, nt_m: f64 },
    /// The two logs are from different instruments.
    TwoInstruments { flight: String, ground: String },
    /// The ground log's own baselines are not the flight's (the log's words).
    Baselines(String),
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Warning::Log(words) | Warning::Read(words) | Warning::Baselines(words) => {
                f.write_str(words)
            }
            Warning::NotAFlight {
                log,
                speed_m_s,
                flight_m_s,
                altitude_m: [lo, hi],
            } => write!(
                f,
                "{log} does not look like a flight: it hardly moves (at most {speed_m_s:.1} m/s in nine of ten seconds, where a flight moves at more than {flight_m_s:.0}; altitude {lo:.0}-{hi:.0} m; is it a ground log?); stage 1 needs the rectangle flown high above the ground's sources"
            ),
            Warning::NoPosition { log } => write!(
                f,
                "{log} has no position: all samples used; give a time range to leave out climb and descent"
            ),
            Warning::ResidualVaries {
                standing_out,
                blocks,
            } => write!(
                f,
                "the residual varies strongly along the flight ({standing_out} of {blocks} blocks stand out) but leaving them out would drop half the samples: kept them"
            ),
            Warning::LeftOut {
                seconds,
                log,
                outlier_factor,
            } => write!(
                f,
                "left out {seconds:.0} s of the selected flight in {log} where the residual was over {outlier_factor}x its median (climb or descent, interference, spikes)"
            ),
            Warning::NoHeldOut { block_s } => write!(
                f,
                "the selected flight is shorter than two {block_s} s blocks: derivative order chosen without held-out data"
            ),
            Warning::TemperatureInOneLog { with, without } => write!(
                f,
                "the {with} has the heads' temperatures but the {without} has none: no temperature terms were fitted"
            ),
            Warning::HeadTermsUnused => write!(
                f,
                "the head-terms file was not used: no temperature terms were fitted (the logs carry no heads' temperatures, or they are not to be used), so the file holds at the calibration's temperature only"
            ),
            Warning::HeadApart {
                head,
                flight: (flight, in_flight),
                ground: (ground, on_ground),
            } => write!(
                f,
                "head {head}'s temperature sensor stood {in_flight:+.1} degrees from the other three heads' mean in {flight} and {on_ground:+.1} in {ground}: heads mounted together seldom move {:.1} degrees apart, and a sensor that reads wrong in one log does this (its terms are then wrong); look at its readings, or fit without the heads' temperatures (--no-temperature) at the survey's temperature",
                (in_flight - on_ground).abs()
            ),
            Warning::LongestLag { lag_s } => write!(
                f,
                "the logs put the heads' cores {lag_s:.0} s behind their sensors, the longest lag the search tries (about 150 s is usual): heads whose scales or offsets curve with temperature look like a long lag, and the lag then trades with the curvature (on the simulator's curving heads whose cores follow their sensors, the held-out survey came out at 1.69 times the noise floor, and at 1.24 with their lag given); if a chamber measured the lag, give it (--core-lag-s)"
            ),
            Warning::FrozenHead {
                log,
                head,
                value_c,
                from_s,
                seconds,
            } => write!(
                f,
                "head {head}'s temperature sensor in {log} read {value_c:.2} degrees C to the last digit for {seconds:.0} s from {from_s:.1} s, where a working sensor's reading changes (another head's moved, all read that one value, or its own had changed with most readings before): a sensor that stopped is taken for a head that did not warm; look at its readings"
            ),
            Warning::Thinned {
                usable,
                stride,
                kept,
            } => write!(
                f,
                "the ground log has {usable} usable samples, more than a rotation needs: its fits take one sample in {stride} ({kept} samples, evenly over the log) to stay within memory"
            ),
            Warning::NoAttitude => f.write_str(
                "the ground log has no attitude: the corrected tensor is in the reference fluxgates' own frame, which may be turned a few tenths of a degree against the AHRS; record the AHRS to fix it",
            ),
            Warning::FewAttitude { samples, needed } => write!(
                f,
                "only {samples} ground samples have a valid attitude (at least {needed} needed): the corrected tensor is in the reference fluxgates' own frame"
            ),
            Warning::AttitudeUnusable { why } => write!(
                f,
                "{why}: the corrected tensor is in the reference fluxgates' own frame"
            ),
            Warning::NoInvariantCheck { why } => write!(
                f,
                "the invariant cross-check of the scales could not be made ({why}); the scales come from the attitude alone"
            ),
            Warning::TotalFieldUnusable {
                total_field_nt,
                why,
            } => write!(
                f,
                "the total field {total_field_nt} nT is known but {why}: the common scale comes from the fluxgates' tolerance"
            ),
            Warning::NoTotalField { tolerance_sd } => write!(
                f,
                "absolute scale not fixed by a total-field reading: taken from the fluxgates' tolerance (their twelve axis scales average 1 within {:.2} %, which is in every sigma); give the total field at the rotation point to fix it",
                100.0 * tolerance_sd
            ),
            Warning::InvariantAgainstAttitude {
                component,
                departure,
            } => write!(
                f,
                "the invariant fit disagrees with the attitude's scale of {component} by {:.2} % beyond a common factor (more than four sigma): check that the rotation stayed about one point",
                100.0 * departure
            ),
            Warning::TotalFieldAgainstInvariant { spread, mean } => write!(
                f,
                "the total-field scales and the invariant fit disagree by {:.2} % (beyond a common factor {mean:.4}): check that the rotation stayed about one point",
                100.0 * spread
            ),
            Warning::TotalFieldOff {
                given_nt,
                implied_nt,
                sd_nt,
            } => write!(
                f,
                "the total field given, {given_nt:.1} nT, is {:.1} sigma from the {implied_nt:.0} +- {sd_nt:.0} nT the fluxgates imply at the rotation point: check the reading (a digit dropped or swapped?); the scales follow the reading",
                (implied_nt - given_nt).abs() / sd_nt
            ),
            Warning::KeptScaleOnly { why } => {
                write!(f, "kept the scale-only ground model: {why}")
            }
            Warning::LargeOffsetChange { component, nt_m } => write!(
                f,
                "the fluxgate offsets changed a lot since the flight: {component} carries {nt_m:+.0} nT/m of body-fixed offset on the ground (fitted and left out of the coefficients, which keep the flight's offsets); if the instrument was taken apart or a fluxgate replaced, fly the calibration again"
            ),
            Warning::TwoInstruments { flight, ground } => write!(
                f,
                "the flight is from instrument {flight} but the ground rotation from {ground}"
            ),
        }
    }
}

impl Warning {
    /// Whether this is one of the logs' own (said on import).
    pub fn is_from_a_log(&self) -> bool {
        matches!(self, Warning::Log(_))
    }
}

/// Written as its words.
impl Serialize for Warning {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

/// Read back as the words a file holds.
impl<'de> Deserialize<'de> for Warning {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        String::deserialize(deserializer).map(Warning::Read)
    }
}

impl schemars::JsonSchema for Warning {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Warning".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "description": "A warning, in words."
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_warning_is_written_as_its_words_and_read_back_as_them() {
        let w = Warning::LargeOffsetChange {
            component: Component::Gzx,
            nt_m: 123.4,
        };
        let json = serde_json::to_value(&w).unwrap();
        assert_eq!(json, serde_json::Value::String(w.to_string()));
        assert!(w.to_string().contains("gzx carries +123 nT/m"));
        let back: Warning = serde_json::from_value(json).unwrap();
        assert_eq!(back, Warning::Read(w.to_string()));
        assert!(Warning::Log("a glitch".into()).is_from_a_log() && !back.is_from_a_log());
    }

    #[test]
    fn the_total_field_warning_says_how_many_sigma_off() {
        let w = Warning::TotalFieldOff {
            given_nt: 56666.0,
            implied_nt: 55666.0,
            sd_nt: 100.0,
        };
        assert!(
            w.to_string()
                .contains("56666.0 nT, is 10.0 sigma from the 55666 +- 100 nT")
        );
    }
}
