//! Hard cases of the DEM engine, each with its expectation: wide polydispersity (no missed
//! contact), large periodic shear (γ = 2 in a skewed cell), friction extremes (μ = 0, μ = 10),
//! stiff contacts (κ = 1e4, 1e5: dt scales, nothing blows up, overlaps scale as 1/κ) and a gas
//! at p = 0 (the stress ratio defined, no division by zero). The slow forms (paths to the rigid
//! limit, ensembles) are validation runs; see the hard-case table in docs/model.md.

mod common;
use common::*;
use femxdem::dem::measure::measure;
use femxdem::dem::prepare::{prepare, time_step};
use femxdem::dem::{Control, Simulation, Workspace};
use femxdem::math::{Mat2, Vec2};
use rand::{Rng, SeedableRng};

/// Rate of α for a path `g0` at inertial number `i`: `|ε̇| = I·sqrt(σ0/⟨m⟩)` on the largest
/// component (σ0 = 1).
fn alpha_rate(sim: &Simulation, g0: &Mat2, i: f64) -> f64 {
    i / sim.particles.mean_mass().sqrt() / g0.abs().max()
}

fn run_to(sim: &mut Simulation, ws: &mut Workspace, alpha_end: f64) {
    while sim.control.alpha < alpha_end {
        sim.step(ws).expect("step");
    }
}

/// Radii uniform in [0.05, 0.5] (Rmax/Rmin = 10), random positions at solid fraction 0.8 and
/// random velocities, under a biaxial strain: the cell lists, sized by the largest disc, must
/// still find every touching pair that brute force finds, at every check.
#[test]
fn wide_polydispersity_misses_no_contact() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let n = 500;
    let radius: Vec<f64> = (0..n).map(|_| rng.gen_range(0.05..0.5)).collect();
    let area: f64 = radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
    let side = (area / 0.8).sqrt();
    let x: Vec<Vec2> = (0..n).map(|_| Vec2::new(rng.gen::<f64>() * side, rng.gen::<f64>() * side)).collect();
    let v: Vec<Vec2> = (0..n).map(|_| Vec2::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5) * 0.05).collect();
    let lw = law(1000.0, 0.7, 0.5, true);
    let p0 = femxdem::dem::Particles::new(radius.clone(), vec![Vec2::zeros(); n], 1.0);
    let dt = time_step(&p0, &lw, 0.08);
    let mut sim = discs(radius, &x, &v, side, lw, dt);
    let g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    sim.set_control(Control::hold(sim.cell.f).along(g0, Default::default(), alpha_rate(&sim, &g0, 1e-2)));
    let mut ws = Workspace::default();
    let mut checks = 0;
    for k in 0..6000 {
        sim.step(&mut ws).unwrap();
        if k % 1000 == 999 {
            let (brute, listed) = (brute_touching(&sim), listed_touching(&sim));
            assert!(!brute.is_empty());
            assert_eq!(listed, brute, "step {k}: the neighbour list misses or invents contacts");
            checks += 1;
        }
    }
    let m = measure(&sim);
    assert!(m.p.is_finite() && m.q.is_finite() && m.p > 0.0, "p = {}, q = {}", m.p, m.q);
    eprintln!(
        "Rmax/Rmin = 10, N = {n}: {checks} checks against brute force, {} contacts, {} pairs listed ({:.2} per disc), {} rebuilds",
        m.n_contacts,
        sim.nlist.pairs.len(),
        sim.nlist.pairs.len() as f64 / n as f64,
        sim.nlist.builds
    );
}

/// Periodic simple shear to γ = F12 = 2 at I = 1e-2 (N = 100) with σyy held at −σ0 (the shipped
/// `shear_400` control): the skewed cell's neighbour search (bins from the perpendicular
/// widths) keeps finding every contact, and the stress stays finite and compressive, near σ0.
#[test]
fn periodic_shear_to_gamma_two() {
    let mut sim = dense(100, 3);
    let mut scene: femxdem::io::scene::Scene = femxdem::io::scene::Scene::parse(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/shear_400.json")).unwrap(),
        "shear_400.json",
    )
    .unwrap();
    scene.loading.g0 = [[0.0, 1.0], [0.0, 0.0]];
    scene.loading.alpha_end = 2.0;
    scene.loading.inertial_number = 1e-2;
    femxdem::rev::path::start_path(&mut sim, &scene.path_spec()).unwrap();
    let mut ws = Workspace::default();
    for (k, gamma) in [0.5, 1.0, 1.5, 2.0].into_iter().enumerate() {
        run_to(&mut sim, &mut ws, gamma);
        let m = measure(&sim);
        assert!(m.p > 0.0 && m.q.is_finite(), "γ = {gamma}: p = {}, q = {}", m.p, m.q);
        assert_eq!(listed_touching(&sim), brute_touching(&sim), "γ = {gamma} (check {k})");
    }
    let f12 = sim.cell.f[(0, 1)];
    assert!(f12 >= 2.0 - 1e-9, "F12 = {f12}");
    let m = measure(&sim);
    assert!((0.5..2.0).contains(&-sim.stress[(1, 1)]), "σyy = {} (held at −1)", sim.stress[(1, 1)]);
    eprintln!(
        "shear to γ = {f12:.3}: q/p = {:.3}, p = {:.3}, σyy = {:.3}, z = {:.2}, F22 = {:.3}",
        m.q_over_p,
        m.p,
        sim.stress[(1, 1)],
        m.z,
        sim.cell.f[(1, 1)]
    );
}

/// The same packing along the biaxial path to 5 % axial strain at μ = 0, 0.5 and 10: at μ = 0
/// no tangential force survives (the Coulomb bound is 0); at μ = 10 contacts hardly slide; the
/// stress ratio grows with friction from the frictionless one; everything stays finite.
#[test]
fn friction_extremes() {
    let base = dense(100, 4);
    let g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    let mut qp = Vec::new();
    let mut sliding = Vec::new();
    for mu in [0.0, 0.5, 10.0] {
        let mut sim = base.clone();
        sim.law.mu = mu;
        sim.set_control(Control::hold(sim.cell.f).along(g0, Default::default(), alpha_rate(&sim, &g0, 1e-3)));
        let mut ws = Workspace::default();
        let mut peak = 0.0f64;
        for a in 1..=5 {
            run_to(&mut sim, &mut ws, 0.05 * a as f64);
            let m = measure(&sim);
            assert!(m.p.is_finite() && m.q_over_p.is_finite() && m.p > 0.0, "μ = {mu}: p = {}", m.p);
            peak = peak.max(m.q_over_p);
        }
        if mu == 0.0 {
            let ft: f64 = sim.nlist.pairs.iter().map(|p| p.ft.abs()).sum();
            assert_eq!(ft, 0.0, "μ = 0 must leave no tangential force");
        }
        let m = measure(&sim);
        qp.push(peak);
        sliding.push(m.sliding);
    }
    eprintln!(
        "peak q/p to 5 %: μ=0 {:.3}, μ=0.5 {:.3}, μ=10 {:.3}; sliding fraction {:?}",
        qp[0], qp[1], qp[2], sliding
    );
    assert!(qp[0] < qp[1] && qp[0] < qp[2], "q/p must grow from the frictionless value: {qp:?}");
    assert!(sliding[2] < sliding[1], "μ = 10 must slide less than μ = 0.5: {sliding:?}");
}

/// Stiffness numbers κ = 1e3, 1e4, 1e5 (N = 100): dt = c·sqrt(m_min/kn) shrinks as κ^(−1/2)
/// exactly; the mean overlap of the prepared packing (at p = σ0, δ ~ σ0·d/kn) falls tenfold per
/// decade of κ (within a factor 1.5: the packings differ); each then runs 2 % of the biaxial path
/// with finite stresses.
#[test]
fn stiff_contacts_scale_dt_and_overlap() {
    let mut rows = Vec::new();
    for kappa in [1e3, 1e4, 1e5] {
        let mut r = femxdem::io::scene::loose_recipe(100, 5);
        r.law.kn = kappa;
        r.law.kt = kappa;
        let (mut sim, _) = prepare(&r, &femxdem::progress::Silent).expect("prepare");
        assert!(
            (sim.dt - time_step(&sim.particles, &sim.law, r.dt_factor)).abs() <= 1e-15 * sim.dt,
            "κ = {kappa}: dt = {}",
            sim.dt
        );
        let (h, p) = (sim.cell.h(), &sim.particles);
        let (mut sum, mut count) = (0.0, 0usize);
        for pr in &sim.nlist.pairs {
            let (i, j) = (pr.i as usize, pr.j as usize);
            let d = (h * (p.s[j] + Vec2::new(pr.image[0] as f64, pr.image[1] as f64) - p.s[i])).norm();
            let delta = p.radius[i] + p.radius[j] - d;
            if delta > 0.0 {
                sum += delta;
                count += 1;
            }
        }
        let overlap = sum / count.max(1) as f64;
        let g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
        sim.set_control(Control::hold(sim.cell.f).along(g0, Default::default(), alpha_rate(&sim, &g0, 1e-2)));
        let mut ws = Workspace::default();
        run_to(&mut sim, &mut ws, 0.1);
        let m = measure(&sim);
        assert!(m.p > 0.0 && m.q_over_p.is_finite(), "κ = {kappa}: p = {}, q/p = {}", m.p, m.q_over_p);
        eprintln!("κ = {kappa}: after 2 % of the isochoric path p = {:.3} (the constant volume holds the dilatancy back: p grows with κ), q/p = {:.3}", m.p, m.q_over_p);
        rows.push((kappa, sim.dt, overlap, m.q_over_p));
    }
    for w in rows.windows(2) {
        let (dt_ratio, ov_ratio) = (w[0].1 / w[1].1, w[0].2 / w[1].2);
        eprintln!("κ {:.0e} -> {:.0e}: dt ratio {dt_ratio:.4}, overlap ratio {ov_ratio:.2}", w[0].0, w[1].0);
        assert!((dt_ratio - 10f64.sqrt()).abs() < 1e-9, "dt ratio {dt_ratio}");
        assert!((10.0 / 1.5..=10.0 * 1.5).contains(&ov_ratio), "overlap ratio {ov_ratio}");
    }
    eprintln!("(κ, dt, mean overlap, q/p at 2 %): {rows:?}");
}

/// A gas (no contact) at p = 0: the measurement divides by nothing, q/p is defined (0) and z = 0
/// flags the state; a strain step changes none of that.
#[test]
fn a_gas_at_zero_pressure_has_a_defined_stress_ratio() {
    let n = 50;
    let side = 40.0;
    let x: Vec<Vec2> = (0..n).map(|k| Vec2::new((k % 7) as f64 * 5.0 + 1.0, (k / 7) as f64 * 5.0 + 1.0)).collect();
    let v = vec![Vec2::new(0.01, -0.02); n];
    let mut sim = discs(vec![0.5; n], &x, &v, side, law(1000.0, 0.7, 0.5, true), 1e-3);
    let g0 = Mat2::new(0.2, 0.0, 0.0, -0.2);
    sim.set_control(Control::hold(sim.cell.f).along(g0, Default::default(), 1e-2));
    let mut ws = Workspace::default();
    for _ in 0..100 {
        sim.step(&mut ws).unwrap();
    }
    let m = measure(&sim);
    assert_eq!(m.n_contacts, 0);
    assert_eq!((m.p, m.q, m.q_over_p, m.z), (0.0, 0.0, 0.0, 0.0));
    for x in [m.kinetic, m.phi, m.sliding, m.rattlers] {
        assert!(x.is_finite(), "{m:?}");
    }
    // No contact force to compare with: the unbalanced ratios say ∞ (never "in equilibrium").
    assert_eq!((m.unbalanced, m.unbalanced_torque), (f64::INFINITY, f64::INFINITY));
}

/// Rmax/Rmin = 10 prepares: N = 100, three seeds, the default recipe otherwise. Before the
/// servo's chatter back-off (`dem::cell::CHATTER_STEPS`) none did — the cell's rate flipped
/// ±ε̇_max every step and p stalled near 0.3σ0 for the whole 5·10⁶-step budget; now each
/// reaches σ0 and equilibrium (and the default Rmax/Rmin = 2.5 still does).
#[test]
fn radius_ratio_ten_prepares() {
    use femxdem::io::scene::Scene;
    for (seed, ratio) in [(1, 10.0), (2, 10.0), (3, 10.0), (1, 2.5)] {
        let text = format!(r#"{{"sample": {{"n": 100, "seed": {seed}, "radius_ratio": {ratio}}}}}"#);
        let scene = Scene::parse(&text, "(test)").unwrap();
        let t0 = std::time::Instant::now();
        let (sim, rep) = prepare(&scene.recipe(), &femxdem::progress::Silent).expect("prepares");
        let m = measure(&sim);
        eprintln!(
            "ratio {ratio} seed {seed}: {} steps, {:.2} s, p {:.5}, unbalanced {:.2e}, phi {:.4}, z {:.3}",
            rep.steps,
            t0.elapsed().as_secs_f64(),
            m.p,
            rep.unbalanced,
            m.phi,
            m.z
        );
        assert!((m.p - 1.0).abs() < 2e-3 && rep.unbalanced <= 1e-4, "ratio {ratio} seed {seed}: {rep:?}");
        assert!(m.z > 3.0, "a jammed network: z = {}", m.z);
    }
}
