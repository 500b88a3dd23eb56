//! End-to-end tests of `pouch-id`: the real binary on the shared recordings and on synthetic
//! round trips.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pouch-id"))
        .args(args)
        .output()
        .expect("pouch-id runs")
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pouch-id-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The reference recordings (a copy of `../shared/data`, carried so that the suite needs nothing
/// outside the repository).
fn shared(file: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../datasets/reference")
        .join(file)
        .to_str()
        .unwrap()
        .to_string()
}

fn fit_json(args: &[&str]) -> serde_json::Value {
    let o = run(args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Every parameter holds its true value inside its 95 % interval, or is flagged.
fn check_against(v: &serde_json::Value, truth: &[(&str, f64)]) {
    for p in v["parameters"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        let Some((_, t)) = truth.iter().find(|(n, _)| *n == name) else {
            continue;
        };
        let (lo, hi) = (
            p["ci95"][0].as_f64().unwrap(),
            p["ci95"][1].as_f64().unwrap(),
        );
        let inside = lo <= *t && *t <= hi;
        let verdict = p["verdict"].as_str().unwrap();
        let closed =
            p["ci95_closed"][0].as_bool().unwrap() && p["ci95_closed"][1].as_bool().unwrap();
        assert_eq!(
            verdict == "identifiable",
            p["identifiable"].as_bool().unwrap(),
            "{name}: {verdict}"
        );
        assert!(
            verdict != "only_in_combination" || closed,
            "{name}: only in combination with an open profile"
        );
        assert!(
            inside || !p["identifiable"].as_bool().unwrap(),
            "{name}: truth {t} outside [{lo}, {hi}] yet called identifiable"
        );
    }
}

#[test]
fn shared_recordings_recover_the_truth_or_say_they_cannot() {
    let truth = [
        ("nu", 4.2),
        ("damping", 80.0),
        ("conductance1", 6.418214e-11),
        ("conductance2", 4.361117e-11),
    ];
    let (up, down) = (shared("step_up.csv"), shared("step_down.csv"));
    let dir = tempdir("report");
    let report = dir.join("report");
    let v = fit_json(&[
        "fit",
        &up,
        &down,
        "--json",
        "--starts",
        "2",
        "--report",
        report.to_str().unwrap(),
    ]);
    check_against(&v, &truth);
    for f in [
        "residuals.parquet",
        "overlay_1_step_up.png",
        "overlay_2_step_down.svg",
        "profile_nu.png",
        "profile_conductance2.svg",
    ] {
        assert!(report.join(f).exists(), "{f} missing");
    }
    // A report is not overwritten without --force: exit 2 before any fitting.
    let again = run(&["fit", &up, "--report", report.to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(2));
    // The position matches the recording to the noise level (0.01 mm encoder: q/√12 = 0.0029).
    for (ch, rmse) in v["channel_rmse"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c[0].as_str().unwrap().to_string(), c[1].as_f64().unwrap()))
    {
        if ch.ends_with("x_mm") {
            assert!(rmse < 0.004, "{ch}: {rmse}");
        } else {
            assert!(rmse < 0.6, "{ch}: {rmse} mbar against σ = 0.5");
        }
    }
    assert_eq!(v["correlation"].as_array().unwrap().len(), 4);
    // The position channel alone, and its verdicts.
    let p = fit_json(&[
        "fit",
        &up,
        &down,
        "--json",
        "--starts",
        "2",
        "--position-only",
    ]);
    check_against(&p, &truth);
}

#[test]
fn outputs_that_cannot_be_written_are_refused_before_the_fit() {
    let dir = tempdir("paths");
    let (report, fit) = (dir.join("report"), dir.join("fit.toml"));
    std::fs::write(&report, "a file, not a folder").unwrap();
    let up = shared("step_up.csv");
    let args = ["fit", &up, "--out", fit.to_str().unwrap(), "--report"];
    let o = run(&[&args[..], &[report.to_str().unwrap()]].concat());
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("--report"));
    assert!(!fit.exists(), "no fit file beside a refused report");
    let o = run(&["fit", &up, "--out", dir.to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let missing = dir.join("no-such-folder").join("fit.toml");
    let o = run(&["fit", &up, "--out", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("does not exist"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn one_parameter_fits_have_profiles_too() {
    // Its profile holds the only parameter fixed: a fit with nothing free (it used to panic).
    let up = shared("step_up.csv");
    let v = fit_json(&["fit", &up, "--json", "--starts", "2", "--fit", "nu"]);
    let params = v["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 1);
    let (lo, hi) = (
        params[0]["ci95"][0].as_f64().unwrap(),
        params[0]["ci95"][1].as_f64().unwrap(),
    );
    let estimate = params[0]["estimate"].as_f64().unwrap();
    assert!(
        lo < estimate && estimate < hi,
        "[{lo}, {hi}] around {estimate}"
    );
}

#[test]
fn grid_search_over_nu_finds_the_truth_when_the_rest_is_true() {
    // The article's method: ν alone on a grid, everything else fixed — here at the truth.
    let dir = tempdir("grid");
    let truth = dir.join("truth.toml");
    std::fs::write(
        &truth,
        "damping = 80.0\nconductance1 = 6.418214e-11\nconductance2 = 4.361117e-11\n",
    )
    .unwrap();
    let out = dir.join("grid");
    let o = run(&[
        "grid",
        &shared("step_up.csv"),
        &shared("step_down.csv"),
        "--param",
        "nu",
        "--from",
        "3",
        "--to",
        "5.4",
        "--step",
        "0.2",
        "--params",
        truth.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let best = v["best"].as_f64().unwrap();
    assert!((best - 4.2).abs() < 0.21, "grid best ν = {best}, truth 4.2");
    assert_eq!(v["points"].as_array().unwrap().len(), 13);
    for f in ["grid.parquet", "grid.png", "grid.svg"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let bad = run(&[
        "grid",
        &shared("step_up.csv"),
        "--param",
        "nu",
        "--from",
        "2",
        "--to",
        "1",
        "--step",
        "0.1",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    // An unknown parameter is named with the option it came from.
    let bad = run(&[
        "grid",
        &shared("step_up.csv"),
        "--param",
        "nuu",
        "--from",
        "1",
        "--to",
        "2",
        "--step",
        "0.5",
    ]);
    assert_eq!(bad.status.code(), Some(2));
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(e.contains("--param: unknown parameter `nuu`"), "{e}");
}

#[test]
fn direction_dependent_conductances_are_recovered() {
    let dir = tempdir("directional");
    let truth = dir.join("truth.toml");
    std::fs::write(
        &truth,
        "nu = 4.2\ndamping = 80.0\nconductance1 = 6.4e-11\nconductance2 = 4.4e-11\nconductance1_out = 3.2e-11\nconductance2_out = 8.0e-11\n",
    )
    .unwrap();
    let base = dir.join("base.toml");
    std::fs::write(&base, "nu = 4.2\ndamping = 80.0\n").unwrap();
    let (up, down) = (dir.join("up.csv"), dir.join("down.csv"));
    for (file, step, seed) in [(&up, "30,350", "1"), (&down, "350,30", "2")] {
        let o = run(&[
            "simulate",
            "--params",
            truth.to_str().unwrap(),
            "--step",
            step,
            "--seed",
            seed,
            "--out",
            file.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let v = fit_json(&[
        "fit",
        up.to_str().unwrap(),
        down.to_str().unwrap(),
        "--params",
        base.to_str().unwrap(),
        "--fit",
        "conductance1,conductance2",
        "--directional",
        "--starts",
        "1",
        "--json",
    ]);
    let want = [
        ("conductance1", 6.4e-11),
        ("conductance2", 4.4e-11),
        ("conductance1_out", 3.2e-11),
        ("conductance2_out", 8.0e-11),
    ];
    let params = v["parameters"].as_array().unwrap();
    assert_eq!(params.len(), 4);
    for (name, t) in want {
        let p = params.iter().find(|p| p["name"] == name).unwrap();
        let (est, se) = (
            p["estimate"].as_f64().unwrap(),
            p["std_error"].as_f64().unwrap(),
        );
        assert!(p["identifiable"].as_bool().unwrap(), "{name}");
        // Within 4 standard errors (a 95 % interval misses one of four at times by chance).
        assert!(
            (est - t).abs() < 4.0 * se,
            "{name}: {est} ± {se}, truth {t}"
        );
    }
}

#[test]
fn round_trip_from_starts_three_times_off() {
    let dir = tempdir("roundtrip");
    for (i, (nu, damping)) in [(3.0, 120.0), (5.0, 60.0)].into_iter().enumerate() {
        let truth = dir.join(format!("truth{i}.toml"));
        std::fs::write(&truth, format!("nu = {nu}\ndamping = {damping}\n")).unwrap();
        let mut files = Vec::new();
        for (k, step) in ["30,350", "350,30"].iter().enumerate() {
            let f = dir.join(format!("rec{i}_{k}.csv"));
            let o = run(&[
                "simulate",
                "--params",
                truth.to_str().unwrap(),
                "--step",
                step,
                "--seed",
                &format!("{}", 10 + k),
                "--out",
                f.to_str().unwrap(),
            ]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            files.push(f.to_str().unwrap().to_string());
        }
        let start = dir.join(format!("start{i}.toml"));
        std::fs::write(
            &start,
            format!("nu = {}\ndamping = {}\n", nu * 3.0, damping / 3.0),
        )
        .unwrap();
        let mut args = vec!["fit".to_string()];
        args.extend(files.clone());
        args.extend(
            [
                "--params",
                start.to_str().unwrap(),
                "--fit",
                "nu,damping",
                "--json",
                "--starts",
                "2",
            ]
            .map(String::from),
        );
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let v = fit_json(&a);
        check_against(&v, &[("nu", nu), ("damping", damping)]);
        for p in v["parameters"].as_array().unwrap() {
            let t = if p["name"] == "nu" { nu } else { damping };
            let est = p["estimate"].as_f64().unwrap();
            assert!(
                ((est - t) / t).abs() < 0.1,
                "{}: estimate {est} vs truth {t}",
                p["name"]
            );
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_recordings_exit_2_naming_file_row_and_column() {
    let dir = tempdir("bad");
    let good = std::fs::read_to_string(shared("step_up.csv")).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    let cases = [
        (good.replace("x_mm", "pos_mm"), "no column for x"),
        (good.replace("x_mm", "x_cm"), "unknown unit `cm`"),
        (
            good.replacen("0.0100,150.0,150.0,0.00", "0.0100,150.0,150.0,NaN", 1),
            "line 3, column `x_mm`",
        ),
        (
            good.replace("t_s", "t_ms")
                .replacen("0.0300,", "0.0100,", 1),
            "line 5: `t_ms` = 0.01 does not increase (the line before has 0.02)",
        ),
        (good.replace("x_mm", "x_m"), "is the column's unit right"),
        // Blank lines are skipped, and do not shift the lines errors name.
        (
            good.replacen("0.0100,150.0,150.0,0.00", "\n\n0.0100,150.0,150.0,NaN", 1),
            "line 5, column `x_mm`",
        ),
        (
            good.replacen("0.0200,150.0,150.0", "0.0200,-1500.0,150.0", 1),
            "below vacuum",
        ),
        (
            good.replacen("0.0200,150.0,150.0,0.00", "0.0200,150.0,150.0,", 1),
            "empty cell",
        ),
        (good.replacen("0.0300,", "0.0100,", 1), "does not increase"),
        (lines[..5].join("\n"), "data rows"),
        (
            good.replacen("0.0300,150.0", "0.0300,1,150.0", 1),
            "line 5 has 7 fields",
        ),
        (
            good.lines()
                .map(|l| {
                    format!(
                        "{l},{}",
                        l.split(',').nth(3).unwrap().replace("x_mm", "x_m")
                    )
                })
                .collect::<Vec<_>>()
                .join("\n"),
            "both give x",
        ),
    ];
    for (i, (text, what)) in cases.iter().enumerate() {
        let f = dir.join(format!("bad{i}.csv"));
        std::fs::write(&f, text).unwrap();
        let o = run(&["fit", f.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "case {i}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains(&format!("bad{i}.csv")) && e.contains(what),
            "case {i}: {e}"
        );
    }
    // Parameter files and --fit lists that would lose or repeat something.
    let up = shared("step_up.csv");
    let params = dir.join("params.toml");
    for (text, args, what) in [
        (
            "mass = 0.07\n[plant]\nnu = 4.0\n",
            &[][..],
            "outside the [plant] table",
        ),
        ("plant = 5\n", &[][..], "must be a table"),
        ("", &["--fit", "nu,damping,nu"][..], "named twice"),
    ] {
        std::fs::write(&params, text).unwrap();
        let base = ["fit", &up, "--params", params.to_str().unwrap()];
        let o = run(&[&base[..], args].concat());
        assert_eq!(o.status.code(), Some(2), "{what}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(what), "{what}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `validate`: the truth of the shared recordings fits them (χ²/n near 1 on every channel,
/// exit 0); a fit file with a damping three times too high is called out as fitting badly,
/// also exit 0, naming the channels; the overlays are drawn.
#[test]
fn validate_tells_a_fitting_model_from_a_bad_one() {
    let dir = tempdir("validate");
    let good = dir.join("truth.toml");
    let bad = dir.join("bad.toml");
    let head = "[fit]\nnames = [\"nu\", \"damping\", \"conductance1\", \"conductance2\"]\ncovariance = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n";
    for (f, c) in [(&good, 80.0), (&bad, 240.0)] {
        std::fs::write(
            f,
            format!("nu = 4.2\ndamping = {c}\nconductance1 = 6.418214e-11\nconductance2 = 4.361117e-11\n{head}"),
        )
        .unwrap();
    }
    let data = [shared("step_up.csv"), shared("step_down.csv")];
    let o = run(&[
        "validate",
        good.to_str().unwrap(),
        &data[0],
        &data[1],
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["fits"], true, "{v}");
    for c in v["channels"].as_array().unwrap() {
        let chi = c["chi2_per_n"].as_f64().unwrap();
        // Below 1 where the encoder rests on a code (no rounding error there).
        assert!((0.0..2.0).contains(&chi), "{c}");
    }
    let report = dir.join("report");
    let o = run(&[
        "validate",
        bad.to_str().unwrap(),
        &data[0],
        &data[1],
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("FITS BADLY") && table.contains("x_mm"),
        "{table}"
    );
    assert!(report.join("overlay_1_step_up.png").exists());
    // A missing fit file is a user error.
    let o = run(&[
        "validate",
        dir.join("none.toml").to_str().unwrap(),
        &data[0],
    ]);
    assert_eq!(o.status.code(), Some(2));
}

/// `simulate` with a sequence of steps at 200 Hz: the rows and set points follow; a step the
/// pressure sensor cannot hold is warned of; a fit of a recording that cannot determine
/// damping (no step: the position never moves) writes a fit file whose non-finite values read
/// back.
#[test]
fn simulate_sequences_warn_of_clipping_and_singular_fits_round_trip() {
    let dir = tempdir("simulate");
    let f = dir.join("seq.csv");
    let o = run(&[
        "simulate",
        "--step",
        "0.5:30,350",
        "--step",
        "1.5:350,2000",
        "--duration",
        "2.5",
        "--rate",
        "200",
        "--out",
        f.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("p2_mbar leaves the sensor's range"), "{e}");
    let text = std::fs::read_to_string(&f).unwrap();
    assert_eq!(text.lines().count(), 1 + 501);
    assert!(text.contains("\n1.0000,30.0,350.0,") && text.contains("\n2.0000,350.0,2000.0,"));
    let o = run(&[
        "simulate",
        "--step",
        "2:30,350",
        "--step",
        "1:1,1",
        "--out",
        dir.join("x.csv").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("increase"));
    // No step: the position stays at 0; damping is not determined.
    let flat = dir.join("flat.csv");
    assert!(
        run(&[
            "simulate",
            "--step",
            "150,150",
            "--out",
            flat.to_str().unwrap()
        ])
        .status
        .success()
    );
    let fit = dir.join("flat_fit.toml");
    let o = run(&[
        "fit",
        flat.to_str().unwrap(),
        "--fit",
        "damping",
        "--position-only",
        "--starts",
        "1",
        "--out",
        fit.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&fit).unwrap();
    let back = pouch_sim::config::fit_file::FitFile::from_toml(&text).unwrap();
    assert_eq!(back.fit.names, ["damping"]);
    assert!(
        back.fit
            .std_error
            .iter()
            .chain(back.fit.covariance.iter().flatten())
            .any(|v| !v.is_finite()),
        "{text}"
    );
}

/// A posterior's seed is a promise: its samples record the seed and the generator by name
/// (`"rng": "ChaCha12"`, pouch_sim::random::rng), and the same seed draws the same samples again.
#[test]
fn posterior_samples_name_their_seed_and_generator_and_repeat() {
    let (up, down) = (shared("step_up.csv"), shared("step_down.csv"));
    let dir = tempdir("posterior-seed");
    let draw = |name: &str| {
        let fit = dir.join(name);
        let o = run(&[
            "fit",
            &up,
            &down,
            "--starts",
            "2",
            "--seed",
            "5",
            "--out",
            fit.to_str().unwrap(),
            "--posterior",
            "48",
            "--walkers",
            "8",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        dir.join(name.replace(".toml", ".posterior.parquet"))
    };
    let (a, b) = (draw("a.toml"), draw("b.toml"));
    let (_, meta) = pouch_parquet::stored_schema(&a).unwrap();
    let prov = &meta
        .iter()
        .find(|(k, _)| k == "pouch.provenance")
        .unwrap()
        .1;
    let prov: serde_json::Value = serde_json::from_str(prov).unwrap();
    assert_eq!(prov["seed"], 5, "{prov}");
    assert_eq!(prov["rng"], "ChaCha12", "{prov}");
    assert_eq!(prov["walkers"], 8, "{prov}");
    let rows = |p: &Path| {
        use pouch_parquet::prelude::{ParquetReader, SerReader};
        ParquetReader::new(std::fs::File::open(p).unwrap())
            .finish()
            .unwrap()
    };
    let (ra, rb) = (rows(&a), rows(&b));
    assert!(ra.height() >= 48, "{}", ra.height());
    assert!(ra.equals_missing(&rb), "the same seed drew other samples");
}
