//! Newton: quadratic convergence with the analytic laws (a sheared block; a block under a
//! follower pressure on part of its boundary, which needs the load stiffness), and exact
//! homogeneous solutions under all-round pressure (follower and dead).

mod fem_common;
use fem_common::*;
use femxdem::fem::{Dirichlet, ElementKind, Loads, NewtonReport, NewtonSettings, Pressure, Solver, Stepping};
use femxdem::material::{Batch, MaterialBatch, NeoHookean};

const LAW: NeoHookean = NeoHookean { lambda: 3.0, mu: 1.0 };

fn tight() -> NewtonSettings {
    NewtonSettings {
        max_iterations: 15,
        residual_rtol: 1e-15,
        residual_atol: 1e-14,
        increment_rtol: 1e-15,
        modified: false,
        ..NewtonSettings::default()
    }
}

/// Prints the normalised residuals ρ_k = r_k/r_0 and the ratios ρ_{k+1}/ρ_k², and checks
/// them: bounded ratios over the asymptotic range (ρ_k < 0.1 and ρ_{k+1} above round-off), a
/// last contraction r_{k+1}/r_k < 1e-2 there, and a final residual near machine precision.
fn check_quadratic(name: &str, rep: &NewtonReport) {
    let r0 = rep.residuals[0];
    let rho: Vec<f64> = rep.residuals.iter().map(|r| r / r0).collect();
    let ratios: Vec<String> = rho.windows(2).map(|w| format!("{:.2e}", w[1] / (w[0] * w[0]))).collect();
    eprintln!("{name}: r_k/r_0 = {:?}", rho.iter().map(|r| format!("{r:.1e}")).collect::<Vec<_>>());
    eprintln!("{name}: (r_k+1/r_0)/(r_k/r_0)^2 = {ratios:?}");
    let asym: Vec<(f64, f64)> = rho.windows(2).map(|w| (w[0], w[1])).filter(|&(a, b)| a < 0.1 && b > 1e-13).collect();
    assert!(!asym.is_empty(), "{name}: no iteration in the asymptotic range");
    for &(a, b) in &asym {
        assert!(b / (a * a) < 50.0, "{name}: ρ_k+1/ρ_k² = {} (not quadratic)", b / (a * a));
    }
    let &(a, b) = asym.last().unwrap();
    assert!(b / a < 1e-2, "{name}: last contraction {}", b / a);
    assert!(*rho.last().unwrap() < 1e-13, "{name}: final residual {:e}", rho.last().unwrap());
}

fn run_one(mesh: femxdem::fem::Mesh, loads: Loads) -> (Solver, NewtonReport) {
    let mut s = Solver::new(mesh, loads, None).unwrap();
    let mut batch = Batch::new(vec![LAW; s.n_points()]);
    let rep = s.solve_increment(&mut batch as &mut dyn MaterialBatch, 1.0, &tight()).unwrap();
    s.accept(&mut batch, 1.0).unwrap();
    (s, rep)
}

#[test]
fn newton_converges_quadratically_on_a_sheared_block() {
    for kind in [ElementKind::T3, ElementKind::T6, ElementKind::Q4, ElementKind::Q8] {
        let mesh = rect(kind, [1.0, 1.0], [6, 6]);
        let loads = Loads {
            dirichlet: vec![
                Dirichlet::components("bottom", Some(0.0), Some(0.0)),
                Dirichlet::components("top", Some(0.3), Some(-0.15)),
            ],
            ..Default::default()
        };
        let (_, rep) = run_one(mesh, loads);
        check_quadratic(&format!("{kind:?} shear"), &rep);
    }
}

#[test]
fn a_follower_pressure_on_part_of_the_boundary_converges_quadratically() {
    for kind in [ElementKind::T6, ElementKind::Q4, ElementKind::Q9] {
        let mesh = rect(kind, [1.0, 1.0], [6, 6]);
        let loads = Loads {
            dirichlet: vec![Dirichlet::components("bottom", Some(0.0), Some(0.0))],
            pressure: vec![
                Pressure { tag: "top".into(), p: 0.4, follower: true, ramp: true },
                Pressure { tag: "right".into(), p: -0.2, follower: true, ramp: true },
            ],
            ..Default::default()
        };
        let (_, rep) = run_one(mesh, loads);
        check_quadratic(&format!("{kind:?} follower pressure"), &rep);
    }
}

/// `μ(J − 1) + λ ln J = −p J` (follower: σ = −p I) or `μ(α − 1/α) + 2λ ln α / α = −p` (dead:
/// P = −p I), for the stretch α of F = α I.
fn exact_stretch(p: f64, follower: bool) -> f64 {
    let (l, m) = (LAW.lambda, LAW.mu);
    let mut a: f64 = 1.0;
    for _ in 0..100 {
        let (g, dg) = if follower {
            let j = a * a;
            (m * (j - 1.0) + l * j.ln() + p * j, (m * 2.0 * a + l * 2.0 / a + p * 2.0 * a))
        } else {
            (
                m * (a - 1.0 / a) + 2.0 * l * a.ln() / a + p,
                m * (1.0 + 1.0 / (a * a)) + 2.0 * l * (1.0 - a.ln()) / (a * a),
            )
        };
        a -= g / dg;
    }
    a
}

#[test]
fn all_round_pressure_gives_the_exact_homogeneous_solution() {
    for kind in ALL {
        for follower in [true, false] {
            for ramp in [true, false] {
                let p = 0.5;
                let mesh = distorted(&rect(kind, [1.0, 0.7], [3, 3]), 0.1, 0.2, 11);
                // Symmetry planes X = 0 and Y = 0, pressure on the other two sides.
                let loads = Loads {
                    dirichlet: vec![
                        Dirichlet::components("left", Some(0.0), None),
                        Dirichlet::components("bottom", None, Some(0.0)),
                    ],
                    pressure: ["right", "top"]
                        .iter()
                        .map(|t| Pressure { tag: t.to_string(), p, follower, ramp })
                        .collect(),
                    ..Default::default()
                };
                let mut s = Solver::new(mesh.clone(), loads, None).unwrap();
                let mut batch = Batch::new(vec![LAW; s.n_points()]);
                let st = Stepping { steps: 2, newton: tight(), ..Default::default() };
                s.run(&mut batch as &mut dyn MaterialBatch, &st, |_, _, _| Ok(())).unwrap();
                let a = exact_stretch(p, follower);
                let mut err: f64 = 0.0;
                for (n, x) in mesh.nodes().iter().enumerate() {
                    err = err.max((s.displacement()[2 * n] - (a - 1.0) * x[0]).abs());
                    err = err.max((s.displacement()[2 * n + 1] - (a - 1.0) * x[1]).abs());
                }
                eprintln!("{kind:?} follower {follower} ramp {ramp}: α = {a:.15}, max |u − (α−1)X| = {err:.1e}");
                assert!(err < 1e-12, "{kind:?} follower {follower}: {err:e}");
            }
        }
    }
}

/// The increment test does not stand in for a residual far from its tolerance: with an
/// increment tolerance so loose that the first correction passes it, Newton goes on until the
/// residual itself is met.
#[test]
fn the_increment_test_alone_does_not_accept_a_far_residual() {
    let mesh = rect(ElementKind::Q4, [1.0, 1.0], [3, 3]);
    let loads = Loads {
        dirichlet: vec![
            Dirichlet::components("bottom", Some(0.0), Some(0.0)),
            Dirichlet::components("top", Some(0.3), Some(-0.2)),
        ],
        ..Default::default()
    };
    let mut s = Solver::new(mesh, loads, None).unwrap();
    let mut batch = Batch::new(vec![LAW; s.n_points()]);
    let newton = NewtonSettings { increment_rtol: 0.9, residual_rtol: 1e-12, ..tight() };
    let rep = s.solve_increment(&mut batch as &mut dyn MaterialBatch, 1.0, &newton).unwrap();
    let tol = 1e-12 * rep.residuals[0];
    assert!(*rep.residuals.last().unwrap() <= 10.0 * tol, "{:?}", rep.residuals);
    assert!(rep.iterations >= 3, "{rep:?}");
}

/// YADE FEMxDEM's stop: from the second iteration on, Newton ends at the first correction with
/// ‖δu_k‖ ≤ displacement_rtol ‖u_k − u_n‖, whatever the residual, and not before.
#[test]
fn the_displacement_stop_ends_at_the_first_small_correction() {
    use femxdem::fem::Criterion;
    let mesh = rect(ElementKind::Q8, [1.0, 1.0], [4, 4]);
    let loads = Loads {
        dirichlet: vec![
            Dirichlet::components("bottom", Some(0.0), Some(0.0)),
            Dirichlet::components("top", Some(0.3), Some(-0.15)),
        ],
        ..Default::default()
    };
    let mut s = Solver::new(mesh, loads, None).unwrap();
    let mut batch = Batch::new(vec![LAW; s.n_points()]);
    let b = &mut batch as &mut dyn MaterialBatch;
    s.solve_increment(b, 0.5, &tight()).unwrap();
    s.accept(b, 0.5).unwrap();
    let u_n = s.displacement().to_vec();
    let tol = 1e-2;
    let newton = NewtonSettings {
        residual_rtol: 0.0,
        residual_atol: 0.0,
        increment_rtol: 0.0,
        displacement_rtol: tol,
        ..tight()
    };
    let rep = s.solve_increment(b, 1.0, &newton).unwrap();
    assert_eq!(rep.criterion, Criterion::Displacement);
    s.accept(b, 1.0).unwrap();
    let step: f64 = s.displacement().iter().zip(&u_n).map(|(u, c)| (u - c) * (u - c)).sum::<f64>().sqrt();
    let k = rep.iterations;
    assert!(k >= 2 && rep.increments[k - 1] <= tol * step, "{:?} against {step}", rep.increments);
    // The iteration before did not meet it: compared with the step's displacement then, which
    // differs from the last by the last correction.
    assert!(rep.increments[k - 2] > tol * (step - rep.increments[k - 1]), "{:?}", rep.increments);
    assert!(rep.residuals[k] > 0.0);
}
