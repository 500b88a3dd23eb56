//! `cargo bench -p pouch-identify`: wall time of `pouch-id fit` on the two reference recordings
//! (`datasets/reference`, a copy of `../shared/data`), four parameters with standard errors and
//! profile intervals, on all cores (issue target: ≤ 2 s on this 2-core machine). A plain
//! harness: one warm-up fit, then the median and the spread of repeated fits.

use std::path::Path;
use std::time::Instant;

use pouch_identify::command::cli::{FitOptions, run_fit};

fn main() {
    // `cargo test` runs benches without --bench; only measure when asked to.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/reference");
    let opts = FitOptions::new(vec![data.join("step_up.csv"), data.join("step_down.csv")]);
    let fit = || {
        let t0 = Instant::now();
        let (_, result) = run_fit(&opts).expect("the reference fit runs");
        (t0.elapsed().as_secs_f64(), result)
    };
    let (_, result) = fit();
    let mut times: Vec<f64> = (0..7).map(|_| fit().0).collect();
    times.sort_by(f64::total_cmp);
    println!(
        "pouch-id fit step_up + step_down, 4 parameters with profiles: median {:.3} s (min {:.3}, max {:.3}) on {} threads",
        times[times.len() / 2],
        times[0],
        times[times.len() - 1],
        rayon::current_num_threads()
    );
    let sims = result.simulations;
    let total = sims.total().batches as f64;
    for (stage, s) in [
        ("global stage (multistart)", sims.global),
        ("uncertainty at the optimum", sims.uncertainty),
        ("profiles", sims.profiles),
        ("verdicts, RMSE", sims.verdicts),
    ] {
        println!(
            "  {stage:<28} {:>6} plant runs in {:>6} four-lane batches ({:.1} %)",
            s.runs,
            s.batches,
            100.0 * s.batches as f64 / total
        );
    }
    for p in &result.parameters {
        println!(
            "  {:<14} {:.5e}  95 % [{:.5e}, {:.5e}]  identifiable: {}",
            p.name, p.estimate, p.ci95[0], p.ci95[1], p.identifiable
        );
    }
}
