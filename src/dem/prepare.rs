//! Sample preparation: a random non-overlapping gas, compacted isotropically to σ0 with
//! friction μ_prep until equilibrium, then given the loading friction μ (Combe & Roux).

use super::cell::{Cell, Comp, Control};
use super::contact::ContactLaw;
use super::equilibrium::{equilibrate, Equilibrium};
use super::measure::measure;
use super::particles::Particles;
use super::sim::{Boundary, Simulation};
use super::workspace::Workspace;
use crate::error::{Error, Result};
use crate::math::{Mat2, Vec2};
use crate::progress::Progress;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Grain-size distribution and the initial gas.
#[derive(Clone, Debug, PartialEq)]
pub struct Gas {
    pub n: u32,
    pub seed: u64,
    /// Rmax/Rmin; radii are uniform in [Rmin, Rmax].
    pub radius_ratio: f64,
    /// Mean diameter ⟨d⟩ = Rmin + Rmax.
    pub mean_diameter: f64,
    /// Grain density ρ: m = ρπR².
    pub density: f64,
    /// Solid fraction of the initial gas.
    pub initial_solid_fraction: f64,
}

/// Everything that defines a prepared sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Recipe {
    pub gas: Gas,
    /// The contact law of loading; the compaction runs it with friction `mu_prep`.
    pub law: ContactLaw,
    pub mu_prep: f64,
    /// Confining stress σ0 (compression, > 0).
    pub sigma0: f64,
    /// Inertial number of the gas compaction, `I = ε̇·sqrt(⟨m⟩/σ0)`; also the servo's rate cap.
    pub inertial: f64,
    /// Servo gain β (see `Control`).
    pub servo_gain: f64,
    /// The gas compaction switches to the servo once p ≥ this fraction of σ0.
    pub switch_fraction: f64,
    pub equilibrium: Equilibrium,
    /// dt = c·sqrt(m_min/kn).
    pub dt_factor: f64,
    /// Verlet skin (a length).
    pub skin: f64,
    pub boundary: Boundary,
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
pub fn random_gas(spec: &Gas, walls: bool) -> Result<(Particles, Cell)> {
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
            return Err(Error::input(
                "(scene)",
                "sample.initial_solid_fraction",
                crate::error::num(spec.initial_solid_fraction),
                &format!(
                    "random placement could not fit disc {i} of {} without overlap: use a lower initial solid \
                     fraction (random sequential placement jams near 0.55 for equal discs; 0.4 is the default)",
                    spec.n
                ),
            ));
        }
    }
    // Periodic cells integrate reduced coordinates, wall boxes lab ones (`Simulation::frame`).
    let s = if walls { pos } else { pos.iter().map(|x| x / side).collect() };
    Ok((Particles::new(radius, s, spec.density), Cell::new(Mat2::identity() * side)))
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

/// Prepares a dense packing: gas → compaction at inertial number `inertial` until
/// p ≥ `switch_fraction`·σ0 → isotropic servo to σ0 until equilibrium. The cell is then
/// rebased (F = I) and the friction set to the loading law's μ.
pub fn prepare(recipe: &Recipe, progress: &dyn Progress) -> Result<(Simulation, PrepReport)> {
    let t0 = std::time::Instant::now();
    let walls = matches!(recipe.boundary, Boundary::Walls { .. });
    let (particles, cell) = random_gas(&recipe.gas, walls)?;
    let claw = ContactLaw { mu: recipe.mu_prep, ..recipe.law };
    let dt = time_step(&particles, &claw, recipe.dt_factor);
    let t_ref = (particles.mean_mass() / recipe.sigma0).sqrt();
    let mut sim = Simulation::with_boundary(particles, cell, claw, recipe.boundary, dt, recipe.skin);
    let mut ws = Workspace::default();
    let rate = recipe.inertial / t_ref;
    compact_gas(&mut sim, &mut ws, recipe, rate, progress)?;
    // The gas has moved its discs far from where they were drawn: renumber them along space for
    // the servo stage (and again at the end, for what loads the packing).
    sim.sort_spatially();
    // Stage 2: isotropic stress servo to σ0, with the shear stress taken to 0 in a periodic
    // cell (F12 = F21); a wall box keeps its rectangle (its walls cannot shear in YADE either).
    let s0 = -recipe.sigma0;
    let shear = match recipe.boundary {
        Boundary::Periodic => Comp::SymShear(0.0),
        Boundary::Walls { .. } => Comp::Strain,
    };
    let comps = [Comp::Stress(s0), shear, shear, Comp::Stress(s0)];
    sim.set_control(Control::hold(sim.cell.f).with_comps(comps, recipe.servo_gain, rate));
    equilibrate(&mut sim, &mut ws, &recipe.equilibrium, recipe.sigma0, &mut |c| {
        progress.message(&format!("p={:.4} unbalanced={:.2e} stress err={:.2e}", c.p, c.unbalanced, c.stress_error));
        progress.set_position(c.steps);
    })?;
    let m = measure(&sim);
    sim.cell.rebase();
    sim.control = Control::hold(Mat2::identity());
    sim.law.mu = recipe.law.mu;
    sim.sort_spatially();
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

/// Stage 1: strain-controlled isotropic compaction of the gas at rate `rate` until the
/// pressure reaches `switch_fraction`·σ0.
fn compact_gas(
    sim: &mut Simulation,
    ws: &mut Workspace,
    recipe: &Recipe,
    rate: f64,
    progress: &dyn Progress,
) -> Result<()> {
    sim.set_control(Control::hold(Mat2::identity()).along(-Mat2::identity(), Default::default(), rate));
    let max_gas_steps = (2.0 / (rate * sim.dt)).ceil() as u64 + 1;
    let walls = matches!(sim.boundary, Boundary::Walls { .. });
    while pressure_now(sim) < recipe.switch_fraction * recipe.sigma0 {
        let h_old = sim.cell.h();
        sim.step(ws)?;
        if walls {
            // A wall box compacts its gas homogeneously too (as a periodic cell does), so that
            // the walls do not sweep the grains into dense boundary layers.
            let m = sim.cell.h() * h_old.try_inverse().unwrap_or_else(Mat2::identity);
            sim.remap_affinely(&m);
        }
        if sim.step > max_gas_steps {
            return Err(Error::NotSettled(format!("gas compaction did not jam within {max_gas_steps} steps")));
        }
        if sim.step.is_multiple_of(1000) {
            progress.message(&format!("compacting gas: p={:.4}", pressure_now(sim)));
            progress.set_position(sim.step);
        }
    }
    Ok(())
}

fn pressure_now(sim: &Simulation) -> f64 {
    crate::math::pressure(&sim.stress)
}
