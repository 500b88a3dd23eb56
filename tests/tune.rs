//! End-to-end tests of `pouch-mc tune`: robust gains on the rig, validated on fresh samples.

mod cli;

use std::path::Path;

use cli::{ok, read, run, tempdir};

fn bundled(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../studies")
        .join(name)
        .display()
        .to_string()
}

/// The bundled rig study at 100 Hz: the tuned `simplified` and `pid` are no worse than the
/// Table 2 gains on the fresh samples (4N, another seed stream) by the validated p95 RMSE,
/// and meet the chance constraint there (lower Clopper–Pearson bound ≥ 0.95). N = 72, the
/// least sample count whose all-ok outcome can meet the constraint; a budget of 30 candidates.
#[test]
fn tuned_simplified_and_pid_are_no_worse_than_table_2_on_fresh_samples() {
    let dir = tempdir("rig");
    let study = bundled("tune_rig.toml");
    for kind in ["simplified", "pid"] {
        let out = dir.join(kind);
        let text = ok(&run(&[
            "tune",
            &study,
            "--controller",
            kind,
            "--samples",
            "72",
            "--budget",
            "30",
            "--out",
            out.to_str().unwrap(),
            "--json",
        ]));
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let c = &v["controllers"][0];
        assert_eq!(c["controller"], kind);
        let (w, b) = (&c["validated_winner"], &c["validated_baseline"]);
        assert_eq!(w["n"], 288, "validated on 4N fresh samples");
        let p95 = |f: &serde_json::Value| f["objective_mm"].as_f64().unwrap();
        assert!(
            p95(w) <= p95(b),
            "{kind}: tuned p95 {} > Table 2's {}",
            p95(w),
            p95(b)
        );
        let low = w["fraction_ok_ci"][0].as_f64().unwrap();
        assert!(low >= 0.95, "{kind}: lower bound {low}");
        assert_eq!(c["verdict"], "improves");
        // The paired comparison on the same fresh samples agrees in sign.
        assert!(c["paired"]["mean_rmse_diff_mm"].as_f64().unwrap() <= 0.0);
        // The outputs: every candidate, the two validation rows, a pasteable block.
        let df = read(&out.join("tune.parquet"));
        assert_eq!(df.height(), c["evaluations"].as_u64().unwrap() as usize + 2);
        for col in [
            "objective_mm",
            "fraction_ok_low",
            "rmse_p95_mm",
            "n_ok",
            "n_diverged",
            "spectral_radius",
            "pruned",
        ] {
            assert!(df.column(col).is_ok(), "{col}");
        }
        let best = std::fs::read_to_string(out.join("best.toml")).unwrap();
        let block = &best[best.find("[[controller]]").unwrap()..];
        let pasted: toml::Table = toml::from_str(block).unwrap();
        let spec = &pasted["controller"].as_array().unwrap()[0];
        assert_eq!(spec["kind"].as_str(), Some(kind));
        for (gain, value) in c["winner"].as_object().unwrap() {
            assert_eq!(spec[gain.as_str()].as_float(), value.as_f64(), "{gain}");
        }
        for f in ["search", "validation"] {
            assert!(out.join(format!("{f}_{kind}.png")).exists());
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn same_seed_same_result_for_any_thread_count() {
    let dir = tempdir("threads");
    let study = bundled("tune_rig.toml");
    let mut tables = Vec::new();
    for threads in ["1", "2", "3"] {
        let out = dir.join(threads);
        ok(&run(&[
            "tune",
            &study,
            "--controller",
            "pid",
            "--samples",
            "72",
            "--budget",
            "6",
            "--threads",
            threads,
            "--out",
            out.to_str().unwrap(),
        ]));
        tables.push((
            read(&out.join("tune.parquet")),
            std::fs::read_to_string(out.join("best.toml")).unwrap(),
        ));
    }
    for t in &tables[1..] {
        assert!(t.0.equals_missing(&tables[0].0), "tune.parquet differs");
        assert_eq!(t.1, tables[0].1, "best.toml differs");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

const BASE: &str = "[run]\ntime = \"digital\"\n[[controller]]\nkind = \"simplified\"\n[[controller]]\nkind = \"pid\"\n";

#[test]
fn bad_tune_tables_exit_2_naming_file_table_and_key_and_write_nothing() {
    let dir = tempdir("bad");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let study = dir.join("bad.toml");
    let s = study.to_str().unwrap();
    for (tune, table, key) in [
        (
            "[tune.simplified]\nkp = [0.1, 1.0]\n",
            "[tune.simplified]",
            "`kp`",
        ),
        (
            "[tune.simplified]\nk1 = [2000, 20]\n",
            "[tune.simplified]",
            "`k1`",
        ),
        (
            "[tune.simplified]\nalpha = [0, 400]\n",
            "[tune.simplified]",
            "`alpha`",
        ),
        ("[tune.pid]\nki = [-0.1, 0.5]\n", "[tune.pid]", "`ki`"),
        ("[tune.pid]\nkd = 0.02\n", "[tune.pid]", "no gains to tune"),
        ("[tune]\nbudget = 5\n", "[tune]", "no controller gains"),
        (
            "[tune]\nmin_fraction_ok = 1.5\n[tune.pid]\nkd = [0.001, 0.05]\n",
            "[tune]",
            "`min_fraction_ok`",
        ),
        ("[tune.lqr]\nk = [1, 2]\n", "[tune.lqr]", "lqr"),
    ] {
        std::fs::write(&study, format!("{BASE}{tune}")).unwrap();
        let r = run(&["tune", s, "--samples", "72", "--out", o]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{tune}: {err}");
        assert!(
            err.contains(&format!("{s}: {table}")) && err.contains(key),
            "{tune}: {err}"
        );
        assert!(!out.exists(), "{tune}: something was written");
    }
    // Too few samples for the constraint to be met at all, a controller without a table.
    std::fs::write(&study, format!("{BASE}[tune.pid]\nkd = [0.001, 0.05]\n")).unwrap();
    let r = run(&["tune", s, "--samples", "50", "--out", o]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--samples 72"));
    let r = run(&["tune", s, "--controller", "simplified", "--out", o]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("[tune.simplified]"));
    assert!(!out.exists());
    // An earlier tuning is kept unless --force.
    let args = ["tune", s, "--samples", "72", "--budget", "2", "--out", o];
    ok(&run(&args));
    let before = std::fs::read(out.join("best.toml")).unwrap();
    let r = run(&args);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--force"));
    assert_eq!(std::fs::read(out.join("best.toml")).unwrap(), before);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `nested` at 100 Hz, whose linearised loop is unstable over most of its gains (ρ 1.65–2.0
/// on the map's grid): with `prune_rho`, the candidates above it are not simulated, and the
/// table and the parquet say which.
#[test]
fn candidates_above_prune_rho_are_not_simulated_and_are_reported() {
    let dir = tempdir("prune");
    let text = std::fs::read_to_string(bundled("tune_rig.toml"))
        .unwrap()
        .replace("starts = 6", "starts = 6\nprune_rho = 1.2");
    let study = dir.join("prune.toml");
    std::fs::write(&study, text).unwrap();
    let out = dir.join("out");
    let table = ok(&run(&[
        "tune",
        study.to_str().unwrap(),
        "--controller",
        "nested",
        "--samples",
        "72",
        "--budget",
        "8",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(
        table.contains("pruned (predicted ρ > 1.2, not simulated)"),
        "{table}"
    );
    let df = read(&out.join("tune.parquet"));
    let stage = df.column("stage").unwrap().str().unwrap();
    let pruned = df.column("pruned").unwrap().bool().unwrap();
    let rho = df.column("spectral_radius").unwrap().f64().unwrap();
    let n = df.column("n").unwrap().i64().unwrap();
    let mut count = 0;
    for i in (0..df.height()).filter(|&i| stage.get(i) == Some("search")) {
        let p = pruned.get(i).unwrap();
        assert_eq!(p, rho.get(i).unwrap() > 1.2, "row {i}");
        assert_eq!(
            n.get(i).unwrap() == 0,
            p,
            "row {i}: a pruned candidate is not run"
        );
        count += p as usize;
    }
    assert!(count > 0, "nothing pruned");
    std::fs::remove_dir_all(&dir).unwrap();
}
