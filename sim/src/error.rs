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

/// The most characters of one line of a message the binaries print.
pub const EXCERPT_LINE: usize = 240;
/// The most lines of a message the binaries print.
pub const EXCERPT_LINES: usize = 16;

/// `message` cut to a bounded excerpt for a terminal: each line to [`EXCERPT_LINE`]
/// characters and the whole to [`EXCERPT_LINES`] lines, saying how much was left out. A parser
/// quotes the offending line, and a 20 MB string in a study made 60 MB of stderr.
pub fn excerpt(message: &str) -> String {
    let mut out = Vec::new();
    let lines: Vec<&str> = message.lines().collect();
    for line in lines.iter().take(EXCERPT_LINES) {
        let chars = line.chars().count();
        if chars > EXCERPT_LINE {
            let head: String = line.chars().take(EXCERPT_LINE).collect();
            out.push(format!(
                "{head}… ({} more characters)",
                chars - EXCERPT_LINE
            ));
        } else {
            out.push(line.to_string());
        }
    }
    if lines.len() > EXCERPT_LINES {
        out.push(format!("… ({} more lines)", lines.len() - EXCERPT_LINES));
    }
    out.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn excerpts_are_bounded_and_say_what_they_left_out() {
        assert_eq!(excerpt("a short one\nand two"), "a short one\nand two");
        let long = format!("x = \"{}\"", "é".repeat(2_000_000));
        let e = excerpt(&format!("s.toml: line 3\n{long}\n"));
        assert!(e.len() < 2 * EXCERPT_LINE + 100, "{}", e.len());
        assert!(e.starts_with("s.toml: line 3\nx = \"éé"), "{e}");
        assert!(e.ends_with("(1999766 more characters)"), "{e}");
        let many = vec!["l"; 100].join("\n");
        let e = excerpt(&many);
        assert_eq!(e.lines().count(), EXCERPT_LINES + 1);
        assert!(e.ends_with("… (84 more lines)"), "{e}");
    }
}
