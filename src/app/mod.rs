//! The application layer: whole runs with their files (a scene end to end, ensembles, the
//! bench), progress bars and printing. The CLI (`main.rs`) and the Python module are thin
//! shells over these calls.

pub mod alloc;
pub mod bench;
pub mod condense;
pub mod ensemble;
pub mod environment;
pub mod fe2;
pub mod memory;
pub mod points;
pub mod probe;
pub mod progress;
pub mod report;
pub mod run;
pub mod signals;

/// Sets the number of threads of the global pool (None: RAYON_NUM_THREADS, else all cores).
pub fn set_threads(threads: Option<usize>) -> crate::Result<()> {
    let Some(n) = threads else { return Ok(()) };
    if !(1..=1024).contains(&n) {
        return Err(crate::Error::input("(command line)", "--threads", n, "must be in [1, 1024]"));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .map_err(|e| crate::Error::Runtime(format!("thread pool: {e}")))
}
