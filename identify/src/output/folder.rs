//! The folders `pouch-id` writes (`fit --report DIR`, `grid --out DIR`): one writer at a time,
//! every file of a set staged and moved into place together, nothing left by a failure.
//!
//! The same rules as `pouch-mc`'s ([`pouch_sim::output::folder_lock`], [`pouch_sim::output::staging`]): the
//! folder is locked for the write (a second writer is refused and told who holds it; the lock
//! of a dead one is taken over), temporary files of a writer that was killed are removed when
//! the folder is opened, the files are written under temporary names and renamed into place
//! only when all of them are complete, and a folder this write created is removed again when
//! the write fails.

use std::path::{Path, PathBuf};

use pouch_sim::output::folder_lock::{FolderLock, LockError};
use pouch_sim::output::staging::{Staging, WriteFailure, is_leftover};

use crate::command::cli::IdError;

impl From<WriteFailure> for IdError {
    fn from(e: WriteFailure) -> Self {
        IdError::write_io(&e.path, &e.source)
    }
}

impl From<LockError> for IdError {
    fn from(e: LockError) -> Self {
        match e {
            LockError::Held { .. } => IdError::Usage(e.to_string()),
            LockError::Io { path, source } => IdError::write_io(&path, &source),
        }
    }
}

/// A locked output folder.
pub struct OutFolder {
    dir: PathBuf,
    lock: Option<FolderLock>,
    created: bool,
    committed: bool,
}

impl OutFolder {
    /// Creates (if need be) and locks `dir`, and removes a dead writer's temporary files.
    pub fn open(dir: &Path) -> Result<OutFolder, IdError> {
        if dir.exists() && !dir.is_dir() {
            return Err(IdError::Usage(format!(
                "{}: exists and is not a folder",
                dir.display()
            )));
        }
        let created = !dir.exists();
        std::fs::create_dir_all(dir).map_err(|e| IdError::write_io(dir, &e))?;
        let mut folder = OutFolder {
            dir: dir.to_path_buf(),
            lock: None,
            created,
            committed: false,
        };
        let lock = FolderLock::acquire(dir)?;
        if let Some(holder) = &lock.taken_over_from {
            eprintln!(
                "pouch-id: {}: took over the lock of a run that is no longer running ({holder})",
                dir.display()
            );
        }
        folder.lock = Some(lock);
        for e in std::fs::read_dir(dir)
            .map_err(|e| IdError::write_io(dir, &e))?
            .flatten()
        {
            if is_leftover(&e.file_name().to_string_lossy()) {
                std::fs::remove_file(e.path()).map_err(|err| IdError::write_io(&e.path(), &err))?;
            }
        }
        Ok(folder)
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// A new staging set in the folder.
    pub fn staging(&self) -> Staging {
        Staging::new(&self.dir)
    }

    /// Moves the set into place.
    pub fn commit(mut self, set: Staging) -> Result<(), IdError> {
        set.commit()?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for OutFolder {
    fn drop(&mut self) {
        // Unlocked first (the lock file goes), then the folder this write made, if empty.
        self.lock = None;
        if self.created && !self.committed {
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_no_folder_it_made_and_no_file() {
        let base = tempfile::tempdir().unwrap();
        let dir = base.path().join("report");
        {
            let f = OutFolder::open(&dir).unwrap();
            let mut set = f.staging();
            set.write("a.parquet", |w| w.write_all(b"a")).unwrap();
            assert!(
                set.write("b.png", |_| Err(std::io::Error::from(
                    std::io::ErrorKind::StorageFull
                )))
                .is_err()
            );
        }
        assert!(!dir.exists(), "the folder it made is gone");
        // An existing folder stays, with the user's files and without leftovers.
        std::fs::create_dir(&dir).unwrap();
        std::fs::write(dir.join("mine.txt"), "x").unwrap();
        std::fs::write(dir.join(".residuals.parquet.partial"), "half").unwrap();
        let f = OutFolder::open(&dir).unwrap();
        assert!(OutFolder::open(&dir).is_err(), "one writer at a time");
        let mut set = f.staging();
        set.write("a.parquet", |w| w.write_all(b"a")).unwrap();
        f.commit(set).unwrap();
        let mut names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, vec!["a.parquet", "mine.txt"]);
    }
}
