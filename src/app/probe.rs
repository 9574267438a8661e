//! `femxdem probe`: a scene's path with, at every `every_rows`-th output row, the probe of
//! `rev::probe` — each tangent kind's prediction `B:ΔF` of the REV's relaxed response ΔP to small
//! drives along and against the path. Writes `path.csv` (the path's rows), `probe.csv` (one line
//! per probed row, h and direction: ΔF, ΔP and each kind's relative error) and `tangents.csv`
//! (one line per probed row and kind: B, min det Q, θ*). Tables are flushed per row; a probe
//! run does not resume (it restarts).

use crate::dem::equilibrium::Equilibrium;
use crate::error::{Error, Result};
use crate::io::csv::{fmt, PathWriter, Table};
use crate::io::scene::Scene;
use crate::material::min_det_q;
use crate::math::flat;
use crate::progress::Progress;
use crate::rev::probe::{prediction_error, probe, study_kinds, ProbeSpec};
use crate::rev::tangent::TangentSpec;
use std::path::Path;

/// What a probe run does beyond the scene.
#[derive(Clone, Debug)]
pub struct ProbeOptions {
    /// Probe every this many output rows (the initial row included).
    pub every_rows: u64,
    /// Axial strains of the drives.
    pub h: Vec<f64>,
    /// The kinds compared (names of [`study_kinds`]); `None`: all.
    pub kinds: Option<Vec<String>>,
    /// Unbalanced ratio of the probe's relaxations.
    pub unbalanced: f64,
    /// Inertial number of its drives.
    pub inertial: f64,
}

impl Default for ProbeOptions {
    fn default() -> Self {
        ProbeOptions { every_rows: 1, h: vec![1e-5, 1e-4, 1e-3], kinds: None, unbalanced: 1e-6, inertial: 1e-4 }
    }
}

impl ProbeOptions {
    /// The probe's settings for `scene`, every value checked.
    pub fn spec(&self, scene: &Scene) -> Result<ProbeSpec> {
        let cl = "(command line)";
        if self.every_rows == 0 || self.every_rows > 1_000_000 {
            return Err(Error::input(cl, "--every-rows", self.every_rows, "must be in [1, 1000000]"));
        }
        if self.h.is_empty() || self.h.len() > 10 {
            return Err(Error::input(cl, "--h", self.h.len(), "must list 1 to 10 strains"));
        }
        for &h in &self.h {
            if !(h > 0.0 && h <= 0.05) {
                return Err(Error::input(cl, "--h", crate::error::num(h), "each strain must be in (0, 0.05]"));
            }
        }
        if !(self.unbalanced > 0.0 && self.unbalanced <= 1e-2) {
            return Err(Error::input(cl, "--unbalanced", crate::error::num(self.unbalanced), "must be in (0, 0.01]"));
        }
        if !(self.inertial > 0.0 && self.inertial <= 0.1) {
            return Err(Error::input(cl, "--inertial", crate::error::num(self.inertial), "must be in (0, 0.1]"));
        }
        let all = study_kinds();
        let kinds = match &self.kinds {
            None => all,
            Some(names) => {
                let mut v = Vec::new();
                for n in names {
                    match all.iter().find(|(k, _)| k == n) {
                        Some(k) => v.push(k.clone()),
                        None => {
                            let known: Vec<&str> = all.iter().map(|(k, _)| k.as_str()).collect();
                            return Err(Error::input(cl, "--kinds", n, &format!("is not one of {}", known.join(", "))));
                        }
                    }
                }
                v
            }
        };
        let equilibrium = Equilibrium { unbalanced: self.unbalanced, ..scene.loading.equilibrium.clone() };
        Ok(ProbeSpec { h: self.h.clone(), inertial: self.inertial, equilibrium, kinds })
    }
}

/// What a probe run reports.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProbeSummary {
    pub rows: usize,
    pub probed: usize,
    pub wall_seconds: f64,
}

/// Runs the scene's path into `out` with the probe (see the module's text).
pub fn run_probe(scene: &Scene, out: &Path, opts: &ProbeOptions, progress: &dyn Progress) -> Result<ProbeSummary> {
    let t0 = std::time::Instant::now();
    let pspec = opts.spec(scene)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let (mut sim, _) = crate::app::run::initial_state(scene, progress)?;
    let spec = crate::rev::path::PathSpec { tangent: TangentSpec::default(), ..scene.path_spec() };
    let mut path = PathWriter::create(&out.join("path.csv"))?;
    let mut head =
        String::from("row,alpha,unbalanced,P11,P12,P21,P22,h,direction,dF11,dF12,dF21,dF22,dP11,dP12,dP21,dP22");
    for (k, _) in &pspec.kinds {
        head.push_str(&format!(",err_{k}"));
    }
    let mut probes = Table::create(&out.join("probe.csv"), &head)?;
    let mut tangents = Table::create(
        &out.join("tangents.csv"),
        "row,alpha,kind,B1111,B1112,B1121,B1122,B1211,B1212,B1221,B1222,B2111,B2112,B2121,B2122,B2211,B2212,B2221,B2222,\
         detq_min,theta_crit,failure",
    )?;
    let (mut rows, mut probed) = (0usize, 0usize);
    let mut ws = crate::dem::Workspace::default();
    crate::rev::path::run_path(
        &mut sim,
        &mut ws,
        &spec,
        &mut |s, m, _, _, cur| {
            path.row(s, m, None)?;
            let row = cur.k / cur.every.max(1);
            rows += 1;
            if row % opts.every_rows != 0 {
                return Ok(());
            }
            let alpha = s.control.alpha;
            progress.note(&format!("probe: row {row} (alpha {alpha:.4})"));
            let pr = probe(s, &spec, &pspec).map_err(|e| e.context(&format!("probing row {row}")))?;
            for d in &pr.drives {
                let mut line = format!("{row},{},{}", fmt(alpha), fmt(pr.unbalanced));
                for v in flat(&pr.p).iter().chain([d.h].iter()) {
                    line.push_str(&format!(",{}", fmt(*v)));
                }
                line.push_str(&format!(",{}", d.direction));
                for v in flat(&d.df).iter().chain(flat(&d.dp).iter()) {
                    line.push_str(&format!(",{}", fmt(*v)));
                }
                for t in &pr.tangents {
                    line.push_str(&format!(",{}", fmt(prediction_error(&t.b, &d.df, &d.dp))));
                }
                probes.line(&line)?;
            }
            for t in &pr.tangents {
                let (dq, th) = if t.b.iter().all(|v| v.is_finite()) { min_det_q(&t.b) } else { (f64::NAN, f64::NAN) };
                let mut line = format!("{row},{},{}", fmt(alpha), t.kind);
                for v in t.b.iter().chain([dq, th].iter()) {
                    line.push_str(&format!(",{}", fmt(*v)));
                }
                let why = t.failure.as_deref().unwrap_or("").replace([',', '\n', '"'], ";");
                line.push_str(&format!(",{why}"));
                tangents.line(&line)?;
            }
            probed += 1;
            Ok(())
        },
        progress,
    )?;
    path.finish()?;
    probes.finish()?;
    tangents.finish()?;
    Ok(ProbeSummary { rows, probed, wall_seconds: t0.elapsed().as_secs_f64() })
}
