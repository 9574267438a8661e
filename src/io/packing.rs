//! Packing files: a complete REV state (`state`, reloadable bit for bit) plus a lab-frame
//! view (`lab`) and a summary, for external readers such as the YADE scripts.

use crate::dem::validate::validate_state;
use crate::dem::{measure, Simulation};
use crate::error::{Error, Result};
use crate::math::{flat, Vec2};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const FORMAT: &str = "femxdem-packing-1";

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    pub n: usize,
    /// "periodic" or "walls".
    pub boundary: String,
    pub phi: f64,
    pub z: f64,
    pub z_all: f64,
    pub p: f64,
    pub q: f64,
    /// None when no contact carries force.
    pub unbalanced: Option<f64>,
    pub n_contacts: usize,
    pub sigma0: f64,
    pub kn: f64,
    pub kt: f64,
    pub damping_ratio: f64,
    pub mu: f64,
    pub clip_tension: bool,
    #[serde(default)]
    pub torque_arm: crate::dem::contact::TorqueArm,
    pub dt: f64,
    pub note: String,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabContact {
    pub i: u32,
    pub j: u32,
    pub image: [i32; 2],
    pub fn_: f64,
    pub ft: f64,
}

/// Lab-frame view: cell (or wall box) matrix H = [H11, H12, H21, H22] (columns are the lattice vectors),
/// wrapped positions, fluctuating velocities `H ṡ`, spins, and touching contacts.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabView {
    pub cell: [f64; 4],
    pub radius: Vec<f64>,
    pub mass: Vec<f64>,
    pub x: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
    pub omega: Vec<f64>,
    pub contacts: Vec<LabContact>,
    /// Wall boxes: force-carrying disc–wall contacts (walls 0..4: s_x = 0, 1, s_y = 0, 1).
    pub wall_contacts: Vec<LabWallContact>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabWallContact {
    pub i: u32,
    pub wall: u8,
    pub fn_: f64,
    pub ft: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackingFile {
    pub format: String,
    pub summary: Summary,
    pub lab: LabView,
    pub state: Simulation,
}

/// Builds the file contents for a state; `sigma0` is the stress scale it was prepared at.
pub fn to_file(sim: &Simulation, sigma0: f64, note: &str) -> PackingFile {
    let m = measure(sim);
    let h = sim.cell.h();
    let (frame, _) = sim.frame();
    let p = &sim.particles;
    let periodic = sim.boundary == crate::dem::Boundary::Periodic;
    let wrap = |s: Vec2| if periodic { Vec2::new(s.x - s.x.floor(), s.y - s.y.floor()) } else { s };
    let lab = LabView {
        cell: flat(&h),
        radius: p.radius.clone(),
        mass: p.mass.clone(),
        x: p.s.iter().map(|s| frame * wrap(*s)).map(|x| [x.x, x.y]).collect(),
        v: p.s1.iter().map(|s1| frame * s1).map(|v| [v.x, v.y]).collect(),
        omega: p.th1.clone(),
        contacts: sim
            .nlist
            .pairs
            .iter()
            .filter(|c| c.fnorm > 0.0)
            .map(|c| {
                // Images relative to the wrapped positions written above.
                let (si, sj) = (p.s[c.i as usize], p.s[c.j as usize]);
                let sh = |s: Vec2| if periodic { [s.x.floor() as i32, s.y.floor() as i32] } else { [0, 0] };
                let (a, b) = (sh(si), sh(sj));
                LabContact {
                    i: c.i,
                    j: c.j,
                    image: [c.image[0] + b[0] - a[0], c.image[1] + b[1] - a[1]],
                    fn_: c.fnorm,
                    ft: c.ft,
                }
            })
            .collect(),
        wall_contacts: sim
            .nlist
            .walls
            .iter()
            .filter(|w| w.fnorm > 0.0)
            .map(|w| LabWallContact { i: w.i, wall: w.wall, fn_: w.fnorm, ft: w.ft })
            .collect(),
    };
    let summary = Summary {
        n: sim.n(),
        boundary: sim.boundary.name().into(),
        phi: m.phi,
        z: m.z,
        z_all: m.z_all,
        p: m.p,
        q: m.q,
        unbalanced: m.unbalanced.is_finite().then_some(m.unbalanced),
        n_contacts: m.n_contacts,
        sigma0,
        kn: sim.law.kn,
        kt: sim.law.kt,
        damping_ratio: sim.law.zeta,
        mu: sim.law.mu,
        clip_tension: sim.law.clip_tension,
        torque_arm: sim.law.torque_arm,
        dt: sim.dt,
        note: note.into(),
    };
    PackingFile { format: FORMAT.into(), summary, lab, state: sim.clone() }
}

/// Writes a packing file atomically (a killed run never leaves one that looks complete).
pub fn write(path: &Path, file: &PackingFile) -> Result<()> {
    let s = serde_json::to_string(file).map_err(|e| Error::Runtime(format!("serialising {}: {e}", path.display())))?;
    crate::io::atomic::write(path, s.as_bytes())
}

/// Reads a packing and checks it, returning the state with its cell rebased (F = I).
pub fn read(path: &Path) -> Result<(Simulation, Summary)> {
    let file: PackingFile = crate::io::json::read(path, "packing")?;
    checked(file, &path.display().to_string())
}

/// A packing given inline (a JSON object in another file), checked as [`read`] checks one.
pub fn from_value(v: &serde_json::Value, name: &str) -> Result<(Simulation, Summary)> {
    let text = v.to_string();
    let file: PackingFile = crate::io::json::parse(&text, name)?;
    checked(file, name)
}

fn checked(file: PackingFile, name: &str) -> Result<(Simulation, Summary)> {
    if file.format != FORMAT {
        return Err(Error::input(name, "format", &file.format, &format!("expected \"{FORMAT}\"")));
    }
    let mut sim = file.state;
    validate_state(&sim, name)?;
    sim.after_load();
    sim.cell.rebase();
    sim.control = crate::dem::Control::hold(sim.cell.f);
    sim.invalidate_neighbours();
    Ok((sim, file.summary))
}
