//! Small-tensor aliases and the fixed index conventions (docs/model.md, "Conventions").
//!
//! A 2×2 tensor is flattened row-major as `[11, 12, 21, 22]`; a fourth-order tensor
//! `B_iJkL` is stored at `8i + 4J + 2k + L` (0-based), the order dolfinx quadrature
//! functions use.

pub type Vec2 = nalgebra::Vector2<f64>;
pub type Mat2 = nalgebra::Matrix2<f64>;
/// Fourth-order 2D tensor in the flattening `8i + 4J + 2k + L`.
pub type Tensor4 = [f64; 16];

/// Flat index of `B_iJkL`.
#[inline]
pub const fn idx4(i: usize, j: usize, k: usize, l: usize) -> usize {
    8 * i + 4 * j + 2 * k + l
}

/// Row-major flattening `[A11, A12, A21, A22]`.
#[inline]
pub fn flat(a: &Mat2) -> [f64; 4] {
    [a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]]
}

/// Inverse of [`flat`].
#[inline]
pub fn unflat(a: &[f64; 4]) -> Mat2 {
    Mat2::new(a[0], a[1], a[2], a[3])
}

/// Perpendicular vector, rotated +90°: `perp(v) = (−v_y, v_x)`.
#[inline]
pub fn perp(v: Vec2) -> Vec2 {
    Vec2::new(-v.y, v.x)
}

/// Singular values `(σ_max, σ_min)` of a 2×2 matrix, closed form.
pub fn singular_values(a: &Mat2) -> (f64, f64) {
    let (p, q, r, s) = (a[(0, 0)], a[(0, 1)], a[(1, 0)], a[(1, 1)]);
    let e = 0.5 * (p + s);
    let f = 0.5 * (p - s);
    let g = 0.5 * (r + q);
    let h = 0.5 * (r - q);
    let qq = (e * e + h * h).sqrt();
    let rr = (f * f + g * g).sqrt();
    (qq + rr, (qq - rr).abs())
}

/// Rotation matrix `R(θ)`.
pub fn rotation(theta: f64) -> Mat2 {
    let (s, c) = theta.sin_cos();
    Mat2::new(c, -s, s, c)
}

/// Mean pressure `p = −(σxx+σyy)/2` (positive in compression).
pub fn pressure(s: &Mat2) -> f64 {
    -0.5 * (s[(0, 0)] + s[(1, 1)])
}

/// Deviator `q = (σxx−σyy)/2`, so that q/p > 0 for y-compression paths.
pub fn deviator(s: &Mat2) -> f64 {
    0.5 * (s[(0, 0)] - s[(1, 1)])
}

/// First Piola–Kirchhoff stress `P = J σ F⁻ᵀ`.
pub fn piola(sigma: &Mat2, f: &Mat2) -> Mat2 {
    let j = f.determinant();
    let finv = f.try_inverse().unwrap_or_else(Mat2::identity);
    sigma * finv.transpose() * j
}

/// The double contraction `(B:A)_ij = B_iJkL A_kL` of a flat tangent (index `8i + 4J + 2k + L`).
pub fn contract(b: &Tensor4, a: &Mat2) -> Mat2 {
    let mut p = Mat2::zeros();
    for i in 0..2 {
        for j in 0..2 {
            for k in 0..2 {
                for l in 0..2 {
                    p[(i, j)] += b[8 * i + 4 * j + 2 * k + l] * a[(k, l)];
                }
            }
        }
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn singular_values_match_eigen_of_ata() {
        let a = Mat2::new(1.0, 1.0, 0.0, 1.0);
        let (smax, smin) = singular_values(&a);
        let golden = (1.0 + 5f64.sqrt()) / 2.0;
        assert!((smax - golden).abs() < 1e-14 && (smin - 1.0 / golden).abs() < 1e-14);
    }
    #[test]
    fn index_order() {
        assert_eq!(idx4(1, 0, 1, 1), 11);
        assert_eq!(flat(&Mat2::new(1.0, 2.0, 3.0, 4.0)), [1.0, 2.0, 3.0, 4.0]);
    }
}
