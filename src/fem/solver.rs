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

use super::bc::{Constraints, Loads};
use super::checks;
use super::element::facet_shape;
use super::lu::{Pattern, SparseLu};
use super::mesh::Mesh;
use super::quadrature;
use super::space::Space;
use crate::error::{Error, Result};
use crate::material::{MaterialBatch, Want};
use crate::math::Tensor4;
use rayon::prelude::*;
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
    pub f: Vec<[f64; 4]>,
    /// P at the Gauss points.
    pub p: Vec<[f64; 4]>,
    /// The batch's [`MaterialBatch::save`].
    pub batch: Vec<u8>,
}

/// Pressure facets with their positions in the stiffness.
struct PressureFacets {
    /// Index into `loads.pressure`.
    load: usize,
    facets: Vec<Vec<usize>>,
    /// Per facet, the positions of its (2m × 2m) dof pairs, row-major.
    scatter: Vec<Vec<usize>>,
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
}

/// A function told of every Newton iteration and cut-back.
pub type Observer = Box<dyn FnMut(&Event) + Send>;

/// The solver of one problem: mesh, quadrature, loads, sparse pattern and LU, and the state.
pub struct Solver {
    observer: Option<Observer>,
    mesh: Mesh,
    space: Space,
    loads: Loads,
    cons: Constraints,
    is_bc: Vec<bool>,
    pattern: Pattern,
    /// Per cell, the positions of its dof pairs `(2a+i, 2b+k)`, row-major (nde² each).
    scatter: Vec<usize>,
    /// Positions in rows or columns of constrained dofs (off the diagonal), and the diagonals.
    bc_zero: Vec<usize>,
    bc_diag: Vec<usize>,
    pressures: Vec<PressureFacets>,
    lu: SparseLu,
    values: Vec<f64>,
    // Gauss-point arrays (trial), and element buffers.
    f: Vec<[f64; 4]>,
    p: Vec<[f64; 4]>,
    b: Vec<Tensor4>,
    fe: Vec<f64>,
    ke: Vec<f64>,
    fint: Vec<f64>,
    fext: Vec<f64>,
    fext_const: Vec<f64>,
    rhs: Vec<f64>,
    ubar: Vec<f64>,
    /// The last unrelaxed correction (Aitken).
    prev_du: Vec<f64>,
    // State.
    u: Vec<f64>,
    u_conv: Vec<f64>,
    f_conv: Vec<[f64; 4]>,
    p_conv: Vec<[f64; 4]>,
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
    /// Sets up a problem: Gauss points of degree `quadrature_degree` (default: the element's),
    /// the constrained dofs (unknown tags and conflicting values are input errors), the sparse
    /// pattern and its symbolic LU. The state starts at u = 0, λ = 0.
    pub fn new(mesh: Mesh, loads: Loads, quadrature_degree: Option<usize>) -> Result<Solver> {
        let space = Space::new(&mesh, quadrature_degree)?;
        let degree = quadrature_degree.unwrap_or(mesh.kind().default_degree());
        checks::check_rule(mesh.kind(), degree, space.points_per_cell())?;
        let cons = Constraints::new(&mesh, &loads.dirichlet)?;
        for pl in &loads.pressure {
            mesh.tag(&pl.tag)?;
        }
        checks::check_supports(&mesh, &cons.dofs)?;
        let ndof = 2 * mesh.n_nodes();
        let mut is_bc = vec![false; ndof];
        for &d in &cons.dofs {
            is_bc[d] = true;
        }
        let nen = mesh.kind().nodes();
        let nde = 2 * nen;
        let cell_dofs: Vec<Vec<usize>> =
            (0..mesh.n_cells()).map(|e| mesh.cell(e).iter().flat_map(|&n| [2 * n, 2 * n + 1]).collect()).collect();
        // Every dof must belong to a cell, or the stiffness is singular.
        let mut used = vec![false; ndof];
        cell_dofs.iter().flatten().for_each(|&d| used[d] = true);
        if let Some(d) = used.iter().position(|&u| !u) {
            return Err(Error::input(mesh.source(), "nodes", d / 2, "belongs to no cell"));
        }
        let pattern = Pattern::from_cells(mesh.n_nodes(), (0..mesh.n_cells()).map(|e| mesh.cell(e)))?;
        let mut scatter = Vec::with_capacity(mesh.n_cells() * nde * nde);
        for dofs in &cell_dofs {
            for &r in dofs {
                for &c in dofs {
                    scatter.push(pattern.position(r, c).expect("cell pairs are in the pattern"));
                }
            }
        }
        let (mut bc_zero, mut bc_diag) = (Vec::new(), Vec::new());
        for c in 0..ndof {
            for pos in pattern.col_ptr()[c]..pattern.col_ptr()[c + 1] {
                let r = pattern.row_idx()[pos];
                if r == c && is_bc[c] {
                    bc_diag.push(pos);
                } else if is_bc[r] || is_bc[c] {
                    bc_zero.push(pos);
                }
            }
        }
        let mut pressures = Vec::new();
        for (k, pl) in loads.pressure.iter().enumerate() {
            if !pl.p.is_finite() {
                return Err(Error::input_num("(loads)", &format!("pressure[{}].p", pl.tag), pl.p, "must be finite"));
            }
            let facets = mesh.tag(&pl.tag)?.facets.clone();
            let scatter = facets
                .iter()
                .map(|f| {
                    let dofs: Vec<usize> = f.iter().flat_map(|&n| [2 * n, 2 * n + 1]).collect();
                    dofs.iter()
                        .flat_map(|&r| dofs.iter().map(move |&c| (r, c)))
                        .map(|(r, c)| pattern.position(r, c).expect("a facet is an edge of a cell"))
                        .collect()
                })
                .collect();
            pressures.push(PressureFacets { load: k, facets, scatter });
        }
        let lu = SparseLu::new(&pattern)?;
        let (lo, hi) = mesh.nodes().iter().fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), x| {
            ([lo[0].min(x[0]), lo[1].min(x[1])], [hi[0].max(x[0]), hi[1].max(x[1])])
        });
        let size = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt().max(f64::MIN_POSITIVE);
        let ng = space.len();
        let ncell = mesh.n_cells();
        let nnz = pattern.nnz();
        let nbc = cons.dofs.len();
        let id = [1.0, 0.0, 0.0, 1.0];
        let mut s = Solver {
            observer: None,
            mesh,
            space,
            loads,
            cons,
            is_bc,
            pattern,
            scatter,
            bc_zero,
            bc_diag,
            pressures,
            lu,
            values: vec![0.0; nnz],
            f: vec![id; ng],
            p: vec![[0.0; 4]; ng],
            b: vec![[0.0; 16]; ng],
            fe: vec![0.0; ncell * nde],
            ke: vec![0.0; ncell * nde * nde],
            fint: vec![0.0; ndof],
            fext: vec![0.0; ndof],
            fext_const: vec![0.0; ndof],
            rhs: vec![0.0; ndof],
            ubar: vec![0.0; nbc],
            prev_du: Vec::new(),
            u: vec![0.0; ndof],
            u_conv: vec![0.0; ndof],
            f_conv: vec![id; ng],
            p_conv: vec![[f64::NAN; 4]; ng],
            lambda: 0.0,
            step: 0,
            steps: 0,
            dlambda: 0.0,
            reactions: Vec::new(),
            material_seconds: 0.0,
            size,
        };
        s.reactions = s.reaction_tags().into_iter().map(|tag| Reaction { tag, force: [0.0; 2] }).collect();
        s.check_reference_stiffness()?;
        Ok(s)
    }

    /// Refuses data whose stiffness is singular for any material (`fem::checks`, "Reference
    /// stiffness"): the isotropic reference tangent at every Gauss point, the supports applied,
    /// a factorisation and two inverse iterations from a fixed vector. Leaves the solver as
    /// [`Solver::new`] made it (the next assembly overwrites what this one wrote).
    fn check_reference_stiffness(&mut self) -> Result<()> {
        let t = checks::reference_tangent();
        self.b.iter_mut().for_each(|b| *b = t);
        self.p.iter_mut().for_each(|p| *p = [0.0; 4]);
        self.integrate(true);
        let diag = (0..self.rhs.len())
            .filter(|&i| !self.is_bc[i])
            .filter_map(|i| self.pattern.position(i, i).map(|p| self.values[p].abs()))
            .fold(0.0f64, f64::max);
        self.apply_bc();
        let (kind, nq) = (self.mesh.kind(), self.space.points_per_cell());
        if self.lu.factor(&self.pattern, &self.values).is_err() {
            return Err(checks::singular(None, kind, nq));
        }
        // A fixed vector with no symmetry (so that it is not orthogonal to a mechanism).
        let mut x: Vec<f64> = (0..self.rhs.len())
            .map(|i| if self.is_bc[i] { 0.0 } else { 1.0 + ((i as f64 * 0.618_033_988_75).fract() - 0.5) })
            .collect();
        let mut growth = 0.0;
        for _ in 0..2 {
            let n0 = norm(x.iter().copied()).max(f64::MIN_POSITIVE);
            x.iter_mut().for_each(|v| *v /= n0);
            if self.lu.solve_in_place(&mut x).is_err() {
                return Err(checks::singular(None, kind, nq));
            }
            x.iter_mut().zip(&self.is_bc).for_each(|(v, &bc)| *v = if bc { 0.0 } else { *v });
            growth = norm(x.iter().copied());
        }
        let cond = growth * diag;
        if !(cond <= checks::SINGULAR_CONDITION) {
            return Err(checks::singular(Some(cond), kind, nq));
        }
        self.b.iter_mut().for_each(|b| *b = [0.0; 16]);
        self.fint.iter_mut().for_each(|v| *v = 0.0);
        Ok(())
    }

    /// The estimated memory of a solver of `mesh` with Gauss rule `quadrature_degree`, in bytes:
    /// per Gauss point its F, P, B and their converged copies and its shape-function gradients;
    /// per cell its element vector, matrix and scatter; the sparse pattern (at most `nde²`
    /// entries per cell, values and row indices); the LU factors at `max(8, log₂ ndof)` times the
    /// pattern's entries (the fill of a nested-dissection order on a 2D mesh); ten dof vectors.
    pub fn estimate_bytes(mesh: &Mesh, quadrature_degree: Option<usize>) -> Result<f64> {
        let kind = mesh.kind();
        let nq = kind.rule(quadrature_degree.unwrap_or(kind.default_degree()))?.len() as f64;
        let (nen, ncell) = (kind.nodes() as f64, mesh.n_cells() as f64);
        let nde = 2.0 * nen;
        let ndof = 2.0 * mesh.n_nodes() as f64;
        let per_point = 4.0 * 32.0 + 2.0 * 128.0 + nen * 16.0 + 24.0;
        let per_cell = 8.0 * (nde + 2.0 * nde * nde) + 24.0 * nde;
        let nnz = ncell * nde * nde;
        let lu = 16.0 * nnz * ndof.log2().max(8.0);
        Ok(ncell * nq * per_point + ncell * per_cell + 16.0 * nnz + lu + 80.0 * ndof)
    }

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
    /// F at the Gauss points at the last converged step, flat `[11, 12, 21, 22]`.
    pub fn deformation_gradients(&self) -> &[[f64; 4]] {
        &self.f_conv
    }
    /// P at the Gauss points at the last converged step (NaN before the first one).
    pub fn stresses(&self) -> &[[f64; 4]] {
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

    /// Body forces and dead pressures at λ, into `fext_const`.
    fn constant_loads(&mut self, lambda: f64) {
        self.fext_const.iter_mut().for_each(|v| *v = 0.0);
        let nen = self.mesh.kind().nodes();
        let nq = self.space.points_per_cell();
        if let Some(body) = &self.loads.body {
            for e in 0..self.mesh.n_cells() {
                let cell = self.mesh.cell(e);
                for q in 0..nq {
                    let g = e * nq + q;
                    let bf = body.at(self.space.points()[g], lambda);
                    let w = self.space.weights()[g];
                    for (a, &nv) in self.space.values(q)[..nen].iter().enumerate() {
                        self.fext_const[2 * cell[a]] += w * nv * bf[0];
                        self.fext_const[2 * cell[a] + 1] += w * nv * bf[1];
                    }
                }
            }
        }
        for pf in &self.pressures {
            let pl = &self.loads.pressure[pf.load];
            if !pl.follower {
                let s = if pl.ramp { lambda * pl.p } else { pl.p };
                for f in &pf.facets {
                    facet_pressure(self.mesh.nodes(), None, f, s, &mut self.fext_const, None);
                }
            }
        }
    }

    /// Assembles `fint`, `fext` (constant part plus follower pressures) and, when `tangent`,
    /// the stiffness into `values`, at the displacement `u`. Material failures propagate.
    fn assemble(&mut self, batch: &mut dyn MaterialBatch, lambda: f64, tangent: bool) -> Result<()> {
        let nq = self.space.points_per_cell();
        let (mesh, space, u) = (&self.mesh, &self.space, &self.u);
        // F = I + Σ_a u_a ⊗ ∇₀N_a at every Gauss point.
        self.f.par_chunks_mut(nq).enumerate().for_each(|(e, fc)| {
            let cell = mesh.cell(e);
            for (q, f) in fc.iter_mut().enumerate() {
                let gr = space.gradients(e * nq + q);
                let mut m = [1.0, 0.0, 0.0, 1.0];
                for (a, &n) in cell.iter().enumerate() {
                    let (ux, uy) = (u[2 * n], u[2 * n + 1]);
                    m[0] += ux * gr[a][0];
                    m[1] += ux * gr[a][1];
                    m[2] += uy * gr[a][0];
                    m[3] += uy * gr[a][1];
                }
                *f = m;
            }
        });
        let want = if tangent { Want::StressAndTangent } else { Want::Stress };
        let t_mat = std::time::Instant::now();
        batch.evaluate(None, &self.f, want, &mut self.p, &mut self.b)?;
        self.material_seconds += t_mat.elapsed().as_secs_f64();
        if let Some(g) = self.p.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::AtPoint { point: g, source: Box::new(Error::NonFinite("P is not finite".into())) });
        }
        self.integrate(tangent);
        self.fext.copy_from_slice(&self.fext_const);
        for pf in &self.pressures {
            let pl = &self.loads.pressure[pf.load];
            if pl.follower {
                let s = if pl.ramp { lambda * pl.p } else { pl.p };
                for (f, sc) in pf.facets.iter().zip(&pf.scatter) {
                    let k = if tangent { Some((sc.as_slice(), self.values.as_mut_slice())) } else { None };
                    facet_pressure(self.mesh.nodes(), Some(&self.u), f, s, &mut self.fext, k);
                }
            }
        }
        Ok(())
    }

    /// The internal forces `fint` and, when `tangent`, the stiffness `values` from the stresses
    /// `p` and tangents `b` at the Gauss points: element vectors and matrices, cells in
    /// parallel, summed in a fixed order.
    fn integrate(&mut self, tangent: bool) {
        let kind = self.mesh.kind();
        let nen = kind.nodes();
        let nde = 2 * nen;
        let nq = self.space.points_per_cell();
        let space = &self.space;
        // Element vectors and matrices, cells in parallel; summed in a fixed order below.
        let (p, b) = (&self.p, &self.b);
        self.fe.par_chunks_mut(nde).zip(self.ke.par_chunks_mut(nde * nde)).enumerate().for_each(|(e, (fe, ke))| {
            fe.iter_mut().for_each(|v| *v = 0.0);
            if tangent {
                ke.iter_mut().for_each(|v| *v = 0.0);
            }
            for q in 0..nq {
                let g = e * nq + q;
                let (gr, w, pg) = (space.gradients(g), space.weights()[g], &p[g]);
                for a in 0..nen {
                    fe[2 * a] += w * (pg[0] * gr[a][0] + pg[1] * gr[a][1]);
                    fe[2 * a + 1] += w * (pg[2] * gr[a][0] + pg[3] * gr[a][1]);
                }
                if tangent {
                    let bg = &b[g];
                    for a in 0..nen {
                        for i in 0..2 {
                            // c_kL = w Σ_J ∂N_a/∂X_J B_iJkL
                            let mut c = [0.0; 4];
                            for (kl, cv) in c.iter_mut().enumerate() {
                                *cv = w * (gr[a][0] * bg[8 * i + kl] + gr[a][1] * bg[8 * i + 4 + kl]);
                            }
                            let row = &mut ke[(2 * a + i) * nde..(2 * a + i + 1) * nde];
                            for bn in 0..nen {
                                row[2 * bn] += c[0] * gr[bn][0] + c[1] * gr[bn][1];
                                row[2 * bn + 1] += c[2] * gr[bn][0] + c[3] * gr[bn][1];
                            }
                        }
                    }
                }
            }
        });
        self.fint.iter_mut().for_each(|v| *v = 0.0);
        if tangent {
            self.values.iter_mut().for_each(|v| *v = 0.0);
        }
        for e in 0..self.mesh.n_cells() {
            let cell = self.mesh.cell(e);
            let fe = &self.fe[e * nde..(e + 1) * nde];
            for (a, &n) in cell.iter().enumerate() {
                self.fint[2 * n] += fe[2 * a];
                self.fint[2 * n + 1] += fe[2 * a + 1];
            }
            if tangent {
                let ke = &self.ke[e * nde * nde..(e + 1) * nde * nde];
                let sc = &self.scatter[e * nde * nde..(e + 1) * nde * nde];
                for (&pos, &k) in sc.iter().zip(ke) {
                    self.values[pos] += k;
                }
            }
        }
    }

    /// Row and column replacement of the constrained dofs, unit diagonal.
    fn apply_bc(&mut self) {
        for &pos in &self.bc_zero {
            self.values[pos] = 0.0;
        }
        for &pos in &self.bc_diag {
            self.values[pos] = 1.0;
        }
    }

    /// `‖R‖` over the free dofs, with `R = fint − fext` written into `rhs` as `−R` (zero on
    /// the constrained dofs).
    fn residual(&mut self) -> f64 {
        for i in 0..self.rhs.len() {
            self.rhs[i] = if self.is_bc[i] { 0.0 } else { self.fext[i] - self.fint[i] };
        }
        norm(self.rhs.iter().copied())
    }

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
        // Lifting: −K_fd g on the free rows, g on the constrained ones.
        let mut moved = false;
        for (k, &d) in self.cons.dofs.iter().enumerate() {
            let g = self.ubar[k] - self.u[d];
            if g != 0.0 {
                moved = true;
                for pos in self.pattern.col_ptr()[d]..self.pattern.col_ptr()[d + 1] {
                    let r = self.pattern.row_idx()[pos];
                    if !self.is_bc[r] {
                        self.rhs[r] -= self.values[pos] * g;
                    }
                }
            }
        }
        let r0 = norm(self.rhs.iter().enumerate().filter(|(i, _)| !self.is_bc[*i]).map(|(_, v)| *v));
        rep.residuals.push(r0);
        if !r0.is_finite() {
            return Err(Error::NonFinite(format!("Newton at λ = {lambda}: the first residual is not finite")));
        }
        if r0 <= s.residual_atol && !moved {
            return Ok(rep);
        }
        for (k, &d) in self.cons.dofs.iter().enumerate() {
            self.rhs[d] = self.ubar[k] - self.u[d];
        }
        self.apply_bc();
        let t_fac = std::time::Instant::now();
        self.lu.factor(&self.pattern, &self.values)?;
        let mut factor_s = t_fac.elapsed().as_secs_f64();
        let mut omega = 1.0;
        for it in 1..=s.max_iterations {
            let t_it = std::time::Instant::now();
            self.lu.solve_in_place(&mut self.rhs)?;
            let solve_s = t_it.elapsed().as_secs_f64();
            self.check_correction(lambda, it)?;
            self.material_seconds = 0.0;
            if s.aitken {
                omega = self.aitken_factor(it, omega);
            }
            // The first correction carries the prescribed increment and goes in full.
            let scale = if s.max_strain_increment > 0.0 && it > 1 {
                self.trust_scale(omega, s.max_strain_increment)
            } else {
                1.0
            };
            for (i, (u, du)) in self.u.iter_mut().zip(&self.rhs).enumerate() {
                *u += if self.is_bc[i] { omega * du } else { scale * omega * du };
            }
            for (k, &d) in self.cons.dofs.iter().enumerate() {
                self.u[d] = self.ubar[k];
            }
            // The increment test looks at the correction Newton asked for, not at what the trust
            // region let through.
            let du = omega.abs() * norm(self.rhs.iter().copied());
            rep.increments.push(du);
            rep.iterations = it;
            let tangent = !s.modified;
            self.assemble(batch, lambda, tangent)?;
            rep.tangents += tangent as usize;
            let r = self.residual();
            rep.residuals.push(r);
            if let Some(obs) = self.observer.as_mut() {
                obs(&Event::Iteration(Iteration {
                    lambda,
                    iteration: it,
                    residual: r,
                    first_residual: r0,
                    increment: du,
                    seconds: t_it.elapsed().as_secs_f64(),
                    material_seconds: self.material_seconds,
                    solve_seconds: solve_s,
                    factor_seconds: if s.modified && it > 1 { 0.0 } else { factor_s },
                }));
            }
            if !r.is_finite() {
                return Err(Error::NonFinite(format!("Newton at λ = {lambda}: non-finite residual at iteration {it}")));
            }
            if r <= (s.residual_rtol * r0).max(s.residual_atol) {
                rep.criterion = Criterion::Residual;
                return Ok(rep);
            }
            // The increment test stands in for the residual test only where the residual is
            // near its tolerance (or at its round-off floor): a correction that vanishes while
            // the residual stays large is a stall (or a singular system), not a solution.
            let floor = ROUNDOFF * norm(self.fint.iter().copied());
            if du <= s.increment_rtol * norm(self.u.iter().copied())
                && r <= INCREMENT_RESIDUAL_FACTOR * (s.residual_rtol * r0).max(s.residual_atol).max(floor)
            {
                rep.criterion = Criterion::Increment;
                return Ok(rep);
            }
            if tangent && it < s.max_iterations {
                self.apply_bc();
                let t_fac = std::time::Instant::now();
                self.lu.factor(&self.pattern, &self.values)?;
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

    /// A correction larger than [`MAX_CORRECTION`] times the mesh's size comes from a singular
    /// (or nearly singular) tangent: a [`Error::NonFinite`] failure, which a smaller step may cure.
    fn check_correction(&self, lambda: f64, it: usize) -> Result<()> {
        let big = self.rhs.iter().zip(&self.is_bc).filter(|(_, &bc)| !bc).fold(0.0f64, |m, (v, _)| m.max(v.abs()));
        if big <= MAX_CORRECTION * self.size {
            return Ok(());
        }
        Err(Error::NonFinite(format!(
            "Newton at λ = {lambda:.6}, iteration {it}: the correction moves a node by {} ({} times the mesh's size              {}): the tangent is singular or nearly so",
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
        mut on_step: impl FnMut(&Solver, &dyn MaterialBatch, &AcceptedStep) -> Result<()>,
    ) -> Result<Vec<AcceptedStep>> {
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
        let n = st.steps;
        let h = 1.0 / n as f64;
        if self.steps == 0 {
            self.steps = n;
            self.dlambda = h;
        }
        let mut accepted = Vec::new();
        let (mut cutbacks, mut in_step) = (0, 0);
        while self.step < n {
            let boundary = (self.step + 1) as f64 / n as f64;
            let mut target = self.lambda + self.dlambda;
            if target >= boundary - 1e-9 * self.dlambda {
                target = boundary;
            }
            match self.solve_increment(batch, target, &st.newton) {
                Ok(newton) => {
                    // The material's analysis (det Q maps) at the nominal steps only.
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
                        in_step = 0;
                        Some(self.step)
                    } else {
                        None
                    };
                    self.dlambda = (2.0 * self.dlambda).min(h);
                    let a = AcceptedStep {
                        count: accepted.len() + 1,
                        nominal,
                        lambda: target,
                        dlambda: dl,
                        cutbacks,
                        newton,
                        reactions: self.reactions.clone(),
                    };
                    cutbacks = 0;
                    on_step(self, batch, &a)?;
                    accepted.push(a);
                }
                Err(e) if e.is_recoverable() => {
                    self.reject(batch);
                    cutbacks += 1;
                    in_step += 1;
                    if in_step > st.max_cutbacks {
                        return Err(Error::Runtime(format!(
                            "load step {} of {n} failed: {in_step} cut-backs (max_cutbacks = {}) without reaching                              λ = {:.6} from λ = {:.6}; the last attempt, towards λ = {target:.6}, failed{}: {e}",
                            self.step + 1,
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
                }
                Err(e) => {
                    self.reject(batch);
                    return Err(e);
                }
            }
        }
        Ok(accepted)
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

/// Pressure `s` on a facet (body on its left): `f_ext,a += −s ∫ N_a n da` with
/// `n da = (x'_y, −x'_x) dt`, on the current positions `X + u` when `u` is given (follower),
/// else on the reference ones. With `k`, adds the load stiffness `−∂f_ext/∂u`:
/// `K_{ax,by} += s ∫ N_a N_b' dt`, `K_{ay,bx} −= s ∫ N_a N_b' dt`.
fn facet_pressure(
    x0: &[[f64; 2]],
    u: Option<&[f64]>,
    facet: &[usize],
    s: f64,
    fext: &mut [f64],
    k: Option<(&[usize], &mut [f64])>,
) {
    let m = facet.len();

    let pos = |a: usize| -> [f64; 2] {
        let n = facet[a];
        match u {
            Some(u) => [x0[n][0] + u[2 * n], x0[n][1] + u[2 * n + 1]],
            None => x0[n],
        }
    };
    let mut k = k;
    for &[t, w] in quadrature::line(3) {
        let (nv, dn) = facet_shape(m, t);
        let mut dx = [0.0; 2];
        for (a, d) in dn.iter().enumerate().take(m) {
            let xa = pos(a);
            dx[0] += d * xa[0];
            dx[1] += d * xa[1];
        }
        for a in 0..m {
            fext[2 * facet[a]] -= s * w * nv[a] * dx[1];
            fext[2 * facet[a] + 1] += s * w * nv[a] * dx[0];
        }
        if let Some((sc, values)) = k.as_mut() {
            let nd = 2 * m;
            for a in 0..m {
                for bb in 0..m {
                    let c = s * w * nv[a] * dn[bb];
                    values[sc[(2 * a) * nd + 2 * bb + 1]] += c;
                    values[sc[(2 * a + 1) * nd + 2 * bb]] -= c;
                }
            }
        }
    }
}
