//! Reference trajectories of MODEL.md §6 (article Table 3), in metres.
//!
//! - `cubic` (22 s): 0 before `t0` (= 4 s); `−¼s³ + ¾s²` on [t0, t0+2); 1 on [t0+2, t0+6);
//!   `½s³ − 3/2 s² + 1` on [t0+6, t0+8); −1 on [t0+8, t0+12); `−¼s³ + ¾s² − 1` on
//!   [t0+12, t0+14); 0 after — all in mm times the amplitude, `s` the time since the segment
//!   start. Its jerk is piecewise constant.
//! - `sine`: 0 before `t0`, then `A sin(2π f (t − t0))`.
//! - `hold`: a constant position.
//!
//! Each is evaluated with its first three derivatives. At a breakpoint the caller says which
//! side it wants, so that an integrator step never straddles a jump in the jerk.

use std::f64::consts::PI;

/// A reference value and its derivatives (SI: m, m/s, m/s², m/s³).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefPoint {
    /// x_d.
    pub x: f64,
    /// ẋ_d.
    pub v: f64,
    /// ẍ_d.
    pub a: f64,
    /// x⃛_d.
    pub j: f64,
}

/// A reference trajectory.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// The smoothed steps of Table 3; `amplitude` in m, `start` in s.
    Cubic {
        /// Step height, m (1 mm in the article).
        amplitude: f64,
        /// Start time t0, s (4 s in the article).
        start: f64,
    },
    /// `amplitude · sin(2π frequency (t − start))` after `start`.
    Sine {
        /// Amplitude, m.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Start time, s.
        start: f64,
    },
    /// A constant position, m.
    Hold {
        /// The position, m.
        position: f64,
    },
}

/// Cubic pieces: (offset from t0, polynomial in s with coefficients c0..c3, in units of A).
const CUBIC_PIECES: [(f64, [f64; 4]); 7] = [
    (f64::NEG_INFINITY, [0.0, 0.0, 0.0, 0.0]),
    (0.0, [0.0, 0.0, 0.75, -0.25]),
    (2.0, [1.0, 0.0, 0.0, 0.0]),
    (6.0, [1.0, 0.0, -1.5, 0.5]),
    (8.0, [-1.0, 0.0, 0.0, 0.0]),
    (12.0, [-1.0, 0.0, 0.75, -0.25]),
    (14.0, [0.0, 0.0, 0.0, 0.0]),
];

impl Trajectory {
    /// The value at `t`, using the piece that contains `side` (pass `t` itself away from
    /// breakpoints, or the middle of the current integrator step).
    pub fn at_on_side(&self, t: f64, side: f64) -> RefPoint {
        match *self {
            Trajectory::Cubic { amplitude, start } => {
                let rel = side - start;
                let (offset, c) = CUBIC_PIECES
                    .iter()
                    .rev()
                    .find(|(t0, _)| rel >= *t0)
                    .copied()
                    .unwrap_or(CUBIC_PIECES[0]);
                let s = if offset.is_finite() {
                    t - start - offset
                } else {
                    0.0
                };
                RefPoint {
                    x: amplitude * (c[0] + s * (c[1] + s * (c[2] + s * c[3]))),
                    v: amplitude * (c[1] + s * (2.0 * c[2] + 3.0 * s * c[3])),
                    a: amplitude * (2.0 * c[2] + 6.0 * s * c[3]),
                    j: amplitude * 6.0 * c[3],
                }
            }
            Trajectory::Sine {
                amplitude,
                frequency,
                start,
            } => {
                if side < start {
                    return RefPoint::default();
                }
                let w = 2.0 * PI * frequency;
                let (s, c) = (w * (t - start)).sin_cos();
                RefPoint {
                    x: amplitude * s,
                    v: amplitude * w * c,
                    a: -amplitude * w * w * s,
                    j: -amplitude * w * w * w * c,
                }
            }
            Trajectory::Hold { position } => RefPoint {
                x: position,
                ..RefPoint::default()
            },
        }
    }

    /// The value at `t` (right-continuous at breakpoints).
    pub fn at(&self, t: f64) -> RefPoint {
        self.at_on_side(t, t)
    }

    /// Times at which a derivative up to the jerk jumps.
    pub fn breakpoints(&self) -> Vec<f64> {
        match *self {
            Trajectory::Cubic { start, .. } => {
                CUBIC_PIECES[1..].iter().map(|(o, _)| start + o).collect()
            }
            Trajectory::Sine { start, .. } => vec![start],
            Trajectory::Hold { .. } => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MM: f64 = 1e-3;

    fn cubic() -> Trajectory {
        Trajectory::Cubic {
            amplitude: MM,
            start: 4.0,
        }
    }

    #[test]
    fn cubic_matches_table_3() {
        let r = cubic();
        assert_eq!(r.at(2.0).x, 0.0);
        assert!((r.at(5.0).x - MM * (-0.25 + 0.75)).abs() < 1e-15);
        assert!((r.at(6.0).x - MM).abs() < 1e-15);
        assert!((r.at(11.0).x - MM * (0.5 - 1.5 + 1.0)).abs() < 1e-15);
        assert!((r.at(14.0).x + MM).abs() < 1e-15);
        assert!((r.at(17.0).x - MM * (-0.25 + 0.75 - 1.0)).abs() < 1e-15);
        assert_eq!(r.at(20.0).x, 0.0);
    }

    #[test]
    fn cubic_is_continuous_with_its_velocity_at_the_breakpoints() {
        let r = cubic();
        for t in r.breakpoints() {
            let left = r.at_on_side(t, t - 1e-9);
            let right = r.at_on_side(t, t + 1e-9);
            assert!((left.x - right.x).abs() < 1e-15, "x jumps at {t}");
            assert!((left.v - right.v).abs() < 1e-15, "v jumps at {t}");
        }
        // The jerk does jump, e.g. at the start.
        assert_eq!(r.at_on_side(4.0, 3.9).j, 0.0);
        assert!((r.at_on_side(4.0, 4.1).j + 1.5 * MM).abs() < 1e-15);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for r in [
            cubic(),
            Trajectory::Sine {
                amplitude: MM,
                frequency: 0.05,
                start: 4.0,
            },
        ] {
            for t in [5.3, 10.7, 16.2, 13.0] {
                let h = 1e-5;
                let (a, b, p) = (r.at(t - h), r.at(t + h), r.at(t));
                assert!(((b.x - a.x) / (2.0 * h) - p.v).abs() < 1e-9);
                assert!(((b.v - a.v) / (2.0 * h) - p.a).abs() < 1e-9);
                assert!(((b.a - a.a) / (2.0 * h) - p.j).abs() < 1e-9);
            }
        }
    }
}
