//! Error types. Input errors (exit code 2) name the file, the field and the value; runtime
//! errors (exit code 1) name what failed and where. Runtime failures are typed, so that a
//! Newton loop can tell a failure that a smaller load step may cure ([`Error::is_recoverable`])
//! from one that must stop the run.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    /// Invalid input: a field has a value outside its allowed range, or the file is not valid.
    #[error("invalid input: {file}: field `{field}`{}: {reason}", if value.is_empty() { String::new() } else { format!(" = {value}") })]
    Input { file: String, field: String, value: String, reason: String },
    /// An REV (or any relaxation) did not reach its equilibrium criterion within its step budget.
    #[error("not settled: {0}")]
    NotSettled(String),
    /// The state became non-finite or degenerate (a blow-up, an inverted cell).
    #[error("non-finite state: {0}")]
    NonFinite(String),
    /// A material point was asked for an inadmissible deformation (det F ≤ 0, non-finite F).
    #[error("inadmissible deformation: {0}")]
    Inadmissible(String),
    /// A failure of one material point of a batch.
    #[error("material point {point}: {source}")]
    AtPoint { point: usize, source: Box<Error> },
    /// Any other runtime failure.
    #[error("runtime failure: {0}")]
    Runtime(String),
    /// A run stopped on request (a chunk limit) after writing its checkpoint.
    #[error("{0}")]
    Stopped(String),
    #[error("i/o error on {path}: {}", io_detail(source))]
    Io { path: String, source: std::io::Error },
}

impl Error {
    /// Process exit code: 2 for invalid input, 1 for runtime failures (and a requested stop).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } => 2,
            Error::AtPoint { source, .. } => source.exit_code(),
            _ => 1,
        }
    }
    /// Whether a smaller increment may cure the failure (an FE² step is then cut back): an REV
    /// that did not settle, a non-finite state, an inadmissible F. Input, I/O and other runtime
    /// failures stop the run.
    pub fn is_recoverable(&self) -> bool {
        match self {
            Error::NotSettled(_) | Error::NonFinite(_) | Error::Inadmissible(_) => true,
            Error::AtPoint { source, .. } => source.is_recoverable(),
            _ => false,
        }
    }
    /// The innermost error, through [`Error::AtPoint`].
    pub fn root(&self) -> &Error {
        match self {
            Error::AtPoint { source, .. } => source.root(),
            e => e,
        }
    }
    /// The same error with its message mapped by `f`, keeping its kind (through
    /// [`Error::AtPoint`]); input and I/O errors are kept as they are.
    fn map_message(self, f: &dyn Fn(String) -> String) -> Self {
        match self {
            Error::NotSettled(m) => Error::NotSettled(f(m)),
            Error::NonFinite(m) => Error::NonFinite(f(m)),
            Error::Inadmissible(m) => Error::Inadmissible(f(m)),
            Error::Runtime(m) => Error::Runtime(f(m)),
            Error::Stopped(m) => Error::Stopped(f(m)),
            Error::AtPoint { point, source } => Error::AtPoint { point, source: Box::new(source.map_message(f)) },
            e => e,
        }
    }
    /// The same error with `ctx` in front of its message (`"{ctx}: {message}"`), keeping its
    /// kind and never repeating a prefix.
    pub fn context(self, ctx: &str) -> Self {
        self.map_message(&|m| format!("{ctx}: {m}"))
    }
    /// The same error with `note` after its message (`"{message}; {note}"`), keeping its kind.
    pub fn context_after(self, note: &str) -> Self {
        self.map_message(&|m| format!("{m}; {note}"))
    }
    /// [`Error::context`] with the step number.
    pub fn at_step(self, step: u64) -> Self {
        self.context(&format!("at step {step}"))
    }
    pub fn input(file: &str, field: &str, value: impl std::fmt::Display, reason: &str) -> Self {
        Error::Input { file: file.into(), field: field.into(), value: value.to_string(), reason: reason.into() }
    }
    /// As [`Error::input`] for a number, written readably (`1e308`, not 309 digits).
    pub fn input_num(file: &str, field: &str, value: f64, reason: &str) -> Self {
        Error::input(file, field, num(value), reason)
    }
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io { path: path.display().to_string(), source }
    }
}

/// What an I/O error says, never empty (some carry no message: then their kind).
fn io_detail(e: &std::io::Error) -> String {
    let m = e.to_string();
    if m.trim().is_empty() {
        format!("{:?}", e.kind())
            .chars()
            .flat_map(|c| if c.is_uppercase() { vec![' ', c.to_ascii_lowercase()] } else { vec![c] })
            .collect::<String>()
            .trim()
            .to_string()
    } else {
        m
    }
}

/// A number as a person reads it: at most 12 significant digits (so that 1e-5 computed as
/// 9.999999999999999e-6 reads 1e-5), the shortest form that says them, in exponent notation
/// when it is very large or very small; a zero of either sign is `0`.
pub fn num(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    if !v.is_finite() {
        return format!("{v}");
    }
    let v: f64 = format!("{v:.11e}").parse().unwrap_or(v);
    if !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A computed number for a message, to `digits` significant digits (as [`num`] writes it).
pub fn sig(v: f64, digits: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return num(v);
    }
    let d = digits.clamp(1, 12) - 1;
    num(format!("{v:.d$e}").parse().unwrap_or(v))
}

pub type Result<T> = std::result::Result<T, Error>;

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn numbers_are_readable() {
        assert_eq!(num(1e308), "1e308");
        assert_eq!(num(-2.5e-7), "-2.5e-7");
        assert_eq!(num(0.25), "0.25");
        assert_eq!(num(f64::INFINITY), "inf");
        assert_eq!(num(-0.0), "0");
        assert_eq!(num(9.999999999999999e-6), "1e-5");
        assert_eq!(num(0.1 + 0.2), "0.3");
        assert_eq!(num(1e300), "1e300");
        assert_eq!(sig(4.300960234660001, 4), "4.301");
        assert_eq!(sig(-1.36834531645e-9, 3), "-1.37e-9");
        let e = Error::io(std::path::Path::new("f"), std::io::Error::new(std::io::ErrorKind::UnexpectedEof, ""));
        assert_eq!(e.to_string(), "i/o error on f: unexpected eof");
    }
    #[test]
    fn recoverable_failures_are_typed() {
        let e = Error::AtPoint { point: 3, source: Box::new(Error::NotSettled("x".into())) };
        assert!(e.is_recoverable() && e.exit_code() == 1);
        assert!(!Error::input("f", "a", 1, "r").is_recoverable());
    }
}
