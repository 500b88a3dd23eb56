//! Error types of the crate: bad parameters and bad study files.
//!
//! Outcomes of a run (diverged, clamped) are not errors: they are [`crate::RunStatus`] values.

use thiserror::Error;

/// A parameter set that cannot describe a physical rig.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ParamError {
    /// A value that must be finite and strictly positive is not.
    #[error("`{key}` must be a finite number > 0, got {value}")]
    NotPositive {
        /// The parameter's name in files.
        key: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A value outside its admissible range.
    #[error("`{key}` = {value} is out of range: {expected}")]
    OutOfRange {
        /// The parameter's name in files.
        key: &'static str,
        /// The offending value.
        value: f64,
        /// What would be admissible.
        expected: String,
    },
}

/// A study file that cannot be run.
#[derive(Debug, Error)]
pub enum StudyError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a wrong type; the message names line and key.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// A key whose value is not admissible.
    #[error("{path}: [{section}] {message}")]
    Invalid {
        /// The file.
        path: String,
        /// The table, e.g. `run` or `controller.1`.
        section: String,
        /// What is wrong, naming the key.
        message: String,
    },
    /// The study has no controller of the requested kind.
    #[error("{path}: no [[controller]] with kind = \"{kind}\" (the study has: {available})")]
    NoSuchController {
        /// The file.
        path: String,
        /// The kind asked for.
        kind: String,
        /// The kinds present.
        available: String,
    },
}
