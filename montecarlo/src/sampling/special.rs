//! The distribution functions the sampling and the intervals need, over `statrs`:
//! the standard normal CDF Φ and quantile Φ⁻¹ (inverse-CDF sampling of the normal family,
//! [`crate::sampling::distribution`], and of Latin-hypercube strata, [`crate::sampling::uncertainty`]), the exact
//! Clopper–Pearson interval of a binomial proportion (`fraction_ok`) and Student's t quantile
//! (paired differences, [`crate::study::stats`]).
//!
//! Clopper–Pearson: for `k` successes in `n`, the two-sided `1 − α` interval is
//! `[B⁻¹(α/2; k, n − k + 1), B⁻¹(1 − α/2; k + 1, n − k)]`, with the ends 0 and 1 at `k = 0` and
//! `k = n`, where `B⁻¹(p; a, b)` is the quantile of the beta distribution.

use statrs::distribution::{Beta, ContinuousCDF, Normal, StudentsT};

fn standard_normal() -> Normal {
    Normal::standard()
}

/// Standard normal CDF Φ(x).
pub fn normal_cdf(x: f64) -> f64 {
    standard_normal().cdf(x)
}

/// Standard normal quantile Φ⁻¹(p) for 0 < p < 1.
pub fn normal_quantile(p: f64) -> f64 {
    standard_normal().inverse_cdf(p)
}

/// Quantile of the beta distribution with shapes `a, b > 0`.
fn beta_quantile(p: f64, a: f64, b: f64) -> f64 {
    Beta::new(a, b)
        .expect("beta shapes are positive: k ≥ 1 and n − k ≥ 1 where it is called")
        .inverse_cdf(p)
}

/// The exact (Clopper–Pearson) two-sided `1 − alpha` interval for `k` successes in `n`.
/// With `n = 0` there is nothing to bound: `(0, 1)`.
pub fn clopper_pearson(k: u64, n: u64, alpha: f64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, nf) = (k as f64, n as f64);
    let low = if k == 0.0 {
        0.0
    } else {
        beta_quantile(alpha / 2.0, k, nf - k + 1.0)
    };
    let high = if k >= nf {
        1.0
    } else {
        beta_quantile(1.0 - alpha / 2.0, k + 1.0, nf - k)
    };
    (low, high)
}

/// Student's t quantile with `nu > 0` degrees of freedom.
pub fn t_quantile(p: f64, nu: f64) -> f64 {
    StudentsT::new(0.0, 1.0, nu)
        .expect("degrees of freedom are positive where it is called")
        .inverse_cdf(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_and_quantile_match_tables_and_invert() {
        // statrs' Φ is good to ~1e-11 absolute (measured: 1.1e-12 at 1.96, 1.4e-11 at −1);
        // its quantile to the last bit at 0.975.
        assert!((normal_cdf(1.959_963_984_540_054) - 0.975).abs() < 1e-11);
        assert!((normal_cdf(-1.0) - 0.158_655_253_931_457_05).abs() < 5e-11);
        for p in [1e-10, 1e-4, 0.02, 0.3, 0.5, 0.8, 0.99, 1.0 - 1e-9] {
            let x = normal_quantile(p);
            assert!(
                ((normal_cdf(x) - p) / p.min(1.0 - p)).abs() < 1e-9,
                "p = {p}"
            );
        }
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-12);
    }

    #[test]
    fn intervals_and_t_quantiles_match_known_values() {
        // Clopper–Pearson for 0 of 10: upper = 1 − 0.025^(1/10) (closed form).
        let (lo, hi) = clopper_pearson(0, 10, 0.05);
        assert_eq!(lo, 0.0);
        assert!((hi - (1.0 - 0.025f64.powf(0.1))).abs() < 1e-12);
        // 10 of 10: lower = 0.025^(1/10).
        let (lo, hi) = clopper_pearson(10, 10, 0.05);
        assert_eq!(hi, 1.0);
        assert!((lo - 0.025f64.powf(0.1)).abs() < 1e-12);
        // 5 of 10: the textbook (0.187086, 0.812914).
        let (lo, hi) = clopper_pearson(5, 10, 0.05);
        assert!(
            (lo - 0.187_086).abs() < 1e-6 && (hi - 0.812_914).abs() < 1e-6,
            "{lo} {hi}"
        );
        // 190 of 200 (R: binom.test(190, 200)$conf.int = 0.9100, 0.9757).
        let (lo, hi) = clopper_pearson(190, 200, 0.05);
        assert!(
            (lo - 0.9100).abs() < 1e-4 && (hi - 0.9757).abs() < 1e-4,
            "{lo} {hi}"
        );
        assert_eq!(clopper_pearson(0, 0, 0.05), (0.0, 1.0));
        // t quantiles: 12.706 (1 dof), 2.228 (10 dof), → 1.96.
        assert!((t_quantile(0.975, 1.0) - 12.706_204_736).abs() < 1e-6);
        assert!((t_quantile(0.975, 10.0) - 2.228_138_852).abs() < 1e-6);
        // At 10⁶ degrees of freedom statrs is off by 1.2e-4 (6e-5 relative; measured), far
        // below what matters for the width of a paired interval.
        assert!((t_quantile(0.975, 1e6) - 1.959_966).abs() < 2e-4);
        assert!((t_quantile(0.975, 200.0) - 1.971_896).abs() < 1e-5);
        assert!((t_quantile(0.025, 10.0) + 2.228_138_852).abs() < 1e-6);
    }
}
