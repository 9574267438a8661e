//! FE² end to end through the CLI: a homogeneous patch of REV Gauss points answers exactly as
//! the standalone REV driven through the same F; the files do not depend on the thread count;
//! a run stopped (or killed) after a step and resumed gives the same files; bad problems are
//! refused naming the field.

mod common;
use common::{bin, rev_problem, stderr, tmp_dir};
use femxdem::material::{Material, Want};
use femxdem::math::unflat;
use std::path::Path;
use std::process::Output;

fn fe2(problem: &Path, out: &Path, extra: &[&str]) -> Output {
    bin().arg("fe2").arg(problem).arg("--out").arg(out).args(extra).output().unwrap()
}

/// `reaction.csv` without its wall-time column, and `gauss.csv`.
fn results(out: &Path) -> (String, String) {
    let r = std::fs::read_to_string(out.join("reaction.csv")).unwrap();
    let r: Vec<String> = r.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect();
    (r.join("\n"), std::fs::read_to_string(out.join("gauss.csv")).unwrap())
}

fn gauss_rows(out: &Path) -> Vec<Vec<f64>> {
    let t = std::fs::read_to_string(out.join("gauss.csv")).unwrap();
    t.lines().skip(1).map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap_or(f64::NAN)).collect()).collect()
}

/// The patch test of the REV: F = I + λH imposed on every node of one Q4 cell, all Gauss points
/// copies of one packing. Each Gauss point must give the P of the standalone REV driven
/// through the same sequence of F (read back from gauss.csv): the same code path, so equal
/// bit for bit.
#[test]
fn a_homogeneous_rev_patch_answers_as_the_standalone_rev() {
    let dir = tmp_dir("fe2", "patch");
    let p = rev_problem(&dir, "patch.json", |v| {
        v["mesh"]["rectangle"]["cells"] = serde_json::json!([1, 1]);
        v["dirichlet"] = serde_json::json!([
            { "on": "bottom", "grad": [[0.002, 0.001], [0.0, -0.003]] },
            { "on": "top", "grad": [[0.002, 0.001], [0.0, -0.003]] },
            { "on": "left", "grad": [[0.002, 0.001], [0.0, -0.003]] },
            { "on": "right", "grad": [[0.002, 0.001], [0.0, -0.003]] }
        ]);
        v["pressure"] = serde_json::json!([]);
    });
    let out = dir.join("out");
    let o = fe2(&p, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = gauss_rows(&out);
    let problem = femxdem::io::problem::Problem::read(&p).unwrap();
    let femxdem::io::problem::MaterialSpec::Rev(spec) = &problem.material else { panic!() };
    let (mut sim, _) = femxdem::io::packing::read(&out.join("packings/seed_3.json")).unwrap();
    femxdem::app::run::apply_scene(&mut sim, &spec.scene());
    for point in 0..4 {
        let mut rev = femxdem::rev::material::RevMaterial::new(sim.clone(), std::sync::Arc::new(spec.settings()));
        let mut ws = femxdem::dem::Workspace::default();
        for step in 1..=3 {
            let row = rows.iter().find(|r| r[0] == step as f64 && r[1] == point as f64).unwrap();
            let f = [row[4], row[5], row[6], row[7]];
            let r = rev.evaluate(&unflat(&f), Want::StressAndTangent, &mut ws, femxdem::material::Par::Serial).unwrap();
            rev.commit();
            let p = femxdem::math::flat(&r.p);
            assert_eq!(p, [row[8], row[9], row[10], row[11]], "step {step}, point {point}");
        }
    }
}

/// 1 and 2 threads give the same files, bit for bit (wall times aside).
#[test]
fn the_files_do_not_depend_on_the_thread_count() {
    let dir = tmp_dir("fe2", "threads");
    let p = rev_problem(&dir, "p.json", |_| {});
    let (a, b) = (dir.join("t1"), dir.join("t2"));
    let o = fe2(&p, &a, &["--threads", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = fe2(&p, &b, &["--threads", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&a), results(&b));
    assert_eq!(std::fs::read(a.join("step_0003.vtu")).unwrap(), std::fs::read(b.join("step_0003.vtu")).unwrap());
}

/// Stopped after a step (`--max-steps`) and resumed, or killed after a checkpoint and resumed,
/// a run gives the files of an uninterrupted one.
#[test]
fn a_stopped_or_killed_run_resumes_to_the_same_files() {
    let dir = tmp_dir("fe2", "resume");
    let p = rev_problem(&dir, "p.json", |v| v["steps"] = 4.into());
    let full = dir.join("full");
    assert!(fe2(&p, &full, &[]).status.success());
    let want = results(&full);
    let part = dir.join("part");
    let o = fe2(&p, &part, &["--max-steps", "2"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(part.join("checkpoint.bin").is_file() && !part.join("reaction.csv").exists());
    let o = fe2(&p, &part, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("resumed"));
    assert_eq!(results(&part), want);
    assert!(!part.join("checkpoint.bin").exists());
    // Killed once the table holds step 1, resumed.
    let kill = dir.join("kill");
    let mut child = bin()
        .arg("fe2")
        .arg(&p)
        .arg("--out")
        .arg(&kill)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let rows = |d: &Path| std::fs::read_to_string(d.join("reaction.csv.part")).map(|t| t.lines().count()).unwrap_or(0);
    while rows(&kill) < 5 && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let o = fe2(&p, &kill, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&kill), want);
    // Another problem's checkpoint is refused.
    assert_eq!(fe2(&p, &part, &["--max-steps", "1"]).status.code(), Some(1));
    let q = rev_problem(&dir, "q.json", |v| v["steps"] = 5.into());
    let o = fe2(&q, &part, &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

/// The checkpoint of an FE² run as this femxdem writes it, and as formats 5 and 4 did (bincode
/// is positional: the same fields in the same order).
#[derive(serde::Serialize, serde::Deserialize)]
struct CheckpointOf6 {
    format: String,
    problem: String,
    state: femxdem::fem::State,
    reaction_rows: usize,
    gauss_rows: usize,
    newton_iterations: Vec<usize>,
    cutbacks: Vec<usize>,
    first_loss: Option<femxdem::app::fe2::FirstLoss>,
    adaptive: Vec<femxdem::app::fe2::StepAdaptive>,
    particle_steps_from: usize,
}

#[derive(serde::Serialize)]
struct CheckpointOf5 {
    format: String,
    problem: String,
    state: femxdem::fem::State,
    reaction_rows: usize,
    gauss_rows: usize,
    newton_iterations: Vec<usize>,
    cutbacks: Vec<usize>,
    first_loss: Option<femxdem::app::fe2::FirstLoss>,
    /// Without `refused_evaluations`.
    adaptive: Vec<(usize, usize, usize, f64, f64, usize, u64)>,
}

#[derive(serde::Serialize)]
struct CheckpointOf4 {
    format: String,
    problem: String,
    state: femxdem::fem::State,
    reaction_rows: usize,
    gauss_rows: usize,
    newton_iterations: Vec<usize>,
    cutbacks: Vec<usize>,
    first_loss: Option<femxdem::app::fe2::FirstLoss>,
}

/// A run stopped by a femxdem whose checkpoint was of format 4 (its manifest without the later
/// fields) or 5 (its manifest with `adaptive` null and `displacement_rtol` 0, keyed so), resumes
/// with this one, in two chunks, to the files of an uninterrupted run; its summary says from
/// which step the particle-steps are counted (format 4 did not count them).
#[test]
fn a_run_stopped_by_an_older_version_resumes() {
    let dir = tmp_dir("fe2", "resume-old");
    let p = rev_problem(&dir, "p.json", |v| v["steps"] = 4.into());
    let full = dir.join("full");
    assert!(fe2(&p, &full, &[]).status.success());
    let read = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("summary.json")).unwrap()).unwrap()
    };
    let whole = read(&full);
    let counted = |v: &serde_json::Value, from: usize| {
        v["adaptive"].as_array().unwrap()[from..].iter().map(|a| a["particle_steps"].as_u64().unwrap()).sum::<u64>()
    };
    assert_eq!(whole["rev_particle_steps_from_step"], 0);
    assert!(counted(&whole, 0) > counted(&whole, 2));
    for format in [4, 5] {
        let part = dir.join(format!("part{format}"));
        assert_eq!(fe2(&p, &part, &["--max-steps", "2"]).status.code(), Some(1));
        let f = part.join("checkpoint.bin");
        let sealed = std::fs::read(&f).unwrap();
        let bytes = femxdem::io::seal::open(&sealed, femxdem::app::fe2::CHECKPOINT_FORMAT, "checkpoint.bin").unwrap();
        let mut c: CheckpointOf6 = bincode::deserialize(bytes).unwrap();
        let name = format!("femxdem-fe2-checkpoint-{format}");
        // The manifest as that version wrote it: format 4's without the later fields (as this
        // one writes them while off), format 5's with them at their off values; its key is the
        // checkpoint's.
        let m = part.join("run.json");
        let mut run: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
        assert!(run["input"]["material"]["rev"].get("adaptive").is_none(), "an adaptive field left off is not written");
        assert!(run["input"]["newton"].get("displacement_rtol").is_none());
        if format == 5 {
            run["input"]["material"]["rev"]["adaptive"] = serde_json::Value::Null;
            run["input"]["newton"]["displacement_rtol"] = 0.0.into();
        }
        std::fs::write(&m, run.to_string()).unwrap();
        let manifest: femxdem::io::manifest::Manifest = serde_json::from_value(run).unwrap();
        assert_eq!(manifest.key() == c.problem, format == 4);
        c.problem = manifest.key();
        let old = match format {
            4 => bincode::serialize(&CheckpointOf4 {
                format: name.clone(),
                problem: c.problem,
                state: c.state,
                reaction_rows: c.reaction_rows,
                gauss_rows: c.gauss_rows,
                newton_iterations: c.newton_iterations,
                cutbacks: c.cutbacks,
                first_loss: c.first_loss,
            }),
            _ => bincode::serialize(&CheckpointOf5 {
                format: name.clone(),
                problem: c.problem,
                state: c.state,
                reaction_rows: c.reaction_rows,
                gauss_rows: c.gauss_rows,
                newton_iterations: c.newton_iterations,
                cutbacks: c.cutbacks,
                first_loss: c.first_loss,
                adaptive: c
                    .adaptive
                    .iter()
                    .map(|a| (a.predicted, a.run, a.audited, a.error_mean, a.error_max, a.fallbacks, a.particle_steps))
                    .collect(),
            }),
        };
        std::fs::write(&f, femxdem::io::seal::seal(&name, &old.unwrap())).unwrap();
        // Stopped once more by this version (its checkpoint keeps the manifest's key), resumed.
        let o = fe2(&p, &part, &["--resume", "--max-steps", "3"]);
        assert_eq!(o.status.code(), Some(1), "format {format}: {}", stderr(&o));
        let o = fe2(&p, &part, &["--resume"]);
        assert!(o.status.success(), "format {format}: {}", stderr(&o));
        assert_eq!(results(&part), results(&full), "format {format}");
        let s = read(&part);
        let from = if format == 4 { 2 } else { 0 };
        assert_eq!(s["rev_particle_steps_from_step"], from, "format {format}");
        assert_eq!(s["rev_particle_steps"].as_u64(), Some(counted(&whole, from)), "format {format}");
    }
}

/// Each file in examples/bad that holds a mesh is an FE² problem refused with exit 2, naming
/// the field (or the tag, or the element).
#[test]
fn bad_problems_exit_2_naming_the_field() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/bad");
    let out = tmp_dir("fe2", "bad");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let f = e.unwrap().path();
        let text = std::fs::read_to_string(&f).unwrap_or_default();
        if !text.contains("\"mesh\"") {
            continue;
        }
        n += 1;
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        let names = v["description"].as_str().unwrap_or("").split("names: ").nth(1).unwrap_or("").to_string();
        let o = bin().arg("fe2").arg(&f).arg("--out").arg(&out).output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", f.display());
        assert!(!err.contains("panicked"), "{}: {err}", f.display());
        assert!(
            !names.is_empty() && err.contains(names.trim_end_matches('.')),
            "{}: must name `{names}`: {err}",
            f.display()
        );
    }
    assert!(n >= 8, "only {n} bad FE² problems");
}

/// The analytic example: every step converges in a few Newton iterations, and the top
/// platen's reaction is minus the bottom one's.
#[test]
fn the_neo_hookean_example_runs() {
    let out = tmp_dir("fe2", "neo");
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/fe_neohookean.json");
    let o = fe2(&ex, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = std::fs::read_to_string(out.join("reaction.csv")).unwrap();
    let last: Vec<Vec<&str>> = t.lines().rev().take(2).map(|l| l.split(',').collect()).collect();
    let (a, b): (f64, f64) = (last[0][4].parse().unwrap(), last[1][4].parse().unwrap());
    assert!((a + b).abs() < 1e-9 * a.abs(), "{a} {b}");
    assert!(last.iter().all(|r| r[5].parse::<usize>().unwrap() <= 5));
}

/// FE² failures: REVs that cannot settle within their step budget (every Gauss point), and a
/// Newton that cannot converge within its iterations. Cut-back halves the step down to
/// `min_fraction`, then the run stops (exit 1) naming the load step, and the Gauss point when the
/// material failed, keeps the last good checkpoint and says how to resume; a resume from it
/// with the fault removed finishes the run like an uninterrupted one.
#[test]
fn fe2_failures_stop_naming_the_step_and_point_and_keep_the_checkpoint() {
    let dir = tmp_dir("fe2", "fe2_failures");
    // The REVs settle in step 1 but not in step 2: drive with a budget that one small step fits.
    let unsettled = rev_problem(&dir, "unsettled.json", |v| {
        v["material"]["rev"]["equilibrium"]["max_steps"] = serde_json::json!(100);
        v["min_fraction"] = serde_json::json!(0.25);
    });
    let out = dir.join("unsettled");
    let o = fe2(&unsettled, &out, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("load step 1") && err.contains("Gauss point 0 (0.105662, 0.211325)"),
        "the message must name the step and the point: {err}"
    );
    assert!(err.contains("--resume"), "the message must say how to resume: {err}");
    assert!(out.join("checkpoint.bin").is_file(), "the last good checkpoint (step 0) must be kept");
    assert!(!err.contains("panicked"), "{err}");
    // Newton cannot converge in one iteration to this tolerance; cut-back cannot cure it.
    let newton = rev_problem(&dir, "newton.json", |v| {
        // Two cells one above the other: the middle nodes are free.
        v["mesh"]["rectangle"]["cells"] = serde_json::json!([1, 2]);
        v["newton"] = serde_json::json!({ "max_iterations": 1, "residual_rtol": 1e-12, "residual_atol": 1e-14,
                                         "increment_rtol": 1e-14, "modified": true });
        v["min_fraction"] = serde_json::json!(0.25);
    });
    let out = dir.join("newton");
    let o = fe2(&newton, &out, &[]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("load step 1") && err.contains("Newton"), "{err}");
    assert!(err.contains("--resume"), "{err}");
    assert!(out.join("checkpoint.bin").is_file(), "{err}");
}

/// A cell field of a VTU file written by femxdem (one ASCII DataArray per field).
fn vtu_cell_field(path: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let cells = text.split("<CellData>").nth(1).unwrap();
    let at =
        cells.find(&format!("Name=\"{name}\"")).unwrap_or_else(|| panic!("{}: no cell field {name}", path.display()));
    let body = &cells[at..];
    let body = &body[body.find('>').unwrap() + 1..body.find("</DataArray>").unwrap()];
    body.split_whitespace().map(|v| v.parse().unwrap()).collect()
}

/// The VTU files of a run carry the step's incremental deviatoric strain (the cell mean of
/// γ = √(2 e:e) from gauss.csv's F at this step and the one before) and a band flag, and
/// steps.pvd lists them with their loads.
#[test]
fn vtu_files_carry_the_strain_increment_and_a_collection_lists_them() {
    let dir = tmp_dir("fe2", "pvd");
    let problem = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/fe_neohookean.json");
    let out = dir.join("out");
    let o = fe2(&problem, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pvd = std::fs::read_to_string(out.join("steps.pvd")).unwrap();
    let sets: Vec<&str> = pvd.lines().filter(|l| l.contains("<DataSet")).collect();
    assert_eq!(sets.len(), 3, "{pvd}");
    for (set, (t, f)) in sets.iter().zip([("0.0", "step_0000.vtu"), ("0.5", "step_0005.vtu"), ("1.0", "step_0010.vtu")])
    {
        assert!(set.contains(&format!("timestep=\"{t}\"")) && set.contains(&format!("file=\"{f}\"")), "{set}");
    }
    // γ per Gauss point from gauss.csv, steps 4 and 5; T6 with degree 2: three points per cell.
    let rows = femxdem::io::csv::read_columns(&out.join("gauss.csv"), &["step", "F11", "F12", "F21", "F22"]).unwrap();
    let f_at = |k: f64| -> Vec<femxdem::math::Mat2> {
        rows.iter().filter(|r| r[0] == k).map(|r| femxdem::math::Mat2::new(r[1], r[2], r[3], r[4])).collect()
    };
    let (f4, f5) = (f_at(4.0), f_at(5.0));
    let gamma: Vec<f64> = f4.iter().zip(&f5).map(|(a, b)| femxdem::fe2::bands::deviatoric_increment(a, b)).collect();
    let eps = vtu_cell_field(&out.join("step_0005.vtu"), "eps_dev_increment");
    assert_eq!(eps.len() * 3, gamma.len());
    for (c, e) in eps.iter().enumerate() {
        let want = gamma[3 * c..3 * c + 3].iter().sum::<f64>() / 3.0;
        assert!((e - want).abs() <= 1e-12 * want.abs().max(1e-12), "cell {c}: {e} against {want}");
    }
    assert!(eps.iter().all(|e| *e > 0.0), "a compressed block strains everywhere");
    assert!(vtu_cell_field(&out.join("step_0000.vtu"), "eps_dev_increment").iter().all(|e| *e == 0.0));
    // A smooth compression is no band.
    assert!(vtu_cell_field(&out.join("step_0010.vtu"), "band").iter().all(|b| *b == 0.0));
}
