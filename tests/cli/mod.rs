//! Helpers of the end-to-end tests that run `pouch-mc`: fresh folders, the binary, its output.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use pouch_parquet::prelude::{DataFrame, ParquetReader, SerReader};

/// A fresh, empty folder for test `name`.
pub fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pouch-mc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs `pouch-mc` with `args`.
pub fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pouch-mc"))
        .args(args)
        .output()
        .expect("pouch-mc runs")
}

/// The stdout of a run that must have succeeded.
pub fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "pouch-mc failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A Parquet file.
pub fn read(path: &Path) -> DataFrame {
    ParquetReader::new(std::fs::File::open(path).unwrap())
        .finish()
        .unwrap()
}
