//! FE²: Gauss points ↔ REVs. Which packing and which variant of the law each Gauss point gets
//! ([`plan`]), the batch of REV material points built from prepared states ([`rev_batch`]),
//! and per-cell maps of the Gauss-point fields, det Q among them ([`maps`]).

pub mod maps;
pub mod plan;
pub mod rev_batch;
