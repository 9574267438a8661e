//! VTU (VTK XML UnstructuredGrid, ASCII) point clouds, read by ParaView and meshio: one vertex
//! cell per disc, with point data (radius and vector fields, z = 0).

use crate::error::{Error, Result};
use crate::math::Vec2;
use std::fmt::Write as _;
use std::path::Path;

/// Writes discs at `x` with `radius` and named vector fields.
pub fn write_points(path: &Path, x: &[Vec2], radius: &[f64], vectors: &[(&str, &[Vec2])]) -> Result<()> {
    let n = x.len();
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0"?>"#);
    let _ = writeln!(s, r#"<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian">"#);
    let _ = writeln!(s, r#"<UnstructuredGrid><Piece NumberOfPoints="{n}" NumberOfCells="{n}">"#);
    let _ = writeln!(s, r#"<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">"#);
    for p in x {
        let _ = writeln!(s, "{:?} {:?} 0", p.x, p.y);
    }
    let _ = writeln!(s, "</DataArray></Points>");
    let _ = writeln!(s, r#"<Cells><DataArray type="Int64" Name="connectivity" format="ascii">"#);
    for i in 0..n {
        let _ = write!(s, "{i} ");
    }
    let _ = writeln!(s, "\n</DataArray><DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">");
    for i in 0..n {
        let _ = write!(s, "{} ", i + 1);
    }
    let _ = writeln!(s, "\n</DataArray><DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">");
    for _ in 0..n {
        s.push_str("1 ");
    }
    let _ = writeln!(s, "\n</DataArray></Cells>");
    let _ = writeln!(s, r#"<PointData Scalars="radius"><DataArray type="Float64" Name="radius" format="ascii">"#);
    for r in radius {
        let _ = write!(s, "{r:?} ");
    }
    let _ = writeln!(s, "\n</DataArray>");
    for (name, v) in vectors {
        if v.len() != n {
            return Err(Error::Runtime(format!("vtu field {name}: {} values for {n} points", v.len())));
        }
        let _ = writeln!(s, r#"<DataArray type="Float64" Name="{name}" NumberOfComponents="3" format="ascii">"#);
        for p in v.iter() {
            let _ = writeln!(s, "{:?} {:?} 0", p.x, p.y);
        }
        let _ = writeln!(s, "</DataArray>");
    }
    let _ = writeln!(s, "</PointData></Piece></UnstructuredGrid></VTKFile>");
    std::fs::write(path, s).map_err(|e| Error::io(path, e))
}

/// A cell or point field of a mesh VTU: a name, components per entry, values.
pub struct Field<'a> {
    pub name: &'a str,
    pub components: usize,
    pub values: &'a [f64],
}

/// VTK cell type of a femxdem element (node orders agree: corners counter-clockwise, then the
/// edge midpoints, then the centre).
fn vtk_type(kind: crate::fem::ElementKind) -> u8 {
    use crate::fem::ElementKind::*;
    match kind {
        T3 => 5,
        T6 => 22,
        Q4 => 9,
        Q8 => 23,
        Q9 => 28,
    }
}

fn data_array(s: &mut String, f: &Field, count: usize) -> Result<()> {
    if f.values.len() != f.components * count {
        return Err(Error::Runtime(format!(
            "vtu field {}: {} values for {count} entries of {} components",
            f.name,
            f.values.len(),
            f.components
        )));
    }
    let _ = writeln!(
        s,
        r#"<DataArray type="Float64" Name="{}" NumberOfComponents="{}" format="ascii">"#,
        f.name, f.components
    );
    for row in f.values.chunks(f.components.max(1)) {
        let line: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
        let _ = writeln!(s, "{}", line.join(" "));
    }
    let _ = writeln!(s, "</DataArray>");
    Ok(())
}

/// Writes a ParaView collection (`.pvd`) of `files` (relative paths) with their time values,
/// atomically.
pub fn write_collection(path: &Path, files: &[(f64, String)]) -> Result<()> {
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0"?>"#);
    let _ = writeln!(s, r#"<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">"#);
    let _ = writeln!(s, "<Collection>");
    for (t, f) in files {
        let _ = writeln!(s, r#"<DataSet timestep="{t:?}" group="" part="0" file="{f}"/>"#);
    }
    let _ = writeln!(
        s,
        "</Collection>
</VTKFile>"
    );
    crate::io::atomic::write(path, s.as_bytes())
}

/// Writes a mesh with point and cell fields (reference coordinates, z = 0), atomically.
pub fn write_mesh(path: &Path, mesh: &crate::fem::Mesh, point_data: &[Field], cell_data: &[Field]) -> Result<()> {
    let (np, nc) = (mesh.n_nodes(), mesh.n_cells());
    let nen = mesh.kind().nodes();
    let mut s = String::new();
    let _ = writeln!(s, r#"<?xml version="1.0"?>"#);
    let _ = writeln!(s, r#"<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian">"#);
    let _ = writeln!(s, r#"<UnstructuredGrid><Piece NumberOfPoints="{np}" NumberOfCells="{nc}">"#);
    let _ = writeln!(s, r#"<Points><DataArray type="Float64" NumberOfComponents="3" format="ascii">"#);
    for x in mesh.nodes() {
        let _ = writeln!(s, "{:?} {:?} 0", x[0], x[1]);
    }
    let _ = writeln!(s, "</DataArray></Points>");
    let _ = writeln!(s, r#"<Cells><DataArray type="Int64" Name="connectivity" format="ascii">"#);
    for e in 0..nc {
        let line: Vec<String> = mesh.cell(e).iter().map(|n| n.to_string()).collect();
        let _ = writeln!(s, "{}", line.join(" "));
    }
    let _ = writeln!(s, "</DataArray><DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">");
    for e in 0..nc {
        let _ = write!(s, "{} ", (e + 1) * nen);
    }
    let _ = writeln!(s, "\n</DataArray><DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">");
    let t = vtk_type(mesh.kind());
    for _ in 0..nc {
        let _ = write!(s, "{t} ");
    }
    let _ = writeln!(s, "\n</DataArray></Cells>");
    let _ = writeln!(s, "<PointData>");
    for f in point_data {
        data_array(&mut s, f, np)?;
    }
    let _ = writeln!(s, "</PointData><CellData>");
    for f in cell_data {
        data_array(&mut s, f, nc)?;
    }
    let _ = writeln!(s, "</CellData></Piece></UnstructuredGrid></VTKFile>");
    crate::io::atomic::write(path, s.as_bytes())
}
