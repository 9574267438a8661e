//! `femxdem fe2`: a macro problem solved with one material point per Gauss point (an analytic
//! law, or a DEM REV), with its outputs — `reaction.csv`, `gauss.csv`, `step_<k>.vtu` — a
//! checkpoint after every converged step, and `--resume`.

use crate::app::run::apply_scene;
use crate::dem::prepare::prepare;
use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::fe2::maps::{cauchy, p_q};
use crate::fe2::plan::{plan, Source};
use crate::fe2::run::{Checkpointer, Fe2Events, History, RunStats, StepDone};
use crate::fem::{Event, Observer, Solver};
use crate::io::csv::{fmt, remove_if_present, Table};
use crate::io::manifest::{Manifest, Resume};
use crate::io::packing;
use crate::io::problem::{MaterialSpec, PackingRef, Problem, RevSpec};
use crate::material::{Batch, LinearElastic, MaterialBatch, NeoHookean};
use crate::math::flat;
use crate::progress::{Progress, Silent};
use crate::rev::material::RevMaterial;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

mod checkpoint;
use checkpoint::{read_checkpoint, Checkpoint, Where, CHECKPOINT, FORMAT};
pub use checkpoint::{seal_checkpoint, CHECKPOINT_FORMAT};

/// Header of `reaction.csv`: one row per converged step and Dirichlet tag (step 0 = λ = 0).
pub const REACTION_HEADER: &str = "step,load,tag,reaction_x,reaction_y,newton_iters,wall_s";
/// Header of `gauss.csv`: one row per Gauss point and converged step; x, y are reference
/// coordinates; p, q of the Cauchy stress σ = P Fᵀ/J.
pub const GAUSS_HEADER: &str = "step,point,x,y,F11,F12,F21,F22,P11,P12,P21,P22,p,q,detq_min,theta_crit";

/// Wall seconds after which a run also writes a checkpoint inside a load step, by default
/// ([`Fe2Options::checkpoint_seconds`]): a step of a large mesh at its band's onset can outlast
/// a working session, and a checkpoint per step alone would start it again at every resume.
pub const DEFAULT_CHECKPOINT_SECONDS: f64 = 600.0;

/// Options of a run.
#[derive(Clone, Copy, Debug, Default)]
pub struct Fe2Options {
    /// Continue from `DIR/checkpoint.bin` (bit for bit), if there is one.
    pub resume: bool,
    /// Stop with a checkpoint (`Error::Stopped`) once this many nominal steps are done: runs
    /// in chunks.
    pub max_steps: Option<usize>,
    /// A checkpoint is also written inside a load step, after the first Newton iteration that
    /// ends this many wall seconds after the last checkpoint (0: after every iteration; None:
    /// [`DEFAULT_CHECKPOINT_SECONDS`]). Full Newton with trials from the committed states only
    /// (`MaterialBatch::trials_from_committed`); a resume continues the step's Newton iterates
    /// bit for bit.
    pub checkpoint_seconds: Option<f64>,
}

pub use crate::fe2::run::{FirstLoss, StepAdaptive, TimeSplit};

/// What a run reports (and writes to `DIR/summary.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Fe2Summary {
    pub points: usize,
    pub cells: usize,
    pub steps: usize,
    /// Newton iterations of each nominal step (all its sub-steps).
    pub newton_iterations: Vec<usize>,
    /// Cut-backs of each nominal step.
    pub cutbacks: Vec<usize>,
    pub wall_seconds: f64,
    /// Material-point evaluations in this run (not counting a resumed run's earlier part), per second.
    pub evaluations: u64,
    pub evaluations_per_second: f64,
    pub first_loss: Option<FirstLoss>,
    /// What the material points counted in this run: REV perturbation tangents that could not
    /// settle and were replaced, evaluations answered unsettled (`accept_unsettled`), condensed
    /// tangents of states far from equilibrium answered with their affine part (these change
    /// the Newton path, not the solution), evaluations answered from predictions or continued
    /// from the step's previous iterate (adaptive, `continued`); and
    /// `rev_particle_steps`, the DEM particle-steps of every REV evaluation of the whole run.
    #[serde(flatten)]
    pub counters: crate::material::Counters,
    /// Per nominal step, what adaptive fidelity did: points predicted, run and audited, the
    /// audit errors' mean and max, fallbacks, particle-steps.
    #[serde(default)]
    pub adaptive: Vec<StepAdaptive>,
    /// The first step whose particle-steps `rev_particle_steps` counts: 0, or the step a run
    /// resumed at from a checkpoint of a femxdem that did not count them.
    #[serde(default)]
    pub rev_particle_steps_from_step: usize,
    /// Where the Newton iterations of this run spent their time, summed over iterations.
    #[serde(default)]
    pub time_split: TimeSplit,
    pub resumed_at_step: Option<usize>,
    /// With `resumed_at_step`, when the checkpoint resumed from was inside the next step: its
    /// Newton iterations done then.
    #[serde(default)]
    pub resumed_inside_after_iterations: Option<usize>,
    /// The last step's reactions, per Dirichlet tag.
    pub reactions: Vec<(String, [f64; 2])>,
    /// Set when a `--resume` found the run finished (nothing was rerun; not written).
    #[serde(skip)]
    pub already_finished: bool,
}

/// A run's files — its tables with their row counts, the VTU fields, the checkpoint — and its
/// progress reports: what the FE² loop (`fe2::run`) reports to.
struct Outputs<'a> {
    out: &'a Path,
    /// The run's key, which the checkpoint carries.
    key: &'a str,
    /// The VTU fields and their collection.
    fields: crate::app::fields::Fields,
    reaction: Table,
    gauss: Table,
    reaction_rows: usize,
    gauss_rows: usize,
    /// Where the last checkpoint written is (for the failure message).
    checkpointed: Where,
    /// [`Fe2Options::checkpoint_seconds`].
    every: f64,
    progress: &'a dyn Progress,
}

/// Checks that `out` can be written before any work is done.
pub fn check_writable(out: &Path) -> Result<()> {
    crate::io::atomic::check_output_dir(out, "--out")
}

/// Refuses a problem whose solver and material points would not fit in memory
/// ([`crate::app::memory`]), naming the part that dominates: the mesh, or the REV discs.
pub fn check_memory(problem: &Problem, mesh: &crate::fem::Mesh) -> Result<()> {
    let fem = Solver::estimate_bytes(mesh, problem.quadrature_degree).map_err(|e| problem.relabel(e))?;
    let kind = mesh.kind();
    let nq = kind.rule(problem.quadrature_degree.unwrap_or(kind.default_degree())).map_or(1, |r| r.len());
    let points = mesh.n_cells() * nq;
    let (material, field, value) = match &problem.material {
        MaterialSpec::NeoHookean { .. } | MaterialSpec::LinearElastic { .. } => {
            (crate::app::memory::batch_bytes(points, std::mem::size_of::<NeoHookean>()), "", String::new())
        }
        MaterialSpec::Rev(r) => (
            points as f64 * RevMaterial::estimate_bytes(r.sample.n as usize),
            "material.rev.sample.n",
            r.sample.n.to_string(),
        ),
    };
    let what = format!(
        "{} cells with {points} Gauss points{}",
        mesh.n_cells(),
        match &problem.material {
            MaterialSpec::Rev(r) => format!(", each an REV of {} discs", r.sample.n),
            _ => String::new(),
        }
    );
    let (field, value) = if material > fem && !field.is_empty() {
        (field, value)
    } else {
        ("mesh", format!("{} cells", mesh.n_cells()))
    };
    crate::app::memory::check(&problem.file, field, value, &what, fem + material)
}

/// The problem's material, one point per Gauss point at reference positions `x`; REV packings
/// are prepared (in parallel) or read, and prepared ones cached in `cache` when given.
pub fn material_batch(
    material: &MaterialSpec,
    x: &[[f64; 2]],
    cache: Option<&Path>,
    progress: &dyn Progress,
) -> Result<Box<dyn MaterialBatch>> {
    let n = x.len();
    Ok(match material {
        MaterialSpec::NeoHookean { mu, lambda } => {
            Box::new(Batch::new(vec![NeoHookean { mu: *mu, lambda: *lambda }; n]))
        }
        MaterialSpec::LinearElastic { young, poisson } => {
            Box::new(Batch::new(vec![LinearElastic::from_young(*young, *poisson); n]))
        }
        MaterialSpec::Rev(r) => {
            let points: Vec<usize> = (0..n).collect();
            Box::new(rev_batch(r, &points, x, cache, progress)?)
        }
    })
}

/// The REV batch of Gauss points `points` (global indices) at reference positions `x`: the
/// packings the assignment names are prepared from their seeds (or read), each point copies
/// its own, weak zones change friction or packing.
pub fn rev_batch(
    r: &RevSpec,
    points: &[usize],
    x: &[[f64; 2]],
    cache: Option<&Path>,
    progress: &dyn Progress,
) -> Result<Batch<RevMaterial>> {
    // Given packings: the pool's files, then the "same" packing, then the zones' files.
    let mut given: Vec<PackingRef> = r.pool_packings.iter().cloned().map(PackingRef::File).collect();
    let base = match &r.packing {
        Some(p) => {
            given.push(p.clone());
            Source::Given(given.len() - 1)
        }
        None => Source::Seed(r.sample.seed),
    };
    let zones: Vec<_> = r
        .weak_zones
        .iter()
        .map(|z| {
            let src = match (&z.packing, z.seed) {
                (Some(f), _) => {
                    given.push(PackingRef::File(f.clone()));
                    Some(Source::Given(given.len() - 1))
                }
                (None, Some(s)) => Some(Source::Seed(s)),
                (None, None) => None,
            };
            (z.region.clone(), z.mu, src)
        })
        .collect();
    let pool_given = (!r.pool_packings.is_empty()).then_some(r.pool_packings.len());
    let pl = plan(&r.assign, base, r.sample.seed, pool_given, &zones, points, x)?;
    batch_from_plan(r, &pl, &given, cache, progress)
}

/// The weak zones of `r` that hold no Gauss point of `x` (they change nothing), as warnings.
pub fn empty_zones(r: &RevSpec, x: &[[f64; 2]]) -> Vec<String> {
    r.weak_zones
        .iter()
        .enumerate()
        .filter(|(_, z)| !x.iter().any(|p| z.region.contains(*p)))
        .map(|(k, z)| {
            format!(
                "material.rev.weak_zones[{k}] ({}) holds no Gauss point: it changes nothing; enlarge it or refine the \
                 mesh",
                serde_json::to_string(&z.region).unwrap_or_default()
            )
        })
        .collect()
}

/// The REV batch of a plan: its packings prepared from their seeds (in parallel, cached in
/// `cache` when given) or read from `given` (indexed by [`Source::Given`]), each with the
/// REV's loading-time law applied, one point per planned Gauss point.
pub fn batch_from_plan(
    r: &RevSpec,
    pl: &crate::fe2::plan::Plan,
    given: &[PackingRef],
    cache: Option<&Path>,
    progress: &dyn Progress,
) -> Result<Batch<RevMaterial>> {
    let scene = r.scene();
    let seeds = pl.sources.iter().filter(|s| matches!(s, Source::Seed(_))).count();
    if seeds > 0 {
        progress.note(&format!("fe2: {seeds} REV packing(s) of {} discs to prepare or reuse", r.sample.n));
    }
    let states: Vec<Simulation> = pl
        .sources
        .par_iter()
        .map(|src| -> Result<Simulation> {
            let mut sim = match src {
                Source::Seed(s) => prepared(&scene, *s, cache)?,
                Source::Given(k) => match &given[*k] {
                    PackingRef::File(f) => packing::read(f)?.0,
                    PackingRef::Inline(v) => packing::from_value(v, "(inline packing)")?.0,
                },
            };
            apply_scene(&mut sim, &scene);
            Ok(sim)
        })
        .collect::<Result<_>>()?;
    check_fit(r, pl, given, &states)?;
    crate::fe2::rev_batch::build(&states, pl, Arc::new(r.settings()))
}

/// Given packings must fit the REV section as `femxdem rev` requires of a scene's packing: the
/// same boundary (periodic or walls), and `sample.n` discs (which the readers set from the first
/// given packing when the section does not state it).
fn check_fit(r: &RevSpec, pl: &crate::fe2::plan::Plan, given: &[PackingRef], states: &[Simulation]) -> Result<()> {
    for (src, sim) in pl.sources.iter().zip(states) {
        let Source::Given(k) = src else { continue };
        let name = match &given[*k] {
            PackingRef::File(f) => f.display().to_string(),
            PackingRef::Inline(_) => "(inline packing)".to_string(),
        };
        if sim.boundary.name() != r.boundary.name() {
            return Err(Error::input(
                &name,
                "summary.boundary",
                sim.boundary.name(),
                &format!(
                    "the REV section asks for boundary \"{}\": a packing must be prepared with it",
                    r.boundary.name()
                ),
            ));
        }
        if sim.n() != r.sample.n as usize {
            return Err(Error::input(
                &name,
                "summary.n",
                sim.n(),
                &format!(
                    "the REV section's sample.n is {}: every packing of the batch, given or prepared, must have as \
                     many discs",
                    r.sample.n
                ),
            ));
        }
    }
    Ok(())
}

/// The packing of `scene` with seed `seed`: from `cache/seed_<seed>.json` when its recorded
/// scene is this one, else prepared (and cached).
fn prepared(scene: &crate::io::scene::Scene, seed: u64, cache: Option<&Path>) -> Result<Simulation> {
    let mut sc = scene.clone();
    sc.sample.seed = seed;
    let key = serde_json::to_string(&sc).map_err(|e| Error::Runtime(format!("serialising a scene: {e}")))?;
    let files = cache.map(|d| (d.join(format!("seed_{seed}.json")), d.join(format!("seed_{seed}.scene.json"))));
    if let Some((pf, sf)) = &files {
        if std::fs::read_to_string(sf).is_ok_and(|s| s == key) && pf.is_file() {
            return Ok(packing::read(pf)?.0);
        }
    }
    let (sim, _) = prepare(&sc.recipe(), &Silent)?;
    if let Some((pf, sf)) = &files {
        std::fs::create_dir_all(pf.parent().unwrap_or(Path::new("."))).map_err(|e| Error::io(pf, e))?;
        // The packing first, then the scene that makes it valid.
        packing::write(pf, &packing::to_file(&sim, sc.preparation.sigma0, &format!("FE² REV, seed {seed}")))?;
        crate::io::atomic::write(sf, key.as_bytes())?;
    }
    Ok(sim)
}

/// Files a run writes; a fresh run removes those an earlier run left.
fn clear_outputs(out: &Path) -> Result<()> {
    let files = ["reaction.csv", "gauss.csv", "summary.json", "warnings.txt", crate::app::fields::PVD, CHECKPOINT];
    for f in files.into_iter().chain([crate::io::manifest::FILE]) {
        remove_if_present(&out.join(f))?;
    }
    for e in std::fs::read_dir(out).map_err(|e| Error::io(out, e))?.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("step_") && name.ends_with(".vtu") {
            remove_if_present(&e.path())?;
        }
    }
    Ok(())
}

impl<'a> Outputs<'a> {
    fn create(
        out: &'a Path,
        key: &'a str,
        (output_every, every): (usize, f64),
        progress: &'a dyn Progress,
    ) -> Result<Self> {
        Ok(Outputs {
            every,
            out,
            key,
            fields: crate::app::fields::Fields::new(output_every),
            reaction: Table::create(&out.join("reaction.csv"), REACTION_HEADER)?,
            gauss: Table::create(&out.join("gauss.csv"), GAUSS_HEADER)?,
            reaction_rows: 0,
            gauss_rows: 0,
            checkpointed: Where::default(),
            progress,
        })
    }

    /// The outputs of a run resumed at `ck` into the restored solver `s` of `steps` steps.
    fn resume(
        out: &'a Path,
        key: &'a str,
        (output_every, steps, every): (usize, usize, f64),
        progress: &'a dyn Progress,
        (ck, s): (&Checkpoint, &Solver),
    ) -> Result<Self> {
        let (reaction, kept) = Table::resume(&out.join("reaction.csv"), REACTION_HEADER, ck.reaction_rows)?;
        let (gauss, _) = Table::resume(&out.join("gauss.csv"), GAUSS_HEADER, ck.gauss_rows)?;
        // A signal before the next checkpoint: the one resumed from is still there.
        Where::of(ck).signal();
        Ok(Outputs {
            every,
            out,
            key,
            fields: crate::app::fields::Fields::resume(output_every, s, steps, &kept),
            reaction,
            gauss,
            reaction_rows: ck.reaction_rows,
            gauss_rows: ck.gauss_rows,
            checkpointed: Where::of(ck),
            progress,
        })
    }

    /// The rows of nominal step `step` (λ = the solver's load).
    fn rows(&mut self, s: &Solver, dq: &[(f64, f64)], step: usize, newton: usize, wall: f64) -> Result<()> {
        let load = s.lambda();
        let rows: Vec<String> = s
            .reactions()
            .iter()
            .map(|r| {
                format!("{step},{},{},{},{},{newton},{wall:.6}", fmt(load), r.tag, fmt(r.force[0]), fmt(r.force[1]))
            })
            .collect();
        self.reaction.lines(&rows)?;
        self.reaction_rows += rows.len();
        let (x, f, p) = (s.gauss_points(), s.deformation_gradients(), s.stresses());
        let mut rows = Vec::with_capacity(x.len());
        for g in 0..x.len() {
            let (pp, q) = p_q(&cauchy(&f[g], &p[g]));
            let mut v = vec![step.to_string(), g.to_string(), fmt(x[g][0]), fmt(x[g][1])];
            v.extend(flat(&f[g]).iter().chain(&flat(&p[g])).map(|c| fmt(*c)));
            v.extend([pp, q, dq[g].0, dq[g].1].iter().map(|c| fmt(*c)));
            rows.push(v.join(","));
        }
        self.gauss.lines(&rows)?;
        self.gauss_rows += rows.len();
        Ok(())
    }
}

impl Fe2Events for Outputs<'_> {
    fn solver_events(&mut self) -> Option<Observer> {
        let print = self.progress.printer();
        Some(Box::new(move |ev| {
            match ev {
            Event::Iteration(it) => print(&format!(
                "fe2:   load {:.4} iteration {}: residual {:.3e} ({:.2e} of the first), correction {:.3e}, {:.1} s \
             (material {:.3e} s, F and assembly {:.3e} s, LU factor {:.3e} s + solve {:.3e} s)",
                it.lambda,
                it.iteration,
                it.residual,
                it.residual / it.first_residual.max(f64::MIN_POSITIVE),
                it.increment,
                it.seconds,
                it.material_seconds,
                it.seconds - it.material_seconds - it.solve_seconds,
                it.factor_seconds,
                it.solve_seconds
            )),
            Event::CutBack { from, to, reason } => {
                print(&format!("fe2:   cut back: the increment {from:.6} -> {to:.6} failed: {reason}"))
            }
            Event::Resumed { lambda, iteration, residual, saved } => print(&format!(
                "fe2:   resumed inside the increment to load {lambda:.4} at iteration {iteration}: residual {residual:.6e} {}",
                if residual.to_bits() == saved.to_bits() {
                    "(as saved, bit for bit)".to_string()
                } else {
                    format!("(saved {saved:.6e}: the material's answers changed since the checkpoint)")
                }
            )),
        }
        }))
    }

    fn step(&mut self, s: &Solver, _: &dyn MaterialBatch, d: &StepDone, h: &History) -> Result<()> {
        let k = d.step;
        self.rows(s, d.detq, k, d.newton_iterations, d.wall)?;
        self.fields.step(self.out, k, d.steps, s, d.detq)?;
        let Some(a) = d.accepted else { return Ok(()) };
        let res = &a.newton.residuals;
        self.progress.note(&format!(
            "fe2: step {k}/{} load {:.4} newton {} (residual {:.2e} -> {:.2e}){}{} {:.1} s, {:.1} evaluations/s{}{}",
            d.steps,
            a.lambda,
            d.newton_iterations,
            res.first().copied().unwrap_or(0.0),
            res.last().copied().unwrap_or(0.0),
            if d.cutbacks > 0 { format!(", {} cut-back(s)", d.cutbacks) } else { String::new() },
            adaptive_note(h.adaptive.last()),
            d.wall,
            d.evaluations_per_second,
            counters_note(d.counters),
            h.first_loss
                .as_ref()
                .filter(|f| f.step == k)
                .map_or(String::new(), |f| format!(", det Q <= 0 first at point {} ({:.4}, {:.4})", f.point, f.x, f.y))
        ));
        self.progress.set_position(k as u64);
        Ok(())
    }
}

impl Checkpointer for Outputs<'_> {
    fn checkpoint(&mut self, s: &Solver, batch: &dyn MaterialBatch, h: &History) -> Result<()> {
        let ck = Checkpoint {
            format: FORMAT.into(),
            problem: self.key.into(),
            state: s.state(batch)?,
            reaction_rows: self.reaction_rows,
            gauss_rows: self.gauss_rows,
            newton_iterations: h.newton_iterations.clone(),
            cutbacks: h.cutbacks.clone(),
            first_loss: h.first_loss.clone(),
            adaptive: h.adaptive.clone(),
            particle_steps_from: h.particle_steps_from,
            in_step: h.in_step.clone(),
        };
        let bytes = bincode::serialize(&ck).map_err(|e| Error::Runtime(format!("serialising the checkpoint: {e}")))?;
        crate::io::atomic::write(&self.out.join(CHECKPOINT), &seal_checkpoint(&bytes))?;
        self.checkpointed = Where::of(&ck);
        self.checkpointed.signal();
        if let Some(i) = self.checkpointed.iterations {
            self.progress.printer()(&format!(
                "fe2:   checkpoint inside load step {} ({i} Newton iteration(s))",
                s.step() + 1
            ));
        }
        Ok(())
    }

    fn checkpoint_every(&self) -> Option<f64> {
        Some(self.every)
    }
}

/// Runs a problem into `out`. With `opts.resume`, a folder whose `run.json` holds this
/// problem unfinished continues from its checkpoint; one that holds it finished returns its
/// summary with `already_finished` (nothing is rerun); one that holds another problem, or the
/// outputs of another command, is refused naming what differs. The loop is `fe2::run`; this
/// layer keeps the files, the progress reports and the packing cache.
pub fn run_problem(problem: &Problem, out: &Path, opts: Fe2Options, progress: &dyn Progress) -> Result<Fe2Summary> {
    opts.check()?;
    check_writable(out)?;
    let t0 = Instant::now();
    let mut manifest = Manifest::new("fe2", problem, &problem.input_files(), &problem.file)?;
    let mut key = manifest.key();
    let found = if opts.resume { manifest.resume_as(out, &normalized)? } else { Resume::Fresh };
    if let Resume::Finished(v) = found {
        if let Some(w) = manifest.builds_warning(true) {
            progress.warn(&w);
        }
        return finished_summary(out, v);
    }
    // The checkpoints of a run carry the key of the manifest it started with (an earlier
    // version's serialisation of the same problem), the ones it writes from here too.
    if let Resume::Continue(Some(k)) = &found {
        key.clone_from(k);
    }
    let every = opts.checkpoint_seconds.unwrap_or(DEFAULT_CHECKPOINT_SECONDS);
    let (mut solver, mut batch, warnings) = set_up(problem, out, progress)?;
    let resumed =
        if matches!(found, Resume::Continue(_)) { read_checkpoint(out, &key, solver.n_points())? } else { None };
    let mut history = History::default();
    let (mut outputs, resumed_at) = match resumed {
        Some(ck) => {
            if let Some(w) = manifest.builds_warning(false) {
                progress.warn(&w);
            }
            solver.restore(&ck.state, batch.as_mut())?;
            history = ck.history();
            let every = (problem.output_every, problem.stepping().steps, every);
            (Outputs::resume(out, &key, every, progress, (&ck, &solver))?, Some(Where::of(&ck)))
        }
        None => {
            manifest.start_afresh();
            clear_outputs(out)?;
            manifest.write(out)?;
            if !warnings.is_empty() {
                let text = crate::app::run::warnings_text(&warnings);
                crate::io::atomic::write(&out.join("warnings.txt"), text.as_bytes())?;
            }
            let mut o = Outputs::create(out, &key, (problem.output_every, every), progress)?;
            crate::fe2::run::initial(&mut solver, batch.as_mut(), &mut history, &mut o, t0.elapsed().as_secs_f64())?;
            (o, None)
        }
    };
    let stepping = problem.stepping();
    progress.set_length(stepping.steps as u64);
    progress.set_position(solver.step() as u64);
    let ran = crate::fe2::run::run(&mut solver, batch.as_mut(), &stepping, opts.max_steps, &mut history, &mut outputs);
    let stats = ran.map_err(|e| failure(e, outputs.checkpointed, out))?;
    let Outputs { reaction, gauss, .. } = outputs;
    reaction.finish()?;
    gauss.finish()?;
    let summary = summary_of((&solver, stepping.steps), history, &stats, t0.elapsed().as_secs_f64(), resumed_at);
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    crate::io::atomic::write(&out.join("summary.json"), text.as_bytes())?;
    manifest.finish(out, &summary)?;
    remove_if_present(&out.join(CHECKPOINT))?;
    Ok(summary)
}

/// The summary of a run that reached λ = 1 in `wall` seconds (this process's), from its solver,
/// its history (over every chunk) and this process's loop statistics.
fn summary_of(
    (solver, steps): (&Solver, usize),
    history: History,
    stats: &RunStats,
    wall: f64,
    resumed_at: Option<Where>,
) -> Fe2Summary {
    let History { newton_iterations, cutbacks, first_loss, adaptive, particle_steps_from, in_step: _ } = history;
    // The particle-steps of the whole run (a resumed one's earlier part included).
    let counters = crate::material::Counters {
        rev_particle_steps: adaptive.iter().map(|a| a.particle_steps).sum(),
        ..stats.counters
    };
    Fe2Summary {
        points: solver.n_points(),
        cells: solver.mesh().n_cells(),
        steps,
        newton_iterations,
        cutbacks,
        wall_seconds: wall,
        evaluations: stats.evaluations,
        evaluations_per_second: stats.evaluations_per_second,
        first_loss,
        counters,
        adaptive,
        rev_particle_steps_from_step: particle_steps_from,
        time_split: stats.time_split,
        resumed_at_step: resumed_at.map(|w| w.step),
        resumed_inside_after_iterations: resumed_at.and_then(|w| w.iterations),
        reactions: solver.reactions().iter().map(|r| (r.tag.clone(), r.force)).collect(),
        already_finished: false,
    }
}

impl Fe2Options {
    /// The options' bounds, checked before any work.
    fn check(&self) -> Result<()> {
        if self.max_steps == Some(0) {
            return Err(Error::input("(command line)", "--max-steps", 0, "must be >= 1"));
        }
        if let Some(c) = self.checkpoint_seconds.filter(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(Error::input_num(
                "(command line)",
                "--checkpoint-seconds",
                c,
                "must be a number of seconds >= 0",
            ));
        }
        Ok(())
    }
}

/// A problem as `run.json` holds it, read back and written again by this version (defaults
/// filled, fields at their off value left out); as it is when it does not read as a problem.
fn normalized(v: &serde_json::Value) -> serde_json::Value {
    match serde_json::from_value::<Problem>(v.clone()).and_then(serde_json::to_value) {
        Ok(mut p) => {
            if let serde_json::Value::Object(m) = &mut p {
                m.remove("description");
            }
            p
        }
        Err(_) => v.clone(),
    }
}

/// The summary of a finished run that `run.json` keeps, marked `already_finished`.
fn finished_summary(out: &Path, v: serde_json::Value) -> Result<Fe2Summary> {
    let mut s: Fe2Summary = serde_json::from_value(v).map_err(|e| {
        Error::input(&out.join(crate::io::manifest::FILE).display().to_string(), "summary", "", &e.to_string())
    })?;
    s.already_finished = true;
    Ok(s)
}

/// The mesh, the solver (its Gauss rows and memory checked), the warnings of empty zones
/// (reported) and the material batch (REV packings cached in `out/packings`).
fn set_up(
    problem: &Problem,
    out: &Path,
    progress: &dyn Progress,
) -> Result<(Solver, Box<dyn MaterialBatch>, Vec<String>)> {
    let mesh = problem.build_mesh().map_err(|e| problem.relabel(e))?;
    check_memory(problem, &mesh)?;
    let solver = Solver::new(mesh, problem.loads(), problem.quadrature_degree).map_err(|e| problem.relabel(e))?;
    problem.check_rows(solver.n_points())?;
    let warnings = match &problem.material {
        MaterialSpec::Rev(r) => empty_zones(r, solver.gauss_points()),
        _ => Vec::new(),
    };
    for w in &warnings {
        progress.warn(w);
    }
    let cache: PathBuf = out.join("packings");
    let batch = material_batch(&problem.material, solver.gauss_points(), Some(&cache), progress)?;
    Ok((solver, batch, warnings))
}

/// A failed or stopped loop's error, with where its last good checkpoint is and how to go on.
fn failure(e: Error, checkpointed: Where, out: &Path) -> Error {
    let note = format!(
        "the last good checkpoint, {checkpointed}, is kept in {}; `femxdem fe2 PROBLEM --out {} --resume` \
         with the same problem retries from it",
        out.join(CHECKPOINT).display(),
        out.display()
    );
    match e {
        Error::Stopped(_) | Error::Input { .. } => e,
        // A full disk or a lost folder mid-run: what failed, then how to go on.
        Error::Io { .. } => Error::Runtime(format!("{e}; {note}")),
        e => e.context_after(&note),
    }
}

/// What a progress line says of a step's adaptive fidelity: nothing when no point predicts.
fn adaptive_note(a: Option<&StepAdaptive>) -> String {
    match a {
        Some(a) if a.predicted + a.audited + a.fallbacks > 0 || a.refused_evaluations.total() > 0 => format!(
            ", predicted {:.0} % ({} of {}), audited {} (error max {:.2e}){}{}",
            100.0 * a.predicted as f64 / (a.predicted + a.run).max(1) as f64,
            a.predicted,
            a.predicted + a.run,
            a.audited,
            a.error_max,
            if a.fallbacks > 0 { format!(", {} increment(s) again in full", a.fallbacks) } else { String::new() },
            refused_note(&a.refused_evaluations)
        ),
        _ => String::new(),
    }
}

/// Why a step's evaluations were not predicted: nothing when all were.
fn refused_note(r: &crate::material::Refused) -> String {
    let parts: Vec<String> = [
        (r.unrelaxed, "state far from equilibrium"),
        (r.skin, "motion beyond the skin"),
        (r.contact_change, "contact opens or forms"),
        (r.sliding, "contact slides"),
    ]
    .iter()
    .filter(|(n, _)| *n > 0)
    .map(|(n, why)| format!("{n} {why}"))
    .collect();
    if parts.is_empty() {
        String::new()
    } else {
        format!("; not predicted: {}", parts.join(", "))
    }
}

/// What a progress line says of the counters: nothing when none counted.
fn counters_note(c: crate::material::Counters) -> String {
    let mut parts = Vec::new();
    if c.tangent_fallbacks > 0 {
        parts.push(format!("{} tangent fallback(s)", c.tangent_fallbacks));
    }
    if c.unsettled_evaluations > 0 {
        parts.push(format!("{} unsettled evaluation(s)", c.unsettled_evaluations));
    }
    if c.unrelaxed_condensations > 0 {
        parts.push(format!("{} condensation(s) of unrelaxed states answered affine", c.unrelaxed_condensations));
    }
    if c.continued_evaluations > 0 {
        parts.push(format!("{} evaluation(s) continued from the step's previous iterate", c.continued_evaluations));
    }
    if parts.is_empty() {
        String::new()
    } else {
        format!(", so far {}", parts.join(", "))
    }
}
