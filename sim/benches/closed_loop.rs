//! `cargo bench -p pouch-sim`: wall time of one 22 s closed-loop run (issue target: ≤ 2 ms
//! continuous, ≤ 1 ms digital at 100 Hz, on one core), alone and per run of a four-lane batch
//! ([`simulate_batch`], what `pouch-mc` uses). A plain harness: warm up, then the median and
//! the spread of repeated batches. Each run is timed with the default laminar flow law
//! (MODEL.md §2.1, the engine's 2.5 ms digital step) and with the article's pure (17)
//! (`laminar_ratio = 1`: the law and the 1 ms step of the engine before the laminar branch),
//! with its step count and RMSE, so that a change of the model is not read as a speed-up.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use pouch_sim::config::study::Study;
use pouch_sim::run::closed_loop::{simulate, simulate_batch};

fn bench(label: &str, study: &str, controller: &str, lanes: bool, laminar_ratio: f64) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../studies")
        .join(study);
    let study = Study::from_path(&path).expect("bundled study");
    let mut scenario = study.scenario(study.find_controller(controller).expect("controller"));
    scenario.plant.laminar_ratio = laminar_ratio;
    scenario.model.laminar_ratio = laminar_ratio;
    // Four copies with their own sensor-noise seeds: the lanes of one batch.
    let group: Vec<_> = (0..4)
        .map(|k| {
            let mut s = scenario.clone();
            s.seed += k;
            s
        })
        .collect();
    let once = || {
        if lanes {
            black_box(simulate_batch(black_box(&group)));
        } else {
            black_box(simulate(black_box(&scenario), |_| {}));
        }
    };
    for _ in 0..5 {
        once();
    }
    let batch = 20;
    let runs_per_call = if lanes { group.len() } else { 1 };
    let mut per_run: Vec<f64> = (0..15)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..batch {
                once();
            }
            t0.elapsed().as_secs_f64() / (batch * runs_per_call) as f64
        })
        .collect();
    per_run.sort_by(f64::total_cmp);
    let out = simulate(&scenario, |_| {});
    println!(
        "{label:<40} b_lam {laminar_ratio:<5} median {:>7.3} ms  (min {:.3}, max {:.3})  {} steps, RMSE {:.5} mm",
        per_run[per_run.len() / 2] * 1e3,
        per_run[0] * 1e3,
        per_run[per_run.len() - 1] * 1e3,
        out.steps,
        out.metrics.rmse_mm
    );
}

fn main() {
    // `cargo test` runs benches with --bench absent; only measure when asked to.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    for (study, time) in [
        ("paper_sim.toml", "continuous"),
        ("paper_rig.toml", "digital 100 Hz"),
    ] {
        for controller in ["nested", "simplified", "pid"] {
            for laminar_ratio in [0.999, 1.0] {
                bench(
                    &format!("{time} 22 s {controller}"),
                    study,
                    controller,
                    false,
                    laminar_ratio,
                );
                bench(
                    "  same, per run of a 4-lane batch",
                    study,
                    controller,
                    true,
                    laminar_ratio,
                );
            }
        }
    }
}
