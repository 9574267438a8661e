//! Running a scene end to end: packing (prepared or loaded) → path → `path.csv`, `final.json`.
//! Rows are flushed as they are written, a checkpoint lets an interrupted run resume bit for
//! bit, and the files a reader takes as finished appear only when they are.

use crate::dem::prepare::{prepare, time_step, PrepReport};
use crate::dem::{Simulation, Workspace};
use crate::error::{Error, Result};
use crate::io::checkpoint::{self, RevCheckpoint};
use crate::io::csv::{remove_if_present, PathWriter};
use crate::io::manifest::{self, Manifest, Resume};
use crate::io::packing;
use crate::io::scene::Scene;
use crate::progress::Progress;
use crate::rev::onset::{Onset, OnsetTracker};
use crate::rev::path::{advance_path, output_row, start_path, PathCursor, PathSpec};
use crate::rev::tangent::TangentRow;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// What a run reports.
#[derive(Clone, Debug, Serialize, Deserialize)]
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
    pub onset: Option<Onset>,
    /// Set when a `--resume` found the run finished (nothing was rerun; not written).
    #[serde(skip)]
    pub already_finished: bool,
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

impl RunOptions {
    /// `--checkpoint-seconds` a finite number ≥ 0; `--max-rows` ≥ 2 (row 0, the start of the
    /// path, is written before the first step, so a stop can come only after row 1).
    pub fn validate(&self) -> Result<()> {
        if !(self.checkpoint_seconds.is_finite() && self.checkpoint_seconds >= 0.0) {
            return Err(Error::input_num(
                "(command line)",
                "--checkpoint-seconds",
                self.checkpoint_seconds,
                "must be a finite number of seconds >= 0",
            ));
        }
        if let Some(m) = self.max_rows.filter(|&m| m < 2) {
            return Err(Error::input(
                "(command line)",
                "--max-rows",
                m,
                "must be >= 2: row 0 (the start of the path) is written before the first step",
            ));
        }
        Ok(())
    }
}

/// `femxdem prepare`: prepares the scene's packing and writes it to `out`.
pub fn prepare_packing(scene: &Scene, out: &Path, note: &str, progress: &dyn Progress) -> Result<PrepReport> {
    let (sim, rep) = prepare(&scene.recipe(), progress)?;
    packing::write(out, &packing::to_file(&sim, scene.preparation.sigma0, note))?;
    Ok(rep)
}

/// Prepares the scene's packing, or loads the one it names, with the scene's contact law
/// and time step applied for loading.
pub fn initial_state(scene: &Scene, progress: &dyn Progress) -> Result<(Simulation, Option<PrepReport>)> {
    let (mut sim, rep) = match &scene.packing {
        Some(p) => (packing::read(p)?.0, None),
        None => {
            let (s, r) = prepare(&scene.recipe(), progress)?;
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

/// Writes `out/fluct_<row>.vtu`: the discs at the tangent row's state with the displacement
/// fluctuation field of the tangent's main step (paper Fig. 10).
fn write_fluctuation_map(out: &Path, row: usize, sim: &Simulation, field: &[crate::math::Vec2]) -> Result<()> {
    let (frame, _) = sim.frame();
    let periodic = sim.boundary == crate::dem::Boundary::Periodic;
    let wrap = |s: &crate::math::Vec2| {
        if periodic {
            frame * crate::math::Vec2::new(s.x - s.x.floor(), s.y - s.y.floor())
        } else {
            frame * s
        }
    };
    let x: Vec<_> = sim.particles.s.iter().map(wrap).collect();
    crate::io::vtu::write_points(
        &out.join(format!("fluct_{row:04}.vtu")),
        &x,
        &sim.particles.radius,
        &[("delta", field)],
    )
}

/// The folder of tangent variant `name`'s `path.csv` and `onset.json` in a run's folder.
pub fn variant_dir(out: &Path, name: &str) -> std::path::PathBuf {
    out.join(VARIANTS).join(name)
}

/// The folder of a run's tangent variants.
const VARIANTS: &str = "variants";

/// Files a run writes; a fresh run removes those an earlier run left in the same folder, so
/// that nothing stale can pass for its result.
fn clear_outputs(out: &Path) -> Result<()> {
    let v = out.join(VARIANTS);
    if v.is_dir() {
        std::fs::remove_dir_all(&v).map_err(|e| Error::io(&v, e))?;
    }
    for f in ["final.json", "onset.json", "prepared.json", checkpoint::FILE, "path.csv", "warnings.txt", manifest::FILE]
    {
        remove_if_present(&out.join(f))?;
    }
    let entries = std::fs::read_dir(out).map_err(|e| Error::io(out, e))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("fluct_") && name.ends_with(".vtu") {
            remove_if_present(&e.path())?;
        }
    }
    Ok(())
}

/// A run in progress: the state, its cursor, the table and what the summary needs.
struct Run {
    sim: Simulation,
    prep: Option<PrepReport>,
    cur: PathCursor,
    writer: PathWriter,
    rows: usize,
    peak: f64,
    last: (f64, f64),
    onset: OnsetTracker,
    /// Per tangent variant: its table, its onset and the path spec with its tangent.
    variants: Vec<VariantRun>,
    resumed_at: Option<u64>,
}

/// A tangent variant's share of a run: the path's rows with its tangents, and its onset
/// (located to its tangent row: variants do not bisect).
struct VariantRun {
    writer: PathWriter,
    onset: OnsetTracker,
    spec: PathSpec,
}

/// The path spec of each of `spec`'s tangent variants.
fn variant_specs(spec: &PathSpec) -> Vec<PathSpec> {
    let t = &spec.tangent;
    t.variants.iter().map(|v| PathSpec { tangent: t.variant(v), ..spec.clone() }).collect()
}

impl Run {
    /// From a checkpoint: the table is cut back to the checkpoint's rows.
    fn resumed(ck: RevCheckpoint, out: &Path, spec: &PathSpec) -> Result<Self> {
        let (writer, qp) = PathWriter::resume(&out.join("path.csv"), ck.rows)?;
        let names = spec.tangent.variants.iter().map(|v| v.name.as_str());
        if ck.variant_onsets.len() != spec.tangent.variants.len() {
            return Err(Error::input(
                &out.join(checkpoint::FILE).display().to_string(),
                "variant_onsets",
                ck.variant_onsets.len(),
                &format!("the scene has {} tangent variants", spec.tangent.variants.len()),
            ));
        }
        let mut variants = Vec::new();
        for ((name, spec), onset) in names.zip(variant_specs(spec)).zip(&ck.variant_onsets) {
            let (writer, _) = PathWriter::resume(&variant_dir(out, name).join("path.csv"), ck.rows)?;
            variants.push(VariantRun { writer, onset: OnsetTracker::resumed(onset.clone()), spec });
        }
        let peak = qp.iter().skip(1).cloned().fold(f64::NEG_INFINITY, f64::max);
        // A bracket still open at the checkpoint is not kept, so an onset first seen after a
        // resume is located to its tangent row only.
        let onset = OnsetTracker::resumed(ck.onset);
        let resumed_at = Some(ck.state.step);
        // A signal before the next checkpoint: the one resumed from is still there.
        crate::app::signals::checkpointed(ck.rows as u64, None);
        Ok(Run {
            sim: ck.state,
            prep: ck.prep,
            cur: ck.cursor,
            writer,
            rows: ck.rows,
            peak,
            last: (0.0, 0.0),
            onset,
            variants,
            resumed_at,
        })
    }

    /// A fresh run: the initial state (given, loaded or prepared), the path started, row 0.
    fn start(
        scene: &Scene,
        given: Option<(Simulation, Option<PrepReport>)>,
        out: &Path,
        spec: &PathSpec,
        progress: &dyn Progress,
    ) -> Result<Self> {
        clear_outputs(out)?;
        let (mut sim, prep) = match given {
            Some((mut sim, prep)) => {
                apply_scene(&mut sim, scene);
                (sim, prep)
            }
            None => initial_state(scene, progress)?,
        };
        if prep.is_some() {
            let file = packing::to_file(&sim, scene.preparation.sigma0, "prepared");
            packing::write(&out.join("prepared.json"), &file)?;
        }
        let cur = start_path(&mut sim, spec)?;
        let writer = PathWriter::create(&out.join("path.csv"))?;
        let mut variants = Vec::new();
        for (v, spec) in spec.tangent.variants.iter().zip(variant_specs(spec)) {
            let dir = variant_dir(out, &v.name);
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            variants.push(VariantRun {
                writer: PathWriter::create(&dir.join("path.csv"))?,
                onset: OnsetTracker::default(),
                spec,
            });
        }
        let mut run = Run {
            sim,
            prep,
            cur,
            writer,
            rows: 0,
            peak: f64::NEG_INFINITY,
            last: (0.0, 0.0),
            onset: OnsetTracker::default(),
            variants,
            resumed_at: None,
        };
        let (m, t, v) = output_row(&run.sim, spec, 0, progress)?;
        let sim = run.sim.clone();
        run.record(&sim, &m, t.as_ref(), &v, &run.cur.clone(), spec, out, false)?;
        Ok(run)
    }

    /// One output row: onset tracking, the table, the fluctuation map.
    #[allow(clippy::too_many_arguments)]
    fn record(
        &mut self,
        sim: &Simulation,
        m: &crate::dem::Measure,
        t: Option<&TangentRow>,
        variants: &[TangentRow],
        cur: &PathCursor,
        spec: &PathSpec,
        out: &Path,
        on_path: bool,
    ) -> Result<()> {
        if let Some(t) = t {
            self.onset.observe(sim, cur, t, spec)?;
        }
        for (k, v) in self.variants.iter_mut().enumerate() {
            let row = variants.get(k);
            if let Some(r) = row {
                v.onset.observe(sim, cur, r, &v.spec)?;
            }
            v.writer.row(sim, m, row)?;
        }
        if on_path {
            self.peak = self.peak.max(m.q_over_p);
            self.last = (m.q_over_p, m.p);
        }
        self.writer.row(sim, m, t)?;
        if let Some(t) = t.filter(|t| !t.field.is_empty()) {
            write_fluctuation_map(out, self.rows, sim, &t.field)?;
        }
        self.rows += 1;
        Ok(())
    }

    fn checkpoint(&self, scene: &Scene, sim: &Simulation, cur: &PathCursor, out: &Path) -> Result<()> {
        let mut ck = RevCheckpoint {
            format: checkpoint::FORMAT.into(),
            scene: scene.clone(),
            cursor: *cur,
            rows: self.rows,
            prep: self.prep.clone(),
            state: sim.clone(),
            onset: self.onset.onset.clone(),
            variant_onsets: self.variants.iter().map(|v| v.onset.onset.clone()).collect(),
            content_hash: String::new(),
        };
        checkpoint::write(out, &mut ck)?;
        crate::app::signals::checkpointed(self.rows as u64, None);
        Ok(())
    }

    /// The path to its end, with checkpoints every `opts.checkpoint_seconds` (and a stop at
    /// `opts.max_rows`).
    fn advance(
        &mut self,
        scene: &Scene,
        spec: &PathSpec,
        out: &Path,
        opts: RunOptions,
        progress: &dyn Progress,
    ) -> Result<(u64, f64)> {
        let step0 = self.sim.step;
        let t0 = Instant::now();
        let mut last_ck = Instant::now();
        progress.set_position(self.cur.k);
        progress.message("loading path");
        let mut sim = self.sim.clone();
        let mut cur = self.cur;
        let mut ws = Workspace::default();
        advance_path(
            &mut sim,
            &mut ws,
            spec,
            &mut cur,
            &mut |s, m, t, v, c| {
                self.record(s, m, t, v, c, spec, out, true)?;
                let stop = opts.max_rows.is_some_and(|m| self.rows >= m);
                if c.k < c.steps && (stop || last_ck.elapsed().as_secs_f64() >= opts.checkpoint_seconds) {
                    self.checkpoint(scene, s, c, out)?;
                    last_ck = Instant::now();
                    if stop {
                        return Err(Error::Stopped(format!(
                            "stopped after {} rows at step {}; continue with --resume",
                            self.rows, s.step
                        )));
                    }
                }
                Ok(())
            },
            progress,
        )?;
        let steps = sim.step - step0;
        self.sim = sim;
        self.cur = cur;
        Ok((steps, t0.elapsed().as_secs_f64()))
    }

    /// The finished run's files, in an order that a kill at any point leaves resumable:
    /// `path.csv`, the variants' `path.csv` and `onset.json`, `onset.json`, then `final.json`
    /// (which marks the run finished), then the checkpoint goes.
    fn finish(
        self,
        scene: &Scene,
        spec: &PathSpec,
        out: &Path,
        (steps, secs): (u64, f64),
        manifest: &mut Manifest,
    ) -> Result<RunSummary> {
        self.writer.finish()?;
        for (v, run) in spec.tangent.variants.iter().zip(self.variants) {
            run.writer.finish()?;
            let text = serde_json::to_string_pretty(&run.onset.onset).unwrap_or_default();
            crate::io::atomic::write(&variant_dir(out, &v.name).join("onset.json"), text.as_bytes())?;
        }
        if spec.tangent.every > 0 {
            let text = serde_json::to_string_pretty(&self.onset.onset).unwrap_or_default();
            crate::io::atomic::write(&out.join("onset.json"), text.as_bytes())?;
        }
        let file = packing::to_file(&self.sim, scene.preparation.sigma0, "final state of the path");
        packing::write(&out.join("final.json"), &file)?;
        let n = self.sim.n();
        let summary = RunSummary {
            n,
            prep: self.prep,
            peak_q_over_p: self.peak,
            final_q_over_p: self.last.0,
            final_p: self.last.1,
            steps,
            path_seconds: secs,
            ns_per_particle_step: secs * 1e9 / (steps.max(1) as f64 * n as f64),
            resumed_at_step: self.resumed_at,
            onset: self.onset.onset,
            already_finished: false,
        };
        manifest.finish(out, &summary)?;
        remove_if_present(&out.join(checkpoint::FILE))?;
        Ok(summary)
    }
}

/// Runs a scene into `out`: writes `path.csv` (flushed per row), `final.json`, and
/// `prepared.json` when it prepared the packing; with `opts.resume`, continues from
/// `out/checkpoint.json` bit for bit.
///
/// An REV run: a 60-disc periodic sample prepared at σ0 = 1, sheared isochorically to 0.4 %
/// (`F = I + α·diag(0.2, −0.2)`, α to 0.02) at the inertial number 1e-3.
/// ```
/// use femxdem::prelude::*;
/// let scene = Scene::parse(
///     r#"{"sample": {"n": 60, "seed": 2}, "loading": {"alpha_end": 0.02, "output_every": 0.01}}"#,
///     "(example)",
/// )?;
/// let out = std::env::temp_dir().join(format!("femxdem-doc-rev-{}", std::process::id()));
/// let s = run_scene(&scene, &out, RunOptions::default(), &Silent)?;
/// assert_eq!(s.n, 60);
/// assert!(s.final_p > 0.0); // compression is positive in p
/// # std::fs::remove_dir_all(&out).ok();
/// # Ok::<(), femxdem::Error>(())
/// ```
pub fn run_scene(scene: &Scene, out: &Path, opts: RunOptions, progress: &dyn Progress) -> Result<RunSummary> {
    run_scene_from(scene, None, out, opts, progress)
}

/// As [`run_scene`], from a given initial state (with its preparation report) instead of the
/// scene's packing: ensembles prepare once and run several paths from the same sample.
pub fn run_scene_from(
    scene: &Scene,
    given: Option<(Simulation, Option<PrepReport>)>,
    out: &Path,
    opts: RunOptions,
    progress: &dyn Progress,
) -> Result<RunSummary> {
    opts.validate()?;
    crate::io::atomic::check_output_dir(out, "--out")?;
    let spec = scene.path_spec();
    for w in scene.accuracy_warnings() {
        progress.warn(&w);
    }
    let files: Vec<(String, std::path::PathBuf)> =
        scene.packing.iter().map(|p| ("packing".to_string(), p.clone())).collect();
    let mut manifest = Manifest::new("rev", scene, &files, "(scene)")?;
    let found = if opts.resume { manifest.resume(out)? } else { Resume::Fresh };
    let resumed = match found {
        Resume::Finished(v) => {
            if let Some(w) = manifest.builds_warning(true) {
                progress.warn(&w);
            }
            let mut s: RunSummary = serde_json::from_value(v).map_err(|e| {
                Error::input(&out.join(manifest::FILE).display().to_string(), "summary", "", &e.to_string())
            })?;
            s.already_finished = true;
            return Ok(s);
        }
        Resume::Continue(_) => checkpoint::read(out, scene)?,
        Resume::Fresh => None,
    };
    let mut run = match resumed {
        Some(ck) => {
            if let Some(w) = manifest.builds_warning(false) {
                progress.warn(&w);
            }
            Run::resumed(ck, out, &spec)?
        }
        None => {
            let run = Run::start(scene, given, out, &spec, progress)?;
            manifest.start_afresh();
            manifest.write(out)?;
            run
        }
    };
    let (steps, secs) = run.advance(scene, &spec, out, opts, progress).map_err(|e| match e {
        // A full disk or a lost folder mid-run: what was flushed and checkpointed is kept.
        Error::Io { .. } => Error::Runtime(format!(
            "{e}; the rows written so far and the last checkpoint, if one was written, are kept in {}: \
             once the cause is fixed, the same command with --resume continues from it",
            out.display()
        )),
        e => e,
    })?;
    let unreached = unreached_targets(&spec, &run.sim.stress, scene.preparation.sigma0);
    for w in &unreached {
        progress.warn(w);
    }
    let mut warnings = scene.accuracy_warnings();
    warnings.extend(unreached);
    let warn_file = out.join("warnings.txt");
    if warnings.is_empty() {
        remove_if_present(&warn_file)?;
    } else {
        crate::io::atomic::write(&warn_file, warnings_text(&warnings).as_bytes())?;
    }
    run.finish(scene, &spec, out, (steps, secs), &mut manifest)
}

/// `warnings.txt`: one `warning: ...` line per warning (the text `Progress::warn` prints).
pub fn warnings_text(warnings: &[String]) -> String {
    warnings.iter().map(|w| format!("warning: {w}\n")).collect()
}

/// The stress-controlled components whose final stress misses the target by more than 5 % of
/// max(|target|, σ0): the servo could not follow (e.g. behind its rate cap), and the run says so
/// on stderr and in `DIR/warnings.txt` rather than exiting 0 in silence.
pub fn unreached_targets(spec: &PathSpec, stress: &crate::math::Mat2, sigma0: f64) -> Vec<String> {
    let mut out = Vec::new();
    for (c, comp) in spec.comps.iter().enumerate() {
        if let crate::dem::cell::Comp::Stress(target) = comp {
            let (i, j) = (c / 2, c % 2);
            let got = stress[(i, j)];
            if (got - target).abs() > 0.05 * target.abs().max(sigma0) {
                out.push(format!(
                    "the stress target loading.stress[{i}][{j}] = {} was not reached: the path ended at \
                     {got:.4} (the servo follows at most servo_cap times the loading rate; an unreachable target stalls)",
                    crate::error::num(*target)
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::scene::CompKind;
    use crate::math::Mat2;

    #[test]
    fn an_unreached_stress_target_is_reported() {
        let mut scene = Scene::default();
        scene.loading.control[0][0] = CompKind::Stress;
        scene.loading.stress[0][0] = -1000.0;
        let spec = scene.path_spec();
        let w = unreached_targets(&spec, &Mat2::new(-35.0, 0.0, 0.0, -1.0), 1.0);
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("loading.stress[0][0] = -1000") && w[0].contains("-35.0000"), "{}", w[0]);
        assert!(unreached_targets(&spec, &Mat2::new(-990.0, 0.0, 0.0, -1.0), 1.0).is_empty());
        assert!(unreached_targets(&Scene::default().path_spec(), &Mat2::zeros(), 1.0).is_empty());
    }
}
