//! Global sensitivity: which uncertain input drives each controller's error and failures.
//!
//! `pouch-mc sensitivity STUDY --samples N` computes Sobol' first-order and total indices of
//! each controller's RMSE, MAE, peak pressure and ok-indicator over the study's inputs
//! ([`inputs`]: the `[uncertainty]` draws, the sensor noise and a random disturbance, and
//! named groups of them), by Saltelli's design of N·(k + 2) runs on a scrambled Sobol'
//! sequence ([`sequence`], [`design`]) and the Saltelli 2010 / Jansen estimators with bootstrap
//! intervals ([`estimators`]); the runs go through the Monte-Carlo machinery ([`run`]) and the
//! results to `sensitivity.parquet`, a chart per controller and stdout ([`report`],
//! [`chart`]).

pub mod chart;
pub mod design;
pub mod estimators;
pub mod inputs;
pub mod report;
pub mod run;
pub mod screening;
pub mod sequence;
