//! `pouch-mc run`: a whole Monte-Carlo study, from study file to output folder.
//!
//! Output folder: `runs.parquet`, `summary.parquet`, `paired.parquet`, `manifest.json` (the
//! provenance, also in each Parquet file's metadata), `rmse_<controller>.png/.svg`. Everything
//! is written under temporary names and renamed into place at the end; a folder that holds an
//! earlier study's results is refused without `force`.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use pouch_sim::study::Study;

use crate::McError;
use crate::runner::{RunError, progress_bar, run_range};
use crate::stats::{ControllerSummary, Figures, PairedSummary, RunFigures, Statistics};
use crate::tables::{self, RunsWriter};
use crate::uncertainty::{Sampler, Uncertainty};

/// The most samples one study may have: the Latin hypercube's strata are counted in `u32`, and
/// at about a millisecond a run this is years of computing.
pub const MAX_SAMPLES: u64 = 1_000_000_000;

/// The files a study writes into its folder.
pub const OUTPUTS: [&str; 4] = [
    "runs.parquet",
    "summary.parquet",
    "paired.parquet",
    "manifest.json",
];

/// Where a run's numbers came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `pouch-mc`.
    pub tool: String,
    /// Its version.
    pub version: String,
    /// The study file as given.
    pub study: String,
    /// SHA-256 of the study file.
    pub study_sha256: String,
    /// The study text (so that shards can be merged anywhere).
    pub study_text: String,
    /// Master seed.
    pub seed: u64,
    /// Samples of the whole study.
    pub samples: u64,
    /// `[k, n]` for shard k of n (0-based), or none for the whole study.
    pub shard: Option<[u64; 2]>,
    /// First sample index in this output.
    pub first_sample: u64,
    /// One past the last sample index in this output.
    pub end_sample: u64,
    /// Samples that finished.
    pub samples_done: u64,
    /// Whether every sample of the range finished (false after Ctrl-C).
    pub complete: bool,
    /// Controllers, in study order.
    pub controllers: Vec<String>,
    /// Drawn parameters, in column order.
    pub parameters: Vec<String>,
    /// The fit `[uncertainty] from_fit` drew from, with its SHA-256 (and its posterior
    /// samples').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_fit: Option<crate::uncertainty::FitProvenance>,
}

/// Options of `run`.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Samples of the whole study.
    pub samples: u64,
    /// Output folder.
    pub out: PathBuf,
    /// Master seed (default: the study's `[run] seed`).
    pub seed: Option<u64>,
    /// Worker threads (default: all cores).
    pub threads: Option<usize>,
    /// Shard `(k, n)`, 0-based.
    pub shard: Option<(u64, u64)>,
    /// Replace earlier results.
    pub force: bool,
    /// Draw a progress bar.
    pub progress: bool,
}

impl RunOptions {
    /// Refuses a sample count of 0 or above [`MAX_SAMPLES`], and 0 threads (a study's and a
    /// map's alike).
    pub fn check_counts(&self) -> Result<(), McError> {
        if self.samples == 0 {
            return Err(McError::Usage("--samples must be at least 1".into()));
        }
        if self.samples > MAX_SAMPLES {
            return Err(McError::Usage(format!(
                "--samples is at most {MAX_SAMPLES} (at about a millisecond a run, weeks of \
                 computing), got {}",
                self.samples
            )));
        }
        if self.threads == Some(0) {
            return Err(McError::Usage("--threads must be at least 1".into()));
        }
        Ok(())
    }
}

/// What a study run produced.
#[derive(Debug, Clone)]
pub struct StudyResult {
    /// Provenance.
    pub provenance: Provenance,
    /// Per-controller summaries.
    pub summaries: Vec<ControllerSummary>,
    /// Paired comparisons.
    pub pairs: Vec<PairedSummary>,
    /// Wall time, s.
    pub seconds: f64,
    /// The study (for labels).
    pub study: Study,
    /// Shards merged into this result (0: a run).
    pub merged_shards: usize,
}

/// The half-open sample range of shard `k` of `n`.
pub fn shard_range(samples: u64, shard: Option<(u64, u64)>) -> std::ops::Range<u64> {
    match shard {
        None => 0..samples,
        // In u128: `samples · k` overflows u64 for large shard counts.
        Some((k, n)) => {
            let at = |k: u64| (u128::from(samples) * u128::from(k) / u128::from(n)) as u64;
            at(k)..at(k + 1)
        }
    }
}

/// Refuses a folder with earlier results (the tables, the manifest or any RMSE plot) unless
/// `force`; creates it.
pub fn prepare_output(out: &Path, force: bool) -> Result<(), McError> {
    if !force
        && let Some(f) = OUTPUTS
            .iter()
            .map(|f| out.join(f))
            .chain(earlier_plots(out))
            .find(|p| p.exists())
    {
        return Err(McError::OutputExists {
            path: f.display().to_string(),
        });
    }
    if out.exists() && !out.is_dir() {
        return Err(McError::Usage(format!(
            "--out {}: exists and is not a folder",
            out.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|source| McError::Write {
        path: out.display().to_string(),
        source,
    })
}

/// The RMSE plots already in `out` (of any study).
fn earlier_plots(out: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Vec::new();
    };
    let mut plots: Vec<PathBuf> = entries
        .flatten()
        .filter(|e| crate::plots::is_rmse_plot(&e.file_name().to_string_lossy()))
        .map(|e| e.path())
        .collect();
    plots.sort();
    plots
}

pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

pub(crate) fn polars_err(path: &Path) -> impl Fn(polars::prelude::PolarsError) -> McError + '_ {
    move |e| McError::Write {
        path: path.display().to_string(),
        // The kind of an I/O error inside (permission, read-only…) decides the exit status.
        source: std::io::Error::new(io_kind_within(&e), e.to_string()),
    }
}

/// The kind of the first I/O error in `e`'s chain of sources (`Other` without one).
fn io_kind_within(e: &(dyn std::error::Error + 'static)) -> std::io::ErrorKind {
    let mut cause = Some(e);
    while let Some(c) = cause {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            return io.kind();
        }
        cause = c.source();
    }
    std::io::ErrorKind::Other
}

/// Reads the study at `path`; returns it with its text (for the provenance hash).
pub(crate) fn read_study(path: &Path) -> Result<(Study, String), McError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| pouch_sim::StudyError::Read {
        path: name.clone(),
        source,
    })?;
    let study = Study::from_str(&text, &name)?;
    Ok((study, text))
}

/// A rayon pool of `threads` workers (default: every core).
pub(crate) fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, McError> {
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        pool = pool.num_threads(t);
    }
    pool.build()
        .map_err(|e| McError::Usage(format!("cannot start threads: {e}")))
}

/// Runs the study at `path`.
pub fn run_study(
    path: &Path,
    opts: &RunOptions,
    interrupt: &AtomicBool,
) -> Result<StudyResult, McError> {
    let name = path.display().to_string();
    let (study, text) = read_study(path)?;
    let unc = Uncertainty::from_study(&study).map_err(McError::Uncertainty)?;
    opts.check_counts()?;
    if let Some((k, n)) = opts.shard
        && (n == 0 || k >= n)
    {
        return Err(McError::Usage(format!(
            "--shard {k}/{n}: need 0 ≤ K < N (K is 0-based)"
        )));
    }
    let range = shard_range(opts.samples, opts.shard);
    if let Some((k, n)) = opts.shard
        && range.is_empty()
    {
        return Err(McError::Usage(format!(
            "--shard {k}/{n} holds none of the {} samples: use at most as many shards as samples",
            opts.samples
        )));
    }
    prepare_output(&opts.out, opts.force)?;
    let seed = opts.seed.unwrap_or(study.run.seed);
    let mut provenance = Provenance {
        tool: "pouch-mc".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        study: name.clone(),
        study_sha256: sha256_hex(text.as_bytes()),
        study_text: text.clone(),
        seed,
        samples: opts.samples,
        shard: opts.shard.map(|(k, n)| [k, n]),
        first_sample: range.start,
        end_sample: range.end,
        samples_done: 0,
        complete: false,
        controllers: study
            .controllers
            .iter()
            .map(|c| c.kind().id().to_string())
            .collect(),
        parameters: unc.columns(),
        from_fit: unc.fit.as_ref().map(|f| f.provenance.clone()),
    };
    // The runs file is written as it goes: its metadata assumes the range completes and is
    // rewritten below if it does not.
    provenance.samples_done = range.end - range.start;
    provenance.complete = true;
    let started = Instant::now();
    let sampler = Sampler::new(&study, &unc, seed, opts.samples);
    let pool = thread_pool(opts.threads)?;
    let partial = |f: &str| opts.out.join(format!(".{f}.partial"));
    let runs_tmp = partial("runs.parquet");
    // From here on an early return (an error) removes the runs file written so far.
    let mut set = crate::output::Staging::new(&opts.out);
    set.adopt(&runs_tmp, "runs.parquet");
    let mut writer = RunsWriter::new(
        &runs_tmp,
        &serde_json::to_string(&provenance).expect("serializes"),
    );
    let nc = study.controllers.len();
    let mut figures = Figures::with_capacity(nc, (range.end - range.start) as usize);
    let columns = unc.columns();
    let progress = progress_bar(range.end - range.start, opts.progress);
    let interrupted = run_range(
        &study,
        &sampler,
        range.clone(),
        &pool,
        &progress,
        interrupt,
        |chunk| {
            let df = tables::runs_frame(&study, &columns, &chunk)?;
            writer.write(&df)?;
            for s in &chunk {
                for (c, o) in s.outcomes.iter().enumerate() {
                    figures
                        .push(RunFigures::new(s.draw.index, c, o.status, &o.metrics))
                        .expect("runs arrive sample by sample, controllers in order");
                }
            }
            Ok::<(), polars::prelude::PolarsError>(())
        },
    )
    .map_err(|e| match e {
        RunError::Draw(d) => McError::Usage(format!("{name}: {d}")),
        RunError::Sink(p) => polars_err(&runs_tmp)(p),
    })?;
    progress.finish_and_clear();
    let empty = tables::runs_frame(&study, &columns, &[]).map_err(polars_err(&runs_tmp))?;
    writer.finish(&empty).map_err(polars_err(&runs_tmp))?;
    let done = figures.complete_samples() as u64;
    if interrupted || done != provenance.samples_done {
        provenance.samples_done = done;
        provenance.complete = false;
        let mut df = tables::read_parquet(&runs_tmp).map_err(polars_err(&runs_tmp))?;
        let again = partial("runs.parquet.final");
        tables::write_parquet(
            &again,
            &mut df,
            &serde_json::to_string(&provenance).expect("serializes"),
        )
        .map_err(polars_err(&runs_tmp))?;
        crate::output::rename_into_place(&again, &runs_tmp)?;
    }
    finish(study, &opts.out, provenance, figures, set, started)
}

/// Computes the statistics of `figures`, stages the small tables, the plots and the manifest
/// into `set` (which holds the finished runs file) and moves them all into place together (or,
/// on a failure, none of them: [`crate::output::Staging`]).
pub fn finish(
    study: Study,
    out: &Path,
    provenance: Provenance,
    figures: Figures,
    mut set: crate::output::Staging,
    started: Instant,
) -> Result<StudyResult, McError> {
    let stats = figures.statistics();
    write_tables(&study, &mut set, &provenance, &stats)?;
    set.commit()?;
    // Plots of an earlier study in this folder (replaced with --force) would read as this one's.
    let ours = crate::plots::rmse_plot_names(&study);
    for stale in earlier_plots(out) {
        let name = stale.file_name().map(|n| n.to_string_lossy().into_owned());
        if name.is_some_and(|n| !ours.contains(&n)) {
            let _ = std::fs::remove_file(&stale);
        }
    }
    let Statistics {
        summaries, pairs, ..
    } = stats;
    Ok(StudyResult {
        provenance,
        summaries,
        pairs,
        seconds: started.elapsed().as_secs_f64(),
        study,
        merged_shards: 0,
    })
}

/// Stages summary, paired, plots and, last, the manifest into `set`.
pub fn write_tables(
    study: &Study,
    set: &mut crate::output::Staging,
    provenance: &Provenance,
    stats: &Statistics,
) -> Result<(), McError> {
    let prov = serde_json::to_string(provenance).expect("serializes");
    for (file, df) in [
        (
            "summary.parquet",
            tables::summary_frame(study, &stats.summaries),
        ),
        ("paired.parquet", tables::paired_frame(study, &stats.pairs)),
    ] {
        let tmp = set.path(file);
        let target = Path::new(file);
        let mut df = df.map_err(polars_err(target))?;
        tables::write_parquet(&tmp, &mut df, &prov).map_err(polars_err(target))?;
    }
    crate::plots::rmse_histograms(study, stats, set)?;
    set.write("manifest.json", |w| {
        writeln!(
            w,
            "{}",
            serde_json::to_string_pretty(provenance).expect("serializes")
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polars_write_error_keeps_its_io_kind() {
        let io = std::io::Error::from(std::io::ErrorKind::ReadOnlyFilesystem);
        let e = polars::prelude::PolarsError::from(io);
        let err = polars_err(Path::new("runs.parquet"))(e);
        assert_eq!(err.exit_code(), 2, "{err}");
        let e = polars::prelude::PolarsError::ComputeError("not a file system's".into());
        assert_eq!(polars_err(Path::new("runs.parquet"))(e).exit_code(), 1);
    }
}
