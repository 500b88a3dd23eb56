//! Coverage of the fit's 95 % intervals under a quantized encoder.
//!
//! One rig (`datasets/rig_a.toml`), one trajectory (the 30/350 mbar step), recorded again and
//! again: fresh pressure noise each time, the same 0.01 mm encoder — whose rounding errors are
//! then the same in every repetition. ν is fixed; damping and both conductances are fitted
//! from a start 30 % off, and each repetition's profile intervals are checked against the
//! truth. The CI test runs 40 repetitions; the full one (`--ignored`) 200.

use std::path::PathBuf;

use pouch_identify::data::read_recording;
use pouch_identify::fit::fit;
use pouch_identify::problem::{FitProblem, FitSpec, default_bounds};
use pouch_identify::synth::{StepTest, step_csv};
use pouch_sim::params::PlantParams;

const FITTED: [&str; 3] = ["damping", "conductance1", "conductance2"];

fn truth() -> PlantParams {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../datasets/rig_a.toml");
    pouch_identify::cli::read_params(Some(&path)).unwrap()
}

/// Per parameter: the share of `reps` repetitions whose interval holds the truth, the mean
/// widening of the intervals by the quantization model, and the mean error in standard errors.
fn coverage(reps: u64) -> Vec<(f64, f64, f64)> {
    let truth = truth();
    let plant = truth.resolve().unwrap();
    let dir = std::env::temp_dir().join(format!("pouch-coverage-{}-{reps}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut start = truth.clone();
    for name in FITTED {
        start
            .set(name, 1.3 * truth.value(name).unwrap())
            .unwrap();
    }
    let (lower, upper): (Vec<f64>, Vec<f64>) = FITTED
        .iter()
        .map(|n| default_bounds(n, truth.value(n).unwrap()))
        .unzip();
    let mut hits = [0u64; 3];
    let mut widening = [0.0; 3];
    let mut z = [0.0; 3];
    for rep in 0..reps {
        let test = StepTest {
            seed: 10_000 + rep,
            ..StepTest::default()
        };
        let f = dir.join(format!("rep{rep}.csv"));
        std::fs::write(&f, step_csv(&plant, &test).unwrap()).unwrap();
        let rec = read_recording(&f, &plant).unwrap();
        let spec = FitSpec {
            names: FITTED.map(String::from).to_vec(),
            base: start.clone(),
            lower: lower.clone(),
            upper: upper.clone(),
        };
        let problem = FitProblem::new(vec![rec], spec, true);
        let r = fit(&problem, 0, rep).unwrap();
        for (k, p) in r.parameters.iter().enumerate() {
            let t = truth.value(&p.name).unwrap();
            if p.ci95[0] <= t && t <= p.ci95[1] {
                hits[k] += 1;
            }
            widening[k] += r.interval_widening[k] / reps as f64;
            z[k] += (p.estimate - t) / p.std_error / reps as f64;
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
    (0..3)
        .map(|k| (hits[k] as f64 / reps as f64, widening[k], z[k]))
        .collect()
}

fn check(reps: u64) {
    let c = coverage(reps);
    for (name, (cover, widen, z)) in FITTED.iter().zip(&c) {
        eprintln!(
            "{name}: coverage {:.1} % over {reps} repetitions, intervals widened ×{widen:.2}, mean error {z:+.2} se",
            100.0 * cover
        );
    }
    for (name, (cover, widen, _)) in FITTED.iter().zip(&c) {
        assert!(*cover >= 0.9, "{name}: coverage {cover}");
        assert!(*widen <= 2.0, "{name}: widened ×{widen}");
    }
}

#[test]
fn intervals_cover_under_a_quantized_encoder() {
    check(40);
}

#[test]
#[ignore = "200 fits, several minutes: cargo test -p pouch-identify --test coverage -- --ignored"]
fn intervals_cover_under_a_quantized_encoder_200_repetitions() {
    check(200);
}
