//! Aggregate statistics of a Monte-Carlo study: per controller and per pair of controllers.
//!
//! - fraction ok with its exact (Clopper–Pearson) 95 % interval;
//! - over the `ok` runs: mean, sample standard deviation (n − 1), quantiles p50, p90, p95, p99
//!   by linear interpolation between order statistics (`h = (n − 1) p`, Hyndman–Fan type 7,
//!   the default of NumPy and R), and the maximum;
//! - per pair (a, b), over the samples where both are ok: the mean RMSE difference a − b with a
//!   95 % Student-t interval, and the fractions of samples where each is strictly better.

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

/// What a study's figures say: per controller, per pair, and the `ok` RMSEs (sorted) that the
/// histograms draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Statistics {
    /// Per controller.
    pub summaries: Vec<ControllerSummary>,
    /// Per pair of controllers.
    pub pairs: Vec<PairedSummary>,
    /// Per controller, the RMSE of its `ok` runs, ascending, mm.
    pub ok_rmse: Vec<Vec<f64>>,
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

    /// The summaries and paired comparisons; sorts the columns in place on the way.
    pub fn statistics(mut self) -> Statistics {
        let pairs = paired(&self);
        let summaries: Vec<ControllerSummary> =
            (0..self.controllers()).map(|c| self.summarize(c)).collect();
        let ok_rmse = self
            .metrics
            .into_iter()
            .zip(&summaries)
            .map(|([mut rmse, ..], s)| {
                rmse.truncate(s.n_ok as usize);
                rmse
            })
            .collect();
        Statistics {
            summaries,
            pairs,
            ok_rmse,
        }
    }

    /// Controller `c`'s summary; leaves each metric column with its `ok` values first, sorted.
    fn summarize(&mut self, c: usize) -> ControllerSummary {
        let status = &self.status[c];
        let n = status.len() as u64;
        let count = |st: RunStatus| status.iter().filter(|&&r| r == st).count() as u64;
        let n_ok = count(RunStatus::Ok);
        let n_failed = [
            count(RunStatus::Diverged),
            count(RunStatus::Oscillating),
            count(RunStatus::Saturated),
        ];
        let metrics = self.metrics[c]
            .iter_mut()
            .map(|column| {
                // Move the ok runs' values to the front (stable), then sort them there.
                let mut kept = 0;
                for (i, st) in status.iter().enumerate() {
                    if *st == RunStatus::Ok {
                        column.swap(kept, i);
                        kept += 1;
                    }
                }
                metric_stats(&mut column[..kept])
            })
            .collect();
        ControllerSummary {
            index: c,
            n,
            n_ok,
            n_failed,
            fraction_ok: if n == 0 {
                f64::NAN
            } else {
                n_ok as f64 / n as f64
            },
            fraction_ok_ci95: clopper_pearson(n_ok, n, 0.05),
            metrics,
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
    /// Runs per failing status: diverged, oscillating, saturated.
    pub n_failed: [u64; 3],
    /// n_ok / n.
    pub fraction_ok: f64,
    /// Clopper–Pearson 95 % interval of the fraction ok.
    pub fraction_ok_ci95: (f64, f64),
    /// Per metric, in [`METRICS`] order (NaN where no run is ok).
    pub metrics: Vec<MetricStats>,
}

/// Paired comparison of two controllers on the same samples.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PairedSummary {
    /// First controller.
    pub a: usize,
    /// Second controller.
    pub b: usize,
    /// Samples where both are ok.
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
            let mut diffs = Vec::new();
            let (mut a_wins, mut b_wins) = (0u64, 0u64);
            let runs = |c: usize| figures.status[c].iter().zip(&figures.metrics[c][0]);
            for ((sa, ra), (sb, rb)) in runs(a).zip(runs(b)) {
                if *sa == RunStatus::Ok && *sb == RunStatus::Ok {
                    let d = ra - rb;
                    diffs.push(d);
                    if d < 0.0 {
                        a_wins += 1;
                    } else if d > 0.0 {
                        b_wins += 1;
                    }
                }
            }
            let n = diffs.len() as f64;
            let mean = diffs.iter().sum::<f64>() / n;
            let ci = if diffs.len() > 1 {
                let sd =
                    (diffs.iter().map(|d| (d - mean) * (d - mean)).sum::<f64>() / (n - 1.0)).sqrt();
                let half = t_quantile(0.975, n - 1.0) * sd / n.sqrt();
                (mean - half, mean + half)
            } else {
                (f64::NAN, f64::NAN)
            };
            out.push(PairedSummary {
                a,
                b,
                n_pairs: diffs.len() as u64,
                mean_rmse_diff_mm: mean,
                ci95_mm: ci,
                fraction_a_wins: a_wins as f64 / n,
                fraction_b_wins: b_wins as f64 / n,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fig(sample: u64, controller: usize, ok: bool, rmse: f64) -> RunFigures {
        RunFigures {
            sample,
            controller,
            status: if ok {
                RunStatus::Ok
            } else {
                RunStatus::Diverged
            },
            metrics: [rmse, rmse / 2.0, rmse * 3.0, 200.0, 150.0],
        }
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
        let runs = vec![
            fig(0, 0, true, 1.0),
            fig(0, 1, true, 2.0),
            fig(1, 0, true, 3.0),
            fig(1, 1, false, 9.0),
            fig(2, 0, true, 5.0),
            fig(2, 1, true, 4.0),
        ];
        let mut figures = Figures::with_capacity(2, 0);
        for r in runs {
            figures.push(r).unwrap();
        }
        let stats = figures.statistics();
        let s = &stats.summaries;
        assert_eq!((s[0].n, s[0].n_ok), (3, 3));
        assert_eq!((s[1].n, s[1].n_ok), (3, 2));
        let r = s[0].metrics[0];
        assert_eq!(r.mean, 3.0);
        assert_eq!(r.sd, 2.0);
        assert_eq!(r.p50, 3.0);
        assert!((r.p90 - 4.6).abs() < 1e-12);
        assert_eq!(r.max, 5.0);
        assert_eq!(s[1].metrics[0].mean, 3.0, "the diverged run is left out");
        let p = &stats.pairs;
        assert_eq!(stats.ok_rmse, vec![vec![1.0, 3.0, 5.0], vec![2.0, 4.0]]);
        assert_eq!(p[0].n_pairs, 2);
        assert_eq!(p[0].mean_rmse_diff_mm, 0.0); // (1 − 2 + 5 − 4)/2
        assert_eq!((p[0].fraction_a_wins, p[0].fraction_b_wins), (0.5, 0.5));
        // sd of {−1, 1} = √2, t(0.975, 1) = 12.706: half width 12.706.
        assert!((p[0].ci95_mm.1 - 12.706_204_736).abs() < 1e-6);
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
