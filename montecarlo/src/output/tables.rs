//! The Parquet outputs of a study, written with polars through [`pouch_parquet`] (signed
//! integers, plain strings: every reader opens and sorts them).
//!
//! - `runs.parquet`: one row per (sample, controller): `sample`, `controller`,
//!   `controller_position` (1-based, file order), the gains, every drawn parameter,
//!   `noise_seed` and `disturbance_seed` (the seeds of the sample's sensor noise and random
//!   disturbance: both [`crate::sampling::uncertainty::sample_seed`]`(master seed, sample)`, its 64 bits
//!   stored as a signed integer — `as u64` recovers it — so that `pouch-mc trace --sample`
//!   replays the run), `status`, the MODEL.md §7 metrics, `t_end_s`
//!   and `stroke_contacts`;
//! - `summary.parquet`: one row per controller ([`crate::study::stats`]): status counts, fraction
//!   ok, `<metric>_<stat>` over the runs that did not diverge and `ok_<metric>_<stat>` over
//!   the ok runs, `note` (why a figure is NaN), the §8 bound;
//! - `paired.parquet`: one row per pair of controllers, over the samples where neither
//!   diverged and (`ok_…`) where both are ok.
//!
//! Each file carries the run's provenance as JSON under the key-value metadata key
//! [`PROVENANCE_KEY`].

use std::fs::File;
use std::path::Path;

use pouch_parquet::prelude::{
    Column, DataFrame, DataType, NamedFrom, ParquetReader, PolarsError, SerReader, Series,
    SortMultipleOptions,
};

use pouch_sim::analysis::theory;
use pouch_sim::config::study::Study;

use crate::study::runner::SampleResult;
use crate::study::stats::{Comparison, ControllerSummary, METRICS, MetricStats, PairedSummary};
use crate::study::streaming_stats::FigureRows;

/// Key of the provenance JSON in the Parquet metadata.
pub const PROVENANCE_KEY: &str = pouch_parquet::PROVENANCE_KEY;

/// Gain names of the study's controllers, in order of first appearance.
pub fn gain_columns(study: &Study) -> Vec<&'static str> {
    let mut names = Vec::new();
    for c in &study.controllers {
        for (k, _) in c.gains() {
            if !names.contains(&k) {
                names.push(k);
            }
        }
    }
    names
}

/// The runs of `samples` as a DataFrame (rows by sample, then controller).
pub fn runs_frame(
    study: &Study,
    param_columns: &[String],
    samples: &[SampleResult],
) -> Result<DataFrame, PolarsError> {
    let nc = study.controllers.len();
    let rows = samples.len() * nc;
    let mut sample = Vec::with_capacity(rows);
    let mut controller = Vec::with_capacity(rows);
    let mut position = Vec::with_capacity(rows);
    let mut status = Vec::with_capacity(rows);
    let mut metric: Vec<Vec<f64>> = (0..11).map(|_| Vec::with_capacity(rows)).collect();
    let mut contacts = Vec::with_capacity(rows);
    let mut seeds = Vec::with_capacity(rows);
    let mut params: Vec<Vec<f64>> = param_columns
        .iter()
        .map(|_| Vec::with_capacity(rows))
        .collect();
    let gain_names = gain_columns(study);
    let mut gains: Vec<Vec<Option<f64>>> = gain_names
        .iter()
        .map(|_| Vec::with_capacity(rows))
        .collect();
    for s in samples {
        for (c, o) in s.outcomes.iter().enumerate() {
            sample.push(s.draw.index);
            controller.push(study.controllers[c].kind().id());
            position.push(c as u32 + 1);
            status.push(o.status.as_str());
            let m = &o.metrics;
            for (k, v) in [
                m.rmse_mm,
                m.mae_mm,
                m.max_error_mm,
                m.peak_p1_mbar,
                m.peak_p2_mbar,
                m.clamp_time_s,
                o.t_end,
                o.clamp_share,
                o.oscillation.error_rms_mm,
                o.oscillation.command_rms_mbar,
                o.oscillation.frequency_hz,
            ]
            .into_iter()
            .enumerate()
            {
                metric[k].push(v);
            }
            contacts.push(o.stroke_contacts);
            // The seed's 64 bits as a signed integer (Parquet readers have no portable u64).
            seeds.push(s.draw.seed as i64);
            for (k, v) in s.draw.values.iter().enumerate() {
                params[k].push(*v);
            }
            let mine = study.controllers[c].gains();
            for (k, g) in gain_names.iter().enumerate() {
                gains[k].push(mine.iter().find(|(n, _)| n == g).map(|(_, v)| *v));
            }
        }
    }
    let mut cols = vec![
        Column::new("sample".into(), sample),
        Column::new("controller".into(), controller),
        Column::new("controller_position".into(), position),
    ];
    for (g, v) in gain_names.iter().zip(gains) {
        cols.push(Column::new((*g).into(), v));
    }
    for (p, v) in param_columns.iter().zip(params) {
        cols.push(Column::new(p.as_str().into(), v));
    }
    cols.push(Column::new("noise_seed".into(), seeds.clone()));
    cols.push(Column::new("disturbance_seed".into(), seeds));
    cols.push(Column::new("status".into(), status));
    let names = METRICS.iter().copied().chain([
        "clamp_time_s",
        "t_end_s",
        "clamp_share",
        "oscillation_error_mm",
        "oscillation_command_mbar",
        "oscillation_hz",
    ]);
    for (name, v) in names.zip(metric) {
        cols.push(Column::new(name.into(), v));
    }
    cols.push(Column::new("stroke_contacts".into(), contacts));
    DataFrame::new_infer_height(cols)
}

/// The columns [`figure_rows`] reads.
pub fn figure_columns() -> Vec<String> {
    ["sample", "controller_position", "status"]
        .iter()
        .chain(METRICS.iter())
        .map(|c| c.to_string())
        .collect()
}

/// The `sample` and `controller_position` columns of a runs frame.
fn sample_and_position(
    runs: &DataFrame,
) -> Result<
    (
        pouch_parquet::prelude::UInt64Chunked,
        pouch_parquet::prelude::UInt32Chunked,
    ),
    String,
> {
    let frame = |e: PolarsError| e.to_string();
    let sample = runs
        .column("sample")
        // Written signed (readers without unsigned types); the indices are never negative.
        .and_then(|c| c.cast(&DataType::UInt64))
        .and_then(|c| c.u64().cloned())
        .map_err(frame)?;
    let pos = runs
        .column("controller_position")
        .and_then(|c| c.cast(&DataType::UInt32))
        .and_then(|c| c.u32().cloned())
        .map_err(frame)?;
    Ok((sample, pos))
}

/// The (sample, controller position) of each run of a frame, in its row order (a missing or
/// negative value as `u64::MAX`).
pub fn figure_rows_keys(runs: &DataFrame) -> Result<Vec<(u64, u64)>, String> {
    let (sample, pos) = sample_and_position(runs)?;
    Ok(sample
        .iter()
        .zip(pos.iter())
        .map(|(s, p)| (s.unwrap_or(u64::MAX), p.map_or(u64::MAX, u64::from)))
        .collect())
}

/// The statistics' view of the runs of a frame ([`figure_columns`]), in its row order.
pub fn figure_rows(runs: &DataFrame) -> Result<FigureRows, String> {
    let frame = |e: PolarsError| e.to_string();
    let (sample, pos) = sample_and_position(runs)?;
    let status = runs
        .column("status")
        .and_then(|c| c.str().cloned())
        .map_err(frame)?;
    let metrics: Vec<_> = METRICS
        .iter()
        .map(|m| runs.column(m).and_then(|c| c.f64().cloned()))
        .collect::<Result<_, _>>()
        .map_err(frame)?;
    let mut out = FigureRows::default();
    for i in 0..runs.height() {
        let position = pos.get(i).unwrap_or(0);
        if position == 0 {
            return Err(format!("row {i}: no controller_position (1-based)"));
        }
        out.push(
            sample.get(i).unwrap_or(0),
            position as usize - 1,
            status
                .get(i)
                .and_then(pouch_sim::RunStatus::parse)
                .unwrap_or(pouch_sim::RunStatus::Diverged),
            std::array::from_fn(|k| metrics[k].get(i).unwrap_or(f64::NAN)),
        );
    }
    Ok(out)
}

/// The summary table: per controller the status counts and the fraction ok with its
/// interval, the statistics of each metric over all samples that did not diverge and over
/// the ok ones (`ok_`), a note, and the article's bounds (MODEL.md §8).
pub fn summary_frame(
    study: &Study,
    summaries: &[ControllerSummary],
) -> Result<DataFrame, PolarsError> {
    let mut cols = count_columns(study, summaries);
    cols.extend(metric_columns(summaries));
    cols.push(per("note", summaries, |s| s.note()));
    cols.extend(bound_columns(study, summaries));
    DataFrame::new_infer_height(cols)
}

/// One column of `f` of each controller's summary.
fn per<T>(
    name: &str,
    summaries: &[ControllerSummary],
    f: impl Fn(&ControllerSummary) -> T,
) -> Column
where
    Series: NamedFrom<Vec<T>, [T]>,
{
    Column::new(name.into(), summaries.iter().map(f).collect::<Vec<T>>())
}

/// The controller, its status counts and the fraction ok with its 95 % interval.
fn count_columns(study: &Study, summaries: &[ControllerSummary]) -> Vec<Column> {
    vec![
        per("controller", summaries, |s| {
            study.controllers[s.index].kind().id()
        }),
        per("controller_position", summaries, |s| s.index as u32 + 1),
        per("n", summaries, |s| s.n),
        per("n_ok", summaries, |s| s.n_ok),
        per("n_diverged", summaries, |s| s.n_failed[0]),
        per("n_oscillating", summaries, |s| s.n_failed[1]),
        per("n_saturated", summaries, |s| s.n_failed[2]),
        per("n_poor_tracking", summaries, |s| s.n_failed[3]),
        per("n_not_diverged", summaries, |s| s.n_not_diverged),
        per("fraction_ok", summaries, |s| s.fraction_ok),
        per("fraction_ok_ci95_low", summaries, |s| s.fraction_ok_ci95.0),
        per("fraction_ok_ci95_high", summaries, |s| s.fraction_ok_ci95.1),
    ]
}

/// Mean, sd, quantiles and max of each metric, over the samples that did not diverge and,
/// `ok_`, over the ok ones.
fn metric_columns(summaries: &[ControllerSummary]) -> Vec<Column> {
    type Stat = fn(&MetricStats) -> f64;
    let stats: [(&str, Stat); 7] = [
        ("mean", |m| m.mean),
        ("sd", |m| m.sd),
        ("p50", |m| m.p50),
        ("p90", |m| m.p90),
        ("p95", |m| m.p95),
        ("p99", |m| m.p99),
        ("max", |m| m.max),
    ];
    let mut cols = Vec::new();
    for (prefix, ok_only) in [("", false), ("ok_", true)] {
        for (k, metric) in METRICS.iter().enumerate() {
            for (name, f) in stats {
                cols.push(per(&format!("{prefix}{metric}_{name}"), summaries, |s| {
                    f(&if ok_only { &s.metrics_ok } else { &s.metrics }[k])
                }));
            }
        }
    }
    cols
}

/// The article's bound ρ (mm), its least α and whether its conditions hold (MODEL.md §8;
/// null where the controller has none).
fn bound_columns(study: &Study, summaries: &[ControllerSummary]) -> Vec<Column> {
    let bounds: Vec<_> = summaries
        .iter()
        .map(|s| theory::bound(&study.controllers[s.index], &study.model, &study.theory))
        .collect();
    vec![
        Column::new(
            "bound_rho_mm".into(),
            bounds
                .iter()
                .map(|b| b.map(|b| b.rho_m * 1e3))
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "bound_alpha_min".into(),
            bounds
                .iter()
                .map(|b| b.map(|b| b.alpha_min))
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "bound_conditions_met".into(),
            bounds
                .iter()
                .map(|b| b.map(|b| b.conditions_met))
                .collect::<Vec<_>>(),
        ),
    ]
}

/// The paired-comparison table: `n_pairs`, `mean_rmse_diff_mm`, `ci95_low_mm`,
/// `ci95_high_mm`, `fraction_a_wins`, `fraction_b_wins` over the samples where neither
/// diverged, the same with `ok_` over those where both are ok.
pub fn paired_frame(study: &Study, pairs: &[PairedSummary]) -> Result<DataFrame, PolarsError> {
    let id = |i: usize| study.controllers[i].kind().id();
    let mut cols = vec![
        Column::new(
            "controller_a".into(),
            pairs.iter().map(|p| id(p.a)).collect::<Vec<_>>(),
        ),
        Column::new(
            "position_a".into(),
            pairs.iter().map(|p| p.a as u32 + 1).collect::<Vec<_>>(),
        ),
        Column::new(
            "controller_b".into(),
            pairs.iter().map(|p| id(p.b)).collect::<Vec<_>>(),
        ),
        Column::new(
            "position_b".into(),
            pairs.iter().map(|p| p.b as u32 + 1).collect::<Vec<_>>(),
        ),
    ];
    type Figure = fn(&Comparison) -> f64;
    let figures: [(&str, Figure); 5] = [
        ("mean_rmse_diff_mm", |c| c.mean_rmse_diff_mm),
        ("ci95_low_mm", |c| c.ci95_mm.0),
        ("ci95_high_mm", |c| c.ci95_mm.1),
        ("fraction_a_wins", |c| c.fraction_a_wins),
        ("fraction_b_wins", |c| c.fraction_b_wins),
    ];
    for (prefix, ok_only) in [("", false), ("ok_", true)] {
        let of = |p: &PairedSummary| {
            if ok_only {
                p.ok.clone()
            } else {
                p.not_diverged.clone()
            }
        };
        cols.push(Column::new(
            format!("{prefix}n_pairs").into(),
            pairs.iter().map(|p| of(p).n_pairs).collect::<Vec<_>>(),
        ));
        for (name, f) in figures {
            cols.push(Column::new(
                format!("{prefix}{name}").into(),
                pairs.iter().map(|p| f(&of(p))).collect::<Vec<_>>(),
            ));
        }
    }
    DataFrame::new_infer_height(cols)
}

/// Writes `df` to `path` in one go, with the provenance ([`pouch_parquet`]: signed integers,
/// plain strings, the file system's own error).
pub fn write_parquet(path: &Path, df: &mut DataFrame, provenance: &str) -> Result<(), PolarsError> {
    let file = File::create(path)?;
    pouch_parquet::write(file, df, &[(PROVENANCE_KEY, provenance)])?;
    Ok(())
}

/// A streaming writer of `runs.parquet`.
pub struct RunsWriter {
    writer: Option<pouch_parquet::BatchWriter<File>>,
    path: std::path::PathBuf,
    provenance: String,
}

impl RunsWriter {
    /// A writer to `path` (created at the first batch).
    pub fn new(path: &Path, provenance: &str) -> Self {
        Self {
            writer: None,
            path: path.to_path_buf(),
            provenance: provenance.to_string(),
        }
    }

    /// Appends a batch.
    pub fn write(&mut self, df: &DataFrame) -> Result<(), PolarsError> {
        if self.writer.is_none() {
            let file = File::create(&self.path)?;
            self.writer = Some(pouch_parquet::BatchWriter::new(file, df)?);
        }
        Ok(self.writer.as_mut().expect("created above").write(df)?)
    }

    /// Closes the file (writing `empty` first if nothing was written).
    pub fn finish(mut self, empty: &DataFrame) -> Result<(), PolarsError> {
        if self.writer.is_none() {
            self.write(empty)?;
        }
        let writer = self.writer.expect("created above");
        writer.finish(&[(PROVENANCE_KEY, &self.provenance)])?;
        Ok(())
    }
}

/// Reads a Parquet file.
pub fn read_parquet(path: &Path) -> Result<DataFrame, PolarsError> {
    ParquetReader::new(File::open(path)?).finish()
}

/// The provenance stored in a Parquet file.
pub fn read_provenance(path: &Path) -> Result<Option<String>, PolarsError> {
    let mut reader = ParquetReader::new(File::open(path)?);
    let meta = reader.get_metadata()?;
    Ok(meta
        .key_value_metadata()
        .as_ref()
        .and_then(|kv| kv.iter().find(|k| k.key == PROVENANCE_KEY))
        .and_then(|k| k.value.clone()))
}

/// Sorts runs by sample, then controller position.
pub fn sort_runs(df: &DataFrame) -> Result<DataFrame, PolarsError> {
    df.sort(
        ["sample", "controller_position"],
        SortMultipleOptions::default(),
    )
}
