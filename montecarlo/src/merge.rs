//! `pouch-mc merge`: joins the outputs of the shards of one study into one output, equal to
//! the output of a single run over all samples.

use std::path::{Path, PathBuf};

use pouch_sim::study::Study;

use crate::McError;
use crate::folder::ResultFolder;
use crate::study_run::{Provenance, StudyResult, finish, polars_err};
use crate::tables;

/// A shard's committed manifest: a folder without one (a run still writing, or killed while
/// it wrote) holds no results to merge.
fn read_manifest(dir: &Path) -> Result<Provenance, McError> {
    crate::folder::read_manifest(dir)?.ok_or_else(|| {
        McError::Merge(format!(
            "{}: no complete manifest.json, so no finished results (a run still writing \
             there, or one that was killed: `pouch-mc run … --resume` finishes it)",
            dir.display()
        ))
    })
}

/// Checks that a shard's runs are the ones its manifest describes: every sample of its range,
/// once per controller (a runs file copied from another shard or cut short is refused).
fn check_runs_match(
    runs: &polars::prelude::DataFrame,
    m: &Provenance,
    controllers: u64,
) -> Result<(), String> {
    let column = |name: &str| {
        runs.column(name)
            .and_then(|c| c.cast(&polars::prelude::DataType::UInt64))
            .and_then(|c| c.u64().cloned())
            .map_err(|e| e.to_string())
    };
    let (sample, position) = (column("sample")?, column("controller_position")?);
    let mut pairs: Vec<(u64, u64)> = sample
        .iter()
        .zip(position.iter())
        .map(|(s, c)| (s.unwrap_or(u64::MAX), c.unwrap_or(u64::MAX)))
        .collect();
    pairs.sort_unstable();
    let (min, max) = (pairs.first().map(|p| p.0), pairs.last().map(|p| p.0));
    let rows = pairs.len() as u64;
    pairs.dedup();
    let distinct_pairs = pairs.len() as u64;
    pairs.dedup_by_key(|p| p.0);
    let unique = pairs.len() as u64;
    let wanted = m.end_sample - m.first_sample;
    let matches = rows == wanted * controllers
        && distinct_pairs == rows
        && unique == wanted
        && (wanted == 0 || (min == Some(m.first_sample) && max == Some(m.end_sample - 1)));
    if matches {
        Ok(())
    } else {
        Err(format!(
            "holds {} runs of {unique} samples ({}), but its manifest says samples {}..{} for \
             {controllers} controllers",
            rows,
            match (min, max) {
                (Some(a), Some(b)) => format!("{a}..={b}"),
                _ => "none".into(),
            },
            m.first_sample,
            m.end_sample
        ))
    }
}

/// Reads the shards in `dirs` — their manifests and their runs file `runs_file` — and checks
/// that they are the shards of one split of one study, each complete, each once; returns the
/// first manifest and every run, sorted by sample and controller.
pub(crate) fn read_shards(
    dirs: &[PathBuf],
    runs_file: &str,
) -> Result<(Provenance, polars::prelude::DataFrame), McError> {
    if dirs.is_empty() {
        return Err(McError::Usage(
            "merge needs at least one shard folder".into(),
        ));
    }
    let manifests: Vec<Provenance> = dirs
        .iter()
        .map(|d| read_manifest(d))
        .collect::<Result<_, _>>()?;
    let first = &manifests[0];
    let mut seen = Vec::new();
    for (m, d) in manifests.iter().zip(dirs) {
        let here = d.display();
        let same = m.study_sha256 == first.study_sha256
            && m.seed == first.seed
            && m.rng == first.rng
            && m.samples == first.samples
            && m.parameters == first.parameters
            && m.controllers == first.controllers;
        if !same {
            return Err(McError::Merge(format!(
                "{here}: not a shard of the same study, seed and sample count as {}",
                dirs[0].display()
            )));
        }
        if !m.complete {
            return Err(McError::Merge(format!(
                "{here}: shard is incomplete ({} of {} samples); run it again",
                m.samples_done,
                m.end_sample - m.first_sample
            )));
        }
        match m.shard {
            Some([k, n]) if Some(n) == first.shard.map(|s| s[1]) => seen.push(k),
            _ => {
                return Err(McError::Merge(format!(
                    "{here}: not a shard of the same split"
                )));
            }
        }
    }
    let n = first.shard.expect("checked")[1];
    seen.sort();
    if seen != (0..n).collect::<Vec<_>>() {
        return Err(McError::Merge(format!(
            "shards {seen:?} given; need each of 0..{n} exactly once"
        )));
    }
    let controllers = first.controllers.len() as u64;
    let mut merged: Option<polars::prelude::DataFrame> = None;
    for (m, d) in manifests.iter().zip(dirs) {
        let path = d.join(runs_file);
        let df = tables::read_parquet(&path)
            .map_err(|e| McError::Merge(format!("{}: {e}", path.display())))?;
        check_runs_match(&df, m, controllers)
            .map_err(|e| McError::Merge(format!("{}: {e}", path.display())))?;
        merged = Some(match merged {
            None => df,
            Some(m) => m
                .vstack(&df)
                .map_err(|e| McError::Merge(format!("{}: {e}", path.display())))?,
        });
    }
    let runs = tables::sort_runs(&merged.expect("at least one"))
        .map_err(|e| McError::Merge(e.to_string()))?;
    Ok((first.clone(), runs))
}

/// Merges shard folders `dirs` into `out`; `note` hears what was found in `out` (a stale
/// lock, leftovers).
pub fn merge(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
    note: fn(&str),
) -> Result<StudyResult, McError> {
    let started = std::time::Instant::now();
    let (first, runs) = read_shards(dirs, "runs.parquet")?;
    let mut folder = ResultFolder::open(out, force)?;
    folder.notes.iter().for_each(|n| note(n));
    let study = Study::from_str(&first.study_text, &first.study)?;
    let figures = tables::figures_of(&runs, study.controllers.len()).map_err(McError::Merge)?;
    let provenance = Provenance {
        shard: None,
        first_sample: 0,
        end_sample: first.samples,
        samples_done: first.samples,
        complete: true,
        ..first.clone()
    };
    let prov = serde_json::to_string(&provenance).expect("serializes");
    let target = out.join("runs.parquet");
    let mut set = folder.staging();
    let tmp = set.path("runs.parquet")?;
    let mut runs = runs;
    tables::write_parquet(&tmp, &mut runs, &prov).map_err(polars_err(&target))?;
    set.sync("runs.parquet")?;
    let mut result = finish(study, &mut folder, provenance, figures, set, started)?;
    result.merged_shards = dirs.len();
    Ok(result)
}
