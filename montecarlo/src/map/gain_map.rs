//! `pouch-mc` on a study with `[sweep]`: the gain-limit map.
//!
//! Every cell of every controller's grid ([`crate::map::sweep`]) runs the same N samples of
//! `[uncertainty]`. Per cell: the status counts (ok, diverged, oscillating, saturated, poor
//! tracking — [`pouch_sim::analysis::classify`]), the fraction ok with its 95 % Clopper–Pearson interval,
//! p50 and p95 of the RMSE over the runs that did not diverge, the median dominant frequency of
//! the oscillating runs, the median RMS of the high-passed error over the final window (the
//! size of what is left of a limit cycle), the §8 bound and conditions of the cell's gains with
//! the model, and the spectral-radius prediction of the nominal cell
//! ([`pouch_sim::analysis::sampled_stability`]). A cell is ok when at least 95 % of its samples are;
//! prediction and simulation agree when "predicted stable" equals "cell ok", and where they
//! do not the note says in words which to trust and why ([`CellSummary::note`]).
//!
//! Output folder: `gain_map.parquet`, `gain_limits.parquet`, `manifest.json`, and a heatmap per
//! controller (`map_<controller>*.png/.svg`). Written under temporary names and moved into
//! place at the end; an interrupted map keeps the cells that finished.
//!
//! This file holds the map as a whole ([`run_map`], [`MapResult`], [`MapProvenance`]); a cell's
//! figures are [`crate::map::cell`], the runs `crate::map::runs`, the tables,
//! printouts and folder [`crate::map::output`].

use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::Serialize;

use pouch_sim::config::study::Study;

use crate::McError;
use crate::map::gain_limits::{GainLimit, gain_limits};
use crate::map::runs::MapRuns;
use crate::map::sweep::Sweep;
use crate::output::origin::Origin;
use crate::sampling::uncertainty::{DrawError, Sampler, Uncertainty};
use crate::study::run::{RunOptions, thread_pool};
use crate::study::runner::progress_bar;
use crate::study::source::StudySource;

pub use crate::map::cell::CellSummary;
pub use crate::map::output::{limits_frame, map_frame, to_json, to_table};

/// The files a map writes into its folder (besides its heatmaps).
pub const MAP_OUTPUTS: [&str; 3] = ["gain_map.parquet", "gain_limits.parquet", "manifest.json"];

/// A finished map.
#[derive(Debug)]
pub struct MapResult {
    /// The study.
    pub study: Study,
    /// Its sweep.
    pub sweep: Sweep,
    /// Per cell, in [`Sweep::cells`] order (only finished cells after an interrupt).
    pub cells: Vec<CellSummary>,
    /// The gain limits.
    pub limits: Vec<GainLimit>,
    /// Provenance written into the outputs.
    pub provenance: MapProvenance,
    /// Wall time, s.
    pub seconds: f64,
}

/// Where a map's numbers came from.
#[derive(Debug, Clone, Serialize)]
pub struct MapProvenance {
    /// Tool, version, study file and its SHA-256, seed and generator.
    #[serde(flatten)]
    pub origin: Origin,
    /// Samples per cell.
    pub samples: u64,
    /// Cells of the whole map.
    pub cells: usize,
    /// Cells that finished.
    pub cells_done: usize,
    /// Whether every cell finished.
    pub complete: bool,
    /// What the study cannot mean as written ([`crate::study::warnings`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

/// Refuses the options a map cannot take: the sample and thread counts' bounds, `--shard`
/// and `--resume`.
fn check_map_options(opts: &RunOptions) -> Result<(), McError> {
    opts.check_counts()?;
    if opts.shard.is_some() {
        return Err(McError::Usage(
            "--shard is for Monte-Carlo studies; a [sweep] map runs whole (split its grid into several study files to spread it)".into(),
        ));
    }
    if opts.resume {
        return Err(McError::Usage(
            "--resume continues Monte-Carlo studies; a [sweep] map runs whole".into(),
        ));
    }
    Ok(())
}

/// Runs the gain map of the study `source` (read once, by the caller).
pub fn run_map(
    source: StudySource,
    opts: &RunOptions,
    interrupt: &AtomicBool,
) -> Result<MapResult, McError> {
    let StudySource { name, text, study } = source;
    let sweep = Sweep::from_study(&study)?
        .ok_or_else(|| McError::Usage(format!("{name}: has no [sweep]; nothing to map")))?;
    let unc = Uncertainty::from_study(&study).map_err(McError::Uncertainty)?;
    check_map_options(opts)?;
    let mut folder = crate::output::folder::ResultFolder::open(&opts.out, opts.force)?;
    folder.notes.iter().for_each(|n| (opts.note)(n));
    let started = Instant::now();
    let seed = opts.seed.unwrap_or(study.run.seed);
    let sampler = Sampler::new(&study, &unc, seed, opts.samples);
    // Every draw is checked once up front, but none is kept: each cell draws its samples again
    // as it runs them, four at a time (the same function of the seed and the index), so memory
    // does not grow with the sample count.
    let draw_error = |d: DrawError| McError::Usage(format!("{name}: {d}"));
    for i in 0..opts.samples {
        sampler.draw(i).map_err(draw_error)?;
    }
    let cells = sweep.cells();
    let scenarios = cells
        .iter()
        .map(|c| sweep.scenario(&study, c))
        .collect::<Result<Vec<_>, _>>()?;
    let pool = thread_pool(opts.threads)?;
    let n = opts.samples;
    let progress = progress_bar(cells.len() as u64 * n, opts.progress);
    let runs = MapRuns {
        study: &study,
        sweep: &sweep,
        cells: &cells,
        scenarios: &scenarios,
        sampler: &sampler,
        samples: n,
        progress: &progress,
        interrupt,
    };
    let summaries = runs.run(&pool).map_err(draw_error)?;
    progress.finish_and_clear();
    let limits = gain_limits(&sweep, &summaries);
    let provenance = MapProvenance {
        origin: Origin::new("pouch-mc", &name, &text, seed),
        samples: n,
        cells: cells.len(),
        cells_done: summaries.len(),
        complete: summaries.len() == cells.len(),
        warnings: crate::study::warnings::study_warnings(&study, &unc, n),
    };
    let result = MapResult {
        study,
        sweep,
        cells: summaries,
        limits,
        provenance,
        seconds: 0.0,
    };
    crate::map::output::write_map(&result, &mut folder)?;
    Ok(MapResult {
        seconds: started.elapsed().as_secs_f64(),
        ..result
    })
}
