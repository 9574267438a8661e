//! Checks that a problem's data make its stiffness regular before anything is solved: a
//! singular system must never be "solved" into displacements of 1e11 that pass the increment
//! test.
//!
//! - **Supports.** In each connected part of the mesh, the constrained dofs must fix the three
//!   rigid modes of the plane, `t_x = (1, 0)`, `t_y = (0, 1)` and `r = (−(Y − Y_c), X − X_c)/L`
//!   (about the part's centroid, scaled by its size L): the matrix `C` of the modes' values at the
//!   constrained dofs (one row per dof, one column per mode) must have rank 3. With its columns
//!   scaled to unit length, `det CᵀC ∈ [0, 1]`; below 1e-12 a rotation is free.
//! - **Quadrature.** A rule with too few points per cell for the element leaves spurious
//!   zero-energy modes: T6, Q4, Q8 and Q9 need degree 2 (three points on the triangle, 2 × 2 on
//!   the square) at least.
//! - **Reference stiffness.** What the two checks above cannot see (a part hinged to another at
//!   one node, a communicable hourglass mode) shows in the stiffness of an isotropic elastic
//!   reference material (λ = μ = 1) with the problem's supports: factorised, then two steps of
//!   inverse iteration from a fixed vector estimate `‖K⁻¹‖`; with `max_i |K_ii|`, a condition
//!   estimate above [`SINGULAR_CONDITION`] is a mechanism of the data, whatever the material.

use super::element::ElementKind;
#[cfg(test)]
use super::mesh as super_mesh;
use super::mesh::Mesh;
use crate::error::{Error, Result};

/// Condition estimate of the reference stiffness above which the problem is singular.
pub const SINGULAR_CONDITION: f64 = 1e12;

/// The smallest Gauss rule degree that gives an element of `kind` a stiffness of full rank.
pub fn min_degree(kind: ElementKind) -> usize {
    match kind {
        ElementKind::T3 => 0,
        _ => 2,
    }
}

/// Refuses a rule too weak for the element ([`min_degree`]).
pub(crate) fn check_rule(kind: ElementKind, degree: usize, points: usize) -> Result<()> {
    let min = min_degree(kind);
    if degree >= min {
        return Ok(());
    }
    let need = kind.rule(min).map(|r| r.len()).unwrap_or(0);
    Err(Error::input(
        "(fem)",
        "quadrature_degree",
        degree,
        &format!(
            "a {} element needs a rule of degree >= {min} ({need} points per cell); degree {degree} has {points}, too \
             few for its stiffness to have full rank (spurious zero-energy modes make the system singular)",
            kind.name()
        ),
    ))
}

/// Connected parts of the mesh (cells sharing a node), as a part index per node.
fn parts(mesh: &Mesh) -> (Vec<usize>, usize) {
    let n = mesh.n_nodes();
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], mut a: usize) -> usize {
        while p[a] != a {
            p[a] = p[p[a]];
            a = p[a];
        }
        a
    }
    for e in 0..mesh.n_cells() {
        let c = mesh.cell(e);
        let r0 = find(&mut parent, c[0]);
        for &a in &c[1..] {
            let r = find(&mut parent, a);
            if r != r0 {
                parent[r] = r0;
            }
        }
    }
    let mut label = vec![usize::MAX; n];
    let mut count = 0;
    let out = (0..n)
        .map(|a| {
            let r = find(&mut parent, a);
            if label[r] == usize::MAX {
                label[r] = count;
                count += 1;
            }
            label[r]
        })
        .collect();
    (out, count)
}

/// Refuses supports that leave a rigid mode of some connected part of the mesh free (see the
/// module doc). `dofs` are the constrained dofs (2n + c).
pub(crate) fn check_supports(mesh: &Mesh, dofs: &[usize]) -> Result<()> {
    let (part, count) = parts(mesh);
    let x = mesh.nodes();
    for k in 0..count {
        let nodes: Vec<usize> = (0..mesh.n_nodes()).filter(|&a| part[a] == k).collect();
        let m = nodes.len() as f64;
        let c = nodes.iter().fold([0.0; 2], |s, &a| [s[0] + x[a][0] / m, s[1] + x[a][1] / m]);
        let size = nodes
            .iter()
            .fold(0.0f64, |s, &a| s.max((x[a][0] - c[0]).abs()).max((x[a][1] - c[1]).abs()))
            .max(f64::MIN_POSITIVE);
        // G = CᵀC over the constrained dofs of the part.
        let mut g = [[0.0f64; 3]; 3];
        for &d in dofs.iter().filter(|&&d| part[d / 2] == k) {
            let a = d / 2;
            let r = [-(x[a][1] - c[1]) / size, (x[a][0] - c[0]) / size];
            let row = if d % 2 == 0 { [1.0, 0.0, r[0]] } else { [0.0, 1.0, r[1]] };
            for i in 0..3 {
                for j in 0..3 {
                    g[i][j] += row[i] * row[j];
                }
            }
        }
        let which = if count == 1 {
            "the body".to_string()
        } else {
            format!("the part of the mesh that holds node {} (one of its {count} disconnected parts)", nodes[0])
        };
        let free = |what: &str| {
            Error::input(
                "(fem)",
                "dirichlet",
                "",
                &format!(
                    "no Dirichlet condition fixes {which} {what}: it is free to move rigidly and the system is singular \
                     (add a support; a point support `\"at\": [x, y]` fixes one node)"
                ),
            )
        };
        if g[0][0] == 0.0 {
            return Err(free("in x"));
        }
        if g[1][1] == 0.0 {
            return Err(free("in y"));
        }
        let s: Vec<f64> = (0..3).map(|i| g[i][i].sqrt().max(f64::MIN_POSITIVE)).collect();
        let n = |i: usize, j: usize| g[i][j] / (s[i] * s[j]);
        let det = n(0, 0) * (n(1, 1) * n(2, 2) - n(1, 2) * n(2, 1)) - n(0, 1) * (n(1, 0) * n(2, 2) - n(1, 2) * n(2, 0))
            + n(0, 2) * (n(1, 0) * n(2, 1) - n(1, 1) * n(2, 0));
        if g[2][2] == 0.0 || !(det > 1e-12) {
            return Err(free("against rotation (its supports allow a rigid rotation about a point)"));
        }
    }
    Ok(())
}

/// The isotropic elastic tangent `B_iJkL = λ δ_iJ δ_kL + μ (δ_ik δ_JL + δ_iL δ_Jk)` with λ = μ = 1,
/// at `8i + 4J + 2k + L`.
pub(crate) fn reference_tangent() -> crate::math::Tensor4 {
    let d = |a: usize, b: usize| if a == b { 1.0 } else { 0.0 };
    let mut t = [0.0; 16];
    for i in 0..2 {
        for j in 0..2 {
            for k in 0..2 {
                for l in 0..2 {
                    t[8 * i + 4 * j + 2 * k + l] = d(i, j) * d(k, l) + d(i, k) * d(j, l) + d(i, l) * d(j, k);
                }
            }
        }
    }
    t
}

/// The input error of a singular reference stiffness (condition estimate `cond`, or a failed
/// factorisation when None).
pub(crate) fn singular(cond: Option<f64>, kind: ElementKind, points: usize) -> Error {
    let est = match cond {
        Some(c) => format!("a condition estimate of {c:.2e}"),
        None => "a singular factorisation".into(),
    };
    let full = kind.rule(kind.default_degree()).map(|r| r.len()).unwrap_or(points);
    let rule = if points < full {
        format!(
            "; its {points}-point rule per cell is below the full {full}-point one, whose spurious modes can spread \
             through a mesh (raise quadrature_degree)"
        )
    } else {
        String::new()
    };
    Error::input(
        "(fem)",
        "dirichlet",
        "",
        &format!(
            "the stiffness of this mesh with its supports is singular for any material (an isotropic elastic reference \
             gives {est}): a mechanism, such as a part of the mesh joined to the rest at one node only{rule}"
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::super_mesh::Rectangle;
    use super::*;

    fn dofs_of(mesh: &Mesh, tag: &str, comps: &[usize]) -> Vec<usize> {
        mesh.tag(tag).unwrap().nodes.iter().flat_map(|&n| comps.iter().map(move |&c| 2 * n + c)).collect()
    }

    #[test]
    fn supports_must_fix_every_rigid_mode() {
        let m = Mesh::rectangle(&Rectangle::new([1.0, 2.0], [2, 2], ElementKind::Q4)).unwrap();
        let mut both = dofs_of(&m, "bottom", &[0, 1]);
        both.sort_unstable();
        assert!(check_supports(&m, &both).is_ok());
        let e = check_supports(&m, &dofs_of(&m, "left", &[0])).unwrap_err().to_string();
        assert!(e.contains("in y"), "{e}");
        let e = check_supports(&m, &dofs_of(&m, "bottom", &[1])).unwrap_err().to_string();
        assert!(e.contains("in x"), "{e}");
        // One node fixed in both directions: a rotation about it is free.
        let one = m.tag("bottom").unwrap().nodes[0];
        let e = check_supports(&m, &[2 * one, 2 * one + 1]).unwrap_err().to_string();
        assert!(e.contains("rotation"), "{e}");
        // Rollers along x on the bottom and one x support: rank 3.
        let mut v = dofs_of(&m, "bottom", &[1]);
        v.push(2 * one);
        assert!(check_supports(&m, &v).is_ok());
    }

    #[test]
    fn weak_rules_are_refused_by_element() {
        assert!(check_rule(ElementKind::T3, 0, 1).is_ok());
        assert!(check_rule(ElementKind::Q8, 2, 4).is_ok());
        let e = check_rule(ElementKind::T6, 1, 1).unwrap_err().to_string();
        assert!(e.contains("quadrature_degree") && e.contains("degree >= 2"), "{e}");
        assert!(check_rule(ElementKind::Q4, 1, 1).is_err());
    }
}
