//! The elastic prediction of an increment (dem::predict): exact on the lattice, the relaxed
//! DEM's answer on a packing at rest, a DEM state the DEM continues from, and refused where the
//! increment opens, forms or slides a contact.

mod common;
use common::*;
use femxdem::dem::condensed::static_forces;
use femxdem::dem::{CondensedOptions, CondensedScratch, Equilibrium, Simulation, Sliding, Workspace};
use femxdem::math::{contract, Mat2};
use femxdem::rev::drive::{piola_of, relax, settle};

const KEEP_GEO: CondensedOptions = CondensedOptions { sliding: Sliding::KeepKt, geometric: true };

fn tight() -> Equilibrium {
    Equilibrium { unbalanced: 1e-7, stress: 1e-7, check_every: 100, max_steps: 4_000_000 }
}

/// A packing at rest: prepared (frictionless compaction, so no contact is near its Coulomb
/// limit), then relaxed tightly.
fn at_rest(n: u32, seed: u64) -> Simulation {
    let mut sim = dense(n, seed);
    relax(&mut sim, &mut Workspace::default(), &tight(), 1.0).unwrap();
    sim
}

/// The triangular lattice: every disc a centre of inversion, the response affine; the predicted
/// Cauchy increment equals the closed form to second order in the strain.
#[test]
fn the_lattice_prediction_is_exact_to_second_order() {
    let (r, a) = (0.5, 0.999);
    let l = law(1000.0, 0.7, 0.5, true);
    let mut sim = triangular(6, 6, a, r, l, 0.05);
    sim.step(&mut Workspace::default()).unwrap();
    let sim = static_forces(&sim);
    let resp = sim.linear_response(KEEP_GEO, &mut CondensedScratch::default()).unwrap();
    let f0 = l.kn * (2.0 * r - a);
    for h in [1e-5, 1e-6] {
        let e = Mat2::new(1.0, 0.3, 0.3, -0.5) * h;
        let p = sim.predict_elastic(&resp, &e);
        assert_eq!(p.not_elastic, None);
        let got = p.state.stress - sim.stress;
        let want = exact_increment(&e, l.kn, l.kt, a, f0);
        let err = (got - want).norm() / want.norm();
        eprintln!("lattice, |e| = {h:e}: relative error {err:.2e}");
        assert!(err < 50.0 * h, "h {h}: got {got} want {want}");
        assert_eq!(p.state.cell.f, sim.cell.f + e);
    }
}

/// On a packing at rest, the prediction of a small increment is P + B:ΔF to first order, and
/// the DEM's own relaxed answer to it within 2 % of the stress increment; relaxing the predicted
/// state moves its stress by less than that.
#[test]
fn a_packing_at_rest_predicts_its_relaxed_response() {
    let sim = at_rest(100, 3);
    let resp = sim.linear_response(KEEP_GEO, &mut CondensedScratch::default()).unwrap();
    let p0 = piola_of(&sim);
    for g in [Mat2::new(1.0, 0.0, 0.0, -1.0), Mat2::new(0.2, 0.7, -0.1, 0.4)] {
        let df = g * 1e-7;
        let pred = sim.predict_elastic(&resp, &df);
        assert_eq!(pred.not_elastic, None, "{g}");
        let dp_pred = piola_of(&pred.state) - p0;
        let dp_lin = contract(&resp.condensed.b, &df);
        let lin = (dp_pred - dp_lin).norm() / dp_lin.norm();
        let mut dem = sim.clone();
        let mut ws = Workspace::default();
        settle(&mut dem, &mut ws, &(sim.cell.f + df), 1e-4, &tight(), 1.0).unwrap();
        let dp_dem = piola_of(&dem) - p0;
        let err = (dp_pred - dp_dem).norm() / dp_dem.norm();
        let mut again = pred.state.clone();
        relax(&mut again, &mut ws, &tight(), 1.0).unwrap();
        let drift = (piola_of(&again) - piola_of(&pred.state)).norm() / dp_dem.norm();
        eprintln!(
            "G {:?}: against B:dF {lin:.2e}, against the relaxed DEM {err:.2e}, relaxing it moves {drift:.2e}",
            femxdem::math::flat(&g)
        );
        assert!(lin < 1e-2, "{lin}");
        assert!(err < 2e-2, "{err}");
        assert!(drift < 2e-2, "{drift}");
    }
}

/// A zero increment predicts the state itself; a large one is refused, naming why.
#[test]
fn a_large_increment_is_not_elastic() {
    let sim = at_rest(100, 4);
    let resp = sim.linear_response(KEEP_GEO, &mut CondensedScratch::default()).unwrap();
    let same = sim.predict_elastic(&resp, &Mat2::zeros());
    assert_eq!(same.not_elastic, None);
    assert!((piola_of(&same.state) - piola_of(&sim)).norm() < 1e-3 * piola_of(&sim).norm());
    let big = sim.predict_elastic(&resp, &(Mat2::new(1.0, 0.0, 0.0, -1.0) * 2e-2));
    let why = big.not_elastic.expect("2 % strain opens or slides contacts");
    eprintln!("2 % strain: {why}");
    use femxdem::dem::predict::NotElastic;
    assert!([NotElastic::Opens, NotElastic::Slides, NotElastic::Forms, NotElastic::Skin].contains(&why));
}

/// A packing sheared past its elastic range (contacts sliding) answers a small reversal
/// elastically — the sliding contacts stick — while a small further loading is refused.
#[test]
fn a_sheared_packing_unloads_elastically() {
    use femxdem::material::{Material, Par, Want};
    use femxdem::rev::adaptive::Adaptive;
    use femxdem::rev::material::{RevMaterial, RevSettings};
    use std::sync::Arc;
    let s = RevSettings { equilibrium: tight(), adaptive: Some(Adaptive::default()), ..RevSettings::default() };
    let mut m = RevMaterial::new(at_rest(100, 5), Arc::new(s));
    let mut ws = Workspace::default();
    let g = Mat2::new(-1.0, 0.0, 0.0, 1.0);
    let f1 = Mat2::identity() + g * 1e-2;
    m.evaluate(&f1, Want::Stress, &mut ws, Par::Serial).unwrap();
    assert!(!m.predicted(), "1 % strain is not elastic");
    m.commit();
    let back = f1 - g * 1e-6;
    m.evaluate(&back, Want::Stress, &mut ws, Par::Serial).unwrap();
    assert!(m.predicted(), "a small reversal after sliding is elastic");
    let e = m.audit(&mut ws, Par::Serial).unwrap().unwrap();
    eprintln!("reversal of 1e-6 after 1 % shear: audit error {e:.2e}");
    assert!(e < 0.05, "{e}");
    m.rollback();
    m.evaluate(&(f1 + g * 1e-4), Want::Stress, &mut ws, Par::Serial).unwrap();
    assert!(!m.predicted(), "loading on slides contacts");
}
