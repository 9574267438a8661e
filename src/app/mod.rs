//! The application layer: whole runs with their files (a scene end to end, ensembles, the
//! bench), progress bars and printing. The CLI (`main.rs`) and the Python module are thin
//! shells over these calls.

pub mod alloc;
pub mod bands;
pub mod bench;
pub mod condense;
pub mod ensemble;
pub mod environment;
pub mod fe2;
pub mod fields;
pub mod memory;
pub mod points;
pub mod probe;
pub mod progress;
pub mod report;
pub mod run;
pub mod signals;

/// Runs `f` on a pool of its own with `threads` threads (None: on the current pool, rayon's
/// global one unless the caller installed another; `RAYON_NUM_THREADS` sizes it). The run's
/// parallel loops, nested ones included, use that pool: no process-wide setting is changed.
/// `source` and `field` name the option in the error of a count outside [1, 1024].
pub fn on_threads<T: Send>(
    threads: Option<usize>,
    (source, field): (&str, &str),
    f: impl FnOnce() -> crate::Result<T> + Send,
) -> crate::Result<T> {
    let Some(n) = threads else { return f() };
    if !(1..=1024).contains(&n) {
        return Err(crate::Error::input(source, field, n, "must be in [1, 1024]"));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| crate::Error::Runtime(format!("thread pool: {e}")))?
        .install(f)
}
