//! Which tangent predicts what the REV does: at a state of a path, relax it, drive it on
//! quasi-statically along the path's own direction (loading) and along the reverse (unloading)
//! by a small axial strain h, relax again, and compare the measured ΔP with `B:ΔF` for each
//! tangent kind computed at the relaxed state.
//!
//! The error of a kind at (h, direction) is `‖B:ΔF − ΔP‖ / ‖ΔP‖` (Frobenius norms), with ΔF the
//! measured change of F (the stress-controlled components follow their servo, so ΔF is the
//! path's own). Every run is on a copy: the path is untouched.

use crate::dem::equilibrium::Equilibrium;
use crate::dem::{CondensedScratch, Simulation, Sliding, Workspace};
use crate::error::{Error, Result};
use crate::math::{Mat2, Tensor4};
use crate::progress::Silent;
use crate::rev::drive::{piola_of, relax, strain_rate_per_alpha};
use crate::rev::path::{advance_path, start_path, PathSpec};
use crate::rev::tangent::{perturbation_tangent, Rattlers, Reference, TangentKind, TangentSpec};
use serde::{Deserialize, Serialize};

/// The probe's settings: the axial strains h, the inertial number of its drives, the
/// equilibrium its relaxations reach, and the tangent kinds compared (by name).
#[derive(Clone, Debug, PartialEq)]
pub struct ProbeSpec {
    pub h: Vec<f64>,
    pub inertial: f64,
    pub equilibrium: Equilibrium,
    pub kinds: Vec<(String, TangentSpec)>,
}

/// The tangent kinds of the consistency study, by name: the paper's perturbation protocol
/// (δf = 0.1, ε = 2e-6, runs relaxed to 1e-4, rattlers moving), the paired reference, the
/// converged perturbation (runs relaxed to 1e-8, rattlers at rest), the affine (contact-stiffness)
/// operator keeping or dropping kt, and the condensed tangent with each sliding rule, with and
/// without geometric terms.
pub fn study_kinds() -> Vec<(String, TangentSpec)> {
    let pert = TangentSpec { kind: TangentKind::Perturbation, ..TangentSpec::default() };
    let mut v = vec![
        ("paper".to_string(), TangentSpec { rattlers: Rattlers::Moving, ..pert.clone() }),
        ("paired".to_string(), TangentSpec { reference: Reference::Paired, ..pert.clone() }),
        ("converged".to_string(), TangentSpec { unbalanced: 1e-8, ..pert }),
    ];
    for (name, sliding) in [("keep", Sliding::KeepKt), ("drop", Sliding::DropKt)] {
        let t = TangentSpec { kind: TangentKind::ContactStiffness, sliding, ..TangentSpec::default() };
        v.push((format!("affine_{name}"), t));
    }
    for (name, sliding) in [("keep", Sliding::KeepKt), ("drop", Sliding::DropKt), ("coulomb", Sliding::Coulomb)] {
        for geometric in [true, false] {
            let t = TangentSpec { kind: TangentKind::Condensed, sliding, geometric, ..TangentSpec::default() };
            v.push((format!("condensed_{name}{}", if geometric { "_geo" } else { "" }), t));
        }
    }
    v
}

/// One tangent of a probed state: its name and B (NaN when its runs failed, with the reason).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProbedTangent {
    pub kind: String,
    pub b: Tensor4,
    pub failure: Option<String>,
}

/// One relaxed drive of a probed state: h, +1 (along the path) or −1 (reverse), ΔF and ΔP.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProbedDrive {
    pub h: f64,
    pub direction: i8,
    pub df: Mat2,
    pub dp: Mat2,
}

/// What a probe measured at one state.
#[derive(Clone, Debug)]
pub struct Probe {
    /// The relaxed state's P and unbalanced ratio.
    pub p: Mat2,
    pub unbalanced: f64,
    pub tangents: Vec<ProbedTangent>,
    pub drives: Vec<ProbedDrive>,
}

/// `‖B:ΔF − ΔP‖ / ‖ΔP‖`, the relative error of a tangent's prediction.
pub fn prediction_error(b: &Tensor4, df: &Mat2, dp: &Mat2) -> f64 {
    (crate::math::contract(b, df) - dp).norm() / dp.norm()
}

/// Probes the state `sim` of the path `spec` (see the module's text).
pub fn probe(sim: &Simulation, spec: &PathSpec, probe: &ProbeSpec) -> Result<Probe> {
    let mut ws = Workspace::default();
    let mut base = sim.clone();
    relax(&mut base, &mut ws, &probe.equilibrium, spec.sigma0)?;
    let p = piola_of(&base);
    let unbalanced = crate::dem::measure::balance(&base).unbalanced;
    let (_, dfda) = base.control.path(base.control.alpha);
    let increment = crate::dem::Control::strain_part(&base.control.comps, &(dfda * spec.output_every));
    let mut scratch = CondensedScratch::default();
    let mut tangents = Vec::with_capacity(probe.kinds.len());
    for (name, t) in &probe.kinds {
        let b = match t.kind {
            TangentKind::ContactStiffness => Ok(base.contact_stiffness(t.sliding)),
            TangentKind::Condensed => base.condensed_tangent(t.condensed(), &mut scratch).map(|c| c.b),
            TangentKind::Perturbation => {
                let eq = t.run_equilibrium(&spec.equilibrium);
                perturbation_tangent(&base, &increment, t, &eq, spec.sigma0, crate::material::Par::Parallel)
                    .map(|d| d.b)
            }
        };
        tangents.push(match b {
            Ok(b) => ProbedTangent { kind: name.clone(), b, failure: None },
            Err(e) if e.is_recoverable() || matches!(e, Error::Runtime(_)) => {
                ProbedTangent { kind: name.clone(), b: [f64::NAN; 16], failure: Some(e.to_string()) }
            }
            Err(e) => return Err(e),
        });
    }
    let per_alpha = strain_rate_per_alpha(&spec.g0, &spec.comps);
    let mut drives = Vec::with_capacity(2 * probe.h.len());
    for &h in &probe.h {
        for direction in [1i8, -1] {
            let d = PathSpec {
                g0: spec.g0 * f64::from(direction),
                inertial: probe.inertial,
                alpha_end: h / per_alpha,
                output_every: h / per_alpha,
                relax_at_output: true,
                equilibrium: probe.equilibrium.clone(),
                tangent: TangentSpec::default(),
                ..spec.clone()
            };
            let mut s = base.clone();
            let mut cur = start_path(&mut s, &d)?;
            advance_path(&mut s, &mut ws, &d, &mut cur, &mut |_, _, _, _, _| Ok(()), &Silent)?;
            drives.push(ProbedDrive { h, direction, df: s.cell.f - base.cell.f, dp: piola_of(&s) - p });
        }
    }
    Ok(Probe { p, unbalanced, tangents, drives })
}
