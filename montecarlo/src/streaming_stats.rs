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
//!   `x₍⌊h⌋+1₎`; each is found exactly by radix selection over the order-preserving image of
//!   the f64 in a u64 ([`key`]: the order of [`f64::total_cmp`], so NaN and −0 sort as the
//!   in-memory sort does). A pass counts the next [`DIGIT_BITS`] bits of the values that share
//!   the bits found so far, in a histogram of 2^11 bins per wanted rank (ranks of one column
//!   share a histogram while their prefixes agree); once at most [`COLLECT`] values remain in
//!   a rank's bucket the next pass collects them and the rank is picked after a sort. Six
//!   passes at most (64 / 11), usually three or four. The maximum is the largest key.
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
use crate::stats::{
    Comparison, ControllerSummary, METRICS, MetricStats, PairedSummary, QUANTILES, RMSE_BINS,
    Statistics, quantile_of,
};

/// Bits of the key resolved per pass.
pub const DIGIT_BITS: u32 = 11;
/// A rank's bucket of at most this many values is collected and sorted instead of split again.
pub const COLLECT: u64 = 1024;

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

/// The order-preserving image of `x` in a u64: `key(a) < key(b)` exactly when
/// `a.total_cmp(&b)` is `Less`.
pub fn key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// The f64 of a [`key`].
pub fn unkey(k: u64) -> f64 {
    if k >> 63 == 1 {
        f64::from_bits(k & !(1 << 63))
    } else {
        f64::from_bits(!k)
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

/// A wanted order statistic: the value of rank `rank` (0-based) among the `column`'s values.
#[derive(Debug, Clone)]
struct Rank {
    column: usize,
    /// The rank within the values whose keys start with `prefix` (`bits` bits).
    rank: u64,
    prefix: u64,
    bits: u32,
    collect: bool,
    value: Option<u64>,
}

/// What a pass gathers for the ranks that share a column and prefix.
enum Gather {
    Histogram(Vec<u64>),
    Collect(Vec<u64>),
}

struct Group {
    prefix: u64,
    bits: u32,
    gather: Gather,
}

impl Group {
    fn matches(&self, k: u64) -> bool {
        self.bits == 0 || k >> (64 - self.bits) == self.prefix
    }

    fn digit_bits(&self) -> u32 {
        DIGIT_BITS.min(64 - self.bits)
    }

    fn observe(&mut self, k: u64) {
        if !self.matches(k) {
            return;
        }
        let d = self.digit_bits();
        match &mut self.gather {
            Gather::Histogram(h) => h[((k << self.bits) >> (64 - d)) as usize] += 1,
            Gather::Collect(v) => v.push(k),
        }
    }

    fn held(&self) -> usize {
        match &self.gather {
            Gather::Histogram(h) => h.len(),
            Gather::Collect(v) => v.len(),
        }
    }
}

/// Radix selection of many ranks of many columns at once.
struct Selection {
    ranks: Vec<Rank>,
    groups: Vec<Group>,
    /// Per column, its groups.
    of_column: Vec<Vec<usize>>,
    /// Per rank, its group.
    group_of: Vec<usize>,
}

impl Selection {
    /// The first pass: a histogram of the leading digit of every column (the ranks are known
    /// only after it, from the counts).
    fn first_pass(columns: usize) -> Self {
        let groups = (0..columns)
            .map(|_| Group {
                prefix: 0,
                bits: 0,
                gather: Gather::Histogram(vec![0; 1 << DIGIT_BITS]),
            })
            .collect();
        Selection {
            ranks: Vec::new(),
            groups,
            of_column: (0..columns).map(|c| vec![c]).collect(),
            group_of: Vec::new(),
        }
    }

    fn observe(&mut self, column: usize, k: u64) {
        for &g in &self.of_column[column] {
            self.groups[g].observe(k);
        }
    }

    fn held(&self) -> usize {
        self.groups.iter().map(Group::held).sum()
    }

    /// After the first pass: the ranks wanted, as (column, rank).
    fn want(&mut self, ranks: Vec<(usize, u64)>) {
        self.group_of = ranks.iter().map(|r| r.0).collect();
        self.ranks = ranks
            .into_iter()
            .map(|(column, rank)| Rank {
                column,
                rank,
                prefix: 0,
                bits: 0,
                collect: false,
                value: None,
            })
            .collect();
    }

    /// Narrows every open rank by what the pass gathered, then sets up the next pass; returns
    /// whether a next pass is needed.
    fn narrow(&mut self) -> Result<bool, String> {
        let changed = || "the runs changed between two passes over them".to_string();
        for g in &mut self.groups {
            if let Gather::Collect(v) = &mut g.gather {
                v.sort_unstable();
            }
        }
        for (r, &g) in self.ranks.iter_mut().zip(&self.group_of) {
            if r.value.is_some() {
                continue;
            }
            let group = &self.groups[g];
            match &group.gather {
                Gather::Collect(v) => {
                    r.value = Some(*v.get(r.rank as usize).ok_or_else(changed)?);
                }
                Gather::Histogram(h) => {
                    let d = group.digit_bits();
                    let mut before = 0u64;
                    let (bin, count) = h
                        .iter()
                        .enumerate()
                        .find_map(|(j, &c)| {
                            if r.rank < before + c {
                                Some((j as u64, c))
                            } else {
                                before += c;
                                None
                            }
                        })
                        .ok_or_else(changed)?;
                    r.rank -= before;
                    r.prefix = if group.bits == 0 {
                        bin
                    } else {
                        (group.prefix << d) | bin
                    };
                    r.bits = group.bits + d;
                    if r.bits == 64 {
                        r.value = Some(r.prefix);
                    } else {
                        r.collect = count <= COLLECT;
                    }
                }
            }
        }
        // The next pass: one group per (column, prefix, way of gathering) still open.
        let mut index: HashMap<(usize, u32, u64, bool), usize> = HashMap::new();
        self.groups.clear();
        self.of_column.iter_mut().for_each(Vec::clear);
        for (r, g) in self.ranks.iter().zip(self.group_of.iter_mut()) {
            if r.value.is_some() {
                continue;
            }
            let id = (r.column, r.bits, r.prefix, r.collect);
            *g = *index.entry(id).or_insert_with(|| {
                let gather = if r.collect {
                    Gather::Collect(Vec::new())
                } else {
                    Gather::Histogram(vec![0; 1 << DIGIT_BITS.min(64 - r.bits)])
                };
                self.groups.push(Group {
                    prefix: r.prefix,
                    bits: r.bits,
                    gather,
                });
                self.of_column[r.column].push(self.groups.len() - 1);
                self.groups.len() - 1
            });
        }
        Ok(!self.groups.is_empty())
    }

    fn value(&self, i: usize) -> f64 {
        self.ranks[i].value.map_or(f64::NAN, unkey)
    }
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
    let nc = controllers;
    let ncols = nc * SUBSETS.len() * METRICS.len();
    let pairs: Vec<(usize, usize)> = (0..nc)
        .flat_map(|a| (a + 1..nc).map(move |b| (a, b)))
        .collect();
    let mut counts = vec![[0u64; 1 + RunStatus::FAILURES.len()]; nc];
    let mut columns: Vec<Column> = (0..ncols).map(|_| Column::new()).collect();
    let mut range = vec![(f64::INFINITY, f64::NEG_INFINITY); nc];
    let zero = PairSums {
        n: 0,
        sum: -0.0,
        squares: -0.0,
        a_wins: 0,
        b_wins: 0,
    };
    let mut pair_sums = vec![[zero; 2]; pairs.len()];
    let mut sel = Selection::first_pass(ncols);
    let mut state = StreamingState::default();

    // Pass 1: counts, sums, maxima, the histograms' ranges, paired sums, leading digits.
    walk(
        source,
        nc,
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
    state.passes = 1;
    state.peak_held = sel.held();
    for col in &mut columns {
        col.mean = col.sum.sum() / col.n as f64;
    }
    let pair_mean = |ps: &PairSums| ps.sum / ps.n as f64;
    // The ranks each column's quantiles need.
    let mut wanted = Vec::new();
    let mut rank_of: HashMap<(usize, u64), usize> = HashMap::new();
    for (i, col) in columns.iter().enumerate() {
        if col.n < 2 {
            continue; // n = 0: NaN; n = 1: the value itself, the maximum.
        }
        for p in QUANTILES {
            let h = (col.n - 1) as f64 * p;
            let lo = h.floor() as u64;
            for r in [lo, (lo + 1).min(col.n - 1)] {
                rank_of.entry((i, r)).or_insert_with(|| {
                    wanted.push((i, r));
                    wanted.len() - 1
                });
            }
        }
    }
    sel.want(wanted);
    let mut more = sel.narrow()?;
    let mut histograms: Vec<Histogram> = range
        .iter()
        .map(|&(lo, hi)| Histogram::new(lo, hi, RMSE_BINS))
        .collect();

    // Pass 2: squares about the means, the histograms' counts, and the next digits.
    walk(
        source,
        nc,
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
    state.passes = 2;
    state.peak_held = state.peak_held.max(sel.held());
    for col in &mut columns {
        if col.n > 1 {
            col.var = col.squares.sum() / (col.n as f64 - 1.0);
        }
    }
    if more {
        more = sel.narrow()?;
    }
    // Passes 3…: the remaining digits.
    while more {
        walk(
            source,
            nc,
            |c, st, m| each_value(c, st, m, |i, v| sel.observe(i, key(v))),
            |_, _| {},
        )?;
        state.passes += 1;
        state.peak_held = state.peak_held.max(sel.held());
        more = sel.narrow()?;
    }

    let stats_of = |i: usize| {
        let col = &columns[i];
        let max = col.max.map_or(f64::NAN, unkey);
        let at = |r: usize| {
            if col.n == 1 {
                max
            } else {
                sel.value(rank_of[&(i, r as u64)])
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
    };
    let summaries = (0..nc)
        .map(|c| {
            let n: u64 = counts[c].iter().sum();
            let n_failed: [u64; 4] = std::array::from_fn(|i| counts[c][i + 1]);
            let over = |s: usize| -> Vec<MetricStats> {
                (0..METRICS.len())
                    .map(|k| stats_of(column_index(c, s, k)))
                    .collect()
            };
            ControllerSummary::from_counts(c, n, counts[c][0], n_failed, over(0), over(1))
        })
        .collect();
    let pairs = pairs
        .iter()
        .zip(&pair_sums)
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
    let rmse_histograms = histograms.iter().map(Histogram::bins).collect();
    Ok((
        Statistics {
            summaries,
            pairs,
            rmse_histograms,
        },
        state,
    ))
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
