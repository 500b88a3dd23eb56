//! The statistics of [`crate::stats`] in memory bounded by a chunk, not by the run: the
//! figures of the runs are read again from disk (the checkpoint's chunks, or a runs file read
//! in slices) in a few passes, and nothing per run is kept between them.
//!
//! - **Counts** (per status, per subset) and the **paired** sums are streamed in sample order:
//!   a sample's runs (one per controller) are consecutive, so the difference RMSE(a) − RMSE(b)
//!   of a sample is formed as it passes. The paired mean is Σd / n summed in sample order, and
//!   the sd is the two-pass Σ(d − mean)² / (n − 1) with the mean of the first pass: the same
//!   arithmetic, in the same order, as [`crate::stats::Figures`], so bit for bit its figures.
//! - **Means and sds** of the metrics: the sums Σv (first pass) and Σ(v − mean)² (second pass)
//!   are exactly rounded (Neal's superaccumulator, the `xsum` crate), so they do not depend on
//!   the order the values come in; [`crate::stats::metric_stats`] sums the same way.
//! - **Quantiles** (type 7, `h = (n − 1) p`) need the order statistics `x₍⌊h⌋₎` and
//!   `x₍⌊h⌋+1₎`; each is found exactly by radix selection ([`crate::radix_select`]), a few
//!   passes with fixed-size histograms for all columns at once. The maximum is the largest key.
//! - The **histogram** of each controller's non-diverged RMSEs (the plots) takes its range in
//!   the first pass and its counts in the second.
//!
//! What is held: per controller, subset and metric two superaccumulators (≈ 0.5 kB each) and a
//! few histograms or collected buckets — at most [`StreamingState::bound`] values, a number set
//! by the controller count alone, whatever the number of runs.

use std::collections::HashMap;

use pouch_sim::RunStatus;
use xsum::{Xsum, XsumSmall};

use crate::plots::Histogram;
use crate::radix_select::{COLLECT, DIGIT_BITS, Selection, key, unkey};
use crate::stats::{
    Comparison, ControllerSummary, METRICS, MetricStats, PairedSummary, QUANTILES, RMSE_BINS,
    Statistics, quantile_of,
};

/// The two subsets the statistics are taken over: the runs that did not diverge, the ok runs.
const SUBSETS: [fn(RunStatus) -> bool; 2] = [|s| s != RunStatus::Diverged, |s| s == RunStatus::Ok];

/// The figures of consecutive runs, in (sample, controller) order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FigureRows {
    /// Sample index per run.
    pub sample: Vec<u64>,
    /// Controller position (0-based) per run.
    pub controller: Vec<usize>,
    /// Status per run.
    pub status: Vec<RunStatus>,
    /// The [`METRICS`] per run, column by column.
    pub metrics: [Vec<f64>; 5],
}

impl FigureRows {
    /// Number of runs.
    pub fn len(&self) -> usize {
        self.sample.len()
    }

    /// Whether it holds no run.
    pub fn is_empty(&self) -> bool {
        self.sample.is_empty()
    }

    /// Adds one run.
    pub fn push(&mut self, sample: u64, controller: usize, status: RunStatus, m: [f64; 5]) {
        self.sample.push(sample);
        self.controller.push(controller);
        self.status.push(status);
        for (col, v) in self.metrics.iter_mut().zip(m) {
            col.push(v);
        }
    }
}

/// Figures that can be handed over again and again, chunk by chunk, in (sample, controller)
/// order (each pass of the statistics reads them once).
pub trait FigureSource {
    /// Calls `visit` with each chunk in order; an error (of reading, or `visit`'s) stops it.
    fn for_each(
        &self,
        visit: &mut dyn FnMut(&FigureRows) -> Result<(), String>,
    ) -> Result<(), String>;
}

impl FigureSource for Vec<FigureRows> {
    fn for_each(
        &self,
        visit: &mut dyn FnMut(&FigureRows) -> Result<(), String>,
    ) -> Result<(), String> {
        self.iter().try_for_each(visit)
    }
}

/// Walks the runs of `source` once, checking their order (every sample with each of
/// `controllers` in turn, samples increasing): `run(controller, status, metrics)` for each run,
/// `sample(statuses, rmses)` once a sample's runs are all seen. Returns the number of samples.
fn walk(
    source: &dyn FigureSource,
    controllers: usize,
    mut run: impl FnMut(usize, RunStatus, [f64; 5]),
    mut sample: impl FnMut(&[RunStatus], &[f64]),
) -> Result<u64, String> {
    let mut last: Option<u64> = None;
    let mut next = 0usize;
    let mut status = vec![RunStatus::Ok; controllers];
    let mut rmse = vec![0.0; controllers];
    let mut samples = 0u64;
    source.for_each(&mut |rows| {
        for i in 0..rows.len() {
            let (s, c) = (rows.sample[i], rows.controller[i]);
            let in_order = c == next
                && if c == 0 {
                    last.is_none_or(|l| s > l)
                } else {
                    last == Some(s)
                };
            if !in_order {
                return Err(format!(
                    "run of sample {s} and controller position {} is out of (sample, \
                     controller) order or its sample lacks a controller",
                    c + 1
                ));
            }
            let m = std::array::from_fn(|k| rows.metrics[k][i]);
            run(c, rows.status[i], m);
            status[c] = rows.status[i];
            rmse[c] = m[0];
            last = Some(s);
            next = c + 1;
            if next == controllers {
                sample(&status, &rmse);
                samples += 1;
                next = 0;
            }
        }
        Ok(())
    })?;
    if next != 0 {
        return Err(format!(
            "sample {} lacks controller position {}",
            last.unwrap_or(0),
            next + 1
        ));
    }
    Ok(samples)
}

/// One column of values: a (controller, subset, metric).
struct Column {
    n: u64,
    sum: XsumSmall,
    squares: XsumSmall,
    mean: f64,
    var: f64,
    max: Option<u64>,
}

impl Column {
    fn new() -> Self {
        Column {
            n: 0,
            sum: XsumSmall::new(),
            squares: XsumSmall::new(),
            mean: f64::NAN,
            var: f64::NAN,
            max: None,
        }
    }
}

/// Paired sums of one pair and subset, in sample order.
#[derive(Clone, Copy)]
struct PairSums {
    n: u64,
    sum: f64,
    squares: f64,
    a_wins: u64,
    b_wins: u64,
}

/// What the passes held at most, and how many there were (for tests of the bound).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StreamingState {
    /// Passes over the figures.
    pub passes: usize,
    /// The most values (histogram bins and collected keys) held at once.
    pub peak_held: usize,
}

impl StreamingState {
    /// The most values the selection may hold for `controllers` controllers, whatever the
    /// number of runs: per column (controller × subset × metric) a histogram for each of its
    /// at most 8 ranks, or its collected bucket.
    pub fn bound(controllers: usize) -> usize {
        let columns = controllers * SUBSETS.len() * METRICS.len();
        let per_rank = (1usize << DIGIT_BITS).max(COLLECT as usize);
        columns * (2 * QUANTILES.len()) * per_rank
    }
}

fn column_index(c: usize, subset: usize, k: usize) -> usize {
    (c * SUBSETS.len() + subset) * METRICS.len() + k
}

/// Calls `f(column, value)` for each value of a run (of controller `c`, status `st`, metrics
/// `m`) in each subset that keeps it.
fn each_value(c: usize, st: RunStatus, m: [f64; 5], mut f: impl FnMut(usize, f64)) {
    for (s, keep) in SUBSETS.iter().enumerate() {
        if keep(st) {
            for (k, &v) in m.iter().enumerate() {
                f(column_index(c, s, k), v);
            }
        }
    }
}

/// The statistics of the runs of `source` (of `controllers` controllers), exactly those of
/// [`crate::stats::Figures::statistics`] on the same runs, with the state of the passes.
pub fn statistics(
    source: &dyn FigureSource,
    controllers: usize,
) -> Result<(Statistics, StreamingState), String> {
    let mut acc = Accumulators::new(controllers);
    acc.first_pass(source)?;
    acc.second_pass(source)?;
    acc.remaining_passes(source)?;
    let state = acc.state;
    Ok((acc.into_statistics(), state))
}

/// Everything the passes accumulate: per controller its status counts and RMSE histogram, per
/// column its sums and maximum, per pair and subset its paired sums, and the selection.
struct Accumulators {
    nc: usize,
    pairs: Vec<(usize, usize)>,
    counts: Vec<[u64; 1 + RunStatus::FAILURES.len()]>,
    columns: Vec<Column>,
    range: Vec<(f64, f64)>,
    histograms: Vec<Histogram>,
    pair_sums: Vec<[PairSums; 2]>,
    sel: Selection,
    /// Per (column, rank), the index of the rank in the selection.
    rank_of: HashMap<(usize, u64), usize>,
    /// Whether the selection needs another pass.
    more: bool,
    state: StreamingState,
}

impl Accumulators {
    fn new(nc: usize) -> Self {
        let ncols = nc * SUBSETS.len() * METRICS.len();
        let pairs: Vec<(usize, usize)> = (0..nc)
            .flat_map(|a| (a + 1..nc).map(move |b| (a, b)))
            .collect();
        let zero = PairSums {
            n: 0,
            sum: -0.0,
            squares: -0.0,
            a_wins: 0,
            b_wins: 0,
        };
        Accumulators {
            nc,
            pair_sums: vec![[zero; 2]; pairs.len()],
            pairs,
            counts: vec![[0u64; 1 + RunStatus::FAILURES.len()]; nc],
            columns: (0..ncols).map(|_| Column::new()).collect(),
            range: vec![(f64::INFINITY, f64::NEG_INFINITY); nc],
            histograms: Vec::new(),
            sel: Selection::first_pass(ncols),
            rank_of: HashMap::new(),
            more: false,
            state: StreamingState::default(),
        }
    }

    /// Pass 1: counts, sums, maxima, the histograms' ranges, paired sums, leading digits; then
    /// the means and the ranks the quantiles need.
    fn first_pass(&mut self, source: &dyn FigureSource) -> Result<(), String> {
        let (pairs, pair_sums) = (&self.pairs, &mut self.pair_sums);
        let (counts, columns, sel, range) = (
            &mut self.counts,
            &mut self.columns,
            &mut self.sel,
            &mut self.range,
        );
        walk(
            source,
            self.nc,
            |c, st, m| {
                let slot = RunStatus::FAILURES
                    .iter()
                    .position(|&f| f == st)
                    .map_or(0, |i| i + 1);
                counts[c][slot] += 1;
                each_value(c, st, m, |i, v| {
                    let col = &mut columns[i];
                    col.n += 1;
                    col.sum.add(v);
                    col.max = col.max.max(Some(key(v)));
                    sel.observe(i, key(v));
                });
                if SUBSETS[0](st) {
                    range[c] = (range[c].0.min(m[0]), range[c].1.max(m[0]));
                }
            },
            |status, rmse| {
                for (p, &(a, b)) in pairs.iter().enumerate() {
                    for (s, keep) in SUBSETS.iter().enumerate() {
                        if keep(status[a]) && keep(status[b]) {
                            let d = rmse[a] - rmse[b];
                            let ps = &mut pair_sums[p][s];
                            ps.n += 1;
                            ps.sum += d;
                            ps.a_wins += u64::from(d < 0.0);
                            ps.b_wins += u64::from(d > 0.0);
                        }
                    }
                }
            },
        )?;
        self.state.passes = 1;
        self.state.peak_held = self.sel.held();
        for col in &mut self.columns {
            col.mean = col.sum.sum() / col.n as f64;
        }
        self.want_ranks();
        self.more = self.sel.narrow()?;
        self.histograms = self
            .range
            .iter()
            .map(|&(lo, hi)| Histogram::new(lo, hi, RMSE_BINS))
            .collect();
        Ok(())
    }

    /// The ranks each column's quantiles need, handed to the selection.
    fn want_ranks(&mut self) {
        let mut wanted = Vec::new();
        for (i, col) in self.columns.iter().enumerate() {
            if col.n < 2 {
                continue; // n = 0: NaN; n = 1: the value itself, the maximum.
            }
            for p in QUANTILES {
                let h = (col.n - 1) as f64 * p;
                let lo = h.floor() as u64;
                for r in [lo, (lo + 1).min(col.n - 1)] {
                    self.rank_of.entry((i, r)).or_insert_with(|| {
                        wanted.push((i, r));
                        wanted.len() - 1
                    });
                }
            }
        }
        self.sel.want(wanted);
    }

    /// Pass 2: squares about the means, the histograms' counts, and the next digits.
    fn second_pass(&mut self, source: &dyn FigureSource) -> Result<(), String> {
        let (pairs, pair_sums) = (&self.pairs, &mut self.pair_sums);
        let (columns, sel, histograms, more) = (
            &mut self.columns,
            &mut self.sel,
            &mut self.histograms,
            self.more,
        );
        walk(
            source,
            self.nc,
            |c, st, m| {
                each_value(c, st, m, |i, v| {
                    let col = &mut columns[i];
                    col.squares.add((v - col.mean) * (v - col.mean));
                    if more {
                        sel.observe(i, key(v));
                    }
                });
                if SUBSETS[0](st) {
                    histograms[c].add(m[0]);
                }
            },
            |status, rmse| {
                for (p, &(a, b)) in pairs.iter().enumerate() {
                    for (s, keep) in SUBSETS.iter().enumerate() {
                        if keep(status[a]) && keep(status[b]) {
                            let ps = &mut pair_sums[p][s];
                            let dev = rmse[a] - rmse[b] - pair_mean(ps);
                            ps.squares += dev * dev;
                        }
                    }
                }
            },
        )?;
        self.state.passes = 2;
        self.state.peak_held = self.state.peak_held.max(self.sel.held());
        for col in &mut self.columns {
            if col.n > 1 {
                col.var = col.squares.sum() / (col.n as f64 - 1.0);
            }
        }
        if self.more {
            self.more = self.sel.narrow()?;
        }
        Ok(())
    }

    /// Passes 3…: the remaining digits.
    fn remaining_passes(&mut self, source: &dyn FigureSource) -> Result<(), String> {
        while self.more {
            let sel = &mut self.sel;
            walk(
                source,
                self.nc,
                |c, st, m| each_value(c, st, m, |i, v| sel.observe(i, key(v))),
                |_, _| {},
            )?;
            self.state.passes += 1;
            self.state.peak_held = self.state.peak_held.max(self.sel.held());
            self.more = self.sel.narrow()?;
        }
        Ok(())
    }

    /// The figures of column `i`.
    fn metric_stats(&self, i: usize) -> MetricStats {
        let col = &self.columns[i];
        let max = col.max.map_or(f64::NAN, unkey);
        let at = |r: usize| {
            if col.n == 1 {
                max
            } else {
                self.sel.value(self.rank_of[&(i, r as u64)])
            }
        };
        let q = |p: f64| quantile_of(col.n as usize, p, at);
        MetricStats {
            mean: col.mean,
            sd: col.var.sqrt(),
            p50: q(QUANTILES[0]),
            p90: q(QUANTILES[1]),
            p95: q(QUANTILES[2]),
            p99: q(QUANTILES[3]),
            max,
        }
    }

    fn into_statistics(self) -> Statistics {
        let summaries = (0..self.nc)
            .map(|c| {
                let counts = &self.counts[c];
                let n: u64 = counts.iter().sum();
                let n_failed: [u64; 4] = std::array::from_fn(|i| counts[i + 1]);
                let over = |s: usize| -> Vec<MetricStats> {
                    (0..METRICS.len())
                        .map(|k| self.metric_stats(column_index(c, s, k)))
                        .collect()
                };
                ControllerSummary::from_counts(c, n, counts[0], n_failed, over(0), over(1))
            })
            .collect();
        let pairs = self
            .pairs
            .iter()
            .zip(&self.pair_sums)
            .map(|(&(a, b), sums)| {
                let cmp = |ps: &PairSums| {
                    Comparison::from_sums(ps.n, pair_mean(ps), ps.squares, ps.a_wins, ps.b_wins)
                };
                PairedSummary {
                    a,
                    b,
                    not_diverged: cmp(&sums[0]),
                    ok: cmp(&sums[1]),
                }
            })
            .collect();
        Statistics {
            summaries,
            pairs,
            rmse_histograms: self.histograms.iter().map(Histogram::bins).collect(),
        }
    }
}

/// The mean of a pair's differences.
fn pair_mean(ps: &PairSums) -> f64 {
    ps.sum / ps.n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::{Figures, RunFigures};
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    const SPECIAL: [f64; 9] = [
        f64::NAN,
        -f64::NAN,
        f64::NEG_INFINITY,
        -1.5,
        -0.0,
        0.0,
        f64::MIN_POSITIVE,
        2.5,
        f64::INFINITY,
    ];

    #[test]
    fn keys_order_as_total_cmp_and_round_trip() {
        for a in SPECIAL {
            assert_eq!(unkey(key(a)).to_bits(), a.to_bits());
            for b in SPECIAL {
                assert_eq!(key(a).cmp(&key(b)), a.total_cmp(&b), "{a} vs {b}");
            }
        }
    }

    /// `samples` samples of `nc` controllers: statuses drawn from `weights` (ok, then the
    /// failures), values from a few tied ones, the special values (NaN, ±0, ±∞) and a spread.
    fn random_runs(
        rng: &mut StdRng,
        samples: u64,
        nc: usize,
        weights: [u64; 5],
    ) -> Vec<RunFigures> {
        let total: u64 = weights.iter().sum();
        let mut runs = Vec::new();
        for s in 0..samples {
            for c in 0..nc {
                let mut pick = rng.next_u64() % total;
                let slot = weights
                    .iter()
                    .position(|&w| {
                        let here = pick < w;
                        pick = pick.saturating_sub(w);
                        here
                    })
                    .unwrap();
                let status = if slot == 0 {
                    RunStatus::Ok
                } else {
                    RunStatus::FAILURES[slot - 1]
                };
                let metrics = std::array::from_fn(|_| match rng.next_u64() % 10 {
                    0 => SPECIAL[(rng.next_u64() % 9) as usize],
                    1..=4 => [0.01, 0.02, 0.03][(rng.next_u64() % 3) as usize],
                    _ => (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 3.0,
                });
                runs.push(RunFigures {
                    sample: s * 3 + 1, // increasing, not consecutive
                    controller: c,
                    status,
                    metrics,
                });
            }
        }
        runs
    }

    /// `runs` in chunks of random sizes (a sample may straddle two).
    fn chunks(rng: &mut StdRng, runs: &[RunFigures]) -> Vec<FigureRows> {
        let mut out = Vec::new();
        let mut at = 0;
        while at < runs.len() {
            let len = (1 + rng.next_u64() % 700) as usize;
            let mut rows = FigureRows::default();
            for r in &runs[at..(at + len).min(runs.len())] {
                rows.push(r.sample, r.controller, r.status, r.metrics);
            }
            out.push(rows);
            at += len;
        }
        out
    }

    fn in_memory(runs: &[RunFigures], nc: usize) -> Statistics {
        let mut f = Figures::with_capacity(nc, 0);
        runs.iter().for_each(|r| f.push(*r).unwrap());
        f.statistics()
    }

    #[test]
    fn streaming_equals_the_in_memory_statistics_bit_for_bit() {
        let mut rng = StdRng::seed_from_u64(19);
        // Every status mix: all ok, none ok, all diverged, mixed; one to many samples.
        let mixes = [
            [1, 0, 0, 0, 0],
            [0, 1, 1, 1, 1],
            [0, 1, 0, 0, 0],
            [5, 1, 1, 1, 1],
            [1, 1, 0, 0, 0],
            [8, 1, 0, 1, 0],
        ];
        for case in 0..60 {
            let nc = 1 + case % 3;
            let samples = [1, 2, 3, 17, 400, 3000][case % 6];
            let runs = random_runs(&mut rng, samples, nc, mixes[case / 10]);
            let source = chunks(&mut rng, &runs);
            let (streamed, state) = statistics(&source, nc).unwrap();
            let reference = in_memory(&runs, nc);
            // Debug formatting tells NaN from numbers and −0 from +0: bit for bit but NaN's
            // payload.
            assert_eq!(
                format!("{streamed:?}"),
                format!("{reference:?}"),
                "case {case}: {samples} samples of {nc} controllers"
            );
            assert!(state.passes <= 7, "{state:?}");
        }
    }

    #[test]
    fn the_state_is_bounded_whatever_the_number_of_runs() {
        let mut rng = StdRng::seed_from_u64(7);
        let nc = 3;
        let mut peaks = Vec::new();
        for samples in [1_000, 60_000] {
            let runs = random_runs(&mut rng, samples, nc, [6, 1, 1, 1, 1]);
            let source = chunks(&mut rng, &runs);
            let (streamed, state) = statistics(&source, nc).unwrap();
            assert_eq!(streamed.summaries[0].n, samples);
            assert!(
                state.peak_held <= StreamingState::bound(nc),
                "{samples} samples: {state:?} > {}",
                StreamingState::bound(nc)
            );
            assert!((2..=7).contains(&state.passes), "{state:?}");
            peaks.push(state.peak_held);
        }
        // The in-memory figures hold 6 values a run; the streaming state no more at 60 000
        // samples (180 000 runs) than the bound, which the controller count alone sets.
        assert!(peaks[1] < 60_000 * 3 * 6, "{peaks:?}");
        assert_eq!(StreamingState::bound(3), 3 * 2 * 5 * 8 * 2048);
    }

    #[test]
    fn runs_out_of_order_are_refused() {
        let rows = |v: &[(u64, usize)]| {
            let mut r = FigureRows::default();
            for &(s, c) in v {
                r.push(s, c, RunStatus::Ok, [1.0; 5]);
            }
            vec![r]
        };
        let err = |v: &[(u64, usize)]| statistics(&rows(v), 2).unwrap_err();
        assert!(err(&[(0, 0), (0, 0)]).contains("controller position 1"));
        assert!(err(&[(0, 0), (1, 1)]).contains("sample 1"));
        assert!(err(&[(0, 0), (0, 1), (0, 0), (0, 1)]).contains("out of"));
        assert!(err(&[(0, 0), (0, 1), (1, 0)]).contains("lacks controller position 2"));
        assert!(statistics(&rows(&[(0, 0), (0, 1)]), 2).is_ok());
    }
}
