use pouch_sim::study::Study;
use pouch_sim::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&args[1]).unwrap();
    let study = Study::from_str(&text, &args[1]).unwrap();
    for i in 0..study.controllers.len() {
        let mut s = study.scenario(i);
        if let Some(step) = args.get(2) {
            s.step = step.parse().unwrap();
        }
        let mut sq45 = 0.0;
        let mut n45 = 0usize;
        let t0 = std::time::Instant::now();
        let out = simulate(&s, |smp| {
            if smp.t >= 4.5 - 1e-9 {
                let e = (smp.xd - smp.x) * 1e3;
                sq45 += e * e;
                n45 += 1;
            }
        });
        let el = t0.elapsed();
        println!(
            "{:?} status {:?} rmse {:.4e} mae {:.4e} max {:.4e} rmse45 {:.4e} steps {} contacts {} clamp {:.3} peak {:.1} {:.1} time {:?}",
            s.controller.kind(),
            out.status,
            out.metrics.rmse_mm,
            out.metrics.mae_mm,
            out.metrics.max_error_mm,
            (sq45 / n45 as f64).sqrt(),
            out.steps,
            out.stroke_contacts,
            out.metrics.clamp_time_s,
            out.metrics.peak_p1_mbar,
            out.metrics.peak_p2_mbar,
            el
        );
    }
}
