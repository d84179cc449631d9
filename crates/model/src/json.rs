//! JSON has no NaN: serde_json writes a NaN (a percentile of nothing, a band that was not found)
//! as `null`. A report field that may be NaN reads `null` back as NaN with
//! `#[serde(deserialize_with = "mountsim_model::json::nan_if_null")]`.

/// Reads a number, or `null` as NaN.
pub fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(<Option<f64> as serde::Deserialize>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Reads a list of numbers, each `null` as NaN.
pub fn nans_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
    let values = <Vec<Option<f64>> as serde::Deserialize>::deserialize(d)?;
    Ok(values.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize)]
    struct Row {
        #[serde(deserialize_with = "super::nan_if_null")]
        x: f64,
    }

    #[test]
    fn a_nan_goes_out_as_null_and_comes_back() {
        let text = serde_json::to_string(&Row { x: f64::NAN }).unwrap();
        assert_eq!(text, r#"{"x":null}"#);
        let back: Row = serde_json::from_str(&text).unwrap();
        assert!(back.x.is_nan());
        let back: Row = serde_json::from_str(r#"{"x":2.5}"#).unwrap();
        assert_eq!(back.x, 2.5);
    }

    #[derive(serde::Serialize, serde::Deserialize)]
    struct Rows {
        #[serde(deserialize_with = "super::nans_if_null")]
        x: Vec<f64>,
    }

    #[test]
    fn nans_in_a_list_go_out_as_null_and_come_back() {
        let text = serde_json::to_string(&Rows {
            x: vec![1.5, f64::NAN],
        })
        .unwrap();
        assert_eq!(text, r#"{"x":[1.5,null]}"#);
        let back: Rows = serde_json::from_str(&text).unwrap();
        assert_eq!(back.x[0], 1.5);
        assert!(back.x[1].is_nan());
    }
}
