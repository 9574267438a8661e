//! Shared builders for the physics tests.
#![allow(dead_code)]

use femxdem::dem::{Cell, ContactLaw, Particles, Simulation};
use femxdem::math::{Mat2, Vec2};

pub fn law(kn: f64, zeta: f64, mu: f64, clip: bool) -> ContactLaw {
    ContactLaw { kn, kt: kn, zeta, mu, clip_tension: clip, torque_arm: Default::default() }
}

/// Discs at lab positions `x` with lab velocities `v` in a square periodic cell of side `side`.
pub fn discs(radius: Vec<f64>, x: &[Vec2], v: &[Vec2], side: f64, law: ContactLaw, dt: f64) -> Simulation {
    let s = x.iter().map(|p| p / side).collect();
    let mut p = Particles::new(radius, s, 1.0);
    for (i, vi) in v.iter().enumerate() {
        p.s1[i] = vi / side;
    }
    Simulation::new(p, Cell::new(Mat2::identity() * side), law, dt, 0.1)
}

/// Lab position and velocity of disc `i`.
pub fn lab(sim: &Simulation, i: usize) -> (Vec2, Vec2) {
    let h = sim.cell.h();
    (h * sim.particles.s[i], sim.cell.hdot() * sim.particles.s[i] + h * sim.particles.s1[i])
}

/// A prepared dense 2D packing of `n` discs (default scene parameters, fixed seed).
pub fn dense(n: u32, seed: u64) -> Simulation {
    let mut r = femxdem::io::scene::loose_recipe(n, seed);
    r.equilibrium.unbalanced = 1e-3;
    femxdem::dem::prepare::prepare(&r, &femxdem::progress::Silent).expect("preparation").0
}

/// Equal discs of radius `r` on a triangular lattice of spacing `a` (bonds at 0°, 60°, 120°),
/// `nx` × `ny` sites (`ny` even) in a rectangular periodic cell, at rest.
pub fn triangular(nx: usize, ny: usize, a: f64, r: f64, law: ContactLaw, c: f64) -> Simulation {
    let (lx, ly) = (nx as f64 * a, ny as f64 * a * 3f64.sqrt() / 2.0);
    let mut s = Vec::new();
    for row in 0..ny {
        for col in 0..nx {
            let x = (col as f64 + 0.5 * (row % 2) as f64 + 0.25) * a;
            let y = (row as f64 + 0.5) * a * 3f64.sqrt() / 2.0;
            s.push(Vec2::new(x / lx, y / ly));
        }
    }
    let n = s.len();
    let p = Particles::new(vec![r; n], s, 1.0);
    let dt = c * (p.min_mass() / law.kn).sqrt();
    Simulation::new(p, Cell::new(Mat2::new(lx, 0.0, 0.0, ly)), law, dt, 0.1 * a)
}

/// Bond directions (n, t) of the triangular lattice.
pub fn bonds() -> [(Vec2, Vec2); 3] {
    let b = |deg: f64| {
        let n = Vec2::new(deg.to_radians().cos(), deg.to_radians().sin());
        (n, Vec2::new(-n.y, n.x))
    };
    [b(0.0), b(60.0), b(120.0)]
}

/// First-order stress increment of the lattice under symmetric strain `e` (formula above).
pub fn exact_increment(e: &Mat2, kn: f64, kt: f64, a: f64, f0: f64) -> Mat2 {
    let s0 = 3f64.sqrt() / 2.0 * a * a;
    let mut d = Mat2::identity() * (1.5 * a * f0 / s0 * e.trace());
    for (n, t) in bonds() {
        let en = e * n;
        let (nn, tn) = (n.dot(&en), t.dot(&en));
        d -= (n * en.transpose() + t * n.transpose() * tn) * (a * f0 / s0);
        d += (n * n.transpose() * (kn * nn) + t * n.transpose() * (kt * tn)) * (a * a / s0);
    }
    d
}

/// A prepared dense packing of `n` discs in a box of rigid frictionless walls.
pub fn dense_walls(n: u32, seed: u64) -> Simulation {
    let mut r = femxdem::io::scene::loose_recipe(n, seed);
    r.equilibrium.unbalanced = 1e-3;
    r.boundary = femxdem::dem::Boundary::Walls { mu: 0.0 };
    femxdem::dem::prepare::prepare(&r, &femxdem::progress::Silent).expect("preparation").0
}

/// Every touching (i, j, image) of a periodic cell by brute force over all pairs and images
/// |k| ≤ 4 (enough for |F12| ≤ 2, and for any shear once remaps keep the basis reduced), sorted.
pub fn brute_touching(sim: &Simulation) -> Vec<(u32, u32, [i32; 2])> {
    let h = sim.cell.h();
    let p = &sim.particles;
    let mut out = Vec::new();
    for i in 0..p.len() {
        for j in i..p.len() {
            for kx in -4..=4 {
                for ky in -4..=4 {
                    if i == j && (ky, kx) <= (0, 0) {
                        continue;
                    }
                    let d = h * (p.s[j] + Vec2::new(kx as f64, ky as f64) - p.s[i]);
                    if d.norm() < p.radius[i] + p.radius[j] {
                        out.push((i as u32, j as u32, [kx, ky]));
                    }
                }
            }
        }
    }
    out.sort();
    out
}

/// The listed pairs that touch at the current positions, as (i, j, image), sorted.
pub fn listed_touching(sim: &Simulation) -> Vec<(u32, u32, [i32; 2])> {
    let h = sim.cell.h();
    let p = &sim.particles;
    let mut out: Vec<_> = sim
        .nlist
        .pairs
        .iter()
        .filter(|q| {
            let d = h * (p.s[q.j as usize] + Vec2::new(q.image[0] as f64, q.image[1] as f64) - p.s[q.i as usize]);
            d.norm() < p.radius[q.i as usize] + p.radius[q.j as usize]
        })
        .map(|q| (q.i, q.j, q.image))
        .collect();
    out.sort();
    out
}

/// The `femxdem` binary of this build (for the CLI tests).
pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_femxdem"))
}

/// A fresh folder `femxdem-<prefix>-<pid>-<name>` in the temporary directory.
pub fn tmp_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("femxdem-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A command's stderr as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small FE² problem with REV points: a 2 × 1 Q4 layer of 100-disc REVs (all copies of one
/// packing, contact-stiffness tangent), compressed by 0.4 % in 3 steps under a lateral
/// follower pressure σ0, written to `dir/name` after `edit`.
pub fn rev_problem(dir: &std::path::Path, name: &str, edit: impl Fn(&mut serde_json::Value)) -> std::path::PathBuf {
    let mut v = serde_json::json!({
        "mesh": { "rectangle": { "size": [1.0, 1.0], "cells": [2, 1], "element": "q4" } },
        "material": { "rev": {
            "sample": { "n": 100, "seed": 3 },
            "tangent": { "kind": "contact_stiffness" },
            "equilibrium": { "unbalanced": 1e-3, "stress": 1e-3, "check_every": 100, "max_steps": 200000 }
        } },
        "dirichlet": [ { "on": "bottom", "ux": 0.0, "uy": 0.0 }, { "on": "top", "ux": 0.0, "uy": -0.004 } ],
        "pressure": [ { "on": "left", "value": 1.0, "follower": true }, { "on": "right", "value": 1.0, "follower": true } ],
        "steps": 3,
        "newton": { "max_iterations": 20, "residual_rtol": 1e-2, "residual_atol": 1e-9, "increment_rtol": 1e-3, "modified": true },
        "output_every": 1
    });
    edit(&mut v);
    let f = dir.join(name);
    std::fs::write(&f, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    f
}
