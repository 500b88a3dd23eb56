//! Result files written whole or not at all, as one set.
//!
//! Each file of a set is written to a temporary file beside its target
//! (`tempfile::Builder`, named `.staged-XXXXXX-<file>` so that a writer that picks its format
//! by the extension still sees it), fsynced, and only moved onto its target by
//! [`Staging::commit`], in the order the files were added (a manifest added last lands last:
//! it is the commit point), after which the folder itself is fsynced. A failure at any point
//! before the commit leaves none of the set behind: the temporaries are removed when the
//! staging is dropped. What a process killed outright (`kill -9`, a power cut) leaves is
//! recognised by [`is_leftover`] and removed by the next writer of the folder.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use tempfile::TempPath;

/// The prefix of every temporary file a staging creates.
pub const STAGED_PREFIX: &str = ".staged-";

/// A write that failed, with the file it was for.
#[derive(Debug, thiserror::Error)]
#[error("{}: cannot write: {source}", path.display())]
pub struct WriteFailure {
    /// The target file (not its temporary name).
    pub path: PathBuf,
    /// Why.
    pub source: std::io::Error,
}

impl WriteFailure {
    /// A failure of `source` while writing `path`.
    pub fn new(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self {
            path: path.into(),
            source,
        }
    }
}

/// Whether `name` (a file name in an output folder) is a temporary file of an interrupted
/// writer: a staged file, or the `.…partial…` names of earlier versions.
pub fn is_leftover(name: &str) -> bool {
    name.starts_with(STAGED_PREFIX) || (name.starts_with('.') && name.contains(".partial"))
}

/// Fsyncs a folder, so that the renames into it survive a power cut.
pub fn sync_folder(folder: &Path) -> std::io::Result<()> {
    fs::File::open(folder)?.sync_all()
}

/// The files of one result set, staged under temporary names in one folder.
pub struct Staging {
    folder: PathBuf,
    files: Vec<(TempPath, String)>,
}

impl Staging {
    /// A set to be written into `folder`.
    pub fn new(folder: &Path) -> Self {
        Self {
            folder: folder.to_path_buf(),
            files: Vec::new(),
        }
    }

    /// The folder of the set.
    pub fn folder(&self) -> &Path {
        &self.folder
    }

    /// A new, empty temporary file for target `file` (a name in the folder), for writers that
    /// open a path themselves; the caller writes it whole before [`Staging::commit`].
    pub fn path(&mut self, file: &str) -> Result<PathBuf, WriteFailure> {
        // Readable as any file this process creates (0666 less the umask), not tempfile's 0600:
        // results are shared.
        let tmp = tempfile::Builder::new()
            .permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666))
            .prefix(STAGED_PREFIX)
            .suffix(&format!("-{file}"))
            .tempfile_in(&self.folder)
            .map_err(|e| WriteFailure::new(self.folder.join(file), e))?
            .into_temp_path();
        let path = tmp.to_path_buf();
        self.files.push((tmp, file.to_string()));
        Ok(path)
    }

    /// Writes target `file` with `fill` into the set (buffered, flushed and fsynced).
    pub fn write(
        &mut self,
        file: &str,
        fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), WriteFailure> {
        let tmp = self.path(file)?;
        let result = (|| {
            let mut w = BufWriter::new(fs::OpenOptions::new().write(true).open(&tmp)?);
            fill(&mut w)?;
            w.flush()?;
            w.get_ref().sync_all()
        })();
        result.map_err(|e| WriteFailure::new(self.folder.join(file), e))
    }

    /// Fsyncs a file a writer filled through [`Staging::path`] (writers that do not sync).
    pub fn sync(&self, file: &str) -> Result<(), WriteFailure> {
        let target = self.folder.join(file);
        let (tmp, _) = self
            .files
            .iter()
            .find(|(_, f)| f == file)
            .ok_or_else(|| WriteFailure::new(&target, std::io::Error::other("not staged")))?;
        fs::File::open(tmp)
            .and_then(|f| f.sync_all())
            .map_err(|e| WriteFailure::new(target, e))
    }

    /// The staged files: (target name, temporary path), in the order they were added.
    pub fn staged(&self) -> impl Iterator<Item = (&str, &Path)> {
        self.files.iter().map(|(t, f)| (f.as_str(), t.as_ref()))
    }

    /// Refuses a set with a folder in a target's place (the user's to move: exit 2).
    pub fn check_targets(&self) -> Result<(), WriteFailure> {
        match self
            .files
            .iter()
            .find(|(_, f)| self.folder.join(f).is_dir())
        {
            Some((_, f)) => Err(WriteFailure::new(
                self.folder.join(f),
                std::io::Error::new(
                    std::io::ErrorKind::IsADirectory,
                    "a folder is in the way of this result file",
                ),
            )),
            None => Ok(()),
        }
    }

    /// Moves every file onto its target, in the order they were added, then fsyncs the
    /// folder. A folder in a target's place is refused before the first rename.
    pub fn commit(self) -> Result<(), WriteFailure> {
        self.commit_with(|_| {})
    }

    /// [`Staging::commit`], calling `after` with the count of files moved after each rename
    /// (fault injection: the tests kill a writer in the middle of its renames).
    pub fn commit_with(self, mut after: impl FnMut(usize)) -> Result<(), WriteFailure> {
        self.check_targets()?;
        for (i, (tmp, file)) in self.files.into_iter().enumerate() {
            let target = self.folder.join(&file);
            // A failure drops the rest of the temporaries (removing them).
            tmp.persist(&target)
                .map_err(|e| WriteFailure::new(&target, e.error))?;
            after(i + 1);
        }
        sync_folder(&self.folder).map_err(|e| WriteFailure::new(&self.folder, e))
    }
}

/// Writes one file whole or not at all: an existing `path` is replaced only with `replace`,
/// and never one that appears while this one is written (the final step fails rather than
/// overwrite it).
pub fn write_file(
    path: &Path,
    replace: bool,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), WriteFailure> {
    let folder = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut set = Staging::new(folder);
    set.write(&name, fill)?;
    let (tmp, _) = set.files.pop().expect("staged above");
    let persisted = if replace {
        tmp.persist(path)
    } else {
        tmp.persist_noclobber(path)
    };
    persisted.map_err(|e| WriteFailure::new(path, e.error))?;
    sync_folder(folder).map_err(|e| WriteFailure::new(folder, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_set_lands_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        fs::write(dir.join("a.txt"), "old a").unwrap();
        {
            let mut set = Staging::new(dir);
            set.write("a.txt", |w| w.write_all(b"new a")).unwrap();
            let p = set.path("b.png").unwrap();
            assert!(p.to_string_lossy().ends_with("-b.png"), "extension kept");
            assert!(is_leftover(&p.file_name().unwrap().to_string_lossy()));
            let failed = set.write("c.txt", |_| Err(std::io::Error::other("disk full")));
            assert!(failed.unwrap_err().path.ends_with("c.txt"));
        }
        assert_eq!(names(dir), vec!["a.txt"], "no temporaries left");
        assert_eq!(fs::read_to_string(dir.join("a.txt")).unwrap(), "old a");
        let mut set = Staging::new(dir);
        set.write("a.txt", |w| w.write_all(b"new a")).unwrap();
        set.write("b.txt", |w| w.write_all(b"new b")).unwrap();
        let order: Vec<_> = set.staged().map(|(f, _)| f.to_string()).collect();
        assert_eq!(order, vec!["a.txt", "b.txt"]);
        set.commit().unwrap();
        assert_eq!(fs::read_to_string(dir.join("a.txt")).unwrap(), "new a");
        assert_eq!(names(dir), vec!["a.txt", "b.txt"]);
        // As readable as a file made with File::create (not tempfile's private 0600).
        use std::os::unix::fs::PermissionsExt;
        fs::write(dir.join("plain"), "").unwrap();
        let mode = |f: &str| fs::metadata(dir.join(f)).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode("b.txt"), mode("plain"));
    }

    #[test]
    fn a_folder_in_the_way_stops_the_set_before_any_rename() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        fs::create_dir(dir.join("b.txt")).unwrap();
        let mut set = Staging::new(dir);
        set.write("a.txt", |w| w.write_all(b"a")).unwrap();
        set.write("b.txt", |w| w.write_all(b"b")).unwrap();
        assert!(set.commit().unwrap_err().path.ends_with("b.txt"));
        assert_eq!(names(dir), vec!["b.txt"]);
    }

    #[test]
    fn one_file_never_replaces_without_leave_to() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("a.csv");
        write_file(&target, false, |w| w.write_all(b"one\n")).unwrap();
        let err = write_file(&target, false, |w| w.write_all(b"two\n")).unwrap_err();
        assert_eq!(err.source.kind(), std::io::ErrorKind::AlreadyExists);
        assert_eq!(fs::read_to_string(&target).unwrap(), "one\n");
        let failing = write_file(&target, true, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("No space left on device"))
        });
        assert!(failing.is_err());
        assert_eq!(fs::read_to_string(&target).unwrap(), "one\n");
        write_file(&target, true, |w| w.write_all(b"three\n")).unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "three\n");
        assert_eq!(names(dir.path()), vec!["a.csv"]);
    }

    #[test]
    fn leftovers_of_this_and_earlier_versions_are_recognised() {
        for name in [
            ".staged-Ab12Cd-summary.parquet",
            ".staged-4242-summary.parquet",
            ".runs.parquet.partial",
            ".map_1_pid.png.partial.png",
            ".grid.partial.svg",
        ] {
            assert!(is_leftover(name), "{name}");
        }
        for name in ["runs.parquet", "partial.txt", ".hidden", "notes.partial"] {
            assert!(!is_leftover(name), "{name}");
        }
    }
}
