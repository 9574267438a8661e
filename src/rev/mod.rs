//! The REV as a material point: driving and relaxing it ([`drive`]), the paper's tangent
//! ([`tangent`]), loading paths with outputs ([`path`]), the onset of det Q ≤ 0 ([`onset`]),
//! and the REV behind the `Material` interface ([`material`]).

pub mod adaptive;
pub mod drive;
pub mod material;
pub mod onset;
pub mod path;
pub mod probe;
pub mod tangent;
