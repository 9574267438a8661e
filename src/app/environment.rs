//! The process environment the library reads nowhere else: `FEMXDEM_ISA` (a cap on the SIMD
//! level of the kernels, `dem::isa`) and `FEMXDEM_FAULT` (fault injection at a write, for the
//! robustness tests, `io::fault`). Parsed once at start by the CLI and the Python module; an
//! unknown value is reported on stderr and ignored (neither changes a result).

/// Reads both variables and passes them down.
pub fn apply() {
    if let Ok(v) = std::env::var("FEMXDEM_ISA") {
        match crate::dem::isa::parse(&v) {
            Some(level) => {
                crate::dem::isa::limit(level);
            }
            None => eprintln!("warning: FEMXDEM_ISA={v:?} is not one of baseline, v3, v4; ignored"),
        }
    }
    if let Ok(v) = std::env::var("FEMXDEM_FAULT") {
        match crate::io::fault::parse(&v) {
            Ok(spec) => {
                crate::io::fault::install(spec);
            }
            Err(why) => eprintln!("warning: FEMXDEM_FAULT `{v}`: {why}; ignored"),
        }
    }
}
