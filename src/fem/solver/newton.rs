//! One Newton increment: the prescribed increment lifted into the first right-hand side, full or
//! modified Newton with the sparse LU, Aitken relaxation, the trust region on F, and the
//! residual and increment tests.

use super::{
    norm, Criterion, Event, Iterate, Iteration, NewtonReport, NewtonSettings, SavedIterate, Solver, StepHooks,
    INCREMENT_RESIDUAL_FACTOR, MAX_CORRECTION, ROUNDOFF,
};
use crate::error::{Error, Result};
use crate::material::MaterialBatch;

/// What one Newton iteration measured, for the observer and the tests.
struct Step {
    it: usize,
    residual: f64,
    increment: f64,
    t_it: std::time::Instant,
    solve_s: f64,
}

/// Where a resumed solve stands after evaluating its saved iterate again.
enum Resumed {
    Converged(NewtonReport),
    Continue(NewtonReport, f64),
}

impl Solver {
    /// Newton solve from the last converged state to load factor `lambda`. On success the
    /// solver and the batch hold the trial (converged) state: call [`Solver::accept`] or
    /// [`Solver::reject`]. Failures: [`Error::NotSettled`] (no convergence in the allowed
    /// iterations), [`Error::NonFinite`] (non-finite residual, singular tangent), or the
    /// batch's own error; all but non-recoverable material errors may be cured by a smaller step.
    pub fn solve_increment(
        &mut self,
        batch: &mut dyn MaterialBatch,
        lambda: f64,
        s: &NewtonSettings,
    ) -> Result<NewtonReport> {
        self.solve_increment_with(batch, lambda, s, None)
    }

    /// [`Solver::solve_increment`], continuing the iterate [`Solver::restore_in_step`] left
    /// (if any), and telling `hooks` of every iteration that does not end the solve and can be
    /// resumed: full Newton on a batch whose trials start from the committed states.
    pub(super) fn solve_increment_with(
        &mut self,
        batch: &mut dyn MaterialBatch,
        lambda: f64,
        s: &NewtonSettings,
        mut hooks: Option<&mut dyn StepHooks>,
    ) -> Result<NewtonReport> {
        let (mut rep, mut omega) = match self.resume_iterate.take() {
            Some(saved) => match self.resume_newton(batch, lambda, saved, s)? {
                Resumed::Converged(rep) => return Ok(rep),
                Resumed::Continue(rep, omega) => (rep, omega),
            },
            None => {
                let (rep, moved) = self.start_increment(batch, lambda)?;
                if rep.residuals[0] <= s.residual_atol && !moved {
                    return Ok(rep);
                }
                for (k, &d) in self.cons.dofs.iter().enumerate() {
                    self.rhs[d] = self.ubar[k] - self.u[d];
                }
                (rep, 1.0)
            }
        };
        let r0 = rep.residuals[0];
        let resumable = !s.modified && batch.trials_from_committed();
        self.asm.apply_bc();
        let t_fac = std::time::Instant::now();
        self.asm.factor()?;
        let mut factor_s = t_fac.elapsed().as_secs_f64();
        for it in rep.iterations + 1..=s.max_iterations {
            let t_it = std::time::Instant::now();
            self.asm.lu.solve_in_place(&mut self.rhs)?;
            let solve_s = t_it.elapsed().as_secs_f64();
            self.check_correction(lambda, it)?;
            self.material_seconds = 0.0;
            if s.aitken {
                omega = self.aitken_factor(it, omega);
            }
            let du = self.apply_correction(omega, it, s);
            rep.increments.push(du);
            rep.iterations = it;
            let tangent = !s.modified;
            self.assemble(batch, lambda, tangent)?;
            rep.tangents += tangent as usize;
            let r = self.residual();
            rep.residuals.push(r);
            let step = Step { it, residual: r, increment: du, t_it, solve_s };
            self.tell_iteration(lambda, r0, &step, if s.modified && it > 1 { 0.0 } else { factor_s });
            if let Some(c) = self.converged(lambda, r0, &step, s)? {
                rep.criterion = c;
                return Ok(rep);
            }
            if it == s.max_iterations {
                break;
            }
            if let Some(h) = hooks.as_mut().filter(|_| resumable) {
                h.iteration(self, &*batch, &Iterate { lambda, omega, report: &rep })?;
            }
            if tangent {
                self.asm.apply_bc();
                let t_fac = std::time::Instant::now();
                self.asm.factor()?;
                factor_s = t_fac.elapsed().as_secs_f64();
            }
        }
        Err(Error::NotSettled(format!(
            "Newton at λ = {lambda:.6}: no convergence in {} iteration(s) (residuals {}; asked for {:.3e})",
            s.max_iterations,
            rep.residuals.iter().map(|r| format!("{r:.3e}")).collect::<Vec<_>>().join(", "),
            (s.residual_rtol * r0).max(s.residual_atol)
        )))
    }

    /// A solve resumed at the iterate a checkpoint saved: u_k and the loads at λ, the material
    /// evaluated at u_k again (with the tangent, as iteration k did), the residual R_k; the
    /// observer told how it compares with the saved one; the convergence test of iteration k.
    fn resume_newton(
        &mut self,
        batch: &mut dyn MaterialBatch,
        lambda: f64,
        saved: SavedIterate,
        s: &NewtonSettings,
    ) -> Result<Resumed> {
        self.check_batch(batch)?;
        if saved.lambda.to_bits() != lambda.to_bits() {
            return Err(Error::input_num(
                "(state)",
                "in_step.iterate.lambda",
                saved.lambda,
                &format!("the increment resumed goes towards λ = {lambda}"),
            ));
        }
        if s.modified || saved.report.iterations >= s.max_iterations {
            return Err(Error::input(
                "(state)",
                "in_step.iterate",
                saved.report.iterations,
                &format!(
                    "a Newton iterate resumes under full Newton with more than {} iteration(s) allowed",
                    saved.report.iterations
                ),
            ));
        }
        let t_it = std::time::Instant::now();
        self.u.copy_from_slice(&saved.u);
        self.constant_loads(lambda);
        let mut ubar = std::mem::take(&mut self.ubar);
        self.cons.eval(&self.mesh, lambda, &mut ubar);
        self.ubar = ubar;
        self.prev_du = saved.prev_du;
        let mut rep = saved.report;
        self.material_seconds = 0.0;
        self.assemble(batch, lambda, true)?;
        let r = self.residual();
        let it = rep.iterations;
        let was = rep.residuals[it];
        if let Some(obs) = self.observer.as_mut() {
            obs(&Event::Resumed { lambda, iteration: it, residual: r, saved: was });
        }
        rep.residuals[it] = r;
        let step = Step { it, residual: r, increment: rep.increments[it - 1], t_it, solve_s: 0.0 };
        if let Some(c) = self.converged(lambda, rep.residuals[0], &step, s)? {
            rep.criterion = c;
            return Ok(Resumed::Converged(rep));
        }
        Ok(Resumed::Continue(rep, saved.omega))
    }

    /// The start of an increment to `lambda`: u from the converged state, the loads and the
    /// prescribed values at λ, the first assembly with the tangent, and the first right-hand
    /// side with the lifting `−K_fd g` of the prescribed increment g on the free rows. Returns
    /// the report with `R_0` and whether any prescribed value moved.
    fn start_increment(&mut self, batch: &mut dyn MaterialBatch, lambda: f64) -> Result<(NewtonReport, bool)> {
        self.check_batch(batch)?;
        if !lambda.is_finite() {
            return Err(Error::input_num("(fem)", "lambda", lambda, "must be finite"));
        }
        self.u.copy_from_slice(&self.u_conv);
        self.constant_loads(lambda);
        let mut ubar = std::mem::take(&mut self.ubar);
        self.cons.eval(&self.mesh, lambda, &mut ubar);
        self.ubar = ubar;
        let mut rep = NewtonReport {
            lambda,
            iterations: 0,
            residuals: Vec::new(),
            increments: Vec::new(),
            criterion: Criterion::Equilibrium,
            tangents: 1,
        };
        self.assemble(batch, lambda, true)?;
        self.residual();
        let mut moved = false;
        for (k, &d) in self.cons.dofs.iter().enumerate() {
            let g = self.ubar[k] - self.u[d];
            if g != 0.0 {
                moved = true;
                self.asm.lift(d, g, &self.is_bc, &mut self.rhs);
            }
        }
        let r0 = norm(self.rhs.iter().enumerate().filter(|(i, _)| !self.is_bc[*i]).map(|(_, v)| *v));
        rep.residuals.push(r0);
        if !r0.is_finite() {
            return Err(Error::NonFinite(format!("Newton at λ = {lambda}: the first residual is not finite")));
        }
        Ok((rep, moved))
    }

    /// u += ω·δu (the free part scaled by the trust region from the second iteration on; the
    /// first correction carries the prescribed increment and goes in full), the prescribed
    /// values set exactly. Returns `|ω|·‖δu‖`, the correction Newton asked for.
    fn apply_correction(&mut self, omega: f64, it: usize, s: &NewtonSettings) -> f64 {
        let scale =
            if s.max_strain_increment > 0.0 && it > 1 { self.trust_scale(omega, s.max_strain_increment) } else { 1.0 };
        for (i, (u, du)) in self.u.iter_mut().zip(&self.rhs).enumerate() {
            *u += if self.is_bc[i] { omega * du } else { scale * omega * du };
        }
        for (k, &d) in self.cons.dofs.iter().enumerate() {
            self.u[d] = self.ubar[k];
        }
        // The increment test looks at the correction Newton asked for, not at what the trust
        // region let through.
        omega.abs() * norm(self.rhs.iter().copied())
    }

    /// Tells the observer of an iteration.
    fn tell_iteration(&mut self, lambda: f64, r0: f64, st: &Step, factor_seconds: f64) {
        if let Some(obs) = self.observer.as_mut() {
            obs(&Event::Iteration(Iteration {
                lambda,
                iteration: st.it,
                residual: st.residual,
                first_residual: r0,
                increment: st.increment,
                seconds: st.t_it.elapsed().as_secs_f64(),
                material_seconds: self.material_seconds,
                solve_seconds: st.solve_s,
                factor_seconds,
            }));
        }
    }

    /// The test that ends the solve after an iteration, if one does; a non-finite residual is
    /// an error. The increment test stands in for the residual test only where the residual is
    /// near its tolerance (or at its round-off floor): a correction that vanishes while the
    /// residual stays large is a stall (or a singular system), not a solution.
    fn converged(&self, lambda: f64, r0: f64, st: &Step, s: &NewtonSettings) -> Result<Option<Criterion>> {
        let (r, du) = (st.residual, st.increment);
        if !r.is_finite() {
            return Err(Error::NonFinite(format!(
                "Newton at λ = {lambda}: non-finite residual at iteration {}",
                st.it
            )));
        }
        if r <= (s.residual_rtol * r0).max(s.residual_atol) {
            return Ok(Some(Criterion::Residual));
        }
        let floor = ROUNDOFF * norm(self.fint.iter().copied());
        if du <= s.increment_rtol * norm(self.u.iter().copied())
            && r <= INCREMENT_RESIDUAL_FACTOR * (s.residual_rtol * r0).max(s.residual_atol).max(floor)
        {
            return Ok(Some(Criterion::Increment));
        }
        if s.displacement_rtol > 0.0
            && st.it >= 2
            && du <= s.displacement_rtol * norm(self.u.iter().zip(&self.u_conv).map(|(u, c)| u - c))
        {
            return Ok(Some(Criterion::Displacement));
        }
        Ok(None)
    }

    /// A correction larger than [`MAX_CORRECTION`] times the mesh's size comes from a singular
    /// (or nearly singular) tangent: a [`Error::NonFinite`] failure, which a smaller step may cure.
    fn check_correction(&self, lambda: f64, it: usize) -> Result<()> {
        let big = self.rhs.iter().zip(&self.is_bc).filter(|(_, &bc)| !bc).fold(0.0f64, |m, (v, _)| m.max(v.abs()));
        if big <= MAX_CORRECTION * self.size {
            return Ok(());
        }
        Err(Error::NonFinite(format!(
            "Newton at λ = {lambda:.6}, iteration {it}: the correction moves a node by {} ({} times the mesh's size {}): the tangent is singular or nearly so",
            crate::error::num(big),
            crate::error::num(big / self.size),
            crate::error::num(self.size)
        )))
    }

    /// The factor s ∈ (0, 1] of the free part of the correction `omega·rhs` for which no Gauss
    /// point's F moves farther than `cap` (max-norm) from its converged value; the prescribed
    /// part is applied in full. The largest s that keeps every point within the cap.
    fn trust_scale(&self, omega: f64, cap: f64) -> f64 {
        let nq = self.space.points_per_cell();
        let mut s = 1.0f64;
        for e in 0..self.mesh.n_cells() {
            let cell = self.mesh.cell(e);
            for q in 0..nq {
                let gr = self.space.gradients(e * nq + q);
                // ΔF = a + s·b: a from the current offset and the prescribed part, b from the free part.
                let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
                for (k, &n) in cell.iter().enumerate() {
                    for c in 0..2 {
                        let d = 2 * n + c;
                        let (base, free) = if self.is_bc[d] {
                            (self.u[d] + omega * self.rhs[d] - self.u_conv[d], 0.0)
                        } else {
                            (self.u[d] - self.u_conv[d], omega * self.rhs[d])
                        };
                        for j in 0..2 {
                            a[2 * c + j] += base * gr[k][j];
                            b[2 * c + j] += free * gr[k][j];
                        }
                    }
                }
                for c in 0..4 {
                    // |a + s b| ≤ cap on the segment s ∈ [0, current s].
                    if (a[c] + s * b[c]).abs() > cap && b[c] != 0.0 {
                        let lim = if b[c] > 0.0 { (cap - a[c]) / b[c] } else { (-cap - a[c]) / b[c] };
                        s = s.min(lim.max(0.0));
                    }
                }
            }
        }
        s
    }

    /// The Aitken factor of iteration `it` for the correction in `rhs` (1 at the first, which
    /// carries the prescribed increment), remembering the correction for the next.
    fn aitken_factor(&mut self, it: usize, omega: f64) -> f64 {
        let prev = &mut self.prev_du;
        let w = if it == 1 || prev.len() != self.rhs.len() {
            1.0
        } else {
            let (mut num, mut den) = (0.0, 0.0);
            for (i, (&d, &p)) in self.rhs.iter().zip(prev.iter()).enumerate() {
                if !self.is_bc[i] {
                    num += p * (d - p);
                    den += (d - p) * (d - p);
                }
            }
            if den > 0.0 && num.is_finite() {
                (-omega * num / den).clamp(0.1, 10.0)
            } else {
                omega
            }
        };
        prev.clear();
        prev.extend_from_slice(&self.rhs);
        w
    }
}
