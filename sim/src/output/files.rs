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

/// The largest text file the tools read whole (a study, a fit file): 1 MiB. The bundled
/// studies are 1–3 kB; a larger one (or an endless one such as `/dev/zero`) is refused after
/// reading one byte past the bound, in bounded time and memory.
pub const MAX_TEXT_BYTES: u64 = 1 << 20;

/// Reads the text file `path` whole, refusing one longer than [`MAX_TEXT_BYTES`]
/// ([`std::io::ErrorKind::FileTooLarge`]) or not UTF-8.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    use std::io::Read;
    let mut text = String::new();
    std::fs::File::open(path)?
        .take(MAX_TEXT_BYTES + 1)
        .read_to_string(&mut text)?;
    if text.len() as u64 > MAX_TEXT_BYTES {
        return Err(std::io::Error::new(
            std::io::ErrorKind::FileTooLarge,
            format!(
                "longer than {} kB; a study or fit file is a few kB",
                MAX_TEXT_BYTES / 1024
            ),
        ));
    }
    Ok(text)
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
            | K::FileTooLarge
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
    fn endless_and_oversized_files_are_refused_in_bounded_time() {
        // Issue 15: `from_fit = "/dev/zero"` grew to 14 GB in 20 s.
        let start = std::time::Instant::now();
        let err = read_text(Path::new("/dev/zero")).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::FileTooLarge, "{err}");
        assert!(err.to_string().contains("longer than 1024 kB"), "{err}");
        assert!(io_error_is_users(err.kind()));
        assert!(start.elapsed().as_secs_f64() < 5.0);
        let dir = std::env::temp_dir().join(format!("pouch-read-text-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (small, large) = (dir.join("small.toml"), dir.join("large.toml"));
        std::fs::write(&small, "a = 1\n").unwrap();
        std::fs::write(&large, vec![b'#'; MAX_TEXT_BYTES as usize + 1]).unwrap();
        assert_eq!(read_text(&small).unwrap(), "a = 1\n");
        assert_eq!(
            read_text(&large).unwrap_err().kind(),
            ErrorKind::FileTooLarge
        );
        std::fs::write(&large, vec![b'#'; MAX_TEXT_BYTES as usize]).unwrap();
        assert_eq!(read_text(&large).unwrap().len() as u64, MAX_TEXT_BYTES);
        std::fs::remove_dir_all(&dir).unwrap();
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
