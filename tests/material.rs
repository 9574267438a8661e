//! The Material interface: analytic laws against closed forms, the acoustic tensor, and the
//! REV material's tangent and commit/rollback semantics.

mod common;
use common::*;
use femxdem::material::{acoustic_tensor, det_q, fd_tangent, min_det_q, Material, NeoHookean, Par, Want};
use femxdem::math::{idx4, Mat2, Tensor4, Vec2};
use femxdem::rev::material::{RevMaterial, RevSettings};
use femxdem::rev::tangent::Scheme;
use std::sync::Arc;

fn max_diff(a: &Tensor4, b: &Tensor4) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn neo_hookean_fd_tangent_converges_at_first_order() {
    let m = NeoHookean { lambda: 2.0, mu: 1.0 };
    let f = Mat2::new(1.1, 0.2, -0.1, 0.9);
    let exact = m.tangent(&f);
    let e1 = max_diff(&fd_tangent(&|x| m.stress(x), &f, 1e-3), &exact);
    let e2 = max_diff(&fd_tangent(&|x| m.stress(x), &f, 1e-4), &exact);
    eprintln!("neo-Hookean FD tangent error: {e1:.3e} (eps 1e-3), {e2:.3e} (eps 1e-4)");
    assert!(e1 < 1e-2 && (e1 / e2 - 10.0).abs() < 1.0, "{e1} {e2}");
}

/// At F = I the neo-Hookean law is isotropic linear elasticity: Q = μ I + (λ + μ) N⊗N, so
/// det Q = μ(λ + 2μ) for every N.
#[test]
fn isotropic_det_q_is_mu_lambda_plus_2mu_for_every_direction() {
    let (lambda, mu) = (2.0, 1.5);
    let b = NeoHookean { lambda, mu }.tangent(&Mat2::identity());
    for k in 0..36 {
        let th = k as f64 * 5f64.to_radians();
        assert!((det_q(&b, th) - mu * (lambda + 2.0 * mu)).abs() < 1e-12);
    }
    let (dmin, _) = min_det_q(&b);
    assert!((dmin - mu * (lambda + 2.0 * mu)).abs() < 1e-12);
}

/// Neo-Hookean at a finite F: with a = F⁻ᵀN, the terms of B contract to
/// (μ − λ ln J) a⊗a and λ a⊗a, so Q = μ I + (μ + λ(1 − ln J)) a⊗a and
/// det Q = μ² + μ(μ + λ(1 − ln J))|a|².
#[test]
fn neo_hookean_det_q_matches_its_closed_form() {
    let m = NeoHookean { lambda: 3.0, mu: 1.0 };
    let f = Mat2::new(1.3, 0.4, 0.1, 0.7);
    let b = m.tangent(&f);
    let fi = f.try_inverse().unwrap();
    let lnj = f.determinant().ln();
    for k in 0..24 {
        let th = k as f64 * 7.5f64.to_radians();
        let n = Vec2::new(th.cos(), th.sin());
        let a = fi.transpose() * n;
        let closed = m.mu * m.mu + m.mu * (m.mu + m.lambda * (1.0 - lnj)) * a.norm_squared();
        assert!((acoustic_tensor(&b, n).determinant() - closed).abs() < 1e-12 * closed.abs());
    }
}

/// A strain-softening isotropic law, B = λ δ_iJ δ_kL + μ(α)(δ_ik δ_JL + δ_iL δ_Jk) with
/// μ(α) = μ0(1 − α) and λ = −μ0: det Q = μ(λ + 2μ) = μ0(1 − α)·μ0(1 − 2α) first vanishes at
/// α = 1/2 (loss of ellipticity through λ + 2μ = 0); bisection on min det Q finds it.
#[test]
fn softening_law_onset_is_found() {
    let (mu0, lambda) = (1.0, -1.0);
    let b_at = |alpha: f64| {
        let mu = mu0 * (1.0 - alpha);
        let mut b = [0.0; 16];
        let d = |a: usize, c: usize| if a == c { 1.0 } else { 0.0 };
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    for l in 0..2 {
                        b[idx4(i, j, k, l)] = lambda * d(i, j) * d(k, l) + mu * (d(i, k) * d(j, l) + d(i, l) * d(j, k));
                    }
                }
            }
        }
        b
    };
    let (mut lo, mut hi) = (0.0, 0.9);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if min_det_q(&b_at(mid)).0 > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    assert!((lo - 0.5).abs() < 1e-9, "onset {lo}");
}

/// The REV's finite-difference tangent of a pre-compressed triangular lattice against the exact
/// lattice response: dP = tr(dF)σ0 + Δσ(sym dF) − σ0 dFᵀ (σ0 isotropic, so the rotation of the
/// pre-stress vanishes). Δ^{12} and Δ^{21} each excite the undamped in-phase spin mode of the
/// lattice (nothing couples it to the normal dashpots), in opposite senses, so their sum is
/// compared: it is the response to the symmetric perturbation.
#[test]
fn rev_tangent_of_the_lattice_matches_the_exact_moduli() {
    let mut ws = femxdem::dem::Workspace::default();
    let (r, a) = (0.5, 0.999);
    let l = law(1000.0, 0.7, 0.5, true);
    let mut sim = triangular(6, 6, a, r, l, 0.05);
    sim.step(&mut ws).unwrap();
    let sigma0 = sim.stress;
    let mut settings = RevSettings::default();
    settings.tangent.eps = 1e-7;
    settings.equilibrium.unbalanced = 1e-3;
    settings.tangent.unbalanced = 1e-3;
    settings.equilibrium.check_every = 50;
    let mut m = RevMaterial::new(sim, Arc::new(settings));
    let (_, b) = {
        let r = m.evaluate(&Mat2::identity(), Want::StressAndTangent, &mut ws, Par::Serial).unwrap();
        (r.p, r.b.unwrap())
    };
    let f0 = l.kn * (2.0 * r - a);
    let dp_exact = |df: &Mat2| {
        let sym = (df + df.transpose()) * 0.5;
        sigma0 * df.trace() + exact_increment(&sym, l.kn, l.kt, a, f0) - sigma0 * df.transpose()
    };
    let col = |k: usize, l: usize| {
        Mat2::new(b[idx4(0, 0, k, l)], b[idx4(0, 1, k, l)], b[idx4(1, 0, k, l)], b[idx4(1, 1, k, l)])
    };
    let unit = |k: usize, l: usize| {
        let mut d = Mat2::zeros();
        d[(k, l)] = 1.0;
        d
    };
    for (got, want, what) in [
        (col(0, 0), dp_exact(&unit(0, 0)), "B..11"),
        (col(1, 1), dp_exact(&unit(1, 1)), "B..22"),
        (col(0, 1) + col(1, 0), dp_exact(&(unit(0, 1) + unit(1, 0))), "B..12 + B..21"),
    ] {
        let err = (got - want).norm() / want.norm();
        eprintln!("lattice tangent {what}: relative error {err:.2e}");
        assert!(err < 1e-5, "{what}: got {got} want {want}");
    }
}

/// evaluate() always starts from the committed state: the same F gives the same numbers, a
/// rollback forgets the trial, a commit makes it the history.
#[test]
fn rev_material_commit_and_rollback() {
    fn assert_send_sync<T: Send + Sync + Clone>() {}
    assert_send_sync::<RevMaterial>();
    let sim = dense(100, 2);
    let mut s = RevSettings::default();
    s.tangent.scheme = Scheme::Forward;
    s.tangent.eps = 1e-4;
    let mut m = RevMaterial::new(sim, Arc::new(s));
    let mut ws = femxdem::dem::Workspace::default();
    let f1 = Mat2::new(1.002, 0.0, 0.0, 0.998);
    let (p1, b1) = {
        let r = m.evaluate(&f1, Want::StressAndTangent, &mut ws, Par::Serial).unwrap();
        (r.p, r.b.unwrap())
    };
    let (p1b, b1b) = {
        let r = m.evaluate(&f1, Want::StressAndTangent, &mut ws, Par::Serial).unwrap();
        (r.p, r.b.unwrap())
    };
    assert_eq!((p1, b1), (p1b, b1b), "same F from the same committed state");
    m.rollback();
    assert_eq!(m.f(), Mat2::identity());
    let (p1c, _) = {
        let r = m.evaluate(&f1, Want::StressAndTangent, &mut ws, Par::Serial).unwrap();
        (r.p, r.b.unwrap())
    };
    assert_eq!(p1, p1c);
    m.commit();
    assert_eq!(m.f(), f1);
    assert!(b1.iter().all(|x| x.is_finite()) && b1[idx4(0, 0, 0, 0)] > 0.0 && b1[idx4(1, 1, 1, 1)] > 0.0);
    // P at the committed state (zero increment) matches the trial stress that was committed.
    let (p2, _) = {
        let r = m.evaluate(&f1, Want::StressAndTangent, &mut ws, Par::Serial).unwrap();
        (r.p, r.b.unwrap())
    };
    assert!((p2 - p1).norm() < 0.05 * p1.norm(), "{p2} vs {p1}");
    assert!(
        m.evaluate(&Mat2::new(1.0, 0.0, 0.0, -1.0), Want::Stress, &mut ws, Par::Serial).is_err(),
        "det F < 0 is refused"
    );
}

/// YADE FEMxDEM's step rule: an increment from the committed F_c to F runs
/// max(⌊1e5 · max|(F − F_c) F_c⁻¹|⌋, 2) DEM steps, the same numbers as that many fixed steps.
#[test]
fn strain_steps_protocol_runs_yades_step_count() {
    use femxdem::rev::material::Protocol;
    let sim = dense(100, 2);
    let mut ws = femxdem::dem::Workspace::default();
    let with = |protocol| {
        let s = RevSettings { protocol, ..RevSettings::default() };
        RevMaterial::new(sim.clone(), Arc::new(s))
    };
    let rule = Protocol::StrainSteps { per_unit_strain: 1e5, min: 2 };
    let mut m = with(rule);
    let s0 = m.state().step;
    let f1 = Mat2::new(1.002, 0.0, 0.0, 0.998);
    let p1 = m.evaluate(&f1, Want::Stress, &mut ws, Par::Serial).unwrap().p;
    m.commit();
    assert_eq!(m.state().step - s0, 200, "max|ΔL| = 2e-3");
    let mut fixed = with(Protocol::FixedSteps { steps: 200 });
    assert_eq!(fixed.evaluate(&f1, Want::Stress, &mut ws, Par::Serial).unwrap().p, p1);
    // The second increment is measured on the committed configuration: ΔL = ΔF F_c⁻¹.
    let dl = Mat2::new(0.0, 0.00155, 0.0, -0.0004);
    let f2 = f1 + dl * f1;
    assert_eq!(rule.steps_for(&f1, &f2), Some(155));
    m.evaluate(&f2, Want::Stress, &mut ws, Par::Serial).unwrap();
    m.commit();
    assert_eq!(m.state().step - s0, 355);
    // A tiny increment takes YADE's minimum.
    let f3 = f2 + Mat2::new(1e-9, 0.0, 0.0, 0.0);
    assert_eq!(rule.steps_for(&f2, &f3), Some(2));
    m.evaluate(&f3, Want::Stress, &mut ws, Par::Serial).unwrap();
    m.commit();
    assert_eq!(m.state().step - s0, 357);
}
