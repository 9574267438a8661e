//! Construction of a [`Solver`]: the Gauss points, the constraints, the assembler, the
//! reference-stiffness check, and the memory estimate.

use super::super::bc::{Constraints, Loads};
use super::super::checks;
use super::super::mesh::Mesh;
use super::super::space::Space;
use super::assembly::Assembler;
use super::{norm, InStep, Reaction, Solver};
use crate::error::Result;
use crate::math::Mat2;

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
        let asm = Assembler::new(&mesh, &loads, &is_bc)?;
        let (lo, hi) = mesh.nodes().iter().fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), x| {
            ([lo[0].min(x[0]), lo[1].min(x[1])], [hi[0].max(x[0]), hi[1].max(x[1])])
        });
        let size = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2)).sqrt().max(f64::MIN_POSITIVE);
        let ng = space.len();
        let nbc = cons.dofs.len();
        let id = Mat2::identity();
        let mut s = Solver {
            observer: None,
            mesh,
            space,
            loads,
            cons,
            is_bc,
            asm,
            f: vec![id; ng],
            p: vec![Mat2::zeros(); ng],
            b: vec![[0.0; 16]; ng],
            fint: vec![0.0; ndof],
            fext: vec![0.0; ndof],
            fext_const: vec![0.0; ndof],
            rhs: vec![0.0; ndof],
            ubar: vec![0.0; nbc],
            prev_du: Vec::new(),
            at: InStep::default(),
            at_restored: false,
            resume_iterate: None,
            u: vec![0.0; ndof],
            u_conv: vec![0.0; ndof],
            f_conv: vec![id; ng],
            p_conv: vec![Mat2::repeat(f64::NAN); ng],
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
        self.p.iter_mut().for_each(|p| *p = Mat2::zeros());
        self.integrate(true);
        let diag = (0..self.rhs.len())
            .filter(|&i| !self.is_bc[i])
            .filter_map(|i| self.asm.pattern.position(i, i).map(|p| self.asm.values[p].abs()))
            .fold(0.0f64, f64::max);
        self.asm.apply_bc();
        let (kind, nq) = (self.mesh.kind(), self.space.points_per_cell());
        if self.asm.factor().is_err() {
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
            if self.asm.lu.solve_in_place(&mut x).is_err() {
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
}
