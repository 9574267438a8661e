//! Method of manufactured solutions: neo-Hookean, u = a (sin πX sin πY, X Y cos πX) on the unit
//! square, u exact on the whole boundary, body force b = −Div P(F(u)). Div P is exact by the
//! chain rule, `∂P_iJ/∂X_J = B_iJkL(F) ∂²u_k/∂X_L∂X_J`, with the law's analytic B and the
//! closed-form second derivatives of u. Each element must show its optimal rates (L2: p + 1,
//! H1 seminorm: p) within ±0.15 on the finest pair of meshes; the rates are printed.

mod fem_common;
use fem_common::*;
use femxdem::fem::{error_norms, BodyForce, Dirichlet, ElementKind, Loads, Solver, Stepping};
use femxdem::material::{Batch, MaterialBatch, NeoHookean};
use femxdem::math::{idx4, Mat2};
use std::f64::consts::PI;
use std::sync::Arc;

const A: f64 = 0.1;
const LAW: NeoHookean = NeoHookean { lambda: 3.0, mu: 1.0 };

fn u_exact(x: [f64; 2]) -> [f64; 2] {
    let (sx, cx, sy) = ((PI * x[0]).sin(), (PI * x[0]).cos(), (PI * x[1]).sin());
    [A * sx * sy, A * x[0] * x[1] * cx]
}

/// `∂u_i/∂X_J`.
fn grad_exact(x: [f64; 2]) -> [[f64; 2]; 2] {
    let (sx, cx, sy, cy) = ((PI * x[0]).sin(), (PI * x[0]).cos(), (PI * x[1]).sin(), (PI * x[1]).cos());
    [[A * PI * cx * sy, A * PI * sx * cy], [A * x[1] * (cx - PI * x[0] * sx), A * x[0] * cx]]
}

/// `∂²u_k/∂X_L∂X_J` as `[k][L][J]`.
fn hess_exact(x: [f64; 2]) -> [[[f64; 2]; 2]; 2] {
    let (sx, cx, sy, cy) = ((PI * x[0]).sin(), (PI * x[0]).cos(), (PI * x[1]).sin(), (PI * x[1]).cos());
    let u1xy = A * PI * PI * cx * cy;
    let u1xx = -A * PI * PI * sx * sy;
    let u2xx = A * x[1] * (-2.0 * PI * sx - PI * PI * x[0] * cx);
    let u2xy = A * (cx - PI * x[0] * sx);
    [[[u1xx, u1xy], [u1xy, u1xx]], [[u2xx, u2xy], [u2xy, 0.0]]]
}

/// `b_i = −B_iJkL u_k,LJ`.
fn body(x: [f64; 2]) -> [f64; 2] {
    let g = grad_exact(x);
    let f = Mat2::new(1.0 + g[0][0], g[0][1], g[1][0], 1.0 + g[1][1]);
    let b = LAW.tangent(&f);
    let h = hess_exact(x);
    let mut out = [0.0; 2];
    for (i, o) in out.iter_mut().enumerate() {
        for j in 0..2 {
            for k in 0..2 {
                for l in 0..2 {
                    *o -= b[idx4(i, j, k, l)] * h[k][l][j];
                }
            }
        }
    }
    out
}

fn solve(kind: ElementKind, n: usize) -> (f64, f64) {
    let mesh = rect(kind, [1.0, 1.0], [n, n]);
    let dirichlet = ["left", "right", "bottom", "top"].iter().map(|t| Dirichlet::field(t, |x, _| u_exact(x))).collect();
    let loads = Loads { dirichlet, pressure: vec![], body: Some(BodyForce::Field(Arc::new(|x, _| body(x)))) };
    let mut s = Solver::new(mesh.clone(), loads, None).unwrap();
    let mut batch = Batch::new(vec![LAW; s.n_points()]);
    s.run(&mut batch as &mut dyn MaterialBatch, &Stepping::default(), |_, _, _| Ok(())).unwrap();
    error_norms(&mesh, s.displacement(), 6, u_exact, grad_exact).unwrap()
}

fn rates(kind: ElementKind, ns: &[usize]) {
    let errs: Vec<(f64, f64)> = ns.iter().map(|&n| solve(kind, n)).collect();
    let p = kind.order() as f64;
    let mut last = (0.0, 0.0);
    for k in 1..ns.len() {
        let r = ((errs[k - 1].0 / errs[k].0).log2(), (errs[k - 1].1 / errs[k].1).log2());
        eprintln!(
            "{kind:?} n = {:>2} → {:>2}: L2 {:.2e} → {:.2e} rate {:.3}; H1 {:.2e} → {:.2e} rate {:.3}",
            ns[k - 1],
            ns[k],
            errs[k - 1].0,
            errs[k].0,
            r.0,
            errs[k - 1].1,
            errs[k].1,
            r.1
        );
        last = r;
    }
    assert!((last.0 - (p + 1.0)).abs() < 0.15, "{kind:?}: L2 rate {} (optimal {})", last.0, p + 1.0);
    assert!((last.1 - p).abs() < 0.15, "{kind:?}: H1 rate {} (optimal {p})", last.1);
}

#[test]
fn t3_rates() {
    rates(ElementKind::T3, &[8, 16, 32, 64]);
}
#[test]
fn t6_rates() {
    rates(ElementKind::T6, &[4, 8, 16, 32]);
}
#[test]
fn q4_rates() {
    rates(ElementKind::Q4, &[8, 16, 32, 64]);
}
#[test]
fn q8_rates() {
    rates(ElementKind::Q8, &[4, 8, 16, 32]);
}
#[test]
fn q9_rates() {
    rates(ElementKind::Q9, &[4, 8, 16, 32]);
}
