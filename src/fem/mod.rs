//! The macro finite-element layer: 2D plane-strain statics in the total Lagrangian form, with
//! T3, T6, Q4, Q8, Q9 elements, Newton with a sparse LU (faer), and load stepping with cut-back.
//! It reaches materials only through [`crate::material::MaterialBatch`] (one material point per
//! Gauss point, in the order of [`Space`]), so an REV batch and an analytic law are alike here.
//!
//! Layer rule: this module imports only `crate::material`, `crate::math` and `crate::error`.

pub mod bc;
pub mod element;
pub mod lu;
pub mod mesh;
pub mod norms;
pub mod quadrature;
pub mod solver;
pub mod space;

pub use bc::{BodyForce, Dirichlet, DirichletSpec, Loads, Prescribed, Pressure, VectorField};
pub use element::ElementKind;
pub use mesh::{BoundaryTag, Diagonal, Mesh, Rectangle};
pub use norms::error_norms;
pub use solver::{AcceptedStep, Criterion, NewtonReport, NewtonSettings, Reaction, Solver, State, Stepping};
pub use space::Space;
