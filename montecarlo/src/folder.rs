//! An output folder of results: one writer at a time, a manifest as the commit point, and no
//! leftovers of earlier or interrupted runs.
//!
//! - **One writer.** [`ResultFolder::open`] holds the folder's lock
//!   ([`pouch_sim::folder_lock`]) until the value is dropped: a second run into the same
//!   folder is refused (exit 2) and told which process holds it; the lock of a process that
//!   died is taken over, with a note.
//! - **The manifest is the commit point.** Results are staged under temporary names and moved
//!   into place by [`ResultFolder::commit`], `manifest.json` last; the manifest lists every file
//!   of the set with its size and SHA-256 ([`Committed`]). Results without a complete manifest
//!   are never taken for complete ([`read_manifest`]). Before the first rename a journal
//!   (`.commit.json`) names the files the commit puts in place and the earlier ones it removes;
//!   a run killed during the renames leaves that journal, and the next writer rolls the half
//!   commit back (the checkpoint of a study is kept, so `--resume` writes it again).
//! - **No leftovers.** Temporary files of a dead writer ([`pouch_sim::staging::is_leftover`])
//!   are removed when the folder is opened; `--force` removes, at the commit, what this program
//!   wrote there before (the files its manifest lists, or for a folder without one the names
//!   `pouch-mc` writes: study tables, map tables, RMSE plots, heatmaps), and nothing else.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use pouch_sim::folder_lock::{FolderLock, LockError};
use pouch_sim::staging::{is_leftover, sync_folder, write_file};

use crate::McError;
use crate::output::Staging;

/// The manifest's file name.
pub const MANIFEST: &str = "manifest.json";
/// The journal of a commit in progress.
const JOURNAL: &str = ".commit.json";

/// One file of a committed result set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileEntry {
    /// Its name in the folder.
    pub name: String,
    /// Its size, bytes.
    pub bytes: u64,
    /// SHA-256 of its content.
    pub sha256: String,
}

/// What a manifest says beside the provenance: the files it commits.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Committed<P> {
    /// The run's provenance.
    #[serde(flatten)]
    pub provenance: P,
    /// Every result file of the set (the manifest aside).
    pub files: Vec<FileEntry>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Journal {
    manifest_sha256: String,
    put: Vec<String>,
    remove: Vec<String>,
}

/// Whether `name` is a result file `pouch-mc` writes into a folder (of a study or a map).
pub fn is_result_name(name: &str) -> bool {
    crate::study_run::OUTPUTS.contains(&name)
        || crate::gain_map::MAP_OUTPUTS.contains(&name)
        || crate::plots::is_rmse_plot(name)
        || crate::heatmap::is_heatmap(name)
        || crate::sensitivity::run::FILES.contains(&name)
        || crate::sensitivity::chart::is_chart(name)
        || crate::tune::output::TUNE_OUTPUTS.contains(&name)
        || crate::tune::output::is_tune_plot(name)
}

/// A locked output folder.
#[derive(Debug)]
pub struct ResultFolder {
    out: PathBuf,
    lock: Option<FolderLock>,
    /// Whether this run made the folder (removed again if it ends empty).
    created: bool,
    /// The files of earlier results (removed at the commit unless replaced).
    earlier: Vec<String>,
    /// What was found and done on opening (a stale lock taken over, leftovers removed).
    pub notes: Vec<String>,
}

impl ResultFolder {
    /// Creates and locks `out`, removes a dead run's leftovers, and refuses earlier results
    /// unless `replace` (`--force`, or `--resume`, which checks them itself).
    pub fn open(out: &Path, replace: bool) -> Result<ResultFolder, McError> {
        if out.exists() && !out.is_dir() {
            return Err(McError::Usage(format!(
                "--out {}: exists and is not a folder",
                out.display()
            )));
        }
        let created = !out.exists();
        std::fs::create_dir_all(out).map_err(|source| McError::Write {
            path: out.display().to_string(),
            source,
        })?;
        let lock = FolderLock::acquire(out).inspect_err(|_| {
            if created {
                let _ = std::fs::remove_dir(out);
            }
        })?;
        let mut notes = Vec::new();
        if let Some(holder) = &lock.taken_over_from {
            notes.push(format!(
                "{}: took over the lock of a run that is no longer running ({holder})",
                out.display()
            ));
        }
        if let Some(note) = roll_back(out)? {
            notes.push(note);
        }
        let names = names_in(out)?;
        let leftovers: Vec<&String> = names.iter().filter(|n| is_leftover(n)).collect();
        for n in &leftovers {
            remove(&out.join(n))?;
        }
        if !leftovers.is_empty() {
            notes.push(format!(
                "{}: removed {} temporary file(s) of an interrupted run",
                out.display(),
                leftovers.len()
            ));
        }
        let earlier = earlier_results(out, &names);
        if !replace && let Some(f) = earlier.first() {
            return Err(McError::OutputExists {
                path: out.join(f).display().to_string(),
            });
        }
        Ok(ResultFolder {
            out: out.to_path_buf(),
            lock: Some(lock),
            created,
            earlier,
            notes,
        })
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.out
    }

    /// The files of the results it held when it was opened (the manifest first).
    pub fn earlier(&self) -> &[String] {
        &self.earlier
    }

    /// Whether the folder held results when it was opened.
    pub fn had_results(&self) -> bool {
        !self.earlier.is_empty()
    }

    /// A new staging set in this folder.
    pub fn staging(&self) -> Staging {
        Staging::new(&self.out)
    }

    /// Writes the manifest (`provenance` and the list of `set`'s files) last into `set` and
    /// moves the set into place, removing the earlier results it does not replace. On a
    /// failure the half commit is rolled back: no result without its manifest stays.
    pub fn commit<P: Serialize>(&mut self, mut set: Staging, provenance: P) -> Result<(), McError> {
        let files = set
            .0
            .staged()
            .map(|(name, tmp)| entry(name, tmp))
            .collect::<Result<Vec<_>, _>>()?;
        let manifest = serde_json::to_string_pretty(&Committed { provenance, files })
            .expect("serializes")
            + "\n";
        set.write(MANIFEST, |w| w.write_all(manifest.as_bytes()))?;
        set.0.check_targets()?;
        let put = set.names();
        let journal = Journal {
            manifest_sha256: crate::study_run::sha256_hex(manifest.as_bytes()),
            remove: self
                .earlier
                .iter()
                .filter(|f| !put.contains(f))
                .cloned()
                .collect(),
            put,
        };
        let text = serde_json::to_string(&journal).expect("serializes");
        write_file(&self.out.join(JOURNAL), true, |w| {
            w.write_all(text.as_bytes())
        })?;
        let moved = (|| {
            // From here the folder holds no complete result until the new manifest lands.
            remove(&self.out.join(MANIFEST))?;
            for f in &journal.remove {
                remove(&self.out.join(f))?;
            }
            set.0.commit_with(kill_after_renames_for_tests())?;
            Ok::<(), McError>(())
        })();
        if let Err(e) = moved {
            let _ = roll_back(&self.out);
            return Err(e);
        }
        remove(&self.out.join(JOURNAL))?;
        sync_folder(&self.out).map_err(|source| McError::Write {
            path: self.out.display().to_string(),
            source,
        })?;
        self.earlier = journal.put;
        Ok(())
    }
}

/// Fault injection for the tests: with `POUCH_MC_FAULT_KILL_AFTER_RENAMES=k` in the
/// environment, the process sends itself SIGKILL after the k-th rename of a commit (a kill
/// during the final writes, at a point chosen rather than hoped for).
fn kill_after_renames_for_tests() -> impl FnMut(usize) {
    let at: Option<usize> = std::env::var("POUCH_MC_FAULT_KILL_AFTER_RENAMES")
        .ok()
        .and_then(|v| v.parse().ok());
    move |done| {
        if Some(done) == at {
            // SAFETY: kill(2) on this process; no memory is touched.
            unsafe {
                libc::kill(libc::getpid(), libc::SIGKILL);
            }
        }
    }
}

impl Drop for ResultFolder {
    fn drop(&mut self) {
        // Unlocked first (its lock file goes); then a folder this run made and left empty (a
        // run refused or failed before anything was kept) goes too.
        self.lock = None;
        if self.created {
            let _ = std::fs::remove_dir(&self.out);
        }
    }
}

/// The committed manifest of `out`, with its files checked against it: `None` when there is
/// none; an error when it is unreadable or a file it lists is missing or not the one committed.
pub fn read_manifest<P: for<'de> Deserialize<'de>>(out: &Path) -> Result<Option<P>, McError> {
    let path = out.join(MANIFEST);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(McError::Merge(format!(
                "{}: cannot read: {e}",
                path.display()
            )));
        }
    };
    let c: Committed<P> = serde_json::from_str(&text).map_err(|e| {
        McError::Merge(format!(
            "{}: not a complete pouch-mc manifest: {e}",
            path.display()
        ))
    })?;
    for f in &c.files {
        let file = out.join(&f.name);
        let bytes = std::fs::metadata(&file).map(|m| m.len()).ok();
        if bytes != Some(f.bytes) {
            return Err(McError::Merge(format!(
                "{}: is not the file {} committed ({} bytes expected, {})",
                file.display(),
                path.display(),
                f.bytes,
                bytes.map_or("missing".into(), |b| format!("{b} bytes"))
            )));
        }
    }
    Ok(Some(c.provenance))
}

/// The manifest's entry of a staged file: its size and SHA-256, hashed 64 kB at a time (a
/// runs file of millions of samples is never held whole).
fn entry(name: &str, tmp: &Path) -> Result<FileEntry, McError> {
    let (bytes, sha256) = sha256_of_file(tmp).map_err(|source| McError::Write {
        path: name.to_string(),
        source,
    })?;
    Ok(FileEntry {
        name: name.to_string(),
        bytes,
        sha256,
    })
}

/// The size and SHA-256 (hex) of the file at `path`, read in blocks.
pub fn sha256_of_file(path: &Path) -> std::io::Result<(u64, String)> {
    use sha2::Digest as _;
    use std::io::Read as _;
    let mut file = std::fs::File::open(path)?;
    let mut hasher = sha2::Sha256::new();
    let mut block = vec![0u8; 1 << 16];
    let mut bytes = 0u64;
    loop {
        match file.read(&mut block) {
            Ok(0) => break,
            Ok(n) => {
                hasher.update(&block[..n]);
                bytes += n as u64;
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    let hex = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    Ok((bytes, hex))
}

fn names_in(out: &Path) -> Result<Vec<String>, McError> {
    let entries = std::fs::read_dir(out).map_err(|source| McError::Write {
        path: out.display().to_string(),
        source,
    })?;
    let mut names: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    Ok(names)
}

/// The files of earlier results in `out`: those the manifest lists and the manifest, or,
/// without a readable list, every name `pouch-mc` writes that is there.
fn earlier_results(out: &Path, names: &[String]) -> Vec<String> {
    let listed = std::fs::read_to_string(out.join(MANIFEST))
        .ok()
        .and_then(|t| serde_json::from_str::<Committed<serde_json::Value>>(&t).ok());
    let mut earlier: Vec<String> = match listed {
        Some(c) => c
            .files
            .into_iter()
            .map(|f| f.name)
            .filter(|n| names.contains(n))
            .chain(std::iter::once(MANIFEST.to_string()))
            .collect(),
        None => names
            .iter()
            .filter(|n| is_result_name(n))
            .cloned()
            .collect(),
    };
    // A manifest first: the file a refusal names.
    earlier.sort_by_key(|n| (n != MANIFEST, n.clone()));
    earlier
}

/// Rolls back a commit that a killed run left half done (its journal is there): the files it
/// had put in place, and the earlier ones it was removing, go; a commit that had completed
/// (its manifest is in place) only loses its journal.
fn roll_back(out: &Path) -> Result<Option<String>, McError> {
    let path = out.join(JOURNAL);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let done = std::fs::read(out.join(MANIFEST))
        .ok()
        .map(|m| crate::study_run::sha256_hex(&m));
    let note = match serde_json::from_str::<Journal>(&text) {
        Ok(j) if done.as_deref() == Some(j.manifest_sha256.as_str()) => None,
        Ok(j) => {
            for f in j.put.iter().chain(&j.remove) {
                if !out.join(f).is_dir() {
                    remove(&out.join(f))?;
                }
            }
            Some(format!(
                "{}: removed the results of a run killed while it wrote them (they had no \
                 complete manifest)",
                out.display()
            ))
        }
        Err(_) => None,
    };
    remove(&path)?;
    Ok(note)
}

fn remove(path: &Path) -> Result<(), McError> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(McError::Write {
            path: path.display().to_string(),
            source: e,
        }),
        _ => Ok(()),
    }
}

impl From<LockError> for McError {
    fn from(e: LockError) -> Self {
        match e {
            LockError::Held { .. } => McError::Usage(e.to_string()),
            LockError::Io { path, source } => McError::Write {
                path: path.display().to_string(),
                source,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_hashed_in_blocks_has_the_hash_of_its_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        // Over two blocks, not a multiple of one.
        let content: Vec<u8> = (0..150_001u32).map(|i| (i * 7 % 251) as u8).collect();
        std::fs::write(&path, &content).unwrap();
        let (bytes, hex) = sha256_of_file(&path).unwrap();
        assert_eq!(bytes, 150_001);
        assert_eq!(hex, crate::study_run::sha256_hex(&content));
        std::fs::write(&path, b"abc").unwrap();
        assert_eq!(
            sha256_of_file(&path).unwrap().1,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
            "FIPS 180-2's example"
        );
    }
    use std::fs;

    fn names(dir: &Path) -> Vec<String> {
        names_in(dir).unwrap()
    }

    #[derive(Debug, Serialize, Deserialize, PartialEq)]
    struct Prov {
        seed: u64,
    }

    #[test]
    fn a_commit_lists_its_files_and_replaces_only_what_was_ours() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        fs::write(out.join("notes.txt"), "mine").unwrap();
        let mut f = ResultFolder::open(out, false).unwrap();
        let mut set = f.staging();
        set.write("runs.parquet", |w| w.write_all(b"runs")).unwrap();
        set.write("rmse_pid.png", |w| w.write_all(b"png")).unwrap();
        f.commit(set, Prov { seed: 1 }).unwrap();
        drop(f);
        assert_eq!(
            names(out),
            vec!["manifest.json", "notes.txt", "rmse_pid.png", "runs.parquet"]
        );
        assert_eq!(read_manifest::<Prov>(out).unwrap(), Some(Prov { seed: 1 }));
        // Without --force: refused, naming the manifest.
        let err = ResultFolder::open(out, false).unwrap_err();
        assert!(err.to_string().contains("manifest.json"), "{err}");
        // With it, another kind of result: the earlier files go, the user's stay.
        let mut f = ResultFolder::open(out, true).unwrap();
        let mut set = f.staging();
        set.write("gain_map.parquet", |w| w.write_all(b"map"))
            .unwrap();
        f.commit(set, Prov { seed: 2 }).unwrap();
        drop(f);
        assert_eq!(
            names(out),
            vec!["gain_map.parquet", "manifest.json", "notes.txt"]
        );
        // A file changed after the commit is not taken for the committed one.
        fs::write(out.join("gain_map.parquet"), "other content").unwrap();
        assert!(read_manifest::<Prov>(out).is_err());
    }

    #[test]
    fn a_dead_runs_leftovers_and_half_commit_are_cleaned() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        // What `kill -9` during the renames leaves: some results moved, no manifest, the
        // journal, temporaries of this and an earlier version, a stale lock.
        fs::write(out.join("runs.parquet"), "new runs").unwrap();
        fs::write(out.join("summary.parquet"), "old summary").unwrap();
        fs::write(out.join(".staged-AbC123-paired.parquet"), "").unwrap();
        fs::write(out.join(".runs.parquet.partial"), "half").unwrap();
        fs::write(out.join(".pouch.lock"), "pid 4242 on elsewhere").unwrap();
        let journal = Journal {
            manifest_sha256: "0".repeat(64),
            put: vec!["runs.parquet".into(), "manifest.json".into()],
            remove: vec!["summary.parquet".into()],
        };
        fs::write(out.join(JOURNAL), serde_json::to_string(&journal).unwrap()).unwrap();
        let f = ResultFolder::open(out, false).unwrap();
        assert_eq!(f.notes.len(), 3, "{:?}", f.notes);
        assert!(!f.had_results());
        assert_eq!(names(out), vec![".pouch.lock"]);
        // A second writer meanwhile is refused, naming this process.
        let err = ResultFolder::open(out, true).unwrap_err();
        assert_eq!(err.exit_code(), 2);
        assert!(err.to_string().contains(&std::process::id().to_string()));
        drop(f);
        assert!(names(out).is_empty());
    }

    #[test]
    fn a_results_file_that_is_not_ours_is_refused_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join("rmse_nested.png"), "mine").unwrap();
        assert!(matches!(
            ResultFolder::open(dir.path(), false),
            Err(McError::OutputExists { .. })
        ));
        assert_eq!(names(dir.path()), vec!["rmse_nested.png"]);
    }
}
