//! Records which source this build was made from, for `femxdem --version` and the `builds` of
//! a run's `run.json` (`io::manifest::BUILD`): the git commit of the checkout, with `-dirty` when a
//! tracked file the build reads ([`SOURCES`]) differs from it, or `unknown` outside a git checkout.

use std::path::Path;
use std::process::Command;

/// What the build reads: the crate's sources, its manifests and the examples it embeds.
const SOURCES: [&str; 5] = ["src", "examples", "Cargo.toml", "Cargo.lock", "build.rs"];

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    let out = Command::new("git").arg("-C").arg(dir).args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let dir = std::env::var("CARGO_MANIFEST_DIR").map(std::path::PathBuf::from).unwrap_or_default();
    // Only the crate's own checkout: a copy of it inside another repository is `unknown`.
    let own = git(&dir, &["rev-parse", "--show-toplevel"])
        .is_some_and(|t| Path::new(&t).canonicalize().ok() == dir.canonicalize().ok());
    let commit = if own { git(&dir, &["rev-parse", "--short=12", "HEAD"]) } else { None };
    let mut status = vec!["status", "--porcelain", "--untracked-files=no", "--"];
    status.extend(SOURCES);
    let dirty = git(&dir, &status).is_some_and(|s| !s.is_empty());
    let id = match commit {
        Some(c) if dirty => format!("{c}-dirty"),
        Some(c) => c,
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=FEMXDEM_COMMIT={id}");
    // Again when the checkout moves (HEAD, the index, the refs) or a source changes.
    for what in ["--git-dir", "--git-common-dir"] {
        if let Some(g) = git(&dir, &["rev-parse", what]) {
            let g = dir.join(g);
            for f in ["HEAD", "index", "refs", "packed-refs"] {
                println!("cargo:rerun-if-changed={}", g.join(f).display());
            }
        }
    }
    for f in SOURCES {
        println!("cargo:rerun-if-changed={f}");
    }
}
