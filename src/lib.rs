//! femxdem: a FEM×DEM (FE²) solver for granular solids (Nitka, Bilbie, Combe, Dascalu &
//! Desrues). The micro scale is a 2D disc REV ([`dem`]), used as a material point ([`rev`])
//! through the [`material`] seam.
//!
//! Layers, from the ground up (each imports only from the layers below it; `tests/layers.rs`
//! enforces it): `math`, `error`, `progress`, `diff` → `dem` → `material` → `rev` → `fem` → `fe2` →
//! `io` → `app`.

// `!(x > 0.0)` is deliberate throughout: a NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod app;
pub mod dem;
pub mod diff;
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
