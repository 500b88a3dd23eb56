//! Files the binaries write: what makes a destination unusable, and which failed writes are
//! the user's to fix (exit status 2) rather than the machine's (exit status 1).

use std::path::Path;

/// What is wrong with `path` as a file to write, found before any work: it is a folder, or
/// its folder does not exist. `None` when it can be written (as far as can be known ahead).
pub fn destination_problem(path: &Path) -> Option<String> {
    if path.is_dir() {
        return Some(format!(
            "{}: is a folder; name the file to write",
            path.display()
        ));
    }
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(parent) if !parent.is_dir() => Some(format!(
            "{}: the folder {} does not exist",
            path.display(),
            parent.display()
        )),
        _ => None,
    }
}

/// Whether a failed read or write is the user's to fix (exit status 2 in the binaries): a
/// path that is missing, not a folder where one is needed or a folder where a file goes,
/// without permission, or on a read-only file system. A full disk or an interrupted write is
/// the machine's (exit 1).
pub fn io_error_is_users(kind: std::io::ErrorKind) -> bool {
    use std::io::ErrorKind as K;
    matches!(
        kind,
        K::NotFound
            | K::PermissionDenied
            | K::AlreadyExists
            | K::NotADirectory
            | K::IsADirectory
            | K::ReadOnlyFilesystem
            | K::InvalidFilename
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::ErrorKind;

    #[test]
    fn io_errors_the_user_can_fix_are_told_apart() {
        assert!(io_error_is_users(ErrorKind::PermissionDenied));
        assert!(io_error_is_users(ErrorKind::ReadOnlyFilesystem));
        assert!(io_error_is_users(ErrorKind::NotFound));
        assert!(!io_error_is_users(ErrorKind::StorageFull));
        assert!(!io_error_is_users(ErrorKind::Interrupted));
    }

    #[test]
    fn destinations_that_cannot_be_files_are_named() {
        let dir = std::env::temp_dir();
        let folder = destination_problem(&dir).unwrap();
        assert!(folder.contains("is a folder"), "{folder}");
        let missing = destination_problem(&dir.join("no-such-folder-pouch").join("a.csv"));
        assert!(missing.unwrap().contains("does not exist"));
        assert_eq!(destination_problem(&dir.join("pouch-new-file.csv")), None);
        assert_eq!(destination_problem(Path::new("relative.csv")), None);
    }
}
