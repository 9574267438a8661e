//! Disc columns, stored as structure-of-arrays.
//!
//! Translations are integrated in the coordinates `s` of the simulation's frame, `x = P s`:
//! in a periodic cell *reduced* coordinates (P = H, the cell matrix), so the affine part of the
//! motion is carried by the cell and the Gear columns hold only the fluctuation; in a wall box
//! lab coordinates (P = I). Rotations are integrated in the lab frame.

use crate::math::Vec2;
use serde::{Deserialize, Serialize};

/// Persistent per-disc state. The Gear columns are the value and its first three time
/// derivatives (Allen & Tildesley's `r0..r3` without the `dtⁿ/n!` scaling).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Particles {
    pub radius: Vec<f64>,
    /// Mass per unit thickness, `ρπR²`.
    pub mass: Vec<f64>,
    /// Moment of inertia per unit thickness, `mR²/2`.
    pub inertia: Vec<f64>,
    /// Position `s` in the frame (reduced in a periodic cell, lab in a wall box) and its
    /// derivatives.
    pub s: Vec<Vec2>,
    pub s1: Vec<Vec2>,
    pub s2: Vec<Vec2>,
    pub s3: Vec<Vec2>,
    /// Rotation angle `θ` and its derivatives (`θ1 = ω`).
    pub th: Vec<f64>,
    pub th1: Vec<f64>,
    pub th2: Vec<f64>,
    pub th3: Vec<f64>,
}

impl Particles {
    /// Discs at rest at reduced positions `s`, with density `rho`: `m = ρπR²`, `I = mR²/2`.
    pub fn new(radius: Vec<f64>, s: Vec<Vec2>, rho: f64) -> Self {
        let n = radius.len();
        assert_eq!(n, s.len());
        let mass: Vec<f64> = radius.iter().map(|r| rho * std::f64::consts::PI * r * r).collect();
        let inertia = mass.iter().zip(&radius).map(|(m, r)| 0.5 * m * r * r).collect();
        let z = vec![Vec2::zeros(); n];
        Particles {
            radius,
            mass,
            inertia,
            s,
            s1: z.clone(),
            s2: z.clone(),
            s3: z,
            th: vec![0.0; n],
            th1: vec![0.0; n],
            th2: vec![0.0; n],
            th3: vec![0.0; n],
        }
    }
    pub fn len(&self) -> usize {
        self.radius.len()
    }
    pub fn is_empty(&self) -> bool {
        self.radius.is_empty()
    }
    /// Mean mass `⟨m⟩`, which sets the inertial number `I = ε̇·sqrt(⟨m⟩/σ0)`.
    pub fn mean_mass(&self) -> f64 {
        self.mass.iter().sum::<f64>() / self.len().max(1) as f64
    }
    pub fn min_mass(&self) -> f64 {
        self.mass.iter().cloned().fold(f64::INFINITY, f64::min)
    }
    pub fn max_radius(&self) -> f64 {
        self.radius.iter().cloned().fold(0.0, f64::max)
    }
    /// Renumbers the discs: disc `k` becomes the old disc `order[k]` (a permutation of 0..n).
    pub fn permute(&mut self, order: &[usize]) {
        fn take<T: Copy>(v: &mut Vec<T>, order: &[usize]) {
            *v = order.iter().map(|&k| v[k]).collect();
        }
        take(&mut self.radius, order);
        take(&mut self.mass, order);
        take(&mut self.inertia, order);
        for c in [&mut self.s, &mut self.s1, &mut self.s2, &mut self.s3] {
            take(c, order);
        }
        for c in [&mut self.th, &mut self.th1, &mut self.th2, &mut self.th3] {
            take(c, order);
        }
    }
    /// Total disc area `Σ πR²`.
    pub fn solid_area(&self) -> f64 {
        self.radius.iter().map(|r| std::f64::consts::PI * r * r).sum()
    }
}

/// Net force and torque on each disc at the last step (contacts and walls), the numerator of
/// the unbalanced-force ratio. Part of the state, so that a reloaded REV measures as the
/// running one did.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NetForces {
    pub force: Vec<Vec2>,
    pub torque: Vec<f64>,
}

impl NetForces {
    /// As [`Particles::permute`].
    pub fn permute(&mut self, order: &[usize]) {
        if self.force.len() == order.len() && self.torque.len() == order.len() {
            self.force = order.iter().map(|&k| self.force[k]).collect();
            self.torque = order.iter().map(|&k| self.torque[k]).collect();
        }
    }
}
