//! The coefficient file's `quality` section as types: what a calibration writes there, and
//! what the report reads back (docs/FORMATS.md, "The coefficient file"). The quality part of
//! `assets/coefficients.schema.json` is generated from these types ([`schema`]); a test keeps
//! the committed schema equal to it.
//!
//! The section is written through a `serde_json::Value`, so its keys are in sorted order, as
//! the files have always had them, and read back through `lenient::Lenient`, so a figure
//! the solver could not compute (written as `null`) reads back as NaN.

mod lenient;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::ground::mixing::{FrameSource, MixingFit, OffsetChange};
use super::ground::{self, ExportedModel};
use super::{joint, stage1};
use crate::coefficients::validation::Validation;
use crate::solve::warning::Warning;

/// The `quality` section of a calibration (both stages).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Quality {
    /// Which ground model the components hold.
    pub ground_model: ExportedModel,
    /// Where the corrected tensor's frame comes from.
    pub frame_source: FrameSource,
    /// The exported model's offset change since the flight (fitted on the ground, not
    /// exported).
    pub offset_change: Vec<OffsetChange>,
    pub stage1: stage1::Report,
    pub joint: joint::Report,
    pub stage2: ground::Report,
    /// The full-tensor mixing fit, when there was one (null when not).
    pub full_tensor: Option<MixingFit>,
    /// Everything the user should know, each once.
    pub warnings: Vec<Warning>,
    /// The exported file and the scale-only one on a log whose truth is known (`--batch
    /// --validate`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<Validations>,
}

/// The `quality` section of a stage-1-only file (nothing else: a calibration's section with
/// a figure missing must not pass as one).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Stage1Quality {
    pub stage1: stage1::Report,
}

/// The coefficient files of one calibration on a validation log.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Validations {
    /// The validation log's file name.
    pub log: Option<String>,
    /// The exported file's figures when it holds the full-tensor model.
    #[serde(
        rename = "full-tensor",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub full_tensor: Option<Validation>,
    /// The scale-only file's figures (the exported file's when it holds that model).
    #[serde(rename = "scale-only")]
    pub scale_only: Validation,
}

impl Validations {
    /// The exported file's figures.
    pub fn exported(&self) -> &Validation {
        self.full_tensor.as_ref().unwrap_or(&self.scale_only)
    }
}

/// Figures of both stages (docs/FORMATS.md, "The coefficient file"), or of stage 1 alone in a
/// stage-1-only file. Generated from gradcal's types (`src/solve/quality/`); every number may
/// be null (a figure that could not be computed: serde_json writes NaN as null).
#[derive(JsonSchema)]
#[serde(untagged)]
#[allow(dead_code)] // only its schema is used
enum AnyQuality {
    Calibration(Box<Quality>),
    Stage1(Stage1Quality),
}

impl Quality {
    /// As the file holds it.
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).expect("quality figures are plain data")
    }

    /// A file's section read back; an error names what does not fit (a field missing or of
    /// another type: a file of another tool or of another version of gradcal).
    pub fn from_value(v: &Value) -> Result<Quality, serde_json::Error> {
        Quality::deserialize(lenient::Lenient(v))
    }
}

impl Stage1Quality {
    /// As the file holds it.
    pub fn to_value(&self) -> Value {
        serde_json::to_value(self).expect("quality figures are plain data")
    }
}

/// The JSON schema of the `quality` section (either kind) and its definitions (named after
/// the types, so capitalised: the committed schema's hand-written definitions are lower case).
pub fn schema() -> (Value, serde_json::Map<String, Value>) {
    let mut schema =
        serde_json::to_value(schemars::schema_for!(AnyQuality)).expect("a schema is plain data");
    allow_null_numbers(&mut schema);
    let Value::Object(mut root) = schema else {
        unreachable!("a schema is an object")
    };
    for key in ["$schema", "title"] {
        root.remove(key);
    }
    let defs = match root.remove("$defs") {
        Some(Value::Object(defs)) => defs,
        _ => serde_json::Map::new(),
    };
    (Value::Object(root), defs)
}

/// `schema` put into the whole file's schema: as `properties.quality`, its definitions beside
/// the hand-written ones (a generated one no longer generated is dropped).
pub fn into_file_schema(file_schema: &mut Value) {
    let (quality, defs) = schema();
    file_schema["properties"]["quality"] = quality;
    let all = file_schema["$defs"]
        .as_object_mut()
        .expect("the file schema has definitions");
    all.retain(|name, _| !is_generated(name) || defs.contains_key(name));
    all.extend(defs);
}

fn is_generated(name: &str) -> bool {
    name.starts_with(|c: char| c.is_ascii_uppercase())
}

/// serde_json writes a NaN as `null`: every number in the schema may be null.
fn allow_null_numbers(v: &mut Value) {
    match v {
        Value::Object(map) => {
            if map.get("type") == Some(&Value::from("number")) {
                map.insert("type".into(), serde_json::json!(["number", "null"]));
            }
            for child in map.values_mut() {
                allow_null_numbers(child);
            }
        }
        Value::Array(items) => items.iter_mut().for_each(allow_null_numbers),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE_SCHEMA: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/coefficients.schema.json"
    );

    /// The committed schema's quality part is the one the types give. After changing a type,
    /// `GRADCAL_WRITE_SCHEMA=1 cargo test --lib committed_schema` writes it.
    #[test]
    fn the_committed_schema_is_the_one_the_types_give() {
        let text = std::fs::read_to_string(FILE_SCHEMA).unwrap();
        let committed: Value = serde_json::from_str(&text).unwrap();
        let mut generated = committed.clone();
        into_file_schema(&mut generated);
        if std::env::var_os("GRADCAL_WRITE_SCHEMA").is_some() {
            let out = serde_json::to_string_pretty(&generated).unwrap() + "\n";
            std::fs::write(FILE_SCHEMA, out).unwrap();
            return;
        }
        assert!(
            committed == generated,
            "assets/coefficients.schema.json is not what the quality types give: run \
             GRADCAL_WRITE_SCHEMA=1 cargo test --lib committed_schema, and read the diff"
        );
    }

    /// A real calibration's section (see `report::page`'s tests for how it is made) reads back
    /// and writes out as it was, its nulls (NaN figures) included.
    #[test]
    fn a_calibrations_section_reads_back_as_it_was_written() {
        let v: Value = serde_json::from_str(include_str!("example.json")).unwrap();
        let q = Quality::from_value(&v).unwrap();
        assert_eq!(q.to_value(), v);
        assert!(q.validation.as_ref().unwrap().full_tensor.is_some());
        // A stage-1-only section is not a calibration's.
        let stage1 = Stage1Quality {
            stage1: q.stage1.clone(),
        };
        let e = Quality::from_value(&stage1.to_value()).unwrap_err();
        assert!(e.to_string().contains("missing field"), "{e}");
    }

    #[test]
    fn the_schema_names_every_figure_and_lets_a_number_be_null() {
        let (quality, defs) = schema();
        assert_eq!(quality["anyOf"].as_array().unwrap().len(), 2);
        let stage1 = &defs["Stage1Report"]["properties"];
        for field in [
            "selection",
            "samples_used",
            "excluded_s",
            "components",
            "ct",
        ] {
            assert!(stage1.get(field).is_some(), "{field}");
        }
        assert_eq!(
            defs["CtFit"]["properties"]["rms_after_nt_m"]["type"],
            serde_json::json!(["number", "null"])
        );
    }
}
