//! Lagrange elements on basix's reference cells: the triangle (0,0), (1,0), (0,1) and the
//! square `[0,1]²`. Local node order is Gmsh's (= VTK's): corners counter-clockwise, then the
//! mid-edge nodes of edges 01, 12, 20 (triangle) or 01, 12, 23, 30 (square), then the centre
//! (Q9).

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Most nodes of any element (Q9).
pub const MAX_NODES: usize = 9;

/// An element type: 3- and 6-node triangles, 4-node bilinear, 8-node serendipity and 9-node
/// biquadratic quadrilaterals.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ElementKind {
    /// 3-node linear triangle.
    T3,
    /// 6-node quadratic triangle.
    T6,
    /// 4-node bilinear quadrilateral.
    Q4,
    /// 8-node serendipity quadrilateral.
    Q8,
    /// 9-node biquadratic quadrilateral.
    Q9,
}

/// Values `N_a(ξ)` and reference derivatives `∂N_a/∂ξ_J` of the shape functions at one point;
/// only the first `n` entries are meaningful.
#[derive(Clone, Copy, Debug)]
pub struct Shape {
    /// Number of nodes.
    pub n: usize,
    /// `N_a(ξ)`.
    pub val: [f64; MAX_NODES],
    /// `∂N_a/∂ξ_J`.
    pub dref: [[f64; 2]; MAX_NODES],
}

impl ElementKind {
    /// Parses `t3`, `t6`, `q4`, `q8`, `q9` (any case).
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "t3" => Ok(Self::T3),
            "t6" => Ok(Self::T6),
            "q4" => Ok(Self::Q4),
            "q8" => Ok(Self::Q8),
            "q9" => Ok(Self::Q9),
            _ => Err(Error::input("(mesh)", "element", s, "expected t3, t6, q4, q8 or q9")),
        }
    }
    /// Lower-case name (`t3`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::T3 => "t3",
            Self::T6 => "t6",
            Self::Q4 => "q4",
            Self::Q8 => "q8",
            Self::Q9 => "q9",
        }
    }
    /// Nodes per element.
    pub fn nodes(self) -> usize {
        match self {
            Self::T3 => 3,
            Self::T6 => 6,
            Self::Q4 => 4,
            Self::Q8 => 8,
            Self::Q9 => 9,
        }
    }
    /// T3 or T6.
    pub fn is_triangle(self) -> bool {
        matches!(self, Self::T3 | Self::T6)
    }
    /// Corner (vertex) nodes: 3 or 4, first in the local order.
    pub fn corners(self) -> usize {
        if self.is_triangle() {
            3
        } else {
            4
        }
    }
    /// Polynomial order p of the displacement (1 or 2): optimal errors O(h^{p+1}) in L2 and
    /// O(h^p) in the H1 seminorm.
    pub fn order(self) -> usize {
        match self {
            Self::T3 | Self::Q4 => 1,
            _ => 2,
        }
    }
    /// Nodes per edge: 2 (linear) or 3 (quadratic; local order end, end, middle).
    pub fn facet_nodes(self) -> usize {
        self.order() + 1
    }
    /// Default quadrature degree: the degree that integrates `∇N_a · ∇N_b` of an undistorted
    /// (affine) element exactly, which is the estimate dolfinx/UFL makes for the same form:
    /// 2(p − 1) on triangles (T3: 1 point — degree 0 and 1 are the same rule —, T6: degree 2,
    /// 3 points), 2p on squares (Q4: degree 2 = 2×2 Gauss, Q8/Q9: degree 4 = 3×3 Gauss).
    /// YADE FEMxDEM's 2×2 reduced Q8 is `quadrature_degree` 2 or 3.
    pub fn default_degree(self) -> usize {
        match self {
            Self::T3 => 1,
            Self::T6 => 2,
            Self::Q4 => 2,
            Self::Q8 | Self::Q9 => 4,
        }
    }
    /// Reference coordinates of the local nodes.
    pub fn reference_nodes(self) -> &'static [[f64; 2]] {
        match self {
            Self::T3 => &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
            Self::T6 => &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]],
            Self::Q4 => &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            Self::Q8 => {
                &[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.0], [1.0, 0.5], [0.5, 1.0], [0.0, 0.5]]
            }
            Self::Q9 => &[
                [0.0, 0.0],
                [1.0, 0.0],
                [1.0, 1.0],
                [0.0, 1.0],
                [0.5, 0.0],
                [1.0, 0.5],
                [0.5, 1.0],
                [0.0, 0.5],
                [0.5, 0.5],
            ],
        }
    }
    /// Local edges, counter-clockwise (the element on their left): `[start, end, middle]`, the
    /// middle only for quadratic elements.
    pub fn edges(self) -> &'static [&'static [usize]] {
        match self {
            Self::T3 => &[&[0, 1], &[1, 2], &[2, 0]],
            Self::T6 => &[&[0, 1, 3], &[1, 2, 4], &[2, 0, 5]],
            Self::Q4 => &[&[0, 1], &[1, 2], &[2, 3], &[3, 0]],
            Self::Q8 | Self::Q9 => &[&[0, 1, 4], &[1, 2, 5], &[2, 3, 6], &[3, 0, 7]],
        }
    }
    /// The quadrature rule of degree `degree` (basix's default rule) on this element's cell.
    pub fn rule(self, degree: usize) -> Result<super::quadrature::Rule> {
        if self.is_triangle() {
            super::quadrature::triangle(degree)
        } else {
            super::quadrature::quadrilateral(degree)
        }
    }

    /// Shape functions and their reference derivatives at `xi`.
    pub fn shape(self, xi: [f64; 2]) -> Shape {
        let mut s = Shape { n: self.nodes(), val: [0.0; MAX_NODES], dref: [[0.0; 2]; MAX_NODES] };
        let (x, y) = (xi[0], xi[1]);
        match self {
            Self::T3 => {
                s.val[..3].copy_from_slice(&[1.0 - x - y, x, y]);
                s.dref[..3].copy_from_slice(&[[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]]);
            }
            Self::T6 => {
                // Barycentric L = (1 − x − y, x, y), dL/dξ below.
                let l = [1.0 - x - y, x, y];
                let dl = [[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]];
                for a in 0..3 {
                    s.val[a] = l[a] * (2.0 * l[a] - 1.0);
                    s.dref[a] = dl[a].map(|d| (4.0 * l[a] - 1.0) * d);
                }
                for (m, (a, b)) in [(0, 1), (1, 2), (2, 0)].into_iter().enumerate() {
                    s.val[3 + m] = 4.0 * l[a] * l[b];
                    s.dref[3 + m] = [0, 1].map(|j| 4.0 * (dl[a][j] * l[b] + l[a] * dl[b][j]));
                }
            }
            Self::Q4 | Self::Q8 | Self::Q9 => {
                // On [−1,1]²: ξ = 2x − 1, so ∂/∂x = 2 ∂/∂ξ.
                let (e, h) = (2.0 * x - 1.0, 2.0 * y - 1.0);
                let nodes = self.reference_nodes();
                for (a, p) in nodes.iter().enumerate() {
                    let (ea, ha) = (2.0 * p[0] - 1.0, 2.0 * p[1] - 1.0);
                    let (v, de, dh) = match self {
                        Self::Q4 => bilinear(e, h, ea, ha),
                        Self::Q8 => serendipity(e, h, ea, ha),
                        _ => {
                            let (le, dle) = lagrange2(e, ea);
                            let (lh, dlh) = lagrange2(h, ha);
                            (le * lh, dle * lh, le * dlh)
                        }
                    };
                    s.val[a] = v;
                    s.dref[a] = [2.0 * de, 2.0 * dh];
                }
            }
        }
        s
    }
}

/// `¼(1 + ξξ_a)(1 + ηη_a)` and its derivatives.
fn bilinear(e: f64, h: f64, ea: f64, ha: f64) -> (f64, f64, f64) {
    let (fe, fh) = (1.0 + e * ea, 1.0 + h * ha);
    (0.25 * fe * fh, 0.25 * ea * fh, 0.25 * fe * ha)
}

/// Serendipity Q8 on [−1,1]²: corners `¼(1+ξξ_a)(1+ηη_a)(ξξ_a+ηη_a−1)`, mid-edges
/// `½(1−ξ²)(1+ηη_a)` or `½(1+ξξ_a)(1−η²)`.
fn serendipity(e: f64, h: f64, ea: f64, ha: f64) -> (f64, f64, f64) {
    if ea == 0.0 {
        (0.5 * (1.0 - e * e) * (1.0 + h * ha), -e * (1.0 + h * ha), 0.5 * (1.0 - e * e) * ha)
    } else if ha == 0.0 {
        (0.5 * (1.0 + e * ea) * (1.0 - h * h), 0.5 * ea * (1.0 - h * h), -h * (1.0 + e * ea))
    } else {
        let (fe, fh, g) = (1.0 + e * ea, 1.0 + h * ha, e * ea + h * ha - 1.0);
        (0.25 * fe * fh * g, 0.25 * ea * fh * (g + fe), 0.25 * ha * fe * (g + fh))
    }
}

/// 1D quadratic Lagrange function of the node `a ∈ {−1, 0, 1}` on [−1,1], and its derivative.
fn lagrange2(e: f64, a: f64) -> (f64, f64) {
    if a == 0.0 {
        (1.0 - e * e, -2.0 * e)
    } else {
        (0.5 * e * (e + a), e + 0.5 * a)
    }
}

/// Shape functions of an edge with `n` = 2 or 3 nodes (end, end, middle) on `s ∈ [0,1]`: values
/// and `dN/ds`.
pub fn facet_shape(n: usize, s: f64) -> ([f64; 3], [f64; 3]) {
    if n == 2 {
        ([1.0 - s, s, 0.0], [-1.0, 1.0, 0.0])
    } else {
        (
            [(1.0 - s) * (1.0 - 2.0 * s), s * (2.0 * s - 1.0), 4.0 * s * (1.0 - s)],
            [4.0 * s - 3.0, 4.0 * s - 1.0, 4.0 - 8.0 * s],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const ALL: [ElementKind; 5] = [ElementKind::T3, ElementKind::T6, ElementKind::Q4, ElementKind::Q8, ElementKind::Q9];

    #[test]
    fn kronecker_partition_of_unity_and_derivatives() {
        for k in ALL {
            for (a, p) in k.reference_nodes().iter().enumerate() {
                let s = k.shape(*p);
                for b in 0..k.nodes() {
                    assert!((s.val[b] - if a == b { 1.0 } else { 0.0 }).abs() < 1e-14, "{k:?} {a} {b}");
                }
            }
            let xi = [0.23, 0.31];
            let s = k.shape(xi);
            assert!((s.val[..s.n].iter().sum::<f64>() - 1.0).abs() < 1e-14);
            let h = 1e-6;
            for j in 0..2 {
                let (mut xp, mut xm) = (xi, xi);
                xp[j] += h;
                xm[j] -= h;
                let (sp, sm) = (k.shape(xp), k.shape(xm));
                for a in 0..s.n {
                    let fd = (sp.val[a] - sm.val[a]) / (2.0 * h);
                    assert!((fd - s.dref[a][j]).abs() < 1e-8, "{k:?} node {a} dir {j}");
                }
            }
        }
    }

    #[test]
    fn facet_shapes_match_the_element_on_its_edge() {
        for k in ALL {
            for e in k.edges() {
                let s = 0.3;
                let nodes = k.reference_nodes();
                let x = [
                    nodes[e[0]][0] + s * (nodes[e[1]][0] - nodes[e[0]][0]),
                    nodes[e[0]][1] + s * (nodes[e[1]][1] - nodes[e[0]][1]),
                ];
                let (fv, _) = facet_shape(e.len(), s);
                let sh = k.shape(x);
                for (m, &a) in e.iter().enumerate() {
                    assert!((sh.val[a] - fv[m]).abs() < 1e-14);
                }
            }
        }
    }
}
