//! Issue 15 regressions for `pouch-mc` (`trace`, `run`, gain maps): no panic, bounded time and
//! memory, exit 2 with the reason for what the user must change, readable Parquet.

mod support;

use std::path::Path;
use std::time::Duration;

use pouch_parquet::prelude::{ArrowDataType, ParquetReader, SerReader};
use support::{Ran, assert_sane, bundled_with, run_bounded, tempdir};

const MC: &str = env!("CARGO_BIN_EXE_pouch-mc");
const LIMIT: Duration = Duration::from_secs(60);

fn mc(dir: &Path, args: &[&str]) -> Ran {
    let r = run_bounded(MC, args, dir, LIMIT);
    assert_sane(&r, &args.join(" "));
    r
}

/// Refused with exit 2, a message containing every `needle`, and no output left.
fn refused(dir: &Path, study: &str, needles: &[&str]) {
    std::fs::write(dir.join("s.toml"), study).unwrap();
    for args in [
        &["trace", "s.toml", "--controller", "1", "--out", "t.csv"][..],
        &["run", "--samples", "4", "s.toml", "--out", "o"][..],
    ] {
        let r = mc(dir, args);
        assert_eq!(r.code, Some(2), "{args:?}: {}", r.stderr);
        for n in needles {
            assert!(r.stderr.contains(n), "{args:?}: `{n}` not in {}", r.stderr);
        }
        assert!(
            r.elapsed < Duration::from_secs(10),
            "{args:?}: {:?}",
            r.elapsed
        );
        assert!(!dir.join("t.csv").exists() && support::files_below(&dir.join("o")).is_empty());
    }
}

#[test]
fn a_negative_disturbance_amplitude_runs() {
    // The README's own example: a uniform amplitude over [-0.2, 0.2], and a negative one in [run].
    let dir = tempdir("neg-amplitude");
    let drawn = bundled_with("rig_noise.toml", &[("duration = 22.0", "duration = 6.0")])
        + "\n[uncertainty.disturbance]\ndisturbance_amplitude = { dist = \"uniform\", low = -0.2, high = 0.2 }\n";
    std::fs::write(dir.join("a.toml"), drawn).unwrap();
    let r = mc(&dir, &["run", "--samples", "4", "a.toml", "--out", "o"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let fixed = bundled_with(
        "rig_noise.toml",
        &[
            ("duration = 22.0", "duration = 6.0"),
            (
                "disturbance_amplitude = 0.2",
                "disturbance_amplitude = -0.2",
            ),
        ],
    );
    std::fs::write(dir.join("b.toml"), fixed).unwrap();
    let r = mc(
        &dir,
        &["trace", "b.toml", "--controller", "pid", "--out", "t.csv"],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn runs_too_large_to_finish_are_refused_with_the_reason() {
    let dir = tempdir("too-large");
    let rig = |from: &str, to: &str| bundled_with("paper_rig.toml", &[(from, to)]);
    // 176 GB of knots.
    refused(
        &dir,
        &rig(
            "disturbance = \"paper_log\"",
            "disturbance = \"random\"\ndisturbance_spacing = 1e-9",
        ),
        &["s.toml", "[run]", "disturbance_spacing", "knots"],
    );
    // 2.2e8 control updates.
    refused(
        &dir,
        &rig("ts = 0.01", "ts = 1e-7"),
        &["[digital]", "`ts`", "control updates"],
    );
    // 1e8 one-millisecond steps.
    refused(
        &dir,
        &rig("duration = 22.0", "duration = 1e5"),
        &["[digital]", "`ts`"],
    );
    let sim = bundled_with("paper_sim.toml", &[("duration = 22.0", "duration = 1e5")]);
    refused(&dir, &sim, &["[run]", "`duration`", "recorded samples"]);
    // A 1000 × 1000 × 1000 grid, counted before it is made.
    let axis = |name: &str| {
        let v: Vec<String> = (1..=1000).map(|i| format!("{}", i as f64 * 1e-4)).collect();
        format!("{name} = [{}]\n", v.join(", "))
    };
    let sweep = format!(
        "{}\n[sweep.pid]\n{}{}{}",
        rig("duration = 22.0", "duration = 6.0"),
        axis("kp"),
        axis("ki"),
        axis("kd")
    );
    refused(
        &dir,
        &sweep,
        &["[sweep]", "the grid has 100000000", "at most 10000"],
    );
    // An endless fit file: named from the study, refused after 1 MiB.
    let fit = format!(
        "{}\n[uncertainty]\nfrom_fit = \"/dev/zero\"\n",
        rig("duration = 22.0", "duration = 6.0")
    );
    refused(
        &dir,
        &fit,
        &["s.toml", "from_fit", "/dev/zero", "longer than"],
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn counts_beyond_reason_are_refused() {
    let dir = tempdir("counts");
    let study = bundled_with("paper_rig.toml", &[("duration = 22.0", "duration = 6.0")]);
    std::fs::write(dir.join("s.toml"), study).unwrap();
    let r = mc(
        &dir,
        &[
            "run",
            "--threads",
            "1000000",
            "--samples",
            "4",
            "s.toml",
            "--out",
            "o",
        ],
    );
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("--threads 1000000 is more than 1024"),
        "{}",
        r.stderr
    );
    let r = mc(
        &dir,
        &["run", "--samples", "100000000", "s.toml", "--out", "o"],
    );
    assert_eq!(r.code, Some(2));
    assert!(r.stderr.contains("--shard"), "{}", r.stderr);
    assert!(support::files_below(&dir.join("o")).is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn messages_quote_a_bounded_excerpt_of_a_huge_value() {
    let dir = tempdir("huge-string");
    let big = "x".repeat(900_000);
    let study = bundled_with(
        "paper_rig.toml",
        &[("trajectory = \"cubic\"", &format!("trajectory = \"{big}\""))],
    );
    std::fs::write(dir.join("s.toml"), &study).unwrap();
    let r = mc(
        &dir,
        &["trace", "s.toml", "--controller", "1", "--out", "t.csv"],
    );
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("s.toml") && r.stderr.contains("more characters"),
        "{}",
        &r.stderr[..r.stderr.len().min(600)]
    );
    assert!(r.stderr.len() < 4096, "{} B", r.stderr.len());
    // Past 1 MiB the file is refused before it is parsed.
    let study = bundled_with(
        "paper_rig.toml",
        &[(
            "trajectory = \"cubic\"",
            &format!("trajectory = \"{}\"", "x".repeat(20_000_000)),
        )],
    );
    std::fs::write(dir.join("s.toml"), &study).unwrap();
    let r = mc(
        &dir,
        &["trace", "s.toml", "--controller", "1", "--out", "t.csv"],
    );
    assert_eq!(r.code, Some(2));
    assert!(
        r.stderr.contains("longer than 1024 kB") && r.stderr.len() < 1024,
        "{}",
        r.stderr
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The statuses of `runs.parquet`.
fn statuses(path: &Path) -> Vec<String> {
    let df = ParquetReader::new(std::fs::File::open(path).unwrap())
        .finish()
        .unwrap();
    df.column("status")
        .unwrap()
        .str()
        .unwrap()
        .iter()
        .map(|s| s.unwrap().to_string())
        .collect()
}

#[test]
fn runaway_runs_end_as_diverged_in_batches_as_alone() {
    // `trace` said diverged in 10 ms; `run --samples 1` ran past 60 s (lane_stepper → held_step).
    let dir = tempdir("runaway");
    let study = bundled_with(
        "paper_rig.toml",
        &[(
            "disturbance = \"paper_log\"",
            "disturbance = \"constant\"\ndisturbance_amplitude = 1e6",
        )],
    );
    std::fs::write(dir.join("s.toml"), study).unwrap();
    for c in ["nested", "simplified", "pid"] {
        let r = mc(
            &dir,
            &[
                "trace",
                "s.toml",
                "--controller",
                c,
                "--out",
                &format!("{c}.csv"),
                "--json",
            ],
        );
        let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
        assert_eq!(v["status"], "diverged", "{c}");
    }
    let r = mc(&dir, &["run", "--samples", "1", "s.toml", "--out", "o"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(r.elapsed < Duration::from_secs(20), "{:?}", r.elapsed);
    assert_eq!(statuses(&dir.join("o/runs.parquet")), ["diverged"; 3]);
    // A lognormal with sigma = 50 on nu hung at 3 samples: every sample now ends.
    let study = bundled_with("paper_rig.toml", &[("duration = 22.0", "duration = 6.0")])
        + "\n[uncertainty]\nplan = \"random\"\n[uncertainty.plant]\nnu = { dist = \"lognormal\", sigma = 50.0 }\n";
    std::fs::write(dir.join("n.toml"), study).unwrap();
    let r = mc(&dir, &["run", "--samples", "8", "n.toml", "--out", "n"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let s = statuses(&dir.join("n/runs.parquet"));
    assert_eq!(s.len(), 24);
    assert!(s.iter().any(|s| s == "diverged"), "{s:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// No unsigned integer and no view type in the Arrow schema `path` stores (what pyarrow, Spark
/// and Java readers see), and the provenance beside it; returns the integer columns.
pub fn check_portable(path: &Path) -> Vec<String> {
    let (schema, kv) = pouch_parquet::stored_schema(path).unwrap();
    let mut ints = Vec::new();
    for f in schema.iter_values() {
        let t = &f.dtype;
        assert!(
            !matches!(
                t,
                ArrowDataType::UInt8
                    | ArrowDataType::UInt16
                    | ArrowDataType::UInt32
                    | ArrowDataType::UInt64
                    | ArrowDataType::Utf8View
                    | ArrowDataType::BinaryView
            ),
            "{}: column `{}` is {t:?}",
            path.display(),
            f.name
        );
        if matches!(t, ArrowDataType::Int64 | ArrowDataType::Int32) {
            ints.push(f.name.to_string());
        }
    }
    assert!(
        kv.iter().any(|(k, _)| k == pouch_parquet::PROVENANCE_KEY),
        "{}: no provenance",
        path.display()
    );
    ints
}

#[test]
fn parquet_outputs_have_signed_integers_and_plain_strings() {
    let dir = tempdir("schema");
    let study = bundled_with("paper_rig.toml", &[("duration = 22.0", "duration = 6.0")]);
    std::fs::write(dir.join("s.toml"), &study).unwrap();
    let r = mc(&dir, &["run", "--samples", "4", "s.toml", "--out", "o"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let ints = check_portable(&dir.join("o/runs.parquet"));
    for c in ["sample", "controller_position", "stroke_contacts"] {
        assert!(
            ints.contains(&c.to_string()),
            "{c} not an integer column: {ints:?}"
        );
    }
    let ints = check_portable(&dir.join("o/summary.parquet"));
    assert!(ints.contains(&"n".to_string()), "{ints:?}");
    check_portable(&dir.join("o/paired.parquet"));
    // A tiny gain map: every controller swept over one period.
    std::fs::write(
        dir.join("m.toml"),
        format!("{study}\n[sweep]\nts = [0.01, 0.02]\n"),
    )
    .unwrap();
    let r = mc(&dir, &["run", "--samples", "2", "m.toml", "--out", "m"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let ints = check_portable(&dir.join("m/gain_map.parquet"));
    assert!(ints.contains(&"n_ok".to_string()), "{ints:?}");
    check_portable(&dir.join("m/gain_limits.parquet"));
    std::fs::remove_dir_all(&dir).unwrap();
}
