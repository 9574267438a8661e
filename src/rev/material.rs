//! The REV as a [`Material`]: `evaluate(F)` drives a clone of the committed REV to F at a
//! controlled inertial number, relaxes it to equilibrium and returns `P = J σ F⁻ᵀ`; the
//! tangent follows the paper (Eqs. 10–11): a main step `δf·ΔF` along the increment, then
//! four perturbations `ε·Δ^{kL}` from its end state, each relaxed by the same criterion, run
//! in parallel: `B_iJkL = (P_iJ(main + εΔ^{kL}) − P_iJ(main))/ε` (or the central difference).

use crate::dem::cell::Comp;
use crate::dem::measure::{fluctuations, mean_square};
use crate::dem::prepare::Equilibrium;
use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::material::{check_admissible, Material, Response, Want};
use crate::math::{idx4, piola, Mat2, Tensor4, Vec2};
use crate::rev::path::{relax, strain_rate_per_alpha};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Finite-difference scheme of the tangent.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    Forward,
    Central,
}

/// The paper's tangent protocol.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TangentSettings {
    /// Main-step fraction δf of the increment ΔF (0 skips the main step).
    pub df: f64,
    /// Perturbation size ε.
    pub eps: f64,
    pub scheme: Scheme,
    /// Inertial number of the main step and the perturbations.
    pub inertial: f64,
}

impl Default for TangentSettings {
    fn default() -> Self {
        TangentSettings { df: 0.1, eps: 2e-6, scheme: Scheme::Forward, inertial: 1e-4 }
    }
}

/// How the REV answers as a material point.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RevSettings {
    /// Stress scale σ0 of the inertial number.
    pub sigma0: f64,
    /// Inertial number of the strain increment.
    pub inertial: f64,
    pub equilibrium: Equilibrium,
    pub tangent: TangentSettings,
}

impl Default for RevSettings {
    fn default() -> Self {
        RevSettings {
            sigma0: 1.0,
            inertial: 1e-3,
            equilibrium: Equilibrium { unbalanced: 1e-3, stress: 1e-3, check_every: 100, max_steps: 2_000_000 },
            tangent: TangentSettings::default(),
        }
    }
}

/// Drives the cell linearly from its current F to `target` at inertial number `inertial`
/// (ε̇ = I·sqrt(σ0/⟨m⟩), measured on the larger of max|eig(sym ΔF)| and |ΔF|/√2 so that a
/// rotation has a rate too), ending exactly at `target`. Returns the steps taken.
pub fn drive(sim: &mut Simulation, target: &Mat2, inertial: f64, sigma0: f64) -> Result<u64> {
    let f0 = sim.cell.f;
    let df = target - f0;
    let per_alpha = strain_rate_per_alpha(&df, &[Comp::Strain; 4]).max(df.norm() / 2f64.sqrt());
    let mut c = crate::dem::Control::hold(f0);
    if per_alpha > 0.0 {
        let t_ref = (sim.particles.mean_mass() / sigma0).sqrt();
        let steps = (per_alpha * t_ref / (inertial * sim.dt)).ceil();
        if !(steps.is_finite() && steps <= 1e12) {
            return Err(Error::Runtime(format!("driving to F = {target:?} needs {steps:e} steps")));
        }
        let steps = (steps as u64).max(1);
        c.g0 = df;
        c.alpha_rate = 1.0 / (steps as f64 * sim.dt);
        sim.set_control(c);
        for k in 1..=steps {
            sim.step_to(k as f64 / steps as f64)?;
        }
        sim.control = crate::dem::Control::hold(*target);
        sim.cell.f = *target;
        sim.refresh_rates();
        Ok(steps)
    } else {
        sim.set_control(c);
        Ok(0)
    }
}

/// `P = J σ F⁻ᵀ` of a state.
pub fn piola_of(sim: &Simulation) -> Mat2 {
    piola(&sim.stress, &sim.cell.f)
}

fn settle(sim: &mut Simulation, target: &Mat2, inertial: f64, s: &RevSettings) -> Result<Mat2> {
    drive(sim, target, inertial, s.sigma0)?;
    relax(sim, &s.equilibrium, s.sigma0)?;
    Ok(piola_of(sim))
}

/// What the paper's tangent protocol yields.
#[derive(Clone, Debug)]
pub struct TangentDetail {
    /// P at the end of the main step, and the tangent.
    pub p_main: Mat2,
    pub b: Tensor4,
    /// Displacement fluctuations of the main step (base → main end; zero without a main step)
    /// and their mean square, and the mean over the perturbation runs of ⟨δ²⟩ (main end →
    /// perturbed end).
    pub fluct_main: Vec<Vec2>,
    pub fluct_main_ms: f64,
    pub fluct_pert_ms: f64,
}

/// The paper's tangent from an equilibrium state `base` whose last increment was `increment`
/// (ΔF; zero skips the main step).
pub fn tangent(base: &Simulation, increment: &Mat2, s: &RevSettings) -> Result<TangentDetail> {
    let t = &s.tangent;
    let mut main = base.clone();
    let p_main = if t.df > 0.0 && increment.norm() > 0.0 {
        let target = main.cell.f + increment * t.df;
        settle(&mut main, &target, t.inertial, s)?
    } else {
        piola_of(&main)
    };
    let fluct_main = fluctuations(base, &main);
    let signs: &[f64] = match t.scheme {
        Scheme::Forward => &[1.0],
        Scheme::Central => &[1.0, -1.0],
    };
    let runs: Vec<(usize, f64)> = (0..4).flat_map(|c| signs.iter().map(move |&sg| (c, sg))).collect();
    // Collected in order: the result does not depend on the thread count.
    let answers: Vec<(Mat2, f64)> = runs
        .par_iter()
        .map(|&(c, sg)| {
            let mut sim = main.clone();
            let mut target = sim.cell.f;
            target[(c / 2, c % 2)] += sg * t.eps;
            let p = settle(&mut sim, &target, t.inertial, s)?;
            Ok((p, mean_square(&fluctuations(&main, &sim))))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut b = [0.0; 16];
    for (c, _) in runs.iter().enumerate().filter(|(_, r)| r.1 > 0.0) {
        let kl = runs[c].0;
        let dp = match t.scheme {
            Scheme::Forward => (answers[c].0 - p_main) / t.eps,
            Scheme::Central => (answers[c].0 - answers[c + 1].0) / (2.0 * t.eps),
        };
        for i in 0..2 {
            for jj in 0..2 {
                b[idx4(i, jj, kl / 2, kl % 2)] = dp[(i, jj)];
            }
        }
    }
    let fluct_pert_ms = answers.iter().map(|a| a.1).sum::<f64>() / answers.len() as f64;
    Ok(TangentDetail { p_main, b, fluct_main_ms: mean_square(&fluct_main), fluct_main, fluct_pert_ms })
}

/// One REV as a material point. `Clone` is cheap enough to batch over Gauss points (one copy
/// of the disc columns); it is `Send + Sync`.
#[derive(Clone, Debug)]
pub struct RevMaterial {
    committed: Simulation,
    trial: Option<Simulation>,
    pub settings: RevSettings,
}

impl RevMaterial {
    /// An REV material from an equilibrium state, taken as the reference (F = I).
    pub fn new(mut sim: Simulation, settings: RevSettings) -> Self {
        sim.cell.rebase();
        sim.control = crate::dem::Control::hold(sim.cell.f);
        RevMaterial { committed: sim, trial: None, settings }
    }
    /// The committed state.
    pub fn state(&self) -> &Simulation {
        &self.committed
    }
    /// The committed deformation gradient.
    pub fn f(&self) -> Mat2 {
        self.committed.cell.f
    }
}

impl Material for RevMaterial {
    type Scratch = ();
    fn evaluate(&mut self, f: &Mat2, want: Want, _: &mut ()) -> Result<Response> {
        check_admissible(f)?;
        let mut sim = self.committed.clone();
        let increment = f - sim.cell.f;
        let s = self.settings.clone();
        settle(&mut sim, f, s.inertial, &s)?;
        let b = if want.tangent() { Some(tangent(&sim, &increment, &s)?.b) } else { None };
        let p = piola_of(&sim);
        self.trial = Some(sim);
        Ok(Response { p, b })
    }
    fn commit(&mut self) {
        if let Some(t) = self.trial.take() {
            self.committed = t;
        }
    }
    fn rollback(&mut self) {
        self.trial = None;
    }
    fn save(&self) -> Result<Vec<u8>> {
        crate::io::snapshot::to_bytes(&self.committed)
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        self.committed = crate::io::snapshot::from_bytes(bytes)?;
        self.trial = None;
        Ok(())
    }
}
