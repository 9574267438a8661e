//! Driving an REV: to a target F at a controlled inertial number (or in a fixed number of
//! steps), and relaxing it to equilibrium with F held.

use crate::dem::cell::{Comp, Control};
use crate::dem::equilibrium::{equilibrate, Equilibrium};
use crate::dem::{Simulation, Workspace};
use crate::error::{Error, Result};
use crate::math::{piola, Mat2};
use serde::{Deserialize, Serialize};

/// The strain rate that α̇ = 1 produces: the largest |eigenvalue| of sym(G0) over the
/// strain-controlled components.
pub fn strain_rate_per_alpha(g0: &Mat2, comps: &[Comp; 4]) -> f64 {
    let g = Control::strain_part(comps, g0);
    let s = (g + g.transpose()) * 0.5;
    let (a, b, d) = (s[(0, 0)], s[(0, 1)], s[(1, 1)]);
    let mean = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mean + r).abs().max((mean - r).abs())
}

/// The step schedule of a path (or a drive): where a run stands: step `k` of `steps`, an output every `every` steps.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PathCursor {
    pub k: u64,
    pub steps: u64,
    pub every: u64,
    pub alpha_end: f64,
}

impl PathCursor {
    /// The path parameter after step `k`: `α_end·k/steps`, exactly `α_end` at the last step.
    #[inline]
    pub fn alpha_at(&self, k: u64) -> f64 {
        if k == self.steps {
            self.alpha_end
        } else {
            self.alpha_end * (k as f64 / self.steps as f64)
        }
    }
}

/// Time unit of the inertial number, `t_ref = sqrt(⟨m⟩/σ0)`: I = ε̇·t_ref.
pub fn inertial_time(sim: &Simulation, sigma0: f64) -> f64 {
    (sim.particles.mean_mass() / sigma0).sqrt()
}

/// Steps that drive the cell from its F to `target` at inertial number `inertial`
/// (ε̇ = I/t_ref, measured on the larger of max|eig(sym ΔF)| and |ΔF|/√2 so that a rotation
/// has a rate too); 0 when F is already there.
pub fn drive_steps(sim: &Simulation, target: &Mat2, inertial: f64, sigma0: f64) -> Result<u64> {
    let df = target - sim.cell.f;
    let per_alpha = strain_rate_per_alpha(&df, &[Comp::Strain; 4]).max(df.norm() / 2f64.sqrt());
    if !(per_alpha > 0.0) {
        return Ok(0);
    }
    let steps = (per_alpha * inertial_time(sim, sigma0) / (inertial * sim.dt)).ceil();
    if !(steps.is_finite() && steps <= 1e12) {
        return Err(Error::Runtime(format!("driving to F = {:?} needs {steps:e} steps", crate::math::flat(target))));
    }
    Ok((steps as u64).max(1))
}

/// Drives the cell linearly from its current F to `target` at inertial number `inertial`,
/// ending exactly at `target`. Returns the steps taken.
pub fn drive(sim: &mut Simulation, ws: &mut Workspace, target: &Mat2, inertial: f64, sigma0: f64) -> Result<u64> {
    let steps = drive_steps(sim, target, inertial, sigma0)?;
    drive_in_steps(sim, ws, target, steps)
}

/// Drives the cell linearly from its current F to `target` in exactly `steps` steps (0: the
/// cell is only held), ending exactly at `target`.
pub fn drive_in_steps(sim: &mut Simulation, ws: &mut Workspace, target: &Mat2, steps: u64) -> Result<u64> {
    let f0 = sim.cell.f;
    if steps == 0 || target == &f0 {
        sim.set_control(Control::hold(f0));
        return Ok(0);
    }
    let rate = 1.0 / (steps as f64 * sim.dt);
    sim.set_control(Control::hold(f0).along(target - f0, Default::default(), rate));
    let schedule = PathCursor { k: 0, steps, every: steps, alpha_end: 1.0 };
    sim.steps_to(ws, steps, |k| schedule.alpha_at(k))?;
    sim.control = Control::hold(*target);
    sim.cell.f = *target;
    sim.refresh_rates();
    Ok(steps)
}

/// Brings the REV to equilibrium with the strain-controlled components of F held (the stress
/// servo keeps acting on the others). Returns the steps taken.
pub fn relax(sim: &mut Simulation, ws: &mut Workspace, eq: &Equilibrium, sigma0: f64) -> Result<u64> {
    let rate = sim.control.alpha_rate;
    sim.control.alpha_rate = 0.0;
    sim.refresh_rates();
    let n = equilibrate(sim, ws, eq, sigma0, &mut |_| {});
    sim.control.alpha_rate = rate;
    sim.refresh_rates();
    n
}

/// Drive to `target` at inertial number `inertial`, then relax: the paper's equilibrium
/// protocol. Returns `P = J σ F⁻ᵀ` of the settled state.
pub fn settle(
    sim: &mut Simulation,
    ws: &mut Workspace,
    target: &Mat2,
    inertial: f64,
    eq: &Equilibrium,
    sigma0: f64,
) -> Result<Mat2> {
    drive(sim, ws, target, inertial, sigma0)?;
    relax(sim, ws, eq, sigma0)?;
    Ok(piola_of(sim))
}

/// `P = J σ F⁻ᵀ` of a state.
pub fn piola_of(sim: &Simulation) -> Mat2 {
    piola(&sim.stress, &sim.cell.f)
}
