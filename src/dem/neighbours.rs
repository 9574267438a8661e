//! O(N) neighbour search: cell lists in reduced coordinates plus a Verlet skin.
//!
//! Bins live in the unit square of reduced coordinates; their widths follow the cell's
//! perpendicular widths, so the search is exact for any `H` (shear, stretch) without
//! Lees–Edwards bookkeeping. Pairs persist between rebuilds with their tangential spring,
//! keyed by `(i, j, image)` with `x_j + H·image − x_i` the branch vector.

use super::contact::ContactLaw;
use super::particles::Particles;
use crate::error::{Error, Result};
use crate::math::{singular_values, Mat2, Vec2};
use serde::{Deserialize, Serialize};

/// A candidate pair and, when touching, its contact state.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Pair {
    pub i: u32,
    pub j: u32,
    /// Periodic image of `j`, in lattice units.
    pub image: [i32; 2],
    /// Normal dashpot coefficient `cn = 2ζ·sqrt(m_eff·kn)`.
    pub cn: f64,
    /// Tangential force (the incremental spring), along `t = perp(n)`, acting on `j`.
    pub ft: f64,
    /// Normal force acting on `j` along `n` (positive = repulsive); 0 when not touching.
    pub fnorm: f64,
}

impl Pair {
    #[inline]
    pub fn key(&self) -> (u32, u32, i32, i32) {
        (self.i, self.j, self.image[0], self.image[1])
    }
}

/// The persistent pair list and the configuration it was built at.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NeighbourList {
    pub pairs: Vec<Pair>,
    pub skin: f64,
    /// Reduced positions and cell matrix at the last build.
    pub s_ref: Vec<Vec2>,
    pub h_ref: Mat2,
    pub builds: u64,
    /// Set when the list must be rebuilt at the next step whatever the displacements.
    pub stale: bool,
    /// Disc–wall candidates (wall scenes only).
    pub walls: Vec<WallPair>,
}

/// A disc near one of the four walls of a wall box, with its contact state. Walls are the
/// sides s_x = 0, s_x = 1, s_y = 0, s_y = 1 of the box H (numbered 0..4).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WallPair {
    pub i: u32,
    pub wall: u8,
    /// Dashpot coefficient `2ζ·sqrt(m·kn)`.
    pub cn: f64,
    pub ft: f64,
    pub fnorm: f64,
}

/// Scratch for the rebuild (no persistent meaning).
#[derive(Clone, Debug, Default)]
pub struct BinScratch {
    start: Vec<u32>,
    items: Vec<u32>,
    bin_of: Vec<u32>,
    carried: Vec<Pair>,
}

impl NeighbourList {
    pub fn new(skin: f64) -> Self {
        NeighbourList { skin, ..Default::default() }
    }

    /// Whether a pair that was farther than `r_i + r_j + skin` at the last build may now
    /// touch: `‖H − H_b‖/σ_min(H_b)·(2R_max + skin) + 2‖H‖·max|δs| ≥ skin`.
    #[inline]
    pub fn needs_rebuild(&self, h: &Mat2, max_ds2: f64, rmax: f64) -> bool {
        if self.stale || self.s_ref.is_empty() {
            return true;
        }
        let (_, smin_b) = singular_values(&self.h_ref);
        let e = singular_values(&(h - self.h_ref)).0 / smin_b;
        let (hmax, _) = singular_values(h);
        let pair_term = e * (2.0 * rmax + self.skin) + 2.0 * hmax * max_ds2.sqrt();
        // A disc–wall distance s·w changes by at most |δs|·‖H‖ + |Δw| (0 ≤ s ≤ 1).
        let wall_term = if self.walls.is_empty() {
            0.0
        } else {
            let (w, wb) = (perpendicular_widths(h), perpendicular_widths(&self.h_ref));
            hmax * max_ds2.sqrt() + (w[0] - wb[0]).abs().max((w[1] - wb[1]).abs())
        };
        pair_term.max(wall_term) >= self.skin
    }

    /// Periodic cells (`PERIODIC`): wraps reduced positions into [0,1)², re-keys the
    /// persistent pairs, and searches through the periodic images. Wall boxes: no images, and
    /// the disc–wall candidates are listed too. Tangential springs are carried over.
    pub fn rebuild<const PERIODIC: bool>(
        &mut self,
        p: &mut Particles,
        h: &Mat2,
        law: &ContactLaw,
        ws: &mut BinScratch,
    ) -> Result<()> {
        let n = p.len();
        // Wrap, remembering the integer shifts so that old keys stay valid.
        let mut shift = vec![[0i32; 2]; n];
        for (k, s) in p.s.iter_mut().enumerate() {
            if !(s.x.is_finite() && s.y.is_finite()) {
                return Err(Error::Runtime(format!("non-finite position of disc {k} at neighbour rebuild")));
            }
            if !PERIODIC {
                if !(-0.5..=1.5).contains(&s.x) || !(-0.5..=1.5).contains(&s.y) {
                    return Err(Error::Runtime(format!("disc {k} escaped the wall box (s = {:?})", [s.x, s.y])));
                }
                continue;
            }
            let fx = s.x.floor();
            let fy = s.y.floor();
            if fx != 0.0 || fy != 0.0 {
                if fx.abs() > 1e6 || fy.abs() > 1e6 {
                    return Err(Error::Runtime(format!(
                        "disc {k} left the cell by {fx},{fy} periods in one rebuild interval"
                    )));
                }
                s.x -= fx;
                s.y -= fy;
                // Guard the rounding case s = 1 − ε − floor → 1.0.
                if s.x >= 1.0 {
                    s.x = 0.0;
                }
                if s.y >= 1.0 {
                    s.y = 0.0;
                }
                shift[k] = [fx as i32, fy as i32];
            }
        }
        ws.carried.clear();
        for pr in &self.pairs {
            if pr.ft != 0.0 || pr.fnorm != 0.0 {
                let (si, sj) = (shift[pr.i as usize], shift[pr.j as usize]);
                let mut q = *pr;
                q.image = [pr.image[0] + sj[0] - si[0], pr.image[1] + sj[1] - si[1]];
                ws.carried.push(q);
            }
        }
        ws.carried.sort_unstable_by_key(|q| q.key());

        let rmax = p.max_radius();
        let cut = 2.0 * rmax + self.skin;
        let det = h.determinant().abs();
        if !(det.is_finite() && det > 0.0) {
            return Err(Error::Runtime(format!("degenerate cell (det H = {det})")));
        }
        // Reduced bin widths from the perpendicular widths of the cell.
        let wx = cut * h.column(1).norm() / det;
        let wy = cut * h.column(0).norm() / det;
        if PERIODIC && !(wx <= 1.0 && wy <= 1.0) {
            return Err(Error::Runtime(format!(
                "cell too small for the interaction range: width {:.4} < 2R_max + skin = {cut:.4}",
                det / h.column(1).norm().max(h.column(0).norm())
            )));
        }
        let cap = (4 * n).max(16) as f64;
        let nx = ((1.0 / wx.max(1e-300)).floor().max(1.0)).min(cap) as usize;
        let ny = ((1.0 / wy.max(1e-300)).floor().max(1.0)).min(cap / nx as f64).max(1.0) as usize;
        let nb = nx * ny;
        // Counting sort of discs into bins (CSR): deterministic order.
        ws.start.clear();
        ws.start.resize(nb + 1, 0);
        ws.bin_of.clear();
        for s in &p.s {
            let bx = ((s.x.max(0.0) * nx as f64) as usize).min(nx - 1);
            let by = ((s.y.max(0.0) * ny as f64) as usize).min(ny - 1);
            let b = (by * nx + bx) as u32;
            ws.bin_of.push(b);
            ws.start[b as usize + 1] += 1;
        }
        for b in 0..nb {
            ws.start[b + 1] += ws.start[b];
        }
        ws.items.clear();
        ws.items.resize(n, 0);
        let mut fill = ws.start.clone();
        for (k, &b) in ws.bin_of.iter().enumerate() {
            ws.items[fill[b as usize] as usize] = k as u32;
            fill[b as usize] += 1;
        }

        self.pairs.clear();
        let skin = self.skin;
        for by in 0..ny {
            for bx in 0..nx {
                let b = by * nx + bx;
                for &iu in &ws.items[ws.start[b] as usize..ws.start[b + 1] as usize] {
                    let i = iu as usize;
                    let si = p.s[i];
                    for dy in -1i32..=1 {
                        let (mut cy, mut ky) = (by as i32 + dy, 0i32);
                        if cy < 0 || cy >= ny as i32 {
                            if !PERIODIC {
                                continue;
                            }
                            ky = if cy < 0 { -1 } else { 1 };
                            cy -= ky * ny as i32;
                        }
                        for dx in -1i32..=1 {
                            let (mut cx, mut kx) = (bx as i32 + dx, 0i32);
                            if cx < 0 || cx >= nx as i32 {
                                if !PERIODIC {
                                    continue;
                                }
                                kx = if cx < 0 { -1 } else { 1 };
                                cx -= kx * nx as i32;
                            }
                            let c = cy as usize * nx + cx as usize;
                            for &ju in &ws.items[ws.start[c] as usize..ws.start[c + 1] as usize] {
                                let j = ju as usize;
                                // Each unordered (pair, image) once.
                                if j < i || (j == i && (ky, kx) <= (0, 0)) {
                                    continue;
                                }
                                let ds = p.s[j] + Vec2::new(kx as f64, ky as f64) - si;
                                let d = h * ds;
                                let reach = p.radius[i] + p.radius[j] + skin;
                                if d.norm_squared() < reach * reach {
                                    let mut pr = Pair {
                                        i: iu,
                                        j: ju,
                                        image: [kx, ky],
                                        cn: law.cn(p.mass[i], p.mass[j]),
                                        ft: 0.0,
                                        fnorm: 0.0,
                                    };
                                    if let Ok(pos) = ws.carried.binary_search_by_key(&pr.key(), |q| q.key()) {
                                        pr.ft = ws.carried[pos].ft;
                                        pr.fnorm = ws.carried[pos].fnorm;
                                    }
                                    self.pairs.push(pr);
                                }
                            }
                        }
                    }
                }
            }
        }
        if !PERIODIC {
            self.rebuild_walls(p, h, law);
        }
        self.s_ref.clear();
        self.s_ref.extend_from_slice(&p.s);
        self.h_ref = *h;
        self.builds += 1;
        self.stale = false;
        Ok(())
    }
}

/// Perpendicular widths `[|det H|/|a2|, |det H|/|a1|]` of the cell: the distances between
/// the sides s_x = 0, 1 and between s_y = 0, 1.
#[inline]
pub fn perpendicular_widths(h: &Mat2) -> [f64; 2] {
    let det = h.determinant().abs();
    [det / h.column(1).norm(), det / h.column(0).norm()]
}

/// Distance of reduced point `s` from wall `w` of a box with widths `wd`.
#[inline(always)]
pub fn wall_distance(s: Vec2, w: u8, wd: &[f64; 2]) -> f64 {
    match w {
        0 => s.x * wd[0],
        1 => (1.0 - s.x) * wd[0],
        2 => s.y * wd[1],
        _ => (1.0 - s.y) * wd[1],
    }
}

impl NeighbourList {
    fn rebuild_walls(&mut self, p: &Particles, h: &Mat2, law: &ContactLaw) {
        let wd = perpendicular_widths(h);
        let old = std::mem::take(&mut self.walls);
        // `old` is ordered by (disc, wall), as built below.
        let carried = |i: u32, w: u8| {
            old.binary_search_by_key(&(i, w), |q| (q.i, q.wall)).ok().map(|k| (old[k].ft, old[k].fnorm))
        };
        for i in 0..p.len() {
            for w in 0..4u8 {
                if wall_distance(p.s[i], w, &wd) < p.radius[i] + self.skin {
                    let (ft, fnorm) = carried(i as u32, w).unwrap_or((0.0, 0.0));
                    let cn = 2.0 * law.zeta * (law.kn * p.mass[i]).sqrt();
                    self.walls.push(WallPair { i: i as u32, wall: w, cn, ft, fnorm });
                }
            }
        }
    }
}
