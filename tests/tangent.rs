//! Tangent evaluations along a path, and the contact-stiffness operator.

mod common;
use common::*;
use femxdem::app::run::{run_scene, RunOptions};
use femxdem::dem::Sliding;
use femxdem::io::csv::read_columns;
use femxdem::io::scene::Scene;
use femxdem::material::Par;
use femxdem::math::{idx4, Mat2};
use std::path::Path;

/// On a triangular lattice the contact-stiffness operator contracted with a symmetric strain is
/// the elastic (pre-stress-free) part of the exact lattice response.
#[test]
fn contact_stiffness_of_the_lattice_is_its_elastic_moduli() {
    let mut ws = femxdem::dem::Workspace::default();
    let (r, a) = (0.5, 0.999);
    let l = law(1000.0, 0.7, 0.5, true);
    let mut sim = triangular(6, 6, a, r, l, 0.05);
    sim.step(&mut ws).unwrap();
    let b = sim.contact_stiffness(Sliding::KeepKt);
    for e in [Mat2::new(1.0, 0.0, 0.0, 0.0), Mat2::new(0.0, 0.5, 0.5, 0.0), Mat2::new(0.3, 0.2, 0.2, -1.0)] {
        let mut got = Mat2::zeros();
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    for m in 0..2 {
                        got[(i, j)] += b[idx4(i, j, k, m)] * e[(k, m)];
                    }
                }
            }
        }
        let want = exact_increment(&e, l.kn, l.kt, a, 0.0);
        assert!((got - want).norm() < 1e-10 * want.norm(), "{got} vs {want}");
    }
}

/// `tangent.every = K` fills detq_min, theta_crit and the 16 B components on every K-th
/// output row (the first included) and leaves them empty elsewhere.
#[test]
fn tangent_columns_on_every_kth_row() {
    let dir = std::env::temp_dir().join(format!("femxdem-tan-{}", std::process::id()));
    let mut sc = Scene::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/tangent_shear_400.json")).unwrap();
    sc.sample.n = 120;
    sc.loading.alpha_end = 0.06;
    sc.loading.output_every = 0.01;
    sc.tangent.every = 3;
    for kind in ["perturbation", "contact_stiffness"] {
        sc.tangent.kind = serde_json::from_str(&format!("\"{kind}\"")).unwrap();
        let out = dir.join(kind);
        run_scene(&sc, &out, RunOptions::default(), &femxdem::progress::Silent).unwrap();
        let cols = read_columns(&out.join("path.csv"), &["alpha", "detq_min", "theta_crit", "B1111", "B2222", "B1212"])
            .unwrap();
        assert_eq!(cols.len(), 7);
        for (row, c) in cols.iter().enumerate() {
            if row % 3 == 0 {
                assert!(c[1..].iter().all(|x| x.is_finite()), "{kind} row {row}: {c:?}");
                assert!((0.0..std::f64::consts::PI).contains(&c[2]));
            } else {
                assert!(c[1..].iter().all(|x| x.is_nan()), "{kind} row {row} should be empty: {c:?}");
            }
        }
        // The initial state of a dense sample is elliptic: det Q > 0, positive normal moduli.
        assert!(cols[0][1] > 0.0 && cols[0][3] > 0.0 && cols[0][4] > 0.0, "{kind}: {:?}", cols[0]);
    }
}

/// A snapshot (JSON or binary) restored and run equals the uninterrupted run bit for bit, for
/// a periodic cell and a wall box, mid-path with springs, servo integral and all.
#[test]
fn snapshot_restore_then_run_is_bitwise_identical() {
    let mut ws = femxdem::dem::Workspace::default();
    use femxdem::dem::{Comp, Control};
    use femxdem::io::snapshot;
    for walls in [false, true] {
        let mut sim = if walls { dense_walls(150, 2) } else { dense(150, 2) };
        let mut c = Control::hold(sim.cell.f);
        c.comps = [Comp::Stress(-1.0), Comp::Strain, Comp::Strain, Comp::Strain];
        c.g0 = Mat2::new(0.0, 0.0, 0.0, -0.1);
        c.alpha_rate = 0.05;
        c.gain = 0.03;
        c.max_rate = 0.05;
        sim.set_control(c);
        for _ in 0..3000 {
            sim.step(&mut ws).unwrap();
        }
        let json = snapshot::to_json(&sim).unwrap();
        let bin = snapshot::to_bytes(&sim).unwrap();
        let mut a = snapshot::from_json(&json).unwrap();
        let mut b = snapshot::from_bytes(&bin).unwrap();
        assert!(bin.len() < json.len() / 2, "binary {} vs json {}", bin.len(), json.len());
        for _ in 0..5000 {
            sim.step(&mut ws).unwrap();
            a.step(&mut ws).unwrap();
            b.step(&mut ws).unwrap();
        }
        for other in [&a, &b] {
            assert_eq!(other.particles, sim.particles, "walls {walls}");
            assert_eq!(other.nlist, sim.nlist);
            assert_eq!(other.stress, sim.stress);
            assert_eq!(other.cell, sim.cell);
            assert_eq!(other.control, sim.control);
        }
    }
}

/// The stability study's simple shear on 100 discs to `alpha_end`, rows every 0.01, a tangent
/// every 4 rows with `bisect` bisections.
fn shear_100(alpha_end: f64, bisect: u32) -> Scene {
    let mut sc = Scene::read(&Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/tangent_shear_400.json")).unwrap();
    sc.sample.n = 100;
    sc.loading.alpha_end = alpha_end;
    sc.loading.output_every = 0.01;
    sc.tangent.every = 4;
    sc.tangent.bisect = bisect;
    sc
}

/// With `tangent.bisect`, the onset (first α with min det Q ≤ 0) is bracketed between two
/// α whose tangents are of opposite sign, narrower than the tangent spacing by 2^bisections.
#[test]
fn onset_is_located_by_bisection() {
    let dir = std::env::temp_dir().join(format!("femxdem-onset-{}", std::process::id()));
    let mut sc = shear_100(0.4, 3);
    run_scene(&sc, &dir, RunOptions::default(), &femxdem::progress::Silent).unwrap();
    let o: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("onset.json")).unwrap()).unwrap();
    assert!(!o.is_null(), "this sheared 100-disc sample loses ellipticity before alpha = 0.4");
    let (lo, hi) = (o["alpha_lo"].as_f64().unwrap(), o["alpha_hi"].as_f64().unwrap());
    let (dlo, dhi) = (o["detq_lo"].as_f64().unwrap(), o["detq_hi"].as_f64().unwrap());
    let b = o["bisections"].as_u64().unwrap();
    eprintln!("onset in ({lo:.4}, {hi:.4}] after {b} bisections; det Q {dlo:.3e} -> {dhi:.3e}");
    if hi > lo {
        assert!(dlo > 0.0 && dhi <= 0.0);
        // Halving is on whole steps, so allow a step of rounding.
        assert!(hi - lo <= 1.01 * 0.04 / 2f64.powi(b as i32), "bracket {lo} {hi}");
        assert!(b >= 1);
    } else {
        assert!(lo == 0.0 && dhi <= 0.0, "an unbracketed onset is only at the first tangent");
    }
    let rows = read_columns(&dir.join("path.csv"), &["alpha", "detq_min"]).unwrap();
    let first_neg = rows.iter().find(|r| r[1] <= 0.0).map(|r| r[0]).unwrap();
    assert!(hi <= first_neg + 1e-12, "the onset precedes the first negative row");
    // Stopped after the onset and resumed, the run keeps the onset it had found.
    let neg_row = rows.iter().position(|r| r[1] <= 0.0).unwrap();
    let part = dir.join("part");
    let stop = RunOptions { max_rows: Some(neg_row + 2), ..RunOptions::default() };
    assert!(matches!(run_scene(&sc, &part, stop, &femxdem::progress::Silent), Err(femxdem::Error::Stopped(_))));
    run_scene(&sc, &part, RunOptions { resume: true, ..RunOptions::default() }, &femxdem::progress::Silent).unwrap();
    assert_eq!(std::fs::read(dir.join("onset.json")).unwrap(), std::fs::read(part.join("onset.json")).unwrap());
    assert_eq!(std::fs::read(dir.join("path.csv")).unwrap(), std::fs::read(part.join("path.csv")).unwrap());
    // Bisection works on copies: without it the path is the same, byte for byte (the stability
    // study reads its df = 0.1 sweep from the bisected sizes run on that ground).
    let plain = dir.join("plain");
    sc.tangent.bisect = 0;
    run_scene(&sc, &plain, RunOptions::default(), &femxdem::progress::Silent).unwrap();
    assert_eq!(std::fs::read(dir.join("path.csv")).unwrap(), std::fs::read(plain.join("path.csv")).unwrap());
    let o: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(plain.join("onset.json")).unwrap()).unwrap();
    assert_eq!(o["bisections"].as_u64(), Some(0));
}

/// Relative Frobenius distance of two tangents.
fn rel_err(b: &[f64; 16], r: &[f64; 16]) -> f64 {
    let d: f64 = b.iter().zip(r).map(|(x, y)| (x - y) * (x - y)).sum();
    (d / r.iter().map(|x| x * x).sum::<f64>()).sqrt()
}

/// The paired reference against the converged tangent (every run relaxed to 1e-6) of a dense
/// 400-disc packing 1 % into the isochoric biaxial path, each increment settled as a material
/// point settles it (1e-3): measured 0.11 relative for the paired runs against 1.26 for the
/// paper's relaxation to 1e-4, whose det Q even has the wrong sign there.
#[test]
fn paired_tangent_is_closer_to_the_converged_one_than_the_papers_relaxation() {
    use femxdem::dem::equilibrium::Equilibrium;
    use femxdem::material::min_det_q;
    use femxdem::rev::drive::settle;
    use femxdem::rev::tangent::{perturbation_tangent, Reference, TangentSpec};
    let mut sim = dense(400, 1);
    let mut ws = femxdem::dem::Workspace::default();
    let eq = Equilibrium { unbalanced: 1e-3, stress: 1e-3, check_every: 100, max_steps: 5_000_000 };
    let inc = Mat2::new(-5e-4, 0.0, 0.0, 5e-4);
    for _ in 0..20 {
        let target = sim.cell.f + inc;
        settle(&mut sim, &mut ws, &target, 1e-3, &eq, 1.0).unwrap();
    }
    let tangent = |spec: TangentSpec| {
        let run_eq = spec.run_equilibrium(&eq);
        perturbation_tangent(&sim, &inc, &spec, &run_eq, 1.0, Par::Parallel).unwrap().b
    };
    let converged = tangent(TangentSpec { unbalanced: 1e-6, ..TangentSpec::default() });
    let paper = tangent(TangentSpec::default());
    let paired = tangent(TangentSpec { reference: Reference::Paired, ..TangentSpec::default() });
    let (e_paper, e_paired) = (rel_err(&paper, &converged), rel_err(&paired, &converged));
    let dq = |b: &[f64; 16]| min_det_q(b).0;
    eprintln!(
        "relative error: paired {e_paired:.3}, paper {e_paper:.3}; det Q {:.3e} converged, {:.3e} paired",
        dq(&converged),
        dq(&paired)
    );
    assert!(e_paired < 0.25 && e_paired < e_paper / 3.0, "paired {e_paired:.3}, paper {e_paper:.3}");
    assert!(
        dq(&converged) > 0.0 && dq(&paired) > 0.0,
        "det Q {} (converged), {} (paired)",
        dq(&converged),
        dq(&paired)
    );
    // A central paired tangent needs no null run and lands as close.
    let central = tangent(TangentSpec {
        reference: Reference::Paired,
        scheme: femxdem::rev::tangent::Scheme::Central,
        ..TangentSpec::default()
    });
    assert!(rel_err(&central, &converged) < 0.25, "central paired {:.3}", rel_err(&central, &converged));
}

/// On a triangular lattice at rest, where the affine motion is the equilibrium one, the paired
/// tangent is the relaxed one (to 1e-9 of unbalanced force) up to the O(ε) of the difference.
#[test]
fn paired_tangent_of_the_lattice_is_its_relaxed_tangent() {
    use femxdem::dem::equilibrium::Equilibrium;
    use femxdem::rev::tangent::{perturbation_tangent, Reference, TangentSpec};
    let l = law(1000.0, 0.7, 0.5, true);
    let mut sim = triangular(6, 6, 0.999, 0.5, l, 0.05);
    sim.step(&mut femxdem::dem::Workspace::default()).unwrap();
    let eq = Equilibrium { unbalanced: 1e-9, stress: 1e-3, check_every: 50, max_steps: 2_000_000 };
    let spec = TangentSpec { df: 0.0, ..TangentSpec::default() };
    let relaxed = perturbation_tangent(&sim, &Mat2::zeros(), &spec, &eq, 1.0, Par::Serial).unwrap().b;
    let paired = perturbation_tangent(
        &sim,
        &Mat2::zeros(),
        &TangentSpec { reference: Reference::Paired, ..spec.clone() },
        &eq,
        1.0,
        Par::Serial,
    )
    .unwrap()
    .b;
    let e = rel_err(&paired, &relaxed);
    assert!(e < 1e-3, "paired against relaxed: {e:.3e}\n{paired:?}\n{relaxed:?}");
}

/// Tangent variants (`tangent.variants`) share the path and each row's relaxation, yet give the
/// files of the runs they stand for, byte for byte: each variant's `path.csv` and `onset.json`
/// are those of a run with its δf and ε and no bisection, the run's own files are those of a
/// run without variants, and a run stopped and resumed gives the same bytes. The variants
/// share main steps with each other and with the run's own tangent (one δf = the run's, two
/// of one δf), which must not show.
#[test]
fn tangent_variants_are_the_runs_they_stand_for() {
    let dir = std::env::temp_dir().join(format!("femxdem-variants-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut sc = shear_100(0.3, 2);
    let plain_sc = sc.clone();
    let v = |name: &str, df: f64, eps: f64| femxdem::rev::tangent::TangentVariant { name: name.into(), df, eps };
    sc.tangent.variants =
        vec![v("df_0.5", 0.5, 2e-6), v("eps_2e-4", 0.1, 2e-4), v("e5", 0.01, 2e-5), v("e3", 0.01, 2e-3)];
    let silent = &femxdem::progress::Silent;
    let all = dir.join("all");
    run_scene(&sc, &all, RunOptions::default(), silent).unwrap();
    let bytes = |p: &Path| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let plain = dir.join("plain");
    run_scene(&plain_sc, &plain, RunOptions::default(), silent).unwrap();
    for f in ["path.csv", "onset.json", "final.json"] {
        assert_eq!(bytes(&all.join(f)), bytes(&plain.join(f)), "{f}: the variants changed the run's own files");
    }
    let mut negative = 0;
    for var in &sc.tangent.variants {
        let mut one = plain_sc.clone();
        (one.tangent.df, one.tangent.eps, one.tangent.bisect) = (var.df, var.eps, 0);
        let alone = dir.join(&var.name);
        run_scene(&one, &alone, RunOptions::default(), silent).unwrap();
        let vd = femxdem::app::run::variant_dir(&all, &var.name);
        for f in ["path.csv", "onset.json"] {
            assert_eq!(bytes(&vd.join(f)), bytes(&alone.join(f)), "variant {}: {f}", var.name);
        }
        let rows = read_columns(&vd.join("path.csv"), &["detq_min"]).unwrap();
        negative += rows.iter().filter(|r| r[0] <= 0.0).count();
    }
    // The variants' tangents differ from the run's own (they are not copies of it).
    assert_ne!(bytes(&femxdem::app::run::variant_dir(&all, "e5").join("path.csv")), bytes(&all.join("path.csv")));
    eprintln!("{negative} det Q <= 0 rows over the variants");
    // Stopped after 13 rows and resumed: the same bytes, variants included.
    let part = dir.join("part");
    let stop = RunOptions { max_rows: Some(13), ..RunOptions::default() };
    assert!(matches!(run_scene(&sc, &part, stop, silent), Err(femxdem::Error::Stopped(_))));
    run_scene(&sc, &part, RunOptions { resume: true, ..RunOptions::default() }, silent).unwrap();
    for f in ["path.csv", "onset.json", "final.json"] {
        assert_eq!(bytes(&all.join(f)), bytes(&part.join(f)), "resumed {f}");
    }
    for var in &sc.tangent.variants {
        for f in ["path.csv", "onset.json"] {
            let (a, b) =
                (femxdem::app::run::variant_dir(&all, &var.name), femxdem::app::run::variant_dir(&part, &var.name));
            assert_eq!(bytes(&a.join(f)), bytes(&b.join(f)), "resumed variant {}: {f}", var.name);
        }
    }
    // A fresh run into the folder removes the variants an earlier run left there.
    run_scene(&plain_sc, &all, RunOptions::default(), silent).unwrap();
    assert!(!all.join("variants").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
