//! The Python module `femxdem._femxdem` (feature "python", built by maturin; the package
//! `femxdem` in `python/` re-exports it with its exceptions and helpers). A thin shell: it
//! converts arguments and numpy arrays, releases the GIL around batch work (rayon inside), and
//! turns every failure — a panic included — into an exception under `femxdem.Error`. What has
//! logic lives in `app::points`.

use crate::app::points::{self, Doc, RevPoints};
use crate::error::Error;
use crate::material::MaterialBatch;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// A failure: femxdem's error, or the message of a panic (a bug).
enum Failure {
    Err(Error),
    Panic(String),
}

impl From<Error> for Failure {
    fn from(e: Error) -> Self {
        Failure::Err(e)
    }
}

/// Runs `f`, catching a panic so that none crosses into Python.
fn guard<T>(f: impl FnOnce() -> crate::Result<T>) -> Result<T, Failure> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r.map_err(Failure::Err),
        Err(p) => Err(Failure::Panic(
            p.downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "(no message)".into()),
        )),
    }
}

/// The exception of a failure: a class of `femxdem._errors`, by the error's kind.
fn raise(py: Python<'_>, f: Failure) -> PyErr {
    let (class, msg, point, input) = match &f {
        Failure::Panic(m) => ("InternalError", format!("internal error (please report): {m}"), None, None),
        Failure::Err(e) => {
            let point = match e {
                Error::AtPoint { point, .. } => Some(*point),
                _ => None,
            };
            let class = match e.root() {
                Error::Input { .. } => "InputError",
                Error::Io { .. } => "FileError",
                Error::NotSettled(_) => "NotSettledError",
                Error::NonFinite(_) => "NonFiniteError",
                Error::Inadmissible(_) => "InadmissibleError",
                _ => "RunError",
            };
            let input = match e.root() {
                Error::Input { field, value, .. } => Some((field.clone(), value.clone())),
                _ => None,
            };
            (class, e.to_string(), point, input)
        }
    };
    let made = (|| -> PyResult<PyErr> {
        let exc = py.import("femxdem._errors")?.getattr(class)?.call1((msg.clone(),))?;
        exc.setattr("point", point)?;
        if let Some((field, value)) = input {
            exc.setattr("field", field)?;
            exc.setattr("value", value)?;
        }
        Ok(PyErr::from_value(exc))
    })();
    made.unwrap_or_else(|_| pyo3::exceptions::PyRuntimeError::new_err(msg))
}

/// [`guard`] with the GIL released, its failure raised.
fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> crate::Result<T> + Send) -> PyResult<T> {
    py.allow_threads(|| guard(f)).map_err(|e| raise(py, e))
}

fn input_error(py: Python<'_>, field: &str, value: impl std::fmt::Display, reason: &str) -> PyErr {
    raise(py, Failure::Err(Error::input("(argument)", field, value, reason)))
}

/// A path (str or os.PathLike) or a dict (a JSON document) argument.
fn doc(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Doc> {
    if obj.is_instance_of::<PyDict>() {
        let json: String = py.import("json")?.call_method1("dumps", (obj,))?.extract()?;
        return Ok(Doc::Text { json, name: format!("({what}: a dict)") });
    }
    match obj.extract::<PathBuf>() {
        Ok(p) => Ok(Doc::File(p)),
        Err(_) => Err(input_error(py, what, obj.get_type().name()?, "must be a path or a dict")),
    }
}

/// A float64 array argument, C-contiguous: its shape and its values.
fn floats(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let kw = PyDict::new(py);
    kw.set_item("dtype", "float64")?;
    let arr = py.import("numpy")?.getattr("ascontiguousarray")?.call((obj,), Some(&kw))?;
    let a: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    Ok((a.shape().to_vec(), a.as_slice()?.to_vec()))
}

/// Non-negative integers (indices, seeds, counts).
fn naturals(py: Python<'_>, v: Vec<i64>, what: &str) -> PyResult<Vec<usize>> {
    v.into_iter().map(|i| usize::try_from(i).map_err(|_| input_error(py, what, i, "must be >= 0"))).collect()
}

fn natural(py: Python<'_>, v: i64, what: &str) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| input_error(py, what, v, "must be >= 0"))
}

/// Two numpy columns.
type Columns<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// A batch of material points. Tensors follow femxdem's conventions: F and P of shape (m, 2, 2)
/// (row-major, F_iJ = dx_i/dX_J), the tangent A_iJkL = dP_iJ/dF_kL of shape (m, 16) at index
/// 8i + 4J + 2k + L. Each evaluation starts from the committed state of every point.
#[pyclass(subclass, module = "femxdem._femxdem", name = "Batch")]
pub struct PyBatch {
    inner: Mutex<Box<dyn MaterialBatch>>,
    n: usize,
    kind: &'static str,
}

impl PyBatch {
    fn new(b: Box<dyn MaterialBatch>, kind: &'static str) -> Self {
        let n = b.len();
        PyBatch { inner: Mutex::new(b), n, kind }
    }
    fn lock(&self) -> MutexGuard<'_, Box<dyn MaterialBatch>> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[pymethods]
impl PyBatch {
    /// evaluate(F, points=None, tangent=True) -> (P, A): P (m, 2, 2) and A (m, 16) (None
    /// without the tangent) at the trial F (m, 2, 2), m = n or len(points).
    #[pyo3(signature = (f, points=None, tangent=true))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        f: &Bound<'py, PyAny>,
        points: Option<Vec<i64>>,
        tangent: bool,
    ) -> PyResult<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)> {
        let points = points.map(|p| naturals(py, p, "points")).transpose()?;
        let m = points.as_ref().map_or(self.n, |p| p.len());
        let (shape, fv) = floats(py, f)?;
        if shape != [m, 2, 2] && shape != [m, 4] {
            let what = if points.is_some() { "len(points)" } else { "n" };
            return Err(input_error(
                py,
                "F",
                format!("shape {shape:?}"),
                &format!("expected ({m}, 2, 2) ({what} = {m})"),
            ));
        }
        let (p, a) = detached(py, || points::evaluate(&mut **self.lock(), points.as_deref(), &fv, tangent))?;
        let p = PyArray1::from_vec(py, p).reshape([m, 2, 2])?.into_any();
        let a = a.map(|a| PyArray1::from_vec(py, a).reshape([m, 16])).transpose()?.map(|a| a.into_any());
        Ok((p, a))
    }
    /// Accepts every point's last trial as its history (a converged load step).
    fn commit(&self, py: Python<'_>) -> PyResult<()> {
        detached(py, || {
            self.lock().commit();
            Ok(())
        })
    }
    /// Discards every point's last trial (a failed load step).
    fn rollback(&self, py: Python<'_>) -> PyResult<()> {
        detached(py, || {
            self.lock().rollback();
            Ok(())
        })
    }
    /// Computes the analysis tangent of every trial point (an REV's `detq_tangent`), for det_q
    /// after the next commit; does nothing for a point without one.
    fn analyze(&self, py: Python<'_>) -> PyResult<()> {
        detached(py, || self.lock().analyze())
    }
    /// det_q() -> (detq_min, theta_crit), each (n,): min over directions N of det Q(N),
    /// Q_ik = A_iJkL N_J N_L, of each point's committed tangent, and the angle in [0, pi) of
    /// the minimum (NaN before any tangent).
    fn det_q<'py>(&self, py: Python<'py>) -> PyResult<Columns<'py>> {
        let (d, t) = detached(py, || Ok(points::det_q(&**self.lock())))?;
        Ok((PyArray1::from_vec(py, d), PyArray1::from_vec(py, t)))
    }
    /// Writes the committed states (and tangents) of every point to a file.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        detached(py, || points::save(&**self.lock(), &path))
    }
    /// Restores the committed states written by save(); trials are discarded.
    fn load(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        detached(py, || points::load(&mut **self.lock(), &path))
    }
    /// Material-point evaluations so far.
    #[getter]
    fn evaluations(&self) -> u64 {
        self.lock().evaluations()
    }
    /// "rev", "neo_hookean" or "linear_elastic".
    #[getter]
    fn kind(&self) -> &'static str {
        self.kind
    }
    fn len(&self) -> usize {
        self.n
    }
    fn __len__(&self) -> usize {
        self.n
    }
    fn __repr__(&self) -> String {
        format!("<femxdem batch: {} {} point(s)>", self.n, self.kind)
    }
}

/// RevBatch(scene, n, seeds=None, packings=None, assign=None, *, points=None, cache=None,
/// pool_size=None, pool_seed=None, x=None): n DEM REV material points (assign None: the
/// scene's, by default "same").
#[pyclass(extends = PyBatch, module = "femxdem._femxdem", name = "RevBatch")]
pub struct PyRevBatch {}

#[pymethods]
impl PyRevBatch {
    #[new]
    #[pyo3(signature = (scene, n, seeds=None, packings=None, assign=None, *, points=None, cache=None,
                        pool_size=None, pool_seed=None, x=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scene: &Bound<'_, PyAny>,
        n: i64,
        seeds: Option<Vec<i64>>,
        packings: Option<Vec<Bound<'_, PyAny>>>,
        assign: Option<String>,
        points: Option<Vec<i64>>,
        cache: Option<PathBuf>,
        pool_size: Option<i64>,
        pool_seed: Option<i64>,
        x: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let scene = doc(py, scene, "scene")?;
        let n = natural(py, n, "n")?;
        let x = match x {
            Some(x) => {
                let (shape, v) = floats(py, x)?;
                if shape != [n, 2] {
                    return Err(input_error(py, "x", format!("shape {shape:?}"), &format!("expected ({n}, 2)")));
                }
                Some(v.as_chunks::<2>().0.to_vec())
            }
            None => None,
        };
        let args = RevPoints {
            n,
            seeds: seeds
                .map(|s| naturals(py, s, "seeds").map(|v| v.into_iter().map(|s| s as u64).collect()))
                .transpose()?,
            packings: packings.unwrap_or_default().iter().map(|p| doc(py, p, "packings")).collect::<PyResult<_>>()?,
            assign,
            pool_size: pool_size.map(|s| natural(py, s, "pool_size")).transpose()?,
            pool_seed: pool_seed.map(|s| natural(py, s, "pool_seed").map(|s| s as u64)).transpose()?,
            points: points.map(|p| naturals(py, p, "points")).transpose()?,
            x,
            cache,
        };
        let b = detached(py, || points::rev_batch(&scene, &args))?;
        Ok(PyClassInitializer::from(PyBatch::new(b, "rev")).add_subclass(PyRevBatch {}))
    }
}

/// NeoHookeanBatch(n, mu, lmbda): n compressible neo-Hookean points,
/// W = mu/2 (tr C - 2) - mu ln J + lmbda/2 (ln J)^2.
#[pyclass(extends = PyBatch, module = "femxdem._femxdem", name = "NeoHookeanBatch")]
pub struct PyNeoHookeanBatch {}

#[pymethods]
impl PyNeoHookeanBatch {
    #[new]
    fn new(py: Python<'_>, n: i64, mu: f64, lmbda: f64) -> PyResult<PyClassInitializer<Self>> {
        let n = natural(py, n, "n")?;
        let b = detached(py, || points::neo_hookean_batch(n, mu, lmbda))?;
        Ok(PyClassInitializer::from(PyBatch::new(b, "neo_hookean")).add_subclass(PyNeoHookeanBatch {}))
    }
}

/// LinearElasticBatch(n, young, poisson): n small-strain isotropic points (plane strain).
#[pyclass(extends = PyBatch, module = "femxdem._femxdem", name = "LinearElasticBatch")]
pub struct PyLinearElasticBatch {}

#[pymethods]
impl PyLinearElasticBatch {
    #[new]
    fn new(py: Python<'_>, n: i64, young: f64, poisson: f64) -> PyResult<PyClassInitializer<Self>> {
        let n = natural(py, n, "n")?;
        let b = detached(py, || points::linear_elastic_batch(n, young, poisson))?;
        Ok(PyClassInitializer::from(PyBatch::new(b, "linear_elastic")).add_subclass(PyLinearElasticBatch {}))
    }
}

/// gauss_points(problem) -> (ng, 2): reference positions of a problem's Gauss points in
/// femxdem's order (its batch, gauss.csv).
#[pyfunction]
fn gauss_points<'py>(py: Python<'py>, problem: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let d = doc(py, problem, "problem")?;
    let x = detached(py, || points::gauss_points(&d))?;
    let m = x.len();
    Ok(PyArray1::from_vec(py, x.into_flattened()).reshape([m, 2])?.into_any())
}

fn summary_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// _run_rev(scene, out) -> str: runs a `femxdem rev` scene into the folder out; its summary
/// as JSON.
#[pyfunction]
fn _run_rev(py: Python<'_>, scene: &Bound<'_, PyAny>, out: PathBuf) -> PyResult<String> {
    let d = doc(py, scene, "scene")?;
    detached(py, || points::run_rev(&d, &out).map(|s| summary_json(&s)))
}

/// _prepare(scene, out) -> str: prepares a scene's packing into the file out; the report as
/// JSON.
#[pyfunction]
fn _prepare(py: Python<'_>, scene: &Bound<'_, PyAny>, out: PathBuf) -> PyResult<String> {
    let d = doc(py, scene, "scene")?;
    detached(py, || points::prepare(&d, &out).map(|s| summary_json(&s)))
}

/// _panic(): panics inside the module (for testing that no panic crosses into Python).
#[pyfunction]
fn _panic(py: Python<'_>) -> PyResult<()> {
    detached(py, || -> crate::Result<()> { panic!("a deliberate panic") })
}

#[pymodule]
fn _femxdem(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatch>()?;
    m.add_class::<PyRevBatch>()?;
    m.add_class::<PyNeoHookeanBatch>()?;
    m.add_class::<PyLinearElasticBatch>()?;
    m.add_function(wrap_pyfunction!(gauss_points, m)?)?;
    m.add_function(wrap_pyfunction!(_run_rev, m)?)?;
    m.add_function(wrap_pyfunction!(_prepare, m)?)?;
    m.add_function(wrap_pyfunction!(_panic, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
