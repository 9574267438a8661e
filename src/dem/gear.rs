//! Third-order Gear predictor–corrector for second-order equations (Allen & Tildesley,
//! four values r, ṙ, r̈, r⃛), corrector coefficients (1/6, 5/6, 1, 1/3).
//!
//! Predictor: the Taylor series to third order. Corrector, with `Δa = a(r_p) − r̈_p`:
//! `r += c0·Δa·dt²/2`, `ṙ += c1·Δa·dt/2`, `r̈ += c2·Δa`, `r⃛ += 3c3·Δa/dt`.

use super::isa::multiversion;
use super::particles::{NetForces, Particles};
use super::workspace::Kin;
use crate::math::{Mat2, Vec2};

pub const C0: f64 = 1.0 / 6.0;
pub const C1: f64 = 5.0 / 6.0;
pub const C2: f64 = 1.0;
pub const C3: f64 = 1.0 / 3.0;

#[inline(always)]
fn predict1<T>(r: &mut T, r1: &mut T, r2: &mut T, r3: T, dt: f64)
where
    T: Copy + std::ops::Add<Output = T> + std::ops::Mul<f64, Output = T>,
{
    let (h2, h3) = (dt * dt * 0.5, dt * dt * dt / 6.0);
    *r = *r + *r1 * dt + *r2 * h2 + r3 * h3;
    *r1 = *r1 + *r2 * dt + r3 * h2;
    *r2 = *r2 + r3 * dt;
}

multiversion! {
    /// Predictor stage for all discs, fused with the lab kinematics of the predicted state
    /// (`x = P s`, `v = Ṗ s + P ṡ`, `r` and `ω·r` into `kin`): one pass over the columns
    /// instead of two. Returns the largest radius (for the Verlet test, read in the same pass).
    ///
    /// Compiled for each instruction-set level, chosen at run time ([`super::isa`]).
    pub fn predict<>(
        p: &mut Particles, dt: f64, frame: &Mat2, frame_dot: &Mat2, kin: &mut [Kin],
    ) -> f64 => predict_body
}

#[inline(always)]
fn predict_body(p: &mut Particles, dt: f64, frame: &Mat2, frame_dot: &Mat2, kin: &mut [Kin]) -> f64 {
    let n = p.len();
    let (s, s1, s2, s3) = (&mut p.s[..n], &mut p.s1[..n], &mut p.s2[..n], &p.s3[..n]);
    let (th, th1, th2, th3) = (&mut p.th[..n], &mut p.th1[..n], &mut p.th2[..n], &p.th3[..n]);
    let (radius, kin) = (&p.radius[..n], &mut kin[..n]);
    // Rotations first, in a loop of their own: plain f64 columns, packed two discs at a time.
    for i in 0..n {
        predict1(&mut th[i], &mut th1[i], &mut th2[i], th3[i], dt);
    }
    let mut rmax = 0.0f64;
    for i in 0..n {
        predict1(&mut s[i], &mut s1[i], &mut s2[i], s3[i], dt);
        let k = &mut kin[i];
        k.set_motion(frame * s[i], frame_dot * s[i] + frame * s1[i]);
        k.r = radius[i];
        k.wr = th1[i] * radius[i];
        rmax = rmax.max(radius[i]);
    }
    rmax
}

multiversion! {
    /// Corrector stage, fused with the accelerations at the predicted state: the reduced
    /// acceleration `s̈ = P⁻¹f/m` (`finv = P⁻¹`) and `θ̈ = τ/I` from the net forces. Returns the
    /// largest squared reduced displacement from `s_ref` (for the Verlet-skin test), NaN if the
    /// state is not finite.
    ///
    /// Compiled for each instruction-set level, chosen at run time ([`super::isa`]).
    pub fn correct<>(
        p: &mut Particles, finv: &Mat2, net: &NetForces, dt: f64, s_ref: &[Vec2],
    ) -> f64 => correct_body
}

#[inline(always)]
fn correct_body(p: &mut Particles, finv: &Mat2, net: &NetForces, dt: f64, s_ref: &[Vec2]) -> f64 {
    let (k0, k1, k3) = (C0 * dt * dt * 0.5, C1 * dt * 0.5, 3.0 * C3 / dt);
    let n = p.len();
    let (force, torque, s_ref) = (&net.force[..n], &net.torque[..n], &s_ref[..n]);
    let (mass, inertia) = (&p.mass[..n], &p.inertia[..n]);
    let (s, s1, s2, s3) = (&mut p.s[..n], &mut p.s1[..n], &mut p.s2[..n], &mut p.s3[..n]);
    let (th, th1, th2, th3) = (&mut p.th[..n], &mut p.th1[..n], &mut p.th2[..n], &mut p.th3[..n]);
    let mut max_d2 = 0.0f64;
    let mut finite = true;
    for i in 0..n {
        let da = finv * force[i] / mass[i] - s2[i];
        s[i] += da * k0;
        s1[i] += da * k1;
        s2[i] += da * C2;
        s3[i] += da * k3;
        let d2 = (s[i] - s_ref[i]).norm_squared();
        finite &= d2.is_finite();
        max_d2 = max_d2.max(d2);
    }
    // Rotations in a loop of their own: plain f64 columns, packed two discs at a time.
    for i in 0..n {
        let dw = torque[i] / inertia[i] - th2[i];
        th[i] += dw * k0;
        th1[i] += dw * k1;
        th2[i] += dw * C2;
        th3[i] += dw * k3;
        finite &= th1[i].is_finite();
    }
    if finite {
        max_d2
    } else {
        f64::NAN
    }
}

/// Spectral radius of the Gear amplification matrix for `ẍ = −ω²x − 2ζωẋ` at `h = ω·dt`,
/// forces taken at the predicted state as in [`predict`]/[`correct`].
pub fn amplification_radius(h: f64, zeta: f64) -> f64 {
    // Scaled variables r_k = hᵏ/k! x⁽ᵏ⁾ (ω = 1); Δ = A·r_p with a(r_p) scaled by h²/2.
    let p = [[1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 2.0, 3.0], [0.0, 0.0, 1.0, 3.0], [0.0, 0.0, 0.0, 1.0]];
    let c = [C0, C1, C2, C3];
    let a = [-h * h * 0.5, -zeta * h, -1.0, 0.0];
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            let mut v = 0.0;
            for k in 0..4 {
                let e = if i == k { 1.0 } else { 0.0 } + c[i] * a[k];
                v += e * p[k][j];
            }
            m[i][j] = v;
        }
    }
    nalgebra::Matrix4::from_fn(|i, j| m[i][j]).complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
}

/// Largest `h = ω·dt` for which the Gear scheme is stable on a damped oscillator of ratio ζ
/// (bisection on [`amplification_radius`] ≤ 1). ζ = 0 gives √2.
pub fn stability_limit(zeta: f64) -> f64 {
    let stable = |h: f64| amplification_radius(h, zeta) <= 1.0 + 1e-9;
    // The stable set is [0, h*]: scan up for the first unstable h, then bisect.
    let mut lo = 0.0;
    let mut hi = 0.01;
    while stable(hi) && hi < 4.0 {
        lo = hi;
        hi += 0.01;
    }
    for _ in 0..50 {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid
        } else {
            hi = mid
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn undamped_limit_is_sqrt2() {
        assert!((stability_limit(0.0) - 2f64.sqrt()).abs() < 2e-3, "{}", stability_limit(0.0));
    }
    #[test]
    fn damping_shrinks_the_stable_step() {
        let a = stability_limit(0.1);
        let b = stability_limit(0.7);
        assert!(b < a && b > 0.3 && b < 0.4, "{a} {b}");
    }
}
