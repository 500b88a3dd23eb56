//! Profiling helper: `prof STUDY INDEX RUNS [batch]` runs one controller's nominal scenario
//! repeatedly, alone or [`LANES`] at a time ([`pouch_sim::run::closed_loop::simulate_batch`]).
use pouch_sim::config::study::Study;
use pouch_sim::numeric::lanes::LANES;
use pouch_sim::run::closed_loop::{simulate, simulate_batch};
fn main() {
    let a: Vec<String> = std::env::args().collect();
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
