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
    /// Whether the run is `ok`.
    pub ok: bool,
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
            ok: status == RunStatus::Ok,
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

/// Per-controller summaries of `runs`.
pub fn summarize(runs: &[RunFigures], controllers: usize) -> Vec<ControllerSummary> {
    (0..controllers)
        .map(|c| {
            let mine: Vec<&RunFigures> = runs.iter().filter(|r| r.controller == c).collect();
            let n = mine.len() as u64;
            let ok: Vec<&&RunFigures> = mine.iter().filter(|r| r.ok).collect();
            let n_ok = ok.len() as u64;
            let count = |st: RunStatus| mine.iter().filter(|r| r.status == st).count() as u64;
            let n_failed = [
                count(RunStatus::Diverged),
                count(RunStatus::Oscillating),
                count(RunStatus::Saturated),
            ];
            let metrics = (0..METRICS.len())
                .map(|m| {
                    let mut v: Vec<f64> = ok.iter().map(|r| r.metrics[m]).collect();
                    metric_stats(&mut v)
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
        })
        .collect()
}

/// Paired comparisons of every pair of controllers; `runs` sorted by (sample, controller).
pub fn paired(runs: &[RunFigures], controllers: usize) -> Vec<PairedSummary> {
    let mut out = Vec::new();
    for a in 0..controllers {
        for b in a + 1..controllers {
            let mut diffs = Vec::new();
            let (mut a_wins, mut b_wins) = (0u64, 0u64);
            for group in runs.chunk_by(|x, y| x.sample == y.sample) {
                let ra = group.iter().find(|r| r.controller == a);
                let rb = group.iter().find(|r| r.controller == b);
                if let (Some(ra), Some(rb)) = (ra, rb)
                    && ra.ok
                    && rb.ok
                {
                    let d = ra.metrics[0] - rb.metrics[0];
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
            ok,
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
        let s = summarize(&runs, 2);
        assert_eq!((s[0].n, s[0].n_ok), (3, 3));
        assert_eq!((s[1].n, s[1].n_ok), (3, 2));
        let r = s[0].metrics[0];
        assert_eq!(r.mean, 3.0);
        assert_eq!(r.sd, 2.0);
        assert_eq!(r.p50, 3.0);
        assert!((r.p90 - 4.6).abs() < 1e-12);
        assert_eq!(r.max, 5.0);
        assert_eq!(s[1].metrics[0].mean, 3.0, "the diverged run is left out");
        let p = paired(&runs, 2);
        assert_eq!(p[0].n_pairs, 2);
        assert_eq!(p[0].mean_rmse_diff_mm, 0.0); // (1 − 2 + 5 − 4)/2
        assert_eq!((p[0].fraction_a_wins, p[0].fraction_b_wins), (0.5, 0.5));
        // sd of {−1, 1} = √2, t(0.975, 1) = 12.706: half width 12.706.
        assert!((p[0].ci95_mm.1 - 12.706_204_736).abs() < 1e-6);
    }
}
