//! Profile-likelihood intervals of the fit ([`crate::estimate::fit`], its step 3).
//!
//! For parameter `k`, fix `θ_k` at values stepped out from the optimum θ* (first `2 se`, then
//! doubling) and re-fit the others (LM, [`crate::estimate::fit::local_fit`]), each re-fit started from a
//! linear predictor along the profile (the covariance's `C_jk/C_kk`, then the last two optima);
//! `Δχ² = 2 (cost − cost*) / s²_k`. The 95 % interval ends where `Δχ²` crosses
//! [`CHI2_95`] (χ²₁ at 95 %), located to `|Δχ² − 3.84| < 0.01` by regula falsi (Illinois) on
//! the signed root `±√Δχ²` (linear in `θ_k` where the profile is quadratic, so that the first
//! interpolation nearly lands on the crossing).
//! Beyond the crossing the profile is followed on towards the bound until `Δχ²` passes
//! [`FOLLOW_LIMIT`]; a second valley below 3.84 opens that side. The crossing and the follow
//! are independent and run in parallel, as do the two sides and the parameters.
//!
//! Each re-fit stops when LM predicts less than [`PROFILE_DELTA_TOL`] of `Δχ²` left to gain
//! (a tenth of the crossing's 0.01): tighter re-fits would spend simulations on digits the
//! crossing does not resolve.

use std::sync::Mutex;

use crate::estimate::fit::{CHI2_95, FOLLOW_LIMIT, local_fit, log_bounds};

/// How precisely a profile re-fit finds `Δχ²`: LM stops when it predicts less than this much
/// of `Δχ²` left to gain, a tenth of the crossing's tolerance (0.01). In LM's terms the
/// tolerance on the cost `½|r|²` is `PROFILE_DELTA_TOL · s²_k / 2`, relative to the cost
/// at the crossing ([`profile_tolerance`]): ≈ 7e-7 on the shared recordings, against [`crate::estimate::fit::FIT_TOL`]
/// (1e-9) for the estimate. Measured there: with the crossing on the signed root the profiles'
/// LM iterations (each one four-lane batch per recording) fall from 120 to 75, the interval
/// ends move by at most 4e-4 of their log width (each crossing lands elsewhere inside its
/// ±0.01), and every end re-fitted at 1e-9 has `Δχ²` within 0.011 of 3.84
/// (`interval_ends_hold_under_tight_refits`).
pub const PROFILE_DELTA_TOL: f64 = 1e-3;

/// LM's relative tolerance for a profile's re-fits: [`PROFILE_DELTA_TOL`] of `Δχ²` (variance
/// scale `s2`). LM scales its tolerance by `1 + cost` of the point it is at, and at the 3.84
/// crossing that cost is the optimum's `cost` plus `3.84 · s2 / 2`: dividing by the same makes
/// the precision there [`PROFILE_DELTA_TOL`] whatever `s2` is against `cost` (heavily inflated
/// for correlated residuals), and tighter nearer the optimum.
pub fn profile_tolerance(s2: f64, cost: f64) -> f64 {
    PROFILE_DELTA_TOL * s2 / (2.0 * (1.0 + cost + 0.5 * CHI2_95 * s2))
}
use crate::estimate::problem::{FitProblem, SimFailure};

/// A profile interval, whether each side closed, and the points evaluated `(θ_k, Δχ²)`.
pub(crate) type Profile = ([f64; 2], [bool; 2], Vec<(f64, f64)>);

/// A re-fitted profile point: the fixed parameter's log value, its `Δχ²`, and the other
/// parameters' optimum there (log values, the fixed one included).
#[derive(Debug, Clone)]
struct ProfilePoint {
    value: f64,
    delta: f64,
    best: Vec<f64>,
}

/// The start of the re-fit at `value`: the optima at `a` and `b` extended along their line to
/// `value` (a linear predictor: on a straight ridge of non-separable parameters it lands on the
/// floor, and the re-fit has only the curvature left to do), clamped into the log box.
fn predicted_start(
    a: &ProfilePoint,
    b: &ProfilePoint,
    value: f64,
    k: usize,
    lower: &[f64],
    upper: &[f64],
) -> Vec<f64> {
    let s = if b.value != a.value {
        (value - a.value) / (b.value - a.value)
    } else {
        0.0
    };
    let mut start: Vec<f64> = a
        .best
        .iter()
        .zip(&b.best)
        .enumerate()
        .map(|(j, (pa, pb))| (pa + s * (pb - pa)).clamp(lower[j], upper[j]))
        .collect();
    start[k] = value;
    start
}

/// The function whose zero [`crossing`] finds: the signed root `±√Δχ²` less `√3.84`. Where the
/// profile is quadratic in `θ_k`, `√Δχ²` is linear in it (`|θ_k − θ*_k| / σ`), and regula
/// falsi's interpolation is then exact; on `Δχ²` itself the secant of a parabola undershoots.
fn root_gap(delta: f64) -> f64 {
    delta.signum() * delta.abs().sqrt() - CHI2_95.sqrt()
}

/// Where the profile `Δχ²` crosses [`CHI2_95`] between `inside` (below) and `outside`
/// (above), in log space: regula falsi with the Illinois modification on [`root_gap`], to
/// `|Δχ² − 3.84| < 0.01` or a bracket of 1e-4 (the profile is smooth and near-quadratic there,
/// so one or two re-fits replace bisection's dozen), each re-fit started from the optima at
/// the bracket's ends interpolated ([`predicted_start`]). A point that cannot be simulated
/// counts as outside.
fn crossing(
    delta_chi2: &impl Fn(f64, &[f64]) -> Result<(f64, Vec<f64>), SimFailure>,
    mut inside: ProfilePoint,
    mut outside: ProfilePoint,
    k: usize,
    bounds: (&[f64], &[f64]),
) -> f64 {
    let mut f_in = root_gap(inside.delta);
    let mut f_out = if outside.delta.is_finite() {
        root_gap(outside.delta)
    } else {
        1.0
    };
    let mut last_side = 0i8;
    for _ in 0..10 {
        if (outside.value - inside.value).abs() < 1e-4 {
            break;
        }
        let (a, b) = (inside.value, outside.value);
        let denom = f_out - f_in;
        let mut x = if denom.abs() > 0.0 {
            a - f_in * (b - a) / denom
        } else {
            0.5 * (a + b)
        };
        if !x.is_finite() || (x - a) * (x - b) >= 0.0 {
            x = 0.5 * (a + b);
        }
        let start = predicted_start(&inside, &outside, x, k, bounds.0, bounds.1);
        match delta_chi2(x, &start) {
            Ok((d, best)) if d < CHI2_95 => {
                if (d - CHI2_95).abs() < 0.01 {
                    return x;
                }
                let f = root_gap(d);
                inside = ProfilePoint {
                    value: x,
                    delta: d,
                    best,
                };
                f_in = f;
                if last_side == -1 {
                    f_out *= 0.5;
                }
                last_side = -1;
            }
            Ok((d, best)) => {
                if (d - CHI2_95).abs() < 0.01 {
                    return x;
                }
                let f = root_gap(d);
                outside = ProfilePoint {
                    value: x,
                    delta: d,
                    best,
                };
                f_out = f;
                if last_side == 1 {
                    f_in *= 0.5;
                }
                last_side = 1;
            }
            Err(_) => {
                outside = ProfilePoint {
                    value: x,
                    delta: f64::INFINITY,
                    best: inside.best.clone(),
                };
                f_out = 1.0;
                last_side = 1;
            }
        }
    }
    0.5 * (inside.value + outside.value)
}

/// The profile-likelihood 95 % interval of parameter `k` and whether each side closed.
/// `slope` is the covariance's first-order response of the log parameters to `θ_k`
/// (`C_jk / C_kk`), the predictor of the first step out from the optimum.
#[allow(clippy::too_many_arguments)]
pub(crate) fn profile_interval(
    problem: &FitProblem,
    theta: &[f64],
    cost: f64,
    s2: f64,
    k: usize,
    se_log: f64,
    slope: &[f64],
) -> Result<Profile, SimFailure> {
    let (lower, upper) = log_bounds(problem);
    let refit = Refit {
        problem,
        cost,
        s2,
        k,
        lower,
        upper,
    };
    let points = Mutex::new(vec![(theta[k], 0.0)]);
    let optimum = ProfilePoint {
        value: theta[k],
        delta: 0.0,
        best: theta.to_vec(),
    };
    // A virtual point one log unit out along the covariance's direction: with the optimum, the
    // line of the first predictor.
    let along = ProfilePoint {
        value: theta[k] + 1.0,
        delta: f64::NAN,
        best: theta.iter().zip(slope).map(|(t, s)| t + s).collect(),
    };
    let first_step = if se_log.is_finite() && se_log > 0.0 {
        2.0 * se_log
    } else {
        0.05
    };
    // The two sides are independent: run them in parallel.
    let side = |sign| refit.side(sign, &optimum, &along, first_step, &points);
    let (low, high) = rayon::join(|| side(-1.0), || side(1.0));
    let ((lo, lo_closed), (hi, hi_closed)) = (low?, high?);
    let mut points = points.into_inner().expect("not poisoned");
    points.sort_by(|a, b| a.0.total_cmp(&b.0));
    points.dedup_by(|a, b| a.0 == b.0);
    let points = points.into_iter().map(|(v, d)| (v.exp(), d)).collect();
    Ok(([lo, hi], [lo_closed, hi_closed], points))
}

/// The profile points evaluated, `(θ_k, Δχ²)`.
type Points = Mutex<Vec<(f64, f64)>>;

/// Re-fits of the other parameters with parameter `k` held: the profile of `k`.
struct Refit<'a> {
    problem: &'a FitProblem,
    /// The cost at the optimum.
    cost: f64,
    /// The variance scale of `k`'s `Δχ²`.
    s2: f64,
    k: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl Refit<'_> {
    /// `Δχ²` and the optimum of the others with `θ_k = value`, re-fitted from `start`; the
    /// point is recorded in `points`.
    fn delta_chi2(
        &self,
        value: f64,
        start: &[f64],
        points: &Points,
    ) -> Result<(f64, Vec<f64>), SimFailure> {
        let mut t = start.to_vec();
        t[self.k] = value;
        let tol = profile_tolerance(self.s2, self.cost);
        let (best, c) = local_fit(self.problem, t, vec![self.k], tol)?;
        let d = 2.0 * (c - self.cost) / self.s2;
        points.lock().expect("not poisoned").push((value, d));
        Ok((d, best))
    }

    /// The next value out from `from` by `step` towards `bound`, not beyond it.
    fn towards(sign: f64, from: f64, step: f64, bound: f64) -> f64 {
        if sign < 0.0 {
            (from - step).max(bound)
        } else {
            (from + step).min(bound)
        }
    }

    /// One side of the profile (`sign` −1: below the optimum): the interval's end there and
    /// whether it closed. Steps out from the optimum, doubling from `first_step`, until
    /// `Δχ²` passes [`CHI2_95`]; then, at once, locates the crossing ([`crossing`]) and
    /// follows the profile on to the bound ([`Refit::second_valley`]), whose valley, if any,
    /// opens the side (the crossing's points are then not kept: they would not have been
    /// evaluated one after the other).
    fn side(
        &self,
        sign: f64,
        optimum: &ProfilePoint,
        along: &ProfilePoint,
        first_step: f64,
        points: &Points,
    ) -> Result<(f64, bool), SimFailure> {
        let bound = if sign < 0.0 {
            self.lower[self.k]
        } else {
            self.upper[self.k]
        };
        let mut step = first_step;
        let (mut previous, mut inside) = (along.clone(), optimum.clone());
        let mut outside = None;
        // Where the model cannot be simulated the profile is unknown: the side stays open.
        let mut unknown = false;
        for _ in 0..40 {
            let next = Self::towards(sign, inside.value, step, bound);
            let start = predicted_start(&inside, &previous, next, self.k, &self.lower, &self.upper);
            match self.delta_chi2(next, &start, points) {
                Ok((d, best)) => {
                    let point = ProfilePoint {
                        value: next,
                        delta: d,
                        best,
                    };
                    if d >= CHI2_95 {
                        outside = Some(point);
                        break;
                    }
                    previous = std::mem::replace(&mut inside, point);
                }
                Err(_) => {
                    unknown = true;
                    break;
                }
            }
            if next == bound {
                break;
            }
            step *= 2.0;
        }
        let Some(o) = outside else {
            let end = if unknown { inside.value } else { bound };
            return Ok((end.exp(), false));
        };
        let crossing_points = Mutex::new(Vec::new());
        let delta_chi2 =
            |value: f64, start: &[f64]| self.delta_chi2(value, start, &crossing_points);
        let bounds = (&self.lower[..], &self.upper[..]);
        let (valley, end) = rayon::join(
            || self.second_valley(sign, bound, step, &inside, &o, points),
            || crossing(&delta_chi2, inside.clone(), o.clone(), self.k, bounds),
        );
        if valley {
            return Ok((bound.exp(), false));
        }
        let crossing_points = crossing_points.into_inner().expect("not poisoned");
        points.lock().expect("not poisoned").extend(crossing_points);
        Ok((end.exp(), true))
    }

    /// Whether the profile, followed on from `outside` (above [`CHI2_95`], after `inside`)
    /// towards `bound` with steps doubling from `step`, falls below [`CHI2_95`] again: a
    /// second valley. It stops at the bound, where a point cannot be simulated, or beyond
    /// [`FOLLOW_LIMIT`].
    fn second_valley(
        &self,
        sign: f64,
        bound: f64,
        step: f64,
        inside: &ProfilePoint,
        outside: &ProfilePoint,
        points: &Points,
    ) -> bool {
        let mut far_step = step;
        let (mut before, mut probe) = (inside.clone(), outside.clone());
        while probe.value != bound {
            let next = Self::towards(sign, probe.value, far_step, bound);
            far_step *= 2.0;
            let start = predicted_start(&probe, &before, next, self.k, &self.lower, &self.upper);
            match self.delta_chi2(next, &start, points) {
                Ok((d, _)) if d < CHI2_95 => return true,
                // Far up the wall: no valley of this profile comes back from there.
                Ok((d, _)) if d > FOLLOW_LIMIT => break,
                Ok((d, best)) => {
                    let point = ProfilePoint {
                        value: next,
                        delta: d,
                        best,
                    };
                    before = std::mem::replace(&mut probe, point);
                }
                Err(_) => break,
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use super::*;
    use crate::command::cli::{FitOptions, run_fit};
    use crate::estimate::fit::FIT_TOL;

    /// LM's stopping threshold at a profile's crossing, `tol · (1 + cost)` with the cost there
    /// (`cost* + 3.84 s² / 2`), is [`PROFILE_DELTA_TOL`] of `Δχ²` (`× s²/2` in cost) whether the
    /// variance scale is small against the optimum's cost or far larger (correlated residuals).
    #[test]
    fn the_refits_precision_at_the_crossing_does_not_depend_on_the_variance_scale() {
        for (s2, cost) in [(1.0, 0.0), (1.0, 5e3), (2e2, 10.0), (1e4, 1.0), (3.0, 1e6)] {
            let at_crossing = cost + 0.5 * CHI2_95 * s2;
            let threshold = profile_tolerance(s2, cost) * (1.0 + at_crossing);
            let in_delta_chi2 = threshold / (0.5 * s2);
            assert!(
                (in_delta_chi2 / PROFILE_DELTA_TOL - 1.0).abs() < 1e-12,
                "s² {s2}, cost* {cost}: {in_delta_chi2}"
            );
        }
    }

    /// A point of a one-parameter profile `Δχ²(θ)` (nothing else to re-fit).
    fn point(value: f64, delta: f64) -> ProfilePoint {
        ProfilePoint {
            value,
            delta,
            best: vec![value],
        }
    }

    /// The crossing of `profile` between θ = 0 (the optimum) and `outside`, and the re-fits it
    /// took.
    fn cross(profile: impl Fn(f64) -> f64, outside: f64) -> (f64, usize) {
        let calls = Cell::new(0);
        let delta = |v: f64, _: &[f64]| {
            calls.set(calls.get() + 1);
            Ok((profile(v), vec![v]))
        };
        let bounds: (&[f64], &[f64]) = (&[-10.0], &[10.0]);
        let inside = point(0.0, 0.0);
        let x = crossing(&delta, inside, point(outside, profile(outside)), 0, bounds);
        (x, calls.get())
    }

    /// Known answers: on a quadratic profile `(θ/σ)²` the signed root is linear and the first
    /// interpolation lands on `1.96 σ` (one re-fit); on a profile far from quadratic (a quartic
    /// term as large as the quadratic one at the crossing, and a flattening one) the crossing
    /// still ends within the tolerance, `|Δχ² − 3.84| < 0.01`, in a few re-fits.
    #[test]
    fn the_crossing_is_found_on_the_signed_root() {
        let sigma = 0.3;
        let (x, calls) = cross(|t: f64| (t / sigma).powi(2), 2.0);
        assert_eq!(calls, 1);
        assert!((x - CHI2_95.sqrt() * sigma).abs() < 1e-12, "{x}");
        for profile in [
            Box::new(|t: f64| (t / sigma).powi(2) + 0.3 * (t / sigma).powi(4))
                as Box<dyn Fn(f64) -> f64>,
            Box::new(|t: f64| 8.0 * (t / sigma).abs().ln_1p()),
        ] {
            let (x, calls) = cross(&profile, 3.0);
            assert!(
                (profile(x) - CHI2_95).abs() < 0.01,
                "Δχ² {} at {x}",
                profile(x)
            );
            assert!(calls <= 6, "{calls} re-fits");
        }
    }

    /// The shared recordings' intervals, found with re-fits to [`PROFILE_DELTA_TOL`], are 95 %
    /// intervals for re-fits converged to the estimate's [`FIT_TOL`]: each end, re-fitted
    /// there with its parameter held, has `Δχ²` within the crossing's 0.01 of 3.84 (and the
    /// re-fits' 0.001).
    #[test]
    fn interval_ends_hold_under_tight_refits() {
        let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/reference");
        let opts = FitOptions::new(vec![data.join("step_up.csv"), data.join("step_down.csv")]);
        let (problem, fit) = run_fit(&opts).expect("the reference fit");
        let theta = &fit.log_estimate;
        let cov = fit.log_covariance.as_ref().expect("a covariance");
        for (k, p) in fit.parameters.iter().enumerate() {
            assert_eq!(p.ci95_closed, [true, true], "{}", p.name);
            let s2 = fit.variance_scale * fit.interval_widening[k].powi(2);
            for end in p.ci95 {
                let d = end.ln() - theta[k];
                let start: Vec<f64> = (0..theta.len())
                    .map(|j| theta[j] + cov[j][k] / cov[k][k] * d)
                    .collect();
                let (_, c) = local_fit(&problem, start, vec![k], FIT_TOL).expect("simulates");
                let delta = 2.0 * (c - fit.cost) / s2;
                // The crossing's 0.01 and the re-fits' 0.001: fixed here, so that a looser
                // `PROFILE_DELTA_TOL` fails (0.3 does: ν's lower end at Δχ² 3.71).
                assert!(
                    (delta - CHI2_95).abs() < 0.011,
                    "{} end {end:e}: Δχ² {delta} under tight re-fits",
                    p.name
                );
            }
        }
    }
}
