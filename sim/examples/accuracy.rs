//! Accuracy helper: `accuracy STUDY [ideal] [fine] [steps=a,b,c] [seeds=N [disturbances]]
//! [ts=T]` runs every controller at several integrator steps and prints RMSE and the largest
//! position difference from the finest step (`fine`: steps from 31.25 µs to 0.25 ms, to see
//! whether the reference itself has converged; `steps=a,b,c`: these steps, the first as the
//! reference). `seeds=N` runs sensor-noise seeds 1..=N instead and prints, per step, the mean
//! RMSE over the seeds and its change from the reference (the halving rule of MODEL.md §5 for
//! runs whose sensor codes flip with any change of the integration), plus the largest
//! single-run change; with `disturbances`, each seed also draws the study's random disturbance
//! anew (as `pouch-mc` does per sample), so that runs without sensor noise vary too. `ts=T`
//! replaces the digital sampling period (s), as a `[sweep] ts` cell does.
//!
//! Every step `h` of the list whose half `h/2` is in it too gets a second figure, `halving`:
//! the change of (mean) RMSE from `h/2` to `h`, the rule itself. The steps are taken as given
//! (`fixed_step`), beyond the engine's automatic step; `10/3` ms is written `0.0033333333333333335`
//! (or `10/3e3`: a fraction `a/b` is read as `a / b`).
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

/// A step as written on the command line: a number, or `a/b`.
fn parse_step(v: &str) -> f64 {
    match v.split_once('/') {
        Some((a, b)) => a.parse::<f64>().unwrap() / b.parse::<f64>().unwrap(),
        None => v.parse().unwrap(),
    }
}

/// The change from the value at `h/2` to the value at `h`, where `h/2` is among `steps` (and
/// already run: steps in increasing order).
fn halving(steps: &[f64], values: &[f64], h: f64, value: f64) -> String {
    steps
        .iter()
        .position(|&g| (g * 2.0 / h - 1.0).abs() < 1e-9)
        .filter(|&j| j < values.len())
        .map(|j| format!(" halving {:+.2e}", value / values[j] - 1.0))
        .unwrap_or_default()
}

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let study = Study::from_path(std::path::Path::new(&a[1])).unwrap();
    let ideal = a.iter().any(|s| s == "ideal");
    let draw_disturbances = a.iter().any(|s| s == "disturbances");
    let ts: Option<f64> = a.iter().find_map(|s| s.strip_prefix("ts=")).map(parse_step);
    // `steps=1.25e-4,1e-3,2e-3`: the first is the reference.
    let given: Option<Vec<f64>> = a
        .iter()
        .find_map(|s| s.strip_prefix("steps="))
        .map(|l| l.split(',').map(parse_step).collect());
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
        if let TimeMode::Digital(d) = &mut s.time {
            if ideal {
                d.position_step = 0.0;
                d.pressure_bits = 0;
                d.dac_bits = 0;
            }
            if let Some(ts) = ts {
                d.ts = ts;
            }
        }
        if let Some(n) = seeds {
            let rmse = |h: f64| -> Vec<f64> {
                (1..=n)
                    .map(|seed| {
                        let mut s = Scenario { seed, ..s.clone() };
                        if draw_disturbances {
                            s.disturbance = study.disturbance(seed);
                        }
                        run_at(&s, h).0.metrics.rmse_mm
                    })
                    .collect()
            };
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
            let runs: Vec<Vec<f64>> = steps.iter().map(|&h| rmse(h)).collect();
            let means: Vec<f64> = runs.iter().map(|r| mean(r)).collect();
            println!("controller {i}: {n} seeds, mean RMSE {:.6}", means[0]);
            for (k, &h) in steps.iter().enumerate().skip(1) {
                let worst = runs[k]
                    .iter()
                    .zip(&runs[0])
                    .map(|(a, b)| (a / b - 1.0).abs())
                    .fold(0.0, f64::max);
                // The standard error of the mean change (paired: the same seeds at both steps).
                let d: Vec<f64> = runs[k].iter().zip(&runs[0]).map(|(a, b)| a - b).collect();
                let d_mean = mean(&d);
                let se = (d.iter().map(|x| (x - d_mean).powi(2)).sum::<f64>()
                    / (d.len().max(2) - 1) as f64
                    / d.len() as f64)
                    .sqrt()
                    / means[0];
                println!(
                    "  h {:>6.3} ms mean RMSE {:.6} rel {:+.2e} (± {:.1e}) worst single run {:.2e}{}",
                    h * 1e3,
                    means[k],
                    means[k] / means[0] - 1.0,
                    se,
                    worst,
                    halving(steps, &means, h, means[k])
                );
            }
            continue;
        }
        let (rf, xf, _) = run_at(&s, steps[0]);
        println!(
            "controller {i}: ref RMSE {:.6} status {:?}",
            rf.metrics.rmse_mm, rf.status
        );
        let mut rmses = vec![rf.metrics.rmse_mm];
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
            rmses.push(o.metrics.rmse_mm);
            println!(
                "  h {:>6.3} ms RMSE {:.6} rel {:+.2e}{} max|dx| {:.2e} mm max|dp1| {:.2e} Pa {:?} steps {} {:?}",
                h * 1e3,
                o.metrics.rmse_mm,
                o.metrics.rmse_mm / rf.metrics.rmse_mm - 1.0,
                halving(steps, &rmses, h, o.metrics.rmse_mm),
                dx * 1e3,
                dp,
                o.status,
                o.steps,
                el
            );
        }
    }
}
