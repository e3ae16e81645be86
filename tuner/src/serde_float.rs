//! Reading back floats that JSON could not carry.
//!
//! JSON has no NaN or infinity: `serde_json` writes a non-finite `f64` as `null`. The result
//! documents (`tune --report`'s `outcome.json`, `fra`'s, the analysis) are read back by
//! `eodtune report`, so the fields that may be non-finite take `null` back as what it stood for:
//! NaN ("not measured / not identifiable") in general, +∞ for an integral time (no integral
//! action). Serialisation is unchanged. Used with `#[serde(deserialize_with = "…")]`.

use serde::{Deserialize, Deserializer};

/// A number, or `null` read as NaN.
pub fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A number, or `null` read as +∞ (an integral time `ti_s` of a controller with no integral
/// action).
pub fn inf_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::INFINITY))
}

/// NaN: the `#[serde(default = …)]` of a float a document may lack (written before the
/// field existed).
pub fn nan() -> f64 {
    f64::NAN
}

/// A list of numbers whose `null`s are read as NaN (a trace's gaps).
pub fn vec_nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    Ok(Vec::<Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|v| v.unwrap_or(f64::NAN))
        .collect())
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, Serialize, Deserialize)]
    struct T {
        #[serde(deserialize_with = "super::nan_if_null")]
        a: f64,
        #[serde(deserialize_with = "super::inf_if_null")]
        ti_s: f64,
        #[serde(deserialize_with = "super::vec_nan_if_null")]
        v: Vec<f64>,
    }

    #[test]
    fn non_finite_values_survive_a_json_round_trip() {
        let t = T {
            a: f64::NAN,
            ti_s: f64::INFINITY,
            v: vec![1.5, f64::NAN, -2.0],
        };
        let s = serde_json::to_string(&t).unwrap();
        assert_eq!(s, r#"{"a":null,"ti_s":null,"v":[1.5,null,-2.0]}"#);
        let back: T = serde_json::from_str(&s).unwrap();
        assert!(back.a.is_nan());
        assert_eq!(back.ti_s, f64::INFINITY);
        assert_eq!(back.v[0], 1.5);
        assert!(back.v[1].is_nan());
        let finite: T = serde_json::from_str(r#"{"a":0.1,"ti_s":0.004,"v":[]}"#).unwrap();
        assert_eq!((finite.a, finite.ti_s), (0.1, 0.004));
    }
}
