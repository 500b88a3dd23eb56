//! Coverage of the fit's 95 % intervals under a quantized encoder.
//!
//! One rig (`datasets/rig_a.toml`), one trajectory (the shared data's pair: 30/350 and 350/30
//! mbar steps), recorded again and again: fresh pressure noise each time, the same 0.01 mm encoder — whose rounding errors are
//! then the same in every repetition. ν is fixed; damping and both conductances are fitted
//! from a start 30 % off, and each repetition's profile intervals are checked against the
//! truth. The CI test runs 40 repetitions; the full ones (`--ignored`) 200, and 100 of
//! position-only fits (where the encoder is the only channel).

use std::path::PathBuf;

use pouch_identify::estimate::fit::fit;
use pouch_identify::estimate::problem::{FitProblem, FitSpec, default_bounds};
use pouch_identify::recording::data::read_recording;
use pouch_identify::recording::synth::{StepTest, step_csv};
use pouch_sim::model::params::PlantParams;

const FITTED: [&str; 3] = ["damping", "conductance1", "conductance2"];

fn truth() -> PlantParams {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../datasets/rig_a.toml");
    pouch_identify::command::cli::read_params(Some(&path)).unwrap()
}

/// Where the profile `points` `(value, Δχ²)` (value order) stay below `level`, by linear
/// interpolation between the points either side of each crossing.
fn profile_interval(points: &[(f64, f64)], level: f64) -> [f64; 2] {
    let best = points
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.1.total_cmp(&b.1.1))
        .map(|(i, _)| i)
        .unwrap();
    let cross = |a: (f64, f64), b: (f64, f64)| a.0 + (level - a.1) / (b.1 - a.1) * (b.0 - a.0);
    let mut lo = points[0].0;
    for i in (0..best).rev() {
        if points[i].1 >= level {
            lo = cross(points[i + 1], points[i]);
            break;
        }
    }
    let mut hi = points[points.len() - 1].0;
    for i in best + 1..points.len() {
        if points[i].1 >= level {
            hi = cross(points[i - 1], points[i]);
            break;
        }
    }
    [lo, hi]
}

/// Per parameter: the share of `reps` repetitions whose interval holds the truth, the same for
/// the white-noise likelihood's interval (no quantization model: the profile's Δχ² times the
/// widening², read off the same profile), the mean widening of the intervals by the
/// quantization model, and the mean error in standard errors.
fn coverage(reps: u64, use_pressure: bool) -> Vec<(f64, f64, f64, f64)> {
    let truth = truth();
    let plant = truth.resolve().unwrap();
    let dir = std::env::temp_dir().join(format!("pouch-coverage-{}-{reps}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut start = truth.clone();
    for name in FITTED {
        start.set(name, 1.3 * truth.value(name).unwrap()).unwrap();
    }
    let (lower, upper): (Vec<f64>, Vec<f64>) = FITTED
        .iter()
        .map(|n| default_bounds(n, truth.value(n).unwrap()))
        .unzip();
    let mut hits = [0u64; 3];
    let mut white_hits = [0u64; 3];
    let mut widening = [0.0; 3];
    let mut z = [0.0; 3];
    for rep in 0..reps {
        let test = StepTest {
            seed: 10_000 + rep,
            ..StepTest::default()
        };
        // The shared data's pair: a step up and a step down, each recorded afresh.
        let recs: Vec<_> = [[30.0, 350.0], [350.0, 30.0]]
            .into_iter()
            .enumerate()
            .map(|(k, step)| {
                let test = StepTest {
                    steps: vec![(0.5, step)],
                    seed: test.seed * 2 + k as u64,
                    ..test.clone()
                };
                let f = dir.join(format!("rep{rep}_{k}.csv"));
                std::fs::write(&f, step_csv(&plant, &test).unwrap()).unwrap();
                read_recording(&f, &plant).unwrap()
            })
            .collect();
        let spec = FitSpec {
            names: FITTED.map(String::from).to_vec(),
            base: start.clone(),
            lower: lower.clone(),
            upper: upper.clone(),
        };
        let problem = FitProblem::new(recs, spec, use_pressure);
        let r = fit(&problem, 0, rep).unwrap();
        for (k, p) in r.parameters.iter().enumerate() {
            let t = truth.value(&p.name).unwrap();
            if p.ci95[0] <= t && t <= p.ci95[1] {
                hits[k] += 1;
            }
            let w = r.interval_widening[k];
            let white = profile_interval(&p.profile, 3.841_458_820_694_124 / (w * w));
            if white[0] <= t && t <= white[1] {
                white_hits[k] += 1;
            }
            widening[k] += r.interval_widening[k] / reps as f64;
            z[k] += (p.estimate - t) / p.std_error / reps as f64;
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
    (0..3)
        .map(|k| {
            (
                hits[k] as f64 / reps as f64,
                white_hits[k] as f64 / reps as f64,
                widening[k],
                z[k],
            )
        })
        .collect()
}

fn check(reps: u64, use_pressure: bool) {
    let c = coverage(reps, use_pressure);
    eprintln!(
        "{}:",
        if use_pressure {
            "position and pressures"
        } else {
            "position only"
        }
    );
    for (name, (cover, white, widen, z)) in FITTED.iter().zip(&c) {
        eprintln!(
            "{name}: coverage {:.1} % over {reps} repetitions ({:.1} % without the quantization \
             model), intervals widened ×{widen:.2}, mean error {z:+.2} se",
            100.0 * cover,
            100.0 * white
        );
    }
    for (name, (cover, _, widen, _)) in FITTED.iter().zip(&c) {
        assert!(*cover >= 0.9, "{name}: coverage {cover}");
        assert!(*widen <= 2.0, "{name}: widened ×{widen}");
    }
}

#[test]
fn intervals_cover_under_a_quantized_encoder() {
    check(40, true);
}

#[test]
#[ignore = "200 fits, several minutes: cargo test -p pouch-identify --test coverage -- --ignored"]
fn intervals_cover_under_a_quantized_encoder_200_repetitions() {
    check(200, true);
}

#[test]
#[ignore = "100 position-only fits, minutes: cargo test -p pouch-identify --test coverage -- --ignored"]
fn position_only_intervals_cover_under_a_quantized_encoder() {
    check(100, false);
}
