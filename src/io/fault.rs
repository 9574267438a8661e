//! Fault injection for the robustness tests: a [`Spec`] `KIND:FILE[:N]` (the application
//! reads it from `FEMXDEM_FAULT`) makes the N-th write (1 by default) to the file named `FILE` fail half-way:
//!
//! - `kill`: the process aborts after half the bytes reach the disk, as a SIGKILL during the
//!   write would leave it (no destructor, no clean-up, no message);
//! - `enospc`: the write fails with the operating system's "No space left on device".
//!
//! `FILE` is a file name (no folder): a table's final name (`reaction.csv`, `path.csv`, …; one
//! write is one flush of its rows) or an atomically written file (`checkpoint.bin`,
//! `checkpoint.json`, `final.json`, a saved batch, …). Unarmed, a write pays one check of a
//! value set once.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

/// What a matching write does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    Kill,
    NoSpace,
}

/// An injected fault: `fault` at the `nth` write to files named `file`.
#[derive(Debug)]
pub struct Spec {
    pub fault: Fault,
    pub file: String,
    pub nth: u64,
    /// Writes to `file` so far.
    seen: AtomicU64,
}

static SPEC: OnceLock<Spec> = OnceLock::new();

/// Parses `KIND:FILE[:N]`; the error says what is wrong.
pub fn parse(v: &str) -> Result<Spec, String> {
    let mut it = v.splitn(3, ':');
    let fault = match it.next().unwrap_or("") {
        "kill" => Fault::Kill,
        "enospc" => Fault::NoSpace,
        other => return Err(format!("kind `{other}` is neither kill nor enospc")),
    };
    let file = it.next().filter(|f| !f.is_empty()).ok_or("no FILE")?.to_string();
    let nth = it.next().map_or(Some(1), |n| n.parse().ok().filter(|&n| n >= 1));
    let nth = nth.ok_or("N must be an integer >= 1")?;
    Ok(Spec { fault, file, nth, seen: AtomicU64::new(0) })
}

/// Arms `spec` for the rest of the process (the application reads it from `FEMXDEM_FAULT`,
/// `app::environment`); false if one was armed already.
pub fn install(spec: Spec) -> bool {
    SPEC.set(spec).is_ok()
}

/// The fault to inject into this write to `path` (named by its final file name), if any.
pub fn at_write(path: &Path) -> Option<Fault> {
    let s = SPEC.get()?;
    if path.file_name()?.to_str()? != s.file {
        return None;
    }
    (s.seen.fetch_add(1, Ordering::SeqCst) + 1 == s.nth).then_some(s.fault)
}

/// Writes the first half of `bytes` with `write`, then aborts (`Kill`) or returns the
/// "No space left on device" error (`NoSpace`).
pub fn inject(fault: Fault, bytes: &[u8], write: impl FnOnce(&[u8]) -> std::io::Result<()>) -> std::io::Error {
    let half = &bytes[..bytes.len() / 2];
    match fault {
        Fault::Kill => {
            let _ = write(half);
            std::process::abort()
        }
        Fault::NoSpace => match write(half) {
            Err(e) => e,
            Ok(()) => std::io::Error::from_raw_os_error(28),
        },
    }
}
