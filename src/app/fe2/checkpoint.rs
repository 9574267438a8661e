//! `checkpoint.bin` of `femxdem fe2`: its format (and the earlier ones a resume still reads),
//! reading it back for a resume, sealing it, and where a checkpoint stands in the run.

use super::StepAdaptive;
use crate::error::{Error, Result};
use crate::fe2::run::{FirstLoss, History, PartialStep};
use crate::fem::State;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub(super) const CHECKPOINT: &str = "checkpoint.bin";
pub(super) const FORMAT: &str = "femxdem-fe2-checkpoint-7";
/// Earlier formats a `--resume` still reads: 6 (without checkpoints inside a step), 5 (without
/// `particle_steps_from`) and 4 (without the per-step adaptive record), so a long run
/// continues across an upgrade.
const FORMAT_6: &str = "femxdem-fe2-checkpoint-6";
const FORMAT_5: &str = "femxdem-fe2-checkpoint-5";
const FORMAT_4: &str = "femxdem-fe2-checkpoint-4";
/// The format name of `checkpoint.bin`, sealed with its content hash (`io::seal`).
pub const CHECKPOINT_FORMAT: &str = FORMAT;
#[derive(Serialize, Deserialize)]
pub(super) struct Checkpoint {
    pub(super) format: String,
    /// The run's key (`io::manifest::Manifest::key`: the problem without its description, and
    /// the content of every file it reads): a checkpoint of another problem is refused.
    pub(super) problem: String,
    pub(super) state: State,
    pub(super) reaction_rows: usize,
    pub(super) gauss_rows: usize,
    pub(super) newton_iterations: Vec<usize>,
    pub(super) cutbacks: Vec<usize>,
    pub(super) first_loss: Option<FirstLoss>,
    pub(super) adaptive: Vec<StepAdaptive>,
    /// `History::particle_steps_from`.
    pub(super) particle_steps_from: usize,
    /// `History::in_step`: set when the checkpoint is inside a load step.
    pub(super) in_step: Option<PartialStep>,
}

/// A step's adaptive record in format 5: without `refused_evaluations`.
#[derive(Deserialize)]
struct StepAdaptive5 {
    predicted: usize,
    run: usize,
    audited: usize,
    error_mean: f64,
    error_max: f64,
    fallbacks: usize,
    particle_steps: u64,
}

/// A checkpoint of format 5: format 6 without `particle_steps_from`, its steps' records
/// without the refusals.
#[derive(Deserialize)]
struct Checkpoint5 {
    format: String,
    problem: String,
    state: State,
    reaction_rows: usize,
    gauss_rows: usize,
    newton_iterations: Vec<usize>,
    cutbacks: Vec<usize>,
    first_loss: Option<FirstLoss>,
    adaptive: Vec<StepAdaptive5>,
}

/// A checkpoint of format 4: format 5 without the per-step adaptive record (every point ran
/// in full then; its particle-steps were not counted).
#[derive(Deserialize)]
struct Checkpoint4 {
    format: String,
    problem: String,
    state: State,
    reaction_rows: usize,
    gauss_rows: usize,
    newton_iterations: Vec<usize>,
    cutbacks: Vec<usize>,
    first_loss: Option<FirstLoss>,
}

impl From<Checkpoint5> for Checkpoint {
    fn from(c: Checkpoint5) -> Self {
        let Checkpoint5 {
            format,
            problem,
            state,
            reaction_rows,
            gauss_rows,
            newton_iterations,
            cutbacks,
            first_loss,
            adaptive,
        } = c;
        Checkpoint {
            format,
            problem,
            state,
            reaction_rows,
            gauss_rows,
            newton_iterations,
            cutbacks,
            first_loss,
            adaptive: adaptive
                .into_iter()
                .map(|a| StepAdaptive {
                    predicted: a.predicted,
                    run: a.run,
                    audited: a.audited,
                    error_mean: a.error_mean,
                    error_max: a.error_max,
                    fallbacks: a.fallbacks,
                    particle_steps: a.particle_steps,
                    refused_evaluations: Default::default(),
                })
                .collect(),
            particle_steps_from: 0,
            in_step: None,
        }
    }
}

impl Checkpoint4 {
    /// As format 6, for a batch of `points` points: each step done ran every point in full,
    /// its particle-steps unknown (counted from the step it resumes at).
    fn upgrade(self, points: usize) -> Checkpoint {
        let Checkpoint4 { format, problem, state, reaction_rows, gauss_rows, newton_iterations, cutbacks, first_loss } =
            self;
        let done = newton_iterations.len();
        let adaptive = vec![StepAdaptive { run: points, ..StepAdaptive::default() }; done];
        Checkpoint {
            format,
            problem,
            state,
            reaction_rows,
            gauss_rows,
            newton_iterations,
            cutbacks,
            first_loss,
            adaptive,
            particle_steps_from: done,
            in_step: None,
        }
    }
}

/// Where a checkpoint is: after load step `step`, and `iterations` Newton iterations into the
/// next when it is inside it.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Where {
    pub(super) step: usize,
    pub(super) iterations: Option<usize>,
}

impl Where {
    pub(super) fn of(ck: &Checkpoint) -> Where {
        Where { step: ck.state.step, iterations: ck.in_step.as_ref().map(PartialStep::iterations) }
    }
    pub(super) fn signal(self) {
        crate::app::signals::checkpointed(self.step as u64, self.iterations.map(|i| i as u64));
    }
}

impl std::fmt::Display for Where {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "after load step {}", self.step)?;
        match self.iterations {
            Some(i) => write!(f, " and {i} Newton iteration(s) into the next"),
            None => Ok(()),
        }
    }
}

pub(super) fn read_checkpoint(out: &Path, key: &str, points: usize) -> Result<Option<Checkpoint>> {
    let f = out.join(CHECKPOINT);
    if !f.is_file() {
        return Ok(None);
    }
    let name = f.display().to_string();
    let bytes = std::fs::read(&f).map_err(|e| Error::io(&f, e))?;
    let bad = |e: bincode::Error| {
        Error::input(&name, "checkpoint", "", &format!("not an FE² checkpoint of this version: {e}"))
    };
    // The format its header names decides the layout; any other name, a changed byte or a
    // short file is refused by `seal::open` naming what is wrong.
    let ck: Checkpoint = match crate::io::seal::format_of(&bytes) {
        Some(FORMAT_4) => bincode::deserialize::<Checkpoint4>(crate::io::seal::open(&bytes, FORMAT_4, &name)?)
            .map_err(bad)?
            .upgrade(points),
        Some(FORMAT_5) => {
            bincode::deserialize::<Checkpoint5>(crate::io::seal::open(&bytes, FORMAT_5, &name)?).map_err(bad)?.into()
        }
        // Format 7 is format 6 and `in_step` last: bincode writes a None as the one byte 0, so a
        // format-6 payload with that byte appended reads as a checkpoint after a step.
        Some(FORMAT_6) => {
            let mut six = crate::io::seal::open(&bytes, FORMAT_6, &name)?.to_vec();
            six.push(0);
            bincode::deserialize(&six).map_err(bad)?
        }
        _ => bincode::deserialize(crate::io::seal::open(&bytes, FORMAT, &name)?).map_err(bad)?,
    };
    let expected = [FORMAT, FORMAT_6, FORMAT_5, FORMAT_4];
    if !expected.contains(&ck.format.as_str()) {
        return Err(Error::input(&name, "format", &ck.format, &format!("expected {FORMAT}")));
    }
    if ck.problem != key {
        return Err(Error::input(&name, "problem", "", "the checkpoint was written for a different problem"));
    }
    if ck.adaptive.len() != ck.newton_iterations.len() {
        return Err(Error::input(
            &name,
            "adaptive",
            ck.adaptive.len(),
            &format!("one record per step done expected ({})", ck.newton_iterations.len()),
        ));
    }
    Ok(Some(ck))
}

/// Seals checkpoint bytes as [`super::run_problem`] writes them (for tools that make checkpoints).
pub fn seal_checkpoint(bincode_bytes: &[u8]) -> Vec<u8> {
    crate::io::seal::seal(FORMAT, bincode_bytes)
}

impl Checkpoint {
    /// The history a run resumed from this checkpoint carries on.
    pub(super) fn history(&self) -> History {
        History {
            newton_iterations: self.newton_iterations.clone(),
            cutbacks: self.cutbacks.clone(),
            first_loss: self.first_loss.clone(),
            adaptive: self.adaptive.clone(),
            particle_steps_from: self.particle_steps_from,
            in_step: self.in_step.clone(),
        }
    }
}
