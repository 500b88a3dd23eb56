//! # pouch-montecarlo — the library behind `pouch-mc`
//!
//! - `pouch-mc [run] --samples N STUDY`: every controller on N sampled plants ([`uncertainty`],
//!   [`runner`], [`stats`], [`tables`], [`plots`], [`study_run`], the study file read once:
//!   [`study_source`]); `merge` joins shards
//!   ([`merge`]); output folders are locked, committed by their manifest ([`folder`]) and
//!   checkpointed for `--resume` ([`checkpoint`]);
//! - the same command on a study with `[sweep]`: a gain-limit map over gains and digital knobs
//!   ([`sweep`], [`gain_map`] with its cells [`gain_map_cell`] and outputs [`gain_map_output`],
//!   [`gain_limits`], [`heatmap`]);
//! - `pouch-mc trace`: one nominal run's (or one replayed sample's) time series, §7 metrics and
//!   §8 bound ([`trace`],
//!   [`report`]);
//! - `pouch-mc tune`: robust gains for the study's rig, validated on fresh samples ([`tune`]).
//! - `pouch-mc sensitivity STUDY`: Sobol' indices of each controller's errors and failures over
//!   the study's uncertain inputs ([`sensitivity`]);
#![warn(missing_docs)]

pub mod checkpoint;
pub mod distribution;
pub mod fit_draw;
pub mod folder;
pub mod gain_limits;
pub mod gain_map;
pub mod gain_map_cell;
pub mod gain_map_output;
mod gain_map_runs;
pub mod heatmap;
pub mod mc_report;
pub mod merge;
pub mod output;
pub mod plots;
pub mod radix_select;
pub mod report;
pub mod runner;
pub mod runs_stream;
pub mod sensitivity;
pub mod special;
pub mod stats;
pub mod streaming_stats;
pub mod study_run;
pub mod study_source;
pub mod sweep;
pub mod tables;
pub mod trace;
pub mod tune;
pub mod uncertainty;
pub mod warnings;

use thiserror::Error;

/// Errors of `pouch-mc`: user errors (exit status 2) and failures of the machine (exit 1); a
/// write that fails for want of permission or of a folder is the user's
/// ([`pouch_sim::files::io_error_is_users`]).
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
    Uncertainty(#[from] crate::uncertainty::UncertaintyError),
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
                if pouch_sim::files::io_error_is_users(source.kind()) {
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
