//! `pouch-mc tune`: the gains to use on this rig, robust to its uncertainty and its sampling.
//!
//! For each controller with a `[tune.<controller>]` table ([`settings`]), a search
//! ([`search`]: multi-start Nelder–Mead in log-gain space) minimises a robust objective over N
//! samples of `[uncertainty]` under the study's `[digital]` loop ([`objective`]: by default the
//! p95 RMSE, subject to the lower end of the 95 % Clopper–Pearson interval of the fraction ok
//! being ≥ 0.95), every candidate on the same samples. The winner and the study's own gains
//! are then validated on `4N` fresh samples of another seed stream ([`run`]), and the outputs
//! ([`output`], [`plots`], [`report`]) report those figures.

pub mod objective;
pub mod output;
pub mod plots;
pub mod report;
pub mod run;
pub mod search;
pub mod settings;

pub use run::{TuneOptions, TuneResult, run_tune};
