//! Profiling helper: `prof STUDY INDEX RUNS` runs one controller's nominal scenario repeatedly.
use pouch_sim::study::Study;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let study = Study::from_path(std::path::Path::new(&a[1])).unwrap();
    let s = study.scenario(a[2].parse().unwrap());
    let n: usize = a[3].parse().unwrap();
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    for _ in 0..n {
        acc += pouch_sim::simulate(&s, |_| {}).metrics.rmse_mm;
    }
    println!("{:?} per run ({acc})", t0.elapsed() / n as u32);
}
