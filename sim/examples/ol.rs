use pouch_sim::*;
use pouch_sim::units::mbar_gauge_to_pa;
fn main() {
    let p = Plant::default();
    let pa = |m| mbar_gauge_to_pa(m, p.p_atm);
    let y0 = [0.0, 0.0, pa(150.0), pa(150.0)];
    let schedule = [(0.0, [pa(150.0), pa(150.0)]), (0.5, [pa(30.0), pa(350.0)])];
    let times: Vec<f64> = (0..=400).map(|i| i as f64 * 0.01).collect();
    let step: f64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(1e-3);
    match pouch_sim::open_loop::simulate_open_loop(&p, 0.0, y0, &schedule, &times, &disturbance::Disturbance::None, step) {
        Ok(v) => for (t, y) in times.iter().zip(v).step_by(20) { println!("{t:.2} {:.6} {:.6} {:.3} {:.3} k={:.3e}", y[0]*1e3, y[1]*1e3, (y[2]-p.p_atm)/100.0, (y[3]-p.p_atm)/100.0, p.mechanical_stiffness(&y)); },
        Err(t) => println!("failed at {t}"),
    }
}
