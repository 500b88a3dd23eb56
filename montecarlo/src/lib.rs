//! # pouch-montecarlo — the library behind `pouch-mc`
//!
//! The folders are the layers: [`sampling`] (what a sample is drawn from) → [`study`] (a
//! Monte-Carlo study end to end) and [`map`] (gain maps), [`trace`] (one run), [`tune`] and
//! [`sensitivity`], all writing through [`output`].
//!
//! - `pouch-mc [run] --samples N STUDY`: every controller on N sampled plants
//!   ([`sampling::uncertainty`], [`study::runner`], [`study::run`], the study file read once:
//!   [`study::source`]); summaries streamed from disk ([`study::streaming_stats`],
//!   [`study::radix_select`], [`study::runs_stream`]; in memory: [`study::stats`]); `merge`
//!   joins shards ([`study::merge`]); output folders are locked, committed by their manifest
//!   ([`output::folder`]) and checkpointed for `--resume` ([`study::checkpoint`]); tables and
//!   plots in [`output::tables`], [`output::plots`];
//! - the same command on a study with `[sweep]`: a gain-limit map over gains and digital knobs
//!   ([`map::sweep`], [`map::gain_map`] with its cells [`map::cell`], runs `map::runs` and
//!   outputs [`map::output`], [`map::gain_limits`], [`map::heatmap`]);
//! - `pouch-mc trace`: one nominal run's (or one replayed sample's) time series, §7 metrics and
//!   §8 bound ([`trace::run`], [`trace::report`]);
//! - `pouch-mc tune`: robust gains for the study's rig, validated on fresh samples ([`tune`]).
//! - `pouch-mc sensitivity STUDY`: Sobol' indices of each controller's errors and failures over
//!   the study's uncertain inputs ([`sensitivity`]);
#![warn(missing_docs)]
pub mod map;
pub mod output;
pub mod sampling;
pub mod sensitivity;
pub mod study;
pub mod trace;
pub mod tune;

use thiserror::Error;

/// Errors of `pouch-mc`: user errors (exit status 2) and failures of the machine (exit 1); a
/// write that fails for want of permission or of a folder is the user's
/// ([`pouch_sim::output::files::io_error_is_users`]).
#[derive(Debug, Error)]
pub enum McError {
    /// A study file that cannot be run.
    #[error(transparent)]
    Study(#[from] pouch_sim::StudyError),
    /// An output file that exists already.
    #[error("{path}: exists already; pass --force to replace it")]
    OutputExists {
        /// The file.
        path: String,
    },
    /// `[uncertainty]` cannot be used.
    #[error(transparent)]
    Uncertainty(#[from] crate::sampling::uncertainty::UncertaintyError),
    /// A bad command-line value.
    #[error("{0}")]
    Usage(String),
    /// Shards that do not belong together, or an unreadable result folder.
    #[error("{0}")]
    Merge(String),
    /// Writing an output failed.
    #[error("{path}: cannot write: {source}")]
    Write {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

impl McError {
    /// The process exit status: 2 for what the user can fix, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            McError::Study(_)
            | McError::OutputExists { .. }
            | McError::Uncertainty(_)
            | McError::Usage(_)
            | McError::Merge(_) => 2,
            McError::Write { source, .. } => {
                if pouch_sim::output::files::io_error_is_users(source.kind()) {
                    2
                } else {
                    1
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::McError;
    use std::io::{Error, ErrorKind};

    #[test]
    fn a_write_the_user_can_fix_exits_2_a_machine_failure_1() {
        let write = |kind| McError::Write {
            path: "out/runs.parquet".into(),
            source: Error::from(kind),
        };
        assert_eq!(write(ErrorKind::PermissionDenied).exit_code(), 2);
        assert_eq!(write(ErrorKind::ReadOnlyFilesystem).exit_code(), 2);
        assert_eq!(write(ErrorKind::StorageFull).exit_code(), 1);
        assert_eq!(McError::Usage("x".into()).exit_code(), 2);
    }
}
