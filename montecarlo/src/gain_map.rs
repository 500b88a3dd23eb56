//! `pouch-mc` on a study with `[sweep]`: the gain-limit map.
//!
//! Every cell of every controller's grid ([`crate::sweep`]) runs the same N samples of
//! `[uncertainty]`. Per cell: the status counts (ok, diverged, oscillating, saturated, poor
//! tracking — [`pouch_sim::classify`]), the fraction ok with its 95 % Clopper–Pearson interval,
//! p50 and p95 of the RMSE over the runs that did not diverge, the median dominant frequency of
//! the oscillating runs, the median RMS of the high-passed error over the final window (the
//! size of what is left of a limit cycle), the §8 bound and conditions of the cell's gains with
//! the model, and the spectral-radius prediction of the nominal cell
//! ([`pouch_sim::sampled_stability`]). A cell is ok when at least 95 % of its samples are;
//! prediction and simulation agree when "predicted stable" equals "cell ok", and where they
//! do not the note says in words which to trust and why ([`CellSummary::note`]).
//!
//! Output folder: `gain_map.parquet`, `gain_limits.parquet`, `manifest.json`, and a heatmap per
//! controller (`map_<controller>*.png/.svg`). Written under temporary names and moved into
//! place at the end; an interrupted map keeps the cells that finished.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use polars::prelude::{Column, DataFrame, PolarsError};
use rayon::prelude::*;
use serde::Serialize;

use pouch_sim::RunStatus;
use pouch_sim::classify::ClassifySettings;
use pouch_sim::closed_loop::simulate_batch;
use pouch_sim::lanes::LANES;
use pouch_sim::sampled_stability::{StabilityPrediction, predict};
use pouch_sim::study::Study;
use pouch_sim::theory::{Bound, bound};

use crate::McError;
use crate::gain_limits::{GainLimit, OK_SHARE, OkRanges, gain_limits};
use crate::runner::progress_bar;
use crate::special::clopper_pearson;
use crate::stats::quantile;
use crate::study_run::{RunOptions, polars_err, read_study, sha256_hex, thread_pool};
use crate::sweep::{Cell, Sweep};
use crate::uncertainty::{DrawError, Sampler, Uncertainty};

/// The files a map writes into its folder (besides its heatmaps).
pub const MAP_OUTPUTS: [&str; 3] = ["gain_map.parquet", "gain_limits.parquet", "manifest.json"];

/// What one run of a cell leaves behind.
#[derive(Debug, Clone, Copy)]
struct RunRecord {
    status: RunStatus,
    rmse_mm: f64,
    oscillation_hz: f64,
    oscillation_error_mm: f64,
}

/// The figures of one cell.
#[derive(Debug, Clone)]
pub struct CellSummary {
    /// The cell.
    pub cell: Cell,
    /// Samples run.
    pub n: u64,
    /// Runs per status: ok, diverged, oscillating, saturated.
    pub n_ok: u64,
    /// Diverged runs.
    pub n_diverged: u64,
    /// Oscillating runs.
    pub n_oscillating: u64,
    /// Saturated runs.
    pub n_saturated: u64,
    /// Runs that track poorly.
    pub n_poor_tracking: u64,
    /// 95 % Clopper–Pearson interval of the fraction ok.
    pub fraction_ok_ci: (f64, f64),
    /// Median RMSE of the runs that did not diverge, mm.
    pub rmse_p50_mm: f64,
    /// 95th percentile of the same, mm.
    pub rmse_p95_mm: f64,
    /// Median dominant frequency of the oscillating runs, Hz.
    pub oscillation_hz: f64,
    /// Median RMS of the high-passed error over the final window of the runs that did not
    /// diverge, mm (what is left of a limit cycle; compare with `[classify] error_rms_mm`).
    pub oscillation_error_p50_mm: f64,
    /// The §8 bound with the cell's gains (none for PID).
    pub bound: Option<Bound>,
    /// The spectral-radius prediction (none in continuous time).
    pub prediction: Option<StabilityPrediction>,
    /// At least 95 % of the samples ok.
    pub cell_ok: bool,
}

impl CellSummary {
    /// Fraction of ok samples.
    pub fn fraction_ok(&self) -> f64 {
        self.n_ok as f64 / self.n.max(1) as f64
    }

    /// Whether prediction and simulation agree (none without a prediction).
    pub fn agreement(&self) -> Option<bool> {
        self.prediction.map(|p| p.stable() == self.cell_ok)
    }

    /// A cell of `n` samples, `n_ok` of them ok and the rest oscillating at 16 Hz (0.02 mm),
    /// RMSE p50/p95 0.05/0.1 mm, without bound or prediction.
    #[cfg(test)]
    pub(crate) fn for_test(cell: Cell, n: u64, n_ok: u64) -> Self {
        Self {
            cell,
            n,
            n_ok,
            n_diverged: 0,
            n_oscillating: n - n_ok,
            n_saturated: 0,
            n_poor_tracking: 0,
            fraction_ok_ci: clopper_pearson(n_ok, n, 0.05),
            rmse_p50_mm: 0.05,
            rmse_p95_mm: 0.1,
            oscillation_hz: 16.0,
            oscillation_error_p50_mm: 0.02,
            bound: None,
            prediction: None,
            cell_ok: n_ok as f64 >= OK_SHARE * n as f64,
        }
    }

    /// The count of each failing status ([`RunStatus::FAILURES`] order).
    pub fn failures(&self) -> [(RunStatus, u64); 4] {
        [
            (RunStatus::Diverged, self.n_diverged),
            (RunStatus::Oscillating, self.n_oscillating),
            (RunStatus::Saturated, self.n_saturated),
            (RunStatus::PoorTracking, self.n_poor_tracking),
        ]
    }

    /// The most frequent failing status (the first in precedence on a tie), if any run failed.
    pub fn dominant_failure(&self) -> Option<RunStatus> {
        self.failures()
            .into_iter()
            .filter(|f| f.1 > 0)
            .fold(None, |best: Option<(RunStatus, u64)>, f| match best {
                Some(b) if b.1 >= f.1 => Some(b),
                _ => Some(f),
            })
            .map(|f| f.0)
    }

    /// What the map says about the cell, in words: the simulated verdict, and where the
    /// prediction disagrees with it, which to trust and why. `classify` holds the thresholds.
    pub fn note(&self, classify: &ClassifySettings) -> String {
        let sim = format!(
            "{:.0} % of {} samples ok ({} diverged, {} oscillating, {} saturated, {} poor tracking)",
            100.0 * self.fraction_ok(),
            self.n,
            self.n_diverged,
            self.n_oscillating,
            self.n_saturated,
            self.n_poor_tracking,
        );
        let Some(p) = self.prediction else {
            return format!(
                "{sim}; no prediction (continuous time, or a delay beyond {} sampling periods)",
                pouch_sim::sampled_stability::MAX_PREDICTION_DELAY_PERIODS
            );
        };
        let rho = format!("ρ = {:.3}", p.rho_max);
        if p.stable() == self.cell_ok {
            return format!(
                "agree: predicted {} ({rho}); {sim}",
                if p.stable() { "stable" } else { "unstable" }
            );
        }
        if !p.stable() {
            // Unstable in small signals, tracking in the simulation.
            return format!(
                "DISAGREE, trust the simulation: the linearised loop is unstable ({rho}, {:.1} Hz), but the growth saturates in a small limit cycle — {:.4} mm RMS of high-passed error (median), below the {} mm threshold (one encoder step) — bounded by the flow law's square root, the quantizers and the clamps; {sim}. The loop tracks; the prediction only warns of that residual cycle",
                p.frequency_hz, self.oscillation_error_p50_mm, classify.error_rms_mm
            );
        }
        let why = match self.dominant_failure() {
            Some(RunStatus::Oscillating) => format!(
                "the simulated loop sustains a limit cycle ({:.1} Hz, {}): encoder and DAC steps, sensor noise or the clamps keep it going, and the prediction, with exact sensors and no clamps, cannot see them",
                self.oscillation_hz,
                if self.oscillation_error_p50_mm > classify.error_rms_mm {
                    format!("{:.4} mm RMS of error", self.oscillation_error_p50_mm)
                } else {
                    format!(
                        "in the set points: the error stays at {:.4} mm RMS, under the {} mm threshold, while the command chatters beyond {} mbar",
                        self.oscillation_error_p50_mm,
                        classify.error_rms_mm,
                        classify.command_rms_mbar
                    )
                }
            ),
            Some(RunStatus::PoorTracking) => format!(
                "the loop is stable but does not follow the reference (RMSE above {} of the reference's RMS): stability is not tracking",
                classify.tracking_share
            ),
            Some(RunStatus::Saturated) => "the set points sit at the clamps, which the small-signal prediction leaves out".into(),
            Some(RunStatus::Diverged) => "runs hit a stroke end or blow up: a large-signal failure the small-signal prediction does not cover".into(),
            _ => "the samples' spread: some of the uncertain plants fail".into(),
        };
        let spread = if self.fraction_ok_ci.1 >= OK_SHARE {
            " (the interval of the fraction ok reaches 95 %: more samples may decide the cell)"
        } else {
            ""
        };
        format!(
            "DISAGREE, trust the simulation: predicted stable ({rho}), but {why}; {sim}{spread}"
        )
    }
}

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
    /// `pouch-mc`.
    pub tool: String,
    /// Its version.
    pub version: String,
    /// The study file as given.
    pub study: String,
    /// SHA-256 of the study file.
    pub study_sha256: String,
    /// Master seed.
    pub seed: u64,
    /// The generator behind it ([`pouch_sim::rng::RNG_NAME`]).
    pub rng: String,
    /// Samples per cell.
    pub samples: u64,
    /// Cells of the whole map.
    pub cells: usize,
    /// Cells that finished.
    pub cells_done: usize,
    /// Whether every cell finished.
    pub complete: bool,
    /// What the study cannot mean as written ([`crate::warnings`]).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
}

/// One cell's runs in sample order: `None` where an interrupt stopped them, an error where a
/// draw failed.
type CellRuns = Vec<Option<Result<RunRecord, DrawError>>>;

/// Cells per parallel batch (each of N samples).
fn batch_cells(samples: u64) -> usize {
    ((4096 / samples.max(1)) as usize).max(1)
}

/// Runs the gain map of the study at `path`.
pub fn run_map(
    path: &Path,
    opts: &RunOptions,
    interrupt: &AtomicBool,
) -> Result<MapResult, McError> {
    let name = path.display().to_string();
    let (study, text) = read_study(path)?;
    let sweep = Sweep::from_study(&study)?
        .ok_or_else(|| McError::Usage(format!("{name}: has no [sweep]; nothing to map")))?;
    let unc = Uncertainty::from_study(&study).map_err(McError::Uncertainty)?;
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
    let mut folder = crate::folder::ResultFolder::open(&opts.out, opts.force)?;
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
    let mut summaries: Vec<CellSummary> = Vec::with_capacity(cells.len());
    let batch = batch_cells(n);
    for first in (0..cells.len()).step_by(batch) {
        if interrupt.load(Ordering::Relaxed) {
            break;
        }
        let last = (first + batch).min(cells.len());
        let (records, predictions): (Vec<CellRuns>, Vec<Option<StabilityPrediction>>) = pool
            .install(|| {
                let records = (first..last)
                    .into_par_iter()
                    .map(|c| {
                        // Samples four at a time (lanes), each batch bit-for-bit its runs alone.
                        let batches: Vec<Option<Result<Vec<RunRecord>, DrawError>>> = (0..n
                            as usize)
                            .step_by(LANES)
                            .collect::<Vec<_>>()
                            .into_par_iter()
                            .map(|i0| {
                                if interrupt.load(Ordering::Relaxed) {
                                    return None;
                                }
                                let batch = (i0..(i0 + LANES).min(n as usize))
                                    .map(|i| {
                                        let d = sampler.draw(i as u64)?;
                                        Ok(crate::runner::on_draw(&scenarios[c], &d))
                                    })
                                    .collect::<Result<Vec<_>, DrawError>>();
                                let batch = match batch {
                                    Ok(b) => b,
                                    Err(e) => return Some(Err(e)),
                                };
                                let outcomes = simulate_batch(&batch);
                                progress.inc(batch.len() as u64);
                                Some(Ok(outcomes
                                    .iter()
                                    .map(|o| RunRecord {
                                        status: o.status,
                                        rmse_mm: o.metrics.rmse_mm,
                                        oscillation_hz: o.oscillation.frequency_hz,
                                        oscillation_error_mm: o.oscillation.error_rms_mm,
                                    })
                                    .collect::<Vec<_>>()))
                            })
                            .collect();
                        batches
                            .into_iter()
                            .flat_map(|b| match b {
                                Some(Ok(records)) => {
                                    records.into_iter().map(|r| Some(Ok(r))).collect()
                                }
                                Some(Err(e)) => vec![Some(Err(e))],
                                None => vec![None],
                            })
                            .collect::<Vec<_>>()
                    })
                    .collect();
                let predictions = (first..last)
                    .into_par_iter()
                    .map(|c| predict(&scenarios[c], sweep.prediction_spacing))
                    .collect();
                (records, predictions)
            });
        for ((c, runs), prediction) in (first..last).zip(records).zip(predictions) {
            let Some(runs) = runs.into_iter().collect::<Option<Vec<_>>>() else {
                break;
            };
            let runs = runs
                .into_iter()
                .collect::<Result<Vec<_>, _>>()
                .map_err(draw_error)?;
            summaries.push(summarize_cell(
                &cells[c],
                &runs,
                bound(&scenarios[c].controller, &scenarios[c].model, &study.theory),
                prediction,
            ));
        }
    }
    progress.finish_and_clear();
    let limits = gain_limits(&sweep, &summaries);
    let provenance = MapProvenance {
        tool: "pouch-mc".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: name,
        study_sha256: sha256_hex(text.as_bytes()),
        seed,
        rng: crate::study_run::rng_name(),
        samples: n,
        cells: cells.len(),
        cells_done: summaries.len(),
        complete: summaries.len() == cells.len(),
        warnings: crate::warnings::study_warnings(&study, &unc, n),
    };
    let result = MapResult {
        study,
        sweep,
        cells: summaries,
        limits,
        provenance,
        seconds: 0.0,
    };
    write_map(&result, &mut folder)?;
    Ok(MapResult {
        seconds: started.elapsed().as_secs_f64(),
        ..result
    })
}

fn summarize_cell(
    cell: &Cell,
    runs: &[RunRecord],
    bound: Option<Bound>,
    prediction: Option<StabilityPrediction>,
) -> CellSummary {
    let count = |s: RunStatus| runs.iter().filter(|r| r.status == s).count() as u64;
    let n = runs.len() as u64;
    let n_ok = count(RunStatus::Ok);
    let mut rmse: Vec<f64> = runs
        .iter()
        .filter(|r| r.status != RunStatus::Diverged && r.rmse_mm.is_finite())
        .map(|r| r.rmse_mm)
        .collect();
    rmse.sort_by(f64::total_cmp);
    let mut residual: Vec<f64> = runs
        .iter()
        .filter(|r| r.status != RunStatus::Diverged && r.oscillation_error_mm.is_finite())
        .map(|r| r.oscillation_error_mm)
        .collect();
    residual.sort_by(f64::total_cmp);
    let mut hz: Vec<f64> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Oscillating && r.oscillation_hz.is_finite())
        .map(|r| r.oscillation_hz)
        .collect();
    hz.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: f64| {
        if v.is_empty() {
            f64::NAN
        } else {
            quantile(v, p)
        }
    };
    CellSummary {
        cell: cell.clone(),
        n,
        n_ok,
        n_diverged: count(RunStatus::Diverged),
        n_oscillating: count(RunStatus::Oscillating),
        n_saturated: count(RunStatus::Saturated),
        n_poor_tracking: count(RunStatus::PoorTracking),
        fraction_ok_ci: clopper_pearson(n_ok, n, 0.05),
        rmse_p50_mm: q(&rmse, 0.5),
        rmse_p95_mm: q(&rmse, 0.95),
        oscillation_hz: q(&hz, 0.5),
        oscillation_error_p50_mm: q(&residual, 0.5),
        bound,
        prediction,
        cell_ok: n > 0 && n_ok as f64 >= OK_SHARE * n as f64,
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// `gain_map.parquet`: one row per (controller, cell).
pub fn map_frame(r: &MapResult) -> Result<DataFrame, PolarsError> {
    let study = &r.study;
    let cells = &r.cells;
    let mut cols = vec![
        Column::new(
            "controller".into(),
            cells
                .iter()
                .map(|s| study.controllers[s.cell.controller].kind().id())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_position".into(),
            cells
                .iter()
                .map(|s| s.cell.controller as u32 + 1)
                .collect::<Vec<_>>(),
        ),
    ];
    for k in &r.sweep.knobs {
        cols.push(Column::new(
            k.as_str().into(),
            cells
                .iter()
                .map(|s| r.sweep.value(&s.cell, k))
                .collect::<Vec<_>>(),
        ));
    }
    let f = |name: &str, g: &dyn Fn(&CellSummary) -> f64| {
        Column::new(name.into(), cells.iter().map(g).collect::<Vec<f64>>())
    };
    let fo = |name: &str, g: &dyn Fn(&CellSummary) -> Option<f64>| {
        Column::new(
            name.into(),
            cells.iter().map(g).collect::<Vec<Option<f64>>>(),
        )
    };
    let u = |name: &str, g: &dyn Fn(&CellSummary) -> u64| {
        Column::new(name.into(), cells.iter().map(g).collect::<Vec<u64>>())
    };
    let b = |name: &str, g: &dyn Fn(&CellSummary) -> Option<bool>| {
        Column::new(
            name.into(),
            cells.iter().map(g).collect::<Vec<Option<bool>>>(),
        )
    };
    cols.extend([
        f("fraction_ok", &|s| s.fraction_ok()),
        f("fraction_ok_low", &|s| s.fraction_ok_ci.0),
        f("fraction_ok_high", &|s| s.fraction_ok_ci.1),
        b("cell_ok", &|s| Some(s.cell_ok)),
        u("n", &|s| s.n),
        u("n_ok", &|s| s.n_ok),
        u("n_diverged", &|s| s.n_diverged),
        u("n_oscillating", &|s| s.n_oscillating),
        u("n_saturated", &|s| s.n_saturated),
        u("n_poor_tracking", &|s| s.n_poor_tracking),
        fo("rmse_p50_mm", &|s| finite(s.rmse_p50_mm)),
        fo("rmse_p95_mm", &|s| finite(s.rmse_p95_mm)),
        fo("oscillation_hz", &|s| finite(s.oscillation_hz)),
        fo("oscillation_error_p50_mm", &|s| {
            finite(s.oscillation_error_p50_mm)
        }),
        fo("bound_rho_mm", &|s| s.bound.map(|b| b.rho_m * 1e3)),
        fo("alpha_min", &|s| s.bound.map(|b| b.alpha_min)),
        b("k2_exceeds_k1", &|s| s.bound.map(|b| b.k2_exceeds_k1)),
        b("conditions_met", &|s| s.bound.map(|b| b.conditions_met)),
        fo("spectral_radius", &|s| s.prediction.map(|p| p.rho_max)),
        fo("spectral_radius_median", &|s| {
            s.prediction.map(|p| p.rho_median)
        }),
        fo("predicted_hz", &|s| {
            s.prediction.and_then(|p| finite(p.frequency_hz))
        }),
        b("predicted_stable", &|s| s.prediction.map(|p| p.stable())),
        b("agreement", &|s| s.agreement()),
    ]);
    cols.push(Column::new(
        "dominant_failure".into(),
        cells
            .iter()
            .map(|s| s.dominant_failure().map(RunStatus::as_str))
            .collect::<Vec<Option<&str>>>(),
    ));
    cols.push(Column::new(
        "note".into(),
        cells
            .iter()
            .map(|s| s.note(&study.classify))
            .collect::<Vec<String>>(),
    ));
    DataFrame::new_infer_height(cols)
}

/// `gain_limits.parquet`: per controller, gain and setting of the other knobs.
pub fn limits_frame(r: &MapResult) -> Result<DataFrame, PolarsError> {
    let l = &r.limits;
    let mut cols = vec![
        Column::new(
            "controller".into(),
            l.iter()
                .map(|g| r.study.controllers[g.controller].kind().id())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_position".into(),
            l.iter()
                .map(|g| g.controller as u32 + 1)
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "gain".into(),
            l.iter().map(|g| g.gain.as_str()).collect::<Vec<_>>(),
        ),
    ];
    for k in &r.sweep.knobs {
        cols.push(Column::new(
            k.as_str().into(),
            l.iter()
                .map(|g| g.others.iter().find(|(n, _)| n == k).map(|(_, v)| *v))
                .collect::<Vec<_>>(),
        ));
    }
    for (prefix, of) in [
        ("", (|g| &g.simulated) as fn(&GainLimit) -> &OkRanges),
        ("predicted_", |g| &g.predicted),
    ] {
        let col = |name: &str, f: &dyn Fn(&OkRanges) -> Option<f64>| {
            Column::new(
                format!("{prefix}{name}").into(),
                l.iter().map(|g| f(of(g))).collect::<Vec<_>>(),
            )
        };
        let flag = |name: &str, f: &dyn Fn(&OkRanges) -> bool| {
            Column::new(
                format!("{prefix}{name}").into(),
                l.iter().map(|g| f(of(g))).collect::<Vec<_>>(),
            )
        };
        cols.extend([
            col("ok_low", &|r| r.low),
            col("ok_high", &|r| r.high),
            Column::new(
                format!("{prefix}ok_ranges").into(),
                l.iter().map(|g| of(g).ranges_text()).collect::<Vec<_>>(),
            ),
            flag("fails_inside", &|r| r.fails_inside),
            flag("fails_below", &|r| r.fails_below),
            flag("fails_above", &|r| r.fails_above),
        ]);
    }
    cols.extend([
        Column::new(
            "grid_min".into(),
            l.iter().map(|g| g.grid_min).collect::<Vec<_>>(),
        ),
        Column::new(
            "grid_max".into(),
            l.iter().map(|g| g.grid_max).collect::<Vec<_>>(),
        ),
        Column::new(
            "verdict".into(),
            l.iter().map(|g| g.simulated.describe()).collect::<Vec<_>>(),
        ),
    ]);
    DataFrame::new_infer_height(cols)
}

/// Stages the tables and heatmaps and commits them with the manifest ([`crate::folder`]).
fn write_map(r: &MapResult, folder: &mut crate::folder::ResultFolder) -> Result<(), McError> {
    let prov = serde_json::to_string(&r.provenance).expect("serializes");
    let mut set = folder.staging();
    for (file, df) in [
        ("gain_map.parquet", map_frame(r)),
        ("gain_limits.parquet", limits_frame(r)),
    ] {
        let target = folder.path().join(file);
        let tmp = set.path(file)?;
        let mut df = df.map_err(polars_err(&target))?;
        crate::tables::write_parquet(&tmp, &mut df, &prov).map_err(polars_err(&target))?;
        set.sync(file)?;
    }
    crate::heatmap::draw_maps(r, folder.path(), &mut set)?;
    folder.commit(set, &r.provenance)
}

/// A table for people: one line per cell, then the gain limits.
pub fn to_table(r: &MapResult, out: &str) -> String {
    let mut s = String::new();
    let p = &r.provenance;
    s.push_str(&format!(
        "{}: {} cells × {} samples{} in {:.1} s → {out}\n",
        p.study,
        p.cells_done,
        p.samples,
        if p.complete { "" } else { " (INTERRUPTED)" },
        r.seconds
    ));
    s.push_str("\ncontroller  cell                                  ok %  [95 % CI]      p95 RMSE mm   ρ       agree\n");
    for c in &r.cells {
        let axes = &r.sweep.axes[c.cell.controller];
        let cell = axes
            .iter()
            .zip(&c.cell.values)
            .map(|(a, v)| format!("{}={v}", a.name))
            .collect::<Vec<_>>()
            .join(" ");
        s.push_str(&format!(
            "{:<11} {:<37} {:>5.1} [{:>5.1}, {:>5.1}]  {:>11.4}   {:<7} {}\n",
            r.study.controllers[c.cell.controller].kind().id(),
            cell,
            100.0 * c.fraction_ok(),
            100.0 * c.fraction_ok_ci.0,
            100.0 * c.fraction_ok_ci.1,
            c.rmse_p95_mm,
            c.prediction
                .map(|p| format!("{:.3}", p.rho_max))
                .unwrap_or("-".into()),
            match c.agreement() {
                Some(true) => "yes",
                Some(false) => "NO",
                None => "-",
            }
        ));
    }
    s.push_str(&format!(
        "\ngain limits (grid values ok in ≥ {:.0} % of samples; predicted: ρ < 1)\n",
        100.0 * OK_SHARE
    ));
    for g in &r.limits {
        let others = g
            .others
            .iter()
            .map(|(n, v)| format!("{n}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        s.push_str(&format!(
            "{:<11} {:<6} at {:<24} {}; predicted stable on {}\n",
            r.study.controllers[g.controller].kind().id(),
            g.gain,
            others,
            g.simulated.describe(),
            g.predicted.ranges_text(),
        ));
    }
    s
}

/// One JSON object for scripts.
pub fn to_json(r: &MapResult, out: &str) -> String {
    let cells: Vec<serde_json::Value> = r
        .cells
        .iter()
        .map(|c| {
            let knobs: serde_json::Map<String, serde_json::Value> = r.sweep.axes[c.cell.controller]
                .iter()
                .zip(&c.cell.values)
                .map(|(a, v)| (a.name.clone(), serde_json::json!(v)))
                .collect();
            serde_json::json!({
                "controller": r.study.controllers[c.cell.controller].kind().id(),
                "knobs": knobs,
                "n": c.n,
                "fraction_ok": c.fraction_ok(),
                "fraction_ok_ci95": [c.fraction_ok_ci.0, c.fraction_ok_ci.1],
                "cell_ok": c.cell_ok,
                "n_diverged": c.n_diverged,
                "n_oscillating": c.n_oscillating,
                "n_saturated": c.n_saturated,
                "n_poor_tracking": c.n_poor_tracking,
                "dominant_failure": c.dominant_failure().map(RunStatus::as_str),
                "rmse_p50_mm": finite(c.rmse_p50_mm),
                "rmse_p95_mm": finite(c.rmse_p95_mm),
                "oscillation_hz": finite(c.oscillation_hz),
                "spectral_radius": c.prediction.map(|p| p.rho_max),
                "predicted_stable": c.prediction.map(|p| p.stable()),
                "agreement": c.agreement(),
                "note": c.note(&r.study.classify),
            })
        })
        .collect();
    let limits: Vec<serde_json::Value> = r
        .limits
        .iter()
        .map(|g| {
            let others: serde_json::Map<String, serde_json::Value> = g
                .others
                .iter()
                .map(|(n, v)| (n.clone(), serde_json::json!(v)))
                .collect();
            serde_json::json!({
                "controller": r.study.controllers[g.controller].kind().id(),
                "gain": g.gain,
                "at": others,
                "ok_low": g.simulated.low,
                "ok_high": g.simulated.high,
                "ok_ranges": g.simulated.ranges,
                "fails_inside": g.simulated.fails_inside,
                "fails_below": g.simulated.fails_below,
                "fails_above": g.simulated.fails_above,
                "predicted_ok_ranges": g.predicted.ranges,
                "verdict": g.simulated.describe(),
            })
        })
        .collect();
    serde_json::json!({
        "out": out,
        "provenance": r.provenance,
        "seconds": r.seconds,
        "cells": cells,
        "gain_limits": limits,
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn predicted(rho: f64) -> Option<StabilityPrediction> {
        Some(StabilityPrediction {
            rho_max: rho,
            rho_median: rho,
            frequency_hz: 16.7,
            points: 18,
        })
    }

    fn cell(n_ok: u64, rho: f64) -> CellSummary {
        let c = Cell {
            controller: 0,
            values: vec![0.01],
        };
        CellSummary {
            prediction: predicted(rho),
            oscillation_error_p50_mm: 0.003,
            ..CellSummary::for_test(c, 200, n_ok)
        }
    }

    #[test]
    fn notes_say_which_to_trust_and_why() {
        let classify = ClassifySettings::default();
        // Table 2 PID at 10 ms: unstable in small signals, every sample ok.
        let note = cell(200, 1.2).note(&classify);
        assert!(note.starts_with("DISAGREE, trust the simulation"), "{note}");
        assert!(note.contains("saturates in a small limit cycle"), "{note}");
        assert!(note.contains("0.0030 mm"), "{note}");
        assert!(
            note.contains("below the 0.01 mm threshold (one encoder step)"),
            "{note}"
        );
        assert!(note.contains("100 % of 200 samples ok"), "{note}");
        // Predicted stable, but oscillating: quantization the prediction cannot see.
        let loud = CellSummary {
            oscillation_error_p50_mm: 0.02,
            ..cell(0, 0.9)
        };
        let note = loud.note(&classify);
        assert!(note.contains("predicted stable (ρ = 0.900)"), "{note}");
        assert!(
            note.contains("limit cycle (16.0 Hz, 0.0200 mm RMS of error)"),
            "{note}"
        );
        assert!(note.contains("exact sensors"), "{note}");
        // A cycle in the set points only (velocity quanta at 1 ms): said so.
        let quiet = CellSummary {
            oscillation_error_p50_mm: 0.0026,
            ..cell(0, 0.999)
        };
        let note = quiet.note(&classify);
        assert!(note.contains("in the set points"), "{note}");
        assert!(
            note.contains("the command chatters beyond 20 mbar"),
            "{note}"
        );
        // Agreement is said as such; 186 of 200 (93 %) reaches 95 % in its interval.
        assert!(
            cell(0, 1.5)
                .note(&classify)
                .starts_with("agree: predicted unstable")
        );
        let close = cell(186, 0.9);
        assert!(!close.cell_ok);
        assert!(close.note(&classify).contains("more samples may decide"));
        assert_eq!(close.dominant_failure(), Some(RunStatus::Oscillating));
    }
}
