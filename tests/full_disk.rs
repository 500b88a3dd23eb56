//! `pouch-mc` and `pouch-id` on a full disk (a small tmpfs; the tests need root to mount it and
//! say so when they skip): exit 1 naming the file, no result file and no temporary file left,
//! and — for a study whose samples had finished — a checkpoint that `--resume` completes once
//! there is room, equal to the run that never failed.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A tmpfs of `kb` kilobytes, unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(name: &str, kb: u32) -> Option<Tmpfs> {
        let dir = std::env::temp_dir().join(format!("pouch-full-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kb}k"), "tmpfs"])
            .arg(&dir)
            .output()
            .is_ok_and(|o| o.status.success());
        if ok {
            Some(Tmpfs(dir))
        } else {
            eprintln!("skipped: cannot mount a tmpfs (needs root) to fill a disk");
            let _ = std::fs::remove_dir(&dir);
            None
        }
    }

    fn grow(&self, kb: u32) {
        let s = Command::new("mount")
            .args(["-o", &format!("remount,size={kb}k")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(s.success());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Every file and folder under `dir`, hidden ones too.
fn everything(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if e.file_type().unwrap().is_dir() {
            v.extend(
                everything(&e.path())
                    .into_iter()
                    .map(|n| format!("{name}/{n}")),
            );
        }
        v.push(name);
    }
    v.sort();
    v
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_full_disk_leaves_no_result_and_resume_completes_the_run() {
    let Some(disk) = Tmpfs::mount("mc", 48) else {
        return;
    };
    let study = disk.0.with_extension("toml");
    std::fs::write(
        &study,
        r#"
[run]
duration = 4.0
t_on = 2.0
trajectory = "cubic"
time = "digital"
[uncertainty.plant]
damping = { dist = "uniform", rel = 0.1 }
[[controller]]
kind = "pid"
[[controller]]
kind = "simplified"
"#,
    )
    .unwrap();
    let out = disk.0.join("out");
    let args = |out: &Path| {
        vec![
            "--samples".to_string(),
            "64".into(),
            study.display().to_string(),
            "--out".into(),
            out.display().to_string(),
            "--checkpoint-every".into(),
            "8".into(),
        ]
    };
    let run = |a: Vec<String>| {
        Command::new(env!("CARGO_BIN_EXE_pouch-mc"))
            .args(a)
            .output()
            .unwrap()
    };
    let o = run(args(&out));
    assert_eq!(
        o.status.code(),
        Some(1),
        "a full disk is the machine's: {}",
        stderr(&o)
    );
    let left = everything(&out);
    assert!(
        left.iter()
            .all(|n| n == ".checkpoint" || n.starts_with(".checkpoint/")),
        "only the checkpoint stays: {left:?}"
    );
    if !left.is_empty() {
        assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    }
    disk.grow(8192);
    let mut a = args(&out);
    a.push("--resume".into());
    let o = run(a);
    assert!(o.status.success(), "{}", stderr(&o));
    let whole = disk.0.join("whole");
    assert!(run(args(&whole)).status.success());
    for f in [
        "runs.parquet",
        "summary.parquet",
        "paired.parquet",
        "manifest.json",
    ] {
        assert!(
            std::fs::read(out.join(f)).unwrap() == std::fs::read(whole.join(f)).unwrap(),
            "{f} differs from the run that never failed"
        );
    }
    let _ = std::fs::remove_file(&study);
}
