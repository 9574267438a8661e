//! Loading paths `F(α) = F_start + α·G0` at a controlled inertial number, with any mix of
//! strain- and stress-controlled components of F.

use crate::dem::cell::{Comp, Control, PathKind};
use crate::dem::measure::{measure, Measure};
use crate::dem::prepare::{equilibrate, Equilibrium};
use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::math::Mat2;
use crate::rev::tangent::{tangent_on_path, TangentRow, TangentSpec};
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

/// A loading path.
#[derive(Clone, Debug)]
pub struct PathSpec {
    /// Direction G0 of the strain-controlled components.
    pub g0: Mat2,
    pub kind: PathKind,
    /// Control of each component of F, flattening `[11, 12, 21, 22]`.
    pub comps: [Comp; 4],
    /// Inertial number `I = ε̇·sqrt(⟨m⟩/σ0)`, with ε̇ = α̇·max|eig(sym G0)|.
    pub inertial: f64,
    pub alpha_end: f64,
    /// Output interval in α.
    pub output_every: f64,
    /// Relax to equilibrium (F held) before each output.
    pub relax_at_output: bool,
    /// Stress servo on stress-controlled components: gain β (fraction of the stress error
    /// corrected per step at the affine stiffness), cap as a multiple of ε̇.
    pub servo_gain: f64,
    pub servo_cap: f64,
    pub sigma0: f64,
    pub equilibrium: Equilibrium,
    /// Tangent evaluations along the path (`every` = 0: none).
    pub tangent: TangentSpec,
}

/// The strain rate that α̇ = 1 produces: the largest |eigenvalue| of sym(G0) over the
/// strain-controlled components.
pub fn strain_rate_per_alpha(g0: &Mat2, comps: &[Comp; 4]) -> f64 {
    let mut g = *g0;
    for (c, comp) in comps.iter().enumerate() {
        if matches!(comp, Comp::Stress(_)) {
            g[(c / 2, c % 2)] = 0.0;
        }
    }
    let s = (g + g.transpose()) * 0.5;
    let (a, b, d) = (s[(0, 0)], s[(0, 1)], s[(1, 1)]);
    let mean = 0.5 * (a + d);
    let r = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mean + r).abs().max((mean - r).abs())
}

/// Step counts of a path: total steps, steps between outputs, and the adjusted α̇.
pub fn path_steps(sim: &Simulation, spec: &PathSpec) -> Result<(u64, u64, f64)> {
    let per_alpha = strain_rate_per_alpha(&spec.g0, &spec.comps);
    if !(per_alpha > 0.0) {
        return Err(Error::Runtime(
            "the path has no strain-controlled rate: G0 vanishes on its strain components".into(),
        ));
    }
    let t_ref = (sim.particles.mean_mass() / spec.sigma0).sqrt();
    let alpha_rate = spec.inertial / t_ref / per_alpha;
    let steps = (spec.alpha_end / (alpha_rate * sim.dt)).ceil();
    if !(steps.is_finite() && steps <= 1e12) {
        return Err(Error::Runtime(format!("the path needs {steps:e} steps")));
    }
    // Outputs every α_end/n_out exactly: the step count is a multiple of n_out.
    let n_out = ((spec.alpha_end / spec.output_every).round() as u64).max(1);
    let every = ((steps / n_out as f64).ceil() as u64).max(1);
    let steps = every * n_out;
    // α̇ adjusted so that the last step lands exactly on α_end.
    Ok((steps, every, spec.alpha_end / (steps as f64 * sim.dt)))
}

/// Where a path run stands: step `k` of `steps`, an output every `every` steps.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PathCursor {
    pub k: u64,
    pub steps: u64,
    pub every: u64,
    pub alpha_end: f64,
}

/// Sets the cell control for the path from the current state (F_start = current F).
pub fn start_path(sim: &mut Simulation, spec: &PathSpec) -> Result<PathCursor> {
    let (steps, every, alpha_rate) = path_steps(sim, spec)?;
    let per_alpha = strain_rate_per_alpha(&spec.g0, &spec.comps);
    let mut c = Control::hold(sim.cell.f);
    c.g0 = spec.g0;
    c.kind = spec.kind;
    c.comps = spec.comps;
    c.alpha_rate = alpha_rate;
    c.gain = spec.servo_gain;
    c.max_rate = spec.servo_cap * alpha_rate * per_alpha;
    sim.set_control(c);
    Ok(PathCursor { k: 0, steps, every, alpha_end: spec.alpha_end })
}

/// Brings the REV to equilibrium with the strain-controlled components of F held (the stress
/// servo keeps acting on the others). Returns the steps taken.
pub fn relax(sim: &mut Simulation, eq: &Equilibrium, sigma0: f64) -> Result<u64> {
    let rate = sim.control.alpha_rate;
    sim.control.alpha_rate = 0.0;
    sim.refresh_rates();
    let n = equilibrate(sim, eq, sigma0, None);
    sim.control.alpha_rate = rate;
    sim.refresh_rates();
    n
}

/// Output callback: the state, its measurements, the tangent when one is due, and the cursor
/// just after the output.
pub type OnRow<'a> = dyn FnMut(&Simulation, &Measure, Option<&TangentRow>, &PathCursor) -> Result<()> + 'a;

/// Measurements of an output row, and the tangent when row `row` is due for one (every
/// `tangent.every`-th row, the initial one included).
/// A tangent whose runs do not reach equilibrium within `max_steps` is reported as NaN (and
/// on stderr) rather than ending the path: the path itself is not affected by it.
pub fn output_row(sim: &Simulation, spec: &PathSpec, row: u64) -> Result<(Measure, Option<TangentRow>)> {
    let every = u64::from(spec.tangent.every);
    let t = if every > 0 && row.is_multiple_of(every) {
        Some(match tangent_on_path(sim, spec, &spec.tangent) {
            Ok(t) => t,
            Err(crate::Error::Runtime(e)) => {
                eprintln!("femxdem: tangent at alpha = {} failed, written as NaN: {e}", sim.control.alpha);
                TangentRow::failed()
            }
            Err(e) => return Err(e),
        })
    } else {
        None
    };
    Ok((measure(sim), t))
}

/// Advances a started path to its end; `on_row` receives every output, the last one at
/// α = α_end exactly. A cursor restored with its state continues bit for bit.
pub fn advance_path(
    sim: &mut Simulation,
    spec: &PathSpec,
    cur: &mut PathCursor,
    on_row: &mut OnRow,
    bar: Option<&ProgressBar>,
) -> Result<()> {
    if let Some(b) = bar {
        b.set_length(cur.steps);
    }
    while cur.k < cur.steps {
        cur.k += 1;
        let k = cur.k;
        let alpha = if k == cur.steps { cur.alpha_end } else { cur.alpha_end * (k as f64 / cur.steps as f64) };
        sim.step_to(alpha)?;
        if k.is_multiple_of(cur.every) || k == cur.steps {
            if spec.relax_at_output {
                relax(sim, &spec.equilibrium, spec.sigma0)?;
            }
            let (m, t) = output_row(sim, spec, k / cur.every)?;
            on_row(sim, &m, t.as_ref(), cur)?;
            if let Some(b) = bar {
                b.set_position(k);
            }
        }
    }
    Ok(())
}

/// Advances a copy of a path run from step `from` to step `to` of cursor `cur`'s schedule
/// (no outputs, no relaxation).
pub fn advance_steps(sim: &mut Simulation, cur: &PathCursor, from: u64, to: u64) -> Result<()> {
    for k in from + 1..=to {
        let alpha = if k == cur.steps { cur.alpha_end } else { cur.alpha_end * (k as f64 / cur.steps as f64) };
        sim.step_to(alpha)?;
    }
    Ok(())
}

/// Runs the whole path from the current state, the initial state included as the first row.
pub fn run_path(sim: &mut Simulation, spec: &PathSpec, on_row: &mut OnRow, bar: Option<&ProgressBar>) -> Result<()> {
    let mut cur = start_path(sim, spec)?;
    let (m, t) = output_row(sim, spec, 0)?;
    on_row(sim, &m, t.as_ref(), &cur)?;
    advance_path(sim, spec, &mut cur, on_row, bar)
}
