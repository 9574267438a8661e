//! The pair law: linear spring–dashpot normal force, incremental tangential spring with
//! Coulomb friction (Cundall & Strack), for discs in 2D.

use serde::{Deserialize, Serialize};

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
    /// Clip a tensile total normal force to 0 (else the dashpot may pull).
    pub clip_tension: bool,
}

impl ContactLaw {
    /// Dashpot coefficient for a pair of masses: `cn = 2ζ·sqrt(kn·m_i m_j/(m_i+m_j))`.
    #[inline]
    pub fn cn(&self, mi: f64, mj: f64) -> f64 {
        2.0 * self.zeta * (self.kn * mi * mj / (mi + mj)).sqrt()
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
/// `fn = kn·δ − cn·vn` (clipped at 0 if `CLIP`), `ft = clamp(ft_old − kt·vt·dt, ±μ·fn)`.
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
    let fmax = law.mu * fnorm.max(0.0);
    if ft.abs() > fmax {
        ft = fmax.copysign(ft);
    }
    PairForce { fnorm, ft }
}
