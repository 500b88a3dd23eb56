//! # pouch-identify — the library behind `pouch-id`
//!
//! Identifies MODEL.md §1 parameters (by default ν, damping and the two line conductances) from
//! open-loop step recordings: [`data`] reads them, [`problem`] states the weighted
//! least-squares problem, [`lm`] is a Levenberg–Marquardt argmin solver, [`fit`] runs the
//! multi-start search and the uncertainty analysis (standard errors, correlations, profile
//! likelihood, identifiability), [`quantization`] the error model of quantized sensors its
//! intervals use, [`posterior`] samples the fit's posterior with the ensemble MCMC of
//! [`ensemble`] and the checks of [`diagnostics`], [`validate`] checks a fit against held-out
//! recordings, [`report`] draws and tabulates a fit, [`grid`] is the article's one-parameter
//! grid search, [`synth`] makes synthetic recordings; [`cmd_fit`], [`cmd_grid`],
//! [`cmd_validate`] and [`cmd_simulate`] are the steps of each `pouch-id` subcommand.
#![warn(missing_docs)]

pub mod cli;
pub mod cmd_fit;
pub mod cmd_grid;
pub mod cmd_simulate;
pub mod cmd_validate;
pub mod data;
pub mod diagnostics;
pub mod ensemble;
pub mod fit;
pub mod folder;
pub mod grid;
pub mod lm;
pub mod posterior;
pub mod problem;
pub mod provenance;
pub mod quantization;
mod recording_csv;
pub mod report;
pub mod synth;
pub mod validate;

use pouch_sim::params::PlantParams;

/// The value of `name` in `params` (derived ones resolved); panics on an unknown name, which
/// callers have checked.
pub fn model_value(params: &PlantParams, name: &str) -> f64 {
    params.value(name).expect("a known parameter name")
}
