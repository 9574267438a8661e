//! Scenes: JSON read with serde (`deny_unknown_fields`), then every number checked.
//! Errors name the file, the field and the value (exit code 2). The scene's sections are the
//! input types; [`Scene::recipe`] and [`Scene::path_spec`] turn them into the core's.

use crate::dem::cell::{Comp, PathKind};
use crate::dem::contact::{ContactLaw, TorqueArm};
use crate::dem::prepare::{dt_factor_limit, Gas, Recipe};
use crate::dem::{Boundary, Equilibrium};
use crate::error::{num, Error, Result};
use crate::math::Mat2;
use crate::rev::drive::strain_rate_per_alpha;
use crate::rev::path::PathSpec;
use crate::rev::tangent::{Reference, TangentKind, TangentSpec};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod tangent;
use tangent::validate_variants;
pub use tangent::{check_tangent_fields, validate_tangent};

/// Grain-size distribution and the initial gas.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SampleSpec {
    pub n: u32,
    pub seed: u64,
    /// Rmax/Rmin; radii are uniform in [Rmin, Rmax].
    pub radius_ratio: f64,
    /// Mean diameter ⟨d⟩ = Rmin + Rmax (the length unit of the examples).
    pub mean_diameter: f64,
    /// Grain density ρ: m = ρπR².
    pub density: f64,
    /// Solid fraction of the initial gas.
    pub initial_solid_fraction: f64,
}

impl Default for SampleSpec {
    fn default() -> Self {
        SampleSpec { n: 400, seed: 1, radius_ratio: 2.5, mean_diameter: 1.0, density: 1.0, initial_solid_fraction: 0.4 }
    }
}

/// Isotropic compaction.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PrepSpec {
    /// Confining stress σ0 (compression, > 0).
    pub sigma0: f64,
    /// Friction during compaction (0 gives dense samples).
    pub mu_prep: f64,
    /// Inertial number of the gas compaction, `I = ε̇·sqrt(⟨m⟩/σ0)`; also the servo's rate cap.
    pub inertial: f64,
    /// Servo gain β: `Ḟ = β·(σ* − σ)/(M·dt)`, M the affine stiffness (see `Control`).
    pub servo_gain: f64,
    /// The gas compaction switches to the servo once p ≥ this fraction of σ0.
    pub switch_fraction: f64,
    pub equilibrium: Equilibrium,
}

impl Default for PrepSpec {
    fn default() -> Self {
        PrepSpec {
            sigma0: 1.0,
            mu_prep: 0.0,
            inertial: 1e-2,
            servo_gain: 0.01,
            switch_fraction: 0.1,
            equilibrium: Equilibrium::default(),
        }
    }
}

/// Numerical parameters.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Numerics {
    /// dt = c·sqrt(m_min/kn).
    pub dt_factor: f64,
    /// Verlet skin, in units of ⟨d⟩.
    pub skin: f64,
}

impl Default for Numerics {
    fn default() -> Self {
        Numerics { dt_factor: 0.08, skin: 0.15 }
    }
}

/// Contact law as a scene gives it (κ = kn/σ0).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LawSpec {
    pub kappa: f64,
    pub kt_over_kn: f64,
    pub damping_ratio: f64,
    pub mu: f64,
    pub clip_tension: bool,
    /// `"radius"` (default) or `"contact_point"` (YADE's r − δ/2).
    pub torque_arm: TorqueArm,
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec {
            kappa: 1000.0,
            kt_over_kn: 1.0,
            damping_ratio: 0.7,
            mu: 0.5,
            clip_tension: true,
            torque_arm: TorqueArm::Radius,
        }
    }
}

impl LawSpec {
    /// The contact law at stress scale σ0 with friction μ: kn = κσ0, kt = (kt/kn)·kn.
    pub fn law(&self, sigma0: f64, mu: f64) -> ContactLaw {
        let kn = self.kappa * sigma0;
        ContactLaw {
            kn,
            kt: self.kt_over_kn * kn,
            zeta: self.damping_ratio,
            mu,
            clip_tension: self.clip_tension,
            torque_arm: self.torque_arm,
        }
    }
}

/// How a component of F is driven, as a scene spells it.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum CompKind {
    Strain,
    Stress,
}

/// The loading path.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LoadingSpec {
    /// "linear": F(α) = I + α·G0 (the paper's path); "constant_area": F = diag(λ, 1/λ) with
    /// λ = 1 + α·G0_11 (needs G0 = diag(g, −g)).
    pub path: PathKind,
    /// G0 in F(α) = I + α·G0, rows [[G11, G12], [G21, G22]].
    pub g0: [[f64; 2]; 2],
    /// "strain" or "stress" per component of F.
    pub control: [[CompKind; 2]; 2],
    /// Target Cauchy stress for "stress" components (tension > 0).
    pub stress: [[f64; 2]; 2],
    pub inertial_number: f64,
    pub alpha_end: f64,
    pub output_every: f64,
    pub relax_at_output: bool,
    /// Servo gain β (fraction of the stress error corrected per step at the affine stiffness,
    /// in (0, 1]) and rate cap as a multiple of the path's ε̇.
    pub servo_gain: f64,
    pub servo_cap: f64,
    pub equilibrium: Equilibrium,
}

impl Default for LoadingSpec {
    fn default() -> Self {
        LoadingSpec {
            path: PathKind::Linear,
            g0: [[0.2, 0.0], [0.0, -0.2]],
            control: [[CompKind::Strain; 2]; 2],
            stress: [[-1.0, 0.0], [0.0, -1.0]],
            inertial_number: 1e-3,
            alpha_end: 1.0,
            output_every: 0.01,
            relax_at_output: false,
            servo_gain: 0.03,
            servo_cap: 10.0,
            equilibrium: Equilibrium { unbalanced: 1e-3, stress: 1e-3, check_every: 100, max_steps: 1_000_000 },
        }
    }
}

/// A whole scene.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    pub description: String,
    pub sample: SampleSpec,
    /// A packing file to load instead of preparing one (relative to the scene's folder).
    pub packing: Option<PathBuf>,
    pub contact: LawSpec,
    pub preparation: PrepSpec,
    pub numerics: Numerics,
    /// `"periodic"` (PLC) or `{"walls": {"mu": μ_w}}` (WLC, frictionless walls for μ_w = 0).
    pub boundary: Boundary,
    pub loading: LoadingSpec,
    /// Tangent evaluations along the path: `{"every": K, "kind": "condensed"|"perturbation"|
    /// "contact_stiffness", ...}` with each kind's settings (docs/tangents.md).
    pub tangent: TangentSpec,
}

/// The part of a packing file that a scene is checked against.
#[derive(Deserialize)]
struct PackingHead {
    summary: PackingSummaryHead,
}

#[derive(Deserialize)]
struct PackingSummaryHead {
    n: usize,
    boundary: String,
}

/// An input error in a file that `file` names at `field` (= `value`), as an error of `file`: its
/// message keeps the inner file, field and reason.
pub fn within(e: Error, file: &str, field: &str, value: &str) -> Error {
    match e {
        Error::Input { file: inner, field: f, value: v, reason } => Error::input(
            file,
            field,
            value,
            &format!("{inner}: field `{f}`{}: {reason}", if v.is_empty() { String::new() } else { format!(" = {v}") }),
        ),
        e => e,
    }
}

/// Steps one path may take (about 10 h for 400 discs at 35 ns per particle-step).
pub const PATH_STEP_BUDGET: f64 = 1e9;
/// Rows one path.csv may hold.
pub const MAX_OUTPUT_ROWS: f64 = 1e6;

/// `loading.output_every` must leave at least one step between rows (else the run would slow the
/// loading to one step per row) and at most [`MAX_OUTPUT_ROWS`] rows.
pub fn check_output_rows(file: &str, alpha_end: f64, output_every: f64, steps: f64) -> Result<()> {
    let rows = (alpha_end / output_every).round();
    if rows > MAX_OUTPUT_ROWS {
        return Err(Error::input_num(
            file,
            "loading.output_every",
            output_every,
            &format!("asks for {rows:.2e} rows of path.csv (at most {MAX_OUTPUT_ROWS:.0e} allowed)"),
        ));
    }
    if rows > steps.ceil() {
        return Err(Error::input_num(
            file,
            "loading.output_every",
            output_every,
            &format!(
                "asks for {rows:.2e} rows but the path takes about {:.2e} steps: one step per row would lower \
                 the loading rate {:.1}x; use output_every >= {:.3e}",
                steps.ceil(),
                rows / steps,
                alpha_end / steps.floor().max(1.0)
            ),
        ));
    }
    Ok(())
}

/// A range check: `v` finite and in `[lo, hi]` (`(lo, hi]` when `lo_open`).
fn check_range(file: &str, field: &str, v: f64, lo: f64, hi: f64, lo_open: bool) -> Result<()> {
    let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
    if ok {
        Ok(())
    } else {
        let range = format!(
            "must be finite and in {}{}, {}]",
            if lo_open { "(" } else { "[" },
            crate::error::num(lo),
            crate::error::num(hi)
        );
        Err(Error::input_num(file, field, v, &range))
    }
}

/// The largest relaxation of the perturbation runs, per unit ε, whose det Q the
/// speed-against-error study found converged (1e-5 at ε = 2e-6 was; 1e-4 was not).
pub const NOISY_RELAXATION_PER_EPS: f64 = 5.0;

/// The largest dt factor the speed-against-error study found accurate to about 1 % on the q/p
/// path (0.08 gave 0.87 %, 0.16 gave 11.7 %).
pub const DT_FACTOR_ACCURATE: f64 = 0.1;

impl Scene {
    /// Reads and validates a scene file; a packing it names must exist and agree with it.
    pub fn read(path: &Path) -> Result<Scene> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::input(&name, "(file)", "(unreadable)", &e.to_string()))?;
        let mut scene = Self::parse(&text, &name)?;
        if let Some(p) = &scene.packing {
            let full = if p.is_relative() { path.parent().unwrap_or(Path::new(".")).join(p) } else { p.clone() };
            if !full.is_file() {
                return Err(Error::input(&name, "packing", full.display(), "no such packing file"));
            }
            let sample_given = serde_json::from_str::<serde_json::Value>(&text)
                .ok()
                .is_some_and(|v| v.get("sample").and_then(|s| s.get("n")).is_some());
            scene.check_packing(&full, &name, sample_given)?;
            // The whole packing, checked as a state now rather than after the output folder is
            // set up: its error is the scene's, naming the packing file and its field.
            if let Err(e) = crate::io::packing::read(&full) {
                return Err(within(e, &name, "packing", &full.display().to_string()));
            }
            scene.packing = Some(full);
        }
        Ok(scene)
    }

    /// A packing contradicts the scene when its boundary differs, or its size differs from a
    /// `sample.n` that the scene states.
    fn check_packing(&self, packing: &Path, file: &str, sample_given: bool) -> Result<()> {
        let head: PackingHead = crate::io::json::read(packing, "packing")?;
        let want = self.boundary.name();
        if head.summary.boundary != want {
            return Err(Error::input(
                file,
                "boundary",
                want,
                &format!("the packing {} has boundary \"{}\"", packing.display(), head.summary.boundary),
            ));
        }
        if sample_given && head.summary.n != self.sample.n as usize {
            return Err(Error::input(
                file,
                "sample.n",
                self.sample.n,
                &format!("the packing {} has {} discs", packing.display(), head.summary.n),
            ));
        }
        Ok(())
    }

    /// Parses and validates scene text; `name` labels errors.
    pub fn parse(text: &str, name: &str) -> Result<Scene> {
        let scene: Scene = crate::io::json::parse(text, name)?;
        scene.validate(name)?;
        let v: serde_json::Value = serde_json::from_str(text).unwrap_or_default();
        check_tangent_fields(v.get("tangent"), "tangent", name)?;
        Ok(scene)
    }

    /// Checks every number: finite and in range, section by section.
    pub fn validate(&self, file: &str) -> Result<()> {
        self.validate_sample(file)?;
        self.validate_contact(file)?;
        self.validate_preparation(file)?;
        self.validate_numerics(file)?;
        self.validate_loading(file)?;
        self.validate_tangent(file)?;
        self.validate_path_shape(file)?;
        self.validate_budget(file)
    }

    /// Up-front cost checks, for what would otherwise hang, flood the disc or silently change
    /// the rate: from the sample's radii (uniform in [Rmin, Rmax], ⟨d⟩ = Rmin + Rmax) and
    /// density, `dt = c·sqrt(m_min/kn)` and the inertial time `t = sqrt(⟨m⟩/σ0)`,
    /// - the gas compaction needs about `(1 − sqrt(φ0/0.84))·t/(I_prep·dt)` steps, which must fit
    ///   in `preparation.equilibrium.max_steps`, and an undamped preparation cannot settle;
    /// - the path needs about `α_end·ε̇'·t/(I·dt)` steps (ε̇' the strain rate per unit α), at
    ///   most [`PATH_STEP_BUDGET`], and no more output rows than steps (one step per row would
    ///   lower the loading rate) nor more than [`MAX_OUTPUT_ROWS`].
    ///
    /// A scene with a packing skips the preparation checks (the path's are made on the packing
    /// by the run, see `rev::path::path_steps`).
    fn validate_budget(&self, file: &str) -> Result<()> {
        let s = &self.sample;
        let rmin = s.mean_diameter / (1.0 + s.radius_ratio);
        let rmax = rmin * s.radius_ratio;
        let r2 = if rmax > rmin { (rmax.powi(3) - rmin.powi(3)) / (3.0 * (rmax - rmin)) } else { rmin * rmin };
        let pi = std::f64::consts::PI;
        let (m_min, m_mean) = (s.density * pi * rmin * rmin, s.density * pi * r2);
        let s0 = self.preparation.sigma0;
        let dt = self.numerics.dt_factor * (m_min / (self.contact.kappa * s0)).sqrt();
        let t_ref = (m_mean / s0).sqrt();
        if self.packing.is_some() {
            return Ok(());
        }
        let p = &self.preparation;
        if self.contact.damping_ratio == 0.0 {
            return Err(Error::input_num(
                file,
                "contact.damping_ratio",
                0.0,
                "an undamped preparation keeps its kinetic energy and can never meet the equilibrium criterion: \
                 use a damping ratio > 0 (0.7 is the paper's), or load a prepared packing",
            ));
        }
        let gas = (1.0 - (s.initial_solid_fraction / 0.84).min(1.0).sqrt()) * t_ref / (p.inertial * dt);
        if !(gas <= p.equilibrium.max_steps as f64) {
            return Err(Error::input(
                file,
                "preparation.inertial, numerics.dt_factor",
                format!("{}, {}", num(p.inertial), num(self.numerics.dt_factor)),
                &format!(
                    "the gas compaction alone would need about {gas:.2e} steps, beyond \
                     preparation.equilibrium.max_steps = {}: raise the inertial number or the dt factor",
                    p.equilibrium.max_steps
                ),
            ));
        }
        let l = &self.loading;
        let spec = self.path_spec();
        let per_alpha = strain_rate_per_alpha(&spec.g0, &spec.comps);
        if per_alpha > 0.0 {
            let steps = l.alpha_end * per_alpha * t_ref / (l.inertial_number * dt);
            if !(steps <= PATH_STEP_BUDGET) {
                return Err(Error::input_num(
                    file,
                    "loading.inertial_number",
                    l.inertial_number,
                    &format!(
                        "the path to alpha_end = {} would need about {steps:.2e} steps, beyond the budget of {:.0e} \
                         steps per path: raise the inertial number or shorten the path",
                        num(l.alpha_end),
                        PATH_STEP_BUDGET
                    ),
                ));
            }
            check_output_rows(file, l.alpha_end, l.output_every, steps)?;
        }
        Ok(())
    }

    fn validate_sample(&self, file: &str) -> Result<()> {
        let s = &self.sample;
        if !(10..=2_000_000).contains(&s.n) {
            return Err(Error::input(file, "sample.n", s.n, "must be in [10, 2000000]"));
        }
        check_range(file, "sample.radius_ratio", s.radius_ratio, 1.0, 10.0, false)?;
        // Lower bounds keep m = ρπR² and dt = c·sqrt(m/kn) far from underflow.
        check_range(file, "sample.mean_diameter", s.mean_diameter, 1e-6, 1e6, false)?;
        check_range(file, "sample.density", s.density, 1e-6, 1e9, false)?;
        check_range(file, "sample.initial_solid_fraction", s.initial_solid_fraction, 0.0, 0.6, true)
    }

    fn validate_contact(&self, file: &str) -> Result<()> {
        let c = &self.contact;
        check_range(file, "contact.kappa", c.kappa, 0.0, 1e9, true)?;
        check_range(file, "contact.kt_over_kn", c.kt_over_kn, 0.0, 10.0, false)?;
        check_range(file, "contact.damping_ratio", c.damping_ratio, 0.0, 2.0, false)?;
        check_range(file, "contact.mu", c.mu, 0.0, 100.0, false)?;
        if let Boundary::Walls { mu } = self.boundary {
            check_range(file, "boundary.walls.mu", mu, 0.0, 100.0, false)?;
        }
        Ok(())
    }

    fn validate_preparation(&self, file: &str) -> Result<()> {
        let p = &self.preparation;
        check_range(file, "preparation.sigma0", p.sigma0, 0.0, 1e9, true)?;
        check_range(file, "preparation.mu_prep", p.mu_prep, 0.0, 100.0, false)?;
        check_range(file, "preparation.inertial", p.inertial, 0.0, 0.1, true)?;
        check_range(file, "preparation.servo_gain", p.servo_gain, 0.0, 1.0, true)?;
        check_range(file, "preparation.switch_fraction", p.switch_fraction, 0.0, 1.0, true)?;
        check_equilibrium(&p.equilibrium, "preparation.equilibrium", file)
    }

    /// Settings that are valid but measured to be inaccurate (validation/SPEED_VS_ERROR.md,
    /// isochoric biaxial, N = 1024, against a converged reference): a dt factor above
    /// [`DT_FACTOR_ACCURATE`] is stable but costs accuracy (early q/p error 0.87 % at c = 0.08,
    /// 11.7 % at 0.16, 70 % at 0.24). A run prints these and records them in `warnings.txt`.
    ///
    /// Perturbation tangents whose runs relax to an unbalanced ratio above
    /// [`NOISY_RELAXATION_PER_EPS`]·ε carry residual stress noise of the order of their
    /// response to ε: on the isochoric biaxial path (N = 1024, ε = 2e-6) the rows with
    /// det Q ≤ 0 went 17, 12, 3, 0 of 21 as the relaxation went 1e-3, 3e-4, 1e-4, 1e-5, and none
    /// was left on 3 seeds to α = 0.6 at 1e-5; the paper's 1e-4 onsets move with the sampling.
    pub fn accuracy_warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        let c = self.numerics.dt_factor;
        if c > DT_FACTOR_ACCURATE {
            w.push(format!(
                "numerics.dt_factor = {} is stable but inaccurate above {DT_FACTOR_ACCURATE}: the speed-against-error \
                 study measured an early q/p error of 11.7 % at 0.16 and 70 % at 0.24 against 0.87 % at the default 0.08 \
                 (validation/SPEED_VS_ERROR.md)",
                num(c)
            ));
        }
        let t = &self.tangent;
        let eps_min = t.variants.iter().map(|v| v.eps).fold(t.eps, f64::min);
        if t.every > 0
            && t.kind == TangentKind::Perturbation
            && t.reference == Reference::Relaxed
            && t.unbalanced > NOISY_RELAXATION_PER_EPS * eps_min * (1.0 + 1e-9)
        {
            w.push(format!(
                "tangent.unbalanced = {} is more than {NOISY_RELAXATION_PER_EPS} x {} = {}: the perturbation runs \
                 stop at a residual noise of the order of their response, so det Q <= 0 rows and the onset may be noise \
                 (the speed-against-error study found none left at unbalanced 1e-5 where 1e-4 gave onsets at 0.05-0.28; \
                 validation/SPEED_VS_ERROR.md); tangent.unbalanced <= {} gives a converged det Q",
                num(t.unbalanced),
                if eps_min < t.eps { "the smallest tangent.variants eps" } else { "tangent.eps" },
                num(eps_min),
                num(NOISY_RELAXATION_PER_EPS * eps_min)
            ));
        }
        w
    }

    fn validate_numerics(&self, file: &str) -> Result<()> {
        let (n, c) = (&self.numerics, &self.contact);
        let limit = dt_factor_limit(c.damping_ratio, c.kt_over_kn);
        if !(n.dt_factor.is_finite() && n.dt_factor > 0.0 && n.dt_factor <= limit) {
            return Err(Error::input_num(
                file,
                "numerics.dt_factor",
                n.dt_factor,
                &format!(
                    "must be in (0, {limit:.4}]: beyond it Gear PC3 is unstable for two discs at damping ratio {}",
                    c.damping_ratio
                ),
            ));
        }
        check_range(file, "numerics.skin", n.skin, 0.0, 10.0, true)
    }

    fn validate_loading(&self, file: &str) -> Result<()> {
        let (l, s0) = (&self.loading, self.preparation.sigma0);
        for i in 0..2 {
            for j in 0..2 {
                check_range(file, &format!("loading.g0[{i}][{j}]"), l.g0[i][j], -10.0, 10.0, false)?;
                check_range(file, &format!("loading.stress[{i}][{j}]"), l.stress[i][j], -1e3 * s0, 1e3 * s0, false)?;
            }
        }
        for i in 0..2 {
            if l.control[i][i] == CompKind::Stress && l.stress[i][i] >= 0.0 {
                return Err(Error::input_num(
                    file,
                    &format!("loading.stress[{i}][{i}]"),
                    l.stress[i][i],
                    "a stress-controlled normal component must be compressive (< 0): a cohesionless packing \
                     cannot carry tension, and the servo would pull it apart into a gas",
                ));
            }
        }
        check_range(file, "loading.inertial_number", l.inertial_number, 0.0, 0.1, true)?;
        check_range(file, "loading.alpha_end", l.alpha_end, 0.0, 100.0, true)?;
        check_range(file, "loading.output_every", l.output_every, 0.0, l.alpha_end, true)?;
        check_range(file, "loading.servo_gain", l.servo_gain, 0.0, 1.0, true)?;
        check_range(file, "loading.servo_cap", l.servo_cap, 1.0, 1e6, false)?;
        check_equilibrium(&l.equilibrium, "loading.equilibrium", file)
    }

    fn validate_tangent(&self, file: &str) -> Result<()> {
        validate_tangent(&self.tangent, "tangent", file)?;
        if self.tangent.every > 1_000_000 {
            return Err(Error::input(file, "tangent.every", self.tangent.every, "must be in [0, 1000000]"));
        }
        if self.tangent.bisect > 30 {
            return Err(Error::input(file, "tangent.bisect", self.tangent.bisect, "must be in [0, 30]"));
        }
        // A tangent's main step spans `every` output intervals of the path: more than the
        // whole path would drive the REV beyond the path's end (minutes of DEM, then NaN).
        let l = &self.loading;
        let rows = (l.alpha_end / l.output_every).round().max(1.0);
        if self.tangent.every > 0 && f64::from(self.tangent.every) > rows {
            return Err(Error::input(
                file,
                "tangent.every",
                self.tangent.every,
                &format!(
                    "asks for a tangent every {} output rows, but the path has {rows:.0} (alpha_end / output_every): \
                     a tangent's main step spans `every` rows of the path, so `every` must be at most {rows:.0}",
                    self.tangent.every
                ),
            ));
        }
        validate_variants(&self.tangent, file)
    }

    /// The path's shape: the constant-area path's G0, F(α) invertible along a linear path, and
    /// a strain-controlled rate.
    fn validate_path_shape(&self, file: &str) -> Result<()> {
        let l = &self.loading;
        let g = l.g0;
        match l.path {
            PathKind::ConstantArea => {
                if g[0][1] != 0.0 || g[1][0] != 0.0 || g[1][1] != -g[0][0] {
                    return Err(Error::input(
                        file,
                        "loading.g0",
                        format!("{g:?}"),
                        "the constant_area path needs G0 = diag(g, -g)",
                    ));
                }
                if l.alpha_end * g[0][0] <= -1.0 {
                    return Err(Error::input_num(
                        file,
                        "loading.alpha_end",
                        l.alpha_end,
                        "lambda = 1 + alpha*G0_11 must stay > 0",
                    ));
                }
            }
            PathKind::Linear => {
                let gm = Mat2::new(g[0][0], g[0][1], g[1][0], g[1][1]);
                let det_at = |k: u32| (Mat2::identity() + gm * (l.alpha_end * f64::from(k) / 100.0)).determinant();
                if let Some(k) = (0..=100).find(|&k| det_at(k) <= 0.0) {
                    let a = l.alpha_end * f64::from(k) / 100.0;
                    return Err(Error::input(
                        file,
                        "loading.g0",
                        format!("{g:?}"),
                        &format!("det F(alpha) <= 0 at alpha = {a}"),
                    ));
                }
            }
        }
        let spec = self.path_spec();
        if !(strain_rate_per_alpha(&spec.g0, &spec.comps) > 0.0) {
            return Err(Error::input(
                file,
                "loading.g0",
                format!("{g:?}"),
                "no strain-controlled component has a rate",
            ));
        }
        Ok(())
    }

    /// The preparation recipe.
    pub fn recipe(&self) -> Recipe {
        let (s, p) = (&self.sample, &self.preparation);
        Recipe {
            gas: Gas {
                n: s.n,
                seed: s.seed,
                radius_ratio: s.radius_ratio,
                mean_diameter: s.mean_diameter,
                density: s.density,
                initial_solid_fraction: s.initial_solid_fraction,
            },
            law: self.contact.law(p.sigma0, self.contact.mu),
            mu_prep: p.mu_prep,
            sigma0: p.sigma0,
            inertial: p.inertial,
            servo_gain: p.servo_gain,
            switch_fraction: p.switch_fraction,
            equilibrium: p.equilibrium.clone(),
            dt_factor: self.numerics.dt_factor,
            skin: self.numerics.skin * s.mean_diameter,
            boundary: self.boundary,
        }
    }

    /// The loading path in core form.
    pub fn path_spec(&self) -> PathSpec {
        let l = &self.loading;
        let mut comps = [Comp::Strain; 4];
        for (c, comp) in comps.iter_mut().enumerate() {
            let (i, j) = (c / 2, c % 2);
            if l.control[i][j] == CompKind::Stress {
                *comp = Comp::Stress(l.stress[i][j]);
            }
        }
        PathSpec {
            g0: Mat2::new(l.g0[0][0], l.g0[0][1], l.g0[1][0], l.g0[1][1]),
            kind: l.path,
            comps,
            inertial: l.inertial_number,
            alpha_end: l.alpha_end,
            output_every: l.output_every,
            relax_at_output: l.relax_at_output,
            servo_gain: l.servo_gain,
            servo_cap: l.servo_cap,
            sigma0: self.preparation.sigma0,
            equilibrium: l.equilibrium.clone(),
            tangent: self.tangent.clone(),
        }
    }
}

/// The recipe that the bench, the criterion bench and the tests prepare quickly: the default
/// scene's, `n` discs, seed `seed`, to a looser equilibrium (1e-2), since only the state's
/// cost or its invariants matter there, not its precise equilibrium.
pub fn loose_recipe(n: u32, seed: u64) -> Recipe {
    let mut scene = Scene::default();
    scene.sample.n = n;
    scene.sample.seed = seed;
    scene.preparation.equilibrium.unbalanced = 1e-2;
    scene.preparation.equilibrium.stress = 1e-2;
    scene.recipe()
}

/// Checks an equilibrium criterion at `at`.
pub fn check_equilibrium(e: &Equilibrium, at: &str, file: &str) -> Result<()> {
    for (f, v) in [("unbalanced", e.unbalanced), ("stress", e.stress)] {
        if !(v.is_finite() && v > 0.0 && v <= 1.0) {
            return Err(Error::input_num(file, &format!("{at}.{f}"), v, "must be finite and in (0, 1]"));
        }
    }
    if !(1..=10_000_000).contains(&e.check_every) {
        return Err(Error::input(file, &format!("{at}.check_every"), e.check_every, "must be in [1, 10000000]"));
    }
    if !(1..=1_000_000_000_000).contains(&e.max_steps) {
        return Err(Error::input(file, &format!("{at}.max_steps"), e.max_steps, "must be in [1, 1e12]"));
    }
    Ok(())
}
