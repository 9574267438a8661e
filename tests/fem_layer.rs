//! Layer rule: `src/fem/` reaches the rest of the crate only through `crate::material`,
//! `crate::math` and `crate::error` (never the DEM, the REV, I/O or the application).

use std::path::Path;

#[test]
fn fem_imports_only_material_math_and_error() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/fem");
    let allowed = ["crate::material", "crate::math", "crate::error"];
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "rs") {
            continue;
        }
        files += 1;
        // Code only: doc examples use the crate from outside (`femxdem::…`).
        let text: String = std::fs::read_to_string(&path)
            .unwrap()
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .map(|l| format!("{l}\n"))
            .collect();
        for (k, _) in text.match_indices("crate::") {
            let rest = &text[k..];
            assert!(
                allowed.iter().any(|a| rest.starts_with(a)),
                "{}: `{}` breaks the layer rule",
                path.display(),
                rest.lines().next().unwrap()
            );
        }
        for banned in ["femxdem::", "super::super::"] {
            assert!(!text.contains(banned), "{}: uses `{banned}`", path.display());
        }
    }
    assert!(files >= 5);
}
