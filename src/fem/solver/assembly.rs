//! Assembly: the sparse pattern, the cells' scatter into it, the element scratch and the LU
//! ([`Assembler`]); the internal forces and the stiffness from the Gauss points' P and B; the
//! dead and follower pressures; the Dirichlet rows and columns.

use super::super::bc::Loads;
use super::super::element::facet_shape;
use super::super::lu::{Pattern, SparseLu};
use super::super::mesh::Mesh;
use super::super::quadrature;
use super::super::space::Space;
use super::{norm, Solver};
use crate::error::{Error, Result};
use crate::material::{MaterialBatch, Want};
use crate::math::{Mat2, Tensor4};
use rayon::prelude::*;

/// Pressure facets with their positions in the stiffness.
struct PressureFacets {
    /// Index into `loads.pressure`.
    load: usize,
    facets: Vec<Vec<usize>>,
    /// Per facet, the positions of its (2m × 2m) dof pairs, row-major.
    scatter: Vec<Vec<usize>>,
}

/// What assembly owns: the pattern and its LU, the values, the scatter of every cell's and
/// pressure facet's dof pairs into them, the positions of the constrained rows and columns,
/// and the element vectors and matrices (one per cell, filled in parallel, summed in order).
pub(super) struct Assembler {
    pub(super) pattern: Pattern,
    pub(super) lu: SparseLu,
    pub(super) values: Vec<f64>,
    /// Per cell, the positions of its dof pairs `(2a+i, 2b+k)`, row-major (nde² each).
    scatter: Vec<usize>,
    /// Positions in rows or columns of constrained dofs (off the diagonal), and the diagonals.
    bc_zero: Vec<usize>,
    bc_diag: Vec<usize>,
    pressures: Vec<PressureFacets>,
    fe: Vec<f64>,
    ke: Vec<f64>,
}

impl Assembler {
    /// The pattern of `mesh` (every dof must belong to a cell), the scatter, the constrained
    /// positions for `is_bc`, the pressure facets of `loads` (finite values) and the symbolic LU.
    pub(super) fn new(mesh: &Mesh, loads: &Loads, is_bc: &[bool]) -> Result<Assembler> {
        let ndof = 2 * mesh.n_nodes();
        let nde = 2 * mesh.kind().nodes();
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
        let (bc_zero, bc_diag) = constrained_positions(&pattern, is_bc);
        let pressures = pressure_facets(mesh, loads, &pattern)?;
        let lu = SparseLu::new(&pattern)?;
        let nnz = pattern.nnz();
        let ncell = mesh.n_cells();
        Ok(Assembler {
            pattern,
            lu,
            values: vec![0.0; nnz],
            scatter,
            bc_zero,
            bc_diag,
            pressures,
            fe: vec![0.0; ncell * nde],
            ke: vec![0.0; ncell * nde * nde],
        })
    }

    /// The internal forces `fint` and, when `tangent`, the stiffness `values` from the stresses
    /// `p` and tangents `b` at the Gauss points: element vectors and matrices, cells in
    /// parallel, summed in a fixed order.
    pub(super) fn integrate(
        &mut self,
        mesh: &Mesh,
        space: &Space,
        (p, b): (&[Mat2], &[Tensor4]),
        fint: &mut [f64],
        tangent: bool,
    ) {
        let nde = 2 * mesh.kind().nodes();
        element_arrays(&mut self.fe, &mut self.ke, mesh, space, (p, b), tangent);
        fint.iter_mut().for_each(|v| *v = 0.0);
        if tangent {
            self.values.iter_mut().for_each(|v| *v = 0.0);
        }
        for e in 0..mesh.n_cells() {
            let cell = mesh.cell(e);
            let fe = &self.fe[e * nde..(e + 1) * nde];
            for (a, &n) in cell.iter().enumerate() {
                fint[2 * n] += fe[2 * a];
                fint[2 * n + 1] += fe[2 * a + 1];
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
    pub(super) fn apply_bc(&mut self) {
        for &pos in &self.bc_zero {
            self.values[pos] = 0.0;
        }
        for &pos in &self.bc_diag {
            self.values[pos] = 1.0;
        }
    }

    /// The numeric LU factorisation of the current values.
    pub(super) fn factor(&mut self) -> Result<()> {
        self.lu.factor(&self.pattern, &self.values)
    }

    /// Lifting of a prescribed increment `g` of dof `d`: `rhs_r −= K_rd g` on the free rows.
    pub(super) fn lift(&self, d: usize, g: f64, is_bc: &[bool], rhs: &mut [f64]) {
        for pos in self.pattern.col_ptr()[d]..self.pattern.col_ptr()[d + 1] {
            let r = self.pattern.row_idx()[pos];
            if !is_bc[r] {
                rhs[r] -= self.values[pos] * g;
            }
        }
    }

    /// Dead pressures at λ, added to `fext`.
    fn dead_pressures(&self, mesh: &Mesh, loads: &Loads, lambda: f64, fext: &mut [f64]) {
        for pf in &self.pressures {
            let pl = &loads.pressure[pf.load];
            if !pl.follower {
                let s = if pl.ramp { lambda * pl.p } else { pl.p };
                for f in &pf.facets {
                    facet_pressure(mesh.nodes(), None, f, s, fext, None);
                }
            }
        }
    }

    /// Follower pressures at λ on the positions `X + u`, added to `fext`, and their load
    /// stiffness to the values when `tangent`.
    fn follower_pressures(
        &mut self,
        mesh: &Mesh,
        loads: &Loads,
        u: &[f64],
        lambda: f64,
        fext: &mut [f64],
        tangent: bool,
    ) {
        for pf in &self.pressures {
            let pl = &loads.pressure[pf.load];
            if pl.follower {
                let s = if pl.ramp { lambda * pl.p } else { pl.p };
                for (f, sc) in pf.facets.iter().zip(&pf.scatter) {
                    let k = if tangent { Some((sc.as_slice(), self.values.as_mut_slice())) } else { None };
                    facet_pressure(mesh.nodes(), Some(u), f, s, fext, k);
                }
            }
        }
    }
}

/// The positions of the pattern in rows or columns of constrained dofs (off the diagonal), and
/// their diagonals.
fn constrained_positions(pattern: &Pattern, is_bc: &[bool]) -> (Vec<usize>, Vec<usize>) {
    let (mut bc_zero, mut bc_diag) = (Vec::new(), Vec::new());
    for c in 0..is_bc.len() {
        for pos in pattern.col_ptr()[c]..pattern.col_ptr()[c + 1] {
            let r = pattern.row_idx()[pos];
            if r == c && is_bc[c] {
                bc_diag.push(pos);
            } else if is_bc[r] || is_bc[c] {
                bc_zero.push(pos);
            }
        }
    }
    (bc_zero, bc_diag)
}

/// The facets of each pressure load with the positions of their dof pairs (finite values only).
fn pressure_facets(mesh: &Mesh, loads: &Loads, pattern: &Pattern) -> Result<Vec<PressureFacets>> {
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
    Ok(pressures)
}

/// Every cell's element vector `fe_a,i = Σ_q w P_iJ ∂N_a/∂X_J` and, when `tangent`, matrix
/// `ke_ai,bk = Σ_q w ∂N_a/∂X_J B_iJkL ∂N_b/∂X_L`, cells in parallel.
fn element_arrays(
    fe_all: &mut [f64],
    ke_all: &mut [f64],
    mesh: &Mesh,
    space: &Space,
    (p, b): (&[Mat2], &[Tensor4]),
    tangent: bool,
) {
    let nen = mesh.kind().nodes();
    let nde = 2 * nen;
    let nq = space.points_per_cell();
    fe_all.par_chunks_mut(nde).zip(ke_all.par_chunks_mut(nde * nde)).enumerate().for_each(|(e, (fe, ke))| {
        fe.iter_mut().for_each(|v| *v = 0.0);
        if tangent {
            ke.iter_mut().for_each(|v| *v = 0.0);
        }
        for q in 0..nq {
            let g = e * nq + q;
            let (gr, w, pg) = (space.gradients(g), space.weights()[g], &p[g]);
            for a in 0..nen {
                fe[2 * a] += w * (pg[(0, 0)] * gr[a][0] + pg[(0, 1)] * gr[a][1]);
                fe[2 * a + 1] += w * (pg[(1, 0)] * gr[a][0] + pg[(1, 1)] * gr[a][1]);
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
}

impl Solver {
    /// Body forces and dead pressures at λ, into `fext_const`.
    pub(super) fn constant_loads(&mut self, lambda: f64) {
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
        self.asm.dead_pressures(&self.mesh, &self.loads, lambda, &mut self.fext_const);
    }

    /// Assembles `fint`, `fext` (constant part plus follower pressures) and, when `tangent`,
    /// the stiffness into the assembler's values, at the displacement `u`. Material failures
    /// propagate.
    pub(super) fn assemble(&mut self, batch: &mut dyn MaterialBatch, lambda: f64, tangent: bool) -> Result<()> {
        self.deformation_gradients_at_u();
        let want = if tangent { Want::StressAndTangent } else { Want::Stress };
        let t_mat = std::time::Instant::now();
        batch.evaluate(None, &self.f, want, &mut self.p, &mut self.b)?;
        self.material_seconds += t_mat.elapsed().as_secs_f64();
        if let Some(g) = self.p.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(Error::AtPoint { point: g, source: Box::new(Error::NonFinite("P is not finite".into())) });
        }
        self.integrate(tangent);
        self.fext.copy_from_slice(&self.fext_const);
        self.asm.follower_pressures(&self.mesh, &self.loads, &self.u, lambda, &mut self.fext, tangent);
        Ok(())
    }

    /// F = I + Σ_a u_a ⊗ ∇₀N_a at every Gauss point, cells in parallel.
    fn deformation_gradients_at_u(&mut self) {
        let nq = self.space.points_per_cell();
        let (mesh, space, u) = (&self.mesh, &self.space, &self.u);
        self.f.par_chunks_mut(nq).enumerate().for_each(|(e, fc)| {
            let cell = mesh.cell(e);
            for (q, f) in fc.iter_mut().enumerate() {
                let gr = space.gradients(e * nq + q);
                let mut m = Mat2::identity();
                for (a, &n) in cell.iter().enumerate() {
                    let (ux, uy) = (u[2 * n], u[2 * n + 1]);
                    m[(0, 0)] += ux * gr[a][0];
                    m[(0, 1)] += ux * gr[a][1];
                    m[(1, 0)] += uy * gr[a][0];
                    m[(1, 1)] += uy * gr[a][1];
                }
                *f = m;
            }
        });
    }

    /// [`Assembler::integrate`] of the current P and B into `fint` (and the stiffness).
    pub(super) fn integrate(&mut self, tangent: bool) {
        self.asm.integrate(&self.mesh, &self.space, (&self.p, &self.b), &mut self.fint, tangent);
    }

    /// `‖R‖` over the free dofs, with `R = fint − fext` written into `rhs` as `−R` (zero on
    /// the constrained dofs).
    pub(super) fn residual(&mut self) -> f64 {
        for i in 0..self.rhs.len() {
            self.rhs[i] = if self.is_bc[i] { 0.0 } else { self.fext[i] - self.fint[i] };
        }
        norm(self.rhs.iter().copied())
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
