//! The material-point interface shared by the FE solver, FE² and the Python module: a point
//! answers `P(F)` (first Piola–Kirchhoff) and, when asked, `B_iJkL = ∂P_iJ/∂F_kL`; its analytic
//! laws (for verification); batches of points evaluated in parallel; the acoustic tensor.
//!
//! Newton protocol: each `evaluate(F_trial)` re-applies the whole increment from the
//! *committed* state; `commit` accepts the last trial when the macro step converges,
//! `rollback` discards it. Failures are typed (`Error::is_recoverable`): a point that did not
//! settle or blew up asks for a smaller step, invalid input stops the run.

pub mod acoustic;
pub mod batch;
pub mod laws;

pub use acoustic::{acoustic_tensor, det_q, fd_tangent, min_det_q};
pub use batch::Par;
pub use batch::{Audit, Batch, MaterialBatch};
pub use laws::{Law, LinearElastic, NeoHookean};

use crate::error::{Error, Result};
use crate::math::{Mat2, Tensor4};

/// What an evaluation must return: a residual check wants the stress only, and must not pay
/// for a tangent (for an REV, 4–8 relaxed perturbation runs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Want {
    Stress,
    StressAndTangent,
}

impl Want {
    pub fn tangent(self) -> bool {
        self == Want::StressAndTangent
    }
}

/// The answer of a material point: `P`, and `B` when it was asked for (a point may give it
/// anyway when it costs nothing).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Response {
    pub p: Mat2,
    pub b: Option<Tensor4>,
}

/// A constitutive point with a history.
pub trait Material: Send {
    /// Scratch memory of an evaluation, one per thread; never part of the state.
    type Scratch: Default + Send;
    /// Stress (and tangent when `want` asks) at the trial deformation gradient, from the
    /// committed history.
    /// `scratch` is the caller's (a batch keeps one per worker between calls); `par` says whether
    /// the point may run loops of its own in parallel on the caller's pool.
    fn evaluate(&mut self, f: &Mat2, want: Want, scratch: &mut Self::Scratch, par: Par) -> Result<Response>;
    /// Accepts the last trial state as the new history.
    fn commit(&mut self);
    /// Discards the last trial state.
    fn rollback(&mut self);
    /// A tangent of the last trial state for analysis — the loss of ellipticity, det Q — when
    /// the material computes it apart from the tangent it gives Newton (an REV whose Newton
    /// matrix is the contact stiffness and whose det Q maps come from the paper's perturbation
    /// tangent); `None` when it does not. NaN entries mark a tangent that could not be had.
    fn analysis_tangent(&mut self, _scratch: &mut Self::Scratch, _par: Par) -> Result<Option<Tensor4>> {
        Ok(None)
    }
    /// What the point is, as JSON (its law and its parameters, an REV's contact law, size,
    /// boundary and settings): a saved state restores only into a point of the same identity, so
    /// that a state saved from another material never answers for this one. Null: not checked.
    fn identity(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// What this point's evaluations have counted since it was made (an REV's fallbacks).
    fn counters(&self) -> Counters {
        Counters::default()
    }
    /// Adaptive fidelity: `(audit fraction, tolerance)` when the point may answer from a
    /// prediction (an adaptive REV), `None` when it always runs its full model.
    fn adaptive(&self) -> Option<(f64, f64)> {
        None
    }
    /// Whether the last trial was answered from a prediction.
    fn predicted(&self) -> bool {
        false
    }
    /// Allows (or forbids) answers from predictions in the evaluations that follow.
    fn allow_predictions(&mut self, _on: bool) {}
    /// Whether every evaluation starts from the committed state (see
    /// [`MaterialBatch::trials_from_committed`]).
    fn trials_from_committed(&self) -> bool {
        true
    }
    /// Audits a predicted trial: runs the full model at the trial F from the committed state
    /// and returns the prediction's error against it (the trial stays the prediction); `None`
    /// when the trial was not predicted.
    fn audit(&mut self, _scratch: &mut Self::Scratch, _par: Par) -> Result<Option<f64>> {
        Ok(None)
    }
    /// The committed state, serialised (empty for a law without history).
    fn save(&self) -> Result<Vec<u8>>;
    /// Restores a committed state written by [`Material::save`]; the trial is discarded.
    fn restore(&mut self, bytes: &[u8]) -> Result<()>;
}

/// Events of material-point evaluations a run reports (summed over a batch by
/// [`MaterialBatch::counters`]): none of them changes a converged answer, each says how it was had.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// Perturbation tangents that could not settle, replaced by the committed tangent (or the
    /// contact-stiffness operator).
    pub tangent_fallbacks: u64,
    /// Evaluations answered from a state that had not settled (`accept_unsettled`).
    pub unsettled_evaluations: u64,
    /// Condensed tangents asked of states far from equilibrium, answered with their affine part.
    pub unrelaxed_condensations: u64,
    /// Evaluations answered from an elastic prediction (adaptive REVs), audits not included.
    #[serde(default)]
    pub predicted_evaluations: u64,
    /// DEM particle-steps of the evaluations (steps × discs; the perturbation tangent's own
    /// runs not included), audits included.
    #[serde(default)]
    pub rev_particle_steps: u64,
    /// Evaluations that continued the DEM from the step's previous trial (adaptive REVs,
    /// `continued`), audits not included.
    #[serde(default)]
    pub continued_evaluations: u64,
    /// Adaptive REVs: evaluations that could not be predicted, by reason (audits not
    /// included).
    #[serde(default)]
    pub refused: Refused,
}

/// Why evaluations of adaptive REVs ran the DEM instead of answering from the prediction
/// (`rev::adaptive::predict`), counted per evaluation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Refused {
    /// The committed state was too far from equilibrium to condense (a fixed-steps or
    /// strain-steps REV is never relaxed), or its condensation failed.
    pub unrelaxed: u64,
    /// The predicted motion left the neighbour list's skin.
    pub skin: u64,
    /// A contact carrying force would open, or a new one form.
    pub contact_change: u64,
    /// A contact would reach its Coulomb limit.
    pub sliding: u64,
}

impl Refused {
    /// Evaluations refused, all reasons.
    pub fn total(&self) -> u64 {
        self.unrelaxed + self.skin + self.contact_change + self.sliding
    }
    fn zip(self, o: Refused, f: impl Fn(u64, u64) -> u64) -> Refused {
        Refused {
            unrelaxed: f(self.unrelaxed, o.unrelaxed),
            skin: f(self.skin, o.skin),
            contact_change: f(self.contact_change, o.contact_change),
            sliding: f(self.sliding, o.sliding),
        }
    }
}

impl std::ops::Add for Counters {
    type Output = Counters;
    fn add(self, o: Counters) -> Counters {
        Counters {
            tangent_fallbacks: self.tangent_fallbacks + o.tangent_fallbacks,
            unsettled_evaluations: self.unsettled_evaluations + o.unsettled_evaluations,
            unrelaxed_condensations: self.unrelaxed_condensations + o.unrelaxed_condensations,
            predicted_evaluations: self.predicted_evaluations + o.predicted_evaluations,
            rev_particle_steps: self.rev_particle_steps + o.rev_particle_steps,
            continued_evaluations: self.continued_evaluations + o.continued_evaluations,
            refused: self.refused.zip(o.refused, |a, b| a + b),
        }
    }
}

impl std::ops::Sub for Counters {
    type Output = Counters;
    fn sub(self, o: Counters) -> Counters {
        Counters {
            tangent_fallbacks: self.tangent_fallbacks - o.tangent_fallbacks,
            unsettled_evaluations: self.unsettled_evaluations - o.unsettled_evaluations,
            unrelaxed_condensations: self.unrelaxed_condensations - o.unrelaxed_condensations,
            predicted_evaluations: self.predicted_evaluations - o.predicted_evaluations,
            rev_particle_steps: self.rev_particle_steps - o.rev_particle_steps,
            continued_evaluations: self.continued_evaluations - o.continued_evaluations,
            refused: self.refused.zip(o.refused, |a, b| a - b),
        }
    }
}

/// Checks that a trial F is admissible: finite, with det F > 0.
pub fn check_admissible(f: &Mat2) -> Result<()> {
    if f.iter().all(|v| v.is_finite()) && f.determinant() > 0.0 {
        Ok(())
    } else {
        Err(Error::Inadmissible(format!(
            "F = {:?} (det F = {}; it must be finite with det F > 0)",
            crate::math::flat(f),
            f.determinant()
        )))
    }
}
