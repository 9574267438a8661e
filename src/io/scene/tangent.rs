//! The checks of a tangent section (a scene's `tangent`, an REV material's `tangent` and
//! `detq_tangent`): its numbers, the fields its kind ignores, and a path's variants.

use super::check_range;
use crate::error::{Error, Result};
use crate::rev::tangent::{TangentKind, TangentSpec};

/// Checks the numbers of a tangent section at `at` (its `every` and `bisect` are checked by
/// the caller that uses them).
pub fn validate_tangent(t: &TangentSpec, at: &str, file: &str) -> Result<()> {
    check_range(file, &format!("{at}.df"), t.df, 0.0, 1.0, false)?;
    check_range(file, &format!("{at}.eps"), t.eps, 0.0, 0.1, true)?;
    check_range(file, &format!("{at}.inertial"), t.inertial, 0.0, 0.1, true)?;
    check_range(file, &format!("{at}.unbalanced"), t.unbalanced, 0.0, 1.0, true)?;
    check_range(file, &format!("{at}.main_unbalanced"), t.main_unbalanced, 0.0, 1.0, true)?;
    if !(1..=1_000_000_000).contains(&t.paired_steps) {
        return Err(Error::input(file, &format!("{at}.paired_steps"), t.paired_steps, "must be in [1, 1000000000]"));
    }
    Ok(())
}

/// Refuses the fields of a tangent section (the JSON object `t`, at `at`) that its kind ignores:
/// a contact-stiffness tangent has no main step, perturbations or relaxation (`df`, `eps`,
/// `scheme`, `inertial`, `unbalanced`, `reference`, `paired_steps`, `main_unbalanced`); the
/// relaxed reference of a perturbation tangent has no paired runs (`paired_steps`,
/// `main_unbalanced`), and paired runs do not relax (`unbalanced`). A field given and ignored
/// would let a user believe it acts.
pub fn check_tangent_fields(t: Option<&serde_json::Value>, at: &str, file: &str) -> Result<()> {
    let Some(obj) = t.and_then(|t| t.as_object()) else { return Ok(()) };
    let kind = obj.get("kind").and_then(|k| k.as_str()).unwrap_or("condensed");
    let reference = obj.get("reference").and_then(|k| k.as_str()).unwrap_or("relaxed");
    let (ignored, what): (&[&str], String) = match kind {
        "contact_stiffness" => (
            &[
                "df",
                "eps",
                "scheme",
                "inertial",
                "unbalanced",
                "reference",
                "rattlers",
                "paired_steps",
                "main_unbalanced",
                "geometric",
            ],
            "a contact_stiffness tangent (it has no main step, perturbations or relaxation)".into(),
        ),
        "condensed" => (
            &["df", "eps", "scheme", "inertial", "reference", "rattlers", "paired_steps", "main_unbalanced"],
            "a condensed tangent, the default kind (it has no main step or perturbations; \"kind\": \"perturbation\" \
             is the paper's protocol)"
                .into(),
        ),
        "perturbation" if reference == "relaxed" => (
            &["paired_steps", "main_unbalanced", "geometric"],
            "the relaxed reference of a perturbation tangent (paired_steps and main_unbalanced belong to \
             \"reference\": \"paired\", geometric to the condensed kind)"
                .into(),
        ),
        "perturbation" => (
            &["unbalanced", "geometric"],
            "paired perturbation runs (they do not relax; the main step relaxes to main_unbalanced)".into(),
        ),
        _ => (&[], String::new()),
    };
    if kind == "contact_stiffness" && obj.get("sliding").and_then(|v| v.as_str()) == Some("coulomb") {
        return Err(Error::input(
            file,
            &format!("{at}.sliding"),
            "\"coulomb\"",
            "is for the condensed tangent: the contact-stiffness operator keeps kt (keep_kt) or drops it (drop_kt)",
        ));
    }
    match ignored.iter().find(|f| obj.contains_key(**f)) {
        Some(f) => Err(Error::input(
            file,
            &format!("{at}.{f}"),
            obj[*f].to_string(),
            &format!("is ignored by {what}: remove it"),
        )),
        None => Ok(()),
    }
}

/// Checks `tangent.variants`: perturbation tangents on a path only, each with a folder name
/// of its own and a δf and ε as `tangent.df` and `tangent.eps` take them.
pub(super) fn validate_variants(t: &TangentSpec, file: &str) -> Result<()> {
    if t.variants.is_empty() {
        return Ok(());
    }
    if t.kind != TangentKind::Perturbation || t.every == 0 {
        return Err(Error::input(
            file,
            "tangent.variants",
            format!("[{} variants]", t.variants.len()),
            "vary the perturbation tangent's df and eps along a path: they need tangent.kind = \"perturbation\" and \
             tangent.every > 0",
        ));
    }
    for (k, v) in t.variants.iter().enumerate() {
        let at = format!("tangent.variants[{k}]");
        let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-');
        if v.name.is_empty() || v.name.len() > 64 || !v.name.chars().all(ok) || v.name.chars().all(|c| c == '.') {
            return Err(Error::input(
                file,
                &format!("{at}.name"),
                format!("{:?}", v.name),
                "must be 1 to 64 letters, digits, '.', '_' or '-' (not only dots): it names a folder",
            ));
        }
        if t.variants[..k].iter().any(|w| w.name == v.name) {
            return Err(Error::input(file, &format!("{at}.name"), format!("{:?}", v.name), "is listed twice"));
        }
        check_range(file, &format!("{at}.df"), v.df, 0.0, 1.0, false)?;
        check_range(file, &format!("{at}.eps"), v.eps, 0.0, 0.1, true)?;
    }
    Ok(())
}
