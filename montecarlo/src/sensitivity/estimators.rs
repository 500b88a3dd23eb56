//! Sobol' first-order and total indices from a Saltelli design, with bootstrap intervals.
//!
//! For an output Y = f(X) of independent inputs, the first-order index of factor i is
//! `S_i = V[E(Y | X_i)] / V(Y)` (the share of the variance that X_i alone explains) and the
//! total index `S_Ti = E[V(Y | X_~i)] / V(Y)` (the share that goes if X_i is fixed, its
//! interactions included), so `0 ≤ S_i ≤ S_Ti ≤ 1` and `Σ S_i ≤ 1`. From the design's runs
//! ([`super::design`]), with `V` the variance of the 2N values `f(A) ∪ f(B)` (as SALib):
//!
//! - `S_i  = (1/N) Σ_j (f(B)_j − f̄) (f(AB^(i))_j − f(A)_j) / V` (Saltelli et al. 2010, Table 2
//!   (b)), with `f̄` the mean of `f(A) ∪ f(B)`: the same in expectation (`E[f(AB^(i)) − f(A)] =
//!   0`), but without the mean's square in its variance (SALib standardises the output for the
//!   same reason; uncentred, an output of mean 300 and spread 1 gave |S_i| up to 19);
//! - `S_Ti = (1/2N) Σ_j (f(A)_j − f(AB^(i))_j)² / V` (Jansen 1999; Saltelli et al. 2010,
//!   Table 2 (f)).
//!
//! Intervals: R bootstrap resamples of the N base points (with replacement, the same resample for
//! every factor), each estimated the same way; the 95 % interval is the 2.5 % and 97.5 %
//! percentiles of the R estimates (type 7 quantiles). The resamples come from a seeded
//! generator: the same inputs give the same intervals on any machine and thread count.

use pouch_sim::random::rng::seeded;
use rand::RngExt;

use super::design::Split;
use crate::study::stats::quantile;

/// An estimate with its 95 % bootstrap interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The estimate from all N points.
    pub value: f64,
    /// 2.5 % percentile of the bootstrap estimates.
    pub low: f64,
    /// 97.5 % percentile.
    pub high: f64,
}

impl Estimate {
    /// Whether `x` lies within the interval.
    pub fn covers(&self, x: f64) -> bool {
        self.low <= x && x <= self.high
    }
}

/// The indices of one factor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FactorIndices {
    /// First order, `S_i`.
    pub s1: Estimate,
    /// Total, `S_Ti`.
    pub st: Estimate,
}

/// Why an output has no indices.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Undefined {
    /// Some runs gave no finite value (a NaN or an infinity).
    #[error("{0} runs gave no finite value")]
    NonFinite(usize),
    /// The output takes one value on every run: there is no variance to apportion.
    #[error("the output is {0} on every run (no variance to apportion)")]
    Constant(f64),
}

/// The point estimates of every factor over base points `idx` (a bootstrap resample, or all).
fn estimate(s: &Split, idx: &[usize]) -> Vec<(f64, f64)> {
    let n = idx.len() as f64;
    let mean = idx.iter().map(|&j| s.a[j] + s.b[j]).sum::<f64>() / (2.0 * n);
    let var = idx
        .iter()
        .map(|&j| (s.a[j] - mean).powi(2) + (s.b[j] - mean).powi(2))
        .sum::<f64>()
        / (2.0 * n);
    s.ab.iter()
        .map(|ab| {
            let (mut first, mut total) = (0.0, 0.0);
            for &j in idx {
                let d = ab[j] - s.a[j];
                first += (s.b[j] - mean) * d;
                total += d * d;
            }
            (first / n / var, total / (2.0 * n) / var)
        })
        .collect()
}

/// Sobol' indices of every factor of `s` with `resamples` bootstrap resamples (seeded by
/// `seed`).
pub fn sobol_indices(
    s: &Split,
    resamples: usize,
    seed: u64,
) -> Result<Vec<FactorIndices>, Undefined> {
    let n = s.a.len();
    let all = s.a.iter().chain(&s.b).chain(s.ab.iter().flatten());
    let bad = all.clone().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Err(Undefined::NonFinite(bad));
    }
    let first = s.a.first().copied().unwrap_or(0.0);
    if s.a.iter().chain(&s.b).all(|v| *v == first) {
        return Err(Undefined::Constant(first));
    }
    let whole: Vec<usize> = (0..n).collect();
    let point = estimate(s, &whole);
    let k = s.ab.len();
    let mut boot_s1: Vec<Vec<f64>> = vec![Vec::with_capacity(resamples); k];
    let mut boot_st: Vec<Vec<f64>> = vec![Vec::with_capacity(resamples); k];
    let mut rng = seeded(seed);
    let mut idx = vec![0usize; n];
    for _ in 0..resamples {
        for j in idx.iter_mut() {
            *j = rng.random_range(0..n);
        }
        for (i, (s1, st)) in estimate(s, &idx).into_iter().enumerate() {
            // A resample whose A ∪ B values are all equal has no variance: it says nothing.
            if s1.is_finite() && st.is_finite() {
                boot_s1[i].push(s1);
                boot_st[i].push(st);
            }
        }
    }
    let interval = |value: f64, boot: &mut Vec<f64>| {
        boot.sort_by(f64::total_cmp);
        if boot.is_empty() {
            return Estimate {
                value,
                low: f64::NAN,
                high: f64::NAN,
            };
        }
        Estimate {
            value,
            low: quantile(boot, 0.025),
            high: quantile(boot, 0.975),
        }
    };
    Ok(point
        .into_iter()
        .enumerate()
        .map(|(i, (s1, st))| FactorIndices {
            s1: interval(s1, &mut boot_s1[i]),
            st: interval(st, &mut boot_st[i]),
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensitivity::design::{Design, one_factor_each};
    use std::f64::consts::PI;

    /// Ishigami & Homma (1990): `sin x1 + a sin² x2 + b x3⁴ sin x1` on [−π, π]³.
    fn ishigami(u: &[f64]) -> f64 {
        let x: Vec<f64> = u.iter().map(|v| PI * (2.0 * v - 1.0)).collect();
        let (a, b) = (7.0, 0.1);
        x[0].sin() + a * x[1].sin().powi(2) + b * x[2].powi(4) * x[0].sin()
    }

    /// The Ishigami function's indices in closed form (a = 7, b = 0.1).
    fn ishigami_answer() -> ([f64; 3], [f64; 3]) {
        let (a, b) = (7.0f64, 0.1f64);
        let v1 = 0.5 * (1.0 + b * PI.powi(4) / 5.0).powi(2);
        let v2 = a * a / 8.0;
        let v13 = b * b * PI.powi(8) * (1.0 / 18.0 - 1.0 / 50.0);
        let v = v1 + v2 + v13;
        ([v1 / v, v2 / v, 0.0], [(v1 + v13) / v, v2 / v, v13 / v])
    }

    #[test]
    fn ishigami_indices_are_inside_their_intervals_at_n_4096() {
        let (s1, st) = ishigami_answer();
        // The closed form is the literature's (0.314, 0.442, 0) and (0.558, 0.442, 0.244).
        for (x, lit) in s1
            .iter()
            .chain(&st)
            .zip([0.314, 0.442, 0.0, 0.558, 0.442, 0.244])
        {
            assert!((x - lit).abs() < 6e-4, "{x} against {lit}");
        }
        let d = Design::new(4096, one_factor_each(3), 3, 20260416).unwrap();
        let idx = sobol_indices(&d.split(&d.evaluate(ishigami)), 1000, 5).unwrap();
        for i in 0..3 {
            let e = idx[i];
            eprintln!("x{}: S1 {:?}  ST {:?}", i + 1, e.s1, e.st);
            assert!(
                e.s1.covers(s1[i]),
                "S1 of x{}: {:?} vs {}",
                i + 1,
                e.s1,
                s1[i]
            );
            assert!(
                e.st.covers(st[i]),
                "ST of x{}: {:?} vs {}",
                i + 1,
                e.st,
                st[i]
            );
            // Not vacuous: the intervals are narrow enough to tell the factors apart.
            assert!(e.s1.high - e.s1.low < 0.1, "{:?}", e.s1);
            assert!(e.st.high - e.st.low < 0.1, "{:?}", e.st);
            assert!((e.s1.value - s1[i]).abs() < 0.05 && (e.st.value - st[i]).abs() < 0.05);
        }
    }

    #[test]
    fn the_intervals_cover_the_ishigami_answer_at_least_as_often_as_claimed() {
        // 30 independent scrambles at N = 256: each of the six intervals should hold its exact
        // index in ≥ 95 % of them (resampling treats the points as independent; a scrambled
        // Sobol' sequence is better than that, so the intervals can only be wider than needed).
        let (s1, st) = ishigami_answer();
        let (mut covered, mut trials, mut width) = (0, 0, 0.0);
        for seed in 0..30 {
            let d = Design::new(256, one_factor_each(3), 3, 1000 + seed).unwrap();
            let idx = sobol_indices(&d.split(&d.evaluate(ishigami)), 200, seed).unwrap();
            for i in 0..3 {
                for (e, exact) in [(idx[i].s1, s1[i]), (idx[i].st, st[i])] {
                    covered += usize::from(e.covers(exact));
                    trials += 1;
                    width += e.high - e.low;
                }
            }
        }
        let share = covered as f64 / trials as f64;
        eprintln!(
            "coverage {share:.3} over {trials}, mean width {:.3}",
            width / trials as f64
        );
        // 95 % of 180 is 171; a binomial's 1st percentile at p = 0.95 is about 164.
        assert!(covered >= 164, "{covered} of {trials}");
        assert!(
            width / (trials as f64) < 0.3,
            "intervals too wide to say anything"
        );
    }

    #[test]
    fn a_linear_model_has_its_squared_weights_as_indices() {
        // Y = Σ c_i U_i with independent uniforms: V = Σ c_i²/12, S_i = S_Ti = c_i² / Σ c².
        let c = [1.0, 2.0, 3.0, 0.0];
        let total: f64 = c.iter().map(|x| x * x).sum();
        let d = Design::new(2048, one_factor_each(4), 4, 3).unwrap();
        let f = d.evaluate(|u| u.iter().zip(&c).map(|(x, w)| x * w).sum());
        let idx = sobol_indices(&d.split(&f), 500, 9).unwrap();
        for (i, w) in c.iter().enumerate() {
            let want = w * w / total;
            let e = idx[i];
            assert!(
                e.s1.covers(want) && e.st.covers(want),
                "x{}: {e:?} vs {want}",
                i + 1
            );
            assert!((e.s1.value - want).abs() < 0.02, "{e:?}");
            // Without interactions the total index is estimated to well within its interval.
            assert!((e.st.value - want).abs() < 0.01, "{e:?}");
        }
        // x4 does nothing: both of its indices are exactly zero (f(AB^(4)) = f(A)).
        assert_eq!((idx[3].s1.value, idx[3].st.value), (0.0, 0.0));
    }

    #[test]
    fn an_interaction_only_model_has_no_first_order_index() {
        // Y = (U1 − ½)(U2 − ½): all variance is interaction, S1 = 0 and ST = 1 for both.
        let d = Design::new(2048, one_factor_each(2), 2, 11).unwrap();
        let f = d.evaluate(|u| (u[0] - 0.5) * (u[1] - 0.5));
        for e in sobol_indices(&d.split(&f), 500, 1).unwrap() {
            assert!(e.s1.covers(0.0) && e.st.covers(1.0), "{e:?}");
            assert!(e.s1.value.abs() < 0.05 && (e.st.value - 1.0).abs() < 0.05);
        }
    }

    #[test]
    fn outputs_without_variance_or_finite_values_have_no_indices() {
        let d = Design::new(16, one_factor_each(2), 2, 1).unwrap();
        let constant = d.split(&d.evaluate(|_| 1.0));
        assert_eq!(
            sobol_indices(&constant, 10, 1),
            Err(Undefined::Constant(1.0))
        );
        let nan = d.split(&d.evaluate(|u| if u[0] < 0.5 { f64::NAN } else { u[1] }));
        assert!(matches!(sobol_indices(&nan, 10, 1), Err(Undefined::NonFinite(n)) if n > 0));
    }

    #[test]
    fn the_same_inputs_give_the_same_intervals() {
        let d = Design::new(256, one_factor_each(3), 3, 2).unwrap();
        let s = d.split(&d.evaluate(ishigami));
        assert_eq!(sobol_indices(&s, 200, 4), sobol_indices(&s, 200, 4));
        assert_ne!(sobol_indices(&s, 200, 4), sobol_indices(&s, 200, 5));
    }
}
