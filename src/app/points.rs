//! Material points for a caller that runs its own finite elements (the Python module and its
//! dolfinx coupling): batches built from a scene (the `"rev"` section of an FE² problem) or from
//! an analytic law, with every argument checked and named in errors, and the flat-array calls
//! on a batch. The Python shell (`src/python.rs`) only converts arguments and arrays.

use crate::error::{Error, Result};
use crate::fe2::plan::{Assign, Plan, Source};
use crate::io::problem::{PackingRef, Problem, RevSpec};
use crate::material::{Batch, LinearElastic, MaterialBatch, NeoHookean, Want};
use crate::math::{flat, unflat, Mat2};
use crate::progress::Silent;
use std::path::{Path, PathBuf};

/// Errors in a call's arguments name this "file".
const ARG: &str = "(argument)";

/// A JSON document: a file, or text from the caller (a Python dict) labelled `name`.
#[derive(Clone, Debug)]
pub enum Doc {
    File(PathBuf),
    Text { json: String, name: String },
}

impl Doc {
    /// The document's text, its label in errors, and the folder relative paths start from.
    fn load(&self) -> Result<(String, String, PathBuf)> {
        match self {
            Doc::File(p) => {
                let name = p.display().to_string();
                let text = std::fs::read_to_string(p)
                    .map_err(|e| Error::input(&name, "(file)", "(unreadable)", &e.to_string()))?;
                Ok((text, name, p.parent().unwrap_or(Path::new(".")).to_path_buf()))
            }
            Doc::Text { json, name } => Ok((json.clone(), name.clone(), PathBuf::from("."))),
        }
    }
}

/// How the points of a [`RevPoints`] get their packings.
#[derive(Clone, Debug)]
pub struct RevPoints {
    /// Number of material points.
    pub n: usize,
    /// An explicit seed per point (each packing prepared from its seed; the scene's `assign` is
    /// then ignored).
    pub seeds: Option<Vec<u64>>,
    /// Packings: one for `"same"`, the pool for `"pool"`, one per point for `"per_point"`.
    pub packings: Vec<Doc>,
    /// `"same"`, `"pool"` or `"per_point"` (None: the scene's `assign`, by default "same").
    pub assign: Option<String>,
    /// Pool size (default: the number of pool packings, else min(n, 8)).
    pub pool_size: Option<usize>,
    /// Seed of the pool draw (default: the scene's `sample.seed`).
    pub pool_seed: Option<u64>,
    /// Global Gauss-point indices of the points (default 0..n): the seeds of `"per_point"` and
    /// the pool draw depend on them only, so a subset gets the serial run's packings.
    pub points: Option<Vec<usize>>,
    /// Reference positions of the points (needed by weak zones only).
    pub x: Option<Vec<[f64; 2]>>,
    /// Folder for prepared packings (`seed_<s>.json`), reused when their scene matches.
    pub cache: Option<PathBuf>,
}

/// The REV section of a scene document (the section, or a problem with an REV material).
pub fn rev_spec(scene: &Doc) -> Result<RevSpec> {
    match scene {
        Doc::File(p) => crate::io::rev_spec::read(p),
        d => {
            let (text, name, dir) = d.load()?;
            crate::io::rev_spec::parse(&text, &name, &dir)
        }
    }
}

fn packing_ref(d: &Doc) -> Result<PackingRef> {
    Ok(match d {
        Doc::File(p) => PackingRef::File(p.clone()),
        Doc::Text { json, name } => PackingRef::Inline(Box::new(crate::io::json::parse(json, name)?)),
    })
}

/// Whether the scene document states `sample.n` (as the section itself or under
/// `material.rev`).
fn states_n(scene: &Doc) -> bool {
    let Ok((text, _, _)) = scene.load() else { return false };
    crate::io::problem::sample_n_stated(&text, &[]) || crate::io::problem::sample_n_stated(&text, &["material", "rev"])
}

/// A batch of REV material points, as [`RevPoints`] says. Its memory is estimated first
/// ([`crate::app::memory`]): a batch that would not fit is an input error naming `n`.
pub fn rev_batch(scene: &Doc, a: &RevPoints) -> Result<Box<dyn MaterialBatch>> {
    let mut r = rev_spec(scene)?;
    if r.adaptive.is_some() {
        // Its predictions stand only with the audit of every increment, which the FE² loop runs.
        return Err(Error::input(
            ARG,
            "adaptive",
            "(given)",
            "is run by femxdem's FE² loop (femxdem fe2, femxdem.run_fe2), which audits every increment;              a batch evaluated by another solver would answer from predictions no audit checks",
        ));
    }
    let n = a.n;
    if n == 0 {
        return Err(Error::input(ARG, "n", n, "must be >= 1"));
    }
    let given: Vec<PackingRef> = a.packings.iter().map(packing_ref).collect::<Result<_>>()?;
    if !states_n(scene) {
        if let Some(k) = given.first().map(crate::io::problem::size_of_ref).transpose()?.flatten() {
            r.sample.n = k;
        }
    }
    let bytes = n as f64 * crate::rev::material::RevMaterial::estimate_bytes(r.sample.n as usize);
    crate::app::memory::check(ARG, "n", n, &format!("{n} REV points of {} discs", r.sample.n), bytes)?;
    let points = point_indices(a)?;
    let x = point_positions(a, !r.weak_zones.is_empty())?;
    let cache = a.cache.as_deref();
    if let Some(seeds) = &a.seeds {
        check_seeds(a, seeds, &given, &r)?;
        return Ok(Box::new(crate::app::fe2::batch_from_plan(&r, &explicit_plan(seeds), &[], cache, &Silent)?));
    }
    let assign = a.assign.clone().unwrap_or_else(|| {
        match r.assign {
            Assign::Same => "same",
            Assign::Pool { .. } => "pool",
            Assign::PerPoint => "per_point",
        }
        .to_string()
    });
    match assign.as_str() {
        "same" => assign_same(&mut r, given)?,
        "pool" => assign_pool(&mut r, a, given)?,
        // One given packing per point.
        "per_point" if !given.is_empty() => return given_per_point(&r, n, &given, cache),
        "per_point" => {
            r.packing = None;
            r.pool_packings.clear();
            r.assign = Assign::PerPoint;
        }
        other => {
            return Err(Error::input(
                ARG,
                "assign",
                format!("{other:?}"),
                "must be \"same\", \"pool\" or \"per_point\"",
            ))
        }
    }
    if a.pool_size.is_some() && !matches!(r.assign, Assign::Pool { .. }) {
        return Err(Error::input(ARG, "pool_size", a.pool_size.unwrap_or(0), "only with assign=\"pool\""));
    }
    crate::io::problem::validate_rev(&r, ARG)?;
    Ok(Box::new(crate::app::fe2::rev_batch(&r, &points, &x, cache, &Silent)?))
}

/// The points' global Gauss-point indices: `a.points` (n of them), by default 0..n.
fn point_indices(a: &RevPoints) -> Result<Vec<usize>> {
    let n = a.n;
    match &a.points {
        Some(p) if p.len() != n => {
            Err(Error::input(ARG, "points", format!("{} indices", p.len()), &format!("expected n = {n}")))
        }
        Some(p) => Ok(p.clone()),
        None => Ok((0..n).collect()),
    }
}

/// The points' reference positions: `a.x` (n of them), which a scene with weak zones needs; by
/// default the origin.
fn point_positions(a: &RevPoints, weak_zones: bool) -> Result<Vec<[f64; 2]>> {
    let n = a.n;
    match &a.x {
        Some(x) if x.len() != n => {
            Err(Error::input(ARG, "x", format!("{} positions", x.len()), &format!("expected n = {n}")))
        }
        Some(x) => Ok(x.clone()),
        None if weak_zones => {
            Err(Error::input(ARG, "x", "None", "the scene has weak zones: give the points' positions"))
        }
        None => Ok(vec![[0.0; 2]; n]),
    }
}

/// Explicit seeds: one per point, and then no packings, no assign other than `"same"` and no
/// weak zones in the scene `r`.
fn check_seeds(a: &RevPoints, seeds: &[u64], given: &[PackingRef], r: &RevSpec) -> Result<()> {
    let n = a.n;
    if seeds.len() != n {
        return Err(Error::input(ARG, "seeds", format!("{} seeds", seeds.len()), &format!("expected n = {n}")));
    }
    if !given.is_empty() || a.assign.as_deref().is_some_and(|s| s != "same") || !r.weak_zones.is_empty() {
        return Err(Error::input(
            ARG,
            "seeds",
            format!("{} seeds", seeds.len()),
            "explicit seeds take no packings, no assign other than \"same\", and no weak zones",
        ));
    }
    Ok(())
}

/// `"same"`: every point from one packing, the given one if any (at most one).
fn assign_same(r: &mut RevSpec, given: Vec<PackingRef>) -> Result<()> {
    r.assign = Assign::Same;
    match given.len() {
        0 => {}
        1 => r.packing = given.into_iter().next(),
        k => return Err(Error::input(ARG, "packings", format!("{k} packings"), "\"same\" takes one packing")),
    }
    Ok(())
}

/// `"pool"`: the given packing files (else the scene's pool packings), a pool size (the
/// argument's, else the scene's, else as many as the files, else min(n, 8)) that the files can
/// fill, and the draw's seed (the argument's, else the scene's pool seed, else `sample.seed`).
fn assign_pool(r: &mut RevSpec, a: &RevPoints, given: Vec<PackingRef>) -> Result<()> {
    let scene_pool = match r.assign {
        Assign::Pool { size, seed } => Some((size, seed)),
        _ => None,
    };
    let mut files = if given.is_empty() { std::mem::take(&mut r.pool_packings) } else { Vec::new() };
    for p in given {
        match p {
            PackingRef::File(f) => files.push(f),
            PackingRef::Inline(_) => {
                return Err(Error::input(ARG, "packings", "(a dict)", "a pool takes packing files"))
            }
        }
    }
    let size =
        a.pool_size.or(scene_pool.map(|p| p.0)).unwrap_or(if files.is_empty() { a.n.min(8) } else { files.len() });
    if size == 0 || (!files.is_empty() && size > files.len()) {
        return Err(Error::input(
            ARG,
            "pool_size",
            size,
            &format!("must be in [1, {}]", if files.is_empty() { 100_000 } else { files.len() }),
        ));
    }
    r.packing = None;
    r.pool_packings = files;
    let seed = a.pool_seed.or(scene_pool.map(|p| p.1)).unwrap_or(r.sample.seed);
    r.assign = Assign::Pool { size, seed };
    Ok(())
}

/// `"per_point"` with given packings: point k from `given[k]`, one per point.
fn given_per_point(
    r: &RevSpec,
    n: usize,
    given: &[PackingRef],
    cache: Option<&Path>,
) -> Result<Box<dyn MaterialBatch>> {
    if given.len() != n {
        return Err(Error::input(
            ARG,
            "packings",
            format!("{} packings", given.len()),
            &format!("\"per_point\" takes one per point (n = {n})"),
        ));
    }
    let pl = Plan {
        sources: (0..n).map(Source::Given).collect(),
        point_source: (0..n).collect(),
        point_mu: vec![None; n],
        zone_points: Vec::new(),
    };
    Ok(Box::new(crate::app::fe2::batch_from_plan(r, &pl, given, cache, &Silent)?))
}

/// Point k prepared from `seeds[k]` (one packing per distinct seed).
fn explicit_plan(seeds: &[u64]) -> Plan {
    let mut sources: Vec<Source> = Vec::new();
    let point_source = seeds
        .iter()
        .map(|&s| match sources.iter().position(|t| *t == Source::Seed(s)) {
            Some(k) => k,
            None => {
                sources.push(Source::Seed(s));
                sources.len() - 1
            }
        })
        .collect();
    Plan { sources, point_source, point_mu: vec![None; seeds.len()], zone_points: Vec::new() }
}

/// `n` in [1, 1e8], and a batch of `n` points of an analytic law that fits in memory.
fn check_n(n: usize) -> Result<()> {
    if !(1..=100_000_000).contains(&n) {
        return Err(Error::input(ARG, "n", n, "must be in [1, 1e8]"));
    }
    let bytes = crate::app::memory::batch_bytes(n, std::mem::size_of::<NeoHookean>());
    crate::app::memory::check(ARG, "n", n, &format!("{n} material points"), bytes)
}

fn check_arg(field: &str, v: f64, ok: bool, what: &str) -> Result<()> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(Error::input_num(ARG, field, v, what))
    }
}

/// `n` compressible neo-Hookean points (`mu`, `lmbda`: Lamé's constants, as in
/// [`NeoHookean`]).
pub fn neo_hookean_batch(n: usize, mu: f64, lmbda: f64) -> Result<Box<dyn MaterialBatch>> {
    check_n(n)?;
    check_arg("mu", mu, mu > 0.0 && mu <= 1e12, "must be in (0, 1e12]")?;
    check_arg("lmbda", lmbda, lmbda > -mu && lmbda.abs() <= 1e12, "must be > -mu")?;
    Ok(Box::new(Batch::new(vec![NeoHookean { mu, lambda: lmbda }; n])))
}

/// `n` small-strain isotropic linear elastic points (plane strain).
pub fn linear_elastic_batch(n: usize, young: f64, poisson: f64) -> Result<Box<dyn MaterialBatch>> {
    check_n(n)?;
    check_arg("young", young, young > 0.0 && young <= 1e12, "must be in (0, 1e12]")?;
    check_arg("poisson", poisson, poisson > -1.0 && poisson < 0.5, "must be in (-1, 0.5)")?;
    Ok(Box::new(Batch::new(vec![LinearElastic::from_young(young, poisson); n])))
}

/// One evaluation of `batch` at the flat deformation gradients `f` (4 per point, row-major) of
/// the points `points` (all when `None`): P (4 per point) and, with `tangent`, B (16 per point,
/// at 8i + 4J + 2k + L).
pub fn evaluate(
    batch: &mut dyn MaterialBatch,
    points: Option<&[usize]>,
    f: &[f64],
    tangent: bool,
) -> Result<(Vec<f64>, Option<Vec<f64>>)> {
    let (ft, rest) = f.as_chunks::<4>();
    if !rest.is_empty() {
        return Err(Error::input(ARG, "F", format!("{} numbers", f.len()), "expected 4 per point"));
    }
    // Python's row-major (m, 2, 2) arrays become the batch's F and P here, at the boundary.
    let ft: Vec<Mat2> = ft.iter().map(unflat).collect();
    let m = ft.len();
    let mut p = vec![Mat2::zeros(); m];
    let mut b = if tangent { vec![[0.0; 16]; m] } else { Vec::new() };
    let want = if tangent { Want::StressAndTangent } else { Want::Stress };
    batch.evaluate(points, &ft, want, &mut p, &mut b)?;
    Ok((p.iter().flat_map(flat).collect(), tangent.then(|| b.into_flattened())))
}

/// `(min det Q, θ*)` of every point's committed tangent, as two columns.
pub fn det_q(batch: &dyn MaterialBatch) -> (Vec<f64>, Vec<f64>) {
    batch.det_q().into_iter().unzip()
}

/// The format of a saved batch file (sealed with its content hash, `io::seal`).
const SAVED: &str = "femxdem-batch-save-1";

/// Writes the batch's committed states to `path` (atomically, sealed with a content hash).
pub fn save(batch: &dyn MaterialBatch, path: &Path) -> Result<()> {
    crate::io::atomic::write(path, &crate::io::seal::seal(SAVED, &batch.save()?))
}

/// Restores committed states written by [`save`]: a file changed since (its content hash), of
/// another size or saved from another material (law, parameters, REV scene) is an input error.
pub fn load(batch: &mut dyn MaterialBatch, path: &Path) -> Result<()> {
    let name = path.display().to_string();
    let raw = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let bytes = crate::io::seal::open(&raw, SAVED, &name)?;
    batch.restore(bytes).map_err(|e| match e {
        Error::Input { field, value, reason, .. } => {
            Error::Input { file: path.display().to_string(), field, value, reason }
        }
        e => e,
    })
}

/// A problem document, read and checked.
pub fn problem(doc: &Doc) -> Result<Problem> {
    match doc {
        Doc::File(p) => Problem::read(p),
        d => {
            let (text, name, dir) = d.load()?;
            Problem::parse(&text, &name, &dir)
        }
    }
}

/// The reference positions of a problem's Gauss points, in `femxdem fe2`'s order (the order of
/// its batch and of `gauss.csv`). The problem is checked as `femxdem fe2` checks it before any
/// work (mesh, supports and loads: an unknown tag or conflicting Dirichlet values are refused).
pub fn gauss_points(doc: &Doc) -> Result<Vec<[f64; 2]>> {
    let p = problem(doc)?;
    let mesh = p.build_mesh().map_err(|e| p.relabel(e))?;
    crate::app::fe2::check_memory(&p, &mesh)?;
    let solver = crate::fem::Solver::new(mesh, p.loads(), p.quadrature_degree).map_err(|e| p.relabel(e))?;
    p.check_rows(solver.n_points())?;
    Ok(solver.gauss_points().to_vec())
}

/// A `femxdem rev` scene from a document.
pub fn scene(doc: &Doc) -> Result<crate::io::scene::Scene> {
    match doc {
        Doc::File(p) => crate::io::scene::Scene::read(p),
        d => {
            let (text, name, _) = d.load()?;
            crate::io::scene::Scene::parse(&text, &name)
        }
    }
}

/// An error about the CLI's `--out` named as this module's callers know it: the argument `out`.
fn out_argument(e: Error) -> Error {
    match e {
        Error::Input { file, field, value, reason } if file == "(command line)" && field == "--out" => {
            Error::Input { file: ARG.into(), field: "out".into(), value, reason }
        }
        e => e,
    }
}

/// `femxdem rev SCENE --out DIR`: runs the scene's path into `out` (`path.csv`, `final.json`).
pub fn run_rev(doc: &Doc, out: &Path) -> Result<crate::app::run::RunSummary> {
    let sc = scene(doc)?;
    crate::app::run::run_scene(&sc, out, crate::app::run::RunOptions::default(), &Silent).map_err(out_argument)
}

/// `femxdem fe2 PROBLEM --out DIR [--threads N]`: solves the FE² (or FE) problem into `out` with
/// the CLI's files (`reaction.csv`, `gauss.csv`, `step_<k>.vtu`, `summary.json`) and returns the
/// summary. `threads`: the run's own pool of that many threads (None: the global pool).
pub fn run_fe2(doc: &Doc, out: &Path, threads: Option<usize>) -> Result<crate::app::fe2::Fe2Summary> {
    let (text, name, dir) = doc.load()?;
    let p = crate::io::problem::Problem::parse(&text, &name, &dir)?;
    let run = || crate::app::fe2::run_problem(&p, out, crate::app::fe2::Fe2Options::default(), &Silent);
    crate::app::on_threads(threads, (ARG, "threads"), run).map_err(out_argument)
}

/// `femxdem prepare`: prepares the packing of a scene — a `femxdem rev` scene, or else the
/// `"rev"` section of an FE² problem (its sample, contact, preparation, numerics, boundary) —
/// and writes it to `out`.
pub fn prepare(doc: &Doc, out: &Path) -> Result<crate::dem::prepare::PrepReport> {
    let sc = match scene(doc) {
        Ok(sc) => sc,
        Err(e) => rev_spec(doc).map_err(|_| e)?.scene(),
    };
    let note = format!("prepared: n={} seed={}", sc.sample.n, sc.sample.seed);
    crate::io::atomic::check_output_file(out, "--out").map_err(out_argument)?;
    crate::app::run::prepare_packing(&sc, out, &note, &Silent).map_err(out_argument)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(e: Error) -> String {
        match e {
            Error::Input { field, .. } => field,
            e => panic!("not an input error: {e}"),
        }
    }

    #[test]
    fn bad_arguments_are_named() {
        assert_eq!(field(neo_hookean_batch(2, -1.0, 1.0).err().unwrap()), "mu");
        assert_eq!(field(neo_hookean_batch(0, 1.0, 1.0).err().unwrap()), "n");
        assert_eq!(field(linear_elastic_batch(2, 1.0, 0.7).err().unwrap()), "poisson");
        let mut b = neo_hookean_batch(2, 1.0, 2.0).unwrap();
        assert_eq!(field(evaluate(b.as_mut(), None, &[1.0; 7], true).unwrap_err()), "F");
        let scene = Doc::Text { json: r#"{"sample": {"n": 30, "seed": 2}}"#.into(), name: "(test)".into() };
        let args = RevPoints {
            n: 2,
            seeds: None,
            packings: Vec::new(),
            assign: Some("often".into()),
            pool_size: None,
            pool_seed: None,
            points: None,
            x: None,
            cache: None,
        };
        assert_eq!(field(rev_batch(&scene, &args).err().unwrap()), "assign");
        let args = RevPoints { assign: None, points: Some(vec![1]), ..args };
        assert_eq!(field(rev_batch(&scene, &args).err().unwrap()), "points");
    }

    #[test]
    fn flat_arrays_in_and_out() {
        let mut b = neo_hookean_batch(2, 1.0, 2.0).unwrap();
        let f = [1.1, 0.0, 0.0, 0.9, 1.0, 0.1, 0.0, 1.0];
        let (p, a) = evaluate(b.as_mut(), None, &f, true).unwrap();
        let nh = NeoHookean { mu: 1.0, lambda: 2.0 };
        assert_eq!(&p[4..], &crate::math::flat(&nh.stress(&crate::math::unflat(&[1.0, 0.1, 0.0, 1.0]))));
        assert_eq!(a.unwrap().len(), 32);
        let (p1, a1) = evaluate(b.as_mut(), Some(&[1]), &f[4..], false).unwrap();
        assert_eq!(p1, p[4..].to_vec());
        assert!(a1.is_none());
    }

    #[test]
    fn explicit_seeds_share_packings() {
        let pl = explicit_plan(&[5, 3, 5]);
        assert_eq!(pl.sources, vec![Source::Seed(5), Source::Seed(3)]);
        assert_eq!(pl.point_source, vec![0, 1, 0]);
    }
}
