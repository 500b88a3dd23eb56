//! Helpers shared by the integration tests.
#![allow(dead_code)]

use pouch_sim::config::study::Study;
use pouch_sim::run::closed_loop::{RunOutcome, Sample, Scenario, simulate};

/// The study in `text`, which must be valid.
pub fn study(text: &str) -> Study {
    Study::from_str(text, "test.toml").unwrap()
}

/// The bundled study `name` (in the workspace's `studies/`).
pub fn bundled(name: &str) -> Study {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../studies")
        .join(name);
    Study::from_path(&path).unwrap()
}

/// Runs `scenario` and keeps the samples.
pub fn run(scenario: &Scenario) -> (RunOutcome, Vec<Sample>) {
    let mut samples = Vec::new();
    let out = simulate(scenario, |s| samples.push(*s));
    (out, samples)
}

/// RMSE of e = x_d − x in mm over the samples with t ≥ `from`.
pub fn rmse_from(samples: &[Sample], from: f64) -> f64 {
    let e: Vec<f64> = samples
        .iter()
        .filter(|s| s.t >= from - 1e-9)
        .map(|s| (s.xd - s.x) * 1e3)
        .collect();
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

/// |a − b| / |b|.
pub fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

/// Least-squares slope of y over x.
pub fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    sxy / sxx
}
