//! Gauss rules on the reference cells, identical (bit for bit) to basix's default rules, so that
//! this solver and a dolfinx model put their material points at the same places in the same
//! order: Xiao–Gimbutas on the triangle (basix's default for simplices up to degree 30),
//! tensor Gauss–Jacobi (= Gauss–Legendre) on the square, the first coordinate varying slowest.
//!
//! The tables are basix 0.5's `make_quadrature(CellType, degree)` (default type) on the reference
//! interval `[0,1]` and triangle (0,0), (1,0), (0,1), printed with 17 significant digits; the
//! square's rule of degree m is the interval's with ⌈(m+1)/2⌉ points in each direction (degree 2
//! or 3: 2×2, degree 4 or 5: 3×3), as basix builds it, to the bit.

use crate::error::{Error, Result};

/// Highest tabulated degree.
pub const MAX_DEGREE: usize = 6;

/// A quadrature rule on a reference cell: `∫ f ≈ Σ_q w_q f(ξ_q)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    /// Reference coordinates `ξ_q`.
    pub points: Vec<[f64; 2]>,
    /// Weights `w_q` (they sum to the reference area: 1/2 for the triangle, 1 for the square).
    pub weights: Vec<f64>,
}

impl Rule {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.weights.len()
    }
    /// True for a rule without points.
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }
    fn from_table(t: &[[f64; 3]]) -> Self {
        Rule { points: t.iter().map(|r| [r[0], r[1]]).collect(), weights: t.iter().map(|r| r[2]).collect() }
    }
}

/// basix's default rule of degree `degree` on the reference triangle (exact for polynomials of
/// total degree ≤ `degree`).
pub fn triangle(degree: usize) -> Result<Rule> {
    table(&TRIANGLE, degree)
}

/// basix's default rule of degree `degree` on the reference square `[0,1]²` (exact for
/// polynomials of degree ≤ `degree` in each variable).
pub fn quadrilateral(degree: usize) -> Result<Rule> {
    if degree > MAX_DEGREE {
        return Err(Error::input("(fem)", "quadrature_degree", degree, &format!("must be at most {MAX_DEGREE}")));
    }
    // basix's square rule is the tensor product of its interval rule with ⌈(m+1)/2⌉ points,
    // x varying slowest, weights w_i·w_j (the same bits as basix's table).
    let line = INTERVAL[degree / 2];
    let points = line.iter().flat_map(|a| line.iter().map(move |b| [a[0], b[0]])).collect();
    let weights = line.iter().flat_map(|a| line.iter().map(move |b| a[1] * b[1])).collect();
    Ok(Rule { points, weights })
}

fn table(t: &[&[[f64; 3]]; 7], degree: usize) -> Result<Rule> {
    match t.get(degree) {
        Some(r) => Ok(Rule::from_table(r)),
        None => Err(Error::input("(fem)", "quadrature_degree", degree, &format!("must be at most {MAX_DEGREE}"))),
    }
}

/// Gauss–Legendre rule on [0, 1] with `n` points (clamped to 1..=4), for boundary facets
/// (exact to degree 2n − 1): `[t, w]` pairs (a static table: no allocation in assembly).
pub fn line(n: usize) -> &'static [[f64; 2]] {
    INTERVAL[n.clamp(1, 4) - 1]
}

/// basix 0.5.1 default (Gauss–Jacobi) rules on the reference interval [0, 1] with 1..=4 points: `[x, w]`.
#[rustfmt::skip]
#[allow(clippy::excessive_precision)]
const INTERVAL: [&[[f64; 2]]; 4] = [
    &[[0.5, 1.0]],
    &[[0.21132486540518713, 0.5], [0.78867513459481287, 0.5]],
    &[[0.1127016653792583, 0.27777777777777768], [0.5, 0.44444444444444442], [0.8872983346207417, 0.27777777777777768]],
    &[[0.069431844202973714, 0.17392742256872684], [0.33000947820757187, 0.3260725774312731], [0.66999052179242813, 0.32607257743127299], [0.93056815579702623, 0.17392742256872684]],
];

/// basix 0.5.1 default rules of degree 0..=6 on the reference triangle (0,0), (1,0), (0,1): `[x, y, w]`.
#[rustfmt::skip]
#[allow(clippy::excessive_precision)]
const TRIANGLE: [&[[f64; 3]]; 7] = [
    &[ // degree 0: 1 points
        [0.33333333333333331, 0.33333333333333331, 0.5],
    ],
    &[ // degree 1: 1 points
        [0.33333333333333331, 0.33333333333333331, 0.5],
    ],
    &[ // degree 2: 3 points
        [0.16666666666666666, 0.16666666666666666, 0.16666666666666666],
        [0.16666666666666666, 0.66666666666666663, 0.16666666666666666],
        [0.66666666666666663, 0.16666666666666666, 0.16666666666666666],
    ],
    &[ // degree 3: 6 points
        [0.65902762237409196, 0.23193336855303101, 0.083333333333333329],
        [0.65902762237409196, 0.109039009072877, 0.083333333333333329],
        [0.23193336855303101, 0.65902762237409196, 0.083333333333333329],
        [0.23193336855303101, 0.109039009072877, 0.083333333333333329],
        [0.109039009072877, 0.65902762237409196, 0.083333333333333329],
        [0.109039009072877, 0.23193336855303101, 0.083333333333333329],
    ],
    &[ // degree 4: 6 points
        [0.81684757298045896, 0.091576213509771007, 0.054975871827660998],
        [0.091576213509771007, 0.81684757298045896, 0.054975871827660998],
        [0.091576213509771007, 0.091576213509771007, 0.054975871827660998],
        [0.10810301816807, 0.445948490915965, 0.1116907948390055],
        [0.445948490915965, 0.10810301816807, 0.1116907948390055],
        [0.445948490915965, 0.445948490915965, 0.1116907948390055],
    ],
    &[ // degree 5: 7 points
        [0.33333333333333331, 0.33333333333333331, 0.1125],
        [0.7974269853530872, 0.10128650732345633, 0.062969590272413584],
        [0.10128650732345633, 0.7974269853530872, 0.062969590272413584],
        [0.10128650732345633, 0.10128650732345633, 0.062969590272413584],
        [0.059715871789769809, 0.47014206410511505, 0.066197076394253082],
        [0.47014206410511505, 0.059715871789769809, 0.066197076394253082],
        [0.47014206410511505, 0.47014206410511505, 0.066197076394253082],
    ],
    &[ // degree 6: 12 points
        [0.87382197101699599, 0.063089014491502005, 0.0254224531851035],
        [0.063089014491502005, 0.87382197101699599, 0.0254224531851035],
        [0.063089014491502005, 0.063089014491502005, 0.0254224531851035],
        [0.50142650965817903, 0.24928674517091001, 0.058393137863189497],
        [0.24928674517091001, 0.50142650965817903, 0.058393137863189497],
        [0.24928674517091001, 0.24928674517091001, 0.058393137863189497],
        [0.636502499121399, 0.310352451033785, 0.041425537809187001],
        [0.636502499121399, 0.053145049844816002, 0.041425537809187001],
        [0.310352451033785, 0.636502499121399, 0.041425537809187001],
        [0.310352451033785, 0.053145049844816002, 0.041425537809187001],
        [0.053145049844816002, 0.636502499121399, 0.041425537809187001],
        [0.053145049844816002, 0.310352451033785, 0.041425537809187001],
    ],
];

#[cfg(test)]
mod tests {
    use super::*;

    /// The square's rules are basix's tables to the bit (its degree-4 and degree-6 rules'
    /// first points, as `make_quadrature` prints them) and integrate x^a y^b exactly up to
    /// their degree in each variable.
    #[test]
    fn square_rules_are_basix_tensor_rules() {
        let r4 = quadrilateral(4).unwrap();
        assert_eq!(r4.len(), 9);
        assert_eq!((r4.points[0], r4.weights[0]), ([0.1127016653792583, 0.1127016653792583], 0.07716049382716043));
        assert_eq!((r4.points[1], r4.weights[1]), ([0.1127016653792583, 0.5], 0.12345679012345674));
        let r6 = quadrilateral(6).unwrap();
        assert_eq!((r6.points[1], r6.weights[1]), ([0.06943184420297371, 0.33000947820757187], 0.05671296296296294));
        for d in 0..=MAX_DEGREE {
            let r = quadrilateral(d).unwrap();
            for a in 0..=d {
                for b in 0..=d {
                    let q: f64 = r
                        .points
                        .iter()
                        .zip(&r.weights)
                        .map(|(p, w)| w * p[0].powi(a as i32) * p[1].powi(b as i32))
                        .sum();
                    let exact = 1.0 / ((a + 1) * (b + 1)) as f64;
                    assert!((q - exact).abs() < 1e-14, "degree {d}: x^{a} y^{b}: {q} vs {exact}");
                }
            }
        }
        assert!(quadrilateral(MAX_DEGREE + 1).is_err());
    }
}
