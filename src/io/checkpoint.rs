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

pub const FORMAT: &str = "femxdem-checkpoint-1";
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
}

/// Writes `out/checkpoint.json` atomically.
pub fn write(out: &Path, ck: &RevCheckpoint) -> Result<()> {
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
    if &ck.scene != scene {
        return Err(Error::input(&name, "scene", "", "the checkpoint was written for a different scene"));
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
