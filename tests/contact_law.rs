//! The pair law against exact results: two-disc normal impact (restitution and duration of
//! the damped oscillator) and Coulomb saturation.

mod common;
use common::*;
use femxdem::dem::contact::pair_force;
use femxdem::math::Vec2;

/// Two equal discs (R = 0.5, m = π/4) collide head-on at relative speed v0; returns the
/// restitution coefficient and the contact duration (from the overlap sign changes,
/// interpolated linearly between steps).
fn impact(zeta: f64, clip: bool) -> (f64, f64, f64) {
    let mut ws = femxdem::dem::Workspace::default();
    let kn = 1000.0;
    let m = std::f64::consts::PI * 0.25;
    let meff = m / 2.0;
    let w0 = (kn / meff).sqrt();
    let dt = 0.002 * (m / kn).sqrt();
    let v0 = 0.1;
    let x = [Vec2::new(9.0, 10.0), Vec2::new(10.02, 10.0)];
    let v = [Vec2::new(0.5 * v0, 0.0), Vec2::new(-0.5 * v0, 0.0)];
    let mut sim = discs(vec![0.5, 0.5], &x, &v, 20.0, law(kn, zeta, 0.5, clip), dt);
    let gap = |s: &femxdem::dem::Simulation| (lab(s, 1).0 - lab(s, 0).0).norm() - 1.0;
    let (mut t_in, mut t_out) = (None, None);
    let mut g_prev = gap(&sim);
    let mut t_prev = 0.0;
    for _ in 0..200_000 {
        sim.step(&mut ws).unwrap();
        let g = gap(&sim);
        if g_prev > 0.0 && g <= 0.0 && t_in.is_none() {
            t_in = Some(t_prev + (sim.time - t_prev) * g_prev / (g_prev - g));
        }
        if g_prev <= 0.0 && g > 0.0 && t_in.is_some() {
            t_out = Some(t_prev + (sim.time - t_prev) * (-g_prev) / (g - g_prev));
            break;
        }
        g_prev = g;
        t_prev = sim.time;
    }
    for _ in 0..10 {
        sim.step(&mut ws).unwrap();
    }
    let vrel = (lab(&sim, 1).1 - lab(&sim, 0).1).x;
    let e = vrel / v0;
    (e, t_out.expect("discs separate") - t_in.expect("discs touch"), w0)
}

#[test]
fn restitution_and_duration_match_the_damped_oscillator_without_clipping() {
    for zeta in [0.0, 0.1, 0.5, 0.9] {
        let (e, tc, w0) = impact(zeta, false);
        let wd = w0 * (1.0f64 - zeta * zeta).sqrt();
        let e_exact = (-zeta * std::f64::consts::PI / (1.0f64 - zeta * zeta).sqrt()).exp();
        let tc_exact = std::f64::consts::PI / wd;
        eprintln!("zeta {zeta}: e = {e:.6} (exact {e_exact:.6}), tc = {tc:.6} (exact {tc_exact:.6})");
        assert!((e - e_exact).abs() <= 0.01 * e_exact, "zeta {zeta}: e = {e}, exact {e_exact}");
        assert!((tc - tc_exact).abs() <= 0.01 * tc_exact, "zeta {zeta}: tc = {tc}, exact {tc_exact}");
    }
}

/// With the tensile force clipped, the discs leave each other when kn·δ + cn·δ̇ first
/// vanishes (time t*); from then on they fly apart freely. With δ(t) = (v0/ωd) e^{−ζω0t}
/// sin(ωd t): e = −δ̇(t*)/v0 and the overlap lasts t* + δ(t*)/|δ̇(t*)|.
#[test]
fn restitution_and_duration_match_the_clipped_oscillator() {
    for zeta in [0.0, 0.1, 0.5, 0.9] {
        let (e, tc, w0) = impact(zeta, true);
        let v0 = 1.0;
        let wd = w0 * (1.0f64 - zeta * zeta).sqrt();
        let delta = |t: f64| v0 / wd * (-zeta * w0 * t).exp() * (wd * t).sin();
        let ddelta = |t: f64| v0 * (-zeta * w0 * t).exp() * ((wd * t).cos() - zeta * w0 / wd * (wd * t).sin());
        let force = |t: f64| w0 * w0 * delta(t) + 2.0 * zeta * w0 * ddelta(t);
        // First zero of the force in (0, π/ωd].
        let (mut lo, mut hi) = (1e-9, std::f64::consts::PI / wd);
        if zeta == 0.0 {
            lo = hi;
        } else {
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if force(mid) > 0.0 {
                    lo = mid
                } else {
                    hi = mid
                }
            }
        }
        let ts = lo;
        let e_exact = -ddelta(ts) / v0;
        let tc_exact = ts + delta(ts).max(0.0) / ddelta(ts).abs();
        eprintln!("zeta {zeta}: e = {e:.6} (exact {e_exact:.6}), tc = {tc:.6} (exact {tc_exact:.6})");
        assert!((e - e_exact).abs() <= 0.01 * e_exact, "zeta {zeta}: e = {e}, exact {e_exact}");
        assert!((tc - tc_exact).abs() <= 0.01 * tc_exact, "zeta {zeta}: tc = {tc}, exact {tc_exact}");
    }
}

#[test]
fn coulomb_elastic_below_the_limit_then_saturated() {
    let l = law(1000.0, 0.0, 0.5, true);
    let (delta, dt, vt) = (1e-3, 1e-3, 0.01);
    let fnorm = l.kn * delta;
    let mut ft = 0.0;
    let mut reached = false;
    for k in 1..=200 {
        let f = pair_force::<true>(&l, delta, 0.0, vt, 0.0, ft, dt);
        ft = f.ft;
        let elastic = -l.kt * vt * dt * k as f64;
        if elastic.abs() < l.mu * fnorm {
            assert!((ft - elastic).abs() <= 1e-12 * elastic.abs(), "step {k}: ft {ft} vs elastic {elastic}");
        } else {
            reached = true;
            assert_eq!(ft.abs(), l.mu * fnorm, "step {k}: saturated at |ft| = mu fn");
        }
    }
    assert!(reached, "the test must reach the Coulomb limit");
    // Reversing the slip unloads elastically from the slip surface.
    let f = pair_force::<true>(&l, delta, 0.0, -vt, 0.0, ft, dt);
    assert!((f.ft - (ft + l.kt * vt * dt)).abs() < 1e-12);
}

/// A sliding disc pair in the full step loop: the spring never exceeds μ·fn and saturates.
#[test]
fn coulomb_holds_in_the_step_loop() {
    let mut ws = femxdem::dem::Workspace::default();
    let kn = 1000.0;
    let m = std::f64::consts::PI * 0.25;
    let dt = 0.02 * (m / kn).sqrt();
    // Overlapping pair sheared tangentially, pressed together by opposite normal velocity.
    let x = [Vec2::new(9.5, 10.0), Vec2::new(10.499, 10.0)];
    let v = [Vec2::new(0.0, -0.05), Vec2::new(0.0, 0.05)];
    let mut sim = discs(vec![0.5, 0.5], &x, &v, 20.0, law(kn, 0.5, 0.5, true), dt);
    let mut saturated = 0;
    for _ in 0..400 {
        sim.step(&mut ws).unwrap();
        for p in &sim.nlist.pairs {
            assert!(p.ft.abs() <= 0.5 * p.fnorm * (1.0 + 1e-12), "|ft| {} > mu fn {}", p.ft.abs(), 0.5 * p.fnorm);
            if p.fnorm > 0.0 && p.ft.abs() >= 0.5 * p.fnorm * (1.0 - 1e-12) {
                saturated += 1;
            }
        }
    }
    assert!(saturated > 0, "the pair must slide");
}

/// A tensile dashpot force: clipped, fn = 0 and no friction; unclipped, fn < 0 and the Coulomb
/// bound is μ·|fn| (YADE's CundallStrackVisco convention, for the cross-validation).
#[test]
fn tension_clipping_and_its_coulomb_bound() {
    let l = law(1000.0, 0.5, 0.5, true);
    let (delta, vn, cn, dt) = (1e-4, 1.0, 0.5, 1e-3);
    let fn_free = l.kn * delta - cn * vn;
    assert!(fn_free < 0.0, "the case must be tensile");
    let clipped = pair_force::<true>(&l, delta, vn, 10.0, cn, 0.0, dt);
    assert_eq!((clipped.fnorm, clipped.ft), (0.0, 0.0));
    let free = pair_force::<false>(&l, delta, vn, 10.0, cn, 0.0, dt);
    assert_eq!(free.fnorm, fn_free);
    assert!((free.ft.abs() - 0.5 * fn_free.abs()).abs() < 1e-15, "ft {} vs mu|fn| {}", free.ft, 0.5 * fn_free.abs());
    let small = pair_force::<false>(&l, delta, vn, 1e-3, cn, 0.0, dt);
    assert!((small.ft + l.kt * 1e-3 * dt).abs() < 1e-15, "below the bound the spring is elastic");
}

/// The torque of a sheared pair: arm r (default) or r − δ/2 (YADE's, "contact_point"); both discs
/// feel the same tangential force, so τ_i − τ_j = −(r_i − r_j)·ft either way.
#[test]
fn torque_arm_radius_or_contact_point() {
    let mut ws = femxdem::dem::Workspace::default();
    use femxdem::dem::contact::TorqueArm;
    let (ri, rj) = (0.5, 0.3);
    let overlap = 0.004;
    let x = [Vec2::new(9.5, 10.0), Vec2::new(9.5 + ri + rj - overlap, 10.0)];
    let v = [Vec2::new(0.0, -0.05), Vec2::new(0.0, 0.05)];
    for arm in [TorqueArm::Radius, TorqueArm::ContactPoint] {
        let mut l = law(1000.0, 0.0, 0.5, true);
        l.torque_arm = arm;
        let mut sim = discs(vec![ri, rj], &x, &v, 20.0, l, 1e-4);
        sim.step(&mut ws).unwrap();
        let ft = sim.nlist.pairs[0].ft;
        assert!(ft.abs() > 0.0, "the pair must carry a tangential force");
        let (ti, tj) = (sim.net.torque[0], sim.net.torque[1]);
        assert!((ti - tj + (ri - rj) * ft).abs() < 1e-12 * ft.abs());
        let delta = 2.0 * (ri + ti / ft);
        match arm {
            TorqueArm::Radius => assert!(delta.abs() < 1e-12, "arm r: inferred overlap {delta}"),
            TorqueArm::ContactPoint => {
                assert!((delta - overlap).abs() < 1e-5, "arm r - delta/2: inferred overlap {delta} vs {overlap}")
            }
        }
    }
}
