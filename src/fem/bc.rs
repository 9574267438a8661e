//! Boundary conditions and loads, all functions of the load factor λ ∈ [0, 1].
//!
//! Dofs are interleaved: node n has dofs `2n` (u_x) and `2n + 1` (u_y).

use super::mesh::Mesh;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// A function of the reference position and λ, returning a vector.
pub type VectorField = Arc<dyn Fn([f64; 2], f64) -> [f64; 2] + Send + Sync>;

/// What a Dirichlet condition prescribes on its tag's nodes.
#[derive(Clone)]
pub enum Prescribed {
    /// `u_x = λ·ux`, `u_y = λ·uy` (each when given).
    Components {
        /// `u_x` at λ = 1.
        ux: Option<f64>,
        /// `u_y` at λ = 1.
        uy: Option<f64>,
    },
    /// `u = λ·H·X`: a homogeneous deformation `F = I + λH`.
    Grad([[f64; 2]; 2]),
    /// `u = g(X, λ)` (both components; for manufactured solutions).
    Field(VectorField),
}

/// A Dirichlet condition on the nodes of a boundary tag.
#[derive(Clone)]
pub struct Dirichlet {
    /// The boundary tag whose nodes are constrained.
    pub tag: String,
    /// The prescribed values.
    pub value: Prescribed,
}

impl Dirichlet {
    /// `u_x = λ·ux` and/or `u_y = λ·uy` on `tag`.
    pub fn components(tag: &str, ux: Option<f64>, uy: Option<f64>) -> Self {
        Dirichlet { tag: tag.into(), value: Prescribed::Components { ux, uy } }
    }
    /// `u = λ·H·X` on `tag`.
    pub fn grad(tag: &str, h: [[f64; 2]; 2]) -> Self {
        Dirichlet { tag: tag.into(), value: Prescribed::Grad(h) }
    }
    /// `u = g(X, λ)` on `tag`.
    pub fn field(tag: &str, g: impl Fn([f64; 2], f64) -> [f64; 2] + Send + Sync + 'static) -> Self {
        Dirichlet { tag: tag.into(), value: Prescribed::Field(Arc::new(g)) }
    }
}

/// The serialisable form of a Dirichlet condition (a scene file's): `{tag, ux?, uy?}` or
/// `{tag, grad: [[H11, H12], [H21, H22]]}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirichletSpec {
    /// The boundary tag.
    pub tag: String,
    /// `u_x` at λ = 1.
    #[serde(default)]
    pub ux: Option<f64>,
    /// `u_y` at λ = 1.
    #[serde(default)]
    pub uy: Option<f64>,
    /// `H` of `u = λ H X`.
    #[serde(default)]
    pub grad: Option<[[f64; 2]; 2]>,
}

impl DirichletSpec {
    /// Checks that the spec prescribes something, and either components or a gradient.
    pub fn to_dirichlet(&self) -> Result<Dirichlet> {
        let field = format!("dirichlet[{}]", self.tag);
        match (self.grad, self.ux.is_some() || self.uy.is_some()) {
            (Some(_), true) => Err(Error::input("(loads)", &field, "", "give either ux/uy or grad, not both")),
            (Some(h), false) => Ok(Dirichlet::grad(&self.tag, h)),
            (None, true) => Ok(Dirichlet::components(&self.tag, self.ux, self.uy)),
            (None, false) => Err(Error::input("(loads)", &field, "", "prescribes nothing (give ux, uy or grad)")),
        }
    }
}

/// A normal pressure `p` on a tag: traction `t = −p n` (positive pushes inward).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pressure {
    /// The boundary tag (its facets carry the load).
    pub tag: String,
    /// The pressure (force per unit length, positive inward).
    pub p: f64,
    /// Acts on the current normal `n da` (with its load stiffness in K), else on the reference
    /// normal `N dA` (a dead load). Required in a scene: neither is a safe default.
    pub follower: bool,
    /// Scaled with λ; otherwise held at its full value from step 0.
    #[serde(default)]
    pub ramp: bool,
}

/// A body force per unit reference area.
#[derive(Clone)]
pub enum BodyForce {
    /// `b` (times λ when `ramp`).
    Constant {
        /// The force per unit reference area.
        b: [f64; 2],
        /// Scaled with λ (else full from step 0).
        ramp: bool,
    },
    /// `b(X, λ)`.
    Field(VectorField),
}

impl BodyForce {
    /// `b(X, λ)`.
    pub fn at(&self, x: [f64; 2], lambda: f64) -> [f64; 2] {
        match self {
            BodyForce::Constant { b, ramp } => {
                let s = if *ramp { lambda } else { 1.0 };
                [s * b[0], s * b[1]]
            }
            BodyForce::Field(f) => f(x, lambda),
        }
    }
}

/// All the loads of a problem.
#[derive(Clone, Default)]
pub struct Loads {
    /// Dirichlet conditions (a node on two tags takes both).
    pub dirichlet: Vec<Dirichlet>,
    /// Normal pressures.
    pub pressure: Vec<Pressure>,
    /// Body force per unit reference area.
    pub body: Option<BodyForce>,
}

/// How one constrained dof gets its value.
#[derive(Clone, Copy, Debug)]
pub(crate) enum DofValue {
    /// `u = λ·v`.
    Linear(f64),
    /// Component `c` of Dirichlet condition `k`'s field at node `n`.
    Field { k: usize, n: usize, c: usize },
}

/// The constrained dofs, sorted, with their values.
pub(crate) struct Constraints {
    pub dofs: Vec<usize>,
    pub values: Vec<DofValue>,
    fields: Vec<Option<VectorField>>,
}

impl Constraints {
    /// Collects the constrained dofs; a dof prescribed twice with different values (compared
    /// at λ = 1) is an input error naming the node and both tags; an unknown tag too.
    pub fn new(mesh: &Mesh, dirichlet: &[Dirichlet]) -> Result<Self> {
        let mut map: BTreeMap<usize, (usize, DofValue, f64)> = BTreeMap::new();
        let mut fields = Vec::new();
        for (k, d) in dirichlet.iter().enumerate() {
            let tag = mesh.tag(&d.tag)?;
            fields.push(match &d.value {
                Prescribed::Field(f) => Some(f.clone()),
                _ => None,
            });
            for &n in &tag.nodes {
                let x = mesh.nodes()[n];
                let comps: [(Option<DofValue>, f64); 2] = match &d.value {
                    Prescribed::Components { ux, uy } => {
                        [(ux.map(DofValue::Linear), ux.unwrap_or(0.0)), (uy.map(DofValue::Linear), uy.unwrap_or(0.0))]
                    }
                    Prescribed::Grad(h) => {
                        let v = [h[0][0] * x[0] + h[0][1] * x[1], h[1][0] * x[0] + h[1][1] * x[1]];
                        [(Some(DofValue::Linear(v[0])), v[0]), (Some(DofValue::Linear(v[1])), v[1])]
                    }
                    Prescribed::Field(f) => {
                        let v = f(x, 1.0);
                        [(Some(DofValue::Field { k, n, c: 0 }), v[0]), (Some(DofValue::Field { k, n, c: 1 }), v[1])]
                    }
                };
                for (c, (val, at1)) in comps.into_iter().enumerate() {
                    let Some(val) = val else { continue };
                    if !at1.is_finite() {
                        return Err(Error::input("(loads)", &format!("dirichlet[{}]", d.tag), at1, "must be finite"));
                    }
                    let dof = 2 * n + c;
                    if let Some(&(k0, _, v0)) = map.get(&dof) {
                        if (v0 - at1).abs() > 1e-14 * (1.0 + v0.abs() + at1.abs()) {
                            return Err(Error::input(
                                "(loads)",
                                &format!("dirichlet[{}]", d.tag),
                                format!("node {n}"),
                                &format!(
                                    "conflicting values: u{} = {} from tag `{}` but {} from tag `{}`",
                                    ["x", "y"][c],
                                    crate::error::num(v0),
                                    dirichlet[k0].tag,
                                    crate::error::num(at1),
                                    d.tag
                                ),
                            ));
                        }
                    } else {
                        map.insert(dof, (k, val, at1));
                    }
                }
            }
        }
        let (dofs, values) = map.into_iter().map(|(d, (_, v, _))| (d, v)).unzip();
        Ok(Constraints { dofs, values, fields })
    }

    /// The prescribed values at λ, into `out` (one per constrained dof).
    pub fn eval(&self, mesh: &Mesh, lambda: f64, out: &mut [f64]) {
        for (o, v) in out.iter_mut().zip(&self.values) {
            *o = match *v {
                DofValue::Linear(v) => lambda * v,
                DofValue::Field { k, n, c } => self.fields[k].as_ref().map_or(0.0, |f| f(mesh.nodes()[n], lambda)[c]),
            };
        }
    }
}
