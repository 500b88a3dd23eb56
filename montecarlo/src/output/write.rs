//! Output files that are never half written and never silently replaced.
//!
//! The content goes to a temporary file beside the target ([`pouch_sim::output::staging`]), which is
//! moved onto the target only when complete; an existing target is refused unless `force` is
//! set. Result folders (several files and a manifest) go through [`crate::output::folder`].

use std::io::Write;
use std::path::{Path, PathBuf};

use pouch_sim::output::staging::WriteFailure;

use crate::McError;

impl From<WriteFailure> for McError {
    fn from(e: WriteFailure) -> Self {
        McError::Write {
            path: e.path.display().to_string(),
            source: e.source,
        }
    }
}

/// Refuses an existing `path` unless `force`, and a path that cannot be a file: a folder, or
/// one whose folder does not exist (user errors, before any work).
pub fn check_writable(path: &Path, force: bool) -> Result<(), McError> {
    if let Some(problem) = pouch_sim::output::files::destination_problem(path) {
        return Err(McError::Usage(problem));
    }
    if path.exists() && !force {
        return Err(McError::OutputExists {
            path: path.display().to_string(),
        });
    }
    Ok(())
}

/// Writes `path` atomically with `fill`; nothing is left behind on failure, and a file that
/// appears meanwhile is not replaced without `force`.
pub fn write_atomically(
    path: &Path,
    force: bool,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), McError> {
    check_writable(path, force)?;
    pouch_sim::output::staging::write_file(path, force, fill).map_err(|e| {
        if e.source.kind() == std::io::ErrorKind::AlreadyExists && !force {
            McError::OutputExists {
                path: path.display().to_string(),
            }
        } else {
            e.into()
        }
    })
}

/// The files of one result set, written under temporary names in the output folder and moved
/// into place together ([`crate::output::folder::ResultFolder::commit`]): a failure while any of them
/// is written leaves none of the set behind, and earlier results stay as they were.
pub struct Staging(pub(crate) pouch_sim::output::staging::Staging);

impl Staging {
    /// A set to be written into folder `out`.
    pub fn new(out: &Path) -> Self {
        Self(pouch_sim::output::staging::Staging::new(out))
    }

    /// The temporary path to write target `file` (a name in the folder) to; the extension is
    /// kept, for writers that choose their format by it.
    pub fn path(&mut self, file: &str) -> Result<PathBuf, McError> {
        Ok(self.0.path(file)?)
    }

    /// Writes target `file` with `fill` into the set.
    pub fn write(
        &mut self,
        file: &str,
        fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), McError> {
        Ok(self.0.write(file, fill)?)
    }

    /// Fsyncs a file written through [`Staging::path`].
    pub fn sync(&self, file: &str) -> Result<(), McError> {
        Ok(self.0.sync(file)?)
    }

    /// The names of the staged files, in order.
    pub fn names(&self) -> Vec<String> {
        self.0.staged().map(|(f, _)| f.to_string()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    #[test]
    fn refuses_to_overwrite_and_leaves_nothing_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let target = dir.join("a.csv");
        write_atomically(&target, false, |w| w.write_all(b"one\n")).unwrap();
        let err = write_atomically(&target, false, |w| w.write_all(b"two\n")).unwrap_err();
        assert!(matches!(err, McError::OutputExists { .. }));
        assert_eq!(fs::read_to_string(&target).unwrap(), "one\n");
        let failing = write_atomically(&target, true, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::from(std::io::ErrorKind::StorageFull))
        });
        let err = failing.unwrap_err();
        assert_eq!(err.exit_code(), 1);
        assert!(err.to_string().contains("a.csv"), "{err}");
        assert_eq!(fs::read_to_string(&target).unwrap(), "one\n", "old kept");
        assert_eq!(fs::read_dir(dir).unwrap().count(), 1, "no partial file");
        write_atomically(&target, true, |w| w.write_all(b"three\n")).unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "three\n");
    }
}
