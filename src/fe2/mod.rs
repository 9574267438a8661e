//! FE²: Gauss points ↔ REVs. Which packing and which variant of the law each Gauss point gets
//! ([`plan`]), the batch of REV material points built from prepared states ([`rev_batch`]),
//! per-cell maps of the Gauss-point fields, det Q among them (`maps`), and the FE² loop over
//! a solver and a material batch, with its events and checkpoints ([`run`]); the shear bands of
//! its Gauss-point fields ([`bands`]).

pub mod bands;
pub(crate) mod maps;
pub mod plan;
pub mod rev_batch;
pub mod run;
