//! Each head's temperature terms as measured elsewhere (a thermal chamber, the maker's test
//! certificate), the priors of the joint fit in place of the datasheet's range
//! (`--head-terms FILE`, docs/FORMATS.md "A head-terms file").
//!
//! The two logs see how a pair's terms split between its two heads only through the heads'
//! temperature difference, a few tenths of a degree, so each head's own terms stay near their
//! priors (docs/METHOD.md, "What is left is the split between the heads"): with the datasheet's
//! range as the prior, the survey pays that range times the change of the heads' difference.
//! Measured terms are a prior as narrow as their measurement; the logs still move them as far
//! as they determine them.
//!
//! The file has the shape of the coefficient file's `quality.joint.temperature.heads`, each
//! head's scale terms relative per degree and offset terms nT per degree, each with its sigma:
//!
//! ```json
//! {"format": "gradcal.head-terms", "version": 1, "heads": [
//!   {"head": 0, "scale_per_C": [-1.2e-5, 4.0e-6, 9.0e-6], "scale_per_C_sigma": [2e-6, 2e-6, 2e-6],
//!    "offset_nT_per_C": [0.05, -0.11, 0.02], "offset_nT_per_C_sigma": [0.02, 0.02, 0.02],
//!    "core_lag_s": 152.0},
//!   ...]}
//! ```
//!
//! `core_lag_s`, how long the head's core lags its temperature sensor (a chamber's step
//! response), is optional, but given for all four heads or for none. Given, each head lags by
//! its lag's difference from the four heads' mean about the lag the logs choose (or
//! `--core-lag-s`): the logs tell one head's lag from another's hardly at all (docs/METHOD.md,
//! "One lag for all heads"), and a chamber that steps the four heads alike measures their
//! differences better than the lag itself, of which a few seconds' error costs the survey more
//! than the logs' own choice.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::terms::HeadTerms;
use crate::decimal::given;
use crate::error::Invalid;

/// The `format` a head-terms file names.
pub const FORMAT: &str = "gradcal.head-terms";

/// A head-terms file is a few kB: a larger one is not one.
const MAX_FILE_BYTES: u64 = 1 << 20;

/// The largest scale term (relative per degree) and offset term (nT per degree) a file may
/// give: a thousand ppm and 100 nT, far beyond any fluxgate's ...
const MAX_SCALE_PER_C: f64 = 1e-3;
const MAX_OFFSET_NT_PER_C: f64 = 100.0;
/// ... and the narrowest sigmas: a measurement is never exact, and a prior of no width would
/// make the fit's normal equations singular in all but name.
const MIN_SCALE_SIGMA: f64 = 1e-8;
const MIN_OFFSET_SIGMA: f64 = 1e-4;

/// The longest core lag a file may give, s (as `--core-lag-s` may).
const MAX_LAG_S: f64 = 3600.0;

/// The keys a head of the file has: a misspelt one is refused, not ignored (a `core_lag`
/// would otherwise drop the lags without a word).
const HEAD_KEYS: [&str; 6] = [
    "head",
    "scale_per_C",
    "scale_per_C_sigma",
    "offset_nT_per_C",
    "offset_nT_per_C_sigma",
    "core_lag_s",
];

/// One head as measured: its terms per axis with their one-sigma (as the coefficient file's
/// `quality.joint.temperature.heads` gives them) and, optionally, its core's lag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredHead {
    #[serde(flatten)]
    pub terms: HeadTerms,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub core_lag_s: Option<f64>,
}

/// Head `h` of checked heads ([`check`]: each of the four once, in any order).
pub fn head(heads: &[MeasuredHead], h: usize) -> &MeasuredHead {
    heads
        .iter()
        .find(|m| m.terms.head == h)
        .expect("checked heads have each head")
}

/// Each head's core lag, s, when checked heads give them (all or none).
pub fn lags(heads: &[MeasuredHead]) -> Option<[f64; 4]> {
    let lag = |h: usize| heads.iter().find(|m| m.terms.head == h)?.core_lag_s;
    Some([lag(0)?, lag(1)?, lag(2)?, lag(3)?])
}

/// The four heads' terms of the file at `path`, in head order, checked ([`check`]).
pub fn read(path: &Path) -> Result<Vec<MeasuredHead>, Invalid> {
    let shown = path.display();
    let bytes = crate::fsutil::read_small_input(path, MAX_FILE_BYTES)
        .map_err(|e| Invalid(format!("cannot read the head-terms file {shown}: {e}")))?
        .ok_or_else(|| {
            Invalid(format!(
                "{shown} is over {} MiB: a head-terms file is a few kB",
                MAX_FILE_BYTES >> 20
            ))
        })?;
    let not_one = |why: String| {
        Invalid(format!(
            "{shown} is not a head-terms file (JSON with \"format\": \"{FORMAT}\", \"version\": 1 and the four heads' terms; docs/FORMATS.md): {why}"
        ))
    };
    // (A byte-order mark, as some editors write, is not JSON's but harmless.)
    let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&bytes);
    // (A key twice in one object would be read as its last, silently: refused first.)
    serde_json::from_slice::<Unique>(text).map_err(|e| not_one(e.to_string()))?;
    let value: serde_json::Value =
        serde_json::from_slice(text).map_err(|e| not_one(e.to_string()))?;
    let top = value
        .as_object()
        .ok_or_else(|| not_one("it is not a JSON object".into()))?;
    let format = top.get("format").and_then(|v| v.as_str());
    if format != Some(FORMAT) {
        return Err(match format {
            Some(f) => Invalid(format!(
                "{shown} is a {f:?} file, not a head-terms file ({FORMAT:?})"
            )),
            None => not_one("it has no \"format\"".into()),
        });
    }
    match top.get("version").map(|v| (v, v.as_u64())) {
        Some((_, Some(1))) => {}
        Some((_, Some(v))) => {
            return Err(Invalid(format!(
                "{shown} is a head-terms file of version {v}; this gradcal reads version 1"
            )));
        }
        Some((v, None)) => {
            return Err(not_one(format!(
                "its \"version\" is {v}: give it as the whole number 1"
            )));
        }
        None => return Err(not_one("it has no \"version\"".into())),
    }
    let listed = top
        .get("heads")
        .and_then(|v| v.as_array())
        .ok_or_else(|| not_one("it has no \"heads\" list".into()))?;
    let mut heads = Vec::new();
    for (i, h) in listed.iter().enumerate() {
        let keys = h
            .as_object()
            .ok_or_else(|| not_one(format!("its heads[{i}] is not an object")))?;
        if let Some(k) = keys.keys().find(|k| !HEAD_KEYS.contains(&k.as_str())) {
            return Err(not_one(format!(
                "its heads[{i}] has a key {k:?}, none of {HEAD_KEYS:?}"
            )));
        }
        heads.push(
            serde_json::from_value::<MeasuredHead>(h.clone())
                .map_err(|e| not_one(format!("its heads[{i}]: {e}")))?,
        );
    }
    heads.sort_by_key(|h| h.terms.head);
    check(&heads).map_err(|e| Invalid(format!("{shown}: {}", e.0)))?;
    Ok(heads)
}

/// Any JSON value, refused where one object has a key twice.
struct Unique;

impl<'de> serde::Deserialize<'de> for Unique {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Unique, D::Error> {
        d.deserialize_any(Unique)
    }
}

impl<'de> serde::de::Visitor<'de> for Unique {
    type Value = Unique;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_i64<E>(self, _: i64) -> Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_u64<E>(self, _: u64) -> Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_f64<E>(self, _: f64) -> Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_str<E>(self, _: &str) -> Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_unit<E>(self) -> Result<Unique, E> {
        Ok(Unique)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut a: A) -> Result<Unique, A::Error> {
        while a.next_element::<Unique>()?.is_some() {}
        Ok(Unique)
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut a: A) -> Result<Unique, A::Error> {
        let mut seen = std::collections::HashSet::new();
        while let Some(key) = a.next_key::<String>()? {
            if !seen.insert(key.clone()) {
                return Err(serde::de::Error::custom(format!(
                    "the key {key:?} twice in one object"
                )));
            }
            a.next_value::<Unique>()?;
        }
        Ok(Unique)
    }
}

/// Whether `heads` are the four heads, each once (in any order), each term a number a
/// fluxgate may have and each sigma above zero (a settings file from outside may say
/// anything).
pub fn check(heads: &[MeasuredHead]) -> Result<(), Invalid> {
    let mut which: Vec<usize> = heads.iter().map(|h| h.terms.head).collect();
    which.sort_unstable();
    if which != [0, 1, 2, 3] {
        return Err(Invalid(format!(
            "the head terms must be of heads 0, 1, 2 and 3, once each, got heads {which:?}"
        )));
    }
    let with_lag = heads.iter().filter(|h| h.core_lag_s.is_some()).count();
    if with_lag != 0 && with_lag != heads.len() {
        return Err(Invalid(format!(
            "{with_lag} of the 4 heads give a core_lag_s: give it for every head or for none"
        )));
    }
    for m in heads {
        if let Some(v) = m
            .core_lag_s
            .filter(|v| !(v.is_finite() && (0.0..=MAX_LAG_S).contains(v)))
        {
            return Err(Invalid(format!(
                "head {}'s core_lag_s is {}: it must be a number of seconds from 0 to {MAX_LAG_S}",
                m.terms.head,
                given(v)
            )));
        }
        let h = &m.terms;
        let terms = [
            ("scale_per_C", &h.scale_per_c, MAX_SCALE_PER_C, 0.0),
            (
                "scale_per_C_sigma",
                &h.scale_per_c_sigma,
                MAX_SCALE_PER_C,
                MIN_SCALE_SIGMA,
            ),
            (
                "offset_nT_per_C",
                &h.offset_nt_per_c,
                MAX_OFFSET_NT_PER_C,
                0.0,
            ),
            (
                "offset_nT_per_C_sigma",
                &h.offset_nt_per_c_sigma,
                MAX_OFFSET_NT_PER_C,
                MIN_OFFSET_SIGMA,
            ),
        ];
        for (name, values, max, min) in terms {
            for (a, &v) in values.iter().enumerate() {
                let fits = if min > 0.0 {
                    v >= min && v <= max
                } else {
                    v.abs() <= max
                };
                if !(v.is_finite() && fits) {
                    let range = if min > 0.0 {
                        format!("from {min:e} to {max:e}")
                    } else {
                        format!("of at most {max:e} in size")
                    };
                    return Err(Invalid(format!(
                        "head {}'s {name}[{a}] is {}: it must be a number {range}",
                        h.head,
                        given(v)
                    )));
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn head(head: usize) -> serde_json::Value {
        serde_json::json!({
            "head": head,
            "scale_per_C": [-1.2e-5, 4e-6, 9e-6], "scale_per_C_sigma": [2e-6, 2e-6, 2e-6],
            "offset_nT_per_C": [0.05, -0.11, 0.02], "offset_nT_per_C_sigma": [0.02, 0.02, 0.02]
        })
    }

    fn written(dir: &Path, name: &str, v: &serde_json::Value) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, serde_json::to_vec(v).unwrap()).unwrap();
        p
    }

    #[test]
    fn a_file_reads_in_head_order_and_a_wrong_one_is_said_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let heads = [3, 1, 0, 2].map(head).to_vec();
        let good = serde_json::json!({"format": FORMAT, "version": 1, "heads": heads});
        let read_back = read(&written(dir.path(), "good.json", &good)).unwrap();
        let heads_read: Vec<usize> = read_back.iter().map(|h| h.terms.head).collect();
        assert_eq!(heads_read, [0, 1, 2, 3]);
        assert_eq!(read_back[2].terms.scale_per_c[0], -1.2e-5);
        assert_eq!(lags(&read_back), None);
        let mut timed = good.clone();
        for (i, h) in timed["heads"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .enumerate()
        {
            h["core_lag_s"] = (140.0 + i as f64).into();
        }
        let read_back = read(&written(dir.path(), "timed.json", &timed)).unwrap();
        // (Heads 3, 1, 0, 2 as written: their lags 140, 141, 142, 143, in head order.)
        assert_eq!(lags(&read_back), Some([142.0, 141.0, 143.0, 140.0]));

        let wrong = |edit: &dyn Fn(&mut serde_json::Value)| {
            let mut v = good.clone();
            edit(&mut v);
            read(&written(dir.path(), "bad.json", &v)).unwrap_err().0
        };
        let e = wrong(&|v| v["heads"].as_array_mut().unwrap().truncate(3));
        assert!(e.ends_with("got heads [0, 1, 3]"), "{e}");
        let e = wrong(&|v| v["heads"][1]["scale_per_C_sigma"][2] = 0.0.into());
        assert!(
            e.contains("head 1's scale_per_C_sigma[2] is 0: it must be a number from 1e-8"),
            "{e}"
        );
        let e = wrong(&|v| v["heads"][0]["offset_nT_per_C"][0] = 1e6.into());
        assert!(e.contains("head 3's offset_nT_per_C[0] is 1000000"), "{e}");
        let e = wrong(&|v| v["format"] = "gradcal.coefficients".into());
        assert!(
            e.contains("is a \"gradcal.coefficients\" file, not a head-terms file"),
            "{e}"
        );
        let e = wrong(&|v| v["version"] = 2.into());
        assert!(
            e.ends_with("is a head-terms file of version 2; this gradcal reads version 1"),
            "{e}"
        );
        let e = wrong(&|v| v["heads"][0]["core_lag_s"] = 150.0.into());
        assert!(
            e.contains("1 of the 4 heads give a core_lag_s: give it for every head or for none"),
            "{e}"
        );
        let e = wrong(&|v| {
            for h in v["heads"].as_array_mut().unwrap() {
                h["core_lag_s"] = (-1.0).into();
            }
        });
        assert!(
            e.contains("core_lag_s is -1: it must be a number of seconds from 0 to 3600"),
            "{e}"
        );
        let e = wrong(&|v| v["heads"][0]["scale_per_C"] = serde_json::json!([1e-6, 2e-6]));
        assert!(e.contains("is not a head-terms file"), "{e}");
        let e = wrong(&|v| v["version"] = "1".into());
        assert!(
            e.ends_with("its \"version\" is \"1\": give it as the whole number 1"),
            "{e}"
        );
        // A key twice (the last would win silently), at the top and within a head.
        let text = serde_json::to_string(&good).unwrap();
        let p = dir.path().join("twice.json");
        std::fs::write(&p, text.replacen("{", "{\"heads\": [], ", 1)).unwrap();
        let e = read(&p).unwrap_err().0;
        assert!(e.contains("the key \"heads\" twice in one object"), "{e}");
        std::fs::write(&p, text.replacen("\"head\":", "\"head\": 3, \"head\":", 1)).unwrap();
        let e = read(&p).unwrap_err().0;
        assert!(e.contains("the key \"head\" twice in one object"), "{e}");
        // Not JSON at all, and too large: said, not echoed.
        let p = dir.path().join("log.mcap");
        std::fs::write(&p, b"\x89MCAP0\r\n").unwrap();
        assert!(read(&p).unwrap_err().0.contains("is not a head-terms file"));
        std::fs::write(&p, vec![b' '; (MAX_FILE_BYTES + 1) as usize]).unwrap();
        assert!(read(&p).unwrap_err().0.contains("is over 1 MiB"));
        assert!(
            read(&dir.path().join("none.json"))
                .unwrap_err()
                .0
                .contains("cannot read")
        );
    }
}
