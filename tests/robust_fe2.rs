//! Robustness of FE² runs and their resumes: a checkpoint changed by one bit is refused, a resume
//! after an edit of a file the problem reads is refused naming the file, a resume of a changed
//! problem names the field with its old and new value (an edit of the description is no change),
//! a finished run resumes as finished, a folder of another command is refused, SIGTERM says where
//! the run stopped, a weak zone without Gauss points warns; the bounds on what a run may ask for;
//! a run records the builds that computed it and says when more than one did, or when another
//! build's finished run is reused.

mod common;
use common::{bin, stderr, tmp_dir};

use std::path::{Path, PathBuf};
use std::process::Output;

fn fe2(problem: &Path, out: &Path, extra: &[&str]) -> Output {
    bin().arg("fe2").arg(problem).arg("--out").arg(out).args(extra).output().unwrap()
}

/// A neo-Hookean block of `cells` Q4 elements compressed in `steps` steps.
fn neo(dir: &Path, name: &str, cells: [usize; 2], steps: usize, description: &str) -> PathBuf {
    let p = serde_json::json!({
        "description": description,
        "mesh": {"rectangle": {"size": [1.0, 2.0], "cells": cells, "element": "q4"}},
        "material": {"neo_hookean": {"mu": 1.0, "lambda": 2.0}},
        "dirichlet": [{"on": "bottom", "ux": 0.0, "uy": 0.0}, {"on": "top", "ux": 0.0, "uy": -0.1}],
        "steps": steps, "output_every": 0
    });
    let f = dir.join(name);
    std::fs::write(&f, serde_json::to_string_pretty(&p).unwrap()).unwrap();
    f
}

/// reaction.csv without the wall-time column.
fn reactions(out: &Path) -> Vec<String> {
    let t = std::fs::read_to_string(out.join("reaction.csv")).unwrap();
    t.lines().map(|l| l.split(',').take(6).collect::<Vec<_>>().join(",")).collect()
}

#[test]
fn a_checkpoint_changed_by_one_bit_is_refused() {
    let d = tmp_dir("robust", "flip");
    let p = neo(&d, "p.json", [2, 2], 4, "");
    let out = d.join("o");
    assert_eq!(fe2(&p, &out, &["--max-steps", "2"]).status.code(), Some(1));
    let ck = out.join("checkpoint.bin");
    let good = std::fs::read(&ck).unwrap();
    // Flip one bit in the header, in the middle and at the end: each is refused.
    for at in [5, good.len() / 2, good.len() - 1] {
        let mut b = good.clone();
        b[at] ^= 0x10;
        std::fs::write(&ck, &b).unwrap();
        let o = fe2(&p, &out, &["--resume"]);
        assert_eq!(o.status.code(), Some(2), "byte {at}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
    }
    std::fs::write(&ck, &good).unwrap();
    let o = fe2(&p, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));

    // A `femxdem rev` checkpoint with one digit changed.
    let scene = d.join("s.json");
    std::fs::write(
        &scene,
        r#"{"sample": {"n": 20, "seed": 3}, "preparation": {"equilibrium": {"unbalanced": 1e-2, "stress": 1e-2}},
            "loading": {"alpha_end": 0.05, "output_every": 0.01, "inertial_number": 1e-2}}"#,
    )
    .unwrap();
    let rout = d.join("r");
    let o = bin()
        .arg("rev")
        .arg(&scene)
        .arg("--out")
        .arg(&rout)
        .args(["--max-rows", "3", "--checkpoint-seconds", "0"])
        .output();
    assert_eq!(o.unwrap().status.code(), Some(1));
    let ckj = rout.join("checkpoint.json");
    let text = std::fs::read_to_string(&ckj).unwrap();
    let k = text.find("\"time\":").expect("a time field") + 8;
    let mut bytes = text.into_bytes();
    bytes[k] = if bytes[k] == b'1' { b'2' } else { b'1' };
    std::fs::write(&ckj, &bytes).unwrap();
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&rout).arg("--resume").output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("changed or corrupted"), "{}", stderr(&o));
}

#[test]
fn a_resume_after_an_edit_of_a_file_the_problem_reads_is_refused_naming_it() {
    let d = tmp_dir("robust", "edit");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::copy(root.join("examples/bad/data/square_2x2.msh"), d.join("m.msh")).unwrap();
    std::fs::copy(root.join("examples/bad/data/packing_20.json"), d.join("pk.json")).unwrap();
    let p = serde_json::json!({
        "mesh": {"gmsh": "m.msh"},
        "material": {"rev": {"packing": "pk.json", "protocol": {"fixed_steps": {"steps": 20}},
                             "tangent": {"kind": "contact_stiffness"}}},
        "dirichlet": [{"on": "bottom", "ux": 0.0, "uy": 0.0}, {"on": "top", "ux": 0.0, "uy": -0.002}],
        "steps": 3, "output_every": 0,
        "newton": {"residual_rtol": 1e-2, "residual_atol": 1e-8, "increment_rtol": 1e-6, "max_iterations": 30}
    });
    let pf = d.join("p.json");
    std::fs::write(&pf, p.to_string()).unwrap();
    for (file, edit) in
        [("m.msh", "0.5 0.5 0", "0.5 0.51 0"), ("pk.json", "\"note\":\"", "\"note\":\"x")].map(|(f, a, b)| (f, (a, b)))
    {
        let out = d.join(format!("o_{file}"));
        let o = fe2(&pf, &out, &["--max-steps", "1"]);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let path = d.join(file);
        let original = std::fs::read_to_string(&path).unwrap();
        assert!(original.contains(edit.0), "{file}");
        std::fs::write(&path, original.replacen(edit.0, edit.1, 1)).unwrap();
        let o = fe2(&pf, &out, &["--resume"]);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{file}: {e}");
        assert!(e.contains(file) && e.contains("content of this file changed"), "{file}: {e}");
        std::fs::write(&path, original).unwrap();
        let o = fe2(&pf, &out, &["--resume"]);
        assert!(o.status.success(), "{file}: {}", stderr(&o));
    }
}

#[test]
fn a_resume_of_a_changed_problem_names_the_field_and_a_description_is_no_change() {
    let d = tmp_dir("robust", "changed");
    let p = neo(&d, "p.json", [2, 2], 4, "first words");
    let out = d.join("o");
    assert_eq!(fe2(&p, &out, &["--max-steps", "2"]).status.code(), Some(1));
    let q = neo(&d, "p.json", [2, 2], 5, "first words");
    let o = fe2(&q, &out, &["--resume"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("`steps` was 4, now 5"), "{e}");
    assert!(!e.contains("starts afresh"), "{e}");
    let r = neo(&d, "p.json", [2, 2], 4, "other words");
    let o = fe2(&r, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("resumed from the checkpoint after step 2"));
    // The resumed run equals an uninterrupted one.
    let full = d.join("full");
    assert!(fe2(&r, &full, &[]).status.success());
    assert_eq!(reactions(&out), reactions(&full));
}

#[test]
fn a_finished_run_resumes_as_finished_and_another_commands_folder_is_refused() {
    let d = tmp_dir("robust", "finished");
    let p = neo(&d, "p.json", [2, 2], 3, "");
    let out = d.join("o");
    assert!(fe2(&p, &out, &[]).status.success());
    let before = std::fs::read(out.join("reaction.csv")).unwrap();
    let o = fe2(&p, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("is finished: nothing to resume"), "{text}");
    assert_eq!(std::fs::read(out.join("reaction.csv")).unwrap(), before, "a finished run was rerun");
    // `rev --resume` into the FE² folder, and `fe2 --resume` into a rev folder.
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/biaxial_isochoric_400.json");
    let o = bin().arg("rev").arg(&scene).arg("--out").arg(&out).arg("--resume").output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("`femxdem fe2` run"), "{}", stderr(&o));
    let rev = d.join("rev");
    std::fs::create_dir_all(&rev).unwrap();
    std::fs::write(rev.join("path.csv"), "alpha\n0\n").unwrap();
    let o = fe2(&p, &rev, &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("`femxdem rev` run"), "{}", stderr(&o));
}

fn builds(out: &Path) -> Vec<String> {
    let run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    serde_json::from_value(run["builds"].clone()).unwrap()
}

fn set_builds(out: &Path, builds: Option<&[&str]>) {
    let f = out.join("run.json");
    let mut run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    match builds {
        Some(b) => run["builds"] = serde_json::json!(b),
        None => drop(run.as_object_mut().unwrap().remove("builds")),
    }
    std::fs::write(&f, run.to_string()).unwrap();
}

/// `run.json`'s `builds`: this build for a fresh run and for its resumes by the same build (no
/// warning); a resume by another build (here: a manifest saying an older build computed the first
/// steps, or one written before builds were recorded) adds this build, on disk before any step,
/// warns, and still gives the uninterrupted run's files; another build's finished run, reused as
/// it is, is said to be; an unfinished one without a checkpoint is computed afresh by this build
/// alone; `femxdem --version` names this build.
#[test]
fn a_run_records_its_builds_and_says_when_more_than_one_computed_it() {
    let d = tmp_dir("robust", "builds");
    let p = neo(&d, "p.json", [2, 2], 4, "");
    let this = femxdem::io::manifest::BUILD.to_string();
    let full = d.join("full");
    assert!(fe2(&p, &full, &[]).status.success());
    assert_eq!(builds(&full), vec![this.clone()]);
    for (old, first) in [(Some(["0.0.1 (0123456789ab)"].as_slice()), "0.0.1 (0123456789ab)"), (None, "(not recorded)")]
    {
        let out = d.join(format!("o_{first}").replace([' ', '(', ')'], "_"));
        assert_eq!(fe2(&p, &out, &["--max-steps", "1"]).status.code(), Some(1));
        let o = fe2(&p, &out, &["--resume", "--max-steps", "2"]);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(!stderr(&o).contains("more than one build"), "{}", stderr(&o));
        assert_eq!(builds(&out), vec![this.clone()]);
        set_builds(&out, old);
        let o = fe2(&p, &out, &["--resume"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let want = [first.to_string(), this.clone()];
        assert!(
            stderr(&o).contains(&format!("more than one build of femxdem ({}, then {this})", want[0])),
            "{}",
            stderr(&o)
        );
        assert_eq!(builds(&out), want);
        assert_eq!(reactions(&out), reactions(&full));
        // Reused as it is: the finished run's builds stay.
        let o = fe2(&p, &out, &["--resume"]);
        assert!(o.status.success() && !stderr(&o).contains("reused as it is"), "{}", stderr(&o));
        set_builds(&out, Some(&[first]));
        let o = fe2(&p, &out, &["--resume"]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("reused as it is, was computed by femxdem {first}, not by this build")),
            "{}",
            stderr(&o)
        );
        assert_eq!(builds(&out), [first.to_string()], "a reuse does not rewrite the run's manifest");
    }
    // An unfinished run of another build without a checkpoint is computed afresh, by this build
    // alone, and says nothing of builds.
    let out = d.join("no_checkpoint");
    assert_eq!(fe2(&p, &out, &["--max-steps", "1"]).status.code(), Some(1));
    std::fs::remove_file(out.join("checkpoint.bin")).unwrap();
    set_builds(&out, Some(&["0.0.1 (0123456789ab)"]));
    let o = fe2(&p, &out, &["--resume"]);
    assert!(o.status.success() && !stderr(&o).contains("build"), "{}", stderr(&o));
    assert_eq!(builds(&out), vec![this.clone()]);
    assert_eq!(reactions(&out), reactions(&full));
    let o = bin().arg("--version").output().unwrap();
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), format!("femxdem {this}"));
    assert!(this.starts_with(env!("CARGO_PKG_VERSION")) && this.contains(" ("), "{this}");
}

#[test]
fn command_line_bounds_are_refused_before_any_work() {
    let d = tmp_dir("robust", "bounds");
    let p = neo(&d, "p.json", [2, 2], 3, "");
    let o = fe2(&p, &d.join("o"), &["--max-steps", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--max-steps"));
    let t0 = std::time::Instant::now();
    let o = bin().args(["prepare", "--n", "3025", "--out"]).arg(&d).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is a folder") && t0.elapsed().as_secs_f64() < 2.0, "{}", stderr(&o));
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/biaxial_isochoric_400.json");
    let o = bin()
        .arg("ensemble")
        .arg(&scene)
        .args(["--sizes", "100", "--samples", "1000000000", "--out"])
        .arg(d.join("e"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--samples"));
}

/// SIGTERM (and SIGINT) mid-run: one line naming the last checkpoint and the resume command,
/// exit 128 + signal; the resumed run equals an uninterrupted one.
#[test]
fn a_terminated_run_says_where_it_stopped_and_resumes() {
    let d = tmp_dir("robust", "sigterm");
    let p = neo(&d, "p.json", [16, 32], 150, "");
    let out = d.join("o");
    let child = bin()
        .arg("fe2")
        .arg(&p)
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    // Wait for a checkpoint after a step (the first is written at step 0).
    while std::fs::read_to_string(out.join("reaction.csv.part")).map_or(0, |t| t.lines().count()) < 8 {
        assert!(t0.elapsed().as_secs() < 120, "no progress");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    unsafe_kill(child.id(), 15);
    let o = child.wait_with_output().unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(143), "{e}");
    let line = e.lines().find(|l| l.contains("terminated (SIGTERM)")).unwrap_or_else(|| panic!("{e}"));
    assert!(line.contains("the last checkpoint is after load step") && line.contains("--resume"), "{line}");
    let o = fe2(&p, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let full = d.join("full");
    assert!(fe2(&p, &full, &[]).status.success());
    assert_eq!(reactions(&out), reactions(&full));
}

fn unsafe_kill(pid: u32, sig: i32) {
    let o = std::process::Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).status().unwrap();
    assert!(o.success());
}

/// A weak zone that holds no Gauss point changes nothing: said on stderr and in warnings.txt.
#[test]
fn a_weak_zone_without_gauss_points_warns() {
    let d = tmp_dir("robust", "zone");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let p = serde_json::json!({
        "mesh": {"rectangle": {"size": [1.0, 2.0], "cells": [1, 1], "element": "q4"}},
        "material": {"rev": {"packing": root.join("examples/bad/data/packing_20.json"),
                             "protocol": {"fixed_steps": {"steps": 10}}, "tangent": {"kind": "contact_stiffness"},
                             "weak_zones": [{"region": {"disc": {"center": [5.0, 5.0], "radius": 0.1}}, "mu": 0.1}]}},
        "dirichlet": [{"on": "bottom", "ux": 0.0, "uy": 0.0}, {"on": "top", "ux": 0.0, "uy": -0.001}],
        "steps": 1, "output_every": 0,
        "newton": {"residual_rtol": 1e-2, "residual_atol": 1e-8, "max_iterations": 30}
    });
    let pf = d.join("p.json");
    std::fs::write(&pf, p.to_string()).unwrap();
    let out = d.join("o");
    let o = fe2(&pf, &out, &[]);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(e.contains("warning: material.rev.weak_zones[0]") && e.contains("holds no Gauss point"), "{e}");
    assert!(!e.contains("warning: warning"), "{e}");
    let w = std::fs::read_to_string(out.join("warnings.txt")).unwrap();
    assert!(w.starts_with("warning: material.rev.weak_zones[0]"), "{w}");
}

/// The same for `femxdem rev`: a description edit resumes, another value is named, a finished
/// run resumes as finished.
#[test]
fn rev_resumes_name_what_changed_and_finished_runs_stay_finished() {
    let d = tmp_dir("robust", "rev");
    let scene = |desc: &str, alpha_end: f64| {
        let f = d.join("s.json");
        std::fs::write(
            &f,
            format!(
                r#"{{"description": "{desc}", "sample": {{"n": 20, "seed": 3}},
                    "preparation": {{"equilibrium": {{"unbalanced": 1e-2, "stress": 1e-2}}}},
                    "loading": {{"alpha_end": {alpha_end}, "output_every": 0.01, "inertial_number": 1e-2}}}}"#
            ),
        )
        .unwrap();
        f
    };
    let out = d.join("o");
    let rev = |f: &Path, extra: &[&str]| bin().arg("rev").arg(f).arg("--out").arg(&out).args(extra).output().unwrap();
    let s = scene("a", 0.05);
    assert_eq!(rev(&s, &["--max-rows", "3", "--checkpoint-seconds", "0"]).status.code(), Some(1));
    let o = rev(&scene("a", 0.06), &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("`loading.alpha_end` was 0.05, now 0.06"), "{}", stderr(&o));
    let o = rev(&scene("b", 0.05), &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read(out.join("path.csv")).unwrap();
    let o = rev(&scene("b", 0.05), &["--resume"]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("is finished"), "{}", stderr(&o));
    assert_eq!(std::fs::read(out.join("path.csv")).unwrap(), before);
}

/// An allocation the system refuses anyway (a preparation of 200 000 discs in 60 MB of address
/// space) ends with a message and exit code 1, not with Rust's abort (134).
#[test]
fn a_failed_allocation_ends_with_a_message_not_an_abort() {
    let d = tmp_dir("robust", "oom");
    let cmd = format!(
        "ulimit -v 60000; exec {} prepare --n 200000 --out {}",
        env!("CARGO_BIN_EXE_femxdem"),
        d.join("p.json").display()
    );
    let o = std::process::Command::new("sh").arg("-c").arg(cmd).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("out of memory: an allocation of"), "{}", stderr(&o));
}

/// A checkpoint of the format before checkpoints inside a step (format 6: format 7 without its
/// last field, `in_step`, which is None after a step) is resumed to the uninterrupted run.
#[test]
fn a_checkpoint_of_the_previous_format_resumes() {
    let d = tmp_dir("robust", "format6");
    let p = neo(&d, "p.json", [2, 4], 4, "");
    let (out, full) = (d.join("o"), d.join("full"));
    assert!(fe2(&p, &full, &[]).status.success());
    assert_eq!(fe2(&p, &out, &["--max-steps", "2"]).status.code(), Some(1));
    let sealed = std::fs::read(out.join("checkpoint.bin")).unwrap();
    let seven = femxdem::io::seal::open(&sealed, femxdem::app::fe2::CHECKPOINT_FORMAT, "checkpoint.bin").unwrap();
    assert_eq!(seven.last(), Some(&0), "in_step is None after a step");
    let six = femxdem::io::seal::seal("femxdem-fe2-checkpoint-6", &seven[..seven.len() - 1]);
    std::fs::write(out.join("checkpoint.bin"), six).unwrap();
    let o = fe2(&p, &out, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(reactions(&out), reactions(&full));
}
