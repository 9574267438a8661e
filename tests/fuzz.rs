//! Property-based fuzzing of every reader of outside input, with `proptest` on the
//! stable toolchain. `cargo fuzz` (libFuzzer, coverage-guided) needs a nightly toolchain, which
//! this project's machines do not have; these targets are structured random mutation instead.
//!
//! Targets, one `#[test]` each:
//! - `scene`: `Scene::parse` (and `Scene::read` for text that is not UTF-8) on the shipped
//!   scenes, the bad scenes of `examples/bad` and the pinned scenes of `tests/data/pin`;
//! - `packing`: `packing::from_value` (structured mutations) and `packing::read` (text ones) on
//!   a periodic and a wall-box packing of 20 discs prepared here;
//! - `snapshot`: `io::snapshot::from_json` and `from_bytes` on the states of those packings;
//! - `problem`: `Problem::parse` on the shipped FE² problems, `examples/bad/fe2_*.json` and
//!   `validation/problems`, then `build_mesh` and `Solver::new` on what parses;
//! - `gmsh`: `io::gmsh::read` on `examples/meshes/plate_hole.msh` (token and line mutations);
//! - `rev_checkpoint`: `io::checkpoint::read` on a real `femxdem rev` checkpoint (20 discs,
//!   made here), then a resume of one more row (`run_scene` with `--resume`) on what reads;
//! - `fe2_checkpoint`: the FE² checkpoint (bincode; its reader is private, so through the
//!   public `app::fe2::run_problem` with `resume`), made by a 2 × 2 neo-Hookean run stopped
//!   after one step, mutated field by field (a mirror of the private struct, same layout) and
//!   byte by byte;
//! - `rev_batch_state`: `MaterialBatch::restore` of a batch of REV material points (the bytes an
//!   FE² checkpoint carries for an REV problem), then the det Q of what restores.
//!
//! Inputs: the valid documents above, mutated structurally (a leaf replaced by zero, a negative,
//! a huge or tiny or random number, a number too big for f64, `NaN`/`Infinity` tokens, another
//! type, a string; keys deleted, duplicated or added; array elements deleted or duplicated;
//! subtrees grafted elsewhere) and then as text (truncated at a random byte, bytes flipped,
//! garbage inserted, ranges deleted), plus fully random bytes and JSON-ish strings.
//!
//! The property: the reader returns `Ok` or `Err` and never panics or hangs; its errors are
//! input errors (exit code 2) with a message naming the file; what it accepts is usable (a scene
//! re-serialises and re-parses to the same value, a packing steps, a problem builds its mesh
//! and solver, a checkpoint resumes; their errors, if any, are typed, and input errors exit 2).
//!
//! Running: `cargo test --release --test fuzz` runs every target for a few hundred cases (a
//! fixed seed, a few seconds in all). A long run:
//!
//! ```sh
//! FEMXDEM_FUZZ_SECONDS=600 nice -n 5 cargo test --release --test fuzz -- --test-threads 1 --nocapture scene
//! ```
//!
//! runs the selected target for that many seconds (rounds of 256 cases with fresh seeds until
//! the deadline) and prints its case count. `FEMXDEM_FUZZ_SEED=<u64>` fixes the first seed of a
//! long run (else it is drawn from the clock, and printed). A case that takes longer than
//! `FEMXDEM_FUZZ_HANG_SECONDS` (default 60) is a hang: its input is written to
//! `target/fuzz/<target>-hang.*` and the process aborts. A failing case is shrunk and written to
//! `target/fuzz/<target>-fail-<k>.*` (with the case's operations in `.case.txt`); a long run goes
//! on after it and fails at the end. `FEMXDEM_FUZZ_REPLAY=FILE` runs the selected target once on
//! that input (with `--exact TARGET`). Crash inputs that were found and fixed are kept in
//! `examples/bad/` and replayed by the regression tests at the end of this file
//! (`validation/FUZZ.md` has the record).

use femxdem::error::Error;
use femxdem::io::scene::Scene;
use proptest::prelude::*;
use proptest::sample::select;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestError, TestRng, TestRunner};
use serde_json::Value;
use std::collections::HashMap;
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A scratch folder, removed when dropped.
struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn work_dir(target: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("femxdem-fuzz-{}-{target}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

fn report_dir() -> PathBuf {
    let d = root().join("target/fuzz");
    std::fs::create_dir_all(&d).unwrap();
    d
}

// ----------------------------------------------------------------------------------------------
// The driver: proptest runners, a deadline, a watchdog for hangs.

/// The input of the case running now, per target, for the watchdog.
/// The case each target is running: its start, its input and the input's file extension.
type Running = Mutex<HashMap<String, (Instant, Vec<u8>, &'static str)>>;

fn current() -> &'static Running {
    static CUR: OnceLock<Running> = OnceLock::new();
    CUR.get_or_init(|| {
        let hang = std::env::var("FEMXDEM_FUZZ_HANG_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60.0);
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            let Some(cur) = CUR.get() else { continue };
            let Ok(map) = cur.lock() else { continue };
            for (target, (t0, bytes, ext)) in map.iter() {
                if t0.elapsed().as_secs_f64() > hang {
                    let f = report_dir().join(format!("{target}-hang.{ext}"));
                    let _ = std::fs::write(&f, bytes);
                    eprintln!(
                        "fuzz {target}: a case ran for more than {hang} s (a hang); its input is in {}",
                        f.display()
                    );
                    std::process::abort();
                }
            }
        });
        Mutex::new(HashMap::new())
    })
}

/// Marks the start of a case of `target` on `input` (for the watchdog).
fn begin(target: &str, input: &[u8], ext: &'static str) {
    current().lock().unwrap().insert(target.into(), (Instant::now(), input.to_vec(), ext));
}

fn end(target: &str) {
    current().lock().unwrap().remove(target);
}

/// Cases whose input the reader accepted, per target (the rest were refused).
fn accepted() -> &'static Mutex<HashMap<&'static str, u64>> {
    static ACC: OnceLock<Mutex<HashMap<&'static str, u64>>> = OnceLock::new();
    ACC.get_or_init(|| Mutex::new(HashMap::new()))
}

fn accept(target: &'static str) {
    *accepted().lock().unwrap().entry(target).or_default() += 1;
}

fn env_f64(name: &str) -> Option<f64> {
    std::env::var(name).ok().and_then(|s| s.parse().ok())
}

/// Runs `test` on `strategy`: `default_cases` cases with a fixed seed, or rounds of 256 cases
/// until `FEMXDEM_FUZZ_SECONDS` have passed. A failure is shrunk; the minimal input, as
/// `render` writes it, goes to `target/fuzz/<target>-fail.<ext>`.
fn drive<S>(
    target: &str,
    default_cases: u32,
    strategy: S,
    render: impl Fn(&S::Value) -> Vec<u8>,
    ext: &'static str,
    test: impl Fn(&[u8]) -> Result<(), TestCaseError>,
) where
    S: Strategy,
    S::Value: Debug,
{
    if let Ok(f) = std::env::var("FEMXDEM_FUZZ_REPLAY") {
        let bytes = std::fs::read(&f).unwrap();
        let t = Instant::now();
        let r = test(&bytes);
        println!("fuzz {target}: replayed {f} in {:.2} s: {r:?}", t.elapsed().as_secs_f64());
        return;
    }
    let seconds = env_f64("FEMXDEM_FUZZ_SECONDS");
    let t0 = Instant::now();
    let mut seed: u64 = match (seconds, env_f64("FEMXDEM_FUZZ_SEED")) {
        (_, Some(s)) => s as u64,
        (Some(_), None) => {
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64
        }
        (None, None) => 0x5eed_f00d,
    };
    if seconds.is_some() {
        println!("fuzz {target}: first seed {seed}");
    }
    let mut total = 0u64;
    let mut failures: Vec<String> = Vec::new();
    loop {
        let cases = if seconds.is_some() { 256 } else { default_cases };
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&seed.to_le_bytes());
        key[8..8 + target.len().min(24)].copy_from_slice(&target.as_bytes()[..target.len().min(24)]);
        let config = Config { cases, failure_persistence: None, max_shrink_iters: 4096, ..Config::default() };
        let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &key));
        let result = runner.run(&strategy, |case| {
            let bytes = render(&case);
            begin(target, &bytes, ext);
            let r = test(&bytes);
            end(target);
            r
        });
        end(target);
        match result {
            Ok(()) => {}
            Err(TestError::Fail(reason, case)) => {
                // A long run records each failure and goes on to the next round.
                let f = report_dir().join(format!("{target}-fail-{}.{ext}", failures.len()));
                std::fs::write(&f, render(&case)).unwrap();
                std::fs::write(f.with_extension("case.txt"), format!("{reason}\n{case:#?}\n")).unwrap();
                let msg = format!("fuzz {target} (seed {seed}): {reason}; the shrunk input is in {}", f.display());
                println!("{msg}");
                failures.push(msg);
                if seconds.is_none() {
                    break;
                }
            }
            Err(TestError::Abort(reason)) => panic!("fuzz {target}: aborted: {reason}"),
        }
        total += u64::from(cases);
        seed = seed.wrapping_add(1);
        if seconds.is_none_or(|s| t0.elapsed().as_secs_f64() >= s) {
            break;
        }
    }
    let acc = accepted().lock().unwrap().get(target).copied().unwrap_or(0);
    println!(
        "fuzz {target}: {total} cases in {:.1} s, {acc} runs of the test on accepted input (shrinking included)",
        t0.elapsed().as_secs_f64()
    );
    assert!(failures.is_empty(), "{} failure(s):\n{}", failures.len(), failures.join("\n"));
}

// ----------------------------------------------------------------------------------------------
// Checks on results.

/// An error of a reader: an input error (exit 2) whose message names `file`.
fn reader_error(e: &Error, file: &str) -> Result<(), TestCaseError> {
    let msg = e.to_string();
    prop_assert!(!msg.trim().is_empty(), "an empty message: {e:?}");
    prop_assert_eq!(e.exit_code(), 2, "a reader's error must be an input error (exit 2): {}", msg);
    prop_assert!(msg.contains(file), "the message does not name the file {}: {}", file, msg);
    Ok(())
}

/// An error of a run on accepted input: typed, with a message; an input error exits 2.
fn run_error(e: &Error) -> Result<(), TestCaseError> {
    let msg = e.to_string();
    prop_assert!(!msg.trim().is_empty(), "an empty message: {e:?}");
    if matches!(e.root(), Error::Input { .. }) {
        prop_assert_eq!(e.exit_code(), 2, "{}", msg);
    } else {
        prop_assert_eq!(e.exit_code(), 1, "{}", msg);
    }
    Ok(())
}

// ----------------------------------------------------------------------------------------------
// Structured mutations of JSON documents.

/// Number tokens written verbatim: not representable in a `serde_json::Value`.
const RAW: &[&str] = &[
    "NaN",
    "nan",
    "Infinity",
    "-Infinity",
    "inf",
    "1e999",
    "-1e999",
    "1e-999",
    "18446744073709551616",
    "-9223372036854775809",
    "123456789012345678901234567890",
    "00",
    "01",
    "-",
    "1.",
    ".5",
    "+1",
    "0x10",
    "1e",
    "--1",
    "1_000",
    "\"\\ud800\"",
    "\"\\u0000\"",
    "undefined",
    "True",
];

/// Numbers at the edges of every range check.
const SPECIAL: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    10.0,
    0.1,
    1e-3,
    1e-6,
    -1e-300,
    5e-324,
    f64::MIN_POSITIVE,
    f64::EPSILON,
    1e6,
    1e9,
    1e12,
    1e15,
    9007199254740993.0,
    1e300,
    f64::MAX,
    -f64::MAX,
    4294967296.0,
    -4294967297.0,
    18446744073709549568.0,
];

/// Names the documents use, to make type confusions and enum variants plausible.
const WORDS: &[&str] = &[
    "",
    "periodic",
    "walls",
    "linear",
    "constant_area",
    "strain",
    "stress",
    "perturbation",
    "contact_stiffness",
    "central",
    "forward",
    "keep_kt",
    "drop_kt",
    "radius",
    "contact_point",
    "t3",
    "t6",
    "q4",
    "q8",
    "q9",
    "right",
    "left",
    "top",
    "bottom",
    "same",
    "per_point",
    "pool",
    "equilibrium",
    "fixed_steps",
    "strain_steps",
    "rectangle",
    "gmsh",
    "neo_hookean",
    "linear_elastic",
    "rev",
    "meshes/plate_hole.msh",
    "/dev/null",
    "/nonexistent/x.json",
    ".",
    "femxdem-packing-1",
    "femxdem-checkpoint-1",
    "\u{0}",
    "é∑😀",
];

#[derive(Clone, Debug)]
enum Leaf {
    F(f64),
    Scale(f64),
    I(i64),
    U(u64),
    Raw(&'static str),
    Str(&'static str),
    Bool(bool),
    Null,
    EmptyObj,
    EmptyArr,
}

#[derive(Clone, Debug)]
enum JsonOp {
    /// Replace the node picked by the selector with a leaf.
    Set(u64, Leaf),
    /// Remove the node from its object or array.
    Delete(u64),
    /// Insert a copy of an array element next to it, or copy an object member under a key
    /// taken from elsewhere in the document.
    Duplicate(u64, u64),
    /// Add an unknown key to an object.
    AddKey(u64, &'static str),
    /// Replace a node with a copy of another one.
    Graft(u64, u64),
    /// Write an object member twice (a duplicate key, in the text).
    DupKey(u64),
    /// Wrap a node in an array or in an object.
    Wrap(u64, bool),
}

#[derive(Clone, Debug)]
enum TextOp {
    Truncate(u64),
    Flip(u64, u8),
    Insert(u64, Vec<u8>),
    Delete(u64, u8),
    /// Overwrite 8 bytes with a little-endian word (a length prefix of a binary file).
    Word(u64, u64),
}

const GARBAGE: &[&str] = &[
    "{", "}", "[", "]", ",", ":", "\"", "\\", "NaN", "-", "e", "0", "\u{0}", "\u{feff}", "null", "//", "/*", " ", "\n",
];

fn leaf() -> impl Strategy<Value = Leaf> {
    prop_oneof![
        4 => select(SPECIAL).prop_map(Leaf::F),
        2 => any::<f64>().prop_map(Leaf::F),
        3 => select(&[-1.0, 0.0, 1e-9, 1e-3, 0.5, 2.0, 1e3, 1e9, 1e300][..]).prop_map(Leaf::Scale),
        2 => (-3i64..40).prop_map(Leaf::I),
        1 => any::<i64>().prop_map(Leaf::I),
        1 => select(&[u64::MAX, u64::MAX / 2, 1 << 32, (1 << 32) - 1, 1 << 53, 1_000_000_000_000][..]).prop_map(Leaf::U),
        3 => select(RAW).prop_map(Leaf::Raw),
        2 => select(WORDS).prop_map(Leaf::Str),
        1 => any::<bool>().prop_map(Leaf::Bool),
        1 => Just(Leaf::Null),
        1 => Just(Leaf::EmptyObj),
        1 => Just(Leaf::EmptyArr),
    ]
}

fn json_op() -> impl Strategy<Value = JsonOp> {
    prop_oneof![
        8 => (any::<u64>(), leaf()).prop_map(|(s, l)| JsonOp::Set(s, l)),
        3 => any::<u64>().prop_map(JsonOp::Delete),
        2 => (any::<u64>(), any::<u64>()).prop_map(|(a, b)| JsonOp::Duplicate(a, b)),
        1 => (any::<u64>(), select(&["bogus", "n", "mu", "kind", "every", "state", "x", ""][..]))
            .prop_map(|(a, k)| JsonOp::AddKey(a, k)),
        2 => (any::<u64>(), any::<u64>()).prop_map(|(a, b)| JsonOp::Graft(a, b)),
        1 => any::<u64>().prop_map(JsonOp::DupKey),
        1 => (any::<u64>(), any::<bool>()).prop_map(|(a, b)| JsonOp::Wrap(a, b)),
    ]
}

fn text_op() -> impl Strategy<Value = TextOp> {
    prop_oneof![
        2 => any::<u64>().prop_map(TextOp::Truncate),
        3 => (any::<u64>(), 1u8..=255).prop_map(|(a, x)| TextOp::Flip(a, x)),
        2 => (any::<u64>(), select(GARBAGE)).prop_map(|(a, g)| TextOp::Insert(a, g.as_bytes().to_vec())),
        1 => (any::<u64>(), proptest::collection::vec(any::<u8>(), 1..8)).prop_map(|(a, g)| TextOp::Insert(a, g)),
        1 => (any::<u64>(), 1u8..32).prop_map(|(a, n)| TextOp::Delete(a, n)),
        1 => (any::<u64>(), select(&[0, 1, 2, 7, 255, 1 << 31, 1 << 32, 1 << 40, u64::MAX, u64::MAX - 7][..]))
            .prop_map(|(a, w)| TextOp::Word(a, w)),
    ]
}

/// A fuzz input: a mutated seed document, or noise.
#[derive(Clone, Debug)]
enum Case<Op> {
    Mutated { seed: usize, ops: Vec<Op>, text: Vec<TextOp> },
    Bytes(Vec<u8>),
    Chars(Vec<char>),
}

fn case<Op: Clone + Debug + 'static>(
    seeds: usize,
    op: impl Strategy<Value = Op> + 'static,
    alphabet: &'static [char],
) -> BoxedStrategy<Case<Op>> {
    let op = op.boxed();
    let mutated = (
        0..seeds,
        prop_oneof![3 => proptest::collection::vec(op.clone(), 0..2), 2 => proptest::collection::vec(op, 2..7)],
        prop_oneof![3 => Just(vec![]), 1 => proptest::collection::vec(text_op(), 1..4)],
    )
        .prop_map(|(seed, ops, text)| Case::Mutated { seed, ops, text });
    prop_oneof![
        16 => mutated,
        1 => proptest::collection::vec(any::<u8>(), 0..400).prop_map(Case::Bytes),
        1 => proptest::collection::vec(select(alphabet), 0..300).prop_map(Case::Chars),
    ]
    .boxed()
}

const JSON_CHARS: &[char] = &[
    '{', '}', '[', ']', '"', ':', ',', ' ', '0', '1', '9', '.', 'e', '-', '+', 'a', 'n', 'u', 'l', 't', 'r', 's', 'f',
    '\\', '\n',
];

#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Index(usize),
}

/// Every node's path, in pre-order (maps in key order, as `write` visits them).
fn paths(v: &Value) -> Vec<Vec<Seg>> {
    fn go(v: &Value, at: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
        out.push(at.clone());
        match v {
            Value::Object(m) => {
                for (k, c) in m {
                    at.push(Seg::Key(k.clone()));
                    go(c, at, out);
                    at.pop();
                }
            }
            Value::Array(a) => {
                for (i, c) in a.iter().enumerate() {
                    at.push(Seg::Index(i));
                    go(c, at, out);
                    at.pop();
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    go(v, &mut Vec::new(), &mut out);
    out
}

fn node_mut<'a>(v: &'a mut Value, path: &[Seg]) -> Option<&'a mut Value> {
    let mut cur = v;
    for s in path {
        cur = match (s, cur) {
            (Seg::Key(k), Value::Object(m)) => m.get_mut(k)?,
            (Seg::Index(i), Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(cur)
}

fn node<'a>(v: &'a Value, path: &[Seg]) -> Option<&'a Value> {
    let mut cur = v;
    for s in path {
        cur = match (s, cur) {
            (Seg::Key(k), Value::Object(m)) => m.get(k)?,
            (Seg::Index(i), Value::Array(a)) => a.get(*i)?,
            _ => return None,
        };
    }
    Some(cur)
}

/// A raw token travels through the `Value` as a string with this prefix.
const RAW_MARK: &str = "\u{1}raw:";

fn leaf_value(l: &Leaf, old: &Value) -> Value {
    let num = |x: f64| {
        serde_json::Number::from_f64(x).map(Value::Number).unwrap_or_else(|| {
            raw(if x.is_nan() {
                "NaN"
            } else if x > 0.0 {
                "1e999"
            } else {
                "-1e999"
            })
        })
    };
    match l {
        Leaf::F(x) => num(*x),
        Leaf::Scale(k) => match old.as_f64() {
            Some(x) => num(x * k),
            None => num(*k),
        },
        Leaf::I(i) => Value::from(*i),
        Leaf::U(u) => Value::from(*u),
        Leaf::Raw(r) => raw(r),
        Leaf::Str(s) => Value::from(*s),
        Leaf::Bool(b) => Value::Bool(*b),
        Leaf::Null => Value::Null,
        Leaf::EmptyObj => Value::Object(Default::default()),
        Leaf::EmptyArr => Value::Array(vec![]),
    }
}

fn raw(token: &str) -> Value {
    Value::String(format!("{RAW_MARK}{token}"))
}

/// Applies the structural operations; returns the document and the nodes to write twice.
fn apply_json(doc: &Value, ops: &[JsonOp]) -> (Value, Vec<u64>) {
    let mut v = doc.clone();
    let mut dups = Vec::new();
    for op in ops {
        let ps = paths(&v);
        let pick = |s: u64| ps[(s % ps.len() as u64) as usize].clone();
        match op {
            JsonOp::Set(s, l) => {
                let p = pick(*s);
                if let Some(n) = node_mut(&mut v, &p) {
                    *n = leaf_value(l, n);
                }
            }
            JsonOp::Delete(s) => {
                let p = pick(*s);
                if let Some((last, parent)) = p.split_last() {
                    match (last, node_mut(&mut v, parent)) {
                        (Seg::Key(k), Some(Value::Object(m))) => {
                            m.remove(k);
                        }
                        (Seg::Index(i), Some(Value::Array(a))) if *i < a.len() => {
                            a.remove(*i);
                        }
                        _ => {}
                    }
                }
            }
            JsonOp::Duplicate(s, k) => {
                let p = pick(*s);
                let key = match &pick(*k).last() {
                    Some(Seg::Key(k)) => k.clone(),
                    _ => "copy".into(),
                };
                if let Some((last, parent)) = p.split_last() {
                    let copy = node(&v, &p).cloned();
                    match (last, node_mut(&mut v, parent), copy) {
                        (Seg::Key(_), Some(Value::Object(m)), Some(c)) => {
                            m.insert(key, c);
                        }
                        (Seg::Index(i), Some(Value::Array(a)), Some(c)) => a.insert(*i, c),
                        _ => {}
                    }
                }
            }
            JsonOp::AddKey(s, k) => {
                let p = pick(*s);
                if let Some(Value::Object(m)) = node_mut(&mut v, &p) {
                    m.insert((*k).into(), Value::from(1.0));
                }
            }
            JsonOp::Graft(a, b) => {
                let (pa, pb) = (pick(*a), pick(*b));
                if let Some(c) = node(&v, &pb).cloned() {
                    if let Some(n) = node_mut(&mut v, &pa) {
                        *n = c;
                    }
                }
            }
            JsonOp::DupKey(s) => dups.push(*s % ps.len() as u64),
            JsonOp::Wrap(s, arr) => {
                let p = pick(*s);
                if let Some(n) = node_mut(&mut v, &p) {
                    let inner = n.take();
                    *n = if *arr { Value::Array(vec![inner]) } else { serde_json::json!({ "value": inner }) };
                }
            }
        }
    }
    (v, dups)
}

/// Writes a document as JSON, raw tokens verbatim, the first member of each object in `dups`
/// twice.
fn write_json(v: &Value, dups: &[u64]) -> String {
    fn go(v: &Value, count: &mut u64, dups: &[u64], out: &mut String) {
        let me = *count;
        *count += 1;
        match v {
            Value::String(s) if s.starts_with(RAW_MARK) => out.push_str(&s[RAW_MARK.len()..]),
            Value::Object(m) => {
                out.push('{');
                let mut first = true;
                let twice = dups.contains(&me);
                for (i, (k, c)) in m.iter().enumerate() {
                    for _ in 0..if twice && i == 0 { 2 } else { 1 } {
                        if !first {
                            out.push(',');
                        }
                        first = false;
                        out.push_str(&serde_json::to_string(k).unwrap());
                        out.push(':');
                        let mut c0 = *count;
                        go(c, &mut c0, dups, out);
                    }
                    // Children are counted once, whether written once or twice.
                    let mut skip = 0u64;
                    count_nodes(c, &mut skip);
                    *count += skip;
                }
                out.push('}');
            }
            Value::Array(a) => {
                out.push('[');
                for (i, c) in a.iter().enumerate() {
                    if i > 0 {
                        out.push(',');
                    }
                    go(c, count, dups, out);
                }
                out.push(']');
            }
            other => out.push_str(&serde_json::to_string(other).unwrap()),
        }
    }
    fn count_nodes(v: &Value, n: &mut u64) {
        *n += 1;
        match v {
            Value::Object(m) => m.values().for_each(|c| count_nodes(c, n)),
            Value::Array(a) => a.iter().for_each(|c| count_nodes(c, n)),
            _ => {}
        }
    }
    let mut out = String::new();
    go(v, &mut 0, dups, &mut out);
    out
}

fn apply_text(mut b: Vec<u8>, ops: &[TextOp]) -> Vec<u8> {
    for op in ops {
        let n = b.len() as u64;
        let at = |s: u64| if n == 0 { 0 } else { (s % (n + 1)) as usize };
        match op {
            TextOp::Truncate(s) => b.truncate(at(*s)),
            TextOp::Flip(s, x) => {
                if n > 0 {
                    let i = (s % n) as usize;
                    b[i] ^= x;
                }
            }
            TextOp::Insert(s, g) => {
                let i = at(*s);
                b.splice(i..i, g.iter().copied());
            }
            TextOp::Delete(s, k) => {
                let i = at(*s);
                let j = (i + *k as usize).min(b.len());
                b.drain(i..j);
            }
            TextOp::Word(s, w) => {
                if n >= 8 {
                    let i = (s % (n - 7)) as usize;
                    b[i..i + 8].copy_from_slice(&w.to_le_bytes());
                }
            }
        }
    }
    b
}

fn render_json(seeds: &[Value], c: &Case<JsonOp>) -> Vec<u8> {
    match c {
        Case::Mutated { seed, ops, text } => {
            let (v, dups) = apply_json(&seeds[*seed], ops);
            apply_text(write_json(&v, &dups).into_bytes(), text)
        }
        Case::Bytes(b) => b.clone(),
        Case::Chars(c) => c.iter().collect::<String>().into_bytes(),
    }
}

fn load_json(files: &[PathBuf]) -> Vec<Value> {
    files
        .iter()
        .filter_map(|f| {
            let t = std::fs::read_to_string(f).unwrap();
            serde_json::from_str::<Value>(&t).ok().filter(|v| v.is_object())
        })
        .collect()
}

fn json_files(dir: &Path, keep: impl Fn(&str) -> bool) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.ends_with(".json") && keep(&n)
        })
        .collect();
    v.sort();
    v
}

// ----------------------------------------------------------------------------------------------
// Target: scenes.

fn scene_seeds() -> Vec<Value> {
    let ex = root().join("examples");
    let is_scene = |n: &str| !n.starts_with("fe2_") && !n.starts_with("fe_");
    let mut files = json_files(&ex, is_scene);
    files.extend(json_files(&ex.join("bad"), is_scene));
    files.extend(json_files(&root().join("tests/data/pin"), |n| n.ends_with("_scene.json")));
    load_json(&files)
}

fn check_scene(bytes: &[u8], dir: &Path) -> Result<(), TestCaseError> {
    let name = "fuzz-scene.json";
    let parsed = match std::str::from_utf8(bytes) {
        Ok(text) => Scene::parse(text, name),
        Err(_) => {
            let f = dir.join(name);
            std::fs::write(&f, bytes).unwrap();
            Scene::read(&f)
        }
    };
    match parsed {
        Ok(scene) => {
            accept("scene");
            let text = serde_json::to_string(&scene).unwrap();
            let again = Scene::parse(&text, name);
            prop_assert!(again.is_ok(), "a parsed scene does not re-parse: {:?}", again.err().map(|e| e.to_string()));
            prop_assert_eq!(again.unwrap(), scene.clone(), "a parsed scene re-parses to another value");
            let _ = (scene.recipe(), scene.path_spec());
            Ok(())
        }
        Err(e) => reader_error(&e, name),
    }
}

#[test]
fn scene() {
    let seeds = scene_seeds();
    assert!(seeds.len() > 50, "{} seed scenes", seeds.len());
    let dir = work_dir("scene");
    drive(
        "scene",
        2000,
        case(seeds.len(), json_op(), JSON_CHARS),
        |c| render_json(&seeds, c),
        "json",
        |b| check_scene(b, &dir),
    );
}

// ----------------------------------------------------------------------------------------------
// Target: packings.

/// Packings of 20 discs, periodic and in a wall box, prepared once.
fn packing_seeds() -> &'static Vec<Value> {
    static SEEDS: OnceLock<Vec<Value>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        [femxdem::dem::Boundary::Periodic, femxdem::dem::Boundary::Walls { mu: 0.2 }]
            .into_iter()
            .map(|b| {
                let mut r = femxdem::io::scene::loose_recipe(20, 7);
                r.boundary = b;
                let (sim, _) =
                    femxdem::dem::prepare::prepare(&r, &femxdem::progress::Silent).expect("preparing 20 discs");
                serde_json::to_value(femxdem::io::packing::to_file(&sim, 1.0, "fuzz seed")).unwrap()
            })
            .collect()
    })
}

/// A few steps of an accepted state, and its packing view: they must not panic.
fn exercise_state(mut sim: femxdem::dem::Simulation, steps: usize) -> Result<(), TestCaseError> {
    let _ = femxdem::io::packing::to_file(&sim, 1.0, "");
    let mut ws = femxdem::dem::Workspace::default();
    for _ in 0..steps {
        if let Err(e) = sim.step(&mut ws) {
            return run_error(&e);
        }
    }
    let _ = femxdem::dem::measure(&sim);
    Ok(())
}

fn check_packing(bytes: &[u8], c_structured: bool, dir: &Path) -> Result<(), TestCaseError> {
    let name = "fuzz-packing.json";
    let f = dir.join(name);
    // Structured cases go through `from_value` when the text is still JSON, the rest through
    // the file reader.
    let value = c_structured.then(|| serde_json::from_slice::<Value>(bytes).ok()).flatten();
    let read = match &value {
        Some(v) => femxdem::io::packing::from_value(v, name),
        None => {
            std::fs::write(&f, bytes).unwrap();
            femxdem::io::packing::read(&f)
        }
    };
    match read {
        Ok((sim, _)) => {
            accept("packing");
            exercise_state(sim, 30)
        }
        Err(e) => reader_error(&e, name),
    }
}

#[test]
fn packing() {
    let seeds = packing_seeds();
    let dir = work_dir("packing");
    drive(
        "packing",
        500,
        case(seeds.len(), json_op(), JSON_CHARS),
        |c| render_json(seeds, c),
        "json",
        |b| check_packing(b, b.first() == Some(&b'{'), &dir),
    );
}

// ----------------------------------------------------------------------------------------------
// Target: REV snapshots (`io::snapshot`, JSON and bincode).

fn snapshot_seeds() -> &'static Vec<Value> {
    static SEEDS: OnceLock<Vec<Value>> = OnceLock::new();
    SEEDS.get_or_init(|| packing_seeds().iter().map(|p| p["state"].clone()).collect())
}

fn check_snapshot(bytes: &[u8]) -> Result<(), TestCaseError> {
    use femxdem::io::snapshot;
    // JSON text through `from_json`; the same state, when it parses, as bincode through
    // `from_bytes`; anything else as bytes.
    let read = match std::str::from_utf8(bytes) {
        Ok(text) if text.starts_with('{') => {
            let r = snapshot::from_json(text);
            if let Ok(sim) = serde_json::from_str::<femxdem::dem::Simulation>(text) {
                let bin = bincode::serialize(&sim).unwrap();
                if let Err(e) = snapshot::from_bytes(&bin) {
                    reader_error(&e, "(snapshot)")?;
                }
            }
            r
        }
        _ => snapshot::from_bytes(bytes),
    };
    match read {
        Ok(sim) => {
            accept("snapshot");
            exercise_state(sim, 30)
        }
        Err(e) => reader_error(&e, "(snapshot)"),
    }
}

#[test]
fn snapshot() {
    let seeds = snapshot_seeds();
    drive("snapshot", 400, case(seeds.len(), json_op(), JSON_CHARS), |c| render_json(seeds, c), "json", check_snapshot);
}

// ----------------------------------------------------------------------------------------------
// Target: FE² problems.

fn problem_seeds() -> Vec<(Value, PathBuf)> {
    let ex = root().join("examples");
    let mut out = Vec::new();
    let mut add = |files: Vec<PathBuf>| {
        for f in files {
            if let Ok(v) = serde_json::from_str::<Value>(&std::fs::read_to_string(&f).unwrap()) {
                out.push((v, f.parent().unwrap().to_path_buf()));
            }
        }
    };
    add(json_files(&ex, |n| n.starts_with("fe2_") || n.starts_with("fe_")));
    add(json_files(&ex.join("bad"), |n| n.starts_with("fe2_")));
    add(json_files(&root().join("validation/problems"), |_| true));
    // A Gmsh problem, so that meshes are built from a file too.
    let gmsh = serde_json::json!({
        "mesh": { "gmsh": "meshes/plate_hole.msh" },
        "material": { "linear_elastic": { "young": 1.0, "poisson": 0.3 } },
        "dirichlet": [ { "on": "left", "ux": 0.0 }, { "on": "bottom", "uy": 0.0, "at": [0.0, 0.0] },
                       { "on": "right", "ux": 0.01 } ],
        "pressure": [ { "on": "hole", "value": 0.1, "follower": false } ],
        "steps": 2
    });
    out.push((gmsh, ex.clone()));
    out
}

fn check_problem(bytes: &[u8], dir: &Path) -> Result<(), TestCaseError> {
    use femxdem::io::problem::{MeshSpec, Problem};
    let name = "fuzz-problem.json";
    let Ok(text) = std::str::from_utf8(bytes) else { return Ok(()) };
    let p = match Problem::parse(text, name, dir) {
        Ok(p) => p,
        Err(e) => return reader_error(&e, name),
    };
    accept("problem");
    let again = Problem::parse(&serde_json::to_string(&p).unwrap(), name, dir);
    prop_assert!(again.is_ok(), "a parsed problem does not re-parse: {:?}", again.err().map(|e| e.to_string()));
    prop_assert_eq!(again.unwrap(), p.clone(), "a parsed problem re-parses to another value");
    // Meshes within the limits but large (up to 1e6 cells) are valid and slow: build the small.
    if let MeshSpec::Rectangle(r) = &p.mesh {
        if r.cells[0] * r.cells[1] > 2_000 {
            return Ok(());
        }
    }
    let mesh = match p.build_mesh() {
        Ok(m) => m,
        Err(e) => return run_error(&p.relabel(e)),
    };
    match femxdem::fem::Solver::new(mesh, p.loads(), p.quadrature_degree) {
        Ok(s) => {
            let _ = (s.gauss_points().len(), p.stepping());
            Ok(())
        }
        Err(e) => {
            prop_assert_eq!(e.exit_code(), 2, "a problem that parses but cannot build its solver: {}", e);
            run_error(&p.relabel(e))
        }
    }
}

#[test]
fn problem() {
    let seeds = problem_seeds();
    let values: Vec<Value> = seeds.iter().map(|(v, _)| v.clone()).collect();
    let dirs: Vec<PathBuf> = seeds.iter().map(|(_, d)| d.clone()).collect();
    let ex = root().join("examples");
    drive(
        "problem",
        1500,
        case(values.len(), json_op(), JSON_CHARS),
        |c| {
            // The seed's folder rides in front of the text (paths in the problem resolve there).
            let d = match c {
                Case::Mutated { seed, .. } => dirs[*seed].clone(),
                _ => ex.clone(),
            };
            let mut b = d.display().to_string().into_bytes();
            b.push(0);
            b.extend(render_json(&values, c));
            b
        },
        "txt",
        |b| {
            let z = b.iter().position(|&x| x == 0).unwrap();
            let dir = PathBuf::from(String::from_utf8_lossy(&b[..z]).into_owned());
            check_problem(&b[z + 1..], &dir)
        },
    );
}

// ----------------------------------------------------------------------------------------------
// Target: Gmsh meshes.

#[derive(Clone, Debug)]
enum MshOp {
    /// Replace a whitespace-separated token with another.
    Token(u64, &'static str),
    /// A number token scaled or shifted.
    Number(u64, i64),
    DeleteLine(u64),
    DuplicateLine(u64),
    SwapLines(u64, u64),
    InsertLine(u64, &'static str),
}

const MSH_TOKENS: &[&str] = &[
    "0",
    "1",
    "2",
    "3",
    "-1",
    "-2",
    "4",
    "8",
    "9",
    "10",
    "15",
    "16",
    "692",
    "99999",
    "2147483647",
    "2147483648",
    "-2147483649",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "18446744073709551616",
    "nan",
    "inf",
    "-inf",
    "1e308",
    "1e-320",
    "0.5",
    "-0.5",
    "x",
    "",
    "\"\"",
    "$Nodes",
    "$EndNodes",
    "$Elements",
    "$EndElements",
    "$Entities",
    "$EndEntities",
    "$PhysicalNames",
    "$EndPhysicalNames",
    "$MeshFormat",
    "$EndMeshFormat",
    "4.1 1 8",
    "2.2 0 8",
];

const MSH_LINES: &[&str] = &[
    "",
    "$Nodes",
    "$EndNodes",
    "$Elements",
    "$EndElements",
    "$PhysicalNames",
    "$EndPhysicalNames",
    "1 1 \"x\"",
    "2 1 2 3",
    "0 0 0",
    "1 2 3 4 5 6 7 8 9 10",
    "$Comment",
    "$EndComment",
];

fn msh_op() -> impl Strategy<Value = MshOp> {
    prop_oneof![
        6 => (any::<u64>(), select(MSH_TOKENS)).prop_map(|(a, t)| MshOp::Token(a, t)),
        4 => (any::<u64>(), -3i64..4).prop_map(|(a, d)| MshOp::Number(a, d)),
        2 => any::<u64>().prop_map(MshOp::DeleteLine),
        2 => any::<u64>().prop_map(MshOp::DuplicateLine),
        1 => (any::<u64>(), any::<u64>()).prop_map(|(a, b)| MshOp::SwapLines(a, b)),
        1 => (any::<u64>(), select(MSH_LINES)).prop_map(|(a, l)| MshOp::InsertLine(a, l)),
    ]
}

/// Mutations land mostly in the sections before `$Nodes`'s data and in the elements' headers:
/// a selector picks a line from the first 60 lines half of the time.
fn line_index(s: u64, n: usize) -> usize {
    if n == 0 {
        0
    } else if s & 1 == 0 {
        ((s >> 1) % n.min(60) as u64) as usize
    } else {
        ((s >> 1) % n as u64) as usize
    }
}

fn apply_msh(text: &str, ops: &[MshOp]) -> Vec<u8> {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for op in ops {
        let n = lines.len();
        match op {
            MshOp::Token(s, _) | MshOp::Number(s, _) if n > 0 => {
                let i = line_index(*s, n);
                let mut toks: Vec<String> = lines[i].split(' ').map(str::to_string).collect();
                let k = ((*s >> 20) % toks.len() as u64) as usize;
                match op {
                    MshOp::Token(_, t) => toks[k] = (*t).into(),
                    MshOp::Number(_, d) => {
                        if let Ok(v) = toks[k].parse::<i64>() {
                            toks[k] = (v.wrapping_add(*d)).to_string();
                        } else if let Ok(v) = toks[k].parse::<f64>() {
                            toks[k] = (v * (*d as f64)).to_string();
                        }
                    }
                    _ => {}
                }
                lines[i] = toks.join(" ");
            }
            MshOp::DeleteLine(s) if n > 0 => {
                lines.remove(line_index(*s, n));
            }
            MshOp::DuplicateLine(s) if n > 0 => {
                let i = line_index(*s, n);
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            MshOp::SwapLines(a, b) if n > 0 => lines.swap(line_index(*a, n), line_index(*b, n)),
            MshOp::InsertLine(s, l) => lines.insert(line_index(*s, n + 1).min(n), (*l).into()),
            _ => {}
        }
    }
    let mut out = lines.join("\n");
    out.push('\n');
    out.into_bytes()
}

fn msh_seeds() -> Vec<String> {
    let plate = std::fs::read_to_string(root().join("examples/meshes/plate_hole.msh")).unwrap();
    // A two-triangle square and a one-Q4 square, both small enough that mutations reach
    // every section.
    let tri =
        "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$PhysicalNames\n2\n1 1 \"bottom\"\n2 2 \"sq\"\n$EndPhysicalNames\n\
$Entities\n0 1 1 0\n1 0 0 0 1 0 0 1 1 0\n1 0 0 0 1 1 0 1 2 0\n$EndEntities\n\
$Nodes\n2 4 1 4\n1 1 0 2\n1\n2\n0 0 0\n1 0 0\n2 1 0 2\n3\n4\n1 1 0\n0 1 0\n$EndNodes\n\
$Elements\n2 3 1 3\n1 1 1 1\n1 1 2\n2 1 2 2\n2 1 2 3\n3 1 3 4\n$EndElements\n";
    let q4 = "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 4 1 4\n2 1 0 4\n1\n2\n3\n4\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n$EndNodes\n\
$Elements\n1 1 1 1\n2 1 3 1\n1 1 2 3 4\n$EndElements\n";
    vec![plate, tri.into(), q4.into()]
}

fn check_gmsh(bytes: &[u8], dir: &Path) -> Result<(), TestCaseError> {
    let f = dir.join("fuzz-mesh.msh");
    std::fs::write(&f, bytes).unwrap();
    let name = f.display().to_string();
    match femxdem::io::gmsh::read(&f) {
        Ok(mesh) => {
            accept("gmsh");
            let n = mesh.n_nodes();
            for e in 0..mesh.n_cells() {
                prop_assert!(mesh.cell(e).iter().all(|&a| a < n), "cell {} refers to a node beyond {}", e, n);
            }
            match femxdem::fem::Space::new(&mesh, None) {
                Ok(s) => {
                    prop_assert!(s.points().iter().flatten().all(|x| x.is_finite()), "a Gauss point is not finite");
                }
                Err(e) => run_error(&e)?,
            }
            Ok(())
        }
        Err(e) => reader_error(&e, &name),
    }
}

#[test]
fn gmsh() {
    let seeds = msh_seeds();
    let dir = work_dir("gmsh");
    let chars: &'static [char] = &['$', 'N', 'o', 'd', 'e', 's', 'E', '4', '.', '1', '0', ' ', '\n', '-', '2', 'x'];
    drive(
        "gmsh",
        500,
        case(seeds.len(), msh_op(), chars),
        |c| match c {
            Case::Mutated { seed, ops, text } => apply_text(apply_msh(&seeds[*seed], ops), text),
            Case::Bytes(b) => b.clone(),
            Case::Chars(c) => c.iter().collect::<String>().into_bytes(),
        },
        "msh",
        |b| check_gmsh(b, &dir),
    );
}

// ----------------------------------------------------------------------------------------------
// Target: `femxdem rev` checkpoints.

struct RevFixture {
    scene: Scene,
    checkpoint: Value,
    path_csv: Vec<u8>,
}

/// A 20-disc run of a short path with a contact-stiffness tangent every other row, stopped
/// after three rows with its checkpoint.
fn rev_fixture() -> &'static RevFixture {
    static FX: OnceLock<RevFixture> = OnceLock::new();
    FX.get_or_init(|| {
        let text = r#"{"sample": {"n": 20, "seed": 3},
            "preparation": {"equilibrium": {"unbalanced": 1e-2, "stress": 1e-2}},
            "loading": {"alpha_end": 0.05, "output_every": 0.01, "inertial_number": 1e-2},
            "tangent": {"every": 2, "kind": "contact_stiffness"}}"#;
        let scene = Scene::parse(text, "fuzz-rev-scene.json").unwrap();
        let dir = work_dir("rev-fixture");
        let opts = femxdem::app::run::RunOptions { resume: false, checkpoint_seconds: 0.0, max_rows: Some(3) };
        let r = femxdem::app::run::run_scene(&scene, &dir, opts, &femxdem::progress::Silent);
        assert!(matches!(r, Err(Error::Stopped(_))), "{:?}", r.err());
        let checkpoint = serde_json::from_slice(&std::fs::read(dir.join("checkpoint.json")).unwrap()).unwrap();
        let path_csv = std::fs::read(dir.join("path.csv.part")).unwrap();
        RevFixture { scene, checkpoint, path_csv }
    })
}

fn fresh(dir: &Path) {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
}

/// A mutated checkpoint that still reads as one, with a valid content hash (so that the checks
/// behind the hash are exercised); text that does not is written as it is.
fn resealed(bytes: &[u8]) -> Vec<u8> {
    match serde_json::from_slice::<femxdem::io::checkpoint::RevCheckpoint>(bytes) {
        Ok(mut ck) => {
            ck.seal().unwrap();
            serde_json::to_vec(&ck).unwrap()
        }
        Err(_) => bytes.to_vec(),
    }
}

fn check_rev_checkpoint(bytes: &[u8], fx: &RevFixture, dir: &Path) -> Result<(), TestCaseError> {
    fresh(dir);
    std::fs::write(dir.join("path.csv.part"), &fx.path_csv).unwrap();
    std::fs::write(dir.join("checkpoint.json"), resealed(bytes)).unwrap();
    let ck = match femxdem::io::checkpoint::read(dir, &fx.scene) {
        Ok(Some(ck)) => ck,
        Ok(None) => return Err(TestCaseError::fail("the checkpoint was not found")),
        Err(e) => return reader_error(&e, "checkpoint.json"),
    };
    accept("rev_checkpoint");
    // What reads must resume: one more row.
    let opts = femxdem::app::run::RunOptions {
        resume: true,
        checkpoint_seconds: 1e9,
        max_rows: Some(ck.rows.saturating_add(1)),
    };
    drop(ck);
    match femxdem::app::run::run_scene(&fx.scene, dir, opts, &femxdem::progress::Silent) {
        Ok(_) | Err(Error::Stopped(_)) => Ok(()),
        Err(e) => run_error(&e),
    }
}

#[test]
fn rev_checkpoint() {
    let fx = rev_fixture();
    let seeds = vec![fx.checkpoint.clone()];
    let dir = work_dir("rev_checkpoint");
    drive(
        "rev_checkpoint",
        300,
        case(1, json_op(), JSON_CHARS),
        |c| render_json(&seeds, c),
        "json",
        |b| check_rev_checkpoint(b, fx, &dir),
    );
}

// ----------------------------------------------------------------------------------------------
// Target: FE² checkpoints.

/// The layout of `app::fe2`'s private checkpoint (bincode is positional: the same fields in
/// the same order give the same bytes; the fixture checks that it round-trips).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
struct Fe2Checkpoint {
    format: String,
    problem: String,
    state: femxdem::fem::State,
    reaction_rows: usize,
    gauss_rows: usize,
    newton_iterations: Vec<usize>,
    cutbacks: Vec<usize>,
    first_loss: Option<femxdem::app::fe2::FirstLoss>,
    adaptive: Vec<femxdem::app::fe2::StepAdaptive>,
    particle_steps_from: usize,
    in_step: Option<femxdem::fe2::run::PartialStep>,
}

struct Fe2Fixture {
    problem: femxdem::io::problem::Problem,
    checkpoint: Fe2Checkpoint,
    reaction: Vec<u8>,
    gauss: Vec<u8>,
}

/// A neo-Hookean square on 2 × 2 Q4 elements, three steps, stopped after the first.
fn fe2_fixture() -> &'static Fe2Fixture {
    static FX: OnceLock<Fe2Fixture> = OnceLock::new();
    FX.get_or_init(|| {
        let text = r#"{"mesh": {"rectangle": {"size": [1.0, 1.0], "cells": [2, 2], "element": "q4"}},
            "material": {"neo_hookean": {"mu": 1.0, "lambda": 2.0}},
            "dirichlet": [{"on": "bottom", "ux": 0.0, "uy": 0.0}, {"on": "top", "ux": 0.0, "uy": -0.1}],
            "pressure": [{"on": "left", "value": 0.05, "follower": true}],
            "steps": 3, "output_every": 0}"#;
        let dir = work_dir("fe2-fixture");
        let problem = femxdem::io::problem::Problem::parse(text, "fuzz-fe2.json", &dir).unwrap();
        let opts = femxdem::app::fe2::Fe2Options { resume: false, max_steps: Some(1), ..Default::default() };
        let r = femxdem::app::fe2::run_problem(&problem, &dir, opts, &femxdem::progress::Silent);
        assert!(matches!(r, Err(Error::Stopped(_))), "{:?}", r.err());
        let sealed = std::fs::read(dir.join("checkpoint.bin")).unwrap();
        let bytes = femxdem::io::seal::open(&sealed, femxdem::app::fe2::CHECKPOINT_FORMAT, "checkpoint.bin").unwrap();
        let checkpoint: Fe2Checkpoint = bincode::deserialize(bytes).expect("the FE² checkpoint's layout changed");
        assert_eq!(bincode::serialize(&checkpoint).unwrap(), bytes, "the FE² checkpoint's layout changed");
        Fe2Fixture {
            problem,
            checkpoint,
            reaction: std::fs::read(dir.join("reaction.csv.part")).unwrap(),
            gauss: std::fs::read(dir.join("gauss.csv.part")).unwrap(),
        }
    })
}

#[derive(Clone, Debug)]
enum CkOp {
    U(u64, f64),
    F(u64, f64),
    P(u64, f64),
    Lambda(f64),
    Dlambda(f64),
    Step(u64),
    Steps(u64),
    /// Shorten one of the vectors u, f, p, batch, newton_iterations, cutbacks.
    Shorten(u8, u64),
    /// Lengthen one of them by copies of its last entry.
    Lengthen(u8, u8),
    Rows(bool, u64),
    Format(&'static str),
    Problem(TextOp),
    Batch(Vec<u8>),
    FirstLoss(f64, u64),
    /// A checkpoint inside the next step: which parts of its Newton iterate are off (bits of the
    /// first), a value and a count to put there.
    InStep(u8, f64, u64),
}

fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => select(SPECIAL),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        2 => any::<f64>(),
    ]
}

fn any_count() -> impl Strategy<Value = u64> {
    prop_oneof![4 => 0u64..8, 1 => select(&[u32::MAX as u64, 1 << 40, u64::MAX / 2, u64::MAX][..])]
}

fn ck_op() -> impl Strategy<Value = CkOp> {
    prop_oneof![
        3 => (any::<u64>(), any_f64()).prop_map(|(s, v)| CkOp::U(s, v)),
        2 => (any::<u64>(), any_f64()).prop_map(|(s, v)| CkOp::F(s, v)),
        1 => (any::<u64>(), any_f64()).prop_map(|(s, v)| CkOp::P(s, v)),
        2 => any_f64().prop_map(CkOp::Lambda),
        2 => any_f64().prop_map(CkOp::Dlambda),
        2 => any_count().prop_map(CkOp::Step),
        2 => any_count().prop_map(CkOp::Steps),
        2 => (0u8..6, any::<u64>()).prop_map(|(w, n)| CkOp::Shorten(w, n)),
        1 => (0u8..6, 1u8..4).prop_map(|(w, n)| CkOp::Lengthen(w, n)),
        2 => (any::<bool>(), any_count()).prop_map(|(b, n)| CkOp::Rows(b, n)),
        1 => select(&["", "femxdem-fe2-checkpoint-0", "femxdem-checkpoint-1"][..]).prop_map(CkOp::Format),
        1 => text_op().prop_map(CkOp::Problem),
        1 => proptest::collection::vec(any::<u8>(), 0..16).prop_map(CkOp::Batch),
        1 => (any_f64(), any_count()).prop_map(|(v, p)| CkOp::FirstLoss(v, p)),
        2 => (any::<u8>(), any_f64(), any_count()).prop_map(|(w, v, n)| CkOp::InStep(w, v, n)),
    ]
}

/// A checkpoint inside the step after `st`'s: its Newton iterate at `st`'s u after `n` iterations
/// (`n` mod 40, at least 1), with the parts `which` names set to `v` or `n` instead.
fn in_step(st: &femxdem::fem::State, which: u8, v: f64, n: u64) -> femxdem::fe2::run::PartialStep {
    use femxdem::fem::{Criterion, InStep, NewtonReport, SavedIterate};
    let bit = |b: u8| which & (1 << b) != 0;
    let k = (n % 40).max(1) as usize;
    let lambda = if bit(0) { v } else { st.lambda + st.dlambda };
    let mut u = st.u.clone();
    if bit(1) {
        u.pop();
    }
    if bit(2) && !u.is_empty() {
        u[n as usize % st.u.len()] = v;
    }
    let report = NewtonReport {
        lambda,
        iterations: if bit(3) { n as usize } else { k },
        residuals: vec![if bit(4) { v } else { 1.0 }; k + 1],
        increments: vec![1e-3; k],
        criterion: Criterion::Residual,
        tangents: k,
    };
    let iterate = SavedIterate {
        lambda,
        u,
        omega: if bit(5) { v } else { 1.0 },
        prev_du: if bit(6) { vec![v; 3] } else { Vec::new() },
        report,
    };
    let n = n as usize;
    let solver = InStep {
        cutbacks: if bit(7) { n } else { 0 },
        attempts: if bit(7) { n } else { 0 },
        fallback: None,
        fallback_iterations: if bit(7) { n } else { 0 },
        iterate: Some(iterate),
    };
    femxdem::fe2::run::PartialStep { solver, newton_iterations: n, ..Default::default() }
}

fn apply_ck(ck: &Fe2Checkpoint, ops: &[CkOp]) -> Fe2Checkpoint {
    let mut c = ck.clone();
    fn set<T>(v: &mut [T], s: u64, f: impl FnOnce(&mut T)) {
        if !v.is_empty() {
            let n = v.len() as u64;
            f(&mut v[(s % n) as usize]);
        }
    }
    fn shorten<T>(v: &mut Vec<T>, s: u64) {
        let n = v.len() as u64;
        v.truncate((s % (n + 1)) as usize);
    }
    fn lengthen<T: Clone + Default>(v: &mut Vec<T>, k: u8) {
        let last = v.last().cloned().unwrap_or_default();
        v.extend(std::iter::repeat_n(last, k as usize));
    }
    for op in ops {
        let st = &mut c.state;
        match op {
            CkOp::U(s, v) => set(&mut st.u, *s, |x| *x = *v),
            CkOp::F(s, v) => set(&mut st.f, *s, |x| x[(*s >> 32) as usize % 4] = *v),
            CkOp::P(s, v) => set(&mut st.p, *s, |x| x[(*s >> 32) as usize % 4] = *v),
            CkOp::Lambda(v) => st.lambda = *v,
            CkOp::Dlambda(v) => st.dlambda = *v,
            CkOp::Step(v) => st.step = *v as usize,
            CkOp::Steps(v) => st.steps = *v as usize,
            CkOp::Shorten(w, s) => match w {
                0 => shorten(&mut st.u, *s),
                1 => shorten(&mut st.f, *s),
                2 => shorten(&mut st.p, *s),
                3 => shorten(&mut st.batch, *s),
                4 => shorten(&mut c.newton_iterations, *s),
                _ => shorten(&mut c.cutbacks, *s),
            },
            CkOp::Lengthen(w, k) => match w {
                0 => lengthen(&mut st.u, *k),
                1 => lengthen(&mut st.f, *k),
                2 => lengthen(&mut st.p, *k),
                3 => lengthen(&mut st.batch, *k),
                4 => lengthen(&mut c.newton_iterations, *k),
                _ => lengthen(&mut c.cutbacks, *k),
            },
            CkOp::Rows(r, v) => *(if *r { &mut c.reaction_rows } else { &mut c.gauss_rows }) = *v as usize,
            CkOp::Format(f) => c.format = (*f).into(),
            CkOp::Problem(t) => {
                c.problem =
                    String::from_utf8_lossy(&apply_text(c.problem.clone().into_bytes(), std::slice::from_ref(t))).into()
            }
            CkOp::Batch(b) => st.batch = b.clone(),
            CkOp::FirstLoss(v, p) => {
                c.first_loss = Some(femxdem::app::fe2::FirstLoss {
                    step: *p as usize,
                    load: *v,
                    point: *p as usize,
                    x: *v,
                    y: 0.0,
                    detq_min: *v,
                    theta_crit: 0.0,
                })
            }
            CkOp::InStep(w, v, n) => c.in_step = Some(in_step(st, *w, *v, *n)),
        }
    }
    c
}

fn check_fe2_checkpoint(bytes: &[u8], fx: &Fe2Fixture, dir: &Path) -> Result<(), TestCaseError> {
    fresh(dir);
    std::fs::write(dir.join("reaction.csv.part"), &fx.reaction).unwrap();
    std::fs::write(dir.join("gauss.csv.part"), &fx.gauss).unwrap();
    std::fs::write(dir.join("checkpoint.bin"), bytes).unwrap();
    let opts = femxdem::app::fe2::Fe2Options { resume: true, max_steps: Some(2), ..Default::default() };
    match femxdem::app::fe2::run_problem(&fx.problem, dir, opts, &femxdem::progress::Silent) {
        Ok(_) | Err(Error::Stopped(_)) => {
            accept("fe2_checkpoint");
            Ok(())
        }
        Err(e) => run_error(&e),
    }
}

#[test]
fn fe2_checkpoint() {
    let fx = fe2_fixture();
    let dir = work_dir("fe2_checkpoint");
    let chars: &'static [char] = &['\0', '\u{1}', '\u{ff}', 'a', '{'];
    drive(
        "fe2_checkpoint",
        500,
        case(1, ck_op(), chars),
        |c| match c {
            // Field mutations are sealed with a valid content hash (so that the checks behind
            // the hash are exercised); byte mutations after the seal test the hash itself.
            Case::Mutated { ops, text, .. } => apply_text(
                femxdem::app::fe2::seal_checkpoint(&bincode::serialize(&apply_ck(&fx.checkpoint, ops)).unwrap()),
                text,
            ),
            Case::Bytes(b) => b.clone(),
            Case::Chars(c) => c.iter().collect::<String>().into_bytes(),
        },
        "bin",
        |b| check_fe2_checkpoint(b, fx, &dir),
    );
}

// ----------------------------------------------------------------------------------------------
// Target: the saved states of a batch of REV material points.

struct BatchFixture {
    spec: femxdem::io::problem::RevSpec,
    saved: Vec<u8>,
}

/// Two REV points (the 20-disc periodic packing), one evaluated and committed, so that the
/// saved state has a tangent and a last increment.
fn batch_fixture() -> &'static BatchFixture {
    static FX: OnceLock<BatchFixture> = OnceLock::new();
    FX.get_or_init(|| {
        use femxdem::material::MaterialBatch;
        let spec: femxdem::io::problem::RevSpec = serde_json::from_value(serde_json::json!({
            "packing": packing_seeds()[0].clone(),
            "sample": {"n": 20},
            "tangent": {"kind": "contact_stiffness"},
            "equilibrium": {"unbalanced": 1e-2, "stress": 1e-2, "check_every": 50, "max_steps": 20000}
        }))
        .unwrap();
        let mut batch = rev_batch(&spec);
        let f = [femxdem::math::Mat2::identity(), femxdem::math::Mat2::new(1.0005, 0.0, 0.0, 0.9995)];
        let (mut p, mut b) = (vec![femxdem::math::Mat2::zeros(); 2], vec![[0.0; 16]; 2]);
        batch.evaluate(None, &f, femxdem::material::Want::StressAndTangent, &mut p, &mut b).unwrap();
        batch.commit().unwrap();
        BatchFixture { saved: batch.save().unwrap(), spec }
    })
}

fn rev_batch(spec: &femxdem::io::problem::RevSpec) -> femxdem::material::Batch<femxdem::rev::material::RevMaterial> {
    let x = [[0.0, 0.0], [1.0, 0.0]];
    femxdem::app::fe2::rev_batch(spec, &[0, 1], &x, None, &femxdem::progress::Silent).unwrap()
}

fn check_batch_state(bytes: &[u8], fx: &BatchFixture) -> Result<(), TestCaseError> {
    use femxdem::material::MaterialBatch;
    let mut batch = rev_batch(&fx.spec);
    if let Err(e) = batch.restore(bytes) {
        let msg = e.to_string();
        prop_assert!(!msg.trim().is_empty());
        prop_assert_eq!(e.exit_code(), 2, "a state that does not restore is an input error: {}", msg);
        return Ok(());
    }
    accept("rev_batch_state");
    // What restores answers: det Q, then a small increment from each committed F (as an FE²
    // Newton step asks; a trial F far from a corrupted committed one would need as many DEM
    // steps as that distance takes at the inertial number, up to the 1e12 that `drive` allows).
    let _ = batch.det_q();
    let f: Vec<femxdem::math::Mat2> =
        batch.points().iter().map(|m| m.f() + femxdem::math::Mat2::new(0.001, 0.0, 0.0005, -0.001)).collect();
    let (mut p, mut b) = (vec![femxdem::math::Mat2::zeros(); 2], vec![[0.0; 16]; 2]);
    match batch.evaluate(None, &f, femxdem::material::Want::StressAndTangent, &mut p, &mut b) {
        Ok(()) => Ok(()),
        Err(e) => run_error(&e),
    }
}

#[test]
fn rev_batch_state() {
    let fx = batch_fixture();
    let chars: &'static [char] = &['\0', '\u{1}', 'a'];
    let byte_ops = prop_oneof![3 => text_op(), 1 => Just(TextOp::Truncate(u64::MAX))];
    drive(
        "rev_batch_state",
        400,
        case(1, byte_ops, chars),
        |c| match c {
            Case::Mutated { ops, text, .. } => apply_text(apply_text(fx.saved.clone(), ops), text),
            Case::Bytes(b) => b.clone(),
            Case::Chars(c) => c.iter().collect::<String>().into_bytes(),
        },
        "bin",
        |b| check_batch_state(b, fx),
    );
}

// ----------------------------------------------------------------------------------------------
// Regressions: the crash inputs that fuzzing found, kept in examples/bad/.

fn bad_fuzz(name: &str) -> PathBuf {
    root().join("examples/bad/fuzz").join(name)
}

fn assert_input_error(e: &Error, field: &str) {
    let msg = e.to_string();
    assert_eq!(e.exit_code(), 2, "{msg}");
    assert!(msg.contains(field), "the message does not name `{field}`: {msg}");
}

/// A disc–wall contact naming a disc beyond the last (it panicked in `measure`).
#[test]
fn regression_packing_wall_contact_beyond_discs() {
    let f = bad_fuzz("packing_wall_contact_beyond_discs.json");
    let e = femxdem::io::packing::read(&f).unwrap_err();
    assert_input_error(&e, "state.nlist.walls[0]");
    let v: Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
    assert_input_error(&femxdem::io::packing::from_value(&v, "inline").unwrap_err(), "state.nlist.walls[0]");
}

/// A `femxdem rev` checkpoint with a per-disc column shorter than the others (it panicked in
/// the Gear predictor on resume).
#[test]
fn regression_rev_checkpoint_short_column() {
    let fx = rev_fixture();
    let dir = work_dir("regression-rev-short");
    fresh(&dir);
    std::fs::copy(bad_fuzz("rev_checkpoint_short_column.json"), dir.join("checkpoint.json")).unwrap();
    let e = femxdem::io::checkpoint::read(&dir, &fx.scene).err().expect("refused");
    assert_input_error(&e, "state.particles.s2");
}

/// A `femxdem rev` checkpoint whose cursor outputs every 0 steps (it divided by zero on
/// resume): the cursor must be the schedule of the scene's path on the checkpoint's state.
#[test]
fn regression_rev_checkpoint_zero_output_every() {
    let fx = rev_fixture();
    let dir = work_dir("regression-rev-every");
    fresh(&dir);
    std::fs::copy(bad_fuzz("rev_checkpoint_zero_output_every.json"), dir.join("checkpoint.json")).unwrap();
    let e = femxdem::io::checkpoint::read(&dir, &fx.scene).err().expect("refused");
    assert_input_error(&e, "cursor");
}

/// A checkpoint claiming 2^60 rows of its table (a capacity overflow when resuming the
/// table): refused as a table shorter than the checkpoint says, `femxdem rev` and `fe2` alike.
#[test]
fn regression_checkpoint_huge_rows() {
    let fx = rev_fixture();
    let dir = work_dir("regression-rev-rows");
    fresh(&dir);
    std::fs::write(dir.join("path.csv.part"), &fx.path_csv).unwrap();
    std::fs::copy(bad_fuzz("rev_checkpoint_huge_rows.json"), dir.join("checkpoint.json")).unwrap();
    let opts = femxdem::app::run::RunOptions { resume: true, checkpoint_seconds: 1e9, max_rows: None };
    let e = femxdem::app::run::run_scene(&fx.scene, &dir, opts, &femxdem::progress::Silent).unwrap_err();
    assert!(e.to_string().contains("complete rows"), "{e}");
    let fx = fe2_fixture();
    let dir = work_dir("regression-fe2-rows");
    fresh(&dir);
    std::fs::write(dir.join("reaction.csv.part"), &fx.reaction).unwrap();
    std::fs::write(dir.join("gauss.csv.part"), &fx.gauss).unwrap();
    std::fs::copy(bad_fuzz("fe2_checkpoint_huge_rows.bin"), dir.join("checkpoint.bin")).unwrap();
    let opts = femxdem::app::fe2::Fe2Options { resume: true, max_steps: None, ..Default::default() };
    let e = femxdem::app::fe2::run_problem(&fx.problem, &dir, opts, &femxdem::progress::Silent).unwrap_err();
    assert!(e.to_string().contains("complete rows"), "{e}");
}

/// A saved REV material point with a contact naming a disc beyond the last (it panicked in
/// the contact forces of the next evaluation).
#[test]
fn regression_rev_batch_state_pair_beyond_discs() {
    use femxdem::material::MaterialBatch;
    let fx = batch_fixture();
    let mut batch = rev_batch(&fx.spec);
    let e = batch.restore(&std::fs::read(bad_fuzz("rev_batch_state_pair_beyond_discs.bin")).unwrap()).unwrap_err();
    assert_input_error(&e, "state.nlist.pairs");
}

/// A saved REV point whose cell was stretched 65536 times (F22 = 65536, a flipped byte): a
/// valid state, restored; a trial F far from it would take ~1e10 DEM steps (the fuzz target
/// asked for one and hung), while the small increment an FE² step asks for answers at once.
#[test]
fn regression_rev_batch_state_stretched_cell() {
    use femxdem::material::MaterialBatch;
    let fx = batch_fixture();
    let bytes = std::fs::read(bad_fuzz("rev_batch_state_stretched_cell.bin")).unwrap();
    let mut batch = rev_batch(&fx.spec);
    batch.restore(&bytes).unwrap();
    assert_eq!(batch.points()[0].f()[(1, 1)], 65536.0);
    let t = Instant::now();
    check_batch_state(&bytes, fx).unwrap();
    assert!(t.elapsed().as_secs_f64() < 30.0);
}

/// How the files of `examples/bad/fuzz` were made from the fixtures (the shrunk fuzz inputs,
/// reduced to the one change that matters); rerun it when a saved layout changes.
#[test]
#[ignore]
fn make_regression_files() {
    let bad = root().join("examples/bad/fuzz");
    std::fs::create_dir_all(&bad).unwrap();
    // A wall-box packing whose first disc–wall contact names disc 20 of 20.
    let mut p = packing_seeds()[1].clone();
    p["state"]["nlist"]["walls"][0]["i"] = Value::from(20);
    std::fs::write(bad.join("packing_wall_contact_beyond_discs.json"), serde_json::to_string(&p).unwrap()).unwrap();
    // A rev checkpoint whose Gear accelerations are missing.
    let fx = rev_fixture();
    let mut c = fx.checkpoint.clone();
    c["state"]["particles"]["s2"] = Value::Array(vec![]);
    std::fs::write(bad.join("rev_checkpoint_short_column.json"), resealed(c.to_string().as_bytes())).unwrap();
    // A rev checkpoint whose cursor outputs every 0 steps.
    let mut c = fx.checkpoint.clone();
    c["cursor"]["every"] = Value::from(0);
    std::fs::write(bad.join("rev_checkpoint_zero_output_every.json"), resealed(c.to_string().as_bytes())).unwrap();
    // A rev checkpoint that claims 2^60 rows of path.csv.
    let mut c = fx.checkpoint.clone();
    c["rows"] = Value::from(1u64 << 60);
    std::fs::write(bad.join("rev_checkpoint_huge_rows.json"), resealed(c.to_string().as_bytes())).unwrap();
    // An FE² checkpoint that claims 2^60 rows of reaction.csv.
    let f = fe2_fixture();
    let mut k = f.checkpoint.clone();
    k.reaction_rows = 1 << 60;
    let sealed = femxdem::app::fe2::seal_checkpoint(&bincode::serialize(&k).unwrap());
    std::fs::write(bad.join("fe2_checkpoint_huge_rows.bin"), sealed).unwrap();
    // A saved REV batch whose point 0 has a contact naming disc 20 of 20: the first byte
    // that, set to 20, makes the restore refuse a pair (what the fuzzer's flipped byte did in
    // the batch layout of its day).
    use femxdem::material::MaterialBatch;
    let b = batch_fixture();
    let bytes = (0..b.saved.len())
        .map(|k| {
            let mut v = b.saved.clone();
            v[k] = 20;
            v
        })
        .find(|v| rev_batch(&b.spec).restore(v).is_err_and(|e| e.to_string().contains("state.nlist.pairs")))
        .expect("a byte that names a disc beyond the last");
    std::fs::write(bad.join("rev_batch_state_pair_beyond_discs.bin"), bytes).unwrap();
    // The fuzzer's hang input: point 0's committed F22 set to 65536 (its flipped byte), found
    // by its value.
    let mut batch = rev_batch(&b.spec);
    batch.restore(&b.saved).unwrap();
    let f22 = batch.points()[0].f()[(1, 1)].to_le_bytes();
    let v = (0..b.saved.len().saturating_sub(8))
        .filter(|&k| b.saved[k..k + 8] == f22)
        .map(|k| {
            let mut v = b.saved.clone();
            v[k..k + 8].copy_from_slice(&65536f64.to_le_bytes());
            v
        })
        .find(|v| batch.restore(v).is_ok() && batch.points()[0].f()[(1, 1)] == 65536.0)
        .expect("F22 of point 0");
    std::fs::write(bad.join("rev_batch_state_stretched_cell.bin"), v).unwrap();
}

/// An REV snapshot with a per-disc column one entry short (it panicked in the Gear predictor
/// and in `measure`), as JSON and as bincode.
#[test]
fn regression_snapshot_short_column() {
    use femxdem::io::snapshot;
    let text = std::fs::read_to_string(bad_fuzz("snapshot_short_column.json")).unwrap();
    assert_input_error(&snapshot::from_json(&text).unwrap_err(), "(snapshot)");
    let sim: femxdem::dem::Simulation = serde_json::from_str(&text).unwrap();
    assert_input_error(&snapshot::from_bytes(&bincode::serialize(&sim).unwrap()).unwrap_err(), "must have");
}

/// A Gmsh file whose `$MeshFormat` data size does not fit an integer (`mshio` panicked on it).
#[test]
fn regression_gmsh_huge_data_size() {
    let e = femxdem::io::gmsh::read(&bad_fuzz("gmsh_huge_data_size.msh")).unwrap_err();
    assert_input_error(&e, "$MeshFormat");
}
