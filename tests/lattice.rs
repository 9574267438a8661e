//! The triangular lattice: exact elastic moduli, tangential springs and pre-stress included.
//!
//! Equal discs (radius R) on a triangular lattice of spacing a < 2R carry f0 = kn(2R − a) in each
//! of the three bond directions n_b (0°, 60°, 120°; t_b = perp(n_b)); S0 = (√3/2)a² per disc.
//! Every disc is a centre of inversion, so a homogeneous strain ε is followed affinely and,
//! for symmetric ε, the spring torques cancel (Σ_b t_b·ε n_b = 0): the discs do not spin.
//! To first order, with σ = −(1/S) Σ (fn n + ft t) ⊗ l, |l| = a(1 + n·εn),
//! n' = n + (t·εn) t, fn = f0 − kn a n·εn and ft = −kt a t·εn:
//!
//! Δσ = (3/2)(a f0/S0) tr ε I − (a f0/S0) Σ_b [n⊗εn + (t·εn) t⊗n]
//!      + (a²/S0) Σ_b [kn (n·εn) n⊗n + kt (t·εn) t⊗n].
//!
//! Without pre-stress the last sum is isotropic with λ = (√3/4)(kn − kt) and
//! μ = (√3/4)(kn + kt) (Σ n⁴ terms give 3/8(δδ+δδ+δδ)).

mod common;
use common::*;
use femxdem::math::Mat2;

#[test]
fn unstressed_lattice_moduli_are_the_closed_forms() {
    let (kn, kt) = (1000.0, 400.0);
    let lam = 3f64.sqrt() / 4.0 * (kn - kt);
    let mu = 3f64.sqrt() / 4.0 * (kn + kt);
    let ex = Mat2::new(1.0, 0.0, 0.0, 0.0);
    let d = exact_increment(&ex, kn, kt, 1.0, 0.0);
    assert!((d[(0, 0)] - (lam + 2.0 * mu)).abs() < 1e-12 && (d[(1, 1)] - lam).abs() < 1e-12);
    let g = Mat2::new(0.0, 0.5, 0.5, 0.0);
    let d = exact_increment(&g, kn, kt, 1.0, 0.0);
    assert!((d[(0, 1)] - mu).abs() < 1e-12 && (d[(1, 0)] - mu).abs() < 1e-12, "{d}");
}

/// The DEM (neighbour search, Gear, incremental springs, Love stress) against the exact lattice
/// response, to 1e-6 relative, for three strain directions and two stiffness ratios.
#[test]
fn lattice_stress_after_a_small_strain_matches_the_exact_moduli() {
    let mut ws = femxdem::dem::Workspace::default();
    let (r, a) = (0.5, 0.999);
    for kt_ratio in [1.0, 0.5] {
        for e in [Mat2::new(1.0, 0.0, 0.0, 0.0), Mat2::new(0.0, 1.0, 1.0, 0.0), Mat2::new(1.0, 0.3, 0.3, -0.5)] {
            let eps = e * 1e-7;
            let mut l = law(1000.0, 0.7, 0.5, true);
            l.kt = kt_ratio * l.kn;
            let mut sim = triangular(6, 6, a, r, l, 0.05);
            sim.step(&mut ws).unwrap();
            let sigma0 = sim.stress;
            let steps = 200u32;
            let mut c = femxdem::dem::Control::hold(sim.cell.f);
            c.g0 = eps;
            c.alpha_rate = 1.0 / (steps as f64 * sim.dt);
            sim.set_control(c);
            for k in 1..=steps {
                sim.step_to(&mut ws, k as f64 / steps as f64).unwrap();
            }
            sim.control.alpha_rate = 0.0;
            sim.refresh_rates();
            sim.step_to(&mut ws, 1.0).unwrap();
            let got = sim.stress - sigma0;
            let f0 = l.kn * (2.0 * r - a);
            let want = exact_increment(&eps, l.kn, l.kt, a, f0);
            let err = (got - want).norm() / want.norm();
            eprintln!("kt/kn {kt_ratio}, strain {:?}: relative error {err:.2e}", femxdem::math::flat(&e));
            assert!(err < 1e-6, "got {got} want {want}");
        }
    }
}
