//! Error types. Input errors (exit code 2) name the file, the field and the value;
//! runtime errors (exit code 1) name what failed and where.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    /// Invalid input: a field has a value outside its allowed range, or the file is not valid.
    #[error("invalid input: {file}: field `{field}`{}: {reason}", if value.is_empty() { String::new() } else { format!(" = {value}") })]
    Input { file: String, field: String, value: String, reason: String },
    /// A runtime failure, e.g. equilibrium not reached or a non-finite state.
    #[error("runtime failure: {0}")]
    Runtime(String),
    /// A run stopped on request (a chunk limit) after writing its checkpoint.
    #[error("{0}")]
    Stopped(String),
    #[error("i/o error on {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

impl Error {
    /// Process exit code: 2 for invalid input, 1 for runtime failures (and a requested stop).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } => 2,
            Error::Runtime(_) | Error::Io { .. } | Error::Stopped(_) => 1,
        }
    }
    pub fn input(file: &str, field: &str, value: impl std::fmt::Display, reason: &str) -> Self {
        Error::Input { file: file.into(), field: field.into(), value: value.to_string(), reason: reason.into() }
    }
    pub fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io { path: path.display().to_string(), source }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
