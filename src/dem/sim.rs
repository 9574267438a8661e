//! One REV: discs in a periodic cell or a box of rigid walls, advanced by [`Simulation::step`].
//!
//! `Simulation` is the persistent state only (discs, cell, pairs with their springs, control,
//! the last step's stresses and net forces): a clone or a serialised copy is a complete,
//! reloadable REV. The scratch of a step lives in a [`Workspace`] passed in by the caller.

use super::cell::{lattice_reduction, Cell, Control};
use super::contact::ContactLaw;
use super::forces::{contact_forces, lab_kinematics, ForceContext};
use super::gear;
use super::neighbours::NeighbourList;
use super::particles::{NetForces, Particles};
use super::stiffness::{contact_stiffness, Sliding};
use super::walls::wall_forces;
use super::workspace::{StageTimers, Workspace};
use crate::error::{Error, Result};
use crate::math::{Mat2, Vec2};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Steps between refreshes of the servo's affine stiffness (it changes with the fabric only).
const SERVO_STIFFNESS_EVERY: u64 = 50;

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

impl Boundary {
    /// `"periodic"` or `"walls"`.
    pub fn name(self) -> &'static str {
        match self {
            Boundary::Periodic => "periodic",
            Boundary::Walls { .. } => "walls",
        }
    }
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
    /// Net forces of the last step (absent from files written before they were kept: then
    /// rebuilt from the Gear accelerations by [`Simulation::after_load`]).
    #[serde(default)]
    pub net: NetForces,
}

/// A bound on the heap bytes of a state per disc (persistent columns, the contact list with its
/// Verlet candidates, the net forces), with the slack of grown vectors: what the memory
/// estimates of REV batches count (`tests/invariants.rs` checks prepared packings against it).
pub const STATE_BYTES_PER_DISC: usize = 700;

impl Simulation {
    /// The heap bytes of the state's vectors (their capacities).
    pub fn heap_bytes(&self) -> usize {
        fn v<T>(x: &Vec<T>) -> usize {
            x.capacity() * std::mem::size_of::<T>()
        }
        let p = &self.particles;
        let cols = v(&p.radius) + v(&p.mass) + v(&p.inertia) + v(&p.s) + v(&p.s1) + v(&p.s2) + v(&p.s3);
        let angles = v(&p.th) + v(&p.th1) + v(&p.th2) + v(&p.th3);
        let nl = &self.nlist;
        cols + angles + v(&nl.pairs) + v(&nl.walls) + v(&nl.s_ref) + v(&self.net.force) + v(&self.net.torque)
    }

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
            net: NetForces { force: vec![Vec2::zeros(); n], torque: vec![0.0; n] },
        }
    }

    /// Completes a deserialised state: net forces missing from an older file are rebuilt from
    /// the Gear accelerations (after the corrector, `s̈ = P⁻¹f/m` and `θ̈ = τ/I`, to round-off).
    pub fn after_load(&mut self) {
        let n = self.n();
        if self.net.force.len() != n || self.net.torque.len() != n {
            let (frame, _) = self.frame();
            let p = &self.particles;
            self.net.force = (0..n).map(|i| frame * p.s2[i] * p.mass[i]).collect();
            self.net.torque = (0..n).map(|i| p.th2[i] * p.inertia[i]).collect();
        }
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
            wp.cn = law.cn_wall(m[wp.i as usize]);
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

    /// The contact-stiffness operator of the current network.
    pub fn contact_stiffness(&self, sliding: Sliding) -> crate::math::Tensor4 {
        let (frame, _) = self.frame();
        contact_stiffness(&self.nlist.pairs, &self.particles, &frame, &self.law, self.cell.area(), sliding)
    }

    /// Affine stiffness `M_iJ = ∂σ_iJ/∂F_iJ` of the granular skeleton, the scale of the stress
    /// servo: the diagonal `B_iJiJ` of the contact-stiffness operator (sliding contacts keep
    /// kt). It is the instantaneous response of a periodic cell and the quasi-static one of a
    /// wall box (where the walls' own contact stiffness acts only until the grains rearrange).
    /// A servoed symmetric shear (`Comp::SymShear`) has the stiffness of its mode,
    /// `(B_1212 + B_1221 + B_2121 + B_2112)/2`, on both of its components.
    pub fn servo_stiffness(&self) -> [f64; 4] {
        use crate::math::idx4;
        let b = self.contact_stiffness(Sliding::KeepKt);
        let d = |i: usize, j: usize| b[idx4(i, j, i, j)];
        let mut m = [d(0, 0), d(0, 1), d(1, 0), d(1, 1)];
        if matches!(self.control.comps[1], super::cell::Comp::SymShear(_)) {
            let s = 0.5 * (b[idx4(0, 1, 0, 1)] + b[idx4(0, 1, 1, 0)] + b[idx4(1, 0, 1, 0)] + b[idx4(1, 0, 0, 1)]);
            m[1] = s;
            m[2] = s;
        }
        m
    }

    /// The servo's stiffness and, in a wall box, its response time: the crossing time of a
    /// compression wave over the box, W/sqrt(M/ρ_b) (W the larger width, ρ_b the mass per area).
    fn refresh_servo(&mut self) {
        let m = self.servo_stiffness();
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

    /// Installs a cell control (with a fresh servo stiffness when it servos a stress) and sets
    /// `Ḟ` from it for the next step.
    pub fn set_control(&mut self, c: Control) {
        self.control = c;
        if self.control.has_stress_control() {
            self.refresh_servo();
        }
        self.refresh_rates();
    }

    /// Re-evaluates `Ḟ` from the current control and stress (after changing the control's
    /// rate); the servo's stiffness is kept.
    pub fn refresh_rates(&mut self) {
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

    /// Renumbers the discs along a Z-order (Morton) curve of their positions in the box, so that
    /// discs close in space are close in memory: the contact loop's reads and writes then hit
    /// the cache (at N = 40 000 the unsorted columns far exceed it). Contacts and their springs
    /// are kept; the physics is unchanged (only the order of the force sums, to round-off).
    pub fn sort_spatially(&mut self) {
        let n = self.n();
        let (frame, _) = self.frame();
        let to_u = match self.cell.h().try_inverse() {
            Some(hinv) => hinv * frame,
            None => return,
        };
        let key = |s: &Vec2| {
            let u = to_u * s;
            let q = |x: f64| ((x - x.floor()) * 65536.0).min(65535.0) as u32;
            morton(q(u.x)) | (morton(q(u.y)) << 1)
        };
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&k| (key(&self.particles.s[k]), k));
        let mut new_index = vec![0u32; n];
        for (new, &old) in order.iter().enumerate() {
            new_index[old] = new as u32;
        }
        self.particles.permute(&order);
        self.net.permute(&order);
        self.nlist.renumber(&new_index);
    }

    /// Lees–Edwards-style remap of a periodic cell skewed past [`REDUCED_SKEW`](super::cell::REDUCED_SKEW): the lattice
    /// basis `H` is replaced by its Lagrange–Gauss reduced one `H·M` (`M` integer, det +1,
    /// [`lattice_reduction`]) through `h0 ← h0·M`, so `F` (the macro deformation) is untouched.
    /// Lattice-unit state follows so that nothing physical changes: `s, ṡ, s̈, s⃛ ← M⁻¹·(…)`,
    /// images `k ← M⁻¹k` (a self-image pair (i, i, k) keeps the search's sign, `(k_y, k_x) > 0`,
    /// by flipping to −k: the same contact seen from its other end, same `fn` and `ft`), and
    /// the list's reference `s_ref ← M⁻¹s_ref`, `h_ref ← h_ref·M`. Hence `x = H s`, `v = Ḣ s + H ṡ`
    /// and every branch `H(s_j + k − s_i)` are unchanged (to round-off). The list is marked
    /// stale: the next rebuild wraps s by whole periods and carries the springs by key. Returns
    /// whether it remapped (never in a wall box, nor for a reduced, degenerate or non-finite cell,
    /// nor if an image would leave `i32`).
    pub fn reduce_lattice(&mut self) -> bool {
        if self.boundary != Boundary::Periodic {
            return false;
        }
        let Some(m) = lattice_reduction(&self.cell.h()) else { return false };
        let minv = m.inverse();
        let kmax = self.nlist.pairs.iter().map(|p| p.image[0].unsigned_abs().max(p.image[1].unsigned_abs())).max();
        if i64::from(kmax.unwrap_or(0)) * minv.norm_inf() > i64::from(i32::MAX) {
            return false;
        }
        self.cell.change_basis(&m);
        let (mf, minvf) = (m.to_mat(), minv.to_mat());
        let p = &mut self.particles;
        for col in [&mut p.s, &mut p.s1, &mut p.s2, &mut p.s3, &mut self.nlist.s_ref] {
            for v in col.iter_mut() {
                *v = minvf * *v;
            }
        }
        for pr in self.nlist.pairs.iter_mut() {
            let [kx, ky] = minv.apply([i64::from(pr.image[0]), i64::from(pr.image[1])]);
            // In range by the bound above.
            let (kx, ky) = (kx as i32, ky as i32);
            pr.image = if pr.i == pr.j && (ky, kx) <= (0, 0) { [-kx, -ky] } else { [kx, ky] };
        }
        self.nlist.h_ref *= mf;
        self.nlist.box_ref *= mf;
        self.nlist.stale = true;
        true
    }

    /// Forces the neighbour list to be rebuilt at the next step.
    pub fn invalidate_neighbours(&mut self) {
        self.nlist.stale = true;
    }

    /// One time step: predict → neighbours (only past the skin) → contact (and wall) forces →
    /// correct → cell control. `alpha_new` is the path parameter at the end of the step.
    pub fn step_to(&mut self, ws: &mut Workspace, alpha_new: f64) -> Result<()> {
        self.run(ws, 1, |_, _| alpha_new)
    }

    /// One time step along the current control, α advanced by `α̇·dt`.
    pub fn step(&mut self, ws: &mut Workspace) -> Result<()> {
        let a = self.next_alpha();
        self.step_to(ws, a)
    }

    /// The path parameter at the end of a [`Self::step`]: `α + α̇·dt`.
    fn next_alpha(&self) -> f64 {
        self.control.alpha + self.control.alpha_rate * self.dt
    }

    /// `n` calls of [`Self::step`], bit for bit, faster (see [`Self::steps_to`]).
    pub fn steps(&mut self, ws: &mut Workspace, n: u64) -> Result<()> {
        self.run(ws, n, |sim, _| sim.next_alpha())
    }

    /// `n` calls of [`Self::step_to`], the k-th to `alpha_at(k)` (k = 1..=n), bit for bit. Between
    /// two steps nothing reads the discs, so each step's corrector and the next one's predictor
    /// share one pass over them (`gear::correct_predict`): the Gear columns are read and
    /// written once a step instead of twice, which is what a sample beyond the L2 cache pays
    /// for. Only the last step ends corrected and observable; on an error the state is that of
    /// a failed step, as with `step_to`.
    pub fn steps_to(&mut self, ws: &mut Workspace, n: u64, alpha_at: impl Fn(u64) -> f64) -> Result<()> {
        self.run(ws, n, |_, k| alpha_at(k))
    }

    fn run(&mut self, ws: &mut Workspace, n: u64, alpha_at: impl Fn(&Self, u64) -> f64) -> Result<()> {
        if n == 0 {
            return Ok(());
        }
        ws.fit(self.n());
        let mut clock = Clock::start(ws.timers.is_some());
        let a = alpha_at(self, 1);
        self.predict(ws, a);
        clock.lap(&mut ws.timers, |t| &mut t.predict);
        for k in 1..=n {
            self.update_neighbours(ws)?;
            clock.lap(&mut ws.timers, |t| &mut t.neighbours);
            self.forces(ws);
            clock.lap(&mut ws.timers, |t| &mut t.forces);
            // The servo's stiffness is read off the corrected state: no fusion on those steps.
            if k == n || self.servo_due() {
                self.correct()?;
                clock.lap(&mut ws.timers, |t| &mut t.correct);
                self.control_stage();
                clock.lap(&mut ws.timers, |t| &mut t.control);
                if k < n {
                    let a = alpha_at(self, k + 1);
                    self.predict(ws, a);
                    clock.lap(&mut ws.timers, |t| &mut t.predict);
                }
            } else {
                self.correct_and_predict(ws, |sim| alpha_at(sim, k + 1))?;
                clock.lap(&mut ws.timers, |t| &mut t.correct);
            }
        }
        Ok(())
    }

    /// [`Self::correct`], [`Self::control_stage`] and [`Self::predict`] of the next step (to
    /// `alpha_next`, read after the control stage as `step` reads it), with the two Gear passes
    /// in one.
    fn correct_and_predict(&mut self, ws: &mut Workspace, alpha_next: impl Fn(&Self) -> f64) -> Result<()> {
        let (frame, _) = self.frame();
        let finv = self.frame_inverse(&frame)?;
        self.control_stage();
        let a = alpha_next(self);
        self.control.advance(&mut self.cell, self.dt, a);
        let (next, next_dot) = self.frame();
        let correct = gear::Corrector { finv, net: &self.net, dt: self.dt, s_ref: &self.nlist.s_ref };
        let predict = gear::Predictor { dt: self.dt, frame: next, frame_dot: next_dot };
        let h = gear::Handover { correct, predict };
        (self.max_ds2, ws.rmax) = gear::correct_predict(&mut self.particles, &h, &mut ws.kin);
        // The step that failed is the one just corrected.
        self.check_finite(self.step - 1)
    }

    /// Predict: the control law for the cell, then Gear for the discs with their lab
    /// kinematics in the predicted frame.
    fn predict(&mut self, ws: &mut Workspace, alpha_new: f64) {
        self.control.advance(&mut self.cell, self.dt, alpha_new);
        let (frame, frame_dot) = self.frame();
        ws.rmax = gear::predict(&mut self.particles, self.dt, &frame, &frame_dot, &mut ws.kin);
    }

    /// Rebuilds the neighbour list at the present configuration when the Verlet bound says it
    /// may be stale (a loaded state, say), without the lattice reduction a step may do: what
    /// the elastic prediction needs to see every pair that could touch. Returns whether it did.
    pub fn refresh_neighbours(&mut self, ws: &mut Workspace) -> Result<bool> {
        let (frame, _) = self.frame();
        let h = self.cell.h();
        if !self.nlist.needs_rebuild(&frame, &h, self.max_ds2, self.particles.max_radius()) {
            return Ok(false);
        }
        self.rebuild_neighbours(&frame, &h, ws)?;
        Ok(true)
    }

    /// Rebuilds the neighbour list when the Verlet bound says it may be stale.
    fn update_neighbours(&mut self, ws: &mut Workspace) -> Result<()> {
        let (mut frame, _) = self.frame();
        let mut h = self.cell.h();
        if !self.nlist.needs_rebuild(&frame, &h, self.max_ds2, ws.rmax) {
            return Ok(());
        }
        // A rebuild is due: the moment to trade a skewed periodic basis for the reduced one.
        if self.reduce_lattice() {
            (frame, h) = (self.frame().0, self.cell.h());
        }
        self.rebuild_neighbours(&frame, &h, ws)?;
        // The rebuild wrapped s by whole periods: the predictor's lab positions follow.
        let (frame, frame_dot) = self.frame();
        lab_kinematics(&self.particles, &frame, &frame_dot, ws);
        Ok(())
    }

    /// The neighbour list rebuilt at `frame` and the box `h`; the Verlet displacement reset.
    fn rebuild_neighbours(&mut self, frame: &Mat2, h: &Mat2, ws: &mut Workspace) -> Result<()> {
        let (p, law, bins) = (&mut self.particles, &self.law, &mut ws.bins);
        match self.boundary {
            Boundary::Periodic => self.nlist.rebuild::<true>(p, frame, h, law, bins),
            Boundary::Walls { .. } => self.nlist.rebuild::<false>(p, frame, h, law, bins),
        }
        .map_err(|e| e.at_step(self.step))?;
        self.max_ds2 = 0.0;
        Ok(())
    }

    /// Contact and wall forces at the predicted state, the Love stress and the wall stress.
    /// Static dispatch, once per step: what a scene leaves off costs nothing in the loops.
    fn forces(&mut self, ws: &mut Workspace) {
        let (h, hdot) = (self.cell.h(), self.cell.hdot());
        let cx = ForceContext { law: &self.law, p: &self.particles, h, hdot, dt: self.dt, ws };
        let (pairs, net) = (&mut self.nlist.pairs, &mut self.net);
        let area = h.determinant().abs();
        match self.boundary {
            Boundary::Periodic => {
                self.stress = contact_sum::<true>(&cx, pairs, net) / area;
            }
            Boundary::Walls { mu } => {
                let sum = contact_sum::<false>(&cx, pairs, net);
                let walls = &mut self.nlist.walls;
                let (love, bnd) = if cx.law.clip_tension {
                    wall_forces::<true>(&cx, mu, walls, net)
                } else {
                    wall_forces::<false>(&cx, mu, walls, net)
                };
                self.stress = (sum + love) / area;
                self.wall_stress = bnd / area;
            }
        }
    }

    /// Correct: accelerations from the net forces, the Gear corrector, and the chokepoint
    /// check for non-finite values.
    fn correct(&mut self) -> Result<()> {
        let (frame, _) = self.frame();
        let finv = self.frame_inverse(&frame)?;
        self.max_ds2 = gear::correct(&mut self.particles, &finv, &self.net, self.dt, &self.nlist.s_ref);
        self.check_finite(self.step)
    }

    /// `P⁻¹` of the frame the corrector maps forces with.
    fn frame_inverse(&self, frame: &Mat2) -> Result<Mat2> {
        frame.try_inverse().ok_or_else(|| Error::NonFinite(format!("singular cell at step {} (det H = 0)", self.step)))
    }

    /// The corrector's chokepoint: an error naming `step` and the first disc whose position is
    /// not finite, if the corrector found the state not finite (`max_ds2` NaN).
    fn check_finite(&self, step: u64) -> Result<()> {
        if !self.max_ds2.is_finite() {
            let bad = self.particles.s.iter().position(|s| !(s.x.is_finite() && s.y.is_finite())).unwrap_or(0);
            return Err(Error::NonFinite(format!(
                "at step {step} (disc {bad}); the time step may be too large for the damping"
            )));
        }
        Ok(())
    }

    /// Whether the servo's stiffness is refreshed at the end of this step ([`Self::control_stage`]).
    fn servo_due(&self) -> bool {
        self.control.has_stress_control()
            && (self.step.is_multiple_of(SERVO_STIFFNESS_EVERY) || self.control.stiffness == [0.0; 4])
    }

    /// Cell control for the next step: the servo's stiffness and response time (every
    /// `SERVO_STIFFNESS_EVERY` steps, or while the network has none) and `Ḟ`; the clock
    /// advances.
    fn control_stage(&mut self) {
        if self.servo_due() {
            self.refresh_servo();
        }
        self.refresh_rates();
        self.time += self.dt;
        self.step += 1;
    }

    /// Memory of the state in bytes (the struct and its heap columns, by capacity): what one
    /// committed REV costs a batch of Gauss points.
    pub fn memory_bytes(&self) -> usize {
        fn v<T>(x: &[T], cap: usize) -> usize {
            cap.max(x.len()) * std::mem::size_of::<T>()
        }
        let p = &self.particles;
        let cols = [&p.radius, &p.mass, &p.inertia, &p.th, &p.th1, &p.th2, &p.th3];
        let scalars: usize = cols.iter().map(|c| v(c, c.capacity())).sum();
        let vectors: usize =
            [&p.s, &p.s1, &p.s2, &p.s3, &self.nlist.s_ref, &self.net.force].iter().map(|c| v(c, c.capacity())).sum();
        std::mem::size_of::<Self>()
            + scalars
            + vectors
            + v(&self.net.torque, self.net.torque.capacity())
            + v(&self.nlist.pairs, self.nlist.pairs.capacity())
            + v(&self.nlist.walls, self.nlist.walls.capacity())
    }

    /// Number of pairs currently touching.
    pub fn n_contacts(&self) -> usize {
        self.nlist.pairs.iter().filter(|p| p.fnorm > 0.0).count()
    }
}

/// [`contact_forces`] with the law's options as constants (static dispatch, once per step).
pub(crate) fn contact_sum<const PERIODIC: bool>(
    cx: &ForceContext<'_>,
    pairs: &mut [super::neighbours::Pair],
    net: &mut NetForces,
) -> Mat2 {
    use super::contact::TorqueArm::{ContactPoint, Radius};
    match (cx.law.clip_tension, cx.law.torque_arm) {
        (true, Radius) => contact_forces::<true, PERIODIC, false>(cx, pairs, net),
        (true, ContactPoint) => contact_forces::<true, PERIODIC, true>(cx, pairs, net),
        (false, Radius) => contact_forces::<false, PERIODIC, false>(cx, pairs, net),
        (false, ContactPoint) => contact_forces::<false, PERIODIC, true>(cx, pairs, net),
    }
}

/// Stage clock of a step: reads the time only when timers are on.
struct Clock(Option<Instant>);

impl Clock {
    #[inline]
    fn start(on: bool) -> Self {
        Clock(on.then(Instant::now))
    }
    #[inline]
    fn lap(&mut self, timers: &mut Option<StageTimers>, slot: impl Fn(&mut StageTimers) -> &mut f64) {
        if let (Some(t0), Some(t)) = (self.0.as_mut(), timers.as_mut()) {
            let now = Instant::now();
            *slot(t) += (now - *t0).as_secs_f64();
            *t0 = now;
        }
    }
}

/// The bits of a 16-bit integer spread to the even bits of a 32-bit one (for Morton keys).
fn morton(x: u32) -> u32 {
    let mut x = x & 0xffff;
    x = (x | (x << 8)) & 0x00ff_00ff;
    x = (x | (x << 4)) & 0x0f0f_0f0f;
    x = (x | (x << 2)) & 0x3333_3333;
    (x | (x << 1)) & 0x5555_5555
}
