//! Fuzz test of `pouch-id fit` (issue 15): seeded mutations of the reference step recordings
//! through the real binary with `--out` and `--report`. Every case must end within its
//! timeout, without a panic, with exit status 0, 1 or 2 and a bounded message, and write
//! nothing after a failure.
//!
//! `POUCH_FUZZ_CASES` (default 24, under a minute in the test profile) and `POUCH_FUZZ_SEED`
//! choose the cases; the long run of the README is
//! `POUCH_FUZZ_CASES=200 cargo test --release -p pouch-identify --test fuzz_recordings`.

mod support;

use std::time::Duration;

use pouch_sim::random::rng::{SeededRng, seeded};
use rand::RngExt;
use support::{assert_sane, files_below, fuzz_settings, repo, run_bounded, tempdir, truncate_at};

const ID: &str = env!("CARGO_BIN_EXE_pouch-id");

const CELLS: [&str; 14] = [
    "", "nan", "inf", "-inf", "abc", "0", "-1", "-1e9", "1e9", "1e-300", "-1000", "8999", "1e300",
    "0x10",
];

/// One mutated recording (a CSV text).
fn mutate(rng: &mut SeededRng, base: &str) -> String {
    let mut rows: Vec<Vec<String>> = base
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    for _ in 0..rng.random_range(1..=2) {
        let n = rows.len();
        let width = rows[0].len();
        let r = rng.random_range(1..n.max(2));
        let c = rng.random_range(0..width);
        match rng.random_range(0..11) {
            0..=2 => rows[r][c] = CELLS[rng.random_range(0..CELLS.len())].to_string(),
            3 => {
                // A value scaled: plausible data, or not.
                if let Ok(v) = rows[r][c].parse::<f64>() {
                    let f = [0.0, -1.0, 10.0, 1e3, 1e6];
                    rows[r][c] = format!("{}", v * f[rng.random_range(0..f.len())]);
                }
            }
            4 => {
                rows.remove(r);
            }
            5 => {
                let row = rows[r].clone();
                rows.insert(r, row);
            }
            6 => {
                for row in rows.iter_mut() {
                    if c < row.len() {
                        row.remove(c);
                    }
                }
            }
            7 => {
                let units = [
                    "t_ms", "x_um", "x_m", "p1_bar", "p2_kpa", "x_in", "t_s", "x_mm",
                ];
                rows[0][c] = units[rng.random_range(0..units.len())].to_string();
            }
            8 => {
                // The whole time column scaled (times in ms under `t_s`, or squeezed).
                let f = [1e3, 1e-3, -1.0][rng.random_range(0..3)];
                for row in rows.iter_mut().skip(1) {
                    if let Ok(v) = row[0].parse::<f64>() {
                        row[0] = format!("{}", v * f);
                    }
                }
            }
            9 => rows.truncate(rng.random_range(1..n.max(2))),
            _ => {
                let text: Vec<String> = rows.iter().map(|r| r.join(",")).collect();
                let text = text.join("\n");
                let cut = rng.random_range(0..text.len());
                return truncate_at(&text, cut);
            }
        }
        if rows.is_empty() || rows[0].is_empty() {
            break;
        }
    }
    rows.iter()
        .map(|r| r.join(","))
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

#[test]
fn mutated_recordings_never_panic_hang_or_leave_partial_output() {
    let (cases, seed) = fuzz_settings(24);
    let mut rng = seeded(seed);
    let bases = ["step_up.csv", "step_down.csv"]
        .map(|f| std::fs::read_to_string(repo(&format!("datasets/reference/{f}"))).unwrap());
    let dir = tempdir("fuzz-recordings");
    let mut codes = [0usize; 3];
    for case in 0..cases {
        let base = rng.random_range(0..bases.len());
        let csv = mutate(&mut rng, &bases[base]);
        let case_dir = dir.join(format!("case-{case}"));
        std::fs::create_dir_all(&case_dir).unwrap();
        std::fs::write(case_dir.join("r.csv"), &csv).unwrap();
        let what = format!(
            "case {case} (seed {seed}): {}",
            case_dir.join("r.csv").display()
        );
        let r = run_bounded(
            ID,
            &[
                "fit",
                "r.csv",
                "--fit",
                "nu,conductance2",
                "--starts",
                "2",
                "--out",
                "fit.toml",
                "--report",
                "rep",
            ],
            &case_dir,
            Duration::from_secs(120),
        );
        assert_sane(&r, &what);
        if r.code != Some(0) {
            assert!(!case_dir.join("fit.toml").exists(), "{what}: fit.toml left");
            let left = files_below(&case_dir.join("rep"));
            assert!(left.is_empty(), "{what}: left {left:?} after: {}", r.stderr);
        } else {
            assert!(case_dir.join("fit.toml").exists(), "{what}");
        }
        codes[r.code.unwrap_or(0) as usize] += 1;
        std::fs::remove_dir_all(&case_dir).unwrap();
    }
    eprintln!("{cases} mutated recordings (seed {seed}): exit 0/1/2 = {codes:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
