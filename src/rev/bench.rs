//! `femxdem bench`: cost of the biaxial stage, one thread, per particle-step and per
//! contact-step, with the stage breakdown of `Simulation::step`.

use crate::dem::prepare::{prepare, Equilibrium, PrepSpec, Recipe, SampleSpec};
use crate::error::Result;
use crate::io::scene::LoadingSpec;
use crate::rev::path::path_steps;
use serde::Serialize;
use std::time::Instant;

#[derive(Serialize)]
pub struct BenchRow {
    pub n: usize,
    pub steps: u64,
    pub mean_contacts: f64,
    pub ns_per_particle_step: f64,
    pub ns_per_contact_step: f64,
    pub neighbour_builds: u64,
    /// Share of the time in each stage: predict, neighbours, forces, correct, control.
    pub stage_share: [f64; 5],
}

/// Prepares each size (to a looser equilibrium: only the step cost is measured), then times
/// `steps` steps of the paper's biaxial path at I = 1e-3.
pub fn measure(sizes: &[u32], steps: u64) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    for &n in sizes {
        let sample = SampleSpec { n, ..SampleSpec::default() };
        let prep = PrepSpec {
            equilibrium: Equilibrium { unbalanced: 1e-2, stress: 1e-2, ..Equilibrium::default() },
            ..PrepSpec::default()
        };
        let recipe = Recipe { sample, preparation: prep, ..Recipe::default() };
        let (mut sim, _) = prepare(&recipe, None)?;
        let scene_default = LoadingSpec::default();
        let spec = crate::io::scene::Scene { loading: scene_default, ..Default::default() }.path_spec();
        let (_, _, alpha_rate) = path_steps(&sim, &spec)?;
        let mut c = crate::dem::Control::hold(sim.cell.f);
        c.g0 = spec.g0;
        c.alpha_rate = alpha_rate;
        sim.set_control(c);
        // Warm up, then time.
        for _ in 0..200 {
            sim.step()?;
        }
        sim.timers = Default::default();
        let builds0 = sim.nlist.builds;
        let mut contacts = 0usize;
        let t0 = Instant::now();
        for k in 0..steps {
            sim.step()?;
            if k % 100 == 0 {
                contacts += sim.n_contacts();
            }
        }
        let secs = t0.elapsed().as_secs_f64();
        let mean_contacts = contacts as f64 / steps.div_ceil(100) as f64;
        let t = sim.timers;
        let tot = t.predict + t.neighbours + t.forces + t.correct + t.control;
        rows.push(BenchRow {
            n: sim.n(),
            steps,
            mean_contacts,
            ns_per_particle_step: secs * 1e9 / (steps as f64 * sim.n() as f64),
            ns_per_contact_step: secs * 1e9 / (steps as f64 * mean_contacts.max(1.0)),
            neighbour_builds: sim.nlist.builds - builds0,
            stage_share: [t.predict / tot, t.neighbours / tot, t.forces / tot, t.correct / tot, t.control / tot],
        });
    }
    Ok(rows)
}

pub fn run(sizes: &[u32], steps: u64, json: bool) -> Result<()> {
    let rows = measure(sizes, steps)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).unwrap_or_default());
    } else {
        println!("biaxial stage, one thread ({} steps each):", steps);
        println!(
            "{:>6} {:>10} {:>12} {:>12} {:>8}  predict/neigh/forces/correct/control",
            "N", "contacts", "ns/p-step", "ns/c-step", "builds"
        );
        for r in &rows {
            let sh: Vec<String> = r.stage_share.iter().map(|x| format!("{:.0}%", 100.0 * x)).collect();
            println!(
                "{:>6} {:>10.0} {:>12.1} {:>12.1} {:>8}  {}",
                r.n,
                r.mean_contacts,
                r.ns_per_particle_step,
                r.ns_per_contact_step,
                r.neighbour_builds,
                sh.join("/")
            );
        }
    }
    Ok(())
}
