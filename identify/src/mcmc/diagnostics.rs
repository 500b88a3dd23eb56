//! Convergence diagnostics of MCMC chains: acceptance, split R̂, effective sample size.
//!
//! - **Split R̂** (Gelman et al., *Bayesian Data Analysis* 3rd ed., §11.4): each of the `W`
//!   walkers' chains (after burn-in) is cut in halves, giving `M = 2W` chains of length `n`;
//!   with `B/n` the variance of their means and `W̄` the mean of their variances,
//!   `R̂ = √(((n − 1)/n · W̄ + B/n) / W̄)`. Near 1 when every chain has seen the same
//!   distribution; 1.01–1.05 is the usual bar.
//! - **Effective sample size**: `ESS = W n / τ` with the integrated autocorrelation time
//!   `τ = 1 + 2 Σ_{t≥1} ρ(t)`, `ρ` the autocorrelation function averaged over walkers (as emcee
//!   does for an ensemble), summed up to Sokal's automatic window: the first `t ≥ c τ(t)`,
//!   `c = 5`. For an AR(1) chain with coefficient φ, `τ = (1 + φ)/(1 − φ)` (tested).

use serde::Serialize;

use crate::mcmc::ensemble::Chains;

/// Sokal's window constant.
pub const WINDOW_C: f64 = 5.0;

/// What the chains say about their own convergence.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diagnostics {
    /// Fraction of stretch proposals accepted.
    pub acceptance: f64,
    /// Fraction of global (independence) proposals accepted (NaN, JSON null, without them).
    pub global_acceptance: f64,
    /// Split R̂ per coordinate.
    pub r_hat: Vec<f64>,
    /// Integrated autocorrelation time per coordinate, in steps.
    pub tau: Vec<f64>,
    /// Effective sample size per coordinate.
    pub ess: Vec<f64>,
    /// Steps discarded as burn-in.
    pub burn_in: usize,
    /// Steps kept.
    pub kept_steps: usize,
    /// Walkers.
    pub walkers: usize,
}

impl Diagnostics {
    /// The diagnostics of `chains` after `burn_in` steps.
    pub fn of(chains: &Chains, burn_in: usize) -> Self {
        let walkers = chains.points.first().map_or(0, Vec::len);
        let d = chains
            .points
            .first()
            .and_then(|s| s.first())
            .map_or(0, Vec::len);
        let traces = |k: usize| -> Vec<Vec<f64>> {
            (0..walkers).map(|w| chains.trace(w, k, burn_in)).collect()
        };
        let mut r_hat = Vec::with_capacity(d);
        let mut tau = Vec::with_capacity(d);
        let mut ess = Vec::with_capacity(d);
        let kept = chains.points.len().saturating_sub(burn_in);
        for k in 0..d {
            let t = traces(k);
            r_hat.push(split_r_hat(&t));
            let tk = autocorrelation_time(&t);
            tau.push(tk);
            ess.push((walkers * kept) as f64 / tk);
        }
        Self {
            acceptance: chains.acceptance(),
            global_acceptance: chains.global_acceptance(),
            r_hat,
            tau,
            ess,
            burn_in,
            kept_steps: kept,
            walkers,
        }
    }
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Split R̂ of `chains` (equal lengths ≥ 4).
pub fn split_r_hat(chains: &[Vec<f64>]) -> f64 {
    let halves: Vec<&[f64]> = chains
        .iter()
        .flat_map(|c| {
            let h = c.len() / 2;
            [&c[..h], &c[h..2 * h]]
        })
        .collect();
    let n = halves.first().map_or(0, |h| h.len());
    if n < 2 {
        return f64::NAN;
    }
    let means: Vec<f64> = halves.iter().map(|h| mean(h)).collect();
    let vars: Vec<f64> = halves
        .iter()
        .zip(&means)
        .map(|(h, m)| h.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1) as f64)
        .collect();
    let w = mean(&vars);
    let grand = mean(&means);
    let b_over_n =
        means.iter().map(|m| (m - grand) * (m - grand)).sum::<f64>() / (means.len() - 1) as f64;
    let n = n as f64;
    if w <= 0.0 {
        return if b_over_n > 0.0 { f64::INFINITY } else { 1.0 };
    }
    (((n - 1.0) / n * w + b_over_n) / w).sqrt()
}

/// Integrated autocorrelation time of `chains` (equal lengths): the walker-averaged
/// autocorrelation summed to Sokal's window (module docs). At least 1.
pub fn autocorrelation_time(chains: &[Vec<f64>]) -> f64 {
    let n = chains.first().map_or(0, Vec::len);
    if n < 4 {
        return f64::NAN;
    }
    // Mean autocovariance over walkers, each about its own mean, computed lag by lag only as
    // far as the window reaches (O(n · window), not O(n²)).
    let means: Vec<f64> = chains.iter().map(|c| mean(c)).collect();
    let acov = |t: usize| -> f64 {
        chains
            .iter()
            .zip(&means)
            .map(|(c, m)| (0..n - t).map(|i| (c[i] - m) * (c[i + t] - m)).sum::<f64>() / n as f64)
            .sum::<f64>()
    };
    let c0 = acov(0);
    if c0 <= 0.0 {
        return 1.0;
    }
    let mut tau = 1.0;
    for t in 1..n / 2 {
        tau += 2.0 * acov(t) / c0;
        if t as f64 >= WINDOW_C * tau {
            break;
        }
    }
    tau.max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    fn ar1(phi: f64, n: usize, seed: u64, offset: f64) -> Vec<f64> {
        let mut rng = pouch_sim::random::rng::seeded(seed);
        let z = Normal::new(0.0, 1.0).unwrap();
        let mut x = 0.0;
        (0..n)
            .map(|_| {
                x = phi * x + z.sample(&mut rng);
                x + offset
            })
            .collect()
    }

    #[test]
    fn autocorrelation_time_of_ar1_is_its_closed_form() {
        for phi in [0.0, 0.5, 0.9] {
            let chains: Vec<Vec<f64>> = (0..8).map(|s| ar1(phi, 20_000, s, 0.0)).collect();
            let tau = autocorrelation_time(&chains);
            let exact = (1.0 + phi) / (1.0 - phi);
            assert!(
                (tau / exact - 1.0).abs() < 0.1,
                "φ {phi}: τ {tau} vs {exact}"
            );
        }
    }

    #[test]
    fn r_hat_is_one_for_agreeing_chains_and_large_for_disagreeing_ones() {
        let same: Vec<Vec<f64>> = (0..8).map(|s| ar1(0.5, 4000, s, 0.0)).collect();
        let r = split_r_hat(&same);
        assert!((r - 1.0).abs() < 0.01, "{r}");
        let mut apart = same.clone();
        apart[0] = ar1(0.5, 4000, 99, 3.0);
        assert!(split_r_hat(&apart) > 1.1);
    }
}
