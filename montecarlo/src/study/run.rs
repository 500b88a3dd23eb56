//! `pouch-mc run`: a whole Monte-Carlo study, from study file to output folder.
//!
//! Output folder: `runs.parquet`, `summary.parquet`, `paired.parquet`, `manifest.json` (the
//! provenance, also in each Parquet file's metadata, and the list of committed files),
//! `rmse_<controller>.png/.svg`. The folder is locked for the run and its results are committed
//! together, manifest last ([`crate::output::folder`]); finished samples are checkpointed as the run
//! goes, so that `--resume` continues a run that was stopped or killed ([`crate::study::checkpoint`]).
//! A folder that holds earlier results is refused without `force`.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use pouch_sim::config::study::Study;

use crate::McError;
use crate::output::folder::{ResultFolder, read_manifest};
use crate::output::origin::Origin;
use crate::output::tables;
use crate::sampling::uncertainty::{Sampler, Uncertainty};
use crate::study::checkpoint::{Checkpoint, RunIdentity};
use crate::study::runner::{RunError, progress_bar, run_range};
use crate::study::runs_stream::{RunsFiles, WriteRowsError, write_row_groups};
use crate::study::stats::{ControllerSummary, PairedSummary, Statistics};

/// The most samples one study may have: the Latin hypercube's strata are counted in `u32`, and
/// at about a millisecond a run this is years of computing.
pub const MAX_SAMPLES: u64 = 1_000_000_000;

/// The most samples one process runs (a shard's range, or a map's samples per cell). A run's
/// statistics no longer hold its samples ([`crate::study::streaming_stats`]), but the Parquet writer
/// of its `runs.parquet` keeps every row group's metadata until it writes the footer — about
/// 11 bytes a sample in row groups of [`crate::study::runner::RUNS_GROUP`] samples, so some 110 MB
/// at 1e7 samples — the checkpoint's `state.json` (one line a chunk)
/// is rewritten with every chunk, and a map's cell holds its runs; at about a millisecond a
/// run 1e7 is also hours of computing. More go in shards.
pub const MAX_SAMPLES_PER_RUN: u64 = 10_000_000;

/// The most worker threads: more than any machine's cores gains nothing (results do not depend
/// on the count), and a million hung while the threads were started.
pub const MAX_THREADS: usize = 1024;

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
    /// Tool, version, study file and its SHA-256, seed and generator.
    #[serde(flatten)]
    pub origin: Origin,
    /// The study text (so that shards can be merged anywhere).
    pub study_text: String,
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
    /// What the study cannot mean as written ([`crate::study::warnings`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// The fit `[uncertainty] from_fit` drew from, with its SHA-256 (and its posterior
    /// samples').
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_fit: Option<crate::sampling::uncertainty::FitProvenance>,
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
    /// Continue the interrupted run in `out` (`--resume`).
    pub resume: bool,
    /// Samples per checkpoint chunk (`--checkpoint-every`, default [`crate::study::runner::CHUNK`]).
    pub checkpoint_every: u64,
    /// Where notes go (a stale lock taken over, leftovers removed): stderr, or nowhere with
    /// `--quiet`.
    pub note: fn(&str),
}

impl RunOptions {
    /// Refuses a sample count of 0 or above [`MAX_SAMPLES`] (or above [`MAX_SAMPLES_PER_RUN`]
    /// in this process), and 0 threads or more than [`MAX_THREADS`] (a study's and a map's
    /// alike).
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
        if !(1..=crate::study::runner::MAX_CHUNK).contains(&self.checkpoint_every) {
            return Err(McError::Usage(format!(
                "--checkpoint-every is 1 to {} samples, got {}",
                crate::study::runner::MAX_CHUNK,
                self.checkpoint_every
            )));
        }
        let in_this_run = shard_range(self.samples, self.shard);
        let in_this_run = in_this_run.end - in_this_run.start;
        if in_this_run > MAX_SAMPLES_PER_RUN {
            return Err(McError::Usage(format!(
                "--samples {} puts {in_this_run} samples in one process; at most \
                 {MAX_SAMPLES_PER_RUN} (a run that size computes for hours, and its checkpoint state and Parquet \
                 footer grow by a few bytes a sample): split the study with --shard K/N \
                 and merge the shards",
                self.samples
            )));
        }
        match self.threads {
            Some(0) => return Err(McError::Usage("--threads must be at least 1".into())),
            Some(t) if t > MAX_THREADS => {
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                return Err(McError::Usage(format!(
                    "--threads {t} is more than {MAX_THREADS}; this machine has {cores} cores \
                     (results do not depend on the thread count)"
                )));
            }
            _ => {}
        }
        Ok(())
    }
}

impl Provenance {
    /// What makes two runs the same run (for `--resume`).
    pub fn identity(&self) -> RunIdentity {
        RunIdentity {
            study: self.origin.study.clone(),
            study_sha256: self.origin.study_sha256.clone(),
            seed: self.origin.seed,
            samples: self.samples,
            shard: self.shard,
            version: self.origin.version.clone(),
        }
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
    /// Whether the result was read back from a finished run's folder (nothing ran).
    pub reread: bool,
}

impl StudyResult {
    /// The result of a run (not a merge) that started at `started`.
    fn new(study: Study, provenance: Provenance, stats: Statistics, started: Instant) -> Self {
        let Statistics {
            summaries, pairs, ..
        } = stats;
        StudyResult {
            provenance,
            summaries,
            pairs,
            seconds: started.elapsed().as_secs_f64(),
            study,
            merged_shards: 0,
            reread: false,
        }
    }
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

pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    pouch_parquet::sha256_hex(bytes)
}

pub(crate) fn polars_err(
    path: &Path,
) -> impl Fn(pouch_parquet::prelude::PolarsError) -> McError + '_ {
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
    crate::study::source::StudySource::read(path).map(|s| (s.study, s.text))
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

/// Runs the study `source` (read once, by the caller).
pub fn run_study(
    source: crate::study::source::StudySource,
    opts: &RunOptions,
    interrupt: &AtomicBool,
) -> Result<StudyResult, McError> {
    let crate::study::source::StudySource { name, text, study } = source;
    let unc = Uncertainty::from_study(&study).map_err(McError::Uncertainty)?;
    opts.check_counts()?;
    let range = checked_shard_range(opts)?;
    let seed = opts.seed.unwrap_or(study.run.seed);
    let provenance = Provenance::of_run(&name, &text, seed, &study, &unc, opts, range.clone());
    // Opened without refusing earlier results: what to say about them depends on the
    // checkpoint beside them.
    let mut folder = ResultFolder::open(&opts.out, true)?;
    folder.notes.iter().for_each(|n| (opts.note)(n));
    let started = Instant::now();
    let mut checkpoint = match open_checkpoint(&folder, opts, provenance.identity(), &range)? {
        Resume::From(cp) => cp,
        Resume::Complete(earlier) => {
            (opts.note)(&format!(
                "{}: this run already finished ({} samples); nothing ran, its summary is read \
                 back from the folder",
                opts.out.display(),
                earlier.samples_done
            ));
            return reread(study, &folder, *earlier, started);
        }
    };
    checkpoint.verify(study.controllers.len())?;
    let resumed = checkpoint.done_until() > range.start;
    let result = run_checkpointed(
        study,
        &unc,
        opts,
        provenance,
        &mut folder,
        &mut checkpoint,
        interrupt,
        started,
    );
    settle_checkpoint(&result, &checkpoint, opts, range.start, resumed)?;
    result
}

/// This process's sample range: all of them, or shard K of N (refused when empty or when
/// K ≥ N).
fn checked_shard_range(opts: &RunOptions) -> Result<std::ops::Range<u64>, McError> {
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
    Ok(range)
}

impl Provenance {
    /// The provenance of a run of `study` (file `name`, text `text`) over the samples `range`,
    /// before any of them ran.
    fn of_run(
        name: &str,
        text: &str,
        seed: u64,
        study: &Study,
        unc: &Uncertainty,
        opts: &RunOptions,
        range: std::ops::Range<u64>,
    ) -> Self {
        Provenance {
            origin: Origin::new("pouch-mc", name, text, seed),
            study_text: text.into(),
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
            warnings: crate::study::warnings::study_warnings(study, unc, opts.samples),
            from_fit: unc.fit.as_ref().map(|f| f.provenance.clone()),
        }
    }
}

/// The checkpoint to run from: the interrupted run's with `--resume` (or the finished run's
/// results, to read back), else a new one — refused over an interrupted run's checkpoint or
/// earlier results unless `--force`.
fn open_checkpoint(
    folder: &ResultFolder,
    opts: &RunOptions,
    identity: RunIdentity,
    range: &std::ops::Range<u64>,
) -> Result<Resume, McError> {
    if opts.resume {
        return resume_point(folder, &identity);
    }
    if Checkpoint::exists(&opts.out) {
        if !opts.force {
            let done = Checkpoint::open(&opts.out)
                .map(|cp| format!(" ({} samples done)", cp.done_until() - range.start))
                .unwrap_or_default();
            return Err(McError::Usage(format!(
                "{}: holds the checkpoint of an interrupted run{done}; pass --resume to \
                 continue it, or --force to start over",
                opts.out.display()
            )));
        }
        Checkpoint::discard(&opts.out)?;
    }
    if !opts.force
        && let Some(f) = folder.earlier().first()
    {
        return Err(McError::OutputExists {
            path: opts.out.join(f).display().to_string(),
        });
    }
    Ok(Resume::From(Checkpoint::start(
        &opts.out,
        identity,
        range.start,
    )?))
}

/// After the run: a finished run's checkpoint is removed; a failure of the machine (a full
/// disk…) after samples finished keeps them for `--resume`; anything else leaves nothing of
/// a run that started here.
fn settle_checkpoint(
    result: &Result<StudyResult, McError>,
    checkpoint: &Checkpoint,
    opts: &RunOptions,
    first: u64,
    resumed: bool,
) -> Result<(), McError> {
    match result {
        Ok(r) if r.provenance.complete => Checkpoint::discard(&opts.out)?,
        Ok(_) => {}
        Err(e) if e.exit_code() == 1 && checkpoint.done_until() > first => (opts.note)(&format!(
            "{}: the {} finished samples are kept; `--resume` continues once the cause \
             is fixed",
            opts.out.display(),
            checkpoint.done_until() - first
        )),
        Err(_) if !resumed => Checkpoint::discard(&opts.out)?,
        Err(_) => {}
    }
    Ok(())
}

/// Runs the samples after the checkpoint's, checkpointing each chunk, and commits the results
/// (complete or, when interrupted, flagged incomplete) from the checkpoint.
#[allow(clippy::too_many_arguments)]
fn run_checkpointed(
    study: Study,
    unc: &Uncertainty,
    opts: &RunOptions,
    mut provenance: Provenance,
    folder: &mut ResultFolder,
    checkpoint: &mut Checkpoint,
    interrupt: &AtomicBool,
    started: Instant,
) -> Result<StudyResult, McError> {
    let name = provenance.origin.study.clone();
    let range = provenance.first_sample..provenance.end_sample;
    let sampler = Sampler::new(&study, unc, provenance.origin.seed, opts.samples);
    let pool = thread_pool(opts.threads)?;
    let nc = study.controllers.len();
    let columns = unc.columns();
    let chunk_prov = serde_json::to_string(&provenance).expect("serializes");
    let resumed_at = checkpoint.done_until();
    let progress = progress_bar(range.end - range.start, opts.progress);
    progress.set_position(resumed_at - range.start);
    let interrupted = run_range(
        &study,
        &sampler,
        resumed_at..range.end,
        opts.checkpoint_every,
        &pool,
        &progress,
        interrupt,
        |chunk| {
            let Some(first) = chunk.first().map(|s| s.draw.index) else {
                return Ok(());
            };
            let mut df = tables::runs_frame(&study, &columns, &chunk).map_err(Sink::Table)?;
            checkpoint
                .append(first, first + chunk.len() as u64, &mut df, &chunk_prov)
                .map_err(Sink::Folder)?;
            Ok(())
        },
    )
    .map_err(|e| match e {
        RunError::Draw(d) => McError::Usage(format!("{name}: {d}")),
        RunError::Sink(Sink::Table(p)) => polars_err(&opts.out.join("runs.parquet"))(p),
        RunError::Sink(Sink::Folder(e)) => e,
    })?;
    progress.finish_and_clear();
    provenance.samples_done = checkpoint.done_until() - range.start;
    provenance.complete = !interrupted && provenance.samples_done == range.end - range.start;
    // Everything from here on reads the checkpoint's chunks back, a slice at a time.
    let chunks = RunsFiles::new(checkpoint.chunk_files(), nc);
    let unreadable = |e: String| {
        McError::Usage(format!(
            "a checkpoint chunk that cannot be read ({e}); --force starts the run over"
        ))
    };
    let (stats, _) = crate::study::streaming_stats::statistics(&chunks, nc).map_err(unreadable)?;
    let mut set = folder.staging();
    let runs_tmp = set.path("runs.parquet")?;
    write_runs(&chunks, &runs_tmp, &provenance, &study, &columns).map_err(|e| match e {
        WriteRowsError::Read(e) => unreadable(e),
        WriteRowsError::Write(e) => polars_err(&opts.out.join("runs.parquet"))(e),
    })?;
    set.sync("runs.parquet")?;
    finish(study, folder, provenance, stats, set, started)
}

/// Why a chunk could not be kept.
enum Sink {
    Table(pouch_parquet::prelude::PolarsError),
    Folder(McError),
}

/// Where a `--resume` starts.
enum Resume {
    /// From the end of this checkpoint.
    From(Checkpoint),
    /// Nowhere: the folder holds this run's complete results.
    Complete(Box<Provenance>),
}

/// Checks that a `--resume` continues the same run as the one in `folder` (refused, naming
/// what differs, when it does not) and finds where it starts: the folder's checkpoint, a new
/// one for a folder with no results, or none when the results are complete.
fn resume_point(folder: &ResultFolder, now: &RunIdentity) -> Result<Resume, McError> {
    let out = folder.path();
    let refuse = |then: &RunIdentity, what: &str| {
        let d = then.differences(now);
        (!d.is_empty()).then(|| {
            // The advice first and one difference a line: a long difference (a study path)
            // is cut by the terminal excerpt without cutting what to do.
            McError::Usage(format!(
                "--resume: {} holds {what} of another run: run with the same study, --seed, \
                 --samples and --shard, or --force to start over. Different are:\n  {}",
                out.display(),
                d.join("\n  ")
            ))
        })
    };
    if Checkpoint::exists(out) {
        let cp = Checkpoint::open(out)?;
        if let Some(e) = refuse(cp.identity(), "the checkpoint") {
            return Err(e);
        }
        return Ok(Resume::From(cp));
    }
    if let Some(earlier) = read_manifest::<Provenance>(out)? {
        if let Some(e) = refuse(&earlier.identity(), "the results") {
            return Err(e);
        }
        if earlier.complete {
            return Ok(Resume::Complete(Box::new(earlier)));
        }
        return Err(McError::Usage(format!(
            "--resume: {} holds incomplete results ({} of {} samples) but no checkpoint to \
             continue them from; --force runs it again",
            out.display(),
            earlier.samples_done,
            earlier.end_sample - earlier.first_sample
        )));
    }
    if folder.had_results() {
        return Err(McError::Usage(format!(
            "--resume: {} holds results without a complete manifest, not a run to continue; \
             --force replaces them",
            out.display()
        )));
    }
    Ok(Resume::From(Checkpoint::start(
        out,
        now.clone(),
        shard_range(now.samples, now.shard.map(|[k, n]| (k, n))).start,
    )?))
}

/// The result of a run that had completed, read back from its folder (a `--resume` of it).
fn reread(
    study: Study,
    folder: &ResultFolder,
    provenance: Provenance,
    started: Instant,
) -> Result<StudyResult, McError> {
    let runs = RunsFiles::new(
        vec![folder.path().join("runs.parquet")],
        study.controllers.len(),
    );
    let (stats, _) = crate::study::streaming_stats::statistics(&runs, study.controllers.len())
        .map_err(McError::Merge)?;
    Ok(StudyResult {
        reread: true,
        ..StudyResult::new(study, provenance, stats, started)
    })
}

/// Writes `runs.parquet` to `path` from `source` (checkpoint chunks, or shards), in row groups
/// of [`crate::study::runner::RUNS_GROUP`] samples from the first row whatever the chunks were (a resumed
/// run's file is the uninterrupted run's, byte for byte).
pub(crate) fn write_runs(
    source: &RunsFiles,
    path: &Path,
    provenance: &Provenance,
    study: &Study,
    columns: &[String],
) -> Result<(), WriteRowsError> {
    let rows = crate::study::runner::RUNS_GROUP as usize * study.controllers.len();
    let empty = tables::runs_frame(study, columns, &[]).map_err(WriteRowsError::Write)?;
    let prov = serde_json::to_string(provenance).expect("serializes");
    write_row_groups(source, path, &prov, rows, &empty)
}

/// Stages the small tables of `stats`, the plots and the manifest into `set` (which holds the
/// finished runs file) and commits them all to `folder` together (or, on a failure, none of
/// them: [`ResultFolder::commit`]).
pub fn finish(
    study: Study,
    folder: &mut ResultFolder,
    provenance: Provenance,
    stats: Statistics,
    mut set: crate::output::write::Staging,
    started: Instant,
) -> Result<StudyResult, McError> {
    write_tables(&study, &mut set, &provenance, &stats)?;
    folder.commit(set, &provenance)?;
    Ok(StudyResult::new(study, provenance, stats, started))
}

/// Stages summary, paired and the plots into `set` (the manifest is the commit's).
pub fn write_tables(
    study: &Study,
    set: &mut crate::output::write::Staging,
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
        let tmp = set.path(file)?;
        let target = Path::new(file);
        let mut df = df.map_err(polars_err(target))?;
        tables::write_parquet(&tmp, &mut df, &prov).map_err(polars_err(target))?;
        set.sync(file)?;
    }
    crate::output::plots::rmse_histograms(study, stats, set)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polars_write_error_keeps_its_io_kind() {
        let io = std::io::Error::from(std::io::ErrorKind::ReadOnlyFilesystem);
        let e = pouch_parquet::prelude::PolarsError::from(io);
        let err = polars_err(Path::new("runs.parquet"))(e);
        assert_eq!(err.exit_code(), 2, "{err}");
        let e = pouch_parquet::prelude::PolarsError::ComputeError("not a file system's".into());
        assert_eq!(polars_err(Path::new("runs.parquet"))(e).exit_code(), 1);
    }
}
