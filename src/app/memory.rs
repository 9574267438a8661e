//! The memory a run may use, and the refusal of inputs that would need more. Before a problem or
//! a batch is allocated, its size is estimated (`fem::Solver::estimate_bytes`,
//! `rev::material::RevMaterial::estimate_bytes`, [`batch_bytes`]); an estimate above the memory
//! the process may use is an input error naming the field and both figures, never an abort.
//!
//! The memory the process may use is the least of:
//! - its address-space limit (`ulimit -v`, "Max address space" in `/proc/self/limits`) less
//!   the address space it already maps (`VmSize` in `/proc/self/status`);
//! - its cgroup's limit less its cgroup's usage (`memory.max` − `memory.current`, cgroup v2; or
//!   `memory.limit_in_bytes` − `memory.usage_in_bytes`, v1);
//! - the machine's available memory (`MemAvailable` in `/proc/meminfo`).
//!
//! Where none of these can be read (another OS), nothing is refused. An estimate is refused when
//! [`MARGIN`] times it exceeds that memory: the estimates count the large arrays, not the
//! allocator's slack, thread stacks or transient copies.

use crate::error::{Error, Result};

/// The factor by which an estimate must fit in the memory the process may use.
pub const MARGIN: f64 = 1.5;

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path).ok()
}

/// A `key: value kB` line of a /proc file, in bytes.
fn kb_field(text: &str, key: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with(key))?;
    let v: u64 = line[key.len()..].trim_start_matches(':').split_whitespace().next()?.parse().ok()?;
    Some(v * 1024)
}

/// The soft "Max address space" limit of `/proc/self/limits` (None when unlimited).
fn address_space_limit() -> Option<u64> {
    let t = read("/proc/self/limits")?;
    let line = t.lines().find(|l| l.starts_with("Max address space"))?;
    line["Max address space".len()..].split_whitespace().next()?.parse().ok()
}

fn number(path: &str) -> Option<u64> {
    read(path)?.trim().parse().ok()
}

/// Bytes left under the cgroup's memory limit (None when unlimited or unknown).
fn cgroup_left() -> Option<u64> {
    let v2 = number("/sys/fs/cgroup/memory.max").zip(number("/sys/fs/cgroup/memory.current"));
    let v1 = || {
        number("/sys/fs/cgroup/memory/memory.limit_in_bytes")
            .filter(|&l| l < (1 << 60))
            .zip(number("/sys/fs/cgroup/memory/memory.usage_in_bytes"))
    };
    v2.or_else(v1).map(|(limit, used)| limit.saturating_sub(used))
}

/// The memory this process may still allocate, in bytes (see the module doc); None when the
/// system tells nothing.
pub fn available() -> Option<u64> {
    let status = read("/proc/self/status");
    let mapped = status.as_deref().and_then(|s| kb_field(s, "VmSize")).unwrap_or(0);
    let address = address_space_limit().map(|l| l.saturating_sub(mapped));
    let machine = read("/proc/meminfo").and_then(|m| kb_field(&m, "MemAvailable"));
    [address, cgroup_left(), machine].into_iter().flatten().min()
}

/// Bytes, for a person: `12.3 GB`.
pub fn human(bytes: f64) -> String {
    let units = ["bytes", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut v = bytes;
    let mut k = 0;
    while v >= 1000.0 && k + 1 < units.len() {
        v /= 1000.0;
        k += 1;
    }
    if k == 0 {
        format!("{v:.0} {}", units[k])
    } else {
        format!("{v:.1} {}", units[k])
    }
}

/// Refuses an input whose estimated memory `bytes` (what `field` of `file` asks for, described
/// by `what`) does not fit, with [`MARGIN`], in the memory the process may use.
pub fn check(file: &str, field: &str, value: impl std::fmt::Display, what: &str, bytes: f64) -> Result<()> {
    check_against(available(), file, field, value, what, bytes)
}

/// As [`check`] against a given amount of memory (None: no limit known).
pub fn check_against(
    avail: Option<u64>,
    file: &str,
    field: &str,
    value: impl std::fmt::Display,
    what: &str,
    bytes: f64,
) -> Result<()> {
    let Some(avail) = avail else { return Ok(()) };
    if bytes * MARGIN <= avail as f64 {
        return Ok(());
    }
    Err(Error::input(
        file,
        field,
        value,
        &format!(
            "{what} needs about {} of memory (estimate); this process may use {} (the least of its address-space \
             limit, its cgroup's limit and the machine's available memory; an estimate must fit {MARGIN}x)",
            human(bytes),
            human(avail as f64)
        ),
    ))
}

/// The memory of a batch of `n` points of an analytic law: the point, its four tangents (trial
/// and committed, Newton's and the analysis one) and the arrays of one evaluation.
pub fn batch_bytes(n: usize, point_bytes: usize) -> f64 {
    let tangent = std::mem::size_of::<Option<crate::math::Tensor4>>();
    n as f64 * (point_bytes + 4 * tangent + 2 * std::mem::size_of::<crate::math::Tensor4>() + 64) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_estimate_above_the_limit_is_an_input_error_naming_both() {
        let e = check_against(Some(1_000_000_000), "f", "n", 5, "5 points", 2e9).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let m = e.to_string();
        assert!(m.contains("`n` = 5") && m.contains("2.0 GB") && m.contains("1.0 GB"), "{m}");
        assert!(check_against(Some(1_000_000_000), "f", "n", 5, "x", 6e8).is_ok());
        assert!(check_against(None, "f", "n", 5, "x", 1e30).is_ok());
    }

    #[test]
    fn this_machine_tells_its_memory() {
        // Linux has /proc/meminfo; the figure is positive and below 2^50 bytes.
        if std::path::Path::new("/proc/meminfo").exists() {
            let a = available().expect("a figure");
            assert!(a > 0 && a < (1u64 << 50), "{a}");
        }
        assert_eq!(human(1.5e9), "1.5 GB");
        assert_eq!(human(512.0), "512 bytes");
    }
}
