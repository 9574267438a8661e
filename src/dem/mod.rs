//! Micro scale: 2D discs in a periodic cell or a box of rigid walls (DESIGN.md §1, `dem/`).
//!
//! `Simulation::step` runs the stages, each in its own file: [`gear`] predict →
//! [`neighbours`] (only past the Verlet skin) → [`forces`] → [`walls`] (wall boxes only) →
//! [`gear`] correct → [`cell`] control.

pub mod cell;
pub mod contact;
pub mod forces;
pub mod gear;
pub mod measure;
pub mod neighbours;
pub mod particles;
pub mod prepare;
pub mod sim;
pub mod walls;

pub use cell::{Cell, Comp, Control};
pub use contact::ContactLaw;
pub use measure::{measure, Measure};
pub use particles::Particles;
pub use sim::{Boundary, Simulation};
