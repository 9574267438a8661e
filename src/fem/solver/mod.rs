//! Total-Lagrangian plane-strain statics: assembly, Newton, and load stepping with cut-back.
//!
//! Unknowns: nodal displacements, interleaved (`2n` = u_x, `2n + 1` = u_y of node n).
//! Residual `R_a,i = ∫ P_iJ ∂N_a/∂X_J dΩ₀ − f_ext,a,i` (body force `∫ N_a b dΩ₀`, pressure
//! `−∫ N_a p n da`); tangent `K_ai,bk = ∫ ∂N_a/∂X_J B_iJkL ∂N_b/∂X_L dΩ₀` (plus the load
//! stiffness of follower pressures), non-symmetric in general. The material is reached only
//! through [`MaterialBatch`]: point g of the batch is Gauss point g of [`Space`].
//!
//! Dirichlet dofs are handled by row and column replacement with a unit diagonal: the first
//! Newton iteration of a step carries the prescribed increment `g = ū(λ) − u` (its column
//! times g moved to the right-hand side, dolfinx's "lifting"), later iterations a zero one.

mod assembly;
mod newton;
mod setup;
mod stepping;

use super::bc::{Constraints, Loads};
use super::mesh::Mesh;
use super::space::Space;
use crate::error::{Error, Result};
use crate::material::MaterialBatch;
use crate::math::{Mat2, Tensor4};
use assembly::Assembler;
use serde::{Deserialize, Serialize};

/// Newton settings. A step has converged at iterate k ≥ 1 when
/// `‖R_k‖ ≤ max(residual_rtol · ‖R_0‖, residual_atol)` (residual over the free dofs; `R_0` is
/// the right-hand side of the step's first solve, which includes the prescribed increment) or
/// when `‖δu_k‖ ≤ increment_rtol · ‖u_k‖` (the last correction, for residuals stuck at
/// round-off) while `‖R_k‖` is within [`INCREMENT_RESIDUAL_FACTOR`] of its tolerance or at its
/// round-off floor (1e-12 of the internal forces' norm). It fails after `max_iterations` solves,
/// on a non-finite residual, or on a correction that moves a node by more than
/// [`MAX_CORRECTION`] times the mesh's size (a singular tangent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NewtonSettings {
    /// Default 25.
    pub max_iterations: usize,
    /// Default 1e-10.
    pub residual_rtol: f64,
    /// In units of force per unit thickness. Default 1e-12.
    pub residual_atol: f64,
    /// Default 1e-10.
    pub increment_rtol: f64,
    /// Modified Newton: keep the LU factors of the step's first tangent; later iterations only
    /// ask the material for stresses (`Want::Stress`). Default false.
    pub modified: bool,
    /// Aitken (Irons–Tuck) relaxation of the corrections from the second iteration on:
    /// `u ← u + ω_k δ_k`, `ω_k = −ω_{k−1} δ_{k−1}·(δ_k − δ_{k−1}) / |δ_k − δ_{k−1}|²`, clamped
    /// to [0.1, 10]. It turns the linear convergence of a tangent that is too stiff (an REV's
    /// perturbation tangent against its plastic response) into a much faster one. Default false.
    #[serde(default)]
    pub aitken: bool,
    /// Trust region: from the second iteration on, a correction that would take the
    /// deformation gradient of some Gauss point farther than this from its converged value
    /// (max |ΔF_iJ|) is scaled down to reach it exactly (0: off). It keeps an iterate from driving a softening material point through a
    /// strain it could not follow quasi-statically. Default 0.
    #[serde(default)]
    pub max_strain_increment: f64,
    /// YADE FEMxDEM's stop (0: off): converged at iterate k ≥ 2 when
    /// `‖δu_k‖ ≤ displacement_rtol · ‖u_k − u_n‖` (the correction against the step's
    /// displacement, Euclidean over all dofs), whatever the residual. Default 0, not written
    /// (a run started before the field existed keeps its key and resumes).
    #[serde(default, skip_serializing_if = "is_off")]
    pub displacement_rtol: f64,
}

/// A tolerance left at its off value 0.
fn is_off(x: &f64) -> bool {
    *x == 0.0
}

impl Default for NewtonSettings {
    fn default() -> Self {
        NewtonSettings {
            max_iterations: 25,
            residual_rtol: 1e-10,
            residual_atol: 1e-12,
            increment_rtol: 1e-10,
            modified: false,
            aitken: false,
            max_strain_increment: 0.0,
            displacement_rtol: 0.0,
        }
    }
}

/// Which test ended a Newton solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Criterion {
    /// Nothing to do: the start of the step was already in equilibrium.
    Equilibrium,
    /// `‖R_k‖ ≤ max(rtol ‖R_0‖, atol)`.
    Residual,
    /// `‖δu_k‖ ≤ increment_rtol ‖u_k‖`.
    Increment,
    /// `‖δu_k‖ ≤ displacement_rtol ‖u_k − u_n‖` (YADE FEMxDEM's stop).
    Displacement,
}

/// What a converged Newton solve did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NewtonReport {
    /// The load factor solved for.
    pub lambda: f64,
    /// Linear solves.
    pub iterations: usize,
    /// `‖R_k‖` over the free dofs, k = 0..=iterations (`R_0` includes the prescribed increment).
    pub residuals: Vec<f64>,
    /// `‖δu_k‖`, k = 1..=iterations.
    pub increments: Vec<f64>,
    /// The test that ended the solve.
    pub criterion: Criterion,
    /// Evaluations with `Want::StressAndTangent`.
    pub tangents: usize,
}

/// Load-stepping settings: `steps` equal increments of λ from 0 to 1; a failed increment is
/// halved down to `min_fraction` of the nominal one, then the run fails; so does a nominal step
/// that needs more than `max_cutbacks` cut-backs (a step that fails, is halved, passes, regrows
/// and fails again would otherwise loop for ever).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stepping {
    /// Default 1.
    pub steps: usize,
    /// Default 2⁻¹⁰; at least [`MIN_FRACTION_FLOOR`].
    pub min_fraction: f64,
    /// Default [`MAX_CUTBACKS`].
    pub max_cutbacks: usize,
    /// Newton settings of each increment.
    pub newton: NewtonSettings,
}

impl Default for Stepping {
    fn default() -> Self {
        Stepping { steps: 1, min_fraction: 1.0 / 1024.0, max_cutbacks: MAX_CUTBACKS, newton: NewtonSettings::default() }
    }
}

/// The force a Dirichlet tag's supports exert on the body, `Σ_{a ∈ tag} (f_int,a − f_ext,a)`
/// (the internal force `∫ P ∇₀N_a` where no load acts on the tag's nodes): negative y on a top
/// platen that compresses the body. A node on two tags (a corner) counts in both.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reaction {
    /// The Dirichlet tag.
    pub tag: String,
    /// `Σ_a (f_int − f_ext)` over the tag's nodes.
    pub force: [f64; 2],
}

/// An accepted (sub)step, as the hook of [`Solver::run`] sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AcceptedStep {
    /// Steps accepted so far in this run (1-based).
    pub count: usize,
    /// `Some(k)` when λ reached the k-th nominal value k/n.
    pub nominal: Option<usize>,
    /// Load factor reached.
    pub lambda: f64,
    /// Increment of λ of this step.
    pub dlambda: f64,
    /// Failed attempts (cut-backs) before this step.
    pub cutbacks: usize,
    /// The Newton solve of this step.
    pub newton: NewtonReport,
    /// Reactions of the Dirichlet tags at this step.
    pub reactions: Vec<Reaction>,
    /// The batch's audit of this step's predicted points (adaptive materials; all points run in
    /// full otherwise).
    pub audit: crate::material::Audit,
}

/// Everything needed to resume a run after an accepted step (serialisable).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Nodal displacements (interleaved).
    pub u: Vec<f64>,
    /// Load factor.
    pub lambda: f64,
    /// Nominal steps completed, of `steps`.
    pub step: usize,
    /// Nominal steps of the run.
    pub steps: usize,
    /// Current increment of λ (after regrowth).
    pub dlambda: f64,
    /// F and P at the Gauss points.
    pub f: Vec<Mat2>,
    /// P at the Gauss points.
    pub p: Vec<Mat2>,
    /// The batch's [`MaterialBatch::save`].
    pub batch: Vec<u8>,
}

/// Where a run stands inside the nominal step being solved: what a checkpoint inside a step
/// keeps besides the [`State`] of the last accepted (sub)step ([`Solver::in_step`],
/// [`Solver::restore_in_step`]).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InStep {
    /// Failed attempts since the last accepted (sub)step.
    pub cutbacks: usize,
    /// Failed attempts in this nominal step.
    pub attempts: usize,
    /// The audit that sent the increment being solved again in full (predictions are then
    /// off), and the first solve's iterations.
    pub fallback: Option<crate::material::Audit>,
    pub fallback_iterations: usize,
    /// The Newton iterate of the increment being solved, when the checkpoint is inside one.
    pub iterate: Option<SavedIterate>,
}

/// A Newton iterate k of the increment towards `lambda`, as a checkpoint keeps it: the
/// displacement u_k, the Aitken factor ω_k and the unrelaxed correction δu_k it remembers, and
/// the report so far (residuals R_0..R_k, corrections, tangents). Resuming evaluates the
/// material at u_k again: every evaluation starts from the committed states
/// ([`MaterialBatch::trials_from_committed`]), so it gives R_k again bit for bit and the
/// iterations that follow are the uninterrupted run's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedIterate {
    pub lambda: f64,
    pub u: Vec<f64>,
    pub omega: f64,
    pub prev_du: Vec<f64>,
    pub report: NewtonReport,
}

/// The Newton iterate a [`StepHooks::iteration`] hook sees (borrowed from the solve; owned by
/// [`Solver::in_step`]).
#[derive(Clone, Copy, Debug)]
pub struct Iterate<'a> {
    pub lambda: f64,
    pub omega: f64,
    pub report: &'a NewtonReport,
}

/// What [`Solver::run_with`] calls: every accepted (sub)step, and every Newton iteration that
/// did not end its solve (full Newton on a batch whose trials start from the committed states
/// only: the iterations a checkpoint inside a step can resume).
pub trait StepHooks {
    fn accepted(&mut self, s: &Solver, batch: &dyn MaterialBatch, step: &AcceptedStep) -> Result<()>;
    fn iteration(&mut self, _s: &Solver, _batch: &dyn MaterialBatch, _it: &Iterate) -> Result<()> {
        Ok(())
    }
}

/// A closure called on every accepted step ([`Solver::run`]).
struct OnStep<F>(F);

impl<F: FnMut(&Solver, &dyn MaterialBatch, &AcceptedStep) -> Result<()>> StepHooks for OnStep<F> {
    fn accepted(&mut self, s: &Solver, batch: &dyn MaterialBatch, step: &AcceptedStep) -> Result<()> {
        (self.0)(s, batch, step)
    }
}

/// One Newton iteration, as an observer sees it (for progress reports).
#[derive(Clone, Copy, Debug)]
pub struct Iteration {
    /// The load factor being solved for.
    pub lambda: f64,
    /// Linear solves so far in this increment.
    pub iteration: usize,
    /// `‖R_k‖` over the free dofs, and the first residual of the increment.
    pub residual: f64,
    pub first_residual: f64,
    /// `‖δu_k‖`.
    pub increment: f64,
    /// Wall seconds of the iteration (the solve, then material evaluation and assembly).
    pub seconds: f64,
    /// Of which the material evaluation.
    pub material_seconds: f64,
    /// Of which the triangular solves.
    pub solve_seconds: f64,
    /// The numeric LU factorisation that this iteration's solve used (done before it).
    pub factor_seconds: f64,
}

/// What an observer is told.
#[derive(Clone, Debug)]
pub enum Event {
    /// A Newton iteration.
    Iteration(Iteration),
    /// An increment from `from` towards `to` failed and is cut back: why.
    CutBack { from: f64, to: f64, reason: String },
    /// A run resumed inside the increment towards `lambda`, at Newton iterate `iteration`: its
    /// residual evaluated again, and the one the checkpoint saved (equal bit for bit unless
    /// the material's answers changed, e.g. with another build).
    Resumed { lambda: f64, iteration: usize, residual: f64, saved: f64 },
}

/// A function told of every Newton iteration and cut-back.
pub type Observer = Box<dyn FnMut(&Event) + Send>;

/// The solver of one problem: mesh, quadrature, loads, the assembler (sparse pattern, LU,
/// element scratch), and the state. Its methods live by concern: `setup` (construction and the
/// reference-stiffness check), `assembly`, `newton` (one increment), `stepping` (load steps,
/// cut-back, accept/reject, the state).
pub struct Solver {
    observer: Option<Observer>,
    mesh: Mesh,
    space: Space,
    loads: Loads,
    cons: Constraints,
    is_bc: Vec<bool>,
    asm: Assembler,
    // Gauss-point arrays (trial).
    f: Vec<Mat2>,
    p: Vec<Mat2>,
    b: Vec<Tensor4>,
    fint: Vec<f64>,
    fext: Vec<f64>,
    fext_const: Vec<f64>,
    rhs: Vec<f64>,
    ubar: Vec<f64>,
    /// The last unrelaxed correction (Aitken).
    prev_du: Vec<f64>,
    /// Where the run stands inside the nominal step (its `iterate` stays None here).
    at: InStep,
    /// Set by [`Solver::restore_in_step`]: the next [`Solver::run_with`] continues `at`, and
    /// its first solve `resume_iterate`, instead of starting the step afresh.
    at_restored: bool,
    resume_iterate: Option<SavedIterate>,
    // State.
    u: Vec<f64>,
    u_conv: Vec<f64>,
    f_conv: Vec<Mat2>,
    p_conv: Vec<Mat2>,
    lambda: f64,
    step: usize,
    steps: usize,
    dlambda: f64,
    reactions: Vec<Reaction>,
    /// Seconds of material evaluation since the last Newton iteration (for [`Iteration`]).
    material_seconds: f64,
    /// The diagonal of the mesh's bounding box.
    size: f64,
}

/// The increment test accepts a step only when the residual is within this factor of its
/// tolerance ([`NewtonSettings`]).
pub const INCREMENT_RESIDUAL_FACTOR: f64 = 10.0;
/// The residual's round-off floor, relative to the norm of the internal forces.
const ROUNDOFF: f64 = 1e-12;
/// A Newton correction that moves a node by more than this many times the mesh's size (the
/// diagonal of its bounding box) is refused as the answer of a singular tangent.
pub const MAX_CORRECTION: f64 = 1e3;
/// Cut-backs allowed in one nominal load step by default ([`Stepping::max_cutbacks`]).
pub const MAX_CUTBACKS: usize = 40;
/// The smallest `min_fraction` a run may ask for: 20 halvings of a nominal step.
pub const MIN_FRACTION_FLOOR: f64 = 1e-6;

fn norm(v: impl Iterator<Item = f64>) -> f64 {
    v.map(|x| x * x).sum::<f64>().sqrt()
}

impl Solver {
    /// Tells `f` of every Newton iteration and cut-back from now on.
    pub fn observe(&mut self, f: Observer) {
        self.observer = Some(f);
    }
    /// Nominal steps completed.
    pub fn step(&self) -> usize {
        self.step
    }
    /// The mesh.
    pub fn mesh(&self) -> &Mesh {
        &self.mesh
    }
    /// The Gauss points.
    pub fn space(&self) -> &Space {
        &self.space
    }
    /// Number of Gauss points, which the batch must have.
    pub fn n_points(&self) -> usize {
        self.space.len()
    }
    /// Reference coordinates of the Gauss points (batch order).
    /// " at Gauss point k (x, y)" when a material point of the batch failed, else "".
    fn where_failed(&self, e: &Error) -> String {
        match e {
            Error::AtPoint { point, .. } => match self.gauss_points().get(*point) {
                Some([x, y]) => format!(" at Gauss point {point} ({x:.6}, {y:.6})"),
                None => format!(" at Gauss point {point}"),
            },
            _ => String::new(),
        }
    }
    pub fn gauss_points(&self) -> &[[f64; 2]] {
        self.space.points()
    }
    /// Converged nodal displacements (interleaved u_x, u_y).
    pub fn displacement(&self) -> &[f64] {
        &self.u_conv
    }
    /// Converged load factor.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// F at the Gauss points at the last converged step.
    pub fn deformation_gradients(&self) -> &[Mat2] {
        &self.f_conv
    }
    /// P at the Gauss points at the last converged step (NaN before the first one).
    pub fn stresses(&self) -> &[Mat2] {
        &self.p_conv
    }
    /// Reactions of the Dirichlet tags at the last converged step.
    pub fn reactions(&self) -> &[Reaction] {
        &self.reactions
    }
    /// Internal nodal forces `∫ P ∇₀N_a` at the last assembled iterate.
    pub fn internal_forces(&self) -> &[f64] {
        &self.fint
    }

    fn reaction_tags(&self) -> Vec<String> {
        let mut tags: Vec<String> = Vec::new();
        for d in &self.loads.dirichlet {
            if !tags.contains(&d.tag) {
                tags.push(d.tag.clone());
            }
        }
        tags
    }

    fn check_batch(&self, batch: &dyn MaterialBatch) -> Result<()> {
        if batch.len() != self.space.len() {
            return Err(Error::input(
                "(fem)",
                "batch",
                batch.len(),
                &format!("the mesh has {} Gauss points: one material point per Gauss point", self.space.len()),
            ));
        }
        Ok(())
    }
}
