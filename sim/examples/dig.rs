use pouch_sim::closed_loop::TimeMode;
use pouch_sim::digital::DigitalSettings;
use pouch_sim::study::Study;
use pouch_sim::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&args[1]).unwrap();
    let study = Study::from_str(&text, &args[1]).unwrap();
    let i: usize = args[2].parse().unwrap();
    let s = study.scenario(i);
    let c = simulate(&s, |_| {});
    println!("continuous {:.6e}", c.metrics.rmse_mm);
    for ts in [2e-3, 1e-3, 5e-4, 2e-4, 1e-4, 5e-5] {
        let mut d = s.clone();
        d.time = TimeMode::Digital(DigitalSettings::ideal(ts));
        let o = simulate(&d, |_| {});
        println!(
            "ts {ts:e} rmse {:.6e} rel {:.4} max {:.4} clamp {:.4}",
            o.metrics.rmse_mm,
            o.metrics.rmse_mm / c.metrics.rmse_mm - 1.0,
            o.metrics.max_error_mm,
            o.metrics.clamp_time_s
        );
    }
}
