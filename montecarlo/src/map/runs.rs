//! The runs of a gain-limit map: every cell of the grid on the same N samples of
//! `[uncertainty]`, cells in parallel batches of about 4096 runs, each cell's samples
//! [`LANES`] at a time (a batch of lanes is bit for bit its runs alone,
//! [`pouch_sim::run::closed_loop::simulate_batch`]), with each batch's spectral-radius predictions
//! ([`pouch_sim::analysis::sampled_stability`]) computed beside the runs, one continuous-time
//! nominal run for the cells that differ only in their `[digital]` knobs. Draws are made again per cell from the seed and the
//! sample index, so memory does not grow with the sample count. An interrupt stops the runs in
//! progress; the cells that finished are kept.

use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::ProgressBar;
use rayon::prelude::*;

use pouch_sim::Scenario;
use pouch_sim::analysis::sampled_stability::{StabilityPrediction, predict_all, same_nominal_run};
use pouch_sim::analysis::theory::bound;
use pouch_sim::config::study::Study;
use pouch_sim::numeric::lanes::LANES;
use pouch_sim::run::closed_loop::simulate_batch;

use crate::map::cell::{CellSummary, RunRecord, summarize_cell};
use crate::map::sweep::{Cell, Sweep};
use crate::sampling::uncertainty::{DrawError, Sampler};
use crate::study::runner::on_draw;

/// One cell's runs in sample order: `None` where an interrupt stopped them, an error where a
/// draw failed.
type CellRuns = Vec<Option<Result<RunRecord, DrawError>>>;

/// Cells per parallel batch (each of N samples).
fn batch_cells(samples: u64) -> usize {
    ((4096 / samples.max(1)) as usize).max(1)
}

/// Everything the runs of a map read: its cells with their nominal scenarios, the sampler of
/// `[uncertainty]`, the samples per cell, the progress bar and the interrupt flag.
pub(crate) struct MapRuns<'a> {
    /// The study.
    pub(crate) study: &'a Study,
    /// Its sweep.
    pub(crate) sweep: &'a Sweep,
    /// The cells, in [`Sweep::cells`] order.
    pub(crate) cells: &'a [Cell],
    /// Each cell's nominal scenario.
    pub(crate) scenarios: &'a [Scenario],
    /// The draws.
    pub(crate) sampler: &'a Sampler<'a>,
    /// Samples per cell.
    pub(crate) samples: u64,
    /// Counts the runs.
    pub(crate) progress: &'a ProgressBar,
    /// Set by Ctrl-C.
    pub(crate) interrupt: &'a AtomicBool,
}

impl MapRuns<'_> {
    /// Runs every cell, batch after batch in `pool`, until done or interrupted: the summaries of
    /// the cells that finished, in order; the first failed draw stops the map.
    pub(crate) fn run(&self, pool: &rayon::ThreadPool) -> Result<Vec<CellSummary>, DrawError> {
        let mut summaries: Vec<CellSummary> = Vec::with_capacity(self.cells.len());
        let batch = batch_cells(self.samples);
        for first in (0..self.cells.len()).step_by(batch) {
            if self.interrupt.load(Ordering::Relaxed) {
                break;
            }
            let last = (first + batch).min(self.cells.len());
            // The predictions run beside the runs, so that no core waits at the batch's end.
            let (records, predictions) = pool.install(|| {
                rayon::join(
                    || self.batch_runs(first..last),
                    || self.predictions(first..last),
                )
            });
            for ((c, runs), prediction) in (first..last).zip(records).zip(predictions) {
                let Some(runs) = runs.into_iter().collect::<Option<Vec<_>>>() else {
                    break;
                };
                let runs = runs.into_iter().collect::<Result<Vec<_>, _>>()?;
                let scenario = &self.scenarios[c];
                summaries.push(summarize_cell(
                    &self.cells[c],
                    &runs,
                    bound(&scenario.controller, &scenario.model, &self.study.theory),
                    prediction,
                ));
            }
        }
        Ok(summaries)
    }

    /// The runs of the cells `cells`, in parallel.
    fn batch_runs(&self, cells: Range<usize>) -> Vec<CellRuns> {
        cells
            .into_par_iter()
            .map(|c| self.cell_runs(&self.scenarios[c]))
            .collect()
    }

    /// The spectral-radius predictions of the cells `cells`, in parallel: the cells that
    /// differ only in their `[digital]` knobs (consecutive, the knobs being the last axes) share
    /// one continuous-time nominal run ([`predict_all`]).
    fn predictions(&self, cells: Range<usize>) -> Vec<Option<StabilityPrediction>> {
        let scenarios: Vec<&Scenario> = self.scenarios[cells].iter().collect();
        let groups: Vec<&[&Scenario]> = scenarios.chunk_by(|a, b| same_nominal_run(a, b)).collect();
        groups
            .into_par_iter()
            .flat_map_iter(|g| predict_all(g, self.sweep.prediction_spacing))
            .collect()
    }

    /// One cell's samples, [`LANES`] at a time in parallel; none after an interrupt.
    fn cell_runs(&self, scenario: &Scenario) -> CellRuns {
        let n = self.samples as usize;
        let batches: Vec<Option<Result<Vec<RunRecord>, DrawError>>> = (0..n)
            .step_by(LANES)
            .collect::<Vec<_>>()
            .into_par_iter()
            .map(|i0| {
                if self.interrupt.load(Ordering::Relaxed) {
                    return None;
                }
                Some(self.lanes(scenario, i0..(i0 + LANES).min(n)))
            })
            .collect();
        batches
            .into_iter()
            .flat_map(|b| match b {
                Some(Ok(records)) => records.into_iter().map(|r| Some(Ok(r))).collect(),
                Some(Err(e)) => vec![Some(Err(e))],
                None => vec![None],
            })
            .collect()
    }

    /// Samples `samples` (at most [`LANES`]) of the cell of `scenario`, run together.
    fn lanes(
        &self,
        scenario: &Scenario,
        samples: Range<usize>,
    ) -> Result<Vec<RunRecord>, DrawError> {
        let batch = samples
            .map(|i| {
                let d = self.sampler.draw(i as u64)?;
                Ok(on_draw(scenario, &d))
            })
            .collect::<Result<Vec<_>, DrawError>>()?;
        let outcomes = simulate_batch(&batch);
        self.progress.inc(batch.len() as u64);
        Ok(outcomes.iter().map(RunRecord::of).collect())
    }
}
