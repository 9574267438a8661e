//! Rigid walls (WLC): the four sides of the box H (u_x = 0, 1 and u_y = 0, 1 in box-reduced
//! coordinates u = H⁻¹x), moving with the box, so the same F(α) paths and stress servos drive
//! them; the grains themselves are integrated in the lab frame and move only through contacts.
//! Same normal law as between discs (m_eff = m), an incremental tangential spring with its own
//! friction μ_w (0 by default).

use super::contact::{pair_force, ContactLaw};
use super::forces::ForceContext;
use super::neighbours::{perpendicular_widths, wall_distance, WallPair};
use super::particles::NetForces;
use crate::math::{perp, Mat2, Vec2};

/// Inward unit normals of the walls 0..4 of box `h`.
#[inline]
pub fn inward_normals(h: &Mat2) -> [Vec2; 4] {
    let (a1, a2) = (h.column(0).into_owned(), h.column(1).into_owned());
    let mut n0 = perp(a2).normalize();
    if n0.dot(&a1) < 0.0 {
        n0 = -n0;
    }
    let mut n2 = perp(a1).normalize();
    if n2.dot(&a2) < 0.0 {
        n2 = -n2;
    }
    [n0, -n0, n2, -n2]
}

/// The wall's material point facing box-reduced position `u`.
#[inline(always)]
pub fn wall_point(u: Vec2, w: u8) -> Vec2 {
    match w {
        0 => Vec2::new(0.0, u.y),
        1 => Vec2::new(1.0, u.y),
        2 => Vec2::new(u.x, 0.0),
        _ => Vec2::new(u.x, 1.0),
    }
}

/// Wall-force stage, on the lab kinematics in the workspace. Adds the wall forces and torques
/// and returns `(Σ f⊗(x_c − x_i), Σ f⊗x_c)`: the walls' share of the Love sum and the boundary
/// sum whose ratio to the area is the wall stress (f: force on the disc, x_c: contact point).
#[allow(clippy::too_many_arguments)]
pub(crate) fn wall_forces<const CLIP: bool>(
    cx: &ForceContext<'_>,
    mu_wall: f64,
    walls: &mut [WallPair],
    net: &mut NetForces,
) -> (Mat2, Mat2) {
    let (law, p, h, hdot, dt, ws) = (cx.law, cx.p, &cx.h, &cx.hdot, cx.dt, cx.ws);
    let wd = perpendicular_widths(h);
    let normals = inward_normals(h);
    let hinv = h.try_inverse().unwrap_or_else(Mat2::zeros);
    let wlaw = ContactLaw { mu: mu_wall, ..*law };
    let (mut love, mut boundary) = (Mat2::zeros(), Mat2::zeros());
    for wp in walls.iter_mut() {
        let i = wp.i as usize;
        let u = hinv * ws.kin[i].pos();
        let dist = wall_distance(u, wp.wall, &wd);
        let r = p.radius[i];
        if dist >= r {
            wp.ft = 0.0;
            wp.fnorm = 0.0;
            continue;
        }
        let n = normals[wp.wall as usize];
        let t = perp(n);
        let uc = wall_point(u, wp.wall);
        let xc = h * uc;
        let vrel = ws.kin[i].vel() - hdot * uc;
        // Separation rate along the inward normal; slip of the disc surface over the wall.
        let vn = vrel.dot(&n);
        let vt = vrel.dot(&t) - p.th1[i] * r;
        let pf = pair_force::<CLIP>(&wlaw, r - dist, vn, vt, wp.cn, wp.ft, dt);
        wp.fnorm = pf.fnorm;
        wp.ft = pf.ft;
        let f = n * pf.fnorm + t * pf.ft;
        net.force[i] += f;
        net.torque[i] -= law.torque_arm.arm(r, r - dist) * pf.ft;
        love += f * (xc - ws.kin[i].pos()).transpose();
        boundary += f * xc.transpose();
    }
    (love, boundary)
}
