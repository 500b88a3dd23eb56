//! Profiling helper (`valgrind --tool=callgrind`, `perf record`; README, Performance):
//!
//! - `prof STUDY INDEX RUNS [batch]` runs one controller's nominal scenario repeatedly, alone
//!   or [`LANES`] at a time ([`pouch_sim::run::closed_loop::simulate_batch`]);
//! - `prof openloop RUNS FLOOR` runs `RUNS` open-loop batches of 8 plants
//!   ([`simulate_open_loop_batch`]) as `pouch-id fit` does: 6 s of a step test commanded and
//!   sampled every 10 ms, 1 ms steps, at least `FLOOR` sub-steps each.
use pouch_sim::config::study::Study;
use pouch_sim::model::params::Plant;
use pouch_sim::model::units::mbar_gauge_to_pa;
use pouch_sim::numeric::lanes::LANES;
use pouch_sim::run::closed_loop::{simulate, simulate_batch};
use pouch_sim::run::disturbance::Disturbance;
use pouch_sim::run::open_loop::simulate_open_loop_batch;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        eprintln!("usage: prof STUDY INDEX RUNS [batch] | prof openloop RUNS FLOOR");
        std::process::exit(2);
    }
    if a[1] == "openloop" {
        open_loop(a[2].parse().unwrap(), a[3].parse().unwrap());
        return;
    }
    let study = Study::from_path(std::path::Path::new(&a[1])).unwrap();
    let s = study.scenario(a[2].parse().unwrap());
    let n: usize = a[3].parse().unwrap();
    let batch = a.get(4).is_some_and(|b| b == "batch");
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    if batch {
        let group = vec![s; LANES];
        for _ in 0..n.div_ceil(LANES) {
            acc += simulate_batch(&group)[0].metrics.rmse_mm;
        }
    } else {
        for _ in 0..n {
            acc += simulate(&s, |_| {}).metrics.rmse_mm;
        }
    }
    let runs = if batch { n.div_ceil(LANES) * LANES } else { n };
    println!("{:?} per run ({acc})", t0.elapsed() / runs as u32);
}

/// `runs` batches of 8 plants (ν and c ±10 % around the default) under a step from 150/150 to
/// 30/350 mbar at 0.5 s, with a sub-step floor of `floor`.
fn open_loop(runs: usize, floor: usize) {
    let base = Plant::default();
    let pa = |m| mbar_gauge_to_pa(m, base.p_atm);
    let plants: Vec<Plant> = (0..8)
        .map(|k| Plant {
            nu: base.nu * (0.9 + 0.025 * k as f64),
            damping: base.damping * (1.1 - 0.025 * k as f64),
            ..base
        })
        .collect();
    let times: Vec<f64> = (0..=600).map(|i| i as f64 * 0.01).collect();
    let schedule: Vec<(f64, [f64; 2])> = times
        .iter()
        .map(|&t| {
            (
                t,
                if t < 0.5 {
                    [pa(150.0); 2]
                } else {
                    [pa(30.0), pa(350.0)]
                },
            )
        })
        .collect();
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    for _ in 0..runs {
        let out = simulate_open_loop_batch(
            &plants,
            0.0,
            [0.0, 0.0, pa(150.0), pa(150.0)],
            &schedule,
            &times,
            &Disturbance::None,
            1e-3,
            |_| floor,
        );
        acc += out.iter().map(|r| r.as_ref().unwrap()[300][0]).sum::<f64>();
    }
    println!(
        "{:?} per batch of 8 (Σ x(3 s) = {acc})",
        t0.elapsed() / runs as u32
    );
}
