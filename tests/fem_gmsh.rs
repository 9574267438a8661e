//! The Gmsh reader: the shipped example mesh reads with its tags and passes a patch test;
//! bad files are input errors naming the file and what is wrong.

use femxdem::fem::{Dirichlet, ElementKind, Loads, Solver, Stepping};
use femxdem::io::gmsh;
use femxdem::material::{Batch, MaterialBatch, NeoHookean};
use femxdem::Error;
use std::path::{Path, PathBuf};

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/meshes/plate_hole.msh")
}

#[test]
fn the_example_mesh_reads_with_its_tags() {
    let mesh = gmsh::read(&example()).unwrap();
    assert_eq!(mesh.kind(), ElementKind::T6);
    assert!(mesh.n_cells() > 100 && mesh.n_cells() < 500, "{} cells", mesh.n_cells());
    let names: Vec<&str> = mesh.tags().keys().map(|s| s.as_str()).collect();
    assert_eq!(names, ["bottom", "hole", "left", "right", "top"]);
    // Corners belong to both of their edges; the hole is a circle of radius 0.2 about (0.5, 0.5).
    let (bottom, left) = (mesh.tag("bottom").unwrap(), mesh.tag("left").unwrap());
    assert!(bottom.nodes.iter().any(|n| left.nodes.contains(n)));
    for &n in &mesh.tag("hole").unwrap().nodes {
        let x = mesh.nodes()[n];
        assert!(((x[0] - 0.5).hypot(x[1] - 0.5) - 0.2).abs() < 1e-9);
    }
    // Outward normals: the bottom edges run in +x (body on their left).
    for f in &bottom.facets {
        assert!(mesh.nodes()[f[1]][0] > mesh.nodes()[f[0]][0]);
    }
}

#[test]
fn a_patch_test_passes_on_the_example_mesh() {
    let mesh = gmsh::read(&example()).unwrap();
    let h = [[0.1, 0.05], [-0.03, -0.08]];
    let dirichlet = ["left", "right", "bottom", "top", "hole"].iter().map(|t| Dirichlet::grad(t, h)).collect();
    let mut s = Solver::new(mesh.clone(), Loads { dirichlet, ..Default::default() }, None).unwrap();
    let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; s.n_points()]);
    s.run(&mut batch as &mut dyn MaterialBatch, &Stepping::default(), |_, _, _| Ok(())).unwrap();
    let mut err: f64 = 0.0;
    for (n, x) in mesh.nodes().iter().enumerate() {
        err = err.max((s.displacement()[2 * n] - (h[0][0] * x[0] + h[0][1] * x[1])).abs());
        err = err.max((s.displacement()[2 * n + 1] - (h[1][0] * x[0] + h[1][1] * x[1])).abs());
    }
    let fe = [1.1, 0.05, -0.03, 0.92];
    for f in s.deformation_gradients() {
        let f = femxdem::math::flat(f);
        for c in 0..4 {
            err = err.max((f[c] - fe[c]).abs());
        }
    }
    assert!(err < 1e-12, "{err:e}");
}

fn input_error(text: &str) -> String {
    let path = std::env::temp_dir().join(format!("femxdem_gmsh_{}_{}.msh", std::process::id(), text.len()));
    std::fs::write(&path, text).unwrap();
    let e = gmsh::read(&path).unwrap_err();
    std::fs::remove_file(&path).ok();
    assert!(matches!(e, Error::Input { .. }) && e.exit_code() == 2, "{e}");
    let msg = e.to_string();
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    msg
}

const NODES: &str = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 5 1 5\n2 1 0 5\n1\n2\n3\n4\n5\n\
0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 0\n$EndNodes\n";

#[test]
fn bad_files_are_input_errors_naming_the_file() {
    let e = gmsh::read(Path::new("/nonexistent/mesh.msh")).unwrap_err();
    assert!(matches!(e, Error::Input { .. }) && e.to_string().contains("/nonexistent/mesh.msh"), "{e}");
    let msg = input_error("not a mesh");
    assert!(msg.contains("MSH"), "{msg}");
    let mixed = format!("{NODES}$Elements\n2 2 1 2\n2 1 2 1\n1 1 2 5\n2 1 3 1\n2 1 2 3 4\n$EndElements\n");
    let msg = input_error(&mixed);
    assert!(msg.contains("mixed"), "{msg}");
    let lines = format!("{NODES}$Elements\n1 1 1 1\n1 1 1 1\n1 1 2\n$EndElements\n");
    let msg = input_error(&lines);
    assert!(msg.contains("no 2D elements"), "{msg}");
    let tri9 = format!("{NODES}$Elements\n1 1 1 1\n2 1 20 1\n1 1 2 3 4 5 1 2 3 4\n$EndElements\n");
    let msg = input_error(&tri9);
    assert!(msg.contains("unsupported"), "{msg}");
}

/// Node tags are the file's own, whatever their order: a `$Nodes` block listed out of tag order
/// gives the same cells (by their corner coordinates) as the sorted one; `mshio` alone reads a
/// dense block's tags as min, min + 1, … and would move coordinates between nodes.
#[test]
fn node_tags_listed_out_of_order_keep_their_coordinates() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/bad/data/square_2x2.msh");
    let text = std::fs::read_to_string(&root).unwrap();
    let (head, rest) = text.split_once("$Nodes\n").unwrap();
    let (nodes, tail) = rest.split_once("$EndNodes\n").unwrap();
    let lines: Vec<&str> = nodes.lines().collect();
    let n = lines.len() - 2;
    let k = n / 2;
    let (tags, xyz) = (&lines[2..2 + k], &lines[2 + k..]);
    let order: Vec<usize> = (0..k).rev().collect();
    let shuffled: Vec<&str> =
        lines[..2].iter().copied().chain(order.iter().map(|&i| tags[i])).chain(order.iter().map(|&i| xyz[i])).collect();
    let moved = format!("{head}$Nodes\n{}\n$EndNodes\n{tail}", shuffled.join("\n"));
    let path = std::env::temp_dir().join(format!("femxdem_gmsh_order_{}.msh", std::process::id()));
    std::fs::write(&path, moved).unwrap();
    let cells = |m: &femxdem::fem::Mesh| {
        let mut v: Vec<Vec<[u64; 2]>> =
            (0..m.n_cells()).map(|e| m.cell(e).iter().map(|&a| m.nodes()[a].map(|x| x.to_bits())).collect()).collect();
        v.sort();
        v
    };
    let (a, b) = (gmsh::read(&root).unwrap(), gmsh::read(&path).unwrap());
    std::fs::remove_file(&path).ok();
    assert_eq!(cells(&a), cells(&b));
}
