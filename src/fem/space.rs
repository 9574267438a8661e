//! The quadrature of a mesh in its reference configuration (total Lagrangian, so computed once):
//! for every Gauss point, in global order cell-major then quadrature-point order (dolfinx's
//! quadrature dofmap order), its position `X_q`, its weight `w_q det J` and the gradients
//! `∇₀N_a = J⁻ᵀ ∂N_a/∂ξ` of the cell's shape functions.

use super::element::{ElementKind, MAX_NODES};
use super::mesh::Mesh;
use crate::error::Result;

/// Gauss-point data of a mesh.
#[derive(Clone, Debug)]
pub struct Space {
    kind: ElementKind,
    degree: usize,
    /// Points per cell.
    nq: usize,
    /// `N_a(ξ_q)` of the reference rule.
    vals: Vec<[f64; MAX_NODES]>,
    /// `∂N_a/∂X_J` at point g, node a: index `g · nen + a`.
    grads: Vec<[f64; 2]>,
    /// `w_q det J(ξ_q)`.
    wdet: Vec<f64>,
    x: Vec<[f64; 2]>,
}

impl Space {
    /// The Gauss points of `mesh` for the rule of degree `degree` (default: the element's
    /// [`ElementKind::default_degree`]); a cell with det J ≤ 0 at one of them is an input error.
    pub fn new(mesh: &Mesh, degree: Option<usize>) -> Result<Space> {
        let kind = mesh.kind();
        let degree = degree.unwrap_or(kind.default_degree());
        let rule = kind.rule(degree)?;
        mesh.check_jacobians(degree)?;
        let (nq, nen) = (rule.len(), kind.nodes());
        let shapes: Vec<_> = rule.points.iter().map(|&xi| kind.shape(xi)).collect();
        let n = mesh.n_cells() * nq;
        let mut s = Space {
            kind,
            degree,
            nq,
            vals: shapes.iter().map(|s| s.val).collect(),
            grads: Vec::with_capacity(n * nen),
            wdet: Vec::with_capacity(n),
            x: Vec::with_capacity(n),
        };
        for e in 0..mesh.n_cells() {
            let xe = mesh.cell_coords(e);
            for (q, sh) in shapes.iter().enumerate() {
                let j = mesh.jacobian(e, rule.points[q]);
                let det = j.determinant();
                let ji = j.try_inverse().unwrap_or_else(crate::math::Mat2::zeros);
                let mut x = [0.0; 2];
                for (a, xa) in xe.iter().enumerate().take(nen) {
                    let d = sh.dref[a];
                    // ∂N/∂X_J = ∂N/∂ξ_K (J⁻¹)_KJ
                    s.grads.push([d[0] * ji[(0, 0)] + d[1] * ji[(1, 0)], d[0] * ji[(0, 1)] + d[1] * ji[(1, 1)]]);
                    x[0] += sh.val[a] * xa[0];
                    x[1] += sh.val[a] * xa[1];
                }
                s.wdet.push(rule.weights[q] * det);
                s.x.push(x);
            }
        }
        Ok(s)
    }
    /// Element type.
    pub fn kind(&self) -> ElementKind {
        self.kind
    }
    /// The quadrature degree in use.
    pub fn degree(&self) -> usize {
        self.degree
    }
    /// Gauss points per cell.
    pub fn points_per_cell(&self) -> usize {
        self.nq
    }
    /// Number of Gauss points (= material points of the batch).
    pub fn len(&self) -> usize {
        self.wdet.len()
    }
    /// True for a mesh without Gauss points.
    pub fn is_empty(&self) -> bool {
        self.wdet.is_empty()
    }
    /// Reference coordinates `X_q` of the Gauss points.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.x
    }
    /// Integration weights `w_q det J_q` (they sum to the reference area).
    pub fn weights(&self) -> &[f64] {
        &self.wdet
    }
    /// `N_a` at quadrature point `q` of a cell (same for every cell).
    pub fn values(&self, q: usize) -> &[f64] {
        &self.vals[q][..self.kind.nodes()]
    }
    /// `∇₀N_a` (a = 0..nen) at global Gauss point `g`.
    pub fn gradients(&self, g: usize) -> &[[f64; 2]] {
        let nen = self.kind.nodes();
        &self.grads[g * nen..(g + 1) * nen]
    }
}
