//! Fault injection for the robustness tests (issue 13 §4): `FEMXDEM_FAULT=KIND:FILE[:N]`
//! makes the N-th write (1 by default) to the file named `FILE` fail half-way:
//!
//! - `kill`: the process aborts after half the bytes reach the disk, as a SIGKILL during the
//!   write would leave it (no destructor, no clean-up, no message);
//! - `enospc`: the write fails with the operating system's "No space left on device".
//!
//! `FILE` is a file name (no folder): a table's final name (`reaction.csv`, `path.csv`, …; one
//! write is one flush of its rows) or an atomically written file (`checkpoint.bin`,
//! `checkpoint.json`, `final.json`, a saved batch, …). Unset, a write pays one check of a
//! value read once.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

/// What a matching write does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    Kill,
    NoSpace,
}

struct Spec {
    fault: Fault,
    file: String,
    nth: u64,
}

fn spec() -> Option<&'static Spec> {
    static SPEC: OnceLock<Option<Spec>> = OnceLock::new();
    SPEC.get_or_init(|| {
        let v = std::env::var("FEMXDEM_FAULT").ok()?;
        let mut it = v.splitn(3, ':');
        let fault = match it.next()? {
            "kill" => Fault::Kill,
            "enospc" => Fault::NoSpace,
            other => {
                eprintln!("warning: FEMXDEM_FAULT kind `{other}` is neither kill nor enospc; ignored");
                return None;
            }
        };
        let file = it.next().filter(|f| !f.is_empty())?.to_string();
        let nth = it.next().map_or(Some(1), |n| n.parse().ok().filter(|&n| n >= 1));
        let Some(nth) = nth else {
            eprintln!("warning: FEMXDEM_FAULT `{v}`: N must be an integer >= 1; ignored");
            return None;
        };
        Some(Spec { fault, file, nth })
    })
    .as_ref()
}

/// The fault to inject into this write to `path` (named by its final file name), if any.
pub fn at_write(path: &Path) -> Option<Fault> {
    static COUNT: AtomicU64 = AtomicU64::new(0);
    let s = spec()?;
    if path.file_name()?.to_str()? != s.file {
        return None;
    }
    (COUNT.fetch_add(1, Ordering::SeqCst) + 1 == s.nth).then_some(s.fault)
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
