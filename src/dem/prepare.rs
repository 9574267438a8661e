//! Sample preparation: a random non-overlapping gas, compacted isotropically to σ0 with
//! friction μ_prep until equilibrium, then given the loading friction μ (Combe & Roux).

use super::cell::{Cell, Comp, Control};
use super::contact::{ContactLaw, TorqueArm};
use super::measure::measure;
use super::particles::Particles;
use super::sim::{Boundary, Simulation};
use crate::error::{Error, Result};
use crate::math::{Mat2, Vec2};
use indicatif::ProgressBar;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Grain-size distribution and the initial gas.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SampleSpec {
    pub n: u32,
    pub seed: u64,
    /// Rmax/Rmin; radii are uniform in [Rmin, Rmax].
    pub radius_ratio: f64,
    /// Mean diameter ⟨d⟩ = Rmin + Rmax (the length unit of the examples).
    pub mean_diameter: f64,
    /// Grain density ρ: m = ρπR².
    pub density: f64,
    /// Solid fraction of the initial gas.
    pub initial_solid_fraction: f64,
}

impl Default for SampleSpec {
    fn default() -> Self {
        SampleSpec { n: 400, seed: 1, radius_ratio: 2.5, mean_diameter: 1.0, density: 1.0, initial_solid_fraction: 0.4 }
    }
}

/// When an REV counts as in equilibrium: unbalanced-force and -torque ratios ≤ `unbalanced` and, for
/// stress-controlled components, `|σ − σ*| ≤ stress·σ0`; tested every `check_every` steps,
/// for at most `max_steps` steps.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Equilibrium {
    pub unbalanced: f64,
    pub stress: f64,
    pub check_every: u64,
    pub max_steps: u64,
}

impl Default for Equilibrium {
    fn default() -> Self {
        Equilibrium { unbalanced: 1e-4, stress: 1e-3, check_every: 200, max_steps: 5_000_000 }
    }
}

/// Isotropic compaction.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PrepSpec {
    /// Confining stress σ0 (compression, > 0).
    pub sigma0: f64,
    /// Friction during compaction (0 gives dense samples).
    pub mu_prep: f64,
    /// Inertial number of the gas compaction, `I = ε̇·sqrt(⟨m⟩/σ0)`; also the servo's rate cap.
    pub inertial: f64,
    /// Servo gain β: `Ḟ = β·(σ* − σ)/(M·dt)`, M the affine stiffness (see `Control`).
    pub servo_gain: f64,
    /// The gas compaction switches to the servo once p ≥ this fraction of σ0.
    pub switch_fraction: f64,
    pub equilibrium: Equilibrium,
}

impl Default for PrepSpec {
    fn default() -> Self {
        PrepSpec {
            sigma0: 1.0,
            mu_prep: 0.0,
            inertial: 1e-2,
            servo_gain: 0.01,
            switch_fraction: 0.1,
            equilibrium: Equilibrium::default(),
        }
    }
}

/// Numerical parameters.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Numerics {
    /// dt = c·sqrt(m_min/kn).
    pub dt_factor: f64,
    /// Verlet skin, in units of ⟨d⟩.
    pub skin: f64,
}

impl Default for Numerics {
    fn default() -> Self {
        Numerics { dt_factor: 0.08, skin: 0.15 }
    }
}

/// Contact law as a scene gives it (κ = kn/σ0).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LawSpec {
    pub kappa: f64,
    pub kt_over_kn: f64,
    pub damping_ratio: f64,
    pub mu: f64,
    pub clip_tension: bool,
    /// `"radius"` (default) or `"contact_point"` (YADE's r − δ/2).
    pub torque_arm: TorqueArm,
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec {
            kappa: 1000.0,
            kt_over_kn: 1.0,
            damping_ratio: 0.7,
            mu: 0.5,
            clip_tension: true,
            torque_arm: TorqueArm::Radius,
        }
    }
}

impl LawSpec {
    pub fn law(&self, sigma0: f64, mu: f64) -> ContactLaw {
        let kn = self.kappa * sigma0;
        ContactLaw {
            kn,
            kt: self.kt_over_kn * kn,
            zeta: self.damping_ratio,
            mu,
            clip_tension: self.clip_tension,
            torque_arm: self.torque_arm,
        }
    }
}

/// Largest dt factor `c` (dt = c·sqrt(m_min/kn)) for which two equal smallest discs in
/// normal contact are stable under Gear PC3: `c·√2 ≤ h*(ζ)`, and their tangential mode
/// (`ω² = 6kt/m`, undamped) obeys `c·sqrt(6kt/kn) ≤ √2`. Assemblies need a margin below this.
pub fn dt_factor_limit(zeta: f64, kt_over_kn: f64) -> f64 {
    let normal = super::gear::stability_limit(zeta) / 2f64.sqrt();
    let tangential = if kt_over_kn > 0.0 { 2f64.sqrt() / (6.0 * kt_over_kn).sqrt() } else { f64::INFINITY };
    normal.min(tangential)
}

/// Time step `dt = c·sqrt(m_min/kn)`.
pub fn time_step(p: &Particles, law: &ContactLaw, c: f64) -> f64 {
    c * (p.min_mass() / law.kn).sqrt()
}

/// A random non-overlapping gas at solid fraction φ_init, in a square periodic cell or, with
/// `walls`, inside a square box (no disc crossing a side).
pub fn random_gas(spec: &SampleSpec, walls: bool) -> Result<(Particles, Cell)> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let n = spec.n as usize;
    let rmin = spec.mean_diameter / (1.0 + spec.radius_ratio);
    let rmax = rmin * spec.radius_ratio;
    let radius: Vec<f64> = (0..n).map(|_| rmin + (rmax - rmin) * rng.gen::<f64>()).collect();
    let solid: f64 = radius.iter().map(|r| std::f64::consts::PI * r * r).sum();
    let side = (solid / spec.initial_solid_fraction).sqrt();
    if side < 2.0 * (2.0 * rmax) {
        return Err(Error::Runtime(format!("cell side {side:.3} is too small for discs of radius {rmax:.3}")));
    }
    // Place the largest first, checking overlaps on a periodic grid of bin size 2Rmax.
    let nb = ((side / (2.0 * rmax)).floor() as usize).clamp(1, 4 * n.max(1));
    let bw = side / nb as f64;
    let mut grid: Vec<Vec<usize>> = vec![Vec::new(); nb * nb];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| radius[b].total_cmp(&radius[a]));
    let mut pos = vec![Vec2::zeros(); n];
    let wrap = |d: f64| if walls { d } else { d - side * (d / side).round() };
    for &i in &order {
        let mut placed = false;
        for _ in 0..100_000 {
            let c = if walls {
                let free = side - 2.0 * radius[i];
                Vec2::new(radius[i] + rng.gen::<f64>() * free, radius[i] + rng.gen::<f64>() * free)
            } else {
                Vec2::new(rng.gen::<f64>() * side, rng.gen::<f64>() * side)
            };
            let (bx, by) = (((c.x / bw) as usize).min(nb - 1), ((c.y / bw) as usize).min(nb - 1));
            let mut ok = true;
            'scan: for dy in [nb - 1, 0, 1] {
                for dx in [nb - 1, 0, 1] {
                    for &j in &grid[((by + dy) % nb) * nb + (bx + dx) % nb] {
                        let d = Vec2::new(wrap(pos[j].x - c.x), wrap(pos[j].y - c.y));
                        if d.norm() < radius[i] + radius[j] {
                            ok = false;
                            break 'scan;
                        }
                    }
                }
            }
            if ok {
                pos[i] = c;
                grid[by * nb + bx].push(i);
                placed = true;
                break;
            }
        }
        if !placed {
            return Err(Error::Runtime(format!(
                "could not place disc {i} without overlap at solid fraction {}",
                spec.initial_solid_fraction
            )));
        }
    }
    // Periodic cells integrate reduced coordinates, wall boxes lab ones (`Simulation::frame`).
    let s = if walls { pos } else { pos.iter().map(|x| x / side).collect() };
    Ok((Particles::new(radius, s, spec.density), Cell::new(Mat2::identity() * side)))
}

/// Everything that defines a prepared sample.
#[derive(Clone, Debug, Default)]
pub struct Recipe {
    pub sample: SampleSpec,
    pub contact: LawSpec,
    pub preparation: PrepSpec,
    pub numerics: Numerics,
    pub boundary: Boundary,
}

/// What preparation reached.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PrepReport {
    pub steps: u64,
    pub phi: f64,
    pub z: f64,
    pub z_all: f64,
    pub rattlers: f64,
    pub p: f64,
    pub q: f64,
    pub unbalanced: f64,
    pub wall_seconds: f64,
}

/// Runs `sim` until the equilibrium criterion holds; stress-controlled components of the
/// current control are tested against their targets. Returns the steps taken.
pub fn equilibrate(sim: &mut Simulation, eq: &Equilibrium, sigma0: f64, bar: Option<&ProgressBar>) -> Result<u64> {
    let start = sim.step;
    loop {
        for _ in 0..eq.check_every {
            sim.step()?;
        }
        let m = measure(sim);
        let mut err = 0.0f64;
        for (c, comp) in sim.control.comps.iter().enumerate() {
            if let Comp::Stress(t) = comp {
                err = err.max((m.sigma[(c / 2, c % 2)] - t).abs() / sigma0);
            }
        }
        if let Some(b) = bar {
            b.set_message(format!("p={:.4} unbalanced={:.2e} stress err={:.2e}", m.p, m.unbalanced, err));
            b.set_position(sim.step - start);
        }
        if m.unbalanced.max(m.unbalanced_torque) <= eq.unbalanced && err <= eq.stress {
            return Ok(sim.step - start);
        }
        if sim.step - start >= eq.max_steps {
            return Err(Error::Runtime(format!(
                "equilibrium not reached in {} steps (unbalanced force {:.3e}, torque {:.3e}, limit {:.1e}; stress error {:.3e}, limit {:.1e})",
                eq.max_steps, m.unbalanced, m.unbalanced_torque, eq.unbalanced, err, eq.stress
            )));
        }
    }
}

/// Prepares a dense packing: gas → compaction at inertial number `prep.inertial` until
/// p ≥ `switch_fraction`·σ0 → isotropic servo to σ0 until equilibrium. The cell is then
/// rebased (F = I) and the friction set to `law.mu`.
pub fn prepare(recipe: &Recipe, bar: Option<&ProgressBar>) -> Result<(Simulation, PrepReport)> {
    let Recipe { sample, contact: law, preparation: prep, numerics: num, boundary } = recipe;
    let boundary = *boundary;
    let t0 = std::time::Instant::now();
    let (particles, cell) = random_gas(sample, matches!(boundary, Boundary::Walls { .. }))?;
    let claw = law.law(prep.sigma0, prep.mu_prep);
    let dt = time_step(&particles, &claw, num.dt_factor);
    let skin = num.skin * sample.mean_diameter;
    let t_ref = (particles.mean_mass() / prep.sigma0).sqrt();
    let mut sim = Simulation::with_boundary(particles, cell, claw, boundary, dt, skin);
    let rate = prep.inertial / t_ref;
    // Stage 1: strain-controlled isotropic compaction of the gas.
    let mut c = Control::hold(Mat2::identity());
    c.g0 = -Mat2::identity();
    c.alpha_rate = rate;
    sim.set_control(c);
    let max_gas_steps = (2.0 / (rate * dt)).ceil() as u64 + 1;
    let walls = matches!(boundary, Boundary::Walls { .. });
    while pressure_now(&sim) < prep.switch_fraction * prep.sigma0 {
        let h_old = sim.cell.h();
        sim.step()?;
        if walls {
            // A wall box compacts its gas homogeneously too (as a periodic cell does), so that
            // the walls do not sweep the grains into dense boundary layers.
            let m = sim.cell.h() * h_old.try_inverse().unwrap_or_else(Mat2::identity);
            sim.remap_affinely(&m);
        }
        if sim.step > max_gas_steps {
            return Err(Error::Runtime(format!("gas compaction did not jam within {max_gas_steps} steps")));
        }
        if let Some(b) = bar {
            if sim.step.is_multiple_of(1000) {
                b.set_message(format!("compacting gas: p={:.4}", pressure_now(&sim)));
                b.set_position(sim.step);
            }
        }
    }
    // Stage 2: isotropic stress servo to σ0.
    let mut c = Control::hold(sim.cell.f);
    c.comps = [Comp::Stress(-prep.sigma0), Comp::Strain, Comp::Strain, Comp::Stress(-prep.sigma0)];
    c.gain = prep.servo_gain;
    c.max_rate = rate;
    sim.set_control(c);
    equilibrate(&mut sim, &prep.equilibrium, prep.sigma0, bar)?;
    let m = measure(&sim);
    sim.cell.rebase();
    sim.control = Control::hold(Mat2::identity());
    sim.law.mu = law.mu;
    sim.invalidate_neighbours();
    let report = PrepReport {
        steps: sim.step,
        phi: m.phi,
        z: m.z,
        z_all: m.z_all,
        rattlers: m.rattlers,
        p: m.p,
        q: m.q,
        unbalanced: m.unbalanced,
        wall_seconds: t0.elapsed().as_secs_f64(),
    };
    Ok((sim, report))
}

fn pressure_now(sim: &Simulation) -> f64 {
    crate::math::pressure(&sim.stress)
}
