//! # pouch-identify — the library behind `pouch-id`
//!
//! Identifies MODEL.md §1 parameters (by default ν, damping and the two line conductances) from
//! open-loop step recordings: [`data`] reads them, [`problem`] states the weighted
//! least-squares problem, [`lm`] is a Levenberg–Marquardt argmin solver ([`lockstep`] pools
//! the simulations of concurrent runs), [`fit`] runs the
//! multi-start search and the uncertainty analysis (standard errors, correlations, profile
//! likelihood ([`profile`]), identifiability), [`quantization`] the error model of quantized sensors its
//! intervals use, [`posterior`] samples the fit's posterior with the ensemble MCMC of
//! [`ensemble`] and the checks of [`diagnostics`], [`validate`] checks a fit against held-out
//! recordings, [`report`] draws and tabulates a fit, [`grid`] is the article's one-parameter
//! grid search, [`synth`] makes synthetic recordings; [`cmd_fit`], [`cmd_grid`],
//! [`cmd_validate`] and [`cmd_simulate`] are the steps of each `pouch-id` subcommand.
#![warn(missing_docs)]

pub mod command;
pub mod estimate;
pub mod mcmc;
pub mod output;
pub mod recording;

use pouch_sim::model::params::PlantParams;

/// The value of `name` in `params` (derived ones resolved); panics on an unknown name, which
/// callers have checked.
pub fn model_value(params: &PlantParams, name: &str) -> f64 {
    params.value(name).expect("a known parameter name")
}
