//! Periodic cell (or wall box) `H = F·h0` and its control, per component of `F`: either the
//! imposed path `F(α) = F_start + α·G0` or `F_start·diag(λ, 1/λ)` (strain control), or a stress
//! servo on `σ_iJ` (stress control).

use crate::math::Mat2;
use serde::{Deserialize, Serialize};

/// The cell: reference matrix `h0` (columns are the lattice vectors at F = I; a periodic cell's
/// remap to a less skewed basis changes it to `h0·M`, see [`lattice_reduction`]), the
/// deformation gradient `F` and its rate `Ḟ`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Cell {
    pub h0: Mat2,
    pub f: Mat2,
    pub fdot: Mat2,
}

impl Cell {
    pub fn new(h0: Mat2) -> Self {
        Cell { h0, f: Mat2::identity(), fdot: Mat2::zeros() }
    }
    /// Current cell matrix `H = F·h0`.
    #[inline]
    pub fn h(&self) -> Mat2 {
        self.f * self.h0
    }
    /// Its rate `Ḣ = Ḟ·h0`.
    #[inline]
    pub fn hdot(&self) -> Mat2 {
        self.fdot * self.h0
    }
    /// Current area `S = |det H|`.
    pub fn area(&self) -> f64 {
        self.h().determinant().abs()
    }
    /// Make the current configuration the reference: `h0 ← H`, `F ← I`, `Ḟ ← 0`.
    pub fn rebase(&mut self) {
        self.h0 = self.h();
        self.f = Mat2::identity();
        self.fdot = Mat2::zeros();
    }
    /// Changes the lattice basis, `h0 ← h0·M` (so `H ← H·M`, `Ḣ ← Ḣ·M`), with `F` and `Ḟ`
    /// untouched: the macro deformation is the same, only the choice of lattice vectors changes.
    pub fn change_basis(&mut self, m: &Unimodular) {
        self.h0 *= m.to_mat();
    }
}

/// Skew past which a periodic cell's basis is replaced by its Lagrange–Gauss reduced one:
/// the basis `[a1 a2]` is reduced when `|a1·a2| ≤ REDUCED_SKEW·min(|a1|², |a2|²)`.
pub const REDUCED_SKEW: f64 = 0.5;

/// An integer 2×2 matrix of determinant +1 (a change of lattice basis), `m[row][col]`; as
/// [`lattice_reduction`] builds it (products of shears), which [`Unimodular::inverse`] relies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Unimodular(pub [[i64; 2]; 2]);

impl Unimodular {
    pub const IDENTITY: Unimodular = Unimodular([[1, 0], [0, 1]]);
    /// As a real matrix.
    pub fn to_mat(&self) -> Mat2 {
        let m = &self.0;
        Mat2::new(m[0][0] as f64, m[0][1] as f64, m[1][0] as f64, m[1][1] as f64)
    }
    /// The inverse `M⁻¹ = [[m22, −m12], [−m21, m11]]` (det M = 1), itself integer.
    pub fn inverse(&self) -> Unimodular {
        let m = &self.0;
        Unimodular([[m[1][1], -m[0][1]], [-m[1][0], m[0][0]]])
    }
    /// Largest row sum `‖M‖∞ = max_i Σ_j |m_ij|`: `|M k|∞ ≤ ‖M‖∞·|k|∞`.
    pub fn norm_inf(&self) -> i64 {
        let m = &self.0;
        (m[0][0].abs() + m[0][1].abs()).max(m[1][0].abs() + m[1][1].abs())
    }
    /// `M·k` for an integer vector (the caller bounds it with [`Unimodular::norm_inf`]).
    pub fn apply(&self, k: [i64; 2]) -> [i64; 2] {
        let m = &self.0;
        [m[0][0] * k[0] + m[0][1] * k[1], m[1][0] * k[0] + m[1][1] * k[1]]
    }
}

/// Whether the basis `h = [a1 a2]` is Lagrange–Gauss reduced:
/// `|a1·a2| ≤ REDUCED_SKEW·min(|a1|², |a2|²)` (then a1, a2 are the two shortest independent
/// lattice vectors, and the perpendicular widths `|det h|/|a_k|` the largest any basis has).
pub fn is_reduced(h: &Mat2) -> bool {
    let (a1, a2) = (h.column(0), h.column(1));
    a1.dot(&a2).abs() <= REDUCED_SKEW * a1.norm_squared().min(a2.norm_squared())
}

/// The change of basis `M` (integer, det +1) that makes `h·M` Lagrange–Gauss reduced, by
/// Gauss's algorithm without swaps (so each column stays near its direction): while
/// `|a1·a2| > ½·|a_s|²` with `a_s` the shorter column, the longer one `a_l ← a_l − q·a_s`,
/// `q = round(a1·a2/|a_s|²)`. Each pass shortens `a_l`, so it ends. `None` when `h` is reduced
/// already, not finite, or degenerate (the caller keeps its basis).
pub fn lattice_reduction(h: &Mat2) -> Option<Unimodular> {
    if !h.iter().all(|v| v.is_finite()) || h.determinant() == 0.0 || is_reduced(h) {
        return None;
    }
    let (mut a1, mut a2) = (h.column(0).into_owned(), h.column(1).into_owned());
    let mut m = Unimodular::IDENTITY.0;
    for _ in 0..200 {
        let (d, n1, n2) = (a1.dot(&a2), a1.norm_squared(), a2.norm_squared());
        if d.abs() <= REDUCED_SKEW * n1.min(n2) {
            return (m != Unimodular::IDENTITY.0).then_some(Unimodular(m));
        }
        // Shorter column s, longer column l: a_l ← a_l − q·a_s, column l of M likewise.
        let (s, l, ns) = if n1 <= n2 { (0, 1, n1) } else { (1, 0, n2) };
        let q = (d / ns).round();
        if !(q.abs() >= 1.0 && q.abs() < 1e9) {
            return None;
        }
        let qi = q as i64;
        if l == 1 {
            a2 -= a1 * q;
        } else {
            a1 -= a2 * q;
        }
        for row in &mut m {
            row[l] -= qi * row[s];
        }
        if m.iter().flatten().any(|v| v.abs() > 1 << 30) {
            return None;
        }
    }
    None
}

/// How one component of `F` is driven.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Comp {
    /// `F_iJ = F_start,iJ + α·G0_iJ`.
    Strain,
    /// PI servo: `Ḟ_iJ = clamp(β·(e + I)/(M_iJ·dt), ±ε̇_max)` with `e = σ*_iJ − σ_iJ` and
    /// `I ← I + (β/10)·e` each step; in a wall box at rest β is capped by 3·dt/t_wave.
    Stress(f64),
    /// On F12 and F21 together (F12 = F21: a pure shear of the cell, no rotation): the same PI
    /// servo on the mean shear stress `τ = (σ12 + σ21)/2`, with the stiffness of that mode,
    /// `M_s = (B_1212 + B_1221 + B_2121 + B_2112)/2`. Preparation takes τ to 0 with it.
    SymShear(f64),
}

impl Comp {
    /// Whether the component follows a stress servo (not the strain path).
    #[inline]
    pub fn is_stress(&self) -> bool {
        matches!(self, Comp::Stress(_) | Comp::SymShear(_))
    }
    /// The servo's stress error `σ* − σ` for component `c` of the flattening.
    #[inline]
    pub fn stress_error(&self, c: usize, sigma: &Mat2) -> Option<f64> {
        match *self {
            Comp::Strain => None,
            Comp::Stress(t) => Some(t - sigma[(c / 2, c % 2)]),
            Comp::SymShear(t) => Some(t - 0.5 * (sigma[(0, 1)] + sigma[(1, 0)])),
        }
    }
}

/// Shape of the strain-controlled path.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PathKind {
    /// `F(α) = F_start + α·G0` (the paper's; J = 1 − 0.04α² for G0 = diag(0.2, −0.2)).
    #[default]
    Linear,
    /// `F(α) = F_start·diag(λ, 1/λ)` with `λ = 1 + α·G0_11`: truly constant area.
    ConstantArea,
}

/// Cell control along a path; `comps` in the flattening `[11, 12, 21, 22]`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Control {
    pub f_start: Mat2,
    pub g0: Mat2,
    #[serde(default)]
    pub kind: PathKind,
    pub comps: [Comp; 4],
    /// Path parameter α and its rate α̇.
    pub alpha: f64,
    pub alpha_rate: f64,
    /// Servo gain β: the fraction of the stress error the servo corrects per time step at the
    /// affine stiffness M (β < 1 is stable because the relaxed stiffness is below M).
    pub gain: f64,
    /// Servo rate cap ε̇_max (1/time).
    pub max_rate: f64,
    /// Affine stiffness `M_iJ = ∂σ_iJ/∂F_iJ`, refreshed by the simulation.
    #[serde(default)]
    pub stiffness: [f64; 4],
    /// Halvings of the gain per component, and the run of consecutive steps whose rate sat at
    /// the cap with the sign of the step before flipped (see [`CHATTER_STEPS`]).
    #[serde(default)]
    pub backoff: [u32; 4],
    #[serde(default)]
    pub chatter: [u32; 4],
    /// Integral of the stress error (PI servo), per component.
    #[serde(default)]
    pub integral: [f64; 4],
    /// Shortest response time of the servo: a wall box answers a wall's move only after a
    /// wave has crossed it, so its servo must not act faster than that (0 in periodic cells,
    /// where the affine motion reaches every contact at once).
    #[serde(default)]
    pub response_time: f64,
}

/// In a wall box at rest the servo corrects at most this many times its error per wave crossing.
pub const WAVE_GAIN: f64 = 3.0;

/// A servo whose rate sits at its cap with its sign flipped every step for this many steps
/// is chattering (bang-bang: the stress jumps between two values and never settles) and its
/// gain is halved, for good. Seen where the dashpots' instant answer to a rate, V·Ḟ, is large
/// against the elastic one, M·Ḟ·dt (heavy damping, wide polydispersity: N = 100 at
/// Rmax/Rmin = 9 or 10 never prepared, the rate flipping ±ε̇_max every step); a servo that
/// tracks its target never meets the condition, so its results are unchanged.
pub const CHATTER_STEPS: u32 = 20;

/// Integral gain of the servo relative to its proportional gain β.
pub const SERVO_INTEGRAL_RATIO: f64 = 0.1;

impl Control {
    /// A control that holds the cell fixed.
    pub fn hold(f: Mat2) -> Self {
        Control {
            f_start: f,
            g0: Mat2::zeros(),
            kind: PathKind::Linear,
            comps: [Comp::Strain; 4],
            alpha: 0.0,
            alpha_rate: 0.0,
            gain: 0.0,
            max_rate: 0.0,
            stiffness: [0.0; 4],
            backoff: [0; 4],
            chatter: [0; 4],
            integral: [0.0; 4],
            response_time: 0.0,
        }
    }
    /// Strain control along `F_start + α·G0` (or the constant-area path) at rate α̇.
    pub fn along(mut self, g0: Mat2, kind: PathKind, alpha_rate: f64) -> Self {
        self.g0 = g0;
        self.kind = kind;
        self.alpha_rate = alpha_rate;
        self
    }
    /// How each component of F is driven, and the servo's gain β and rate cap.
    pub fn with_comps(mut self, comps: [Comp; 4], gain: f64, max_rate: f64) -> Self {
        self.comps = comps;
        self.gain = gain;
        self.max_rate = max_rate;
        self
    }
    /// `g` with its stress-controlled components set to zero: the part of a rate or an
    /// increment that the strain control imposes.
    pub fn strain_part(comps: &[Comp; 4], g: &Mat2) -> Mat2 {
        let mut g = *g;
        for (c, comp) in comps.iter().enumerate() {
            if comp.is_stress() {
                g[(c / 2, c % 2)] = 0.0;
            }
        }
        g
    }
    pub fn has_stress_control(&self) -> bool {
        self.comps.iter().any(Comp::is_stress)
    }
    /// The imposed path at `alpha`: `(F, dF/dα)`.
    #[inline]
    pub fn path(&self, alpha: f64) -> (Mat2, Mat2) {
        match self.kind {
            PathKind::Linear => (self.f_start + self.g0 * alpha, self.g0),
            PathKind::ConstantArea => {
                let g = self.g0[(0, 0)];
                let l = 1.0 + alpha * g;
                (self.f_start * Mat2::new(l, 0.0, 0.0, 1.0 / l), self.f_start * Mat2::new(g, 0.0, 0.0, -g / (l * l)))
            }
        }
    }

    /// Sets `Ḟ` for the coming step of `dt` from the last measured stress `sigma`, and advances
    /// the servo's integral (not while the rate is at its cap: no wind-up).
    pub fn rates(&mut self, cell: &mut Cell, sigma: &Mat2, dt: f64) {
        let (_, dfda) = self.path(self.alpha);
        // Effective gain: β; a wall box at rest (no strain-controlled motion) is given at most
        // WAVE_GAIN corrections per wave crossing, or its servo and its elastic modes feed each
        // other (a 3025-disc box never settles at β = 0.01). Under loading, sliding damps
        // those modes and the full β tracks the target (measured: docs/model.md, "Cell control").
        let at_rest = self.alpha_rate == 0.0;
        let gain = if at_rest && self.response_time > 0.0 {
            self.gain.min(WAVE_GAIN * dt / self.response_time)
        } else {
            self.gain
        };
        for c in 0..4 {
            let (i, j) = (c / 2, c % 2);
            cell.fdot[(i, j)] = match self.comps[c].stress_error(c, sigma) {
                None => self.alpha_rate * dfda[(i, j)],
                Some(err) => {
                    let last = cell.fdot[(i, j)];
                    let r = self.servo_rate(c, err, gain * 0.5f64.powi(self.backoff[c].min(60) as i32), dt);
                    self.watch_chatter(c, last, r);
                    r
                }
            };
        }
    }

    /// Counts the steps of component `c` at its rate cap with the sign flipped from `last`, and
    /// halves its gain after [`CHATTER_STEPS`] of them in a row.
    #[inline]
    fn watch_chatter(&mut self, c: usize, last: f64, r: f64) {
        if r.abs() >= self.max_rate && r * last < 0.0 {
            self.chatter[c] += 1;
            if self.chatter[c] >= CHATTER_STEPS {
                self.chatter[c] = 0;
                self.backoff[c] += 1;
                // The integral was built at the old gain.
                self.integral[c] *= 0.5;
            }
        } else {
            self.chatter[c] = 0;
        }
    }

    /// The PI servo's rate for component `c` at stress error `err`, and its integral advanced.
    #[inline]
    fn servo_rate(&mut self, c: usize, err: f64, gain: f64, dt: f64) -> f64 {
        let m = self.stiffness[c];
        if m > 0.0 {
            let r = gain * (err + self.integral[c]) / (m * dt);
            if r.abs() < self.max_rate {
                // Anti-wind-up: the integral alone never asks for more than the cap.
                let lim = self.max_rate * m * dt / gain;
                self.integral[c] = (self.integral[c] + SERVO_INTEGRAL_RATIO * gain * err).clamp(-lim, lim);
            }
            r.clamp(-self.max_rate, self.max_rate)
        } else {
            // No stiffness (a gas): move at the cap towards the target.
            self.integral[c] = 0.0;
            if err != 0.0 {
                self.max_rate * err.signum()
            } else {
                0.0
            }
        }
    }
    /// Advances `α` and `F` by one step of `dt`. Strain components are set exactly from α
    /// (no drift), stress components are integrated with the rate from [`Control::rates`].
    /// `alpha_new` is passed in so that a path ends exactly at its last α.
    pub fn advance(&mut self, cell: &mut Cell, dt: f64, alpha_new: f64) {
        self.alpha = alpha_new;
        let (f, _) = self.path(alpha_new);
        for (c, comp) in self.comps.iter().enumerate() {
            let (i, j) = (c / 2, c % 2);
            cell.f[(i, j)] = if comp.is_stress() { cell.f[(i, j)] + cell.fdot[(i, j)] * dt } else { f[(i, j)] };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn simple_shear_reduces_by_whole_periods() {
        let h = Mat2::new(2.0, 3.4 * 2.0, 0.0, 2.0);
        let m = lattice_reduction(&h).unwrap();
        assert_eq!(m.0, [[1, -3], [0, 1]]);
        let r = h * m.to_mat();
        assert!(is_reduced(&r) && (r.determinant() - h.determinant()).abs() < 1e-12);
        assert_eq!(lattice_reduction(&r), None);
        assert_eq!(m.inverse().apply(m.apply([2, -5])), [2, -5]);
    }
    #[test]
    fn skewed_bases_reduce_with_det_one() {
        for (a, b, c, d) in [(1.0, 7.3, 0.2, 1.5), (3.0, 1.0, 5.9, 2.0), (1.0, 1.0, 1e-3, 1.001), (1.0, 0.8, 0.8, 1.0)]
        {
            let h = Mat2::new(a, b, c, d);
            let m = lattice_reduction(&h).unwrap();
            let det = m.0[0][0] * m.0[1][1] - m.0[0][1] * m.0[1][0];
            assert_eq!(det, 1, "{h}");
            assert!(is_reduced(&(h * m.to_mat())), "{h}");
        }
        assert_eq!(lattice_reduction(&Mat2::new(1.0, 2.0, 2.0, 4.0)), None, "degenerate");
        assert_eq!(lattice_reduction(&Mat2::new(f64::NAN, 0.0, 0.0, 1.0)), None);
    }
}
