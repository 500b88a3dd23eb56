//! A TOML error shown at the key it is about. A table's builder that refuses one of its keys
//! (an unknown gain of a controller, an unknown parameter of a distribution) can only fail the
//! whole table, so the parser's caret points at `[[controller]]` or at the `{` of an inline
//! table; when the message names a key of that table (`` `kx` is not a gain of `pid` ``,
//! ``unknown field `sigmaa` ``), the caret is moved to that key's line and key.
//!
//! The message is headed by its place (`line 39, column 1`), not by the parser's "TOML parse
//! error", which a refused value or key is not. A table read after parsing (as
//! `[uncertainty]`, from a [`toml::Table`]) has lost its positions; [`in_table`] finds them
//! again by reading that table from the file's text.

use serde::de::{DeserializeOwned, IgnoredAny, MapAccess, Visitor};

/// `error` (a parse of `text`) as a message, with its caret on the key it names when that key
/// is in the table the parser pointed at; otherwise the parser's own message.
pub fn at_key(text: &str, error: &toml::de::Error) -> String {
    let own = error.to_string().trim_end().to_string();
    let own = own
        .strip_prefix("TOML parse error at ")
        .map_or(own.clone(), str::to_string);
    let (Some(span), Some(key)) = (error.span(), named_key(error.message())) else {
        return own;
    };
    match key_in_table(text, span.start, key) {
        Some(at) => render(text, at, key.len(), error.message()),
        None => own,
    }
}

/// The error of reading the top-level table `table` of `text` as a `T`, shown by [`at_key`]
/// at its line; `None` when it reads (or the text does not parse: that was reported before).
pub fn in_table<T: DeserializeOwned>(text: &str, table: &str) -> Option<String> {
    struct Only<'t, T>(&'t str, std::marker::PhantomData<T>);
    impl<'de, T: DeserializeOwned> Visitor<'de> for Only<'_, T> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "a table")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
            while let Some(key) = map.next_key::<String>()? {
                if key == self.0 {
                    map.next_value::<T>()?;
                } else {
                    map.next_value::<IgnoredAny>()?;
                }
            }
            Ok(())
        }
    }
    struct Seed<'t, T>(&'t str, std::marker::PhantomData<T>);
    impl<'de, T: DeserializeOwned> serde::de::DeserializeSeed<'de> for Seed<'_, T> {
        type Value = ();
        fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
            d.deserialize_map(Only::<T>(self.0, std::marker::PhantomData))
        }
    }
    let de = toml::Deserializer::parse(text).ok()?;
    serde::de::DeserializeSeed::deserialize(Seed::<T>(table, std::marker::PhantomData), de)
        .err()
        .map(|e| at_key(text, &e))
}

/// The first `` `key` `` of a message, if it looks like a bare TOML key.
fn named_key(message: &str) -> Option<&str> {
    let start = message.find('`')? + 1;
    let len = message[start..].find('`')?;
    let key = &message[start..start + len];
    let bare = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    bare.then_some(key)
}

/// The byte offset of `key =` inside the table that starts at `start`: a `[header]` table's
/// lines up to the next header, or an inline `{ … }` table.
fn key_in_table(text: &str, start: usize, key: &str) -> Option<usize> {
    let rest = text.get(start..)?;
    let region = if rest.starts_with('{') {
        &rest[..rest.find('}').map_or(rest.len(), |e| e + 1)]
    } else if rest.starts_with('[') {
        let body = rest.find('\n').map_or(rest.len(), |e| e + 1);
        let end = rest[body..]
            .match_indices('\n')
            .map(|(i, _)| body + i + 1)
            .find(|&i| rest[i..].trim_start().starts_with('['))
            .unwrap_or(rest.len());
        &rest[..end]
    } else {
        return None;
    };
    let mut from = 0;
    while let Some(i) = region[from..].find(key) {
        let at = from + i;
        let before = region[..at].chars().next_back();
        let after = region[at + key.len()..].trim_start();
        let starts_key = matches!(before, None | Some(' ' | '\t' | '\n' | '{' | ','));
        if starts_key && after.starts_with('=') {
            return Some(start + at);
        }
        from = at + key.len();
    }
    None
}

/// The parser's format: the position, the line with a caret under the key, the message.
fn render(text: &str, at: usize, len: usize, message: &str) -> String {
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line_no = text[..at].matches('\n').count() + 1;
    let column = text[line_start..at].chars().count() + 1;
    let gutter = " ".repeat(line_no.to_string().len());
    format!(
        "line {line_no}, column {column}\n{gutter} |\n{line_no} | {}\n{gutter} | {}{}\n{message}",
        &text[line_start..line_end],
        " ".repeat(column - 1),
        "^".repeat(len.max(1))
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Dist {
        #[allow(dead_code)]
        sigma: f64,
    }

    #[derive(Debug, serde::Deserialize)]
    struct File {
        #[allow(dead_code)]
        mass: Dist,
    }

    #[test]
    fn the_caret_moves_to_the_key_the_message_names() {
        let text = "# a study\nmass = { sigma = 1.0, sigmaa = 2.0 }\n";
        let e = toml::from_str::<File>(text).unwrap_err();
        let shown = at_key(text, &e);
        assert!(shown.starts_with("line 2, column 23\n"), "{shown}");
        assert!(
            shown.contains(
                "2 | mass = { sigma = 1.0, sigmaa = 2.0 }\n  |                       ^^^^^^\n"
            ),
            "{shown}"
        );
        assert!(shown.ends_with(e.message()), "{shown}");
    }

    #[test]
    fn a_key_of_a_header_table_is_found_below_the_header_and_not_in_the_next_table() {
        let text = "[[controller]]\nkind = \"pid\"\nkp = 3.0\nkx = 2.0\n[[controller]]\nkx = 1.0\n";
        assert_eq!(key_in_table(text, 0, "kx"), text.find("kx = 2.0"));
        assert_eq!(key_in_table(text, 0, "k"), None);
        // `kp` inside `xkp =` is not the key `kp`.
        assert_eq!(key_in_table("[t]\nxkp = 1\n", 0, "kp"), None);
    }

    #[test]
    fn a_message_without_a_key_of_the_table_keeps_the_parsers_caret() {
        let text = "mass = { sigma = \"x\" }\n";
        let e = toml::from_str::<File>(text).unwrap_err();
        let own = e.to_string();
        assert_eq!(
            at_key(text, &e),
            own.trim_end().strip_prefix("TOML parse error at ").unwrap()
        );
        assert!(at_key(text, &e).starts_with("line 1, column 18\n"), "{own}");
        assert_eq!(named_key("unknown field `a b`"), None);
    }

    #[test]
    fn a_table_read_after_parsing_is_shown_at_its_line() {
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Section {
            #[allow(dead_code)]
            plan: Option<String>,
            #[allow(dead_code)]
            plant: Option<std::collections::BTreeMap<String, Dist>>,
        }
        let text = "[run]\nx = 1\n\n[uncertainty]\nplan = \"lhs\"\n\n[uncertainty.plant]\nmass = { sigma = 1.0, sigmaa = 2.0 }\n[other]\nsigmaa = 3\n";
        let shown = in_table::<Section>(text, "uncertainty").unwrap();
        assert!(shown.starts_with("line 8, column 23\n"), "{shown}");
        assert!(shown.contains("unknown field `sigmaa`"), "{shown}");
        let shown = in_table::<Section>("[uncertainty]\nplann = 1\n", "uncertainty").unwrap();
        assert!(shown.starts_with("line 2, column 1\n"), "{shown}");
        // Another table of the same text is read by itself: its own unknown key, line 10.
        let shown = in_table::<Section>(text, "other").unwrap();
        assert!(shown.starts_with("line 10, column 1\n"), "{shown}");
        assert_eq!(
            in_table::<Section>("[uncertainty]\nplan = \"x\"\n", "uncertainty"),
            None
        );
    }
}
