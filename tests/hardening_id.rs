//! Issue 15 regressions for `pouch-id`: recordings that would take unbounded time are refused
//! with the line, columns are named as in the file, and its Parquet tables are portable and
//! carry their provenance.

mod support;

use std::path::Path;
use std::time::Duration;

use support::{Ran, assert_sane, repo, run_bounded, tempdir};

const ID: &str = env!("CARGO_BIN_EXE_pouch-id");

fn id(dir: &Path, args: &[&str]) -> Ran {
    let r = run_bounded(ID, args, dir, Duration::from_secs(120));
    assert_sane(&r, &args.join(" "));
    r
}

/// The reference step-up recording with `edit` applied to its rows (header first).
fn edited(edit: impl Fn(&mut Vec<Vec<String>>)) -> String {
    let text = std::fs::read_to_string(repo("datasets/reference/step_up.csv")).unwrap();
    let mut rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    edit(&mut rows);
    rows.iter()
        .map(|r| r.join(","))
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

/// `pouch-id fit` of `csv` is refused at once with exit 2, naming every `needle`, and writes
/// nothing.
fn refused(dir: &Path, csv: &str, needles: &[&str]) {
    std::fs::write(dir.join("r.csv"), csv).unwrap();
    let r = id(
        dir,
        &["fit", "r.csv", "--out", "fit.toml", "--report", "rep"],
    );
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    for n in needles {
        assert!(r.stderr.contains(n), "`{n}` not in {}", r.stderr);
    }
    assert!(r.elapsed < Duration::from_secs(5), "{:?}", r.elapsed);
    assert!(!dir.join("fit.toml").exists() && support::files_below(&dir.join("rep")).is_empty());
}

#[test]
fn recordings_that_would_take_unbounded_time_are_refused_with_the_line() {
    let dir = tempdir("id-bounds");
    // One bad timestamp (the fit ran past 30 s).
    let bad_t = edited(|rows| {
        let last = rows.len() - 1;
        rows[last][0] = "1e9".into();
    });
    refused(
        &dir,
        &bad_t,
        &[
            "r.csv",
            "line 302",
            "`t_s`",
            "jumps from 2.99 to 1000000000",
        ],
    );
    // Times written in ms under `t_s`: a 3000 s recording.
    let ms = edited(|rows| {
        for r in rows.iter_mut().skip(1) {
            r[0] = format!("{}", r[0].parse::<f64>().unwrap() * 1000.0);
        }
    });
    refused(&dir, &ms, &["spans 3000 s", "t_ms"]);
    // Set points beyond the regulators' range.
    for (col, v) in [(1, "-1000"), (2, "9500")] {
        let sp = edited(|rows| {
            for r in rows.iter_mut().skip(150) {
                r[col] = v.into();
            }
        });
        refused(
            &dir,
            &sp,
            &["line 151", "cmd_mbar", "outside the regulators' range"],
        );
    }
    // A duplicated column, named as in the file.
    let dup = edited(|rows| {
        rows[0].push("x_mm".into());
        for r in rows.iter_mut().skip(1) {
            r.push("1.0".into());
        }
    });
    std::fs::write(dir.join("r.csv"), &dup).unwrap();
    let r = id(&dir, &["fit", "r.csv"]);
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("column `x_mm` appears twice") && !r.stderr.contains("duplicated"),
        "{}",
        r.stderr
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn grid_parquet_names_channels_by_stem_and_keeps_paths_in_its_provenance() {
    let dir = tempdir("id-grid");
    let up = repo("datasets/reference/step_up.csv");
    let up = up.to_str().unwrap();
    let r = id(
        &dir,
        &[
            "grid", up, "--param", "nu", "--from", "3.8", "--to", "4.6", "--step", "0.4", "--out",
            "g",
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let path = dir.join("g/grid.parquet");
    let (schema, kv) = pouch_parquet::stored_schema(&path).unwrap();
    let names: Vec<String> = schema.iter_values().map(|f| f.name.to_string()).collect();
    assert!(
        names.contains(&"rmse step_up:x_mm".to_string()),
        "{names:?}"
    );
    assert!(names.iter().all(|n| !n.contains('/')), "{names:?}");
    let prov = kv
        .iter()
        .find(|(k, _)| k == pouch_parquet::PROVENANCE_KEY)
        .map(|(_, v)| serde_json::from_str::<serde_json::Value>(v).unwrap())
        .expect("provenance");
    assert_eq!(prov["command"], "grid");
    assert_eq!(prov["recordings"][0]["name"], "step_up");
    assert_eq!(prov["recordings"][0]["path"], up);
    let sha = prov["recordings"][0]["sha256"].as_str().unwrap();
    assert_eq!(sha, pouch_parquet::sha256_hex(&std::fs::read(up).unwrap()));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn residuals_parquet_is_portable_and_carries_the_fit() {
    let dir = tempdir("id-residuals");
    let up = repo("datasets/reference/step_up.csv");
    let r = id(
        &dir,
        &[
            "fit",
            up.to_str().unwrap(),
            "--fit",
            "nu,conductance2",
            "--starts",
            "1",
            "--report",
            "rep",
            "--json",
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let (schema, kv) = pouch_parquet::stored_schema(&dir.join("rep/residuals.parquet")).unwrap();
    for f in schema.iter_values() {
        let t = format!("{:?}", f.dtype);
        assert!(
            !t.contains("View") && !t.starts_with("UInt"),
            "{}: {t}",
            f.name
        );
    }
    let prov = kv
        .iter()
        .find(|(k, _)| k == pouch_parquet::PROVENANCE_KEY)
        .map(|(_, v)| serde_json::from_str::<serde_json::Value>(v).unwrap())
        .expect("provenance");
    assert_eq!(prov["command"], "fit");
    // The estimates stored are those the fit printed.
    let printed: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    for p in printed["parameters"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        assert_eq!(prov["estimates"][name], p["estimate"], "{name}");
    }
    assert_eq!(prov["estimates"].as_object().unwrap().len(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}
