//! Morris-style screening from the same runs: the elementary changes of the radial design.
//!
//! Each `AB^(i)_j` differs from `A_j` in factor i alone, so the design is also the radial
//! one-at-a-time design of Campolongo, Saltelli & Cariboni (2011, Comput. Phys. Commun. 182,
//! 978): `Δ_ij = f(AB^(i))_j − f(A)_j` is the change of the output when factor i alone is
//! redrawn. Per factor:
//!
//! - `μ*_i = (1/N) Σ_j |Δ_ij|`, the mean absolute change (the output's units);
//! - `σ_i`, the sample standard deviation (n − 1) of `Δ_ij`: large against μ* where the effect
//!   depends on the other inputs or changes sign.
//!
//! The change is not divided by the step: a seed (`noise`, `disturbance`) or a group has no
//! scalar step, and dividing by the uniforms' step would weigh a factor by where its draws
//! happened to fall. With this definition `E[Δ²] = 2 V(Y) S_T`, so μ* ranks factors as the total
//! index does, and it settles with far fewer points N than S1 and ST need.

use super::design::Split;

/// The screening measures of one factor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Screening {
    /// μ*: mean absolute change.
    pub mu_star: f64,
    /// σ: standard deviation of the change.
    pub sigma: f64,
}

/// μ* and σ of every factor of `s` (NaN with fewer than two points).
pub fn screening(s: &Split) -> Vec<Screening> {
    s.ab.iter()
        .map(|ab| {
            let d: Vec<f64> = ab.iter().zip(&s.a).map(|(x, a)| x - a).collect();
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let var = d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
            Screening {
                mu_star: d.iter().map(|v| v.abs()).sum::<f64>() / n,
                sigma: if d.len() > 1 { var.sqrt() } else { f64::NAN },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensitivity::design::{Design, one_factor_each};

    #[test]
    fn a_linear_model_has_its_weights_over_three_as_mu_star() {
        // Δ_i = c_i (B_i − A_i) for independent uniforms: E|B − A| = 1/3, V(B − A) = 1/6.
        let c = [1.0, -2.0, 3.0, 0.0];
        let d = Design::new(4096, one_factor_each(4), 4, 5).unwrap();
        let f = d.evaluate(|u| u.iter().zip(&c).map(|(x, w)| x * w).sum());
        for (e, w) in screening(&d.split(&f)).iter().zip(c) {
            assert!(
                (e.mu_star - w.abs() / 3.0).abs() < 0.01 * (1.0 + w.abs()),
                "{e:?} {w}"
            );
            assert!(
                (e.sigma - w.abs() / 6f64.sqrt()).abs() < 0.01 * (1.0 + w.abs()),
                "{e:?}"
            );
        }
    }

    #[test]
    fn an_input_that_only_interacts_has_a_spread_as_large_as_its_mean() {
        // Y = (U1 − ½)(U2 − ½): Δ_1 = (B1 − A1)(A2 − ½) changes sign with the other input, so
        // its mean is 0 and σ > μ* (σ² = E Δ² = 1/72, μ* = E|Δ| = 1/12).
        let d = Design::new(4096, one_factor_each(2), 2, 6).unwrap();
        let f = d.evaluate(|u| (u[0] - 0.5) * (u[1] - 0.5));
        for e in screening(&d.split(&f)) {
            assert!((e.mu_star - 1.0 / 12.0).abs() < 2e-3, "{e:?}");
            assert!((e.sigma - (1.0f64 / 72.0).sqrt()).abs() < 2e-3, "{e:?}");
        }
    }
}
