//! Durable checkpoints of a study run, for `--resume`.
//!
//! While a study runs, every finished chunk of samples ([`crate::study::runner::CHUNK`], or the
//! finished prefix of one when the run is stopped) is written as a Parquet file of its runs in
//! the folder's `.checkpoint/` — whole, fsynced, renamed into place — and only then listed in
//! the checkpoint's state file (`state.json`, replaced the same way), which also records the
//! run's identity ([`RunIdentity`]: study file and its SHA-256, seed, sample count, shard). A
//! chunk is part of the checkpoint exactly when the state lists it; a file it does not list is
//! a chunk a killed run was writing, and is removed. `--resume` continues from the end of the
//! last listed chunk: sample `i` depends only on the seed and `i` (and the sample count), so
//! the resumed result is the uninterrupted one, bit for bit. The checkpoint is removed once the
//! results are committed complete.

use std::path::{Path, PathBuf};

use pouch_parquet::prelude::DataFrame;
use serde::{Deserialize, Serialize};

use pouch_sim::output::staging::{Staging, write_file};

use crate::McError;
use crate::output::tables;
use crate::study::run::polars_err;

/// The checkpoint's folder inside an output folder.
pub const CHECKPOINT_DIR: &str = ".checkpoint";
const STATE: &str = "state.json";

/// What a run is: a resume must be the same run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunIdentity {
    /// The study file as given.
    pub study: String,
    /// SHA-256 of its content.
    pub study_sha256: String,
    /// Master seed.
    pub seed: u64,
    /// Samples of the whole study.
    pub samples: u64,
    /// `[k, n]` of a shard.
    pub shard: Option<[u64; 2]>,
    /// `pouch-mc` version.
    pub version: String,
}

impl RunIdentity {
    /// What differs between the run that made a checkpoint (`self`) and `now`, one phrase per
    /// difference (empty when they are the same run).
    pub fn differences(&self, now: &RunIdentity) -> Vec<String> {
        let mut d = Vec::new();
        if self.study_sha256 != now.study_sha256 {
            d.push(format!(
                "the study file: {} now has other content than {} had (SHA-256 {}…, not {}…)",
                now.study,
                self.study,
                &now.study_sha256[..12],
                &self.study_sha256[..12]
            ));
        }
        if self.seed != now.seed {
            d.push(format!("the seed: {} now, {} then", now.seed, self.seed));
        }
        if self.samples != now.samples {
            d.push(format!(
                "the sample count: {} now, {} then",
                now.samples, self.samples
            ));
        }
        if self.shard != now.shard {
            let s = |s: Option<[u64; 2]>| s.map_or("none".into(), |[k, n]| format!("{k}/{n}"));
            d.push(format!(
                "the shard: {} now, {} then",
                s(now.shard),
                s(self.shard)
            ));
        }
        if self.version != now.version {
            d.push(format!(
                "the pouch-mc version: {} now, {} then",
                now.version, self.version
            ));
        }
        d
    }
}

/// One finished chunk of samples `[first, end)`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Chunk {
    first: u64,
    end: u64,
    file: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct State {
    identity: RunIdentity,
    first_sample: u64,
    chunks: Vec<Chunk>,
}

/// The checkpoint of one run.
#[derive(Debug)]
pub struct Checkpoint {
    dir: PathBuf,
    state: State,
}

impl Checkpoint {
    /// Whether `out` holds a checkpoint.
    pub fn exists(out: &Path) -> bool {
        out.join(CHECKPOINT_DIR).exists()
    }

    /// Removes the checkpoint in `out`, if any.
    pub fn discard(out: &Path) -> Result<(), McError> {
        let dir = out.join(CHECKPOINT_DIR);
        match std::fs::remove_dir_all(&dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(McError::Write {
                path: dir.display().to_string(),
                source: e,
            }),
            _ => Ok(()),
        }
    }

    /// A new, empty checkpoint in `out` for samples from `first_sample` (one left there is
    /// removed).
    pub fn start(out: &Path, identity: RunIdentity, first_sample: u64) -> Result<Self, McError> {
        Self::discard(out)?;
        let dir = out.join(CHECKPOINT_DIR);
        std::fs::create_dir(&dir).map_err(|source| McError::Write {
            path: dir.display().to_string(),
            source,
        })?;
        let cp = Checkpoint {
            dir,
            state: State {
                identity,
                first_sample,
                chunks: Vec::new(),
            },
        };
        cp.save()?;
        Ok(cp)
    }

    /// The checkpoint in `out`, with the chunk files it does not list removed.
    pub fn open(out: &Path) -> Result<Self, McError> {
        let dir = out.join(CHECKPOINT_DIR);
        let path = dir.join(STATE);
        let bad = |why: String| {
            McError::Usage(format!(
                "{}: {why}; the checkpoint cannot be used (--force starts the run over)",
                path.display()
            ))
        };
        let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
        let state: State = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let listed: Vec<&str> = state.chunks.iter().map(|c| c.file.as_str()).collect();
        for e in std::fs::read_dir(&dir)
            .map_err(|e| bad(e.to_string()))?
            .flatten()
        {
            let name = e.file_name().to_string_lossy().into_owned();
            if name != STATE && !listed.contains(&name.as_str()) {
                let _ = std::fs::remove_file(e.path());
            }
        }
        for c in &state.chunks {
            if !dir.join(&c.file).is_file() {
                return Err(bad(format!("lists {}, which is missing", c.file)));
            }
        }
        Ok(Checkpoint { dir, state })
    }

    /// The identity of the run that made it.
    pub fn identity(&self) -> &RunIdentity {
        &self.state.identity
    }

    /// One past the last sample it holds.
    pub fn done_until(&self) -> u64 {
        self.state
            .chunks
            .last()
            .map_or(self.state.first_sample, |c| c.end)
    }

    /// Checks, from each listed chunk's Parquet footer alone, that it holds its samples' runs
    /// (one per controller of `controllers`): a resume finds a damaged chunk before it runs the
    /// rest, not when it reads the chunks back at the end.
    pub fn verify(&self, controllers: usize) -> Result<(), McError> {
        for c in &self.state.chunks {
            let path = self.dir.join(&c.file);
            let rows = std::fs::File::open(&path)
                .map_err(pouch_parquet::prelude::PolarsError::from)
                .and_then(|f| {
                    use pouch_parquet::prelude::SerReader as _;
                    pouch_parquet::prelude::ParquetReader::new(f).num_rows()
                })
                .map_err(|e| {
                    McError::Usage(format!(
                        "{}: a checkpoint chunk that cannot be read ({e}); --force starts the \
                         run over",
                        path.display()
                    ))
                })?;
            let wanted = (c.end - c.first) as usize * controllers;
            if rows != wanted {
                return Err(McError::Usage(format!(
                    "{}: holds {rows} runs where samples {}..{} of {controllers} controllers \
                     are {wanted}; --force starts the run over",
                    path.display(),
                    c.first,
                    c.end
                )));
            }
        }
        Ok(())
    }

    /// The chunk files, in sample order.
    pub fn chunk_files(&self) -> Vec<PathBuf> {
        self.state
            .chunks
            .iter()
            .map(|c| self.dir.join(&c.file))
            .collect()
    }

    /// Adds the runs of samples `[first, end)` (the next chunk): written whole, fsynced and
    /// renamed, then listed.
    pub fn append(
        &mut self,
        first: u64,
        end: u64,
        runs: &mut DataFrame,
        provenance: &str,
    ) -> Result<(), McError> {
        debug_assert_eq!(first, self.done_until());
        let file = format!("runs-{first:012}-{end:012}.parquet");
        let target = self.dir.join(&file);
        let mut set = Staging::new(&self.dir);
        let tmp = set.path(&file)?;
        tables::write_parquet(&tmp, runs, provenance).map_err(polars_err(&target))?;
        set.sync(&file)?;
        set.commit()?;
        self.state.chunks.push(Chunk { first, end, file });
        self.save()
    }

    fn save(&self) -> Result<(), McError> {
        let text = serde_json::to_string_pretty(&self.state).expect("serializes");
        Ok(write_file(&self.dir.join(STATE), true, |w| {
            w.write_all(text.as_bytes())
        })?)
    }
}

/// Reads a checkpoint chunk.
pub fn read_chunk(path: &Path) -> Result<DataFrame, McError> {
    tables::read_parquet(path).map_err(|e| {
        McError::Usage(format!(
            "{}: a checkpoint chunk that cannot be read ({e}); --force starts the run over",
            path.display()
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn identity() -> RunIdentity {
        RunIdentity {
            study: "s.toml".into(),
            study_sha256: "a".repeat(64),
            seed: 1,
            samples: 10,
            shard: None,
            version: "0.1.0".into(),
        }
    }

    #[test]
    fn every_difference_of_a_resumed_run_is_named() {
        let a = identity();
        assert!(a.differences(&a).is_empty());
        let b = RunIdentity {
            study_sha256: "b".repeat(64),
            seed: 2,
            samples: 20,
            shard: Some([0, 2]),
            ..identity()
        };
        let d = a.differences(&b).join("; ");
        for what in [
            "study file",
            "seed: 2 now, 1 then",
            "sample count: 20 now, 10 then",
        ] {
            assert!(d.contains(what), "{what}: {d}");
        }
        assert!(d.contains("shard: 0/2 now, none then"), "{d}");
    }

    #[test]
    fn only_listed_chunks_count() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        let mut cp = Checkpoint::start(out, identity(), 0).unwrap();
        let mut df = DataFrame::new_infer_height(vec![pouch_parquet::prelude::Column::new(
            "sample".into(),
            vec![0i64, 1],
        )])
        .unwrap();
        cp.append(0, 2, &mut df, "{}").unwrap();
        // A chunk written but not yet listed when the run was killed.
        std::fs::write(out.join(CHECKPOINT_DIR).join("runs-x.parquet"), "half").unwrap();
        let cp = Checkpoint::open(out).unwrap();
        assert_eq!(cp.done_until(), 2);
        assert_eq!(cp.identity(), &identity());
        assert_eq!(read_chunk(&cp.chunk_files()[0]).unwrap(), df);
        assert!(!out.join(CHECKPOINT_DIR).join("runs-x.parquet").exists());
        cp.verify(1).unwrap();
        let err = cp.verify(2).unwrap_err().to_string();
        assert!(err.contains("holds 2 runs where samples 0..2"), "{err}");
        std::fs::write(&cp.chunk_files()[0], "damaged").unwrap();
        let err = cp.verify(1).unwrap_err().to_string();
        assert!(err.contains("cannot be read"), "{err}");
        Checkpoint::discard(out).unwrap();
        assert!(!Checkpoint::exists(out));
    }
}
