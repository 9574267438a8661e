//! The batch of REV material points of an FE² problem, built from prepared states and a plan.

use super::plan::Plan;
use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::material::Batch;
use crate::rev::material::{RevMaterial, RevSettings};
use std::sync::Arc;

/// One REV per Gauss point: point k copies `states[plan.point_source[k]]` (taken as its
/// reference, F = I), with the friction of its zone when it has one. The settings are shared.
pub fn build(states: &[Simulation], plan: &Plan, settings: Arc<RevSettings>) -> Result<Batch<RevMaterial>> {
    if states.len() != plan.sources.len() {
        return Err(Error::Runtime(format!("{} states for {} packing sources", states.len(), plan.sources.len())));
    }
    let points = plan
        .point_source
        .iter()
        .zip(&plan.point_mu)
        .map(|(&s, mu)| {
            let mut sim = states[s].clone();
            if let Some(mu) = mu {
                sim.law.mu = *mu;
            }
            RevMaterial::new(sim, settings.clone())
        })
        .collect();
    Ok(Batch::new(points))
}
