//! The acoustic tensor `Q_ik(N) = B_iJkL N_J N_L` and the loss of ellipticity (Rice):
//! det Q(N) ≤ 0 for some direction N.

use crate::math::{idx4, Mat2, Tensor4, Vec2};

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
