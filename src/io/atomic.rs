//! Files that a reader takes as finished are written to a temporary file beside them and
//! renamed into place, so that a killed run never leaves a file that looks complete.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

fn tmp_of(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|s| s.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` atomically: temporary file, flush and sync, rename. A failed
/// write (a full disk) leaves `path` as it was and removes the temporary file.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_of(path);
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let written = match crate::io::fault::at_write(path) {
        None => f.write_all(bytes),
        Some(fault) => Err(crate::io::fault::inject(fault, bytes, |b| f.write_all(b).and_then(|_| f.sync_all()))),
    };
    if let Err(e) = written.and_then(|_| f.sync_all()) {
        drop(f);
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(&tmp, e));
    }
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Moves a finished temporary file (written by the caller) into place.
pub fn commit(tmp: &Path, path: &Path) -> Result<()> {
    std::fs::File::open(tmp).and_then(|f| f.sync_all()).map_err(|e| Error::io(tmp, e))?;
    std::fs::rename(tmp, path).map_err(|e| Error::io(path, e))
}

/// The temporary name that [`write()`] uses for `path`.
pub fn tmp_path(path: &Path) -> PathBuf {
    tmp_of(path)
}

/// Checks, before any work, that the folder `dir` can be created and written (exit 2 naming
/// the option otherwise): a long run must not fail at its first output.
pub fn check_output_dir(dir: &Path, option: &str) -> Result<()> {
    let refuse =
        |e: std::io::Error| Error::input("(command line)", option, dir.display(), &format!("cannot be written: {e}"));
    std::fs::create_dir_all(dir).map_err(refuse)?;
    let probe = dir.join(".femxdem-write-test");
    std::fs::write(&probe, b"").map_err(refuse)?;
    std::fs::remove_file(&probe).map_err(refuse)
}

/// As [`check_output_dir`] for the folder of an output file; a path that is a folder is refused
/// (before any work, not after it).
pub fn check_output_file(path: &Path, option: &str) -> Result<()> {
    if path.is_dir() {
        return Err(Error::input(
            "(command line)",
            option,
            path.display(),
            "is a folder: give the name of the file to write (e.g. DIR/packing.json)",
        ));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    check_output_dir(dir, option).map_err(|_| {
        Error::input(
            "(command line)",
            option,
            path.display(),
            &format!("its folder {} cannot be written", dir.display()),
        )
    })
}
