//! Running a scene end to end: packing (prepared or loaded) → path → `path.csv`, `final.json`.
//! Rows are flushed as they are written, and a checkpoint lets an interrupted run resume.

use crate::dem::prepare::{prepare, time_step, PrepReport};
use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::io::csv::PathWriter;
use crate::io::packing;
use crate::io::scene::Scene;
use crate::rev::path::{advance_path, start_path, PathCursor};
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// What a run reports.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub n: usize,
    pub prep: Option<PrepReport>,
    pub peak_q_over_p: f64,
    pub final_q_over_p: f64,
    pub final_p: f64,
    pub steps: u64,
    pub path_seconds: f64,
    pub ns_per_particle_step: f64,
    pub resumed_at_step: Option<u64>,
    /// Onset of det Q ≤ 0 along the path (runs with tangents).
    pub onset: Option<crate::rev::tangent::Onset>,
}

/// How often a run writes `checkpoint.json`.
#[derive(Clone, Copy, Debug)]
pub struct RunOptions {
    pub resume: bool,
    /// Wall-clock seconds between checkpoints (0: after every output row).
    pub checkpoint_seconds: f64,
    /// Stop (with a checkpoint) once `path.csv` holds this many rows: runs in chunks.
    pub max_rows: Option<usize>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { resume: false, checkpoint_seconds: 30.0, max_rows: None }
    }
}

const CHECKPOINT_FORMAT: &str = "femxdem-checkpoint-1";

/// A resumable point of a run: the scene it belongs to, the path cursor, the rows already in
/// `path.csv`, and the complete state.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Checkpoint {
    format: String,
    scene: Scene,
    cursor: PathCursor,
    rows: usize,
    prep: Option<PrepReport>,
    state: Simulation,
    /// The onset found before the checkpoint, if any (older checkpoints have none).
    #[serde(default)]
    onset: Option<crate::rev::tangent::Onset>,
}

/// Prepares the scene's packing, or loads the one it names, with the scene's contact law
/// and time step applied for loading.
pub fn initial_state(scene: &Scene, bar: Option<&ProgressBar>) -> Result<(Simulation, Option<PrepReport>)> {
    let (mut sim, rep) = match &scene.packing {
        Some(p) => (packing::read(p)?.0, None),
        None => {
            let (s, r) = prepare(&scene.recipe(), bar)?;
            (s, Some(r))
        }
    };
    apply_scene(&mut sim, scene);
    Ok((sim, rep))
}

/// The scene's loading-time law (friction μ), time step and skin, applied to a state.
pub fn apply_scene(sim: &mut Simulation, scene: &Scene) {
    sim.law = scene.contact.law(scene.preparation.sigma0, scene.contact.mu);
    sim.dt = time_step(&sim.particles, &sim.law, scene.numerics.dt_factor);
    sim.nlist.skin = scene.numerics.skin * scene.sample.mean_diameter;
    sim.refresh_dashpots();
    sim.invalidate_neighbours();
}

fn write_checkpoint(out: &Path, ck: &Checkpoint) -> Result<()> {
    let tmp = out.join("checkpoint.json.tmp");
    let s = serde_json::to_string(ck).map_err(|e| Error::Runtime(format!("serialising checkpoint: {e}")))?;
    std::fs::write(&tmp, s).map_err(|e| Error::io(&tmp, e))?;
    let dst = out.join("checkpoint.json");
    std::fs::rename(&tmp, &dst).map_err(|e| Error::io(&dst, e))
}

fn read_checkpoint(out: &Path, scene: &Scene) -> Result<Option<Checkpoint>> {
    let f = out.join("checkpoint.json");
    if !f.is_file() {
        return Ok(None);
    }
    let name = f.display().to_string();
    let text = std::fs::read_to_string(&f).map_err(|e| Error::io(&f, e))?;
    let de = &mut serde_json::Deserializer::from_str(&text);
    let mut ck: Checkpoint = serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        Error::input(&name, &field, "", &e.into_inner().to_string())
    })?;
    if ck.format != CHECKPOINT_FORMAT {
        return Err(Error::input(&name, "format", &ck.format, &format!("expected \"{CHECKPOINT_FORMAT}\"")));
    }
    if &ck.scene != scene {
        return Err(Error::input(&name, "scene", "", "the checkpoint was written for a different scene"));
    }
    ck.state.restore_workspace();
    Ok(Some(ck))
}

/// Writes `out/fluct_<row>.vtu`: the discs at the tangent row's state with the displacement
/// fluctuation field of the tangent's main step (paper Fig. 10).
fn write_fluctuation_map(out: &Path, row: usize, sim: &Simulation, field: &[crate::math::Vec2]) -> Result<()> {
    let (frame, _) = sim.frame();
    let periodic = sim.boundary == crate::dem::Boundary::Periodic;
    let x: Vec<_> = sim
        .particles
        .s
        .iter()
        .map(
            |s| if periodic { frame * crate::math::Vec2::new(s.x - s.x.floor(), s.y - s.y.floor()) } else { frame * s },
        )
        .collect();
    crate::io::vtu::write_points(
        &out.join(format!("fluct_{row:04}.vtu")),
        &x,
        &sim.particles.radius,
        &[("delta", field)],
    )
}

/// Runs a scene into `out`: writes `path.csv` (flushed per row), `final.json`, and
/// `prepared.json` when it prepared the packing; with `opts.resume`, continues from
/// `out/checkpoint.json` bit for bit.
pub fn run_scene(scene: &Scene, out: &Path, opts: RunOptions, bar: Option<&ProgressBar>) -> Result<RunSummary> {
    run_scene_from(scene, None, out, opts, bar)
}

/// As [`run_scene`], from a given initial state (with its preparation report) instead of the
/// scene's packing: ensembles prepare once and run several paths from the same sample.
pub fn run_scene_from(
    scene: &Scene,
    given: Option<(Simulation, Option<PrepReport>)>,
    out: &Path,
    opts: RunOptions,
    bar: Option<&ProgressBar>,
) -> Result<RunSummary> {
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let spec = scene.path_spec();
    let resumed = if opts.resume { read_checkpoint(out, scene)? } else { None };
    let resumed_at = resumed.as_ref().map(|c| c.state.step);
    // A resumed run keeps the onset found before the checkpoint; a bracket still open then is not
    // checkpointed, so an onset first seen after a resume is located to its tangent row only.
    let mut onset = crate::rev::tangent::OnsetTracker::default();
    onset.onset = resumed.as_ref().and_then(|c| c.onset.clone());
    let (mut sim, prep, mut cur, mut w, mut rows, mut peak) = match resumed {
        Some(ck) => {
            let (w, qp) = PathWriter::resume(&out.join("path.csv"), ck.rows)?;
            let peak = qp.iter().skip(1).cloned().fold(f64::NEG_INFINITY, f64::max);
            (ck.state, ck.prep, ck.cursor, w, ck.rows, peak)
        }
        None => {
            let (mut sim, prep) = match given {
                Some((mut sim, prep)) => {
                    apply_scene(&mut sim, scene);
                    (sim, prep)
                }
                None => initial_state(scene, bar)?,
            };
            if prep.is_some() {
                packing::write(
                    &out.join("prepared.json"),
                    &packing::to_file(&sim, scene.preparation.sigma0, "prepared"),
                )?;
            }
            let cur = start_path(&mut sim, &spec)?;
            let mut w = PathWriter::create(&out.join("path.csv"))?;
            let (m, t) = crate::rev::path::output_row(&sim, &spec, 0)?;
            w.row(&sim, &m, t.as_ref())?;
            if let Some(t) = &t {
                onset.observe(&sim, &cur, t, &spec)?;
            }
            if let Some(t) = t.filter(|t| !t.field.is_empty()) {
                write_fluctuation_map(out, 0, &sim, &t.field)?;
            }
            (sim, prep, cur, w, 1usize, f64::NEG_INFINITY)
        }
    };
    let (mut last_qp, mut last_p) = (0.0, 0.0);
    let step0 = sim.step;
    let t0 = Instant::now();
    let mut last_ck = Instant::now();

    if let Some(b) = bar {
        b.set_position(cur.k);
        b.set_message("loading path");
    }
    advance_path(
        &mut sim,
        &spec,
        &mut cur,
        &mut |s, m, t, c| {
            if let Some(t) = t {
                onset.observe(s, c, t, &spec)?;
            }
            peak = peak.max(m.q_over_p);
            last_qp = m.q_over_p;
            last_p = m.p;
            w.row(s, m, t)?;
            if let Some(t) = t.filter(|t| !t.field.is_empty()) {
                write_fluctuation_map(out, rows, s, &t.field)?;
            }
            rows += 1;
            let stop = opts.max_rows.is_some_and(|m| rows >= m);
            if c.k < c.steps && (stop || last_ck.elapsed().as_secs_f64() >= opts.checkpoint_seconds) {
                let ck = Checkpoint {
                    format: CHECKPOINT_FORMAT.into(),
                    scene: scene.clone(),
                    cursor: *c,
                    rows,
                    prep: prep.clone(),
                    state: s.clone(),
                    onset: onset.onset.clone(),
                };
                write_checkpoint(out, &ck)?;
                last_ck = Instant::now();
                if stop {
                    return Err(Error::Stopped(format!(
                        "stopped after {rows} rows at step {}; continue with --resume",
                        s.step
                    )));
                }
            }
            Ok(())
        },
        bar,
    )?;
    let secs = t0.elapsed().as_secs_f64();
    let steps = sim.step - step0;
    packing::write(
        &out.join("final.json"),
        &packing::to_file(&sim, scene.preparation.sigma0, "final state of the path"),
    )?;
    let _ = std::fs::remove_file(out.join("checkpoint.json"));
    if spec.tangent.every > 0 {
        let f = out.join("onset.json");
        let text = serde_json::to_string_pretty(&onset.onset).unwrap_or_default();
        std::fs::write(&f, text).map_err(|e| Error::io(&f, e))?;
    }
    Ok(RunSummary {
        n: sim.n(),
        prep,
        peak_q_over_p: peak,
        final_q_over_p: last_qp,
        final_p: last_p,
        steps,
        path_seconds: secs,
        ns_per_particle_step: secs * 1e9 / (steps.max(1) as f64 * sim.n() as f64),
        resumed_at_step: resumed_at,
        onset: onset.onset,
    })
}
