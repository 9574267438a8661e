//! The REV's tangent: the paper's perturbation protocol (Eqs. 10–11) — a main step `δf·ΔF`
//! along the increment, then four perturbations `ε·Δ^{kL}` from its end state, each relaxed,
//! `B_iJkL = (P_iJ(main + εΔ^{kL}) − P_iJ(main))/ε` (or the central difference; or paired runs
//! of equal length differenced against a null run, [`Reference::Paired`]) — or the
//! uniform-strain contact-stiffness operator, or the condensed tangent of the contact network
//! (`dem::condensed`); then min det Q over directions.

use crate::dem::equilibrium::Equilibrium;
use crate::dem::measure::{fluctuations, mean_square};
use crate::dem::{Control, Simulation, Sliding, Workspace};
use crate::error::Result;
use crate::material::min_det_q;
use crate::material::Par;
use crate::math::{idx4, Mat2, Tensor4, Vec2};
use crate::rev::drive::{drive_in_steps, drive_steps, piola_of, settle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Finite-difference scheme of the perturbation tangent.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    #[default]
    Forward,
    Central,
}

/// What the perturbation runs' stresses are differenced against, and how the runs end.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Reference {
    /// The paper's (Eqs. 10–11): the main step and every perturbation run relaxed to
    /// `unbalanced`, `B = (P(main + εΔ^{kL}) − P(main))/ε`.
    #[default]
    Relaxed,
    /// Paired runs: the main step relaxes only to `main_unbalanced` (1e-3, the path's); a null
    /// run (F held) and the perturbation runs start from its end and each take the same steps
    /// (the perturbation's drive, then `paired_steps` with F held), `B = (P(pert) − P(null))/ε`
    /// with each P averaged over the last half of its run. The main state's residual motion is
    /// common to both and cancels to first order, so no perturbation run waits for equilibrium
    /// (docs/validation.md, "Tangent accuracy at material points", and validation/PERFORMANCE.md
    /// give its error and cost).
    Paired,
}

/// The rattlers of a perturbation tangent's runs.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Rattlers {
    /// Stopped before the main step (`dem::measure::rest_rattlers`): the runs measure the
    /// network's response, not the collisions of discs drifting in their cages (with runs
    /// relaxed to 1e-8 the tangent then equals the condensed one to 0.5 %).
    #[default]
    AtRest,
    /// As the relaxation left them, drifting: the paper's protocol, and YADE's saveTmp/loadTmp
    /// runs.
    Moving,
}

/// Which tangent.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum TangentKind {
    /// The paper's: main step δf·ΔF, then 4 (or 8) relaxed perturbations ε·Δ^{kL}; with its
    /// defaults and `"rattlers": "moving"`, the paper's protocol (validation/TANGENT_CONSISTENCY.md:
    /// its det Q onsets are the noise of runs relaxed to 1e-4).
    Perturbation,
    /// `(1/S)Σ_c kn n_i l_J n_k l_L + kt t_i l_J t_k l_L`, no relaxation, no pre-stress terms.
    ContactStiffness,
    /// The contact network's own stiffness, condensed over the discs' motion
    /// (`dem::condensed`): `sliding` and `geometric` say how. The default: exact for the
    /// network, free of relaxation noise, and about the cost of one DEM evaluation
    /// (validation/TANGENT_CONSISTENCY.md).
    #[default]
    Condensed,
}

/// How a tangent is computed (the scene section `"tangent"`, and the tangent of an REV
/// material point). `every` and `bisect` schedule tangents along a path; a material point
/// ignores them. It serialises the fields its kind uses only (the readers refuse the others), so
/// that a written scene reads back as the same scene.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct TangentSpec {
    /// A tangent at every `every`-th output row of a path (0: none).
    pub every: u32,
    pub kind: TangentKind,
    /// Main-step fraction δf of the increment ΔF (0 skips the main step).
    pub df: f64,
    /// Perturbation ε.
    pub eps: f64,
    pub scheme: Scheme,
    /// Inertial number of the main step and the perturbations.
    pub inertial: f64,
    pub sliding: Sliding,
    /// Equilibrium of the perturbation runs: unbalanced force and torque ratios ≤ this (the
    /// response to ε must stand above the residual noise, so it is stricter than on the path).
    /// Relaxed reference only.
    pub unbalanced: f64,
    /// What the runs are differenced against (the paper's relaxed runs, or paired runs).
    pub reference: Reference,
    /// Perturbation kind: the rattlers at rest for the runs, or moving.
    pub rattlers: Rattlers,
    /// Paired reference: the steps every run takes with F held after its drive.
    pub paired_steps: u64,
    /// Paired reference: the unbalanced ratio the main step relaxes to before the runs (the
    /// pairing cancels a slow residual motion, not the rattle of a state just driven).
    pub main_unbalanced: f64,
    /// Condensed kind: keep the terms of the present forces on the moving geometry (normals,
    /// branches, arms, the Piola transform), so that B is ∂P/∂F of the whole state.
    pub geometric: bool,
    /// Bisection steps that locate the onset (first α with min det Q ≤ 0) between the two
    /// tangent rows that bracket it (0: the onset is the first such row).
    pub bisect: u32,
    /// Further (δf, ε) settings evaluated at the same tangent rows of a path, from the same
    /// relaxed state (a path only; perturbation kind). Each gives the rows a run with that
    /// δf and ε (and no bisection) would give, byte for byte, without its own path and
    /// relaxations.
    pub variants: Vec<TangentVariant>,
}

/// A (δf, ε) setting evaluated beside a path's own tangent ([`TangentSpec::variants`]).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TangentVariant {
    /// Its folder under the run's `variants/` (letters, digits, `.`, `_`, `-`).
    pub name: String,
    pub df: f64,
    pub eps: f64,
}

impl Default for TangentSpec {
    fn default() -> Self {
        TangentSpec {
            every: 0,
            kind: TangentKind::Condensed,
            df: 0.1,
            eps: 2e-6,
            scheme: Scheme::Forward,
            inertial: 1e-4,
            sliding: Sliding::KeepKt,
            unbalanced: 1e-4,
            reference: Reference::Relaxed,
            rattlers: Rattlers::AtRest,
            paired_steps: 400,
            main_unbalanced: 1e-3,
            geometric: true,
            bisect: 0,
            variants: Vec::new(),
        }
    }
}

impl Serialize for TangentSpec {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let pert = self.kind == TangentKind::Perturbation;
        let condensed = self.kind == TangentKind::Condensed;
        let paired = pert && self.reference == Reference::Paired;
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("every", &self.every)?;
        m.serialize_entry("kind", &self.kind)?;
        if pert {
            m.serialize_entry("df", &self.df)?;
            m.serialize_entry("eps", &self.eps)?;
            m.serialize_entry("scheme", &self.scheme)?;
            m.serialize_entry("inertial", &self.inertial)?;
        }
        m.serialize_entry("sliding", &self.sliding)?;
        if (pert && !paired) || condensed {
            m.serialize_entry("unbalanced", &self.unbalanced)?;
        }
        if condensed {
            m.serialize_entry("geometric", &self.geometric)?;
        }
        if pert {
            m.serialize_entry("reference", &self.reference)?;
            m.serialize_entry("rattlers", &self.rattlers)?;
        }
        if paired {
            m.serialize_entry("paired_steps", &self.paired_steps)?;
            m.serialize_entry("main_unbalanced", &self.main_unbalanced)?;
        }
        m.serialize_entry("bisect", &self.bisect)?;
        if !self.variants.is_empty() {
            m.serialize_entry("variants", &self.variants)?;
        }
        m.end()
    }
}

impl TangentSpec {
    /// The options of the condensed kind.
    pub fn condensed(&self) -> crate::dem::CondensedOptions {
        crate::dem::CondensedOptions { sliding: self.sliding, geometric: self.geometric }
    }
    /// The equilibrium criterion of the perturbation runs: `base` with this spec's unbalanced.
    pub fn run_equilibrium(&self, base: &Equilibrium) -> Equilibrium {
        Equilibrium { unbalanced: self.unbalanced, ..base.clone() }
    }
    /// The spec of variant `v`: this one with its δf and ε, no bisection and no variants.
    pub fn variant(&self, v: &TangentVariant) -> TangentSpec {
        TangentSpec { df: v.df, eps: v.eps, bisect: 0, variants: Vec::new(), ..self.clone() }
    }
}

/// What the paper's tangent protocol yields.
#[derive(Clone, Debug)]
pub struct TangentDetail {
    /// P at the end of the main step, and the tangent.
    pub p_main: Mat2,
    pub b: Tensor4,
    /// Displacement fluctuations of the main step (base → main end; zero without a main step)
    /// and their mean square, and the mean over the perturbation runs of ⟨δ²⟩ (main end →
    /// perturbed end).
    pub fluct_main: Vec<Vec2>,
    pub fluct_main_ms: f64,
    pub fluct_pert_ms: f64,
}

/// The paper's tangent from an equilibrium state `base` whose last increment was `increment`
/// (ΔF; zero skips the main step). With the relaxed reference every run relaxes to `eq`; with
/// the paired one every run takes the same steps ([`Reference::Paired`]). The runs go in
/// parallel when `par` says so (collected in order: the result does not depend on the thread
/// count either way).
pub fn perturbation_tangent(
    base: &Simulation,
    increment: &Mat2,
    t: &TangentSpec,
    eq: &Equilibrium,
    sigma0: f64,
    par: Par,
) -> Result<TangentDetail> {
    let main = main_step(base, increment, t, eq, sigma0)?;
    perturbations(base, &main, t, eq, sigma0, par)
}

/// The end of a tangent's main step from `base`, and its P.
#[derive(Clone)]
pub struct MainStep {
    pub sim: Simulation,
    pub p: Mat2,
}

/// The main step `δf·ΔF` of [`perturbation_tangent`] from `base`, relaxed (to `eq`, or to
/// `main_unbalanced` with the paired reference); `base` itself when δf or ΔF is zero. It
/// depends on `t` only through δf and the settings that variants share, so variants of one
/// δf share it.
pub fn main_step(
    base: &Simulation,
    increment: &Mat2,
    t: &TangentSpec,
    eq: &Equilibrium,
    sigma0: f64,
) -> Result<MainStep> {
    let mut main = base.clone();
    if t.rattlers == Rattlers::AtRest {
        crate::dem::measure::rest_rattlers(&mut main);
    }
    let p = if t.df > 0.0 && increment.norm() > 0.0 {
        let target = main.cell.f + increment * t.df;
        let paired = t.reference == Reference::Paired;
        let main_eq = if paired { Equilibrium { unbalanced: t.main_unbalanced, ..eq.clone() } } else { eq.clone() };
        settle(&mut main, &mut Workspace::default(), &target, t.inertial, &main_eq, sigma0)?
    } else {
        piola_of(&main)
    };
    Ok(MainStep { sim: main, p })
}

/// The perturbation runs of [`perturbation_tangent`] from the end `m` of the main step from
/// `base`, and the tangent they give.
pub fn perturbations(
    base: &Simulation,
    m: &MainStep,
    t: &TangentSpec,
    eq: &Equilibrium,
    sigma0: f64,
    par: Par,
) -> Result<TangentDetail> {
    let paired = t.reference == Reference::Paired;
    let (main, p_main) = (&m.sim, m.p);
    let mut ws = Workspace::default();
    let fluct_main = fluctuations(base, main);
    let signs: &[f64] = match t.scheme {
        Scheme::Forward => &[1.0],
        Scheme::Central => &[1.0, -1.0],
    };
    // Runs (component, sign); a forward paired tangent adds the null run (sign 0) last.
    let mut runs: Vec<(usize, f64)> = (0..4).flat_map(|c| signs.iter().map(move |&sg| (c, sg))).collect();
    let null = paired && t.scheme == Scheme::Forward;
    if null {
        runs.push((0, 0.0));
    }
    // Paired runs all drive in the steps of a normal component's ε (a shear one would take
    // fewer), so that every run, the null one included, takes the same steps.
    let drive_k = if paired {
        let mut target = main.cell.f;
        target[(0, 0)] += t.eps;
        drive_steps(main, &target, t.inertial, sigma0)?
    } else {
        0
    };
    let run = |ws: &mut Workspace, &(c, sg): &(usize, f64)| -> Result<(Mat2, f64)> {
        let mut sim = main.clone();
        let mut target = sim.cell.f;
        target[(c / 2, c % 2)] += sg * t.eps;
        let p = if paired {
            if sg == 0.0 {
                hold(&mut sim, ws, drive_k)?;
            } else {
                drive_in_steps(&mut sim, ws, &target, drive_k)?;
            }
            hold_mean(&mut sim, ws, t.paired_steps)?
        } else {
            settle(&mut sim, ws, &target, t.inertial, eq, sigma0)?
        };
        Ok((p, mean_square(&fluctuations(main, &sim))))
    };
    let answers: Vec<(Mat2, f64)> = if par == Par::Parallel {
        runs.par_iter().map_init(Workspace::default, run).collect::<Result<Vec<_>>>()?
    } else {
        runs.iter().map(|r| run(&mut ws, r)).collect::<Result<Vec<_>>>()?
    };
    let p_ref = if null { answers[runs.len() - 1].0 } else { p_main };
    let mut b = [0.0; 16];
    for (c, _) in runs.iter().enumerate().filter(|(_, r)| r.1 > 0.0) {
        let kl = runs[c].0;
        let dp = match t.scheme {
            Scheme::Forward => (answers[c].0 - p_ref) / t.eps,
            Scheme::Central => (answers[c].0 - answers[c + 1].0) / (2.0 * t.eps),
        };
        for i in 0..2 {
            for jj in 0..2 {
                b[idx4(i, jj, kl / 2, kl % 2)] = dp[(i, jj)];
            }
        }
    }
    let perturbed: Vec<f64> = runs.iter().zip(&answers).filter(|(r, _)| r.1 != 0.0).map(|(_, a)| a.1).collect();
    let fluct_pert_ms = perturbed.iter().sum::<f64>() / perturbed.len() as f64;
    Ok(TangentDetail { p_main, b, fluct_main_ms: mean_square(&fluct_main), fluct_main, fluct_pert_ms })
}

/// `steps` DEM steps with every component of F held where it is.
fn hold(sim: &mut Simulation, ws: &mut Workspace, steps: u64) -> Result<()> {
    sim.set_control(Control::hold(sim.cell.f));
    sim.steps(ws, steps)
}

/// [`hold`], returning the mean P over the last half of the steps.
fn hold_mean(sim: &mut Simulation, ws: &mut Workspace, steps: u64) -> Result<Mat2> {
    sim.set_control(Control::hold(sim.cell.f));
    let mut sum = Mat2::zeros();
    let from = steps / 2;
    sim.steps(ws, from)?;
    for _ in from..steps {
        sim.step(ws)?;
        sum += piola_of(sim);
    }
    Ok(sum / (steps - from) as f64)
}

/// One tangent evaluation as a path reports it.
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
    /// Why the evaluation failed, when it did (the row is then NaN).
    pub failure: Option<String>,
}

impl TangentRow {
    /// The row of a tangent `b` with its min det Q.
    pub fn new(b: Tensor4, fluct_main: f64, fluct_pert: f64, field: Vec<Vec2>) -> Self {
        let (detq_min, theta_crit) = min_det_q(&b);
        TangentRow { b, detq_min, theta_crit, fluct_main, fluct_pert, field, failure: None }
    }
    /// The row of a perturbation tangent's result.
    pub fn from_detail(d: TangentDetail) -> Self {
        TangentRow::new(d.b, d.fluct_main_ms, d.fluct_pert_ms, d.fluct_main)
    }
    /// The row of a tangent evaluation that failed (NaN everywhere).
    pub fn failed(why: String) -> Self {
        TangentRow {
            b: [f64::NAN; 16],
            detq_min: f64::NAN,
            theta_crit: f64::NAN,
            fluct_main: f64::NAN,
            fluct_pert: f64::NAN,
            field: Vec::new(),
            failure: Some(why),
        }
    }
}
