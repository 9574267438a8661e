//! Scenes: JSON read with serde (`deny_unknown_fields`), then every number checked.
//! Errors name the file, the field and the value (exit code 2).

use crate::dem::cell::{Comp, PathKind};
use crate::dem::prepare::{dt_factor_limit, Equilibrium, LawSpec, Numerics, PrepSpec, Recipe, SampleSpec};
use crate::dem::Boundary;
use crate::error::{Error, Result};
use crate::math::Mat2;
use crate::rev::path::PathSpec;
use crate::rev::tangent::TangentSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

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
    /// Tangent evaluations along the path: `{"every": K, "df", "eps", "scheme", "inertial",
    /// "kind": "perturbation"|"contact_stiffness", "sliding": "keep_kt"|"drop_kt"}`.
    pub tangent: TangentSpec,
}

impl Scene {
    /// Reads and validates a scene file.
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
            scene.packing = Some(full);
        }
        Ok(scene)
    }

    /// Parses and validates scene text; `name` labels errors.
    pub fn parse(text: &str, name: &str) -> Result<Scene> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let scene: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            let reason = if inner.is_eof() || inner.is_syntax() {
                format!("malformed JSON: {inner}")
            } else {
                inner.to_string()
            };
            Error::input(name, if field == "." { "(document)" } else { &field }, "", &reason)
        })?;
        scene.validate(name)?;
        Ok(scene)
    }

    /// Checks every number: finite and in range.
    pub fn validate(&self, file: &str) -> Result<()> {
        let chk = |field: &str, v: f64, lo: f64, hi: f64, lo_open: bool| -> Result<()> {
            let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
            if ok {
                Ok(())
            } else {
                let range = format!("must be finite and in {}{lo}, {hi}]", if lo_open { "(" } else { "[" });
                Err(Error::input(file, field, v, &range))
            }
        };
        let s = &self.sample;
        if !(10..=2_000_000).contains(&s.n) {
            return Err(Error::input(file, "sample.n", s.n, "must be in [10, 2000000]"));
        }
        chk("sample.radius_ratio", s.radius_ratio, 1.0, 10.0, false)?;
        chk("sample.mean_diameter", s.mean_diameter, 0.0, 1e6, true)?;
        chk("sample.density", s.density, 0.0, 1e9, true)?;
        chk("sample.initial_solid_fraction", s.initial_solid_fraction, 0.0, 0.6, true)?;
        let c = &self.contact;
        chk("contact.kappa", c.kappa, 0.0, 1e9, true)?;
        chk("contact.kt_over_kn", c.kt_over_kn, 0.0, 10.0, false)?;
        chk("contact.damping_ratio", c.damping_ratio, 0.0, 2.0, false)?;
        chk("contact.mu", c.mu, 0.0, 100.0, false)?;
        let p = &self.preparation;
        chk("preparation.sigma0", p.sigma0, 0.0, 1e9, true)?;
        chk("preparation.mu_prep", p.mu_prep, 0.0, 100.0, false)?;
        chk("preparation.inertial", p.inertial, 0.0, 0.1, true)?;
        chk("preparation.servo_gain", p.servo_gain, 0.0, 1.0, true)?;
        chk("preparation.switch_fraction", p.switch_fraction, 0.0, 1.0, true)?;
        check_equilibrium(&p.equilibrium, "preparation.equilibrium", file)?;
        let n = &self.numerics;
        let limit = dt_factor_limit(c.damping_ratio, c.kt_over_kn);
        if !(n.dt_factor.is_finite() && n.dt_factor > 0.0 && n.dt_factor <= limit) {
            return Err(Error::input(
                file,
                "numerics.dt_factor",
                n.dt_factor,
                &format!(
                    "must be in (0, {limit:.4}]: beyond it Gear PC3 is unstable for two discs at damping ratio {}",
                    c.damping_ratio
                ),
            ));
        }
        chk("numerics.skin", n.skin, 0.0, 10.0, true)?;
        if let Boundary::Walls { mu } = self.boundary {
            chk("boundary.walls.mu", mu, 0.0, 100.0, false)?;
        }
        let l = &self.loading;
        for i in 0..2 {
            for j in 0..2 {
                chk(&format!("loading.g0[{i}][{j}]"), l.g0[i][j], -10.0, 10.0, false)?;
                chk(&format!("loading.stress[{i}][{j}]"), l.stress[i][j], -1e3 * p.sigma0, 1e3 * p.sigma0, false)?;
            }
        }
        chk("loading.inertial_number", l.inertial_number, 0.0, 0.1, true)?;
        chk("loading.alpha_end", l.alpha_end, 0.0, 100.0, true)?;
        chk("loading.output_every", l.output_every, 0.0, l.alpha_end, true)?;
        chk("loading.servo_gain", l.servo_gain, 0.0, 1.0, true)?;
        chk("loading.servo_cap", l.servo_cap, 1.0, 1e6, false)?;
        check_equilibrium(&l.equilibrium, "loading.equilibrium", file)?;
        let t = &self.tangent;
        if t.every > 1_000_000 {
            return Err(Error::input(file, "tangent.every", t.every, "must be in [0, 1000000]"));
        }
        chk("tangent.df", t.df, 0.0, 1.0, false)?;
        chk("tangent.eps", t.eps, 0.0, 0.1, true)?;
        chk("tangent.inertial", t.inertial, 0.0, 0.1, true)?;
        chk("tangent.unbalanced", t.unbalanced, 0.0, 1.0, true)?;
        if t.bisect > 30 {
            return Err(Error::input(file, "tangent.bisect", t.bisect, "must be in [0, 30]"));
        }
        if l.path == PathKind::ConstantArea {
            let g = l.g0;
            if g[0][1] != 0.0 || g[1][0] != 0.0 || g[1][1] != -g[0][0] {
                return Err(Error::input(
                    file,
                    "loading.g0",
                    format!("{g:?}"),
                    "the constant_area path needs G0 = diag(g, -g)",
                ));
            }
            if l.alpha_end * g[0][0] <= -1.0 {
                return Err(Error::input(
                    file,
                    "loading.alpha_end",
                    l.alpha_end,
                    "lambda = 1 + alpha*G0_11 must stay > 0",
                ));
            }
        }
        if l.path == PathKind::Linear {
            let g = Mat2::new(l.g0[0][0], l.g0[0][1], l.g0[1][0], l.g0[1][1]);
            if let Some(k) =
                (0..=100).find(|&k| (Mat2::identity() + g * (l.alpha_end * k as f64 / 100.0)).determinant() <= 0.0)
            {
                let a = l.alpha_end * k as f64 / 100.0;
                return Err(Error::input(
                    file,
                    "loading.g0",
                    format!("{:?}", l.g0),
                    &format!("det F(alpha) <= 0 at alpha = {a}"),
                ));
            }
        }
        let spec = self.path_spec();
        if !(crate::rev::path::strain_rate_per_alpha(&spec.g0, &spec.comps) > 0.0) {
            return Err(Error::input(
                file,
                "loading.g0",
                format!("{:?}", l.g0),
                "no strain-controlled component has a rate",
            ));
        }
        Ok(())
    }

    /// The preparation recipe.
    pub fn recipe(&self) -> Recipe {
        Recipe {
            sample: self.sample.clone(),
            contact: self.contact.clone(),
            preparation: self.preparation.clone(),
            numerics: self.numerics.clone(),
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

fn check_equilibrium(e: &Equilibrium, at: &str, file: &str) -> Result<()> {
    for (f, v) in [("unbalanced", e.unbalanced), ("stress", e.stress)] {
        if !(v.is_finite() && v > 0.0 && v <= 1.0) {
            return Err(Error::input(file, &format!("{at}.{f}"), v, "must be finite and in (0, 1]"));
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
