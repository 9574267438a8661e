//! The material-point interface shared by FE² and the dolfinx bridge, its analytic laws (for
//! verification), and the acoustic tensor.
//!
//! Newton protocol (DESIGN.md §3, lesson 4): each `evaluate(F_trial)` re-applies the whole
//! increment from the *committed* state; `commit` accepts the last trial when the macro step
//! converges, `rollback` discards it.

use crate::error::Result;
use crate::math::{idx4, Mat2, Tensor4, Vec2};

/// A constitutive point: `P(F)` (first Piola–Kirchhoff) and `B_iJkL = ∂P_iJ/∂F_kL`.
pub trait Material: Send + Sync {
    /// Stress and tangent at the trial deformation gradient, from the committed history.
    fn evaluate(&mut self, f: &Mat2) -> Result<(Mat2, Tensor4)>;
    /// Accepts the last trial state as the new history.
    fn commit(&mut self);
    /// Discards the last trial state.
    fn rollback(&mut self);
}

/// Compressible neo-Hookean law, `W = μ/2 (tr C − 2) − μ ln J + λ/2 (ln J)²`:
/// `P = μ(F − F⁻ᵀ) + λ ln J F⁻ᵀ`,
/// `B_iJkL = μ δ_ik δ_JL + (μ − λ ln J) F⁻¹_Li F⁻¹_Jk + λ F⁻¹_Ji F⁻¹_Lk`.
#[derive(Clone, Copy, Debug)]
pub struct NeoHookean {
    pub lambda: f64,
    pub mu: f64,
}

impl NeoHookean {
    pub fn stress(&self, f: &Mat2) -> Mat2 {
        let j = f.determinant();
        let fit = f.try_inverse().unwrap_or_else(Mat2::zeros).transpose();
        (f - fit) * self.mu + fit * (self.lambda * j.ln())
    }
    pub fn tangent(&self, f: &Mat2) -> Tensor4 {
        let j = f.determinant();
        let fi = f.try_inverse().unwrap_or_else(Mat2::zeros);
        let mut b = [0.0; 16];
        let d = |a: usize, c: usize| if a == c { 1.0 } else { 0.0 };
        for i in 0..2 {
            for jj in 0..2 {
                for k in 0..2 {
                    for l in 0..2 {
                        b[idx4(i, jj, k, l)] = self.mu * d(i, k) * d(jj, l)
                            + (self.mu - self.lambda * j.ln()) * fi[(l, i)] * fi[(jj, k)]
                            + self.lambda * fi[(jj, i)] * fi[(l, k)];
                    }
                }
            }
        }
        b
    }
}

impl Material for NeoHookean {
    fn evaluate(&mut self, f: &Mat2) -> Result<(Mat2, Tensor4)> {
        if !(f.determinant() > 0.0) {
            return Err(crate::Error::Runtime(format!("neo-Hookean: det F = {} ≤ 0", f.determinant())));
        }
        Ok((self.stress(f), self.tangent(f)))
    }
    fn commit(&mut self) {}
    fn rollback(&mut self) {}
}

/// Acoustic tensor `Q_ik(N) = B_iJkL N_J N_L`.
pub fn acoustic_tensor(b: &Tensor4, n: Vec2) -> Mat2 {
    let mut q = Mat2::zeros();
    for i in 0..2 {
        for k in 0..2 {
            let mut v = 0.0;
            for jj in 0..2 {
                for l in 0..2 {
                    v += b[idx4(i, jj, k, l)] * n[jj] * n[l];
                }
            }
            q[(i, k)] = v;
        }
    }
    q
}

/// `det Q(θ)` with `N = (cos θ, sin θ)`.
pub fn det_q(b: &Tensor4, theta: f64) -> f64 {
    acoustic_tensor(b, Vec2::new(theta.cos(), theta.sin())).determinant()
}

/// Minimum of det Q over θ ∈ [0, π) (det Q(θ + π) = det Q(θ)): a scan of 360 angles, then
/// golden-section refinement around the best one. Returns `(min det Q, θ*)`.
pub fn min_det_q(b: &Tensor4) -> (f64, f64) {
    let n = 360;
    let h = std::f64::consts::PI / n as f64;
    let (mut best, mut arg) = (f64::INFINITY, 0.0);
    for k in 0..n {
        let v = det_q(b, k as f64 * h);
        if v < best {
            best = v;
            arg = k as f64 * h;
        }
    }
    let (mut a, mut c) = (arg - h, arg + h);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut x1, mut x2) = (c - g * (c - a), a + g * (c - a));
    let (mut f1, mut f2) = (det_q(b, x1), det_q(b, x2));
    for _ in 0..60 {
        if f1 < f2 {
            c = x2;
            x2 = x1;
            f2 = f1;
            x1 = c - g * (c - a);
            f1 = det_q(b, x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (c - a);
            f2 = det_q(b, x2);
        }
    }
    let (xm, fm) = if f1 < f2 { (x1, f1) } else { (x2, f2) };
    if fm < best {
        (fm, xm.rem_euclid(std::f64::consts::PI))
    } else {
        (best, arg)
    }
}

/// Forward finite-difference tangent of a stress function: `B_iJkL ≈ (P(F + εΔ^kL) − P(F))/ε`.
pub fn fd_tangent(p: &dyn Fn(&Mat2) -> Mat2, f: &Mat2, eps: f64) -> Tensor4 {
    let p0 = p(f);
    let mut b = [0.0; 16];
    for k in 0..2 {
        for l in 0..2 {
            let mut fp = *f;
            fp[(k, l)] += eps;
            let dp = (p(&fp) - p0) / eps;
            for i in 0..2 {
                for jj in 0..2 {
                    b[idx4(i, jj, k, l)] = dp[(i, jj)];
                }
            }
        }
    }
    b
}
