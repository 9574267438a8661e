//! Gmsh MSH 4.1 meshes (ASCII or binary, parsed with `mshio`) as [`crate::fem::Mesh`]: the 2D
//! elements, all of one supported type (3- or 6-node triangles, 4-, 8- or 9-node
//! quadrilaterals; Gmsh's local node order is the solver's), and the physical groups of
//! dimension 1 as boundary tags, by name (by number when unnamed). Only nodes used by the 2D
//! elements are kept, in the file's order; z is ignored. Orientation is decided for the whole
//! mesh: a mesh whose elements are all clockwise (a surface meshed with normal −z) is listed
//! counter-clockwise; a mesh that mixes both orientations (a folded mesh) is an input error naming
//! the first element against the majority, as is a tangled element, a node tag given twice and
//! an element given twice.

use crate::error::{Error, Result};
use crate::fem::{ElementKind, Mesh};
use mshio::ElementType;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// `$PhysicalNames`, which `mshio` does not parse: `(dim, tag) → name`.
fn physical_names(text: &[u8]) -> HashMap<(i32, i32), String> {
    let mut out = HashMap::new();
    let s = String::from_utf8_lossy(text);
    let Some(start) = s.find("$PhysicalNames") else { return out };
    let Some(end) = s[start..].find("$EndPhysicalNames") else { return out };
    for line in s[start..start + end].lines().skip(2) {
        let mut it = line.trim().splitn(3, char::is_whitespace);
        let (Some(d), Some(t), Some(name)) = (it.next(), it.next(), it.next()) else { continue };
        if let (Ok(d), Ok(t)) = (d.parse(), t.parse()) {
            out.insert((d, t), name.trim().trim_matches('"').to_string());
        }
    }
    out
}

/// The node tags of an ASCII file's `$Nodes` section, in file order (None for a binary file or a
/// section this reader does not follow). `mshio` reads the tags of a block whose tags are dense
/// (max − min + 1 = count) as min, min + 1, …: a block listed out of order, or a tag given twice,
/// would silently move or drop a coordinate. These tags are the file's own.
fn ascii_node_tags(bytes: &[u8]) -> Option<Vec<u64>> {
    let s = std::str::from_utf8(bytes).ok()?;
    let start = s.find("$Nodes")?;
    let end = s[start..].find("$EndNodes")? + start;
    let mut lines = s[start..end].lines().skip(1).map(str::trim).filter(|l| !l.is_empty());
    let head: Vec<u64> = lines.next()?.split_whitespace().map(|t| t.parse().ok()).collect::<Option<_>>()?;
    let blocks = *head.first()?;
    let mut tags = Vec::new();
    for _ in 0..blocks {
        let b: Vec<i64> = lines.next()?.split_whitespace().map(|t| t.parse().ok()).collect::<Option<_>>()?;
        let (parametric, count) = (*b.get(2)?, usize::try_from(*b.get(3)?).ok()?);
        if parametric != 0 {
            return None;
        }
        for _ in 0..count {
            tags.push(lines.next()?.parse().ok()?);
        }
        for _ in 0..count {
            lines.next()?;
        }
    }
    Some(tags)
}

/// The `$MeshFormat` line, checked before `mshio` parses it (`mshio` 0.4.2 panics on a data
/// size that does not fit its integer): `4.1`, file type 0 or 1, data size 4 or 8.
fn check_format_line(bytes: &[u8]) -> std::result::Result<(), String> {
    const TAG: &[u8] = b"$MeshFormat";
    let Some(at) = bytes.windows(TAG.len()).position(|w| w == TAG) else { return Ok(()) };
    let rest = &bytes[at + TAG.len()..];
    let rest = String::from_utf8_lossy(&rest[..rest.len().min(200)]);
    let line = rest.trim_start_matches(['\r', '\n', ' ']).lines().next().unwrap_or("");
    let toks: Vec<&str> = line.split_whitespace().collect();
    if toks.len() < 3 || !matches!(toks[1], "0" | "1") || !matches!(toks[2], "4" | "8") {
        let shown: String = line.chars().take(40).collect();
        return Err(format!("its $MeshFormat line `{shown}` is not `4.1 0|1 8`"));
    }
    Ok(())
}

fn kind_of(t: ElementType) -> Option<ElementKind> {
    match t {
        ElementType::Tri3 => Some(ElementKind::T3),
        ElementType::Tri6 => Some(ElementKind::T6),
        ElementType::Qua4 => Some(ElementKind::Q4),
        ElementType::Qua8 => Some(ElementKind::Q8),
        ElementType::Qua9 => Some(ElementKind::Q9),
        _ => None,
    }
}

/// The local order of a cell listed the other way round (corner 0 kept).
fn reversed(kind: ElementKind) -> &'static [usize] {
    match kind {
        ElementKind::T3 => &[0, 2, 1],
        ElementKind::T6 => &[0, 2, 1, 5, 4, 3],
        ElementKind::Q4 => &[0, 3, 2, 1],
        ElementKind::Q8 => &[0, 3, 2, 1, 7, 6, 5, 4],
        ElementKind::Q9 => &[0, 3, 2, 1, 7, 6, 5, 4, 8],
    }
}

/// The signed doubled area of a cell's corner polygon (positive counter-clockwise).
fn area2(kind: ElementKind, nodes: &[[f64; 2]], idx: &[usize]) -> f64 {
    (0..kind.corners())
        .map(|a| {
            let (p, q) = (nodes[idx[a]], nodes[idx[(a + 1) % kind.corners()]]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum()
}

/// Whether the whole mesh must be listed the other way round: every element clockwise. A mesh
/// with elements of both orientations is folded (one element overlaps its neighbours), and an
/// element of zero area is degenerate: both are refused, naming the first such element by its
/// Gmsh tag; so is an element listed twice (the same nodes), which would double the stiffness.
fn orientation(
    kind: ElementKind,
    nodes: &[[f64; 2]],
    cells: &[Vec<usize>],
    tags: &[u64],
) -> std::result::Result<bool, (&'static str, String, String)> {
    let signs: Vec<f64> = cells.iter().map(|c| area2(kind, nodes, c)).collect();
    if let Some(k) = signs.iter().position(|a| !(a.abs() > 0.0)) {
        return Err(("elements", format!("element {}", tags[k]), "has zero area (a degenerate element)".into()));
    }
    let cw = signs.iter().filter(|a| **a < 0.0).count();
    let flip = 2 * cw > signs.len();
    if cw != 0 && cw != signs.len() {
        let k = signs.iter().position(|a| (*a < 0.0) != flip).unwrap_or(0);
        return Err((
            "elements",
            format!("element {}", tags[k]),
            format!(
                "is {} while {} of the mesh's {} elements are {}: a mesh must have one orientation (this one is \
                 folded; re-mesh it, or reverse that element's nodes)",
                if flip { "counter-clockwise" } else { "clockwise" },
                if flip { cw } else { signs.len() - cw },
                signs.len(),
                if flip { "clockwise" } else { "counter-clockwise" }
            ),
        ));
    }
    let mut seen: HashMap<Vec<usize>, usize> = HashMap::with_capacity(cells.len());
    for (k, c) in cells.iter().enumerate() {
        let mut key = c.clone();
        key.sort_unstable();
        if let Some(first) = seen.insert(key, k) {
            return Err((
                "elements",
                format!("element {}", tags[k]),
                format!("has the same nodes as element {}: an element given twice doubles the stiffness", tags[first]),
            ));
        }
    }
    Ok(flip)
}

/// Reads a Gmsh MSH 4.1 file as a mesh (see the module doc). A missing or unparsable file,
/// no 2D elements, unsupported or mixed 2D element types are input errors naming the file.
pub fn read(path: &Path) -> Result<Mesh> {
    let file = path.display().to_string();
    let (bytes, msh) = read_format(path, &file)?;
    let names = physical_names(&bytes);
    let data = &msh.data;
    let (coords, order) = read_nodes(&file, data.nodes.as_ref(), ascii_node_tags(&bytes))?;
    let curve_groups = read_entities(data.entities.as_ref());
    let blocks = data.elements.as_ref().map(|e| e.element_blocks.as_slice()).unwrap_or(&[]);
    let (kind, cells_t, elem_tags) = read_surface_elements(&file, blocks)?;
    let (nodes, used) = used_nodes(&file, &coords, &order, &cells_t)?;
    let cells = index_cells(&file, kind, &nodes, &used, &cells_t, &elem_tags)?;
    let tags = boundary_tags(&file, blocks, &curve_groups, &names, &used)?;
    Mesh::new(&file, kind, nodes, cells, tags)
}

/// Node tag → coordinates.
type Coords = HashMap<u64, [f64; 2]>;

/// Node tag → index among the nodes kept.
type NodeIndex = HashMap<u64, usize>;

/// The file's bytes and its parse, `$MeshFormat` checked first (see [`check_format_line`]).
fn read_format(path: &Path, file: &str) -> Result<(Vec<u8>, mshio::MshFile<u64, i32, f64>)> {
    let bytes =
        std::fs::read(path).map_err(|e| Error::input(file, "file", String::new(), &format!("cannot be read: {e}")))?;
    check_format_line(&bytes)
        .map_err(|r| Error::input(file, "file", String::new(), &format!("not a valid MSH 4.1 file: {r}")))?;
    let msh = mshio::parse_msh_bytes(bytes.as_slice())
        .map_err(|e| Error::input(file, "file", String::new(), &format!("not a valid MSH 4.1 file: {e}")))?;
    Ok((bytes, msh))
}

/// `$Nodes`: node tag → coordinates, and the tags in file order. The tags are the file's own
/// (`own`, from [`ascii_node_tags`]) where they cover every node, else `mshio`'s; a tag given
/// twice is an input error.
fn read_nodes(
    file: &str,
    nodes: Option<&mshio::Nodes<u64, i32, f64>>,
    own: Option<Vec<u64>>,
) -> Result<(Coords, Vec<u64>)> {
    let mut coords: Coords = HashMap::new();
    let mut order: Vec<u64> = Vec::new();
    let Some(nodes) = nodes else { return Ok((coords, order)) };
    let total: usize = nodes.node_blocks.iter().map(|b| b.nodes.len()).sum();
    let mut own = own.filter(|t| t.len() == total).map(Vec::into_iter);
    let mut next = nodes.min_node_tag;
    for b in &nodes.node_blocks {
        let mut tags = vec![0u64; b.nodes.len()];
        match &b.node_tags {
            _ if own.is_some() => {
                tags.iter_mut().zip(own.as_mut().into_iter().flatten()).for_each(|(t, o)| *t = o);
            }
            // `mshio` keeps a block's tags in a map: a tag given twice leaves fewer entries.
            Some(map) if map.len() != b.nodes.len() => {
                return Err(Error::input(
                    file,
                    "nodes",
                    format!("{} nodes, {} distinct tags", b.nodes.len(), map.len()),
                    "a node block gives a node tag twice: each node must have one tag (a coordinate would be lost)",
                ))
            }
            Some(map) => map.iter().for_each(|(&t, &i)| tags[i] = t),
            None => tags.iter_mut().for_each(|t| {
                *t = next;
                next += 1;
            }),
        }
        for (t, n) in tags.into_iter().zip(&b.nodes) {
            if let Some(old) = coords.insert(t, [n.x, n.y]) {
                return Err(Error::input(
                    file,
                    "nodes",
                    format!("node {t}"),
                    &format!(
                        "the node tag is given twice (at ({}, {}) and at ({}, {})): each node must have one tag",
                        crate::error::num(old[0]),
                        crate::error::num(old[1]),
                        crate::error::num(n.x),
                        crate::error::num(n.y)
                    ),
                ));
            }
            order.push(t);
        }
    }
    Ok((coords, order))
}

/// `$Entities`: curve entity → its physical group tags.
fn read_entities(entities: Option<&mshio::Entities<i32, f64>>) -> HashMap<i32, Vec<i32>> {
    let mut curve_groups: HashMap<i32, Vec<i32>> = HashMap::new();
    if let Some(ent) = entities {
        for c in &ent.curves {
            curve_groups.insert(c.tag, c.physical_tags.clone());
        }
    }
    curve_groups
}

/// `$Elements` of dimension 2: their one element kind, each cell's node tags and each cell's
/// element tag. No 2D elements, an unsupported type or two types are input errors.
fn read_surface_elements(
    file: &str,
    blocks: &[mshio::ElementBlock<u64, i32>],
) -> Result<(ElementKind, Vec<Vec<u64>>, Vec<u64>)> {
    let mut kind: Option<(ElementKind, ElementType)> = None;
    let mut cells_t: Vec<Vec<u64>> = Vec::new();
    let mut elem_tags: Vec<u64> = Vec::new();
    for b in blocks.iter().filter(|b| b.entity_dim == 2) {
        let Some(k) = kind_of(b.element_type) else {
            return Err(Error::input(
                file,
                "elements",
                format!("{:?}", b.element_type),
                "unsupported 2D element type (supported: Tri3, Tri6, Qua4, Qua8, Qua9)",
            ));
        };
        match kind {
            Some((k0, t0)) if k0 != k => {
                return Err(Error::input(
                    file,
                    "elements",
                    format!("{t0:?} and {:?}", b.element_type),
                    "mixed 2D element types: a mesh must have one element type",
                ))
            }
            _ => kind = Some((k, b.element_type)),
        }
        cells_t.extend(b.elements.iter().map(|e| e.nodes.clone()));
        elem_tags.extend(b.elements.iter().map(|e| e.element_tag));
    }
    let Some((kind, _)) = kind else {
        return Err(Error::input(file, "elements", String::new(), "no 2D elements (mesh the surface: gmsh -2)"));
    };
    Ok((kind, cells_t, elem_tags))
}

/// The nodes the cells use, in file order, and node tag → index among them. A cell naming a
/// node that `$Nodes` does not give is an input error.
fn used_nodes(file: &str, coords: &Coords, order: &[u64], cells_t: &[Vec<u64>]) -> Result<(Vec<[f64; 2]>, NodeIndex)> {
    let mut used: NodeIndex = HashMap::new();
    for c in cells_t {
        for t in c {
            if !coords.contains_key(t) {
                return Err(Error::input(
                    file,
                    "elements",
                    format!("node {t}"),
                    "an element refers to a node that is not in $Nodes",
                ));
            }
            used.insert(*t, usize::MAX);
        }
    }
    let mut nodes = Vec::new();
    for t in order {
        if let Some(i) = used.get_mut(t) {
            *i = nodes.len();
            nodes.push(coords[t]);
        }
    }
    Ok((nodes, used))
}

/// The cells as node indices, flat, every one listed counter-clockwise (see [`orientation`]).
/// A cell with the wrong number of nodes for `kind` is an input error.
fn index_cells(
    file: &str,
    kind: ElementKind,
    nodes: &[[f64; 2]],
    used: &NodeIndex,
    cells_t: &[Vec<u64>],
    elem_tags: &[u64],
) -> Result<Vec<usize>> {
    let nen = kind.nodes();
    let mut idx_cells: Vec<Vec<usize>> = Vec::with_capacity(cells_t.len());
    for c in cells_t {
        if c.len() != nen {
            return Err(Error::input(
                file,
                "elements",
                format!("{} nodes", c.len()),
                &format!("a {} element has {nen}", kind.name()),
            ));
        }
        idx_cells.push(c.iter().map(|t| used[t]).collect());
    }
    let flip = orientation(kind, nodes, &idx_cells, elem_tags).map_err(|(f, v, r)| Error::input(file, f, v, &r))?;
    let mut cells = Vec::with_capacity(cells_t.len() * nen);
    for idx in &idx_cells {
        if flip {
            cells.extend(reversed(kind).iter().map(|&a| idx[a]));
        } else {
            cells.extend(idx.iter().copied());
        }
    }
    Ok(cells)
}

/// Boundary tags from the line elements of the curves in dimension-1 physical groups: each
/// group's name (from `$PhysicalNames`, else its number) → its facets as node indices. A line
/// on a node of no 2D element is an input error.
fn boundary_tags(
    file: &str,
    blocks: &[mshio::ElementBlock<u64, i32>],
    curve_groups: &HashMap<i32, Vec<i32>>,
    names: &HashMap<(i32, i32), String>,
    used: &NodeIndex,
) -> Result<BTreeMap<String, Vec<Vec<usize>>>> {
    let mut tags: BTreeMap<String, Vec<Vec<usize>>> = BTreeMap::new();
    for b in blocks.iter().filter(|b| b.entity_dim == 1) {
        let Some(groups) = curve_groups.get(&b.entity_tag) else { continue };
        if groups.is_empty() {
            continue;
        }
        for e in &b.elements {
            let facet: Option<Vec<usize>> = e.nodes.iter().map(|t| used.get(t).copied()).collect();
            let Some(facet) = facet else {
                return Err(Error::input(
                    file,
                    "elements",
                    format!("line element {}", e.element_tag),
                    "a boundary line uses a node of no 2D element",
                ));
            };
            for g in groups {
                let name = names.get(&(1, g.abs())).cloned().unwrap_or_else(|| g.abs().to_string());
                tags.entry(name).or_default().push(facet.clone());
            }
        }
    }
    Ok(tags)
}
