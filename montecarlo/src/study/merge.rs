//! `pouch-mc merge`: joins the outputs of the shards of one study into one output, equal to
//! the output of a single run over all samples.

use std::path::{Path, PathBuf};

use pouch_sim::config::study::Study;

use crate::McError;
use crate::output::folder::ResultFolder;
use crate::output::tables;
use crate::study::run::{Provenance, StudyResult, finish, polars_err, write_runs};
use crate::study::runs_stream::{RunsFiles, WriteRowsError};

/// A shard's committed manifest: a folder without one (a run still writing, or killed while
/// it wrote) holds no results to merge.
fn read_manifest(dir: &Path) -> Result<Provenance, McError> {
    crate::output::folder::read_manifest(dir)?.ok_or_else(|| {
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
    runs: &pouch_parquet::prelude::DataFrame,
    first: u64,
    end: u64,
    controllers: u64,
) -> Result<(), String> {
    let column = |name: &str| {
        runs.column(name)
            .and_then(|c| c.cast(&pouch_parquet::prelude::DataType::UInt64))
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
    let wanted = end - first;
    let matches = rows == wanted * controllers
        && distinct_pairs == rows
        && unique == wanted
        && (wanted == 0 || (min == Some(first) && max == Some(end - 1)));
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
            first,
            end
        ))
    }
}

/// A shard of a merge: its folder and sample range.
struct Shard {
    dir: PathBuf,
    first: u64,
    end: u64,
}

/// Reads the manifests of the shards in `dirs` and checks that they are the shards of one split
/// of one study, each complete, each once; returns the first manifest and the shards in shard
/// order (so in sample order). Only the first manifest is kept whole.
fn check_shards(dirs: &[PathBuf]) -> Result<(Provenance, Vec<Shard>), McError> {
    let Some(dir0) = dirs.first() else {
        return Err(McError::Usage(
            "merge needs at least one shard folder".into(),
        ));
    };
    let first = read_manifest(dir0)?;
    let mut shards: Vec<(u64, Shard)> = Vec::with_capacity(dirs.len());
    for d in dirs {
        let m = read_manifest(d)?;
        let here = d.display();
        let same = m.origin.study_sha256 == first.origin.study_sha256
            && m.origin.seed == first.origin.seed
            && m.origin.rng == first.origin.rng
            && m.samples == first.samples
            && m.parameters == first.parameters
            && m.controllers == first.controllers;
        if !same {
            return Err(McError::Merge(format!(
                "{here}: not a shard of the same study, seed and sample count as {}",
                dir0.display()
            )));
        }
        if !m.complete {
            let what = match m.shard {
                Some([k, n]) => format!("shard {k}/{n}"),
                None => "the run (not a shard)".into(),
            };
            return Err(McError::Merge(format!(
                "{here}: {what} is incomplete ({} of {} samples); `pouch-mc … --resume` \
                 finishes it",
                m.samples_done,
                m.end_sample - m.first_sample
            )));
        }
        if m.shard.is_none() {
            return Err(McError::Merge(format!(
                "{here}: a whole run, not a shard: it needs no merge (merge joins the \
                 folders of `--shard K/N` runs)"
            )));
        }
        match m.shard {
            Some([k, n]) if Some(n) == first.shard.map(|s| s[1]) => shards.push((
                k,
                Shard {
                    dir: d.clone(),
                    first: m.first_sample,
                    end: m.end_sample,
                },
            )),
            _ => {
                return Err(McError::Merge(format!(
                    "{here}: not a shard of the same split"
                )));
            }
        }
    }
    let n = first.shard.expect("checked")[1];
    shards.sort_by_key(|s| s.0);
    let seen: Vec<u64> = shards.iter().map(|s| s.0).collect();
    if seen != (0..n).collect::<Vec<_>>() {
        return Err(McError::Merge(format!(
            "shards {seen:?} given; need each of 0 to {} exactly once",
            n - 1
        )));
    }
    Ok((first, shards.into_iter().map(|s| s.1).collect()))
}

/// Reads the shards in `dirs` — their manifests and their runs file `runs_file` — and checks
/// that they are the shards of one split of one study, each complete, each once; returns the
/// first manifest and every run, sorted by sample and controller (in memory: a sensitivity
/// analysis's estimators need every run at once).
pub(crate) fn read_shards(
    dirs: &[PathBuf],
    runs_file: &str,
) -> Result<(Provenance, pouch_parquet::prelude::DataFrame), McError> {
    let (first, shards) = check_shards(dirs)?;
    let controllers = first.controllers.len() as u64;
    let mut merged: Option<pouch_parquet::prelude::DataFrame> = None;
    for shard in &shards {
        let path = shard.dir.join(runs_file);
        let df = tables::read_parquet(&path)
            .map_err(|e| McError::Merge(format!("{}: {e}", path.display())))?;
        check_runs_match(&df, shard.first, shard.end, controllers)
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
    Ok((first, runs))
}

/// Checks, a slice at a time, that a shard's runs file holds exactly the runs its manifest
/// describes, in the order `pouch-mc run` writes them: samples `first..end`, each with
/// controller positions 1 to `controllers` in turn (a runs file copied from another shard,
/// cut short or reordered is refused).
fn check_runs_in_order(path: &Path, first: u64, end: u64, controllers: u64) -> Result<(), McError> {
    let wanted = (end - first) * controllers;
    let mut row = 0u64;
    let columns = ["sample".to_string(), "controller_position".to_string()];
    let files = RunsFiles::new(vec![path.to_path_buf()], controllers as usize);
    files
        .for_each_slice(Some(&columns), &mut |_, df| {
            let rows = tables::figure_rows_keys(&df)?;
            for (s, p) in rows {
                let (want_s, want_p) = (first + row / controllers, row % controllers + 1);
                if row >= wanted || (s, p) != (want_s, want_p) {
                    return Err(format!(
                        "row {row} is sample {s}, controller position {p}, where its manifest \
                         (samples {first}..{end} for {controllers} controllers, in order) \
                         puts {}",
                        if row >= wanted {
                            "no more rows".to_string()
                        } else {
                            format!("sample {want_s}, position {want_p}")
                        }
                    ));
                }
                row += 1;
            }
            Ok(())
        })
        .map_err(|e| McError::Merge(format!("{}: {e}", path.display())))?;
    if row != wanted {
        return Err(McError::Merge(format!(
            "{}: holds {row} runs, but its manifest says samples {first}..{end} for \
             {controllers} controllers ({wanted} runs)",
            path.display()
        )));
    }
    Ok(())
}

/// Merges shard folders `dirs` into `out`; `note` hears what was found in `out` (a stale
/// lock, leftovers). The shards' runs are read a slice at a time: memory does not grow with
/// the sample count (nor with the number of shards, beyond a path and range each).
pub fn merge(
    dirs: &[PathBuf],
    out: &Path,
    force: bool,
    note: fn(&str),
) -> Result<StudyResult, McError> {
    let started = std::time::Instant::now();
    let (first, shards) = check_shards(dirs)?;
    let nc = first.controllers.len();
    for shard in &shards {
        check_runs_in_order(
            &shard.dir.join("runs.parquet"),
            shard.first,
            shard.end,
            nc as u64,
        )?;
    }
    let mut folder = ResultFolder::open(out, force)?;
    folder.notes.iter().for_each(|n| note(n));
    let study = Study::from_str(&first.study_text, &first.origin.study)?;
    let runs = RunsFiles::new(
        shards.iter().map(|s| s.dir.join("runs.parquet")).collect(),
        nc,
    );
    let (stats, _) =
        crate::study::streaming_stats::statistics(&runs, nc).map_err(McError::Merge)?;
    let provenance = Provenance {
        shard: None,
        first_sample: 0,
        end_sample: first.samples,
        samples_done: first.samples,
        complete: true,
        ..first.clone()
    };
    let target = out.join("runs.parquet");
    let mut set = folder.staging();
    let tmp = set.path("runs.parquet")?;
    write_runs(&runs, &tmp, &provenance, &study, &first.parameters).map_err(|e| match e {
        WriteRowsError::Read(e) => McError::Merge(e),
        WriteRowsError::Write(e) => polars_err(&target)(e),
    })?;
    set.sync("runs.parquet")?;
    let mut result = finish(study, &mut folder, provenance, stats, set, started)?;
    result.merged_shards = dirs.len();
    Ok(result)
}
