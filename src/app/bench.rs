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
    /// Share of the time in each stage of a step: predict, neighbours, forces, correct, control
    /// (not measured for the preparation, which runs untimed steps).
    pub stage_share: [f64; 5],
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
    for _ in 0..200 {
        sim.step(&mut ws)?;
    }
    ws.timers = Some(Default::default());
    let builds0 = sim.nlist.builds;
    let mut contacts = 0usize;
    let t0 = Instant::now();
    for k in 0..steps {
        sim.step(&mut ws)?;
        if k % 100 == 0 {
            contacts += sim.n_contacts();
        }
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
        stage_share: [t.predict / tot, t.neighbours / tot, t.forces / tot, t.correct / tot, t.control / tot],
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
            stage_share: [f64::NAN; 5],
        });
    }
    Ok(rows)
}

/// The bench as a table (or JSON) on stdout.
pub fn run(sizes: &[u32], steps: u64, json: bool) -> Result<()> {
    let rows = measure(sizes, steps)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
        return Ok(());
    }
    println!("one thread; strain and stress stages: {steps} steps each; prepare: the whole preparation");
    println!(
        "{:>6} {:>8} {:>10} {:>12} {:>12} {:>8}  predict/neigh/forces/correct/control",
        "N", "stage", "contacts", "ns/p-step", "ns/c-step", "builds"
    );
    for r in &rows {
        let sh: Vec<String> =
            r.stage_share.iter().filter(|x| x.is_finite()).map(|x| format!("{:.0}%", 100.0 * x)).collect();
        println!(
            "{:>6} {:>8} {:>10.0} {:>12.1} {:>12.1} {:>8}  {}",
            r.n,
            r.stage,
            r.mean_contacts,
            r.ns_per_particle_step,
            r.ns_per_contact_step,
            r.neighbour_builds,
            sh.join("/")
        );
    }
    Ok(())
}
