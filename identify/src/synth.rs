//! Synthetic step recordings in the format of `../shared/data/README.md`.
//!
//! From rest at `P1 = P2 = P_rest`, the set points step at `t_step` to `(P1, P2)`; samples at
//! 100 Hz. The position is quantized to the encoder step (0.01 mm); the pressures get Gaussian
//! noise (σ = 0.5 mbar) and 14-bit quantization over 1034 mbar — the sensors of the data
//! README. `noise = false` records the exact values.

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use pouch_sim::digital::{Converter, quantize};
use pouch_sim::disturbance::Disturbance;
use pouch_sim::open_loop::simulate_open_loop;
use pouch_sim::params::Plant;
use pouch_sim::units::{mbar_gauge_to_pa, pa_to_mbar_gauge};

/// What to record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTest {
    /// Set points before the step, mbar gauge.
    pub rest_mbar: [f64; 2],
    /// Set points after the step, mbar gauge.
    pub step_mbar: [f64; 2],
    /// Step time, s.
    pub t_step: f64,
    /// Length, s.
    pub duration: f64,
    /// Sampling period, s.
    pub ts: f64,
    /// Sensor noise and quantization.
    pub noise: bool,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for StepTest {
    fn default() -> Self {
        Self {
            rest_mbar: [150.0, 150.0],
            step_mbar: [30.0, 350.0],
            t_step: 0.5,
            duration: 3.0,
            ts: 0.01,
            noise: true,
            seed: 1,
        }
    }
}

/// The CSV text of a step test of `plant`.
pub fn step_csv(plant: &Plant, test: &StepTest) -> Result<String, f64> {
    let pa = |m: f64| mbar_gauge_to_pa(m, plant.p_atm);
    let n = (test.duration / test.ts).round() as usize;
    let times: Vec<f64> = (0..=n).map(|k| k as f64 * test.ts).collect();
    let cmd = |t: f64| {
        if t < test.t_step - 1e-12 {
            test.rest_mbar
        } else {
            test.step_mbar
        }
    };
    let schedule: Vec<(f64, [f64; 2])> = times.iter().map(|&t| (t, cmd(t).map(pa))).collect();
    let y0 = [0.0, 0.0, pa(test.rest_mbar[0]), pa(test.rest_mbar[1])];
    let states = simulate_open_loop(
        plant,
        0.0,
        y0,
        &schedule,
        &times,
        &Disturbance::None,
        1e-4,
        |_| 1,
    )?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(test.seed);
    let normal = Normal::new(0.0, 0.5).expect("valid");
    let sensor = Converter::new(14, 1034.0);
    let mut out = String::from("t_s,p1_cmd_mbar,p2_cmd_mbar,x_mm,p1_mbar,p2_mbar\n");
    for (t, s) in times.iter().zip(&states) {
        let c = cmd(*t);
        let x_mm = s[0] * 1e3;
        let (x, p1, p2) = if test.noise {
            let mut p =
                |v: f64| sensor.convert(pa_to_mbar_gauge(v, plant.p_atm) + normal.sample(&mut rng));
            (quantize(x_mm, 0.01), p(s[2]), p(s[3]))
        } else {
            (
                x_mm,
                pa_to_mbar_gauge(s[2], plant.p_atm),
                pa_to_mbar_gauge(s[3], plant.p_atm),
            )
        };
        out.push_str(&format!(
            "{t:.4},{:.1},{:.1},{x:.5},{p1:.3},{p2:.3}\n",
            c[0], c[1]
        ));
    }
    Ok(out)
}
