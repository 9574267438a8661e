//! The VTU fields of an FE² run: `step_<k>.vtu` at the output steps, and `steps.pvd`, the
//! collection that lists them with their loads (a time series for ParaView).

use crate::error::Result;
use crate::fe2::bands::{deviatoric_increment, measure_step};
use crate::fe2::maps::cell_maps;
use crate::fem::Solver;
use crate::io::vtu::{write_collection, write_mesh, Field};
use crate::math::Mat2;
use std::path::Path;

/// The collection file.
pub const PVD: &str = "steps.pvd";

/// What the fields of the next steps need: the output interval, the last step's F (for the
/// incremental strain) and the VTU files written so far with their loads.
pub(crate) struct Fields {
    every: usize,
    prev_f: Vec<Mat2>,
    written: Vec<(usize, f64)>,
}

impl Fields {
    /// A fresh run's fields, every `every` steps (0: none).
    pub fn new(every: usize) -> Self {
        Fields { every, prev_f: Vec::new(), written: Vec::new() }
    }

    /// A resumed run's: F of the restored step, and the VTU files of the steps the kept
    /// `reaction.csv` rows hold (`step,load,...`), as the run before wrote them.
    pub fn resume(every: usize, s: &Solver, steps: usize, reaction_rows: &[String]) -> Self {
        let mut written: Vec<(usize, f64)> = Vec::new();
        for r in reaction_rows {
            let mut f = r.split(',');
            let (Some(k), Some(l)) = (f.next().and_then(|v| v.parse().ok()), f.next().and_then(|v| v.parse().ok()))
            else {
                continue;
            };
            if due(every, k, steps) && written.last().is_none_or(|w| w.0 != k) {
                written.push((k, l));
            }
        }
        Fields { every, prev_f: s.deformation_gradients().to_vec(), written }
    }

    /// After converged step `k` of `steps`: its VTU file and the collection when `k` is an
    /// output step.
    pub fn step(&mut self, out: &Path, k: usize, steps: usize, s: &Solver, dq: &[(f64, f64)]) -> Result<()> {
        let f = s.deformation_gradients();
        if due(self.every, k, steps) {
            let gamma: Vec<f64> = if self.prev_f.len() == f.len() {
                self.prev_f.iter().zip(f).map(|(a, b)| deviatoric_increment(a, b)).collect()
            } else {
                vec![0.0; f.len()]
            };
            write_vtu(out, k, s, dq, &gamma)?;
            self.written.retain(|w| w.0 < k);
            self.written.push((k, s.lambda()));
            let files: Vec<(f64, String)> = self.written.iter().map(|&(j, l)| (l, vtu_name(j))).collect();
            write_collection(&out.join(PVD), &files)?;
        }
        self.prev_f.clear();
        self.prev_f.extend_from_slice(f);
        Ok(())
    }
}

/// Whether step `k` of `steps` writes fields: the first, every `every`-th and the last.
fn due(every: usize, k: usize, steps: usize) -> bool {
    every > 0 && (k == 0 || k.is_multiple_of(every) || k == steps)
}

fn vtu_name(step: usize) -> String {
    format!("step_{step:04}.vtu")
}

/// Per cell: the mean incremental deviatoric strain `γ` of its Gauss points over the step, and
/// 1 where the cell's centre lies within half a width of a band `femxdem bands` finds in that
/// field (0 everywhere on a step that is not localized).
fn strain_and_bands(per_cell: usize, x: &[[f64; 2]], gamma: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let per = per_cell.max(1);
    let cell_gamma: Vec<f64> = gamma.chunks(per).map(|v| v.iter().sum::<f64>() / v.len() as f64).collect();
    let (_, _, bands) = measure_step(x, &vec![1.0; gamma.len()], gamma, crate::app::bands::THRESHOLD);
    let flag = x
        .chunks(per)
        .map(|pts| {
            let n = pts.len() as f64;
            let centre = pts.iter().fold([0.0; 2], |c, p| [c[0] + p[0] / n, c[1] + p[1] / n]);
            f64::from(u8::from(bands.iter().any(|b| b.distance(&centre) <= 0.5 * b.width)))
        })
        .collect();
    (cell_gamma, flag)
}

/// `step_<k>.vtu`: displacement at the nodes; per cell the Gauss-point averages of P, σ, p,
/// q/p, the smallest det Q and its sign, the step's incremental deviatoric strain and the band
/// flag.
fn write_vtu(out: &Path, step: usize, s: &Solver, dq: &[(f64, f64)], gamma: &[f64]) -> Result<()> {
    let per_cell = s.space().points_per_cell();
    let m = cell_maps(per_cell, s.deformation_gradients(), s.stresses(), dq);
    let (eps, band) = strain_and_bands(per_cell, s.gauss_points(), gamma);
    let u: Vec<f64> = s.displacement().chunks(2).flat_map(|d| [d[0], d[1], 0.0]).collect();
    let (pf, sf) = (m.piola.as_flattened(), m.sigma.as_flattened());
    write_mesh(
        &out.join(vtu_name(step)),
        s.mesh(),
        &[Field { name: "displacement", components: 3, values: &u }],
        &[
            Field { name: "P", components: 4, values: pf },
            Field { name: "sigma", components: 4, values: sf },
            Field { name: "p", components: 1, values: &m.p },
            Field { name: "q_over_p", components: 1, values: &m.q_over_p },
            Field { name: "detq_min", components: 1, values: &m.detq_min },
            Field { name: "detq_sign", components: 1, values: &m.detq_sign },
            Field { name: "eps_dev_increment", components: 1, values: &eps },
            Field { name: "band", components: 1, values: &band },
        ],
    )
}
