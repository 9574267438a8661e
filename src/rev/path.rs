//! Loading paths `F(α) = F_start + α·G0` at a controlled inertial number, with any mix of
//! strain- and stress-controlled components of F, and their output rows.

use crate::dem::cell::{Comp, Control, PathKind};
use crate::dem::equilibrium::Equilibrium;
use crate::dem::measure::{measure, Measure};
use crate::dem::{Simulation, Workspace};
use crate::error::{Error, Result};
use crate::material::Par;
use crate::math::Mat2;
use crate::progress::Progress;
pub use crate::rev::drive::PathCursor;
use crate::rev::drive::{inertial_time, relax, strain_rate_per_alpha};
use crate::rev::tangent::{
    main_step, perturbation_tangent, perturbations, MainStep, TangentDetail, TangentKind, TangentRow, TangentSpec,
};

/// A loading path.
#[derive(Clone, Debug)]
pub struct PathSpec {
    /// Direction G0 of the strain-controlled components.
    pub g0: Mat2,
    pub kind: PathKind,
    /// Control of each component of F, flattening `[11, 12, 21, 22]`.
    pub comps: [Comp; 4],
    /// Inertial number `I = ε̇·sqrt(⟨m⟩/σ0)`, with ε̇ = α̇·max|eig(sym G0)|.
    pub inertial: f64,
    pub alpha_end: f64,
    /// Output interval in α.
    pub output_every: f64,
    /// Relax to equilibrium (F held) before each output.
    pub relax_at_output: bool,
    /// Stress servo on stress-controlled components: gain β (fraction of the stress error
    /// corrected per step at the affine stiffness), cap as a multiple of ε̇.
    pub servo_gain: f64,
    pub servo_cap: f64,
    pub sigma0: f64,
    pub equilibrium: Equilibrium,
    /// Tangent evaluations along the path (`every` = 0: none).
    pub tangent: TangentSpec,
}

/// Step counts of a path: total steps, steps between outputs, and the adjusted α̇.
pub fn path_steps(sim: &Simulation, spec: &PathSpec) -> Result<(u64, u64, f64)> {
    let per_alpha = strain_rate_per_alpha(&spec.g0, &spec.comps);
    if !(per_alpha > 0.0) {
        return Err(Error::Runtime(
            "the path has no strain-controlled rate: G0 vanishes on its strain components".into(),
        ));
    }
    let alpha_rate = spec.inertial / inertial_time(sim, spec.sigma0) / per_alpha;
    let steps = (spec.alpha_end / (alpha_rate * sim.dt)).ceil();
    if !(steps.is_finite() && steps <= 1e12) {
        return Err(Error::Runtime(format!("the path needs {steps:e} steps")));
    }
    if (spec.alpha_end / spec.output_every).round() > steps {
        return Err(Error::input(
            "(scene)",
            "loading.output_every",
            crate::error::num(spec.output_every),
            &format!("asks for more rows than the path's {steps} steps: one step per row would lower the loading rate"),
        ));
    }
    // Outputs every α_end/n_out exactly: the step count is a multiple of n_out.
    let n_out = ((spec.alpha_end / spec.output_every).round() as u64).max(1);
    let every = ((steps / n_out as f64).ceil() as u64).max(1);
    let steps = every * n_out;
    // α̇ adjusted so that the last step lands exactly on α_end.
    Ok((steps, every, spec.alpha_end / (steps as f64 * sim.dt)))
}

/// Sets the cell control for the path from the current state (F_start = current F).
pub fn start_path(sim: &mut Simulation, spec: &PathSpec) -> Result<PathCursor> {
    let (steps, every, alpha_rate) = path_steps(sim, spec)?;
    let per_alpha = strain_rate_per_alpha(&spec.g0, &spec.comps);
    let c = Control::hold(sim.cell.f).along(spec.g0, spec.kind, alpha_rate).with_comps(
        spec.comps,
        spec.servo_gain,
        spec.servo_cap * alpha_rate * per_alpha,
    );
    sim.set_control(c);
    Ok(PathCursor { k: 0, steps, every, alpha_end: spec.alpha_end })
}

/// The tangent at the current state of a path run, on a copy: the path itself is untouched.
/// Perturbation kind: relax the copy (F held), main step δf·Δα·dF/dα over `every` output
/// intervals, then the perturbations. Condensed kind: relax the copy, then condense.
pub fn tangent_on_path(sim: &Simulation, spec: &PathSpec) -> Result<TangentRow> {
    let t = &spec.tangent;
    Ok(match t.kind {
        TangentKind::ContactStiffness => {
            TangentRow::new(sim.contact_stiffness(t.sliding), f64::NAN, f64::NAN, Vec::new())
        }
        TangentKind::Perturbation => {
            let (base, increment, eq) = relaxed_base(sim, spec)?;
            TangentRow::from_detail(perturbation_tangent(&base, &increment, t, &eq, spec.sigma0, Par::Parallel)?)
        }
        // The condensation is of an equilibrium: the copy relaxed to `unbalanced` first.
        TangentKind::Condensed => {
            let (base, _, _) = relaxed_base(sim, spec)?;
            let c = base.condensed_tangent(t.condensed(), &mut crate::dem::CondensedScratch::default())?;
            TangentRow::new(c.b, f64::NAN, f64::NAN, Vec::new())
        }
    })
}

/// The relaxed copy of a path state that a perturbation tangent starts from, the increment
/// ΔF of its main step (the strain part of dF/dα over `every` output intervals) and the
/// equilibrium of its runs.
fn relaxed_base(sim: &Simulation, spec: &PathSpec) -> Result<(Simulation, Mat2, Equilibrium)> {
    let t = &spec.tangent;
    let eq = t.run_equilibrium(&spec.equilibrium);
    let mut base = sim.clone();
    relax(&mut base, &mut Workspace::default(), &eq, spec.sigma0)?;
    let (_, dfda) = base.control.path(base.control.alpha);
    let increment =
        Control::strain_part(&base.control.comps, &(dfda * (spec.output_every * f64::from(t.every.max(1)))));
    Ok((base, increment, eq))
}

/// The tangent at the current state of a path run and the rows of its variants
/// ([`TangentSpec::variants`]), on copies: one relaxation, one main step per distinct δf,
/// then each setting's perturbations. Each row is [`tangent_on_path`] with its setting's spec,
/// bit for bit. A setting whose runs fail in a way that does not concern the path (they did
/// not settle within `max_steps`, or blew up) is a NaN row with its reason, reported through
/// `progress`; the others go on.
pub fn tangents_on_path(
    sim: &Simulation,
    spec: &PathSpec,
    progress: &dyn Progress,
) -> Result<(TangentRow, Vec<TangentRow>)> {
    let t = &spec.tangent;
    let alpha = sim.control.alpha;
    let failed = |what: &str, e: Error| -> Result<TangentRow> {
        if !(e.is_recoverable() || matches!(e, Error::Runtime(_))) {
            return Err(e);
        }
        let why = format!("{what} at alpha = {alpha} failed, written as NaN: {e}");
        progress.warn(&why);
        Ok(TangentRow::failed(why))
    };
    if t.kind != TangentKind::Perturbation || t.variants.is_empty() {
        return Ok((tangent_on_path(sim, spec).or_else(|e| failed("tangent", e))?, Vec::new()));
    }
    let (base, increment, eq) = match relaxed_base(sim, spec) {
        Ok(b) => b,
        Err(e) => {
            let row = failed("tangent", e)?;
            return Ok((row.clone(), t.variants.iter().map(|_| row.clone()).collect()));
        }
    };
    let mut mains: Vec<(u64, MainStep)> = Vec::new();
    let mut row = |ts: &TangentSpec| -> Result<TangentDetail> {
        let m = match mains.iter().find(|(df, _)| *df == ts.df.to_bits()) {
            Some((_, m)) => m.clone(),
            None => {
                let m = main_step(&base, &increment, ts, &eq, spec.sigma0)?;
                mains.push((ts.df.to_bits(), m.clone()));
                m
            }
        };
        perturbations(&base, &m, ts, &eq, spec.sigma0, Par::Parallel)
    };
    let own = match row(t) {
        Ok(d) => TangentRow::from_detail(d),
        Err(e) => failed("tangent", e)?,
    };
    let mut rows = Vec::with_capacity(t.variants.len());
    for v in &t.variants {
        rows.push(match row(&t.variant(v)) {
            Ok(d) => TangentRow::from_detail(d),
            Err(e) => failed(&format!("tangent variant {}", v.name), e)?,
        });
    }
    Ok((own, rows))
}

/// Measurements of an output row, and the tangent and its variants' rows when row `row` is
/// due for one (every `tangent.every`-th row, the initial one included; see
/// [`tangents_on_path`]).
pub fn output_row(
    sim: &Simulation,
    spec: &PathSpec,
    row: u64,
    progress: &dyn Progress,
) -> Result<(Measure, Option<TangentRow>, Vec<TangentRow>)> {
    let every = u64::from(spec.tangent.every);
    let (t, variants) = if every > 0 && row.is_multiple_of(every) {
        let (t, v) = tangents_on_path(sim, spec, progress)?;
        (Some(t), v)
    } else {
        (None, Vec::new())
    };
    Ok((measure(sim), t, variants))
}

/// Output callback: the state, its measurements, the tangent when one is due and its
/// variants' rows, and the cursor just after the output.
pub type OnRow<'a> =
    dyn FnMut(&Simulation, &Measure, Option<&TangentRow>, &[TangentRow], &PathCursor) -> Result<()> + 'a;

/// Advances a started path to its end; `on_row` receives every output, the last one at
/// α = α_end exactly. A cursor restored with its state continues bit for bit.
pub fn advance_path(
    sim: &mut Simulation,
    ws: &mut Workspace,
    spec: &PathSpec,
    cur: &mut PathCursor,
    on_row: &mut OnRow,
    progress: &dyn Progress,
) -> Result<()> {
    progress.set_length(cur.steps);
    while cur.k < cur.steps {
        // Straight to the next output (a multiple of `every`, or the last step).
        let every = cur.every.max(1);
        let (from, k) = (cur.k, ((cur.k / every + 1) * every).min(cur.steps));
        let c = *cur;
        sim.steps_to(ws, k - from, |j| c.alpha_at(from + j))?;
        cur.k = k;
        if spec.relax_at_output {
            relax(sim, ws, &spec.equilibrium, spec.sigma0)?;
        }
        let (m, t, v) = output_row(sim, spec, k / every, progress)?;
        on_row(sim, &m, t.as_ref(), &v, cur)?;
        progress.set_position(k);
    }
    Ok(())
}

/// Advances a copy of a path run from step `from` to step `to` of cursor `cur`'s schedule
/// (no outputs, no relaxation).
pub fn advance_steps(sim: &mut Simulation, ws: &mut Workspace, cur: &PathCursor, from: u64, to: u64) -> Result<()> {
    sim.steps_to(ws, to.saturating_sub(from), |j| cur.alpha_at(from + j))
}

/// Runs the whole path from the current state, the initial state included as the first row.
pub fn run_path(
    sim: &mut Simulation,
    ws: &mut Workspace,
    spec: &PathSpec,
    on_row: &mut OnRow,
    progress: &dyn Progress,
) -> Result<()> {
    let mut cur = start_path(sim, spec)?;
    let (m, t, v) = output_row(sim, spec, 0, progress)?;
    on_row(sim, &m, t.as_ref(), &v, &cur)?;
    advance_path(sim, ws, spec, &mut cur, on_row, progress)
}
