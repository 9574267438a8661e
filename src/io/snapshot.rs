//! Complete REV snapshots: JSON (readable, exact float round trip) and a compact binary form
//! (bincode). Both restore bit for bit, checked as packings are; the scratch is rebuilt on load.

use crate::dem::Simulation;
use crate::error::{Error, Result};

/// JSON snapshot of the whole state.
pub fn to_json(sim: &Simulation) -> Result<String> {
    serde_json::to_string(sim).map_err(|e| Error::Runtime(format!("snapshot: {e}")))
}

/// Restores a JSON snapshot.
pub fn from_json(text: &str) -> Result<Simulation> {
    let mut sim: Simulation =
        serde_json::from_str(text).map_err(|e| Error::input("(snapshot)", "state", "", &e.to_string()))?;
    crate::dem::validate::validate_state(&sim, "(snapshot)")?;
    sim.after_load();
    Ok(sim)
}

/// Compact binary snapshot (little-endian bincode of the same fields).
pub fn to_bytes(sim: &Simulation) -> Result<Vec<u8>> {
    bincode::serialize(sim).map_err(|e| Error::Runtime(format!("snapshot: {e}")))
}

/// Restores a binary snapshot.
pub fn from_bytes(bytes: &[u8]) -> Result<Simulation> {
    let mut sim: Simulation =
        bincode::deserialize(bytes).map_err(|e| Error::input("(snapshot)", "state", "", &e.to_string()))?;
    crate::dem::validate::validate_state(&sim, "(snapshot)")?;
    sim.after_load();
    Ok(sim)
}
