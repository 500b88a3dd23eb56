//! Runs files read and written a slice at a time, so that memory is bounded by a slice and
//! not by the sample count.
//!
//! [`RunsFiles`] reads one or more Parquet files of runs (a checkpoint's chunks, a finished
//! `runs.parquet`, the shards of a merge) in order, [`SLICE_SAMPLES`] samples of rows at a
//! time (each file's footer is read once), and is the [`FigureSource`] of the streaming
//! statistics. [`write_row_groups`] copies such files into one `runs.parquet` in row groups of
//! [`crate::study::runner::CHUNK`] samples counted from the first row, whatever the slices or chunks
//! were: a resumed run's file, or merged shards', is byte for byte the uninterrupted run's.

use std::fs::File;
use std::path::{Path, PathBuf};

use pouch_parquet::prelude::{DataFrame, ParquetReader, PolarsError, SerReader};

use crate::output::tables::{self, RunsWriter};
use crate::study::streaming_stats::{FigureRows, FigureSource};

/// Samples per slice read: a row group of `runs.parquet` (a checkpoint chunk, smaller, is read
/// whole).
pub const SLICE_SAMPLES: usize = crate::study::runner::RUNS_GROUP as usize;

/// Parquet files of runs, read in order, a slice of rows at a time.
#[derive(Debug, Clone)]
pub struct RunsFiles {
    files: Vec<PathBuf>,
    rows: usize,
}

impl RunsFiles {
    /// `files`, in order, of runs of `controllers` controllers.
    pub fn new(files: Vec<PathBuf>, controllers: usize) -> Self {
        RunsFiles {
            files,
            rows: SLICE_SAMPLES * controllers.max(1),
        }
    }

    /// The files.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Calls `visit(file, slice)` with consecutive slices of each file in turn, only `columns`
    /// of them (every column without).
    pub fn for_each_slice(
        &self,
        columns: Option<&[String]>,
        visit: &mut dyn FnMut(&Path, DataFrame) -> Result<(), String>,
    ) -> Result<(), String> {
        for path in &self.files {
            let at = |e: PolarsError| format!("{}: {e}", path.display());
            let open = || File::open(path).map_err(|e| format!("{}: {e}", path.display()));
            let mut reader = ParquetReader::new(open()?);
            let metadata = reader.get_metadata().map_err(at)?.clone();
            let rows = metadata.num_rows;
            let mut start = 0;
            while start < rows {
                let mut reader = ParquetReader::new(open()?);
                reader.set_metadata(metadata.clone());
                let slice = reader
                    .with_columns(columns.map(<[String]>::to_vec))
                    .with_slice(Some((start, self.rows)))
                    .finish()
                    .map_err(at)?;
                if slice.height() == 0 {
                    break;
                }
                start += slice.height();
                visit(path, slice)?;
            }
        }
        Ok(())
    }
}

impl FigureSource for RunsFiles {
    fn for_each(
        &self,
        visit: &mut dyn FnMut(&FigureRows) -> Result<(), String>,
    ) -> Result<(), String> {
        let columns = tables::figure_columns();
        self.for_each_slice(Some(&columns), &mut |path, df| {
            let rows = tables::figure_rows(&df).map_err(|e| format!("{}: {e}", path.display()))?;
            visit(&rows).map_err(|e| format!("{}: {e}", path.display()))
        })
    }
}

/// Writes the runs of `source` to `path` in row groups of `rows_per_group` rows (the last one
/// shorter), with `provenance`; `empty` is written when there is no row. At most two slices
/// are held.
pub fn write_row_groups(
    source: &RunsFiles,
    path: &Path,
    provenance: &str,
    rows_per_group: usize,
    empty: &DataFrame,
) -> Result<(), WriteRowsError> {
    let mut writer = RunsWriter::new(path, provenance);
    let mut pending: Option<DataFrame> = None;
    let mut failure: Option<PolarsError> = None;
    source
        .for_each_slice(None, &mut |_, df| {
            let step = || -> Result<(), PolarsError> {
                let mut all = match pending.take() {
                    None => df,
                    Some(p) => p.vstack(&df)?,
                };
                while all.height() >= rows_per_group {
                    let mut batch = all.slice(0, rows_per_group);
                    batch.rechunk_mut();
                    writer.write(&batch)?;
                    all = all.slice(rows_per_group as i64, all.height() - rows_per_group);
                }
                pending = Some(all);
                Ok(())
            };
            step().map_err(|e| {
                let text = e.to_string();
                failure = Some(e);
                text
            })
        })
        .map_err(|read| match failure.take() {
            Some(e) => WriteRowsError::Write(e),
            None => WriteRowsError::Read(read),
        })?;
    if let Some(mut last) = pending.filter(|p| p.height() > 0) {
        last.rechunk_mut();
        writer.write(&last).map_err(WriteRowsError::Write)?;
    }
    writer.finish(empty).map_err(WriteRowsError::Write)
}

/// Why [`write_row_groups`] failed.
#[derive(Debug)]
pub enum WriteRowsError {
    /// A source file could not be read (its path is in the message).
    Read(String),
    /// The target could not be written.
    Write(PolarsError),
}

#[cfg(test)]
mod tests {
    use super::*;
    use pouch_parquet::prelude::Column;

    /// Rows `from..to` of a runs-like table (one controller).
    fn rows(from: u64, to: u64) -> DataFrame {
        DataFrame::new_infer_height(vec![
            Column::new("sample".into(), (from..to).collect::<Vec<_>>()),
            Column::new(
                "controller_position".into(),
                (from..to).map(|_| 1u32).collect::<Vec<_>>(),
            ),
            Column::new(
                "x".into(),
                (from..to).map(|i| i as f64 * 0.5).collect::<Vec<_>>(),
            ),
        ])
        .unwrap()
    }

    /// Writes `cuts` (consecutive row ranges) as files in `dir`, then copies them into one file
    /// in groups of `group` rows; returns its path.
    fn regrouped(dir: &Path, name: &str, cuts: &[(u64, u64)], group: usize) -> PathBuf {
        let mut files = Vec::new();
        for (k, &(a, b)) in cuts.iter().enumerate() {
            let path = dir.join(format!("{name}-{k}.parquet"));
            tables::write_parquet(&path, &mut rows(a, b), "{}").unwrap();
            files.push(path);
        }
        let out = dir.join(format!("{name}.parquet"));
        let source = RunsFiles::new(files, 1);
        write_row_groups(&source, &out, "{}", group, &rows(0, 0)).unwrap();
        out
    }

    #[test]
    fn row_groups_count_from_the_first_row_whatever_the_files() {
        let dir = std::env::temp_dir().join(format!("pouch-runs-stream-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let a = regrouped(&dir, "a", &[(0, 3), (3, 6), (6, 9), (9, 10)], 4);
        let b = regrouped(&dir, "b", &[(0, 7), (7, 10)], 4);
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let mut reader = ParquetReader::new(File::open(&a).unwrap());
        let groups: Vec<usize> = reader
            .get_metadata()
            .unwrap()
            .row_groups
            .iter()
            .map(|g| g.num_rows())
            .collect();
        assert_eq!(groups, [4, 4, 2]);
        let back = tables::read_parquet(&a).unwrap();
        assert!(back.equals_missing(&rows(0, 10)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
