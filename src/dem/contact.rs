//! The pair law: linear spring–dashpot normal force, incremental tangential spring with
//! Coulomb friction (Cundall & Strack), for discs in 2D.

use serde::{Deserialize, Serialize};

/// Lever arm of the tangential force about a disc's centre.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum TorqueArm {
    /// `τ_i = −r_i·ft`: consistent with the slip rate `vt − (ω_i r_i + ω_j r_j)`.
    #[default]
    Radius,
    /// `τ_i = −(r_i − δ/2)·ft`, the arm to the middle of the overlap: YADE's choice for spheres
    /// (`Law2_ScGeom_FrictViscoPhys_CundallStrackVisco`), kept for the cross-validation.
    ContactPoint,
}

impl TorqueArm {
    /// The arm of a disc of radius `r` in a contact of overlap `delta`.
    #[inline(always)]
    pub fn arm(self, r: f64, delta: f64) -> f64 {
        match self {
            TorqueArm::Radius => r,
            TorqueArm::ContactPoint => r - 0.5 * delta,
        }
    }
}

/// Contact-law parameters.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ContactLaw {
    /// Normal stiffness kn (force per unit thickness per unit overlap).
    pub kn: f64,
    /// Tangential stiffness kt.
    pub kt: f64,
    /// Fraction of critical damping ζ: `cn = 2ζ·sqrt(m_eff·kn)`.
    pub zeta: f64,
    /// Coulomb coefficient μ: `|ft| ≤ μ·fn`.
    pub mu: f64,
    /// Clip a tensile total normal force to 0. Without clipping the dashpot may pull, and the
    /// Coulomb bound is `μ·|fn|`: exactly YADE's `Law2_ScGeom_FrictViscoPhys_CundallStrackVisco`.
    pub clip_tension: bool,
    /// Lever arm of the tangential force.
    #[serde(default)]
    pub torque_arm: TorqueArm,
}

impl ContactLaw {
    /// Dashpot coefficient for a pair of masses: `cn = 2ζ·sqrt(kn·m_i m_j/(m_i+m_j))`.
    #[inline]
    pub fn cn(&self, mi: f64, mj: f64) -> f64 {
        2.0 * self.zeta * (self.kn * mi * mj / (mi + mj)).sqrt()
    }
    /// Dashpot coefficient of a disc of mass `m` against a rigid wall: `2ζ·sqrt(kn·m)`
    /// (m_eff = m).
    #[inline]
    pub fn cn_wall(&self, m: f64) -> f64 {
        2.0 * self.zeta * (self.kn * m).sqrt()
    }
    /// Whether a touching contact is at the Coulomb limit, `|ft| ≥ μ·fn` (to round-off).
    #[inline]
    pub fn is_sliding(&self, ft: f64, fnorm: f64) -> bool {
        ft.abs() >= self.mu * fnorm * (1.0 - 1e-12)
    }
}

/// Forces of one touching pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairForce {
    /// Normal force on `j` along `n` (repulsive > 0).
    pub fnorm: f64,
    /// Tangential force on `j` along `t = perp(n)`, the new spring value.
    pub ft: f64,
}

/// Pair law for overlap `δ > 0`, separation rate `vn = (v_j − v_i)·n` and tangential slip
/// rate `vt` at the contact point:
/// `fn = kn·δ − cn·vn`, `ft = clamp(ft_old − kt·vt·dt, ±μ·fn)` with fn clipped at 0 if `CLIP`;
/// unclipped, a tensile fn bounds ft by `μ·|fn|` (YADE's CundallStrackVisco convention).
#[inline(always)]
pub fn pair_force<const CLIP: bool>(
    law: &ContactLaw,
    delta: f64,
    vn: f64,
    vt: f64,
    cn: f64,
    ft_old: f64,
    dt: f64,
) -> PairForce {
    let mut fnorm = law.kn * delta - cn * vn;
    if CLIP && fnorm < 0.0 {
        fnorm = 0.0;
    }
    let mut ft = ft_old - law.kt * vt * dt;
    let fmax = law.mu * if CLIP { fnorm } else { fnorm.abs() };
    if ft.abs() > fmax {
        ft = fmax.copysign(ft);
    }
    PairForce { fnorm, ft }
}
