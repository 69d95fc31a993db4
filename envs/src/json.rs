//! Options and configs from JSON, as objects only.
//!
//! serde's derived `Deserialize` for a struct also accepts a JSON array, matching its
//! elements to the fields in order, so `[3]` would parse as `{"horizon": 3}`. No front door
//! documents that form, and a positional config silently changes meaning when a field is
//! added, so every options or config parser of the project goes through this module, which
//! accepts a JSON object and nothing else: [`from_object_str`] and [`from_object_value`] at
//! the top level, [`object`] (as `#[serde(deserialize_with = ...)]`) for a nested field.

use std::fmt;
use std::marker::PhantomData;

use serde::Deserialize;
use serde::de::{self, DeserializeOwned, MapAccess, Visitor};

/// Deserialize `T` from a map and from nothing else: the deserializer is asked for a map,
/// and `T` sees only that map's entries (an array is "invalid type: sequence, expected a
/// JSON object"). For a nested field: `#[serde(deserialize_with = "mpg_envs::json::object")]`.
pub fn object<'de, D, T>(deserializer: D) -> Result<T, D::Error>
where
    D: de::Deserializer<'de>,
    T: Deserialize<'de>,
{
    struct ObjectVisitor<T>(PhantomData<T>);
    impl<'de, T: Deserialize<'de>> Visitor<'de> for ObjectVisitor<T> {
        type Value = T;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
            T::deserialize(de::value::MapAccessDeserializer::new(map))
        }
    }
    deserializer.deserialize_map(ObjectVisitor(PhantomData))
}

/// Parse `text` as a JSON object into `T`. Anything else (an array, a number, `null`) is an
/// error that says an object was expected; errors keep serde_json's line and column.
///
/// ```
/// #[derive(serde::Deserialize)]
/// struct O { horizon: u32 }
/// assert_eq!(mpg_envs::json::from_object_str::<O>(r#"{"horizon": 3}"#).unwrap().horizon, 3);
/// assert!(mpg_envs::json::from_object_str::<O>("[3]").is_err());
/// ```
pub fn from_object_str<T: DeserializeOwned>(text: &str) -> serde_json::Result<T> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value = object(&mut de)?;
    de.end()?;
    Ok(value)
}

/// Convert `value` into `T` if it is a JSON object; anything else is an error that says an
/// object was expected.
pub fn from_object_value<T: DeserializeOwned>(value: serde_json::Value) -> serde_json::Result<T> {
    object(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct O {
        horizon: Option<u32>,
    }

    #[derive(Debug, serde::Deserialize)]
    struct Outer {
        #[serde(deserialize_with = "object")]
        inner: O,
    }

    #[test]
    fn only_objects_parse() {
        assert_eq!(
            from_object_str::<O>(" {\"horizon\": 3} ").unwrap().horizon,
            Some(3)
        );
        for bad in ["[3]", "3", "null", "\"x\"", "true"] {
            let e = from_object_str::<O>(bad).unwrap_err().to_string();
            assert!(e.contains("expected a JSON object"), "{bad}: {e}");
        }
        for bad in ["", "[", "{\"horizon\": 3} x", "{\"horizn\": 3}"] {
            assert!(from_object_str::<O>(bad).is_err(), "{bad}");
        }
        assert!(from_object_value::<O>(serde_json::json!({"horizon": 3})).is_ok());
        let e = from_object_value::<O>(serde_json::json!([3])).unwrap_err();
        assert!(e.to_string().contains("expected a JSON object"), "{e}");
    }

    #[test]
    fn nested_fields_and_positions() {
        let o: Outer = serde_json::from_str(r#"{"inner": {"horizon": 2}}"#).unwrap();
        assert_eq!(o.inner.horizon, Some(2));
        assert!(serde_json::from_str::<Outer>(r#"{"inner": [2]}"#).is_err());
        let e = from_object_str::<O>("{\"horizon\": -1}").unwrap_err();
        assert!(e.line() == 1 && e.column() > 0, "{e}");
    }
}
