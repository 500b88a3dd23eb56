//! Compares two `runs.parquet` files row for row: the same columns, the same rows in
//! (sample, controller) order, every value equal — floating-point values bit for bit, NaN equal
//! to NaN. Used by `cluster/slurm/local-cluster.sh` to check a merged cluster run against an
//! unsharded one.
//!
//! ```sh
//! cargo run --release -p pouch-montecarlo --example same_runs -- A/runs.parquet B/runs.parquet
//! ```
//! Exit status 0 when equal, 1 with the first difference otherwise, 2 on unreadable input.

use std::path::Path;
use std::process::ExitCode;

use pouch_montecarlo::output::tables::{read_parquet, sort_runs};
use pouch_parquet::prelude::{AnyValue, DataFrame};

fn load(path: &str) -> Result<DataFrame, String> {
    let df = read_parquet(Path::new(path)).map_err(|e| format!("{path}: {e}"))?;
    sort_runs(&df).map_err(|e| format!("{path}: {e}"))
}

/// Equal as stored: floats by their bits (so NaN = NaN, and −0 ≠ +0), the rest by value.
fn same(a: &AnyValue, b: &AnyValue) -> bool {
    match (a, b) {
        (AnyValue::Float64(x), AnyValue::Float64(y)) => x.to_bits() == y.to_bits(),
        (AnyValue::Float32(x), AnyValue::Float32(y)) => x.to_bits() == y.to_bits(),
        _ => a == b,
    }
}

fn compare(a: &DataFrame, b: &DataFrame) -> Result<String, String> {
    let (na, nb) = (a.get_column_names(), b.get_column_names());
    if na != nb {
        return Err(format!("different columns: {na:?} and {nb:?}"));
    }
    if a.height() != b.height() {
        return Err(format!("{} rows and {} rows", a.height(), b.height()));
    }
    for (ca, cb) in a.columns().iter().zip(b.columns()) {
        if ca.dtype() != cb.dtype() {
            return Err(format!(
                "column {}: {} and {}",
                ca.name(),
                ca.dtype(),
                cb.dtype()
            ));
        }
        for i in 0..a.height() {
            let (x, y) = (
                ca.get(i).map_err(|e| e.to_string())?,
                cb.get(i).map_err(|e| e.to_string())?,
            );
            if !same(&x, &y) {
                return Err(format!("row {i}, column {}: {x} and {y}", ca.name()));
            }
        }
    }
    Ok(format!(
        "equal: {} rows × {} columns, row for row (NaN = NaN)",
        a.height(),
        a.width()
    ))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [a, b] = args.as_slice() else {
        eprintln!("usage: same_runs A/runs.parquet B/runs.parquet");
        return ExitCode::from(2);
    };
    let (a, b) = match (load(a), load(b)) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("same_runs: {e}");
            return ExitCode::from(2);
        }
    };
    match compare(&a, &b) {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(msg) => {
            println!("DIFFERENT: {msg}");
            ExitCode::from(1)
        }
    }
}
