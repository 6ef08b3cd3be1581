//! JSON from clients (commands over REST, `/ws` and Foxglove), with each key of an
//! object given once. `serde_json::Value` keeps the last of a key given twice, and
//! another reader on the way (a proxy, a log, the client's own library) may keep the
//! first: `{"direction":"forward","direction":"reverse"}` would mean one thing to it
//! and another to the robot. Such a message is refused, not guessed at.

use serde::de::{self, Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Value};

/// Why a client's bytes are not a JSON value this station takes.
#[derive(Debug, thiserror::Error)]
pub enum StrictJsonError {
    #[error("not JSON: {0}")]
    NotJson(serde_json::Error),
    /// JSON, but an object in it names a key twice (the message says which, and where).
    #[error("{0}")]
    KeyGivenTwice(serde_json::Error),
}

/// Parses `bytes` as one JSON value whose objects name each key once.
pub fn from_slice(bytes: &[u8]) -> Result<Value, StrictJsonError> {
    serde_json::from_slice::<Strict>(bytes)
        .map(|Strict(value)| value)
        .map_err(|e| {
            // The visitor's own error is the only "data" error a value can raise;
            // syntax and an early end are the JSON's.
            if e.is_data() {
                StrictJsonError::KeyGivenTwice(e)
            } else {
                StrictJsonError::NotJson(e)
            }
        })
}

/// [`from_slice`] of text.
pub fn from_str(text: &str) -> Result<Value, StrictJsonError> {
    from_slice(text.as_bytes())
}

/// A JSON value read by [`StrictVisitor`].
struct Strict(Value);

impl<'de> Deserialize<'de> for Strict {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Strict, D::Error> {
        deserializer.deserialize_any(StrictVisitor)
    }
}

struct StrictVisitor;

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Strict;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_bool<E>(self, v: bool) -> Result<Strict, E> {
        Ok(Strict(Value::Bool(v)))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Strict, E> {
        Ok(Strict(Value::from(v)))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Strict, E> {
        Ok(Strict(Value::from(v)))
    }

    fn visit_f64<E>(self, v: f64) -> Result<Strict, E> {
        // JSON holds no NaN or infinity; `Value::from` makes one `null`, as
        // `serde_json::Value` would.
        Ok(Strict(Value::from(v)))
    }

    fn visit_str<E>(self, v: &str) -> Result<Strict, E> {
        Ok(Strict(Value::String(v.to_owned())))
    }

    fn visit_string<E>(self, v: String) -> Result<Strict, E> {
        Ok(Strict(Value::String(v)))
    }

    fn visit_unit<E>(self) -> Result<Strict, E> {
        Ok(Strict(Value::Null))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Strict, A::Error> {
        let mut items = Vec::new();
        while let Some(Strict(item)) = seq.next_element()? {
            items.push(item);
        }
        Ok(Strict(Value::Array(items)))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Strict, A::Error> {
        let mut object = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            if object.contains_key(&key) {
                return Err(de::Error::custom(format!("key {key:?} is given twice")));
            }
            let Strict(value) = map.next_value()?;
            object.insert(key, value);
        }
        Ok(Strict(Value::Object(object)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_without_repeated_keys_reads_as_serde_json_reads_it() {
        for text in [
            r#"{"direction":"forward","speed":0.5,"until":{"distance_m":1.5}}"#,
            r#"[1,-2,3.25,"a",null,true,{"a":{"b":[]}},{"a":1}]"#,
            r#"18446744073709551615"#,
            r#""text""#,
        ] {
            let plain: Value = serde_json::from_str(text).unwrap();
            assert_eq!(from_str(text).unwrap(), plain, "{text}");
        }
    }

    #[test]
    fn a_key_given_twice_at_any_depth_is_refused_saying_which() {
        for (text, key) in [
            (r#"{"speed":0.8,"speed":0}"#, "speed"),
            (
                r#"{"direction":"forward","until":{"duration_s":1,"duration_s":9}}"#,
                "duration_s",
            ),
            (r#"[{"linear":{"x":0.5,"x":0}}]"#, "x"),
        ] {
            let refused = from_str(text).unwrap_err();
            assert!(
                matches!(refused, StrictJsonError::KeyGivenTwice(_)),
                "{text}"
            );
            assert!(
                refused
                    .to_string()
                    .starts_with(&format!("key \"{key}\" is given twice at line 1 column")),
                "{refused}"
            );
        }
    }

    #[test]
    fn what_is_not_json_is_said_so() {
        // Nesting past serde_json's depth limit (128) is its syntax error, not ours.
        let deep = "[".repeat(200);
        for text in ["", "{", "{\"a\":}", "nan", "[1,]", "1e400", &deep] {
            let refused = from_str(text).unwrap_err();
            assert!(
                matches!(refused, StrictJsonError::NotJson(_)),
                "{text}: {refused}"
            );
            assert!(refused.to_string().starts_with("not JSON: "), "{refused}");
        }
    }
}
