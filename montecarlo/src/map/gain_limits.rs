//! Gain limits from a map, as ranges: per controller, gain and setting of every other swept
//! knob, the grid values of the gain whose cell is ok in at least [`OK_SHARE`] of its samples
//! (simulated) and those whose linearised loop has a spectral radius below 1 (predicted),
//! each summed up as [`OkRanges`]: the lowest and highest ok value, the maximal runs of
//! consecutive ok grid values, and whether a failing value lies inside (between the lowest and
//! the highest ok value), below or above them. "Ok up to the grid's top" is said only when no
//! value fails.

use crate::map::gain_map::CellSummary;
use crate::map::sweep::Sweep;

/// Share of ok samples that makes a cell ok.
pub const OK_SHARE: f64 = 0.95;

/// Where a gain is ok on its grid.
#[derive(Debug, Clone, PartialEq)]
pub struct OkRanges {
    /// Lowest ok grid value (none: no value is ok).
    pub low: Option<f64>,
    /// Highest ok grid value.
    pub high: Option<f64>,
    /// Maximal runs of consecutive ok grid values, ascending, as (first, last).
    pub ranges: Vec<(f64, f64)>,
    /// Some grid value between `low` and `high` fails.
    pub fails_inside: bool,
    /// Some grid value below `low` fails (with no ok value: some value fails).
    pub fails_below: bool,
    /// Some grid value above `high` fails: the upper limit lies inside the grid.
    pub fails_above: bool,
}

impl OkRanges {
    /// The ranges of `points` (grid value, ok), in any order.
    pub fn of(points: &[(f64, bool)]) -> Self {
        let mut p = points.to_vec();
        p.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut ranges: Vec<(f64, f64)> = Vec::new();
        let mut open = false;
        for &(v, ok) in &p {
            match (ok, open) {
                (true, true) => ranges.last_mut().expect("open").1 = v,
                (true, false) => ranges.push((v, v)),
                _ => {}
            }
            open = ok;
        }
        let low = ranges.first().map(|r| r.0);
        let high = ranges.last().map(|r| r.1);
        let failing = |f: &dyn Fn(f64) -> bool| p.iter().any(|&(v, ok)| !ok && f(v));
        Self {
            low,
            high,
            fails_inside: ranges.len() > 1,
            fails_below: failing(&|v| low.is_none_or(|l| v < l)),
            fails_above: high.is_some_and(|h| failing(&|v| v > h)),
            ranges,
        }
    }

    /// The ranges as text: `[90, 180]; [360]` (a single value once), or `none`.
    pub fn ranges_text(&self) -> String {
        if self.ranges.is_empty() {
            return "none".into();
        }
        self.ranges
            .iter()
            .map(|&(a, b)| {
                if a == b {
                    format!("[{a}]")
                } else {
                    format!("[{a}, {b}]")
                }
            })
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// What a user should read, in words.
    pub fn describe(&self) -> String {
        let (Some(low), Some(high)) = (self.low, self.high) else {
            return "no grid value is ok".into();
        };
        let mut s = if self.fails_inside {
            format!(
                "ok only on {} — values between {low} and {high} FAIL",
                self.ranges_text()
            )
        } else if low == high {
            format!("ok only at {low}")
        } else {
            format!("ok from {low} to {high}")
        };
        s.push_str(match (self.fails_below, self.fails_above) {
            (true, true) => "; fails below and above",
            (true, false) => "; fails below, no failure up to the grid's top",
            (false, true) => "; fails above (limit inside the grid)",
            (false, false) => "; no failure on the grid",
        });
        s
    }
}

/// The ok ranges of one gain at one setting of the other knobs.
#[derive(Debug, Clone, PartialEq)]
pub struct GainLimit {
    /// Controller index (study order).
    pub controller: usize,
    /// The gain.
    pub gain: String,
    /// The other knobs of the controller and their values.
    pub others: Vec<(String, f64)>,
    /// Where the cells are ok (simulated).
    pub simulated: OkRanges,
    /// Where the loop is predicted stable (ρ < 1; nothing without a prediction).
    pub predicted: OkRanges,
    /// Smallest grid value tried.
    pub grid_min: f64,
    /// Largest grid value tried.
    pub grid_max: f64,
}

/// The largest `value` whose flag is true.
pub fn largest_true(points: &[(f64, bool)]) -> Option<f64> {
    OkRanges::of(points).high
}

/// Every gain limit of a map.
pub fn gain_limits(sweep: &Sweep, cells: &[CellSummary]) -> Vec<GainLimit> {
    let mut out = Vec::new();
    for (c, axes) in sweep.axes.iter().enumerate() {
        let mine: Vec<&CellSummary> = cells.iter().filter(|s| s.cell.controller == c).collect();
        for (g, axis) in axes.iter().enumerate().filter(|(_, a)| a.gain) {
            // Group the cells by the values of every other axis.
            let mut groups: Vec<(Vec<f64>, Vec<&CellSummary>)> = Vec::new();
            for s in &mine {
                let key: Vec<f64> = s
                    .cell
                    .values
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != g)
                    .map(|(_, v)| *v)
                    .collect();
                match groups.iter_mut().find(|(k, _)| *k == key) {
                    Some((_, v)) => v.push(s),
                    None => groups.push((key, vec![s])),
                }
            }
            for (key, members) in groups {
                let sim: Vec<(f64, bool)> = members
                    .iter()
                    .map(|s| (s.cell.values[g], s.cell_ok))
                    .collect();
                let predicted: Vec<(f64, bool)> = members
                    .iter()
                    .map(|s| (s.cell.values[g], s.prediction.is_some_and(|p| p.stable())))
                    .collect();
                let others = axes
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != g)
                    .map(|(_, a)| a.name.clone())
                    .zip(key)
                    .collect();
                out.push(GainLimit {
                    controller: c,
                    gain: axis.name.clone(),
                    others,
                    simulated: OkRanges::of(&sim),
                    predicted: OkRanges::of(&predicted),
                    grid_min: axis.values.iter().copied().fold(f64::MAX, f64::min),
                    grid_max: axis.values.iter().copied().fold(f64::MIN, f64::max),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    //! The known answer: a mass `m ẍ = u` under a sampled PD `u = −Kp x_k − Kd ẋ_k` with a
    //! zero-order hold of period T. Per period (exact for the held input)
    //! `x⁺ = x + T ẋ + T²/2 u/m`, `ẋ⁺ = ẋ + T u/m`; with `p = Kp/m`, `d = Kd/m` the
    //! characteristic polynomial is `z² − (2 − pT²/2 − dT) z + (1 − dT + pT²/2)`, and Jury's
    //! conditions give stability iff `pT/2 < d < 2/T`: the limit of Kd is `2m/T`.
    use super::*;
    use pouch_sim::analysis::classify::{ClassifySettings, OscillationDetector};
    use pouch_sim::analysis::linearize::{SampledLoop, dominant_eigenvalue, period_jacobian};
    use pouch_sim::numeric::integrator::{Exponential, rk4_step};

    struct SampledPd {
        m: f64,
        kp: f64,
        kd: f64,
        ts: f64,
        z: [f64; 2],
    }

    impl SampledPd {
        /// One period, integrated numerically (4 RK4 steps) under the held command.
        fn step(&self, z: [f64; 2]) -> [f64; 2] {
            let u = -self.kp * z[0] - self.kd * z[1];
            let h = self.ts / 4.0;
            let coef = Exponential::none(h);
            let mut rhs = |_t: f64, s: &[f64; 2]| [s[1], u / self.m];
            let mut s = z;
            for i in 0..4 {
                s = rk4_step::<f64, 2, 1>(&mut rhs, i as f64 * h, &s, &coef);
            }
            s
        }

        /// Simulated classification from x(0) = 1 mm: diverged beyond 1 m, else the
        /// oscillation detector over the last 4 s of 22 s (error in mm, command as "mbar").
        fn simulate_ok(&self) -> bool {
            let n = (22.0 / self.ts).round() as usize;
            let mut d = OscillationDetector::new(
                ClassifySettings::default(),
                0.0,
                n as f64 * self.ts,
                self.ts,
            );
            let mut z: [f64; 2] = [1e-3, 0.0];
            for k in 0..=n {
                if !z[0].is_finite() || z[0].abs() >= 1.0 {
                    return false;
                }
                let u = -self.kp * z[0] - self.kd * z[1];
                d.push(k as f64 * self.ts, -z[0] * 1e3, u);
                z = self.step(z);
            }
            !d.finish().persistent
        }
    }

    impl SampledLoop for SampledPd {
        fn state(&self) -> Vec<f64> {
            self.z.to_vec()
        }
        fn scales(&self) -> Vec<f64> {
            vec![1e-3, 1e-2]
        }
        fn period_map(&mut self, z: &[f64]) -> Vec<f64> {
            self.step([z[0], z[1]]).to_vec()
        }
    }

    /// Per grid value: (value, predicted stable) and (value, simulated ok).
    type Verdicts = (Vec<(f64, bool)>, Vec<(f64, bool)>);

    fn verdicts(grid: &[f64], make: impl Fn(f64) -> SampledPd) -> Verdicts {
        grid.iter()
            .map(|&v| {
                let mut l = make(v);
                let (rho, _) = dominant_eigenvalue(&period_jacobian(&mut l));
                ((v, rho < 1.0), (v, l.simulate_ok()))
            })
            .unzip()
    }

    #[test]
    fn prediction_and_simulation_find_the_closed_form_limit_of_a_sampled_pd() {
        let (m, kp, ts) = (1.0, 100.0, 0.01);
        let exact = 2.0 * m / ts; // 200
        let grid: Vec<f64> = (1..=12).map(|i| 30.0 * i as f64).collect();
        let (predicted, simulated) = verdicts(&grid, |kd| SampledPd {
            m,
            kp,
            kd,
            ts,
            z: [0.0; 2],
        });
        let p = largest_true(&predicted).unwrap();
        let s = largest_true(&simulated).unwrap();
        assert!(
            (p - exact).abs() <= 30.0,
            "predicted limit {p}, exact {exact}"
        );
        assert!(
            (s - exact).abs() <= 30.0,
            "simulated limit {s}, exact {exact}"
        );
        assert_eq!(p, 180.0);
        assert_eq!(s, 180.0);
    }

    #[test]
    fn the_sampling_period_limit_of_the_same_loop() {
        // For fixed Kd the limit of T is 2m/Kd (and T < 2 Kd / Kp, far away here).
        let (m, kp, kd) = (1.0, 100.0, 100.0);
        let exact = 2.0 * m / kd; // 20 ms
        let grid: Vec<f64> = (1..=15).map(|i| 0.002 * i as f64).collect();
        let (predicted, simulated) = verdicts(&grid, |ts| SampledPd {
            m,
            kp,
            kd,
            ts,
            z: [0.0; 2],
        });
        for (name, pts) in [("predicted", &predicted), ("simulated", &simulated)] {
            let lim = largest_true(pts).unwrap();
            assert!(
                (lim - exact).abs() <= 0.002 + 1e-12,
                "{name} limit {lim}, exact {exact}"
            );
        }
    }

    #[test]
    fn ranges_say_where_a_gain_fails_below_its_highest_ok_value() {
        // The case: k1 = 90 and 360 ok, 180 fails.
        let r = OkRanges::of(&[(360.0, true), (90.0, true), (180.0, false)]);
        assert_eq!((r.low, r.high), (Some(90.0), Some(360.0)));
        assert_eq!(r.ranges, vec![(90.0, 90.0), (360.0, 360.0)]);
        assert!(r.fails_inside && !r.fails_below && !r.fails_above);
        assert_eq!(r.ranges_text(), "[90]; [360]");
        assert!(r.describe().contains("FAIL"), "{}", r.describe());
        assert!(!r.describe().contains("grid's top"), "{}", r.describe());
        // α = 2.5–10 fail, 20–40 ok, 80 fails.
        let r = OkRanges::of(&[
            (2.5, false),
            (5.0, false),
            (10.0, false),
            (20.0, true),
            (40.0, true),
            (80.0, false),
        ]);
        assert_eq!(r.ranges, vec![(20.0, 40.0)]);
        assert!(!r.fails_inside && r.fails_below && r.fails_above);
        assert_eq!(r.describe(), "ok from 20 to 40; fails below and above");
        // Nothing fails; nothing is ok.
        let r = OkRanges::of(&[(1.0, true), (2.0, true)]);
        assert_eq!(r.describe(), "ok from 1 to 2; no failure on the grid");
        let r = OkRanges::of(&[(1.0, false)]);
        assert!(r.low.is_none() && r.fails_below && !r.fails_above);
        assert_eq!(r.describe(), "no grid value is ok");
    }

    #[test]
    fn largest_true_ignores_failures() {
        assert_eq!(
            largest_true(&[(1.0, true), (3.0, false), (2.0, true)]),
            Some(2.0)
        );
        assert_eq!(largest_true(&[(1.0, false)]), None);
    }
}
