//! Error norms of a discrete displacement against an exact one, for convergence studies.

use super::mesh::Mesh;
use super::space::Space;
use crate::error::{Error, Result};

/// `(‖u_h − u‖_L2, |u_h − u|_H1)` over the reference domain, with the quadrature rule of
/// degree `degree`: `‖e‖² = Σ_q w_q |e(X_q)|²`, `|e|²_H1 = Σ_q w_q |∇₀e(X_q)|²` (Frobenius).
/// `u` is nodal and interleaved; `grad(X)[i][J] = ∂u_i/∂X_J`.
pub fn error_norms(
    mesh: &Mesh,
    u: &[f64],
    degree: usize,
    exact: impl Fn([f64; 2]) -> [f64; 2],
    grad: impl Fn([f64; 2]) -> [[f64; 2]; 2],
) -> Result<(f64, f64)> {
    if u.len() != 2 * mesh.n_nodes() {
        return Err(Error::input("(fem)", "u", u.len(), &format!("expected {}", 2 * mesh.n_nodes())));
    }
    let space = Space::new(mesh, Some(degree))?;
    let nq = space.points_per_cell();
    let (mut l2, mut h1) = (0.0, 0.0);
    for e in 0..mesh.n_cells() {
        let cell = mesh.cell(e);
        for q in 0..nq {
            let g = e * nq + q;
            let (x, w) = (space.points()[g], space.weights()[g]);
            let (nv, gr) = (space.values(q), space.gradients(g));
            let (mut uh, mut gh) = ([0.0; 2], [[0.0; 2]; 2]);
            for (a, &n) in cell.iter().enumerate() {
                for i in 0..2 {
                    uh[i] += nv[a] * u[2 * n + i];
                    for j in 0..2 {
                        gh[i][j] += u[2 * n + i] * gr[a][j];
                    }
                }
            }
            let (ue, ge) = (exact(x), grad(x));
            for i in 0..2 {
                l2 += w * (uh[i] - ue[i]).powi(2);
                for j in 0..2 {
                    h1 += w * (gh[i][j] - ge[i][j]).powi(2);
                }
            }
        }
    }
    Ok((l2.sqrt(), h1.sqrt()))
}
