//! The first difference between two JSON documents, for messages that say what changed: a
//! resume of another input, a saved state of another material.

use serde_json::Value;

/// A JSON value shown in a message: compact, at most 80 characters.
fn show(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 80 {
        format!("{}…", s.chars().take(79).collect::<String>())
    } else {
        s
    }
}

/// The first place where two JSON values differ: its path (`a.b[2]`), the old and the new value
/// (`(absent)` where one has no such field). A member whose value is `null` is the same as an
/// absent one, as it is for an optional field of a scene or problem.
pub fn difference(a: &Value, b: &Value) -> Option<(String, String, String)> {
    fn join(head: &str, tail: &str) -> String {
        match (head.is_empty(), tail.starts_with('[') || tail.is_empty()) {
            (true, _) => tail.to_string(),
            (false, true) => format!("{head}{tail}"),
            (false, false) => format!("{head}.{tail}"),
        }
    }
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                match y.get(k) {
                    Some(vb) => {
                        if let Some((p, o, n)) = difference(va, vb) {
                            return Some((join(k, &p), o, n));
                        }
                    }
                    // An optional field left off reads as absent (serde's default for `Option`).
                    None if va.is_null() => {}
                    None => return Some((k.clone(), show(va), "(absent)".into())),
                }
            }
            y.iter()
                .find(|(k, v)| !v.is_null() && !x.contains_key(*k))
                .map(|(k, v)| (k.clone(), "(absent)".into(), show(v)))
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (va, vb))| difference(va, vb).map(|(p, o, n)| (join(&format!("[{i}]"), &p), o, n))),
        _ => (a != b).then(|| (String::new(), show(a), show(b))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_difference_names_the_field_and_both_values() {
        let a = serde_json::json!({"mesh": {"cells": [3, 6]}, "steps": 4});
        let b = serde_json::json!({"mesh": {"cells": [4, 6]}, "steps": 4});
        assert_eq!(difference(&a, &b), Some(("mesh.cells[0]".into(), "3".into(), "4".into())));
        let c = serde_json::json!({"mesh": {"cells": [3, 6]}});
        assert_eq!(difference(&a, &c), Some(("steps".into(), "4".into(), "(absent)".into())));
        let d = serde_json::json!({"mesh": {"cells": [3, 6, 1]}, "steps": 4});
        assert_eq!(difference(&a, &d), Some(("mesh.cells".into(), "[3,6]".into(), "[3,6,1]".into())));
        assert_eq!(difference(&a, &a), None);
        let e = serde_json::json!({"mesh": {"cells": [3, 6], "adaptive": null}, "steps": 4});
        assert_eq!(difference(&a, &e), None);
        assert_eq!(difference(&e, &a), None);
    }
}
