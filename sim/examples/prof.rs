use pouch_sim::study::Study;
use pouch_sim::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let study = Study::from_path(std::path::Path::new(&args[1])).unwrap();
    let mut s = study.scenario(args[2].parse().unwrap());
    s.step = args[3].parse().unwrap();
    let n: usize = args[4].parse().unwrap();
    let t0 = std::time::Instant::now();
    let mut acc = 0.0;
    for _ in 0..n {
        acc += simulate(&s, |_| {}).metrics.rmse_mm;
    }
    println!("{:?} per run, {acc}", t0.elapsed() / n as u32);
}
