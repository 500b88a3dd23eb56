//! End-to-end tests of `pouch-mc`'s output folders: one writer at a time, the manifest as the
//! commit point, no leftovers, `--force` across study kinds, and `--resume` after SIGKILL at
//! several points and after SIGTERM — always equal, file for file and byte for byte, to the
//! uninterrupted run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pouch-folders-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pouch_mc(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pouch-mc"));
    c.args(args);
    c
}

fn run(args: &[&str]) -> Output {
    pouch_mc(args).output().expect("pouch-mc runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn ok(o: &Output) {
    assert!(o.status.success(), "pouch-mc failed: {}", stderr(o));
}

fn spawn(args: &[&str]) -> Child {
    pouch_mc(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("pouch-mc starts")
}

/// Waits (at most 60 s) until `ready` holds, polling every millisecond.
fn wait_for(what: &str, mut ready: impl FnMut() -> bool) {
    let t = Instant::now();
    while !ready() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn signal(child: &Child, sig: &str) {
    let s = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(s.success());
}

/// Every file of a folder (hidden ones too) with its bytes.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Chunks the checkpoint of `out` lists (0 without one).
fn chunks_listed(out: &Path) -> usize {
    std::fs::read_to_string(out.join(".checkpoint/state.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["chunks"].as_array().map(Vec::len))
        .unwrap_or(0)
}

/// A short digital study: two controllers, two uncertain parameters, a random disturbance.
const STUDY: &str = r#"
[run]
duration = 5.0
t_on = 3.0
trajectory = "cubic"
time = "digital"
disturbance = "random"
disturbance_amplitude = 0.1
[uncertainty]
plan = "latin_hypercube"
[uncertainty.plant]
damping = { dist = "uniform", rel = 0.1 }
nu = { dist = "lognormal", sigma = 0.1 }
[[controller]]
kind = "simplified"
[[controller]]
kind = "pid"
"#;

const SAMPLES: &str = "160";
const EVERY: &str = "8";
const CHUNKS: usize = 20;

struct Setup {
    dir: PathBuf,
    study: String,
    reference: BTreeMap<String, Vec<u8>>,
}

/// The study and the files of its uninterrupted run.
fn setup(name: &str) -> Setup {
    let dir = tempdir(name);
    let study = dir.join("study.toml");
    std::fs::write(&study, STUDY).unwrap();
    let study = study.to_str().unwrap().to_string();
    let whole = dir.join("whole");
    ok(&run(&[
        "--samples",
        SAMPLES,
        &study,
        "--out",
        whole.to_str().unwrap(),
        "--checkpoint-every",
        EVERY,
        "--quiet",
    ]));
    let reference = files(&whole);
    let mut listed: Vec<&str> = reference.keys().map(String::as_str).collect();
    listed.sort();
    assert_eq!(
        listed,
        vec![
            "manifest.json",
            "paired.parquet",
            "rmse_pid.png",
            "rmse_pid.svg",
            "rmse_simplified.png",
            "rmse_simplified.svg",
            "runs.parquet",
            "summary.parquet"
        ],
        "a finished run leaves its results, no lock, no checkpoint"
    );
    Setup {
        dir,
        study,
        reference,
    }
}

impl Setup {
    fn args<'a>(&'a self, out: &'a str, more: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec![
            "--samples",
            SAMPLES,
            self.study.as_str(),
            "--out",
            out,
            "--checkpoint-every",
            EVERY,
            "--quiet",
        ];
        a.extend_from_slice(more);
        a
    }

    /// Resumes `out` and checks the result is the uninterrupted one, file for file.
    fn resume_equals_reference(&self, out: &Path, when: &str) {
        let o = out.to_str().unwrap();
        let r = run(&self.args(o, &["--resume"]));
        ok(&r);
        assert_eq!(
            files(out).keys().collect::<Vec<_>>(),
            self.reference.keys().collect::<Vec<_>>(),
            "{when}: the same files, nothing else (stderr: {})",
            stderr(&r)
        );
        for (name, bytes) in &self.reference {
            assert!(
                &files(out)[name] == bytes,
                "{when}: {name} differs from the uninterrupted run's"
            );
        }
        assert!(!out.join(".checkpoint").exists());
    }

    /// Nothing in `out` may be taken for a finished result: no manifest, and merge refuses it.
    fn nothing_readable_as_complete(&self, out: &Path, when: &str) {
        assert!(
            !out.join("manifest.json").exists(),
            "{when}: a manifest without a finished run"
        );
        let m = self.dir.join("merged");
        let r = run(&["merge", out.to_str().unwrap(), "--out", m.to_str().unwrap()]);
        assert_eq!(r.status.code(), Some(2), "{when}: {}", stderr(&r));
        assert!(
            stderr(&r).contains("no complete manifest"),
            "{}",
            stderr(&r)
        );
        assert!(!m.exists());
    }
}

#[test]
fn killed_early_mid_and_during_the_final_writes_a_resumed_run_equals_the_whole() {
    let s = setup("kill");
    // Early: as soon as the run has started its checkpoint.
    let early = s.dir.join("early");
    let e = early.to_str().unwrap();
    let mut child = spawn(&s.args(e, &[]));
    wait_for("the checkpoint", || {
        early.join(".checkpoint/state.json").exists()
    });
    signal(&child, "-KILL");
    child.wait().unwrap();
    assert!(chunks_listed(&early) < CHUNKS, "killed before it finished");
    s.nothing_readable_as_complete(&early, "early");
    // A plain re-run is told to resume or start over, and changes nothing (but the dead
    // run's lock, which it took over, and a chunk the kill caught half staged, which it
    // cleans away).
    let mut before = files(&early.join(".checkpoint"));
    before.retain(|name, _| !name.starts_with(".staged-"));
    let r = run(&s.args(e, &[]));
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("--resume"), "{}", stderr(&r));
    assert_eq!(files(&early.join(".checkpoint")), before);
    assert!(files(&early).is_empty());
    s.resume_equals_reference(&early, "early");

    // Mid: after a few checkpoint chunks, with the lock left behind.
    let mid = s.dir.join("mid");
    let m = mid.to_str().unwrap();
    let mut child = spawn(&s.args(m, &[]));
    wait_for("three chunks", || chunks_listed(&mid) >= 3);
    signal(&child, "-KILL");
    child.wait().unwrap();
    let kept = chunks_listed(&mid);
    assert!((3..CHUNKS).contains(&kept), "killed mid-run: {kept} chunks");
    assert!(
        mid.join(".pouch.lock").exists(),
        "a killed run leaves its lock file"
    );
    s.nothing_readable_as_complete(&mid, "mid");
    // The resumed run takes the dead one's lock over and says so (not quiet here).
    let r = run(&s
        .args(m, &["--resume"])
        .into_iter()
        .filter(|a| *a != "--quiet")
        .collect::<Vec<_>>());
    ok(&r);
    assert!(stderr(&r).contains("took over the lock"), "{}", stderr(&r));
    assert_eq!(files(&mid), s.reference, "mid");

    // During the final writes: killed after 1, 4 and 7 of the 8 renames.
    for k in ["1", "4", "7"] {
        let late = s.dir.join(format!("late{k}"));
        let l = late.to_str().unwrap();
        let r = pouch_mc(&s.args(l, &[]))
            .env("POUCH_MC_FAULT_KILL_AFTER_RENAMES", k)
            .output()
            .unwrap();
        assert_eq!(r.status.code(), None, "killed by a signal");
        assert_eq!(
            chunks_listed(&late),
            CHUNKS,
            "every sample was checkpointed"
        );
        assert!(
            names(&late).iter().any(|n| n.ends_with(".parquet")),
            "some results moved"
        );
        s.nothing_readable_as_complete(&late, "during the final writes");
        s.resume_equals_reference(&late, &format!("after {k} renames"));
    }
    std::fs::remove_dir_all(&s.dir).unwrap();
}

#[test]
fn sigterm_commits_what_finished_and_resume_completes_it() {
    let s = setup("term");
    let out = s.dir.join("term");
    let o = out.to_str().unwrap();
    let mut child = spawn(&s.args(o, &[]));
    wait_for("two chunks", || chunks_listed(&out) >= 2);
    signal(&child, "-TERM");
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "SIGTERM is treated as Ctrl-C");
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["complete"], false);
    let done = manifest["samples_done"].as_u64().unwrap();
    assert!((16..160).contains(&done), "{done}");
    assert!(!out.join(".pouch.lock").exists(), "the lock is released");
    // merge names it for what it is: a whole run, interrupted, not a shard.
    let m = s.dir.join("merged");
    let r = run(&["merge", o, "--out", m.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("the run (not a shard) is incomplete")
            && stderr(&r).contains("--resume"),
        "{}",
        stderr(&r)
    );
    assert!(!m.exists());
    // A resume of another run is refused, naming what differs, and changes nothing.
    let before = files(&out);
    for (args, what) in [
        (vec!["--seed", "9"], "the seed: 9 now"),
        (vec!["--shard", "0/2"], "the shard: 0/2 now, none then"),
    ] {
        let mut a = s.args(o, &["--resume"]);
        a.extend(args);
        let r = run(&a);
        assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
        assert!(stderr(&r).contains(what), "{what}: {}", stderr(&r));
    }
    let mut a = s.args(o, &["--resume"]);
    a[1] = "170";
    let r = run(&a);
    assert!(
        stderr(&r).contains("the sample count: 170 now, 160 then"),
        "{}",
        stderr(&r)
    );
    let other = s.dir.join("other.toml");
    std::fs::write(&other, STUDY.replace("rel = 0.1", "rel = 0.2")).unwrap();
    let mut a = s.args(o, &["--resume"]);
    a[2] = other.to_str().unwrap();
    let r = run(&a);
    assert_eq!(r.status.code(), Some(2));
    assert!(stderr(&r).contains("the study file"), "{}", stderr(&r));
    assert_eq!(files(&out), before);
    s.resume_equals_reference(&out, "after SIGTERM");
    // Resuming a finished run changes nothing and says so (a note, silenced by --quiet).
    let mut a = s.args(o, &["--resume"]);
    a.retain(|x| *x != "--quiet");
    let r = run(&a);
    ok(&r);
    assert!(stderr(&r).contains("nothing ran"), "{}", stderr(&r));
    // Its table says where the figures came from, not a run time of "0.0 s".
    let table = String::from_utf8_lossy(&r.stdout);
    assert!(
        table.contains("read back from the finished run's folder") && !table.contains(" 0.0 s"),
        "{table}"
    );
    assert_eq!(files(&out), s.reference);
    // A run that ran (not a resume of a finished one) gives its time, and says it was not read
    // back, in the table and in the JSON.
    let fresh = s.dir.join("fresh");
    let mut a = s.args(fresh.to_str().unwrap(), &[]);
    a.retain(|x| *x != "--quiet");
    let r = run(&a);
    ok(&r);
    let table = String::from_utf8_lossy(&r.stdout);
    let title = table.lines().next().unwrap_or_default();
    assert!(
        title.ends_with(" s") && !table.contains("read back"),
        "{table}"
    );
    let json = s.dir.join("json");
    let mut a = s.args(json.to_str().unwrap(), &["--json"]);
    a.retain(|x| *x != "--quiet");
    let r = run(&a);
    ok(&r);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["reread"], serde_json::Value::Bool(false), "{v}");
    assert!(v["seconds"].as_f64().is_some_and(|t| t > 0.0), "{v}");
    std::fs::remove_dir_all(&s.dir).unwrap();
}

#[test]
fn one_writer_per_folder_and_force_removes_only_what_was_ours() {
    let dir = tempdir("writers");
    let study = dir.join("study.toml");
    std::fs::write(&study, STUDY).unwrap();
    let s = study.to_str().unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    // A second run into a folder that is being written is refused and told who writes it.
    let mut first = spawn(&["--samples", "400", s, "--out", o, "--seed", "1"]);
    wait_for("the lock", || out.join(".pouch.lock").exists());
    let r = run(&["--samples", "4", s, "--out", o, "--seed", "2", "--force"]);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains(&format!("pid {}", first.id())),
        "names the holder: {}",
        stderr(&r)
    );
    signal(&first, "-KILL");
    first.wait().unwrap();
    // Leftovers of earlier versions and of dead runs are removed; the user's files stay.
    std::fs::write(out.join(".runs.parquet.partial"), "half").unwrap();
    std::fs::write(out.join(".staged-4242-summary.parquet"), "").unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let r = run(&["--samples", "4", s, "--out", o, "--force"]);
    ok(&r);
    assert!(
        stderr(&r).contains("removed 2 temporary file(s)"),
        "{}",
        stderr(&r)
    );
    let mc = names(&out);
    assert!(mc.contains(&"runs.parquet".to_string()) && mc.contains(&"notes.txt".to_string()));
    assert!(!mc.iter().any(|n| n.starts_with('.')), "{mc:?}");
    // The Monte-Carlo folder reused for a gain map with --force: none of the study's files stay.
    let map = dir.join("map.toml");
    std::fs::write(&map, format!("{STUDY}\n[sweep]\nts = [0.01, 0.02]\n")).unwrap();
    let r = run(&["--samples", "2", map.to_str().unwrap(), "--out", o]);
    assert_eq!(r.status.code(), Some(2), "refused without --force");
    ok(&run(&[
        "--samples",
        "2",
        map.to_str().unwrap(),
        "--out",
        o,
        "--force",
    ]));
    let left = names(&out);
    for gone in [
        "runs.parquet",
        "summary.parquet",
        "paired.parquet",
        "rmse_pid.png",
    ] {
        assert!(!left.contains(&gone.to_string()), "{gone} left: {left:?}");
    }
    assert!(left.contains(&"gain_map.parquet".to_string()), "{left:?}");
    assert!(
        left.contains(&"notes.txt".to_string()),
        "the user's file stays"
    );
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    let listed: Vec<&str> = manifest["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    let mut on_disk: Vec<&str> = left
        .iter()
        .map(String::as_str)
        .filter(|n| *n != "manifest.json" && *n != "notes.txt")
        .collect();
    on_disk.sort();
    let mut listed_sorted = listed.clone();
    listed_sorted.sort();
    assert_eq!(
        listed_sorted, on_disk,
        "the manifest lists exactly the results"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
