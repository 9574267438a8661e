//! The equilibrium criterion of an REV and the driver that runs a state until it holds.

use super::cell::Comp;
use super::measure::balance;
use super::sim::Simulation;
use super::workspace::Workspace;
use crate::error::{Error, Result};
use crate::math::{pressure, Mat2};
use serde::{Deserialize, Serialize};

/// When an REV counts as in equilibrium: unbalanced-force and -torque ratios ≤ `unbalanced`
/// and, for stress-controlled components, `|σ − σ*| ≤ stress·σ0`; tested every `check_every`
/// steps, for at most `max_steps` steps.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Equilibrium {
    pub unbalanced: f64,
    pub stress: f64,
    pub check_every: u64,
    pub max_steps: u64,
}

impl Default for Equilibrium {
    fn default() -> Self {
        Equilibrium { unbalanced: 1e-4, stress: 1e-3, check_every: 200, max_steps: 5_000_000 }
    }
}

/// Largest error of the stress-controlled components against their targets, over σ0 (for a
/// servoed shear, of σ12 and σ21 each: both must be within the tolerance).
pub fn stress_error(sim: &Simulation, sigma: &Mat2, sigma0: f64) -> f64 {
    let mut err = 0.0f64;
    for (c, comp) in sim.control.comps.iter().enumerate() {
        match *comp {
            Comp::Strain => {}
            Comp::Stress(t) | Comp::SymShear(t) => err = err.max((sigma[(c / 2, c % 2)] - t).abs() / sigma0),
        }
    }
    err
}

/// Where an equilibration stands, at each check.
#[derive(Clone, Copy, Debug)]
pub struct EqCheck {
    pub steps: u64,
    pub p: f64,
    pub unbalanced: f64,
    pub stress_error: f64,
}

/// Runs `sim` until the equilibrium criterion holds; stress-controlled components of the
/// current control are tested against their targets. `on_check` sees every check. Returns the
/// steps taken; [`Error::NotSettled`] past `max_steps`.
pub fn equilibrate(
    sim: &mut Simulation,
    ws: &mut Workspace,
    eq: &Equilibrium,
    sigma0: f64,
    on_check: &mut dyn FnMut(&EqCheck),
) -> Result<u64> {
    let start = sim.step;
    loop {
        sim.steps(ws, eq.check_every)?;
        // The balance only, not the whole measure (rattlers, fabric): 1.5 steps' worth at N = 3025.
        let m = balance(sim);
        let err = stress_error(sim, &sim.stress, sigma0);
        let steps = sim.step - start;
        on_check(&EqCheck { steps, p: pressure(&sim.stress), unbalanced: m.unbalanced, stress_error: err });
        if m.unbalanced.max(m.unbalanced_torque) <= eq.unbalanced && err <= eq.stress {
            return Ok(steps);
        }
        if steps >= eq.max_steps {
            return Err(Error::NotSettled(format!(
                "equilibrium not reached in {} steps (unbalanced force {:.3e}, torque {:.3e}, limit {:.1e}; stress error {:.3e}, limit {:.1e})",
                eq.max_steps, m.unbalanced, m.unbalanced_torque, eq.unbalanced, err, eq.stress
            )));
        }
    }
}
