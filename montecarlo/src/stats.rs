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
//!
//! Means and sds sum with an exactly rounded sum (`xsum`), so that they do not depend on the
//! order of the values. [`Figures`] holds every run's figures in memory (the reference, and
//! what `tune` compares a few hundred runs with); a study's run, resume and merge compute the
//! same figures in memory bounded by a chunk with [`crate::streaming_stats`].

use pouch_sim::RunStatus;
use xsum::{Xsum, XsumSmall};

use crate::special::{clopper_pearson, t_quantile};

/// The metrics a summary covers, by column name.
pub const METRICS: [&str; 5] = [
    "rmse_mm",
    "mae_mm",
    "max_error_mm",
    "peak_p1_mbar",
    "peak_p2_mbar",
];

/// The quantiles of a summary, in its column order (p50, p90, p95, p99).
pub const QUANTILES: [f64; 4] = [0.5, 0.9, 0.95, 0.99];

/// Bins of the RMSE histograms that the plots draw.
pub const RMSE_BINS: usize = 40;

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

/// The figures of every run, in memory, column by column: a status byte and five metrics a run
/// (41 bytes); [`Figures::statistics`] sorts the columns. The in-memory reference of
/// [`crate::streaming_stats::statistics`], which gives the same figures without holding them.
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

/// What a study's figures say: per controller, per pair, and the histogram of the RMSEs of the
/// runs that did not diverge that the plots draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Statistics {
    /// Per controller.
    pub summaries: Vec<ControllerSummary>,
    /// Per pair of controllers.
    pub pairs: Vec<PairedSummary>,
    /// Per controller, the histogram ([`RMSE_BINS`] bins: left, right, count) of the RMSE of
    /// its runs that did not diverge, mm ([`crate::plots::histogram`]).
    pub rmse_histograms: Vec<Vec<(f64, f64, u32)>>,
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
        let rmse_histograms = (0..self.controllers())
            .map(|c| {
                let v = self.values(c, 0, |st| st != RunStatus::Diverged);
                crate::plots::histogram(&v, RMSE_BINS)
            })
            .collect();
        Statistics {
            summaries,
            pairs,
            rmse_histograms,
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
        ControllerSummary::from_counts(
            c,
            n,
            n_ok,
            n_failed,
            over(&|st| st != RunStatus::Diverged),
            over(&|st| st == RunStatus::Ok),
        )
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
    /// The summary of controller `index` from its counts and its metrics' figures (over the
    /// runs that did not diverge, and over the ok runs).
    pub fn from_counts(
        index: usize,
        n: u64,
        n_ok: u64,
        n_failed: [u64; 4],
        metrics: Vec<MetricStats>,
        metrics_ok: Vec<MetricStats>,
    ) -> Self {
        ControllerSummary {
            index,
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
            metrics,
            metrics_ok,
        }
    }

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
    quantile_of(sorted.len(), p, |i| sorted[i])
}

/// Type-7 quantile `p` of `n` values whose order statistic of rank `i` (0-based) is `at(i)`:
/// `x₍lo₎ + (h − lo)(x₍lo+1₎ − x₍lo₎)` with `h = (n − 1) p`, `lo = ⌊h⌋`.
pub fn quantile_of(n: usize, p: f64, at: impl Fn(usize) -> f64) -> f64 {
    match n {
        0 => f64::NAN,
        1 => at(0),
        n => {
            let h = (n - 1) as f64 * p;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            let (a, b) = (at(lo), at(hi));
            a + (h - lo as f64) * (b - a)
        }
    }
}

/// The exactly rounded sum of `values`.
pub fn exact_sum(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut acc = XsumSmall::new();
    values.into_iter().for_each(|v| acc.add(v));
    acc.sum()
}

/// Mean, sd, quantiles and max of `values` (any order; sorted in place): the mean Σv / n and
/// the sd √(Σ(v − mean)² / (n − 1)) with exactly rounded sums.
pub fn metric_stats(values: &mut [f64]) -> MetricStats {
    values.sort_by(f64::total_cmp);
    let n = values.len() as f64;
    let mean = exact_sum(values.iter().copied()) / n;
    let var = if values.len() > 1 {
        exact_sum(values.iter().map(|v| (v - mean) * (v - mean))) / (n - 1.0)
    } else {
        f64::NAN
    };
    let q = |p| quantile(values, p);
    MetricStats {
        mean,
        sd: var.sqrt(),
        p50: q(QUANTILES[0]),
        p90: q(QUANTILES[1]),
        p95: q(QUANTILES[2]),
        p99: q(QUANTILES[3]),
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

/// Mean, 95 % t interval and win fractions of paired differences (summed in their order).
fn comparison(diffs: &[f64]) -> Comparison {
    let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
    let squares = diffs.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>();
    let wins = |f: fn(&f64) -> bool| diffs.iter().filter(|d| f(d)).count() as u64;
    Comparison::from_sums(
        diffs.len() as u64,
        mean,
        squares,
        wins(|d| *d < 0.0),
        wins(|d| *d > 0.0),
    )
}

impl Comparison {
    /// From `n` differences' mean, their sum of squares about it, and the counts of each's
    /// wins: the t interval `mean ± t(0.975, n − 1) sd / √n`, `sd = √(squares / (n − 1))`.
    pub fn from_sums(n: u64, mean: f64, squares: f64, a_wins: u64, b_wins: u64) -> Self {
        let nf = n as f64;
        let ci = if n > 1 {
            let sd = (squares / (nf - 1.0)).sqrt();
            let half = t_quantile(0.975, nf - 1.0) * sd / nf.sqrt();
            (mean - half, mean + half)
        } else {
            (f64::NAN, f64::NAN)
        };
        Comparison {
            n_pairs: n,
            mean_rmse_diff_mm: mean,
            ci95_mm: ci,
            fraction_a_wins: a_wins as f64 / nf,
            fraction_b_wins: b_wins as f64 / nf,
        }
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
        let counted = |c: usize| -> u32 { stats.rmse_histograms[c].iter().map(|b| b.2).sum() };
        assert_eq!((counted(0), counted(1), counted(2)), (3, 2, 0));
        assert_eq!(stats.rmse_histograms[0][0].0, 1.0);
        assert_eq!(stats.rmse_histograms[0][RMSE_BINS - 1].1, 5.0);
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
