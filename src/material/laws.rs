//! Analytic laws without history, to verify the FE solver and the acoustic tensor.

use super::{check_admissible, Material, Response, Want};
use crate::error::Result;
use crate::math::{idx4, Mat2, Tensor4};

#[inline]
fn delta(a: usize, c: usize) -> f64 {
    if a == c {
        1.0
    } else {
        0.0
    }
}

/// A law without history: `P(F)` and `B(F)` in closed form. Every such law is a [`Material`]
/// whose commit and rollback do nothing and whose tangent costs nothing extra.
pub trait Law: Send {
    fn stress_tangent(&self, f: &Mat2) -> Result<(Mat2, Tensor4)>;
    /// The law and its parameters (see [`Material::identity`]).
    fn identity(&self) -> serde_json::Value;
}

impl<L: Law> Material for L {
    type Scratch = ();
    fn evaluate(&mut self, f: &Mat2, _want: Want, _: &mut (), _: super::Par) -> Result<Response> {
        let (p, b) = self.stress_tangent(f)?;
        Ok(Response { p, b: Some(b) })
    }
    fn commit(&mut self) {}
    fn rollback(&mut self) {}
    fn identity(&self) -> serde_json::Value {
        Law::identity(self)
    }
    fn save(&self) -> Result<Vec<u8>> {
        Ok(Vec::new())
    }
    fn restore(&mut self, _: &[u8]) -> Result<()> {
        Ok(())
    }
}

/// Builds `B` from a function of its four indices.
fn tensor4(f: impl Fn(usize, usize, usize, usize) -> f64) -> Tensor4 {
    let mut b = [0.0; 16];
    for i in 0..2 {
        for jj in 0..2 {
            for k in 0..2 {
                for l in 0..2 {
                    b[idx4(i, jj, k, l)] = f(i, jj, k, l);
                }
            }
        }
    }
    b
}

/// Compressible neo-Hookean law, `W = μ/2 (tr C − 2) − μ ln J + λ/2 (ln J)²`:
/// `P = μ(F − F⁻ᵀ) + λ ln J F⁻ᵀ`,
/// `B_iJkL = μ δ_ik δ_JL + (μ − λ ln J) F⁻¹_Li F⁻¹_Jk + λ F⁻¹_Ji F⁻¹_Lk`.
#[derive(Clone, Copy, Debug, PartialEq)]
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
        let lnj = f.determinant().ln();
        let fi = f.try_inverse().unwrap_or_else(Mat2::zeros);
        tensor4(|i, jj, k, l| {
            self.mu * delta(i, k) * delta(jj, l)
                + (self.mu - self.lambda * lnj) * fi[(l, i)] * fi[(jj, k)]
                + self.lambda * fi[(jj, i)] * fi[(l, k)]
        })
    }
}

impl Law for NeoHookean {
    fn identity(&self) -> serde_json::Value {
        serde_json::json!({"neo_hookean": {"mu": self.mu, "lambda": self.lambda}})
    }
    fn stress_tangent(&self, f: &Mat2) -> Result<(Mat2, Tensor4)> {
        check_admissible(f)?;
        Ok((self.stress(f), self.tangent(f)))
    }
}

/// Small-strain isotropic linear elasticity in plane strain, `ε = sym(F − I)`:
/// `P = σ = λ tr ε I + 2μ ε`, `B_iJkL = λ δ_iJ δ_kL + μ(δ_ik δ_JL + δ_iL δ_Jk)`, with
/// `λ = Eν/((1+ν)(1−2ν))`, `μ = E/(2(1+ν))`. For checking the FE solver alone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearElastic {
    pub lambda: f64,
    pub mu: f64,
}

impl LinearElastic {
    /// From Young's modulus and Poisson's ratio (plane strain).
    pub fn from_young(young: f64, poisson: f64) -> Self {
        LinearElastic {
            lambda: young * poisson / ((1.0 + poisson) * (1.0 - 2.0 * poisson)),
            mu: young / (2.0 * (1.0 + poisson)),
        }
    }
    pub fn stress(&self, f: &Mat2) -> Mat2 {
        let g = f - Mat2::identity();
        let eps = (g + g.transpose()) * 0.5;
        Mat2::identity() * (self.lambda * eps.trace()) + eps * (2.0 * self.mu)
    }
    pub fn tangent(&self) -> Tensor4 {
        tensor4(|i, jj, k, l| {
            self.lambda * delta(i, jj) * delta(k, l)
                + self.mu * (delta(i, k) * delta(jj, l) + delta(i, l) * delta(jj, k))
        })
    }
}

impl Law for LinearElastic {
    fn identity(&self) -> serde_json::Value {
        serde_json::json!({"linear_elastic": {"lambda": self.lambda, "mu": self.mu}})
    }
    fn stress_tangent(&self, f: &Mat2) -> Result<(Mat2, Tensor4)> {
        // Small strain: any finite F is admissible.
        if !f.iter().all(|v| v.is_finite()) {
            check_admissible(f)?;
        }
        Ok((self.stress(f), self.tangent()))
    }
}
