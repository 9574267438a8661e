//! Tangent evaluations along a path: the paper's perturbation tangent (Eqs. 10–11) or the
//! uniform-strain contact-stiffness operator (Kruyt; YADE's getStressAndTangent), then the
//! acoustic tensor and the minimum of det Q over directions.

use crate::dem::cell::Comp;
pub use crate::dem::measure::{contact_stiffness, Sliding};
use crate::dem::prepare::Equilibrium;
use crate::dem::Simulation;
use crate::error::Result;
use crate::material::min_det_q;
use crate::math::{Tensor4, Vec2};
use crate::rev::material::{tangent, RevSettings, Scheme, TangentSettings};
use crate::rev::path::{relax, PathSpec};
use serde::{Deserialize, Serialize};

/// Which tangent.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum TangentKind {
    /// The paper's: main step δf·Δα along the path, then 4 (or 8) relaxed perturbations ε·Δ^{kL}.
    #[default]
    Perturbation,
    /// `(1/S)Σ_c kn n_i l_J n_k l_L + kt t_i l_J t_k l_L`, no relaxation, no pre-stress terms.
    ContactStiffness,
}

/// Scene section `"tangent"`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TangentSpec {
    /// A tangent at every `every`-th output row (0: none).
    pub every: u32,
    pub kind: TangentKind,
    /// Main-step fraction δf of the output interval Δα.
    pub df: f64,
    /// Perturbation ε.
    pub eps: f64,
    pub scheme: Scheme,
    /// Inertial number of the main step and the perturbations.
    pub inertial: f64,
    pub sliding: Sliding,
    /// Equilibrium of the tangent's runs: unbalanced force and torque ratios ≤ this (the
    /// response to ε must stand above the residual noise, so it is stricter than on the path).
    pub unbalanced: f64,
    /// Bisection steps that locate the onset (first α with min det Q ≤ 0) between the two
    /// tangent rows that bracket it (0: the onset is the first such row).
    pub bisect: u32,
}

impl Default for TangentSpec {
    fn default() -> Self {
        let t = TangentSettings::default();
        TangentSpec {
            every: 0,
            kind: TangentKind::Perturbation,
            df: t.df,
            eps: t.eps,
            scheme: t.scheme,
            inertial: t.inertial,
            sliding: Sliding::KeepKt,
            unbalanced: 1e-4,
            bisect: 0,
        }
    }
}

/// One tangent evaluation.
#[derive(Clone, Debug)]
pub struct TangentRow {
    pub b: Tensor4,
    pub detq_min: f64,
    pub theta_crit: f64,
    /// ⟨δ²⟩ of the main step and mean ⟨δ²⟩ of the perturbation runs (perturbation kind).
    pub fluct_main: f64,
    pub fluct_pert: f64,
    /// The main step's fluctuation field (perturbation kind), for maps.
    pub field: Vec<Vec2>,
}

impl TangentRow {
    /// The row of a tangent evaluation that failed (NaN everywhere).
    pub fn failed() -> Self {
        TangentRow {
            b: [f64::NAN; 16],
            detq_min: f64::NAN,
            theta_crit: f64::NAN,
            fluct_main: f64::NAN,
            fluct_pert: f64::NAN,
            field: Vec::new(),
        }
    }
}

/// The tangent at the current state of a path run, on a copy: the path itself is untouched.
/// Perturbation kind: relax the copy (F held), main step δf·Δα·dF/dα, then the perturbations.
pub fn tangent_on_path(sim: &Simulation, spec: &PathSpec, t: &TangentSpec) -> Result<TangentRow> {
    let (b, fm, fp, field) = match t.kind {
        TangentKind::ContactStiffness => (contact_stiffness(sim, t.sliding), f64::NAN, f64::NAN, Vec::new()),
        TangentKind::Perturbation => {
            let eq = Equilibrium { unbalanced: t.unbalanced, ..spec.equilibrium.clone() };
            let mut base = sim.clone();
            relax(&mut base, &eq, spec.sigma0)?;
            let (_, dfda) = base.control.path(base.control.alpha);
            let mut increment = dfda * (spec.output_every * f64::from(t.every.max(1)));
            for (c, comp) in base.control.comps.iter().enumerate() {
                if matches!(comp, Comp::Stress(_)) {
                    increment[(c / 2, c % 2)] = 0.0;
                }
            }
            let settings = RevSettings {
                sigma0: spec.sigma0,
                inertial: t.inertial,
                equilibrium: eq,
                tangent: TangentSettings { df: t.df, eps: t.eps, scheme: t.scheme, inertial: t.inertial },
            };
            let d = tangent(&base, &increment, &settings)?;
            (d.b, d.fluct_main_ms, d.fluct_pert_ms, d.fluct_main)
        }
    };
    let (detq_min, theta_crit) = min_det_q(&b);
    Ok(TangentRow { b, detq_min, theta_crit, fluct_main: fm, fluct_pert: fp, field })
}

/// The onset of loss of ellipticity along a path: min det Q > 0 at `alpha_lo`, ≤ 0 at
/// `alpha_hi` (equal when the first tangent is already non-elliptic).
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
    prev: Option<(Simulation, crate::rev::path::PathCursor, f64)>,
    pub onset: Option<Onset>,
}

impl OnsetTracker {
    pub fn observe(
        &mut self,
        sim: &Simulation,
        cur: &crate::rev::path::PathCursor,
        t: &TangentRow,
        spec: &PathSpec,
    ) -> Result<()> {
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
        for _ in 0..spec.tangent.bisect {
            if hi_k - lo_k <= 1 {
                break;
            }
            let mid = (lo_k + hi_k) / 2;
            let mut s = lo_state.clone();
            crate::rev::path::advance_steps(&mut s, cur, lo_k, mid)?;
            let tm = tangent_on_path(&s, spec, &spec.tangent)?;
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
        let a = |k: u64| cur.alpha_end * (k as f64 / cur.steps as f64);
        self.onset =
            Some(Onset { alpha_lo: a(lo_k), alpha_hi: a(hi_k), detq_lo: lo_detq, detq_hi: hi_detq, bisections: done });
        Ok(())
    }
}
