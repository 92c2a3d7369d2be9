//! Strict parsing helpers: serde readers for fixed-length arrays that refuse extra or missing
//! elements (the toml crate's own reader of `[f64; 3]` takes any longer array and drops the
//! rest). The parser's error then names the key and the line.

use serde::de::{Deserialize, Deserializer, Error};

/// Reads exactly `N` elements.
pub(crate) fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de> + Copy + Default,
{
    let v: Vec<T> = Vec::deserialize(d)?;
    if v.len() != N {
        return Err(D::Error::invalid_length(
            v.len(),
            &format!("exactly {N} elements").as_str(),
        ));
    }
    let mut a = [T::default(); N];
    a.copy_from_slice(&v);
    Ok(a)
}

/// [`array`] for an optional field (use with `#[serde(default)]`); an explicit null (JSON, the
/// Python bindings' scenario dicts) is `None` as an absent key is.
pub(crate) fn option_array<'de, D, T, const N: usize>(d: D) -> Result<Option<[T; N]>, D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de> + Copy + Default,
{
    match Option::<Vec<T>>::deserialize(d)? {
        None => Ok(None),
        Some(v) if v.len() == N => {
            let mut a = [T::default(); N];
            a.copy_from_slice(&v);
            Ok(Some(a))
        }
        Some(v) => Err(D::Error::invalid_length(
            v.len(),
            &format!("exactly {N} elements").as_str(),
        )),
    }
}

#[cfg(test)]
mod tests {
    #[derive(Debug, serde::Deserialize)]
    struct P {
        #[serde(deserialize_with = "super::array")]
        p: [f64; 3],
        #[serde(default, deserialize_with = "super::option_array")]
        q: Option<[u32; 2]>,
    }

    #[test]
    fn extra_or_missing_elements_are_errors_naming_the_key() {
        let ok: P = toml::from_str("p = [1.0, 2.0, 3.0]\nq = [4, 5]").expect("valid");
        assert_eq!((ok.p, ok.q), ([1.0, 2.0, 3.0], Some([4, 5])));
        let none: P = toml::from_str("p = [1.0, 2.0, 3.0]").expect("valid");
        assert_eq!(none.q, None);
        for bad in [
            "p = [1.0, 2.0, 3.0, 4.0]",
            "p = [1.0, 2.0]",
            "p = [0.47, 0.1, 0.1, \"junk\", [1]]",
            "p = [1.0, 2.0, 3.0]\nq = [640, 480, 7]",
        ] {
            let err = toml::from_str::<P>(bad).expect_err(bad).to_string();
            assert!(err.contains('p') || err.contains('q'), "{bad}: {err}");
            assert!(
                err.contains("line"),
                "{bad}: the error names the line: {err}"
            );
        }
    }
}
