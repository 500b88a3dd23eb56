//! Output files that are never half written and never silently replaced.
//!
//! The content goes to a temporary file beside the target, which is renamed over the target
//! only when complete; an existing target is refused unless `force` is set.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::McError;

/// Refuses an existing `path` unless `force`, and a path that cannot be a file: a folder, or
/// one whose folder does not exist (user errors, before any work).
pub fn check_writable(path: &Path, force: bool) -> Result<(), McError> {
    if let Some(problem) = pouch_sim::files::destination_problem(path) {
        return Err(McError::Usage(problem));
    }
    if path.exists() && !force {
        return Err(McError::OutputExists {
            path: path.display().to_string(),
        });
    }
    Ok(())
}

/// Refuses a result folder that holds any of `earlier` (the files a run would replace) unless
/// `force`, and a path that is a file; creates the folder.
pub fn prepare_folder(
    out: &Path,
    force: bool,
    earlier: impl IntoIterator<Item = PathBuf>,
) -> Result<(), McError> {
    if !force && let Some(f) = earlier.into_iter().find(|p| p.exists()) {
        return Err(McError::OutputExists {
            path: f.display().to_string(),
        });
    }
    if out.exists() && !out.is_dir() {
        return Err(McError::Usage(format!(
            "--out {}: exists and is not a folder",
            out.display()
        )));
    }
    fs::create_dir_all(out).map_err(|source| McError::Write {
        path: out.display().to_string(),
        source,
    })
}

/// Writes `path` atomically with `fill`; nothing is left behind on failure (a one-file
/// [`Staging`]).
pub fn write_atomically(
    path: &Path,
    force: bool,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), McError> {
    check_writable(path, force)?;
    let folder = path.parent().filter(|p| !p.as_os_str().is_empty());
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut set = Staging::new(folder.unwrap_or(Path::new(".")));
    set.write(&name, fill)?;
    set.commit()
}

/// Renames a finished temporary file onto its target.
pub fn rename_into_place(tmp: &Path, target: &Path) -> Result<(), McError> {
    fs::rename(tmp, target).map_err(|source| McError::Write {
        path: target.display().to_string(),
        source,
    })
}

/// The files of one result set, written under temporary names beside their targets and moved
/// into place together by [`Staging::commit`]: a failure while any of them is written leaves
/// none of the set behind (the temporaries are removed when the staging is dropped), and earlier
/// results stay as they were.
pub struct Staging {
    out: PathBuf,
    files: Vec<(PathBuf, PathBuf)>,
}

impl Staging {
    /// A set to be written into folder `out`.
    pub fn new(out: &Path) -> Self {
        Self {
            out: out.to_path_buf(),
            files: Vec::new(),
        }
    }

    /// The temporary path to write target `file` (a name in the folder) to; the extension is
    /// kept, for writers that choose their format by it.
    pub fn path(&mut self, file: &str) -> PathBuf {
        let target = self.out.join(file);
        let tmp = self
            .out
            .join(format!(".staged-{}-{file}", std::process::id()));
        self.files.push((tmp.clone(), target));
        tmp
    }

    /// Adds a temporary file written elsewhere (`tmp`) for target `file`.
    pub fn adopt(&mut self, tmp: &Path, file: &str) {
        self.files.push((tmp.to_path_buf(), self.out.join(file)));
    }

    /// Writes target `file` with `fill` into the set.
    pub fn write(
        &mut self,
        file: &str,
        fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    ) -> Result<(), McError> {
        let tmp = self.path(file);
        let result = (|| {
            let mut w = BufWriter::new(fs::File::create(&tmp)?);
            fill(&mut w)?;
            w.flush()?;
            w.get_ref().sync_all()
        })();
        result.map_err(|source| McError::Write {
            path: self.out.join(file).display().to_string(),
            source,
        })
    }

    /// Moves every file into place, in the order they were added (so a manifest added last
    /// lands last).
    pub fn commit(mut self) -> Result<(), McError> {
        // A folder in a file's place would stop the renames half way: refuse before the first.
        if let Some((_, target)) = self.files.iter().find(|(_, t)| t.is_dir()) {
            return Err(McError::Write {
                path: target.display().to_string(),
                source: std::io::Error::other("a folder is in the way of this result file"),
            });
        }
        let files = std::mem::take(&mut self.files);
        for (i, (tmp, target)) in files.iter().enumerate() {
            if let Err(e) = rename_into_place(tmp, target) {
                for (rest, _) in &files[i..] {
                    let _ = fs::remove_file(rest);
                }
                return Err(e);
            }
        }
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        for (tmp, _) in &self.files {
            let _ = fs::remove_file(tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_to_overwrite_and_leaves_nothing_on_failure() {
        let dir = std::env::temp_dir().join(format!("pouch-output-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("a.csv");
        write_atomically(&target, false, |w| w.write_all(b"one\n")).unwrap();
        let err = write_atomically(&target, false, |w| w.write_all(b"two\n")).unwrap_err();
        assert!(matches!(err, McError::OutputExists { .. }));
        assert_eq!(fs::read_to_string(&target).unwrap(), "one\n");
        let failing = write_atomically(&target, true, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(failing.is_err());
        assert_eq!(
            fs::read_to_string(&target).unwrap(),
            "one\n",
            "old result kept"
        );
        assert_eq!(
            fs::read_dir(&dir).unwrap().count(),
            1,
            "no partial file left"
        );
        write_atomically(&target, true, |w| w.write_all(b"three\n")).unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "three\n");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_staged_set_lands_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("pouch-staging-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        fs::write(dir.join("a.txt"), "old a").unwrap();
        // A failure in the second file: neither lands, the old `a.txt` stays, no temporaries.
        {
            let mut set = Staging::new(&dir);
            set.write("a.txt", |w| w.write_all(b"new a")).unwrap();
            let failed = set.write("b.txt", |_| Err(std::io::Error::other("disk full")));
            assert!(failed.is_err());
        }
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.txt")]);
        assert_eq!(fs::read_to_string(dir.join("a.txt")).unwrap(), "old a");
        // A set that completes replaces both.
        let mut set = Staging::new(&dir);
        set.write("a.txt", |w| w.write_all(b"new a")).unwrap();
        set.write("b.txt", |w| w.write_all(b"new b")).unwrap();
        set.commit().unwrap();
        assert_eq!(fs::read_to_string(dir.join("a.txt")).unwrap(), "new a");
        assert_eq!(fs::read_to_string(dir.join("b.txt")).unwrap(), "new b");
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 2);
        fs::remove_dir_all(&dir).unwrap();
    }
}
