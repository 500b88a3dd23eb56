//! One writer per output folder.
//!
//! A writer holds an exclusive `flock(2)` on the lock file [`LOCK_FILE`] in the folder for as
//! long as it writes there, and records in it who it is (`pid`, host, command). A second
//! writer finds the lock held and is refused, told who holds it. The kernel releases the lock
//! of a process that dies (even by `kill -9`), so a lock file left by a dead process is
//! recognised as stale — whatever became of its pid — and taken over, with a note that says
//! so. The lock file is removed when the writer is done.

use std::fs;
use std::io::{Read, Seek, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use fs4::FileExt;

/// The lock file's name in an output folder.
pub const LOCK_FILE: &str = ".pouch.lock";

/// Why a folder could not be locked.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    /// Another writer holds it.
    #[error(
        "{}: another run is writing into this folder ({holder}); wait for it, or give another --out",
        folder.display()
    )]
    Held {
        /// The folder.
        folder: PathBuf,
        /// Who holds it, as recorded in the lock file.
        holder: String,
    },
    /// The lock file could not be made.
    #[error("{}: cannot lock: {source}", path.display())]
    Io {
        /// The lock file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// An exclusive hold on an output folder, released (and its lock file removed) on drop.
#[derive(Debug)]
pub struct FolderLock {
    file: fs::File,
    path: PathBuf,
    /// Set when the lock file of a writer that is no longer running was taken over: what it
    /// said about that writer.
    pub taken_over_from: Option<String>,
}

impl FolderLock {
    /// Locks `folder` (which must exist) for this process.
    pub fn acquire(folder: &Path) -> Result<FolderLock, LockError> {
        let path = folder.join(LOCK_FILE);
        let io = |source| LockError::Io {
            path: path.clone(),
            source,
        };
        loop {
            let mut file = fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(&path)
                .map_err(io)?;
            let mut recorded = String::new();
            match FileExt::try_lock(&file) {
                Ok(()) => {}
                Err(fs4::TryLockError::WouldBlock) => {
                    let _ = file.read_to_string(&mut recorded);
                    let holder = recorded.trim();
                    return Err(LockError::Held {
                        folder: folder.to_path_buf(),
                        holder: if holder.is_empty() {
                            "a process that has not yet said who it is".into()
                        } else {
                            holder.to_string()
                        },
                    });
                }
                Err(fs4::TryLockError::Error(e)) => return Err(io(e)),
            }
            // The file may have been removed by its last holder between our open and our lock:
            // then we hold a lock on a file nobody else will see. Start again.
            let same = fs::metadata(&path)
                .ok()
                .zip(file.metadata().ok())
                .is_some_and(|(a, b)| a.ino() == b.ino() && a.dev() == b.dev());
            if !same {
                continue;
            }
            file.read_to_string(&mut recorded).map_err(io)?;
            let recorded = recorded.trim();
            let me = format!(
                "pid {} on {}, {}",
                std::process::id(),
                host_name(),
                std::env::args().collect::<Vec<_>>().join(" ")
            );
            file.set_len(0).map_err(io)?;
            file.rewind().map_err(io)?;
            file.write_all(me.as_bytes()).map_err(io)?;
            file.sync_all().map_err(io)?;
            return Ok(FolderLock {
                file,
                path,
                taken_over_from: (!recorded.is_empty()).then(|| recorded.to_string()),
            });
        }
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Removed while still held, so that no one locks the old file after we let go.
        let _ = fs::remove_file(&self.path);
        let _ = FileExt::unlock(&self.file);
    }
}

/// This machine's name (the holder of a lock on a shared file system may run elsewhere).
fn host_name() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "this host".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_and_told_who_holds_it() {
        let dir = tempfile::tempdir().unwrap();
        let first = FolderLock::acquire(dir.path()).unwrap();
        assert_eq!(first.taken_over_from, None);
        // A second open file description conflicts with the first's flock, in one process too.
        let err = FolderLock::acquire(dir.path()).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("pid {}", std::process::id())),
            "{msg}"
        );
        drop(first);
        assert!(!dir.path().join(LOCK_FILE).exists(), "lock file removed");
        let again = FolderLock::acquire(dir.path()).unwrap();
        assert_eq!(again.taken_over_from, None);
    }

    #[test]
    fn a_lock_file_nobody_holds_is_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        // What a writer killed outright leaves: the file, its record, no flock.
        fs::write(
            dir.path().join(LOCK_FILE),
            "pid 4242 on elsewhere, pouch-mc run",
        )
        .unwrap();
        let lock = FolderLock::acquire(dir.path()).unwrap();
        assert_eq!(
            lock.taken_over_from.as_deref(),
            Some("pid 4242 on elsewhere, pouch-mc run")
        );
        let now = fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert!(
            now.starts_with(&format!("pid {} ", std::process::id())),
            "{now}"
        );
    }
}
