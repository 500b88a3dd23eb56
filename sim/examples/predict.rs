//! `predict STUDY`: the sampled-loop stability prediction beside the simulated status, for
//! each controller of a study over a few sampling periods.
use pouch_sim::analysis::sampled_stability::predict;
use pouch_sim::config::study::Study;
use pouch_sim::run::closed_loop::TimeMode;

fn main() {
    let path = std::env::args().nth(1).expect("study file");
    let study = Study::from_path(std::path::Path::new(&path)).expect("study");
    for c in 0..study.controllers.len() {
        for ts in [0.001, 0.002, 0.005, 0.01, 0.02] {
            let mut s = study.scenario(c);
            s.time = TimeMode::Digital(pouch_sim::run::digital::DigitalSettings {
                ts,
                ..study.digital
            });
            let t0 = std::time::Instant::now();
            let p = predict(&s, 1.0).expect("digital");
            let dt = t0.elapsed();
            let o = pouch_sim::simulate(&s, |_| {});
            println!(
                "{:<10} ts {ts:<6} rho {:.4} (median {:.4}, {:.1} Hz, {} points, {:.1} ms)  sim {:?} rmse {:.4} osc {:.1} Hz",
                study.controllers[c].kind().id(),
                p.rho_max,
                p.rho_median,
                p.frequency_hz,
                p.points,
                dt.as_secs_f64() * 1e3,
                o.status,
                o.metrics.rmse_mm,
                o.oscillation.frequency_hz
            );
        }
    }
}
