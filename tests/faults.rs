//! Faults mid-run: a run killed during a write — of its checkpoint, of a table's
//! rows, of a sample's final file — resumes to the files of an uninterrupted run, bit for bit;
//! a full disk stops it with exit 1, a message naming the file and how to resume, and the last
//! good checkpoint kept. The faults are injected at an exact write with `FEMXDEM_FAULT`
//! (`src/io/fault.rs`): half the bytes reach the disk, then the process aborts (`kill`) or the
//! write fails with "No space left on device" (`enospc`).

mod common;
use common::{bin, stderr, tmp_dir};
use std::path::{Path, PathBuf};
use std::process::Output;

fn run(args: &[&str], out: &Path, fault: Option<&str>) -> Output {
    let mut c = bin();
    c.args(args).arg("--out").arg(out);
    match fault {
        Some(f) => c.env("FEMXDEM_FAULT", f),
        None => c.env_remove("FEMXDEM_FAULT"),
    };
    c.output().unwrap()
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The files that must not depend on an interruption, wall-time columns dropped.
fn fe2_results(out: &Path) -> (String, String, Vec<String>) {
    let r = read(&out.join("reaction.csv"));
    let r: Vec<String> = r.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect();
    // The VTU fields (the incremental strain needs the step before a resume) and their collection.
    let mut fields: Vec<String> = ["steps.pvd", "step_0005.vtu", "step_0010.vtu"]
        .iter()
        .filter(|f| out.join(f).is_file())
        .map(|f| read(&out.join(f)))
        .collect();
    fields.sort();
    (r.join("\n"), read(&out.join("gauss.csv")), fields)
}

/// The uninterrupted run into `dir/full` and its results.
fn reference<T>(args: &[&str], dir: &Path, results: impl Fn(&Path) -> T) -> (PathBuf, T) {
    let full = dir.join("full");
    let o = run(args, &full, None);
    assert!(o.status.success(), "{}", stderr(&o));
    let want = results(&full);
    (full, want)
}

/// Runs with `fault`, checks how it failed (with a full disk: that `checkpoint`, when the
/// command has one file of that name, is kept), resumes and compares with `want`.
fn fault_then_resume<T: PartialEq + std::fmt::Debug>(
    args: &[&str],
    dir: &Path,
    fault: &str,
    checkpoint: Option<&str>,
    results: impl Fn(&Path) -> T,
    want: &T,
) {
    let out = dir.join(fault.replace(':', "_"));
    let o = run(args, &out, Some(fault));
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{fault}: {err}");
    if fault.starts_with("kill") {
        assert_eq!(o.status.code(), None, "{fault}: the process must have aborted: {err}");
    } else {
        assert_eq!(o.status.code(), Some(1), "{fault}: {err}");
        assert!(err.contains("No space left on device"), "{fault}: {err}");
        if let Some(checkpoint) = checkpoint {
            assert!(err.contains("--resume"), "{fault}: the message must say how to resume: {err}");
            assert!(out.join(checkpoint).is_file(), "{fault}: the last good checkpoint must be kept: {err}");
            let tmp = out.join(format!("{checkpoint}.tmp"));
            assert!(!tmp.exists(), "{fault}: a failed write leaves no temporary file");
        }
    }
    let mut resume: Vec<&str> = args.to_vec();
    resume.push("--resume");
    let o = run(&resume, &out, None);
    assert!(o.status.success(), "{fault}: resume: {}", stderr(&o));
    assert_eq!(&results(&out), want, "{fault}: the resumed run differs from the uninterrupted one");
}

/// FE² (a neo-Hookean problem of 10 steps): killed or out of space in the first, a middle and
/// the last checkpoint write, in the rows of either table and in a VTU field.
#[test]
fn fe2_faults_in_any_write_resume_to_the_same_files() {
    let dir = tmp_dir("faults", "fe2");
    let problem = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/fe_neohookean.json");
    let p = problem.to_str().unwrap();
    let args = ["fe2", p];
    let (full, want) = reference(&args, &dir, fe2_results);
    let n = read(&full.join("reaction.csv")).lines().filter(|l| l.starts_with("10,")).count();
    assert!(n > 0, "the example has 10 steps");
    assert_eq!(want.2.len(), 3, "the collection and two VTU files are compared");
    for fault in [
        "kill:checkpoint.bin:1",
        "kill:checkpoint.bin:4",
        "kill:checkpoint.bin:11",
        "kill:reaction.csv:6",
        "kill:gauss.csv:3",
        "kill:step_0005.vtu",
        "enospc:checkpoint.bin:4",
        "enospc:reaction.csv:6",
        "enospc:gauss.csv:9",
        "enospc:step_0010.vtu",
    ] {
        fault_then_resume(&args, &dir, fault, Some("checkpoint.bin"), fe2_results, &want);
    }
}

/// FE² with REV material points: the checkpoint carries every REV's state; killed during its
/// write, the run resumes to the same files.
#[test]
fn fe2_rev_points_killed_in_a_checkpoint_write_resume_to_the_same_files() {
    let dir = tmp_dir("faults", "fe2rev");
    let problem = common::rev_problem(&dir, "rev.json", |v| v["output_every"] = 0.into());
    let p = problem.to_str().unwrap();
    let args = ["fe2", p];
    let (_, want) = reference(&args, &dir, fe2_results);
    for fault in ["kill:checkpoint.bin:3", "enospc:checkpoint.bin:2"] {
        fault_then_resume(&args, &dir, fault, Some("checkpoint.bin"), fe2_results, &want);
    }
}

/// The write (1-based) of `checkpoint.bin` that follows the `k`-th checkpoint written inside a
/// load step, from a run's progress lines (the first write is step 0's; then, per step, the
/// checkpoints inside it and the one after it).
fn write_after_inside(err: &str, k: usize) -> Option<usize> {
    let writes = err.lines().filter(|l| l.contains("fe2:   checkpoint inside") || l.starts_with("fe2: step "));
    let inside: Vec<usize> = writes.enumerate().filter(|(_, l)| l.contains("inside")).map(|(i, _)| i + 2).collect();
    inside.get(k - 1).map(|w| w + 1)
}

/// An REV problem whose steps take several Newton iterations: full Newton (a modified Newton's
/// iterate needs its step's first tangent) on a 2 × 2 mesh whose weak corner makes the field
/// inhomogeneous.
fn inside_problem(dir: &Path) -> PathBuf {
    common::rev_problem(dir, "rev.json", |v| {
        v["output_every"] = 0.into();
        v["mesh"]["rectangle"]["cells"] = serde_json::json!([2, 2]);
        v["newton"]["modified"] = false.into();
        v["newton"]["residual_rtol"] = 1e-4.into();
        v["newton"]["aitken"] = true.into();
        v["dirichlet"][1]["uy"] = (-0.01).into();
        v["material"]["rev"]["weak_zones"] =
            serde_json::json!([{ "region": { "disc": { "center": [0.25, 0.25], "radius": 0.3 } }, "mu": 0.2 }]);
    })
}

/// SIGTERM just after a checkpoint inside a step: the message says the checkpoint is inside the
/// next step (and after how many of its Newton iterations), and the resume ends with the
/// uninterrupted run's files.
#[test]
fn fe2_terminated_inside_a_step_says_so_and_resumes() {
    use std::io::{BufRead, Read};
    let dir = tmp_dir("faults", "fe2term");
    let problem = inside_problem(&dir);
    let p = problem.to_str().unwrap();
    let args = ["fe2", p, "--checkpoint-seconds", "0"];
    let (_, want) = reference(&args, &dir, fe2_results);
    let out = dir.join("term");
    let mut child = bin()
        .args(args)
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    // The next checkpoint comes at least one REV evaluation (a tenth of a second) later.
    while !seen.lines().any(|l| l.contains("fe2:   checkpoint inside load step 2")) {
        assert!(err.read_line(&mut seen).unwrap() > 0, "the run ended without a checkpoint inside step 2: {seen}");
    }
    let o = std::process::Command::new("kill").arg("-15").arg(child.id().to_string()).status().unwrap();
    assert!(o.success());
    err.read_to_string(&mut seen).unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(143), "{seen}");
    let line = seen.lines().find(|l| l.contains("terminated (SIGTERM)")).unwrap_or_else(|| panic!("{seen}"));
    assert!(line.contains("after load step 1 and ") && line.contains("Newton iteration(s) into the next"), "{line}");
    let o = run(&[&args[..], &["--resume"]].concat(), &out, None);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(fe2_results(&out), want);
}

/// FE² with REV material points, a checkpoint inside a step after every Newton iteration:
/// killed in the write after one, the run resumes inside the step, at its saved Newton
/// iterate, evaluates the REVs there again to the saved residual bit for bit, and ends with the
/// uninterrupted run's files; a resume inside a later step and after a full disk too.
#[test]
fn fe2_rev_points_killed_inside_a_step_resume_at_its_newton_iterate() {
    let dir = tmp_dir("faults", "fe2inside");
    let problem = inside_problem(&dir);
    let p = problem.to_str().unwrap();
    let args = ["fe2", p, "--checkpoint-seconds", "0"];
    let full = dir.join("full");
    let o = run(&args, &full, None);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let want = fe2_results(&full);
    let (first, later) = (write_after_inside(&err, 1), write_after_inside(&err, 3));
    let (Some(first), Some(later)) = (first, later) else {
        panic!("the problem must need 2 or more Newton iterations in some steps: {err}")
    };
    let faults = [
        format!("kill:checkpoint.bin:{first}"),
        format!("kill:checkpoint.bin:{later}"),
        format!("enospc:checkpoint.bin:{later}"),
    ];
    for fault in &faults {
        fault_then_resume(&args, &dir, fault, Some("checkpoint.bin"), fe2_results, &want);
        let again = run(&[&args[..], &["--resume"]].concat(), &dir.join(fault.replace(':', "_")), None);
        // A finished run resumes as finished: the resume that continued the step is the one above.
        assert!(again.status.success());
    }
    // The resume itself, its progress lines: where it resumed and that the residual was the saved one.
    let out = dir.join("again");
    let o = run(&args, &out, Some(&faults[0]));
    assert_eq!(o.status.code(), None);
    let o = run(&[&args[..], &["--resume"]].concat(), &out, None);
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    let line = e.lines().find(|l| l.contains("resumed inside the increment")).unwrap_or_else(|| panic!("{e}"));
    assert!(line.contains("(as saved, bit for bit)"), "{line}");
    assert_eq!(fe2_results(&out), want);
    // The summary counts the step's iterations before the checkpoint with the resumed ones,
    // and says where the run resumed.
    let summary = |d: &Path| -> serde_json::Value { serde_json::from_str(&read(&d.join("summary.json"))).unwrap() };
    let (a, b) = (summary(&out), summary(&full));
    assert_eq!((&a["newton_iterations"], &a["cutbacks"]), (&b["newton_iterations"], &b["cutbacks"]));
    assert!(a["resumed_inside_after_iterations"].as_u64().is_some_and(|i| i >= 1), "{a}");
    assert!(stdout_of(&o).contains("resumed from the checkpoint inside step"), "{}", stdout_of(&o));
}

fn stdout_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A 100-disc isochoric biaxial scene, a checkpoint after every row.
fn scene(dir: &Path) -> PathBuf {
    let mut v: serde_json::Value =
        serde_json::from_str(include_str!("../examples/biaxial_isochoric_400.json")).unwrap();
    v["sample"]["n"] = 100.into();
    v["loading"]["alpha_end"] = 0.05.into();
    v["loading"]["output_every"] = 0.005.into();
    let f = dir.join("scene.json");
    std::fs::write(&f, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    f
}

/// `femxdem rev`: killed in a checkpoint write or a row, out of space in either; resumed, the
/// same `path.csv` and `final.json`.
#[test]
fn rev_faults_resume_to_the_same_path() {
    let dir = tmp_dir("faults", "rev");
    let sc = scene(&dir);
    let s = sc.to_str().unwrap();
    let args = ["rev", s, "--checkpoint-seconds", "0"];
    // final.json is the final state, every disc.
    let results = |d: &Path| (read(&d.join("path.csv")), read(&d.join("final.json")));
    let (_, want) = reference(&args, &dir, results);
    for fault in ["kill:checkpoint.json:4", "kill:path.csv:7", "enospc:checkpoint.json:4", "enospc:path.csv:7"] {
        fault_then_resume(&args, &dir, fault, Some("checkpoint.json"), results, &want);
    }
}

/// `femxdem ensemble` (2 samples of 100 discs): killed while a sample's `final.json` or its
/// rows are written, or out of space there; resumed, the same tables.
#[test]
fn ensemble_faults_resume_to_the_same_tables() {
    let dir = tmp_dir("faults", "ensemble");
    let sc = scene(&dir);
    let s = sc.to_str().unwrap();
    let args = ["ensemble", s, "--sizes", "100", "--samples", "2"];
    let results = |d: &Path| ["ensemble.csv", "N100/s0/path.csv", "N100/s1/path.csv"].map(|f| read(&d.join(f)));
    let (_, want) = reference(&args, &dir, results);
    for fault in ["kill:final.json:1", "kill:path.csv:9", "kill:ensemble.csv", "enospc:path.csv:12"] {
        fault_then_resume(&args, &dir, fault, None, results, &want);
    }
}
