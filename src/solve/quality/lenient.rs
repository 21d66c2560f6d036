//! Reading back what serde_json wrote: it writes a NaN number as `null`, which an `f64`'s own
//! reader refuses. [`Lenient`] reads a `serde_json::Value` as `Value` itself does, except that
//! a `null` where a number is wanted is NaN. So a figure the solver could not compute reads back
//! as the NaN it was, and every other mismatch (a missing field, a renamed one, a string for a
//! number) is still an error.
//!
//! Limits: a `null` read through `deserialize_any` is a unit, so a NaN inside a type that
//! serde reads by buffering (`#[serde(untagged)]`, `flatten`, internally tagged enums) does not
//! read back; the quality types use none. An `Option<f64>` written as `Some(NaN)` reads back as
//! `None` (both print as a dash).

use serde::de::value::{MapAccessDeserializer, MapDeserializer, SeqDeserializer};
use serde::de::{self, IntoDeserializer, Visitor};
use serde_json::{Error, Value};

/// A `Value` to deserialize, `null` numbers read as NaN.
pub struct Lenient<'a>(pub &'a Value);

impl<'de> IntoDeserializer<'de, Error> for Lenient<'_> {
    type Deserializer = Self;

    fn into_deserializer(self) -> Self {
        self
    }
}

impl<'de> de::Deserializer<'de> for Lenient<'_> {
    type Error = Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
        match self.0 {
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Number(n) => n.deserialize_any(visitor),
            Value::String(s) => visitor.visit_str(s),
            Value::Array(items) => {
                let mut seq = SeqDeserializer::new(items.iter().map(Lenient));
                let value = visitor.visit_seq(&mut seq)?;
                seq.end()?;
                Ok(value)
            }
            Value::Object(entries) => {
                let mut map =
                    MapDeserializer::new(entries.iter().map(|(k, v)| (k.as_str(), Lenient(v))));
                let value = visitor.visit_map(&mut map)?;
                map.end()?;
                Ok(value)
            }
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
        match self.0 {
            Value::Null => visitor.visit_f64(f64::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
        self.deserialize_f64(visitor)
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Error> {
        match self.0 {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, Error> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Error> {
        match self.0 {
            Value::String(s) => visitor.visit_enum(s.as_str().into_deserializer()),
            Value::Object(entries) if entries.len() == 1 => {
                visitor.visit_enum(MapAccessDeserializer::new(MapDeserializer::new(
                    entries.iter().map(|(k, v)| (k.as_str(), Lenient(v))),
                )))
            }
            other => Err(de::Error::invalid_type(unexpected(other), &"an enum")),
        }
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string bytes byte_buf unit
        unit_struct seq tuple tuple_struct map struct identifier ignored_any
    }
}

fn unexpected(v: &Value) -> de::Unexpected<'_> {
    match v {
        Value::Null => de::Unexpected::Unit,
        Value::Bool(b) => de::Unexpected::Bool(*b),
        Value::Number(_) => de::Unexpected::Other("a number"),
        Value::String(s) => de::Unexpected::Str(s),
        Value::Array(_) => de::Unexpected::Seq,
        Value::Object(_) => de::Unexpected::Map,
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use super::*;

    #[derive(Debug, Deserialize, PartialEq)]
    struct Row {
        x: f64,
        pair: [f64; 2],
        maybe: Option<f64>,
        n: usize,
        name: String,
        kind: Kind,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "kebab-case")]
    enum Kind {
        FullTensor,
        ScaleOnly,
    }

    fn read(v: Value) -> Result<Row, Error> {
        Row::deserialize(Lenient(&v))
    }

    #[test]
    fn a_null_number_is_nan_and_everything_else_reads_as_value_does() {
        let v = serde_json::json!({
            "x": null, "pair": [1.5, null], "maybe": null, "n": 3, "name": "a", "kind": "scale-only"
        });
        let row = read(v).unwrap();
        assert!(row.x.is_nan() && row.pair[1].is_nan());
        assert_eq!(row.pair[0], 1.5);
        assert_eq!(row.maybe, None);
        assert_eq!(
            (row.n, row.name.as_str(), &row.kind),
            (3, "a", &Kind::ScaleOnly)
        );
    }

    #[test]
    fn what_is_wrong_stays_an_error() {
        let good = serde_json::json!({
            "x": 1.0, "pair": [1.0, 2.0], "maybe": 2.0, "n": 3, "name": "a", "kind": "full-tensor"
        });
        assert_eq!(read(good.clone()).unwrap().maybe, Some(2.0));
        for (pointer, bad) in [
            ("/x", serde_json::json!("1")),
            ("/pair", serde_json::json!([1.0, 2.0, 3.0])),
            ("/n", Value::Null),
            ("/n", serde_json::json!(-1)),
            ("/kind", serde_json::json!("mixed")),
        ] {
            let mut v = good.clone();
            *v.pointer_mut(pointer).unwrap() = bad.clone();
            assert!(read(v).is_err(), "{pointer} = {bad} was read");
        }
        let mut missing = good;
        missing.as_object_mut().unwrap().remove("name");
        let e = read(missing).unwrap_err().to_string();
        assert!(e.contains("name"), "{e}");
    }
}
