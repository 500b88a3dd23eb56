//! Accuracy helper: `accuracy STUDY [ideal] [fine] [steps=a,b,c] [seeds=N]` runs every
//! controller at several integrator steps and prints RMSE and the largest position difference
//! from the finest step (`fine`: steps from 31.25 µs to 0.25 ms, to see whether the reference
//! itself has converged; `steps=a,b,c`: these steps, the first as the reference). `seeds=N`
//! runs sensor-noise seeds 1..=N instead and prints, per step, the mean RMSE over the seeds
//! and its change from the reference (the halving rule of MODEL.md §5 for runs whose sensor
//! codes flip with any change of the integration), plus the largest single-run change.
//! The steps are taken as given (`fixed_step`), beyond the engine's automatic step.
use pouch_sim::config::study::Study;
use pouch_sim::run::closed_loop::{Scenario, TimeMode};

fn run_at(s: &Scenario, h: f64) -> (pouch_sim::RunOutcome, Vec<(f64, f64)>, std::time::Duration) {
    let mut s = s.clone();
    s.step = h;
    s.fixed_step = true;
    let mut xs = Vec::new();
    let t0 = std::time::Instant::now();
    let out = pouch_sim::simulate(&s, |smp| xs.push((smp.x, smp.p1)));
    (out, xs, t0.elapsed())
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let study = Study::from_path(std::path::Path::new(&a[1])).unwrap();
    let ideal = a.iter().any(|s| s == "ideal");
    // `steps=1.25e-4,1e-3,2e-3`: the first is the reference.
    let given: Option<Vec<f64>> = a
        .iter()
        .find_map(|s| s.strip_prefix("steps="))
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect());
    let seeds: Option<u64> = a
        .iter()
        .find_map(|s| s.strip_prefix("seeds="))
        .map(|v| v.parse().unwrap());
    let steps: &[f64] = if let Some(g) = &given {
        g
    } else if a.iter().any(|s| s == "fine") {
        &[3.125e-5, 6.25e-5, 1.25e-4, 2.5e-4]
    } else {
        &[1.25e-4, 2.5e-4, 5e-4, 1e-3, 2e-3, 2.5e-3, 5e-3, 1e-2]
    };
    for i in 0..study.controllers.len() {
        let mut s = study.scenario(i);
        if ideal && let TimeMode::Digital(d) = &mut s.time {
            d.position_step = 0.0;
            d.pressure_bits = 0;
            d.dac_bits = 0;
        }
        if let Some(n) = seeds {
            let rmse = |h: f64| -> Vec<f64> {
                (1..=n)
                    .map(|seed| {
                        let s = Scenario { seed, ..s.clone() };
                        run_at(&s, h).0.metrics.rmse_mm
                    })
                    .collect()
            };
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            let reference = rmse(steps[0]);
            println!(
                "controller {i}: {n} seeds, mean RMSE {:.6}",
                mean(&reference)
            );
            for &h in &steps[1..] {
                let r = rmse(h);
                let worst = r
                    .iter()
                    .zip(&reference)
                    .map(|(a, b)| (a / b - 1.0).abs())
                    .fold(0.0, f64::max);
                println!(
                    "  h {:>6.3} ms mean RMSE {:.6} rel {:+.2e} worst single run {:.2e}",
                    h * 1e3,
                    mean(&r),
                    mean(&r) / mean(&reference) - 1.0,
                    worst
                );
            }
            continue;
        }
        let (rf, xf, _) = run_at(&s, steps[0]);
        println!(
            "controller {i}: ref RMSE {:.6} status {:?}",
            rf.metrics.rmse_mm, rf.status
        );
        for &h in &steps[1..] {
            let (o, x, el) = run_at(&s, h);
            let dx = x
                .iter()
                .zip(&xf)
                .map(|(a, b)| (a.0 - b.0).abs())
                .fold(0.0, f64::max);
            let dp = x
                .iter()
                .zip(&xf)
                .map(|(a, b)| (a.1 - b.1).abs())
                .fold(0.0, f64::max);
            println!(
                "  h {:>6.3} ms RMSE {:.6} rel {:+.2e} max|dx| {:.2e} mm max|dp1| {:.2e} Pa {:?} steps {} {:?}",
                h * 1e3,
                o.metrics.rmse_mm,
                o.metrics.rmse_mm / rf.metrics.rmse_mm - 1.0,
                dx * 1e3,
                dp,
                o.status,
                o.steps,
                el
            );
        }
    }
}
