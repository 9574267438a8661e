//! Adaptive fidelity: an REV answers from the elastic prediction of its increment
//! (`dem::predict`) where that prediction holds, and runs the DEM elsewhere.
//!
//! At an evaluation, the committed state's linear response (its condensed tangent, keep_kt with
//! the geometric terms, and the disc motion per unit ΔF; computed once per committed state, when
//! the state is within [`crate::rev::material::CONDENSE_UNBALANCED`] of equilibrium) predicts the
//! increment to the trial F. The point answers from it when every contact stays closed and
//! below its Coulomb limit, none forms and the motion stays in the Verlet skin; its trial is
//! then the predicted DEM state, its stress that state's `P`, its tangent the condensed one.
//! Any other increment, or a state too far from equilibrium, runs the DEM as a full point does.
//!
//! With `continued`, an iterate that is not predicted and lies nearer the step's last DEM
//! trial than the committed state continues the DEM from that trial (the equilibrium protocol:
//! driven and relaxed from there); its answer depends on the path of the step's iterates, so
//! it is audited as a prediction is.
//!
//! The audit (per accepted increment, chosen by the batch): a predicted or continued trial is
//! run again with the DEM from the committed state, and its error is
//! `‖P_pred − P_DEM‖ / max(‖P_DEM − P_c‖, ε‖P_c‖)` — the prediction's error relative to the
//! increment of stress it predicts (`P_c` the committed stress, ε = 1e-2 so that a vanishing
//! increment is measured against 1 % of the stress). The trial stays the prediction.

use crate::dem::predict::NotElastic;
use crate::dem::{CondensedOptions, LinearResponse, Simulation, Sliding, Workspace};
use crate::math::{Mat2, Tensor4};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The condensation the prediction uses: stuck springs kept (an elastic increment slides none)
/// and the geometric terms, which the DEM's force update has.
pub const PREDICTOR: CondensedOptions = CondensedOptions { sliding: Sliding::KeepKt, geometric: true };

/// The floor of the audit error's denominator, relative to the committed stress.
pub const AUDIT_FLOOR: f64 = 1e-2;

/// `"adaptive": {"predictor": "condensed", "audit": f, "tolerance": t}` of an REV material.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Adaptive {
    /// What predicts: the condensed tangent (the only predictor).
    pub predictor: Predictor,
    /// The fraction of the predicted points of an increment that the audit runs again with the
    /// DEM (at least one when any is predicted). Default 0.1.
    pub audit: f64,
    /// The largest audit error an increment accepts; above it every point of the increment
    /// runs the DEM. Default 0.05.
    pub tolerance: f64,
    /// Whether a Newton iterate that is not predicted continues the DEM from the point's
    /// previous trial of the step instead of starting again from the committed state (the
    /// equilibrium protocol only). Default false: measured on the localization problem, it
    /// needs 1.75× fewer particle-steps, but its post-peak reaction is 13 % low (docs/model.md).
    #[serde(skip_serializing_if = "is_false")]
    pub continued: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Default for Adaptive {
    fn default() -> Self {
        Adaptive { predictor: Predictor::Condensed, audit: 0.1, tolerance: 0.05, continued: false }
    }
}

/// The predictor of an adaptive REV.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Predictor {
    #[default]
    Condensed,
}

/// The audit error of a prediction `p_pred` against the DEM's `p_dem`, from the committed `p_c`
/// (see the module doc).
pub fn audit_error(p_pred: &Mat2, p_dem: &Mat2, p_c: &Mat2) -> f64 {
    (p_pred - p_dem).norm() / (p_dem - p_c).norm().max(AUDIT_FLOOR * p_c.norm()).max(f64::MIN_POSITIVE)
}

/// Why an increment was not predicted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// The committed state is farther from equilibrium than the condensation allows, or its
    /// condensation failed.
    Unrelaxed,
    /// The prediction is not an elastic increment.
    NotElastic(NotElastic),
}

impl Refusal {
    /// Counts this refusal in `r`.
    pub fn count(self, r: &mut crate::material::Refused) {
        match self {
            Refusal::Unrelaxed => r.unrelaxed += 1,
            Refusal::NotElastic(NotElastic::Skin | NotElastic::ListRebuild) => r.skin += 1,
            Refusal::NotElastic(NotElastic::Opens | NotElastic::Forms) => r.contact_change += 1,
            Refusal::NotElastic(NotElastic::Slides) => r.sliding += 1,
        }
    }
}

/// The elastic prediction of the increment from `committed` to `f`: the predicted state and
/// the condensed tangent, when the increment stays elastic (see the module doc), else why not.
/// `cache` holds the committed state's linear response, computed here at the first call for
/// that state; a state farther from equilibrium than `max_unbalanced` is not condensed.
pub fn predict(
    committed: &Simulation,
    cache: &mut Option<Arc<LinearResponse>>,
    f: &Mat2,
    ws: &mut Workspace,
    max_unbalanced: f64,
) -> Result<(Simulation, Tensor4), Refusal> {
    if cache.is_none() {
        if crate::dem::measure::balance(committed).unbalanced > max_unbalanced {
            return Err(Refusal::Unrelaxed);
        }
        let r = committed.linear_response(PREDICTOR, &mut ws.condensed).map_err(|_| Refusal::Unrelaxed)?;
        *cache = Some(Arc::new(r));
    }
    let r = cache.as_ref().ok_or(Refusal::Unrelaxed)?;
    let pred = committed.predict_elastic(r, &(f - committed.cell.f));
    match pred.not_elastic {
        Some(why) => Err(Refusal::NotElastic(why)),
        None => Ok((pred.state, r.condensed.b)),
    }
}
