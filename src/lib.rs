//! femxdem: a FEM×DEM (FE²) solver for granular solids (Nitka, Bilbie, Combe, Dascalu &
//! Desrues). The micro scale is a 2D disc REV ([`dem`]), used as a material point ([`rev`]).

pub mod dem;
pub mod error;
pub mod io;
pub mod material;
pub mod math;
pub mod rev;

pub use error::{Error, Result};
