//! Helpers shared by the fem_* tests.
#![allow(dead_code)]

use femxdem::fem::{ElementKind, Mesh, Rectangle};
use rand::{Rng, SeedableRng};

pub const ALL: [ElementKind; 5] = [ElementKind::T3, ElementKind::T6, ElementKind::Q4, ElementKind::Q8, ElementKind::Q9];

/// Moves every node on no tag (the interior ones) by a random vector of at most `amp` times
/// the grid spacing `h`; the mesh is checked again (all Jacobians positive).
pub fn distorted(mesh: &Mesh, h: f64, amp: f64, seed: u64) -> Mesh {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut nodes = mesh.nodes().to_vec();
    for n in mesh.untagged_nodes() {
        nodes[n][0] += amp * h * rng.gen_range(-1.0..1.0);
        nodes[n][1] += amp * h * rng.gen_range(-1.0..1.0);
    }
    mesh.with_nodes(nodes).expect("the distortion keeps every element valid")
}

/// A structured rectangle mesh.
pub fn rect(kind: ElementKind, size: [f64; 2], cells: [usize; 2]) -> Mesh {
    Mesh::rectangle(&Rectangle::new(size, cells, kind)).unwrap()
}

pub fn mat_mul(a: [[f64; 2]; 2], x: [f64; 2]) -> [f64; 2] {
    [a[0][0] * x[0] + a[0][1] * x[1], a[1][0] * x[0] + a[1][1] * x[1]]
}
