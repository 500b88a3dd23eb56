//! Output files that are never half written and never silently replaced.
//!
//! The content goes to a temporary file beside the target, which is renamed over the target
//! only when complete; an existing target is refused unless `force` is set.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::McError;

/// Refuses an existing `path` unless `force`.
pub fn check_writable(path: &Path, force: bool) -> Result<(), McError> {
    if path.exists() && !force {
        return Err(McError::OutputExists {
            path: path.display().to_string(),
        });
    }
    Ok(())
}

/// Writes `path` atomically with `fill`; nothing is left behind on failure.
pub fn write_atomically(
    path: &Path,
    force: bool,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), McError> {
    check_writable(path, force)?;
    let err = |source| McError::Write {
        path: path.display().to_string(),
        source,
    };
    let tmp = temporary_sibling(path);
    let result = (|| {
        let file = fs::File::create(&tmp)?;
        let mut w = BufWriter::new(file);
        fill(&mut w)?;
        w.flush()?;
        w.get_ref().sync_all()?;
        drop(w);
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(err)
}

fn temporary_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}

/// Renames a finished temporary file onto its target.
pub fn rename_into_place(tmp: &Path, target: &Path) -> Result<(), McError> {
    fs::rename(tmp, target).map_err(|source| McError::Write {
        path: target.display().to_string(),
        source,
    })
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
}
