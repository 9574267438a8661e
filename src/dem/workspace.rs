//! Scratch of a step: lab kinematics, neighbour-search buffers, and the optional
//! stage timers. Holds no persistent meaning; one per thread serves any number of REVs.

use super::neighbours::BinScratch;
use crate::math::Vec2;

/// Wall-clock time spent in each stage of `Simulation::step`, in seconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimers {
    pub predict: f64,
    pub neighbours: f64,
    pub forces: f64,
    pub correct: f64,
    pub control: f64,
}

impl StageTimers {
    pub fn total(&self) -> f64 {
        self.predict + self.neighbours + self.forces + self.correct + self.control
    }
}

/// Per-step scratch.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    /// Lab positions `x = P s` and velocities `v = Ṗ s + P ṡ` at the predicted state.
    pub x: Vec<Vec2>,
    pub v: Vec<Vec2>,
    pub bins: BinScratch,
    /// Stage timers, when asked for (`femxdem bench`): off, they cost nothing.
    pub timers: Option<StageTimers>,
}

impl Workspace {
    /// A workspace whose steps are timed by stage.
    pub fn timed() -> Self {
        Workspace { timers: Some(StageTimers::default()), ..Default::default() }
    }
    /// Sizes the buffers for `n` discs (a no-op when they fit).
    #[inline]
    pub fn fit(&mut self, n: usize) {
        if self.x.len() != n {
            self.x.resize(n, Vec2::zeros());
            self.v.resize(n, Vec2::zeros());
        }
    }
}
