//! The robust objective of one candidate: its figures over the N common samples and the cost
//! the search minimises.
//!
//! Over the candidate's runs on the samples (every candidate on the same samples: common
//! random numbers): the status counts, the fraction ok `k/n` with its Clopper–Pearson interval
//! at the `[tune] confidence`, and the RMSE quantiles over **all** the samples, a diverged
//! run's RMSE counting as +∞ (so a p95 is finite only while fewer than 5 % diverge). The
//! chance constraint holds when the interval's lower end is ≥ `min_fraction_ok`.
//!
//! The cost orders candidates lexicographically, which is all Nelder–Mead needs (it only
//! compares costs): a feasible candidate costs its objective `J` (mm, < [`INFEASIBLE`]); an
//! infeasible one `INFEASIBLE · (1 + shortfall) + min(J, TIE_CAP)` with `shortfall =
//! min_fraction_ok − lower bound ∈ (0, 1]`, so that any feasible candidate beats any
//! infeasible one, among the infeasible the one closer to the constraint wins, and between
//! equally short ones (all samples failing, say) the lower objective does — without it the
//! infeasible region is a plateau on which the simplex stops at once. A candidate pruned by
//! its spectral radius `ρ` costs `INFEASIBLE · (2 + ρ)`, worse than any simulated one. The
//! figures, not the cost, are what the outputs report.

use pouch_sim::RunStatus;
use pouch_sim::run::closed_loop::RunOutcome;

use crate::sampling::special::clopper_pearson;
use crate::study::stats::quantile;
use crate::tune::settings::{Objective, TuneSettings};

/// The cost offset of infeasible candidates (far above any RMSE in mm).
pub const INFEASIBLE: f64 = 1e9;

/// The most an infeasible candidate's objective adds to its cost, mm: below the step of one
/// more ok sample in `INFEASIBLE · shortfall` for up to about a million samples.
pub const TIE_CAP: f64 = 100.0;

/// What one candidate's runs on the samples give.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateFigures {
    /// Samples run (0 when pruned).
    pub n: u64,
    /// Runs per status, in [`RunStatus::ALL`] order.
    pub status_counts: Vec<u64>,
    /// Clopper–Pearson interval of the fraction ok.
    pub fraction_ok_ci: (f64, f64),
    /// Median RMSE over all samples (diverged = +∞), mm.
    pub rmse_p50_mm: f64,
    /// 95th percentile of the same, mm.
    pub rmse_p95_mm: f64,
    /// The `[tune] objective` of the same, mm.
    pub objective_mm: f64,
    /// Whether the chance constraint holds.
    pub feasible: bool,
    /// The search's cost (see the module documentation).
    pub cost: f64,
    /// The sorted RMSE of every sample, mm (diverged = +∞), for plots and paired figures.
    pub rmse_sorted_mm: Vec<f64>,
}

impl CandidateFigures {
    /// The figures of `outcomes` (one per sample) under `settings`.
    pub fn of(outcomes: &[RunOutcome], settings: &TuneSettings) -> Self {
        let n = outcomes.len() as u64;
        let status_counts: Vec<u64> = RunStatus::ALL
            .iter()
            .map(|s| outcomes.iter().filter(|o| o.status == *s).count() as u64)
            .collect();
        let n_ok = outcomes
            .iter()
            .filter(|o| o.status == RunStatus::Ok)
            .count() as u64;
        let rmse: Vec<f64> = outcomes
            .iter()
            .map(|o| {
                if o.status == RunStatus::Diverged || !o.metrics.rmse_mm.is_finite() {
                    f64::INFINITY
                } else {
                    o.metrics.rmse_mm
                }
            })
            .collect();
        Self::from_parts(n, n_ok, status_counts, rmse, settings)
    }

    /// The figures of `n` runs with `n_ok` ok, the given status counts and RMSE per sample.
    pub fn from_parts(
        n: u64,
        n_ok: u64,
        status_counts: Vec<u64>,
        mut rmse: Vec<f64>,
        settings: &TuneSettings,
    ) -> Self {
        rmse.sort_by(f64::total_cmp);
        let q = |p: f64| {
            if rmse.is_empty() {
                f64::NAN
            } else {
                quantile_inf(&rmse, p)
            }
        };
        let objective_mm = match settings.objective {
            Objective::Quantile(p) => q(p),
            Objective::Mean => rmse.iter().sum::<f64>() / rmse.len() as f64,
        };
        let ci = clopper_pearson(n_ok, n, 1.0 - settings.confidence);
        let shortfall = settings.min_fraction_ok - ci.0;
        let feasible = n > 0 && shortfall <= 0.0;
        let cost = if feasible && objective_mm.is_finite() {
            objective_mm
        } else {
            let tie = if objective_mm.is_nan() {
                TIE_CAP
            } else {
                objective_mm.min(TIE_CAP)
            };
            INFEASIBLE * (1.0 + shortfall.clamp(f64::EPSILON, 1.0)) + tie
        };
        Self {
            n,
            status_counts,
            fraction_ok_ci: ci,
            rmse_p50_mm: q(0.5),
            rmse_p95_mm: q(0.95),
            objective_mm,
            feasible: feasible && objective_mm.is_finite(),
            cost,
            rmse_sorted_mm: rmse,
        }
    }

    /// A candidate not simulated because its predicted spectral radius `rho` is above the
    /// pruning threshold.
    pub fn pruned(rho: f64) -> Self {
        Self {
            n: 0,
            status_counts: vec![0; RunStatus::ALL.len()],
            fraction_ok_ci: (f64::NAN, f64::NAN),
            rmse_p50_mm: f64::NAN,
            rmse_p95_mm: f64::NAN,
            objective_mm: f64::NAN,
            feasible: false,
            cost: INFEASIBLE * (2.0 + rho.min(1e6)),
            rmse_sorted_mm: Vec::new(),
        }
    }

    /// Runs with status `s`.
    pub fn count(&self, s: RunStatus) -> u64 {
        RunStatus::ALL
            .iter()
            .position(|x| *x == s)
            .map_or(0, |i| self.status_counts[i])
    }

    /// The fraction ok.
    pub fn fraction_ok(&self) -> f64 {
        self.count(RunStatus::Ok) as f64 / self.n.max(1) as f64
    }
}

/// The type-7 quantile of sorted values that may end in +∞: +∞ where the interpolation
/// reaches an infinite value (the arithmetic would give NaN for ∞ − ∞).
fn quantile_inf(sorted: &[f64], p: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * p;
    let hi = sorted[(h.ceil() as usize).min(sorted.len() - 1)];
    if hi.is_infinite() {
        // Exactly on a finite order statistic is still finite.
        let lo = sorted[h.floor() as usize];
        return if h.fract() == 0.0 { lo } else { f64::INFINITY };
    }
    quantile(sorted, p)
}

/// The least sample count whose all-ok outcome can meet the chance constraint: the smallest
/// `n` with Clopper–Pearson lower bound of `n/n` (that is `(α/2)^(1/n)`) ≥ `min_fraction_ok`.
pub fn least_samples(settings: &TuneSettings) -> u64 {
    if settings.min_fraction_ok <= 0.0 {
        return 1;
    }
    let half_alpha = (1.0 - settings.confidence) / 2.0;
    // (α/2)^(1/n) ≥ m  ⇔  n ≥ ln(α/2) / ln m.
    let n = (half_alpha.ln() / settings.min_fraction_ok.ln()).ceil() as u64;
    // Guard the rounding: step to the first n the interval itself accepts.
    (n.saturating_sub(1).max(1)..)
        .find(|&n| clopper_pearson(n, n, 1.0 - settings.confidence).0 >= settings.min_fraction_ok)
        .expect("a large enough n exists")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tune::settings::DEFAULT_BUDGET;

    fn settings(objective: Objective) -> TuneSettings {
        TuneSettings {
            objective,
            min_fraction_ok: 0.95,
            confidence: 0.95,
            budget: DEFAULT_BUDGET,
            starts: 0,
            validation_factor: 4,
            prune_rho: None,
            controllers: Vec::new(),
        }
    }

    fn counts(ok: u64, diverged: u64) -> Vec<u64> {
        RunStatus::ALL
            .iter()
            .map(|s| match s {
                RunStatus::Ok => ok,
                RunStatus::Diverged => diverged,
                _ => 0,
            })
            .collect()
    }

    #[test]
    fn the_objective_is_the_quantile_over_every_sample_and_the_constraint_its_lower_bound() {
        let s = settings(Objective::Quantile(0.95));
        // 100 ok runs with RMSE 1..100 µm: p95 (type 7) = 95.05 µm; 100/100 ok has the lower
        // bound 0.025^(1/100) = 0.9638 ≥ 0.95.
        let rmse: Vec<f64> = (1..=100).rev().map(|i| i as f64 * 1e-3).collect();
        let f = CandidateFigures::from_parts(100, 100, counts(100, 0), rmse.clone(), &s);
        assert!(
            (f.objective_mm - 0.09505).abs() < 1e-12,
            "{}",
            f.objective_mm
        );
        assert!((f.fraction_ok_ci.0 - 0.025f64.powf(0.01)).abs() < 1e-9);
        assert!(f.feasible);
        assert_eq!(f.cost, f.objective_mm);
        // One failure in 100: lower bound 0.9455 < 0.95, infeasible however small its RMSE,
        // and costlier than any feasible candidate.
        let g = CandidateFigures::from_parts(100, 99, counts(99, 0), rmse, &s);
        assert!(!g.feasible);
        assert!(g.cost > INFEASIBLE && g.cost < 2.0 * INFEASIBLE);
        // Ten of 100 diverged: their RMSE is +∞ and so is the p95.
        let mut r: Vec<f64> = (1..=90).map(|i| i as f64 * 1e-3).collect();
        r.extend([f64::INFINITY; 10]);
        let h = CandidateFigures::from_parts(100, 90, counts(90, 10), r, &s);
        assert_eq!(h.rmse_p95_mm, f64::INFINITY);
        assert!((h.rmse_p50_mm - 0.0505).abs() < 1e-12);
        assert!(h.cost > g.cost, "further from the constraint costs more");
        // Equally short of it (every sample failing), the lower objective costs less.
        let all_bad = |scale: f64| {
            let r: Vec<f64> = (1..=100).map(|i| scale * i as f64).collect();
            CandidateFigures::from_parts(100, 0, counts(0, 0), r, &s).cost
        };
        assert!(all_bad(1e-3) < all_bad(2e-3));
        assert!(
            all_bad(1e3) > h.cost,
            "capped, never below a nearer candidate"
        );
        assert!(CandidateFigures::pruned(1.2).cost > h.cost);
    }

    #[test]
    fn the_least_sample_count_is_where_all_ok_first_passes() {
        let s = settings(Objective::Mean);
        // (0.025)^(1/n) ≥ 0.95 ⇔ n ≥ ln 0.025 / ln 0.95 = 71.9.
        assert_eq!(least_samples(&s), 72);
        assert!(clopper_pearson(71, 71, 0.05).0 < 0.95);
        assert!(clopper_pearson(72, 72, 0.05).0 >= 0.95);
    }
}
