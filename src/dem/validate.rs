//! Checks of a deserialised REV state (a packing, a `femxdem rev` checkpoint, an REV saved in
//! an FE² checkpoint) before anything indexes it.

use crate::dem::{Particles, Simulation};
use crate::error::{Error, Result};
use crate::math::{flat, Mat2, Vec2};

/// Checks a deserialised state before anything indexes it: every per-disc column as long as
/// `radius`, finite positive sizes, finite kinematics, a finite non-singular cell, a valid law,
/// and contacts (disc–disc and disc–wall) that name existing discs and walls. Packings,
/// `femxdem rev` checkpoints and REV states saved in FE² checkpoints are all checked by it.
pub fn validate_state(sim: &Simulation, file: &str) -> Result<()> {
    let n = sim.particles.len();
    if n < 2 {
        return Err(Error::input(file, "state.particles.radius", n, "needs at least 2 discs"));
    }
    check_net(sim, file)?;
    check_columns(sim, file)?;
    check_discs(sim, file)?;
    check_cell_and_law(sim, file)?;
    check_contacts(sim, file)?;
    check_geometry(sim, file)?;
    let s_ref = &sim.nlist.s_ref;
    if !(s_ref.is_empty() || s_ref.len() == n) || !s_ref.iter().all(|s| s.x.is_finite() && s.y.is_finite()) {
        return Err(Error::input(
            file,
            "state.nlist.s_ref",
            format!("length {}", s_ref.len()),
            &format!("must be empty or have {n} finite entries"),
        ));
    }
    Ok(())
}

/// The net forces and torques, when the state has them: one per disc, finite.
fn check_net(sim: &Simulation, file: &str) -> Result<()> {
    let n = sim.particles.len();
    let net = &sim.net;
    if !net.force.is_empty() || !net.torque.is_empty() {
        for (field, len) in [("state.net.force", net.force.len()), ("state.net.torque", net.torque.len())] {
            if len != n {
                return Err(Error::input(file, field, format!("length {len}"), &format!("must have {n} entries")));
            }
        }
        if !(net.force.iter().all(|f| f.x.is_finite() && f.y.is_finite()) && net.torque.iter().all(|t| t.is_finite())) {
            return Err(Error::input(file, "state.net", "", "net forces must be finite"));
        }
    }
    Ok(())
}

/// Every per-disc column as long as `radius`.
fn check_columns(sim: &Simulation, file: &str) -> Result<()> {
    let p = &sim.particles;
    let n = p.len();
    let cols: [(&str, usize); 10] = [
        ("state.particles.mass", p.mass.len()),
        ("state.particles.inertia", p.inertia.len()),
        ("state.particles.s", p.s.len()),
        ("state.particles.s1", p.s1.len()),
        ("state.particles.s2", p.s2.len()),
        ("state.particles.s3", p.s3.len()),
        ("state.particles.th", p.th.len()),
        ("state.particles.th1", p.th1.len()),
        ("state.particles.th2", p.th2.len()),
        ("state.particles.th3", p.th3.len()),
    ];
    for (field, len) in cols {
        if len != n {
            return Err(Error::input(
                file,
                field,
                format!("length {len}"),
                &format!("must have {n} entries like radius"),
            ));
        }
    }
    Ok(())
}

/// Disc by disc: finite positive radius, mass and inertia, finite positions and rotations and
/// their Gear derivatives.
fn check_discs(sim: &Simulation, file: &str) -> Result<()> {
    let p = &sim.particles;
    for i in 0..p.len() {
        for (field, v) in [("radius", p.radius[i]), ("mass", p.mass[i]), ("inertia", p.inertia[i])] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::input_num(
                    file,
                    &format!("state.particles.{field}[{i}]"),
                    v,
                    "must be finite and > 0",
                ));
            }
        }
        for (field, v) in [("s", p.s[i]), ("s1", p.s1[i]), ("s2", p.s2[i]), ("s3", p.s3[i])] {
            if !(v.x.is_finite() && v.y.is_finite()) {
                return Err(Error::input(
                    file,
                    &format!("state.particles.{field}[{i}]"),
                    format!("{:?}", [v.x, v.y]),
                    "must be finite",
                ));
            }
        }
        for (field, v) in [("th", p.th[i]), ("th1", p.th1[i]), ("th2", p.th2[i]), ("th3", p.th3[i])] {
            if !v.is_finite() {
                return Err(Error::input_num(file, &format!("state.particles.{field}[{i}]"), v, "must be finite"));
            }
        }
    }
    Ok(())
}

/// A finite non-singular cell, and the law, time step and skin finite and in range.
fn check_cell_and_law(sim: &Simulation, file: &str) -> Result<()> {
    let h = sim.cell.h();
    if !(h.iter().all(|v| v.is_finite()) && h.determinant().abs() > 0.0) {
        return Err(Error::input(
            file,
            "state.cell",
            format!("{:?}", flat(&h)),
            "cell matrix must be finite and non-singular",
        ));
    }
    let law = &sim.law;
    for (field, v, ok) in [
        ("state.law.kn", law.kn, law.kn > 0.0),
        ("state.law.kt", law.kt, law.kt >= 0.0),
        ("state.law.zeta", law.zeta, law.zeta >= 0.0),
        ("state.law.mu", law.mu, law.mu >= 0.0),
        ("state.dt", sim.dt, sim.dt > 0.0),
        ("state.nlist.skin", sim.nlist.skin, sim.nlist.skin > 0.0),
    ] {
        if !(v.is_finite() && ok) {
            return Err(Error::input_num(file, field, v, "out of range"));
        }
    }
    Ok(())
}

/// The contacts (disc–disc, then disc–wall) name existing discs and walls and carry finite
/// springs and forces.
fn check_contacts(sim: &Simulation, file: &str) -> Result<()> {
    let n = sim.particles.len();
    for (k, pr) in sim.nlist.pairs.iter().enumerate() {
        if pr.i as usize >= n || pr.j as usize >= n || !pr.ft.is_finite() || !pr.fnorm.is_finite() || !pr.cn.is_finite()
        {
            return Err(Error::input(
                file,
                &format!("state.nlist.pairs[{k}]"),
                format!("{pr:?}"),
                "index out of range or non-finite",
            ));
        }
    }
    for (k, w) in sim.nlist.walls.iter().enumerate() {
        if w.i as usize >= n || w.wall >= 4 || !w.ft.is_finite() || !w.fnorm.is_finite() || !w.cn.is_finite() {
            return Err(Error::input(
                file,
                &format!("state.nlist.walls[{k}]"),
                format!("{w:?}"),
                "disc or wall index out of range, or non-finite",
            ));
        }
    }
    Ok(())
}

/// Discs in one bin of side 2·r_max beyond which they must overlap (a bin holds about ten
/// discs of a dense packing): the geometry check stops there, so it costs O(N) whatever the input.
const MAX_PER_BIN: usize = 200;

/// The largest overlap `r_i + r_j − d` a state may have, relative to the smaller radius: the
/// contact law is a small-overlap law (δ/d ≈ 1/κ at the paper's κ = 1000), so half a radius is
/// far outside it, and coincident discs have no contact normal.
pub const MAX_OVERLAP: f64 = 0.5;

/// The geometry: every disc smaller than the cell (a periodic disc wider than the cell touches
/// its own image; a walled one does not fit), and no two discs overlapping by more than
/// [`MAX_OVERLAP`] of the smaller radius (minimum image in a periodic cell), found with bins of
/// side 2·r_max in the box's reduced coordinates.
fn check_geometry(sim: &Simulation, file: &str) -> Result<()> {
    let p = &sim.particles;
    let h = sim.cell.h();
    let area = h.determinant().abs();
    let widths = [area / h.column(1).norm(), area / h.column(0).norm()];
    let (imax, rmax) = p.radius.iter().enumerate().fold((0, 0.0f64), |a, (i, &r)| if r > a.1 { (i, r) } else { a });
    let wmin = widths[0].min(widths[1]);
    if !(2.0 * rmax <= wmin) {
        return Err(Error::input_num(
            file,
            &format!("state.particles.radius[{imax}]"),
            rmax,
            &format!("a disc's diameter must be at most the cell's width ({})", crate::error::sig(wmin, 4)),
        ));
    }
    let periodic = sim.boundary == crate::dem::Boundary::Periodic;
    let u = reduced_positions(sim, periodic);
    let nb = [0, 1].map(|a| ((widths[a] / (2.0 * rmax)).floor() as usize).clamp(1, 4096));
    let bins = Bins::new(file, &u, nb, rmax)?;
    let mut near: Vec<usize> = Vec::with_capacity(9);
    for i in 0..p.len() {
        bins.around(bins.of(&u[i]), periodic, &mut near);
        for &k in &near {
            for &j in bins.members[k].iter().filter(|&&j| j > i) {
                check_overlap(file, p, &h, &u, (i, j), periodic)?;
            }
        }
    }
    Ok(())
}

/// The discs' reduced coordinates `u = H⁻¹ x` in the box: wrapped into [0, 1) in a periodic
/// cell, clamped into it between walls.
fn reduced_positions(sim: &Simulation, periodic: bool) -> Vec<Vec2> {
    let (frame, _) = sim.frame();
    let hinv = sim.cell.h().try_inverse().unwrap_or_else(Mat2::zeros);
    sim.particles
        .s
        .iter()
        .map(|s| {
            let u = hinv * (frame * s);
            if periodic {
                Vec2::new(u.x - u.x.floor(), u.y - u.y.floor())
            } else {
                Vec2::new(u.x.clamp(0.0, 1.0 - 1e-12), u.y.clamp(0.0, 1.0 - 1e-12))
            }
        })
        .collect()
}

/// The discs binned on an `nb[0] × nb[1]` grid of the reduced box, bin `by·nb[0] + bx`.
struct Bins {
    nb: [usize; 2],
    members: Vec<Vec<usize>>,
}

impl Bins {
    /// The discs at reduced positions `u` in their bins. More than [`MAX_PER_BIN`] discs in one
    /// bin (of side 2·r_max) is an input error: they must overlap.
    fn new(file: &str, u: &[Vec2], nb: [usize; 2], rmax: f64) -> Result<Bins> {
        let mut bins = Bins { nb, members: vec![Vec::new(); nb[0] * nb[1]] };
        for (i, v) in u.iter().enumerate() {
            let b = bins.of(v);
            bins.members[b].push(i);
            if bins.members[b].len() > MAX_PER_BIN {
                return Err(Error::input(
                    file,
                    "state.particles.s",
                    format!("disc {i}"),
                    &format!(
                        "more than {MAX_PER_BIN} discs lie within {} of each other: the discs overlap (at one point?)",
                        crate::error::num(2.0 * rmax)
                    ),
                ));
            }
        }
        Ok(bins)
    }

    /// The bin of reduced position `v`.
    fn of(&self, v: &Vec2) -> usize {
        let nb = self.nb;
        let bx = ((v.x * nb[0] as f64) as usize).min(nb[0] - 1);
        let by = ((v.y * nb[1] as f64) as usize).min(nb[1] - 1);
        by * nb[0] + bx
    }

    /// Into `near`, bin `b` and its neighbours, each once (wrapped around in a periodic cell,
    /// cut at the walls otherwise).
    fn around(&self, b: usize, periodic: bool, near: &mut Vec<usize>) {
        let nb = self.nb;
        let (bx, by) = ((b % nb[0]) as i64, (b / nb[0]) as i64);
        near.clear();
        for (dx, dy) in (-1..=1).flat_map(|dx| (-1..=1).map(move |dy| (dx, dy))) {
            let (x, y) = (bx + dx, by + dy);
            let (w, hh) = (nb[0] as i64, nb[1] as i64);
            let (x, y) = if periodic { (x.rem_euclid(w), y.rem_euclid(hh)) } else { (x, y) };
            if x < 0 || y < 0 || x >= w || y >= hh {
                continue;
            }
            let k = (y * w + x) as usize;
            if !near.contains(&k) {
                near.push(k);
            }
        }
    }
}

/// Discs i and j of `p` (reduced positions `u`, box `h`) overlap by `r_i + r_j − |H Δu|` (minimum image in a
/// periodic cell): more than [`MAX_OVERLAP`] of the smaller radius is an input error.
fn check_overlap(
    file: &str,
    p: &Particles,
    h: &Mat2,
    u: &[Vec2],
    (i, j): (usize, usize),
    periodic: bool,
) -> Result<()> {
    let mut d = u[j] - u[i];
    if periodic {
        d.x -= d.x.round();
        d.y -= d.y.round();
    }
    let dist = (h * d).norm();
    let (ri, rj) = (p.radius[i], p.radius[j]);
    let overlap = ri + rj - dist;
    if overlap > MAX_OVERLAP * ri.min(rj) {
        return Err(Error::input(
            file,
            "state.particles.s",
            format!("discs {i} and {j}"),
            &format!(
                "overlap by {} ({:.0} % of the smaller radius; at most {:.0} % is allowed): the packing is \
                 not a valid disc assembly",
                crate::error::sig(overlap, 4),
                100.0 * overlap / ri.min(rj),
                100.0 * MAX_OVERLAP
            ),
        ));
    }
    Ok(())
}
