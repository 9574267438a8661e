//! The macro finite-element layer: 2D plane-strain statics in the total Lagrangian form, with
//! T3, T6, Q4, Q8, Q9 elements, Newton with a sparse LU (faer), and load stepping with cut-back.
//! It reaches materials only through [`crate::material::MaterialBatch`] (one material point per
//! Gauss point, in the order of [`Space`]), so an REV batch and an analytic law are alike here.
//!
//! Layer rule: this module imports only `crate::material`, `crate::math` and `crate::error`.
//!
//! A driver's view (compression of a block between platens, 4 load steps):
//! ```
//! use femxdem::fem::{Dirichlet, ElementKind, Loads, Mesh, Rectangle, Solver, Stepping};
//! use femxdem::material::{Batch, MaterialBatch, NeoHookean};
//! let mesh = Mesh::rectangle(&Rectangle::new([1.0, 2.0], [4, 8], ElementKind::Q8))?;
//! let loads = Loads {
//!     dirichlet: vec![
//!         Dirichlet::components("bottom", Some(0.0), Some(0.0)),
//!         Dirichlet::components("top", Some(0.0), Some(-0.1)),
//!     ],
//!     ..Default::default()
//! };
//! let mut solver = Solver::new(mesh, loads, Some(2))?; // 2×2 Gauss points, as YADE's Q8
//! let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; solver.n_points()]);
//! let steps = Stepping { steps: 4, ..Default::default() };
//! solver.run(&mut batch as &mut dyn MaterialBatch, &steps, |s, b, step| {
//!     // Outputs: s.gauss_points(), s.deformation_gradients(), s.stresses(), step.reactions;
//!     // a checkpoint: s.state(b)? (serde).
//!     assert!(step.reactions[1].force[1] < 0.0); // the top platen pushes down
//!     Ok(())
//! })?;
//! assert_eq!(solver.lambda(), 1.0);
//! # Ok::<(), femxdem::Error>(())
//! ```

pub mod bc;
pub(crate) mod checks;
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
pub use solver::{
    AcceptedStep, Criterion, Event, InStep, Iterate, Iteration, NewtonReport, NewtonSettings, Observer, Reaction,
    SavedIterate, Solver, State, StepHooks, Stepping,
};
pub use space::Space;
