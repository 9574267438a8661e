//! Reading JSON documents with errors that name the file, the field and the fault.

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;

/// Parses `text` (labelled `name` in errors) into a `T`. The document must be one JSON object
/// with nothing after it. A syntax error is reported as malformed JSON with its line and
/// column; a value of the wrong type or an unknown field names the field's path.
pub fn parse<T: DeserializeOwned>(text: &str, name: &str) -> Result<T> {
    if text.starts_with('\u{feff}') {
        return Err(Error::input(
            name,
            "(document)",
            "",
            "starts with a UTF-8 byte-order mark (BOM), which JSON does not allow: save the file as UTF-8 without BOM",
        ));
    }
    let first = text.trim_start().chars().next();
    if first.is_some_and(|c| c != '{') {
        let what = match first {
            Some('[') => "an array",
            Some('"') => "a string",
            _ => "a bare value",
        };
        return Err(Error::input(name, "(document)", "", &format!("must be a JSON object {{...}}, not {what}")));
    }
    let fail = |field: String, e: serde_json::Error| {
        let reason = if e.is_eof() || e.is_syntax() { format!("malformed JSON: {e}") } else { e.to_string() };
        let field = if field.is_empty() || field == "." { "(document)".to_string() } else { field };
        Error::input(name, &field, "", &reason)
    };
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = e.path().to_string();
        fail(field, e.into_inner())
    })?;
    de.end().map_err(|e| fail(String::new(), e))?;
    Ok(value)
}

/// Reads and parses a file; an unreadable file is an input error on `field`.
pub fn read<T: DeserializeOwned>(path: &std::path::Path, field: &str) -> Result<T> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Error::input(&name, field, "(unreadable)", &e.to_string()))?;
    parse(&text, &name)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[derive(serde::Deserialize, Debug)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct T {
        a: f64,
    }
    #[test]
    fn documents_must_be_one_object() {
        assert!(parse::<T>("{\"a\": 1}", "t").is_ok());
        let e = parse::<T>("[]", "t").unwrap_err().to_string();
        assert!(e.contains("must be a JSON object"), "{e}");
        let e = parse::<T>("{\"a\": 1} xyz", "t").unwrap_err().to_string();
        assert!(e.contains("malformed JSON") && e.contains("trailing"), "{e}");
        let e = parse::<T>("{\"a\": \"x\"}", "t").unwrap_err().to_string();
        assert!(e.contains("`a`") && !e.contains("malformed"), "{e}");
        let e = parse::<T>("{\"a\": 1", "t").unwrap_err().to_string();
        assert!(e.contains("malformed JSON"), "{e}");
        let e = parse::<T>("\u{feff}{\"a\": 1}", "t").unwrap_err().to_string();
        assert!(e.contains("byte-order mark"), "{e}");
    }
}
