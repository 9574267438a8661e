//! Patch tests: a homogeneous deformation F = I + H imposed by `grad` on the whole boundary of
//! a distorted mesh is reproduced to round-off by every element, for a finite and a small H,
//! with neo-Hookean and linear elastic laws. Errors are absolute (the specimen is of unit size),
//! P's relative to the modulus λ + 2μ.

mod fem_common;
use fem_common::*;
use femxdem::fem::{Dirichlet, Loads, Mesh, Solver, Stepping};
use femxdem::material::{Batch, LinearElastic, Material, MaterialBatch, NeoHookean};
use femxdem::math::{flat, unflat};

const H: [[f64; 2]; 2] = [[0.1, 0.05], [-0.03, -0.08]];

fn grad_bc(h: [[f64; 2]; 2]) -> Loads {
    let dirichlet = ["left", "right", "bottom", "top"].iter().map(|t| Dirichlet::grad(t, h)).collect();
    Loads { dirichlet, ..Default::default() }
}

/// Solves the patch test and checks u, F and P; returns the largest errors.
pub fn patch<M: Material + Clone + 'static>(
    mesh: &Mesh,
    law: M,
    p_exact: impl Fn(&femxdem::math::Mat2) -> femxdem::math::Mat2,
    modulus: f64,
    h: [[f64; 2]; 2],
    degree: Option<usize>,
) -> (f64, f64, f64) {
    let mut s = Solver::new(mesh.clone(), grad_bc(h), degree).unwrap();
    let mut batch = Batch::new(vec![law; s.n_points()]);
    let st = Stepping { steps: 2, ..Default::default() };
    s.run(&mut batch as &mut dyn MaterialBatch, &st, |_, _, _| Ok(())).unwrap();
    let mut eu: f64 = 0.0;
    for (n, x) in mesh.nodes().iter().enumerate() {
        let ue = mat_mul(h, *x);
        for (c, uc) in ue.iter().enumerate() {
            eu = eu.max((s.displacement()[2 * n + c] - uc).abs());
        }
    }
    let fe = [1.0 + h[0][0], h[0][1], h[1][0], 1.0 + h[1][1]];
    let pe = flat(&p_exact(&unflat(&fe)));
    let (mut ef, mut ep): (f64, f64) = (0.0, 0.0);
    for (f, p) in s.deformation_gradients().iter().zip(s.stresses()) {
        let (f, p) = (flat(f), flat(p));
        for c in 0..4 {
            ef = ef.max((f[c] - fe[c]).abs());
            ep = ep.max((p[c] - pe[c]).abs() / modulus);
        }
    }
    (eu, ef, ep)
}

#[test]
fn every_element_passes_the_patch_test_on_a_distorted_mesh() {
    let nh = NeoHookean { lambda: 2.0, mu: 1.0 };
    let le = LinearElastic::from_young(1.0, 0.3);
    for kind in ALL {
        let q = kind.order() as f64;
        let mesh = distorted(&rect(kind, [1.0, 0.8], [4, 3]), 0.2 / q, 0.25, 7);
        for (name, scale) in [("finite", 1.0), ("small", 1e-4)] {
            let h = [[H[0][0] * scale, H[0][1] * scale], [H[1][0] * scale, H[1][1] * scale]];
            let (eu, ef, ep) = patch(&mesh, nh, |f| nh.stress(f), 4.0, h, None);
            eprintln!("{kind:?} neo-Hookean {name}: max |u − HX| = {eu:.1e}, |F − (I+H)| = {ef:.1e}, |P − P(I+H)|/(λ+2μ) = {ep:.1e}");
            assert!(eu < 1e-12 && ef < 1e-12 && ep < 1e-12, "{kind:?} NH {name}: {eu:e} {ef:e} {ep:e}");
            let (eu, ef, ep) = patch(&mesh, le, |f| le.stress(f), le.lambda + 2.0 * le.mu, h, None);
            eprintln!("{kind:?} linear elastic {name}: {eu:.1e}, {ef:.1e}, {ep:.1e}");
            assert!(eu < 1e-12 && ef < 1e-12 && ep < 1e-12, "{kind:?} LE {name}: {eu:e} {ef:e} {ep:e}");
        }
    }
}

#[test]
fn q8_with_2x2_gauss_points_passes_the_patch_test() {
    let nh = NeoHookean { lambda: 2.0, mu: 1.0 };
    let mesh = distorted(&rect(femxdem::fem::ElementKind::Q8, [1.0, 1.0], [3, 3]), 1.0 / 6.0, 0.2, 3);
    let (eu, ef, ep) = patch(&mesh, nh, |f| nh.stress(f), 4.0, H, Some(2));
    assert!(eu < 1e-12 && ef < 1e-12 && ep < 1e-12, "{eu:e} {ef:e} {ep:e}");
    let s = Solver::new(mesh.clone(), grad_bc(H), Some(3)).unwrap();
    assert_eq!(s.n_points(), 4 * mesh.n_cells());
}
