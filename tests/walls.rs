//! Rigid-wall REVs (WLC): wall stress against Love stress, containment, wall friction.

mod common;
use common::*;
use femxdem::dem::equilibrium::{equilibrate, Equilibrium};
use femxdem::dem::measure::measure;
use femxdem::dem::{Boundary, Control};
use femxdem::math::Mat2;

fn load(sim: &mut femxdem::dem::Simulation, g0: Mat2, steps: u64) {
    let mut ws = femxdem::dem::Workspace::default();
    let mut c = Control::hold(sim.cell.f);
    c.g0 = g0;
    c.alpha_rate = 0.02;
    sim.set_control(c);
    for _ in 0..steps {
        sim.step(&mut ws).unwrap();
    }
    c = Control::hold(sim.cell.f);
    sim.set_control(c);
}

/// At equilibrium the stress from the wall forces, (1/S)Σ f⊗x_c, equals Love's
/// (1/S)[Σ f⊗l + Σ_walls f⊗(x_c − x_i)], to the unbalanced-force level.
#[test]
fn wall_stress_equals_love_stress_at_equilibrium() {
    for mu_w in [0.0, 0.3] {
        let mut sim = dense_walls(300, 3);
        sim.boundary = Boundary::Walls { mu: mu_w };
        load(&mut sim, Mat2::new(0.1, 0.0, 0.0, -0.1), 20_000);
        let eq = Equilibrium { unbalanced: 1e-5, stress: 1.0, check_every: 200, max_steps: 3_000_000 };
        equilibrate(&mut sim, &mut femxdem::dem::Workspace::default(), &eq, 1.0, &mut |_| {}).unwrap();
        let m = measure(&sim);
        let w = m.wall_stress.unwrap();
        let err = (w - m.sigma).norm() / m.sigma.norm();
        eprintln!(
            "walls mu_w = {mu_w}: |wall - Love|/|Love| = {err:.2e} at unbalanced {:.1e}; sigma = {}",
            m.unbalanced, m.sigma
        );
        assert!(err < 1e-3, "{err}");
        assert!(m.sigma[(1, 1)] < m.sigma[(0, 0)], "y is the compressed axis");
    }
}

/// The walls follow any F, sheared included: no disc leaves the box along a simple shear.
#[test]
fn discs_stay_inside_a_sheared_box() {
    let mut sim = dense_walls(200, 5);
    load(&mut sim, Mat2::new(0.0, 0.3, 0.0, 0.0), 20_000);
    // Wall boxes integrate lab positions; u = H⁻¹x are the box-reduced ones.
    let hinv = sim.cell.h().try_inverse().unwrap();
    for x in &sim.particles.s {
        let u = hinv * x;
        assert!(u.x > -0.01 && u.x < 1.01 && u.y > -0.01 && u.y < 1.01, "{u:?}");
    }
    assert!(sim.cell.f[(0, 1)] > 0.1, "{}", sim.cell.f);
    assert!(measure(&sim).wall_stress.unwrap().norm() > 0.0);
}
