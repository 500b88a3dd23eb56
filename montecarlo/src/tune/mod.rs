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

#[cfg(test)]
mod tests {
    use std::sync::atomic::AtomicBool;

    use pouch_sim::RunStatus;

    use super::objective::CandidateFigures;
    use super::search::{SearchSettings, search};
    use super::settings::{GainRange, Objective, TuneSettings};

    /// A known-answer robust problem through the objective and the search: the sampled loop
    /// `x_{k+1} = (a_i − b K) x_k` from `x_0 = 1` with `b = 0.5` and `a_i` spread evenly over
    /// [1.1, 1.3] on 100 samples (an unstable plant, a P gain `K ∈ [0.1, 10]` on a log scale).
    /// A sample's cost is `Σ x_k² = 1 / (1 − r_i²)`, `r_i = |a_i − b K|` (diverged for
    /// `r_i ≥ 1`), increasing in `r_i`, so the p95 cost is least where the p95 of `|a_i − bK|`
    /// is: at the centre of the symmetric spread, `b K = 1.2`, **K* = 2.4**. With a chance
    /// constraint that a sample is ok only while `a_i − b K > −0.05` (all of 100 must be for
    /// the Clopper–Pearson lower bound to reach 0.95), the optimum moves to the constraint's
    /// edge, `b K < a_min + 0.05` with the least sample `a_min = 1.101`: **K* → 2.302⁻**.
    fn problem(edge: Option<f64>) -> impl Fn(&[f64]) -> (f64, f64) + Sync {
        let settings = TuneSettings {
            objective: Objective::Quantile(0.95),
            min_fraction_ok: 0.95,
            confidence: 0.95,
            budget: 60,
            starts: 4,
            validation_factor: 4,
            prune_rho: None,
            controllers: Vec::new(),
        };
        let range = GainRange {
            name: "k".into(),
            low: 0.1,
            high: 10.0,
            log: true,
        };
        move |u: &[f64]| {
            let k = range.at(u[0]);
            let n = 100;
            let (mut cost, mut n_ok, mut n_div) = (Vec::new(), 0, 0);
            for i in 0..n {
                let a = 1.1 + 0.2 * (i as f64 + 0.5) / n as f64;
                let r = (a - 0.5 * k).abs();
                if r >= 1.0 {
                    n_div += 1;
                    cost.push(f64::INFINITY);
                    continue;
                }
                cost.push(1.0 / (1.0 - r * r));
                if edge.is_none_or(|e| a - 0.5 * k > -e) {
                    n_ok += 1;
                }
            }
            let counts = RunStatus::ALL
                .iter()
                .map(|s| match s {
                    RunStatus::Ok => n_ok,
                    RunStatus::Diverged => n_div,
                    RunStatus::Saturated => n - n_ok - n_div,
                    _ => 0,
                })
                .collect();
            let f = CandidateFigures::from_parts(n, n_ok, counts, cost, &settings);
            (f.cost, k)
        }
    }

    #[test]
    fn the_robust_optimum_of_a_sampled_p_loop_is_found_with_and_without_the_constraint() {
        let never = AtomicBool::new(false);
        let settings = SearchSettings {
            budget: 60,
            starts: 4,
            seed: 3,
        };
        // From K = 1 (u = position of 1 in [0.1, 10] = 0.5).
        let r = search(1, Some(vec![0.5]), settings, &never, &problem(None));
        let k = r.evaluations[r.best].figures;
        assert!((k / 2.4 - 1.0).abs() < 0.005, "K = {k}, want 2.4 ± 0.5 %");
        let r = search(1, Some(vec![0.5]), settings, &never, &problem(Some(0.05)));
        let k = r.evaluations[r.best].figures;
        let edge = 2.0 * (1.101 + 0.05);
        assert!(k < edge && k > edge * 0.99, "K = {k}, want {edge} − ≤ 1 %");
    }
}
