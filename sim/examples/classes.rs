use pouch_sim::study::Study;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let study = Study::from_path(std::path::Path::new(&a[1])).unwrap();
    for c in 0..study.controllers.len() {
        let s = study.scenario(c);
        let o = pouch_sim::simulate(&s, |_| {});
        println!("{:<10} {:?} rmse {:.4} osc {:?} clamp {:.3}", study.controllers[c].kind().id(), o.status, o.metrics.rmse_mm, o.oscillation, o.clamp_share);
    }
}
