//! The REV as a [`Material`]: `evaluate(F)` drives a copy of the committed REV to F — at a
//! controlled inertial number and then relaxed to equilibrium (the paper's protocol), or in a
//! fixed number of DEM steps (YADE FEMxDEM's) — and returns `P = J σ F⁻ᵀ`; when asked, the
//! tangent: the paper's perturbation tangent or the contact-stiffness operator.

use crate::dem::equilibrium::Equilibrium;
use crate::dem::{Control, Simulation, Workspace};
use crate::error::{Error, Result};
use crate::material::{check_admissible, Counters, Material, Par, Response, Want};
use crate::math::{Mat2, Tensor4};
use crate::rev::adaptive::{self, Adaptive};
use crate::rev::drive::{drive_in_steps, piola_of, settle};
use crate::rev::tangent::{perturbation_tangent, TangentKind, TangentSpec};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// How an evaluation takes the REV from its committed F to the trial F.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Protocol {
    /// Drive at the REV's inertial number, then relax to the equilibrium criterion (the
    /// paper's).
    #[default]
    Equilibrium,
    /// Apply the increment linearly in a fixed number of DEM steps, with no equilibrium check.
    FixedSteps { steps: u64 },
    /// YADE FEMxDEM's rule (`simDEM.shear2D`): the increment linearly in
    /// `n = max(⌊per_unit_strain · max_ij |ΔL_ij|⌋, min)` DEM steps, no equilibrium check, where
    /// `ΔL = (F − F_c) F_c⁻¹` is the increment's displacement gradient on the committed
    /// configuration (YADE's `grad u` of the step, as its updated-Lagrangian FE passes it).
    StrainSteps {
        per_unit_strain: f64,
        /// Default 2 (YADE's).
        #[serde(default = "two")]
        min: u64,
    },
}

fn two() -> u64 {
    2
}

impl Protocol {
    /// The DEM steps of an increment from the committed `fc` to `f` under a step-counted
    /// protocol (`None` for the equilibrium protocol).
    pub fn steps_for(&self, fc: &Mat2, f: &Mat2) -> Option<u64> {
        match *self {
            Protocol::Equilibrium => None,
            Protocol::FixedSteps { steps } => Some(steps),
            Protocol::StrainSteps { per_unit_strain, min } => {
                let l = (f - fc) * fc.try_inverse().unwrap_or_else(Mat2::identity);
                let m = l.iter().fold(0.0f64, |a, x| a.max(x.abs()));
                // ⌊·⌋ as YADE's int(); capped so that a wild Newton iterate cannot ask for an
                // unbounded run (the increment is refused by check_admissible long before).
                Some(((per_unit_strain * m).floor().min(1e9) as u64).max(min))
            }
        }
    }
}

/// How the REV answers as a material point.
#[derive(Clone, Debug, PartialEq)]
pub struct RevSettings {
    /// Stress scale σ0 of the inertial number.
    pub sigma0: f64,
    /// Inertial number of the strain increment.
    pub inertial: f64,
    pub equilibrium: Equilibrium,
    pub protocol: Protocol,
    /// The tangent; its perturbation runs relax to `tangent.unbalanced`.
    pub tangent: TangentSpec,
    /// The tangent of the det Q maps, computed once per converged load step at the converged
    /// state, when it differs from the Newton tangent (`None`: det Q from `tangent`).
    pub analysis: Option<TangentSpec>,
    /// An evaluation whose relaxation does not reach the criterion within `equilibrium.max_steps`
    /// answers with the state it reached (a point that flows, as in YADE FEMxDEM's fixed-step
    /// protocol) instead of failing; `Counters::unsettled_evaluations` counts these.
    pub accept_unsettled: bool,
    /// Adaptive fidelity (`rev::adaptive`): answer from the elastic prediction where it holds.
    pub adaptive: Option<Adaptive>,
}

impl Default for RevSettings {
    fn default() -> Self {
        RevSettings {
            sigma0: 1.0,
            inertial: 1e-3,
            equilibrium: Equilibrium { unbalanced: 1e-3, stress: 1e-3, check_every: 100, max_steps: 2_000_000 },
            protocol: Protocol::Equilibrium,
            tangent: TangentSpec::default(),
            analysis: None,
            accept_unsettled: false,
            adaptive: None,
        }
    }
}

/// One REV as a material point: its committed state, the tangent of the committed state (when
/// its last evaluation computed one there), the increment that led to it, the last trial, and
/// settings shared by all the points of a batch.
#[derive(Clone, Debug)]
pub struct RevMaterial {
    committed: Simulation,
    committed_b: Option<Tensor4>,
    last_increment: Mat2,
    trial: Option<Trial>,
    pub settings: Arc<RevSettings>,
    /// What this point's evaluations counted (not saved: a run counts its own).
    counters: Counters,
    /// Adaptive: the committed state's linear response (computed at its first prediction, not
    /// saved: it is a function of the committed state), and whether predictions are allowed.
    response: Option<Arc<crate::dem::LinearResponse>>,
    predictions: bool,
}

/// A trial: the settled (or predicted) state and, when it was computed there, its tangent.
#[derive(Clone, Debug)]
struct Trial {
    sim: Simulation,
    b: Option<Tensor4>,
    source: Source,
}

/// Where a trial's answer came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    /// The committed state itself (the trial F is the committed one).
    Committed,
    /// The DEM from the committed state.
    Dem,
    /// The elastic prediction from the committed state.
    Predicted,
    /// The DEM continued from the step's previous trial (adaptive, `continued`).
    Continued,
}

impl Source {
    /// Answered by a cheaper model than the full one, and so audited.
    fn audited(self) -> bool {
        matches!(self, Source::Predicted | Source::Continued)
    }
}

/// The saved form of a point.
#[derive(Serialize, Deserialize)]
struct Saved {
    state: Simulation,
    tangent: Option<Tensor4>,
    last_increment: Mat2,
}

impl RevMaterial {
    /// The estimated memory of one REV point of `n` discs in a batch: its committed and trial
    /// states, and its share of a checkpoint's serialised copy, at
    /// [`crate::dem::sim::STATE_BYTES_PER_DISC`] per disc and state.
    pub fn estimate_bytes(n: usize) -> f64 {
        (3 * n * crate::dem::sim::STATE_BYTES_PER_DISC + std::mem::size_of::<RevMaterial>() + 512) as f64
    }

    /// An REV material from an equilibrium state, taken as the reference (F = I).
    pub fn new(mut sim: Simulation, settings: Arc<RevSettings>) -> Self {
        sim.cell.rebase();
        sim.control = Control::hold(sim.cell.f);
        RevMaterial {
            committed: sim,
            committed_b: None,
            last_increment: Mat2::zeros(),
            trial: None,
            settings,
            counters: Counters::default(),
            response: None,
            predictions: true,
        }
    }
    /// The committed state.
    pub fn state(&self) -> &Simulation {
        &self.committed
    }
    /// The last trial state, if any.
    pub fn trial(&self) -> Option<&Simulation> {
        self.trial.as_ref().map(|t| &t.sim)
    }
    /// The committed deformation gradient.
    pub fn f(&self) -> Mat2 {
        self.committed.cell.f
    }

    /// The elastic prediction of the increment to `f` as a trial and its answer, when it holds
    /// (`rev::adaptive`).
    fn predict(&mut self, f: &Mat2, ws: &mut Workspace) -> Option<(Trial, Response)> {
        match adaptive::predict(&self.committed, &mut self.response, f, ws, CONDENSE_UNBALANCED) {
            Ok((sim, b)) => {
                let p = piola_of(&sim);
                Some((Trial { sim, b: Some(b), source: Source::Predicted }, Response { p, b: Some(b) }))
            }
            Err(why) => {
                why.count(&mut self.counters.refused);
                None
            }
        }
    }

    /// The audit of a predicted or continued trial: the DEM from the committed state to its F,
    /// and the trial's error against it (`adaptive::audit_error`); `None` when the trial was
    /// the full model's. The DEM's run counts its particle-steps; the trial stays the prediction.
    fn audit_trial(&mut self, ws: &mut Workspace, par: Par) -> Result<Option<f64>> {
        let Some(t) = self.trial.take() else { return Ok(None) };
        if !t.source.audited() {
            self.trial = Some(t);
            return Ok(None);
        }
        let f = t.sim.cell.f;
        let full = self.full(&f, Want::Stress, ws, par);
        let p_pred = piola_of(&t.sim);
        self.trial = Some(t);
        let (_, dem) = full?;
        Ok(Some(adaptive::audit_error(&p_pred, &dem.p, &piola_of(&self.committed))))
    }

    /// The full model's answer at `f`: the DEM from the committed state under the protocol, and
    /// the tangent when wanted. Counts its particle-steps.
    fn full(&mut self, f: &Mat2, want: Want, ws: &mut Workspace, par: Par) -> Result<(Trial, Response)> {
        let steps = self.settings.protocol.steps_for(&self.committed.cell.f, f);
        self.run_dem(self.committed.clone(), f, steps, want, ws, par)
    }

    /// Adaptive, continued iterates (the equilibrium protocol): the DEM driven and relaxed to
    /// `f` from this step's last DEM trial, when there is one and it is nearer `f` than the
    /// committed state is (`max_ij |F − F_t|` against `max_ij |F − F_c|`; see `rev::adaptive`).
    fn continued(&mut self, f: &Mat2, want: Want, ws: &mut Workspace, par: Par) -> Option<Result<(Trial, Response)>> {
        if self.settings.protocol != Protocol::Equilibrium {
            return None;
        }
        let t = self.trial.as_ref().filter(|t| matches!(t.source, Source::Dem | Source::Continued))?;
        if max_abs(&(f - t.sim.cell.f)) >= max_abs(&(f - self.committed.cell.f)) {
            return None;
        }
        let base = t.sim.clone();
        Some(self.run_dem(base, f, None, want, ws, par).map(|(mut t, r)| {
            t.source = Source::Continued;
            (t, r)
        }))
    }

    /// The DEM from `sim` to `f`: `steps` DEM steps (step-counted protocols) or driven and
    /// relaxed (the equilibrium protocol), and the tangent when wanted. Counts its particle-steps.
    fn run_dem(
        &mut self,
        mut sim: Simulation,
        f: &Mat2,
        steps: Option<u64>,
        want: Want,
        ws: &mut Workspace,
        par: Par,
    ) -> Result<(Trial, Response)> {
        let s = &*self.settings;
        let start = sim.step;
        let increment = f - self.committed.cell.f;
        let driven = match steps {
            None => match settle(&mut sim, ws, f, s.inertial, &s.equilibrium, s.sigma0) {
                Err(Error::NotSettled(_)) if s.accept_unsettled => {
                    self.counters.unsettled_evaluations += 1;
                    Ok(())
                }
                r => r.map(|_| ()),
            },
            Some(steps) => drive_in_steps(&mut sim, ws, f, steps).map(|_| ()),
        };
        self.counters.rev_particle_steps += (sim.step - start) * sim.n() as u64;
        let size = max_abs(&increment);
        driven.map_err(|e| e.context(&format!("at an increment max|dF| = {size:.3e} from the committed F")))?;
        let b = match want {
            Want::Stress => None,
            Want::StressAndTangent => Some(self.tangent_of(&sim, &increment, ws, par)?),
        };
        let p = piola_of(&sim);
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite(format!("REV stress P = {:?} at step {}", crate::math::flat(&p), sim.step)));
        }
        Ok((Trial { sim, b, source: Source::Dem }, Response { p, b }))
    }

    /// The tangent of a settled state `sim` whose increment from the committed state is
    /// `increment` (the direction of the paper's main step). When the perturbation runs cannot
    /// settle within their budget (an REV that flows after the main step), the Newton solve still
    /// needs a matrix: the committed tangent serves, else the contact-stiffness operator; the
    /// converged solution does not depend on it, and [`Counters::tangent_fallbacks`] counts these.
    fn tangent_of(&mut self, sim: &Simulation, increment: &Mat2, ws: &mut Workspace, par: Par) -> Result<Tensor4> {
        let s = &*self.settings;
        Ok(match s.tangent.kind {
            TangentKind::ContactStiffness => sim.contact_stiffness(s.tangent.sliding),
            TangentKind::Condensed => condensed_of(sim, &s.tangent, ws, &mut self.counters)?,
            TangentKind::Perturbation => {
                let eq = s.tangent.run_equilibrium(&s.equilibrium);
                match perturbation_tangent(sim, increment, &s.tangent, &eq, s.sigma0, par) {
                    Ok(d) => d.b,
                    Err(Error::NotSettled(_)) => {
                        self.counters.tangent_fallbacks += 1;
                        self.committed_b.unwrap_or_else(|| sim.contact_stiffness(s.tangent.sliding))
                    }
                    Err(e) => return Err(e),
                }
            }
        })
    }
}

/// `max_ij |A_ij|`.
fn max_abs(a: &Mat2) -> f64 {
    a.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// The unbalanced-force ratio above which an REV state is not condensed: far from
/// equilibrium, the discs have had no time to follow their fluctuations.
pub const CONDENSE_UNBALANCED: f64 = 1e-2;

/// The condensed tangent of an REV state (`dem::condensed`). The condensation is of an
/// equilibrium: a state farther from one than [`CONDENSE_UNBALANCED`] — the end of a
/// fixed-steps evaluation, whose contacts are still opening and closing and whose network would
/// condense to a near-mechanism — answers with the affine part `B_aff` of the same operator
/// (the network's response before its fluctuations follow: with keep_kt and no geometric terms,
/// the contact stiffness), which is what such an REV does over its next steps. A state at an
/// evaluation's equilibrium (the equilibrium protocol's criterion is tighter) is condensed.
fn condensed_of(sim: &Simulation, spec: &TangentSpec, ws: &mut Workspace, counters: &mut Counters) -> Result<Tensor4> {
    if crate::dem::measure::balance(sim).unbalanced <= CONDENSE_UNBALANCED {
        Ok(sim.condensed_tangent(spec.condensed(), &mut ws.condensed)?.b)
    } else {
        counters.unrelaxed_condensations += 1;
        sim.affine_tangent(spec.condensed())
    }
}

impl Material for RevMaterial {
    type Scratch = Workspace;

    /// At the committed F itself the committed state answers as it is, without a DEM step. Its
    /// tangent (the first Newton iteration of a step wants it) is the one computed at that
    /// state by the evaluation that was committed, when there is one (full Newton); else it is
    /// computed there, with the main step along the last committed increment — the loading
    /// branch (the tangent of modified Newton).
    fn evaluate(&mut self, f: &Mat2, want: Want, ws: &mut Workspace, par: Par) -> Result<Response> {
        check_admissible(f)?;
        let s = &*self.settings;
        let sim = self.committed.clone();
        let increment = f - sim.cell.f;
        if increment == Mat2::zeros() {
            let b = match (want, self.committed_b) {
                (Want::Stress, _) => None,
                (Want::StressAndTangent, Some(b)) => Some(b),
                (Want::StressAndTangent, None) => {
                    let last = self.last_increment;
                    Some(self.tangent_of(&sim, &last, ws, par)?)
                }
            };
            self.trial = Some(Trial { sim, b: b.or(self.committed_b), source: Source::Committed });
            return Ok(Response { p: piola_of(&self.committed), b });
        }
        if let Some(a) = s.adaptive.filter(|_| self.predictions) {
            if let Some((trial, r)) = self.predict(f, ws) {
                self.counters.predicted_evaluations += 1;
                self.trial = Some(trial);
                return Ok(r);
            }
            if a.continued {
                if let Some(c) = self.continued(f, want, ws, par) {
                    let (trial, r) = c?;
                    self.counters.continued_evaluations += 1;
                    self.trial = Some(trial);
                    return Ok(r);
                }
            }
        }
        let (trial, r) = self.full(f, want, ws, par)?;
        self.trial = Some(trial);
        Ok(r)
    }
    /// The trial becomes the history; its tangent is kept only if it was computed at the trial
    /// state itself.
    fn commit(&mut self) {
        if let Some(t) = self.trial.take() {
            let inc = t.sim.cell.f - self.committed.cell.f;
            if inc != Mat2::zeros() {
                self.last_increment = inc;
            }
            self.committed = t.sim;
            self.committed_b = t.b;
            self.response = None;
        }
    }
    /// The analysis tangent (settings `analysis`) of the trial state, with the main step along
    /// its increment; NaN entries when its runs cannot settle (as on a path's tangent rows).
    fn analysis_tangent(&mut self, ws: &mut Workspace, par: Par) -> Result<Option<Tensor4>> {
        let s = &*self.settings;
        let (Some(spec), Some(t)) = (&s.analysis, &self.trial) else { return Ok(None) };
        let increment = t.sim.cell.f - self.committed.cell.f;
        let b = match spec.kind {
            TangentKind::ContactStiffness => t.sim.contact_stiffness(spec.sliding),
            TangentKind::Condensed => match condensed_of(&t.sim, spec, ws, &mut self.counters) {
                Ok(b) => b,
                Err(Error::NonFinite(_) | Error::NotSettled(_)) => [f64::NAN; 16],
                Err(e) => return Err(e),
            },
            TangentKind::Perturbation => {
                let eq = spec.run_equilibrium(&s.equilibrium);
                match perturbation_tangent(&t.sim, &increment, spec, &eq, s.sigma0, par) {
                    Ok(d) => d.b,
                    Err(Error::NotSettled(_)) => [f64::NAN; 16],
                    Err(e) => return Err(e),
                }
            }
        };
        Ok(Some(b))
    }
    fn rollback(&mut self) {
        self.trial = None;
    }
    fn counters(&self) -> Counters {
        self.counters
    }
    fn adaptive(&self) -> Option<(f64, f64)> {
        self.settings.adaptive.map(|a| (a.audit, a.tolerance))
    }
    fn predicted(&self) -> bool {
        self.trial.as_ref().is_some_and(|t| t.source.audited())
    }
    fn allow_predictions(&mut self, on: bool) {
        self.predictions = on;
    }
    /// Not with `continued`: a trial then continues the step's previous one.
    fn trials_from_committed(&self) -> bool {
        !self.settings.adaptive.is_some_and(|a| a.continued)
    }
    fn audit(&mut self, ws: &mut Workspace, par: Par) -> Result<Option<f64>> {
        self.audit_trial(ws, par)
    }
    /// The REV's size, boundary, contact law and the settings that decide its answers.
    fn identity(&self) -> serde_json::Value {
        let s = &*self.settings;
        let mut id = serde_json::json!({"rev": {
            "n": self.committed.n(),
            "boundary": self.committed.boundary,
            "law": self.committed.law,
            "sigma0": s.sigma0,
            "inertial": s.inertial,
            "equilibrium": s.equilibrium,
            "protocol": s.protocol,
            "tangent": s.tangent,
            "analysis": s.analysis,
            "accept_unsettled": s.accept_unsettled,
        }});
        // Only when on: a state saved before adaptive fidelity existed restores into a batch
        // that does not use it.
        if let Some(a) = s.adaptive {
            id["rev"]["adaptive"] = serde_json::json!(a);
        }
        id
    }
    fn save(&self) -> Result<Vec<u8>> {
        let s = Saved { state: self.committed.clone(), tangent: self.committed_b, last_increment: self.last_increment };
        bincode::serialize(&s).map_err(|e| Error::Runtime(format!("serialising an REV: {e}")))
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let mut s: Saved = bincode::deserialize(bytes)
            .map_err(|e| Error::input("(REV state)", "state", "", &format!("not an REV state: {e}")))?;
        crate::dem::validate::validate_state(&s.state, "(REV state)")?;
        s.state.after_load();
        self.committed = s.state;
        self.committed_b = s.tangent;
        self.last_increment = s.last_increment;
        self.trial = None;
        self.response = None;
        Ok(())
    }
}
