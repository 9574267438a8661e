//! Load stepping: nominal increments of λ, each failed one rolled back and cut back; accept and
//! reject (commit and rollback of the batch); the serialisable state of a run.

use super::{
    AcceptedStep, Event, InStep, OnStep, SavedIterate, Solver, State, StepHooks, Stepping, MIN_FRACTION_FLOOR,
};
use crate::error::{Error, Result};
use crate::material::{Audit, MaterialBatch};

/// The audit's seed of an increment: the nominal steps done and the target λ (the same on a
/// resumed run, and for any thread count).
fn audit_seed(step: usize, target: f64) -> u64 {
    (step as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ target.to_bits()
}

impl Solver {
    /// Accepts the last converged trial at `lambda`: commits the batch, stores u, F, P and
    /// the reactions.
    pub fn accept(&mut self, batch: &mut dyn MaterialBatch, lambda: f64) -> Result<()> {
        batch.commit()?;
        self.u_conv.copy_from_slice(&self.u);
        self.f_conv.copy_from_slice(&self.f);
        self.p_conv.copy_from_slice(&self.p);
        self.lambda = lambda;
        for r in &mut self.reactions {
            let tag = self.mesh.tag(&r.tag).expect("checked in Solver::new");
            let mut f = [0.0; 2];
            for &n in &tag.nodes {
                for (c, fc) in f.iter_mut().enumerate() {
                    *fc += self.fint[2 * n + c] - self.fext[2 * n + c];
                }
            }
            r.force = f;
        }
        Ok(())
    }

    /// The initial state at u = 0, λ = 0, for the outputs of step 0: the material's stresses
    /// at F = I (`Want::Stress`), the internal forces and the reactions, accepted and committed.
    /// No Newton solve: a material whose initial stresses do not balance the loads at λ = 0
    /// starts as it is, and the first step takes it to equilibrium.
    pub fn initial(&mut self, batch: &mut dyn MaterialBatch) -> Result<()> {
        self.check_batch(batch)?;
        if self.step != 0 || self.lambda != 0.0 {
            return Err(Error::Runtime("the initial state is evaluated before the first step only".into()));
        }
        self.u.copy_from_slice(&self.u_conv);
        self.constant_loads(0.0);
        self.assemble(batch, 0.0, false)?;
        batch.analyze()?;
        self.accept(batch, 0.0)?;
        Ok(())
    }

    /// Discards a trial: rolls the batch back, returns to the converged displacement.
    pub fn reject(&mut self, batch: &mut dyn MaterialBatch) {
        batch.rollback();
        self.u.copy_from_slice(&self.u_conv);
    }

    /// Runs (or resumes) the load stepping to λ = 1: `steps` nominal increments, each failed
    /// one (Newton failure or recoverable material error) rolled back and halved, regrown ×2
    /// after each success but never past the nominal size nor past the next nominal value, so
    /// that every nominal λ = k/n is reached exactly. Every accepted step commits the batch and
    /// calls `on_step(solver, batch, step)` (outputs, checkpoints via [`Solver::state`]). An
    /// increment below `min_fraction` of the nominal one is a [`Error::Runtime`] naming the
    /// step and λ.
    pub fn run(
        &mut self,
        batch: &mut dyn MaterialBatch,
        st: &Stepping,
        on_step: impl FnMut(&Solver, &dyn MaterialBatch, &AcceptedStep) -> Result<()>,
    ) -> Result<Vec<AcceptedStep>> {
        self.run_with(batch, st, &mut OnStep(on_step))
    }

    /// [`Solver::run`] with `hooks` told of every accepted step and of every Newton iteration
    /// that can be resumed ([`StepHooks`]; a checkpoint inside a step keeps [`Solver::state`]
    /// and [`Solver::in_step`]). A hook's error stops the run where it is (the trial rolled
    /// back).
    pub fn run_with(
        &mut self,
        batch: &mut dyn MaterialBatch,
        st: &Stepping,
        hooks: &mut dyn StepHooks,
    ) -> Result<Vec<AcceptedStep>> {
        self.check_stepping(batch, st)?;
        if !std::mem::take(&mut self.at_restored) {
            self.at = InStep::default();
            self.resume_iterate = None;
        } else if self.at.attempts > st.max_cutbacks || self.at.cutbacks > self.at.attempts {
            let at = (self.at.cutbacks, self.at.attempts);
            self.at = InStep::default();
            self.resume_iterate = None;
            return Err(Error::input(
                "(state)",
                "in_step.attempts",
                at.1,
                &format!("{} cut-back(s) of {} attempt(s) in a step allowing {}", at.0, at.1, st.max_cutbacks),
            ));
        }
        let n = st.steps;
        let h = 1.0 / n as f64;
        if self.steps == 0 {
            self.steps = n;
            self.dlambda = h;
        }
        let mut accepted = Vec::new();
        while self.step < n {
            let boundary = (self.step + 1) as f64 / n as f64;
            let mut target = self.lambda + self.dlambda;
            if target >= boundary - 1e-9 * self.dlambda {
                target = boundary;
            }
            match self.solve_increment_with(batch, target, &st.newton, Some(&mut *hooks)) {
                Ok(newton) => {
                    let audit = match self.at.fallback {
                        Some(first) => Audit { fallback: true, ..first },
                        None => batch.audit(audit_seed(self.step, target)).inspect_err(|_| self.reject(batch))?,
                    };
                    if audit.exceeded && self.at.fallback.is_none() {
                        // The prediction failed its audit: the increment again, every point in full.
                        self.reject(batch);
                        batch.allow_predictions(false);
                        self.at.fallback = Some(audit);
                        self.at.fallback_iterations = newton.iterations;
                        continue;
                    }
                    let mut a = self.accept_increment(batch, target, boundary, h, newton, accepted.len())?;
                    a.audit = audit;
                    self.end_fallback(batch, &mut a);
                    hooks.accepted(self, batch, &a)?;
                    accepted.push(a);
                }
                Err(e) if e.is_recoverable() => {
                    self.reject(batch);
                    if self.at.fallback.take().is_some() {
                        batch.allow_predictions(true);
                    }
                    self.cut_back(st, target, boundary, e)?;
                }
                Err(e) => {
                    self.reject(batch);
                    return Err(e);
                }
            }
        }
        Ok(accepted)
    }

    /// Where the run stands inside the nominal step, with the Newton iterate `it` (what a hook
    /// of [`Solver::run_with`] saves with [`Solver::state`] to resume inside the step).
    pub fn in_step(&self, it: &super::Iterate) -> InStep {
        InStep {
            iterate: Some(SavedIterate {
                lambda: it.lambda,
                u: self.u.clone(),
                omega: it.omega,
                prev_du: self.prev_du.clone(),
                report: it.report.clone(),
            }),
            ..self.at.clone()
        }
    }

    /// After [`Solver::restore`] of the same checkpoint: restores where the run stood inside
    /// its nominal step ([`Solver::in_step`]), so that the next [`Solver::run_with`] continues
    /// its Newton solve at the saved iterate (predictions off again when the increment was
    /// being solved in full after an audit).
    pub fn restore_in_step(&mut self, saved: &InStep, batch: &mut dyn MaterialBatch) -> Result<()> {
        if let Some(it) = &saved.iterate {
            let nd = self.u.len();
            let bad_du = !(it.prev_du.is_empty() || it.prev_du.len() == nd);
            let bad_report = it.report.iterations == 0
                || it.report.residuals.len() != it.report.iterations + 1
                || it.report.increments.len() != it.report.iterations;
            if it.u.len() != nd || bad_du {
                return Err(Error::input(
                    "(state)",
                    "in_step.iterate.u",
                    it.u.len(),
                    &format!("this problem has {nd} dofs"),
                ));
            }
            if bad_report || !(it.lambda > self.lambda && it.lambda <= 1.0) || !it.omega.is_finite() {
                return Err(Error::input(
                    "(state)",
                    "in_step.iterate",
                    it.report.iterations,
                    &format!("inconsistent Newton iterate (towards λ = {} from λ = {})", it.lambda, self.lambda),
                ));
            }
        }
        if saved.fallback.is_some() {
            batch.allow_predictions(false);
        }
        self.at = InStep { iterate: None, ..saved.clone() };
        self.resume_iterate = saved.iterate.clone();
        self.at_restored = true;
        Ok(())
    }

    /// After an accepted increment that was solved again in full: predictions allowed again, the
    /// first solve's iterations counted in the step's.
    fn end_fallback(&mut self, batch: &mut dyn MaterialBatch, a: &mut AcceptedStep) {
        if self.at.fallback.take().is_some() {
            batch.allow_predictions(true);
            a.newton.iterations = a.newton.iterations.saturating_add(self.at.fallback_iterations);
            a.audit.predicted = 0;
            a.audit.run = batch.len();
        }
    }

    /// The stepping settings and the batch checked against the solver (and a resumed state).
    fn check_stepping(&self, batch: &dyn MaterialBatch, st: &Stepping) -> Result<()> {
        self.check_batch(batch)?;
        if st.steps == 0 || st.steps > 1_000_000 {
            return Err(Error::input("(fem)", "steps", st.steps, "must be in 1..=1000000"));
        }
        if !(st.min_fraction >= MIN_FRACTION_FLOOR && st.min_fraction <= 1.0) {
            return Err(Error::input_num("(fem)", "min_fraction", st.min_fraction, "must be in [1e-6, 1]"));
        }
        if !(1..=1000).contains(&st.max_cutbacks) {
            return Err(Error::input("(fem)", "max_cutbacks", st.max_cutbacks, "must be in [1, 1000]"));
        }
        if self.steps != 0 && self.steps != st.steps {
            return Err(Error::input(
                "(fem)",
                "steps",
                st.steps,
                &format!("the state being resumed was made with {} steps", self.steps),
            ));
        }
        Ok(())
    }

    /// A converged increment to `target`: the material's analysis (det Q maps) at the nominal
    /// steps only, accepted (a failed analysis rejects it), the increment regrown ×2 up to `h`.
    fn accept_increment(
        &mut self,
        batch: &mut dyn MaterialBatch,
        target: f64,
        boundary: f64,
        h: f64,
        newton: super::NewtonReport,
        done: usize,
    ) -> Result<AcceptedStep> {
        if target == boundary {
            if let Err(e) = batch.analyze() {
                self.reject(batch);
                return Err(e);
            }
        }
        let dl = target - self.lambda;
        self.accept(batch, target)?;
        let nominal = if target == boundary {
            self.step += 1;
            self.at.attempts = 0;
            Some(self.step)
        } else {
            None
        };
        self.dlambda = (2.0 * self.dlambda).min(h);
        let a = AcceptedStep {
            count: done + 1,
            nominal,
            lambda: target,
            dlambda: dl,
            cutbacks: self.at.cutbacks,
            newton,
            reactions: self.reactions.clone(),
            audit: Audit::default(),
        };
        self.at.cutbacks = 0;
        Ok(a)
    }

    /// After a failed increment towards `target` (already rejected): halves it, or fails the
    /// run when the nominal step has had `max_cutbacks` cut-backs or the increment falls below
    /// `min_fraction` of the nominal one; tells the observer.
    fn cut_back(&mut self, st: &Stepping, target: f64, boundary: f64, e: Error) -> Result<()> {
        let n = st.steps;
        let h = 1.0 / n as f64;
        self.at.cutbacks += 1;
        self.at.attempts += 1;
        let at = &self.at;
        if at.attempts > st.max_cutbacks {
            return Err(Error::Runtime(format!(
                "load step {} of {n} failed: {} cut-backs (max_cutbacks = {}) without reaching \
                 λ = {:.6} from λ = {:.6}; the last attempt, towards λ = {target:.6}, failed{}: {e}",
                self.step + 1,
                at.attempts,
                st.max_cutbacks,
                boundary,
                self.lambda,
                self.where_failed(&e)
            )));
        }
        if let Some(obs) = self.observer.as_mut() {
            obs(&Event::CutBack { from: self.lambda, to: target, reason: e.to_string() });
        }
        let tried = target - self.lambda;
        self.dlambda = 0.5 * tried;
        if self.dlambda < st.min_fraction * h * (1.0 - 1e-9) {
            return Err(Error::Runtime(format!(
                "load step {} of {n} failed from λ = {:.6} (towards λ = {:.6}): the increment was cut to \
                 {:.6} ({} of the nominal {:.6}) and still failed{}: {e}",
                self.step + 1,
                self.lambda,
                boundary,
                tried,
                crate::error::num(tried / h),
                h,
                self.where_failed(&e)
            )));
        }
        Ok(())
    }

    /// The state after the last accepted step, with the batch's saved states.
    pub fn state(&self, batch: &dyn MaterialBatch) -> Result<State> {
        Ok(State {
            u: self.u_conv.clone(),
            lambda: self.lambda,
            step: self.step,
            steps: self.steps,
            dlambda: self.dlambda,
            f: self.f_conv.clone(),
            p: self.p_conv.clone(),
            batch: batch.save()?,
        })
    }

    /// Restores a [`State`] (and the batch's) to resume a run with [`Solver::run`].
    pub fn restore(&mut self, state: &State, batch: &mut dyn MaterialBatch) -> Result<()> {
        self.check_batch(batch)?;
        let (nd, ng) = (self.u.len(), self.space.len());
        if state.u.len() != nd || state.f.len() != ng || state.p.len() != ng {
            return Err(Error::input(
                "(state)",
                "u",
                state.u.len(),
                &format!("this problem has {nd} dofs and {ng} Gauss points"),
            ));
        }
        // A state saved before the first step has no steps and no increment yet.
        let before_run = state.steps == 0 && state.step == 0 && state.dlambda == 0.0;
        if state.step > state.steps
            || !(state.lambda >= 0.0 && state.lambda <= 1.0)
            || !(state.dlambda > 0.0 || before_run)
        {
            return Err(Error::input("(state)", "step", state.step, "inconsistent step, λ or increment"));
        }
        batch.restore(&state.batch)?;
        self.u_conv.clone_from(&state.u);
        self.u.clone_from(&state.u);
        self.f_conv.clone_from(&state.f);
        self.p_conv.clone_from(&state.p);
        self.lambda = state.lambda;
        self.step = state.step;
        self.steps = state.steps;
        self.dlambda = state.dlambda;
        Ok(())
    }
}
