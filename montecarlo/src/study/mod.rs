//! `pouch-mc run` and `merge`: a Monte-Carlo study from study file to output folder — the
//! parallel runner, the statistics, checkpoints and resume, shard merging, warnings, what is printed.

pub mod checkpoint;
pub mod merge;
pub mod radix_select;
pub mod report;
pub mod run;
pub mod runner;
pub mod runs_stream;
pub mod source;
pub mod stats;
pub mod streaming_stats;
pub mod warnings;
