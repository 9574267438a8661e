//! How long work reports where it stands, without printing: the library calls these, the
//! application layer draws them (indicatif bars on stderr); [`Silent`] ignores them.

/// A sink for progress reports.
pub trait Progress: Sync {
    /// The amount of work, in the caller's units (steps, samples).
    fn set_length(&self, _n: u64) {}
    fn set_position(&self, _k: u64) {}
    fn inc(&self, _k: u64) {}
    /// What is being done now.
    fn message(&self, _m: &str) {}
    /// A notice that the user should see and the outputs should record (e.g. a tangent written
    /// as NaN); the application prints it.
    fn warn(&self, _m: &str) {}
    /// A line of the run's log (one per FE² step, say); the application prints it.
    fn note(&self, _m: &str) {}
    /// A printer of log lines that outlives the borrow of `self` (for observers that a solver
    /// keeps); by default it prints nothing.
    fn printer(&self) -> std::sync::Arc<dyn Fn(&str) + Send + Sync> {
        std::sync::Arc::new(|_| {})
    }
}

/// Progress that goes nowhere.
pub struct Silent;

impl Progress for Silent {}
