//! The error model of quantized channels: rounding errors that do not average out.
//!
//! A sensor with step `q` records `y = Q(x + n)`, `n` white with sd `σ`. Its error
//! `e = y − x` is not white when `σ ≪ q`: a position that rests for a second is recorded with
//! one rounding error for a hundred rows, and a repeated test of the same rig has the same
//! rounding errors every time. With the grid's phase relative to the truth unknown (uniform),
//! the rounding error is a sawtooth of the true value, whose covariance between two samples
//! with true values `x_i`, `x_j` is (the Fourier series of the Bernoulli polynomial
//! `B₂(d) = d² − d + 1/6`, each term damped by the noise's characteristic function)
//! ```text
//! Cov(e_i, e_j) = Σ_{k≥1} q²/(2π²k²) · cos(2πk (x_i − x_j)/q) · exp(−4π²k²σ²/q²)   (i ≠ j)
//! Var(e_i)      = σ² + q²/12
//! ```
//! — `q²/12 − q² d(1 − d)/2` with `d = frac((x_i − x_j)/q)` for a bare quantizer, and white
//! for `σ ≳ q/2`. With `cos(a − b) = cos a cos b + sin a sin b` the information sandwich
//! `B = Jᵀ Σ J` costs `O(K m n)` for `K` terms ([`error_sandwich`]), never the `m × m` matrix.
//! The estimate's covariance is then `H⁻¹ B H⁻¹` with `H = JᵀJ` (the weighted residuals' white
//! model gives `B = H`): [`crate::estimate::fit`] uses its diagonal against `H⁻¹`'s to widen each
//! parameter's profile interval.

use nalgebra::DMatrix;

/// Terms of the series: its tail beyond `K` is `≈ q²/(2π²K)`, 0.3 % of `q²/12` at 200.
pub const TERMS: usize = 200;

/// One channel of one recording, as its rows appear in the weighted residual vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// First row in the residual vector.
    pub offset: usize,
    /// The weight `w` of its residuals `(sim − y)/w`.
    pub weight: f64,
    /// Sensor step `q` (0: none seen).
    pub quantum: f64,
    /// Sd `σ` of the white noise before the rounding.
    pub white_sd: f64,
    /// The true values (the simulation at the estimate), in the unit of `q`.
    pub truth: Vec<f64>,
}

/// `Cov(e_i, e_j)` of two samples whose true values differ by `d`, for `i ≠ j` (the series of
/// the module docs, [`TERMS`] terms).
pub fn rounding_covariance(d: f64, q: f64, sigma: f64) -> f64 {
    if q <= 0.0 {
        return 0.0;
    }
    let pi2 = std::f64::consts::PI * std::f64::consts::PI;
    (1..=TERMS)
        .map(|k| {
            let k = k as f64;
            q * q / (2.0 * pi2 * k * k)
                * (2.0 * std::f64::consts::PI * k * d / q).cos()
                * (-4.0 * pi2 * k * k * sigma * sigma / (q * q)).exp()
        })
        .sum()
}

/// `Jᵀ Σ J` for the weighted residuals' Jacobian `j` (rows in residual order) and the error
/// model of the module docs on each of `channels` (rows of no channel count as white, unit
/// variance).
pub fn error_sandwich(j: &DMatrix<f64>, channels: &[Channel]) -> DMatrix<f64> {
    let n = j.ncols();
    let mut b = DMatrix::zeros(n, n);
    let mut covered = vec![false; j.nrows()];
    let two_pi = 2.0 * std::f64::consts::PI;
    for ch in channels {
        let rows = ch.offset..ch.offset + ch.truth.len();
        let w2 = ch.weight * ch.weight;
        let (q, s) = (ch.quantum, ch.white_sd);
        let mut at_zero = 0.0;
        if q > 0.0 {
            for k in 1..=TERMS {
                let kf = k as f64;
                let damp = (-(two_pi * kf * s / q).powi(2)).exp();
                if damp < 1e-12 {
                    break;
                }
                let coef = q * q / (2.0 * std::f64::consts::PI.powi(2) * kf * kf) * damp / w2;
                at_zero += coef;
                let mut a = vec![0.0; n];
                let mut c = vec![0.0; n];
                for (row, x) in rows.clone().zip(&ch.truth) {
                    let phase = two_pi * kf * x / q;
                    let (sin, cos) = phase.sin_cos();
                    for col in 0..n {
                        a[col] += j[(row, col)] * cos;
                        c[col] += j[(row, col)] * sin;
                    }
                }
                for u in 0..n {
                    for v in 0..n {
                        b[(u, v)] += coef * (a[u] * a[v] + c[u] * c[v]);
                    }
                }
            }
        }
        // The diagonal: the whole variance, less what the series already put there.
        let diag = (s * s + q * q / 12.0) / w2 - at_zero;
        for row in rows {
            covered[row] = true;
            for u in 0..n {
                for v in 0..n {
                    b[(u, v)] += diag * j[(row, u)] * j[(row, v)];
                }
            }
        }
    }
    for (row, _) in covered.iter().enumerate().filter(|(_, c)| !**c) {
        for u in 0..n {
            for v in 0..n {
                b[(u, v)] += j[(row, u)] * j[(row, v)];
            }
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    /// The series against the closed form `q²/12 − q² d(1 − d)/2` of a bare quantizer, and
    /// against a Monte-Carlo over the grid's phase with noise.
    #[test]
    fn covariance_matches_the_closed_form_and_a_simulation() {
        let q = 0.01;
        for d in [0.0, 0.1, 0.25, 0.5, 0.8] {
            let exact = q * q / 12.0 - q * q * d * (1.0 - d) / 2.0;
            let series = rounding_covariance(d * q, q, 0.0);
            assert!(
                (series - exact).abs() < 0.005 * q * q / 12.0,
                "{d}: {series} vs {exact}"
            );
        }
        // With noise σ = 0.2 q: average over phase and noise.
        let (sigma, d) = (0.2 * q, 0.3 * q);
        let mut rng = pouch_sim::random::rng::seeded(5);
        let normal = rand_distr::Normal::new(0.0, sigma).unwrap();
        let n = 400_000;
        let mut acc = 0.0;
        for _ in 0..n {
            let x: f64 = rng.random::<f64>() * q;
            let (n1, n2): (f64, f64) = (
                rand_distr::Distribution::sample(&normal, &mut rng),
                rand_distr::Distribution::sample(&normal, &mut rng),
            );
            let e = |x: f64, noise: f64| ((x + noise) / q).round() * q - x;
            acc += e(x, n1) * e(x + d, n2);
        }
        let mc = acc / n as f64;
        let series = rounding_covariance(d, q, sigma);
        // Monte-Carlo sd of the product ≈ var/√n.
        let tol = 4.0 * (q * q / 12.0 + sigma * sigma) / (n as f64).sqrt();
        assert!((mc - series).abs() < tol, "{mc} vs {series} (±{tol})");
    }

    /// The sandwich of a channel that rests at one value: every row shares one rounding error,
    /// so the information about a level is one row's, not m rows'; white rows are unit.
    #[test]
    fn a_resting_channel_counts_once() {
        let m = 50;
        let q = 0.01;
        let j = DMatrix::from_element(m, 1, 1.0);
        let resting = Channel {
            offset: 0,
            weight: q / 12f64.sqrt(),
            quantum: q,
            white_sd: 0.0,
            truth: vec![0.123_4; m],
        };
        let b = error_sandwich(&j, &[resting]);
        // Σ all ones (in weighted units): Jᵀ Σ J = m².
        assert!(
            (b[(0, 0)] - (m * m) as f64).abs() < 0.01 * (m * m) as f64,
            "{}",
            b[(0, 0)]
        );
        let white = error_sandwich(&j, &[]);
        assert!((white[(0, 0)] - m as f64).abs() < 1e-12);
        // A channel dithered by noise much larger than q is white again.
        let noisy = Channel {
            offset: 0,
            weight: 0.5,
            quantum: q,
            white_sd: 0.5,
            truth: vec![0.123_4; m],
        };
        let b = error_sandwich(&j, &[noisy]);
        let expect = m as f64 * (0.25 + q * q / 12.0) / 0.25;
        assert!((b[(0, 0)] - expect).abs() < 1e-9, "{}", b[(0, 0)]);
    }
}
