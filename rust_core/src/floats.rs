//! Serde forms of numbers that may be infinite or NaN (robustness, a
//! monitor's snapshot): finite values as numbers, the others as the strings
//! "inf", "-inf" and "nan", so JSON (which has no such numbers) carries them.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serializer};

#[derive(Deserialize)]
#[serde(untagged)]
enum Repr {
    Number(f64),
    Text(String),
}

/// `v` as JSON holds it: the number, or the text of a float JSON has no number for.
pub fn encode(v: f64) -> Result<f64, &'static str> {
    if v.is_finite() {
        Ok(v)
    } else if v.is_nan() {
        Err("nan")
    } else if v > 0.0 {
        Err("inf")
    } else {
        Err("-inf")
    }
}

/// The float a text of [`encode`] stands for.
pub fn from_text(t: &str) -> Option<f64> {
    match t {
        "inf" => Some(f64::INFINITY),
        "-inf" => Some(f64::NEG_INFINITY),
        "nan" => Some(f64::NAN),
        _ => None,
    }
}

fn decode<E: serde::de::Error>(r: Repr) -> Result<f64, E> {
    match r {
        Repr::Number(v) => Ok(v),
        Repr::Text(t) => from_text(&t).ok_or_else(|| E::custom(format!("expected a number, \"inf\", \"-inf\" or \"nan\", got \"{t}\""))),
    }
}

pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    match encode(*v) {
        Ok(x) => s.serialize_f64(x),
        Err(t) => s.serialize_str(t),
    }
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    decode(Repr::deserialize(d)?)
}

/// The same for a vector of numbers.
pub mod vec {
    use super::*;
    use serde::ser::SerializeSeq;

    pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        let mut seq = s.serialize_seq(Some(v.len()))?;
        for &x in v {
            match encode(x) {
                Ok(x) => seq.serialize_element(&x)?,
                Err(t) => seq.serialize_element(t)?,
            }
        }
        seq.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        Vec::<Repr>::deserialize(d)?.into_iter().map(decode::<D::Error>).collect::<Result<_, _>>().map_err(D::Error::custom)
    }
}

/// The same for an optional number (`None` as null).
pub mod option {
    use super::*;

    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            None => s.serialize_none(),
            Some(x) => super::serialize(x, s),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        Option::<Repr>::deserialize(d)?.map(decode::<D::Error>).transpose()
    }
}

/// The same for an optional vector of numbers.
pub mod option_vec {
    use super::*;

    #[derive(serde::Serialize, Deserialize)]
    #[serde(transparent)]
    struct Wrapped(#[serde(with = "super::vec")] Vec<f64>);

    pub fn serialize<S: Serializer>(v: &Option<Vec<f64>>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            None => s.serialize_none(),
            Some(x) => super::vec::serialize(x, s),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
        Ok(Option::<Wrapped>::deserialize(d)?.map(|w| w.0))
    }
}

/// A range's bounds: `None` (null) is unbounded.
pub mod bounds {
    use super::*;
    use std::collections::BTreeMap;

    type Ranges = Option<BTreeMap<String, (Option<f64>, Option<f64>)>>;

    #[derive(serde::Serialize, Deserialize)]
    #[serde(transparent)]
    struct Bound(#[serde(with = "super::option")] Option<f64>);

    pub fn serialize<S: Serializer>(v: &Ranges, s: S) -> Result<S::Ok, S::Error> {
        use serde::Serialize;
        v.as_ref().map(|m| m.iter().map(|(k, (lo, hi))| (k.clone(), (Bound(*lo), Bound(*hi)))).collect::<BTreeMap<_, _>>()).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Ranges, D::Error> {
        let raw = Option::<BTreeMap<String, (Bound, Bound)>>::deserialize(d)?;
        Ok(raw.map(|m| m.into_iter().map(|(k, (lo, hi))| (k, (lo.0, hi.0))).collect()))
    }
}
