//! Input and output: scenes (JSON, validated), packings, checkpoints, result tables (CSV),
//! VTU fields; files that readers take as finished are written atomically.

pub mod atomic;
pub mod checkpoint;
pub mod csv;
pub mod json;
pub mod packing;
pub mod scene;
pub mod snapshot;
pub mod vtu;
