//! The layer rule, read off the source: each module of src/ may name only the modules its row
//! of [`ALLOWED`] lists (`crate::X`), so a new dependency is a decision written here, not an
//! accident; within a module the files import each other without cycles; the CLI (`main.rs`)
//! and the Python shell (`python.rs`) call the application layer and hold no physics.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Per module, the modules it may import. The ground (math, error, progress, diff) imports
/// nothing of the crate; the DEM only the ground; materials only math; the macro FE layer only
/// the material interface (fem never sees an REV); the FE² coupling the FE layer, the REV and
/// its DEM; io the formats' subjects; app everything below it; python only the app layer.
const ALLOWED: &[(&str, &[&str])] = &[
    ("math", &[]),
    ("error", &[]),
    ("progress", &[]),
    ("diff", &[]),
    ("dem", &["math", "error", "progress"]),
    ("material", &["math", "error", "diff"]),
    ("rev", &["dem", "material", "math", "error", "progress"]),
    ("fem", &["material", "math", "error"]),
    ("fe2", &["fem", "rev", "dem", "material", "math", "error"]),
    ("io", &["fe2", "fem", "rev", "dem", "math", "error", "diff"]),
    ("app", &["io", "fe2", "fem", "rev", "dem", "material", "math", "error", "progress", "diff"]),
    ("python", &["app", "io", "material", "error", "progress"]),
];

fn allowed(m: &str) -> Option<&'static [&'static str]> {
    ALLOWED.iter().find(|(n, _)| *n == m).map(|&(_, a)| a)
}

/// Rust sources under `dir`, as (path relative to src, text).
fn sources(dir: &Path, root: &Path, out: &mut Vec<(String, String)>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, root, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().replace('\\', "/");
            out.push((rel, std::fs::read_to_string(&p).unwrap()));
        }
    }
}

/// The code of a file without comments (doc comments cite modules in prose).
fn code(text: &str) -> String {
    text.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

/// Every identifier path that follows `prefix` in `text`: `crate::dem::sim::X` → "dem::sim::X".
fn paths_after<'a>(text: &'a str, prefix: &str) -> Vec<&'a str> {
    let mut v = Vec::new();
    let mut rest = text;
    while let Some(k) = rest.find(prefix) {
        let tail = &rest[k + prefix.len()..];
        let end = tail.find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).unwrap_or(tail.len());
        v.push(&tail[..end]);
        rest = &tail[end..];
    }
    v
}

#[test]
fn every_module_imports_only_what_its_row_allows() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &src, &mut files);
    let mut violations = Vec::new();
    for (rel, text) in &files {
        let top = rel.split('/').next().unwrap().trim_end_matches(".rs");
        if top == "main" || top == "lib" {
            continue;
        }
        let Some(ok) = allowed(top) else {
            violations.push(format!("{rel}: module `{top}` has no row; add it to ALLOWED in tests/layers.rs"));
            continue;
        };
        for p in paths_after(&code(text), "crate::") {
            let m = p.split("::").next().unwrap();
            if m == top || m.is_empty() || m == "Error" || m == "Result" {
                continue;
            }
            if !ok.contains(&m) {
                violations.push(format!("{rel} ({top}, allowed {ok:?}) imports crate::{p}"));
            }
        }
    }
    assert!(violations.is_empty(), "imports outside the allowed table:\n{}", violations.join("\n"));
}

/// The table is a strict order: no two modules may import each other, directly or through
/// others (a cycle would make the rows meaningless).
#[test]
fn the_allowed_table_has_no_cycle() {
    fn reach(m: &str, seen: &mut BTreeSet<String>) {
        for d in allowed(m).unwrap_or(&[]) {
            if seen.insert(d.to_string()) {
                reach(d, seen);
            }
        }
    }
    for (m, _) in ALLOWED {
        let mut seen = BTreeSet::new();
        reach(m, &mut seen);
        assert!(!seen.contains(*m), "module {m} reaches itself through ALLOWED");
    }
}

#[test]
fn files_within_a_layer_form_no_cycle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    sources(&src, &src, &mut files);
    // Per layer folder: file stem → the sibling files it names (re-exports in mod.rs excluded).
    let mut graphs: BTreeMap<String, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for (rel, text) in &files {
        let parts: Vec<&str> = rel.split('/').collect();
        if parts.len() != 2 {
            continue;
        }
        let (top, stem) = (parts[0], parts[1].trim_end_matches(".rs"));
        let siblings: BTreeSet<String> = files
            .iter()
            .filter_map(|(r, _)| r.strip_prefix(&format!("{top}/")).map(|s| s.trim_end_matches(".rs").to_string()))
            .filter(|s| !s.contains('/'))
            .collect();
        let body: String = code(text)
            .lines()
            .filter(|l| {
                !(stem == "mod" && (l.trim_start().starts_with("pub use") || l.trim_start().starts_with("pub mod")))
            })
            .collect::<Vec<_>>()
            .join("\n");
        let mut deps = BTreeSet::new();
        for p in paths_after(&body, "super::").into_iter().chain(paths_after(&body, &format!("crate::{top}::"))) {
            let first = p.split("::").next().unwrap_or("");
            let target = if siblings.contains(first) { first.to_string() } else { "mod".to_string() };
            if target != stem {
                deps.insert(target);
            }
        }
        graphs.entry(top.to_string()).or_default().insert(stem.to_string(), deps);
    }
    for (top, g) in &graphs {
        let mut state: BTreeMap<&str, u8> = BTreeMap::new();
        fn visit<'a>(
            u: &'a str,
            g: &'a BTreeMap<String, BTreeSet<String>>,
            state: &mut BTreeMap<&'a str, u8>,
            stack: &mut Vec<&'a str>,
        ) -> Option<Vec<String>> {
            state.insert(u, 1);
            stack.push(u);
            for v in g.get(u).into_iter().flatten() {
                match state.get(v.as_str()) {
                    Some(1) => {
                        let k = stack.iter().position(|s| *s == v).unwrap();
                        let mut c: Vec<String> = stack[k..].iter().map(|s| s.to_string()).collect();
                        c.push(v.clone());
                        return Some(c);
                    }
                    None => {
                        if let Some(c) = visit(v, g, state, stack) {
                            return Some(c);
                        }
                    }
                    _ => {}
                }
            }
            stack.pop();
            state.insert(u, 2);
            None
        }
        for u in g.keys() {
            if !state.contains_key(u.as_str()) {
                if let Some(c) = visit(u, g, &mut state, &mut Vec::new()) {
                    panic!("import cycle inside src/{top}/: {}", c.join(" -> "));
                }
            }
        }
    }
}

#[test]
fn the_shells_hold_no_physics() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for shell in ["main.rs", "python.rs"] {
        let Ok(text) = std::fs::read_to_string(src.join(shell)) else { continue };
        let text = code(&text);
        let mut bad = Vec::new();
        for prefix in ["femxdem::", "crate::"] {
            for p in paths_after(&text, prefix) {
                let m = p.split("::").next().unwrap();
                let allowed = matches!(m, "app" | "io" | "error" | "Error" | "Result" | "progress" | "material")
                    || p == "dem::Boundary"
                    || p.starts_with("dem::Boundary::");
                if !allowed {
                    bad.push(p.to_string());
                }
            }
        }
        assert!(bad.is_empty(), "src/{shell} reaches into the core: {bad:?} (call the app layer instead)");
    }
}
