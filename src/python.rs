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
        let kw = PyDict::new(py);
        kw.set_item("allow_nan", false)?;
        let json: String = py
            .import("json")?
            .getattr("dumps")?
            .call((obj,), Some(&kw))
            .map_err(|e| input_error(py, what, "a dict", &format!("is not a JSON document: {}", e.value(py))))?
            .extract()?;
        return Ok(Doc::Text { json, name: format!("({what}: a dict)") });
    }
    match obj.extract::<PathBuf>() {
        Ok(p) => Ok(Doc::File(p)),
        Err(_) => Err(input_error(py, what, obj.get_type().name()?, "must be a path or a dict")),
    }
}

/// A real array argument (`what` names it), C-contiguous float64: its shape and its values.
/// Ragged lists, strings, objects and complex numbers are input errors (numpy would parse
/// numeric strings and drop imaginary parts with only a warning).
fn floats(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let np = py.import("numpy")?;
    let arr = np.getattr("asarray")?.call1((obj,)).map_err(|e| {
        input_error(
            py,
            what,
            obj.get_type().name().map(|n| n.to_string()).unwrap_or_default(),
            &format!("must be an array of numbers ({})", e.value(py)),
        )
    })?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if kind == "c" {
        return Err(input_error(py, what, "complex", "must be real: complex values would lose their imaginary part"));
    }
    if !matches!(kind.as_str(), "b" | "i" | "u" | "f") {
        let dtype: String = arr.getattr("dtype")?.str()?.extract()?;
        return Err(input_error(
            py,
            what,
            format!("dtype {dtype}"),
            "must hold numbers (a ragged list, strings or \
             objects are not an array of numbers)",
        ));
    }
    let kw = PyDict::new(py);
    kw.set_item("dtype", "float64")?;
    let arr = np.getattr("ascontiguousarray")?.call((arr,), Some(&kw))?;
    let a: PyReadonlyArrayDyn<'_, f64> = arr.extract()?;
    Ok((a.shape().to_vec(), a.as_slice()?.to_vec()))
}

/// An optional argument that was given (not left out, not None).
fn given<'a, 'py>(o: Option<&'a Bound<'py, PyAny>>) -> Option<&'a Bound<'py, PyAny>> {
    o.filter(|v| !v.is_none())
}

/// The Python type name of `obj`, for messages.
fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// A non-negative integer argument (an index, a seed, a count): a Python int (not a bool, a
/// float or a string) that fits in 64 bits.
fn natural(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<usize> {
    let is_int = obj.is_instance_of::<pyo3::types::PyInt>() && !obj.is_instance_of::<pyo3::types::PyBool>();
    let is_np_int =
        !is_int && py.import("numpy")?.getattr("integer").is_ok_and(|t| obj.is_instance(&t).unwrap_or(false));
    if !(is_int || is_np_int) {
        return Err(input_error(py, what, type_name(obj), "must be an integer"));
    }
    match obj.extract::<i128>() {
        Ok(v) if v < 0 => Err(input_error(py, what, v, "must be >= 0")),
        Ok(v) => u64::try_from(v)
            .ok()
            .and_then(|v| usize::try_from(v).ok())
            .ok_or_else(|| input_error(py, what, v, "is too large (at most 2^64 - 1)")),
        Err(_) => Err(input_error(py, what, obj.str().map(|s| s.to_string()).unwrap_or_default(), "is too large")),
    }
}

/// A list of non-negative integers.
fn naturals(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<usize>> {
    if obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(input_error(py, what, "str", "must be a sequence of integers"));
    }
    let items = obj.try_iter().map_err(|_| input_error(py, what, type_name(obj), "must be a sequence of integers"))?;
    items.enumerate().map(|(k, x)| natural(py, &x?, &format!("{what}[{k}]"))).collect()
}

/// A real number argument (a Python int or float, not a bool or a string).
fn real(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<f64> {
    if obj.is_instance_of::<pyo3::types::PyBool>() || obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(input_error(py, what, type_name(obj), "must be a number"));
    }
    if obj.is_instance_of::<pyo3::types::PyComplex>() {
        return Err(input_error(py, what, "complex", "must be real"));
    }
    obj.extract::<f64>().map_err(|_| input_error(py, what, type_name(obj), "must be a number"))
}

/// A string argument.
fn text(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<String> {
    obj.extract::<String>().map_err(|_| input_error(py, what, type_name(obj), "must be a string"))
}

/// A path argument (str or os.PathLike).
fn path_arg(py: Python<'_>, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<PathBuf> {
    obj.extract::<PathBuf>().map_err(|_| input_error(py, what, type_name(obj), "must be a path (str or os.PathLike)"))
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
    #[pyo3(signature = (f, points=None, tangent=None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        f: &Bound<'py, PyAny>,
        points: Option<&Bound<'py, PyAny>>,
        tangent: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>)> {
        let points = given(points).map(|p| naturals(py, p, "points")).transpose()?;
        let tangent = match given(tangent) {
            None => true,
            Some(t) if t.is_instance_of::<pyo3::types::PyBool>() => t.extract::<bool>()?,
            Some(t) => return Err(input_error(py, "tangent", type_name(t), "must be True or False")),
        };
        let m = points.as_ref().map_or(self.n, |p| p.len());
        let (shape, fv) = floats(py, f, "F")?;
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
        detached(py, || self.lock().commit())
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
    fn save(&self, py: Python<'_>, path: &Bound<'_, PyAny>) -> PyResult<()> {
        let path = path_arg(py, path, "path")?;
        detached(py, || points::save(&**self.lock(), &path))
    }
    /// Restores the committed states written by save(); trials are discarded. A file changed
    /// since, of another size or saved from another material raises InputError.
    fn load(&self, py: Python<'_>, path: &Bound<'_, PyAny>) -> PyResult<()> {
        let path = path_arg(py, path, "path")?;
        detached(py, || points::load(&mut **self.lock(), &path))
    }
    /// Material-point evaluations so far.
    #[getter]
    fn evaluations(&self) -> u64 {
        self.lock().evaluations()
    }
    /// The points' counters, summed over the batch's life: a dict with `summary.json`'s
    /// `rev_particle_steps` (DEM steps × discs of every evaluation), `unsettled_evaluations`,
    /// `tangent_fallbacks`, `unrelaxed_condensations`, `predicted_evaluations`,
    /// `continued_evaluations` and `refused` (by reason); all 0 for a law.
    #[getter]
    fn counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let c = self.lock().counters();
        py.import("json")?.call_method1("loads", (summary_json(&c),))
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
        n: &Bound<'_, PyAny>,
        seeds: Option<&Bound<'_, PyAny>>,
        packings: Option<&Bound<'_, PyAny>>,
        assign: Option<&Bound<'_, PyAny>>,
        points: Option<&Bound<'_, PyAny>>,
        cache: Option<&Bound<'_, PyAny>>,
        pool_size: Option<&Bound<'_, PyAny>>,
        pool_seed: Option<&Bound<'_, PyAny>>,
        x: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let scene = doc(py, scene, "scene")?;
        let n = natural(py, n, "n")?;
        let x = match given(x) {
            Some(x) => {
                let (shape, v) = floats(py, x, "x")?;
                if shape != [n, 2] {
                    return Err(input_error(py, "x", format!("shape {shape:?}"), &format!("expected ({n}, 2)")));
                }
                Some(v.as_chunks::<2>().0.to_vec())
            }
            None => None,
        };
        let packings = match given(packings) {
            Some(p) if p.is_instance_of::<PyDict>() || p.is_instance_of::<pyo3::types::PyString>() => {
                return Err(input_error(py, "packings", type_name(p), "must be a list of packings (paths or dicts)"))
            }
            Some(p) => {
                let items = p
                    .try_iter()
                    .map_err(|_| input_error(py, "packings", type_name(p), "must be a list of packings"))?;
                items.map(|i| doc(py, &i?, "packings")).collect::<PyResult<_>>()?
            }
            None => Vec::new(),
        };
        let args = RevPoints {
            n,
            seeds: given(seeds)
                .map(|s| naturals(py, s, "seeds").map(|v| v.into_iter().map(|s| s as u64).collect()))
                .transpose()?,
            packings,
            assign: given(assign).map(|a| text(py, a, "assign")).transpose()?,
            pool_size: given(pool_size).map(|s| natural(py, s, "pool_size")).transpose()?,
            pool_seed: given(pool_seed).map(|s| natural(py, s, "pool_seed").map(|s| s as u64)).transpose()?,
            points: given(points).map(|p| naturals(py, p, "points")).transpose()?,
            x,
            cache: given(cache).map(|c| path_arg(py, c, "cache")).transpose()?,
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
    fn new(
        py: Python<'_>,
        n: &Bound<'_, PyAny>,
        mu: &Bound<'_, PyAny>,
        lmbda: &Bound<'_, PyAny>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let (n, mu, lmbda) = (natural(py, n, "n")?, real(py, mu, "mu")?, real(py, lmbda, "lmbda")?);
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
    fn new(
        py: Python<'_>,
        n: &Bound<'_, PyAny>,
        young: &Bound<'_, PyAny>,
        poisson: &Bound<'_, PyAny>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let (n, young, poisson) = (natural(py, n, "n")?, real(py, young, "young")?, real(py, poisson, "poisson")?);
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
fn _run_rev(py: Python<'_>, scene: &Bound<'_, PyAny>, out: &Bound<'_, PyAny>) -> PyResult<String> {
    let d = doc(py, scene, "scene")?;
    let out = path_arg(py, out, "out")?;
    detached(py, || points::run_rev(&d, &out).map(|s| summary_json(&s)))
}

/// _run_fe2(problem, out, threads=None) -> str: solves an FE² problem into the folder out (the
/// files of `femxdem fe2`); its summary as JSON.
#[pyfunction]
#[pyo3(signature = (problem, out, threads=None))]
fn _run_fe2(
    py: Python<'_>,
    problem: &Bound<'_, PyAny>,
    out: &Bound<'_, PyAny>,
    threads: Option<usize>,
) -> PyResult<String> {
    let d = doc(py, problem, "problem")?;
    let out = path_arg(py, out, "out")?;
    detached(py, || points::run_fe2(&d, &out, threads).map(|s| summary_json(&s)))
}

/// _prepare(scene, out) -> str: prepares a scene's packing into the file out; the report as
/// JSON.
#[pyfunction]
fn _prepare(py: Python<'_>, scene: &Bound<'_, PyAny>, out: &Bound<'_, PyAny>) -> PyResult<String> {
    let d = doc(py, scene, "scene")?;
    let out = path_arg(py, out, "out")?;
    detached(py, || points::prepare(&d, &out).map(|s| summary_json(&s)))
}

/// _panic(): panics inside the module (for testing that no panic crosses into Python).
#[pyfunction]
fn _panic(py: Python<'_>) -> PyResult<()> {
    detached(py, || -> crate::Result<()> { panic!("a deliberate panic") })
}

#[pymodule]
fn _femxdem(m: &Bound<'_, PyModule>) -> PyResult<()> {
    crate::app::environment::apply();
    m.add_class::<PyBatch>()?;
    m.add_class::<PyRevBatch>()?;
    m.add_class::<PyNeoHookeanBatch>()?;
    m.add_class::<PyLinearElasticBatch>()?;
    m.add_function(wrap_pyfunction!(gauss_points, m)?)?;
    m.add_function(wrap_pyfunction!(_run_rev, m)?)?;
    m.add_function(wrap_pyfunction!(_run_fe2, m)?)?;
    m.add_function(wrap_pyfunction!(_prepare, m)?)?;
    m.add_function(wrap_pyfunction!(_panic, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The build, as `femxdem --version` and run.json's `builds` name it.
    m.add("__build__", crate::io::manifest::BUILD)?;
    Ok(())
}
