//! Lab states: a REV state written by another code (YADE's exporter in
//! `yade_scripts/femxdem_yade.py`) in lab coordinates — positions, velocities, spins, the cell
//! and every touching contact with its forces — read back onto the packing it came from, so
//! that femxdem's operators (the condensed tangent) can be applied to the other code's state.
//!
//! The import keeps the other code's contact network and tangential springs and recomputes the
//! normal forces from the geometry with femxdem's law. [`ImportReport`] says how far the two
//! agree: an imported state whose normal forces differ from the file's is a different state,
//! and a caller comparing tangents reads that first.

use super::packing::LabView;
use crate::dem::{measure, Boundary, Simulation};
use crate::error::{Error, Result};
use crate::math::{Mat2, Vec2};
use serde::Deserialize;
use std::collections::HashMap;
use std::path::Path;

/// The file's contacts by femxdem's pair key (i, j, image): (fn, ft).
type Springs = HashMap<(u32, u32, i32, i32), (f64, f64)>;

pub const FORMAT: &str = "femxdem-lab-state-1";

/// A lab state file: the deformation gradient `F` of the cell relative to the packing's
/// reference cell, the path parameter, the writer's name and its own unbalanced ratio, and the
/// lab view (cell `H = F·h0`, positions, velocities, spins, contacts; [`LabView`]).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabState {
    pub format: String,
    /// The code that wrote the state ("yade").
    pub code: String,
    pub alpha: f64,
    /// `[F11, F12, F21, F22]`.
    pub f: [f64; 4],
    /// The writer's unbalanced-force ratio of the state.
    pub unbalanced: f64,
    /// The writer's Love stress `[σxx, σxy, σyx, σyy]`.
    pub stress: [f64; 4],
    pub lab: LabView,
}

/// How the imported state agrees with the file.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ImportReport {
    /// Touching contacts in the file.
    pub contacts: usize,
    /// Of them, those femxdem's neighbour search finds touching (their springs are set).
    pub matched: usize,
    /// Contacts femxdem finds touching that the file does not list.
    pub extra: usize,
    /// The largest |fn| of a file's contact that femxdem does not find touching, over the mean
    /// |fn| of the file (0 when every contact is found).
    pub missing_force: f64,
    /// max |fn(femxdem) − fn(file)| over all contacts of either (a contact absent from one
    /// side counts against zero), over the mean |fn| of the file.
    pub fn_diff: f64,
    /// ‖σ(femxdem) − σ(file)‖ / ‖σ(file)‖ (Frobenius norms).
    pub stress_diff: f64,
    /// femxdem's unbalanced-force ratio of the imported state (its springs' forces, no dashpot).
    pub unbalanced: f64,
}

/// Reads a lab state file.
pub fn read(path: &Path) -> Result<LabState> {
    let st: LabState = crate::io::json::read(path, "lab state")?;
    let name = path.display().to_string();
    if st.format != FORMAT {
        return Err(Error::input(&name, "format", &st.format, &format!("expected \"{FORMAT}\"")));
    }
    Ok(st)
}

impl LabState {
    /// The state on `base` (the packing it was written from, at F = I, with the scene's law):
    /// the same discs at the file's positions, velocities and spins in the cell `F·h0`, the
    /// file's contact network and tangential springs, and the normal forces of femxdem's law
    /// at that geometry ([`crate::dem::condensed::static_forces`]). Periodic cells only: a wall
    /// box's YADE walls cannot shear, so its tangent has no across-codes counterpart.
    pub fn onto(&self, base: &Simulation, name: &str) -> Result<(Simulation, ImportReport)> {
        let lab = &self.lab;
        let n = base.n();
        if base.boundary != Boundary::Periodic {
            return Err(Error::input(
                name,
                "boundary",
                base.boundary.name(),
                "lab states are read onto periodic cells",
            ));
        }
        self.check_discs(base, name)?;
        let f = Mat2::new(self.f[0], self.f[1], self.f[2], self.f[3]);
        if !(f.iter().all(|v| v.is_finite()) && f.determinant() > 0.0) {
            return Err(Error::input(name, "f", format!("{:?}", self.f), "must be finite with det F > 0"));
        }
        let h = f * base.cell.h0;
        let cell = Mat2::new(lab.cell[0], lab.cell[1], lab.cell[2], lab.cell[3]);
        let gap = (cell - h).norm() / h.norm();
        if !(gap <= 1e-9) {
            return Err(Error::input(
                name,
                "lab.cell",
                format!("{:?}", lab.cell),
                &format!("is not F·h0 of the packing (relative difference {gap:.3e})"),
            ));
        }
        let hinv = h.try_inverse().ok_or_else(|| Error::input(name, "f", format!("{:?}", self.f), "singular"))?;
        let mut sim = base.clone();
        sim.cell.f = f;
        sim.cell.fdot = Mat2::zeros();
        let p = &mut sim.particles;
        for i in 0..n {
            let (x, v) = (lab.x[i], lab.v[i]);
            p.s[i] = hinv * Vec2::new(x[0], x[1]);
            p.s1[i] = hinv * Vec2::new(v[0], v[1]);
            p.s2[i] = Vec2::zeros();
            p.s3[i] = Vec2::zeros();
            p.th1[i] = lab.omega[i];
            p.th2[i] = 0.0;
            p.th3[i] = 0.0;
        }
        // The file's network goes in as the carried springs of a neighbour rebuild, which wraps
        // the positions, re-keys the springs and finds every touching pair.
        let springs = self.springs(n, name)?;
        sim.nlist.pairs = springs
            .iter()
            .map(|(&(i, j, a, b), &(fnorm, ft))| crate::dem::neighbours::Pair {
                i,
                j,
                image: [a, b],
                cn: 0.0,
                ft,
                fnorm,
            })
            .collect();
        sim.nlist.pairs.sort_by_key(|q| q.key());
        let mut bins = crate::dem::neighbours::BinScratch::default();
        let (frame, _) = sim.frame();
        let law = sim.law;
        sim.nlist.rebuild::<true>(&mut sim.particles, &frame, &h, &law, &mut bins)?;
        sim.max_ds2 = 0.0;
        sim.refresh_dashpots();
        let sim = crate::dem::condensed::static_forces(&sim);
        let report = self.report(&sim, &springs);
        Ok((sim, report))
    }

    fn check_discs(&self, base: &Simulation, name: &str) -> Result<()> {
        let lab = &self.lab;
        let n = base.n();
        let lens = [lab.radius.len(), lab.mass.len(), lab.x.len(), lab.v.len(), lab.omega.len()];
        if lens.iter().any(|&l| l != n) {
            return Err(Error::input(
                name,
                "lab",
                format!("{lens:?}"),
                &format!("radius, mass, x, v, omega must list the packing's {n} discs"),
            ));
        }
        for (i, (&r, &r0)) in lab.radius.iter().zip(&base.particles.radius).enumerate() {
            if !((r - r0).abs() <= 1e-12 * r0) {
                return Err(Error::input(
                    name,
                    &format!("lab.radius[{i}]"),
                    r,
                    &format!("differs from the packing's {r0}"),
                ));
            }
        }
        let finite = |v: &[[f64; 2]]| v.iter().all(|p| p[0].is_finite() && p[1].is_finite());
        if !(finite(&lab.x) && finite(&lab.v) && lab.omega.iter().all(|w| w.is_finite())) {
            return Err(Error::input(
                name,
                "lab",
                "a non-finite value",
                "positions, velocities and spins must be finite",
            ));
        }
        if !lab.wall_contacts.is_empty() {
            return Err(Error::input(
                name,
                "lab.wall_contacts",
                lab.wall_contacts.len(),
                "a periodic cell has no walls",
            ));
        }
        Ok(())
    }

    /// The file's contacts keyed as femxdem keys pairs (i < j, the image of j relative to the
    /// file's positions): (fn, ft). Swapping i and j turns n and t = perp(n) and the force on j
    /// into its opposite, so ft is unchanged.
    fn springs(&self, n: usize, name: &str) -> Result<Springs> {
        let mut m = HashMap::new();
        for (k, c) in self.lab.contacts.iter().enumerate() {
            let bad = |why: &str| {
                Error::input(name, &format!("lab.contacts[{k}]"), format!("{} {} {:?}", c.i, c.j, c.image), why)
            };
            if c.i as usize >= n || c.j as usize >= n || c.i == c.j {
                return Err(bad("needs two distinct discs of the packing"));
            }
            if !(c.fn_.is_finite() && c.ft.is_finite()) {
                return Err(bad("has a non-finite force"));
            }
            let key = if c.i < c.j { (c.i, c.j, c.image[0], c.image[1]) } else { (c.j, c.i, -c.image[0], -c.image[1]) };
            if m.insert(key, (c.fn_, c.ft)).is_some() {
                return Err(bad("is listed twice"));
            }
        }
        Ok(m)
    }

    fn report(&self, sim: &Simulation, springs: &Springs) -> ImportReport {
        // The rebuild wrapped the positions: key the file's contacts by the same wrap.
        let h = sim.cell.h();
        let hinv = h.try_inverse().unwrap_or_else(Mat2::zeros);
        let floor = |x: [f64; 2]| {
            let s = hinv * Vec2::new(x[0], x[1]);
            [s.x.floor() as i32, s.y.floor() as i32]
        };
        let shift: Vec<[i32; 2]> = self.lab.x.iter().map(|x| floor(*x)).collect();
        let wrapped: HashMap<(u32, u32, i32, i32), f64> = springs
            .iter()
            .map(|(&(i, j, a, b), &(fnorm, _))| {
                let (si, sj) = (shift[i as usize], shift[j as usize]);
                ((i, j, a + sj[0] - si[0], b + sj[1] - si[1]), fnorm)
            })
            .collect();
        let mut r = ImportReport { contacts: springs.len(), ..Default::default() };
        let mean = springs.values().map(|v| v.0.abs()).sum::<f64>() / springs.len().max(1) as f64;
        // A contact one side has and the other not counts with its force against zero: a
        // grazing contact (overlap at round-off) differs by nothing, a missing one by its force.
        let mut worst: f64 = 0.0;
        let mut found = std::collections::HashSet::new();
        for q in sim.nlist.pairs.iter().filter(|q| q.fnorm > 0.0) {
            match wrapped.get(&q.key()) {
                Some(&f0) => {
                    r.matched += 1;
                    found.insert(q.key());
                    worst = worst.max((q.fnorm - f0).abs());
                }
                None => {
                    r.extra += 1;
                    worst = worst.max(q.fnorm);
                }
            }
        }
        for (k, &f0) in &wrapped {
            if !found.contains(k) {
                r.missing_force = r.missing_force.max(f0.abs());
                worst = worst.max(f0.abs());
            }
        }
        r.fn_diff = if mean > 0.0 { worst / mean } else { f64::NAN };
        r.missing_force = if mean > 0.0 { r.missing_force / mean } else { f64::NAN };
        let s0 = Mat2::new(self.stress[0], self.stress[1], self.stress[2], self.stress[3]);
        r.stress_diff = (sim.stress - s0).norm() / s0.norm();
        r.unbalanced = measure(sim).unbalanced;
        r
    }
}
