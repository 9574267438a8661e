//! Progress bars on stderr (indicatif), behind the library's `Progress` trait.

use crate::progress::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// An indicatif bar: hidden when stderr is not a terminal; warnings are printed either way.
pub struct Bar(pub ProgressBar);

impl Bar {
    pub fn new() -> Self {
        let b = ProgressBar::new(0);
        b.set_style(
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
                .unwrap_or(ProgressStyle::default_bar()),
        );
        Bar(b)
    }
    pub fn finish(&self) {
        self.0.finish_and_clear();
    }
}

impl Default for Bar {
    fn default() -> Self {
        Self::new()
    }
}

impl Progress for Bar {
    fn set_length(&self, n: u64) {
        self.0.set_length(n);
    }
    fn set_position(&self, k: u64) {
        self.0.set_position(k);
    }
    fn inc(&self, k: u64) {
        self.0.inc(k);
    }
    fn message(&self, m: &str) {
        self.0.set_message(m.to_string());
    }
    fn warn(&self, m: &str) {
        self.0.suspend(|| eprintln!("femxdem: warning: {m}"));
    }
    fn note(&self, m: &str) {
        self.0.suspend(|| eprintln!("{m}"));
    }
    fn printer(&self) -> std::sync::Arc<dyn Fn(&str) + Send + Sync> {
        let b = self.0.clone();
        std::sync::Arc::new(move |m| b.suspend(|| eprintln!("{m}")))
    }
}
