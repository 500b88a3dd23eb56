//! The cluster recipes of `cluster/`: the Kubernetes manifests are valid YAML with the fields
//! the README names, and their commands — like the Slurm batch scripts, run here as the plain
//! shell scripts they are — shard a study and merge it into the unsharded run's result. The
//! round trip through a real Slurm (`cluster/slurm/local-cluster.sh`) runs only when asked
//! (`POUCH_SLURM_TEST=1`, as root, with Slurm installed) and says why it skipped otherwise.

use std::path::{Path, PathBuf};
use std::process::Command;

use pouch_parquet::prelude::{DataFrame, ParquetReader, SerReader, SortMultipleOptions};
use serde_norway::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pouch-cluster-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn runs(path: &Path) -> DataFrame {
    ParquetReader::new(std::fs::File::open(path).unwrap())
        .finish()
        .unwrap()
        .sort(
            ["sample", "controller_position"],
            SortMultipleOptions::default(),
        )
        .unwrap()
}

/// A short study with uncertainty (every sample differs).
const STUDY: &str = r#"
[run]
duration = 4.0
t_on = 2.0
trajectory = "cubic"
time = "digital"
disturbance = "random"
disturbance_amplitude = 0.1
[uncertainty]
plan = "latin_hypercube"
[uncertainty.plant]
damping = { dist = "uniform", rel = 0.1 }
[[controller]]
kind = "pid"
[[controller]]
kind = "simplified"
"#;

/// The study's unsharded runs, to compare a merged result with.
fn whole(dir: &Path, study: &Path, samples: &str) -> DataFrame {
    let out = dir.join("whole");
    let o = Command::new(env!("CARGO_BIN_EXE_pouch-mc"))
        .args([
            "--samples",
            samples,
            study.to_str().unwrap(),
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    runs(&out.join("runs.parquet"))
}

/// Checks that a merge command succeeded and that its result equals the unsharded run.
fn merged_equals_whole(o: &std::process::Output, merged: &Path, dir: &Path, study: &Path, n: &str) {
    assert!(
        o.status.success(),
        "merge: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(runs(&merged.join("runs.parquet")), whole(dir, study, n));
}

/// A folder with `pouch-mc` in it, to put first on PATH.
fn bin_dir(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_pouch-mc"), bin.join("pouch-mc")).unwrap();
    bin
}

fn path_with(bin: &Path) -> String {
    format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    )
}

fn yaml(file: &str) -> Value {
    let text = std::fs::read_to_string(repo().join("cluster/k8s").join(file)).unwrap();
    serde_norway::from_str(&text).unwrap_or_else(|e| panic!("{file}: not YAML: {e}"))
}

/// The value at a dotted path (`spec.template.spec`; `containers.0` indexes a list).
fn at<'a>(v: &'a Value, path: &str) -> &'a Value {
    path.split('.')
        .fold(v, |v, key| match key.parse::<usize>() {
            Ok(i) => &v[i],
            Err(_) => &v[key],
        })
}

fn env_of(container: &Value, name: &str) -> String {
    container["env"]
        .as_sequence()
        .unwrap()
        .iter()
        .find(|e| e["name"].as_str() == Some(name))
        .and_then(|e| e["value"].as_str())
        .unwrap_or_else(|| panic!("no env {name}"))
        .to_string()
}

#[test]
fn k8s_manifests_have_the_readme_fields_and_their_commands_merge_into_the_whole() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let job = yaml("study-job.yaml");
    let merge = yaml("merge-job.yaml");
    let pvc = yaml("results-pvc.yaml");
    // The fields the README's contract names, with the values it gives them.
    for (doc, path, want) in [
        (&job, "kind", "Job"),
        (&job, "spec.completionMode", "Indexed"),
        (&job, "spec.template.spec.restartPolicy", "Never"),
        (&merge, "kind", "Job"),
        (&pvc, "spec.accessModes.0", "ReadWriteMany"),
        (&pvc, "metadata.name", "pouch-results"),
    ] {
        assert_eq!(at(doc, path).as_str(), Some(want), "{path}");
        assert!(
            readme.contains(&format!("`{path}`")),
            "README does not name {path}"
        );
    }
    for path in [
        "spec.completions",
        "spec.parallelism",
        "spec.backoffLimitPerIndex",
        "spec.template.spec.terminationGracePeriodSeconds",
    ] {
        assert!(at(&job, path).as_u64().is_some(), "{path}");
        assert!(
            readme.contains(&format!("`{path}`")),
            "README does not name {path}"
        );
    }
    let shard = at(&job, "spec.template.spec.containers.0");
    let shards = env_of(shard, "SHARDS");
    assert_eq!(at(&job, "spec.completions").as_u64(), shards.parse().ok());
    assert_eq!(at(&job, "spec.parallelism").as_u64(), shards.parse().ok());
    let merger = at(&merge, "spec.template.spec.containers.0");
    assert_eq!(
        env_of(merger, "SHARDS"),
        shards,
        "the merge reads every shard"
    );
    let claim = |doc: &Value| {
        at(doc, "spec.template.spec.volumes")
            .as_sequence()
            .unwrap()
            .iter()
            .find_map(|v| v["persistentVolumeClaim"]["claimName"].as_str())
            .map(str::to_string)
    };
    assert_eq!(claim(&job).as_deref(), Some("pouch-results"));
    assert_eq!(claim(&merge).as_deref(), Some("pouch-results"));
    let script = |c: &Value| c["command"][2].as_str().unwrap().to_string();
    let (run, join) = (script(shard), script(merger));
    for flag in [
        "$JOB_COMPLETION_INDEX/$SHARDS",
        "--resume",
        "/results/shard-$JOB_COMPLETION_INDEX",
    ] {
        assert!(run.contains(flag), "the shard command lacks {flag}: {run}");
        assert!(readme.contains(flag), "README does not name {flag}");
    }
    // The commands themselves, with the volumes as local folders, 3 shards of 30 samples.
    let dir = tempdir("k8s");
    std::fs::create_dir_all(dir.join("study")).unwrap();
    std::fs::create_dir_all(dir.join("results")).unwrap();
    let study = dir.join("study/study.toml");
    std::fs::write(&study, STUDY).unwrap();
    let local = |s: &str| {
        s.replace("/study/", &format!("{}/study/", dir.display()))
            .replace("/results", &format!("{}/results", dir.display()))
    };
    let path = path_with(&bin_dir(&dir));
    for k in 0..3 {
        let o = Command::new("sh")
            .args(["-c", &local(&run)])
            .env("PATH", &path)
            .env("JOB_COMPLETION_INDEX", k.to_string())
            .env("SAMPLES", "30")
            .env("SHARDS", "3")
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "pod {k}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let o = Command::new("sh")
        .args(["-c", &local(&join)])
        .env("PATH", &path)
        .env("SHARDS", "3")
        .output()
        .unwrap();
    merged_equals_whole(&o, &dir.join("results/all"), &dir, &study, "30");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_sbatch_scripts_shard_resume_and_merge_into_the_whole() {
    let dir = tempdir("sbatch");
    let study = dir.join("study.toml");
    std::fs::write(&study, STUDY).unwrap();
    let slurm = repo().join("cluster/slurm");
    let out = dir.join("out");
    let task = |k: u32| {
        Command::new("bash")
            .arg(slurm.join("study.sbatch"))
            .env("POUCH_MC", env!("CARGO_BIN_EXE_pouch-mc"))
            .env("STUDY", &study)
            .env("SAMPLES", "24")
            .env("SHARDS", "4")
            .env("OUT", &out)
            .env("SLURM_ARRAY_TASK_ID", k.to_string())
            .output()
            .unwrap()
    };
    for k in 0..4 {
        let o = task(k);
        assert!(
            o.status.success(),
            "task {k}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.stdout.is_empty(), "--quiet");
    }
    // A requeued task that had finished runs again with --resume: it reports, changes nothing.
    let before = std::fs::read(out.join("shard-2/runs.parquet")).unwrap();
    assert!(task(2).status.success());
    assert_eq!(
        std::fs::read(out.join("shard-2/runs.parquet")).unwrap(),
        before
    );
    let o = Command::new("bash")
        .arg(slurm.join("merge.sbatch"))
        .env("POUCH_MC", env!("CARGO_BIN_EXE_pouch-mc"))
        .env("SHARDS", "4")
        .env("OUT", &out)
        .output()
        .unwrap();
    merged_equals_whole(&o, &out.join("all"), &dir, &study, "24");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_real_slurm_round_trip_when_asked() {
    let why_not = if std::env::var("POUCH_SLURM_TEST").as_deref() != Ok("1") {
        Some("set POUCH_SLURM_TEST=1 to start a one-node Slurm cluster (as root)")
    } else if Command::new("id").arg("-u").output().ok().map(|o| o.stdout) != Some(b"0\n".to_vec())
    {
        Some("local-cluster.sh needs root")
    } else {
        None
    };
    if let Some(reason) = why_not {
        eprintln!("skipped: {reason}");
        return;
    }
    let o = Command::new(repo().join("cluster/slurm/local-cluster.sh"))
        .env("SAMPLES", "40")
        .env("PROFILE", "dev")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        said.contains("OK: the merged Slurm run equals the unsharded run"),
        "{said}"
    );
}
