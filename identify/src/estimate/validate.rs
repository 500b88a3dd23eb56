//! `pouch-id validate`: a fitted model against held-out recordings.
//!
//! The fit file's estimates (over `--params` for everything not fitted) simulate each
//! recording from its first row, as in a fit. Per channel the figures are the RMSE (mm, mbar)
//! and `χ²/n = Σ ((sim − y)/σ)² / n`, σ the channel's noise estimated from the held-out data
//! itself ([`crate::recording::data::noise_sd`]): about 1 where the model explains the recording to its
//! noise. A channel above [`GOOD_CHI2`] (an RMS residual beyond twice the noise) makes the
//! verdict "fits badly", naming it.

use std::path::{Path, PathBuf};

use serde::Serialize;

use pouch_sim::config::fit_file::FitFile;
use pouch_sim::model::params::PlantParams;

use crate::command::cli::{IdError, read_params};
use crate::estimate::problem::{FitProblem, FitSpec};
use crate::recording::data::read_recording;

/// The largest per-channel `χ²/n` of a model that fits: RMS residual within twice the noise.
pub const GOOD_CHI2: f64 = 4.0;

/// One channel's figures.
#[derive(Debug, Clone, Serialize)]
pub struct ChannelCheck {
    /// `recording:x_mm` and the like.
    pub channel: String,
    /// RMSE in the channel's unit (mm, mbar).
    pub rmse: f64,
    /// `χ²/n`.
    pub chi2_per_n: f64,
}

/// The result of `validate`.
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    /// The fit file.
    pub fit: String,
    /// `χ²/n` over all channels.
    pub chi2_per_n: f64,
    /// Per channel.
    pub channels: Vec<ChannelCheck>,
    /// Whether every channel is within [`GOOD_CHI2`].
    pub fits: bool,
    /// In words.
    pub verdict: String,
}

/// The parameters of fit file `fit` over the base `params`.
pub fn fitted_params(fit: &Path, params: Option<&Path>) -> Result<PlantParams, IdError> {
    let name = fit.display().to_string();
    let text = std::fs::read_to_string(fit)
        .map_err(|e| IdError::Usage(format!("{name}: cannot read: {e}")))?;
    let file = FitFile::from_toml(&text).map_err(|e| IdError::Usage(format!("{name}: {e}")))?;
    let mut base = read_params(params)?;
    for (k, v) in &file.estimates {
        base.set(k, *v)
            .map_err(|e| IdError::Usage(format!("{name}: `{k}`: {e}")))?;
    }
    base.resolve()
        .map_err(|e| IdError::Usage(format!("{name}: {e}")))?;
    Ok(base)
}

/// The problem of simulating `data` with `params` (nothing fitted).
pub fn held_out_problem(
    params: PlantParams,
    data: &[PathBuf],
    position_only: bool,
) -> Result<FitProblem, IdError> {
    let plant = params
        .resolve()
        .map_err(|e| IdError::Usage(e.to_string()))?;
    let recordings = data
        .iter()
        .map(|p| read_recording(p, &plant))
        .collect::<Result<Vec<_>, _>>()?;
    let spec = FitSpec {
        names: Vec::new(),
        base: params,
        lower: Vec::new(),
        upper: Vec::new(),
    };
    Ok(FitProblem::new(recordings, spec, !position_only))
}

/// Simulated `(x, ẋ, P1, P2)` of each recording at its rows.
pub type Simulations = Vec<Vec<[f64; 4]>>;

/// Checks `problem`'s base parameters against its recordings; returns the simulations too.
pub fn validate(problem: &FitProblem, fit: &Path) -> Result<(Validation, Simulations), IdError> {
    let sims = problem
        .simulate(&problem.spec.base)
        .map_err(|e| IdError::Fit(e.to_string()))?;
    let r = problem
        .residuals(&[])
        .map_err(|e| IdError::Fit(e.to_string()))?;
    let rmse = problem
        .channel_rmse(&problem.spec.base)
        .map_err(|e| IdError::Fit(e.to_string()))?;
    let channels: Vec<ChannelCheck> = problem
        .channels(&sims)
        .iter()
        .zip(rmse)
        .map(|(ch, (name, rmse))| {
            let seg = &r[ch.offset..ch.offset + ch.truth.len()];
            ChannelCheck {
                channel: name,
                rmse,
                chi2_per_n: seg.iter().map(|v| v * v).sum::<f64>() / seg.len() as f64,
            }
        })
        .collect();
    let chi2_per_n = r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64;
    let bad: Vec<&ChannelCheck> = channels
        .iter()
        // A NaN χ²/n (no rows) does not fit either.
        .filter(|c| c.chi2_per_n.is_nan() || c.chi2_per_n > GOOD_CHI2)
        .collect();
    let verdict = if bad.is_empty() {
        format!("fits: every channel's residuals are within twice its noise (χ²/n ≤ {GOOD_CHI2})")
    } else {
        format!(
            "FITS BADLY: {} — the residuals are beyond twice the noise; the fitted model does \
             not describe these recordings (another rig or operating range, or parameters the \
             fitting data did not determine)",
            bad.iter()
                .map(|c| format!("{} χ²/n = {:.1}", c.channel, c.chi2_per_n))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    Ok((
        Validation {
            fit: fit.display().to_string(),
            chi2_per_n,
            fits: bad.is_empty(),
            channels,
            verdict,
        },
        sims,
    ))
}

/// The table printed by `validate`.
pub fn validation_table(v: &Validation) -> String {
    let mut s = format!("{:<50}{:>12}{:>10}\n", "channel", "RMSE", "χ²/n");
    for c in &v.channels {
        s.push_str(&format!(
            "{:<50}{:>12.5}{:>10.2}\n",
            c.channel, c.rmse, c.chi2_per_n
        ));
    }
    s.push_str(&format!(
        "all channels: χ²/n = {:.2}\n{}\n",
        v.chi2_per_n, v.verdict
    ));
    s
}
