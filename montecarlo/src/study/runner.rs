//! Runs a study's samples in parallel: every controller on every sampled plant.
//!
//! Samples are processed in chunks of [`CHUNK`]; within a chunk rayon runs batches of
//! [`LANES`] consecutive samples in parallel (each controller's four runs in lockstep,
//! bit-for-bit the runs alone) and collects them in index order, so results are bit-identical for any number of threads. Each
//! finished chunk goes to a sink (the Parquet writer), on the calling thread while the next
//! chunk runs, and is dropped: no time series and no more than two chunks of rows are held. An
//! interrupt flag stops new samples; the finished ones of the current chunk up to the first
//! that did not run are still handed over. The progress
//! bar's rate is printed to three significant figures ([`three_significant`]).

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use pouch_sim::config::study::Study;
use pouch_sim::numeric::lanes::LANES;
use pouch_sim::run::closed_loop::{RunOutcome, Scenario, simulate_batch};

use crate::sampling::uncertainty::{Draw, DrawError, Sampler};

/// Samples per chunk by default (`--checkpoint-every`).
pub const CHUNK: u64 = 2048;

/// Samples per row group of `runs.parquet` (4 chunks), counted from its first row. polars'
/// Parquet writer keeps about 3 kB of metadata per column and row group until it writes the
/// footer (`pouch-parquet`'s `retained` test): ≈ 45 bytes a sample (30 columns) in
/// groups of [`CHUNK`] samples, ≈ 11 in these. A group's rows are held while it is written
/// (≈ 6 MB of three controllers'), so larger groups trade a fixed cost for the slope (at this
/// size the two meet near 300 000 samples: README, Memory).
pub const RUNS_GROUP: u64 = 4 * CHUNK;

/// The most samples a chunk may have (`--checkpoint-every`): a chunk's rows are held in memory.
pub const MAX_CHUNK: u64 = 65_536;

/// One sample's draw and its runs, one per controller in study order.
#[derive(Debug, Clone)]
pub struct SampleResult {
    /// The draw.
    pub draw: Draw,
    /// Outcomes per controller.
    pub outcomes: Vec<RunOutcome>,
}

/// The scenario of controller `c` on `draw` (common random numbers: same plant, disturbance
/// and noise seed for every controller).
pub fn scenario(study: &Study, c: usize, draw: &Draw) -> Scenario {
    on_draw(&study.scenario(c), draw)
}

/// `template` (a controller with its gains) on the sampled plant, disturbance and noise seed
/// of `draw`.
pub fn on_draw(template: &Scenario, draw: &Draw) -> Scenario {
    let mut s = template.clone();
    s.plant = draw.plant;
    s.disturbance = draw.disturbance.clone();
    s.seed = draw.seed;
    s
}

/// `template` on every draw, in parallel on the current rayon pool, [`LANES`] draws to a
/// batch ([`simulate_batch`]); outcomes in draw order, so the same for any thread count.
pub fn run_on_draws(template: &Scenario, draws: &[Draw]) -> Vec<RunOutcome> {
    draws
        .par_chunks(LANES)
        .flat_map_iter(|chunk| {
            let batch: Vec<Scenario> = chunk.iter().map(|d| on_draw(template, d)).collect();
            simulate_batch(&batch)
        })
        .collect()
}

/// Runs up to [`LANES`] samples for every controller, each controller's runs four at a time
/// in lockstep ([`simulate_batch`]: bit-for-bit the runs alone, faster).
pub fn run_samples(study: &Study, draws: Vec<Draw>) -> Vec<SampleResult> {
    let mut outcomes: Vec<Vec<RunOutcome>> = vec![Vec::new(); draws.len()];
    for c in 0..study.controllers.len() {
        let batch: Vec<Scenario> = draws.iter().map(|d| scenario(study, c, d)).collect();
        for (o, out) in outcomes.iter_mut().zip(simulate_batch(&batch)) {
            o.push(out);
        }
    }
    draws
        .into_iter()
        .zip(outcomes)
        .map(|(draw, outcomes)| SampleResult { draw, outcomes })
        .collect()
}

/// A progress bar on stderr, drawn only when stderr is a terminal.
pub fn progress_bar(len: u64, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} samples ({rate} samples/s, ETA {eta})",
        )
        .expect("valid template")
        .with_key(
            "rate",
            |state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write| {
                let _ = w.write_str(&three_significant(state.per_sec()));
            },
        ),
    );
    pb
}

/// `x` to three significant figures, in plain decimal notation (`1234.5` → `1230`,
/// `12.345` → `12.3`, `0.012345` → `0.0123`).
pub fn three_significant(x: f64) -> String {
    if !x.is_finite() {
        return "–".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let digits = |v: f64| v.abs().log10().floor() as i32;
    let scale = |v: f64| 10f64.powi(digits(v) - 2);
    let mut rounded = (x / scale(x)).round() * scale(x);
    // Rounding up to the next power of ten (999.7 → 1000) takes the coarser step.
    rounded = (rounded / scale(rounded)).round() * scale(rounded);
    let decimals = (2 - digits(rounded)).max(0) as usize;
    format!("{rounded:.decimals$}")
}

/// Runs samples `range` in chunks of `chunk` samples, handing each finished chunk to `sink`;
/// returns whether it was interrupted.
#[allow(clippy::too_many_arguments)]
pub fn run_range<E>(
    study: &Study,
    sampler: &Sampler,
    range: Range<u64>,
    chunk: u64,
    pool: &rayon::ThreadPool,
    progress: &ProgressBar,
    interrupt: &AtomicBool,
    sink: impl FnMut(Vec<SampleResult>) -> Result<(), E>,
) -> Result<bool, RunError<E>> {
    let draw = |i| sampler.draw(i);
    run_draws(study, &draw, range, chunk, pool, progress, interrupt, sink)
}

/// [`run_range`] with the draw of index `i` given by `draw` (a sensitivity design's runs).
///
/// The sink of a chunk runs on the calling thread while `pool` runs the next chunk: writing a
/// chunk (a Parquet file and its `fsync`) leaves no core idle. `sink` still sees the chunks
/// one at a time and in sample order, so its output is what it is without the overlap; at most
/// two chunks' results are held (the one being handed over and the one running). A failing
/// sink stops the run after the chunk running beside it (whose results are dropped); a failed
/// draw stops it after the sink of the chunk before.
#[allow(clippy::too_many_arguments)]
pub fn run_draws<E>(
    study: &Study,
    draw: &(dyn Fn(u64) -> Result<Draw, DrawError> + Sync),
    range: Range<u64>,
    chunk: u64,
    pool: &rayon::ThreadPool,
    progress: &ProgressBar,
    interrupt: &AtomicBool,
    mut sink: impl FnMut(Vec<SampleResult>) -> Result<(), E>,
) -> Result<bool, RunError<E>> {
    let chunks = ChunkRunner {
        study,
        draw,
        pool,
        progress,
        interrupt,
    };
    let mut start = range.start;
    // The chunk that ran and waits for the sink.
    let mut finished: Option<Vec<SampleResult>> = None;
    loop {
        let next = (start < range.end && !interrupt.load(Ordering::Relaxed))
            .then(|| start..(start + chunk.max(1)).min(range.end));
        if next.is_none() && finished.is_none() {
            return Ok(interrupt.load(Ordering::Relaxed));
        }
        let (ran, sunk) = std::thread::scope(|scope| {
            let running = next.clone().map(|r| scope.spawn(|| chunks.run(r)));
            let sunk = finished.take().map_or(Ok(()), &mut sink);
            let ran = running.map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
            (ran, sunk)
        });
        sunk.map_err(RunError::Sink)?;
        let Some(ran) = ran else {
            continue;
        };
        let (done, complete) = ran.map_err(RunError::Draw)?;
        if !done.is_empty() {
            finished = Some(done);
        }
        if !complete {
            // Interrupted: hand over what finished, start nothing more.
            if let Some(last) = finished.take() {
                sink(last).map_err(RunError::Sink)?;
            }
            return Ok(true);
        }
        start = next.expect("ran").end;
    }
}

/// What a chunk's runs read: the study, the draws, the pool, the progress bar and the interrupt.
struct ChunkRunner<'a> {
    study: &'a Study,
    draw: &'a (dyn Fn(u64) -> Result<Draw, DrawError> + Sync),
    pool: &'a rayon::ThreadPool,
    progress: &'a ProgressBar,
    interrupt: &'a AtomicBool,
}

impl ChunkRunner<'_> {
    /// Runs the samples `range` in `pool`, in batches of [`LANES`] consecutive samples: the
    /// finished batches before the first unstarted one (what is kept, and checkpointed, is
    /// always a contiguous range of samples) and whether that is all of `range`.
    fn run(&self, range: Range<u64>) -> Result<(Vec<SampleResult>, bool), DrawError> {
        let (start, end) = (range.start, range.end);
        let results: Vec<Option<Result<Vec<SampleResult>, DrawError>>> = self.pool.install(|| {
            (start..end)
                .step_by(LANES)
                .collect::<Vec<_>>()
                .into_par_iter()
                .map(|i0| {
                    if self.interrupt.load(Ordering::Relaxed) {
                        return None;
                    }
                    let draws = (i0..(i0 + LANES as u64).min(end))
                        .map(self.draw)
                        .collect::<Result<Vec<_>, _>>();
                    let r = draws.map(|d| run_samples(self.study, d));
                    if let Ok(done) = &r {
                        self.progress.inc(done.len() as u64);
                    }
                    Some(r)
                })
                .collect()
        });
        let mut done = Vec::with_capacity((end - start) as usize);
        for r in results.into_iter().map_while(|r| r) {
            done.extend(r?);
        }
        let complete = done.len() as u64 == end - start;
        Ok((done, complete))
    }
}

/// Why a range could not be run.
#[derive(Debug)]
pub enum RunError<E> {
    /// A draw was unusable (e.g. a sampled value outside its physical range).
    Draw(DrawError),
    /// The sink failed.
    Sink(E),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::uncertainty::Uncertainty;

    /// A short two-controller study with an uncertain damping.
    fn study() -> Study {
        Study::from_str(
            "[run]\nduration = 1.0\nt_on = 0.5\ntime = \"digital\"\n[uncertainty]\n\
             [uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 0.1 }\n\
             [[controller]]\nkind = \"pid\"\n[[controller]]\nkind = \"simplified\"\n",
            "s.toml",
        )
        .unwrap()
    }

    /// Runs samples `0..n` in chunks of `chunk` with `sink`, the draw failing at `fail_at`.
    fn run<E>(
        n: u64,
        chunk: u64,
        fail_at: Option<u64>,
        interrupt: &AtomicBool,
        sink: impl FnMut(Vec<SampleResult>) -> Result<(), E>,
    ) -> Result<bool, RunError<E>> {
        let s = study();
        let unc = Uncertainty::from_study(&s).unwrap();
        let sampler = Sampler::new(&s, &unc, 5, n);
        let draw = |i: u64| match fail_at {
            Some(f) if i == f => Err(DrawError {
                index: i,
                message: "refused".into(),
            }),
            _ => sampler.draw(i),
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let progress = ProgressBar::hidden();
        run_draws(&s, &draw, 0..n, chunk, &pool, &progress, interrupt, sink)
    }

    /// Each handed-over chunk's sample range and its runs' RMSE bits.
    type Seen = Vec<(Range<u64>, Vec<u64>)>;

    fn seen(chunk: &[SampleResult]) -> (Range<u64>, Vec<u64>) {
        let first = chunk[0].draw.index;
        let bits = chunk
            .iter()
            .flat_map(|r| r.outcomes.iter().map(|o| o.metrics.rmse_mm.to_bits()))
            .collect();
        (first..first + chunk.len() as u64, bits)
    }

    #[test]
    fn chunks_reach_the_sink_in_order_and_equal_one_chunk() {
        let never = AtomicBool::new(false);
        let mut chunked: Seen = Vec::new();
        let r = run(10, 3, None, &never, |c| {
            chunked.push(seen(&c));
            Ok::<(), ()>(())
        });
        assert!(!r.unwrap());
        let ranges: Vec<Range<u64>> = chunked.iter().map(|c| c.0.clone()).collect();
        assert_eq!(ranges, [0..3, 3..6, 6..9, 9..10]);
        let mut whole: Seen = Vec::new();
        run(10, 10, None, &never, |c| {
            whole.push(seen(&c));
            Ok::<(), ()>(())
        })
        .unwrap();
        let bits: Vec<u64> = chunked.into_iter().flat_map(|c| c.1).collect();
        assert_eq!(bits.len(), 20);
        assert_eq!(bits, whole[0].1);
    }

    #[test]
    fn a_failing_sink_or_draw_stops_the_run_after_the_chunks_before() {
        let never = AtomicBool::new(false);
        let mut calls = 0;
        let r = run(12, 3, None, &never, |_| {
            calls += 1;
            if calls == 2 { Err("disk full") } else { Ok(()) }
        });
        assert!(matches!(r, Err(RunError::Sink("disk full"))));
        assert_eq!(calls, 2);
        let mut ranges = Vec::new();
        let r = run(12, 3, Some(7), &never, |c| {
            ranges.push(seen(&c).0);
            Ok::<(), ()>(())
        });
        assert!(matches!(r, Err(RunError::Draw(DrawError { index: 7, .. }))));
        assert_eq!(ranges, [0..3, 3..6]);
    }

    #[test]
    fn an_interrupt_hands_over_a_contiguous_prefix() {
        let interrupt = AtomicBool::new(false);
        let mut ranges = Vec::new();
        let r = run(40, 8, None, &interrupt, |c| {
            ranges.push(seen(&c).0);
            interrupt.store(true, Ordering::Relaxed);
            Ok::<(), ()>(())
        });
        assert!(r.unwrap());
        // The first chunk, and of the one that ran beside its sink what finished.
        assert_eq!(ranges[0], 0..8);
        assert!(ranges.len() <= 2, "{ranges:?}");
        if let Some(second) = ranges.get(1) {
            assert_eq!(second.start, 8);
            assert!(second.end <= 16);
        }
    }

    #[test]
    fn rates_have_three_significant_figures() {
        for (x, want) in [
            (1234.5, "1230"),
            (123.45, "123"),
            (12.345, "12.3"),
            (1.0, "1.00"),
            (0.012345, "0.0123"),
            (999.7, "1000"),
            (99.96, "100"),
            (48_213.0, "48200"),
            (0.0, "0"),
        ] {
            assert_eq!(three_significant(x), want, "{x}");
        }
    }
}
