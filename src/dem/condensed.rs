//! The condensed tangent: `B = ∂P/∂F` of an REV at equilibrium, from its contact network, by
//! static condensation of the discs' motion.
//!
//! **Unknowns.** Per disc (rattlers removed: the discs left with fewer than 2 force-carrying
//! contacts, 3 when frictionless, after the peel of [`super::measure::rattlers`]; walls count as
//! supports) its lab displacement and its rotation. In a periodic cell the displacement is the
//! fluctuation `Δw` about the affine motion, `Δx_i = L x_i + Δw_i` with `L = ΔF F⁻¹`, and one disc's
//! `Δw` is fixed (the two rigid translations); in a wall box it is the whole `Δx_i` and the walls
//! move with the box.
//!
//! **The force update it linearises** is the DEM's quasi-static one (no dashpot, forces as the
//! last step left them): for a contact of branch `d` (i → j through its image), `n = d/|d|`,
//! `t = perp(n)`, normal force `fn`, tangential spring `ft`,
//! - `Δd = L d + Δw_j − Δw_i`, the normal approach `Δun = n·Δd`, the slip
//!   `Δus = t·Δd − r_i Δθ_i − r_j Δθ_j`;
//! - `Δfn = −kn Δun`; `Δft = −kt Δus` for a stuck contact; for one at the Coulomb limit
//!   (`|ft| ≥ μ fn`) `sliding` decides: `keep_kt` as stuck, `drop_kt` `Δft = 0`, `coulomb`
//!   `Δft = μ sgn(ft) Δfn` (the loading branch of Hill's comparison solid, non-symmetric); a
//!   frictionless contact has no tangential spring;
//! - the force on j `f = fn n + ft t` (on i its opposite), the torques `τ = −arm·ft` with the
//!   law's arm (`r`, or `r − δ/2`);
//! - the Love sum `Σ = −Σ_c f ⊗ d` (walls: `f ⊗ (x_c − x_i)` with the wall's material point
//!   `x_c`), and `P = Σ F⁻ᵀ / S₀`.
//!
//! With `geometric`, the terms of the present forces on the moving geometry are kept: the
//! rotation of `n` and `t` (`Δn = t (t·Δd)/|d|`; a wall's normal turns with the box), the change
//! of the arm `r − δ/2`, the stretch of the branches in the Love sum (`f ⊗ Δd`) and the Piola
//! transform of the area and of `F⁻ᵀ` (`−P_iL F⁻¹_Jk`). Then B is ∂P/∂F of the whole state; without
//! them, of the springs alone (and with `keep_kt` it has major symmetry).
//!
//! **Condensation.** With the forces on the unknowns `R = A_u Δu + A_F ΔF` and the sum
//! `ΔΣ = Σ_u Δu + Σ_F ΔF`, equilibrium `R = 0` gives `Δu = K⁻¹ A_F ΔF` with `K = −A_u`, so
//! `∂Σ/∂F = Σ_F + Σ_u K⁻¹ A_F`: `B = B_aff − Lᵀ K⁻¹ L` in the usual notation. K is sparse (one
//! 6 × 6 block per contact) and solved by faer's sparse Cholesky where it is symmetric
//! (`keep_kt`, `drop_kt`, no geometric terms) and sparse LU otherwise, the symbolic analysis
//! kept in the scratch and reused while the network keeps its pattern.
//!
//! **Mechanisms.** A dof without stiffness (a disc whose contacts all slide or are frictionless
//! has a free rotation) would make K singular. K is regularised by `1e-10·kn` on every
//! translation and `1e-10·kn·r²` on every rotation, which changes B by about 1e-10 relatively;
//! the report counts the dofs without stiffness (`floppy`) and the relative residual of the
//! unregularised equations. A mechanism that the load excites (possible only without symmetry)
//! leaves a large residual: reported, and B stays finite.

use super::contact::TorqueArm;
use super::measure::rattlers;
use super::neighbours::Pair;
use super::sim::{Boundary, Simulation};
use super::stiffness::Sliding;
use super::walls::{inward_normals, wall_point};
pub use super::workspace::CondensedScratch;
use crate::error::{Error, Result};
use crate::math::{perp, Mat2, Tensor4, Vec2};
use serde::{Deserialize, Serialize};

mod solve;
use solve::condense;

/// Regularisation of K, relative to kn (translations) and kn·r² (rotations).
pub const REGULARISATION: f64 = 1e-10;

/// How the condensed tangent treats sliding contacts, and whether it keeps the geometric terms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CondensedOptions {
    pub sliding: Sliding,
    pub geometric: bool,
}

/// What a condensation found.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CondensedReport {
    /// Force-carrying contacts condensed (between discs and with walls).
    pub contacts: usize,
    /// Of which at the Coulomb limit.
    pub sliding: usize,
    /// Discs left out as rattlers.
    pub rattlers: usize,
    /// Unknowns.
    pub dofs: usize,
    /// Unknowns without stiffness (regularised).
    pub floppy: usize,
    /// max over the four load columns of `‖K X − A_F‖ / ‖A_F‖`, unregularised.
    pub residual: f64,
    /// Whether K was symmetric (Cholesky) or not (LU).
    pub symmetric: bool,
}

/// The condensed tangent and its report.
#[derive(Clone, Debug, PartialEq)]
pub struct Condensed {
    pub b: Tensor4,
    pub report: CondensedReport,
}

/// A condensed tangent and the disc motion it assumes: `x` holds `K⁻¹ A_F` (four columns
/// kL, column-major over the `dofs` unknowns), `dof` which unknown is which (see [`Operator`]).
#[derive(Clone, Debug, PartialEq)]
pub struct LinearResponse {
    pub condensed: Condensed,
    pub dof: Vec<[Option<usize>; 3]>,
    pub dofs: usize,
    pub x: Vec<f64>,
}

impl LinearResponse {
    /// The discs' motion for an increment `df`: per disc its displacement (the fluctuation
    /// about the affine motion in a periodic cell, the lab displacement in a wall box) and its
    /// rotation, `Δu = Σ_kL X_kL ΔF_kL`; zero for the unknowns that are not (rattlers, the
    /// pinned disc).
    pub fn motion(&self, df: &Mat2) -> (Vec<Vec2>, Vec<f64>) {
        let n = self.dof.len();
        let d = [df[(0, 0)], df[(0, 1)], df[(1, 0)], df[(1, 1)]];
        let at = |u: Option<usize>| u.map_or(0.0, |u| (0..4).map(|kl| self.x[kl * self.dofs + u] * d[kl]).sum());
        let dx = self.dof.iter().map(|u| Vec2::new(at(u[0]), at(u[1]))).collect();
        let dth = self.dof.iter().map(|u| at(u[2])).collect();
        debug_assert_eq!(n, self.dof.len());
        (dx, dth)
    }
}

/// The linearised network before condensation (see the module doc): `A_u` as triplets (not
/// summed, not regularised), `A_F`, `Σ_u`, `Σ_F`, and which unknown is which.
#[derive(Clone, Debug, Default)]
pub struct Operator {
    pub dofs: usize,
    /// Per disc, the unknowns of its (Δx, Δy, Δθ): None for a rattler or a pinned component.
    pub dof: Vec<[Option<usize>; 3]>,
    pub au: Vec<(usize, usize, f64)>,
    /// `A_F`: per unknown, its force per `ΔF_kL` (column 2k + L).
    pub af: Vec<[f64; 4]>,
    /// `Σ_u`: per unknown, `[ΔΣ_xx, ΔΣ_xy, ΔΣ_yx, ΔΣ_yy]` per unit of it.
    pub su: Vec<[f64; 4]>,
    /// `Σ_F[m][kL]`: ΔΣ_m per ΔF_kL.
    pub sf: [[f64; 4]; 4],
    /// Per unknown, its regularisation.
    pub reg: Vec<f64>,
    pub report: CondensedReport,
}

/// The tangential law of one contact in the linearisation.
#[derive(Clone, Copy, Debug)]
enum Tangential {
    /// `Δft = −kt Δus`.
    Stuck(f64),
    /// `Δft = 0`.
    Free,
    /// `Δft = c Δfn` with `c = μ sgn(ft)`.
    Follows(f64),
}

impl Tangential {
    /// The change of the tangential force for a slip `us` and a normal change `dfn`.
    fn dft(self, us: f64, dfn: f64) -> f64 {
        match self {
            Tangential::Stuck(kt) => -kt * us,
            Tangential::Free => 0.0,
            Tangential::Follows(c) => c * dfn,
        }
    }
}

/// A disc–disc contact's geometry and forces.
struct PairGeom {
    n: Vec2,
    t: Vec2,
    d: Vec2,
    dist: f64,
    fnorm: f64,
    ft: f64,
    ri: f64,
    rj: f64,
    arm_i: f64,
    arm_j: f64,
    contact_arm: bool,
    tang: Tangential,
}

/// The linear response of a disc–disc contact to `q = [Δd_x, Δd_y, Δθ_i, Δθ_j]`:
/// `[Δf_x, Δf_y, Δτ_i, Δτ_j, ΔΣ_xx, ΔΣ_xy, ΔΣ_yx, ΔΣ_yy]` (f on j).
fn pair_response(g: &PairGeom, kn: f64, geo: bool, q: [f64; 4]) -> [f64; 8] {
    let dd = Vec2::new(q[0], q[1]);
    let (un, ug) = (g.n.dot(&dd), g.t.dot(&dd));
    let us = ug - g.ri * q[2] - g.rj * q[3];
    let dfn = -kn * un;
    let dft = g.tang.dft(us, dfn);
    let mut df = g.n * dfn + g.t * dft;
    let mut dti = -g.arm_i * dft;
    let mut dtj = -g.arm_j * dft;
    let f = g.n * g.fnorm + g.t * g.ft;
    let mut ds = -(df * g.d.transpose());
    if geo {
        let turn = (g.t * g.fnorm - g.n * g.ft) * (ug / g.dist);
        df += turn;
        ds -= turn * g.d.transpose() + f * dd.transpose();
        if g.contact_arm {
            // arm = r − δ/2 and δ = r_i + r_j − |d|: Δarm = Δun/2.
            dti -= 0.5 * un * g.ft;
            dtj -= 0.5 * un * g.ft;
        }
    }
    [df.x, df.y, dti, dtj, ds[(0, 0)], ds[(0, 1)], ds[(1, 0)], ds[(1, 1)]]
}

/// A disc–wall contact's geometry and forces.
struct WallGeom {
    n: Vec2,
    t: Vec2,
    xi: Vec2,
    xc: Vec2,
    /// The wall's along-wall reduced coordinate: 1 (u_y) for walls 0, 1; 0 (u_x) for 2, 3.
    along: usize,
    fnorm: f64,
    ft: f64,
    r: f64,
    arm: f64,
    contact_arm: bool,
    tang: Tangential,
}

/// The linear response of a disc–wall contact to `q = [Δx_x, Δx_y, Δθ, ΔF_11, ΔF_12, ΔF_21,
/// ΔF_22]`: `[Δf_x, Δf_y, Δτ, ΔΣ_xx, ΔΣ_xy, ΔΣ_yx, ΔΣ_yy]` (f on the disc). The wall point
/// `x_c = H u_c` moves with the box and slides along the wall with the disc; the inward normal
/// turns with the wall: `Δn = −(n·L t) t`.
fn wall_response(g: &WallGeom, kn: f64, geo: bool, h: &Mat2, finv: &Mat2, q: [f64; 7]) -> [f64; 7] {
    let dx = Vec2::new(q[0], q[1]);
    let l = Mat2::new(q[3], q[4], q[5], q[6]) * finv;
    let dn = g.t * -g.n.dot(&(l * g.t));
    let dtv = perp(dn);
    let drel = dx - l * g.xc;
    // dist = n·(x_i − x_c): the wall point's along-wall motion is normal to n.
    let ddist = g.n.dot(&drel) + dn.dot(&(g.xi - g.xc));
    let us = drel.dot(&g.t) - g.r * q[2];
    let dfn = -kn * ddist;
    let dft = g.tang.dft(us, dfn);
    let mut df = g.n * dfn + g.t * dft;
    let mut dtau = -g.arm * dft;
    let mut ds = df * (g.xc - g.xi).transpose();
    if geo {
        let turn = dn * g.fnorm + dtv * g.ft;
        df += turn;
        let f = g.n * g.fnorm + g.t * g.ft;
        let hinv = h.try_inverse().unwrap_or_else(Mat2::zeros);
        let du = hinv * (dx - l * g.xi);
        let mut slide = Vec2::zeros();
        slide[g.along] = du[g.along];
        let dxc = l * g.xc + h * slide;
        ds += turn * (g.xc - g.xi).transpose() + f * (dxc - dx).transpose();
        if g.contact_arm {
            // arm = r − δ/2 and δ = r − dist: Δarm = Δdist/2.
            dtau -= 0.5 * ddist * g.ft;
        }
    }
    [df.x, df.y, dtau, ds[(0, 0)], ds[(0, 1)], ds[(1, 0)], ds[(1, 1)]]
}

/// The tangential law of a contact with spring `ft`, normal force `fn` and friction `mu`.
fn tangential(kt: f64, mu: f64, ft: f64, fnorm: f64, sliding: Sliding) -> (Tangential, bool) {
    if mu == 0.0 || kt == 0.0 {
        return (Tangential::Free, mu == 0.0);
    }
    let at_limit = ft.abs() >= mu * fnorm * (1.0 - 1e-12);
    if !at_limit {
        return (Tangential::Stuck(kt), false);
    }
    let t = match sliding {
        Sliding::KeepKt => Tangential::Stuck(kt),
        Sliding::DropKt => Tangential::Free,
        Sliding::Coulomb => Tangential::Follows(mu * if ft < 0.0 { -1.0 } else { 1.0 }),
    };
    (t, true)
}

impl Operator {
    /// The forces on the unknowns of discs i and j from a disc–disc response `out` (see
    /// [`pair_response`]): `−f` on i and `f` on j, and each disc's torque.
    fn pair_rows(&self, i: usize, j: usize, out: &[f64; 8]) -> [(Option<usize>, f64); 6] {
        let (a, b) = (self.dof[i], self.dof[j]);
        [(a[0], -out[0]), (a[1], -out[1]), (a[2], out[2]), (b[0], out[0]), (b[1], out[1]), (b[2], out[3])]
    }

    /// The columns of `A_u` and the rows of `Σ_u` of a disc–disc contact: `resp` to a unit motion
    /// of each unknown of i and j (`Δd = Δw_j − Δw_i`, the rotations as they are).
    fn add_pair_stiffness(&mut self, i: usize, j: usize, resp: impl Fn([f64; 4]) -> [f64; 8]) {
        // The unknowns of the contact and the q each moves.
        let cols: [(Option<usize>, [f64; 4]); 6] = [
            (self.dof[i][0], [-1.0, 0.0, 0.0, 0.0]),
            (self.dof[i][1], [0.0, -1.0, 0.0, 0.0]),
            (self.dof[i][2], [0.0, 0.0, 1.0, 0.0]),
            (self.dof[j][0], [1.0, 0.0, 0.0, 0.0]),
            (self.dof[j][1], [0.0, 1.0, 0.0, 0.0]),
            (self.dof[j][2], [0.0, 0.0, 0.0, 1.0]),
        ];
        for (col, q) in cols {
            let Some(c) = col else { continue };
            let out = resp(q);
            for (row, v) in self.pair_rows(i, j, &out) {
                if let Some(r) = row {
                    self.au.push((r, c, v));
                }
            }
            for m in 0..4 {
                self.su[c][m] += out[4 + m];
            }
        }
    }

    /// The share of a disc–disc contact in `A_F` and `Σ_F` in a periodic cell, with
    /// `a = F⁻¹ d`: the branch moves by `Δd = ΔF a`, so column kL is `resp` to `Δd_k = a_L`.
    fn add_pair_load(&mut self, i: usize, j: usize, a: Vec2, resp: impl Fn([f64; 4]) -> [f64; 8]) {
        for kl in 0..4 {
            let (kk, ll) = (kl / 2, kl % 2);
            let mut q = [0.0; 4];
            q[kk] = a[ll];
            let out = resp(q);
            for (row, v) in self.pair_rows(i, j, &out) {
                if let Some(r) = row {
                    self.af[r][kl] += v;
                }
            }
            for m in 0..4 {
                self.sf[m][kl] += out[4 + m];
            }
        }
    }

    /// A disc–wall contact of disc i, from its response `resp` (see [`wall_response`]): the
    /// columns of `A_u` and rows of `Σ_u` for a unit motion of each of the disc's unknowns, then
    /// its share of `A_F` and `Σ_F` for a unit `ΔF_kL` of the box.
    fn add_wall(&mut self, i: usize, resp: impl Fn([f64; 7]) -> [f64; 7]) {
        let dofs = self.dof[i];
        for (c, col) in dofs.iter().enumerate() {
            let Some(cidx) = *col else { continue };
            let mut q = [0.0; 7];
            q[c] = 1.0;
            let out = resp(q);
            for (rc, row) in dofs.iter().enumerate() {
                if let Some(r) = row {
                    self.au.push((*r, cidx, out[rc]));
                }
            }
            for m in 0..4 {
                self.su[cidx][m] += out[3 + m];
            }
        }
        for kl in 0..4 {
            let mut q = [0.0; 7];
            q[3 + kl] = 1.0;
            let out = resp(q);
            for (rc, row) in dofs.iter().enumerate() {
                if let Some(r) = row {
                    self.af[*r][kl] += out[rc];
                }
            }
            for m in 0..4 {
                self.sf[m][kl] += out[3 + m];
            }
        }
    }
}

impl Simulation {
    /// The linearised network of the current state (see the module doc).
    pub fn condensation_operator(&self, o: CondensedOptions) -> Operator {
        // Rattlers: the discs left with fewer than 2 force-carrying contacts (3 frictionless).
        let min = if self.law.mu == 0.0 { 3 } else { 2 };
        let rattler = rattlers(self, min);
        let mut op = self.number_dofs(&rattler);
        self.linearise_pairs(&mut op, &rattler, o);
        if let Boundary::Walls { mu } = self.boundary {
            self.linearise_walls(&mut op, &rattler, mu, o);
        }
        op.report.dofs = op.dofs;
        op.report.symmetric = !o.geometric && o.sliding != Sliding::Coulomb;
        op
    }

    /// The operator's unknowns, disc by disc in order: none for a rattler; in a periodic cell the
    /// rotation alone for the first other disc (its `Δw` is fixed, which removes the two rigid
    /// translations); `(Δx, Δy, Δθ)` for every other. Each unknown gets its regularisation,
    /// `REGULARISATION·kn` for a translation and `REGULARISATION·kn·r²` for a rotation; `A_F` and
    /// `Σ_u` are sized to the unknowns, zero.
    fn number_dofs(&self, rattler: &[bool]) -> Operator {
        let n = self.n();
        let p = &self.particles;
        let mut op = Operator { dof: vec![[None; 3]; n], ..Default::default() };
        let mut pinned = self.boundary != Boundary::Periodic;
        for (i, &is_rattler) in rattler.iter().enumerate() {
            if is_rattler {
                continue;
            }
            let k = op.dofs;
            op.dof[i] = if pinned {
                op.dofs += 3;
                [Some(k), Some(k + 1), Some(k + 2)]
            } else {
                pinned = true;
                op.dofs += 1;
                [None, None, Some(k)]
            };
            let rr = p.radius[i] * p.radius[i];
            for (c, d) in op.dof[i].iter().enumerate() {
                if d.is_some() {
                    op.reg.push(REGULARISATION * self.law.kn * if c == 2 { rr } else { 1.0 });
                }
            }
        }
        op.report.rattlers = rattler.iter().filter(|&&r| r).count();
        op.af = vec![[0.0; 4]; op.dofs];
        op.su = vec![[0.0; 4]; op.dofs];
        op
    }

    /// Adds every force-carrying disc–disc contact between two non-rattlers to `op`, in the
    /// neighbour list's order: its columns of `A_u` and `Σ_u`, and in a periodic cell (where the
    /// branches follow `ΔF`) its share of `A_F` and `Σ_F`; counts it, and whether it slides.
    fn linearise_pairs(&self, op: &mut Operator, rattler: &[bool], o: CondensedOptions) {
        let (frame, _) = self.frame();
        let finv = self.cell.f.try_inverse().unwrap_or_else(Mat2::zeros);
        let periodic = self.boundary == Boundary::Periodic;
        for pr in self.nlist.pairs.iter().filter(|c| c.fnorm > 0.0) {
            let (i, j) = (pr.i as usize, pr.j as usize);
            if rattler[i] || rattler[j] {
                continue;
            }
            let (g, sliding) = self.pair_geom(pr, &frame, o.sliding);
            op.report.contacts += 1;
            op.report.sliding += usize::from(sliding && self.law.mu > 0.0);
            let resp = |q: [f64; 4]| pair_response(&g, self.law.kn, o.geometric, q);
            op.add_pair_stiffness(i, j, resp);
            if periodic {
                // Δd = ΔF F⁻¹ d: ΔF_kL moves component k of Δd by (F⁻¹d)_L.
                op.add_pair_load(i, j, finv * g.d, resp);
            }
        }
    }

    /// The geometry and forces of the disc–disc contact `pr`: branch `d = frame (s_j + image − s_i)`
    /// (`frame` from [`Simulation::frame`]), `n = d/|d|`, `t = perp(n)`, overlap
    /// `δ = r_i + r_j − |d|` (for the torque arms), its tangential law, and whether it is at the
    /// Coulomb limit.
    fn pair_geom(&self, pr: &Pair, frame: &Mat2, sliding: Sliding) -> (PairGeom, bool) {
        let (p, law) = (&self.particles, &self.law);
        let (i, j) = (pr.i as usize, pr.j as usize);
        let k = Vec2::new(pr.image[0] as f64, pr.image[1] as f64);
        let d = frame * (p.s[j] + k - p.s[i]);
        let dist = d.norm();
        let nn = d / dist;
        let delta = p.radius[i] + p.radius[j] - dist;
        let (tang, at_limit) = tangential(law.kt, law.mu, pr.ft, pr.fnorm, sliding);
        let g = PairGeom {
            n: nn,
            t: perp(nn),
            d,
            dist,
            fnorm: pr.fnorm,
            ft: pr.ft,
            ri: p.radius[i],
            rj: p.radius[j],
            arm_i: law.torque_arm.arm(p.radius[i], delta),
            arm_j: law.torque_arm.arm(p.radius[j], delta),
            contact_arm: law.torque_arm == TorqueArm::ContactPoint,
            tang,
        };
        (g, at_limit)
    }

    /// Adds every force-carrying disc–wall contact of a non-rattler to `op`, in the neighbour
    /// list's order (walls of friction `mu`): its columns of `A_u`, `Σ_u`, `A_F` and `Σ_F` (the
    /// walls move with the box); counts it, and whether it slides.
    fn linearise_walls(&self, op: &mut Operator, rattler: &[bool], mu: f64, o: CondensedOptions) {
        let h = self.cell.h();
        let finv = self.cell.f.try_inverse().unwrap_or_else(Mat2::zeros);
        let normals = inward_normals(&h);
        let hinv = h.try_inverse().unwrap_or_else(Mat2::zeros);
        for wp in self.nlist.walls.iter().filter(|w| w.fnorm > 0.0) {
            let i = wp.i as usize;
            if rattler[i] {
                continue;
            }
            let xi = self.particles.s[i];
            let uc = wall_point(hinv * xi, wp.wall);
            let nn = normals[wp.wall as usize];
            let r = self.particles.radius[i];
            let dist = nn.dot(&(xi - h * uc));
            let (tang, sliding) = tangential(self.law.kt, mu, wp.ft, wp.fnorm, o.sliding);
            op.report.contacts += 1;
            op.report.sliding += usize::from(sliding && mu > 0.0);
            let g = WallGeom {
                n: nn,
                t: perp(nn),
                xi,
                xc: h * uc,
                along: if wp.wall < 2 { 1 } else { 0 },
                fnorm: wp.fnorm,
                ft: wp.ft,
                r,
                arm: self.law.torque_arm.arm(r, r - dist),
                contact_arm: self.law.torque_arm == TorqueArm::ContactPoint,
                tang,
            };
            op.add_wall(i, |q: [f64; 7]| wall_response(&g, self.law.kn, o.geometric, &h, &finv, q));
        }
    }

    /// The condensed tangent of the current state (see the module doc), with the scratch that
    /// keeps the symbolic factorisation between calls.
    pub fn condensed_tangent(&self, o: CondensedOptions, scratch: &mut CondensedScratch) -> Result<Condensed> {
        self.linear_response(o, scratch).map(|r| r.condensed)
    }

    /// The condensed tangent with the discs' motion it assumes: per unknown, its value per
    /// `ΔF_kL` (`Δu = K⁻¹ A_F ΔF`), for [`Simulation::predict_elastic`].
    pub fn linear_response(&self, o: CondensedOptions, scratch: &mut CondensedScratch) -> Result<LinearResponse> {
        let op = self.condensation_operator(o);
        let c = condense(&op, scratch)?;
        let report = CondensedReport { residual: c.residual, floppy: c.floppy, ..op.report };
        let b = self.piola_tangent(&c.dsig, o.geometric)?;
        if !b.iter().all(|v| v.is_finite()) || !c.x.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite(format!("condensed tangent not finite ({report:?})")));
        }
        Ok(LinearResponse { condensed: Condensed { b, report }, dof: op.dof, dofs: op.dofs, x: c.x })
    }

    /// The affine part `B_aff` of the condensed tangent: the same linearised network with the
    /// discs moving affinely (no condensation), the response of a network whose fluctuations
    /// have had no time to follow. With `keep_kt` and no geometric terms it is the
    /// contact-stiffness operator of the current network, to round-off.
    pub fn affine_tangent(&self, o: CondensedOptions) -> Result<Tensor4> {
        let op = self.condensation_operator(o);
        self.piola_tangent(&op.sf, o.geometric)
    }

    /// `B_iJkL = (1/S₀) Σ_m ∂Σ_im/∂F_kL F⁻¹_Jm − P_iL F⁻¹_Jk` (the second term with the
    /// geometric ones), from `dsig[m][kL] = ∂Σ_m/∂F_kL`.
    fn piola_tangent(&self, dsig: &[[f64; 4]; 4], geometric: bool) -> Result<Tensor4> {
        let f = self.cell.f;
        let finv = f.try_inverse().ok_or_else(|| Error::NonFinite("condensed tangent: det F = 0".into()))?;
        let s0 = self.cell.area() / f.determinant().abs();
        // P = J σ F⁻ᵀ, the REV's first Piola–Kirchhoff stress.
        let pio = self.stress * finv.transpose() * f.determinant();
        let mut b = [0.0; 16];
        for i in 0..2 {
            for jj in 0..2 {
                for kl in 0..4 {
                    let (k, l) = (kl / 2, kl % 2);
                    // (ΔΣ F⁻ᵀ)_iJ = Σ_m ΔΣ_im F⁻¹_Jm.
                    let mut v = 0.0;
                    for m in 0..2 {
                        v += dsig[2 * i + m][kl] * finv[(jj, m)];
                    }
                    v /= s0;
                    if geometric {
                        v -= pio[(i, l)] * finv[(jj, k)];
                    }
                    b[8 * i + 4 * jj + kl] = v;
                }
            }
        }
        Ok(b)
    }
}

/// The DEM's own force update for a quasi-static increment from the current state, through
/// the step's force kernels (what [`Simulation::condensation_operator`] linearises; for its
/// tests): disc displacements `dx` (the fluctuations about the affine motion `ΔF F⁻¹ x` in a
/// periodic cell, the lab displacements in a wall box), rotations `dth`, and `ΔF = df`, applied
/// as one step of the incremental springs with the dashpots off. Returns the net forces and
/// torques on the discs and the Love sum Σ (walls included) after it; the state is not changed.
pub fn force_update(sim: &Simulation, dx: &[Vec2], dth: &[f64], df: &Mat2) -> (Vec<Vec2>, Vec<f64>, Mat2) {
    let mut s = sim.clone();
    let sum = kernels(&mut s, dx, dth, df, false);
    (s.net.force, s.net.torque, sum)
}

/// The state with its contact forces set to what the force update gives at zero increment
/// (the springs' own forces, no dashpot), its Love stress and net forces with them: the base
/// of [`force_update`]'s finite differences.
pub fn static_forces(sim: &Simulation) -> Simulation {
    let n = sim.n();
    let mut s = sim.clone();
    let sum = kernels(&mut s, &vec![Vec2::zeros(); n], &vec![0.0; n], &Mat2::zeros(), false);
    s.stress = sum / s.cell.area();
    s.cell.fdot = Mat2::zeros();
    s
}

/// [`force_update`] on `s` itself: its springs, forces and net forces updated, the cell moved
/// by `df`; returns the Love sum. With `keep` the motion stays: the discs at their new
/// positions and rotations, F at `F + df`, the dashpots as they were, every rate zero (a state
/// at rest, as [`Simulation::predict_elastic`] leaves it); without, positions and F are restored.
pub(super) fn kernels(s: &mut Simulation, dx: &[Vec2], dth: &[f64], df: &Mat2, keep: bool) -> Mat2 {
    use super::walls::wall_forces;
    let n = s.n();
    let dt = s.dt;
    let (frame, _) = s.frame();
    let f = s.cell.f;
    let l = df * f.try_inverse().unwrap_or_else(Mat2::zeros);
    s.cell.f = f + df;
    s.cell.fdot = df / dt;
    let (h, hdot) = (s.cell.h(), s.cell.hdot());
    let cn: Vec<f64> = if keep { s.nlist.pairs.iter().map(|p| p.cn).collect() } else { Vec::new() };
    let cn_walls: Vec<f64> = if keep { s.nlist.walls.iter().map(|w| w.cn).collect() } else { Vec::new() };
    s.nlist.pairs.iter_mut().for_each(|p| p.cn = 0.0);
    s.nlist.walls.iter_mut().for_each(|w| w.cn = 0.0);
    let periodic = s.boundary == Boundary::Periodic;
    let mut ws = super::Workspace::default();
    ws.kin.resize(n, Default::default());
    for i in 0..n {
        let x = frame * s.particles.s[i];
        let x1 = if periodic { x + l * x + dx[i] } else { x + dx[i] };
        ws.kin[i].set_motion(x1, (x1 - x) / dt);
        ws.kin[i].r = s.particles.radius[i];
        ws.kin[i].wr = dth[i] / dt * s.particles.radius[i];
        s.particles.th1[i] = dth[i] / dt;
    }
    let mut net = super::NetForces::default();
    let cx = super::forces::ForceContext { law: &s.law, p: &s.particles, h, hdot, dt, ws: &ws };
    let sum = if periodic {
        super::sim::contact_sum::<true>(&cx, &mut s.nlist.pairs, &mut net)
    } else {
        super::sim::contact_sum::<false>(&cx, &mut s.nlist.pairs, &mut net)
    };
    let walls = &mut s.nlist.walls;
    let love = match s.boundary {
        Boundary::Walls { mu } if cx.law.clip_tension => wall_forces::<true>(&cx, mu, walls, &mut net).0,
        Boundary::Walls { mu } => wall_forces::<false>(&cx, mu, walls, &mut net).0,
        Boundary::Periodic => Mat2::zeros(),
    };
    s.net = net;
    s.cell.fdot = Mat2::zeros();
    s.particles.th1.iter_mut().for_each(|w| *w = 0.0);
    if keep {
        s.nlist.pairs.iter_mut().zip(cn).for_each(|(p, c)| p.cn = c);
        s.nlist.walls.iter_mut().zip(cn_walls).for_each(|(w, c)| w.cn = c);
        let to_frame = if periodic { h.try_inverse().unwrap_or_else(Mat2::zeros) } else { Mat2::identity() };
        let p = &mut s.particles;
        for ((s, th), (k, d)) in p.s.iter_mut().zip(p.th.iter_mut()).zip(ws.kin.iter().zip(dth)) {
            *s = to_frame * Vec2::new(k.x, k.y);
            *th += d;
        }
        for v in [&mut p.s1, &mut p.s2, &mut p.s3] {
            v.iter_mut().for_each(|x| *x = Vec2::zeros());
        }
        for v in [&mut p.th2, &mut p.th3] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
    } else {
        s.cell.f = f;
    }
    sum + love
}
