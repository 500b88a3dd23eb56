//! End-to-end tests of `pouch-mc run` and `merge`: the real binary, fresh folders.

mod cli;

use std::path::{Path, PathBuf};

use cli::{ok, read, run, tempdir};

/// A short digital study with three uncertain parameters and a random disturbance.
const STUDY: &str = r#"
[run]
duration = 6.0
t_on = 4.0
trajectory = "cubic"
time = "digital"
disturbance = "random"
disturbance_amplitude = 0.1
[digital]
pressure_noise = 0.5
[uncertainty]
plan = "latin_hypercube"
[uncertainty.plant]
damping = { dist = "uniform", rel = 0.1 }
nu = { dist = "lognormal", sigma = 0.1 }
mass = { dist = "truncated_normal", rel_sd = 0.05, low = 0.05, high = 0.07 }
[[controller]]
kind = "nested"
[[controller]]
kind = "simplified"
[[controller]]
kind = "pid"
"#;

fn write_study(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("study.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn results_do_not_depend_on_threads_and_shards_merge_into_the_whole() {
    let dir = tempdir("repro");
    let study = write_study(&dir, STUDY);
    let s = study.to_str().unwrap();
    let out = |n: &str| dir.join(n).to_str().unwrap().to_string();
    ok(&run(&[
        "--samples",
        "12",
        s,
        "--out",
        &out("one"),
        "--threads",
        "1",
    ]));
    ok(&run(&[
        "run",
        "--samples",
        "12",
        s,
        "--out",
        &out("two"),
        "--threads",
        "2",
    ]));
    for f in ["runs.parquet", "summary.parquet", "paired.parquet"] {
        let (a, b) = (
            read(&dir.join("one").join(f)),
            read(&dir.join("two").join(f)),
        );
        assert!(a.equals_missing(&b), "{f} differs between 1 and 2 threads");
    }
    let runs = read(&dir.join("one/runs.parquet"));
    assert_eq!(runs.height(), 36, "12 samples × 3 controllers");
    for col in [
        "sample",
        "controller",
        "k1",
        "kp",
        "damping",
        "nu",
        "mass",
        "status",
        "rmse_mm",
        "mae_mm",
        "max_error_mm",
    ] {
        assert!(runs.column(col).is_ok(), "runs.parquet lacks {col}");
    }
    for k in 0..3 {
        ok(&run(&[
            "--samples",
            "12",
            s,
            "--out",
            &out(&format!("shard{k}")),
            "--shard",
            &format!("{k}/3"),
        ]));
    }
    let merged = ok(&run(&[
        "merge",
        &out("shard0"),
        &out("shard2"),
        &out("shard1"),
        "--out",
        &out("merged"),
    ]));
    assert!(merged.contains("merged from 3 shards"), "{merged}");
    for f in ["runs.parquet", "summary.parquet", "paired.parquet"] {
        let (a, b) = (
            read(&dir.join("one").join(f)),
            read(&dir.join("merged").join(f)),
        );
        assert!(
            a.equals_missing(&b),
            "{f}: merged shards differ from one run"
        );
        // Streamed in row groups counted from the first sample, as a run writes them: the
        // very bytes of the whole run.
        assert!(
            std::fs::read(dir.join("one").join(f)).unwrap()
                == std::fs::read(dir.join("merged").join(f)).unwrap(),
            "{f}: merged shards are not the whole run's bytes"
        );
    }
    // `--quiet` merges the same and prints nothing.
    let quiet = run(&[
        "merge",
        &out("shard0"),
        &out("shard1"),
        &out("shard2"),
        "--out",
        &out("merged_quiet"),
        "--quiet",
    ]);
    assert!(quiet.status.success());
    assert!(quiet.stdout.is_empty() && quiet.stderr.is_empty());
    assert!(
        std::fs::read(dir.join("merged").join("runs.parquet")).unwrap()
            == std::fs::read(dir.join("merged_quiet").join("runs.parquet")).unwrap()
    );
    // An incomplete set of shards is refused.
    let o = run(&[
        "merge",
        &out("shard0"),
        &out("shard1"),
        "--out",
        &out("bad"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    // A shard whose runs are not the ones its manifest names (copied from another shard).
    let forged = dir.join("forged");
    std::fs::create_dir_all(&forged).unwrap();
    for (from, file) in [("shard1", "manifest.json"), ("shard0", "runs.parquet")] {
        std::fs::copy(dir.join(from).join(file), forged.join(file)).unwrap();
    }
    let o = run(&[
        "merge",
        &out("shard0"),
        forged.to_str().unwrap(),
        &out("shard2"),
        "--out",
        &out("forged_merge"),
    ]);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{msg}");
    // Caught by the manifest's file list (another size), or by the sample check behind it.
    assert!(
        msg.contains("but its manifest says samples") || msg.contains("is not the file"),
        "{msg}"
    );
    assert!(msg.contains("forged/runs.parquet"), "{msg}");
    assert!(!std::path::Path::new(&out("forged_merge")).exists());
    // A shard with no samples (more shards than samples) is refused, and creates nothing.
    let o = run(&[
        "--samples",
        "2",
        "--shard",
        "0/3",
        s,
        "--out",
        &out("empty"),
    ]);
    let msg = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{msg}");
    assert!(msg.contains("--shard 0/3 holds none"), "{msg}");
    assert!(!std::path::Path::new(&out("empty")).exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn summary_matches_a_hand_computation_and_json_reports_it() {
    let dir = tempdir("summary");
    let study = write_study(&dir, STUDY);
    let out = dir.join("out");
    let stdout = ok(&run(&[
        "--samples",
        "9",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let runs = read(&out.join("runs.parquet"));
    let summary = read(&out.join("summary.parquet"));
    let ctrl = runs.column("controller").unwrap().str().unwrap().clone();
    let status = runs.column("status").unwrap().str().unwrap().clone();
    let rmse = runs.column("rmse_mm").unwrap().f64().unwrap().clone();
    let mut checked = 0;
    for (row, name) in ["nested", "simplified", "pid"].iter().enumerate() {
        // Main figures over every run that did not diverge, `ok_` ones over the ok runs.
        for (prefix, keep) in [
            (
                "",
                (|s: Option<&str>| s != Some("diverged")) as fn(Option<&str>) -> bool,
            ),
            ("ok_", |s| s == Some("ok")),
        ] {
            let mut x: Vec<f64> = (0..runs.height())
                .filter(|&i| ctrl.get(i) == Some(name) && keep(status.get(i)))
                .map(|i| rmse.get(i).unwrap())
                .collect();
            x.sort_by(f64::total_cmp);
            let count = if prefix.is_empty() {
                "n_not_diverged"
            } else {
                "n_ok"
            };
            let n_runs = summary.column(count).unwrap().i64().unwrap().get(row);
            assert_eq!(n_runs, Some(x.len() as i64), "{name} {count}");
            let get = |c: &str| {
                let c = format!("{prefix}{c}");
                summary.column(&c).unwrap().f64().unwrap().get(row).unwrap()
            };
            if x.is_empty() {
                assert!(
                    get("rmse_mm_mean").is_nan(),
                    "{name}: NaN only without runs"
                );
                continue;
            }
            if x.len() < 3 {
                continue;
            }
            checked += 1;
            let n = x.len() as f64;
            let mean = x.iter().sum::<f64>() / n;
            let sd = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            let h = (n - 1.0) * 0.9;
            let p90 = x[h.floor() as usize]
                + (h - h.floor()) * (x[h.ceil() as usize] - x[h.floor() as usize]);
            assert!(
                (get("rmse_mm_mean") - mean).abs() <= 1e-12 * mean,
                "{name} {prefix}mean"
            );
            assert!((get("rmse_mm_sd") - sd).abs() <= 1e-12 * sd, "{name} sd");
            assert!(
                (get("rmse_mm_p90") - p90).abs() <= 1e-12 * p90,
                "{name} p90"
            );
            assert_eq!(get("rmse_mm_max"), *x.last().unwrap());
            let js = &v["controllers"][row];
            assert_eq!(js["controller"], *name);
            let key = format!("{prefix}rmse_mm");
            assert!((js[&key]["mean"].as_f64().unwrap() - mean).abs() <= 1e-12 * mean);
        }
    }
    assert!(checked >= 4, "too few controllers with runs to check");
    assert_eq!(v["paired"].as_array().unwrap().len(), 3);
    for f in [
        "rmse_nested.png",
        "rmse_simplified.svg",
        "rmse_pid.png",
        "manifest.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_uncertainty_every_sample_equals_the_trace() {
    let dir = tempdir("nominal");
    let rig = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/paper_rig.toml");
    let text = std::fs::read_to_string(&rig)
        .unwrap()
        .replace("duration = 22.0", "duration = 8.0");
    let study = write_study(&dir, &text);
    let out = dir.join("out");
    let o = run(&[
        "--samples",
        "4",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    ok(&o);
    // Nothing is random: said on stderr and in the manifest.
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("warning") && err.contains("4 samples are copies"),
        "{err}"
    );
    let manifest = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    assert!(manifest.contains("copies of one run"), "{manifest}");
    let runs = read(&out.join("runs.parquet"));
    let ctrl = runs.column("controller").unwrap().str().unwrap().clone();
    let rmse = runs.column("rmse_mm").unwrap().f64().unwrap().clone();
    for name in ["nested", "simplified", "pid"] {
        let csv = dir.join(format!("{name}.csv"));
        let t = ok(&run(&[
            "trace",
            study.to_str().unwrap(),
            "--controller",
            name,
            "--out",
            csv.to_str().unwrap(),
            "--json",
        ]));
        let t: serde_json::Value = serde_json::from_str(&t).unwrap();
        let values: Vec<f64> = (0..runs.height())
            .filter(|&i| ctrl.get(i) == Some(name))
            .map(|i| rmse.get(i).unwrap())
            .collect();
        assert_eq!(values.len(), 4);
        for v in &values {
            assert_eq!(
                *v,
                t["rmse_mm"].as_f64().unwrap(),
                "{name}: a sample differs from the trace"
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn trace_replays_a_sample_of_a_run_bit_for_bit() {
    // Latin hypercube, sensor noise and a random disturbance: every sample differs.
    let dir = tempdir("replay");
    let study = write_study(&dir, STUDY);
    let s = study.to_str().unwrap();
    let out = dir.join("out");
    ok(&run(&[
        "--samples",
        "6",
        s,
        "--seed",
        "11",
        "--out",
        out.to_str().unwrap(),
    ]));
    let runs = read(&out.join("runs.parquet"));
    // Integers are stored signed; a seed's 64 bits come back with `as u64`.
    let col_u64 = |n: &str| {
        let c = runs.column(n).unwrap().i64().unwrap().clone();
        (0..runs.height())
            .map(|i| c.get(i).map(|v| v as u64))
            .collect::<Vec<_>>()
    };
    let (sample, noise, dist) = (
        col_u64("sample"),
        col_u64("noise_seed"),
        col_u64("disturbance_seed"),
    );
    let ctrl = runs.column("controller").unwrap().str().unwrap().clone();
    let rmse = runs.column("rmse_mm").unwrap().f64().unwrap().clone();
    let mae = runs.column("mae_mm").unwrap().f64().unwrap().clone();
    let seeds: std::collections::BTreeSet<u64> = noise.iter().flatten().copied().collect();
    assert_eq!(seeds.len(), 6, "one noise seed per sample");
    for (name, i) in [("nested", 4u64), ("simplified", 0), ("pid", 5)] {
        let row = (0..runs.height())
            .find(|&r| sample[r] == Some(i) && ctrl.get(r) == Some(name))
            .unwrap();
        let csv = dir.join(format!("{name}{i}.csv"));
        let t = ok(&run(&[
            "trace",
            s,
            "--controller",
            name,
            "--sample",
            &i.to_string(),
            "--samples",
            "6",
            "--seed",
            "11",
            "--out",
            csv.to_str().unwrap(),
            "--json",
        ]));
        let t: serde_json::Value = serde_json::from_str(&t).unwrap();
        assert_eq!(t["rmse_mm"].as_f64(), rmse.get(row), "{name} sample {i}");
        assert_eq!(t["mae_mm"].as_f64(), mae.get(row), "{name} sample {i}");
        assert_eq!(t["sample"]["noise_seed"].as_u64(), noise[row]);
        assert_eq!(t["sample"]["disturbance_seed"].as_u64(), dist[row]);
    }
    // Another sample is another run; a Latin hypercube needs the run's sample count.
    let t = ok(&run(&[
        "trace",
        s,
        "--controller",
        "pid",
        "--sample",
        "1",
        "--samples",
        "6",
        "--seed",
        "11",
        "--out",
        dir.join("other.csv").to_str().unwrap(),
        "--json",
    ]));
    let t: serde_json::Value = serde_json::from_str(&t).unwrap();
    let row5 = (0..runs.height())
        .find(|&r| sample[r] == Some(5) && ctrl.get(r) == Some("pid"))
        .unwrap();
    assert_ne!(t["rmse_mm"].as_f64(), rmse.get(row5));
    let o = run(&[
        "trace",
        s,
        "--controller",
        "pid",
        "--sample",
        "1",
        "--out",
        dir.join("no.csv").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--samples N"));
    assert!(!dir.join("no.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_exits_2_and_overwrites_nothing() {
    let dir = tempdir("bad");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let rell_line = STUDY[..STUDY.find("rel = 0.1").unwrap()].lines().count();
    let rell_at = &format!("line {rell_line}, column ");
    let cases = [
        (
            STUDY.replace(
                "dist = \"uniform\", rel = 0.1",
                "dist = \"cauchy\", rel = 0.1",
            ),
            "cauchy",
        ),
        (STUDY.replace("rel = 0.1", "rel = -0.1"), "rel"),
        (format!("{STUDY}\n[uncertainty.extra]\n"), "extra"),
        // A misspelt key of a distribution is shown at its line and key.
        (STUDY.replacen("rel = 0.1", "rell = 0.1", 1), rell_at),
        (
            STUDY.replace(
                "plan = \"latin_hypercube\"",
                "from_fit = \"no-such-fit.toml\"",
            ),
            "no-such-fit.toml",
        ),
    ];
    for (text, what) in &cases {
        let study = write_study(&dir, text);
        let r = run(&["--samples", "2", study.to_str().unwrap(), "--out", o]);
        assert_eq!(
            r.status.code(),
            Some(2),
            "{what}: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        assert!(
            String::from_utf8_lossy(&r.stderr).contains(what),
            "{what} not named: {}",
            String::from_utf8_lossy(&r.stderr)
        );
        assert!(!out.join("runs.parquet").exists());
    }
    let study = write_study(&dir, STUDY);
    let s = study.to_str().unwrap();
    let r = run(&["--samples", "0", s, "--out", o]);
    assert_eq!(r.status.code(), Some(2));
    // Two study files: one per run, said plainly (clap took the second for a subcommand).
    let r = run(&["--samples", "2", s, s, "--out", o]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("one study per run, got 2"));
    // Outputs that cannot be: a file where the folder goes, a trace into a missing folder.
    let file = dir.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let r = run(&["--samples", "2", s, "--out", file.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    let t = dir.join("no-such-folder").join("t.csv");
    let r = run(&[
        "trace",
        s,
        "--controller",
        "pid",
        "--out",
        t.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    ok(&run(&["--samples", "2", s, "--out", o]));
    let before = std::fs::read(out.join("runs.parquet")).unwrap();
    let r = run(&["--samples", "3", s, "--out", o]);
    assert_eq!(
        r.status.code(),
        Some(2),
        "an earlier study's folder must be refused"
    );
    assert!(String::from_utf8_lossy(&r.stderr).contains("--force"));
    assert_eq!(
        std::fs::read(out.join("runs.parquet")).unwrap(),
        before,
        "nothing overwritten"
    );
    ok(&run(&["--samples", "3", s, "--out", o, "--force"]));
    assert_eq!(read(&out.join("runs.parquet")).height(), 9);
    // Replaced with --force by a study without `pid`: its plots go too, not left to be read
    // as the new study's.
    assert!(out.join("rmse_pid.png").exists());
    let two = write_study(&dir, &STUDY.replace("[[controller]]\nkind = \"pid\"\n", ""));
    ok(&run(&[
        "--samples",
        "2",
        two.to_str().unwrap(),
        "--out",
        o,
        "--force",
    ]));
    assert!(!out.join("rmse_pid.png").exists() && !out.join("rmse_pid.svg").exists());
    assert!(out.join("rmse_nested.svg").exists());
    // A plot's name in a fresh folder counts as an earlier result; a folder in a result file's
    // place stops the run before anything lands, even with --force.
    let fresh = dir.join("fresh");
    std::fs::create_dir_all(&fresh).unwrap();
    std::fs::write(fresh.join("rmse_nested.png"), "mine").unwrap();
    let f = fresh.to_str().unwrap();
    let r = run(&["--samples", "2", s, "--out", f]);
    assert_eq!(r.status.code(), Some(2));
    assert_eq!(
        std::fs::read_to_string(fresh.join("rmse_nested.png")).unwrap(),
        "mine"
    );
    std::fs::remove_file(fresh.join("rmse_nested.png")).unwrap();
    std::fs::create_dir_all(fresh.join("rmse_nested.png")).unwrap();
    let r = run(&["--samples", "2", s, "--out", f, "--force"]);
    assert!(!r.status.success());
    let left: Vec<_> = std::fs::read_dir(&fresh)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        left,
        vec![std::ffi::OsString::from("rmse_nested.png")],
        "nothing else written"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `rig_noise` draws its identified parameters from the bundled fit's posterior samples: the
/// runs carry each draw's parameters and Δχ², the manifest the fit file and its SHA-256.
#[test]
fn from_fit_runs_record_the_draws_and_the_fit() {
    let dir = tempdir("from-fit");
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/rig_noise.toml");
    let out = dir.join("out");
    ok(&run(&[
        "--samples",
        "4",
        study.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let runs = read(&out.join("runs.parquet"));
    for c in [
        "nu",
        "damping",
        "conductance1",
        "conductance2",
        "fit_delta_chi2",
        "mass",
    ] {
        let col = runs.column(c).unwrap().f64().unwrap().clone();
        assert_eq!(col.null_count(), 0, "{c}");
        assert!(
            (0..col.len()).all(|i| col.get(i).unwrap().is_finite()),
            "{c}"
        );
    }
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    // The generator behind the seed is named (pouch_sim::random::rng), not rand's StdRng.
    assert_eq!(manifest["rng"], "ChaCha12", "{manifest}");
    let fit = &manifest["from_fit"];
    assert!(
        fit["path"].as_str().unwrap().ends_with("shared_rig.toml"),
        "{manifest}"
    );
    assert_eq!(fit["sha256"].as_str().unwrap().len(), 64);
    assert!(
        fit["posterior"]
            .as_str()
            .unwrap()
            .ends_with("shared_rig.posterior.parquet")
    );
}
