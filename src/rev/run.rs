//! Running a scene end to end: packing (prepared or loaded) → path → `path.csv`, `final.json`.

use crate::dem::prepare::{prepare, time_step, PrepReport};
use crate::dem::Simulation;
use crate::error::Result;
use crate::io::csv::PathWriter;
use crate::io::packing;
use crate::io::scene::Scene;
use crate::rev::path::run_path;
use indicatif::ProgressBar;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// What a run reports.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub n: usize,
    pub prep: Option<PrepReport>,
    pub peak_q_over_p: f64,
    pub final_q_over_p: f64,
    pub final_p: f64,
    pub steps: u64,
    pub path_seconds: f64,
    pub ns_per_particle_step: f64,
}

/// Prepares the scene's packing, or loads the one it names, with the scene's contact law
/// and time step applied for loading.
pub fn initial_state(scene: &Scene, bar: Option<&ProgressBar>) -> Result<(Simulation, Option<PrepReport>)> {
    let (mut sim, rep) = match &scene.packing {
        Some(p) => (packing::read(p)?.0, None),
        None => {
            let (s, r) = prepare(&scene.sample, &scene.contact, &scene.preparation, &scene.numerics, bar)?;
            (s, Some(r))
        }
    };
    sim.law = scene.contact.law(scene.preparation.sigma0, scene.contact.mu);
    sim.dt = time_step(&sim.particles, &sim.law, scene.numerics.dt_factor);
    sim.nlist.skin = scene.numerics.skin * scene.sample.mean_diameter;
    sim.refresh_dashpots();
    sim.invalidate_neighbours();
    Ok((sim, rep))
}

/// Runs a scene into `out`: writes `path.csv` (flushed per row) and `final.json`.
pub fn run_scene(scene: &Scene, out: &Path, bar: Option<&ProgressBar>) -> Result<RunSummary> {
    std::fs::create_dir_all(out).map_err(|e| crate::Error::io(out, e))?;
    let (mut sim, prep) = initial_state(scene, bar)?;
    if let Some(r) = &prep {
        packing::write(&out.join("prepared.json"), &packing::to_file(&sim, scene.preparation.sigma0, "prepared"))?;
        let _ = r;
    }
    let mut w = PathWriter::create(&out.join("path.csv"))?;
    let spec = scene.path_spec();
    let (mut peak, mut last_qp, mut last_p) = (f64::NEG_INFINITY, 0.0, 0.0);
    let step0 = sim.step;
    let t0 = Instant::now();
    if let Some(b) = bar {
        b.set_position(0);
        b.set_message("loading path");
    }
    run_path(
        &mut sim,
        &spec,
        &mut |s, m| {
            if s.control.alpha > 0.0 {
                peak = peak.max(m.q_over_p);
            }
            last_qp = m.q_over_p;
            last_p = m.p;
            w.row(s, m)
        },
        bar,
    )?;
    let secs = t0.elapsed().as_secs_f64();
    let steps = sim.step - step0;
    packing::write(
        &out.join("final.json"),
        &packing::to_file(&sim, scene.preparation.sigma0, "final state of the path"),
    )?;
    Ok(RunSummary {
        n: sim.n(),
        prep,
        peak_q_over_p: peak,
        final_q_over_p: last_qp,
        final_p: last_p,
        steps,
        path_seconds: secs,
        ns_per_particle_step: secs * 1e9 / (steps.max(1) as f64 * sim.n() as f64),
    })
}
