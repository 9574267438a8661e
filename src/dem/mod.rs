//! Micro scale: 2D discs in a periodic cell or a box of rigid walls.
//!
//! `Simulation::step` runs the stages, each in its own file: `gear` predict →
//! [`neighbours`] (only past the Verlet skin) → `forces` → `walls` (wall boxes only) →
//! `gear` correct → [`cell`] control. The kernels (`gear`, `forces`, `walls`, `isa`) are
//! internal: they are reached through [`Simulation`]. [`Simulation`] is the persistent state; the scratch of a
//! step is a [`Workspace`] owned by the caller.

pub mod cell;
pub mod condensed;
pub mod contact;
pub mod equilibrium;
pub(crate) mod forces;
pub(crate) mod gear;
pub(crate) mod isa;
pub mod measure;
pub mod neighbours;
pub(crate) mod particles;
pub mod predict;
pub mod prepare;
pub mod sim;
pub(crate) mod stiffness;
pub(crate) mod validate;
pub(crate) mod walls;
pub(crate) mod workspace;

pub use cell::{Cell, Comp, Control};
pub use condensed::{Condensed, CondensedOptions, CondensedReport, CondensedScratch, LinearResponse};
pub use contact::ContactLaw;
pub use equilibrium::{equilibrate, Equilibrium};
pub use measure::{measure, Measure};
pub use particles::{NetForces, Particles};
pub use sim::{Boundary, Simulation};
pub use stiffness::Sliding;
pub use workspace::Workspace;
