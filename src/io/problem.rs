//! FE² problems: JSON read with serde (`deny_unknown_fields`), every value checked, errors
//! naming the file, the field and the value (exit code 2). The sections turn into the core's
//! mesh, loads, stepping and material.

use crate::dem::{Boundary, Equilibrium};
use crate::error::{Error, Result};
use crate::fe2::plan::{Assign, Region};
use crate::fem::{
    BodyForce, Diagonal, Dirichlet, ElementKind, Loads, Mesh, NewtonSettings, Pressure, Rectangle, Stepping,
};
use crate::io::scene::{check_tangent_fields, LawSpec, Numerics, PrepSpec, SampleSpec, Scene};
use crate::rev::material::{Protocol, RevSettings};
use crate::rev::tangent::TangentSpec;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod rev;
pub use rev::validate_rev;

/// `"mesh"`: a structured rectangle or a Gmsh file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MeshSpec {
    Rectangle(RectangleSpec),
    /// An MSH 4.1 file (relative to the problem's folder); physical lines are the tags.
    Gmsh(PathBuf),
}

/// `{"size": [lx, ly], "cells": [nx, ny], "element": "t3"|"t6"|"q4"|"q8"|"q9", "diagonal": "right"|"left"}`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RectangleSpec {
    pub size: [f64; 2],
    pub cells: [usize; 2],
    pub element: ElementKind,
    /// Triangles only (default `"right"`: bottom-left → top-right, dolfinx's default).
    #[serde(default)]
    pub diagonal: Diagonal,
}

/// `{"on": TAG, "ux": v, "uy": v}` (either may be left out) or `{"on": TAG, "grad": H}`
/// (u = λ·H·X); values are reached at λ = 1, ramped linearly. With `"at": [x, y]` only the
/// tag's node nearest to that point is constrained (a point support).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DirichletSpec {
    pub on: String,
    #[serde(default)]
    pub at: Option<[f64; 2]>,
    #[serde(default)]
    pub ux: Option<f64>,
    #[serde(default)]
    pub uy: Option<f64>,
    #[serde(default)]
    pub grad: Option<[[f64; 2]; 2]>,
}

/// `{"on": TAG, "value": p, "follower": true|false, "ramp": false}`: a normal pressure,
/// positive inward, held from step 0 unless `ramp`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PressureSpec {
    pub on: String,
    pub value: f64,
    /// Follows the deformed normal (with its load stiffness), or stays a dead load.
    pub follower: bool,
    #[serde(default)]
    pub ramp: bool,
}

/// `{"value": [bx, by], "ramp": true}`: a body force per unit reference area.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BodyForceSpec {
    pub value: [f64; 2],
    #[serde(default)]
    pub ramp: bool,
}

/// `"material"`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum MaterialSpec {
    NeoHookean { mu: f64, lambda: f64 },
    LinearElastic { young: f64, poisson: f64 },
    Rev(Box<RevSpec>),
}

/// A packing: a file (relative to the problem's folder) or the packing object itself.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum PackingRef {
    File(PathBuf),
    Inline(Box<serde_json::Value>),
}

/// A weak zone: the Gauss points inside `region` get friction `mu` and/or the packing prepared
/// from `seed` (or the file `packing`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WeakZoneSpec {
    pub region: Region,
    #[serde(default)]
    pub mu: Option<f64>,
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub packing: Option<PathBuf>,
}

/// `"material": {"rev": {...}}`: the DEM REV, described by the sections of a `femxdem rev`
/// scene (sample, contact, preparation, numerics, boundary, packing) and how it answers as a
/// Gauss point.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RevSpec {
    pub sample: SampleSpec,
    pub contact: LawSpec,
    pub preparation: PrepSpec,
    pub numerics: Numerics,
    pub boundary: Boundary,
    /// The packing of `"same"` (default: prepared from `sample.seed`).
    pub packing: Option<PackingRef>,
    /// Packing files of a pool (`"assign": {"pool": {"size": K, ...}}` takes the first K).
    pub pool_packings: Vec<PathBuf>,
    pub assign: Assign,
    /// `"equilibrium"` (the paper's) or `{"fixed_steps": {"steps": n}}` (YADE FEMxDEM's).
    pub protocol: Protocol,
    /// Inertial number of an evaluation's increment (equilibrium protocol).
    pub inertial_number: f64,
    pub equilibrium: Equilibrium,
    /// The tangent: `"kind": "perturbation"|"contact_stiffness"`, `df`, `eps`, `scheme`,
    /// `inertial`, `sliding`, `unbalanced` (`every` and `bisect` are a path's, not allowed).
    pub tangent: TangentSpec,
    /// The tangent of the det Q maps when it is not Newton's (e.g. Newton on the contact
    /// stiffness, det Q from the paper's perturbation tangent), computed once per load step.
    pub detq_tangent: Option<TangentSpec>,
    /// Answer from the state reached when a relaxation does not settle within
    /// `equilibrium.max_steps` (counted and reported), instead of cutting the step back.
    pub accept_unsettled: bool,
    pub weak_zones: Vec<WeakZoneSpec>,
    /// `{"predictor": "condensed", "audit": f, "tolerance": t, "continued": c}`: answer from the
    /// elastic prediction where it holds, and with `continued` continue the step's previous DEM
    /// trial (`rev::adaptive`); `{}` takes the defaults. Not written when off (nor `continued`
    /// when false), so a run started before the field existed keeps its key and resumes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<crate::rev::adaptive::Adaptive>,
}

impl Default for RevSpec {
    fn default() -> Self {
        let s = RevSettings::default();
        RevSpec {
            sample: SampleSpec::default(),
            contact: LawSpec::default(),
            preparation: PrepSpec::default(),
            numerics: Numerics::default(),
            boundary: Boundary::Periodic,
            packing: None,
            pool_packings: Vec::new(),
            assign: Assign::Same,
            protocol: s.protocol,
            inertial_number: s.inertial,
            equilibrium: s.equilibrium,
            tangent: s.tangent,
            detq_tangent: None,
            accept_unsettled: false,
            weak_zones: Vec::new(),
            adaptive: None,
        }
    }
}

impl RevSpec {
    /// The REV as a `femxdem rev` scene (for preparation and the loading-time law).
    pub fn scene(&self) -> Scene {
        Scene {
            sample: self.sample.clone(),
            contact: self.contact.clone(),
            preparation: self.preparation.clone(),
            numerics: self.numerics.clone(),
            boundary: self.boundary,
            ..Scene::default()
        }
    }
    /// Makes the relative packing paths relative to `dir` (the folder of the file read).
    pub fn resolve_paths(&mut self, dir: &Path) {
        let resolve = |f: &mut PathBuf| {
            if f.is_relative() {
                *f = dir.join(&*f);
            }
        };
        if let Some(PackingRef::File(f)) = &mut self.packing {
            resolve(f);
        }
        self.pool_packings.iter_mut().for_each(resolve);
        for z in &mut self.weak_zones {
            if let Some(f) = &mut z.packing {
                resolve(f);
            }
        }
    }
    /// Where the section does not state `sample.n`, the size of its given packing (the first of
    /// `packing`, `pool_packings` and the weak zones' packings), so that every packing of the
    /// batch, given or prepared, has the same size; given packings that differ from `sample.n`
    /// are refused when the batch is built.
    pub fn fill_sample_n(&mut self) -> Result<()> {
        let first = match &self.packing {
            Some(p) => Some(p.clone()),
            None => self
                .pool_packings
                .first()
                .or(self.weak_zones.iter().find_map(|z| z.packing.as_ref()))
                .map(|f| PackingRef::File(f.clone())),
        };
        if let Some(p) = first {
            if let Some(n) = size_of_ref(&p)? {
                self.sample.n = n;
            }
        }
        Ok(())
    }

    /// How the REV answers as a material point.
    pub fn settings(&self) -> RevSettings {
        RevSettings {
            sigma0: self.preparation.sigma0,
            inertial: self.inertial_number,
            equilibrium: self.equilibrium.clone(),
            protocol: self.protocol,
            tangent: self.tangent.clone(),
            analysis: self.detq_tangent.clone(),
            accept_unsettled: self.accept_unsettled,
            adaptive: self.adaptive,
        }
    }
}

fn one() -> usize {
    1
}

fn min_fraction() -> f64 {
    Stepping::default().min_fraction
}

fn max_cutbacks() -> usize {
    Stepping::default().max_cutbacks
}

/// `step_<k>.vtu` files one run may write.
pub const MAX_VTU_FILES: usize = 10_000;
/// Rows one `gauss.csv` may hold (about 2.5 GB).
pub const MAX_GAUSS_ROWS: f64 = 1e7;

/// A whole FE² problem.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Problem {
    #[serde(default)]
    pub description: String,
    pub mesh: MeshSpec,
    /// Gauss rule degree (default: the element's).
    #[serde(default)]
    pub quadrature_degree: Option<usize>,
    pub material: MaterialSpec,
    #[serde(default)]
    pub dirichlet: Vec<DirichletSpec>,
    #[serde(default)]
    pub pressure: Vec<PressureSpec>,
    #[serde(default)]
    pub body_force: Option<BodyForceSpec>,
    /// Equal increments of the load factor λ from 0 to 1.
    #[serde(default = "one")]
    pub steps: usize,
    /// A cut-back halves the step, down to this fraction of a nominal step (at least 1e-6).
    #[serde(default = "min_fraction")]
    pub min_fraction: f64,
    /// Cut-backs allowed in one nominal step before the run fails.
    #[serde(default = "max_cutbacks")]
    pub max_cutbacks: usize,
    #[serde(default)]
    pub newton: NewtonSettings,
    /// `step_<k>.vtu` every this many nominal steps (0: none).
    #[serde(default = "one")]
    pub output_every: usize,
    /// The file it was read from (for messages; not part of the problem).
    #[serde(skip)]
    pub file: String,
}

fn check(file: &str, field: &str, v: f64, ok: bool, what: &str) -> Result<()> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(Error::input_num(file, field, v, what))
    }
}

impl Problem {
    /// Reads and validates a problem file; relative paths are resolved from its folder.
    pub fn read(path: &Path) -> Result<Problem> {
        let name = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| Error::input(&name, "(file)", "(unreadable)", &e.to_string()))?;
        Self::parse(&text, &name, path.parent().unwrap_or(Path::new(".")))
    }

    /// Parses and validates problem text (labelled `name` in errors); relative paths are
    /// resolved from `dir`.
    pub fn parse(text: &str, name: &str, dir: &Path) -> Result<Problem> {
        let mut p: Problem = crate::io::json::parse(text, name)?;
        let resolve = |f: &mut PathBuf| {
            if f.is_relative() {
                *f = dir.join(&*f);
            }
        };
        if let MeshSpec::Gmsh(f) = &mut p.mesh {
            resolve(f);
        }
        if let MaterialSpec::Rev(r) = &mut p.material {
            r.resolve_paths(dir);
            if !sample_n_stated(text, &["material", "rev"]) {
                r.fill_sample_n()?;
            }
        }
        p.validate(name)?;
        let v: serde_json::Value = serde_json::from_str(text).unwrap_or_default();
        let rev = v.get("material").and_then(|m| m.get("rev"));
        for t in ["tangent", "detq_tangent"] {
            check_tangent_fields(rev.and_then(|r| r.get(t)), &format!("material.rev.{t}"), name)?;
        }
        p.file = name.into();
        Ok(p)
    }

    /// Checks every value.
    pub fn validate(&self, file: &str) -> Result<()> {
        self.validate_mesh(file)?;
        self.validate_loads(file)?;
        self.validate_stepping(file)?;
        match &self.material {
            MaterialSpec::NeoHookean { mu, lambda } => {
                check(file, "material.neo_hookean.mu", *mu, *mu > 0.0 && *mu <= 1e12, "must be in (0, 1e12]")?;
                check(
                    file,
                    "material.neo_hookean.lambda",
                    *lambda,
                    *lambda > -*mu && lambda.abs() <= 1e12,
                    "must be > -mu",
                )
            }
            MaterialSpec::LinearElastic { young, poisson } => {
                check(
                    file,
                    "material.linear_elastic.young",
                    *young,
                    *young > 0.0 && *young <= 1e12,
                    "must be in (0, 1e12]",
                )?;
                check(
                    file,
                    "material.linear_elastic.poisson",
                    *poisson,
                    *poisson > -1.0 && *poisson < 0.5,
                    "must be in (-1, 0.5)",
                )
            }
            MaterialSpec::Rev(r) => validate_rev(r, file),
        }
    }

    fn validate_mesh(&self, file: &str) -> Result<()> {
        match &self.mesh {
            MeshSpec::Rectangle(r) => {
                for c in 0..2 {
                    check(
                        file,
                        &format!("mesh.rectangle.size[{c}]"),
                        r.size[c],
                        r.size[c] > 0.0 && r.size[c] <= 1e9,
                        "must be in (0, 1e9]",
                    )?;
                    if !(1..=2000).contains(&r.cells[c]) {
                        return Err(Error::input(
                            file,
                            &format!("mesh.rectangle.cells[{c}]"),
                            r.cells[c],
                            "must be in [1, 2000]",
                        ));
                    }
                }
                if r.cells[0] * r.cells[1] > 1_000_000 {
                    return Err(Error::input(
                        file,
                        "mesh.rectangle.cells",
                        format!("{:?}", r.cells),
                        "more than 1e6 cells",
                    ));
                }
            }
            MeshSpec::Gmsh(f) => {
                if !f.is_file() {
                    return Err(Error::input(file, "mesh.gmsh", f.display(), "no such mesh file"));
                }
            }
        }
        if let Some(q) = self.quadrature_degree {
            if !(1..=6).contains(&q) {
                return Err(Error::input(file, "quadrature_degree", q, "must be in [1, 6]"));
            }
        }
        Ok(())
    }

    fn validate_loads(&self, file: &str) -> Result<()> {
        for (k, d) in self.dirichlet.iter().enumerate() {
            let at = format!("dirichlet[{k}]");
            if d.on.is_empty() {
                return Err(Error::input(file, &format!("{at}.on"), "\"\"", "must name a boundary tag"));
            }
            let comps = d.ux.is_some() || d.uy.is_some();
            match (comps, d.grad) {
                (true, Some(_)) => return Err(Error::input(file, &at, "", "give ux/uy or grad, not both")),
                (false, None) => return Err(Error::input(file, &at, "", "prescribes nothing: give ux, uy or grad")),
                _ => {}
            }
            if let Some(x) = d.at {
                for (c, v) in x.iter().enumerate() {
                    check(file, &format!("{at}.at[{c}]"), *v, true, "must be finite")?;
                }
            }
            for (f, v) in [("ux", d.ux), ("uy", d.uy)] {
                if let Some(v) = v {
                    check(file, &format!("{at}.{f}"), v, v.abs() <= 1e9, "must be finite, |v| <= 1e9")?;
                }
            }
            if let Some(h) = d.grad {
                for (i, row) in h.iter().enumerate() {
                    for (j, v) in row.iter().enumerate() {
                        check(
                            file,
                            &format!("{at}.grad[{i}][{j}]"),
                            *v,
                            v.abs() <= 100.0,
                            "must be finite, |H| <= 100",
                        )?;
                    }
                }
            }
        }
        for (k, p) in self.pressure.iter().enumerate() {
            if p.on.is_empty() {
                return Err(Error::input(file, &format!("pressure[{k}].on"), "\"\"", "must name a boundary tag"));
            }
            check(
                file,
                &format!("pressure[{k}].value"),
                p.value,
                p.value.abs() <= 1e12,
                "must be finite, |p| <= 1e12",
            )?;
        }
        if let Some(b) = &self.body_force {
            for c in 0..2 {
                check(file, &format!("body_force.value[{c}]"), b.value[c], b.value[c].abs() <= 1e12, "must be finite")?;
            }
        }
        Ok(())
    }

    fn validate_stepping(&self, file: &str) -> Result<()> {
        if !(1..=1_000_000).contains(&self.steps) {
            return Err(Error::input(file, "steps", self.steps, "must be in [1, 1000000]"));
        }
        check(
            file,
            "min_fraction",
            self.min_fraction,
            self.min_fraction >= crate::fem::solver::MIN_FRACTION_FLOOR && self.min_fraction <= 1.0,
            "must be in [1e-6, 1] (20 halvings of a nominal step at most)",
        )?;
        if !(1..=1000).contains(&self.max_cutbacks) {
            return Err(Error::input(file, "max_cutbacks", self.max_cutbacks, "must be in [1, 1000]"));
        }
        let n = &self.newton;
        if !(1..=1000).contains(&n.max_iterations) {
            return Err(Error::input(file, "newton.max_iterations", n.max_iterations, "must be in [1, 1000]"));
        }
        for (f, v) in [
            ("residual_rtol", n.residual_rtol),
            ("residual_atol", n.residual_atol),
            ("increment_rtol", n.increment_rtol),
            ("displacement_rtol", n.displacement_rtol),
        ] {
            check(file, &format!("newton.{f}"), v, (0.0..1.0).contains(&v), "must be in [0, 1)")?;
        }
        if self.output_every > 1_000_000 {
            return Err(Error::input(file, "output_every", self.output_every, "must be in [0, 1000000]"));
        }
        let vtu = self.vtu_files();
        if vtu > MAX_VTU_FILES {
            return Err(Error::input(
                file,
                "output_every",
                self.output_every,
                &format!(
                    "asks for {vtu} step_<k>.vtu files over {} steps (at most {MAX_VTU_FILES}); use output_every >= {} \
                     or 0 for none",
                    self.steps,
                    self.steps.div_ceil(MAX_VTU_FILES - 1)
                ),
            ));
        }
        Ok(())
    }

    /// The `step_<k>.vtu` files a run writes: step 0, every `output_every`-th step, the last.
    pub fn vtu_files(&self) -> usize {
        match self.output_every {
            0 => 0,
            k => 1 + self.steps / k + usize::from(!self.steps.is_multiple_of(k)),
        }
    }

    /// Refuses a run whose `gauss.csv` would hold more than [`MAX_GAUSS_ROWS`] rows with
    /// `points` Gauss points (one row per point and step, step 0 included).
    pub fn check_rows(&self, points: usize) -> Result<()> {
        let rows = points as f64 * (self.steps as f64 + 1.0);
        if rows > MAX_GAUSS_ROWS {
            return Err(Error::input(
                &self.file,
                "steps",
                self.steps,
                &format!(
                    "with {points} Gauss points, gauss.csv would hold {rows:.3e} rows (one per point and step; at \
                     most {MAX_GAUSS_ROWS:.0e})"
                ),
            ));
        }
        Ok(())
    }

    /// Every file the problem reads, with the field that names it: the mesh, the REV's packing,
    /// its pool's packings and its weak zones' packings.
    pub fn input_files(&self) -> Vec<(String, PathBuf)> {
        let mut v = Vec::new();
        if let MeshSpec::Gmsh(f) = &self.mesh {
            v.push(("mesh.gmsh".to_string(), f.clone()));
        }
        if let MaterialSpec::Rev(r) = &self.material {
            if let Some(PackingRef::File(f)) = &r.packing {
                v.push(("material.rev.packing".into(), f.clone()));
            }
            for (k, f) in r.pool_packings.iter().enumerate() {
                v.push((format!("material.rev.pool_packings[{k}]"), f.clone()));
            }
            for (k, z) in r.weak_zones.iter().enumerate() {
                if let Some(f) = &z.packing {
                    v.push((format!("material.rev.weak_zones[{k}].packing"), f.clone()));
                }
            }
        }
        v
    }

    /// An input error found while building the mesh or the loads names this problem's file.
    pub fn relabel(&self, e: Error) -> Error {
        match e {
            Error::Input { file, field, value, reason } if file.starts_with('(') && !self.file.is_empty() => {
                Error::Input { file: format!("{} {file}", self.file), field, value, reason }
            }
            e => e,
        }
    }

    /// The mesh (built and checked: inverted or degenerate elements are input errors), with
    /// the point tags that `"at"` supports name.
    pub fn build_mesh(&self) -> Result<Mesh> {
        let mut mesh = match &self.mesh {
            MeshSpec::Rectangle(r) => Mesh::rectangle(&Rectangle {
                size: r.size,
                cells: r.cells,
                element: r.element,
                diagonal: r.diagonal,
                origin: [0.0, 0.0],
            })?,
            MeshSpec::Gmsh(f) => crate::io::gmsh::read(f)?,
        };
        for (k, d) in self.dirichlet.iter().enumerate() {
            if let Some(x) = d.at {
                let name = point_tag(&d.on, x);
                if mesh.tag(&name).is_err() {
                    mesh.add_point_tag(&name, &d.on, x).map_err(|e| match e {
                        Error::Input { file, field, value, reason } if field == "at" => {
                            Error::Input { file, field: format!("dirichlet[{k}].at"), value, reason }
                        }
                        e => e,
                    })?;
                }
            }
        }
        Ok(mesh)
    }

    /// The loads in the solver's form.
    pub fn loads(&self) -> Loads {
        let dirichlet = self
            .dirichlet
            .iter()
            .map(|d| {
                let tag = d.at.map_or_else(|| d.on.clone(), |x| point_tag(&d.on, x));
                match d.grad {
                    Some(h) => Dirichlet::grad(&tag, h),
                    None => Dirichlet::components(&tag, d.ux, d.uy),
                }
            })
            .collect();
        let pressure = self
            .pressure
            .iter()
            .map(|p| Pressure { tag: p.on.clone(), p: p.value, follower: p.follower, ramp: p.ramp })
            .collect();
        let body = self.body_force.as_ref().map(|b| BodyForce::Constant { b: b.value, ramp: b.ramp });
        Loads { dirichlet, pressure, body }
    }

    /// Load stepping and Newton.
    pub fn stepping(&self) -> Stepping {
        Stepping {
            steps: self.steps,
            min_fraction: self.min_fraction,
            max_cutbacks: self.max_cutbacks,
            newton: self.newton.clone(),
        }
    }
}

/// Whether the JSON document `text` has a `sample.n` under the object at `path`.
pub fn sample_n_stated(text: &str, path: &[&str]) -> bool {
    let Ok(mut v) = serde_json::from_str::<serde_json::Value>(text) else { return false };
    for k in path {
        match v.get(*k) {
            Some(x) => v = x.clone(),
            None => return false,
        }
    }
    v.get("sample").and_then(|s| s.get("n")).is_some()
}

/// The name of the point tag of a support `"at": x` on tag `on`: `bottom@(0.5 0)` (no comma, so
/// that it stays one field of `reaction.csv`).
fn point_tag(on: &str, x: [f64; 2]) -> String {
    format!("{on}@({} {})", x[0], x[1])
}

/// The number of discs of a packing reference (its summary's `n`), None for an inline value
/// without one (its reader then says why).
pub fn size_of_ref(p: &PackingRef) -> Result<Option<u32>> {
    #[derive(serde::Deserialize)]
    struct Head {
        summary: HeadSummary,
    }
    #[derive(serde::Deserialize)]
    struct HeadSummary {
        n: u32,
    }
    match p {
        // A missing file is left to the validation that names its field.
        PackingRef::File(f) if !f.is_file() => Ok(None),
        PackingRef::File(f) => {
            let head: Head = crate::io::json::read(f, "packing")?;
            Ok(Some(head.summary.n))
        }
        PackingRef::Inline(v) => {
            Ok(v.get("summary").and_then(|s| s.get("n")).and_then(|n| n.as_u64()).map(|n| n as u32))
        }
    }
}
