//! One REV: discs in a periodic cell or a box of rigid walls, advanced by [`Simulation::step`].

use super::cell::{Cell, Control};
use super::contact::ContactLaw;
use super::forces::{accelerations, contact_forces, lab_kinematics, Workspace};
use super::gear;
use super::neighbours::NeighbourList;
use super::particles::Particles;
use super::walls::wall_forces;
use crate::error::{Error, Result};
use crate::math::Mat2;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Steps between refreshes of the servo's affine stiffness (it changes with the fabric only).
const SERVO_STIFFNESS_EVERY: u64 = 50;

/// Affine stiffness `M_iJ = ∂σ_iJ/∂F_iJ` of the granular skeleton, the scale of the stress
/// servo: the diagonal `B_iJiJ` of the contact-stiffness operator
/// `(1/S)Σ_c kn n_i l_J n_k l_L + kt t_i l_J t_k l_L`. It is the instantaneous response of a
/// periodic cell and the quasi-static one of a wall box (where the walls' own contact stiffness
/// is larger but acts only until the grains rearrange).
pub fn servo_stiffness(sim: &Simulation) -> [f64; 4] {
    let b = super::measure::contact_stiffness(sim, super::measure::Sliding::KeepKt);
    let d = |i: usize, j: usize| b[crate::math::idx4(i, j, i, j)];
    [d(0, 0), d(0, 1), d(1, 0), d(1, 1)]
}

/// Wall-clock time spent in each stage of [`Simulation::step`], in seconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimers {
    pub predict: f64,
    pub neighbours: f64,
    pub forces: f64,
    pub correct: f64,
    pub control: f64,
}

/// What encloses the discs.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Boundary {
    /// Periodic cell (PLC).
    #[default]
    Periodic,
    /// Four rigid walls on the sides of the box H (WLC), with wall friction `mu`.
    Walls { mu: f64 },
}

/// The complete state of one REV. `Clone` is a full snapshot (particles with their Gear
/// derivatives, cell, pairs with their tangential springs, control state).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    pub particles: Particles,
    pub cell: Cell,
    pub law: ContactLaw,
    pub boundary: Boundary,
    pub control: Control,
    pub nlist: NeighbourList,
    pub dt: f64,
    pub time: f64,
    pub step: u64,
    /// Love stress from contacts `(1/S)Σ f⊗l` at the last step (viscous part included).
    pub stress: Mat2,
    /// Wall stress `(1/S)Σ f⊗x_c` over the wall contacts (wall boxes; zero in periodic cells).
    pub wall_stress: Mat2,
    /// Largest squared reduced displacement since the last neighbour build.
    pub max_ds2: f64,
    #[serde(skip)]
    pub ws: Workspace,
    #[serde(skip)]
    pub timers: StageTimers,
}

impl Simulation {
    /// A periodic simulation of discs `particles` in cell `cell` with time step `dt`, held fixed.
    pub fn new(particles: Particles, cell: Cell, law: ContactLaw, dt: f64, skin: f64) -> Self {
        Self::with_boundary(particles, cell, law, Boundary::Periodic, dt, skin)
    }

    /// As [`Simulation::new`], with the given boundary.
    pub fn with_boundary(
        particles: Particles,
        cell: Cell,
        law: ContactLaw,
        boundary: Boundary,
        dt: f64,
        skin: f64,
    ) -> Self {
        let n = particles.len();
        let mut ws = Workspace::default();
        ws.resize(n);
        let control = Control::hold(cell.f);
        Simulation {
            particles,
            cell,
            law,
            boundary,
            control,
            nlist: NeighbourList::new(skin),
            dt,
            time: 0.0,
            step: 0,
            stress: Mat2::zeros(),
            wall_stress: Mat2::zeros(),
            max_ds2: 0.0,
            ws,
            timers: StageTimers::default(),
        }
    }

    /// Re-creates the scratch after deserialisation.
    pub fn restore_workspace(&mut self) {
        self.ws.resize(self.particles.len());
    }

    pub fn n(&self) -> usize {
        self.particles.len()
    }

    /// Recomputes every pair's dashpot coefficient (after the law or the masses change).
    pub fn refresh_dashpots(&mut self) {
        let (law, m) = (self.law, &self.particles.mass);
        for pr in &mut self.nlist.pairs {
            pr.cn = law.cn(m[pr.i as usize], m[pr.j as usize]);
        }
        for wp in &mut self.nlist.walls {
            wp.cn = 2.0 * law.zeta * (law.kn * m[wp.i as usize]).sqrt();
        }
    }

    /// The map from integrated coordinates to lab positions, x = P·s, and its rate. Periodic
    /// cells integrate reduced coordinates (P = H: the cell carries the affine motion); wall
    /// boxes integrate lab positions (P = I: only the walls move, grains follow by contact).
    #[inline]
    pub fn frame(&self) -> (Mat2, Mat2) {
        match self.boundary {
            Boundary::Periodic => (self.cell.h(), self.cell.hdot()),
            Boundary::Walls { .. } => (Mat2::identity(), Mat2::zeros()),
        }
    }

    fn rebuild(&mut self) -> Result<()> {
        let (frame, _) = self.frame();
        let h = self.cell.h();
        let step = self.step;
        let (p, law, ws) = (&mut self.particles, &self.law, &mut self.ws.bins);
        match self.boundary {
            Boundary::Periodic => self.nlist.rebuild::<true>(p, &frame, &h, law, ws),
            Boundary::Walls { .. } => self.nlist.rebuild::<false>(p, &frame, &h, law, ws),
        }
        .map_err(|e| Error::Runtime(format!("at step {step}: {e}")))?;
        self.max_ds2 = 0.0;
        Ok(())
    }

    /// The servo's stiffness and, in a wall box, its response time: the crossing time of a
    /// compression wave over the box, W/sqrt(M/ρ_b) (W the larger width, ρ_b the mass per area).
    fn refresh_servo(&mut self) {
        let m = servo_stiffness(self);
        self.control.stiffness = m;
        self.control.response_time = match self.boundary {
            Boundary::Periodic => 0.0,
            Boundary::Walls { .. } => {
                let area = self.cell.area();
                let rho = self.particles.mass.iter().sum::<f64>() / area;
                let modulus = 0.5 * (m[0] + m[3]);
                let w = super::neighbours::perpendicular_widths(&self.cell.h());
                if modulus > 0.0 {
                    w[0].max(w[1]) / (modulus / rho).sqrt()
                } else {
                    0.0
                }
            }
        };
    }

    /// Installs a cell control and sets `Ḟ` from it for the next step.
    pub fn set_control(&mut self, c: Control) {
        self.control = c;
        self.refresh_rates();
    }

    /// Re-evaluates `Ḟ` from the current control and stress (after changing the control).
    pub fn refresh_rates(&mut self) {
        if self.control.has_stress_control() {
            self.refresh_servo();
        }
        self.control.rates(&mut self.cell, &self.stress, self.dt);
    }

    /// Maps the lab-frame positions of a wall box affinely, `s ← M s`, keeping the Verlet
    /// bound valid (`|δs|` grows by at most `‖M − I‖·max|s|`). Periodic cells need no such
    /// thing: their frame carries the affine motion.
    pub fn remap_affinely(&mut self, m: &Mat2) {
        let mut smax = 0.0f64;
        for s in self.particles.s.iter_mut() {
            smax = smax.max(s.norm());
            *s = m * *s;
        }
        let grow = crate::math::singular_values(&(m - Mat2::identity())).0 * smax;
        self.max_ds2 = (self.max_ds2.sqrt() + grow).powi(2);
    }

    /// Forces the neighbour list to be rebuilt at the next step.
    pub fn invalidate_neighbours(&mut self) {
        self.nlist.stale = true;
    }

    /// One time step: predict → neighbours (only past the skin) → contact forces → correct
    /// → cell control. `alpha_new` is the path parameter at the end of the step.
    pub fn step_to(&mut self, alpha_new: f64) -> Result<()> {
        let dt = self.dt;
        let t0 = Instant::now();
        // Predict: Gear for the discs, the control law for the cell.
        gear::predict(&mut self.particles, dt);
        self.control.advance(&mut self.cell, dt, alpha_new);
        let t1 = Instant::now();
        let (h, hdot) = (self.cell.h(), self.cell.hdot());
        let (frame, frame_dot) = self.frame();
        if self.nlist.needs_rebuild(&frame, &h, self.max_ds2, self.particles.max_radius()) {
            self.rebuild()?;
        }
        let t2 = Instant::now();
        lab_kinematics(&self.particles, &frame, &frame_dot, &mut self.ws);
        // Static dispatch, once per step: what a scene leaves off costs nothing in the loops.
        let (law, pairs, p, ws) = (&self.law, &mut self.nlist.pairs, &self.particles, &mut self.ws);
        let area = h.determinant().abs();
        match (self.boundary, law.clip_tension) {
            (Boundary::Periodic, true) => {
                self.stress = contact_forces::<true, true>(law, pairs, p, &h, &hdot, dt, ws) / area;
            }
            (Boundary::Periodic, false) => {
                self.stress = contact_forces::<false, true>(law, pairs, p, &h, &hdot, dt, ws) / area;
            }
            (Boundary::Walls { mu }, clip) => {
                let sum = if clip {
                    contact_forces::<true, false>(law, pairs, p, &h, &hdot, dt, ws)
                } else {
                    contact_forces::<false, false>(law, pairs, p, &h, &hdot, dt, ws)
                };
                let walls = &mut self.nlist.walls;
                let (love, bnd) = if clip {
                    wall_forces::<true>(law, mu, walls, p, &h, &hdot, dt, ws)
                } else {
                    wall_forces::<false>(law, mu, walls, p, &h, &hdot, dt, ws)
                };
                self.stress = (sum + love) / area;
                self.wall_stress = bnd / area;
            }
        }
        let t3 = Instant::now();
        let finv = frame.try_inverse().ok_or_else(|| Error::Runtime(format!("singular cell at step {}", self.step)))?;
        accelerations(&self.particles, &finv, &mut self.ws);
        self.max_ds2 = gear::correct(&mut self.particles, &self.ws.acc_s, &self.ws.acc_th, dt, &self.nlist.s_ref);
        if !self.max_ds2.is_finite() {
            let bad = self.particles.s.iter().position(|s| !(s.x.is_finite() && s.y.is_finite())).unwrap_or(0);
            return Err(Error::Runtime(format!(
                "non-finite state at step {} (disc {bad}); the time step may be too large for the damping",
                self.step
            )));
        }
        let t4 = Instant::now();
        if self.control.has_stress_control()
            && (self.step.is_multiple_of(SERVO_STIFFNESS_EVERY) || self.control.stiffness == [0.0; 4])
        {
            self.control.stiffness = servo_stiffness(self);
        }
        self.refresh_rates();
        self.time += dt;
        self.step += 1;
        let t5 = Instant::now();
        let tm = &mut self.timers;
        tm.predict += (t1 - t0).as_secs_f64();
        tm.neighbours += (t2 - t1).as_secs_f64();
        tm.forces += (t3 - t2).as_secs_f64();
        tm.correct += (t4 - t3).as_secs_f64();
        tm.control += (t5 - t4).as_secs_f64();
        Ok(())
    }

    /// One time step along the current control, α advanced by `α̇·dt`.
    pub fn step(&mut self) -> Result<()> {
        let a = self.control.alpha + self.control.alpha_rate * self.dt;
        self.step_to(a)
    }

    /// Number of pairs currently touching.
    pub fn n_contacts(&self) -> usize {
        self.nlist.pairs.iter().filter(|p| p.fnorm > 0.0).count()
    }
}
