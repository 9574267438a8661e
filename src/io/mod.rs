//! Input and output: scenes (JSON), packings (JSON), result tables (CSV), meshes (Gmsh MSH 4.1).

pub mod csv;
pub mod gmsh;
pub mod packing;
pub mod scene;
pub mod snapshot;
pub mod vtu;
