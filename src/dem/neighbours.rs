//! O(N) neighbour search: cell lists plus a Verlet skin.
//!
//! Discs are binned in box-reduced coordinates u = H⁻¹x ∈ [0,1)², with bin widths from the
//! perpendicular widths of H, so the search is exact for any H (shear, stretch). A periodic
//! cell sheared past the reduced skew has its lattice basis remapped before the rebuild
//! (`Simulation::reduce_lattice`, Lees–Edwards style), which keeps its widths from shrinking
//! with the shear. In a periodic cell the integrated coordinates are u itself and
//! the search runs through the periodic images; in a wall box it does not, and the disc–wall
//! candidates are listed too. Pairs persist between rebuilds with their tangential spring,
//! keyed by `(i, j, image)`; the branch vector is `P(s_j + image − s_i)` (`P`: the frame, see
//! `Simulation::frame`).

use super::contact::ContactLaw;
use super::particles::Particles;
use crate::error::{Error, Result};
use crate::math::{singular_values, Mat2, Vec2};
use serde::{Deserialize, Serialize};

/// A candidate pair and, when touching, its contact state. In C layout so that `cn`, `ft` and
/// `fnorm` are adjacent: the AVX2 pair loop reads `[cn, ft]` and writes `[ft, fnorm]` as one
/// 128-bit value each.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[repr(C)]
pub struct Pair {
    pub i: u32,
    pub j: u32,
    /// Periodic image of `j`, in lattice units ([0, 0] in wall boxes).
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

/// A disc near one of the four walls of a wall box, with its contact state. Walls are the
/// sides u_x = 0, u_x = 1, u_y = 0, u_y = 1 of the box H (numbered 0..4).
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

/// The persistent pair list and the configuration it was built at.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NeighbourList {
    pub pairs: Vec<Pair>,
    /// Disc–wall candidates (wall boxes only).
    pub walls: Vec<WallPair>,
    pub skin: f64,
    /// Integrated positions, frame and box at the last build.
    pub s_ref: Vec<Vec2>,
    pub h_ref: Mat2,
    pub box_ref: Mat2,
    pub builds: u64,
    /// Set when the list must be rebuilt at the next step whatever the displacements.
    pub stale: bool,
}

/// Scratch for the rebuild (no persistent meaning), kept so that a rebuild allocates nothing
/// once the buffers have grown.
#[derive(Clone, Debug, Default)]
pub struct BinScratch {
    start: Vec<u32>,
    items: Vec<u32>,
    bin_of: Vec<u32>,
    fill: Vec<u32>,
    u: Vec<Vec2>,
    /// Integer shifts of the wrapped discs (periodic), so that old keys stay valid.
    shift: Vec<[i32; 2]>,
    carried: Vec<Pair>,
    old_walls: Vec<WallPair>,
}

/// The bin grid of a rebuild: `nx × ny` bins over the unit box of reduced coordinates.
#[derive(Clone, Copy, Debug)]
struct Grid {
    nx: usize,
    ny: usize,
}

/// Perpendicular widths `[|det H|/|a2|, |det H|/|a1|]` of the cell: the distances between
/// the sides u_x = 0, 1 and between u_y = 0, 1.
#[inline]
pub fn perpendicular_widths(h: &Mat2) -> [f64; 2] {
    let det = h.determinant().abs();
    [det / h.column(1).norm(), det / h.column(0).norm()]
}

/// Distance of box-reduced point `u` from wall `w` of a box with widths `wd`.
#[inline(always)]
pub fn wall_distance(u: Vec2, w: u8, wd: &[f64; 2]) -> f64 {
    match w {
        0 => u.x * wd[0],
        1 => (1.0 - u.x) * wd[0],
        2 => u.y * wd[1],
        _ => (1.0 - u.y) * wd[1],
    }
}

impl NeighbourList {
    pub fn new(skin: f64) -> Self {
        NeighbourList { skin, ..Default::default() }
    }

    /// Renumbers the discs of the persistent pairs (`new_index[old] = new`), keeping their
    /// springs: a pair whose discs swap order becomes `(j, i, −image)` with the same `fn` and `ft`
    /// (the normal and the tangent both flip, and so does the force on the second disc). The
    /// list is marked stale: the next step rebuilds it and carries the springs over by key.
    pub fn renumber(&mut self, new_index: &[u32]) {
        for pr in self.pairs.iter_mut() {
            let (i, j) = (new_index[pr.i as usize], new_index[pr.j as usize]);
            if i <= j {
                (pr.i, pr.j) = (i, j);
            } else {
                (pr.i, pr.j, pr.image) = (j, i, [-pr.image[0], -pr.image[1]]);
            }
        }
        self.pairs.sort_unstable_by_key(|p| p.key());
        for w in self.walls.iter_mut() {
            w.i = new_index[w.i as usize];
        }
        self.walls.sort_unstable_by_key(|w| (w.i, w.wall));
        self.s_ref.clear();
        self.stale = true;
    }

    /// Whether the list may have gone stale. Pairs: one farther than `r_i + r_j + skin` at
    /// the build may now touch only if `‖P − P_b‖/σ_min(P_b)·(2R_max + skin) + 2‖P‖·max|δs| ≥
    /// skin`. Walls: a disc–wall distance changes by at most `‖P‖·max|δs| + 1.5‖H − H_b‖`
    /// (the disc's motion plus the wall's, |u| ≤ 1.5 with margin).
    #[inline]
    pub fn needs_rebuild(&self, frame: &Mat2, hbox: &Mat2, max_ds2: f64, rmax: f64) -> bool {
        if self.stale || self.s_ref.is_empty() {
            return true;
        }
        let (_, smin_b) = singular_values(&self.h_ref);
        let e = singular_values(&(frame - self.h_ref)).0 / smin_b;
        let pmax = singular_values(frame).0;
        let ds = max_ds2.sqrt();
        let pair_term = e * (2.0 * rmax + self.skin) + 2.0 * pmax * ds;
        let wall_term =
            if self.walls.is_empty() { 0.0 } else { pmax * ds + 1.5 * singular_values(&(hbox - self.box_ref)).0 };
        pair_term.max(wall_term) >= self.skin
    }

    /// Rebuilds the list for frame `frame` (x = frame·s) and box `hbox`. Periodic cells
    /// (`PERIODIC`, frame = box): wraps s into [0,1)², re-keys the persistent pairs, searches
    /// through the images. Wall boxes (frame = I): no images; the disc–wall candidates are
    /// listed too. Tangential springs are carried over.
    pub fn rebuild<const PERIODIC: bool>(
        &mut self,
        p: &mut Particles,
        frame: &Mat2,
        hbox: &Mat2,
        law: &ContactLaw,
        ws: &mut BinScratch,
    ) -> Result<()> {
        reduce::<PERIODIC>(p, frame, hbox, ws)?;
        self.carry_springs(ws);
        let wd = perpendicular_widths(hbox);
        let grid = bin::<PERIODIC>(p, &wd, self.skin, ws)?;
        self.search::<PERIODIC>(p, frame, law, grid, ws);
        if !PERIODIC {
            self.rebuild_walls(p, &wd, law, ws);
        }
        self.s_ref.clear();
        self.s_ref.extend_from_slice(&p.s);
        self.h_ref = *frame;
        self.box_ref = *hbox;
        self.builds += 1;
        self.stale = false;
        Ok(())
    }

    /// Keeps the springs of the pairs that carry force, re-keyed by the wrap shifts and sorted
    /// by key for the lookup in [`NeighbourList::search`].
    fn carry_springs(&self, ws: &mut BinScratch) {
        ws.carried.clear();
        for pr in &self.pairs {
            if pr.ft != 0.0 || pr.fnorm != 0.0 {
                let (si, sj) = (ws.shift[pr.i as usize], ws.shift[pr.j as usize]);
                let mut q = *pr;
                q.image = [pr.image[0] + sj[0] - si[0], pr.image[1] + sj[1] - si[1]];
                ws.carried.push(q);
            }
        }
        ws.carried.sort_unstable_by_key(|q| q.key());
    }

    /// Lists every pair (each unordered pair and image once) closer than `r_i + r_j + skin`,
    /// scanning the 3×3 bins around each disc's bin (through the periodic images if
    /// `PERIODIC`), in a fixed order.
    fn search<const PERIODIC: bool>(
        &mut self,
        p: &Particles,
        frame: &Mat2,
        law: &ContactLaw,
        g: Grid,
        ws: &BinScratch,
    ) {
        self.pairs.clear();
        let (nx, ny) = (g.nx, g.ny);
        for by in 0..ny {
            for bx in 0..nx {
                let b = by * nx + bx;
                for &iu in &ws.items[ws.start[b] as usize..ws.start[b + 1] as usize] {
                    for dy in -1i32..=1 {
                        let Some((cy, ky)) = neighbour_bin::<PERIODIC>(by, dy, ny) else { continue };
                        for dx in -1i32..=1 {
                            let Some((cx, kx)) = neighbour_bin::<PERIODIC>(bx, dx, nx) else { continue };
                            let c = cy * nx + cx;
                            for &ju in &ws.items[ws.start[c] as usize..ws.start[c + 1] as usize] {
                                self.try_pair::<PERIODIC>(p, frame, law, iu, ju, [kx, ky], ws);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Adds pair `(i, j, image)` if it is within reach, with its carried-over spring.
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn try_pair<const PERIODIC: bool>(
        &mut self,
        p: &Particles,
        frame: &Mat2,
        law: &ContactLaw,
        iu: u32,
        ju: u32,
        image: [i32; 2],
        ws: &BinScratch,
    ) {
        let (i, j) = (iu as usize, ju as usize);
        let [kx, ky] = image;
        // Each unordered (pair, image) once.
        if j < i || (j == i && (ky, kx) <= (0, 0)) {
            return;
        }
        let si = p.s[i];
        let d = if PERIODIC { frame * (p.s[j] + Vec2::new(kx as f64, ky as f64) - si) } else { frame * (p.s[j] - si) };
        let reach = p.radius[i] + p.radius[j] + self.skin;
        if d.norm_squared() < reach * reach {
            let mut pr = Pair { i: iu, j: ju, image, cn: law.cn(p.mass[i], p.mass[j]), ft: 0.0, fnorm: 0.0 };
            if let Ok(pos) = ws.carried.binary_search_by_key(&pr.key(), |q| q.key()) {
                pr.ft = ws.carried[pos].ft;
                pr.fnorm = ws.carried[pos].fnorm;
            }
            self.pairs.push(pr);
        }
    }

    fn rebuild_walls(&mut self, p: &Particles, wd: &[f64; 2], law: &ContactLaw, ws: &mut BinScratch) {
        ws.old_walls.clear();
        ws.old_walls.extend_from_slice(&self.walls);
        self.walls.clear();
        let old = &ws.old_walls;
        // `old` is ordered by (disc, wall), as built below.
        let carried = |i: u32, w: u8| {
            old.binary_search_by_key(&(i, w), |q| (q.i, q.wall)).ok().map(|k| (old[k].ft, old[k].fnorm))
        };
        for (i, &ui) in ws.u.iter().enumerate() {
            for w in 0..4u8 {
                if wall_distance(ui, w, wd) < p.radius[i] + self.skin {
                    let (ft, fnorm) = carried(i as u32, w).unwrap_or((0.0, 0.0));
                    let cn = law.cn_wall(p.mass[i]);
                    self.walls.push(WallPair { i: i as u32, wall: w, cn, ft, fnorm });
                }
            }
        }
    }
}

/// The bin `b + d` along an axis of `n` bins, and the image crossed to reach it; `None` past a
/// wall (no images in a wall box).
#[inline(always)]
fn neighbour_bin<const PERIODIC: bool>(b: usize, d: i32, n: usize) -> Option<(usize, i32)> {
    let c = b as i32 + d;
    if c >= 0 && c < n as i32 {
        return Some((c as usize, 0));
    }
    if !PERIODIC {
        return None;
    }
    let k = if c < 0 { -1 } else { 1 };
    Some(((c - k * n as i32) as usize, k))
}

/// Box-reduced coordinates u = H⁻¹·frame·s of every disc into `ws.u` (u = s in a periodic
/// cell, after wrapping s into [0,1)² and remembering the integer shifts in `ws.shift`).
fn reduce<const PERIODIC: bool>(p: &mut Particles, frame: &Mat2, hbox: &Mat2, ws: &mut BinScratch) -> Result<()> {
    let n = p.len();
    let det = hbox.determinant().abs();
    let hinv = match hbox.try_inverse() {
        Some(m) if det.is_finite() && det > 0.0 => m,
        _ => return Err(Error::NonFinite(format!("degenerate cell (det H = {det})"))),
    };
    let to_u = hinv * frame;
    ws.shift.clear();
    ws.shift.resize(n, [0i32; 2]);
    ws.u.clear();
    for (k, s) in p.s.iter_mut().enumerate() {
        if !(s.x.is_finite() && s.y.is_finite()) {
            return Err(Error::NonFinite(format!("position of disc {k} at neighbour rebuild")));
        }
        if PERIODIC {
            let (fx, fy) = (s.x.floor(), s.y.floor());
            if fx != 0.0 || fy != 0.0 {
                if fx.abs() > 1e6 || fy.abs() > 1e6 {
                    return Err(Error::NonFinite(format!(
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
                ws.shift[k] = [fx as i32, fy as i32];
            }
            ws.u.push(*s);
        } else {
            let u = to_u * *s;
            if !(-0.5..=1.5).contains(&u.x) || !(-0.5..=1.5).contains(&u.y) {
                return Err(Error::NonFinite(format!("disc {k} escaped the wall box (u = {:?})", [u.x, u.y])));
            }
            ws.u.push(u);
        }
    }
    Ok(())
}

/// Counting sort of the discs into bins whose reduced widths come from the perpendicular
/// widths `wd` of the box (CSR in `ws.start`/`ws.items`: a deterministic order).
fn bin<const PERIODIC: bool>(p: &Particles, wd: &[f64; 2], skin: f64, ws: &mut BinScratch) -> Result<Grid> {
    let n = p.len();
    let cut = 2.0 * p.max_radius() + skin;
    let (wx, wy) = (cut / wd[0], cut / wd[1]);
    if PERIODIC && !(wx <= 1.0 && wy <= 1.0) {
        return Err(Error::Runtime(format!(
            "cell too small for the interaction range: its narrowest width {:.6} (of its least skewed lattice \
             basis) is below 2R_max + skin = {cut:.6}; more discs are needed for this deformation",
            wd[0].min(wd[1])
        )));
    }
    let cap = (4 * n).max(16) as f64;
    let nx = ((1.0 / wx.max(1e-300)).floor().max(1.0)).min(cap) as usize;
    let ny = ((1.0 / wy.max(1e-300)).floor().max(1.0)).min(cap / nx as f64).max(1.0) as usize;
    let nb = nx * ny;
    ws.start.clear();
    ws.start.resize(nb + 1, 0);
    ws.bin_of.clear();
    for u in &ws.u {
        let bx = ((u.x.max(0.0) * nx as f64) as usize).min(nx - 1);
        let by = ((u.y.max(0.0) * ny as f64) as usize).min(ny - 1);
        let b = (by * nx + bx) as u32;
        ws.bin_of.push(b);
        ws.start[b as usize + 1] += 1;
    }
    for b in 0..nb {
        ws.start[b + 1] += ws.start[b];
    }
    ws.items.clear();
    ws.items.resize(n, 0);
    ws.fill.clear();
    ws.fill.extend_from_slice(&ws.start);
    for (k, &b) in ws.bin_of.iter().enumerate() {
        ws.items[ws.fill[b as usize] as usize] = k as u32;
        ws.fill[b as usize] += 1;
    }
    Ok(Grid { nx, ny })
}
