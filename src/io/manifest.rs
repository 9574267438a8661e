//! `DIR/run.json`: what a run's folder holds — the command, its input as run (the scene or
//! problem, without its description), the content hash of every file the input reads, and
//! whether the run finished (with its summary). A `--resume` reads it first: into a folder of
//! another command it is refused; with an input that differs it is refused naming the field, its
//! old and its new value (or the file whose content changed); a finished run is reported as
//! finished and nothing is rerun. The key of a run's checkpoints is the hash of its manifest's
//! command, input and file hashes, so a checkpoint never resumes another input.
//!
//! `builds` lists the builds ([`BUILD`]) that computed the run, in order: a resume by
//! another build than the last adds it (and the caller warns), so that a run continued after
//! its code changed says so rather than passing for one build's result. A run written before
//! manifests recorded builds starts the list with [`UNRECORDED`].

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const FILE: &str = "run.json";
const FORMAT: &str = "femxdem-run-1";
/// This build: the package version and the git commit it was built from (`-dirty` when the
/// sources differed from it, `unknown` outside a checkout; `build.rs`), as `femxdem --version`
/// prints it and a run's `builds` records it.
pub const BUILD: &str = concat!(env!("CARGO_PKG_VERSION"), " (", env!("FEMXDEM_COMMIT"), ")");
/// The first of `builds` for a run whose manifest predates the record.
pub const UNRECORDED: &str = "(not recorded)";

/// The manifest of a run (see the module doc).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format: String,
    /// `"rev"` or `"fe2"`.
    pub command: String,
    /// The scene or problem as run, without `description`.
    pub input: Value,
    /// Content hash of each file the input reads, by path.
    pub files: BTreeMap<String, String>,
    pub finished: bool,
    /// The run's summary, once finished.
    #[serde(default)]
    pub summary: Option<Value>,
    /// The builds that computed the run, in order (see the module doc).
    #[serde(default)]
    pub builds: Vec<String>,
}

/// What a `--resume` finds in a folder.
pub enum Resume {
    /// Nothing to resume: start afresh.
    Fresh,
    /// The same input, unfinished (or a folder of this command without a manifest): continue
    /// from its checkpoint when there is one. With the key of the manifest on disk, which its
    /// checkpoints carry: the run's own key unless an earlier version wrote the input.
    Continue(Option<String>),
    /// The same input, finished: its summary.
    Finished(Value),
}

/// Files that mark a folder as holding a run of a command, for folders without a manifest.
const MARKERS: &[(&str, &[&str])] = &[
    ("rev", &["path.csv", "final.json", "checkpoint.json"]),
    ("fe2", &["reaction.csv", "gauss.csv", "checkpoint.bin"]),
    ("ensemble", &["ensemble.csv", "ensemble_summary.csv"]),
];

impl Manifest {
    /// The manifest of a run of `command` on `input` (a serialisable scene or problem), which
    /// reads `files` (field → path; each file's content is hashed).
    pub fn new<T: Serialize>(command: &str, input: &T, files: &[(String, PathBuf)], label: &str) -> Result<Self> {
        let mut input = serde_json::to_value(input).map_err(|e| Error::Runtime(format!("serialising {label}: {e}")))?;
        if let Value::Object(m) = &mut input {
            m.remove("description");
        }
        let mut digests = BTreeMap::new();
        for (field, p) in files {
            digests.insert(p.display().to_string(), crate::io::seal::file_digest(p, label, field)?);
        }
        Ok(Manifest {
            format: FORMAT.into(),
            command: command.into(),
            input,
            files: digests,
            finished: false,
            summary: None,
            builds: vec![BUILD.to_string()],
        })
    }

    /// The key of the run's checkpoints: the hash of its command, input and file hashes.
    pub fn key(&self) -> String {
        let v = serde_json::json!([self.command, self.input, self.files]);
        crate::io::seal::hex(crate::io::seal::fnv1a(v.to_string().as_bytes()))
    }

    /// Writes `out/run.json` (atomically).
    pub fn write(&self, out: &Path) -> Result<()> {
        let text =
            serde_json::to_string_pretty(self).map_err(|e| Error::Runtime(format!("serialising {FILE}: {e}")))?;
        crate::io::atomic::write(&out.join(FILE), text.as_bytes())
    }

    /// Marks the run finished with `summary` and writes the manifest.
    pub fn finish<S: Serialize>(&mut self, out: &Path, summary: &S) -> Result<()> {
        self.finished = true;
        self.summary = Some(serde_json::to_value(summary).map_err(|e| Error::Runtime(format!("summary: {e}")))?);
        self.write(out)
    }

    /// What a resumed run's builds call for saying (see the module doc): a `finished` run that
    /// another build computed, reused as it is, or an unfinished one, continued from its
    /// checkpoint, that more than one build computed.
    pub fn builds_warning(&self, finished: bool) -> Option<String> {
        let list = self.builds.join(", then ");
        if finished {
            (self.builds.last().map(String::as_str) != Some(BUILD)).then(|| {
                format!(
                    "this finished run, reused as it is, was computed by femxdem {list}, not by this build ({}): \
                     run without --resume to compute it again",
                    BUILD
                )
            })
        } else {
            (self.builds.len() > 1).then(|| {
                format!(
                    "this run is computed by more than one build of femxdem ({list}): its steps are not one \
                     build's result; run without --resume to compute it with one"
                )
            })
        }
    }

    /// The run is computed afresh in its folder: by this build alone, whichever builds the
    /// folder's earlier run had.
    pub fn start_afresh(&mut self) {
        self.builds = vec![BUILD.to_string()];
    }

    /// What a `--resume` of this run into `out` finds (see the module doc).
    pub fn resume(&mut self, out: &Path) -> Result<Resume> {
        self.resume_as(out, &|v: &Value| v.clone())
    }

    /// [`Manifest::resume`], the input on disk first passed through `normalize`: read back and
    /// written again by this version, so that an input an earlier version wrote (a field it did
    /// not have, or one it wrote at its off value where this one leaves it out) compares as the
    /// same problem. `self.builds` becomes the run's; an unfinished run continued by another
    /// build than its last gets this build added, on disk at once (its checkpoints keep the
    /// manifest's key) and in `self`, whose [`Manifest::finish`] writes the list.
    pub fn resume_as(&mut self, out: &Path, normalize: &dyn Fn(&Value) -> Value) -> Result<Resume> {
        let f = out.join(FILE);
        let name = f.display().to_string();
        if !f.is_file() {
            return match held_by(out) {
                Some(other) if other != self.command => Err(refuse_other(out, &other, &self.command)),
                // A run of this command without its manifest: its checkpoint, if any, decides
                // (its key still binds it to the input).
                Some(_) => Ok(Resume::Continue(None)),
                None => Ok(Resume::Fresh),
            };
        }
        let mut old: Manifest = crate::io::json::read(&f, "run")?;
        if old.format != FORMAT {
            return Err(Error::input(&name, "format", &old.format, &format!("expected \"{FORMAT}\"")));
        }
        if old.command != self.command {
            return Err(refuse_other(out, &old.command, &self.command));
        }
        let what = if self.command == "fe2" { "problem" } else { "scene" };
        if let Some((path, was, now)) = crate::diff::difference(&normalize(&old.input), &self.input) {
            return Err(Error::input(
                &name,
                &path,
                "",
                &format!(
                    "the {what} changed since this run started: `{path}` was {was}, now {now}; run without --resume \
                     to start afresh, or into another folder"
                ),
            ));
        }
        for (p, d) in &self.files {
            match old.files.get(p) {
                Some(o) if o == d => {}
                Some(o) => {
                    return Err(Error::input(
                        &name,
                        "files",
                        p,
                        &format!(
                            "the content of this file changed since the run started (hash {o}, now {d}); run without \
                             --resume to start afresh"
                        ),
                    ))
                }
                None => return Err(Error::input(&name, "files", p, "this run did not read that file when it started")),
            }
        }
        if old.builds.is_empty() {
            old.builds.push(UNRECORDED.to_string());
        }
        if old.finished {
            self.builds = old.builds;
            return Ok(Resume::Finished(old.summary.unwrap_or(Value::Null)));
        }
        if old.builds.last().map(String::as_str) != Some(BUILD) {
            old.builds.push(BUILD.to_string());
            old.write(out)?;
        }
        let key = old.key();
        self.builds = old.builds;
        Ok(Resume::Continue(Some(key)))
    }
}

/// The command whose outputs `out` holds, by its marker files.
fn held_by(out: &Path) -> Option<String> {
    MARKERS.iter().find(|(_, files)| files.iter().any(|f| out.join(f).is_file())).map(|(c, _)| c.to_string())
}

fn refuse_other(out: &Path, other: &str, this: &str) -> Error {
    Error::input(
        "(command line)",
        "--out",
        out.display(),
        &format!("holds the outputs of a `femxdem {other}` run: `femxdem {this} --resume` cannot continue it"),
    )
}
