//! Meshes: the rectangle generator (dolfinx's diagonals, node counts, tags) and typed input
//! errors for inverted and degenerate elements, unknown tags and conflicting Dirichlet values.

mod fem_common;
use fem_common::*;
use femxdem::fem::{quadrature, Diagonal, Dirichlet, ElementKind, Loads, Mesh, Pressure, Rectangle, Solver};
use femxdem::Error;
use std::collections::BTreeMap;

fn field_of(e: &Error) -> (String, String, String) {
    match e {
        Error::Input { field, value, reason, .. } => (field.clone(), value.clone(), reason.clone()),
        _ => panic!("not an input error: {e:?}"),
    }
}

#[test]
fn the_diagonals_split_squares_as_dolfinx_does() {
    // One square: v0 = (0,0), v1 = (1,0), v2 = (0,1), v3 = (1,1).
    let right = Mesh::rectangle(&Rectangle::new([1.0, 1.0], [1, 1], ElementKind::T3)).unwrap();
    assert_eq!((right.cell(0), right.cell(1)), (&[0, 1, 3][..], &[0, 3, 2][..]));
    let left =
        Mesh::rectangle(&Rectangle { diagonal: Diagonal::Left, ..Rectangle::new([1.0, 1.0], [1, 1], ElementKind::T3) })
            .unwrap();
    assert_eq!((left.cell(0), left.cell(1)), (&[0, 1, 2][..], &[1, 3, 2][..]));
}

#[test]
fn generated_meshes_have_their_nodes_cells_and_tags() {
    let (nx, ny) = (3, 2);
    for (kind, nodes, cells) in [
        (ElementKind::T3, 4 * 3, 12),
        (ElementKind::T6, 7 * 5, 12),
        (ElementKind::Q4, 4 * 3, 6),
        (ElementKind::Q8, 7 * 5 - 6, 6),
        (ElementKind::Q9, 7 * 5, 6),
    ] {
        let r = Rectangle { origin: [1.0, -2.0], ..Rectangle::new([3.0, 2.0], [nx, ny], kind) };
        let m = Mesh::rectangle(&r).unwrap();
        assert_eq!((m.n_nodes(), m.n_cells()), (nodes, cells), "{kind:?}");
        let area: f64 = femxdem::fem::Space::new(&m, None).unwrap().weights().iter().sum();
        assert!((area - 6.0).abs() < 1e-12);
        let q = kind.order();
        for (tag, n, on) in [
            ("bottom", nx, [None, Some(-2.0)]),
            ("top", nx, [None, Some(0.0)]),
            ("left", ny, [Some(1.0), None]),
            ("right", ny, [Some(4.0), None]),
        ] {
            let t = m.tag(tag).unwrap();
            assert_eq!((t.facets.len(), t.nodes.len()), (n, q * n + 1), "{kind:?} {tag}");
            for &a in &t.nodes {
                for (c, v) in on.iter().enumerate() {
                    if let Some(v) = v {
                        assert_eq!(m.nodes()[a][c], *v);
                    }
                }
            }
        }
        // Corners are on both of their edges.
        let (b, l) = (m.tag("bottom").unwrap(), m.tag("left").unwrap());
        assert_eq!(b.nodes.iter().filter(|n| l.nodes.contains(n)).count(), 1);
    }
}

#[test]
fn quadrature_rules_integrate_exactly_to_their_degree() {
    for d in 0..=quadrature::MAX_DEGREE {
        let (t, s) = (quadrature::triangle(d).unwrap(), quadrature::quadrilateral(d).unwrap());
        for i in 0..=d {
            for j in 0..=(d - i) {
                // ∫_T x^i y^j = i! j! / (i + j + 2)!
                let fact = |n: usize| (1..=n).map(|k| k as f64).product::<f64>();
                let exact = fact(i) * fact(j) / fact(i + j + 2);
                let num: f64 =
                    t.points.iter().zip(&t.weights).map(|(p, w)| w * p[0].powi(i as i32) * p[1].powi(j as i32)).sum();
                assert!((num - exact).abs() < 1e-14, "triangle degree {d}: x^{i} y^{j}");
            }
        }
        for i in 0..=d {
            for j in 0..=d {
                let exact = 1.0 / ((i + 1) * (j + 1)) as f64;
                let num: f64 =
                    s.points.iter().zip(&s.weights).map(|(p, w)| w * p[0].powi(i as i32) * p[1].powi(j as i32)).sum();
                assert!((num - exact).abs() < 1e-14, "square degree {d}: x^{i} y^{j}");
            }
        }
    }
    assert_eq!(quadrature::triangle(2).unwrap().len(), 3);
    assert_eq!(quadrature::quadrilateral(3).unwrap().len(), 4);
    assert!(matches!(quadrature::triangle(7), Err(Error::Input { .. })));
}

fn square_q4() -> (Vec<[f64; 2]>, Vec<usize>) {
    let m = rect(ElementKind::Q4, [2.0, 1.0], [2, 1]);
    (m.nodes().to_vec(), (0..m.n_cells()).flat_map(|e| m.cell(e).to_vec()).collect())
}

#[test]
fn inverted_and_degenerate_elements_are_input_errors_naming_the_element() {
    let (nodes, mut cells) = square_q4();
    cells[4..8].reverse(); // cell 1 clockwise
    let e = Mesh::new("(test)", ElementKind::Q4, nodes.clone(), cells, BTreeMap::new()).unwrap_err();
    let (field, _, reason) = field_of(&e);
    assert_eq!(e.exit_code(), 2);
    assert!(field == "cells[1]" && reason.contains("inverted"), "{e}");
    // A triangle with three collinear nodes.
    let tri = vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]];
    let e = Mesh::new("(test)", ElementKind::T3, tri, vec![0, 1, 3, 0, 1, 2], BTreeMap::new()).unwrap_err();
    let (field, _, reason) = field_of(&e);
    assert!(field == "cells[1]" && reason.contains("degenerate"), "{e}");
    // A node moved so that one element folds over.
    let m = rect(ElementKind::Q4, [2.0, 2.0], [2, 2]);
    let mut moved = m.nodes().to_vec();
    let centre = m.untagged_nodes()[0];
    moved[centre] = [2.5, 2.5];
    let (field, ..) = field_of(&m.with_nodes(moved).unwrap_err());
    assert!(field.starts_with("cells["), "{field}");
}

#[test]
fn unknown_tags_are_input_errors_naming_the_tag() {
    let m = rect(ElementKind::T3, [1.0, 1.0], [2, 2]);
    let loads = Loads { dirichlet: vec![Dirichlet::components("nope", Some(0.0), None)], ..Default::default() };
    let e = Solver::new(m.clone(), loads, None).err().unwrap();
    let (field, value, reason) = field_of(&e);
    assert!(field == "tag" && value == "nope" && reason.contains("bottom, left, right, top"), "{e}");
    let loads = Loads {
        pressure: vec![Pressure { tag: "hole".into(), p: 1.0, follower: false, ramp: false }],
        ..Default::default()
    };
    let (_, value, _) = field_of(&Solver::new(m, loads, None).err().unwrap());
    assert_eq!(value, "hole");
}

#[test]
fn conflicting_dirichlet_values_are_input_errors_naming_the_node_and_both_tags() {
    let m = rect(ElementKind::Q4, [1.0, 1.0], [2, 2]);
    // Node 0 is on `left` (u_x = 0) and on `bottom` (u_x = 0.1).
    let loads = Loads {
        dirichlet: vec![
            Dirichlet::components("left", Some(0.0), None),
            Dirichlet::components("bottom", Some(0.1), Some(0.0)),
        ],
        ..Default::default()
    };
    let e = Solver::new(m.clone(), loads, None).err().unwrap();
    let (field, value, reason) = field_of(&e);
    assert!(value == "node 0" && reason.contains("`left`") && reason.contains("`bottom`"), "{e}");
    assert_eq!(field, "dirichlet[bottom]");
    // Equal values on a shared node are fine, and so are different components.
    let loads = Loads {
        dirichlet: vec![
            Dirichlet::components("left", Some(0.0), None),
            Dirichlet::components("bottom", Some(0.0), Some(0.0)),
        ],
        ..Default::default()
    };
    assert!(Solver::new(m, loads, None).is_ok());
}
