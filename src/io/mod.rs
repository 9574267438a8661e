//! Input and output: scenes and FE² problems (JSON, validated), packings, meshes (Gmsh MSH
//! 4.1), checkpoints, result tables (CSV), VTU fields; files that readers take as finished are
//! written atomically.

pub mod atomic;
pub mod checkpoint;
pub mod csv;
pub(crate) mod fault;
pub mod gmsh;
pub mod json;
pub mod lab_state;
pub mod manifest;
pub mod packing;
pub mod problem;
pub mod rev_spec;
pub mod scene;
pub mod seal;
pub mod snapshot;
pub mod vtu;
