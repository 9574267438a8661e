//! Checks of a deserialised REV state (a packing, a `femxdem rev` checkpoint, an REV saved in
//! an FE² checkpoint) before anything indexes it.

use crate::dem::Simulation;
use crate::error::{Error, Result};
use crate::math::flat;

/// Checks a deserialised state before anything indexes it: every per-disc column as long as
/// `radius`, finite positive sizes, finite kinematics, a finite non-singular cell, a valid law,
/// and contacts (disc–disc and disc–wall) that name existing discs and walls. Packings,
/// `femxdem rev` checkpoints and REV states saved in FE² checkpoints are all checked by it.
pub fn validate_state(sim: &Simulation, file: &str) -> Result<()> {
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
    if n < 2 {
        return Err(Error::input(file, "state.particles.radius", n, "needs at least 2 discs"));
    }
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
    for i in 0..n {
        for (field, v) in [("radius", p.radius[i]), ("mass", p.mass[i]), ("inertia", p.inertia[i])] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::input(file, &format!("state.particles.{field}[{i}]"), v, "must be finite and > 0"));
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
                return Err(Error::input(file, &format!("state.particles.{field}[{i}]"), v, "must be finite"));
            }
        }
    }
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
            return Err(Error::input(file, field, v, "out of range"));
        }
    }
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
