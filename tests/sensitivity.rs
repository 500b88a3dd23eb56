//! End-to-end tests of `pouch-mc sensitivity`: the real binary, fresh folders.

mod cli;

use std::path::{Path, PathBuf};

use cli::{ok, read, run, tempdir};
use pouch_parquet::prelude::DataFrame;
use serde_json::Value;

/// The rig at 100 Hz with a 0.01 mm encoder and 14-bit pressure codes: damping ±30 %, four other
/// plant parameters ±1 %. (κ1 and κ2 are left out: ±1 % of either moves `simplified`'s RMSE
/// more than ±30 % of the damping does — measured ST ≈ 0.5 each against 0.3 — so they would
/// make another study.)
fn study(duration: f64) -> String {
    format!(
        r#"
[run]
duration = {duration}
t_on = 2.0
trajectory = "cubic"
time = "digital"
disturbance = "none"
[digital]
ts = 0.01
position_step = 0.01
pressure_bits = 14
pressure_range = 1034.0
[uncertainty.plant]
damping = {{ dist = "uniform", rel = 0.3 }}
nu = {{ dist = "uniform", rel = 0.01 }}
mass = {{ dist = "uniform", rel = 0.01 }}
conductance1 = {{ dist = "uniform", rel = 0.01 }}
conductance2 = {{ dist = "uniform", rel = 0.01 }}
[[controller]]
kind = "simplified"
[[controller]]
kind = "pid"
"#
    )
}

fn write_study(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("study.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// One row of `sensitivity.parquet`.
struct Row {
    controller: String,
    output: String,
    input: String,
    /// s1, s1_low, s1_high, st, st_low, st_high; none without indices.
    v: Option<[f64; 6]>,
    /// The screening measure μ*.
    mu_star: Option<f64>,
}

fn rows(table: &DataFrame) -> Vec<Row> {
    let text = |c: &str| table.column(c).unwrap().str().unwrap().clone();
    let (controller, output, input) = (text("controller"), text("output"), text("input"));
    let cols: Vec<_> = ["s1", "s1_low", "s1_high", "st", "st_low", "st_high"]
        .iter()
        .map(|c| table.column(c).unwrap().f64().unwrap().clone())
        .collect();
    let mu_star = table.column("mu_star").unwrap().f64().unwrap().clone();
    (0..table.height())
        .map(|i| Row {
            controller: controller.get(i).unwrap().into(),
            output: output.get(i).unwrap().into(),
            input: input.get(i).unwrap().into(),
            v: cols[0]
                .get(i)
                .map(|_| std::array::from_fn(|k| cols[k].get(i).unwrap())),
            mu_star: mu_star.get(i),
        })
        .collect()
}

#[test]
fn damping_drives_simplified_rmse_and_the_indices_add_up() {
    let dir = tempdir("sens-damping");
    let s = write_study(&dir, &study(8.0));
    let out = dir.join("out");
    let table = ok(&run(&[
        "sensitivity",
        s.to_str().unwrap(),
        "--samples",
        "128",
        "--bootstrap",
        "500",
        "--out",
        out.to_str().unwrap(),
    ]));
    let frame = read(&out.join("sensitivity.parquet"));
    let names: Vec<String> = frame
        .get_column_names()
        .iter()
        .map(|c| c.to_string())
        .collect();
    assert_eq!(
        names,
        [
            "controller",
            "controller_position",
            "output",
            "input",
            "s1",
            "s1_low",
            "s1_high",
            "st",
            "st_low",
            "st_high",
            "mu_star",
            "sigma",
            "n",
            "note"
        ]
    );
    let rows = rows(&frame);
    // 2 controllers × 4 outputs × 5 inputs.
    assert_eq!(rows.len(), 40);
    let damping = rows
        .iter()
        .find(|r| r.controller == "simplified" && r.output == "rmse_mm" && r.input == "damping")
        .and_then(|r| r.v)
        .unwrap();
    assert!(damping[3] > 0.8, "ST of damping: {damping:?}");
    assert!(damping[1] > 0.5, "S1 of damping: {damping:?}");
    // The screening measure ranks damping first too.
    let simplified_rmse = || {
        rows.iter()
            .filter(|r| r.controller == "simplified" && r.output == "rmse_mm")
    };
    let top = simplified_rmse()
        .max_by(|a, b| a.mu_star.unwrap().total_cmp(&b.mu_star.unwrap()))
        .unwrap();
    assert_eq!(top.input, "damping");
    for r in &rows {
        let Some(v) = r.v else { continue };
        // S1 ≤ ST within their intervals, and each interval holds its estimate.
        assert!(
            v[1] <= v[5],
            "{} {} {}: {v:?}",
            r.controller,
            r.output,
            r.input
        );
        assert!(
            v[1] <= v[0] && v[0] <= v[2] && v[4] <= v[3] && v[3] <= v[5],
            "{v:?}"
        );
    }
    for c in ["simplified", "pid"] {
        for o in ["rmse_mm", "mae_mm", "peak_mbar"] {
            let low: Option<f64> = rows
                .iter()
                .filter(|r| r.controller == c && r.output == o)
                .map(|r| r.v.map(|v| v[1]))
                .sum();
            if let Some(low) = low {
                assert!(
                    low <= 1.0,
                    "Σ S1 > 1 beyond its intervals for {c} {o}: {low}"
                );
            }
        }
    }
    assert_eq!(
        read(&out.join("sensitivity_runs.parquet")).height(),
        128 * 7 * 2
    );
    for f in [
        "sensitivity_simplified.png",
        "sensitivity_pid.svg",
        "manifest.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // The table on stdout says the same.
    let line = table
        .lines()
        .skip_while(|l| !l.starts_with("simplified (1), rmse_mm"))
        .find(|l| l.trim_start().starts_with("damping"))
        .unwrap();
    assert!(line.contains(&format!("{:.3}", damping[3])), "{line}");
}

#[test]
fn indices_do_not_depend_on_threads_and_shards_merge_into_the_whole() {
    let dir = tempdir("sens-repro");
    let s = write_study(&dir, &study(4.0));
    let s = s.to_str().unwrap();
    let out = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let analysis = |extra: &[&str]| {
        let mut args = vec!["sensitivity", s, "--samples", "16", "--bootstrap", "100"];
        args.extend_from_slice(extra);
        ok(&run(&args))
    };
    let json: Value = serde_json::from_str(&analysis(&[
        "--out",
        &out("one"),
        "--threads",
        "1",
        "--json",
    ]))
    .unwrap();
    analysis(&["--out", &out("two"), "--threads", "2"]);
    analysis(&["--out", &out("s0"), "--shard", "0/2"]);
    let shard = analysis(&["--out", &out("s1"), "--shard", "1/2", "--threads", "1"]);
    assert!(shard.contains("merge the shards"), "{shard}");
    assert!(!Path::new(&out("s1")).join("sensitivity.parquet").exists());
    ok(&run(&[
        "merge",
        &out("s0"),
        &out("s1"),
        "--out",
        &out("merged"),
    ]));
    let one = read(&dir.join("one/sensitivity.parquet"));
    // --json holds the table's rows.
    let indices = json["indices"].as_array().unwrap();
    assert_eq!(indices.len(), one.height());
    let st = one.column("st").unwrap().f64().unwrap().clone();
    for (i, r) in indices.iter().enumerate() {
        assert_eq!(r["st"].as_f64(), st.get(i), "{r}");
    }
    assert!(json["provenance"]["study_text"].is_null());
    assert_eq!(json["provenance"]["base_samples"], 16);
    for other in ["two", "merged"] {
        assert!(
            one.equals_missing(&read(&dir.join(other).join("sensitivity.parquet"))),
            "{other}"
        );
        assert!(
            read(&dir.join("one/sensitivity_runs.parquet"))
                .equals_missing(&read(&dir.join(other).join("sensitivity_runs.parquet"))),
            "{other}"
        );
    }
    // A merge with a shard missing is refused.
    let o = run(&["merge", &out("s0"), "--out", &out("half")]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bad_input_exits_2_and_overwrites_nothing() {
    let dir = tempdir("sens-bad");
    let s = write_study(&dir, &study(4.0));
    let s = s.to_str().unwrap();
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    for (args, what) in [
        (vec!["--samples", "1"], "between 2 and 65536"),
        (vec!["--samples", "100000"], "between 2 and 65536"),
        (vec![], "--samples N or [sensitivity] samples"),
        (vec!["--samples", "8", "--bootstrap", "0"], "--bootstrap"),
    ] {
        let mut all = vec!["sensitivity", s, "--out", o];
        all.extend(args);
        let r = run(&all);
        let msg = String::from_utf8_lossy(&r.stderr);
        assert_eq!(r.status.code(), Some(2), "{what}: {msg}");
        assert!(msg.contains(what), "{what}: {msg}");
    }
    let grouped = write_study(
        &dir,
        &format!(
            "{}\n[sensitivity.groups]\nflow = [\"conductance3\"]\n",
            study(4.0)
        ),
    );
    let r = run(&[
        "sensitivity",
        grouped.to_str().unwrap(),
        "--samples",
        "8",
        "--out",
        o,
    ]);
    let msg = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains("[sensitivity.groups.flow] `conductance3` is not an input"),
        "{msg}"
    );
    assert!(!out.join("sensitivity.parquet").exists(), "nothing written");
    // An earlier analysis is not replaced without --force.
    let s = write_study(&dir, &study(4.0));
    let s = s.to_str().unwrap();
    ok(&run(&[
        "sensitivity",
        s,
        "--samples",
        "4",
        "--bootstrap",
        "10",
        "--out",
        o,
    ]));
    let before = std::fs::read(out.join("sensitivity.parquet")).unwrap();
    let r = run(&["sensitivity", s, "--samples", "8", "--out", o]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--force"));
    assert_eq!(
        std::fs::read(out.join("sensitivity.parquet")).unwrap(),
        before
    );
}

#[test]
fn the_disturbance_realisation_is_an_input_and_pid_ignores_pressure_noise() {
    // A random ±0.2 N disturbance, 0.5 mbar pressure-sensor noise, damping ±1 %: the
    // disturbance's realisation makes the error. PID reads only the position, so the pressure
    // sensors' noise cannot move its error at all: f(AB^noise) = f(A) run by run.
    let dir = tempdir("sens-disturbance");
    let text = r#"
[run]
duration = 6.0
t_on = 2.0
trajectory = "cubic"
time = "digital"
disturbance = "random"
disturbance_amplitude = 0.2
disturbance_rate = 0.2
disturbance_spacing = 0.5
[digital]
position_step = 0.01
pressure_bits = 14
pressure_range = 1034.0
pressure_noise = 0.5
[uncertainty.plant]
damping = { dist = "uniform", rel = 0.01 }
[[controller]]
kind = "simplified"
[[controller]]
kind = "pid"
"#;
    let s = write_study(&dir, text);
    let out = dir.join("out");
    ok(&run(&[
        "sensitivity",
        s.to_str().unwrap(),
        "--samples",
        "64",
        "--bootstrap",
        "200",
        "--out",
        out.to_str().unwrap(),
    ]));
    let rows = rows(&read(&out.join("sensitivity.parquet")));
    let get = |c: &str, i: &str| {
        rows.iter()
            .find(|r| r.controller == c && r.output == "rmse_mm" && r.input == i)
            .and_then(|r| r.v)
            .unwrap()
    };
    for c in ["simplified", "pid"] {
        let (dist, damping) = (get(c, "disturbance"), get(c, "damping"));
        assert!(
            dist[3] > 0.8 && dist[4] > 10.0 * damping[5],
            "{c}: {dist:?} {damping:?}"
        );
    }
    assert_eq!(get("pid", "noise")[3], 0.0);
}
