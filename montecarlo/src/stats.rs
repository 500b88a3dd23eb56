//! Aggregate statistics of a Monte-Carlo study: per controller and per pair of controllers.
//!
//! - fraction ok with its exact (Clopper–Pearson) 95 % interval;
//! - over the runs that did **not diverge** (every status but `diverged`: an oscillating or
//!   poorly tracking run still has an error to measure), and beside them over the `ok` runs
//!   only: mean, sample standard deviation (n − 1), quantiles p50, p90, p95, p99 by linear
//!   interpolation between order statistics (`h = (n − 1) p`, Hyndman–Fan type 7, the default
//!   of NumPy and R), and the maximum. NaN only where no run qualifies (and the sd of a single
//!   run); [`ControllerSummary::note`] says which;
//! - per pair (a, b), over the samples where neither diverged, and beside it over those where
//!   both are ok: the mean RMSE difference a − b with a 95 % Student-t interval, and the
//!   fractions of samples where each is strictly better.

use pouch_sim::RunStatus;

use crate::special::{clopper_pearson, t_quantile};

/// The metrics a summary covers, by column name.
pub const METRICS: [&str; 5] = [
    "rmse_mm",
    "mae_mm",
    "max_error_mm",
    "peak_p1_mbar",
    "peak_p2_mbar",
];

/// What the statistics need of one (sample, controller) run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunFigures {
    /// Sample index.
    pub sample: u64,
    /// Controller position in the study.
    pub controller: usize,
    /// Its status.
    pub status: RunStatus,
    /// The [`METRICS`], in order.
    pub metrics: [f64; 5],
}

impl RunFigures {
    /// From a run's status and §7 metrics.
    pub fn new(sample: u64, controller: usize, status: RunStatus, m: &pouch_sim::Metrics) -> Self {
        Self {
            sample,
            controller,
            status,
            metrics: [
                m.rmse_mm,
                m.mae_mm,
                m.max_error_mm,
                m.peak_p1_mbar,
                m.peak_p2_mbar,
            ],
        }
    }
}

/// The figures of every run of a study, column by column: a status byte and five metrics a run
/// (41 bytes). The runs themselves stream to `runs.parquet`; this is all that stays in memory,
/// as little as exact quantiles allow, and [`Figures::statistics`] sorts the columns in place.
#[derive(Debug, Clone, PartialEq)]
pub struct Figures {
    last_sample: Option<u64>,
    status: Vec<Vec<RunStatus>>,
    /// `[controller][metric][sample]`.
    metrics: Vec<[Vec<f64>; 5]>,
}

/// A run out of (sample, controller) order: every sample needs every controller, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct OutOfOrder {
    /// The offending run's sample.
    pub sample: u64,
    /// Its controller position (0-based).
    pub controller: usize,
}

/// What a study's figures say: per controller, per pair, and the RMSEs of the runs that did
/// not diverge (sorted) that the histograms draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Statistics {
    /// Per controller.
    pub summaries: Vec<ControllerSummary>,
    /// Per pair of controllers.
    pub pairs: Vec<PairedSummary>,
    /// Per controller, the RMSE of its runs that did not diverge, ascending, mm.
    pub rmse: Vec<Vec<f64>>,
}

impl Figures {
    /// Room for `samples` samples of `controllers` controllers.
    pub fn with_capacity(controllers: usize, samples: usize) -> Self {
        Self {
            last_sample: None,
            status: (0..controllers)
                .map(|_| Vec::with_capacity(samples))
                .collect(),
            metrics: (0..controllers)
                .map(|_| std::array::from_fn(|_| Vec::with_capacity(samples)))
                .collect(),
        }
    }

    /// Adds a run; runs come sample by sample, each with every controller in order.
    pub fn push(&mut self, r: RunFigures) -> Result<(), OutOfOrder> {
        let c = r.controller;
        let done = self.complete_samples();
        let in_order = c < self.status.len()
            && if c == 0 {
                self.status.iter().all(|s| s.len() == done)
            } else {
                self.status[c].len() == done && self.last_sample == Some(r.sample)
            };
        if !in_order {
            return Err(OutOfOrder {
                sample: r.sample,
                controller: c,
            });
        }
        self.last_sample = Some(r.sample);
        self.status[c].push(r.status);
        for (column, v) in self.metrics[c].iter_mut().zip(r.metrics) {
            column.push(v);
        }
        Ok(())
    }

    /// Number of controllers.
    pub fn controllers(&self) -> usize {
        self.status.len()
    }

    /// Number of complete samples (every controller run).
    pub fn complete_samples(&self) -> usize {
        self.status.iter().map(Vec::len).min().unwrap_or(0)
    }

    /// The summaries and paired comparisons.
    pub fn statistics(self) -> Statistics {
        let pairs = paired(&self);
        let summaries: Vec<ControllerSummary> =
            (0..self.controllers()).map(|c| self.summarize(c)).collect();
        let rmse = (0..self.controllers())
            .map(|c| {
                let mut v = self.values(c, 0, |st| st != RunStatus::Diverged);
                v.sort_by(f64::total_cmp);
                v
            })
            .collect();
        Statistics {
            summaries,
            pairs,
            rmse,
        }
    }

    /// Controller `c`'s values of metric `k` over the runs whose status `keep` accepts.
    fn values(&self, c: usize, k: usize, keep: impl Fn(RunStatus) -> bool) -> Vec<f64> {
        self.status[c]
            .iter()
            .zip(&self.metrics[c][k])
            .filter(|(st, _)| keep(**st))
            .map(|(_, v)| *v)
            .collect()
    }

    /// Controller `c`'s summary.
    fn summarize(&self, c: usize) -> ControllerSummary {
        let status = &self.status[c];
        let n = status.len() as u64;
        let count = |st: RunStatus| status.iter().filter(|&&r| r == st).count() as u64;
        let n_ok = count(RunStatus::Ok);
        let n_failed = RunStatus::FAILURES.map(count);
        let over = |keep: &dyn Fn(RunStatus) -> bool| -> Vec<MetricStats> {
            (0..METRICS.len())
                .map(|k| metric_stats(&mut self.values(c, k, keep)))
                .collect()
        };
        ControllerSummary {
            index: c,
            n,
            n_ok,
            n_failed,
            n_not_diverged: n - n_failed[0],
            fraction_ok: if n == 0 {
                f64::NAN
            } else {
                n_ok as f64 / n as f64
            },
            fraction_ok_ci95: clopper_pearson(n_ok, n, 0.05),
            metrics: over(&|st| st != RunStatus::Diverged),
            metrics_ok: over(&|st| st == RunStatus::Ok),
        }
    }
}

/// Distribution figures of one metric.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MetricStats {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation.
    pub sd: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

/// Summary of one controller.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ControllerSummary {
    /// Position in the study.
    pub index: usize,
    /// Runs.
    pub n: u64,
    /// Runs with status ok.
    pub n_ok: u64,
    /// Runs per failing status: diverged, oscillating, saturated, poor tracking
    /// ([`RunStatus::FAILURES`]).
    pub n_failed: [u64; 4],
    /// Runs that did not diverge (the main statistics' sample).
    pub n_not_diverged: u64,
    /// n_ok / n.
    pub fraction_ok: f64,
    /// Clopper–Pearson 95 % interval of the fraction ok.
    pub fraction_ok_ci95: (f64, f64),
    /// Per metric, in [`METRICS`] order, over the runs that did not diverge (NaN where every
    /// run diverged).
    pub metrics: Vec<MetricStats>,
    /// The same over the ok runs only (NaN where no run is ok).
    pub metrics_ok: Vec<MetricStats>,
}

impl ControllerSummary {
    /// Why some statistics are NaN, in words (none when every figure is a number).
    pub fn note(&self) -> Option<String> {
        let none_ok = "no run is ok: the ok-only statistics are NaN";
        let single =
            |n: u64, what: &str| (n == 1).then(|| format!("a single {what} run: its sd is NaN"));
        let notes: Vec<String> = if self.n == 0 {
            vec!["no run: every statistic is NaN".into()]
        } else if self.n_not_diverged == 0 {
            vec!["every run diverged: no statistic of the error (NaN)".into()]
        } else {
            [
                (self.n_ok == 0).then(|| none_ok.to_string()),
                single(self.n_not_diverged, "non-diverged"),
                single(self.n_ok, "ok"),
            ]
            .into_iter()
            .flatten()
            .collect()
        };
        (!notes.is_empty()).then(|| notes.join("; "))
    }
}

/// Paired comparison of two controllers on the same samples.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PairedSummary {
    /// First controller.
    pub a: usize,
    /// Second controller.
    pub b: usize,
    /// Over the samples where neither diverged.
    pub not_diverged: Comparison,
    /// Over the samples where both are ok.
    pub ok: Comparison,
}

/// RMSE(a) − RMSE(b) over a set of paired samples.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Paired samples.
    pub n_pairs: u64,
    /// Mean of RMSE(a) − RMSE(b), mm.
    pub mean_rmse_diff_mm: f64,
    /// Its 95 % interval, mm.
    pub ci95_mm: (f64, f64),
    /// Fraction of pairs where a has the lower RMSE.
    pub fraction_a_wins: f64,
    /// Fraction of pairs where b has the lower RMSE.
    pub fraction_b_wins: f64,
}

/// Type-7 quantile of sorted data.
pub fn quantile(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * p;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// Mean, sd, quantiles and max of `values` (any order).
pub fn metric_stats(values: &mut [f64]) -> MetricStats {
    values.sort_by(f64::total_cmp);
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = if values.len() > 1 {
        values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0)
    } else {
        f64::NAN
    };
    MetricStats {
        mean,
        sd: var.sqrt(),
        p50: quantile(values, 0.5),
        p90: quantile(values, 0.9),
        p95: quantile(values, 0.95),
        p99: quantile(values, 0.99),
        max: values.last().copied().unwrap_or(f64::NAN),
    }
}

/// Paired comparisons of every pair of controllers over the samples.
fn paired(figures: &Figures) -> Vec<PairedSummary> {
    let controllers = figures.controllers();
    let mut out = Vec::new();
    for a in 0..controllers {
        for b in a + 1..controllers {
            let runs = |c: usize| figures.status[c].iter().zip(&figures.metrics[c][0]);
            let compare = |both: fn(RunStatus) -> bool| {
                let diffs: Vec<f64> = runs(a)
                    .zip(runs(b))
                    .filter(|((sa, _), (sb, _))| both(**sa) && both(**sb))
                    .map(|((_, ra), (_, rb))| ra - rb)
                    .collect();
                comparison(&diffs)
            };
            out.push(PairedSummary {
                a,
                b,
                not_diverged: compare(|s| s != RunStatus::Diverged),
                ok: compare(|s| s == RunStatus::Ok),
            });
        }
    }
    out
}

/// Mean, 95 % t interval and win fractions of paired differences.
fn comparison(diffs: &[f64]) -> Comparison {
    let n = diffs.len() as f64;
    let mean = diffs.iter().sum::<f64>() / n;
    let ci = if diffs.len() > 1 {
        let sd = (diffs.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / (n - 1.0)).sqrt();
        let half = t_quantile(0.975, n - 1.0) * sd / n.sqrt();
        (mean - half, mean + half)
    } else {
        (f64::NAN, f64::NAN)
    };
    let wins = |f: fn(&f64) -> bool| diffs.iter().filter(|d| f(d)).count() as f64 / n;
    Comparison {
        n_pairs: diffs.len() as u64,
        mean_rmse_diff_mm: mean,
        ci95_mm: ci,
        fraction_a_wins: wins(|d| *d < 0.0),
        fraction_b_wins: wins(|d| *d > 0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(sample: u64, controller: usize, status: RunStatus, rmse: f64) -> RunFigures {
        RunFigures {
            sample,
            controller,
            status,
            metrics: [rmse, rmse / 2.0, rmse * 3.0, 200.0, 150.0],
        }
    }

    fn fig(sample: u64, controller: usize, ok: bool, rmse: f64) -> RunFigures {
        let status = if ok {
            RunStatus::Ok
        } else {
            RunStatus::Diverged
        };
        run(sample, controller, status, rmse)
    }

    #[test]
    fn quantiles_follow_type_7() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert!((quantile(&v, 0.9) - 7.6).abs() < 1e-12); // h = 3.6: 4 + 0.6·6
        assert_eq!(quantile(&v, 1.0), 10.0);
        assert_eq!(quantile(&[2.0], 0.3), 2.0);
    }

    #[test]
    fn summary_matches_a_hand_computation() {
        use RunStatus::{Diverged, Ok, Oscillating};
        let runs = vec![
            run(0, 0, Ok, 1.0),
            run(0, 1, Ok, 2.0),
            run(0, 2, Diverged, 7.0),
            run(1, 0, Ok, 3.0),
            run(1, 1, Diverged, 9.0),
            run(1, 2, Diverged, 7.0),
            run(2, 0, Ok, 5.0),
            run(2, 1, Oscillating, 4.0),
            run(2, 2, Diverged, 7.0),
        ];
        let mut figures = Figures::with_capacity(3, 0);
        for r in runs {
            figures.push(r).unwrap();
        }
        let stats = figures.statistics();
        let s = &stats.summaries;
        assert_eq!((s[0].n, s[0].n_ok, s[0].n_not_diverged), (3, 3, 3));
        assert_eq!((s[1].n, s[1].n_ok, s[1].n_not_diverged), (3, 1, 2));
        assert_eq!(s[1].n_failed, [1, 1, 0, 0]);
        let r = s[0].metrics[0];
        assert_eq!(r.mean, 3.0);
        assert_eq!(r.sd, 2.0);
        assert_eq!(r.p50, 3.0);
        assert!((r.p90 - 4.6).abs() < 1e-12);
        assert_eq!(r.max, 5.0);
        assert_eq!(s[0].metrics_ok[0], r, "every run ok: the same figures");
        assert_eq!(s[0].note(), None);
        // The oscillating run counts in the main figures, not in the ok-only ones.
        assert_eq!(
            s[1].metrics[0].mean, 3.0,
            "(2 + 4)/2, the diverged run left out"
        );
        assert_eq!(s[1].metrics[0].max, 4.0);
        assert_eq!(s[1].metrics_ok[0].mean, 2.0);
        assert!(s[1].metrics_ok[0].sd.is_nan());
        assert_eq!(
            s[1].note().as_deref(),
            Some("a single ok run: its sd is NaN")
        );
        assert!(s[2].metrics[0].mean.is_nan());
        assert!(s[2].note().unwrap().starts_with("every run diverged"));
        assert_eq!(
            stats.rmse,
            vec![vec![1.0, 3.0, 5.0], vec![2.0, 4.0], vec![]]
        );
        // Pair (0, 1): samples 0 and 2 where neither diverged (−1, +1); sample 0 both ok.
        let p = &stats.pairs[0];
        assert_eq!(p.not_diverged.n_pairs, 2);
        assert_eq!(p.not_diverged.mean_rmse_diff_mm, 0.0);
        assert_eq!(
            (
                p.not_diverged.fraction_a_wins,
                p.not_diverged.fraction_b_wins
            ),
            (0.5, 0.5)
        );
        // sd of {−1, 1} = √2, t(0.975, 1) = 12.706: half width 12.706.
        assert!((p.not_diverged.ci95_mm.1 - 12.706_204_736).abs() < 1e-6);
        assert_eq!(p.ok.n_pairs, 1);
        assert_eq!(p.ok.mean_rmse_diff_mm, -1.0);
        assert_eq!((p.ok.fraction_a_wins, p.ok.fraction_b_wins), (1.0, 0.0));
        assert!(p.ok.ci95_mm.0.is_nan());
        // Pair (0, 2): controller 2 always diverged.
        assert_eq!(stats.pairs[1].not_diverged.n_pairs, 0);
    }

    #[test]
    fn runs_out_of_order_are_refused() {
        let mut f = Figures::with_capacity(2, 2);
        f.push(fig(0, 0, true, 1.0)).unwrap();
        assert!(
            f.push(fig(0, 0, true, 1.0)).is_err(),
            "controller 1 missing"
        );
        f.push(fig(0, 1, true, 1.0)).unwrap();
        assert!(
            f.push(fig(1, 1, true, 1.0)).is_err(),
            "controller 0 missing"
        );
        assert!(f.push(fig(1, 2, true, 1.0)).is_err(), "no third controller");
        f.push(fig(1, 0, true, 1.0)).unwrap();
        assert!(
            f.push(fig(2, 1, true, 1.0)).is_err(),
            "sample changed midway"
        );
        assert_eq!(f.complete_samples(), 1);
    }
}
