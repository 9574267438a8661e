//! The application layer: whole runs with their files (a scene end to end, ensembles, the
//! bench), progress bars and printing. The CLI (`main.rs`) and the Python module are thin
//! shells over these calls.

pub mod bench;
pub mod ensemble;
pub mod progress;
pub mod report;
pub mod run;
