//! What the CLI prints on stdout when a command finishes.

use crate::app::run::RunSummary;
use crate::dem::prepare::PrepReport;
use std::path::Path;

/// The summary of `femxdem prepare`.
pub fn prepared(n: u32, rep: &PrepReport, out: &Path) {
    println!(
        "prepared {n} discs: phi = {:.4}, z = {:.3} (rattler-free; {:.1}% rattlers), z_all = {:.3}, p = {:.5}, q = {:.2e}, unbalanced = {:.2e}, {} steps, {:.1} s -> {}",
        rep.phi,
        rep.z,
        100.0 * rep.rattlers,
        rep.z_all,
        rep.p,
        rep.q,
        rep.unbalanced,
        rep.steps,
        rep.wall_seconds,
        out.display()
    );
}

/// The summary of `femxdem rev` and `femxdem demo`.
pub fn run(s: &RunSummary, out: &Path) {
    if s.already_finished {
        println!("the run in {} is finished: nothing to resume (its summary follows)", out.display());
    }
    if let Some(k) = s.resumed_at_step {
        println!("resumed from the checkpoint at step {k}");
    }
    if let Some(o) = &s.onset {
        println!(
            "onset of det Q <= 0: alpha in ({:.5}, {:.5}] after {} bisection(s)",
            o.alpha_lo, o.alpha_hi, o.bisections
        );
    }
    if let Some(p) = &s.prep {
        println!(
            "prepared: phi = {:.4}, z = {:.3}, z_all = {:.3}, p = {:.5} ({} steps, {:.1} s)",
            p.phi, p.z, p.z_all, p.p, p.steps, p.wall_seconds
        );
    }
    println!(
        "path: {} discs, {} steps in {:.1} s ({:.0} ns per particle-step)\npeak q/p = {:.4}, final q/p = {:.4}, final p/sigma0 = {:.4}\nwrote {}/path.csv and {}/final.json",
        s.n,
        s.steps,
        s.path_seconds,
        s.ns_per_particle_step,
        s.peak_q_over_p,
        s.final_q_over_p,
        s.final_p,
        out.display(),
        out.display()
    );
}

/// The summary of `femxdem fe2`.
pub fn fe2(s: &crate::app::fe2::Fe2Summary, out: &Path) {
    if s.already_finished {
        println!("the run in {} is finished: nothing to resume (its summary follows)", out.display());
    }
    match (s.resumed_at_step, s.resumed_inside_after_iterations) {
        (Some(k), Some(i)) => {
            println!("resumed from the checkpoint inside step {}, after {i} of its Newton iterations", k + 1)
        }
        (Some(k), None) => println!("resumed from the checkpoint after step {k}"),
        _ => {}
    }
    let iters: Vec<String> = s.newton_iterations.iter().map(|k| k.to_string()).collect();
    println!(
        "fe2: {} cells, {} Gauss points, {} steps in {:.1} s; Newton iterations per step: {}; {} material-point evaluations ({:.1}/s)",
        s.cells,
        s.points,
        s.steps,
        s.wall_seconds,
        iters.join(" "),
        s.evaluations,
        s.evaluations_per_second
    );
    for (tag, f) in &s.reactions {
        println!("reaction on {tag}: ({:.6e}, {:.6e})", f[0], f[1]);
    }
    match &s.first_loss {
        Some(f) => println!(
            "det Q < 0 (beyond round-off) first at step {} (load {:.4}), Gauss point {} at ({:.4}, {:.4}): det Q = {:.4e}, theta = {:.3}",
            f.step, f.load, f.point, f.x, f.y, f.detq_min, f.theta_crit
        ),
        None => println!(
            "det Q > 0 at every Gauss point and step, up to round-off (or no tangent was computed)"
        ),
    }
    println!("wrote {}/reaction.csv, {}/gauss.csv, {}/step_*.vtu", out.display(), out.display(), out.display());
}

/// The summary of `femxdem ensemble`.
pub fn ensemble(runs: usize, seconds: f64, out: &Path) {
    println!(
        "ensemble: {runs} runs in {seconds:.1} s -> {}/ensemble.csv, {}/ensemble_summary.csv",
        out.display(),
        out.display()
    );
    print!("{}", std::fs::read_to_string(out.join("ensemble_summary.csv")).unwrap_or_default());
}
