//! Latency helper: `latency` times 22 000 held ETDRK4 steps of the plant kernel (one 22 s run's
//! worth at 1 ms) as one chain, and as two and four independent chains interleaved in the same
//! loop. If k chains cost about what one does, a run alone is bound by the latency of its
//! dependency chain (each stage waits for the last one's square roots), not by throughput.
use pouch_sim::model::kernel::PlantKernel;
use pouch_sim::model::params::PlantParams;
use pouch_sim::numeric::integrator::{Exponential, rk4_step};
use std::hint::black_box;
use std::time::Instant;

const STEPS: usize = 22_000;

fn chains<const K: usize>(kernel: &PlantKernel, coef: &Exponential) -> f64 {
    let p = 101_325.0 + 15_000.0;
    let mut y: [[f64; 4]; K] = std::array::from_fn(|i| [0.0, 0.0, p + 10.0 * i as f64, p]);
    let sp: [[f64; 2]; K] = std::array::from_fn(|i| [p + 2_000.0 + i as f64, p - 1_000.0]);
    let mut best = f64::INFINITY;
    for _ in 0..30 {
        let t0 = Instant::now();
        for step in 0..STEPS {
            let t = step as f64 * 1e-3;
            for k in 0..K {
                let mut f = |_t: f64, s: &[f64; 4]| kernel.rates(s, sp[k], -0.1);
                y[k] = rk4_step::<f64, 4, 1>(&mut f, t, &y[k], coef);
            }
        }
        best = best.min(t0.elapsed().as_secs_f64());
        black_box(&y);
    }
    best
}

fn main() {
    let plant = PlantParams::default().resolve().unwrap();
    let kernel = PlantKernel::new(&plant);
    let coef = Exponential::new(-plant.damping / plant.mass, 1e-3);
    let one = chains::<1>(&kernel, &coef);
    let two = chains::<2>(&kernel, &coef);
    let four = chains::<4>(&kernel, &coef);
    println!(
        "22 000 held steps (fastest of 30): one chain {:.3} ms",
        one * 1e3
    );
    println!(
        "  two chains interleaved  {:.3} ms ({:.2}x one chain for 2x the work)",
        two * 1e3,
        two / one
    );
    println!(
        "  four chains interleaved {:.3} ms ({:.2}x one chain for 4x the work)",
        four * 1e3,
        four / one
    );
    println!("  per step of one chain {:.1} ns", one / STEPS as f64 * 1e9);
}
