//! `femxdem bench`: cost per particle-step and per contact-step, one thread, of three stages:
//! the preparation (gas compaction and isotropic servo), a strain-controlled path (the paper's
//! biaxial) and a stress-controlled one (the drained biaxial, σxx held at −σ0), with the
//! breakdown of `Simulation::step` into its stages.

use crate::dem::prepare::prepare;
use crate::dem::{Simulation, Workspace};
use crate::error::Result;
use crate::io::scene::{loose_recipe, CompKind, Scene};
use crate::progress::Silent;
use crate::rev::path::start_path;
use serde::Serialize;
use std::time::Instant;

#[derive(Serialize)]
pub struct BenchRow {
    pub n: usize,
    /// "strain", "stress" or "prepare".
    pub stage: String,
    pub steps: u64,
    pub mean_contacts: f64,
    pub ns_per_particle_step: f64,
    pub ns_per_contact_step: f64,
    pub neighbour_builds: u64,
    /// Memory of one committed REV of this size (a clone of the state), per disc.
    pub state_bytes_per_disc: f64,
    /// Share of the time in each stage of a step: predict, neighbours, forces, correct, control
    /// (not measured for the preparation, which runs untimed steps). The steps run as paths run
    /// them ([`Simulation::steps`]), where a corrector and the next predictor share one pass,
    /// timed as `correct`; `predict` is then only the first step's and those after a servo
    /// refresh.
    pub stage_share: [f64; 5],
    /// The instruction-set level the hot kernels ran at (`src/dem/isa.rs`).
    pub kernels: &'static str,
}

/// The paths the bench times: the default scene's biaxial path, strain-controlled or with σxx
/// held at −σ0 (drained).
fn path_scene(drained: bool) -> Scene {
    let mut s = Scene::default();
    if drained {
        s.loading.control[0][0] = CompKind::Stress;
        s.loading.stress[0][0] = -s.preparation.sigma0;
    }
    s
}

/// Times `steps` steps of a path from `base` (after 200 untimed ones), stage by stage.
fn time_path(base: &Simulation, scene: &Scene, steps: u64, stage: &str) -> Result<BenchRow> {
    let mut sim = base.clone();
    start_path(&mut sim, &scene.path_spec())?;
    let mut ws = Workspace::timed();
    sim.steps(&mut ws, 200)?;
    ws.timers = Some(Default::default());
    let builds0 = sim.nlist.builds;
    let mut contacts = 0usize;
    let t0 = Instant::now();
    // In runs of 100 steps (as the paths take them), the contacts counted after each.
    let mut done = 0;
    while done < steps {
        let run = 100.min(steps - done);
        sim.steps(&mut ws, run)?;
        done += run;
        contacts += sim.n_contacts();
    }
    let secs = t0.elapsed().as_secs_f64();
    let mean_contacts = contacts as f64 / steps.div_ceil(100) as f64;
    let t = ws.timers.unwrap_or_default();
    let tot = t.total();
    Ok(BenchRow {
        n: sim.n(),
        stage: stage.into(),
        steps,
        mean_contacts,
        ns_per_particle_step: secs * 1e9 / (steps as f64 * sim.n() as f64),
        ns_per_contact_step: secs * 1e9 / (steps as f64 * mean_contacts.max(1.0)),
        neighbour_builds: sim.nlist.builds - builds0,
        state_bytes_per_disc: sim.clone().memory_bytes() as f64 / sim.n() as f64,
        stage_share: [t.predict / tot, t.neighbours / tot, t.forces / tot, t.correct / tot, t.control / tot],
        kernels: crate::dem::isa::isa().name(),
    })
}

/// For each size: prepares a sample (timed: the preparation stage, to a looser equilibrium
/// since only the step cost is measured), then times `steps` steps of the strain- and the
/// stress-controlled biaxial path at I = 1e-3 from it.
pub fn measure(sizes: &[u32], steps: u64) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    for &n in sizes {
        let t0 = Instant::now();
        let (sim, rep) = prepare(&loose_recipe(n, 1), &Silent)?;
        let prep_secs = t0.elapsed().as_secs_f64();
        rows.push(time_path(&sim, &path_scene(false), steps, "strain")?);
        rows.push(time_path(&sim, &path_scene(true), steps, "stress")?);
        let contacts = sim.n_contacts() as f64;
        rows.push(BenchRow {
            n: sim.n(),
            stage: "prepare".into(),
            steps: rep.steps,
            mean_contacts: contacts,
            ns_per_particle_step: prep_secs * 1e9 / (rep.steps as f64 * sim.n() as f64),
            ns_per_contact_step: prep_secs * 1e9 / (rep.steps as f64 * contacts.max(1.0)),
            neighbour_builds: sim.nlist.builds,
            state_bytes_per_disc: sim.clone().memory_bytes() as f64 / sim.n() as f64,
            stage_share: [f64::NAN; 5],
            kernels: crate::dem::isa::isa().name(),
        });
    }
    Ok(rows)
}

/// Times `steps` steps of the strain- and the stress-controlled biaxial path from each packing
/// file (the same REVs another code can load: `validation/bench_vs_yade.py`).
pub fn measure_packings(packings: &[std::path::PathBuf], steps: u64) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    for path in packings {
        let (sim, _) = crate::io::packing::read(path)?;
        rows.push(time_path(&sim, &path_scene(false), steps, "strain")?);
        rows.push(time_path(&sim, &path_scene(true), steps, "stress")?);
    }
    Ok(rows)
}

fn check_args(sizes: &[u32], steps: u64) -> Result<()> {
    if steps == 0 {
        return Err(crate::Error::input("(command line)", "--steps", steps, "must be >= 1"));
    }
    if let Some(&n) = sizes.iter().find(|&&n| !(10..=2_000_000).contains(&n)) {
        return Err(crate::Error::input("(command line)", "--sizes", n, "each size must be in [10, 2000000]"));
    }
    Ok(())
}

/// The bench as a table (or JSON) on stdout: on fresh samples of each size, or on the given
/// packing files.
pub fn run(sizes: &[u32], packings: &[std::path::PathBuf], steps: u64, json: bool) -> Result<()> {
    check_args(sizes, steps)?;
    for p in packings {
        if !p.is_file() {
            return Err(crate::Error::input("(command line)", "--packing", p.display(), "no such file"));
        }
    }
    let rows = if packings.is_empty() { measure(sizes, steps)? } else { measure_packings(packings, steps)? };
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
        return Ok(());
    }
    println!(
        "one thread, kernels {}; strain and stress stages: {steps} steps each; prepare: the whole preparation",
        crate::dem::isa::isa().name()
    );
    println!(
        "{:>6} {:>8} {:>10} {:>12} {:>12} {:>8} {:>8}  predict/neigh/forces/correct+predict/control",
        "N", "stage", "contacts", "ns/p-step", "ns/c-step", "builds", "B/disc"
    );
    for r in &rows {
        let sh: Vec<String> =
            r.stage_share.iter().filter(|x| x.is_finite()).map(|x| format!("{:.0}%", 100.0 * x)).collect();
        println!(
            "{:>6} {:>8} {:>10.0} {:>12.1} {:>12.1} {:>8} {:>8.0}  {}",
            r.n,
            r.stage,
            r.mean_contacts,
            r.ns_per_particle_step,
            r.ns_per_contact_step,
            r.neighbour_builds,
            r.state_bytes_per_disc,
            sh.join("/")
        );
    }
    Ok(())
}

/// One row of the material-point bench.
#[derive(Serialize)]
pub struct MaterialRow {
    pub n: usize,
    pub points: usize,
    pub threads: usize,
    /// "stress", "tangent (parallel perturbations)", "tangent (serial perturbations)",
    /// "tangent (paired perturbations)" (the paired reference, runs in parallel) or
    /// "tangent (contact stiffness)".
    pub what: String,
    /// Wall seconds of one batch evaluation, and material-point evaluations per second.
    pub seconds: f64,
    pub evaluations_per_second: f64,
}

/// The cost of a batch of `points` REVs of `n` discs (all copies of one prepared packing) on
/// the current thread pool: one evaluation at a small biaxial increment (the paper's
/// equilibrium protocol), stress only, with the perturbation tangent nested two ways — the
/// perturbations of each point in parallel, or serial inside a parallel batch — with the
/// paired reference, and with the contact-stiffness tangent.
pub fn material(n: u32, points: usize) -> Result<Vec<MaterialRow>> {
    use crate::material::{Batch, MaterialBatch, Want};
    use crate::rev::material::{RevMaterial, RevSettings};
    let (sim, _) = prepare(&loose_recipe(n, 1), &Silent)?;
    let f = vec![crate::math::Mat2::new(1.0005, 0.0, 0.0, 0.9995); points];
    let (mut p, mut b) = (vec![crate::math::Mat2::zeros(); points], vec![[0.0; 16]; points]);
    let mut rows = Vec::new();
    use crate::rev::tangent::{Reference, TangentKind, TangentSpec};
    let contact = TangentSpec { kind: TangentKind::ContactStiffness, ..TangentSpec::default() };
    let paper = TangentSpec {
        kind: TangentKind::Perturbation,
        rattlers: crate::rev::tangent::Rattlers::Moving,
        ..TangentSpec::default()
    };
    let paired = TangentSpec { reference: Reference::Paired, ..paper.clone() };
    let condensed = |sliding| TangentSpec { kind: TangentKind::Condensed, sliding, ..TangentSpec::default() };
    use crate::dem::Sliding;
    // The stress-only and condensed rows, whose ratio is the condensation's cost, are the best of
    // five evaluations (these machines are noisy); the perturbation rows one each. The batch
    // decides the nesting of its points' perturbation runs (`Par::nested`); the two
    // "perturbations" rows force it either way, over the same parallel loop of points.
    use crate::material::{Material, Par};
    for (what, want, nest, tangent, repeats) in [
        ("stress", Want::Stress, None, TangentSpec::default(), 5),
        ("tangent (condensed, coulomb, geometric)", Want::StressAndTangent, None, condensed(Sliding::Coulomb), 5),
        ("tangent (condensed, keep_kt, geometric)", Want::StressAndTangent, None, condensed(Sliding::KeepKt), 5),
        ("tangent (parallel perturbations)", Want::StressAndTangent, Some(Par::Parallel), paper.clone(), 1),
        ("tangent (serial perturbations)", Want::StressAndTangent, Some(Par::Serial), paper.clone(), 1),
        ("tangent (paired perturbations)", Want::StressAndTangent, None, paired.clone(), 1),
        ("tangent (contact stiffness)", Want::StressAndTangent, None, contact.clone(), 1),
    ] {
        let settings = std::sync::Arc::new(RevSettings { tangent, ..RevSettings::default() });
        let mut seconds = f64::INFINITY;
        for _ in 0..repeats {
            let mut revs = vec![RevMaterial::new(sim.clone(), settings.clone()); points];
            let t0 = Instant::now();
            if let Some(par) = nest {
                use rayon::prelude::*;
                let ws = crate::dem::Workspace::default;
                revs.par_iter_mut()
                    .map_init(ws, |ws, m| m.evaluate(&f[0], want, ws, par).map(|_| ()))
                    .collect::<Result<()>>()?;
            } else {
                Batch::new(revs).evaluate(None, &f, want, &mut p, &mut b)?;
            }
            seconds = seconds.min(t0.elapsed().as_secs_f64());
        }
        rows.push(MaterialRow {
            n: sim.n(),
            points,
            threads: rayon::current_num_threads(),
            what: what.into(),
            seconds,
            evaluations_per_second: points as f64 / seconds,
        });
    }
    Ok(rows)
}

/// The material-point bench as a table (or JSON) on stdout.
pub fn run_material(n: u32, points: usize, json: bool) -> Result<()> {
    check_args(&[n], 1)?;
    if points == 0 {
        return Err(crate::Error::input("(command line)", "--material", points, "must be >= 1"));
    }
    let rows = material(n, points)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
        return Ok(());
    }
    println!("batch of {points} REVs of {n} discs, {} threads, one evaluation:", rayon::current_num_threads());
    for r in &rows {
        println!("{:>36}: {:8.3} s ({:.2} evaluations/s)", r.what, r.seconds, r.evaluations_per_second);
    }
    Ok(())
}
