//! Contact-force stage: loops over the persistent pairs, applies the pair law, and
//! accumulates disc forces, torques and the Love stress sum `Σ f⊗l`.

use super::contact::{pair_force, ContactLaw};
use super::neighbours::Pair;
use super::particles::{NetForces, Particles};
use super::workspace::Workspace;
use crate::math::{perp, Mat2, Vec2};

/// Lab kinematics `x = P s`, `v = Ṗ s + P ṡ` (after a neighbour rebuild has wrapped `s`; the
/// predictor computes them otherwise).
pub fn lab_kinematics(p: &Particles, h: &Mat2, hdot: &Mat2, ws: &mut Workspace) {
    for i in 0..p.len() {
        ws.x[i] = h * p.s[i];
        ws.v[i] = hdot * p.s[i] + h * p.s1[i];
    }
}

/// Contact forces for all pairs into the net forces `net` (reset first); returns
/// `Σ f_i ⊗ l_ij` (force on i, branch i→j). The branch vector through image `k` is
/// `x_j + H k − x_i`, its rate `v_j + Ḣ k − v_i`; wall boxes (`PERIODIC = false`) have no
/// images and skip that arithmetic.
#[allow(clippy::too_many_arguments)]
pub fn contact_forces<const CLIP: bool, const PERIODIC: bool>(
    law: &ContactLaw,
    pairs: &mut [Pair],
    p: &Particles,
    h: &Mat2,
    hdot: &Mat2,
    dt: f64,
    ws: &Workspace,
    net: &mut NetForces,
) -> Mat2 {
    net.force.resize(p.len(), Vec2::zeros());
    net.torque.resize(p.len(), 0.0);
    net.force.iter_mut().for_each(|f| *f = Vec2::zeros());
    net.torque.iter_mut().for_each(|t| *t = 0.0);
    let (a1, a2) = (h.column(0).into_owned(), h.column(1).into_owned());
    let (b1, b2) = (hdot.column(0).into_owned(), hdot.column(1).into_owned());
    let (mut sxx, mut sxy, mut syx, mut syy) = (0.0, 0.0, 0.0, 0.0);
    for pr in pairs.iter_mut() {
        let (i, j) = (pr.i as usize, pr.j as usize);
        let (k0, k1) = (pr.image[0] as f64, pr.image[1] as f64);
        let d = if PERIODIC { ws.x[j] + a1 * k0 + a2 * k1 - ws.x[i] } else { ws.x[j] - ws.x[i] };
        let (ri, rj) = (p.radius[i], p.radius[j]);
        let rs = ri + rj;
        let dist2 = d.norm_squared();
        if dist2 >= rs * rs {
            pr.ft = 0.0;
            pr.fnorm = 0.0;
            continue;
        }
        let dist = dist2.sqrt();
        let n = d / dist;
        let t = perp(n);
        let vrel = if PERIODIC { ws.v[j] + b1 * k0 + b2 * k1 - ws.v[i] } else { ws.v[j] - ws.v[i] };
        let vn = vrel.dot(&n);
        let vt = vrel.dot(&t) - (p.th1[i] * ri + p.th1[j] * rj);
        let pf = pair_force::<CLIP>(law, rs - dist, vn, vt, pr.cn, pr.ft, dt);
        pr.fnorm = pf.fnorm;
        pr.ft = pf.ft;
        let fj = n * pf.fnorm + t * pf.ft;
        net.force[j] += fj;
        net.force[i] -= fj;
        let delta = rs - dist;
        net.torque[i] -= law.torque_arm.arm(ri, delta) * pf.ft;
        net.torque[j] -= law.torque_arm.arm(rj, delta) * pf.ft;
        // Love sum with the force on i (−fj) and branch d: tension-positive.
        sxx -= fj.x * d.x;
        sxy -= fj.x * d.y;
        syx -= fj.y * d.x;
        syy -= fj.y * d.y;
    }
    Mat2::new(sxx, sxy, syx, syy)
}
