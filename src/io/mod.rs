//! Input and output: scenes (JSON), packings (JSON), result tables (CSV).

pub mod csv;
pub mod packing;
pub mod scene;
pub mod snapshot;
pub mod vtu;
