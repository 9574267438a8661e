//! Ensembles over sizes, seeds and inertial numbers: independent samples in parallel (rayon),
//! each with its own seed derived from the scene's, aggregated in a fixed order so that the
//! output is bitwise identical whatever the thread count.

use crate::app::run::{run_scene_from, RunOptions};
use crate::dem::prepare::prepare;
use crate::dem::Boundary;
use crate::error::{Error, Result};
use crate::io::csv::{fmt, read_columns};
use crate::io::scene::Scene;
use crate::progress::{Progress, Silent};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to run.
#[derive(Clone, Debug)]
pub struct EnsembleSpec {
    pub sizes: Vec<u32>,
    pub samples: u32,
    pub boundary: Boundary,
    /// Inertial numbers of the path (None: the scene's, and no `inertial` column).
    pub inertial: Option<Vec<f64>>,
    /// Reuse samples whose run already finished (their `final.json` exists and their
    /// `scene.json` is the scene they would be run with now), and continue interrupted ones
    /// from their checkpoints.
    pub resume: bool,
}

/// Seed of sample `k` of size `n`: SplitMix64 of the base seed mixed with n and k, so that
/// samples are independent and reproducible.
pub fn sample_seed(base: u64, n: u32, k: u32) -> u64 {
    let mut z = base ^ ((n as u64) << 32 | k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Folder of one sample's path.
pub fn sample_dir(out: &Path, inertial: Option<f64>, n: u32, k: u32) -> PathBuf {
    match inertial {
        Some(i) => out.join(format!("I{i:e}")).join(format!("N{n}")).join(format!("s{k}")),
        None => out.join(format!("N{n}")).join(format!("s{k}")),
    }
}

/// One sample's series: α, q/p and p at each output, its peak and final q/p, and seconds.
#[derive(Clone, Debug)]
pub struct SampleResult {
    pub n: u32,
    pub k: u32,
    pub inertial: Option<f64>,
    pub alpha: Vec<f64>,
    pub qp: Vec<f64>,
    pub p: Vec<f64>,
    pub seconds: f64,
}

/// The scene of sample `k` of size `n`: its own seed, the ensemble's boundary, no packing.
fn sample_scene(scene: &Scene, spec: &EnsembleSpec, n: u32, k: u32, inertial: Option<f64>) -> Scene {
    let mut sc = scene.clone();
    sc.sample.n = n;
    sc.sample.seed = sample_seed(scene.sample.seed, n, k);
    sc.boundary = spec.boundary;
    sc.packing = None;
    if let Some(i) = inertial {
        sc.loading.inertial_number = i;
    }
    sc
}

/// Whether a finished sample in `dir` can be reused for `scene`: it must have been run with
/// exactly that scene (an input error names the first field that differs).
fn finished_for(dir: &Path, scene: &Scene) -> Result<bool> {
    if !dir.join("final.json").is_file() {
        return Ok(false);
    }
    let f = dir.join("scene.json");
    let name = f.display().to_string();
    let old: Scene = match crate::io::json::read(&f, "scene") {
        Ok(s) => s,
        Err(_) => return Ok(false),
    };
    if &old == scene {
        return Ok(true);
    }
    let (a, b) = (serde_json::to_value(&old).unwrap_or_default(), serde_json::to_value(scene).unwrap_or_default());
    let (field, was, now) =
        crate::diff::difference(&a, &b).unwrap_or_else(|| ("(scene)".into(), "?".into(), "?".into()));
    Err(Error::input(
        &name,
        &field,
        "",
        &format!(
            "this sample was run with a different scene (`{field}` was {was}, now {now}); resume into a new --out \
             folder, or run without --resume to replace it"
        ),
    ))
}

/// Samples one ensemble may run per size (each a run with a folder of its own).
pub const MAX_SAMPLES: u32 = 10_000;

fn run_job(scene: &Scene, spec: &EnsembleSpec, out: &Path, n: u32, k: u32) -> Result<Vec<SampleResult>> {
    let levels: Vec<Option<f64>> = match &spec.inertial {
        Some(v) => v.iter().map(|&i| Some(i)).collect(),
        None => vec![None],
    };
    let mut prepared: Option<(crate::dem::Simulation, crate::dem::prepare::PrepReport)> = None;
    let mut results = Vec::new();
    for i in levels {
        let dir = sample_dir(out, i, n, k);
        let sci = sample_scene(scene, spec, n, k, i);
        let t0 = Instant::now();
        let timing = dir.join("seconds.txt");
        let reused = spec.resume && finished_for(&dir, &sci)?;
        if !reused {
            std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
            let text = serde_json::to_string_pretty(&sci).unwrap_or_default();
            crate::io::atomic::write(&dir.join("scene.json"), text.as_bytes())?;
            let (sim, rep) = match &prepared {
                Some(p) => p.clone(),
                None => {
                    let p = prepare(&sci.recipe(), &Silent)?;
                    prepared = Some(p.clone());
                    p
                }
            };
            // An interrupted sample continues from its checkpoint (which checks the scene).
            let opts = RunOptions { resume: spec.resume, ..RunOptions::default() };
            run_scene_from(&sci, Some((sim, Some(rep))), &dir, opts, &Silent).map_err(|e| {
                e.context(&format!("sample N{n}/s{k}{}", i.map(|i| format!(" I={i:e}")).unwrap_or_default()))
            })?;
        }
        // Wall time of the run (kept beside it, so that a resumed study still reports it).
        let seconds = if reused {
            std::fs::read_to_string(&timing).ok().and_then(|t| t.trim().parse().ok()).unwrap_or(f64::NAN)
        } else {
            let s = t0.elapsed().as_secs_f64();
            crate::io::atomic::write(&timing, format!("{s}\n").as_bytes())?;
            s
        };
        let cols = read_columns(&dir.join("path.csv"), &["alpha", "q_over_p", "p"])?;
        results.push(SampleResult {
            n,
            k,
            inertial: i,
            alpha: cols.iter().map(|r| r[0]).collect(),
            qp: cols.iter().map(|r| r[1]).collect(),
            p: cols.iter().map(|r| r[2]).collect(),
            seconds,
        });
    }
    Ok(results)
}

/// Refuses a list that names a value twice (two jobs would run into one folder at once).
fn check_unique<T: PartialEq + std::fmt::Display>(v: &[T], flag: &str) -> Result<()> {
    for (k, x) in v.iter().enumerate() {
        if v[..k].contains(x) {
            return Err(Error::input("(command line)", flag, x, "is listed twice"));
        }
    }
    Ok(())
}

/// Mean and sample standard deviation (n − 1), summed in a fixed order.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (mean, var.sqrt())
}

/// Runs the ensemble into `out`: each sample's `path.csv` in `N<n>/s<k>/` (under `I<I>/` for
/// an inertial study), `ensemble.csv` (mean ± std of q/p and p at every output α) and
/// `ensemble_summary.csv` (peak and final q/p per size, mean ± std, and the run times).
pub fn run_ensemble(
    scene: &Scene,
    spec: &EnsembleSpec,
    out: &Path,
    progress: &dyn Progress,
) -> Result<Vec<SampleResult>> {
    check_unique(&spec.sizes, "--sizes")?;
    if let Some(p) = &scene.packing {
        // Each sample is prepared from its own seed: a packing would be silently ignored.
        return Err(Error::input(
            "(scene)",
            "packing",
            p.display(),
            "an ensemble prepares its own samples (one per size and seed); run a packing with `femxdem rev`, \
             or remove `packing` from the scene",
        ));
    }
    if let Some(v) = &spec.inertial {
        check_unique(v, "--inertial")?;
    }
    crate::io::atomic::check_output_dir(out, "--out")?;
    // Largest first, so that two threads finish together.
    if !(1..=MAX_SAMPLES).contains(&spec.samples) {
        return Err(Error::input("(ensemble)", "samples", spec.samples, &format!("must be in [1, {MAX_SAMPLES}]")));
    }
    let mut jobs: Vec<(u32, u32)> = spec.sizes.iter().flat_map(|&n| (0..spec.samples).map(move |k| (n, k))).collect();
    jobs.sort_by_key(|&(n, k)| (std::cmp::Reverse(n), k));
    progress.set_length(jobs.len() as u64);
    let outcome: Vec<Result<Vec<SampleResult>>> = jobs
        .par_iter()
        .map(|&(n, k)| {
            let r = run_job(scene, spec, out, n, k);
            progress.inc(1);
            r
        })
        .collect();
    let mut all = Vec::new();
    let mut failures = Vec::new();
    for r in outcome {
        match r {
            Ok(v) => all.extend(v),
            // A scene that contradicts a finished sample is the user's input: say so first.
            Err(e @ Error::Input { .. }) => return Err(e),
            Err(e) => failures.push(e.to_string()),
        }
    }
    // Fixed order for the reductions: size, inertial level, sample.
    all.sort_by_key(|a| (a.n, a.k));
    write_tables(spec, out, &all)?;
    if !failures.is_empty() {
        return Err(Error::Runtime(format!("{} sample(s) failed: {}", failures.len(), failures.join("; "))));
    }
    Ok(all)
}

fn write_tables(spec: &EnsembleSpec, out: &Path, all: &[SampleResult]) -> Result<()> {
    let bname = spec.boundary.name();
    let levels: Vec<Option<f64>> = match &spec.inertial {
        Some(v) => v.iter().map(|&i| Some(i)).collect(),
        None => vec![None],
    };
    let with_i = spec.inertial.is_some();
    let path = out.join("ensemble.csv");
    let mut t = String::from("n,boundary,alpha,qp_mean,qp_std,p_mean,p_std,samples");
    let spath = out.join("ensemble_summary.csv");
    let mut st = String::from(
        "n,boundary,peak_qp_mean,peak_qp_std,final_qp_mean,final_qp_std,final_p_mean,final_p_std,samples,seconds_mean",
    );
    if with_i {
        t.push_str(",inertial");
        st.push_str(",inertial");
    }
    t.push('\n');
    st.push('\n');
    let mut sizes = spec.sizes.clone();
    sizes.sort_unstable();
    sizes.dedup();
    for &n in &sizes {
        for &lev in &levels {
            let group: Vec<&SampleResult> = all.iter().filter(|r| r.n == n && r.inertial == lev).collect();
            if group.is_empty() {
                continue;
            }
            let rows = group.iter().map(|r| r.alpha.len()).min().unwrap_or(0);
            let suffix = lev.map(|i| format!(",{}", fmt(i))).unwrap_or_default();
            for j in 0..rows {
                let alpha = group[0].alpha[j];
                if group.iter().any(|r| r.alpha[j] != alpha) {
                    return Err(Error::Runtime(format!("N{n}: samples disagree on the output alpha at row {j}")));
                }
                let (qm, qs) = mean_std(&group.iter().map(|r| r.qp[j]).collect::<Vec<_>>());
                let (pm, ps) = mean_std(&group.iter().map(|r| r.p[j]).collect::<Vec<_>>());
                t.push_str(&format!(
                    "{n},{bname},{},{},{},{},{},{}{suffix}\n",
                    fmt(alpha),
                    fmt(qm),
                    fmt(qs),
                    fmt(pm),
                    fmt(ps),
                    group.len()
                ));
            }
            let peaks: Vec<f64> =
                group.iter().map(|r| r.qp.iter().skip(1).cloned().fold(f64::NEG_INFINITY, f64::max)).collect();
            let finals: Vec<f64> = group.iter().map(|r| *r.qp.last().unwrap_or(&f64::NAN)).collect();
            let pfinal: Vec<f64> = group.iter().map(|r| *r.p.last().unwrap_or(&f64::NAN)).collect();
            let (a, b) = mean_std(&peaks);
            let (c, d) = mean_std(&finals);
            let (e, f) = mean_std(&pfinal);
            let secs = group.iter().map(|r| r.seconds).sum::<f64>() / group.len() as f64;
            st.push_str(&format!(
                "{n},{bname},{a:.6},{b:.6},{c:.6},{d:.6},{e:.6},{f:.6},{},{secs:.2}{suffix}\n",
                group.len()
            ));
        }
    }
    crate::io::atomic::write(&path, t.as_bytes())?;
    crate::io::atomic::write(&spath, st.as_bytes())
}
