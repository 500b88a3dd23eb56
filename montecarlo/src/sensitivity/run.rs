//! `pouch-mc sensitivity`: a study's Saltelli design run through the Monte-Carlo machinery, and
//! the indices of its outputs.
//!
//! Run `r` of the design ([`super::design`]) is one sample of the study: its uniforms give the
//! `[uncertainty]` draws ([`crate::sampling::uncertainty::Sampler::draw_at`]) and, hashed, the seeds of
//! the sensor noise and of a random disturbance; every controller runs on it (common random
//! numbers), four runs at a time in lockstep, in index order on any thread count
//! ([`crate::study::runner::run_draws`]). A shard (`--shard K/N`) runs a range of base points and
//! writes its runs; `pouch-mc merge` of the shards computes the indices, equal to one run's.
//!
//! The outputs, per controller: `rmse_mm`, `mae_mm` (MODEL.md §7, from `t_on`, over every run
//! whatever its status), `peak_mbar` (the higher of the two motors' peak gauge pressures) and
//! `ok` (1 for a run whose status is `ok`, else 0: its indices apportion the variance of the
//! failure indicator, whose mean is the fraction ok).

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use pouch_parquet::prelude::{Column, DataFrame, DataType};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use pouch_sim::RunStatus;
use pouch_sim::config::study::Study;

use super::design::Design;
use super::estimators::{FactorIndices, Undefined, sobol_indices};
use super::inputs::{DISTURBANCE, Inputs, NOISE, Settings};
use super::screening::{Screening, screening};
use crate::McError;
use crate::output::folder::ResultFolder;
use crate::output::origin::Origin;
use crate::output::tables::{self, RunsWriter};
use crate::output::write::Staging;
use crate::sampling::uncertainty::{
    Draw, DrawError, Sampler, Uncertainty, sample_seed, splitmix64,
};
use crate::study::run::{Provenance, RunOptions, polars_err, read_study, shard_range, thread_pool};
use crate::study::runner::{RunError, SampleResult, progress_bar, run_draws};

/// The outputs whose indices are computed, by name.
pub const OUTPUTS: [&str; 4] = ["rmse_mm", "mae_mm", "peak_mbar", "ok"];

/// The files of a sensitivity folder.
pub const FILES: [&str; 3] = [
    "sensitivity.parquet",
    "sensitivity_runs.parquet",
    "manifest.json",
];

/// The runs file.
pub const RUNS_FILE: &str = "sensitivity_runs.parquet";

/// One factor as recorded: its name and the inputs it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FactorRecord {
    /// The name in the tables.
    pub name: String,
    /// The study inputs it stands for (one, or a group's members).
    pub inputs: Vec<String>,
}

/// Where a sensitivity analysis's numbers came from: the run provenance (its sample counts are
/// runs of the design: `samples` = N·(k + 2), the ranges in runs) and the design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensitivityProvenance {
    /// As for a Monte-Carlo run.
    #[serde(flatten)]
    pub run: Provenance,
    /// What the folder holds: `sensitivity`.
    pub analysis: String,
    /// Base points N.
    pub base_samples: u64,
    /// The factors, in column order of the design.
    pub factors: Vec<FactorRecord>,
    /// Bootstrap resamples of the intervals.
    pub bootstrap: usize,
    /// The sequence and estimators.
    pub method: String,
}

/// The indices of one (controller, output, factor).
#[derive(Debug, Clone, PartialEq)]
pub struct IndexRow {
    /// Controller kind.
    pub controller: String,
    /// Its 1-based position in the study.
    pub position: usize,
    /// One of [`OUTPUTS`].
    pub output: &'static str,
    /// The factor.
    pub input: String,
    /// The indices, or why there are none.
    pub indices: Result<FactorIndices, Undefined>,
    /// μ* and σ of the radial design's changes ([`super::screening`]).
    pub screening: Screening,
}

/// What `pouch-mc sensitivity` (or the merge of its shards) produced.
#[derive(Debug, Clone)]
pub struct SensitivityResult {
    /// Provenance.
    pub provenance: SensitivityProvenance,
    /// The indices; empty for a shard (merge the shards for them).
    pub rows: Vec<IndexRow>,
    /// Wall time, s.
    pub seconds: f64,
    /// Shards merged into this result (0: a run).
    pub merged_shards: usize,
}

/// Options of `pouch-mc sensitivity`: a run's, with `samples` the base points N (0: take
/// `[sensitivity] samples`) and the bootstrap resamples.
#[derive(Debug, Clone)]
pub struct SensitivityOptions {
    /// As for a run; `samples` = N, or 0 for the study's.
    pub run: RunOptions,
    /// Bootstrap resamples (default: the study's, else 1000).
    pub bootstrap: Option<usize>,
}

/// A study read for its analysis: the study, its text, uncertainty, inputs and design.
struct Prepared {
    study: Study,
    text: String,
    unc: Uncertainty,
    inputs: Inputs,
    design: Design,
    bootstrap: usize,
    seed: u64,
}

fn prepare(
    path: &Path,
    samples: u64,
    seed: Option<u64>,
    bootstrap: Option<usize>,
) -> Result<Prepared, McError> {
    let (study, text) = read_study(path)?;
    prepare_text(study, text, samples, seed, bootstrap)
}

fn prepare_text(
    study: Study,
    text: String,
    samples: u64,
    seed: Option<u64>,
    bootstrap: Option<usize>,
) -> Result<Prepared, McError> {
    let unc = Uncertainty::from_study(&study)?;
    let settings = Settings::from_study(&study)?;
    let inputs = Inputs::new(&study, &unc, &settings)?;
    let n = match (samples, settings.samples) {
        (0, Some(n)) => n,
        (0, None) => {
            return Err(McError::Usage(format!(
                "{}: give the base sample count N with --samples N or [sensitivity] samples \
                 (the analysis runs N·(k + 2) samples; a power of two, e.g. 1024)",
                study.path
            )));
        }
        (n, _) => n,
    };
    let seed = seed.unwrap_or(study.run.seed);
    let design = Design::new(n, inputs.factors.clone(), inputs.dims, seed)
        .map_err(|m| McError::Usage(format!("{}: {m}", study.path)))?;
    let bootstrap = bootstrap.unwrap_or(settings.bootstrap);
    if bootstrap == 0 || bootstrap > super::inputs::MAX_BOOTSTRAP {
        return Err(McError::Usage(format!(
            "--bootstrap must be between 1 and {}, got {bootstrap}",
            super::inputs::MAX_BOOTSTRAP
        )));
    }
    Ok(Prepared {
        study,
        text,
        unc,
        inputs,
        design,
        bootstrap,
        seed,
    })
}

/// The seed a uniform coordinate `u` stands for (`salt` tells the inputs apart).
fn seed_of(seed: u64, u: f64, salt: u64) -> u64 {
    splitmix64(seed ^ splitmix64(u.to_bits() ^ salt))
}

const NOISE_SALT: u64 = 0x6E6F_6973_6500_0001;
const DISTURBANCE_SALT: u64 = 0x6469_7374_7572_0002;

impl Prepared {
    /// The names of the study inputs behind each uniform coordinate.
    fn dim_names(&self) -> Vec<String> {
        let mut names = self.unc.columns();
        if self.inputs.noise_dim.is_some() {
            names.push(NOISE.into());
        }
        if self.inputs.disturbance_dim.is_some() {
            names.push(DISTURBANCE.into());
        }
        names
    }

    fn factor_records(&self) -> Vec<FactorRecord> {
        let names = self.dim_names();
        self.design
            .factors
            .iter()
            .map(|f| FactorRecord {
                name: f.name.clone(),
                inputs: f.dims.iter().map(|&d| names[d].clone()).collect(),
            })
            .collect()
    }

    /// Run `r` of the design: the uncertainty's draws from its uniforms, the noise and
    /// disturbance seeds from theirs (one fixed seed for an input that is not varied).
    fn draw(&self, sampler: &Sampler, r: u64) -> Result<Draw, DrawError> {
        let u = self.design.uniforms(r);
        let fixed = sample_seed(self.seed, u64::MAX);
        let seed = |dim: Option<usize>, salt| dim.map_or(fixed, |d| seed_of(self.seed, u[d], salt));
        let noise = seed(self.inputs.noise_dim, NOISE_SALT);
        let disturbance = seed(self.inputs.disturbance_dim, DISTURBANCE_SALT);
        sampler.draw_at(r, &u[..self.unc.dimensions()], noise, disturbance)
    }

    fn method(&self) -> String {
        format!(
            "Saltelli design on an Owen-scrambled Sobol' sequence (sobol_burley 0.5); S1 by \
             Saltelli et al. 2010, ST by Jansen 1999; {} bootstrap resamples, percentile 95 % \
             intervals",
            self.bootstrap
        )
    }
}

/// Runs the sensitivity analysis of the study at `path`.
pub fn run_sensitivity(
    path: &Path,
    opts: &SensitivityOptions,
    interrupt: &AtomicBool,
) -> Result<SensitivityResult, McError> {
    let started = Instant::now();
    let name = path.display().to_string();
    let p = prepare(path, opts.run.samples, opts.run.seed, opts.bootstrap)?;
    if opts.run.threads == Some(0) {
        return Err(McError::Usage("--threads must be at least 1".into()));
    }
    let per = p.design.runs_per_point();
    let runs = checked_runs(&p, opts.run.shard)?;
    let mut folder = ResultFolder::open(&opts.run.out, opts.run.force)?;
    folder.notes.iter().for_each(|n| (opts.run.note)(n));
    let mut provenance = SensitivityProvenance::of_run(&p, &name, opts.run.shard, runs.clone());
    let pool = thread_pool(opts.run.threads)?;
    let mut set = folder.staging();
    let runs_tmp = set.path(RUNS_FILE)?;
    let (values, interrupted) = simulate_into(
        &p,
        &name,
        &provenance,
        runs.clone(),
        &runs_tmp,
        &pool,
        opts,
        interrupt,
    )?;
    let done_points = values.complete_points(per);
    if interrupted || done_points * per != runs.end - runs.start {
        // Rewrite the runs file's provenance: the run stopped early.
        provenance.run.complete = false;
        provenance.run.samples_done = done_points * per;
        let mut df = tables::read_parquet(&runs_tmp).map_err(polars_err(Path::new(RUNS_FILE)))?;
        tables::write_parquet(&runs_tmp, &mut df, &prov_json(&provenance))
            .map_err(polars_err(Path::new(RUNS_FILE)))?;
    }
    let rows = if opts.run.shard.is_some() {
        Vec::new()
    } else {
        indices(&p, &values, done_points, &pool)
    };
    set.sync(RUNS_FILE)?;
    finish(&p, &mut folder, provenance, rows, set, started, 0)
}

/// The design's runs this process makes: all, or those of shard K of N's base points (refused
/// when it holds none).
fn checked_runs(p: &Prepared, shard: Option<(u64, u64)>) -> Result<Range<u64>, McError> {
    let per = p.design.runs_per_point();
    let points = shard_range(p.design.points, shard);
    if let Some((k, n)) = shard
        && points.is_empty()
    {
        return Err(McError::Usage(format!(
            "--shard {k}/{n} holds none of the {} base points: use at most as many shards as \
             points",
            p.design.points
        )));
    }
    Ok(points.start * per..points.end * per)
}

impl SensitivityProvenance {
    /// The provenance of the runs `runs` of `p`'s design (study file `name`), as if they all
    /// finish.
    fn of_run(p: &Prepared, name: &str, shard: Option<(u64, u64)>, runs: Range<u64>) -> Self {
        SensitivityProvenance {
            run: Provenance {
                origin: Origin::new("pouch-mc", name, &p.text, p.seed),
                study_text: p.text.clone(),
                samples: p.design.runs(),
                shard: shard.map(|(k, n)| [k, n]),
                first_sample: runs.start,
                end_sample: runs.end,
                samples_done: runs.end - runs.start,
                complete: true,
                controllers: p
                    .study
                    .controllers
                    .iter()
                    .map(|c| c.kind().id().to_string())
                    .collect(),
                parameters: p.unc.columns(),
                warnings: Vec::new(),
                from_fit: p.unc.fit.as_ref().map(|f| f.provenance.clone()),
            },
            analysis: "sensitivity".into(),
            base_samples: p.design.points,
            factors: p.factor_records(),
            bootstrap: p.bootstrap,
            method: p.method(),
        }
    }
}

/// Simulates the design's runs `runs` on `pool`, writing each chunk's rows to `runs_tmp` and
/// keeping the outputs the indices need; whether it was interrupted.
#[allow(clippy::too_many_arguments)]
fn simulate_into(
    p: &Prepared,
    name: &str,
    provenance: &SensitivityProvenance,
    runs: Range<u64>,
    runs_tmp: &Path,
    pool: &rayon::ThreadPool,
    opts: &SensitivityOptions,
    interrupt: &AtomicBool,
) -> Result<(Values, bool), McError> {
    let study = &p.study;
    let sampler = Sampler::new(study, &p.unc, p.seed, 0);
    let draw = |r: u64| p.draw(&sampler, r);
    let mut writer = RunsWriter::new(runs_tmp, &prov_json(provenance));
    let mut values = Values::new(study.controllers.len(), runs.clone());
    let progress = progress_bar(runs.end - runs.start, opts.run.progress);
    let columns = p.unc.columns();
    let interrupted = run_draws(
        study,
        &draw,
        runs,
        crate::study::runner::CHUNK,
        pool,
        &progress,
        interrupt,
        |chunk| {
            writer.write(&runs_frame(p, &columns, &chunk)?)?;
            for s in &chunk {
                for (c, o) in s.outcomes.iter().enumerate() {
                    let m = &o.metrics;
                    values.set(s.draw.index, c, o.status, m.rmse_mm, m.mae_mm, peak(m));
                }
            }
            Ok::<(), pouch_parquet::prelude::PolarsError>(())
        },
    )
    .map_err(|e| match e {
        RunError::Draw(d) => McError::Usage(format!("{name}: {d}")),
        RunError::Sink(e) => polars_err(Path::new(RUNS_FILE))(e),
    })?;
    progress.finish_and_clear();
    let empty = runs_frame(p, &columns, &[]).map_err(polars_err(Path::new(RUNS_FILE)))?;
    writer
        .finish(&empty)
        .map_err(polars_err(Path::new(RUNS_FILE)))?;
    Ok((values, interrupted))
}

/// The higher of the two motors' peak gauge pressures, mbar.
fn peak(m: &pouch_sim::Metrics) -> f64 {
    m.peak_p1_mbar.max(m.peak_p2_mbar)
}

fn prov_json(p: &SensitivityProvenance) -> String {
    serde_json::to_string(p).expect("serializes")
}

/// The runs table: the Monte-Carlo runs columns ([`tables::runs_frame`], `sample` = run index)
/// with the run's base `point` and `matrix` (`A`, `B`, `AB:<factor>`).
fn runs_frame(
    p: &Prepared,
    columns: &[String],
    chunk: &[SampleResult],
) -> Result<DataFrame, pouch_parquet::prelude::PolarsError> {
    let mut df = tables::runs_frame(&p.study, columns, chunk)?;
    let nc = p.study.controllers.len();
    let runs = chunk
        .iter()
        .flat_map(|s| std::iter::repeat_n(s.draw.index, nc));
    let point: Vec<u64> = runs.clone().map(|r| p.design.locate(r).0).collect();
    let matrix: Vec<String> = runs.map(|r| p.design.matrix_name(r)).collect();
    df.insert_column(1, Column::new("point".into(), point))?;
    df.insert_column(2, Column::new("matrix".into(), matrix))?;
    Ok(df)
}

/// The outputs of the runs of a range, per run and controller.
struct Values {
    controllers: usize,
    start: u64,
    values: Vec<Option<[f64; 4]>>,
}

impl Values {
    fn new(controllers: usize, runs: std::ops::Range<u64>) -> Self {
        Self {
            controllers,
            start: runs.start,
            values: vec![None; (runs.end - runs.start) as usize * controllers],
        }
    }

    fn set(&mut self, r: u64, c: usize, status: RunStatus, rmse: f64, mae: f64, peak: f64) {
        let ok = if status == RunStatus::Ok { 1.0 } else { 0.0 };
        self.values[(r - self.start) as usize * self.controllers + c] = Some([rmse, mae, peak, ok]);
    }

    /// Base points from the start whose every run finished.
    fn complete_points(&self, per: u64) -> u64 {
        let per_point = per as usize * self.controllers;
        self.values
            .chunks(per_point)
            .take_while(|c| c.len() == per_point && c.iter().all(Option::is_some))
            .count() as u64
    }

    /// Output `o` of controller `c` over the first `points` base points, in run order.
    fn output(&self, c: usize, o: usize, runs: usize) -> Vec<f64> {
        (0..runs)
            .map(|r| self.values[r * self.controllers + c].expect("complete")[o])
            .collect()
    }
}

/// The bootstrap seed of (controller, output).
fn bootstrap_seed(seed: u64, c: usize, o: usize) -> u64 {
    splitmix64(seed ^ splitmix64(0xB007_0000 + (c as u64) * 16 + o as u64))
}

/// The indices of every (controller, output, factor) over the first `points` base points.
fn indices(p: &Prepared, values: &Values, points: u64, pool: &rayon::ThreadPool) -> Vec<IndexRow> {
    let runs = (points * p.design.runs_per_point()) as usize;
    let cells: Vec<(usize, usize)> = (0..values.controllers)
        .flat_map(|c| (0..OUTPUTS.len()).map(move |o| (c, o)))
        .collect();
    let estimates: Vec<_> = pool.install(|| {
        cells
            .par_iter()
            .map(|&(c, o)| {
                let split = p.design.split(&values.output(c, o, runs));
                let indices = sobol_indices(&split, p.bootstrap, bootstrap_seed(p.seed, c, o));
                (indices, screening(&split))
            })
            .collect()
    });
    let mut rows = Vec::new();
    for ((c, o), (est, screen)) in cells.into_iter().zip(estimates) {
        for (i, f) in p.design.factors.iter().enumerate() {
            rows.push(IndexRow {
                controller: p.study.controllers[c].kind().id().to_string(),
                position: c + 1,
                output: OUTPUTS[o],
                input: f.name.clone(),
                indices: est.as_ref().map(|e| e[i]).map_err(|u| *u),
                screening: screen[i],
            });
        }
    }
    rows
}

/// Stages the indices table, the charts and, last, the manifest into `set` (which holds the
/// runs file) and moves them into place together.
fn finish(
    p: &Prepared,
    folder: &mut ResultFolder,
    provenance: SensitivityProvenance,
    rows: Vec<IndexRow>,
    mut set: Staging,
    started: Instant,
    merged_shards: usize,
) -> Result<SensitivityResult, McError> {
    let prov = prov_json(&provenance);
    if provenance.run.shard.is_none() {
        let target = Path::new(FILES[0]);
        let tmp = set.path(FILES[0])?;
        let mut df = super::report::indices_frame(&rows, provenance.base_samples)
            .map_err(polars_err(target))?;
        tables::write_parquet(&tmp, &mut df, &prov).map_err(polars_err(target))?;
        set.sync(FILES[0])?;
        super::chart::draw_charts(&p.study, &rows, &provenance, &mut set)?;
    }
    // The manifest, last: the commit point. Earlier results the set does not replace go.
    folder.commit(set, &provenance)?;
    Ok(SensitivityResult {
        provenance,
        rows,
        seconds: started.elapsed().as_secs_f64(),
        merged_shards,
    })
}

/// Whether `dir` holds a sensitivity analysis (or a shard of one).
pub fn is_sensitivity_folder(dir: &Path) -> bool {
    dir.join(RUNS_FILE).exists()
}

/// Merges the shard folders of one analysis into `out`: the runs, and the indices over all of
/// them (equal to one run's).
pub fn merge_sensitivity(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
    threads: Option<usize>,
) -> Result<SensitivityResult, McError> {
    let started = Instant::now();
    let (first, runs) = crate::study::merge::read_shards(dirs, RUNS_FILE)?;
    let manifest = dirs[0].join("manifest.json");
    let text = std::fs::read_to_string(&manifest)
        .map_err(|e| McError::Merge(format!("{}: cannot read: {e}", manifest.display())))?;
    let sp: SensitivityProvenance = serde_json::from_str(&text).map_err(|e| {
        McError::Merge(format!(
            "{}: not a sensitivity manifest: {e}",
            manifest.display()
        ))
    })?;
    let study = Study::from_str(&first.study_text, &first.origin.study)?;
    let p = prepare_text(
        study,
        first.study_text.clone(),
        sp.base_samples,
        Some(first.origin.seed),
        Some(sp.bootstrap),
    )?;
    if p.factor_records() != sp.factors {
        return Err(McError::Merge(format!(
            "{}: its factors are not the ones this version of pouch-mc makes of the study",
            manifest.display()
        )));
    }
    let mut folder = ResultFolder::open(out, force)?;
    let nc = p.study.controllers.len();
    let mut values = Values::new(nc, 0..p.design.runs());
    let bad = |e: pouch_parquet::prelude::PolarsError| McError::Merge(format!("{RUNS_FILE}: {e}"));
    let col = |n: &str| runs.column(n).map_err(bad);
    // Integers are written signed (pouch-parquet); read back at their own width.
    let as_type = |n: &str, t: DataType| col(n)?.cast(&t).map_err(bad);
    let sample = as_type("sample", DataType::UInt64)?
        .u64()
        .map_err(bad)?
        .clone();
    let pos = as_type("controller_position", DataType::UInt32)?
        .u32()
        .map_err(bad)?
        .clone();
    let status = col("status")?.str().map_err(bad)?.clone();
    let f = |n: &str| -> Result<_, McError> { Ok(col(n)?.f64().map_err(bad)?.clone()) };
    let (rmse, mae, p1, p2) = (
        f("rmse_mm")?,
        f("mae_mm")?,
        f("peak_p1_mbar")?,
        f("peak_p2_mbar")?,
    );
    for i in 0..runs.height() {
        let st = status
            .get(i)
            .and_then(RunStatus::parse)
            .ok_or_else(|| McError::Merge(format!("{RUNS_FILE}: row {i}: unknown status")))?;
        let num = |c: &pouch_parquet::prelude::Float64Chunked| c.get(i).unwrap_or(f64::NAN);
        let c = pos
            .get(i)
            .map(|p| p as usize)
            .filter(|p| (1..=nc).contains(p))
            .ok_or_else(|| {
                McError::Merge(format!(
                    "{RUNS_FILE}: row {i}: no controller position 1..={nc}"
                ))
            })?;
        values.set(
            sample.get(i).unwrap_or(0),
            c - 1,
            st,
            num(&rmse),
            num(&mae),
            num(&p1).max(num(&p2)),
        );
    }
    let provenance = SensitivityProvenance {
        run: Provenance {
            shard: None,
            first_sample: 0,
            end_sample: first.samples,
            samples_done: first.samples,
            complete: true,
            ..first
        },
        ..sp
    };
    let mut set = folder.staging();
    let tmp = set.path(RUNS_FILE)?;
    let mut runs = runs;
    tables::write_parquet(&tmp, &mut runs, &prov_json(&provenance))
        .map_err(polars_err(Path::new(RUNS_FILE)))?;
    set.sync(RUNS_FILE)?;
    let pool = thread_pool(threads)?;
    let rows = indices(&p, &values, p.design.points, &pool);
    finish(&p, &mut folder, provenance, rows, set, started, dirs.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensitivity::design::Matrix;

    #[test]
    fn an_ab_run_takes_only_its_inputs_realisation_from_b() {
        let study = Study::from_str(
            "[run]\ntime = \"digital\"\ndisturbance = \"random\"\n[digital]\npressure_noise = 0.5\n\
             [uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 0.3 }\n\
             [[controller]]\nkind = \"pid\"\n",
            "s.toml",
        )
        .unwrap();
        let p = prepare_text(study, String::new(), 8, Some(3), Some(10)).unwrap();
        let names: Vec<&str> = p.design.factors.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["damping", "noise", "disturbance"]);
        let sampler = Sampler::new(&p.study, &p.unc, p.seed, 0);
        let draw = |r| p.draw(&sampler, r).unwrap();
        for j in 0..8 {
            let r = j * p.design.runs_per_point();
            let (a, b) = (draw(r), draw(r + 1));
            assert_ne!(a.plant.damping, b.plant.damping);
            assert_ne!(a.seed, b.seed);
            assert_ne!(a.disturbance, b.disturbance);
            for (v, from_b) in [(2, "damping"), (3, "noise"), (4, "disturbance")] {
                assert_eq!(p.design.locate(r + v).1, Matrix::Ab(v as usize - 2));
                let ab = draw(r + v);
                let pick =
                    |x: &Draw, y: &Draw, name| if name == from_b { y.clone() } else { x.clone() };
                assert_eq!(ab.plant.damping, pick(&a, &b, "damping").plant.damping);
                assert_eq!(ab.seed, pick(&a, &b, "noise").seed);
                assert_eq!(ab.disturbance, pick(&a, &b, "disturbance").disturbance);
            }
        }
    }
}
