//! Meshes of one element type, with named boundary tags, and a structured rectangle generator.

use super::element::{ElementKind, MAX_NODES};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// A named part of the boundary: its facets (edges) and the set of their nodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoundaryTag {
    /// The tag's nodes, sorted, without repeats (a corner node belongs to both of its edges).
    pub nodes: Vec<usize>,
    /// The tag's facets as node lists `[start, end]` or `[start, end, middle]`, oriented with the
    /// body on the left, so that the outward normal is the tangent `x_end − x_start` turned by
    /// −90°: `n da = (dx_y, −dx_x)`.
    pub facets: Vec<Vec<usize>>,
}

/// A 2D mesh: reference node coordinates, cells of one [`ElementKind`] (local node order of
/// [`super::element`], counter-clockwise), and boundary tags. Made only by the checked
/// constructors (it serialises for outputs, but does not deserialise unchecked).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Mesh {
    kind: ElementKind,
    nodes: Vec<[f64; 2]>,
    /// Cell connectivity, `kind.nodes()` entries per cell.
    cells: Vec<usize>,
    tags: BTreeMap<String, BoundaryTag>,
    /// Where the mesh came from, for error messages (a file name or "(mesh)").
    source: String,
}

/// Which diagonal splits each square of a structured triangle mesh, as dolfinx 0.5.2's
/// `create_rectangle` does it: `Right` (its default) is the diagonal from the bottom-left to
/// the top-right corner (cells {v0, v1, v3}, {v0, v2, v3} with v0, v1 the bottom and v2, v3
/// the top corners), `Left` the one from the bottom-right to the top-left ({v0, v1, v2},
/// {v1, v2, v3}); checked against the installed dolfinx 0.5.2. Here the vertices of each
/// triangle are listed counter-clockwise (dolfinx's second triangle of `Right` is clockwise).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Diagonal {
    #[default]
    /// Bottom-left to top-right.
    Right,
    /// Bottom-right to top-left.
    Left,
}

/// A structured mesh of the rectangle `origin + [0, lx] × [0, ly]` with `nx × ny` squares (each
/// split in two triangles for T3/T6), tags `left`, `right`, `bottom`, `top`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rectangle {
    /// `[lx, ly]`.
    pub size: [f64; 2],
    /// `[nx, ny]` squares.
    pub cells: [usize; 2],
    /// Element type.
    pub element: ElementKind,
    #[serde(default)]
    /// Diagonal of the triangles (default `right`).
    pub diagonal: Diagonal,
    #[serde(default)]
    /// Bottom-left corner (default (0, 0)).
    pub origin: [f64; 2],
}

impl Rectangle {
    /// A rectangle at the origin with `right` diagonals.
    pub fn new(size: [f64; 2], cells: [usize; 2], element: ElementKind) -> Self {
        Rectangle { size, cells, element, diagonal: Diagonal::Right, origin: [0.0, 0.0] }
    }
}

impl Mesh {
    /// A checked mesh: node indices in range, finite coordinates, and every cell with a positive
    /// Jacobian `det ∂X/∂ξ` at its corners and at its default quadrature points (an inverted or
    /// degenerate cell is an input error naming it). `tags` maps a name to facets (node lists as
    /// in [`BoundaryTag::facets`], any orientation): each must be an edge of a cell, and is
    /// reoriented with that cell on its left.
    pub fn new(
        source: &str,
        kind: ElementKind,
        nodes: Vec<[f64; 2]>,
        cells: Vec<usize>,
        tags: BTreeMap<String, Vec<Vec<usize>>>,
    ) -> Result<Mesh> {
        let nen = kind.nodes();
        if cells.is_empty() || !cells.len().is_multiple_of(nen) {
            return Err(Error::input(
                source,
                "cells",
                cells.len(),
                &format!("expected a positive multiple of {nen} node indices ({} cells)", kind.name()),
            ));
        }
        for (i, x) in nodes.iter().enumerate() {
            if !x.iter().all(|v| v.is_finite()) {
                return Err(Error::input(source, &format!("nodes[{i}]"), format!("{x:?}"), "must be finite"));
            }
        }
        for (e, c) in cells.chunks(nen).enumerate() {
            if let Some(&a) = c.iter().find(|&&a| a >= nodes.len()) {
                return Err(Error::input(
                    source,
                    &format!("cells[{e}]"),
                    a,
                    &format!("node index out of range (the mesh has {} nodes)", nodes.len()),
                ));
            }
        }
        let mut mesh = Mesh { kind, nodes, cells, tags: BTreeMap::new(), source: source.into() };
        mesh.check_jacobians(kind.default_degree())?;
        let edges = mesh.edges()?;
        for (name, facets) in tags {
            let mut oriented = Vec::with_capacity(facets.len());
            let mut set = BTreeSet::new();
            for (k, f) in facets.iter().enumerate() {
                let field = format!("tags[{name}].facets[{k}]");
                if f.len() != kind.facet_nodes() {
                    return Err(Error::input(
                        source,
                        &field,
                        format!("{f:?}"),
                        &format!("a {} edge has {} nodes", kind.name(), kind.facet_nodes()),
                    ));
                }
                let key = (f[0].min(f[1]), f[0].max(f[1]));
                let Some(&(e, le)) = edges.get(&key) else {
                    return Err(Error::input(source, &field, format!("{f:?}"), "is not an edge of any cell"));
                };
                let ed = kind.edges()[le];
                let local: Vec<usize> = ed.iter().map(|&a| mesh.cell(e)[a]).collect();
                if f.len() == 3 && f[2] != local[2] {
                    return Err(Error::input(
                        source,
                        &field,
                        format!("{f:?}"),
                        &format!("its middle node is not that of cell {e}'s edge ({})", local[2]),
                    ));
                }
                set.extend(local.iter().copied());
                oriented.push(local);
            }
            mesh.tags.insert(name, BoundaryTag { nodes: set.into_iter().collect(), facets: oriented });
        }
        Ok(mesh)
    }

    /// Each edge by its sorted end nodes: the first cell that has it and its local edge. A
    /// conforming mesh of counter-clockwise cells has every edge in one cell (the boundary) or
    /// in two that run along it in opposite directions; an edge in three cells, or in two on the
    /// same side of it, means overlapping (folded or duplicated) elements: an input error naming
    /// both cells.
    fn edges(&self) -> Result<HashMap<(usize, usize), (usize, usize)>> {
        let mut edges: HashMap<(usize, usize), (usize, usize)> = HashMap::with_capacity(2 * self.n_cells() + 4);
        let mut second: HashMap<(usize, usize), usize> = HashMap::new();
        for e in 0..self.n_cells() {
            let c = self.cell(e);
            for (le, ed) in self.kind.edges().iter().enumerate() {
                let (a, b) = (c[ed[0]], c[ed[1]]);
                let key = (a.min(b), a.max(b));
                let Some(&(f, lf)) = edges.get(&key) else {
                    edges.insert(key, (e, le));
                    continue;
                };
                let fe = self.kind.edges()[lf];
                let same_way = self.cell(f)[fe[0]] == a;
                let overlap = if let Some(g) = second.insert(key, e) {
                    Some((g, format!("is the third cell on the edge of nodes {a} and {b} (with cells {f} and {g})")))
                } else if same_way {
                    Some((f, format!("lies on the same side of its edge of nodes {a} and {b} as cell {f}")))
                } else {
                    None
                };
                if let Some((_, why)) = overlap {
                    return Err(Error::input(
                        &self.source,
                        &format!("cells[{e}]"),
                        format!("{c:?}"),
                        &format!("{why}: the elements overlap (a folded mesh, or an element given twice)"),
                    ));
                }
            }
        }
        Ok(edges)
    }

    /// Checks `det ∂X/∂ξ > 0` at the corners and at the quadrature points of degree `degree`.
    pub(crate) fn check_jacobians(&self, degree: usize) -> Result<()> {
        let rule = self.kind.rule(degree)?;
        let corners = &self.kind.reference_nodes()[..self.kind.corners()];
        for e in 0..self.n_cells() {
            let pts =
                corners.iter().map(|p| ("corner", *p)).chain(rule.points.iter().map(|p| ("quadrature point", *p)));
            for (k, (what, xi)) in pts.enumerate() {
                let det = self.jacobian(e, xi).determinant();
                if !(det > 0.0) {
                    let k = if what == "corner" { k } else { k - corners.len() };
                    return Err(Error::input(
                        &self.source,
                        &format!("cells[{e}]"),
                        format!("{:?}", self.cell(e)),
                        &format!(
                            "det J = {} ≤ 0 at {what} {k}: the element is {} (its corners must be counter-clockwise)",
                            crate::error::num(det),
                            if det.abs() <= 1e-14 * self.cell_scale(e) { "degenerate" } else { "inverted" }
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    fn cell_scale(&self, e: usize) -> f64 {
        let c = self.cell(e);
        let (a, b) = (self.nodes[c[0]], self.nodes[c[1]]);
        (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)
    }

    /// `J_iJ = ∂X_i/∂ξ_J = Σ_a X_a,i ∂N_a/∂ξ_J` of cell `e` at `xi`.
    pub fn jacobian(&self, e: usize, xi: [f64; 2]) -> crate::math::Mat2 {
        let s = self.kind.shape(xi);
        let mut j = crate::math::Mat2::zeros();
        for (a, &n) in self.cell(e).iter().enumerate() {
            for i in 0..2 {
                for jj in 0..2 {
                    j[(i, jj)] += self.nodes[n][i] * s.dref[a][jj];
                }
            }
        }
        j
    }

    /// The same mesh with its nodes moved (checked again).
    pub fn with_nodes(&self, nodes: Vec<[f64; 2]>) -> Result<Mesh> {
        if nodes.len() != self.nodes.len() {
            return Err(Error::input(&self.source, "nodes", nodes.len(), &format!("expected {}", self.nodes.len())));
        }
        let tags = self.tags.iter().map(|(k, t)| (k.clone(), t.facets.clone())).collect();
        Mesh::new(&self.source, self.kind, nodes, self.cells.clone(), tags)
    }

    /// Structured mesh of a rectangle (see [`Rectangle`]). Nodes are numbered row by row from
    /// the bottom (x fastest) on the grid of corners (linear) or of corners and mid-edges
    /// (quadratic; Q8 skips the cell centres); cells likewise, the two triangles of a square
    /// in dolfinx's order.
    pub fn rectangle(r: &Rectangle) -> Result<Mesh> {
        let src = "(rectangle)";
        for (k, &l) in r.size.iter().enumerate() {
            if !(l > 0.0) || !l.is_finite() {
                return Err(Error::input_num(src, &format!("size[{k}]"), l, "must be positive and finite"));
            }
        }
        for (k, &n) in r.cells.iter().enumerate() {
            if n == 0 || n > 100_000 {
                return Err(Error::input(src, &format!("cells[{k}]"), n, "must be in 1..=100000"));
            }
        }
        let grid = Grid::new(r);
        let cells_g = grid.cells(r);
        let (nodes, new_id) = grid.nodes(r, &cells_g);
        let cells: Vec<usize> = cells_g.iter().map(|&g| new_id[g]).collect();
        Mesh::new(src, r.element, nodes, cells, grid.boundary_tags(&new_id))
    }

    /// Element type.
    pub fn kind(&self) -> ElementKind {
        self.kind
    }
    /// Where the mesh came from (file name, or a generator).
    pub fn source(&self) -> &str {
        &self.source
    }
    /// Reference coordinates of the nodes.
    pub fn nodes(&self) -> &[[f64; 2]] {
        &self.nodes
    }
    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }
    /// Number of cells.
    pub fn n_cells(&self) -> usize {
        self.cells.len() / self.kind.nodes()
    }
    /// Node indices of cell `e`.
    pub fn cell(&self, e: usize) -> &[usize] {
        let n = self.kind.nodes();
        &self.cells[n * e..n * e + n]
    }
    /// Boundary tags by name.
    pub fn tags(&self) -> &BTreeMap<String, BoundaryTag> {
        &self.tags
    }
    /// Adds a tag of one node: the node of tag `of` nearest to `x` (for a point support, such as
    /// the middle of a smooth bottom platen). It has no facets, so no pressure acts on it.
    /// Returns the node.
    pub fn add_point_tag(&mut self, name: &str, of: &str, x: [f64; 2]) -> Result<usize> {
        if self.tags.contains_key(name) {
            return Err(Error::input(&self.source, "tag", name, "exists already"));
        }
        let nodes = &self.tag(of)?.nodes;
        let d2 = |n: usize| (self.nodes[n][0] - x[0]).powi(2) + (self.nodes[n][1] - x[1]).powi(2);
        let node = nodes
            .iter()
            .copied()
            .min_by(|&a, &b| d2(a).total_cmp(&d2(b)).then(a.cmp(&b)))
            .ok_or_else(|| Error::input(&self.source, "tag", of, "has no nodes"))?;
        // The length of the tag's edges at that node (the element size there): a point farther
        // than that from its nearest node is not on the tag.
        let len = |f: &Vec<usize>| d2_between(self.nodes[f[0]], self.nodes[f[1]]).sqrt();
        let facets = &self.tag(of)?.facets;
        let h = facets.iter().filter(|f| f.contains(&node)).map(len).fold(0.0f64, f64::max);
        let h = if h > 0.0 { h } else { facets.iter().map(len).fold(0.0f64, f64::max) };
        let d = d2(node).sqrt();
        if h > 0.0 && d > h {
            return Err(Error::input(
                &self.source,
                "at",
                format!("[{}, {}]", crate::error::num(x[0]), crate::error::num(x[1])),
                &format!(
                    "is {} from the nearest node of tag `{of}` (node {node} at [{}, {}]), more than the element size {} \
                     there: a point support must lie on its tag",
                    crate::error::num(d),
                    crate::error::num(self.nodes[node][0]),
                    crate::error::num(self.nodes[node][1]),
                    crate::error::num(h)
                ),
            ));
        }
        self.tags.insert(name.to_string(), BoundaryTag { nodes: vec![node], facets: Vec::new() });
        Ok(node)
    }

    /// The boundary tag `name`; an unknown name is an input error listing the known ones.
    pub fn tag(&self, name: &str) -> Result<&BoundaryTag> {
        self.tags.get(name).ok_or_else(|| {
            let known: Vec<&str> = self.tags.keys().map(|s| s.as_str()).collect();
            Error::input(
                &self.source,
                "tag",
                name,
                &format!(
                    "no such boundary tag (the mesh has: {})",
                    if known.is_empty() { "none".into() } else { known.join(", ") }
                ),
            )
        })
    }
    /// Nodes on no tag (interior nodes, when the tags cover the whole boundary).
    pub fn untagged_nodes(&self) -> Vec<usize> {
        let mut on = vec![false; self.nodes.len()];
        for t in self.tags.values() {
            for &n in &t.nodes {
                on[n] = true;
            }
        }
        (0..self.nodes.len()).filter(|&n| !on[n]).collect()
    }
    /// Reference coordinates of the nodes of cell `e`.
    pub(crate) fn cell_coords(&self, e: usize) -> [[f64; 2]; MAX_NODES] {
        let mut x = [[0.0; 2]; MAX_NODES];
        for (a, &n) in self.cell(e).iter().enumerate() {
            x[a] = self.nodes[n];
        }
        x
    }
}

/// The grid of points of a structured rectangle: `q` points per cell edge, minus one (the
/// element's order), `nx × ny` cells, `gx × gy` points numbered row by row from the bottom.
struct Grid {
    q: usize,
    nx: usize,
    ny: usize,
    gx: usize,
    gy: usize,
}

impl Grid {
    /// The grid of `r`: `gx = q·nx + 1` by `gy = q·ny + 1` points.
    fn new(r: &Rectangle) -> Grid {
        let q = r.element.order();
        let [nx, ny] = r.cells;
        Grid { q, nx, ny, gx: q * nx + 1, gy: q * ny + 1 }
    }

    /// The grid index of point (i, j): `j·gx + i`.
    fn id(&self, i: usize, j: usize) -> usize {
        j * self.gx + i
    }

    /// The cells' grid points, flat, cell by cell row by row from the bottom (x fastest), each in
    /// the element's local order; a square's two triangles as [`Diagonal`] says.
    fn cells(&self, r: &Rectangle) -> Vec<usize> {
        let (kind, q) = (r.element, self.q);
        let mut cells_g: Vec<usize> = Vec::new();
        for iy in 0..self.ny {
            for ix in 0..self.nx {
                let (i0, j0) = (q * ix, q * iy);
                // Grid coordinates of a point at reference position (s, t) of the square, in
                // units of 1/q.
                let at = |s: usize, t: usize| self.id(i0 + s, j0 + t);
                let (v0, v1, v2, v3) = (at(0, 0), at(q, 0), at(0, q), at(q, q));
                match kind {
                    ElementKind::T3 | ElementKind::T6 => {
                        let tris: [[(usize, usize); 3]; 2] = match r.diagonal {
                            Diagonal::Right => [[(0, 0), (q, 0), (q, q)], [(0, 0), (q, q), (0, q)]],
                            Diagonal::Left => [[(0, 0), (q, 0), (0, q)], [(q, 0), (q, q), (0, q)]],
                        };
                        for t in tris {
                            cells_g.extend(t.iter().map(|&(s, u)| at(s, u)));
                            if kind == ElementKind::T6 {
                                for (a, b) in [(0, 1), (1, 2), (2, 0)] {
                                    cells_g.push(at((t[a].0 + t[b].0) / 2, (t[a].1 + t[b].1) / 2));
                                }
                            }
                        }
                    }
                    ElementKind::Q4 => cells_g.extend([v0, v1, v3, v2]),
                    ElementKind::Q8 | ElementKind::Q9 => {
                        cells_g.extend([v0, v1, v3, v2, at(1, 0), at(2, 1), at(1, 2), at(0, 1)]);
                        if kind == ElementKind::Q9 {
                            cells_g.push(at(1, 1));
                        }
                    }
                }
            }
        }
        cells_g
    }

    /// The grid points that cells use (all but the Q8 cell centres), in grid order, at
    /// `origin + size·(i/(gx − 1), j/(gy − 1))`; and per grid point its node (`usize::MAX` for
    /// one no cell uses).
    fn nodes(&self, r: &Rectangle, cells_g: &[usize]) -> (Vec<[f64; 2]>, Vec<usize>) {
        let (gx, gy) = (self.gx, self.gy);
        let mut new_id = vec![usize::MAX; gx * gy];
        for &g in cells_g {
            new_id[g] = 0;
        }
        let mut nodes = Vec::new();
        for j in 0..gy {
            for i in 0..gx {
                let g = self.id(i, j);
                if new_id[g] == 0 {
                    new_id[g] = nodes.len();
                    let x = r.origin[0] + r.size[0] * (i as f64 / (gx - 1) as f64);
                    let y = r.origin[1] + r.size[1] * (j as f64 / (gy - 1) as f64);
                    nodes.push([x, y]);
                }
            }
        }
        (nodes, new_id)
    }

    /// The tags `bottom`, `right`, `top` and `left`: their edges counter-clockwise around the
    /// rectangle, as nodes (`new_id` of the grid points) `[start, end]`, quadratic ones
    /// `[start, end, middle]`.
    fn boundary_tags(&self, new_id: &[usize]) -> BTreeMap<String, Vec<Vec<usize>>> {
        let (q, nx, ny, gx, gy) = (self.q, self.nx, self.ny, self.gx, self.gy);
        let edge = |a: (usize, usize), b: (usize, usize)| -> Vec<usize> {
            let mut f = vec![new_id[self.id(a.0, a.1)], new_id[self.id(b.0, b.1)]];
            if q == 2 {
                f.push(new_id[self.id((a.0 + b.0) / 2, (a.1 + b.1) / 2)]);
            }
            f
        };
        let mut tags = BTreeMap::new();
        tags.insert("bottom".to_string(), (0..nx).map(|i| edge((q * i, 0), (q * i + q, 0))).collect());
        tags.insert("right".to_string(), (0..ny).map(|j| edge((gx - 1, q * j), (gx - 1, q * j + q))).collect());
        tags.insert("top".to_string(), (0..nx).rev().map(|i| edge((q * i + q, gy - 1), (q * i, gy - 1))).collect());
        tags.insert("left".to_string(), (0..ny).rev().map(|j| edge((0, q * j + q), (0, q * j))).collect());
        tags
    }
}

fn d2_between(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}
