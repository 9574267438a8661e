//! The elastic prediction of an increment: the REV's answer to `ΔF` from its condensed
//! tangent, as a DEM state, and whether the increment stays elastic.
//!
//! **The prediction.** At an equilibrium state the condensation gives the discs' motion per
//! unit `ΔF`, `Δu = K⁻¹ A_F ΔF` ([`LinearResponse::motion`]). The predicted state is the
//! committed one moved by it: every disc at `x + L x + Δw` (periodic cell, `L = ΔF F⁻¹`) or
//! `x + Δx` (wall box), rotated by `Δθ`, the cell at `F + ΔF`, and the contacts' springs and
//! forces updated by the DEM's own force update over that motion (incremental tangential
//! springs with their Coulomb limit, the dashpots off), the Love stress recomputed; every rate
//! is zero. To first order in `ΔF` its stress is `P + B:ΔF` with B the condensed tangent, and
//! it is a DEM state the DEM can continue from.
//!
//! **Elastic.** The prediction stands for the DEM's answer only where the linearisation holds:
//! every contact that carried force still does (none opens), every one is below its Coulomb
//! limit after the increment (`|ft| < μ fn`, with a margin of 1e-9: a contact that was sliding
//! and unloads sticks, one that slides on is clipped by the force update and refused), no pair that did not touch comes
//! into contact (a rattler or a neighbour engaging), and the motion stays inside the Verlet
//! skin of the neighbour list (else an unlisted pair might touch). Any of these failing is
//! named in [`Prediction::not_elastic`]. Contacts weaker than [`WEAK_CONTACT`] of the mean
//! normal force are exempt: in a relaxed packing of 100 discs a contact at 0.2 % of the mean
//! force slides under a strain of 3e-6, so that without the exemption no increment is
//! elastic; the force update clips it exactly all the same.

use super::condensed::{kernels, LinearResponse};
use super::sim::{Boundary, Simulation};
use super::Control;
use crate::math::Mat2;

/// The margin below the Coulomb limit that an elastic contact keeps, relative to `μ fn`.
pub const COULOMB_MARGIN: f64 = 1e-9;

/// Contacts whose normal force stays below this fraction of the mean (before and after the
/// increment) may slide, open or form in an elastic increment.
pub const WEAK_CONTACT: f64 = 1e-2;

/// Why an increment is not elastic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NotElastic {
    /// The neighbour list could not be rebuilt where the state is.
    ListRebuild,
    /// The predicted motion leaves the neighbour list's skin (an unlisted pair might touch).
    Skin,
    /// A contact that carried force opens.
    Opens,
    /// A pair that did not touch comes into contact.
    Forms,
    /// A contact reaches its Coulomb limit.
    Slides,
}

impl NotElastic {
    /// In words, for messages.
    pub fn as_str(self) -> &'static str {
        match self {
            NotElastic::ListRebuild => "the neighbour list cannot be rebuilt",
            NotElastic::Skin => "the motion leaves the neighbour list's skin",
            NotElastic::Opens => "a contact opens",
            NotElastic::Forms => "a contact forms",
            NotElastic::Slides => "a contact slides",
        }
    }
}

impl std::fmt::Display for NotElastic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A predicted state and, when the increment does not stay elastic, why.
#[derive(Clone, Debug)]
pub struct Prediction {
    pub state: Simulation,
    pub not_elastic: Option<NotElastic>,
}

impl Simulation {
    /// The elastic prediction of the increment `df` from this state (see the module doc), with
    /// `r` this state's [`Simulation::linear_response`].
    pub fn predict_elastic(&self, r: &LinearResponse, df: &Mat2) -> Prediction {
        let (dx, dth) = r.motion(df);
        let mut s = self.clone();
        // A list that may be stale (a state just loaded) is rebuilt where the state is, so that
        // every pair that could touch is checked.
        let base = match s.refresh_neighbours(&mut super::Workspace::default()) {
            Ok(true) => Some(s.clone()),
            Ok(false) => None,
            Err(_) => return Prediction { state: s, not_elastic: Some(NotElastic::ListRebuild) },
        };
        let sum = kernels(&mut s, &dx, &dth, df, true);
        s.stress = sum / s.cell.area();
        s.control = Control::hold(s.cell.f);
        s.refresh_rates();
        let (frame, _) = s.frame();
        s.max_ds2 = s.particles.s.iter().zip(&s.nlist.s_ref).fold(0.0f64, |m, (a, b)| m.max((a - b).norm_squared()));
        // Checked against the state as listed: this one, or its copy with the list rebuilt.
        let not_elastic = base.as_ref().unwrap_or(self).elastic_check(&s, &frame);
        Prediction { state: s, not_elastic }
    }

    /// Why the predicted state `s` of this one is not an elastic increment (None: it is).
    /// Contacts weaker than [`WEAK_CONTACT`] of the mean normal force (before and after) are
    /// let slide, open or form: the force update treats them exactly, and they carry too little
    /// to change the answer the audit measures.
    fn elastic_check(&self, s: &Simulation, frame: &Mat2) -> Option<NotElastic> {
        if s.nlist.s_ref.len() != s.n()
            || s.nlist.needs_rebuild(frame, &s.cell.h(), s.max_ds2, s.particles.max_radius())
        {
            return Some(NotElastic::Skin);
        }
        let mu = self.law.mu;
        let mu_w = match self.boundary {
            Boundary::Walls { mu } => mu,
            Boundary::Periodic => 0.0,
        };
        let (sum, n) = self
            .nlist
            .pairs
            .iter()
            .map(|p| p.fnorm)
            .chain(self.nlist.walls.iter().map(|w| w.fnorm))
            .filter(|&f| f > 0.0)
            .fold((0.0, 0usize), |(s, n), f| (s + f, n + 1));
        let weak = WEAK_CONTACT * sum / n.max(1) as f64;
        let contacts = self.nlist.pairs.iter().zip(&s.nlist.pairs).map(|(a, b)| (a.fnorm, b.fnorm, b.ft, mu));
        let walls = self.nlist.walls.iter().zip(&s.nlist.walls).map(|(a, b)| (a.fnorm, b.fnorm, b.ft, mu_w));
        let limit = 1.0 - COULOMB_MARGIN;
        for (fn0, fn1, ft1, mu) in contacts.chain(walls) {
            if fn0.max(fn1) < weak {
                continue;
            }
            match (fn0 > 0.0, fn1 > 0.0) {
                (false, false) => {}
                (false, true) => return Some(NotElastic::Forms),
                (true, false) => return Some(NotElastic::Opens),
                (true, true) if mu > 0.0 && ft1.abs() >= limit * mu * fn1 => return Some(NotElastic::Slides),
                (true, true) => {}
            }
        }
        None
    }
}
