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

/// What the pair loop reads of one disc at the predicted state, in one 64-byte line: the lab
/// position `x = P s`, velocity `v = Ṗ s + P ṡ`, radius `r` and `ω·r`. One line per disc instead
/// of four columns lets a pair's two discs be read with two vector loads each.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(64))]
pub struct Kin {
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub r: f64,
    /// `ω·r`, the disc's share of the slip rate at a contact.
    pub wr: f64,
    pad: [f64; 2],
}

impl Kin {
    /// The lab position.
    #[inline(always)]
    pub fn pos(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }
    /// The lab velocity.
    #[inline(always)]
    pub fn vel(&self) -> Vec2 {
        Vec2::new(self.vx, self.vy)
    }
    /// Sets the position and velocity.
    #[inline(always)]
    pub fn set_motion(&mut self, x: Vec2, v: Vec2) {
        (self.x, self.y, self.vx, self.vy) = (x.x, x.y, v.x, v.y);
    }
}

/// Per-step scratch.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    /// The discs' lab kinematics at the predicted state.
    pub kin: Vec<Kin>,
    /// The largest radius, read by the predictor of this step.
    pub rmax: f64,
    pub bins: BinScratch,
    /// Stage timers, when asked for (`femxdem bench`): off, they cost nothing.
    pub timers: Option<StageTimers>,
    /// The condensed tangent's last pattern and symbolic factorisation (reused while an REV's
    /// contact network keeps its pattern).
    pub condensed: CondensedScratch,
}

impl Workspace {
    /// A workspace whose steps are timed by stage.
    pub fn timed() -> Self {
        Workspace { timers: Some(StageTimers::default()), ..Default::default() }
    }
    /// Sizes the buffers for `n` discs (a no-op when they fit).
    #[inline]
    pub fn fit(&mut self, n: usize) {
        if self.kin.len() != n {
            self.kin.resize(n, Kin::default());
        }
    }
}

/// Scratch of the condensation: the last pattern of K and its symbolic factorisation, reused
/// while the network keeps its pattern.
#[derive(Clone, Debug, Default)]
pub struct CondensedScratch {
    pub(crate) col_ptr: Vec<usize>,
    pub(crate) row_idx: Vec<usize>,
    pub(crate) lu: Option<faer::sparse::linalg::solvers::SymbolicLu<usize>>,
    pub(crate) llt: Option<faer::sparse::linalg::solvers::SymbolicLlt<usize>>,
    /// Symbolic analyses done (for the tests of the reuse).
    pub analyses: u64,
}
