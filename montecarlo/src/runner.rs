//! Runs a study's samples in parallel: every controller on every sampled plant.
//!
//! Samples are processed in chunks of [`CHUNK`]; within a chunk rayon runs them in parallel and
//! collects them in index order, so results are bit-identical for any number of threads. Each
//! finished chunk goes to a sink (the Parquet writer) and is dropped: no time series and no
//! more than one chunk of rows are held. An interrupt flag stops new samples; the finished ones
//! of the current chunk are still handed over.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use pouch_sim::closed_loop::{RunOutcome, simulate};
use pouch_sim::study::Study;

use crate::uncertainty::{Draw, DrawError, Sampler};

/// Samples per chunk.
pub const CHUNK: u64 = 2048;

/// One sample's draw and its runs, one per controller in study order.
#[derive(Debug, Clone)]
pub struct SampleResult {
    /// The draw.
    pub draw: Draw,
    /// Outcomes per controller.
    pub outcomes: Vec<RunOutcome>,
}

/// Runs one sample for every controller (common random numbers: same plant, disturbance and
/// noise seed for all).
pub fn run_sample(study: &Study, draw: Draw) -> SampleResult {
    let outcomes = (0..study.controllers.len())
        .map(|c| {
            let mut s = study.scenario(c);
            s.plant = draw.plant;
            s.disturbance = draw.disturbance.clone();
            s.seed = draw.seed;
            simulate(&s, |_| {})
        })
        .collect();
    SampleResult { draw, outcomes }
}

/// A progress bar on stderr, drawn only when stderr is a terminal.
pub fn progress_bar(len: u64, show: bool) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} samples ({per_sec}, ETA {eta})",
        )
        .expect("valid template"),
    );
    pb
}

/// Runs samples `range`, handing each finished chunk to `sink`; returns whether it was
/// interrupted.
pub fn run_range<E>(
    study: &Study,
    sampler: &Sampler,
    range: Range<u64>,
    pool: &rayon::ThreadPool,
    progress: &ProgressBar,
    interrupt: &AtomicBool,
    mut sink: impl FnMut(Vec<SampleResult>) -> Result<(), E>,
) -> Result<bool, RunError<E>> {
    let mut start = range.start;
    while start < range.end {
        let end = (start + CHUNK).min(range.end);
        let results: Vec<Option<Result<SampleResult, DrawError>>> = pool.install(|| {
            (start..end)
                .into_par_iter()
                .map(|i| {
                    if interrupt.load(Ordering::Relaxed) {
                        return None;
                    }
                    let r = sampler.draw(i).map(|d| run_sample(study, d));
                    progress.inc(1);
                    Some(r)
                })
                .collect()
        });
        let mut done = Vec::with_capacity(results.len());
        for r in results.into_iter().flatten() {
            done.push(r.map_err(RunError::Draw)?);
        }
        sink(done).map_err(RunError::Sink)?;
        if interrupt.load(Ordering::Relaxed) {
            return Ok(true);
        }
        start = end;
    }
    Ok(false)
}

/// Why a range could not be run.
#[derive(Debug)]
pub enum RunError<E> {
    /// A draw was unusable (e.g. a sampled value outside its physical range).
    Draw(DrawError),
    /// The sink failed.
    Sink(E),
}
