//! Integrity of resumed and reused results: each test reproduces a defect once found by a
//! probe of the CLI and checks that it is gone. A resume or a reuse must never hand back
//! stale results, and a killed run must never leave a file that looks complete.

mod common;
use common::{bin, stderr, tmp_dir};

use std::path::{Path, PathBuf};
use std::process::Command;

/// A 100-disc scene whose path is long enough to be interrupted.
fn scene(dir: &Path, name: &str, edit: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(include_str!("../examples/biaxial_isochoric_400.json")).unwrap();
    v["sample"]["n"] = 100.into();
    v["loading"]["alpha_end"] = 0.4.into();
    v["loading"]["output_every"] = 0.005.into();
    edit(&mut v);
    let f = dir.join(name);
    std::fs::write(&f, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    f
}

fn ensemble(scene: &Path, out: &Path, resume: bool) -> Command {
    let mut c = bin();
    c.arg("ensemble").arg(scene).args(["--sizes", "100", "--samples", "2", "--out"]).arg(out);
    if resume {
        c.arg("--resume");
    }
    c
}

fn rows_in(p: &Path) -> usize {
    std::fs::read_to_string(p).map(|t| t.lines().count()).unwrap_or(0)
}

/// Re-running into a finished ensemble folder and killing the run used to leave the old
/// `final.json` beside a new, truncated `path.csv`; the resume then reused the sample and cut
/// `ensemble.csv` short. Now a fresh run clears a sample's outputs first, `path.csv` appears only
/// when complete, and the killed-then-resumed ensemble equals the uninterrupted one.
#[test]
fn a_killed_rerun_of_a_finished_ensemble_resumes_to_the_same_tables() {
    let dir = tmp_dir("integrity", "stale");
    let sc = scene(&dir, "ens.json", |_| {});
    let e1 = dir.join("E1");
    let o = ensemble(&sc, &e1, false).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let es = dir.join("ES");
    let o = Command::new("cp").arg("-r").arg(&e1).arg(&es).output().unwrap();
    assert!(o.status.success());
    let mut child = ensemble(&sc, &es, false)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill once a sample is part-way: its table (still `path.csv.part`) holds a few rows.
    let part = es.join("N100/s0/path.csv.part");
    let t0 = std::time::Instant::now();
    while rows_in(&part) < 4 && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(rows_in(&part) >= 4, "the run was not caught part-way");
    assert!(!es.join("N100/s0/final.json").exists(), "a killed sample must not look finished");
    assert!(!es.join("N100/s0/path.csv").exists(), "a killed sample has no complete-looking path.csv");
    let o = ensemble(&sc, &es, true).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["ensemble.csv", "N100/s0/path.csv", "N100/s1/path.csv"] {
        assert_eq!(std::fs::read(e1.join(f)).unwrap(), std::fs::read(es.join(f)).unwrap(), "{f} differs");
    }
}

/// `ensemble --resume` used to reuse every finished sample whatever the scene said now; a
/// changed scene is now refused (exit 2) naming the field that differs.
#[test]
fn an_ensemble_resume_with_a_changed_scene_is_refused() {
    let dir = tmp_dir("integrity", "changed");
    let sc = scene(&dir, "ens.json", |v| v["loading"]["alpha_end"] = 0.05.into());
    let e = dir.join("E");
    assert!(ensemble(&sc, &e, false).output().unwrap().status.success());
    let same = ensemble(&sc, &e, true).output().unwrap();
    assert!(same.status.success(), "the same scene reuses its samples: {}", stderr(&same));
    for (name, field, edit) in [
        (
            "mu.json",
            "contact.mu",
            Box::new(|v: &mut serde_json::Value| v["contact"]["mu"] = 0.3.into())
                as Box<dyn Fn(&mut serde_json::Value)>,
        ),
        (
            "end.json",
            "loading.alpha_end",
            Box::new(|v: &mut serde_json::Value| v["loading"]["alpha_end"] = 0.06.into()),
        ),
        ("seed.json", "sample.seed", Box::new(|v: &mut serde_json::Value| v["sample"]["seed"] = 5.into())),
    ] {
        let sc2 = scene(&dir, name, |v| {
            v["loading"]["alpha_end"] = 0.05.into();
            edit(v)
        });
        let o = ensemble(&sc2, &e, true).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{name}: the message must name {field}: {}", stderr(&o));
    }
}

/// `rev --resume` used to truncate `path.csv` and rewrite it in place, so a kill during the
/// rewrite left fewer rows than the checkpoint needs and every later resume failed. The table
/// is now cut, never rewritten: whatever a kill leaves (extra rows, a half-written row, the
/// table already renamed into place) resumes to the uninterrupted result.
#[test]
fn a_rev_resume_survives_what_a_kill_can_leave() {
    let dir = tmp_dir("integrity", "rev");
    let sc = scene(&dir, "rev.json", |v| v["loading"]["alpha_end"] = 0.05.into());
    let full = dir.join("full");
    assert!(bin().arg("rev").arg(&sc).arg("--out").arg(&full).output().unwrap().status.success());
    let want = std::fs::read(full.join("path.csv")).unwrap();
    type Damage = (&'static str, fn(&Path));
    let damages: [Damage; 3] = [
        ("extra rows", |d| {
            let p = d.join("path.csv.part");
            let t = std::fs::read_to_string(&p).unwrap();
            let last = t.lines().last().unwrap().to_string();
            std::fs::write(&p, format!("{t}{last}\n{last}\n")).unwrap();
        }),
        ("a half-written row", |d| {
            let p = d.join("path.csv.part");
            let t = std::fs::read_to_string(&p).unwrap();
            std::fs::write(&p, format!("{t}123,4.5,0.0")).unwrap();
        }),
        ("the table renamed into place", |d| {
            std::fs::rename(d.join("path.csv.part"), d.join("path.csv")).unwrap();
        }),
    ];
    for (what, damage) in damages {
        let part = dir.join(what.replace(' ', "_"));
        let o = bin()
            .arg("rev")
            .arg(&sc)
            .arg("--out")
            .arg(&part)
            .args(["--max-rows", "4", "--checkpoint-seconds", "0"])
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{what}: {}", stderr(&o));
        assert!(!part.join("path.csv").exists() && !part.join("final.json").exists(), "{what}: looks finished");
        damage(&part);
        let o = bin().arg("rev").arg(&sc).arg("--out").arg(&part).arg("--resume").output().unwrap();
        assert!(o.status.success(), "{what}: {}", stderr(&o));
        assert_eq!(std::fs::read(part.join("path.csv")).unwrap(), want, "{what}: resumed path.csv differs");
        // A second resume of a finished run (no checkpoint) starts afresh and ends the same.
        let o = bin().arg("rev").arg(&sc).arg("--out").arg(&part).arg("--resume").output().unwrap();
        assert!(o.status.success(), "{what}: {}", stderr(&o));
        assert_eq!(std::fs::read(part.join("path.csv")).unwrap(), want, "{what}: rerun differs");
    }
}

/// `--sizes 100,100` used to count each sample twice and run two jobs into one folder.
#[test]
fn duplicate_sizes_or_inertial_numbers_are_refused() {
    let dir = tmp_dir("integrity", "dup");
    let sc = scene(&dir, "ens.json", |_| {});
    for args in [["--sizes", "100,100"], ["--inertial", "1e-3,0.001"]] {
        let o = bin()
            .arg("ensemble")
            .arg(&sc)
            .args(args)
            .args(["--samples", "1", "--out"])
            .arg(dir.join("o"))
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(args[0]) && stderr(&o).contains("twice"), "{}", stderr(&o));
    }
}

/// A packing that contradicts the scene (another boundary, or another size than the scene's
/// `sample.n`) used to run with exit 0 and no notice.
#[test]
fn a_packing_that_contradicts_the_scene_is_refused() {
    let dir = tmp_dir("integrity", "contra");
    let pin = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pin");
    let periodic = pin.join("packing_n100_s11.json");
    let cases: [(&str, serde_json::Value); 3] = [
        ("boundary", serde_json::json!({"packing": periodic, "boundary": {"walls": {"mu": 0.0}}})),
        ("sample.n", serde_json::json!({"packing": periodic, "sample": {"n": 400}})),
        ("boundary", serde_json::json!({"packing": pin.join("packing_walls_n100_s12.json")})),
    ];
    for (field, v) in cases {
        let f = dir.join("s.json");
        std::fs::write(&f, v.to_string()).unwrap();
        let o = bin().arg("rev").arg(&f).arg("--out").arg(dir.join("o")).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{v}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{v}: must name {field}: {}", stderr(&o));
    }
    // Consistent: the same boundary and no size stated, or the same size.
    let f = dir.join("ok.json");
    let v = serde_json::json!({"packing": periodic, "sample": {"n": 100}, "loading": {"alpha_end": 0.01, "output_every": 0.01}});
    std::fs::write(&f, v.to_string()).unwrap();
    let o = bin().arg("rev").arg(&f).arg("--out").arg(dir.join("ok")).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The α = 0 row of a loaded packing used to report unbalanced = 0 (a measurement read the
/// empty scratch of a force pass that had not run), while the same state prepared in the same
/// run reported its true ratio. Now both rows agree exactly.
#[test]
fn the_first_row_of_a_loaded_packing_equals_the_prepared_one() {
    let dir = tmp_dir("integrity", "row0");
    let sc = scene(&dir, "prep.json", |v| {
        v["loading"]["alpha_end"] = 0.01.into();
        v["loading"]["output_every"] = 0.01.into();
    });
    let a = dir.join("a");
    assert!(bin().arg("rev").arg(&sc).arg("--out").arg(&a).output().unwrap().status.success());
    let loaded = scene(&dir, "load.json", |v| {
        v["loading"]["alpha_end"] = 0.01.into();
        v["loading"]["output_every"] = 0.01.into();
        v["packing"] = a.join("prepared.json").to_string_lossy().into_owned().into();
    });
    let b = dir.join("b");
    let o = bin().arg("rev").arg(&loaded).arg("--out").arg(&b).output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let row0 = |d: &Path| {
        let t = std::fs::read_to_string(d.join("path.csv")).unwrap();
        let mut l = t.lines();
        let head: Vec<String> = l.next().unwrap().split(',').map(String::from).collect();
        let row: Vec<String> = l.next().unwrap().split(',').map(String::from).collect();
        head.into_iter().zip(row).collect::<std::collections::BTreeMap<_, _>>()
    };
    let (ra, rb) = (row0(&a), row0(&b));
    let u: f64 = ra["unbalanced"].parse().unwrap();
    assert!(u > 0.0 && u <= 1e-4, "the prepared state's unbalanced ratio {u}");
    for c in ["unbalanced", "unbalanced_torque", "sliding", "sxx", "sxy", "syy", "z", "phi"] {
        assert_eq!(ra[c], rb[c], "row 0, column {c}: prepared {} vs loaded {}", ra[c], rb[c]);
    }
}
