//! `figures`: the MODEL.md §9 figures of the bundled `paper_sim` and `paper_rig` studies for
//! both flow laws (`laminar_ratio` 1 and the default 0.999), RMSE over t ≥ 4 s and t ≥ 4.5 s,
//! with the engine's step.
use pouch_sim::config::study::Study;

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies");
    for name in ["paper_sim.toml", "paper_rig.toml"] {
        let study = Study::from_path(&root.join(name)).expect("bundled study");
        for laminar_ratio in [1.0, 0.999] {
            for (i, c) in study.controllers.iter().enumerate() {
                let mut s = study.scenario(i);
                s.plant.laminar_ratio = laminar_ratio;
                s.model.laminar_ratio = laminar_ratio;
                let mut e = Vec::new();
                let out = pouch_sim::simulate(&s, |smp| {
                    if smp.t >= 4.5 - 1e-9 {
                        e.push((smp.xd - smp.x) * 1e3);
                    }
                });
                let late = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
                println!(
                    "{name:<15} laminar_ratio {laminar_ratio:<5} {:<10} RMSE t≥4 {:.5} mm, t≥4.5 {:.3e} mm, max|e| {:.4} mm, {:?}, {} steps",
                    c.kind().id(),
                    out.metrics.rmse_mm,
                    late,
                    out.metrics.max_error_mm,
                    out.status,
                    out.steps
                );
            }
        }
    }
}
