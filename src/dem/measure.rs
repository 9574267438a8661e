//! Measurements of an REV state: stresses, coordination, solid fraction, balance, energy.

use super::sim::Simulation;
use crate::math::{deviator, piola, pressure, Mat2, Vec2};
use serde::Serialize;

/// What is reported at each output.
#[derive(Clone, Debug, Serialize)]
pub struct Measure {
    pub f: Mat2,
    /// Love stress from contacts `σ = (1/S)Σ f⊗l`, viscous part included (tension > 0).
    pub sigma: Mat2,
    /// Kinetic stress `−(1/S)Σ m v'⊗v'` of the fluctuating velocities, reported apart.
    pub sigma_kin: Mat2,
    /// Wall stress `(1/S)Σ f⊗x_c` (wall boxes only): equals σ at equilibrium.
    pub wall_stress: Option<Mat2>,
    /// First Piola–Kirchhoff `P = J σ F⁻ᵀ`.
    pub piola: Mat2,
    pub p: f64,
    pub q: f64,
    pub q_over_p: f64,
    /// Coordination without rattlers, and over all discs.
    pub z: f64,
    pub z_all: f64,
    /// Fraction of discs that are rattlers.
    pub rattlers: f64,
    pub phi: f64,
    /// Mean |net force| on a disc over mean |contact force| (YADE's unbalancedForce).
    pub unbalanced: f64,
    /// The same ratio for moments: mean |net torque|/R over mean |contact force|.
    pub unbalanced_torque: f64,
    /// Kinetic energy of the fluctuating motion, translation + rotation.
    pub kinetic: f64,
    pub n_contacts: usize,
    /// Fraction of contacts at the Coulomb limit.
    pub sliding: f64,
}

/// Elastic energy stored in the disc–disc springs, `Σ kn δ²/2 + ft²/(2kt)`.
pub fn elastic_energy(sim: &Simulation) -> f64 {
    let (h, _) = sim.frame();
    let p = &sim.particles;
    let mut e = 0.0;
    for pr in &sim.nlist.pairs {
        let (i, j) = (pr.i as usize, pr.j as usize);
        let d = h * (p.s[j] + Vec2::new(pr.image[0] as f64, pr.image[1] as f64) - p.s[i]);
        let delta = p.radius[i] + p.radius[j] - d.norm();
        if delta > 0.0 {
            e += 0.5 * sim.law.kn * delta * delta;
            if sim.law.kt > 0.0 {
                e += 0.5 * pr.ft * pr.ft / sim.law.kt;
            }
        }
    }
    e
}

/// Kinetic energy `Σ ½m|P ṡ|² + ½Iω²` (fluctuating velocities; P the frame).
pub fn kinetic_energy(sim: &Simulation) -> f64 {
    let (h, _) = sim.frame();
    let p = &sim.particles;
    (0..p.len())
        .map(|i| 0.5 * p.mass[i] * (h * p.s1[i]).norm_squared() + 0.5 * p.inertia[i] * p.th1[i] * p.th1[i])
        .sum()
}

/// Per-disc count of force-carrying disc–disc contacts.
pub fn contact_counts(sim: &Simulation) -> Vec<u32> {
    let mut c = vec![0u32; sim.n()];
    for pr in sim.nlist.pairs.iter().filter(|p| p.fnorm > 0.0) {
        c[pr.i as usize] += 1;
        c[pr.j as usize] += 1;
    }
    c
}

/// Per-disc count of force-carrying wall contacts.
pub fn wall_counts(sim: &Simulation) -> Vec<u32> {
    let mut c = vec![0u32; sim.n()];
    for wp in sim.nlist.walls.iter().filter(|w| w.fnorm > 0.0) {
        c[wp.i as usize] += 1;
    }
    c
}

/// Rattlers: discs left with fewer than `min_contacts` force-carrying contacts (walls count
/// as supports) after iteratively removing rattlers (3 for frictionless discs, 2 for
/// frictional ones in 2D). O(N + Nc): adjacency in CSR form, then a work-list peel.
pub fn rattlers(sim: &Simulation, min_contacts: u32) -> Vec<bool> {
    let n = sim.n();
    let mut count = contact_counts(sim);
    let mut start = vec![0usize; n + 1];
    for i in 0..n {
        start[i + 1] = start[i] + count[i] as usize;
    }
    let mut adj = vec![0u32; start[n]];
    let mut fill = start.clone();
    for pr in sim.nlist.pairs.iter().filter(|p| p.fnorm > 0.0) {
        let (a, b) = (pr.i as usize, pr.j as usize);
        adj[fill[a]] = pr.j;
        fill[a] += 1;
        adj[fill[b]] = pr.i;
        fill[b] += 1;
    }
    for (c, w) in count.iter_mut().zip(wall_counts(sim)) {
        *c += w;
    }
    let mut rattler = vec![false; n];
    let mut work: Vec<usize> = (0..n).filter(|&i| count[i] < min_contacts).collect();
    for &i in &work {
        rattler[i] = true;
    }
    while let Some(i) = work.pop() {
        for &b in &adj[start[i]..start[i + 1]] {
            let b = b as usize;
            if !rattler[b] {
                count[b] -= 1;
                if count[b] < min_contacts {
                    rattler[b] = true;
                    work.push(b);
                }
            }
        }
    }
    rattler
}

/// Stops the rattlers of `sim` (discs with fewer than 2 force-carrying contacts after the peel
/// of [`rattlers`]; 3 when frictionless): their velocities and Gear derivatives set to zero. A
/// relaxed REV still has rattlers drifting in their cages (the equilibrium criterion does not
/// see them); one that touches a neighbour during a perturbation run puts a collision force of
/// ~1e-5 σ0 into the Love stress, ~1e-5/ε into a perturbation tangent.
pub fn rest_rattlers(sim: &mut Simulation) {
    let min = if sim.law.mu == 0.0 { 3 } else { 2 };
    let r = rattlers(sim, min);
    let p = &mut sim.particles;
    for i in (0..r.len()).filter(|&i| r[i]) {
        (p.s1[i], p.s2[i], p.s3[i]) = (Vec2::zeros(), Vec2::zeros(), Vec2::zeros());
        (p.th1[i], p.th2[i], p.th3[i]) = (0.0, 0.0, 0.0);
    }
}

/// All measurements of the current state.
pub fn measure(sim: &Simulation) -> Measure {
    let (frame, _) = sim.frame();
    let area = sim.cell.area();
    let p = &sim.particles;
    let n = sim.n();
    let sigma = sim.stress;
    let mut kin = Mat2::zeros();
    for i in 0..n {
        let v = frame * p.s1[i];
        kin -= v * v.transpose() * p.mass[i];
    }
    let sigma_kin = kin / area;
    let b = balance(sim);
    let nc = b.n_contacts;
    let min_c = if sim.law.mu > 0.0 { 2 } else { 3 };
    let ratt = rattlers(sim, min_c);
    let n_ratt = ratt.iter().filter(|&&r| r).count();
    let nc_nr =
        sim.nlist.pairs.iter().filter(|pr| pr.fnorm > 0.0 && !ratt[pr.i as usize] && !ratt[pr.j as usize]).count();
    let z = if n > n_ratt { 2.0 * nc_nr as f64 / (n - n_ratt) as f64 } else { 0.0 };
    let z_all = 2.0 * nc as f64 / n.max(1) as f64;
    let pp = pressure(&sigma);
    let q = deviator(&sigma);
    Measure {
        f: sim.cell.f,
        sigma,
        sigma_kin,
        wall_stress: matches!(sim.boundary, crate::dem::Boundary::Walls { .. }).then_some(sim.wall_stress),
        piola: piola(&sigma, &sim.cell.f),
        p: pp,
        q,
        q_over_p: if pp != 0.0 { q / pp } else { 0.0 },
        z,
        z_all,
        rattlers: n_ratt as f64 / n.max(1) as f64,
        phi: p.solid_area() / area,
        unbalanced: b.unbalanced,
        unbalanced_torque: b.unbalanced_torque,
        kinetic: kinetic_energy(sim),
        n_contacts: nc,
        sliding: if nc > 0 { b.sliding as f64 / nc as f64 } else { 0.0 },
    }
}

/// The part of [`measure`] an equilibrium check reads, at a fraction of its cost: the
/// unbalanced-force and -torque ratios, mean |f_net| and mean |τ_net|/r over the discs, each
/// over the mean contact force |f_c| (walls included); the force-carrying pairs, and how many
/// of them slide.
pub struct Balance {
    pub unbalanced: f64,
    pub unbalanced_torque: f64,
    pub n_contacts: usize,
    pub sliding: usize,
}

/// [`Balance`] of the current state.
pub fn balance(sim: &Simulation) -> Balance {
    let (n, p) = (sim.n(), &sim.particles);
    let (mut fsum, mut fc) = (0.0, 0.0);
    let mut tsum = 0.0;
    for i in 0..n {
        fsum += sim.net.force.get(i).map_or(0.0, |f| f.norm());
        tsum += sim.net.torque.get(i).map_or(0.0, |t| t.abs()) / p.radius[i];
    }
    let (mut nc, mut walls, mut sliding) = (0usize, 0usize, 0usize);
    for wp in sim.nlist.walls.iter().filter(|w| w.fnorm > 0.0) {
        fc += (wp.fnorm * wp.fnorm + wp.ft * wp.ft).sqrt();
        walls += 1;
    }
    for pr in sim.nlist.pairs.iter().filter(|p| p.fnorm > 0.0) {
        fc += (pr.fnorm * pr.fnorm + pr.ft * pr.ft).sqrt();
        nc += 1;
        if sim.law.mu > 0.0 && sim.law.is_sliding(pr.ft, pr.fnorm) {
            sliding += 1;
        }
    }
    let fmean = fc / (nc + walls).max(1) as f64;
    let ratio = |sum: f64| if fc > 0.0 { (sum / n.max(1) as f64) / fmean } else { f64::INFINITY };
    Balance { unbalanced: ratio(fsum), unbalanced_torque: ratio(tsum), n_contacts: nc, sliding }
}

/// Grain displacement fluctuations between states `m` and `n` of the same REV (paper §4):
/// `δ_i = (x_i^n − x_i^m) − (F_n F_m⁻¹ − I)·x_i^m`. In a periodic cell this is
/// `H_n·(s_i^n − T·s_i^m)` with the reduced difference taken to its nearest image; `T` is the
/// change of lattice basis between the states, `h0_n⁻¹·h0_m` (integer; `I` unless the cell was
/// remapped in between, see `Simulation::reduce_lattice`).
pub fn fluctuations(m: &Simulation, n: &Simulation) -> Vec<Vec2> {
    let (pm, pn) = (&m.particles.s, &n.particles.s);
    match n.boundary {
        crate::dem::Boundary::Periodic => {
            let h = n.cell.h();
            let t = basis_change(&m.cell.h0, &n.cell.h0);
            pm.iter()
                .zip(pn)
                .map(|(a, b)| {
                    let d = match &t {
                        Some(t) => b - t * a,
                        None => b - a,
                    };
                    h * Vec2::new(d.x - d.x.round(), d.y - d.y.round())
                })
                .collect()
        }
        crate::dem::Boundary::Walls { .. } => {
            let de = n.cell.f * m.cell.f.try_inverse().unwrap_or_else(Mat2::identity) - Mat2::identity();
            pm.iter().zip(pn).map(|(a, b)| (b - a) - de * a).collect()
        }
    }
}

/// The integer change of basis `T = h0_n⁻¹·h0_m` between two states of one periodic REV, when
/// their bases differ (by remaps); `None` when they are the same or not related by an integer
/// matrix of determinant ±1 (then s is compared as it is).
fn basis_change(h0_m: &Mat2, h0_n: &Mat2) -> Option<Mat2> {
    if h0_m == h0_n {
        return None;
    }
    let t = h0_n.try_inverse()? * h0_m;
    let r = t.map(f64::round);
    let integral = (t - r).iter().all(|e| e.abs() < 1e-6);
    (integral && r.determinant().abs() == 1.0).then_some(r)
}

/// Mean square `⟨|δ|²⟩` of a fluctuation field.
pub fn mean_square(d: &[Vec2]) -> f64 {
    d.iter().map(|v| v.norm_squared()).sum::<f64>() / d.len().max(1) as f64
}
