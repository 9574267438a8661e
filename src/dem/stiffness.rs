//! The uniform-strain contact stiffness of the network (Kruyt; YADE's getStressAndTangent): the
//! tangent operator without relaxation and without pre-stress terms, and the scale of the
//! stress servo.

use super::contact::ContactLaw;
use super::neighbours::Pair;
use super::particles::Particles;
use crate::math::{idx4, perp, Mat2, Tensor4, Vec2};
use serde::{Deserialize, Serialize};

/// How sliding contacts enter the contact-stiffness operator.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Sliding {
    /// Sliding contacts keep kt (as YADE's `getStressAndTangent`).
    #[default]
    KeepKt,
    /// Sliding contacts contribute no tangential stiffness.
    DropKt,
    /// Sliding contacts' tangential force follows μ·fn (the condensed tangent only: the loading
    /// branch of Hill's comparison solid; the contact-stiffness operator refuses it).
    Coulomb,
}

/// `B_iJkL = (1/S)Σ_c kn n_i l_J n_k l_L + kt t_i l_J t_k l_L` over the touching pairs, with the
/// branch `l = P(s_j + image − s_i)` in the frame P and `S` the area.
pub fn contact_stiffness(
    pairs: &[Pair],
    p: &Particles,
    frame: &Mat2,
    law: &ContactLaw,
    area: f64,
    sliding: Sliding,
) -> Tensor4 {
    let (kn, kt) = (law.kn, law.kt);
    let mut b = [0.0; 16];
    for pr in pairs.iter().filter(|q| q.fnorm > 0.0) {
        let k = Vec2::new(pr.image[0] as f64, pr.image[1] as f64);
        let l = frame * (p.s[pr.j as usize] + k - p.s[pr.i as usize]);
        let n = l.normalize();
        let t = perp(n);
        let ktc = if sliding != Sliding::KeepKt && law.is_sliding(pr.ft, pr.fnorm) { 0.0 } else { kt };
        for i in 0..2 {
            for jj in 0..2 {
                for kk in 0..2 {
                    for ll in 0..2 {
                        b[idx4(i, jj, kk, ll)] +=
                            kn * n[i] * l[jj] * n[kk] * l[ll] + ktc * t[i] * l[jj] * t[kk] * l[ll];
                    }
                }
            }
        }
    }
    b.map(|v| v / area)
}
