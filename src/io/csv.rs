//! Result tables (`path.csv`, and the FE² tables): rows flushed as they are written so that
//! nothing is lost, complete tables renamed into place.

use crate::dem::{Measure, Simulation};
use crate::error::{Error, Result};
use crate::rev::tangent::TangentRow;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Column names of `path.csv` (index 1 = x, 2 = y). The first 22 are the contract; the wall
/// stress `w..` is empty in periodic cells; the tangent (`detq_min`, `theta_crit` and
/// `B_iJkL` in the order 8i + 4J + 2k + L, and the fluctuations `fluct_main`, `fluct_pert` of
/// its runs: ⟨δ²⟩ of the main step and the mean over the perturbations) is empty on rows
/// without a tangent evaluation.
///
/// This is the header line, from `path_columns.csv` beside this file: the one list of the
/// columns, which the YADE scripts read too.
pub const HEADER: &str = include_str!("path_columns.csv").trim_ascii_end();

/// The column names, in order.
pub fn columns() -> std::str::Split<'static, char> {
    HEADER.split(',')
}

/// A table written row by row, each row flushed. While the run goes on it is `NAME.part`;
/// [`Table::finish`] renames it, so that `NAME` is always complete.
pub struct Table {
    out: std::io::BufWriter<std::fs::File>,
    part: PathBuf,
    path: PathBuf,
}

/// The name of a table while it is being written.
pub fn part_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|s| s.to_os_string()).unwrap_or_default();
    name.push(".part");
    path.with_file_name(name)
}

impl Table {
    /// Starts a new table with its header (a complete table left by an earlier run is removed
    /// first).
    pub fn create(path: &Path, header: &str) -> Result<Self> {
        remove_if_present(path)?;
        let part = part_path(path);
        let f = std::fs::File::create(&part).map_err(|e| Error::io(&part, e))?;
        let mut w = Table { out: std::io::BufWriter::new(f), part, path: path.to_path_buf() };
        w.line(header)?;
        Ok(w)
    }

    /// Re-opens a table for a resumed run, keeping the header and the first `keep` rows (the
    /// file is cut there, never rewritten, so a kill at any instant leaves it resumable);
    /// returns the writer and the kept rows.
    pub fn resume(path: &Path, header: &str, keep: usize) -> Result<(Self, Vec<String>)> {
        let part = part_path(path);
        if !part.is_file() && path.is_file() {
            // Killed after the final rename but before the run was marked finished.
            std::fs::rename(path, &part).map_err(|e| Error::io(&part, e))?;
        }
        let text = std::fs::read_to_string(&part).map_err(|e| Error::io(&part, e))?;
        let mut lines = text.split_inclusive('\n');
        let head = lines.next().unwrap_or_default();
        if head.trim_end() != header {
            return Err(Error::Runtime(format!("{}: header differs from this version's columns", part.display())));
        }
        let mut len = head.len();
        // `keep` comes from a checkpoint: not an allocation size before the rows are seen.
        let mut kept = Vec::with_capacity(keep.min(1 << 16));
        for k in 0..keep {
            let row = match lines.next() {
                Some(r) if r.ends_with('\n') => r,
                _ => {
                    return Err(Error::Runtime(format!(
                        "{}: has {k} complete rows, the checkpoint needs {keep}",
                        part.display()
                    )))
                }
            };
            len += row.len();
            kept.push(row.trim_end().to_string());
        }
        let f = std::fs::OpenOptions::new().write(true).open(&part).map_err(|e| Error::io(&part, e))?;
        f.set_len(len as u64).map_err(|e| Error::io(&part, e))?;
        drop(f);
        let f = std::fs::OpenOptions::new().append(true).open(&part).map_err(|e| Error::io(&part, e))?;
        Ok((Table { out: std::io::BufWriter::new(f), part, path: path.to_path_buf() }, kept))
    }

    /// One line, flushed.
    pub fn line(&mut self, s: &str) -> Result<()> {
        if let Some(fault) = crate::io::fault::at_write(&self.path) {
            return Err(self.injected(fault, format!("{s}\n").as_bytes()));
        }
        writeln!(self.out, "{s}").and_then(|_| self.out.flush()).map_err(|e| Error::io(&self.part, e))
    }

    /// Several lines, flushed once.
    pub fn lines(&mut self, rows: &[String]) -> Result<()> {
        if let Some(fault) = crate::io::fault::at_write(&self.path) {
            return Err(self.injected(fault, rows.iter().map(|r| format!("{r}\n")).collect::<String>().as_bytes()));
        }
        for s in rows {
            writeln!(self.out, "{s}").map_err(|e| Error::io(&self.part, e))?;
        }
        self.out.flush().map_err(|e| Error::io(&self.part, e))
    }

    /// An injected fault (`FEMXDEM_FAULT`, tests only) in the write of `bytes`.
    fn injected(&mut self, fault: crate::io::fault::Fault, bytes: &[u8]) -> Error {
        let out = &mut self.out;
        Error::io(&self.part, crate::io::fault::inject(fault, bytes, |b| out.write_all(b).and_then(|_| out.flush())))
    }

    /// The table is complete: it takes its name.
    pub fn finish(self) -> Result<()> {
        let Table { out, part, path } = self;
        out.into_inner().map_err(|e| Error::io(&part, e.into_error()))?;
        crate::io::atomic::commit(&part, &path)
    }
}

/// Writes `path.csv`, a [`Table`] of [`columns`].
pub struct PathWriter(Table);

impl PathWriter {
    /// Re-opens `path.csv` for a resumed run with its first `keep` rows; returns the writer and
    /// the kept rows' `q_over_p` values.
    pub fn resume(path: &Path, keep: usize) -> Result<(Self, Vec<f64>)> {
        let (t, rows) = Table::resume(path, HEADER, keep)?;
        let qp_col = columns().position(|c| c == "q_over_p").unwrap_or(0);
        let qp =
            rows.iter().map(|r| r.split(',').nth(qp_col).and_then(|x| x.parse().ok()).unwrap_or(f64::NAN)).collect();
        Ok((PathWriter(t), qp))
    }
    /// Starts a new `path.csv`.
    pub fn create(path: &Path) -> Result<Self> {
        Ok(PathWriter(Table::create(path, HEADER)?))
    }
    pub fn row(&mut self, sim: &Simulation, m: &Measure, t: Option<&TangentRow>) -> Result<()> {
        self.0.line(&row_fields(sim, m, t).join(","))
    }
    /// The table is complete: it becomes `path.csv`.
    pub fn finish(self) -> Result<()> {
        self.0.finish()
    }
}

/// Removes a file if it exists.
pub fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// The fields of one row, in the order of [`columns`].
pub fn row_fields(sim: &Simulation, m: &Measure, t: Option<&TangentRow>) -> Vec<String> {
    {
        let mut v: Vec<String> = vec![sim.step.to_string(), fmt(sim.time), fmt(sim.control.alpha)];
        for t in [&m.f, &m.sigma, &m.piola] {
            v.extend(crate::math::flat(t).iter().map(|x| fmt(*x)));
        }
        for x in [m.p, m.q, m.q_over_p, m.z, m.phi, m.unbalanced, m.kinetic, m.z_all, m.rattlers] {
            v.push(fmt(x));
        }
        v.push(m.n_contacts.to_string());
        v.push(fmt(m.sliding));
        v.extend(crate::math::flat(&m.sigma_kin).iter().map(|x| fmt(*x)));
        v.push(fmt(m.unbalanced_torque));
        match &m.wall_stress {
            Some(w) => v.extend(crate::math::flat(w).iter().map(|x| fmt(*x))),
            None => v.extend(std::iter::repeat_n(String::new(), 4)),
        }
        match t {
            Some(t) => {
                // Empty when the kind has no runs (contact stiffness); NaN when it failed.
                let failed = t.detq_min.is_nan();
                for x in [t.fluct_main, t.fluct_pert] {
                    v.push(if x.is_finite() || failed { fmt(x) } else { String::new() });
                }
                v.push(fmt(t.detq_min));
                v.push(fmt(t.theta_crit));
                v.extend(t.b.iter().map(|x| fmt(*x)));
            }
            None => v.extend(std::iter::repeat_n(String::new(), 20)),
        }
        v
    }
}

/// Reads the named columns of a table written by [`PathWriter`] (empty fields are NaN).
pub fn read_columns(path: &Path, names: &[&str]) -> Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| {
            head.iter().position(|h| h == n).ok_or_else(|| Error::Runtime(format!("{}: no column {n}", path.display())))
        })
        .collect::<Result<_>>()?;
    let mut out = Vec::new();
    for (k, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        let row = idx
            .iter()
            .map(|&i| match f.get(i) {
                Some(&"") => Ok(f64::NAN),
                Some(x) => {
                    x.parse::<f64>().map_err(|_| Error::Runtime(format!("{}: row {k}: bad number {x}", path.display())))
                }
                None => Err(Error::Runtime(format!("{}: row {k} is short", path.display()))),
            })
            .collect::<Result<Vec<f64>>>()?;
        out.push(row);
    }
    Ok(out)
}

/// Shortest representation that round-trips exactly.
pub fn fmt(x: f64) -> String {
    format!("{x:?}")
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn a_row_has_one_field_per_column() {
        let p = crate::dem::Particles::new(
            vec![0.5; 2],
            vec![crate::math::Vec2::new(0.2, 0.5), crate::math::Vec2::new(0.7, 0.5)],
            1.0,
        );
        let cell = crate::dem::Cell::new(crate::math::Mat2::identity() * 10.0);
        let law = crate::dem::ContactLaw {
            kn: 1e3,
            kt: 1e3,
            zeta: 0.5,
            mu: 0.5,
            clip_tension: true,
            torque_arm: Default::default(),
        };
        for b in [crate::dem::Boundary::Periodic, crate::dem::Boundary::Walls { mu: 0.0 }] {
            let sim = Simulation::with_boundary(p.clone(), cell.clone(), law, b, 1e-3, 0.1);
            assert_eq!(row_fields(&sim, &crate::dem::measure(&sim), None).len(), columns().count());
        }
    }
}
