//! Flow through a supply line, ISO 6358 (article (17)), and its inverse (19); MODEL.md §2.1–2.2.
//!
//! Volumetric (ANR) flow `Q` into a pouch at absolute pressure `P` from a regulator holding
//! `P_up`, through a line of sonic conductance `C` and critical ratio `b`:
//! ```text
//! P_up ≥ P:  r = P/P_up;  Q =  C P_up √(1 − ((r − b)/(1 − b))²)  if r > b,  else  C P_up
//! P_up < P:  r = P_up/P;  Q = −C P    √(1 − ((r − b)/(1 − b))²)  if r > b,  else −C P
//! ```
//! The inverse gives the `P_up` that yields a wanted `Q`, with `q = Q/(C P)`:
//! ```text
//! q ≥ 1/b:      P_up = Q / C
//! 0 ≤ q < 1/b:  a = 1 + q²(1 − b)²;  r = (b + √(b² − a(2b − 1))) / a;  P_up = P / r
//! −1 < q < 0:   P_up = P (b + (1 − b) √(1 − q²))
//! q ≤ −1:       P_up = b P      (choked outflow: the flow saturates at −C P)
//! ```

use crate::lanes::Real;

/// Subsonic flow factor `√(1 − ((r − b)/(1 − b))²)` for `b < r ≤ 1`, and 1 when choked.
#[inline]
fn flow_factor(r: f64, b: f64) -> f64 {
    if r > b {
        let s = (r - b) / (1.0 - b);
        (1.0 - s * s).max(0.0).sqrt()
    } else {
        1.0
    }
}

/// Volumetric (ANR) flow into the pouch, m³/s; negative when the pouch empties.
#[inline]
pub fn flow(p_up: f64, p: f64, conductance: f64, b: f64) -> f64 {
    if p_up >= p {
        conductance * p_up * flow_factor(p / p_up, b)
    } else {
        -conductance * p * flow_factor(p_up / p, b)
    }
}

/// Regulator pressure (absolute, Pa) that makes `q_wanted` (m³/s) flow into a pouch at `p`.
///
/// Outflows beyond the choked limit `−C P` cannot be had; the answer is then `b P`, the
/// pressure at which the outflow saturates.
#[inline]
pub fn inverse(q_wanted: f64, p: f64, conductance: f64, b: f64) -> f64 {
    f64::inverse_of_ratio(q_wanted / (conductance * p), p, b)
}

/// (19) given the relative flow `q = Q/(C P)`, each branch without a division but the subsonic
/// inflow's `P_up = P a / (b + √(b² − a(2b − 1)))`; for one run (`f64`: only the branch taken is computed) or one
/// value per lane (every branch computed, then selected): the same formulas either way, so the
/// same bits.
pub trait InverseOfRatio: Real {
    /// The regulator pressure for relative flow `q` into a pouch at `p`, critical ratio `b`.
    fn inverse_of_ratio(q: Self, p: Self, b: f64) -> Self;
}

/// Choked inflow, `q ≥ 1/b`: `P_up = Q/C = q P`.
#[inline(always)]
fn choked_inflow<T: Real>(q: T, p: T) -> T {
    q * p
}

/// Subsonic inflow, `0 ≤ q < 1/b`.
#[inline(always)]
fn subsonic_inflow<T: Real>(q: T, p: T, b: f64) -> T {
    let one_b = T::splat(1.0 - b);
    let a = T::splat(1.0) + q * q * one_b * one_b;
    let disc = (T::splat(b * b) - a * T::splat(2.0 * b - 1.0)).max(T::splat(0.0));
    p * a / (T::splat(b) + disc.sqrt())
}

/// Subsonic outflow, `−1 < q < 0`.
#[inline(always)]
fn subsonic_outflow<T: Real>(q: T, p: T, b: f64) -> T {
    p * (T::splat(b) + T::splat(1.0 - b) * (T::splat(1.0) - q * q).sqrt())
}

impl InverseOfRatio for f64 {
    #[inline(always)]
    fn inverse_of_ratio(q: f64, p: f64, b: f64) -> f64 {
        if q > -1.0 {
            if q >= 0.0 {
                if q * b >= 1.0 {
                    choked_inflow(q, p)
                } else {
                    subsonic_inflow(q, p, b)
                }
            } else {
                subsonic_outflow(q, p, b)
            }
        } else {
            b * p
        }
    }
}

impl InverseOfRatio for crate::lanes::F4 {
    #[inline(always)]
    fn inverse_of_ratio(q: Self, p: Self, b: f64) -> Self {
        let (one, zero, bt) = (Self::splat(1.0), Self::splat(0.0), Self::splat(b));
        let inflow = Self::select_ge(q * bt, one, choked_inflow(q, p), subsonic_inflow(q, p, b));
        let open = Self::select_ge(q, zero, inflow, subsonic_outflow(q, p, b));
        Self::select_gt(q, Self::splat(-1.0), open, bt * p)
    }
}

/// [`flow`] through a line whose conductance depends on the direction: `c_in` while the pouch
/// fills (`P_up ≥ P`), `c_out` while it empties. Continuous at `P_up = P`, where both are 0.
#[inline]
pub fn flow_directional(p_up: f64, p: f64, c_in: f64, c_out: f64, b: f64) -> f64 {
    flow(p_up, p, if p_up >= p { c_in } else { c_out }, b)
}

/// [`inverse`] of [`flow_directional`]: inflows (`Q ≥ 0`) through `c_in`, outflows through
/// `c_out`.
#[inline]
pub fn inverse_directional(q_wanted: f64, p: f64, c_in: f64, c_out: f64, b: f64) -> f64 {
    inverse(q_wanted, p, if q_wanted >= 0.0 { c_in } else { c_out }, b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directional_lines_round_trip_and_are_continuous_at_zero() {
        let (c_in, c_out, b) = (6e-11, 3e-11, 0.3);
        let p = 1.2e5;
        for q in [-2e-6, -1e-7, 0.0, 1e-7, 4e-6] {
            let up = inverse_directional(q, p, c_in, c_out, b);
            let back = flow_directional(up, p, c_in, c_out, b);
            assert!(
                (back - q).abs() <= 1e-10 * q.abs().max(1e-9),
                "{q} -> {back}"
            );
        }
        let eps = 1e-3;
        // Within 1 mPa of equilibrium, both sides are below 0.1 % of the choked flow.
        assert!(flow_directional(p + eps, p, c_in, c_out, b).abs() < 1e-3 * c_in * p);
        assert!(flow_directional(p - eps, p, c_in, c_out, b).abs() < 1e-3 * c_out * p);
        // Outflow at half the conductance: half the choked flow.
        let out = flow_directional(0.1 * p, p, c_in, c_out, b);
        assert!((out + c_out * p).abs() < 1e-18, "{out}");
    }

    const B: f64 = 0.528;
    const C: f64 = 4.937e-11;

    #[test]
    fn inverse_round_trip_over_the_whole_range() {
        // q from just above −1 (choked outflow limit) to 3/b (deeply choked inflow).
        let mut worst: f64 = 0.0;
        for p in [101_325.0 + 3_000.0, 116_325.0, 141_325.0, 200_000.0] {
            let n = 4000;
            for i in 0..=n {
                let q = -0.999_999 + (3.0 / B + 0.999_999) * f64::from(i) / f64::from(n);
                let q_wanted = q * C * p;
                let p_up = inverse(q_wanted, p, C, B);
                let back = flow(p_up, p, C, B);
                worst = worst.max((back - q_wanted).abs() / (C * p));
            }
        }
        assert!(worst < 1e-12, "worst normalised round-trip error {worst:e}");
    }

    #[test]
    fn no_flow_at_equal_pressures_and_sign_follows_the_difference() {
        let p = 116_325.0;
        assert_eq!(flow(p, p, C, B), 0.0);
        assert!(flow(p + 10.0, p, C, B) > 0.0);
        assert!(flow(p - 10.0, p, C, B) < 0.0);
        assert_eq!(inverse(0.0, p, C, B), p);
    }

    #[test]
    fn continuous_at_the_choked_switch() {
        for p_up in [150_000.0, 300_000.0] {
            let eps = 1e-9;
            let at = flow(p_up, B * p_up * (1.0 + eps), C, B);
            let below = flow(p_up, B * p_up * (1.0 - eps), C, B);
            assert!(
                ((at - below) / below).abs() < 1e-6,
                "inflow switch {at} vs {below}"
            );
            assert!((below - C * p_up).abs() < 1e-20);
        }
        let p = 200_000.0;
        let at = flow(B * p * (1.0 + 1e-9), p, C, B);
        let below = flow(B * p * (1.0 - 1e-9), p, C, B);
        assert!(
            ((at - below) / below).abs() < 1e-6,
            "outflow switch {at} vs {below}"
        );
        // The inverse is continuous at q = 1/b too.
        let q_switch = C * p / B;
        let a = inverse(q_switch * (1.0 - 1e-12), p, C, B);
        let b = inverse(q_switch * (1.0 + 1e-12), p, C, B);
        assert!(((a - b) / b).abs() < 1e-9);
    }

    #[test]
    fn choked_outflow_saturates() {
        let p = 200_000.0;
        let p_up = inverse(-2.0 * C * p, p, C, B);
        assert_eq!(p_up, B * p);
        assert!((flow(p_up, p, C, B) + C * p).abs() < 1e-20);
    }
}
