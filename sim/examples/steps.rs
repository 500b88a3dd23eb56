use pouch_sim::closed_loop::TimeMode;
use pouch_sim::digital::DigitalSettings;
use pouch_sim::study::Study;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let study = Study::from_path(std::path::Path::new(&a[1])).unwrap();
    let ideal = a.get(2).map(|s| s == "ideal").unwrap_or(false);
    for c in 0..study.controllers.len() {
        let mut line = format!("{:<10}", study.controllers[c].kind().id());
        for step in [1e-4, 2.5e-4, 5e-4, 1e-3, 2e-3, 2.5e-3, 5e-3, 1e-2] {
            let mut s = study.scenario(c);
            if ideal { if let TimeMode::Digital(d) = s.time { s.time = TimeMode::Digital(DigitalSettings { position_step: 0.0, pressure_bits: 0, dac_bits: 0, ..d }); } }
            s.step = step;
            let t0 = std::time::Instant::now();
            let o = pouch_sim::simulate(&s, |_| {});
            line += &format!(" {:.5e}({:.1}ms,{})", o.metrics.rmse_mm, t0.elapsed().as_secs_f64()*1e3, o.steps);
        }
        println!("{line}");
    }
}
