//! The fit: global multi-start, local Levenberg–Marquardt, and honest uncertainty.
//!
//! 1. **Global stage**: Latin-hypercube starts in the log box plus the given start; each runs
//!    Levenberg–Marquardt ([`crate::estimate::lm`]) to convergence, all at once, their simulations
//!    pooled into full four-lane batches ([`crate::estimate::lockstep`]); the best wins.
//! 2. **Standard errors**: the likelihood's scale is `s² = max(|r|²/(m − n), 1) · (1 + ρ₁)/(1 − ρ₁)`:
//!    the reduced χ², never below 1 (a fit better than the estimated noise does not shrink the
//!    intervals), inflated for the lag-1 autocorrelation ρ₁ of the residuals. A quantized
//!    channel's rounding errors are correlated wherever the truth rests (the same error for
//!    every row of a resting encoder, and for every repetition of the same test), which ρ₁
//!    barely sees: the estimate's covariance is the sandwich `χ² H⁻¹ B H⁻¹`, `H = JᵀJ`,
//!    `B = Jᵀ Σ J` with Σ the rounding-error covariance of [`crate::recording::quantization`], and each
//!    parameter's scale is `s²_k = max(C_kk / H⁻¹_kk, s²)`. The log-space covariance `C` has
//!    the sandwich's correlations and the diagonal `s²_k H⁻¹_kk`; a parameter's standard
//!    error is `p √C_kk` (delta method); correlations are `C_ij/√(C_ii C_jj)`.
//! 3. **Profile likelihood**: for each parameter, fix it at values stepped out from the optimum
//!    and re-fit the others; the 95 % interval is where `Δχ² = (|r|² − |r*|²)/s²_k` stays below
//!    3.84 (χ²₁ at 95 %), located by regula falsi (Illinois) to |Δχ² − 3.84| < 0.01. Beyond
//!    the crossing the profile is followed on towards the bound (until `Δχ²` passes 400); if
//!    it falls below 3.84 again (a second valley) that side is open too. A
//!    profile that does not stay above 3.84 out to the box is **open**: the parameter is then
//!    *not identifiable* and its interval reaches the bound it could not leave.
//! 4. **Verdict**: identifiable iff both sides of the profile close and no correlation exceeds
//!    0.99 in magnitude; for such a pair the well-determined combination `p_i · p_j^a` (the
//!    eigenvector of the smallest eigenvalue of their 2 × 2 log covariance) is reported. In
//!    words ([`Verdict`]): `identifiable`; `only in combination` (the profile closes, but the
//!    parameter trades off with another: alone it is known to its interval, the combination
//!    far better); `NOT identifiable` (the profile does not close).

use rayon::prelude::*;
use serde::Serialize;

use crate::estimate::lm::{LocalFit, StopReason, minimize};
use crate::estimate::lockstep::run_together;
use crate::estimate::problem::{FitProblem, SimFailure};
use crate::estimate::profile::{Profile, profile_interval};
use crate::estimate::sim_count::{SimCount, Simulations, StageCounts};
use crate::recording::quantization::error_sandwich;

/// Beyond this magnitude of correlation two parameters are not told apart.
pub const MAX_CORRELATION: f64 = 0.99;

/// χ²₁ 95 % quantile.
pub const CHI2_95: f64 = 3.841_458_820_694_124;

/// Beyond the crossing a profile is followed towards its bound until `Δχ²` exceeds this (a
/// second valley would have to fall back through it; re-fits that far out cost seconds each).
pub const FOLLOW_LIMIT: f64 = 400.0;

/// One parameter's result.
#[derive(Debug, Clone, Serialize)]
pub struct ParamResult {
    /// MODEL.md name.
    pub name: String,
    /// Estimate.
    pub estimate: f64,
    /// Standard error (delta method).
    pub std_error: f64,
    /// Profile-likelihood 95 % interval.
    pub ci95: [f64; 2],
    /// Whether each side of the profile closed inside the box.
    pub ci95_closed: [bool; 2],
    /// Identifiable: [`Verdict::Identifiable`].
    pub identifiable: bool,
    /// The verdict.
    pub verdict: Verdict,
    /// Why not, when not.
    pub note: Option<String>,
    /// The profile's points `(value, Δχ²)`, in value order (for plots).
    #[serde(skip)]
    pub profile: Vec<(f64, f64)>,
}

/// What the data say of one parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Both sides of the profile close and no correlation exceeds 0.99.
    Identifiable,
    /// The profile closes, but the parameter trades off with another (|correlation| > 0.99):
    /// alone it is known to its interval, a combination of the two far better.
    OnlyInCombination,
    /// The profile does not close inside the bounds.
    NotIdentifiable,
}

impl Verdict {
    /// The verdict of a parameter whose profile closed on each side as `closed` and whose
    /// largest correlation with another has magnitude `r` (not finite: no covariance, a singular
    /// Jacobian, which leaves some direction free).
    pub fn of(closed: [bool; 2], r: f64) -> Self {
        if closed != [true, true] || !r.is_finite() {
            Verdict::NotIdentifiable
        } else if r > MAX_CORRELATION {
            Verdict::OnlyInCombination
        } else {
            Verdict::Identifiable
        }
    }

    /// As in JSON and `fit.toml`: `identifiable`, `only_in_combination`, `not_identifiable`.
    pub fn id(self) -> &'static str {
        match self {
            Verdict::Identifiable => "identifiable",
            Verdict::OnlyInCombination => "only_in_combination",
            Verdict::NotIdentifiable => "not_identifiable",
        }
    }

    /// In words, for tables and plots.
    pub fn words(self) -> &'static str {
        match self {
            Verdict::Identifiable => "identifiable",
            Verdict::OnlyInCombination => "only in combination",
            Verdict::NotIdentifiable => "NOT identifiable",
        }
    }
}

impl ParamResult {
    /// The verdict with its note, for tables.
    pub fn verdict_with_note(&self) -> String {
        match &self.note {
            Some(note) => format!("{}: {note}", self.verdict.words()),
            None => self.verdict.words().to_string(),
        }
    }
}

/// A combination the data determine when two parameters are not separable.
#[derive(Debug, Clone, Serialize)]
pub struct Combination {
    /// `p_i · p_j^exponent`.
    pub expression: String,
    /// The two parameters `p_i`, `p_j`.
    pub of: [String; 2],
    /// The exponent of `p_j`.
    pub exponent: f64,
    /// Its value.
    pub value: f64,
    /// Relative standard error.
    pub relative_std_error: f64,
}

/// The whole result.
#[derive(Debug, Clone, Serialize)]
pub struct FitResult {
    /// Per parameter.
    pub parameters: Vec<ParamResult>,
    /// Correlation matrix (order of `parameters`).
    pub correlation: Vec<Vec<f64>>,
    /// Covariance of the log estimates (none when the Jacobian is singular).
    pub log_covariance: Option<Vec<Vec<f64>>>,
    /// Per parameter: how much wider than the white-noise likelihood's its interval is made by
    /// the quantized channels' correlated rounding errors (`√(s²_k / s²)`, ≥ 1).
    pub interval_widening: Vec<f64>,
    /// The log estimates.
    #[serde(skip)]
    pub log_estimate: Vec<f64>,
    /// The cost `½|r|²` at the estimate.
    pub cost: f64,
    /// What the user should know: starts that did not converge, and the like.
    pub warnings: Vec<String>,
    /// Reduced χ² `|r|²/(m − n)`.
    pub reduced_chi2: f64,
    /// Lag-1 autocorrelation of the residuals.
    pub residual_autocorrelation: f64,
    /// The variance scale s² of the likelihood `exp(−|r|²/2s²)` (see the module docs); each
    /// parameter's interval uses `s²` times the square of its `interval_widening`.
    pub variance_scale: f64,
    /// Residual count.
    pub residuals: usize,
    /// Starts run, and how many converged to within 1e-6 of the best cost.
    pub starts: usize,
    /// Starts that reached the best cost.
    pub starts_at_best: usize,
    /// RMSE per channel (mm, mbar).
    pub channel_rmse: Vec<(String, f64)>,
    /// Determined combinations of non-separable pairs.
    pub combinations: Vec<Combination>,
    /// The simulations each stage took (what the fit cost; not part of the result's meaning).
    #[serde(skip)]
    pub simulations: StageCounts,
}

/// Tolerance of the fit's LM runs on the predicted decrease, relative to `1 + cost`: a cost
/// within ~1e-9 (1 + cost) of its minimum puts the estimate within ~0.002 standard errors.
pub const FIT_TOL: f64 = 1e-9;

/// Runs LM from log values `theta0` with `fixed` indices held, to tolerance `tol` (see
/// [`FIT_TOL`]); returns (θ*, cost).
pub fn local_fit(
    problem: &FitProblem,
    theta0: Vec<f64>,
    fixed: Vec<usize>,
    tol: f64,
) -> Result<(Vec<f64>, f64), SimFailure> {
    local_fit_capped(problem, theta0, fixed, tol, 100).map(|f| (f.theta, f.cost))
}

/// Iterations a global-stage start may take: starts that reach the optimum take 7–25 (measured
/// on the shared data); one that is still crawling after 50 is in a region where the linear model
/// fails step after step (a stroke end, a bound) and would not win.
pub const START_MAX_ITERS: u64 = 50;

/// [`local_fit`] with at most `max_iters` iterations, with why it stopped.
fn local_fit_capped(
    problem: &FitProblem,
    theta0: Vec<f64>,
    fixed: Vec<usize>,
    tol: f64,
    max_iters: u64,
) -> Result<LocalFit, SimFailure> {
    let (lower, upper) = log_bounds(problem);
    minimize(problem.clone(), theta0, lower, upper, fixed, tol, max_iters)
}

/// The log box: the logarithms of the bounds.
pub(crate) fn log_bounds(problem: &FitProblem) -> (Vec<f64>, Vec<f64>) {
    let ln = |v: &[f64]| v.iter().map(|v| v.ln()).collect();
    (ln(&problem.spec.lower), ln(&problem.spec.upper))
}

/// Latin-hypercube points ([`pouch_sim::random::sampling`]) in the log box (deterministic from
/// `seed`).
pub fn lhs_starts(problem: &FitProblem, count: usize, seed: u64) -> Vec<Vec<f64>> {
    let spec = &problem.spec;
    let mut rng = pouch_sim::random::rng::seeded(seed);
    pouch_sim::random::sampling::latin_hypercube(count, spec.names.len(), &mut rng)
        .into_iter()
        .map(|u| {
            u.iter()
                .enumerate()
                .map(|(d, u)| {
                    let (lo, hi) = (spec.lower[d].ln(), spec.upper[d].ln());
                    lo + u * (hi - lo)
                })
                .collect()
        })
        .collect()
}

/// Fits `problem` with `starts` Latin-hypercube starts plus the given start point: the global
/// stage (`global_stage`), the uncertainty at its best point (`Uncertainty::at`), the
/// profiles (`profiles`) and the verdicts (`verdicts`) — steps 1–4 of the module docs.
pub fn fit(problem: &FitProblem, starts: usize, seed: u64) -> Result<FitResult, SimFailure> {
    let mut stage = StageClock::new(problem);
    let global = global_stage(problem, starts, seed)?;
    let (theta, cost) = (&global.theta, global.cost);
    let global_sims = stage.lap();
    let unc = Uncertainty::at(problem, theta, cost)?;
    let uncertainty_sims = stage.lap();
    let profiles = profiles(problem, theta, cost, &unc)?;
    let profile_sims = stage.lap();
    let (parameters, combinations) = verdicts(problem, theta, &unc, profiles);
    let n = problem.spec.names.len();
    let channel_rmse = problem.channel_rmse_of(&unc.sims);
    let simulations = StageCounts {
        global: global_sims,
        uncertainty: uncertainty_sims,
        profiles: profile_sims,
        verdicts: stage.lap(),
    };
    Ok(FitResult {
        parameters,
        correlation: unc.corr,
        log_covariance: unc.cov.map(|c| {
            (0..n)
                .map(|a| (0..n).map(|b| c[(a, b)]).collect())
                .collect()
        }),
        interval_widening: unc.scales.iter().map(|v| (v / unc.s2).sqrt()).collect(),
        log_estimate: theta.clone(),
        cost,
        warnings: global.warnings,
        reduced_chi2: 2.0 * cost / unc.dof,
        residual_autocorrelation: unc.rho1,
        variance_scale: unc.s2,
        residuals: problem.len(),
        starts: global.simulated,
        starts_at_best: global.starts_at_best,
        channel_rmse,
        combinations,
        simulations,
    })
}

/// The simulations of a problem since the last lap.
struct StageClock<'a> {
    count: &'a SimCount,
    last: Simulations,
}

impl<'a> StageClock<'a> {
    fn new(problem: &'a FitProblem) -> Self {
        Self {
            count: &problem.count,
            last: problem.count.read(),
        }
    }

    /// The simulations since the last lap (or the start).
    fn lap(&mut self) -> Simulations {
        let now = self.count.read();
        let since = now - self.last;
        self.last = now;
        since
    }
}

/// The global stage's outcome: the best start's optimum and what the starts say.
struct GlobalStage {
    /// The best optimum (log values).
    theta: Vec<f64>,
    /// Its cost `½|r|²`.
    cost: f64,
    /// Starts that could be simulated (converged or not).
    simulated: usize,
    /// Starts within 1e-6 of the best cost.
    starts_at_best: usize,
    /// Starts that did not converge or could not be simulated.
    warnings: Vec<String>,
}

/// Step 1: LM from the given start and `starts` Latin-hypercube starts, all together, their
/// simulations pooled into full four-lane batches ([`crate::estimate::lockstep`]: the same
/// runs as one by one, in fewer batches); the best wins. An error when no start can be
/// simulated.
fn global_stage(problem: &FitProblem, starts: usize, seed: u64) -> Result<GlobalStage, SimFailure> {
    let mut points = vec![
        problem
            .spec
            .names
            .iter()
            .map(|nm| crate::model_value(&problem.spec.base, nm).ln())
            .collect::<Vec<f64>>(),
    ];
    points.extend(lhs_starts(problem, starts, seed));
    let (lower, upper) = log_bounds(problem);
    let results: Vec<Result<LocalFit, SimFailure>> = run_together(problem, points, |p, start| {
        let (lower, upper) = (lower.clone(), upper.clone());
        minimize(p, start, lower, upper, Vec::new(), FIT_TOL, START_MAX_ITERS)
    });
    let ok: Vec<&LocalFit> = results.iter().filter_map(|r| r.as_ref().ok()).collect();
    let best = ok
        .iter()
        .copied()
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .ok_or_else(|| {
            results
                .iter()
                .find_map(|r| r.as_ref().err().cloned())
                .expect("some result")
        })?;
    let cost = best.cost;
    let starts_at_best = ok
        .iter()
        .filter(|f| (f.cost - cost).abs() <= 1e-6 * cost.max(1e-300) + 1e-9)
        .count();
    let mut warnings = start_warnings(&ok, best.stop);
    if ok.len() < results.len() {
        warnings.push(format!(
            "{} of {} starts could not be simulated",
            results.len() - ok.len(),
            results.len()
        ));
    }
    Ok(GlobalStage {
        theta: best.theta.clone(),
        cost,
        simulated: ok.len(),
        starts_at_best,
        warnings,
    })
}

/// Step 2: the likelihood's scale and the estimate's covariance at the optimum.
struct Uncertainty {
    /// Degrees of freedom `max(m − n, 1)`.
    dof: f64,
    /// Lag-1 autocorrelation of the residuals, clamped into [0, 0.98].
    rho1: f64,
    /// The white-noise variance scale `s²`.
    s2: f64,
    /// Per parameter: `s²_k = max(C_kk / H⁻¹_kk, s²)`.
    scales: Vec<f64>,
    /// The log covariance (none when the Jacobian is singular or it is not finite).
    cov: Option<nalgebra::DMatrix<f64>>,
    /// Correlations (NaN without a covariance).
    corr: Vec<Vec<f64>>,
    /// Standard errors of the log parameters (∞ without a covariance).
    se_log: Vec<f64>,
    /// The simulations at the optimum (one per recording).
    sims: Vec<Vec<[f64; 4]>>,
}

impl Uncertainty {
    /// At the optimum `theta` of cost `cost`: `s²` from the reduced χ² and ρ₁, the sandwich
    /// `χ² H⁻¹ B H⁻¹` of the quantized channels' rounding errors
    /// ([`crate::recording::quantization`]), each parameter's scale never below `s²`, and the
    /// covariance with the sandwich's correlations and the diagonal `s²_k H⁻¹_kk`.
    fn at(problem: &FitProblem, theta: &[f64], cost: f64) -> Result<Self, SimFailure> {
        let n = theta.len();
        let dof = (problem.len().saturating_sub(n)).max(1) as f64;
        let sims = problem.simulate(&problem.params(theta)?)?;
        let r = problem.weighted(&sims);
        let rho1 = lag1_autocorrelation(&r).clamp(0.0, 0.98);
        let chi2_scale = (2.0 * cost / dof).max(1.0);
        let s2 = chi2_scale * (1.0 + rho1) / (1.0 - rho1);
        let j = problem.jacobian(theta)?;
        let jtj = j.transpose() * &j;
        let h_inv = jtj.clone().try_inverse();
        let sandwich = h_inv.as_ref().map(|hi| {
            let b = error_sandwich(&j, &problem.channels(&sims));
            let c = hi * b * hi * chi2_scale;
            // Symmetric to rounding (the product is not quite).
            (&c + c.transpose()) * 0.5
        });
        let scales: Vec<f64> = (0..n)
            .map(|k| match (&h_inv, &sandwich) {
                (Some(hi), Some(sw)) if hi[(k, k)] > 0.0 && sw[(k, k)].is_finite() => {
                    (sw[(k, k)] / hi[(k, k)]).max(s2)
                }
                _ => s2,
            })
            .collect();
        let cov = match (&h_inv, &sandwich) {
            (Some(hi), Some(sw)) => Some(nalgebra::DMatrix::from_fn(n, n, |a, b| {
                let ra = (scales[a] * hi[(a, a)] / sw[(a, a)]).sqrt();
                let rb = (scales[b] * hi[(b, b)] / sw[(b, b)]).sqrt();
                sw[(a, b)] * ra * rb
            }))
            .filter(|c| c.iter().all(|v| v.is_finite())),
            _ => None,
        };
        let mut corr = vec![vec![f64::NAN; n]; n];
        let mut se_log = vec![f64::INFINITY; n];
        if let Some(c) = &cov {
            for a in 0..n {
                se_log[a] = c[(a, a)].max(0.0).sqrt();
                for b in 0..n {
                    corr[a][b] = c[(a, b)] / (c[(a, a)] * c[(b, b)]).sqrt();
                }
            }
        }
        Ok(Self {
            dof,
            rho1,
            s2,
            scales,
            cov,
            corr,
            se_log,
            sims,
        })
    }

    /// The covariance's first-order response of the log parameters to `θ_k`, `C_jk / C_kk`
    /// (the unit vector of `k` without a covariance): the profile's first predictor.
    fn slope(&self, k: usize) -> Vec<f64> {
        let n = self.scales.len();
        (0..n)
            .map(|j| match &self.cov {
                Some(c) if c[(k, k)] > 0.0 && j != k => c[(j, k)] / c[(k, k)],
                _ => f64::from(u8::from(j == k)),
            })
            .collect()
    }
}

/// Step 3: every parameter's profile ([`profile_interval`]), in parallel over parameters.
fn profiles(
    problem: &FitProblem,
    theta: &[f64],
    cost: f64,
    unc: &Uncertainty,
) -> Result<Vec<Profile>, SimFailure> {
    (0..theta.len())
        .into_par_iter()
        .map(|k| {
            let slope = unc.slope(k);
            profile_interval(
                problem,
                theta,
                cost,
                unc.scales[k],
                k,
                unc.se_log[k],
                &slope,
            )
        })
        .collect::<Vec<_>>()
        .into_iter()
        .collect()
}

/// Step 4: each parameter's result with its verdict and note, and the combinations the data
/// determine for the pairs that trade off.
fn verdicts(
    problem: &FitProblem,
    theta: &[f64],
    unc: &Uncertainty,
    profiles: Vec<Profile>,
) -> (Vec<ParamResult>, Vec<Combination>) {
    let n = theta.len();
    let names = &problem.spec.names;
    let mut combinations = Vec::new();
    let parameters = profiles
        .into_iter()
        .enumerate()
        .map(|(k, (ci, closed, profile))| {
            let worst = (0..n)
                .filter(|&b| b != k)
                .map(|b| (b, unc.corr[k][b].abs()))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            let r_worst = worst.map_or(0.0, |(_, r)| r);
            let verdict = Verdict::of(closed, r_worst);
            let mut note = open_side_note(closed);
            if !r_worst.is_finite() {
                note = Some(
                    "the Jacobian is singular (no covariance): the data leave some combination of the parameters free".into(),
                );
            } else if let Some((b, r)) = worst
                && r > MAX_CORRELATION
            {
                note = Some(format!(
                    "trades off with `{}` (correlation {:.3})",
                    names[b], unc.corr[k][b]
                ));
                if k < b
                    && let Some(c) = &unc.cov
                {
                    combinations.push(combination(problem, theta, c, k, b));
                }
            }
            // A profile much wider than the Jacobian's ±1.96 se means the cost is far from
            // quadratic there: say so, so that the standard error is not read as the precision.
            let identifiable = verdict == Verdict::Identifiable;
            if identifiable && (ci[1].ln() - ci[0].ln()) > 4.0 * 1.96 * unc.se_log[k] {
                note = Some("profile interval much wider than ±1.96 standard errors: the standard error understates the uncertainty".into());
            }
            let estimate = theta[k].exp();
            ParamResult {
                name: names[k].clone(),
                estimate,
                std_error: estimate * unc.se_log[k],
                ci95: ci,
                ci95_closed: closed,
                identifiable,
                verdict,
                note,
                profile,
            }
        })
        .collect();
    (parameters, combinations)
}

/// The note of a profile that did not close on a side (`closed` below, above), if any.
fn open_side_note(closed: [bool; 2]) -> Option<String> {
    let side = match closed {
        [true, true] => return None,
        [false, false] => "either side",
        [false, true] => "below",
        [true, false] => "above",
    };
    Some(format!(
        "profile does not close inside the bounds or cannot be followed ({side}): the data do not bound it"
    ))
}

/// What the starts' stops say: a warning when the best did not converge, and a count of the
/// others that did not.
fn start_warnings(starts: &[&LocalFit], best: StopReason) -> Vec<String> {
    let mut out = Vec::new();
    if best != StopReason::Converged {
        out.push(format!(
            "the best start did not converge ({}): the estimate may not be a minimum; try more \
             --starts or another start (--params)",
            best.words()
        ));
    }
    let stalled: Vec<&str> = starts
        .iter()
        .filter(|f| f.stop != StopReason::Converged)
        .map(|f| f.stop.words())
        .collect();
    if !stalled.is_empty() {
        let mut kinds: Vec<&str> = stalled.clone();
        kinds.sort_unstable();
        kinds.dedup();
        out.push(format!(
            "{} of {} starts did not converge ({})",
            stalled.len(),
            starts.len(),
            kinds.join("; ")
        ));
    }
    out
}

/// Lag-1 autocorrelation of a residual vector.
pub fn lag1_autocorrelation(r: &[f64]) -> f64 {
    let n = r.len() as f64;
    let mean = r.iter().sum::<f64>() / n;
    let var: f64 = r.iter().map(|v| (v - mean) * (v - mean)).sum();
    if var == 0.0 {
        return 0.0;
    }
    r.windows(2)
        .map(|w| (w[0] - mean) * (w[1] - mean))
        .sum::<f64>()
        / var
}

fn combination(
    problem: &FitProblem,
    theta: &[f64],
    c: &nalgebra::DMatrix<f64>,
    i: usize,
    j: usize,
) -> Combination {
    let m = nalgebra::Matrix2::new(c[(i, i)], c[(i, j)], c[(j, i)], c[(j, j)]);
    let eig = m.symmetric_eigen();
    let k = if eig.eigenvalues[0] < eig.eigenvalues[1] {
        0
    } else {
        1
    };
    let v = eig.eigenvectors.column(k);
    let a = v[1] / v[0];
    let log_value = theta[i] + a * theta[j];
    // Variance of v·θ/v0 = λ_min / v0².
    let sd = (eig.eigenvalues[k].max(0.0)).sqrt() / v[0].abs();
    Combination {
        expression: format!(
            "{} · {}^{:.4}",
            problem.spec.names[i], problem.spec.names[j], a
        ),
        of: [problem.spec.names[i].clone(), problem.spec.names[j].clone()],
        exponent: a,
        value: log_value.exp(),
        relative_std_error: sd,
    }
}

#[cfg(test)]
mod tests {
    use super::Verdict;

    #[test]
    fn verdicts_follow_the_profile_and_the_correlation() {
        assert_eq!(Verdict::of([true, true], 0.5), Verdict::Identifiable);
        assert_eq!(Verdict::of([true, true], 0.999), Verdict::OnlyInCombination);
        assert_eq!(Verdict::of([true, false], 0.999), Verdict::NotIdentifiable);
        assert_eq!(Verdict::of([false, true], 0.5), Verdict::NotIdentifiable);
        assert_eq!(
            Verdict::of([true, true], f64::NAN),
            Verdict::NotIdentifiable
        );
    }
}
