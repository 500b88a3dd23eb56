//! Tables of one tag and numbers, as study files write controllers and distributions
//! (`kind = "nested"`, `k1 = 320.0`; `dist = "lognormal"`, `sigma = 0.1`).
//!
//! Read key by key, so that a wrong type is reported at its value and with its key: serde's
//! derived internally tagged enums buffer the table first and lose both.

use std::marker::PhantomData;

use serde::Deserialize;
use serde::de::{Error, MapAccess};

/// A table's entries other than its tag: `(key, number)` in file order.
pub type Numbers = Vec<(String, f64)>;

/// The tag under key `tag` and every other entry as a number, in file order; a missing tag
/// or a value that is not a number is an error of the format's (naming the key).
pub fn tag_and_numbers<'de, A, K>(mut map: A, tag: &'static str) -> Result<(K, Numbers), A::Error>
where
    A: MapAccess<'de>,
    K: Deserialize<'de>,
{
    let mut kind = None;
    let mut numbers = Vec::new();
    while let Some(key) = map.next_key::<String>()? {
        if key == tag {
            kind = Some(map.next_value::<K>()?);
        } else {
            let value = map.next_value::<f64>()?;
            numbers.push((key, value));
        }
    }
    let kind = kind.ok_or_else(|| A::Error::missing_field(tag))?;
    Ok((kind, numbers))
}

/// What a table's builder can refuse, reported in the format's terms (with the line).
#[derive(Debug)]
pub enum TableError {
    /// A key the tag does not take, and those it does.
    UnknownField(String, &'static [&'static str]),
    /// A key the tag needs.
    MissingField(&'static str),
    /// Anything else, in words.
    Other(String),
}

/// Deserializes a table of a tag (under `tag`) and numbers, key by key, through `build`;
/// `expecting` says what the table is in the format's error for a value that is not one.
pub fn deserialize_tagged<'de, D, K, T>(
    deserializer: D,
    tag: &'static str,
    expecting: &'static str,
    build: fn(K, Numbers) -> Result<T, TableError>,
) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    K: Deserialize<'de>,
{
    deserializer.deserialize_map(TaggedVisitor {
        tag,
        expecting,
        build,
        kind: PhantomData,
    })
}

struct TaggedVisitor<K, T> {
    tag: &'static str,
    expecting: &'static str,
    build: fn(K, Numbers) -> Result<T, TableError>,
    kind: PhantomData<K>,
}

impl<'de, K: Deserialize<'de>, T> serde::de::Visitor<'de> for TaggedVisitor<K, T> {
    type Value = T;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.expecting)
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
        let (kind, numbers) = tag_and_numbers::<A, K>(map, self.tag)?;
        (self.build)(kind, numbers).map_err(|e| match e {
            TableError::UnknownField(key, allowed) => A::Error::unknown_field(&key, allowed),
            TableError::MissingField(key) => A::Error::missing_field(key),
            TableError::Other(m) => A::Error::custom(m),
        })
    }
}
