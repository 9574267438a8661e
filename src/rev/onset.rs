//! The onset of loss of ellipticity along a path (first α with min det Q ≤ 0), located by
//! bisection between the tangent rows that bracket it.

use crate::dem::{Simulation, Workspace};
use crate::error::Result;
use crate::rev::path::{advance_steps, tangent_on_path, PathCursor, PathSpec};
use crate::rev::tangent::TangentRow;
use serde::{Deserialize, Serialize};

/// The onset: min det Q > 0 at `alpha_lo`, ≤ 0 at `alpha_hi` (equal when the first tangent is
/// already non-elliptic).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Onset {
    pub alpha_lo: f64,
    pub alpha_hi: f64,
    pub detq_lo: f64,
    pub detq_hi: f64,
    pub bisections: u32,
}

/// Watches the tangent rows of a run and locates the onset, by bisection on copies of the last
/// elliptic state when the scene asks for it. The run itself is not touched.
#[derive(Default)]
pub struct OnsetTracker {
    prev: Option<(Simulation, PathCursor, f64)>,
    pub onset: Option<Onset>,
}

impl OnsetTracker {
    /// A tracker that already knows the onset found before a checkpoint (if any).
    pub fn resumed(onset: Option<Onset>) -> Self {
        OnsetTracker { prev: None, onset }
    }
    pub fn observe(&mut self, sim: &Simulation, cur: &PathCursor, t: &TangentRow, spec: &PathSpec) -> Result<()> {
        if self.onset.is_some() || t.detq_min.is_nan() {
            return Ok(());
        }
        let alpha = sim.control.alpha;
        if t.detq_min > 0.0 {
            self.prev = Some((sim.clone(), *cur, t.detq_min));
            return Ok(());
        }
        let Some((mut lo_state, lo_cur, mut lo_detq)) = self.prev.take() else {
            self.onset = Some(Onset {
                alpha_lo: alpha,
                alpha_hi: alpha,
                detq_lo: t.detq_min,
                detq_hi: t.detq_min,
                bisections: 0,
            });
            return Ok(());
        };
        let (mut lo_k, mut hi_k, mut hi_detq) = (lo_cur.k, cur.k, t.detq_min);
        let mut done = 0;
        let mut ws = Workspace::default();
        for _ in 0..spec.tangent.bisect {
            if hi_k - lo_k <= 1 {
                break;
            }
            let mid = (lo_k + hi_k) / 2;
            let mut s = lo_state.clone();
            advance_steps(&mut s, &mut ws, cur, lo_k, mid)?;
            let tm = tangent_on_path(&s, spec)?;
            done += 1;
            if tm.detq_min > 0.0 {
                lo_k = mid;
                lo_detq = tm.detq_min;
                lo_state = s;
            } else {
                hi_k = mid;
                hi_detq = tm.detq_min;
            }
        }
        self.onset = Some(Onset {
            alpha_lo: cur.alpha_at(lo_k),
            alpha_hi: cur.alpha_at(hi_k),
            detq_lo: lo_detq,
            detq_hi: hi_detq,
            bisections: done,
        });
        Ok(())
    }
}
