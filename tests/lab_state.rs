//! Lab states (`io::lab_state`, `femxdem condense`): a state written in lab coordinates by another
//! code, read back onto its packing, is the same state, and its condensed tangent is the one
//! femxdem computes for it.

mod common;
use common::*;
use femxdem::dem::condensed::static_forces;
use femxdem::dem::{CondensedOptions, CondensedScratch, Control, Simulation, Sliding, Workspace};
use femxdem::io::lab_state::LabState;
use femxdem::math::{flat, Mat2};

const KEEP_GEO: CondensedOptions = CondensedOptions { sliding: Sliding::KeepKt, geometric: true };

/// The lab state a writer would give for `sim` (whose F is relative to the packing's cell).
fn lab_state_json(sim: &Simulation) -> serde_json::Value {
    let file = femxdem::io::packing::to_file(sim, 1.0, "");
    serde_json::json!({
        "format": "femxdem-lab-state-1", "code": "test", "alpha": 0.0,
        "f": flat(&sim.cell.f), "unbalanced": 0.0, "stress": flat(&sim.stress),
        "lab": serde_json::to_value(&file.lab).unwrap(),
    })
}

fn rel(a: &[f64; 16], b: &[f64; 16]) -> f64 {
    let d: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let n: f64 = a.iter().map(|x| x * x).sum();
    (d / n).sqrt()
}

/// A sheared state with developed tangential springs, written as a lab state and read onto its
/// packing, has the same contacts, forces, stress and condensed tangent, to round-off.
#[test]
fn a_state_read_back_from_the_lab_is_the_same_state() {
    let base = dense(200, 10);
    let mut moved = base.clone();
    let f = Mat2::new(1.004, 0.001, -0.0005, 0.996);
    moved.cell.f = f;
    moved.set_control(Control::hold(f));
    moved.steps(&mut Workspace::default(), 1500).unwrap();
    let moved = static_forces(&moved);
    assert!(moved.nlist.pairs.iter().filter(|p| p.fnorm > 0.0 && p.ft != 0.0).count() > 100, "springs developed");
    let v = lab_state_json(&moved);
    let st: LabState = serde_json::from_value(v).unwrap();
    let (got, rep) = st.onto(&base, "(test)").unwrap();
    assert_eq!(rep.matched, rep.contacts);
    assert_eq!(rep.extra, 0);
    assert!(rep.fn_diff < 1e-9, "{rep:?}");
    assert!(rep.stress_diff < 1e-10, "{rep:?}");
    assert_eq!(got.cell.f, f);
    let mut s = CondensedScratch::default();
    let want = moved.condensed_tangent(KEEP_GEO, &mut s).unwrap().b;
    let b = got.condensed_tangent(KEEP_GEO, &mut CondensedScratch::default()).unwrap().b;
    assert!(rel(&b, &want) < 1e-8, "{:e}", rel(&b, &want));
}

/// `femxdem condense` on the lab view of a prepared packing (at rest below the tangent's
/// unbalanced ratio, so a path's first condensed row condenses it as it is) gives the first row
/// of `femxdem rev`; bad states and scenes are input errors (exit 2) naming the field.
#[test]
fn condense_gives_the_paths_own_tangent_and_refuses_bad_states() {
    let d = tmp_dir("lab_state", "cli");
    let pk = d.join("packing.json");
    let o = bin().args(["prepare", "--n", "100", "--seed", "4", "--out"]).arg(&pk).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let mut s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/biaxial_isochoric_400.json")).unwrap(),
    )
    .unwrap();
    s["sample"]["n"] = 100.into();
    s["packing"] = pk.display().to_string().into();
    s["loading"]["alpha_end"] = 0.01.into();
    s["tangent"] = serde_json::json!({"every": 1, "kind": "condensed", "unbalanced": 1e-3});
    let scene = d.join("s.json");
    std::fs::write(&scene, serde_json::to_string(&s).unwrap()).unwrap();
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(d.join("rev")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let path = std::fs::read_to_string(d.join("rev/path.csv")).unwrap();
    let head: Vec<&str> = path.lines().next().unwrap().split(',').collect();
    let first: Vec<&str> = path.lines().nth(1).unwrap().split(',').collect();
    let col = |name: &str, row: &[&str]| row[head.iter().position(|h| *h == name).unwrap()].parse::<f64>().unwrap();

    let (sim, _) = femxdem::io::packing::read(&pk).unwrap();
    let state = d.join("state.json");
    std::fs::write(&state, serde_json::to_string(&lab_state_json(&sim)).unwrap()).unwrap();
    let table = d.join("condensed.csv");
    let run = |sc: &std::path::Path, st: &std::path::Path| {
        bin().arg("condense").arg(sc).arg(st).arg("--out").arg(&table).output().unwrap()
    };
    let o = run(&scene, &state);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = std::fs::read_to_string(&table).unwrap();
    let th: Vec<&str> = t.lines().next().unwrap().split(',').collect();
    let tr: Vec<&str> = t.lines().nth(1).unwrap().split(',').collect();
    let tcol = |name: &str| tr[th.iter().position(|h| *h == name).unwrap()].parse::<f64>().unwrap();
    assert_eq!(tcol("contacts"), tcol("matched"));
    for c in ["B1111", "B1122", "B1212", "B2222", "detq_min"] {
        let (a, b) = (tcol(c), col(c, &first));
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{c}: condense {a}, path {b}");
    }

    let mut bad = lab_state_json(&sim);
    bad["lab"]["radius"][0] = 7.0.into();
    let bad_state = d.join("bad.json");
    std::fs::write(&bad_state, serde_json::to_string(&bad).unwrap()).unwrap();
    let o = run(&scene, &bad_state);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("lab.radius[0]"), "{}", stderr(&o));

    let mut bad = lab_state_json(&sim);
    bad["f"] = serde_json::json!([1.1, 0.0, 0.0, 1.0]);
    std::fs::write(&bad_state, serde_json::to_string(&bad).unwrap()).unwrap();
    let o = run(&scene, &bad_state);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("lab.cell"), "{}", stderr(&o));

    s["tangent"] = serde_json::json!({"every": 1, "kind": "contact_stiffness"});
    let scene2 = d.join("s2.json");
    std::fs::write(&scene2, serde_json::to_string(&s).unwrap()).unwrap();
    let o = run(&scene2, &state);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("tangent.kind"), "{}", stderr(&o));
}
