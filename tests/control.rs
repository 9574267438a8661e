//! Cell control (stress servo, mixed control) and numerical stability on hard cases.

mod common;
use common::*;
use femxdem::dem::equilibrium::{equilibrate, Equilibrium};
use femxdem::dem::measure::measure;
use femxdem::dem::prepare::time_step;
use femxdem::dem::{Comp, Control};
use femxdem::math::Mat2;

/// The isotropic servo takes a dense sample from σ0 to 2σ0 and holds it there to the
/// equilibrium criterion.
#[test]
fn stress_servo_reaches_a_new_isotropic_target() {
    let mut sim = dense(200, 4);
    let t_ref = (sim.particles.mean_mass() / 1.0f64).sqrt();
    let mut c = Control::hold(sim.cell.f);
    c.comps = [Comp::Stress(-2.0), Comp::Strain, Comp::Strain, Comp::Stress(-2.0)];
    c.gain = femxdem::io::scene::PrepSpec::default().servo_gain;
    c.max_rate = 1e-2 / t_ref;
    sim.set_control(c);
    let eq = Equilibrium { unbalanced: 1e-4, stress: 1e-3, check_every: 200, max_steps: 2_000_000 };
    equilibrate(&mut sim, &mut femxdem::dem::Workspace::default(), &eq, 1.0, &mut |_| {}).unwrap();
    let m = measure(&sim);
    assert!((m.sigma[(0, 0)] + 2.0).abs() <= 1e-3 && (m.sigma[(1, 1)] + 2.0).abs() <= 1e-3, "{}", m.sigma);
    assert!(m.unbalanced <= 1e-4);
}

/// Mixed control: F22 compressed at I = 1e-3 while the servo (the loading default, PI with
/// β = 0.03) holds σxx = −σ0 (drained biaxial): checked at every step after the start-up, σxx
/// stays within 5% of −σ0 (1% on average; measured 3.3% and 0.4%) while σyy grows and the
/// sample dilates.
#[test]
fn mixed_control_holds_the_lateral_stress() {
    let mut ws = femxdem::dem::Workspace::default();
    let mut sim = dense(400, 4);
    let t_ref = (sim.particles.mean_mass() / 1.0f64).sqrt();
    let mut c = Control::hold(sim.cell.f);
    c.comps = [Comp::Stress(-1.0), Comp::Strain, Comp::Strain, Comp::Strain];
    c.g0 = Mat2::new(0.0, 0.0, 0.0, -0.1);
    let rate = 1e-3 / t_ref;
    c.alpha_rate = rate / 0.1;
    c.gain = femxdem::io::scene::LoadingSpec::default().servo_gain;
    c.max_rate = 10.0 * rate;
    sim.set_control(c);
    let (mut worst, mut sum, mut count) = (0.0f64, 0.0, 0.0);
    for k in 0..60_000 {
        sim.step(&mut ws).unwrap();
        // Every step: a servo that chatters at period 2 must not hide behind the sampling.
        if k > 5000 {
            let e = (sim.stress[(0, 0)] + 1.0).abs();
            worst = worst.max(e);
            sum += e;
            count += 1.0;
        }
    }
    let m = measure(&sim);
    eprintln!(
        "drained: |sxx + 1| worst {worst:.4}, mean {:.4}; final syy = {:.3}, F11 = {:.4}",
        sum / count,
        m.sigma[(1, 1)],
        m.f[(0, 0)]
    );
    assert!(worst < 0.05 && sum / count < 0.01, "worst {worst} mean {}", sum / count);
    assert!(m.sigma[(1, 1)] < -1.5, "the axial stress must grow: {}", m.sigma);
    assert!(m.f[(0, 0)] > 1.0, "dense samples dilate");
}

/// The default time-step factor keeps a dense, damped, frictional assembly stable under
/// loading (the two-disc bound that scenes are checked against is conservative for dense
/// assemblies: c = 0.5 is still stable here at ζ = 0.7); c = 0.7 blows up, and that surfaces as a typed
/// non-finite-state error naming the step, not a panic.
#[test]
fn default_step_is_stable_and_an_unstable_one_is_reported() {
    let mut ws = femxdem::dem::Workspace::default();
    let base = dense(200, 6);
    let mut ok = base.clone();
    let mut c = Control::hold(ok.cell.f);
    c.g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    c.alpha_rate = 0.02;
    ok.set_control(c);
    for _ in 0..50_000 {
        ok.step(&mut ws).unwrap();
    }
    assert!(measure(&ok).kinetic < 1.0);
    let mut bad = base.clone();
    bad.dt = time_step(&bad.particles, &bad.law, 0.7);
    let mut err = None;
    for _ in 0..100_000 {
        if let Err(e) = bad.step(&mut ws) {
            err = Some(e);
            break;
        }
    }
    let e = err.expect("c = 0.7 at zeta = 0.7 must blow up");
    // Typed: a blow-up is a recoverable runtime failure (an FE² step would be cut back).
    assert!(matches!(e, femxdem::Error::NonFinite(_)) && e.is_recoverable() && e.exit_code() == 1, "{e}");
    assert!(e.to_string().contains("step"), "{e}");
}

/// Preparation servos the shear stress to zero through F12 = F21 (a pure shear of the cell, no
/// rotation): a prepared periodic packing starts isotropic, |σxy|, |σyx| within the stress
/// tolerance of the equilibrium criterion, as every FE² Gauss point must. (Before the shear
/// servo, 400-disc packings kept |σxy| up to 0.07 σ0.)
#[test]
fn prepared_periodic_packings_are_isotropic() {
    for seed in [1, 2] {
        let mut r = femxdem::io::scene::loose_recipe(200, seed);
        r.equilibrium.unbalanced = 1e-4;
        r.equilibrium.stress = 1e-3;
        let (sim, _) = femxdem::dem::prepare::prepare(&r, &femxdem::progress::Silent).unwrap();
        let s = sim.stress;
        eprintln!("seed {seed}: sxy {:.2e} syx {:.2e}, h0 = {}", s[(0, 1)], s[(1, 0)], sim.cell.h0);
        assert!(s[(0, 1)].abs() <= 1e-3 && s[(1, 0)].abs() <= 1e-3, "seed {seed}: {s}");
        assert!((s[(0, 0)] + 1.0).abs() <= 1e-3 && (s[(1, 1)] + 1.0).abs() <= 1e-3, "seed {seed}: {s}");
        let h = sim.cell.h0;
        assert!((h[(0, 1)] - h[(1, 0)]).abs() <= 1e-12 * h[(0, 0)], "the cell turned: {h}");
    }
}

/// `Simulation::steps` (each corrector fused with the next predictor) is `step` called n times,
/// bit for bit: the whole state, serialized, on a drained biaxial (servo refreshes from the
/// corrected state every few steps, neighbour rebuilds) in a periodic cell and in a wall box,
/// and on steps_to's own α schedule.
#[test]
fn fused_steps_are_single_steps_bit_for_bit() {
    for (name, base) in [("periodic", dense(300, 6)), ("walls", dense_walls(200, 6))] {
        let t_ref = (base.particles.mean_mass() / 1.0f64).sqrt();
        let mut c = Control::hold(base.cell.f);
        c.comps = [Comp::Stress(-1.0), Comp::Strain, Comp::Strain, Comp::Strain];
        c.g0 = Mat2::new(0.0, 0.0, 0.0, -0.1);
        c.alpha_rate = 1e-2 / t_ref / 0.1;
        c.gain = femxdem::io::scene::LoadingSpec::default().servo_gain;
        c.max_rate = 1e-1 / t_ref;
        let mut a = base.clone();
        a.set_control(c);
        let mut b = a.clone();
        let (mut wa, mut wb) = (femxdem::dem::Workspace::default(), femxdem::dem::Workspace::default());
        let builds = a.nlist.builds;
        for n in [1, 2, 7, 500, 3000] {
            for _ in 0..n {
                a.step(&mut wa).unwrap();
            }
            b.steps(&mut wb, n).unwrap();
            let bytes = |s: &femxdem::dem::Simulation| bincode::serialize(s).unwrap();
            assert!(bytes(&a) == bytes(&b), "{name}: after {n} more steps");
        }
        assert!(a.nlist.builds > builds + 2, "{name}: the run rebuilt the list ({} builds)", a.nlist.builds - builds);
        // The α schedule of a path step: steps_to against step_to.
        let to = |k: u64| 0.5 + k as f64 * 1e-4;
        for k in 1..=400 {
            a.step_to(&mut wa, to(k)).unwrap();
        }
        b.steps_to(&mut wb, 400, to).unwrap();
        assert!(bincode::serialize(&a).unwrap() == bincode::serialize(&b).unwrap(), "{name}: steps_to");
    }
}
