//! End-to-end tests of `pouch-mc trace`: the real binary in a fresh temporary folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pouch-mc"))
}

fn studies() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies")
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pouch-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("pouch-mc runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `trace STUDY --controller KIND --out OUT --json`, which must succeed, and its JSON.
fn trace_json(study: &Path, controller: &str, out: &Path) -> (Output, serde_json::Value) {
    let o = run(&[
        "trace",
        study.to_str().unwrap(),
        "--controller",
        controller,
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = serde_json::from_slice(&o.stdout).unwrap();
    (o, v)
}

#[test]
fn trace_writes_the_csv_and_reports_json() {
    let dir = tempdir("json");
    let out = dir.join("trace.csv");
    let study = studies().join("paper_sim.toml");
    let (_, v) = trace_json(&study, "nested", &out);
    assert_eq!(v["controller"], "nested");
    assert_eq!(v["status"], "ok");
    let rmse = v["rmse_mm"].as_f64().unwrap();
    assert!((rmse - 0.0093).abs() / 0.0093 < 0.05, "RMSE {rmse}");
    assert!(v["mae_mm"].as_f64().unwrap() > 0.0);
    assert!((v["max_error_mm"].as_f64().unwrap() - 0.319).abs() < 0.005);
    assert!((v["bound"]["rho_mm"].as_f64().unwrap() - 8.41e-3).abs() < 1e-4);
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,x_mm,xd_mm,p1_mbar,p2_mbar,p1_cmd_mbar,p2_cmd_mbar,fd_hat_n"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 22_001, "one row per ms over 22 s");
    assert_eq!(v["rows"].as_u64().unwrap(), 22_001);
    let first: Vec<&str> = rows[0].split(',').collect();
    assert_eq!(first.len(), 8);
    assert_eq!(
        first[3].parse::<f64>().unwrap(),
        150.0,
        "starts at the calibration point"
    );
    assert_eq!(first[7], "", "no estimate before t_on");
    let at_on: Vec<&str> = rows[4000].split(',').collect();
    assert_eq!(at_on[0].parse::<f64>().unwrap(), 4.0);
    assert!(at_on[7].parse::<f64>().is_ok(), "estimate from t_on on");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn digital_trace_has_one_row_per_update_and_a_table() {
    let dir = tempdir("table");
    let out = dir.join("rig.csv");
    let study = studies().join("paper_rig.toml");
    let o = run(&[
        "trace",
        study.to_str().unwrap(),
        "--controller",
        "pid",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8(o.stdout).unwrap();
    for key in [
        "status",
        "RMSE",
        "MAE",
        "max |e|",
        "peak P1",
        "at a clamp",
        "§8 bound",
    ] {
        assert!(table.contains(key), "{key} missing from:\n{table}");
    }
    let rows = std::fs::read_to_string(&out).unwrap().lines().count() - 1;
    assert_eq!(rows, 2201, "100 Hz over 22 s");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_studies_exit_2_name_the_key_and_write_nothing() {
    let dir = tempdir("bad");
    let out = dir.join("trace.csv");
    let cases = [
        (
            "[run]\ndurration = 3.0\n[[controller]]\nkind = \"pid\"\n",
            "durration",
        ),
        (
            "[run]\nduration = -3.0\n[[controller]]\nkind = \"pid\"\n",
            "duration",
        ),
        (
            "[run]\nduration = \"long\"\n[[controller]]\nkind = \"pid\"\n",
            "duration",
        ),
        (
            "[run]\ntime = \"digital\"\n[digital]\nts = 0.0\n[[controller]]\nkind = \"pid\"\n",
            "ts",
        ),
        ("[[controller]]\nkind = \"lqr\"\n", "lqr"),
        // Milliseconds written as seconds: 10 s sampling of a 22 s run is refused.
        (
            "[run]\ntime = \"digital\"\n[digital]\nts = 10\n[[controller]]\nkind = \"pid\"\n",
            "not a plausible sampling period",
        ),
        (
            "[run]\ntime = \"digital\"\nduration = 5.0\nt_on = 1.0\n[digital]\nts = 0.6\n[[controller]]\nkind = \"pid\"\n",
            "ts",
        ),
        // Parts the trace does not run are checked too: a Monte-Carlo run would refuse them.
        (
            "[[controller]]\nkind = \"pid\"\n[uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 2.0 }\n",
            "damping",
        ),
        (
            "[[controller]]\nkind = \"pid\"\n[sweep]\nzeta = [0.1, 0.2]\n",
            "zeta",
        ),
    ];
    for (i, (text, key)) in cases.iter().enumerate() {
        let study = dir.join(format!("bad{i}.toml"));
        std::fs::write(&study, text).unwrap();
        let o = run(&[
            "trace",
            study.to_str().unwrap(),
            "--controller",
            "pid",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "case {i}: {}", stderr(&o));
        let msg = stderr(&o);
        assert!(
            msg.contains(&format!("bad{i}.toml")),
            "file not named: {msg}"
        );
        assert!(msg.contains(key), "key {key} not named: {msg}");
        assert!(!out.exists(), "case {i} left an output file");
    }
    // A controller the study does not have.
    let o = run(&[
        "trace",
        studies().join("paper_sim.toml").to_str().unwrap(),
        "--controller",
        "lqr",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("lqr"));
    assert_eq!(
        std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .path()
                    .extension()
                    .is_some_and(|x| x == "csv")
            })
            .count(),
        0
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_digital_table_in_a_continuous_study_is_warned_about() {
    let dir = tempdir("ignored");
    let study = dir.join("s.toml");
    std::fs::write(
        &study,
        "[run]\nduration = 6.0\n[digital]\nts = 0.01\n[[controller]]\nkind = \"pid\"\n",
    )
    .unwrap();
    let (o, v) = trace_json(&study, "pid", &dir.join("t.csv"));
    assert!(stderr(&o).contains("warning: "), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("[digital] is ignored"),
        "{}",
        stderr(&o)
    );
    assert_eq!(v["time"], "continuous");
    assert!(
        v["warnings"][0]
            .as_str()
            .unwrap()
            .contains("continuous time")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_existing_output_is_kept_unless_forced() {
    let dir = tempdir("force");
    let out = dir.join("trace.csv");
    std::fs::write(&out, "earlier results\n").unwrap();
    let study = studies().join("paper_rig.toml");
    let args = [
        "trace",
        study.to_str().unwrap(),
        "--controller",
        "simplified",
        "--out",
        out.to_str().unwrap(),
    ];
    let o = run(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "earlier results\n");
    let mut forced = args.to_vec();
    forced.push("--force");
    let o = run(&forced);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&out).unwrap().starts_with("t_s,"));
    std::fs::remove_dir_all(&dir).unwrap();
}
