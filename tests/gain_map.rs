//! End-to-end tests of `pouch-mc` on a study with `[sweep]`: the gain-limit map.

mod cli;

use cli::{ok, read, run, tempdir};
use pouch_parquet::prelude::DataFrame;

/// The rig of paper_rig.toml with ±10 % on c and M, over cells chosen on both sides of the
/// limits (measured with 200 samples per cell in studies/gain_limits.toml).
const STUDY: &str = r#"
[run]
time = "digital"
[uncertainty]
plan = "latin_hypercube"
[uncertainty.plant]
damping = { dist = "uniform", rel = 0.1 }
mass = { dist = "uniform", rel = 0.1 }
[[controller]]
kind = "nested"
[[controller]]
kind = "simplified"
[[controller]]
kind = "pid"
[sweep]
ts = [0.01, 0.02]
[sweep.nested]
alpha = [10.0]
[sweep.simplified]
alpha = [10.0]
[sweep.pid]
kd = [0.005, 0.02]
"#;

fn column_f64(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    let c = df.column(name).unwrap().f64().unwrap();
    (0..df.height()).map(|i| c.get(i)).collect()
}

fn verdicts(df: &DataFrame) -> Vec<bool> {
    let c = df.column("cell_ok").unwrap().bool().unwrap();
    (0..df.height()).map(|i| c.get(i).unwrap()).collect()
}

#[test]
fn the_map_has_its_columns_and_its_verdicts_hold_with_four_times_the_samples() {
    let dir = tempdir("n4n");
    let study = dir.join("map.toml");
    std::fs::write(&study, STUDY).unwrap();
    let small = dir.join("n");
    let large = dir.join("4n");
    let s = study.to_str().unwrap();
    ok(&run(&[
        "--samples",
        "6",
        s,
        "--out",
        small.to_str().unwrap(),
    ]));
    let text = ok(&run(&[
        "--samples",
        "24",
        s,
        "--out",
        large.to_str().unwrap(),
    ]));
    assert!(text.contains("gain limits"), "{text}");
    let a = read(&small.join("gain_map.parquet"));
    let b = read(&large.join("gain_map.parquet"));
    assert_eq!(a.height(), 2 + 2 + 4, "nested 2, simplified 2, pid 4 cells");
    for col in [
        "controller",
        "ts",
        "alpha",
        "kd",
        "fraction_ok",
        "fraction_ok_low",
        "fraction_ok_high",
        "rmse_p50_mm",
        "rmse_p95_mm",
        "oscillation_hz",
        "spectral_radius",
        "predicted_stable",
        "agreement",
        "conditions_met",
        "note",
    ] {
        assert!(a.column(col).is_ok(), "gain_map.parquet lacks {col}");
    }
    // The same cells, in the same order, with the same verdicts; the intervals overlap.
    assert_eq!(column_f64(&a, "ts"), column_f64(&b, "ts"));
    assert_eq!(verdicts(&a), verdicts(&b), "N and 4N disagree");
    let (lo_a, hi_a) = (
        column_f64(&a, "fraction_ok_low"),
        column_f64(&a, "fraction_ok_high"),
    );
    let (lo_b, hi_b) = (
        column_f64(&b, "fraction_ok_low"),
        column_f64(&b, "fraction_ok_high"),
    );
    for i in 0..a.height() {
        assert!(
            lo_a[i].unwrap() <= hi_b[i].unwrap() && lo_b[i].unwrap() <= hi_a[i].unwrap(),
            "cell {i}: intervals do not overlap"
        );
    }
    // Known verdicts at 100 Hz: (25) chatters between the clamps, (33) tracks, the PID
    // tracks with kd = 0.005 and oscillates with kd = 0.02 (0.01 mm encoder).
    let v = verdicts(&b);
    assert_eq!(v, vec![false, false, true, true, true, true, false, false]);
    let n_osc = b.column("n_oscillating").unwrap().i64().unwrap().get(0);
    assert_eq!(
        n_osc,
        Some(24),
        "nested at 100 Hz oscillates in every sample"
    );
    let limits = read(&large.join("gain_limits.parquet"));
    for col in [
        "ok_low",
        "ok_high",
        "ok_ranges",
        "fails_inside",
        "fails_below",
        "fails_above",
        "predicted_ok_high",
        "verdict",
    ] {
        assert!(
            limits.column(col).is_ok(),
            "gain_limits.parquet lacks {col}"
        );
    }
    // pid's kd at ts = 0.01: 0.005 ok, 0.02 oscillates — ok only at 0.005, fails above.
    let gain = limits.column("gain").unwrap().str().unwrap().clone();
    let ts = column_f64(&limits, "ts");
    let row = (0..limits.height())
        .find(|&i| gain.get(i) == Some("kd") && ts[i] == Some(0.01))
        .unwrap();
    assert_eq!(column_f64(&limits, "ok_high")[row], Some(0.005));
    let flag = |c: &str| limits.column(c).unwrap().bool().unwrap().get(row);
    assert_eq!(flag("fails_above"), Some(true));
    assert_eq!(flag("fails_inside"), Some(false));
    for f in ["map_1_nested.png", "map_2_simplified.svg", "map_3_pid.png"] {
        assert!(large.join(f).exists(), "{f} missing");
    }
    // An earlier map is not overwritten without --force.
    let again = run(&["--samples", "6", s, "--out", small.to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
}

#[test]
fn bad_sweeps_are_user_errors_and_write_nothing() {
    let dir = tempdir("bad");
    for (i, bad) in [
        "[sweep]\nzeta = [1.0]\n",
        "[sweep]\nts = [0.01, -0.01]\n",
        "[sweep.pid]\nalpha = [1.0]\n",
        "[sweep]\nts = \"fast\"\n",
    ]
    .iter()
    .enumerate()
    {
        let study = dir.join(format!("bad{i}.toml"));
        std::fs::write(
            &study,
            format!("[run]\ntime = \"digital\"\n[[controller]]\nkind = \"pid\"\n{bad}"),
        )
        .unwrap();
        let out = dir.join(format!("out{i}"));
        let o = run(&[
            "--samples",
            "2",
            study.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("[sweep]") && err.contains("bad"), "{err}");
        assert!(!out.join("gain_map.parquet").exists());
    }
}

#[test]
fn a_controller_the_sweep_gives_no_axis_runs_once_and_gets_no_heatmap() {
    // Regression (issue 15): these sweeps panicked in heatmap.rs.
    let dir = tempdir("noaxis");
    let base = "[run]\nduration = 6.0\nt_on = 1.0\ntrajectory_start = 1.0\ntime = \"digital\"\n[[controller]]\nkind = \"simplified\"\n[[controller]]\nkind = \"pid\"\n";
    for (i, sweep) in [
        "[sweep.1]\nalpha = [5.0, 10.0]\n",
        "[sweep]\nalpha = [5.0, 10.0]\n",
    ]
    .iter()
    .enumerate()
    {
        let study = dir.join(format!("s{i}.toml"));
        std::fs::write(&study, format!("{base}{sweep}")).unwrap();
        let out = dir.join(format!("out{i}"));
        let text = ok(&run(&[
            "--samples",
            "1",
            study.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]));
        let map = read(&out.join("gain_map.parquet"));
        assert_eq!(
            map.height(),
            3,
            "two simplified cells and pid's one: {text}"
        );
        assert!(out.join("map_1_simplified.png").exists());
        let pid_maps = std::fs::read_dir(&out)
            .unwrap()
            .filter(|e| {
                let name = e.as_ref().unwrap().file_name();
                name.to_string_lossy().starts_with("map_2_")
            })
            .count();
        assert_eq!(pid_maps, 0);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
