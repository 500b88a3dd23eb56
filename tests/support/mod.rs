//! Helpers shared by the hardening and fuzz tests (issue 15): the real binaries under a
//! per-case timeout, and the checks every failed case must pass.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What a finished (or killed) run left.
pub struct Ran {
    /// Exit status, `None` when killed at the timeout or by a signal.
    pub code: Option<i32>,
    /// Standard error.
    pub stderr: String,
    /// Standard output.
    pub stdout: String,
    /// Wall time.
    pub elapsed: Duration,
    /// Whether it was killed at the timeout.
    pub timed_out: bool,
}

/// Runs `bin` with `args` in `cwd`, killing it after `timeout`. Output goes to files (a pipe
/// could fill and stall the child), read back afterwards.
pub fn run_bounded(bin: &str, args: &[&str], cwd: &Path, timeout: Duration) -> Ran {
    let out_path = cwd.join(".stdout.txt");
    let err_path = cwd.join(".stderr.txt");
    let start = Instant::now();
    let mut child = Command::new(bin)
        .args(args)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .spawn()
        .expect("the binary starts");
    let mut timed_out = false;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            timed_out = true;
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let read =
        |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into_owned();
    let ran = Ran {
        code: status.and_then(|s| s.code()),
        stderr: read(&err_path),
        stdout: read(&out_path),
        elapsed: start.elapsed(),
        timed_out,
    };
    let _ = std::fs::remove_file(out_path);
    let _ = std::fs::remove_file(err_path);
    ran
}

/// A fresh folder for one test.
pub fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pouch-h15-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A file of the repository.
pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// The repository's bundled study `name` with each `(from, to)` line replaced.
pub fn bundled_with(name: &str, replace: &[(&str, &str)]) -> String {
    let mut text = std::fs::read_to_string(repo(&format!("studies/{name}"))).unwrap();
    for (from, to) in replace {
        assert!(text.contains(from), "{name} has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    // The copy lives elsewhere: a fit file named relative to the study is named absolutely.
    if let Some(start) = text.find("from_fit = \"") {
        let start = start + "from_fit = \"".len();
        let end = start + text[start..].find('"').expect("a closed string");
        let path = &text[start..end];
        if !Path::new(path).is_absolute() {
            let absolute = repo(&format!("studies/{path}")).display().to_string();
            text.replace_range(start..end, &absolute);
        }
    }
    text
}

/// Every file below `dir` (recursively), hidden ones included.
pub fn files_below(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(files_below(&p));
        } else {
            out.push(p);
        }
    }
    out
}

/// The checks of every case: it ended in time, without a panic, with exit status 0, 1 or 2,
/// and a bounded message; `what` names the case in failures.
pub fn assert_sane(r: &Ran, what: &str) {
    assert!(!r.timed_out, "{what}: still running after {:?}", r.elapsed);
    assert!(
        !r.stderr.contains("panicked") && !r.stderr.contains("RUST_BACKTRACE"),
        "{what}: panicked: {}",
        &r.stderr[..r.stderr.len().min(2000)]
    );
    assert!(
        matches!(r.code, Some(0..=2)),
        "{what}: exit {:?}: {}",
        r.code,
        &r.stderr[..r.stderr.len().min(2000)]
    );
    assert!(
        r.stderr.len() < 64 * 1024,
        "{what}: {} B of stderr",
        r.stderr.len()
    );
}

/// The fuzz tests' settings: `POUCH_FUZZ_CASES` (default `default`) cases from
/// `POUCH_FUZZ_SEED` (default 15).
pub fn fuzz_settings(default: usize) -> (usize, u64) {
    let var = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<u64>().ok());
    (
        var("POUCH_FUZZ_CASES").map_or(default, |n| n as usize),
        var("POUCH_FUZZ_SEED").unwrap_or(15),
    )
}

/// `text` cut at byte `at`, moved back to a character boundary.
pub fn truncate_at(text: &str, mut at: usize) -> String {
    at = at.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    text[..at].to_string()
}
