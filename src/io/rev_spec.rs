//! The `"rev"` material section read on its own (the scene of the Python module's `RevBatch`):
//! a JSON document that is the section itself, or a whole FE² problem whose material is an REV.
//! Relative packing paths are resolved from the folder of the file (or the caller's folder for
//! a document that comes from no file); every value is checked as `femxdem fe2` checks it.

use crate::error::{Error, Result};
use crate::io::problem::{validate_rev, RevSpec};
use std::path::Path;

/// Parses an REV section, or the REV material of a problem, from `text` (labelled `name`).
pub fn parse(text: &str, name: &str, dir: &Path) -> Result<RevSpec> {
    let v: serde_json::Value = crate::io::json::parse(text, name)?;
    let section = match v.get("material") {
        Some(m) => m
            .get("rev")
            .cloned()
            .ok_or_else(|| Error::input(name, "material", "", "is not an REV material (\"rev\")"))?,
        None => v,
    };
    let mut r: RevSpec = crate::io::json::parse(&section.to_string(), name)?;
    r.resolve_paths(dir);
    if section.get("sample").and_then(|s| s.get("n")).is_none() {
        r.fill_sample_n()?;
    }
    validate_rev(&r, name)?;
    for t in ["tangent", "detq_tangent"] {
        crate::io::scene::check_tangent_fields(section.get(t), t, name)?;
    }
    Ok(r)
}

/// Reads an REV section (or a problem with an REV material) from a file.
pub fn read(path: &Path) -> Result<RevSpec> {
    let name = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|e| Error::input(&name, "(file)", "(unreadable)", &e.to_string()))?;
    parse(&text, &name, path.parent().unwrap_or(Path::new(".")))
}
