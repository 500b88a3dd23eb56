//! `pouch-id` on a full disk (a small tmpfs; the test needs root to mount it and says so when it
//! skips): exit 1, and no report file, no fit file, no temporary file and no folder left; the
//! same command then succeeds where there is room.

use std::path::{Path, PathBuf};
use std::process::Command;

fn shared(file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../datasets/reference")
        .join(file)
        .display()
        .to_string()
}

#[test]
fn a_full_disk_leaves_nothing_and_the_rerun_is_not_refused() {
    let dir: PathBuf = std::env::temp_dir().join(format!("pouch-id-full-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
        .arg(&dir)
        .output()
        .is_ok_and(|o| o.status.success());
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs (needs root) to fill a disk");
        let _ = std::fs::remove_dir(&dir);
        return;
    }
    let report = dir.join("report");
    let fit = dir.join("fit.toml");
    let args = [
        "fit".to_string(),
        shared("step_up.csv"),
        "--fit".into(),
        "nu".into(),
        "--starts".into(),
        "1".into(),
        "--out".into(),
        fit.display().to_string(),
        "--report".into(),
        report.display().to_string(),
    ];
    let run = || {
        Command::new(env!("CARGO_BIN_EXE_pouch-id"))
            .args(&args)
            .output()
            .unwrap()
    };
    let o = run();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    let grown = Command::new("mount")
        .args(["-o", "remount,size=16m"])
        .arg(&dir)
        .status()
        .unwrap();
    let again = run();
    let _ = Command::new("umount").arg(&dir).status();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(left.is_empty(), "left on the full disk: {left:?} ({err})");
    assert!(grown.success());
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}
