//! Reactions, modified Newton, and determinism across thread counts.

mod fem_common;
use fem_common::*;
use femxdem::fem::{Dirichlet, ElementKind, Loads, NewtonSettings, Pressure, Solver, Stepping};
use femxdem::material::{Batch, LinearElastic, MaterialBatch, NeoHookean};

/// Uniaxial plane-strain stretch between frictionless platens (u_y = 0 at the bottom, u_y = δ
/// at the top, u_x = 0 on the left): σ_yy = E/(1 − ν²) δ/H, so the top platen exerts
/// `(0, σ_yy W)` on the body and the bottom one its opposite; no force along x.
#[test]
fn platen_reactions_equal_the_exact_force() {
    let (young, nu) = (200.0, 0.3);
    let law = LinearElastic::from_young(young, nu);
    let (w, h) = (2.0, 1.0);
    for kind in ALL {
        for delta in [0.01, -0.02] {
            let mesh = distorted(&rect(kind, [w, h], [4, 3]), 0.15, 0.2, 5);
            let loads = Loads {
                dirichlet: vec![
                    Dirichlet::components("bottom", None, Some(0.0)),
                    Dirichlet::components("top", None, Some(delta)),
                    Dirichlet::components("left", Some(0.0), None),
                ],
                ..Default::default()
            };
            let mut s = Solver::new(mesh, loads, None).unwrap();
            let mut batch = Batch::new(vec![law; s.n_points()]);
            let mut per_step = Vec::new();
            s.run(&mut batch as &mut dyn MaterialBatch, &Stepping { steps: 2, ..Default::default() }, |_, _, a| {
                per_step.push(a.reactions.clone());
                Ok(())
            })
            .unwrap();
            let exact = young / (1.0 - nu * nu) * delta / h * w;
            let r = s.reactions();
            assert_eq!(r.iter().map(|r| r.tag.as_str()).collect::<Vec<_>>(), ["bottom", "top", "left"]);
            let (bottom, top, left) = (r[0].force, r[1].force, r[2].force);
            eprintln!("{kind:?} δ = {delta}: top {top:?}, bottom {bottom:?}, left {left:?}, exact {exact}");
            assert!((top[1] - exact).abs() < 1e-10 * exact.abs(), "{kind:?}: {} vs {exact}", top[1]);
            assert!((bottom[1] + exact).abs() < 1e-10 * exact.abs());
            assert!(left[0].abs() < 1e-10 * exact.abs() && top[0].abs() < 1e-10 * exact.abs());
            // Reported at every step: half the force at λ = 1/2.
            assert_eq!(per_step.len(), 2);
            assert!((per_step[0][1].force[1] - 0.5 * exact).abs() < 1e-10 * exact.abs());
        }
    }
}

#[test]
fn modified_newton_reuses_the_first_tangent_and_reaches_the_same_solution() {
    let law = NeoHookean { lambda: 3.0, mu: 1.0 };
    let mesh = rect(ElementKind::Q4, [1.0, 1.0], [5, 5]);
    let loads = Loads {
        dirichlet: vec![
            Dirichlet::components("bottom", Some(0.0), Some(0.0)),
            Dirichlet::components("top", Some(0.05), Some(-0.05)),
        ],
        ..Default::default()
    };
    let solve = |modified: bool| {
        let mut s = Solver::new(mesh.clone(), loads.clone(), None).unwrap();
        let mut batch = Batch::new(vec![law; s.n_points()]);
        let newton = NewtonSettings { modified, max_iterations: 100, residual_rtol: 1e-12, ..Default::default() };
        let st = Stepping { steps: 2, newton, ..Default::default() };
        let steps = s.run(&mut batch as &mut dyn MaterialBatch, &st, |_, _, _| Ok(())).unwrap();
        (s.displacement().to_vec(), steps)
    };
    let (u_full, full) = solve(false);
    let (u_mod, modi) = solve(true);
    for a in &modi {
        assert_eq!(a.newton.tangents, 1, "one tangent per step");
    }
    let its = |v: &[femxdem::fem::AcceptedStep]| v.iter().map(|a| a.newton.iterations).collect::<Vec<_>>();
    eprintln!("iterations per step: full {:?}, modified {:?}", its(&full), its(&modi));
    assert!(its(&modi)[0] > its(&full)[0]);
    let diff = u_full.iter().zip(&u_mod).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(diff < 1e-10, "{diff:e}");
}

fn solve_with_threads(k: usize) -> Vec<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(k).build().unwrap();
    pool.install(|| {
        let mesh = distorted(&rect(ElementKind::T6, [1.0, 1.0], [12, 12]), 1.0 / 24.0, 0.1, 1);
        let loads = Loads {
            dirichlet: vec![Dirichlet::components("bottom", Some(0.0), Some(0.0))],
            pressure: vec![Pressure { tag: "top".into(), p: 0.3, follower: true, ramp: true }],
            body: Some(femxdem::fem::BodyForce::Constant { b: [0.1, -0.2], ramp: false }),
        };
        let mut s = Solver::new(mesh, loads, None).unwrap();
        let mut batch = Batch::new(vec![NeoHookean { lambda: 3.0, mu: 1.0 }; s.n_points()]);
        s.run(&mut batch as &mut dyn MaterialBatch, &Stepping { steps: 2, ..Default::default() }, |_, _, _| Ok(()))
            .unwrap();
        s.displacement().to_vec()
    })
}

#[test]
fn one_and_two_threads_give_bitwise_identical_displacements() {
    let (u1, u2) = (solve_with_threads(1), solve_with_threads(2));
    assert!(u1.iter().any(|v| v.abs() > 1e-3));
    assert!(u1.iter().zip(&u2).all(|(a, b)| a.to_bits() == b.to_bits()), "results differ between 1 and 2 threads");
}

/// A column under its own weight, laterally confined (u_x = 0 on the sides, u_y = 0 at the
/// bottom, linear elastic): u_y = −(ρg/(λ + 2μ)) (H Y − Y²/2), a quadratic field that the
/// quadratic elements reproduce to round-off on an undistorted mesh (where it is in their span);
/// the bottom reaction carries the whole weight.
#[test]
fn a_confined_column_under_its_own_weight_is_exact_with_quadratic_elements() {
    let law = LinearElastic::from_young(100.0, 0.25);
    let (w, h, rho_g) = (0.5, 2.0, 3.0);
    for kind in [ElementKind::T6, ElementKind::Q8, ElementKind::Q9] {
        let mesh = rect(kind, [w, h], [2, 5]);
        let loads = Loads {
            dirichlet: vec![
                Dirichlet::components("bottom", Some(0.0), Some(0.0)),
                Dirichlet::components("left", Some(0.0), None),
                Dirichlet::components("right", Some(0.0), None),
            ],
            body: Some(femxdem::fem::BodyForce::Constant { b: [0.0, -rho_g], ramp: true }),
            ..Default::default()
        };
        let mut s = Solver::new(mesh.clone(), loads, None).unwrap();
        let mut batch = Batch::new(vec![law; s.n_points()]);
        s.run(&mut batch as &mut dyn MaterialBatch, &Stepping::default(), |_, _, _| Ok(())).unwrap();
        let m = law.lambda + 2.0 * law.mu;
        let mut err: f64 = 0.0;
        for (n, x) in mesh.nodes().iter().enumerate() {
            let uy = -rho_g / m * (h * x[1] - 0.5 * x[1] * x[1]);
            err = err.max(s.displacement()[2 * n].abs()).max((s.displacement()[2 * n + 1] - uy).abs());
        }
        let bottom = s.reactions()[0].force;
        eprintln!("{kind:?}: max |u − u_exact| = {err:.1e}, bottom reaction {bottom:?}");
        assert!(err < 1e-13, "{kind:?}: {err:e}");
        assert!((bottom[1] - rho_g * w * h).abs() < 1e-12 && bottom[0].abs() < 1e-12);
    }
}
