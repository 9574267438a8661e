//! Checkpoints of `femxdem rev` runs: the scene they belong to, the path cursor, the rows
//! already in `path.csv`, and the complete state. Written atomically; a checkpoint for another
//! scene is refused.

use crate::dem::prepare::PrepReport;
use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::io::scene::Scene;
use crate::rev::onset::Onset;
use crate::rev::path::PathCursor;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const FORMAT: &str = "femxdem-checkpoint-2";
pub const FILE: &str = "checkpoint.json";

/// A resumable point of a run.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RevCheckpoint {
    pub format: String,
    pub scene: Scene,
    pub cursor: PathCursor,
    pub rows: usize,
    pub prep: Option<PrepReport>,
    pub state: Simulation,
    /// The onset found before the checkpoint, if any (older checkpoints have none).
    #[serde(default)]
    pub onset: Option<Onset>,
    /// The onset of each tangent variant found before the checkpoint (older checkpoints,
    /// whose scenes have no variants, have none).
    #[serde(default)]
    pub variant_onsets: Vec<Option<Onset>>,
    /// The FNV-1a hash (`io::seal`) of this checkpoint's JSON written with an empty
    /// `content_hash`: a checkpoint changed in any value is refused.
    #[serde(default)]
    pub content_hash: String,
}

impl RevCheckpoint {
    /// The hash of the checkpoint's JSON with an empty `content_hash`.
    fn digest(&mut self) -> Result<String> {
        let kept = std::mem::take(&mut self.content_hash);
        let text = serde_json::to_string(&*self).map_err(|e| Error::Runtime(format!("serialising checkpoint: {e}")));
        self.content_hash = kept;
        Ok(crate::io::seal::hex(crate::io::seal::fnv1a(text?.as_bytes())))
    }
    /// Sets `content_hash` (before writing; tools that make checkpoints call it too).
    pub fn seal(&mut self) -> Result<()> {
        self.content_hash = self.digest()?;
        Ok(())
    }
}

/// Writes `out/checkpoint.json` atomically, with its content hash.
pub fn write(out: &Path, ck: &mut RevCheckpoint) -> Result<()> {
    ck.seal()?;
    let s = serde_json::to_string(ck).map_err(|e| Error::Runtime(format!("serialising checkpoint: {e}")))?;
    crate::io::atomic::write(&out.join(FILE), s.as_bytes())
}

/// Reads `out/checkpoint.json` if there is one; it must have been written for `scene`.
pub fn read(out: &Path, scene: &Scene) -> Result<Option<RevCheckpoint>> {
    let f = out.join(FILE);
    if !f.is_file() {
        return Ok(None);
    }
    let name = f.display().to_string();
    let mut ck: RevCheckpoint = crate::io::json::read(&f, "checkpoint")?;
    if ck.format != FORMAT {
        return Err(Error::input(&name, "format", &ck.format, &format!("expected \"{FORMAT}\"")));
    }
    if ck.digest()? != ck.content_hash {
        return Err(Error::input(
            &name,
            "content_hash",
            &ck.content_hash,
            "does not match the checkpoint's content: it was changed or corrupted since it was written",
        ));
    }
    // The description is a note, not part of the run: an edit of it is no change.
    let same = Scene { description: String::new(), ..ck.scene.clone() }
        == Scene { description: String::new(), ..scene.clone() };
    if !same {
        let (a, b) = (serde_json::to_value(&ck.scene), serde_json::to_value(scene));
        let diff = a.ok().zip(b.ok()).and_then(|(a, b)| crate::diff::difference(&a, &b));
        return Err(match diff {
            Some((field, was, now)) => Error::input(
                &name,
                &format!("scene.{field}"),
                "",
                &format!("the checkpoint was written for another scene: `{field}` was {was}, now {now}"),
            ),
            None => Error::input(&name, "scene", "", "the checkpoint was written for a different scene"),
        });
    }
    crate::dem::validate::validate_state(&ck.state, &name)?;
    ck.state.after_load();
    // The cursor is the path's schedule for this scene and state (a corrupted one divided by
    // zero, or would run a path of another length).
    let c = ck.cursor;
    let fits = |(steps, every, _): (u64, u64, f64)| {
        c.steps == steps && c.every == every && c.k <= steps && c.alpha_end == scene.loading.alpha_end
    };
    if !crate::rev::path::path_steps(&ck.state, &scene.path_spec()).is_ok_and(fits) {
        return Err(Error::input(
            &name,
            "cursor",
            format!("{c:?}"),
            "is not the schedule of this scene's path on the checkpoint's state",
        ));
    }
    Ok(Some(ck))
}
