//! Fuzz test of `pouch-mc` (issue 15): seeded mutations of the bundled studies through the real
//! `trace` and `run --samples 4`. Every case must end within its timeout, without a panic,
//! with exit status 0, 1 or 2 and a bounded message, and leave no output after a failure.
//!
//! `POUCH_FUZZ_CASES` (default 40, under a minute in the test profile) and `POUCH_FUZZ_SEED`
//! choose the cases; the long run of the README is
//! `POUCH_FUZZ_CASES=400 cargo test --release -p pouch-montecarlo --test fuzz_studies`.
//! A failing case's study is kept in the temporary folder the message names, to replay.

mod support;

use std::time::Duration;

use pouch_sim::random::rng::{SeededRng, seeded};
use rand::RngExt;
use support::{
    assert_sane, bundled_with, files_below, fuzz_settings, run_bounded, tempdir, truncate_at,
};

const MC: &str = env!("CARGO_BIN_EXE_pouch-mc");

/// Values a mutation puts in place of a key's: signs, zeros, extremes, wrong types, huge text.
fn weird_value(rng: &mut SeededRng) -> String {
    let values = [
        "-1",
        "0",
        "-0.2",
        "1e-9",
        "1e-7",
        "1e9",
        "1e300",
        "-1e300",
        "nan",
        "inf",
        "2",
        "1000000",
        "\"x\"",
        "true",
        "[1, 2]",
        "[]",
        "{ dist = \"uniform\", low = -1, high = 1 }",
        "{ dist = \"lognormal\", sigma = 50.0 }",
        "{ dist = \"normal\", sd = 1e9 }",
        "\"/dev/zero\"",
        "18446744073709551615",
        "-9223372036854775808",
    ];
    if rng.random_range(0..12) == 0 {
        return format!("\"{}\"", "y".repeat(rng.random_range(1000..200_000)));
    }
    values[rng.random_range(0..values.len())].to_string()
}

/// Tables a mutation may append (each valid TOML on its own; together with the study, maybe not).
const SNIPPETS: [&str; 8] = [
    "\n[uncertainty]\nplan = \"random\"\n[uncertainty.plant]\nnu = { dist = \"lognormal\", sigma = 50.0 }\n",
    "\n[uncertainty]\nfrom_fit = \"/dev/zero\"\n",
    "\n[uncertainty.disturbance]\ndisturbance_amplitude = { dist = \"uniform\", low = -0.2, high = 0.2 }\n",
    "\n[uncertainty.plant]\ndamping = { dist = \"uniform\", rel = 0.5 }\nmass = { dist = \"normal\", rel_sd = 0.3 }\n",
    "\n[sweep]\nts = [0.01, 0.02]\n",
    "\n[sweep]\nts = [1e-7, 0.01]\n",
    "\n[classify]\nwindow = 1e9\n",
    "\n[[controller]]\nkind = \"pid\"\nkp = 1e9\n",
];

/// The bundled studies cut to 6 s (4 s at rest, 2 s of control), so that a case takes seconds.
fn bases() -> Vec<String> {
    let short = [("duration = 22.0", "duration = 6.0")];
    vec![
        bundled_with("paper_rig.toml", &short),
        bundled_with("paper_sim.toml", &short),
        bundled_with("rig_noise.toml", &short),
        bundled_with("paper_uncertainty.toml", &short),
    ]
}

/// One mutated study.
fn mutate(rng: &mut SeededRng, base: &str) -> String {
    let mut lines: Vec<String> = base.lines().map(String::from).collect();
    for _ in 0..rng.random_range(1..=2) {
        let i = rng.random_range(0..lines.len());
        match rng.random_range(0..10) {
            0..=4 => {
                // A key's value replaced.
                let keyed: Vec<usize> = (0..lines.len())
                    .filter(|&k| {
                        lines[k].contains(" = ") && !lines[k].trim_start().starts_with('#')
                    })
                    .collect();
                if let Some(&k) = keyed.get(rng.random_range(0..keyed.len().max(1))) {
                    let (key, value) = lines[k].split_once(" = ").unwrap();
                    let (key, value) = (key.to_string(), value.trim().to_string());
                    // Half the time a number scaled (plausible, often accepted), else anything.
                    let new = match value.parse::<f64>() {
                        Ok(v) if rng.random_range(0..2) == 0 => {
                            let f = [0.0, 0.1, 0.5, 2.0, 10.0, -1.0, 1e3, 1e-3];
                            format!("{:?}", v * f[rng.random_range(0..f.len())])
                        }
                        _ => weird_value(rng),
                    };
                    lines[k] = format!("{key} = {new}");
                }
            }
            5 => {
                lines.remove(i);
            }
            6 => {
                let l = lines[i].clone();
                lines.insert(i, l);
            }
            7 => lines.push(SNIPPETS[rng.random_range(0..SNIPPETS.len())].to_string()),
            8 => {
                // A key of one table moved into another.
                let l = lines.remove(i);
                let j = rng.random_range(0..lines.len());
                lines.insert(j, l);
            }
            _ => {
                let text = lines.join("\n");
                let cut = rng.random_range(0..text.len());
                return truncate_at(&text, cut);
            }
        }
        if lines.is_empty() {
            break;
        }
    }
    lines.join("\n") + "\n"
}

#[test]
fn mutated_studies_never_panic_hang_or_leave_partial_output() {
    let (cases, seed) = fuzz_settings(40);
    let mut rng = seeded(seed);
    let bases = bases();
    let dir = tempdir("fuzz-studies");
    let mut codes = [0usize; 3];
    for case in 0..cases {
        let base = rng.random_range(0..bases.len());
        let study = mutate(&mut rng, &bases[base]);
        let case_dir = dir.join(format!("case-{case}"));
        std::fs::create_dir_all(&case_dir).unwrap();
        std::fs::write(case_dir.join("s.toml"), &study).unwrap();
        let what = |cmd: &str| {
            format!(
                "case {case} ({cmd}, seed {seed}): {}",
                case_dir.join("s.toml").display()
            )
        };
        let trace = run_bounded(
            MC,
            &["trace", "s.toml", "--controller", "1", "--out", "t.csv"],
            &case_dir,
            Duration::from_secs(30),
        );
        assert_sane(&trace, &what("trace"));
        let csv = case_dir.join("t.csv");
        assert_eq!(
            csv.exists(),
            trace.code == Some(0),
            "{}: {}",
            what("trace"),
            trace.stderr
        );
        let run = run_bounded(
            MC,
            &["run", "--samples", "4", "s.toml", "--out", "o"],
            &case_dir,
            Duration::from_secs(90),
        );
        assert_sane(&run, &what("run"));
        if run.code != Some(0) {
            let left = files_below(&case_dir.join("o"));
            assert!(
                left.is_empty(),
                "{}: left {left:?} after: {}",
                what("run"),
                run.stderr
            );
        }
        codes[run.code.unwrap_or(0) as usize] += 1;
        std::fs::remove_dir_all(&case_dir).unwrap();
    }
    // The generator reaches both sides: studies that run and studies refused.
    if cases >= 40 {
        assert!(
            codes[0] > 0 && codes[2] > 0,
            "exit statuses 0/1/2: {codes:?}"
        );
    }
    eprintln!("{cases} mutated studies (seed {seed}): run exit 0/1/2 = {codes:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}
