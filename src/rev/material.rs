//! The REV as a [`Material`]: `evaluate(F)` drives a copy of the committed REV to F — at a
//! controlled inertial number and then relaxed to equilibrium (the paper's protocol), or in a
//! fixed number of DEM steps (YADE FEMxDEM's) — and returns `P = J σ F⁻ᵀ`; when asked, the
//! tangent: the paper's perturbation tangent or the contact-stiffness operator.

use crate::dem::equilibrium::Equilibrium;
use crate::dem::{Control, Simulation, Workspace};
use crate::error::{Error, Result};
use crate::material::{check_admissible, Material, Response, Want};
use crate::math::Mat2;
use crate::rev::drive::{drive_in_steps, piola_of, settle};
use crate::rev::tangent::{perturbation_tangent, TangentKind, TangentSpec};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// How an evaluation takes the REV from its committed F to the trial F.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Protocol {
    /// Drive at the REV's inertial number, then relax to the equilibrium criterion (the
    /// paper's).
    #[default]
    Equilibrium,
    /// Apply the increment linearly in a fixed number of DEM steps, with no equilibrium check
    /// (YADE FEMxDEM's).
    FixedSteps { steps: u64 },
}

/// How the REV answers as a material point.
#[derive(Clone, Debug, PartialEq)]
pub struct RevSettings {
    /// Stress scale σ0 of the inertial number.
    pub sigma0: f64,
    /// Inertial number of the strain increment.
    pub inertial: f64,
    pub equilibrium: Equilibrium,
    pub protocol: Protocol,
    /// The tangent; its perturbation runs relax to `tangent.unbalanced`.
    pub tangent: TangentSpec,
    /// Run the perturbations of one point in parallel (best when few points are evaluated at
    /// once; a parallel batch of many points is better served by serial perturbations).
    pub parallel_perturbations: bool,
}

impl Default for RevSettings {
    fn default() -> Self {
        RevSettings {
            sigma0: 1.0,
            inertial: 1e-3,
            equilibrium: Equilibrium { unbalanced: 1e-3, stress: 1e-3, check_every: 100, max_steps: 2_000_000 },
            protocol: Protocol::Equilibrium,
            tangent: TangentSpec::default(),
            parallel_perturbations: true,
        }
    }
}

/// One REV as a material point: its committed state, the last trial, and settings shared by
/// all the points of a batch.
#[derive(Clone, Debug)]
pub struct RevMaterial {
    committed: Simulation,
    trial: Option<Simulation>,
    pub settings: Arc<RevSettings>,
}

impl RevMaterial {
    /// An REV material from an equilibrium state, taken as the reference (F = I).
    pub fn new(mut sim: Simulation, settings: Arc<RevSettings>) -> Self {
        sim.cell.rebase();
        sim.control = Control::hold(sim.cell.f);
        RevMaterial { committed: sim, trial: None, settings }
    }
    /// The committed state.
    pub fn state(&self) -> &Simulation {
        &self.committed
    }
    /// The last trial state, if any.
    pub fn trial(&self) -> Option<&Simulation> {
        self.trial.as_ref()
    }
    /// The committed deformation gradient.
    pub fn f(&self) -> Mat2 {
        self.committed.cell.f
    }
}

impl Material for RevMaterial {
    type Scratch = Workspace;

    fn evaluate(&mut self, f: &Mat2, want: Want, ws: &mut Workspace) -> Result<Response> {
        check_admissible(f)?;
        let s = &*self.settings;
        let mut sim = self.committed.clone();
        let increment = f - sim.cell.f;
        match s.protocol {
            Protocol::Equilibrium => {
                settle(&mut sim, ws, f, s.inertial, &s.equilibrium, s.sigma0)?;
            }
            Protocol::FixedSteps { steps } => {
                drive_in_steps(&mut sim, ws, f, steps)?;
            }
        }
        let b = match (want, s.tangent.kind) {
            (Want::Stress, _) => None,
            (Want::StressAndTangent, TangentKind::ContactStiffness) => Some(sim.contact_stiffness(s.tangent.sliding)),
            (Want::StressAndTangent, TangentKind::Perturbation) => {
                let eq = s.tangent.run_equilibrium(&s.equilibrium);
                let d = perturbation_tangent(&sim, &increment, &s.tangent, &eq, s.sigma0, s.parallel_perturbations)?;
                Some(d.b)
            }
        };
        let p = piola_of(&sim);
        if !p.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite(format!("REV stress P = {:?} at step {}", crate::math::flat(&p), sim.step)));
        }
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
        bincode::serialize(&self.committed).map_err(|e| Error::Runtime(format!("serialising an REV: {e}")))
    }
    fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let mut sim: Simulation = bincode::deserialize(bytes)
            .map_err(|e| Error::input("(REV state)", "state", "", &format!("not an REV state: {e}")))?;
        sim.after_load();
        self.committed = sim;
        self.trial = None;
        Ok(())
    }
}
