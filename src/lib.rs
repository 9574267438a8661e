//! femxdem: a FEM×DEM (FE²) solver for granular solids (Nitka, Bilbie, Combe, Dascalu &
//! Desrues). The micro scale is a 2D disc REV ([`dem`]), used as a material point ([`rev`])
//! through the [`material`] seam.
//!
//! Layers, from the ground up (each imports only what its row of `tests/layers.rs` allows):
//! `math`, `error`, `progress`, `diff` → `dem` → `material` → `rev` → `fem` → `fe2` → `io` →
//! `app`. The entry points — an REV run ([`app::run::run_scene`]), a batch of material points
//! ([`material::MaterialBatch`]), an FE² run ([`fe2::run::run`], or [`app::fe2::run_problem`]
//! with the CLI's files) — and their types are in [`prelude`].

// `!(x > 0.0)` is deliberate throughout: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod app;
pub mod dem;
pub(crate) mod diff;
pub mod error;
pub mod fe2;
pub mod fem;
pub mod io;
pub mod material;
pub mod math;
pub mod progress;
/// The Python module (feature "python"): a thin shell over `app::points`.
#[cfg(feature = "python")]
mod python;
pub mod rev;

pub use error::{Error, Result};

/// The types of the entry points: `use femxdem::prelude::*;`.
pub mod prelude {
    pub use crate::app::fe2::{run_problem, Fe2Options, Fe2Summary};
    pub use crate::app::run::{run_scene, RunOptions, RunSummary};
    pub use crate::dem::{Boundary, Simulation};
    pub use crate::error::{Error, Result};
    pub use crate::fe2::run::{Checkpointer, Fe2Events, History, StepDone};
    pub use crate::fem::{Dirichlet, ElementKind, Loads, Mesh, Rectangle, Solver, Stepping};
    pub use crate::io::problem::Problem;
    pub use crate::io::scene::Scene;
    pub use crate::material::{Batch, LinearElastic, Material, MaterialBatch, NeoHookean, Want};
    pub use crate::math::{Mat2, Tensor4};
    pub use crate::progress::{Progress, Silent};
    pub use crate::rev::material::RevMaterial;
}
