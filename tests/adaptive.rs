//! Adaptive fidelity in FE² (`"adaptive"` in an REV material): points answer from the elastic
//! prediction where it holds; every increment is audited; a failed audit solves the increment
//! again in full; determinism, resume and the reports hold as for full runs.

mod common;
use common::*;
use std::path::Path;

fn fe2(problem: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    bin().arg("fe2").arg(problem).arg("--out").arg(out).args(extra).output().unwrap()
}

/// `reaction.csv` without its wall-time column, and `gauss.csv`.
fn results(out: &Path) -> (String, String) {
    let r = std::fs::read_to_string(out.join("reaction.csv")).unwrap();
    let r: Vec<String> = r.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect();
    (r.join("\n"), std::fs::read_to_string(out.join("gauss.csv")).unwrap())
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The top reaction_y of each step.
fn top(out: &Path) -> Vec<f64> {
    std::fs::read_to_string(out.join("reaction.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(2) == Some("top"))
        .map(|l| l.split(',').nth(4).unwrap().parse().unwrap())
        .collect()
}

/// A small elastic problem: `rev_problem` on 2 × 2 Q4 elements (16 Gauss points; the middle
/// nodes free, the sides under the pressure) compressed by 1e-5 in 3 steps (the equilibrium
/// protocol, 100-disc REVs), with `adaptive` as given.
fn elastic(dir: &Path, name: &str, adaptive: Option<serde_json::Value>) -> std::path::PathBuf {
    rev_problem(dir, name, |v| {
        v["mesh"]["rectangle"]["cells"] = serde_json::json!([2, 2]);
        v["dirichlet"][1]["uy"] = (-1e-5).into();
        v["newton"] = serde_json::json!({"max_iterations": 20, "residual_rtol": 1e-6, "residual_atol": 1e-12});
        v["material"]["rev"]["equilibrium"] =
            serde_json::json!({"unbalanced": 1e-5, "stress": 1e-5, "check_every": 100, "max_steps": 2000000});
        if let Some(a) = &adaptive {
            v["material"]["rev"]["adaptive"] = a.clone();
        }
    })
}

/// Elastic increments are predicted: the reactions within 2 % of the full run's increments,
/// far fewer particle-steps, an audit of every step, the same numbers for 1 and 2 threads.
#[test]
fn elastic_increments_are_predicted_and_audited() {
    let dir = tmp_dir("adaptive", "elastic");
    let full = elastic(&dir, "full.json", None);
    let ad = elastic(&dir, "adaptive.json", Some(serde_json::json!({})));
    let (a, b, c) = (dir.join("full"), dir.join("ad1"), dir.join("ad2"));
    assert!(fe2(&full, &a, &[]).status.success());
    let o = fe2(&ad, &b, &["--threads", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("predicted"), "the progress shows the predicted share: {}", stderr(&o));
    assert!(fe2(&ad, &c, &["--threads", "2"]).status.success());
    assert_eq!(results(&b), results(&c), "adaptive runs do not depend on the thread count");
    // The reaction within 1e-3 of the full run's (the adaptive study's goal is 2 %), its
    // increment from the start within 5 % (the full run's own relaxation moves it by about 1 %).
    let (rf, ra) = (top(&a), top(&b));
    for k in 1..rf.len() {
        let (df, da) = (rf[k] - rf[0], ra[k] - ra[0]);
        assert!((ra[k] - rf[k]).abs() <= 1e-3 * rf[k].abs(), "step {k}: reaction {} against {}", ra[k], rf[k]);
        assert!((da - df).abs() <= 0.05 * df.abs(), "step {k}: increment {da} against the full run's {df}");
    }
    let (sf, sa) = (summary(&a), summary(&b));
    let (pf, pa) = (sf["rev_particle_steps"].as_u64().unwrap(), sa["rev_particle_steps"].as_u64().unwrap());
    eprintln!("particle-steps full {pf}, adaptive {pa}; steps {}", sa["adaptive"]);
    assert!(pf > 0 && pa * 3 < pf, "adaptive {pa} against full {pf}");
    for s in sa["adaptive"].as_array().unwrap() {
        assert!(s["predicted"].as_u64().unwrap() > 0 && s["audited"].as_u64().unwrap() >= 1, "{s}");
        assert!(s["error_max"].as_f64().unwrap() <= 0.05, "{s}");
    }
    assert_eq!(sa["adaptive"].as_array().unwrap().len(), 3);
    assert!(sf["adaptive"].as_array().unwrap().iter().all(|s| s["predicted"] == 0 && s["run"] == 16));
}

/// Increments too large to stay elastic run the DEM, and the run says why: every evaluation
/// counted under one reason, per step and in the run's total, and named on the progress line.
#[test]
fn increments_that_are_not_elastic_are_counted_by_reason() {
    let dir = tmp_dir("adaptive", "refused");
    let p = rev_problem(&dir, "large.json", |v| {
        v["mesh"]["rectangle"]["cells"] = serde_json::json!([2, 2]);
        v["steps"] = 2.into();
        v["dirichlet"][1]["uy"] = (-2e-3).into();
        v["material"]["rev"]["adaptive"] = serde_json::json!({});
    });
    let out = dir.join("o");
    let o = fe2(&p, &out, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("not predicted: "), "{}", stderr(&o));
    let s = summary(&out);
    let total = |r: &serde_json::Value| {
        ["unrelaxed", "skin", "contact_change", "sliding"].iter().map(|k| r[k].as_u64().unwrap()).sum::<u64>()
    };
    assert_eq!(s["predicted_evaluations"], 0, "{s}");
    // Evaluations at the committed F (the initial state, a zero increment) predict nothing.
    let (refused, evaluations) = (total(&s["refused"]), s["evaluations"].as_u64().unwrap());
    assert!(refused > 0 && refused <= evaluations, "{refused} of {evaluations}: {}", s["refused"]);
    let per_step: u64 = s["adaptive"].as_array().unwrap().iter().map(|a| total(&a["refused_evaluations"])).sum();
    assert_eq!(per_step, total(&s["refused"]));
    assert!(
        s["refused"]["sliding"].as_u64().unwrap() + s["refused"]["contact_change"].as_u64().unwrap() > 0,
        "{}",
        s["refused"]
    );
}

/// A tolerance no prediction meets: every increment is solved again in full, and the run gives
/// the full run's numbers exactly.
#[test]
fn a_failed_audit_solves_the_increment_in_full() {
    let dir = tmp_dir("adaptive", "fallback");
    let full = elastic(&dir, "full.json", None);
    let strict = elastic(&dir, "strict.json", Some(serde_json::json!({"audit": 1.0, "tolerance": 1e-12})));
    let (a, b) = (dir.join("full"), dir.join("strict"));
    assert!(fe2(&full, &a, &[]).status.success());
    let o = fe2(&strict, &b, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The same answers; Newton's count has the audited solve too.
    let cols = |t: String| t.lines().map(|l| l.rsplit_once(',').unwrap().0.to_string()).collect::<Vec<_>>();
    assert_eq!(cols(results(&a).0), cols(results(&b).0));
    assert_eq!(results(&a).1, results(&b).1);
    let s = summary(&b);
    for st in s["adaptive"].as_array().unwrap() {
        assert_eq!(st["fallbacks"], 1, "{st}");
        assert_eq!(st["predicted"], 0, "{st}");
        assert_eq!(st["audited"], 16, "{st}");
    }
}

/// Stopped after a step and resumed: the same files as the run that was not stopped, and the
/// particle-steps of the whole run.
#[test]
fn an_adaptive_run_resumes_bit_for_bit() {
    let dir = tmp_dir("adaptive", "resume");
    let ad = elastic(&dir, "adaptive.json", Some(serde_json::json!({})));
    let (a, b) = (dir.join("once"), dir.join("twice"));
    assert!(fe2(&ad, &a, &[]).status.success());
    assert_eq!(fe2(&ad, &b, &["--max-steps", "1"]).status.code(), Some(1));
    let o = fe2(&ad, &b, &["--resume"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(results(&a), results(&b));
    let (sa, sb) = (summary(&a), summary(&b));
    assert_eq!(sa["adaptive"].as_array().unwrap().len(), sb["adaptive"].as_array().unwrap().len());
    for (x, y) in sa["adaptive"].as_array().unwrap().iter().zip(sb["adaptive"].as_array().unwrap()) {
        for k in ["predicted", "run", "audited", "error_mean", "error_max", "fallbacks", "particle_steps"] {
            assert_eq!(x[k], y[k], "{k}");
        }
    }
    assert_eq!(sa["rev_particle_steps"], sb["rev_particle_steps"]);
}

/// `"continued": true`: the Newton iterates after a point's first DEM run of a step continue
/// that run instead of starting again from the committed state. Fewer particle-steps, the
/// reactions within 1 % of the full run's before the peak, every continued trial audited as a
/// prediction is, the same numbers for 1 and 2 threads and across a resume.
#[test]
fn continued_iterates_cost_less_and_resume_bit_for_bit() {
    let dir = tmp_dir("adaptive", "continued");
    let make = |name: &str, adaptive: Option<serde_json::Value>| {
        rev_problem(&dir, name, |v| {
            v["mesh"]["rectangle"]["cells"] = serde_json::json!([2, 2]);
            v["steps"] = 2.into();
            v["dirichlet"][1]["uy"] = (-2e-3).into();
            v["newton"]["modified"] = false.into();
            if let Some(a) = &adaptive {
                v["material"]["rev"]["adaptive"] = a.clone();
            }
        })
    };
    let full = make("full.json", None);
    let cont = make("cont.json", Some(serde_json::json!({"continued": true, "tolerance": 1e3})));
    let (a, b, c, d) = (dir.join("full"), dir.join("c1"), dir.join("c2"), dir.join("resumed"));
    assert!(fe2(&full, &a, &[]).status.success());
    let o = fe2(&cont, &b, &["--threads", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("continued from the step's previous iterate"), "{}", stderr(&o));
    assert!(fe2(&cont, &c, &["--threads", "2"]).status.success());
    assert_eq!(results(&b), results(&c), "continued runs do not depend on the thread count");
    assert_eq!(fe2(&cont, &d, &["--max-steps", "1"]).status.code(), Some(1));
    assert!(fe2(&cont, &d, &["--resume"]).status.success());
    assert_eq!(results(&b), results(&d), "a continued run resumes bit for bit");
    let (sf, sc) = (summary(&a), summary(&b));
    assert!(sc["continued_evaluations"].as_u64().unwrap() > 0, "{sc}");
    let (pf, pc) = (sf["rev_particle_steps"].as_u64().unwrap(), sc["rev_particle_steps"].as_u64().unwrap());
    eprintln!("particle-steps full {pf}, continued {pc}; steps {}", sc["adaptive"]);
    assert!(pc < pf, "continued {pc} against full {pf}");
    for st in sc["adaptive"].as_array().unwrap() {
        assert!(st["predicted"].as_u64().unwrap() > 0 && st["audited"].as_u64().unwrap() >= 1, "{st}");
        assert_eq!(st["fallbacks"], 0, "{st}");
    }
    let (rf, rc) = (top(&a), top(&b));
    for k in 1..rf.len() {
        assert!((rc[k] - rf[k]).abs() <= 1e-2 * rf[k].abs(), "step {k}: reaction {} against {}", rc[k], rf[k]);
    }
}

/// Continuing a fixed-steps or strain-steps evaluation would change what the protocol answers
/// (its run from the committed state in its steps): refused with the field named.
#[test]
fn continued_iterates_need_the_equilibrium_protocol() {
    let dir = tmp_dir("adaptive", "continued_fixed");
    let p = rev_problem(&dir, "fixed.json", |v| {
        v["material"]["rev"]["protocol"] = serde_json::json!({"fixed_steps": {"steps": 100}});
        v["material"]["rev"]["adaptive"] = serde_json::json!({"continued": true});
    });
    let o = fe2(&p, &dir.join("o"), &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("material.rev.adaptive.continued"), "{}", stderr(&o));
}
