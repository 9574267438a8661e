//! The FE² loop as a library: load steps over a [`Solver`] and a material batch (commit on an
//! accepted step, rollback and cut-back on a failed one: `fem::solver`), the history a run
//! carries across a checkpoint ([`History`]: Newton iterations and cut-backs per step, where
//! det Q first reached ≤ 0), and what it reports ([`Fe2Events`]: every Newton iteration and
//! cut-back as it happens, every converged nominal step; [`Checkpointer`]: the state after every step).
//! Files, printing and the packing cache belong to the caller (`app::fe2` writes the CLI's).

use crate::error::{Error, Result};
use crate::fem::{AcceptedStep, Event, InStep, Iterate, Iteration, Observer, Solver, StepHooks, Stepping};
use crate::material::{Counters, MaterialBatch};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Where det Q first reached ≤ 0.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FirstLoss {
    pub step: usize,
    pub load: f64,
    pub point: usize,
    pub x: f64,
    pub y: f64,
    pub detq_min: f64,
    pub theta_crit: f64,
}

/// Wall seconds of the Newton iterations of a run, by stage: the material-point evaluations
/// (the REVs), the deformation gradients and the assembly (with the residual), the numeric LU
/// factorisations (not part of an iteration's `seconds`: done after it, for the next one) and the
/// triangular solves; `iterations` counts them.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct TimeSplit {
    pub iterations: u64,
    pub material: f64,
    pub assembly: f64,
    pub factor: f64,
    pub solve: f64,
}

impl TimeSplit {
    /// Adds an iteration: `assembly = seconds − material − solve`.
    fn add(&mut self, it: &Iteration) {
        self.iterations += 1;
        self.material += it.material_seconds;
        self.assembly += it.seconds - it.material_seconds - it.solve_seconds;
        self.factor += it.factor_seconds;
        self.solve += it.solve_seconds;
    }
}

/// What a run carries across a checkpoint: per nominal step its Newton iterations (all its
/// sub-steps) and cut-backs, and the first loss of ellipticity.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct History {
    pub newton_iterations: Vec<usize>,
    pub cutbacks: Vec<usize>,
    pub first_loss: Option<FirstLoss>,
    /// Per nominal step, what adaptive fidelity did and the DEM particle-steps it cost.
    pub adaptive: Vec<StepAdaptive>,
    /// The first step whose particle-steps `adaptive` counts (0, or the step a run resumed at
    /// from a record that did not count them).
    pub particle_steps_from: usize,
    /// Set while a checkpoint inside a nominal step is written (and when a run resumes from
    /// one): where the step stood.
    #[serde(default)]
    pub in_step: Option<PartialStep>,
}

/// A nominal step interrupted by a checkpoint inside it: where the solver stood
/// ([`Solver::in_step`]), and what the step's accepted sub-steps and its evaluations so far
/// counted (their Newton iterations and cut-backs, their audits, the batch's counters, the wall
/// seconds), which the resumed step adds to its own.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PartialStep {
    pub solver: InStep,
    pub newton_iterations: usize,
    pub cutbacks: usize,
    pub adaptive: StepAdaptive,
    pub counters: Counters,
    pub wall: f64,
}

/// What a nominal step's sub-steps did with adaptive fidelity (`MaterialBatch::audit`): points
/// answered from predictions and in full (summed over sub-steps), audited and their errors' mean
/// and max, increments solved again in full after an audit, the REV particle-steps of the
/// step's evaluations (`Counters::rev_particle_steps`) and its evaluations (every Newton
/// iterate's) that could not be predicted, by reason (`Counters::refused`).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct StepAdaptive {
    pub predicted: usize,
    pub run: usize,
    pub audited: usize,
    pub error_mean: f64,
    pub error_max: f64,
    pub fallbacks: usize,
    pub particle_steps: u64,
    #[serde(default)]
    pub refused_evaluations: crate::material::Refused,
}

impl PartialStep {
    /// The step's Newton iterations so far: its accepted sub-steps', a first solve redone in
    /// full after an audit, and the current solve's.
    pub fn iterations(&self) -> usize {
        let current = self.solver.iterate.as_ref().map_or(0, |i| i.report.iterations);
        self.newton_iterations.saturating_add(self.solver.fallback_iterations).saturating_add(current)
    }
}

impl StepAdaptive {
    /// Adds a sub-step's audit.
    fn add(&mut self, a: &crate::material::Audit) {
        let n = self.audited + a.audited;
        if n > 0 {
            self.error_mean = (self.error_mean * self.audited as f64 + a.error_mean * a.audited as f64) / n as f64;
        }
        self.predicted += a.predicted;
        self.run += a.run;
        self.audited = n;
        self.error_max = self.error_max.max(a.error_max);
        self.fallbacks += usize::from(a.fallback);
    }
}

/// The first point whose `(min det Q, θ*)` in `dq` has lost ellipticity beyond round-off
/// (`fe2::maps::detq_class` −1).
pub fn first_lost(dq: &[(f64, f64)]) -> Option<usize> {
    let floor = crate::fe2::maps::detq_floor(dq);
    dq.iter().position(|d| crate::fe2::maps::detq_class(d.0, floor) == -1.0)
}

impl History {
    /// Records the first Gauss point of `s` whose committed `(min det Q, θ*)` in `dq`
    /// (`MaterialBatch::det_q`) has lost ellipticity ([`first_lost`]: det Q ≤ 0 beyond
    /// round-off), at nominal step `step`, unless one is recorded already.
    pub fn observe_loss(&mut self, step: usize, s: &Solver, dq: &[(f64, f64)]) {
        if self.first_loss.is_some() {
            return;
        }
        let x = s.gauss_points();
        if let Some(g) = first_lost(&dq[..x.len().min(dq.len())]) {
            let (load, [px, py]) = (s.lambda(), x[g]);
            self.first_loss =
                Some(FirstLoss { step, load, point: g, x: px, y: py, detq_min: dq[g].0, theta_crit: dq[g].1 });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::first_lost;

    #[test]
    fn det_q_is_lost_beyond_round_off_only() {
        let nan = (f64::NAN, 0.0);
        // Round-off below a median of 1e3: not lost; a clear negative value: lost.
        assert_eq!(first_lost(&[(1e3, 0.0), (-6.6e-24, 1.0), (2e3, 0.0)]), None);
        assert_eq!(first_lost(&[(1e3, 0.0), (-6.6e-24, 1.0), (-5.0, 0.3), (2e3, 0.0)]), Some(2));
        // Every point at det Q = 0 (a vanishing tangent everywhere): the Rice condition holds.
        assert_eq!(first_lost(&[(0.0, 0.0), (0.0, 0.0)]), Some(0));
        // Points without a tangent are not counted.
        assert_eq!(first_lost(&[nan, (-1.0, 0.0), (3.0, 0.0)]), Some(1));
        assert_eq!(first_lost(&[nan, nan]), None);
        assert_eq!(first_lost(&[]), None);
    }
}

/// A converged nominal step, as [`Fe2Events::step`] sees it.
#[derive(Clone, Copy, Debug)]
pub struct StepDone<'a> {
    /// The nominal step (0: the initial state) of `steps`.
    pub step: usize,
    pub steps: usize,
    /// Newton iterations and cut-backs of the step (all its sub-steps).
    pub newton_iterations: usize,
    pub cutbacks: usize,
    /// Wall seconds since the previous nominal step.
    pub wall: f64,
    /// The last sub-step's accepted step (None for the initial state).
    pub accepted: Option<&'a AcceptedStep>,
    /// Material-point evaluations per second since the run started.
    pub evaluations_per_second: f64,
    /// What the batch counted since the run started.
    pub counters: Counters,
    /// `(min det Q, θ*)` of every point's committed tangent (`MaterialBatch::det_q`, computed
    /// once per step for the history and the outputs).
    pub detq: &'a [(f64, f64)],
}

/// What a run tells its caller.
pub trait Fe2Events {
    /// Where the Newton iterations and cut-backs go as they happen (the solver calls it from
    /// inside a step, so it owns what it uses): None, nowhere.
    fn solver_events(&mut self) -> Option<Observer> {
        None
    }
    /// A nominal step converged and was committed (and the history updated): its outputs.
    fn step(&mut self, s: &Solver, batch: &dyn MaterialBatch, done: &StepDone, history: &History) -> Result<()>;
}

/// Keeps the state of a run after each converged nominal step (`Solver::state` and the history),
/// and inside a step when [`Checkpointer::checkpoint_every`] asks for it (the history's
/// `in_step` is then set: keep it with the state, and resume both).
pub trait Checkpointer {
    fn checkpoint(&mut self, s: &Solver, batch: &dyn MaterialBatch, history: &History) -> Result<()>;
    /// Wall seconds after which a checkpoint is also written inside a nominal step, after the
    /// first Newton iteration past them that can be resumed; None: after each nominal step only.
    fn checkpoint_every(&self) -> Option<f64> {
        None
    }
}

/// What a finished (or stopped) loop measured.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunStats {
    /// Material-point evaluations of this run, and their rate.
    pub evaluations: u64,
    pub evaluations_per_second: f64,
    /// What the batch counted in this run.
    pub counters: Counters,
    pub time_split: TimeSplit,
}

/// Step 0: the initial state (u = 0, λ = 0) evaluated and committed, reported as nominal step 0
/// and checkpointed.
pub fn initial<O: Fe2Events + Checkpointer + ?Sized>(
    s: &mut Solver,
    batch: &mut dyn MaterialBatch,
    history: &mut History,
    sink: &mut O,
    wall: f64,
) -> Result<()> {
    s.initial(batch)?;
    let detq = batch.det_q();
    history.observe_loss(0, s, &detq);
    let done = StepDone {
        step: 0,
        steps: 0,
        newton_iterations: 0,
        cutbacks: 0,
        wall,
        accepted: None,
        evaluations_per_second: 0.0,
        counters: Counters::default(),
        detq: &detq,
    };
    sink.step(s, batch, &done, history)?;
    sink.checkpoint(s, batch, history)
}

/// Runs (or resumes: the solver restored from a checkpoint, the history with it) the load
/// stepping to λ = 1 (`Solver::run_with`), reporting each nominal step to `sink` and
/// checkpointing it there, and inside a step as [`Checkpointer::checkpoint_every`] asks. A
/// history whose `in_step` is set (a checkpoint inside a step) continues that step where it
/// stood: the same Newton iterates, bit for bit, as the uninterrupted run. With `max_steps`,
/// stops with [`Error::Stopped`] after that many nominal steps (the checkpoint written): a run
/// in chunks.
///
/// An FE² (here FE) run with its own outputs: the reaction of the top platen at each step,
/// checkpoints kept in memory.
/// ```
/// use femxdem::prelude::*;
/// struct Out { top: Vec<f64>, saved: usize }
/// impl Fe2Events for Out {
///     fn step(&mut self, s: &Solver, _: &dyn MaterialBatch, _: &StepDone, _: &History) -> Result<()> {
///         self.top.push(s.reactions()[1].force[1]);
///         Ok(())
///     }
/// }
/// impl Checkpointer for Out {
///     fn checkpoint(&mut self, s: &Solver, b: &dyn MaterialBatch, _: &History) -> Result<()> {
///         let _state = s.state(b)?; // serde: a file, a database, ...
///         self.saved += 1;
///         Ok(())
///     }
/// }
/// let mesh = Mesh::rectangle(&Rectangle::new([1.0, 1.0], [2, 2], ElementKind::Q4))?;
/// let loads = Loads {
///     dirichlet: vec![
///         Dirichlet::components("bottom", Some(0.0), Some(0.0)),
///         Dirichlet::components("top", Some(0.0), Some(-0.05)),
///     ],
///     ..Default::default()
/// };
/// let mut s = Solver::new(mesh, loads, None)?;
/// let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; s.n_points()]);
/// let (mut h, mut out) = (History::default(), Out { top: Vec::new(), saved: 0 });
/// femxdem::fe2::run::initial(&mut s, &mut batch, &mut h, &mut out, 0.0)?;
/// let stepping = Stepping { steps: 2, ..Default::default() };
/// femxdem::fe2::run::run(&mut s, &mut batch, &stepping, None, &mut h, &mut out)?;
/// assert_eq!((out.top.len(), out.saved, h.newton_iterations.len()), (3, 3, 2));
/// assert!(out.top[2] < out.top[1] && out.top[1] < 0.0); // the platen pushes down, more and more
/// # Ok::<(), femxdem::Error>(())
/// ```
pub fn run<O: Fe2Events + Checkpointer + ?Sized>(
    s: &mut Solver,
    batch: &mut dyn MaterialBatch,
    stepping: &Stepping,
    max_steps: Option<usize>,
    history: &mut History,
    sink: &mut O,
) -> Result<RunStats> {
    let split = Arc::new(Mutex::new(TimeSplit::default()));
    let (evals0, counters0) = (batch.evaluations(), batch.counters());
    let partial = history.in_step.take();
    if let Some(p) = &partial {
        s.restore_in_step(&p.solver, batch)?;
    }
    let p = partial.unwrap_or_default();
    let (sp, mut forward) = (split.clone(), sink.solver_events());
    s.observe(Box::new(move |ev| {
        if let (Event::Iteration(it), Ok(mut t)) = (ev, sp.lock()) {
            t.add(it);
        }
        if let Some(f) = forward.as_mut() {
            f(ev);
        }
    }));
    let mut looper = Looper {
        every: sink.checkpoint_every(),
        sink,
        history,
        steps: stepping.steps,
        max_steps,
        evals0,
        counters0,
        t_run: Instant::now(),
        since: Instant::now(),
        last_checkpoint: Instant::now(),
        step: StepSoFar {
            iterations: p.newton_iterations,
            cutbacks: p.cutbacks,
            adaptive: p.adaptive,
            counters: p.counters,
            wall: p.wall,
        },
        seen: counters0,
    };
    s.run_with(batch, stepping, &mut looper)?;
    let evaluations = batch.evaluations() - evals0;
    Ok(RunStats {
        evaluations,
        evaluations_per_second: evaluations as f64 / looper.t_run.elapsed().as_secs_f64().max(1e-9),
        counters: batch.counters() - counters0,
        time_split: split.lock().map(|t| *t).unwrap_or_default(),
    })
}

/// What the nominal step being solved has counted before its current sub-step (and before the
/// checkpoint a run resumed from inside it): Newton iterations, cut-backs, audits, the batch's
/// counters, wall seconds.
#[derive(Default)]
struct StepSoFar {
    iterations: usize,
    cutbacks: usize,
    adaptive: StepAdaptive,
    counters: Counters,
    wall: f64,
}

/// The loop's side of [`Solver::run_with`]: the history, the outputs and the checkpoints.
struct Looper<'a, O: ?Sized> {
    sink: &'a mut O,
    history: &'a mut History,
    steps: usize,
    max_steps: Option<usize>,
    every: Option<f64>,
    evals0: u64,
    counters0: Counters,
    t_run: Instant,
    /// When the nominal step began (or was resumed), and the last checkpoint was written.
    since: Instant,
    last_checkpoint: Instant,
    step: StepSoFar,
    /// The batch's counters when the step began (or was resumed).
    seen: Counters,
}

impl<O: Fe2Events + Checkpointer + ?Sized> StepHooks for Looper<'_, O> {
    fn accepted(&mut self, s: &Solver, b: &dyn MaterialBatch, a: &AcceptedStep) -> Result<()> {
        self.step.iterations += a.newton.iterations;
        self.step.cutbacks += a.cutbacks;
        self.step.adaptive.add(&a.audit);
        let Some(k) = a.nominal else { return Ok(()) };
        let (n, history) = (self.steps, &mut *self.history);
        let step = std::mem::take(&mut self.step);
        history.newton_iterations.push(step.iterations);
        history.cutbacks.push(step.cutbacks);
        let now = b.counters();
        let counted = now - self.seen + step.counters;
        let mut adaptive = step.adaptive;
        adaptive.particle_steps = counted.rev_particle_steps;
        adaptive.refused_evaluations = counted.refused;
        history.adaptive.push(adaptive);
        self.seen = now;
        let detq = b.det_q();
        history.observe_loss(k, s, &detq);
        let done = StepDone {
            step: k,
            steps: n,
            newton_iterations: step.iterations,
            cutbacks: step.cutbacks,
            wall: step.wall + self.since.elapsed().as_secs_f64(),
            accepted: Some(a),
            evaluations_per_second: (b.evaluations() - self.evals0) as f64
                / self.t_run.elapsed().as_secs_f64().max(1e-9),
            counters: b.counters() - self.counters0,
            detq: &detq,
        };
        self.sink.step(s, b, &done, history)?;
        self.sink.checkpoint(s, b, history)?;
        self.last_checkpoint = Instant::now();
        if self.max_steps.is_some_and(|m| k >= m) && k < n {
            return Err(Error::Stopped(format!("stopped after step {k} of {n}; continue with --resume")));
        }
        self.since = Instant::now();
        Ok(())
    }

    fn iteration(&mut self, s: &Solver, b: &dyn MaterialBatch, it: &Iterate) -> Result<()> {
        if !self.every.is_some_and(|e| self.last_checkpoint.elapsed().as_secs_f64() >= e) {
            return Ok(());
        }
        self.history.in_step = Some(PartialStep {
            solver: s.in_step(it),
            newton_iterations: self.step.iterations,
            cutbacks: self.step.cutbacks,
            adaptive: self.step.adaptive,
            counters: b.counters() - self.seen + self.step.counters,
            wall: self.step.wall + self.since.elapsed().as_secs_f64(),
        });
        let written = self.sink.checkpoint(s, b, self.history);
        self.history.in_step = None;
        self.last_checkpoint = Instant::now();
        written
    }
}
