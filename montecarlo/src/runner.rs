//! Runs a study's samples in parallel: every controller on every sampled plant.
//!
//! Samples are processed in chunks of [`CHUNK`]; within a chunk rayon runs batches of
//! [`LANES`] consecutive samples in parallel (each controller's four runs in lockstep,
//! bit-for-bit the runs alone) and collects them in index order, so results are bit-identical for any number of threads. Each
//! finished chunk goes to a sink (the Parquet writer) and is dropped: no time series and no
//! more than one chunk of rows are held. An interrupt flag stops new samples; the finished ones
//! of the current chunk are still handed over.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use pouch_sim::closed_loop::{RunOutcome, Scenario, simulate_batch};
use pouch_sim::lanes::LANES;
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

/// The scenario of controller `c` on `draw` (common random numbers: same plant, disturbance
/// and noise seed for every controller).
fn scenario(study: &Study, c: usize, draw: &Draw) -> Scenario {
    on_draw(study.scenario(c), draw.clone())
}

/// `s` on the sampled plant, disturbance and noise seed of `draw`.
pub(crate) fn on_draw(mut s: Scenario, draw: Draw) -> Scenario {
    s.plant = draw.plant;
    s.disturbance = draw.disturbance;
    s.seed = draw.seed;
    s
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
        // Batches of LANES consecutive samples; collected in index order.
        let results: Vec<Option<Result<Vec<SampleResult>, DrawError>>> = pool.install(|| {
            (start..end)
                .step_by(LANES)
                .collect::<Vec<_>>()
                .into_par_iter()
                .map(|i0| {
                    if interrupt.load(Ordering::Relaxed) {
                        return None;
                    }
                    let draws = (i0..(i0 + LANES as u64).min(end))
                        .map(|i| sampler.draw(i))
                        .collect::<Result<Vec<_>, _>>();
                    let r = draws.map(|d| run_samples(study, d));
                    if let Ok(done) = &r {
                        progress.inc(done.len() as u64);
                    }
                    Some(r)
                })
                .collect()
        });
        let mut done = Vec::with_capacity((end - start) as usize);
        for r in results.into_iter().flatten() {
            done.extend(r.map_err(RunError::Draw)?);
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
