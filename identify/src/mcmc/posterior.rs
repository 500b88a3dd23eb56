//! Posterior samples of a fit: what parameter sets the recordings accept, and how often.
//!
//! With flat priors on `θ = ln p` inside the fit's box, the posterior is the fit's weighted
//! least-squares likelihood with its variance scale `s²` ([`crate::estimate::fit::FitResult`]):
//! ```text
//! ln π(θ) = −|r(θ)|² / (2 s²)   inside the log box,   −∞ outside
//! ```
//! sampled by the affine-invariant ensemble of [`crate::mcmc::ensemble`] (in log space the
//! non-separable pairs' ridges `ν · C₂^a = const` are straight lines, which the stretch move
//! follows whatever their direction). The walkers start from the fit's normal approximation,
//! `θ* + L z` with `L Lᵀ` its log covariance; the first [`BURN_IN_SHARE`] of the steps are
//! discarded, and every walker's state at every later step is a draw. Each draw carries
//! `Δχ² = (|r(θ)|² − |r(θ*)|²)/s²`, which for `k` fitted parameters is distributed as `χ²(k)`
//! where the normal approximation holds. Proposals of half the walkers are simulated as one
//! batch (four lanes, rayon over batches).

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::Serialize;

use crate::command::cli::IdError;
use crate::estimate::fit::FitResult;
use crate::estimate::problem::FitProblem;
use crate::mcmc::diagnostics::Diagnostics;
use crate::mcmc::ensemble::{self, GlobalProposal, LogDensity};

/// Share of the steps discarded as burn-in.
pub const BURN_IN_SHARE: f64 = 0.25;

/// Walkers by default: four times the dimension of the pouch fit, a multiple of the four
/// lanes (the half that moves is simulated four at a time).
pub const DEFAULT_WALKERS: usize = 16;

/// Scale of the global proposal against the fit's covariance (a little wider: the t must
/// cover the target's tails for the independence moves to be efficient).
pub const GLOBAL_SCALE: f64 = 1.2;

/// Degrees of freedom of the global proposal's t.
pub const GLOBAL_DOF: f64 = 4.0;

/// The most draws `--posterior` takes (each is a simulation of every recording).
pub const MAX_DRAWS: usize = 1_000_000;

/// The log posterior of a fitted problem.
pub struct PosteriorDensity<'a> {
    problem: &'a FitProblem,
    lower: Vec<f64>,
    upper: Vec<f64>,
    scale: f64,
}

impl<'a> PosteriorDensity<'a> {
    /// The posterior of `problem` with variance scale `s2`.
    pub fn new(problem: &'a FitProblem, s2: f64) -> Self {
        Self {
            problem,
            lower: problem.spec.lower.iter().map(|v| v.ln()).collect(),
            upper: problem.spec.upper.iter().map(|v| v.ln()).collect(),
            scale: s2,
        }
    }

    fn inside(&self, theta: &[f64]) -> bool {
        theta
            .iter()
            .zip(self.lower.iter().zip(&self.upper))
            .all(|(t, (lo, hi))| (lo..=hi).contains(&t))
    }
}

impl LogDensity for PosteriorDensity<'_> {
    fn log_density_many(&self, points: &[Vec<f64>]) -> Vec<f64> {
        points
            .par_chunks(4)
            .flat_map_iter(|chunk| {
                let inside: Vec<Vec<f64>> =
                    chunk.iter().filter(|t| self.inside(t)).cloned().collect();
                let mut res = self.problem.residuals_many(&inside).into_iter();
                chunk
                    .iter()
                    .map(|t| {
                        if !self.inside(t) {
                            return f64::NEG_INFINITY;
                        }
                        match res.next().expect("a result per point inside") {
                            Ok(r) => -r.iter().map(|v| v * v).sum::<f64>() / (2.0 * self.scale),
                            Err(_) => f64::NEG_INFINITY,
                        }
                    })
                    .collect::<Vec<_>>()
            })
            .collect()
    }
}

/// Posterior draws of a fit.
#[derive(Debug, Clone, Serialize)]
pub struct Posterior {
    /// Parameter names (MODEL.md).
    pub names: Vec<String>,
    /// `draws[i]`: draw i's parameters (natural units, `names` order).
    #[serde(skip)]
    pub draws: Vec<Vec<f64>>,
    /// Each draw's Δχ² from the estimate.
    #[serde(skip)]
    pub delta_chi2: Vec<f64>,
    /// Each draw's walker.
    #[serde(skip)]
    pub walker: Vec<u32>,
    /// Each draw's step (after burn-in).
    #[serde(skip)]
    pub step: Vec<u32>,
    /// Convergence diagnostics (coordinates in `names` order, log space).
    pub diagnostics: Diagnostics,
    /// Draws kept.
    pub samples: usize,
    /// Share of the draws whose Δχ² is below the χ²(k) 95 % quantile (0.95 if the posterior
    /// were the normal approximation).
    pub share_below_chi2_95: f64,
    /// Wall time, s.
    pub seconds: f64,
}

/// Refuses a draw count of 0 or above [`MAX_DRAWS`], and an odd or too small walker count.
pub fn check_posterior_options(samples: usize, walkers: usize) -> Result<(), IdError> {
    if samples == 0 || samples > MAX_DRAWS {
        return Err(IdError::Usage(format!(
            "--posterior takes 1 to {MAX_DRAWS} draws, got {samples}"
        )));
    }
    if walkers < 4 || !walkers.is_multiple_of(2) || walkers > 1024 {
        return Err(IdError::Usage(format!(
            "--walkers must be even, 4 to 1024, got {walkers}"
        )));
    }
    Ok(())
}

/// Where the posterior samples of fit file `fit` go: beside it, `<stem>.posterior.parquet`.
pub fn posterior_file(fit: &Path) -> PathBuf {
    let stem = fit
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "fit".into());
    fit.with_file_name(format!("{stem}.posterior.parquet"))
}

/// χ²(k) 95 % quantiles for k = 1…12.
const CHI2_95_BY_DOF: [f64; 12] = [
    3.841_459, 5.991_465, 7.814_728, 9.487_729, 11.070_498, 12.591_587, 14.067_140, 15.507_313,
    16.918_978, 18.307_038, 19.675_138, 21.026_070,
];

/// The χ²(k) 95 % quantile (Wilson–Hilferty beyond the table).
pub fn chi2_95(k: usize) -> f64 {
    match k {
        1..=12 => CHI2_95_BY_DOF[k - 1],
        _ => {
            let k = k as f64;
            let z = 1.644_853_626_951_472_2;
            k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
        }
    }
}

/// Draws about `samples` posterior samples (rounded up to whole steps of `walkers`) of the
/// fitted `problem` around its fit `fit`, from `seed`; `progress(done, total)` after each step.
pub fn sample_posterior(
    problem: &FitProblem,
    fit: &FitResult,
    samples: usize,
    walkers: usize,
    seed: u64,
    mut progress: impl FnMut(usize, usize),
) -> Result<Posterior, String> {
    let started = Instant::now();
    let n = fit.parameters.len();
    let names: Vec<String> = fit.parameters.iter().map(|p| p.name.clone()).collect();
    let cov = fit.log_covariance.as_ref().ok_or_else(|| {
        "the fit has no covariance (a singular Jacobian): its posterior is not proper within \
         reach of a sampler; fit fewer parameters"
            .to_string()
    })?;
    let m = nalgebra::DMatrix::from_fn(n, n, |a, b| cov[a][b]);
    let l = m
        .cholesky()
        .ok_or_else(|| "the fit's covariance is not positive definite".to_string())?
        .l();
    let density = PosteriorDensity::new(problem, fit.variance_scale);
    let theta0 = &fit.log_estimate;
    let mut rng = pouch_sim::random::rng::seeded(seed);
    let mut start = Vec::with_capacity(walkers);
    // Starting points inside the box, from the normal approximation (a few tries each).
    while start.len() < walkers {
        let mut point = None;
        for _ in 0..100 {
            let z: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut rng)).collect();
            let t: Vec<f64> = (0..n)
                .map(|a| theta0[a] + (0..=a).map(|b| l[(a, b)] * z[b]).sum::<f64>())
                .collect();
            if density.inside(&t) {
                point = Some(t);
                break;
            }
        }
        start.push(point.unwrap_or_else(|| theta0.clone()));
    }
    let kept = samples.div_ceil(walkers).max(2);
    let burn = ((kept as f64) * BURN_IN_SHARE / (1.0 - BURN_IN_SHARE)).ceil() as usize;
    let total = burn + kept;
    // The global moves' t proposal: the normal approximation, 1.2× its scale, 4 dof.
    let global = GlobalProposal {
        centre: theta0.clone(),
        chol: (0..n * n)
            .map(|i| GLOBAL_SCALE * l[(i / n, i % n)])
            .collect(),
        dof: GLOBAL_DOF,
    };
    let chains = ensemble::sample(&density, start, total, seed, Some(&global), |s| {
        progress(s, total)
    });
    let diagnostics = Diagnostics::of(&chains, burn);
    let lp_best = -2.0 * fit.cost / (2.0 * fit.variance_scale);
    let mut post = Posterior {
        names,
        draws: Vec::new(),
        delta_chi2: Vec::new(),
        walker: Vec::new(),
        step: Vec::new(),
        diagnostics,
        samples: 0,
        share_below_chi2_95: f64::NAN,
        seconds: 0.0,
    };
    for (s, (pts, lps)) in chains.points[burn..]
        .iter()
        .zip(&chains.log_density[burn..])
        .enumerate()
    {
        for (w, (p, lp)) in pts.iter().zip(lps).enumerate() {
            post.draws.push(p.iter().map(|t| t.exp()).collect());
            // Δχ² = (|r|² − |r*|²)/s² = 2 (ln π* − ln π); a draw better than the fit's own
            // optimum (the tolerance of its stop) counts as 0.
            post.delta_chi2.push((2.0 * (lp_best - lp)).max(0.0));
            post.walker.push(w as u32);
            post.step.push(s as u32);
        }
    }
    post.samples = post.draws.len();
    let q = chi2_95(n);
    post.share_below_chi2_95 =
        post.delta_chi2.iter().filter(|d| **d < q).count() as f64 / post.samples.max(1) as f64;
    post.seconds = started.elapsed().as_secs_f64();
    Ok(post)
}

impl Posterior {
    /// `posterior.parquet`'s frame: `draw`, `walker`, `step`, a column per parameter (MODEL.md
    /// names, SI) and `delta_chi2`.
    pub fn frame(&self) -> pouch_parquet::prelude::PolarsResult<pouch_parquet::prelude::DataFrame> {
        use pouch_parquet::prelude::{Column, DataFrame};
        let mut cols = vec![
            Column::new(
                "draw".into(),
                (0..self.samples as u32).collect::<Vec<u32>>(),
            ),
            Column::new("walker".into(), self.walker.clone()),
            Column::new("step".into(), self.step.clone()),
        ];
        for (k, name) in self.names.iter().enumerate() {
            cols.push(Column::new(
                name.as_str().into(),
                self.draws.iter().map(|d| d[k]).collect::<Vec<f64>>(),
            ));
        }
        cols.push(Column::new("delta_chi2".into(), self.delta_chi2.clone()));
        DataFrame::new_infer_height(cols)
    }

    /// What is printed after the fit's table.
    pub fn table(&self) -> String {
        let d = &self.diagnostics;
        let mut s = format!(
            "posterior: {} draws ({} walkers × {} steps after {} of burn-in) in {:.1} s, acceptance {:.2} (stretch) / {:.2} (global)\n",
            self.samples,
            d.walkers,
            d.kept_steps,
            d.burn_in,
            self.seconds,
            d.acceptance,
            d.global_acceptance
        );
        s.push_str(&format!(
            "{:<14}{:>10}{:>10}{:>12}\n",
            "parameter", "R̂", "τ steps", "ESS"
        ));
        for (k, n) in self.names.iter().enumerate() {
            s.push_str(&format!(
                "{n:<14}{:>10.3}{:>10.1}{:>12.0}\n",
                d.r_hat[k], d.tau[k], d.ess[k]
            ));
        }
        s.push_str(&format!(
            "{:.1} % of draws have Δχ² below the χ²({}) 95 % quantile\n",
            100.0 * self.share_below_chi2_95,
            self.names.len()
        ));
        // NaN (too few steps to tell) counts as not converged.
        let converged = d.r_hat.iter().all(|r| *r < 1.05) && d.ess.iter().all(|e| *e >= 100.0);
        // An autocorrelation time is only estimated reliably from chains ≥ 50 τ long (emcee's
        // rule); shorter, τ and the ESS are optimistic.
        let long_enough = d.tau.iter().all(|t| d.kept_steps as f64 >= 50.0 * t);
        if !converged || !long_enough {
            s.push_str("warning: the chains have not converged (R̂ ≥ 1.05, ESS < 100, or fewer steps than 50 τ): draw more (--posterior)\n");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::chi2_95;

    #[test]
    fn chi2_quantiles_match_tables() {
        assert!((chi2_95(4) - 9.4877).abs() < 1e-4);
        // Wilson–Hilferty at 30 against the table's 43.773.
        assert!((chi2_95(30) - 43.773).abs() < 0.05);
    }
}
