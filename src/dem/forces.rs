//! Contact-force stage: loops over the persistent pairs, applies the pair law, and
//! accumulates disc forces, torques and the Love stress sum `Σ f⊗l`.

use super::contact::{pair_force, ContactLaw};
use super::isa::multiversion;
use super::neighbours::Pair;
use super::particles::{NetForces, Particles};
use super::workspace::Workspace;
use crate::math::{Mat2, Vec2};

/// Lab kinematics `x = P s`, `v = Ṗ s + P ṡ` (after a neighbour rebuild has wrapped `s`; the
/// predictor computes them otherwise).
pub fn lab_kinematics(p: &Particles, h: &Mat2, hdot: &Mat2, ws: &mut Workspace) {
    for i in 0..p.len() {
        ws.x[i] = h * p.s[i];
        ws.v[i] = hdot * p.s[i] + h * p.s1[i];
    }
}

multiversion! {
    /// Contact forces for all pairs into the net forces `net` (reset first); returns
    /// `Σ f_i ⊗ l_ij` (force on i, branch i→j). The branch vector through image `k` is
    /// `x_j + H k − x_i`, its rate `v_j + Ḣ k − v_i`; wall boxes (`PERIODIC = false`) have no
    /// images and skip that arithmetic. The torque arm is `r` (`CONTACT_ARM = false`) or
    /// `r − δ/2` (true), see [`super::contact::TorqueArm`].
    ///
    /// Plain f64 arithmetic in nalgebra's order (`a·b = a_x b_x + a_y b_y`), so the sums are
    /// bitwise those of the vector form; the columns are sliced to `n` once, so each pair's two
    /// indices are checked once and the column pointers stay in registers.
    ///
    /// Compiled for each instruction-set level, chosen at run time ([`super::isa`]).
    pub fn contact_forces<const CLIP: bool, const PERIODIC: bool, const CONTACT_ARM: bool>(
        law: &ContactLaw, pairs: &mut [Pair], p: &Particles, h: &Mat2, hdot: &Mat2, dt: f64, ws: &Workspace,
        net: &mut NetForces,
    ) -> Mat2 => forces_body
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forces_body<const CLIP: bool, const PERIODIC: bool, const CONTACT_ARM: bool>(
    law: &ContactLaw,
    pairs: &mut [Pair],
    p: &Particles,
    h: &Mat2,
    hdot: &Mat2,
    dt: f64,
    ws: &Workspace,
    net: &mut NetForces,
) -> Mat2 {
    let n = p.len();
    net.force.clear();
    net.force.resize(n, Vec2::zeros());
    net.torque.clear();
    net.torque.resize(n, 0.0);
    let (force, torque) = (&mut net.force[..n], &mut net.torque[..n]);
    let (x, v, radius, th1) = (&ws.x[..n], &ws.v[..n], &p.radius[..n], &p.th1[..n]);
    let (h00, h10, h01, h11) = (h[(0, 0)], h[(1, 0)], h[(0, 1)], h[(1, 1)]);
    let (g00, g10, g01, g11) = (hdot[(0, 0)], hdot[(1, 0)], hdot[(0, 1)], hdot[(1, 1)]);
    let arm = |r: f64, delta: f64| if CONTACT_ARM { r - 0.5 * delta } else { r };
    let (mut sxx, mut sxy, mut syx, mut syy) = (0.0, 0.0, 0.0, 0.0);
    for pr in pairs.iter_mut() {
        let (i, j) = (pr.i as usize, pr.j as usize);
        let (xi, xj) = (x[i], x[j]);
        // Interior pairs (image [0, 0], most of them) skip the image terms: `x + 0·h` is `x`
        // bitwise except for x = −0, which leaves the same sums.
        let boundary = PERIODIC && pr.image != [0, 0];
        let (k0, k1) = (pr.image[0] as f64, pr.image[1] as f64);
        let (dx, dy) = if boundary {
            (xj.x + h00 * k0 + h01 * k1 - xi.x, xj.y + h10 * k0 + h11 * k1 - xi.y)
        } else {
            (xj.x - xi.x, xj.y - xi.y)
        };
        let (ri, rj) = (radius[i], radius[j]);
        let rs = ri + rj;
        let dist2 = dx * dx + dy * dy;
        if dist2 >= rs * rs {
            pr.ft = 0.0;
            pr.fnorm = 0.0;
            continue;
        }
        let dist = dist2.sqrt();
        let (nx, ny) = (dx / dist, dy / dist);
        // t = perp(n) = (−n_y, n_x).
        let (vi, vj) = (v[i], v[j]);
        let (wx, wy) = if boundary {
            (vj.x + g00 * k0 + g01 * k1 - vi.x, vj.y + g10 * k0 + g11 * k1 - vi.y)
        } else {
            (vj.x - vi.x, vj.y - vi.y)
        };
        let vn = wx * nx + wy * ny;
        let vt = (wx * -ny + wy * nx) - (th1[i] * ri + th1[j] * rj);
        let delta = rs - dist;
        let pf = pair_force::<CLIP>(law, delta, vn, vt, pr.cn, pr.ft, dt);
        pr.fnorm = pf.fnorm;
        pr.ft = pf.ft;
        let (fx, fy) = (nx * pf.fnorm + -ny * pf.ft, ny * pf.fnorm + nx * pf.ft);
        force[j].x += fx;
        force[j].y += fy;
        force[i].x -= fx;
        force[i].y -= fy;
        torque[i] -= arm(ri, delta) * pf.ft;
        torque[j] -= arm(rj, delta) * pf.ft;
        // Love sum with the force on i (−fj) and branch d: tension-positive.
        sxx -= fx * dx;
        sxy -= fx * dy;
        syx -= fy * dx;
        syy -= fy * dy;
    }
    Mat2::new(sxx, sxy, syx, syy)
}
