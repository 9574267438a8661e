//! The REV as a material point: loading paths and scene runs; the tangent, the acoustic
//! tensor and the `Material` interface build on these.

pub mod bench;
pub mod ensemble;
pub mod material;
pub mod path;
pub mod run;
pub mod tangent;
