//! Synthetic step recordings in the format of `../shared/data/README.md`.
//!
//! From rest at `P1 = P2 = P_rest`, the set points step at each of the test's times to its
//! `(P1, P2)`; samples every `ts` (100 Hz by default). The position is quantized to the encoder
//! step (0.01 mm); the pressures get Gaussian noise (σ = 0.5 mbar) and 14-bit quantization over
//! 0–1034 mbar — the sensors of the data README, which clip outside that range (reported:
//! [`Synthetic::clipped`]). `noise = false` records the exact values.

use rand_distr::{Distribution, Normal};

use pouch_sim::model::params::Plant;
use pouch_sim::model::units::{mbar_gauge_to_pa, pa_to_mbar_gauge};
use pouch_sim::run::digital::{Converter, quantize};
use pouch_sim::run::disturbance::Disturbance;
use pouch_sim::run::open_loop::simulate_open_loop;

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct StepTest {
    /// Set points before the first step, mbar gauge.
    pub rest_mbar: [f64; 2],
    /// The steps: from each time (s, increasing) on, its set points (mbar gauge).
    pub steps: Vec<(f64, [f64; 2])>,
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
            steps: vec![(0.5, [30.0, 350.0])],
            duration: 3.0,
            ts: 0.01,
            noise: true,
            seed: 1,
        }
    }
}

/// The pressure sensors' range, mbar gauge (the data README's 14-bit sensor).
pub const SENSOR_RANGE_MBAR: f64 = 1034.0;

/// A synthetic recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Synthetic {
    /// The CSV text.
    pub csv: String,
    /// Channels whose true value left the sensor's range, with the first time it did (s): their
    /// recorded values are clipped there.
    pub clipped: Vec<(String, f64)>,
}

/// The CSV text of a step test of `plant`.
pub fn step_csv(plant: &Plant, test: &StepTest) -> Result<String, f64> {
    step_recording(plant, test).map(|s| s.csv)
}

/// A step test of `plant`: the CSV text and what clipped.
pub fn step_recording(plant: &Plant, test: &StepTest) -> Result<Synthetic, f64> {
    let pa = |m: f64| mbar_gauge_to_pa(m, plant.p_atm);
    let n = (test.duration / test.ts).round() as usize;
    let times: Vec<f64> = (0..=n).map(|k| k as f64 * test.ts).collect();
    let cmd = |t: f64| {
        test.steps
            .iter()
            .rev()
            .find(|(at, _)| t >= at - 1e-12)
            .map_or(test.rest_mbar, |(_, p)| *p)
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
    let mut rng = pouch_sim::random::rng::seeded(test.seed);
    let normal = Normal::new(0.0, 0.5).expect("valid");
    let sensor = Converter::new(14, SENSOR_RANGE_MBAR);
    let mut out = String::from("t_s,p1_cmd_mbar,p2_cmd_mbar,x_mm,p1_mbar,p2_mbar\n");
    let mut clipped: Vec<(String, f64)> = Vec::new();
    for (t, s) in times.iter().zip(&states) {
        let c = cmd(*t);
        let x_mm = s[0] * 1e3;
        for (k, ch) in ["p1_mbar", "p2_mbar"].into_iter().enumerate() {
            let g = pa_to_mbar_gauge(s[2 + k], plant.p_atm);
            if test.noise
                && !(0.0..=SENSOR_RANGE_MBAR).contains(&g)
                && !clipped.iter().any(|(c, _)| c == ch)
            {
                clipped.push((ch.to_string(), *t));
            }
        }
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
    Ok(Synthetic { csv: out, clipped })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two steps: the set points follow the schedule row by row, a 2000 mbar step clips the
    /// sensor and says when, the sample rate sets the rows.
    #[test]
    fn step_sequences_rates_and_clipping() {
        let plant = pouch_sim::PlantParams::default().resolve().unwrap();
        let test = StepTest {
            steps: vec![(0.5, [30.0, 2000.0]), (1.0, [350.0, 30.0])],
            duration: 1.5,
            ts: 0.005,
            ..StepTest::default()
        };
        let s = step_recording(&plant, &test).unwrap();
        let rows: Vec<Vec<f64>> = s
            .csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(rows.len(), 301);
        for r in &rows {
            let want = if r[0] < 0.5 {
                [150.0, 150.0]
            } else if r[0] < 1.0 {
                [30.0, 2000.0]
            } else {
                [350.0, 30.0]
            };
            assert_eq!([r[1], r[2]], want, "t = {}", r[0]);
        }
        assert_eq!(s.clipped.len(), 1, "{:?}", s.clipped);
        assert_eq!(s.clipped[0].0, "p2_mbar");
        assert!((0.5..1.0).contains(&s.clipped[0].1));
        assert!(rows.iter().all(|r| r[5] <= SENSOR_RANGE_MBAR));
        let calm = step_recording(&plant, &StepTest::default()).unwrap();
        assert!(calm.clipped.is_empty());
    }
}
