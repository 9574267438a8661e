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
