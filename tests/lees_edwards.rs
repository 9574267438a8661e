//! Lees–Edwards-style remaps of a sheared periodic cell: past the reduced skew
//! `|a1·a2| > ½min(|a1|², |a2|²)` the lattice basis becomes the Lagrange–Gauss reduced one,
//! `h0 ← h0·M`, with F untouched. The remap changes nothing physical (branch vectors, forces,
//! stress, lab kinematics), lets a periodic simple shear run far past the width limit of the
//! unreduced cell (F12 ≈ 6.4 at N = 100), and is bitwise reproducible across a checkpoint.

mod common;
use common::*;
use femxdem::dem::cell::{is_reduced, lattice_reduction};
use femxdem::dem::measure::{elastic_energy, fluctuations, kinetic_energy};
use femxdem::dem::neighbours::perpendicular_widths;
use femxdem::dem::{Simulation, Sliding, Workspace};
use femxdem::math::{Mat2, Vec2};

/// A prepared N-disc packing on the shipped simple-shear control (`shear_400`: σyy held at
/// −σ0, F11 = 1, F21 = 0) with F12 = α, to `alpha_end`, at inertial number `inertial`.
fn shearing(n: u32, seed: u64, alpha_end: f64, inertial: f64) -> Simulation {
    let mut sim = dense(n, seed);
    let mut scene = femxdem::io::scene::Scene::parse(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/shear_400.json")).unwrap(),
        "shear_400.json",
    )
    .unwrap();
    scene.loading.g0 = [[0.0, 1.0], [0.0, 0.0]];
    scene.loading.alpha_end = alpha_end;
    scene.loading.inertial_number = inertial;
    femxdem::rev::path::start_path(&mut sim, &scene.path_spec()).unwrap();
    sim
}

/// Steps until the basis is skewed past the reduced skew (the remap waits for the next
/// neighbour rebuild, so such instants exist): the state just before a remap.
fn to_first_unreduced(sim: &mut Simulation, ws: &mut Workspace) {
    let h0 = sim.cell.h0;
    while is_reduced(&sim.cell.h()) {
        sim.step(ws).unwrap();
    }
    assert_eq!(sim.cell.h0, h0, "no remap yet");
}

fn max_abs(m: &Mat2) -> f64 {
    m.abs().max()
}

/// Nearest-image lab difference of two positions in lattice `h`.
fn lattice_diff(h: &Mat2, a: Vec2, b: Vec2) -> Vec2 {
    let u = h.try_inverse().unwrap() * (b - a);
    h * Vec2::new(u.x - u.x.round(), u.y - u.y.round())
}

/// The touching pairs as (i, j, lab branch, fn, ft), for matching across a change of basis.
fn touching(sim: &Simulation) -> Vec<(u32, u32, Vec2, f64, f64)> {
    let h = sim.cell.h();
    let p = &sim.particles;
    let mut v: Vec<_> = sim
        .nlist
        .pairs
        .iter()
        .filter(|q| q.fnorm > 0.0)
        .map(|q| {
            let k = Vec2::new(q.image[0] as f64, q.image[1] as f64);
            (q.i, q.j, h * (p.s[q.j as usize] + k - p.s[q.i as usize]), q.fnorm, q.ft)
        })
        .collect();
    v.sort_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.x.total_cmp(&b.2.x)));
    v
}

/// Largest relative difference of the contact forces of two states of the same network, pairs
/// matched by (i, j) and lab branch (a self-image pair may appear from its other end).
fn contact_difference(a: &Simulation, b: &Simulation, len: f64) -> f64 {
    let (ta, tb) = (touching(a), touching(b));
    assert_eq!(ta.len(), tb.len(), "the same contacts");
    let fmax = ta.iter().map(|c| c.3.hypot(c.4)).fold(0.0, f64::max);
    let mut worst = 0.0f64;
    for c in &ta {
        let m = tb
            .iter()
            .find(|d| d.0 == c.0 && d.1 == c.1 && ((d.2 - c.2).norm() < 1e-8 * len || (d.2 + c.2).norm() < 1e-8 * len))
            .unwrap_or_else(|| panic!("contact ({}, {}) at {:?} lost", c.0, c.1, c.2));
        worst = worst.max((m.3 - c.3).abs().max((m.4 - c.4).abs()) / fmax);
    }
    worst
}

/// The remap itself is exact: at one instant, every disc's lab position, velocity and
/// acceleration, every pair's branch vector, normal and tangential force, the stored energies
/// and the contact stiffness are unchanged (to 1e-12 relative), F is untouched bitwise and the
/// new basis is reduced with det M = +1; one step later the Love stress, the net forces, the
/// contact forces, the kinematics and the displacement fluctuations from the common start
/// agree with those of the unremapped state (to 1e-11: forces come from overlaps, where
/// round-off in the branch is amplified by |l|/δ ~ 1e3).
#[test]
fn remap_changes_nothing_physical() {
    let mut sim = shearing(100, 3, 2.0, 1e-2);
    let mut ws = Workspace::default();
    to_first_unreduced(&mut sim, &mut ws);
    let a = sim.clone();
    let mut b = sim.clone();
    let m = lattice_reduction(&a.cell.h()).expect("a remap is due");
    assert_eq!(m.0[0][0] * m.0[1][1] - m.0[0][1] * m.0[1][0], 1, "det M = +1");
    assert!(b.reduce_lattice());
    assert!(is_reduced(&b.cell.h()) && b.nlist.stale);
    assert_eq!(b.cell.f, a.cell.f, "F is untouched");
    assert_eq!(b.cell.fdot, a.cell.fdot);
    assert!(!b.clone().reduce_lattice(), "a reduced basis stays");
    let (ha, hb) = (a.cell.h(), b.cell.h());
    let (hda, hdb) = (a.cell.hdot(), b.cell.hdot());
    let len = a.cell.area().sqrt();
    let (pa, pb) = (&a.particles, &b.particles);
    let vmax = (0..a.n()).map(|i| (hda * pa.s[i] + ha * pa.s1[i]).norm()).fold(0.0, f64::max);
    let amax = (0..a.n()).map(|i| (ha * pa.s2[i]).norm()).fold(0.0, f64::max);
    let (mut dx, mut dv, mut dacc) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..a.n() {
        dx = dx.max((hb * pb.s[i] - ha * pa.s[i]).norm() / len);
        dv = dv.max((hdb * pb.s[i] + hb * pb.s1[i] - hda * pa.s[i] - ha * pa.s1[i]).norm() / vmax);
        dacc = dacc.max((hb * pb.s2[i] - ha * pa.s2[i]).norm() / amax);
        assert_eq!((pa.th[i], pa.th1[i]), (pb.th[i], pb.th1[i]));
    }
    let mut dbranch = 0.0f64;
    let mut flipped = 0;
    for (qa, qb) in a.nlist.pairs.iter().zip(&b.nlist.pairs) {
        assert_eq!((qa.i, qa.j, qa.fnorm, qa.ft, qa.cn), (qb.i, qb.j, qb.fnorm, qb.ft, qb.cn));
        let branch = |sim: &Simulation, q: &femxdem::dem::neighbours::Pair| {
            let p = &sim.particles;
            let k = Vec2::new(q.image[0] as f64, q.image[1] as f64);
            sim.cell.h() * (p.s[q.j as usize] + k - p.s[q.i as usize])
        };
        let (la, mut lb) = (branch(&a, qa), branch(&b, qb));
        if qa.i == qa.j && (lb + la).norm() < (lb - la).norm() {
            lb = -lb;
            flipped += 1;
        }
        dbranch = dbranch.max((lb - la).norm() / la.norm());
    }
    let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(1e-300);
    let de = rel(elastic_energy(&a), elastic_energy(&b)).max(rel(kinetic_energy(&a), kinetic_energy(&b)));
    let (ba, bb) = (a.contact_stiffness(Sliding::KeepKt), b.contact_stiffness(Sliding::KeepKt));
    let bmax = ba.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let db = ba.iter().zip(&bb).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max) / bmax;
    eprintln!(
        "remap at F12 = {:.4} (M = {:?}): max relative change x {dx:.1e}, v {dv:.1e}, s̈ {dacc:.1e}, \
         branch {dbranch:.1e} ({} pairs, {flipped} self-image flipped), energies {de:.1e}, B {db:.1e}",
        a.cell.f[(0, 1)],
        m.0,
        a.nlist.pairs.len()
    );
    for (what, d) in [("x", dx), ("v", dv), ("s̈", dacc), ("branch", dbranch), ("energy", de), ("B", db)] {
        assert!(d < 1e-12, "{what} changed by {d:e}");
    }
    // One step on: the unremapped state keeps its list, the remapped one rebuilds (and wraps).
    let (mut a1, mut b1) = (a.clone(), b.clone());
    a1.step(&mut ws).unwrap();
    b1.step(&mut Workspace::default()).unwrap();
    assert_eq!(b1.cell.h0, b.cell.h0, "no second remap");
    let ds = max_abs(&(b1.stress - a1.stress)) / max_abs(&a1.stress);
    // Net forces are small differences of contact forces: measured against the largest of those.
    let fmax = a1.nlist.pairs.iter().map(|q| q.fnorm.hypot(q.ft)).fold(0.0, f64::max);
    let dnet = a1.net.force.iter().zip(&b1.net.force).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max) / fmax;
    let dc = contact_difference(&a1, &b1, len);
    let (h1a, h1b) = (a1.cell.h(), b1.cell.h());
    let mut dx1 = 0.0f64;
    for i in 0..a1.n() {
        dx1 = dx1.max(lattice_diff(&h1b, h1a * a1.particles.s[i], h1b * b1.particles.s[i]).norm() / len);
    }
    // Displacement fluctuations across the remap (the tangent's measure) see no remap either.
    let (fa, fb) = (fluctuations(&a, &a1), fluctuations(&a, &b1));
    let fl = fa.iter().map(|d| d.norm()).fold(0.0, f64::max);
    // Against the cell size, as positions (one step's fluctuation is ~1e-6 of it).
    let dfl = fa.iter().zip(&fb).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max) / len;
    eprintln!(
        "one step later: Love stress {ds:.1e}, net forces {dnet:.1e}, contact forces {dc:.1e}, x {dx1:.1e}, \
         fluctuations {dfl:.1e} (largest {:.1e} of the cell)",
        fl / len
    );
    // Forces come from overlaps δ = r_i + r_j − |l| ~ 1e-3|l|: round-off in l is ~1e3 larger in δ.
    for (what, d) in [("stress", ds), ("net force", dnet), ("contact force", dc), ("x", dx1), ("fluctuation", dfl)] {
        assert!(d < 1e-11, "{what} after a step changed by {d:e}");
    }
}

/// Periodic simple shear of N = 100 (σyy held at −σ0) to γ = F12 = 12 at I = 1e-2, far past
/// F12 ≈ 6.4 where the unreduced cell's narrowest width drops below 2R_max + skin: one remap
/// per unit of shear, no error, the contact list equal to brute force after every remap and at
/// the end, and the Love stress continuous across every remap (its jump over the remap step no
/// larger than the largest step-to-step change in the 200 steps around it).
#[test]
fn periodic_shear_runs_far_past_the_unreduced_limit() {
    let gamma_end = 12.0;
    let mut sim = shearing(100, 3, gamma_end, 1e-2);
    let h0_start = sim.cell.h0;
    let mut ws = Workspace::default();
    let mut diffs: Vec<f64> = Vec::new();
    let mut remaps: Vec<(usize, f64)> = Vec::new();
    let mut prev = sim.stress;
    while sim.control.alpha < gamma_end {
        let h0 = sim.cell.h0;
        sim.step(&mut ws).unwrap_or_else(|e| panic!("F12 = {}: {e}", sim.cell.f[(0, 1)]));
        diffs.push(max_abs(&(sim.stress - prev)));
        prev = sim.stress;
        if sim.cell.h0 != h0 {
            remaps.push((diffs.len() - 1, sim.cell.f[(0, 1)]));
            assert!(is_reduced(&sim.cell.h()));
            assert_eq!(listed_touching(&sim), brute_touching(&sim), "after the remap at F12 = {}", sim.cell.f[(0, 1)]);
        }
    }
    let f12 = sim.cell.f[(0, 1)];
    assert!(f12 >= gamma_end - 1e-9, "F12 = {f12}");
    assert_eq!(listed_touching(&sim), brute_touching(&sim), "at the end");
    let m = femxdem::dem::measure(&sim);
    assert!(m.p > 0.0 && m.q.is_finite(), "p = {}, q = {}", m.p, m.q);
    assert!((0.5..2.0).contains(&-sim.stress[(1, 1)]), "σyy = {} (held at −1)", sim.stress[(1, 1)]);
    // The unreduced cell would have stopped the search long before.
    let cut = 2.0 * sim.particles.max_radius() + sim.nlist.skin;
    let wd = perpendicular_widths(&(sim.cell.f * h0_start));
    assert!(wd[0].min(wd[1]) < cut / 1.5, "the unreduced widths {wd:?} against 2R_max + skin = {cut}");
    assert!(remaps.len() >= 11, "{} remaps: {remaps:?}", remaps.len());
    let mut worst = 0.0f64;
    for &(k, at) in &remaps {
        let around = diffs[k.saturating_sub(100)..(k + 101).min(diffs.len())]
            .iter()
            .enumerate()
            .filter(|&(j, _)| j + k.saturating_sub(100) != k)
            .map(|(_, d)| *d);
        let (noise, mut sorted): (f64, Vec<f64>) = (around.clone().fold(0.0, f64::max), around.collect());
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        eprintln!(
            "remap at F12 = {at:.4} (step {k}): stress jump {:.2e}, step-to-step change around it: median {median:.2e}, max {noise:.2e}",
            diffs[k]
        );
        assert!(diffs[k] <= noise, "stress jump {:e} at the remap at F12 = {at}, noise up to {noise:e}", diffs[k]);
        worst = worst.max(diffs[k] / median);
    }
    eprintln!(
        "shear to γ = {f12:.3} in {} steps: {} remaps, worst jump/median change {worst:.2}, q/p = {:.3}, p = {:.3}, \
         σyy = {:.3}, F22 = {:.3}, {} rebuilds; unreduced widths {:.3} against 2R_max + skin = {cut:.3}",
        diffs.len(),
        remaps.len(),
        m.q_over_p,
        m.p,
        sim.stress[(1, 1)],
        sim.cell.f[(1, 1)],
        sim.nlist.builds,
        wd[0].min(wd[1])
    );
}

/// A run through remaps is bitwise reproducible, and a state saved and reloaded (the
/// checkpoint's JSON) just before a remap, or between two, continues to the same bits as the
/// uninterrupted run.
#[test]
fn remaps_are_reproducible_and_resume_bitwise() {
    let start = shearing(100, 5, 3.0, 1e-2);
    let gamma = 2.2;
    let run = |mut sim: Simulation, save_at: &dyn Fn(&Simulation) -> bool| -> (Simulation, usize, bool) {
        let mut ws = Workspace::default();
        let mut saved = false;
        let mut remaps = 0;
        while sim.control.alpha < gamma {
            if !saved && save_at(&sim) {
                let text = serde_json::to_string(&sim).unwrap();
                sim = serde_json::from_str(&text).unwrap();
                sim.after_load();
                ws = Workspace::default();
                saved = true;
            }
            let h0 = sim.cell.h0;
            sim.step(&mut ws).unwrap();
            remaps += usize::from(sim.cell.h0 != h0);
        }
        (sim, remaps, saved)
    };
    let json = |s: &Simulation| serde_json::to_string(s).unwrap();
    let (a, remaps, _) = run(start.clone(), &|_| false);
    assert!(remaps >= 2, "{remaps} remaps");
    let (b, _, _) = run(start.clone(), &|_| false);
    assert_eq!(json(&a), json(&b), "two runs differ");
    // Just before the first remap (skewed past the threshold, not yet remapped).
    let h0 = start.cell.h0;
    let (c, _, saved) = run(start.clone(), &move |s: &Simulation| !is_reduced(&s.cell.h()) && s.cell.h0 == h0);
    assert!(saved);
    assert_eq!(json(&a), json(&c), "resumed just before a remap");
    // Between the first and the second remap.
    let (d, _, saved) = run(start.clone(), &|s: &Simulation| s.cell.f[(0, 1)] > 1.0);
    assert!(saved);
    assert_eq!(json(&a), json(&d), "resumed between remaps");
    eprintln!(
        "{remaps} remaps to γ = {:.3}, {} steps: bitwise equal uninterrupted, resumed before a remap and between two",
        a.cell.f[(0, 1)],
        a.step
    );
}

/// `femxdem rev` on a simple shear of N = 100 to F12 = 1.7 (two remaps): stopped in chunks
/// with `--max-rows` and resumed from its checkpoints, it writes the same `path.csv` and
/// `final.json`, byte for byte, as the uninterrupted run; the final state's basis is remapped.
#[test]
fn cli_run_in_chunks_across_remaps_equals_uninterrupted_run() {
    let dir = std::env::temp_dir().join(format!("femxdem-test-{}-lees-edwards", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(include_str!("../examples/shear_400.json")).unwrap();
    v["sample"]["n"] = 100.into();
    v["sample"]["seed"] = 3.into();
    v["loading"]["g0"] = serde_json::json!([[0.0, 1.0], [0.0, 0.0]]);
    v["loading"]["alpha_end"] = 1.7.into();
    v["loading"]["output_every"] = 0.1.into();
    v["loading"]["inertial_number"] = 1e-2.into();
    let scene = dir.join("shear100.json");
    std::fs::write(&scene, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    let bin = || std::process::Command::new(env!("CARGO_BIN_EXE_femxdem"));
    let (full, part) = (dir.join("full"), dir.join("part"));
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&full).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&part).args(["--max-rows", "6"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let o =
        bin().arg("rev").arg(&scene).arg("--out").arg(&part).args(["--resume", "--max-rows", "7"]).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&part).arg("--resume").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["path.csv", "final.json"] {
        assert_eq!(std::fs::read(full.join(f)).unwrap(), std::fs::read(part.join(f)).unwrap(), "{f}");
    }
    let state = |f: &str| -> serde_json::Value {
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(full.join(f)).unwrap()).unwrap()["state"]["cell"]
            .clone()
    };
    let (prepared, last) = (state("prepared.json"), state("final.json"));
    assert_eq!(last["f"][2].as_f64(), Some(1.7), "F12 at the end: {}", last["f"]);
    assert_ne!(prepared["h0"], last["h0"], "the basis was remapped");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Only periodic cells are remapped: a wall box's basis is its walls. A reduced periodic cell,
/// or one of any shear that the reduction leaves as it is, keeps its bits.
#[test]
fn wall_boxes_and_reduced_cells_are_left_alone() {
    let mut sim = triangular(6, 6, 1.0, 0.5, law(1000.0, 0.7, 0.5, true), 0.05);
    sim.cell.f = Mat2::new(1.0, 0.8, 0.0, 1.0);
    let mut walls = sim.clone();
    walls.boundary = femxdem::dem::Boundary::Walls { mu: 0.0 };
    assert!(!walls.reduce_lattice());
    assert_eq!(walls.cell.h0, sim.cell.h0);
    sim.cell.f = Mat2::new(1.0, 0.3, 0.0, 1.0);
    let before = serde_json::to_string(&sim).unwrap();
    assert!(!sim.reduce_lattice());
    assert_eq!(serde_json::to_string(&sim).unwrap(), before);
}
