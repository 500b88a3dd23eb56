//! # pouch-identify — the library behind `pouch-id`
//!
//! Identifies MODEL.md §1 parameters (by default ν, damping and the two line conductances) from
//! open-loop step recordings. The folders are the layers: [`recording`] → [`estimate`] →
//! [`mcmc`], written by [`output`], driven by [`command`].
//!
//! [`recording::data`] reads the recordings, [`estimate::problem`] states the weighted
//! least-squares problem, [`estimate::lm`] is a Levenberg–Marquardt argmin solver
//! ([`estimate::lockstep`] pools the simulations of concurrent runs), [`estimate::fit`] runs the
//! multi-start search and the uncertainty analysis (standard errors, correlations, profile
//! likelihood ([`estimate::profile`]), identifiability), [`recording::quantization`] the error
//! model of quantized sensors its intervals use, [`mcmc::posterior`] samples the fit's posterior
//! with the ensemble MCMC of [`mcmc::ensemble`] and the checks of [`mcmc::diagnostics`],
//! [`estimate::validate`] checks a fit against held-out recordings, [`output::report`] draws and
//! tabulates a fit, [`estimate::grid`] is the article's one-parameter grid search,
//! [`recording::synth`] makes synthetic recordings; [`command::fit`], [`command::grid`],
//! [`command::validate`] and [`command::simulate`] are the steps of each `pouch-id` subcommand.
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
