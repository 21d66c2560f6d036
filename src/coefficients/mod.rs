//! The coefficient file the survey logger reads (SPEC.md section 4): its serde model, the
//! validating reader, the atomic writer, (in [`apply`]) the one implementation of the
//! correction formula, and (in [`savgol`]) its derivative filter.

pub mod apply;
pub mod savgol;
pub mod validation;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::decimal::given;

use crate::error::Invalid;
use crate::geometry::{Baselines, Component};

/// Value of the `format` field.
pub const FORMAT: &str = "gradcal.coefficients";
/// The file version of a calibration without temperature terms (SPEC.md section 4).
pub const VERSION: u32 = 1;
/// The file version with temperature terms; this code reads and writes both.
pub const VERSION_TEMPERATURE: u32 = 2;
/// Bounds a real coefficient file stays far within; beyond them a file would turn readings
/// into infinities (every product of a term and a reading of up to 1e5 nT stays finite).
const MAX_RATE_HZ: f64 = 100_000.0;
/// Longest instrument serial a file may give, characters.
const MAX_SERIAL_CHARS: usize = 256;
const MAX_SCALE: f64 = 10.0;
/// How far a fluxgate's own axis's static coefficient may be from 1, and its other axes' from
/// 0: a fluxgate's scale is within a few per cent and its axes within a degree or two, so a
/// row beyond these (an axis of zeros, a reversed one) is not a calibration of it.
const STATIC_OWN: std::ops::RangeInclusive<f64> = 0.5..=2.0;
const MAX_STATIC_CROSS: f64 = 0.5;
/// Longest lag a row's derivative terms may stand for, s: the j-th term of a lag `tau` is
/// `(-tau)^j / j!`, and no fluxgate lags its field by a second (a few ms is usual), so a term
/// of order j beyond `MAX_LAG_S^j` is not a lag's (a hostile file's 1e6 at order 10 and 100 kHz
/// wrote values of 1e57 nT/m).
const MAX_LAG_S: f64 = 1.0;
/// Most a component's baseline may differ from the instrument's of its direction, as a share.
const MAX_BASELINE_SHARE: f64 = 0.1;
/// Largest coefficient file read, bytes.
const MAX_FILE_BYTES: u64 = 16 << 20;
const MAX_OFFSET_NT: f64 = 1e7;
const MAX_ROW_TERM: f64 = 1e6;
/// Bounds of the temperature terms, per degree: a fluxgate moves by tens of ppm and tenths of
/// a nT per degree; these are a hundred times beyond any.
const MAX_STATIC_PER_C: f64 = 0.01;
const MAX_OFFSET_NT_PER_C: f64 = 100.0;

/// The only derivative method SPEC.md defines.
pub const SAVITZKY_GOLAY: &str = "savitzky-golay";

/// A whole coefficient file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoefficientFile {
    pub format: String,
    pub version: u32,
    pub created_utc: String,
    pub instrument: Instrument,
    pub sample_rate_hz: f64,
    pub derivative: Derivative,
    /// Version 2: the temperatures the terms refer to (absent without temperature terms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<TemperatureRange>,
    pub components: Components,
    /// Fit figures of both stages (see docs/FORMATS.md, "The coefficient file"); absent in files of other tools.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quality: Option<serde_json::Value>,
    /// Input files with SHA-256, solver settings and software version.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<serde_json::Value>,
}

/// Instrument identity and geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instrument {
    pub serial: String,
    pub baseline_x_m: f64,
    pub baseline_z_m: f64,
}

/// The derivative filter the formula uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Derivative {
    pub method: String,
    pub window: usize,
    pub polyorder: usize,
}

/// The temperatures of a version 2 file's terms. A key SPEC 4 does not give is refused, as in a
/// [`Row`]: a later version's terms here, passed over, would leave the survey silently wrong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureRange {
    /// The temperature the static terms and offsets hold at, degrees Celsius.
    #[serde(rename = "reference_C")]
    pub reference_c: f64,
    /// The lowest and highest head temperature the calibration saw, degrees Celsius.
    #[serde(rename = "calibrated_C")]
    pub calibrated_c: [f64; 2],
}

/// A survey temperature this far outside the calibrated range deserves a warning (SPEC.md
/// section 4), degrees.
pub const OUTSIDE_CALIBRATED_C: f64 = 5.0;

/// The six components, each required.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Components {
    pub gxx: ComponentCoefficients,
    pub gyx: ComponentCoefficients,
    pub gzx: ComponentCoefficients,
    pub gxz: ComponentCoefficients,
    pub gyz: ComponentCoefficients,
    pub gzz: ComponentCoefficients,
}

impl Components {
    /// Builds the set from one entry per component, in [`Component::ALL`] order.
    pub fn from_array(c: [ComponentCoefficients; 6]) -> Self {
        let [gxx, gyx, gzx, gxz, gyz, gzz] = c;
        Components {
            gxx,
            gyx,
            gzx,
            gxz,
            gyz,
            gzz,
        }
    }

    /// The entry of one component.
    pub fn get(&self, c: Component) -> &ComponentCoefficients {
        match c {
            Component::Gxx => &self.gxx,
            Component::Gyx => &self.gyx,
            Component::Gzx => &self.gzx,
            Component::Gxz => &self.gxz,
            Component::Gyz => &self.gyz,
            Component::Gzz => &self.gzz,
        }
    }

    /// The entry of one component, mutable.
    pub fn get_mut(&mut self, c: Component) -> &mut ComponentCoefficients {
        match c {
            Component::Gxx => &mut self.gxx,
            Component::Gyx => &mut self.gyx,
            Component::Gzx => &mut self.gzx,
            Component::Gxz => &mut self.gxz,
            Component::Gyz => &mut self.gyz,
            Component::Gzz => &mut self.gzz,
        }
    }
}

/// Coefficients of one component `g_uv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComponentCoefficients {
    pub pair: [usize; 2],
    pub field_axis: String,
    pub baseline_m: f64,
    pub n: Row,
    pub m: Row,
    #[serde(rename = "offset_nT")]
    pub offset_nt: f64,
    pub scale: f64,
}

/// The static row and derivative rows applied to one fluxgate's three axes. A key SPEC 4 does
/// not give a row is refused, not passed over: its temperature terms are optional, and one
/// misspelled (`offset_nT_per_c`) would silently be none.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Row {
    #[serde(rename = "static")]
    pub static_row: [f64; 3],
    /// Rows for derivative orders 1..=h.
    pub derivatives: Vec<[f64; 3]>,
    /// Version 2: the change of the static row per degree of this fluxgate's head.
    #[serde(
        rename = "static_per_C",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub static_per_c: Option<[f64; 3]>,
    /// Version 2: the change of this fluxgate's offset term per degree of its head, nT.
    #[serde(
        rename = "offset_nT_per_C",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub offset_nt_per_c: Option<f64>,
}

impl Row {
    /// The identity row `e_u` with no derivative terms: the reference fluxgate of stage 1.
    pub fn unit(axis: usize) -> Row {
        let mut static_row = [0.0; 3];
        static_row[axis] = 1.0;
        Row::new(static_row, Vec::new())
    }

    /// A row without temperature terms.
    pub fn new(static_row: [f64; 3], derivatives: Vec<[f64; 3]>) -> Row {
        Row {
            static_row,
            derivatives,
            static_per_c: None,
            offset_nt_per_c: None,
        }
    }

    /// Whether the row has a temperature term.
    pub fn has_temperature_terms(&self) -> bool {
        self.static_per_c.is_some() || self.offset_nt_per_c.is_some()
    }
}

/// Where SPEC 4 gives an object, an object, and where it gives a temperature term, a number or
/// nothing: the typed reader takes an array for an object (its fields in order: `[20, [1, 2]]`
/// for the temperature object) and `null` for an absent term or temperature object, which
/// another tool's file could mean otherwise (gradcal writes a NaN figure as `null`).
fn shapes_as_spec_gives(file: &serde_json::Value) -> Result<(), Invalid> {
    let object = |v: Option<&serde_json::Value>, name: &str| -> Result<(), Invalid> {
        match v {
            Some(serde_json::Value::Object(_)) => Ok(()),
            Some(other) => Err(Invalid(format!(
                "{name} is {}, where SPEC.md section 4 gives an object{}",
                json_kind(other),
                if name == "temperature" {
                    " (a file without temperature terms leaves the key out)"
                } else {
                    ""
                }
            ))),
            // (Required keys are there: the typed reader saw them.)
            None => Ok(()),
        }
    };
    object(Some(file), "the file")?;
    for key in ["instrument", "derivative", "temperature", "components"] {
        object(file.get(key), key)?;
    }
    let components = file.get("components");
    for c in Component::ALL {
        let e = components.and_then(|cs| cs.get(c.name()));
        object(e, c.name())?;
        for which in ["n", "m"] {
            let row = e.and_then(|e| e.get(which));
            object(row, &format!("{}.{which}", c.name()))?;
            for term in ["static_per_C", "offset_nT_per_C"] {
                if row
                    .and_then(|r| r.get(term))
                    .is_some_and(serde_json::Value::is_null)
                {
                    return Err(Invalid(format!(
                        "{}.{which}.{term} is null: a temperature term is a number, or left out for none",
                        c.name()
                    )));
                }
            }
        }
    }
    Ok(())
}

/// What kind of JSON value `v` is, in words.
fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// What a coefficient file that is JSON but not SPEC 4's is, in words.
const SHAPE: &str =
    "it is JSON, but not with the fields SPEC.md section 4 gives a coefficient file";

/// What is wrong with a coefficient file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CoefficientError {
    #[error("cannot read coefficient file {path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// Not JSON, or JSON of another shape; the parser's words are the details.
    #[error("{path} is not a coefficient file gradcal can read: {what} (open one gradcal wrote)")]
    Json {
        path: String,
        what: &'static str,
        #[source]
        parser: crate::error::Details,
    },
    #[error("coefficient file {path} is not valid")]
    Invalid {
        path: String,
        #[source]
        reason: Invalid,
    },
}

impl CoefficientFile {
    /// Baselines of the instrument the file was made for.
    pub fn baselines(&self) -> Baselines {
        Baselines {
            x_m: self.instrument.baseline_x_m,
            z_m: self.instrument.baseline_z_m,
        }
    }

    /// The baselines the formula divides by: the x and z components' own (`gxx`, `gxz`),
    /// within 10 % of the instrument's ([`Self::validate`]).
    pub fn component_baselines(&self) -> Baselines {
        Baselines {
            x_m: self.components.get(Component::Gxx).baseline_m,
            z_m: self.components.get(Component::Gxz).baseline_m,
        }
    }

    /// Checks everything SPEC.md section 4 requires beyond the JSON shape.
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.format != FORMAT {
            return Err(Invalid(format!(
                "format is {:?}, expected {FORMAT:?}",
                self.format
            )));
        }
        if self.version != VERSION && self.version != VERSION_TEMPERATURE {
            return Err(Invalid(format!(
                "version is {}, this reader knows {VERSION} and {VERSION_TEMPERATURE}",
                self.version
            )));
        }
        self.validate_temperature()?;
        if !(self.sample_rate_hz.is_finite()
            && self.sample_rate_hz > 0.0
            && self.sample_rate_hz <= MAX_RATE_HZ)
        {
            return Err(Invalid(format!(
                "sample_rate_hz must be above 0 and at most {MAX_RATE_HZ}, got {}",
                given(self.sample_rate_hz)
            )));
        }
        let d = &self.derivative;
        if d.method != SAVITZKY_GOLAY {
            return Err(Invalid(format!(
                "derivative.method is {:?}, expected {SAVITZKY_GOLAY:?}",
                d.method
            )));
        }
        if d.window < 3 || d.window.is_multiple_of(2) {
            return Err(Invalid(format!(
                "derivative.window must be odd and at least 3, got {}",
                d.window
            )));
        }
        if let Err(e) = crate::coefficients::savgol::SavitzkyGolay::new(
            d.window,
            d.polyorder,
            self.sample_rate_hz,
        ) {
            return Err(Invalid(format!("derivative: {e}")));
        }
        // (Echoed in warnings, escaped: a few characters, not megabytes.)
        let serial = self.instrument.serial.chars().count();
        if serial > MAX_SERIAL_CHARS {
            return Err(Invalid(format!(
                "instrument.serial is {serial} characters: a serial number is at most {MAX_SERIAL_CHARS}"
            )));
        }
        for (name, b) in [
            ("baseline_x_m", self.instrument.baseline_x_m),
            ("baseline_z_m", self.instrument.baseline_z_m),
        ] {
            crate::geometry::check_baseline_m(b).map_err(|e| format!("instrument.{name}: {e}"))?;
        }
        for c in Component::ALL {
            let e = self.components.get(c);
            let name = c.name();
            let (n, m) = c.pair();
            if e.pair != [n, m] {
                return Err(Invalid(format!(
                    "{name}.pair is {:?}, SPEC requires [{n}, {m}]",
                    e.pair
                )));
            }
            if e.field_axis != c.field_axis_name() {
                return Err(Invalid(format!(
                    "{name}.field_axis is {:?}, SPEC requires {:?}",
                    e.field_axis,
                    c.field_axis_name()
                )));
            }
            crate::geometry::check_baseline_m(e.baseline_m)
                .map_err(|err| format!("{name}.baseline_m: {err}"))?;
            let instrument = self.baselines().of(c);
            let direction = match c.baseline() {
                crate::geometry::Baseline::X => "baseline_x_m",
                crate::geometry::Baseline::Z => "baseline_z_m",
            };
            if (e.baseline_m / instrument - 1.0).abs() > MAX_BASELINE_SHARE {
                return Err(Invalid(format!(
                    "{name}.baseline_m is {} m and instrument.{direction} {} m: more than {} % apart, they are not one instrument's (the formula divides by the component's)",
                    given(e.baseline_m),
                    given(instrument),
                    MAX_BASELINE_SHARE * 100.0
                )));
            }
            if !(e.scale.is_finite() && e.scale >= 1.0 / MAX_SCALE && e.scale <= MAX_SCALE) {
                return Err(Invalid(format!(
                    "{name}.scale must be {} to {MAX_SCALE}, got {}",
                    1.0 / MAX_SCALE,
                    given(e.scale)
                )));
            }
            if !(e.offset_nt.is_finite() && e.offset_nt.abs() <= MAX_OFFSET_NT) {
                return Err(Invalid(format!(
                    "{name}.offset_nT must be a number of at most {} nT in size, got {}",
                    given(MAX_OFFSET_NT),
                    given(e.offset_nt)
                )));
            }
            for (which, row) in [("n", &e.n), ("m", &e.m)] {
                let values = row
                    .static_row
                    .iter()
                    .chain(row.derivatives.iter().flatten());
                if let Some(v) = values
                    .copied()
                    .find(|v| !(v.is_finite() && v.abs() <= MAX_ROW_TERM))
                {
                    return Err(Invalid(format!(
                        "{name}.{which} holds {}: every static and derivative term must be a number of at most {} in size",
                        given(v),
                        given(MAX_ROW_TERM)
                    )));
                }
                if row.derivatives.len() > d.polyorder {
                    return Err(Invalid(format!(
                        "{name}.{which} has derivative order {} but the filter's polyorder is {}",
                        row.derivatives.len(),
                        d.polyorder
                    )));
                }
                let u = c.field_axis();
                for (axis, &v) in row.static_row.iter().enumerate() {
                    let fits = if axis == u {
                        STATIC_OWN.contains(&v)
                    } else {
                        v.abs() <= MAX_STATIC_CROSS
                    };
                    if !fits {
                        return Err(Invalid(format!(
                            "{name}.{which}.static[{axis}] is {}: the term of the component's own axis ({}) takes {} to {}, each other axis's at most {MAX_STATIC_CROSS} in size (a real fluxgate's are within a few per cent of 1 and 0)",
                            given(v),
                            c.field_axis_name(),
                            STATIC_OWN.start(),
                            STATIC_OWN.end()
                        )));
                    }
                }
                for (j, terms) in row.derivatives.iter().enumerate() {
                    let most = MAX_LAG_S.powi(j as i32 + 1);
                    if let Some(v) = terms.iter().copied().find(|v| v.abs() > most) {
                        return Err(Invalid(format!(
                            "{name}.{which}.derivatives[{j}] holds {}: a term of order {} stands for a lag of at most {MAX_LAG_S} s only up to {} in size (a lag of a few ms gives 1e-3 at order 1)",
                            given(v),
                            j + 1,
                            given(most)
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// Whether any component carries a temperature term.
    pub fn has_temperature_terms(&self) -> bool {
        Component::ALL.iter().any(|&c| {
            let e = self.components.get(c);
            e.n.has_temperature_terms() || e.m.has_temperature_terms()
        })
    }

    /// The version SPEC.md section 4 gives this content: 2 with temperature, else 1.
    pub fn version_of_content(&self) -> u32 {
        if self.temperature.is_some() || self.has_temperature_terms() {
            VERSION_TEMPERATURE
        } else {
            VERSION
        }
    }

    /// The temperature rules of version 2: terms need the temperature object, version 1 has
    /// neither, and every number is in range.
    fn validate_temperature(&self) -> Result<(), Invalid> {
        let terms = self.has_temperature_terms();
        if self.version == VERSION && (terms || self.temperature.is_some()) {
            return Err(Invalid(
                "version 1 has no temperature terms: a file with `temperature`, `static_per_C` or `offset_nT_per_C` is version 2".to_string(),
            ));
        }
        let Some(t) = &self.temperature else {
            if terms {
                return Err(Invalid(
                    "the file has temperature terms but no `temperature` object saying the reference temperature they refer to".to_string(),
                ));
            }
            return Ok(());
        };
        let range = crate::log::temperature::READING_RANGE_C;
        let [lo, hi] = t.calibrated_c;
        for (name, v) in [
            ("temperature.reference_C", t.reference_c),
            ("temperature.calibrated_C[0]", lo),
            ("temperature.calibrated_C[1]", hi),
        ] {
            if !range.contains(&v) {
                return Err(Invalid(format!(
                    "{name} must be a temperature between {} and {} degrees C, got {}",
                    range.start(),
                    range.end(),
                    given(v)
                )));
            }
        }
        if lo > hi {
            return Err(Invalid(format!(
                "temperature.calibrated_C is [{lo}, {hi}]: the lowest must come first"
            )));
        }
        for c in Component::ALL {
            let e = self.components.get(c);
            for (which, row) in [("n", &e.n), ("m", &e.m)] {
                if let Some(v) = row
                    .static_per_c
                    .iter()
                    .flatten()
                    .find(|v| !(v.is_finite() && v.abs() <= MAX_STATIC_PER_C))
                {
                    return Err(Invalid(format!(
                        "{}.{which}.static_per_C holds {}: each term must be a number of at most {MAX_STATIC_PER_C} per degree in size",
                        c.name(),
                        given(*v)
                    )));
                }
                if let Some(v) = row
                    .offset_nt_per_c
                    .filter(|v| !(v.is_finite() && v.abs() <= MAX_OFFSET_NT_PER_C))
                {
                    return Err(Invalid(format!(
                        "{}.{which}.offset_nT_per_C is {}: it must be a number of at most {MAX_OFFSET_NT_PER_C} nT per degree in size",
                        c.name(),
                        given(v)
                    )));
                }
            }
        }
        Ok(())
    }

    /// Reads and validates a file.
    pub fn read(path: &Path) -> Result<CoefficientFile, CoefficientError> {
        let shown = path.display().to_string();
        // A coefficient file is a few tens of KiB: a larger one is not one, and its contents
        // must not be echoed into an error message.
        let bytes = crate::fsutil::read_small_input(path, MAX_FILE_BYTES)
            .map_err(|source| CoefficientError::Io {
                path: shown.clone(),
                source,
            })?
            .ok_or_else(|| CoefficientError::Invalid {
                path: shown.clone(),
                reason: Invalid(format!(
                    "it is over {} MiB; a coefficient file is a few tens of KiB",
                    MAX_FILE_BYTES >> 20
                )),
            })?;
        Self::from_slice(&bytes, &shown)
    }

    /// Parses and validates file contents; `path` only names the source in errors.
    pub fn from_slice(bytes: &[u8], path: &str) -> Result<CoefficientFile, CoefficientError> {
        // (A byte-order mark, as some editors write, is not JSON's but harmless.)
        let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
        let json_error = |what, e: serde_json::Error| CoefficientError::Json {
            path: path.to_string(),
            what,
            parser: crate::error::Details(e.to_string()),
        };
        let file: CoefficientFile = serde_json::from_slice(bytes).map_err(|e| {
            // Whether it is JSON at all is asked of a parser that takes any JSON (the typed
            // one says a file of brackets has the wrong shape, and an array of the wrong
            // length is a syntax error to it); text that is not UTF-8 is no JSON either.
            if std::str::from_utf8(bytes).is_err() {
                return json_error("it is not UTF-8 text (another kind of file, or damaged)", e);
            }
            match serde_json::from_slice::<serde::de::IgnoredAny>(bytes) {
                Ok(_) => json_error(SHAPE, e),
                Err(any) if any.classify() == serde_json::error::Category::Eof => {
                    json_error("it ends before its JSON does (cut off?)", any)
                }
                Err(any) => json_error(
                    "it is not JSON text (another kind of file, or damaged)",
                    any,
                ),
            }
        })?;
        let invalid = |reason| CoefficientError::Invalid {
            path: path.to_string(),
            reason,
        };
        // (It parsed as the typed file, so it parses as any JSON.)
        let any: serde_json::Value =
            serde_json::from_slice(bytes).map_err(|e| json_error(SHAPE, e))?;
        shapes_as_spec_gives(&any).map_err(invalid)?;
        file.validate().map_err(invalid)?;
        Ok(file)
    }

    /// Writes the file atomically (temp file in the same folder, then rename).
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        // Never over a log (the app asked only "Replace it?", and a ground log went).
        crate::fsutil::not_a_log(path, "the coefficient file")?;
        // Never a file the reader would refuse.
        self.validate().map_err(|e| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("the coefficients are not valid, nothing written: {e}"),
            )
        })?;
        let mut json = serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?;
        json.push(b'\n');
        crate::fsutil::write_atomically(path, &json)
    }
}

/// The current time as SPEC.md's `created_utc` (RFC 3339, seconds, `Z`).
pub fn now_utc() -> String {
    humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    const SPEC_EXAMPLE_COMPONENT: &str = r#"{
      "pair": [0, 2], "field_axis": "x", "baseline_m": 0.1,
      "n": {"static": [1.0, 0.0, 0.0], "derivatives": []},
      "m": {"static": [0.99, 0.002, -0.001], "derivatives": [[0.0011, 0.0, 0.0]]},
      "offset_nT": -12.3,
      "scale": 1.0021
    }"#;

    fn example(components: &str) -> String {
        format!(
            r#"{{
  "format": "gradcal.coefficients", "version": 1, "created_utc": "2026-12-13T10:00:00Z",
  "instrument": {{"serial": "GT-0042", "baseline_x_m": 0.1, "baseline_z_m": 0.1}},
  "sample_rate_hz": 40.0,
  "derivative": {{"method": "savitzky-golay", "window": 7, "polyorder": 3}},
  "components": {components}
}}"#
        )
    }

    fn all_six(gxx: &str) -> String {
        let other = |pair: &str, axis: &str| {
            // (Each fluxgate's row along the component's own axis.)
            let row = match axis {
                "x" => "[1,0,0]",
                "y" => "[0,1,0]",
                _ => "[0,0,1]",
            };
            format!(
                r#"{{"pair": {pair}, "field_axis": "{axis}", "baseline_m": 0.1,
                "n": {{"static": {row}, "derivatives": []}}, "m": {{"static": {row}, "derivatives": []}},
                "offset_nT": 0, "scale": 1}}"#
            )
        };
        format!(
            r#"{{"gxx": {gxx}, "gyx": {}, "gzx": {}, "gxz": {}, "gyz": {}, "gzz": {}}}"#,
            other("[0,2]", "y"),
            other("[0,2]", "z"),
            other("[1,3]", "x"),
            other("[1,3]", "y"),
            other("[1,3]", "z")
        )
    }

    /// The SPEC example as a file, for other modules' tests.
    pub(crate) fn example_file() -> CoefficientFile {
        let text = example(&all_six(SPEC_EXAMPLE_COMPONENT));
        CoefficientFile::from_slice(text.as_bytes(), "example.json").unwrap()
    }

    #[test]
    fn reads_the_spec_example() {
        let text = example(&all_six(SPEC_EXAMPLE_COMPONENT));
        let file = CoefficientFile::from_slice(text.as_bytes(), "example.json").unwrap();
        assert_eq!(file.components.gxx.m.derivatives, vec![[0.0011, 0.0, 0.0]]);
        assert_eq!(file.components.gxx.offset_nt, -12.3);
        // Written back, it reads the same.
        let again = serde_json::to_vec(&file).unwrap();
        assert_eq!(CoefficientFile::from_slice(&again, "again").unwrap(), file);
    }

    #[test]
    fn rejects_what_spec_forbids_with_a_reason() {
        let missing = example(r#"{"gxx": {}}"#);
        let err = CoefficientFile::from_slice(missing.as_bytes(), "x.json").unwrap_err();
        assert!(crate::error::chain(&err).contains("x.json"), "{err}");

        let wrong_pair = example(&all_six(
            &SPEC_EXAMPLE_COMPONENT.replace("[0, 2]", "[2, 0]"),
        ));
        let err = CoefficientFile::from_slice(wrong_pair.as_bytes(), "x.json").unwrap_err();
        assert!(crate::error::chain(&err).contains("gxx.pair"), "{err}");

        let deep = example(&all_six(
            &SPEC_EXAMPLE_COMPONENT
                .replace("[[0.0011, 0.0, 0.0]]", "[[0,0,0],[0,0,0],[0,0,0],[0,0,0]]"),
        ));
        let err = CoefficientFile::from_slice(deep.as_bytes(), "x.json").unwrap_err();
        assert!(crate::error::chain(&err).contains("polyorder"), "{err}");

        let err = CoefficientFile::from_slice(b"{not json", "x.json").unwrap_err();
        assert!(crate::error::chain(&err).contains("x.json"), "{err}");
        assert!(err.to_string().contains("it is not JSON text"), "{err}");

        // A term's key misspelled is refused, not taken as no term.
        let misspelled = example(&all_six(&SPEC_EXAMPLE_COMPONENT.replace(
            r#""derivatives": []}"#,
            r#""derivatives": [], "offset_nT_per_c": 0.1}"#,
        )));
        let err = CoefficientFile::from_slice(misspelled.as_bytes(), "x.json").unwrap_err();
        assert!(
            crate::error::chain(&err).contains("unknown field `offset_nT_per_c`"),
            "{}",
            crate::error::chain(&err)
        );
        // A row of four is JSON of another shape, not "not JSON".
        let long = example(&all_six(
            &SPEC_EXAMPLE_COMPONENT.replace("[1.0, 0.0, 0.0]", "[1.0, 0.0, 0.0, 0.0]"),
        ));
        let err = CoefficientFile::from_slice(long.as_bytes(), "x.json").unwrap_err();
        assert!(
            err.to_string()
                .contains("it is JSON, but not with the fields"),
            "{err}"
        );
        // Brackets that never close are cut-off JSON, bytes that are not UTF-8 no JSON text.
        let brackets = "[".repeat(100_000);
        let err = CoefficientFile::from_slice(brackets.as_bytes(), "x.json").unwrap_err();
        assert!(
            err.to_string().contains("ends before its JSON does"),
            "{err}"
        );
        let err = CoefficientFile::from_slice(b"{\"format\": \"\xff\"}", "x.json").unwrap_err();
        assert!(err.to_string().contains("it is not UTF-8 text"), "{err}");
    }

    #[test]
    fn a_byte_order_mark_is_read_past() {
        let text = example(&all_six(SPEC_EXAMPLE_COMPONENT));
        let marked = [b"\xEF\xBB\xBF".as_slice(), text.as_bytes()].concat();
        assert_eq!(
            CoefficientFile::from_slice(&marked, "bom.json").unwrap(),
            example_file()
        );
    }

    /// The SPEC example as version 2: a temperature object and terms on gxx's `n`.
    pub(crate) fn example_version_2() -> serde_json::Value {
        let mut v: serde_json::Value =
            serde_json::from_str(&example(&all_six(SPEC_EXAMPLE_COMPONENT))).unwrap();
        v["version"] = 2.into();
        v["temperature"] = serde_json::json!({"reference_C": 12.0, "calibrated_C": [2.5, 21.0]});
        v["components"]["gxx"]["n"]["static_per_C"] = serde_json::json!([1e-5, 0, 0]);
        v["components"]["gxx"]["n"]["offset_nT_per_C"] = 0.1.into();
        v
    }

    #[test]
    fn a_version_2_file_has_objects_and_numbers_where_spec_gives_them() {
        let read = |v: &serde_json::Value| {
            CoefficientFile::from_slice(&serde_json::to_vec(v).unwrap(), "x.json")
        };
        let good = example_version_2();
        let file = read(&good).expect("the version 2 example");
        assert_eq!(file.components.gxx.n.offset_nt_per_c, Some(0.1));
        assert_eq!(file.temperature.as_ref().unwrap().reference_c, 12.0);
        let refused = |edit: &dyn Fn(&mut serde_json::Value), says: &str| {
            let mut v = good.clone();
            edit(&mut v);
            let words = crate::error::chain(&read(&v).unwrap_err());
            assert!(words.contains(says), "{says:?} not in {words}");
        };
        // The typed reader alone takes an array for the object, its fields in order.
        refused(
            &|v| v["temperature"] = serde_json::json!([12.0, [2.5, 21.0]]),
            "temperature is an array, where SPEC.md section 4 gives an object",
        );
        refused(
            &|v| v["temperature"] = serde_json::Value::Null,
            "temperature is null, where SPEC.md section 4 gives an object (a file without temperature terms leaves the key out)",
        );
        refused(
            &|v| v["components"]["gyz"]["m"] = serde_json::json!([[0, 1, 0], []]),
            "gyz.m is an array",
        );
        // A null term is not an absent one (gradcal writes a NaN figure as null).
        refused(
            &|v| v["components"]["gxx"]["n"]["offset_nT_per_C"] = serde_json::Value::Null,
            "gxx.n.offset_nT_per_C is null: a temperature term is a number, or left out for none",
        );
        refused(
            &|v| v["components"]["gzz"]["m"]["static_per_C"] = serde_json::Value::Null,
            "gzz.m.static_per_C is null",
        );
        // A key the temperature object does not have: a later version's term, not passed over.
        refused(
            &|v| v["temperature"]["quadratic_per_C2"] = 1e-8.into(),
            "unknown field `quadratic_per_C2`",
        );
    }

    /// Values a file may hold by its shape but no calibration of a real instrument gives:
    /// each refused with the figures, where the formula would give a wrong survey silently.
    #[test]
    fn a_file_no_calibration_gives_is_refused() {
        let refused = |edit: &dyn Fn(&mut serde_json::Value), says: &str| {
            let mut v: serde_json::Value =
                serde_json::from_str(&example(&all_six(SPEC_EXAMPLE_COMPONENT))).unwrap();
            edit(&mut v);
            let text = serde_json::to_vec(&v).unwrap();
            let err = CoefficientFile::from_slice(&text, "x.json").unwrap_err();
            let words = crate::error::chain(&err);
            assert!(words.contains(says), "{says:?} not in {words}");
        };
        refused(
            &|v| v["components"]["gxx"]["baseline_m"] = 0.2.into(),
            "gxx.baseline_m is 0.2 m and instrument.baseline_x_m 0.1 m: more than 10 % apart",
        );
        refused(
            &|v| v["instrument"]["baseline_z_m"] = 0.05.into(),
            "gxz.baseline_m is 0.1 m and instrument.baseline_z_m 0.05 m",
        );
        refused(
            &|v| v["components"]["gxx"]["scale"] = (-1.0).into(),
            "gxx.scale must be 0.1 to 10, got -1",
        );
        refused(
            &|v| v["components"]["gxx"]["n"]["static"] = serde_json::json!([0, 0, 0]),
            "gxx.n.static[0] is 0: the term of the component's own axis (x) takes 0.5 to 2",
        );
        refused(
            &|v| v["components"]["gzx"]["m"]["static"] = serde_json::json!([0.6, 0, 1]),
            "gzx.m.static[0] is 0.6",
        );
        refused(
            &|v| v["instrument"]["serial"] = "x".repeat(300).into(),
            "instrument.serial is 300 characters",
        );
        // Derivative terms no lag gives (a lag of a few ms is 1e-3 at order 1).
        refused(
            &|v| {
                v["sample_rate_hz"] = 1e5.into();
                v["derivative"] =
                    serde_json::json!({"method": "savitzky-golay", "window": 11, "polyorder": 10});
                v["components"]["gxx"]["m"]["derivatives"] =
                    serde_json::json!(vec![[1e6, 0.0, 0.0]; 10]);
            },
            "gxx.m.derivatives[0] holds 1000000: a term of order 1 stands for a lag of at most 1 s only up to 1 in size",
        );
        refused(
            &|v| {
                v["components"]["gxx"]["m"]["derivatives"] =
                    serde_json::json!([[0.01, 0, 0], [0, 0, 2.0]])
            },
            "gxx.m.derivatives[1] holds 2: a term of order 2",
        );
    }
}
