//! Batches of material points (the Gauss points of a mesh): evaluated in parallel (rayon) into
//! preallocated arrays, committed and rolled back together, saved for a checkpoint. Every
//! point's answer depends on its own state only, so the results are bitwise identical for any
//! thread count; a failure is reported for the lowest-numbered failing point.

use super::{Counters, Material, Want};
use crate::error::{Error, Result};
use crate::math::{Mat2, Tensor4};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;

/// Whether a material point may run loops of its own in parallel, on the pool its batch runs on
/// (an REV's perturbation runs). The batch decides it per call ([`Par::nested`]); the answers do
/// not depend on it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Par {
    #[default]
    Serial,
    Parallel,
}

impl Par {
    /// `Parallel` when a call evaluates fewer points than the pool has threads, so that the
    /// threads the batch's own loop leaves idle serve the points' inner loops; `Serial` when
    /// every thread already has points (nesting would only add scheduling).
    pub fn nested(points: usize, threads: usize) -> Par {
        if points < threads {
            Par::Parallel
        } else {
            Par::Serial
        }
    }
}

/// Scratch kept between calls: a worker takes one for the points it evaluates and gives it back
/// when done, so a batch allocates at most one per thread that ever ran at once, not one per call.
struct Scratches<S>(Mutex<Vec<S>>);

impl<S: Default> Scratches<S> {
    fn lease(&self) -> Lease<'_, S> {
        let s = self.0.lock().unwrap_or_else(|e| e.into_inner()).pop().unwrap_or_default();
        Lease { s, pool: self }
    }
}

/// A scratch on loan from [`Scratches`], returned when dropped (an empty default left in its
/// place, which allocates nothing).
struct Lease<'a, S: Default> {
    s: S,
    pool: &'a Scratches<S>,
}

impl<S: Default> Drop for Lease<'_, S> {
    fn drop(&mut self) {
        let s = std::mem::take(&mut self.s);
        self.pool.0.lock().unwrap_or_else(|e| e.into_inner()).push(s);
    }
}

/// A set of material points, as the FE solver, FE² and the Python module see it. F and P are
/// [`Mat2`], the type every material computes with, so nothing is flattened or rebuilt per
/// point at this seam; B is flat, `B_iJkL` at `8i + 4J + 2k + L`.
///
/// Two neo-Hookean points, one stretched: P at the trial F and the tangent `B = ∂P/∂F`,
/// then the trial committed (an FE² step that converged; `rollback` discards it).
/// ```
/// use femxdem::prelude::*;
/// let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; 2]);
/// let f = [Mat2::identity(), Mat2::new(1.01, 0.0, 0.0, 1.0)];
/// let (mut p, mut b) = (vec![Mat2::zeros(); 2], vec![[0.0; 16]; 2]);
/// batch.evaluate(None, &f, Want::StressAndTangent, &mut p, &mut b)?;
/// assert_eq!(p[0], Mat2::zeros()); // no stress at F = I
/// assert!(p[1][(0, 0)] > 0.0 && b[1][0] > 0.0); // tension along x, and its stiffness B1111
/// batch.commit()?;
/// # Ok::<(), femxdem::Error>(())
/// ```
pub trait MaterialBatch: Send {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Evaluates the points `points` (all when `None`, in order) at `f[k]`, the k-th listed
    /// point's trial F, writing `p[k]` and, when the tangent is wanted, `b[k]`.
    fn evaluate(
        &mut self,
        points: Option<&[usize]>,
        f: &[Mat2],
        want: Want,
        p: &mut [Mat2],
        b: &mut [Tensor4],
    ) -> Result<()>;
    /// Computes every trial point's analysis tangent (see `Material::analysis_tangent`), in
    /// parallel; the det Q maps use it once committed.
    fn analyze(&mut self) -> Result<()>;
    /// Accepts every point's last trial. After an evaluation that failed (some points then hold
    /// new trials, others not) it commits nothing and says so: a [`Error::Runtime`].
    fn commit(&mut self) -> Result<()>;
    /// Discards every point's last trial.
    fn rollback(&mut self);
    /// `(min det Q, θ*)` of each point's last committed tangent (NaN before any).
    fn det_q(&self) -> Vec<(f64, f64)>;
    /// Material-point evaluations so far.
    fn evaluations(&self) -> u64;
    /// The points' [`Counters`], summed.
    fn counters(&self) -> Counters;
    /// Adaptive fidelity: audits the points whose last trial was predicted (none for points that
    /// do not predict). A fraction of them, chosen from `seed` and the point's index alone (the
    /// same for any thread count), at least one when any was predicted, runs its full model at
    /// its trial F; the report says whether an audit error exceeded its tolerance, in which case
    /// the caller rejects the increment and solves it again with predictions off.
    fn audit(&mut self, _seed: u64) -> Result<Audit> {
        Ok(Audit { run: self.len(), ..Audit::default() })
    }
    /// Allows (or forbids) answers from predictions in the evaluations that follow.
    fn allow_predictions(&mut self, _on: bool) {}
    /// Whether every evaluation starts from the committed states (not from an earlier trial),
    /// so that an evaluation at the same F after a restore gives the same answer: what a
    /// checkpoint inside a load step needs to resume its Newton iterate bit for bit.
    fn trials_from_committed(&self) -> bool {
        true
    }
    /// The committed states (and tangents) of every point, serialised.
    fn save(&self) -> Result<Vec<u8>>;
    /// Restores what [`MaterialBatch::save`] wrote; trials are discarded.
    fn restore(&mut self, bytes: &[u8]) -> Result<()>;
}

/// What an audit of an increment found (see [`MaterialBatch::audit`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Audit {
    /// Points whose trial was predicted, and that ran their full model.
    pub predicted: usize,
    pub run: usize,
    /// Predicted points run again with the full model, and their errors' mean and max (0
    /// when none).
    pub audited: usize,
    pub error_mean: f64,
    pub error_max: f64,
    /// Whether an audited error exceeded its point's tolerance.
    pub exceeded: bool,
    /// Whether the increment was then solved again with every point in full (its `predicted`
    /// is then 0).
    pub fallback: bool,
}

/// A uniform number in [0, 1) from `seed` and `i` (splitmix64): the audit's choice of points,
/// a function of the increment and the point alone.
pub fn audit_draw(seed: u64, i: usize) -> f64 {
    let mut z = seed ^ (i as u64).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

const FORMAT: &str = "femxdem-batch-4";

#[derive(Serialize, Deserialize)]
struct Saved {
    format: String,
    /// Each point's [`Material::identity`], as JSON text.
    identities: Vec<String>,
    points: Vec<Vec<u8>>,
    tangents: Vec<Option<Tensor4>>,
    analysis: Vec<Option<Tensor4>>,
}

/// A batch of points of one material type.
pub struct Batch<M: Material> {
    points: Vec<M>,
    /// Last tangent computed per point in the current trial, and at the last commit.
    trial_b: Vec<Option<Tensor4>>,
    committed_b: Vec<Option<Tensor4>>,
    /// Analysis tangents of the trial and at the last commit (preferred for det Q).
    trial_a: Vec<Option<Tensor4>>,
    committed_a: Vec<Option<Tensor4>>,
    evaluations: u64,
    /// The lowest point whose last evaluation failed, until the next successful evaluation
    /// or rollback: a commit then commits nothing.
    failed: Option<usize>,
    /// The workers' scratch, kept between calls.
    scratch: Scratches<M::Scratch>,
}

impl<M: Material> Batch<M> {
    pub fn new(points: Vec<M>) -> Self {
        let n = points.len();
        Batch {
            points,
            trial_b: vec![None; n],
            committed_b: vec![None; n],
            trial_a: vec![None; n],
            committed_a: vec![None; n],
            evaluations: 0,
            failed: None,
            scratch: Scratches(Mutex::new(Vec::new())),
        }
    }
    pub fn points(&self) -> &[M] {
        &self.points
    }
    /// The position of each listed point in the argument arrays (checked: in range, no repeats).
    fn slots(&self, points: Option<&[usize]>, nf: usize) -> Result<Vec<Option<usize>>> {
        let n = self.points.len();
        let mut slot = vec![None; n];
        match points {
            None => {
                if nf != n {
                    return Err(Error::input("(batch)", "F", format!("{nf} tensors"), &format!("expected {n}")));
                }
                slot.iter_mut().enumerate().for_each(|(k, s)| *s = Some(k));
            }
            Some(idx) => {
                if idx.len() != nf {
                    return Err(Error::input(
                        "(batch)",
                        "F",
                        format!("{nf} tensors"),
                        &format!("expected one per listed point ({})", idx.len()),
                    ));
                }
                for (k, &i) in idx.iter().enumerate() {
                    if i >= n {
                        return Err(Error::input("(batch)", "points", i, &format!("must be < {n}")));
                    }
                    if slot[i].replace(k).is_some() {
                        return Err(Error::input("(batch)", "points", i, "is listed twice"));
                    }
                }
            }
        }
        Ok(slot)
    }
}

impl<M: Material> MaterialBatch for Batch<M> {
    fn len(&self) -> usize {
        self.points.len()
    }

    fn evaluate(
        &mut self,
        points: Option<&[usize]>,
        f: &[Mat2],
        want: Want,
        p: &mut [Mat2],
        b: &mut [Tensor4],
    ) -> Result<()> {
        let slot = self.slots(points, f.len())?;
        if p.len() != f.len() || (want.tangent() && b.len() != f.len()) {
            return Err(Error::input("(batch)", "P, B", format!("{}, {}", p.len(), b.len()), "must match F"));
        }
        let par = Par::nested(f.len(), rayon::current_num_threads());
        let answers: Vec<(usize, usize, Result<super::Response>)> = self
            .points
            .par_iter_mut()
            .enumerate()
            .filter_map(|(i, m)| slot[i].map(|k| (i, k, m)))
            .map_init(|| self.scratch.lease(), |s, (i, k, m)| (i, k, m.evaluate(&f[k], want, &mut s.s, par)))
            .collect();
        self.evaluations += answers.len() as u64;
        let mut first_err = None;
        for (i, k, r) in answers {
            // A non-finite answer (a law evaluated far outside its range) is a failure of the
            // point, never a number handed on.
            let r = r.and_then(|resp| {
                let finite = resp.p.iter().all(|v| v.is_finite())
                    && (!want.tangent() || resp.b.is_none_or(|b| b.iter().all(|v| v.is_finite())));
                if finite {
                    Ok(resp)
                } else {
                    Err(Error::NonFinite(format!(
                        "the answer at F = {:?} is not finite (P = {:?})",
                        crate::math::flat(&f[k]),
                        crate::math::flat(&resp.p)
                    )))
                }
            });
            match r {
                Ok(resp) => {
                    p[k] = resp.p;
                    if let Some(bb) = resp.b {
                        self.trial_b[i] = Some(bb);
                        if want.tangent() {
                            b[k] = bb;
                        }
                    } else if want.tangent() {
                        return Err(Error::Runtime(format!("material point {i} gave no tangent")));
                    }
                }
                Err(e) => {
                    if first_err.is_none() {
                        first_err = Some(Error::AtPoint { point: i, source: Box::new(e) });
                    }
                }
            }
        }
        self.failed = match &first_err {
            Some(Error::AtPoint { point, .. }) => Some(*point),
            _ => None,
        };
        first_err.map_or(Ok(()), Err)
    }

    fn analyze(&mut self) -> Result<()> {
        let par = Par::nested(self.points.len(), rayon::current_num_threads());
        let scratch = &self.scratch;
        let answers: Vec<Result<Option<Tensor4>>> =
            self.points.par_iter_mut().map_init(|| scratch.lease(), |s, m| m.analysis_tangent(&mut s.s, par)).collect();
        for (i, a) in answers.into_iter().enumerate() {
            match a {
                Ok(Some(b)) => self.trial_a[i] = Some(b),
                Ok(None) => {}
                Err(e) => return Err(Error::AtPoint { point: i, source: Box::new(e) }),
            }
        }
        Ok(())
    }

    fn commit(&mut self) -> Result<()> {
        if let Some(k) = self.failed {
            return Err(Error::Runtime(format!(
                "commit: the last evaluation failed (at point {k}), so nothing was committed; roll back, or evaluate \
                 again and commit once it succeeds"
            )));
        }
        self.points.iter_mut().for_each(|m| m.commit());
        self.committed_b.clone_from(&self.trial_b);
        self.committed_a.clone_from(&self.trial_a);
        Ok(())
    }

    fn rollback(&mut self) {
        self.failed = None;
        self.points.iter_mut().for_each(|m| m.rollback());
        self.trial_b.clone_from(&self.committed_b);
        self.trial_a.clone_from(&self.committed_a);
    }

    /// From the analysis tangent when the point has one, else from its Newton tangent; NaN
    /// when neither exists or the tangent has NaN entries.
    fn det_q(&self) -> Vec<(f64, f64)> {
        self.committed_a
            .iter()
            .zip(&self.committed_b)
            .map(|(a, b)| match a.as_ref().or(b.as_ref()) {
                Some(t) if t.iter().all(|v| v.is_finite()) => super::min_det_q(t),
                _ => (f64::NAN, f64::NAN),
            })
            .collect()
    }

    fn evaluations(&self) -> u64 {
        self.evaluations
    }

    fn counters(&self) -> Counters {
        self.points.iter().fold(Counters::default(), |a, m| a + m.counters())
    }

    fn audit(&mut self, seed: u64) -> Result<Audit> {
        let predicted: Vec<usize> = (0..self.points.len()).filter(|&i| self.points[i].predicted()).collect();
        let mut a = Audit { predicted: predicted.len(), run: self.points.len() - predicted.len(), ..Audit::default() };
        let mut chosen: Vec<usize> = predicted
            .iter()
            .copied()
            .filter(|&i| self.points[i].adaptive().is_some_and(|(f, _)| audit_draw(seed, i) < f))
            .collect();
        if chosen.is_empty() {
            let first = predicted.iter().copied().min_by(|&x, &y| audit_draw(seed, x).total_cmp(&audit_draw(seed, y)));
            chosen.extend(first);
        }
        let mut wanted = vec![false; self.points.len()];
        chosen.iter().for_each(|&i| wanted[i] = true);
        let par = Par::nested(chosen.len(), rayon::current_num_threads());
        let scratch = &self.scratch;
        let errors: Vec<(usize, Result<Option<f64>>)> = self
            .points
            .par_iter_mut()
            .enumerate()
            .filter(|(i, _)| wanted[*i])
            .map_init(|| scratch.lease(), |s, (i, m)| (i, m.audit(&mut s.s, par)))
            .collect();
        for (i, e) in errors {
            let e = e.map_err(|e| Error::AtPoint { point: i, source: Box::new(e) })?;
            if let (Some(e), Some((_, tol))) = (e, self.points[i].adaptive()) {
                a.audited += 1;
                a.error_mean += e;
                a.error_max = a.error_max.max(e);
                a.exceeded |= !(e <= tol);
            }
        }
        if a.audited > 0 {
            a.error_mean /= a.audited as f64;
        }
        Ok(a)
    }

    fn allow_predictions(&mut self, on: bool) {
        self.points.iter_mut().for_each(|m| m.allow_predictions(on));
    }

    fn trials_from_committed(&self) -> bool {
        self.points.iter().all(|m| m.trials_from_committed())
    }

    fn save(&self) -> Result<Vec<u8>> {
        let points = self.points.iter().map(|m| m.save()).collect::<Result<Vec<_>>>()?;
        let s = Saved {
            format: FORMAT.into(),
            identities: self.points.iter().map(|m| m.identity().to_string()).collect(),
            points,
            tangents: self.committed_b.clone(),
            analysis: self.committed_a.clone(),
        };
        bincode::serialize(&s).map_err(|e| Error::Runtime(format!("serialising a batch: {e}")))
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let s: Saved = bincode::deserialize(bytes)
            .map_err(|e| Error::input("(batch state)", "state", "", &format!("not a batch state: {e}")))?;
        if s.format != FORMAT {
            return Err(Error::input("(batch state)", "format", &s.format, &format!("expected {FORMAT}")));
        }
        let n = self.points.len();
        if s.points.len() != n || s.tangents.len() != n || s.analysis.len() != n || s.identities.len() != n {
            return Err(Error::input("(batch state)", "points", s.points.len(), &format!("this batch has {n}")));
        }
        for (k, (m, saved)) in self.points.iter().zip(&s.identities).enumerate() {
            let now = m.identity();
            let was: serde_json::Value = serde_json::from_str(saved).unwrap_or(serde_json::Value::Null);
            if now.is_null() {
                continue;
            }
            // (A field saved as `null` and now absent, or the reverse, is no difference.)
            let Some((field, a, b)) = crate::diff::difference(&was, &now) else { continue };
            return Err(Error::input(
                "(batch state)",
                &format!("points[{k}]{}{field}", if field.is_empty() { "" } else { "." }),
                "",
                &format!(
                    "the state was saved from another material ({} there, {} here): it restores only into a batch \
                     of the same material",
                    if a.is_empty() { was.to_string() } else { a },
                    if b.is_empty() { now.to_string() } else { b }
                ),
            ));
        }
        for (k, (m, bytes)) in self.points.iter_mut().zip(&s.points).enumerate() {
            m.restore(bytes).map_err(|e| Error::AtPoint { point: k, source: Box::new(e) })?;
        }
        self.committed_b = s.tangents;
        self.trial_b.clone_from(&self.committed_b);
        self.committed_a = s.analysis;
        self.trial_a.clone_from(&self.committed_a);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{NeoHookean, Want};

    #[test]
    fn subsets_are_checked_and_written_in_place() {
        let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; 4]);
        let f = [Mat2::new(1.1, 0.0, 0.0, 0.9), Mat2::new(1.0, 0.1, 0.0, 1.0)];
        let (mut p, mut b) = ([Mat2::zeros(); 2], [[0.0; 16]; 2]);
        batch.evaluate(Some(&[3, 1]), &f, Want::StressAndTangent, &mut p, &mut b).unwrap();
        let nh = NeoHookean { lambda: 2.0, mu: 1.0 };
        assert_eq!(p[0], nh.stress(&f[0]));
        assert_eq!(b[1], nh.tangent(&f[1]));
        assert!(batch.evaluate(Some(&[1, 1]), &f, Want::Stress, &mut p, &mut b).is_err());
        assert!(batch.evaluate(Some(&[4, 1]), &f, Want::Stress, &mut p, &mut b).is_err());
        batch.commit().unwrap();
        let dq = batch.det_q();
        assert!(dq[0].0.is_nan() && dq[3].0 > 0.0);
    }

    #[test]
    fn the_lowest_failing_point_is_reported() {
        let mut batch = Batch::new(vec![NeoHookean { lambda: 2.0, mu: 1.0 }; 3]);
        let f = [Mat2::identity(), Mat2::new(-1.0, 0.0, 0.0, 1.0), Mat2::new(f64::NAN, 0.0, 0.0, 1.0)];
        let (mut p, mut b) = ([Mat2::zeros(); 3], [[0.0; 16]; 3]);
        let e = batch.evaluate(None, &f, Want::Stress, &mut p, &mut b).unwrap_err();
        assert!(matches!(e, Error::AtPoint { point: 1, .. }) && e.is_recoverable(), "{e}");
    }
}
