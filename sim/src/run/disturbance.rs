//! External disturbances `F_d` along +x, N (MODEL.md §2 **\[choice\]** and §6).
//!
//! - `paper_log`: `F_d = −0.2 ln(0.1 (1 + t))` (the article's `F = 0.2 ln(0.1(1+t))` enters (13)
//!   as `+F = 0`), `|Ḟ_d| ≤ 0.2` N/s;
//! - `constant`: `F_d = A`; `step`: `F_d = A` for `t ≥ t_s`; `sine`: `A sin(2π f t)`;
//! - `random`: a bounded-rate random signal, piecewise linear between knots `Δ` apart, each
//!   knot moved from the last by at most `rate·Δ` and kept in `[−A, A]`, so `|Ḟ_d| ≤ rate` and
//!   `|F_d| ≤ A`; the knots are drawn from a seed.

use rand::RngExt;
use std::f64::consts::PI;

/// A disturbance force history.
#[derive(Debug, Clone, PartialEq)]
pub enum Disturbance {
    /// No disturbance.
    None,
    /// `−0.2 ln(0.1 (1 + t))` N, the article's simulation disturbance.
    PaperLog,
    /// A constant force, N.
    Constant(f64),
    /// `amplitude` from `time` on.
    Step {
        /// N.
        amplitude: f64,
        /// s.
        time: f64,
    },
    /// `amplitude sin(2π frequency t)`.
    Sine {
        /// N.
        amplitude: f64,
        /// Hz.
        frequency: f64,
    },
    /// Piecewise-linear random signal through `knots`, `spacing` seconds apart.
    Random {
        /// Knot values, N, at `0, Δ, 2Δ, …`.
        knots: Vec<f64>,
        /// Δ, s.
        spacing: f64,
    },
}

impl Disturbance {
    /// A bounded-rate random disturbance over `[0, duration]`: `|F_d| ≤ |amplitude|` (a
    /// signal symmetric about 0 has no sign; a drawn amplitude may be negative), `|Ḟ_d| ≤ rate`,
    /// knots `spacing` apart, drawn from `seed`. The study bounds the knot count
    /// ([`crate::config::study::MAX_KNOTS`]).
    pub fn random(amplitude: f64, rate: f64, spacing: f64, duration: f64, seed: u64) -> Self {
        let amplitude = amplitude.abs();
        let mut rng = crate::random::rng::seeded(seed);
        let n = (duration / spacing).ceil() as usize + 2;
        let mut knots = Vec::with_capacity(n);
        let mut value: f64 = 0.0;
        let step = rate * spacing;
        for _ in 0..n {
            knots.push(value);
            value = (value + rng.random_range(-step..=step)).clamp(-amplitude, amplitude);
        }
        Disturbance::Random { knots, spacing }
    }

    /// `F_d(t)`, N.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        match self {
            Disturbance::None => 0.0,
            Disturbance::PaperLog => -0.2 * (0.1 * (1.0 + t)).ln(),
            Disturbance::Constant(a) => *a,
            Disturbance::Step { amplitude, time } => {
                if t >= *time {
                    *amplitude
                } else {
                    0.0
                }
            }
            Disturbance::Sine {
                amplitude,
                frequency,
            } => amplitude * (2.0 * PI * frequency * t).sin(),
            Disturbance::Random { knots, spacing } => {
                let u = (t / spacing).max(0.0);
                let i = (u.floor() as usize).min(knots.len() - 2);
                let w = (u - i as f64).min(1.0);
                knots[i] * (1.0 - w) + knots[i + 1] * w
            }
        }
    }

    /// Times at which `F_d` jumps.
    pub fn breakpoints(&self) -> Vec<f64> {
        match self {
            Disturbance::Step { time, .. } => vec![*time],
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_log_sign_and_values() {
        let d = Disturbance::PaperLog;
        assert!((d.at(9.0)).abs() < 1e-15);
        assert!((d.at(0.0) - 0.2 * 10f64.ln()).abs() < 1e-15);
        assert!(d.at(20.0) < 0.0);
    }

    #[test]
    fn random_disturbance_respects_its_bounds() {
        let (a, rate) = (0.3, 0.5);
        let d = Disturbance::random(a, rate, 0.1, 22.0, 7);
        let h = 1e-3;
        let mut t = 0.0;
        while t < 22.0 {
            let (f0, f1) = (d.at(t), d.at(t + h));
            assert!(f0.abs() <= a + 1e-12);
            assert!(((f1 - f0) / h).abs() <= rate * (1.0 + 1e-9));
            t += h;
        }
        assert_eq!(
            d,
            Disturbance::random(a, rate, 0.1, 22.0, 7),
            "same seed, same signal"
        );
        assert_ne!(d, Disturbance::random(a, rate, 0.1, 22.0, 8));
    }

    #[test]
    fn a_negative_random_amplitude_bounds_by_its_size() {
        // Issue 15: a drawn `disturbance_amplitude` below 0 panicked in `clamp` (min > max).
        let d = Disturbance::random(-0.3, 5.0, 0.1, 22.0, 7);
        assert_eq!(d, Disturbance::random(0.3, 5.0, 0.1, 22.0, 7));
        let Disturbance::Random { knots, .. } = &d else {
            unreachable!()
        };
        let peak = knots.iter().fold(0.0f64, |m, k| m.max(k.abs()));
        // A rate of 5 N/s over 0.1 s knots reaches the 0.3 N bound and stays within it.
        assert!(peak <= 0.3 && peak > 0.25, "{peak}");
    }
}
