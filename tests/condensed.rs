//! The condensed tangent against exact results: the pre-stressed triangular lattice's moduli
//! (geometric terms included), its operators K and L against finite differences of the DEM's
//! own force update (periodic cell and wall box), the major symmetry of the spring-only tangent,
//! objectivity under a rigid rotation, and the reuse of the symbolic factorisation.

mod common;
use common::*;
use femxdem::dem::condensed::{force_update, static_forces};
use femxdem::dem::{CondensedOptions, CondensedScratch, Simulation, Sliding};
use femxdem::math::{contract, rotation, Mat2, Tensor4, Vec2};

const KEEP_GEO: CondensedOptions = CondensedOptions { sliding: Sliding::KeepKt, geometric: true };

fn condensed(sim: &Simulation, o: CondensedOptions) -> Tensor4 {
    sim.condensed_tangent(o, &mut CondensedScratch::default()).unwrap().b
}

fn norm(b: &Tensor4) -> f64 {
    b.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// (a) The pre-stressed triangular lattice: every disc a centre of inversion, so the response
/// is affine and exact (tests/lattice.rs): the Cauchy increment `Δσ = B:ε + σεᵀ − σ tr ε` (F = I)
/// equals the closed form to 1e-10, for three strains and two stiffness ratios.
#[test]
fn the_lattice_gives_its_exact_moduli() {
    let (r, a) = (0.5, 0.999);
    for kt_ratio in [1.0, 0.5] {
        let mut l = law(1000.0, 0.7, 0.5, true);
        l.kt = kt_ratio * l.kn;
        let mut sim = triangular(6, 6, a, r, l, 0.05);
        sim.step(&mut femxdem::dem::Workspace::default()).unwrap();
        let sim = static_forces(&sim);
        let b = condensed(&sim, KEEP_GEO);
        let f0 = l.kn * (2.0 * r - a);
        for e in [Mat2::new(1.0, 0.0, 0.0, 0.0), Mat2::new(0.0, 1.0, 1.0, 0.0), Mat2::new(1.0, 0.3, 0.3, -0.5)] {
            let sig = sim.stress;
            let got = contract(&b, &e) + sig * e.transpose() - sig * e.trace();
            let want = exact_increment(&e, l.kn, l.kt, a, f0);
            let err = (got - want).norm() / want.norm();
            eprintln!("lattice kt/kn {kt_ratio}, e {:?}: relative error {err:.2e}", femxdem::math::flat(&e));
            assert!(err < 1e-10, "got {got} want {want}");
        }
    }
}

/// The dense operators of a state: A_u (summed), A_F, Σ_u, Σ_F.
struct Dense {
    au: Vec<Vec<f64>>,
    op: femxdem::dem::condensed::Operator,
}

fn operators(sim: &Simulation, o: CondensedOptions) -> Dense {
    let op = sim.condensation_operator(o);
    let mut au = vec![vec![0.0; op.dofs]; op.dofs];
    for &(r, c, v) in &op.au {
        au[r][c] += v;
    }
    Dense { au, op }
}

/// The central difference of the force update along one unknown (or one ΔF component): the
/// forces on every unknown and the Love sum.
fn fd(
    sim: &Simulation,
    dof: &[[Option<usize>; 3]],
    unknowns: usize,
    what: (Option<usize>, Option<usize>),
    h: f64,
) -> (Vec<f64>, Mat2) {
    let n = sim.n();
    let run = |sign: f64| {
        let mut dx = vec![Vec2::zeros(); n];
        let mut dth = vec![0.0; n];
        let mut df = Mat2::zeros();
        if let Some(u) = what.0 {
            for (i, d) in dof.iter().enumerate() {
                for c in 0..3 {
                    if d[c] == Some(u) {
                        if c < 2 {
                            dx[i][c] = sign * h;
                        } else {
                            dth[i] = sign * h;
                        }
                    }
                }
            }
        }
        if let Some(kl) = what.1 {
            df[(kl / 2, kl % 2)] = sign * h;
        }
        let (f, t, s) = force_update(sim, &dx, &dth, &df);
        let mut r = vec![0.0; unknowns];
        for (i, d) in dof.iter().enumerate() {
            for c in 0..3 {
                if let Some(k) = d[c] {
                    r[k] = if c < 2 { f[i][c] } else { t[i] };
                }
            }
        }
        (r, s)
    };
    let ((rp, sp), (rm, sm)) = (run(1.0), run(-1.0));
    (rp.iter().zip(&rm).map(|(a, b)| (a - b) / (2.0 * h)).collect(), (sp - sm) / (2.0 * h))
}

fn rel(a: &[f64], b: &[f64]) -> f64 {
    let d = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt();
    let s = b.iter().map(|y| y * y).sum::<f64>().sqrt().max(a.iter().map(|y| y * y).sum::<f64>().sqrt());
    if s == 0.0 {
        d
    } else {
        d / s
    }
}

/// (c) K and L (A_u, A_F) and the stress operators Σ_u, Σ_F equal central differences of the
/// DEM's force update (its own kernels: the normal law and tension clip, the incremental
/// tangential spring with its rotation, the torque arm, the Love sum) to 1e-6 relative, on a
/// prepared periodic packing and a wall box, with either torque arm.
#[test]
fn the_operators_are_derivatives_of_the_force_update() {
    let mut cases = vec![("periodic", dense(60, 4)), ("walls", dense_walls(60, 5))];
    let mut arm = dense(60, 6);
    arm.law.torque_arm = femxdem::dem::contact::TorqueArm::ContactPoint;
    cases.push(("periodic, contact-point arm", arm));
    for (name, base) in cases {
        let sim = static_forces(&base);
        let d = operators(&sim, KEEP_GEO);
        let (op, h) = (&d.op, 1e-6);
        let mut worst: f64 = 0.0;
        for u in 0..op.dofs {
            let (r, s) = fd(&sim, &op.dof, op.dofs, (Some(u), None), h);
            let col: Vec<f64> = (0..op.dofs).map(|k| d.au[k][u]).collect();
            let e = rel(&r, &col);
            let es = rel(femxdem::math::flat(&s).as_slice(), &op.su[u]);
            worst = worst.max(e).max(es);
            assert!(e < 1e-6 && es < 1e-6, "{name}: unknown {u}: A_u {e:.2e}, Σ_u {es:.2e}");
        }
        for kl in 0..4 {
            let (r, s) = fd(&sim, &op.dof, op.dofs, (None, Some(kl)), h);
            let col: Vec<f64> = op.af.iter().map(|a| a[kl]).collect();
            let sf: Vec<f64> = (0..4).map(|m| op.sf[m][kl]).collect();
            let (e, es) = (rel(&r, &col), rel(femxdem::math::flat(&s).as_slice(), &sf));
            worst = worst.max(e).max(es);
            assert!(e < 1e-6 && es < 1e-6, "{name}: dF component {kl}: A_F {e:.2e}, Σ_F {es:.2e}");
        }
        eprintln!(
            "{name}: {} unknowns, {} contacts, largest relative difference {worst:.2e}",
            op.dofs, op.report.contacts
        );
    }
}

/// (d) Without geometric terms and with keep_kt, B has major symmetry to round-off.
#[test]
fn the_spring_only_tangent_has_major_symmetry() {
    for sim in [dense(120, 7), dense_walls(80, 8)] {
        let b = condensed(&sim, CondensedOptions { sliding: Sliding::KeepKt, geometric: false });
        let mut worst: f64 = 0.0;
        for ij in 0..4 {
            for kl in 0..4 {
                worst = worst.max((b[4 * ij + kl] - b[4 * kl + ij]).abs());
            }
        }
        assert!(worst <= 1e-12 * norm(&b), "asymmetry {worst:e} of {:e}", norm(&b));
        let g = condensed(&sim, KEEP_GEO);
        assert!(g.iter().zip(&b).any(|(x, y)| x != y), "the geometric terms change B");
    }
}

/// (e) A rigidly rotated state (F → R F) gives the rotated tangent `R_ia R_kb B_aJbL` to 1e-10.
#[test]
fn a_rotated_state_gives_the_rotated_tangent() {
    let base = static_forces(&dense(100, 9));
    for o in [KEEP_GEO, CondensedOptions { sliding: Sliding::Coulomb, geometric: true }] {
        let b = condensed(&base, o);
        let r = rotation(0.7);
        let mut rot = base.clone();
        rot.cell.f = r * rot.cell.f;
        let rot = static_forces(&rot);
        assert!((rot.stress - r * base.stress * r.transpose()).norm() < 1e-12 * base.stress.norm());
        let b2 = condensed(&rot, o);
        let mut want = [0.0; 16];
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    for l in 0..2 {
                        let mut v = 0.0;
                        for a in 0..2 {
                            for c in 0..2 {
                                v += r[(i, a)] * r[(k, c)] * b[8 * a + 4 * j + 2 * c + l];
                            }
                        }
                        want[8 * i + 4 * j + 2 * k + l] = v;
                    }
                }
            }
        }
        let d: Tensor4 = std::array::from_fn(|k| b2[k] - want[k]);
        assert!(norm(&d) <= 1e-10 * norm(&b), "{o:?}: {:e}", norm(&d) / norm(&b));
    }
}

/// The symbolic factorisation is done once per network: a second condensation of the same
/// network reuses it, and gives the same bits.
#[test]
fn the_symbolic_factorisation_is_reused() {
    let sim = dense(200, 10);
    let mut s = CondensedScratch::default();
    let a = sim.condensed_tangent(KEEP_GEO, &mut s).unwrap();
    let b = sim.condensed_tangent(KEEP_GEO, &mut s).unwrap();
    assert_eq!(s.analyses, 1);
    assert_eq!(a, b);
    assert!(a.report.residual < 1e-8, "{:?}", a.report);
}

/// One output row of path.csv as a map from column to value.
fn last_row(dir: &std::path::Path) -> std::collections::HashMap<String, f64> {
    let t = std::fs::read_to_string(dir.join("path.csv")).unwrap();
    let mut lines = t.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(str::to_string).collect();
    let last = lines.last().unwrap();
    head.into_iter().zip(last.split(',').map(|v| v.parse().unwrap_or(f64::NAN))).collect()
}

fn first_row_b(dir: &std::path::Path) -> Tensor4 {
    let t = std::fs::read_to_string(dir.join("path.csv")).unwrap();
    let mut lines = t.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<f64> = lines.next().unwrap().split(',').map(|v| v.parse().unwrap_or(f64::NAN)).collect();
    let mut b = [0.0; 16];
    for (i, j, k, l) in itertools_ijkl() {
        let c = head.iter().position(|h| *h == format!("B{}{}{}{}", i + 1, j + 1, k + 1, l + 1)).unwrap();
        b[8 * i + 4 * j + 2 * k + l] = row[c];
    }
    b
}

fn itertools_ijkl() -> impl Iterator<Item = (usize, usize, usize, usize)> {
    (0..16).map(|m| (m >> 3 & 1, m >> 2 & 1, m >> 1 & 1, m & 1))
}

/// (b) On a prepared packing at rest (μ_prep = 0: no contact at its Coulomb limit), the condensed
/// tangent (keep_kt, geometric) equals the converged perturbation tangent (every run relaxed to
/// 1e-8, ε = 2e-7, far below any change of contact status) within 1 % in the Frobenius norm with
/// det Q(θ) within 2 % of its range at every θ, and predicts the central difference of two relaxed
/// increments ±h·G along a general non-symmetric G (the packing's residual motion cancels) within
/// 2 %. Run through the CLI, as a user would.
#[test]
fn the_condensed_tangent_is_the_relaxed_response_of_a_packing_at_rest() {
    let d = tmp_dir("condensed", "at_rest");
    let pk = d.join("pk.json");
    let o = bin().args(["prepare", "--n", "200", "--seed", "5", "--out"]).arg(&pk).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let base: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/tangent_biaxial_400.json")).unwrap(),
    )
    .unwrap();
    let g = [[0.12, -0.1], [0.08, -0.1]];
    let scene = |name: &str, tangent: Option<serde_json::Value>, sign: f64, h: f64, relax: bool| {
        let mut s = base.clone();
        let m = s.as_object_mut().unwrap();
        m.remove("description");
        m.insert("packing".into(), "pk.json".into());
        s["sample"]["n"] = 200.into();
        s["sample"]["seed"] = 5.into();
        s["loading"]["g0"] = serde_json::json!([[sign * g[0][0], sign * g[0][1]], [sign * g[1][0], sign * g[1][1]]]);
        s["loading"]["alpha_end"] = h.into();
        s["loading"]["output_every"] = h.into();
        match tangent {
            Some(t) => s["tangent"] = t,
            None => {
                s.as_object_mut().unwrap().remove("tangent");
            }
        }
        if relax {
            s["loading"]["relax_at_output"] = true.into();
            s["loading"]["inertial_number"] = 1e-4.into();
            s["loading"]["equilibrium"] =
                serde_json::json!({"unbalanced": 1e-8, "stress": 1e-6, "check_every": 100, "max_steps": 5000000});
        }
        let f = d.join(format!("{name}.json"));
        std::fs::write(&f, serde_json::to_string(&s).unwrap()).unwrap();
        let out = d.join(format!("o_{name}"));
        let o = bin().arg("rev").arg(&f).arg("--out").arg(&out).output().unwrap();
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        out
    };
    let mut fd_t = base["tangent"].clone();
    fd_t["every"] = 1.into();
    fd_t["df"] = 0.001.into();
    fd_t["eps"] = 2e-7.into();
    fd_t["unbalanced"] = 1e-8.into();
    let fd = first_row_b(&scene("fd", Some(fd_t), 1.0, 1e-4, false));
    let cond_t = serde_json::json!({"every": 1, "kind": "condensed", "sliding": "keep_kt", "geometric": true});
    let bc = first_row_b(&scene("cond", Some(cond_t), 1.0, 1e-4, false));
    assert!(bc.iter().all(|v| v.is_finite()));
    let e1 = norm(&sub(&bc, &fd)) / norm(&fd);
    let (qc, qf): (Vec<f64>, Vec<f64>) = (0..180)
        .map(|k| (k as f64).to_radians())
        .map(|t| (femxdem::material::det_q(&bc, t), femxdem::material::det_q(&fd, t)))
        .unzip();
    let range = qf.iter().fold(0f64, |a, v| a.max(v.abs()));
    let eq = qc.iter().zip(&qf).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / range;
    let (up, dn) = (last_row(&scene("up", None, 1.0, 1e-5, true)), last_row(&scene("dn", None, -1.0, 1e-5, true)));
    let m = |r: &std::collections::HashMap<String, f64>, p: &str| {
        Mat2::new(r[&format!("{p}11")], r[&format!("{p}12")], r[&format!("{p}21")], r[&format!("{p}22")])
    };
    let (df, dp) = ((m(&up, "F") - m(&dn, "F")) / 2.0, (m(&up, "P") - m(&dn, "P")) / 2.0);
    let e2 = (contract(&bc, &df) - dp).norm() / dp.norm();
    eprintln!("condensed vs converged perturbation {e1:.2e}, det Q(θ) {eq:.2e} of its range; vs relaxed ±h increments {e2:.2e}");
    assert!(e1 <= 0.01, "Frobenius {e1}");
    assert!(eq <= 0.02, "det Q {eq}");
    assert!(e2 <= 0.02, "relaxed increments {e2}");
}

fn sub(a: &Tensor4, b: &Tensor4) -> Tensor4 {
    let mut c = *a;
    c.iter_mut().zip(b).for_each(|(x, y)| *x -= y);
    c
}

/// (f) An FE² run whose Newton and det Q use the condensed tangent gives the same bytes (every
/// output but the wall-time column) on one thread and on two.
#[test]
fn condensed_fe2_runs_are_bitwise_identical_for_any_thread_count() {
    let d = tmp_dir("condensed", "threads");
    let mut p: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/fe2_biaxial_yade.json")).unwrap(),
    )
    .unwrap();
    p["mesh"]["rectangle"]["cells"] = serde_json::json!([1, 2]);
    p["material"]["rev"]["sample"]["n"] = 100.into();
    p["material"]["rev"]["tangent"] = serde_json::json!({"kind": "condensed", "sliding": "coulomb", "geometric": true});
    p["material"]["rev"]["detq_tangent"] =
        serde_json::json!({"kind": "condensed", "sliding": "keep_kt", "geometric": true});
    p["steps"] = 3.into();
    p["output_every"] = 1.into();
    let f = d.join("p.json");
    std::fs::write(&f, serde_json::to_string(&p).unwrap()).unwrap();
    let run = |t: &str| {
        let out = d.join(format!("o{t}"));
        let o = bin().arg("fe2").arg(&f).arg("--out").arg(&out).args(["--threads", t]).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let reaction = std::fs::read_to_string(out.join("reaction.csv")).unwrap();
        let reaction: Vec<String> = reaction.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect();
        (reaction, std::fs::read(out.join("gauss.csv")).unwrap())
    };
    let (r1, g1) = run("1");
    let (r2, g2) = run("2");
    assert_eq!(r1, r2);
    assert!(g1 == g2, "gauss.csv differs between 1 and 2 threads");
    assert!(r1.len() >= 4);
}

/// `femxdem probe` writes, per probed row, h and direction, ΔF, ΔP and each kind's error, and per
/// row and kind the tangent; the condensed tangent of a packing at rest predicts a small relaxed
/// drive (the first row) within 5 %; bad options are input errors naming the option.
#[test]
fn the_probe_writes_each_kinds_prediction_error() {
    let d = tmp_dir("condensed", "probe");
    let mut s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/biaxial_isochoric_400.json")).unwrap(),
    )
    .unwrap();
    s["sample"]["n"] = 100.into();
    s["loading"]["alpha_end"] = 0.02.into();
    let f = d.join("s.json");
    std::fs::write(&f, serde_json::to_string(&s).unwrap()).unwrap();
    let out = d.join("o");
    let run = |extra: &[&str]| bin().arg("probe").arg(&f).arg("--out").arg(&out).args(extra).output().unwrap();
    let o = run(&["--every-rows", "2", "--h", "1e-5,1e-4", "--kinds", "affine_keep,condensed_keep_geo"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let probe = std::fs::read_to_string(out.join("probe.csv")).unwrap();
    let head: Vec<&str> = probe.lines().next().unwrap().split(',').collect();
    assert_eq!(&head[head.len() - 2..], ["err_affine_keep", "err_condensed_keep_geo"]);
    // 2 probed rows (0 and 2) × 2 strains × 2 directions.
    assert_eq!(probe.lines().count(), 1 + 8);
    let first: Vec<f64> = probe.lines().nth(1).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert!(first[first.len() - 1] < 0.05, "condensed error at rest {}", first[first.len() - 1]);
    let tangents = std::fs::read_to_string(out.join("tangents.csv")).unwrap();
    assert_eq!(tangents.lines().count(), 1 + 4);
    for (args, field) in [
        (&["--h", "0"][..], "--h"),
        (&["--kinds", "nonsense"][..], "--kinds"),
        (&["--every-rows", "0"][..], "--every-rows"),
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{}", stderr(&o));
    }
}
