//! Flow through a supply line, ISO 6358 (article (17)) with a laminar region, and its inverse
//! (19); MODEL.md §2.1–2.2.
//!
//! Volumetric (ANR) flow `Q` into a pouch at absolute pressure `P` from a regulator holding
//! `P_up`, through a line of sonic conductance `C`, critical ratio `b` and laminar ratio
//! `b_lam` ([`FlowLaw`]). With `hi = max(P_up, P)`, `lo = min(P_up, P)`, `s = +1` for inflow
//! (`P_up ≥ P`) and −1 for outflow, `r = lo/hi`:
//! ```text
//! r > b_lam:       Q = s C k_lam (hi − lo) / (1 − b_lam)       laminar
//! b < r ≤ b_lam:   Q = s C hi √(1 − ((r − b)/(1 − b))²)         subsonic, (17)
//! r ≤ b:           Q = s C hi                                   choked
//! k_lam = √(1 − ((b_lam − b)/(1 − b))²)
//! ```
//! continuous at `r = b_lam` and `r = b`; `b_lam = 1` is the article's pure (17), whose slope at
//! `P_up = P` is infinite. The inverse gives the `P_up` that yields a wanted `Q`, with
//! `q = Q/(C P)`:
//! ```text
//! −k_lam < q < k_lam/b_lam:  P_up = P (1 + q (1 − b_lam)/k_lam)   (laminar; only when b_lam < 1)
//! otherwise:
//! q ≥ 1/b:      P_up = Q / C
//! 0 ≤ q < 1/b:  a = 1 + q²(1 − b)²;  r = (b + √(b² − a(2b − 1))) / a;  P_up = P / r
//! −1 < q < 0:   P_up = P (b + (1 − b) √(1 − q²))
//! q ≤ −1:       P_up = b P      (choked outflow: the flow saturates at −C P)
//! ```

use crate::numeric::lanes::Real;

/// The two ratios of the law (MODEL.md §1 `critical_ratio`, `laminar_ratio`) and the laminar
/// branch's constants folded from them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowLaw {
    /// Critical pressure ratio `b`, `0 < b < 1`.
    pub critical_ratio: f64,
    /// Laminar ratio `b_lam`, `b < b_lam ≤ 1` (1: no laminar branch).
    pub laminar_ratio: f64,
    /// `k_lam = √(1 − ((b_lam − b)/(1 − b))²)`, the subsonic factor at `r = b_lam` (0 at 1).
    k_lam: f64,
    /// The laminar slope `k_lam / (1 − b_lam)` (0 without a laminar branch).
    laminar_gain: f64,
    /// Its reciprocal `(1 − b_lam) / k_lam`, for the inverse (0 without a laminar branch).
    laminar_inverse: f64,
    /// The laminar branch's upper end in `q`, `k_lam / b_lam`.
    laminar_q_max: f64,
}

impl FlowLaw {
    /// The law with critical ratio `b` and laminar ratio `b_lam`; the caller checks
    /// `0 < b < b_lam ≤ 1` ([`crate::model::params::PlantParams::resolve`] does).
    pub fn new(critical_ratio: f64, laminar_ratio: f64) -> Self {
        let k_lam = flow_factor(laminar_ratio, critical_ratio);
        let laminar = laminar_ratio < 1.0;
        Self {
            critical_ratio,
            laminar_ratio,
            k_lam,
            laminar_gain: if laminar {
                k_lam / (1.0 - laminar_ratio)
            } else {
                0.0
            },
            laminar_inverse: if laminar {
                (1.0 - laminar_ratio) / k_lam
            } else {
                0.0
            },
            laminar_q_max: k_lam / laminar_ratio,
        }
    }

    /// The article's pure (17): no laminar branch.
    pub fn pure(critical_ratio: f64) -> Self {
        Self::new(critical_ratio, 1.0)
    }

    /// Whether the law has a laminar branch (`b_lam < 1`).
    pub fn is_laminar(&self) -> bool {
        self.laminar_ratio < 1.0
    }

    /// `k_lam`: the flow factor at the switch, also the laminar branch's lower end in `q`.
    pub fn k_lam(&self) -> f64 {
        self.k_lam
    }

    /// The laminar slope `k_lam/(1 − b_lam)`: `∂Q/∂P_up = C` times it near `P_up = P`.
    pub fn laminar_gain(&self) -> f64 {
        self.laminar_gain
    }
}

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
pub fn flow(p_up: f64, p: f64, conductance: f64, law: &FlowLaw) -> f64 {
    let (hi, lo, sign) = if p_up >= p {
        (p_up, p, 1.0)
    } else {
        (p, p_up, -1.0)
    };
    let magnitude = if lo > law.laminar_ratio * hi {
        law.laminar_gain * (hi - lo)
    } else {
        hi * flow_factor(lo / hi, law.critical_ratio)
    };
    sign * conductance * magnitude
}

/// Regulator pressure (absolute, Pa) that makes `q_wanted` (m³/s) flow into a pouch at `p`.
///
/// Outflows beyond the choked limit `−C P` cannot be had; the answer is then `b P`, the
/// pressure at which the outflow saturates.
#[inline]
pub fn inverse(q_wanted: f64, p: f64, conductance: f64, law: &FlowLaw) -> f64 {
    f64::inverse_of_ratio(q_wanted / (conductance * p), p, law)
}

/// (19) given the relative flow `q = Q/(C P)`, each branch without a division but the subsonic
/// inflow's `P_up = P a / (b + √(b² − a(2b − 1)))`; for one run (`f64`: only the branch taken is
/// computed) or one value per lane (every branch computed, then selected): the same formulas
/// either way, so the same bits.
pub trait InverseOfRatio: Real {
    /// The regulator pressure for relative flow `q` into a pouch at `p` under `law`.
    fn inverse_of_ratio(q: Self, p: Self, law: &FlowLaw) -> Self;
}

/// Laminar branch, `−k_lam < q < k_lam/b_lam`: `P_up = P (1 + q (1 − b_lam)/k_lam)`.
#[inline(always)]
fn laminar<T: Real>(q: T, p: T, law: &FlowLaw) -> T {
    p * (T::splat(1.0) + q * T::splat(law.laminar_inverse))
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
    fn inverse_of_ratio(q: f64, p: f64, law: &FlowLaw) -> f64 {
        let b = law.critical_ratio;
        if q > -law.k_lam && q < law.laminar_q_max {
            laminar(q, p, law)
        } else if q > -1.0 {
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

/// The branches of [`InverseOfRatio`] for `f64` as selections, every branch computed: lanes.
#[inline(always)]
fn inverse_by_selection<T: Real>(q: T, p: T, law: &FlowLaw) -> T {
    let b = law.critical_ratio;
    let (one, zero, bt) = (T::splat(1.0), T::splat(0.0), T::splat(b));
    let inflow = T::select_ge(q * bt, one, choked_inflow(q, p), subsonic_inflow(q, p, b));
    let open = T::select_ge(q, zero, inflow, subsonic_outflow(q, p, b));
    let outside = T::select_gt(q, T::splat(-1.0), open, bt * p);
    let below_max = T::select_gt(T::splat(law.laminar_q_max), q, laminar(q, p, law), outside);
    T::select_gt(q, T::splat(-law.k_lam), below_max, outside)
}

impl InverseOfRatio for crate::numeric::lanes::F4 {
    #[inline(always)]
    fn inverse_of_ratio(q: Self, p: Self, law: &FlowLaw) -> Self {
        inverse_by_selection(q, p, law)
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
impl InverseOfRatio for crate::numeric::lanes::Portable4 {
    #[inline(always)]
    fn inverse_of_ratio(q: Self, p: Self, law: &FlowLaw) -> Self {
        inverse_by_selection(q, p, law)
    }
}

/// [`flow`] through a line whose conductance depends on the direction: `c_in` while the pouch
/// fills (`P_up ≥ P`), `c_out` while it empties. Continuous at `P_up = P`, where both are 0.
#[inline]
pub fn flow_directional(p_up: f64, p: f64, c_in: f64, c_out: f64, law: &FlowLaw) -> f64 {
    flow(p_up, p, if p_up >= p { c_in } else { c_out }, law)
}

/// [`inverse`] of [`flow_directional`]: inflows (`Q ≥ 0`) through `c_in`, outflows through
/// `c_out`.
#[inline]
pub fn inverse_directional(q_wanted: f64, p: f64, c_in: f64, c_out: f64, law: &FlowLaw) -> f64 {
    inverse(q_wanted, p, if q_wanted >= 0.0 { c_in } else { c_out }, law)
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: f64 = 0.528;
    const C: f64 = 4.937e-11;

    /// The default law of MODEL.md §1 and the article's pure (17).
    fn laws() -> [FlowLaw; 2] {
        [FlowLaw::new(B, 0.999), FlowLaw::pure(B)]
    }

    #[test]
    fn directional_lines_round_trip_and_are_continuous_at_zero() {
        let (c_in, c_out) = (6e-11, 3e-11);
        for law in [FlowLaw::new(0.3, 0.999), FlowLaw::pure(0.3)] {
            let p = 1.2e5;
            for q in [-2e-6, -1e-7, -1e-9, 0.0, 1e-9, 1e-7, 4e-6] {
                let up = inverse_directional(q, p, c_in, c_out, &law);
                let back = flow_directional(up, p, c_in, c_out, &law);
                // Normalised by the choked flow (see the round-trip test for the pure law's
                // loss of digits near zero flow).
                assert!((back - q).abs() <= 1e-11 * c_out * p, "{q} -> {back}");
            }
            let eps = 1e-3;
            // Within 1 mPa of equilibrium, both sides are below 0.1 % of the choked flow.
            assert!(flow_directional(p + eps, p, c_in, c_out, &law).abs() < 1e-3 * c_in * p);
            assert!(flow_directional(p - eps, p, c_in, c_out, &law).abs() < 1e-3 * c_out * p);
            // Outflow at half the conductance: half the choked flow.
            let out = flow_directional(0.1 * p, p, c_in, c_out, &law);
            assert!((out + c_out * p).abs() < 1e-18, "{out}");
        }
    }

    #[test]
    fn inverse_round_trip_over_the_whole_range_for_both_laws() {
        // q from just above −1 (choked outflow limit) to 3/b (deeply choked inflow), and
        // densely through the laminar branch and across its ends.
        for law in laws() {
            let mut qs: Vec<f64> = (0..=4000)
                .map(|i| -0.999_999 + (3.0 / B + 0.999_999) * f64::from(i) / 4000.0)
                .collect();
            qs.extend((-1000..=1000).map(|i| 0.1 * f64::from(i) / 1000.0));
            for edge in [-law.k_lam(), law.k_lam() / law.laminar_ratio, 1.0 / B] {
                qs.extend([-1e-9, 0.0, 1e-9].map(|d| edge * (1.0 + d) + d));
            }
            // The pure law's infinite slope at zero flow costs digits there: with
            // `δ = (P_up − P)/P` rounded to ε ≈ 1.1e-16, `q ≈ √(2δ/(1 − b))` is off by about
            // `ε/((1 − b) q)`. The laminar branch is linear: no loss.
            let allowed = |q: f64| {
                if law.is_laminar() {
                    1e-12
                } else {
                    1e-12 + 1e-15 / q.abs()
                }
            };
            for p in [101_325.0 + 3_000.0, 116_325.0, 141_325.0, 200_000.0] {
                for &q in qs.iter().filter(|&&q| q > -1.0) {
                    let q_wanted = q * C * p;
                    let back = flow(inverse(q_wanted, p, C, &law), p, C, &law);
                    let error = (back - q_wanted).abs() / (C * p);
                    assert!(
                        error < allowed(q),
                        "b_lam {}, q = {q:e}: normalised round-trip error {error:e}",
                        law.laminar_ratio
                    );
                }
            }
        }
    }

    #[test]
    fn no_flow_at_equal_pressures_and_sign_follows_the_difference() {
        let p = 116_325.0;
        for law in laws() {
            assert_eq!(flow(p, p, C, &law), 0.0);
            assert!(flow(p + 10.0, p, C, &law) > 0.0);
            assert!(flow(p - 10.0, p, C, &law) < 0.0);
            assert_eq!(inverse(0.0, p, C, &law), p);
        }
    }

    /// `Q` just either side of `P_up = r_switch · P` (outflow) and `P = r_switch · P_up`
    /// (inflow): the relative jump.
    fn jumps_at(r_switch: f64, law: &FlowLaw) -> [f64; 2] {
        let eps = 1e-9;
        let p_up = 150_000.0;
        let inflow = [1.0 + eps, 1.0 - eps].map(|f| flow(p_up, r_switch * p_up * f, C, law));
        let p = 200_000.0;
        let outflow = [1.0 + eps, 1.0 - eps].map(|f| flow(r_switch * p * f, p, C, law));
        [inflow, outflow].map(|[a, b]| ((a - b) / b).abs())
    }

    #[test]
    fn continuous_at_the_choked_and_laminar_switches() {
        for law in laws() {
            for jump in jumps_at(B, &law) {
                assert!(jump < 1e-6, "choked switch: jump {jump}");
            }
            assert!((flow(200_000.0, 0.5 * 200_000.0, C, &law) - C * 200_000.0).abs() < 1e-20);
            // The inverse is continuous at q = 1/b too.
            let p = 200_000.0;
            let q_switch = C * p / B;
            let a = inverse(q_switch * (1.0 - 1e-12), p, C, &law);
            let b = inverse(q_switch * (1.0 + 1e-12), p, C, &law);
            assert!(((a - b) / b).abs() < 1e-9);
        }
        let law = FlowLaw::new(B, 0.999);
        for jump in jumps_at(0.999, &law) {
            // Relative to the flow at the switch, whose slope there is finite: the step
            // 1e-9 · P moves Q by about 1e-9 · P · (laminar gain) / Q ≈ 1e-6.
            assert!(jump < 1e-5, "laminar switch: jump {jump}");
        }
        // The inverse is continuous at both ends of the laminar branch.
        let p = 116_325.0;
        for q_edge in [-law.k_lam(), law.k_lam() / 0.999] {
            let q = q_edge * C * p;
            let [a, b] = [1.0 - 1e-12, 1.0 + 1e-12].map(|f| inverse(q * f, p, C, &law));
            assert!(
                ((a - b) / b).abs() < 1e-9,
                "inverse at q = {q_edge}: {a} vs {b}"
            );
        }
    }

    #[test]
    fn the_laminar_branch_is_linear_with_a_finite_slope() {
        let law = FlowLaw::new(B, 0.999);
        let p = 116_325.0; // 150 mbar gauge
        // Below (1 − b_lam) P ≈ 1.16 mbar the flow is proportional to the difference, with
        // slope C k_lam/(1 − b_lam) either way (k_lam = 0.0650: 65 C).
        let slope = C * law.laminar_gain();
        assert!(
            (law.laminar_gain() - 65.0).abs() < 0.1,
            "{}",
            law.laminar_gain()
        );
        for dp in [1e-3, 1.0, 50.0, 110.0] {
            // The differences as rounded: (p ± dp) ∓ p.
            let (up, down) = ((p + dp) - p, p - (p - dp));
            assert!((flow(p + dp, p, C, &law) - slope * up).abs() <= 1e-12 * slope * up);
            assert!((flow(p - dp, p, C, &law) + slope * down).abs() <= 1e-12 * slope * down);
        }
        // Beyond it, (17) again.
        let dp = 500.0;
        let r: f64 = p / (p + dp);
        let s = (r - B) / (1.0 - B);
        let want = C * (p + dp) * (1.0 - s * s).sqrt();
        assert!((flow(p + dp, p, C, &law) - want).abs() <= 1e-12 * want);
        // The pure law's secant slope at P_up = P grows without bound as the step shrinks.
        let pure = FlowLaw::pure(B);
        let secant = |dp: f64| flow(p + dp, p, C, &pure) / dp;
        assert!(
            secant(1e-4) > 100.0 * secant(1.0),
            "{} {}",
            secant(1e-4),
            secant(1.0)
        );
        assert!(
            secant(1.0) > slope,
            "the pure law is steeper than the laminar one"
        );
    }

    #[test]
    fn choked_outflow_saturates() {
        let p = 200_000.0;
        for law in laws() {
            let p_up = inverse(-2.0 * C * p, p, C, &law);
            assert_eq!(p_up, B * p);
            assert!((flow(p_up, p, C, &law) + C * p).abs() < 1e-20);
        }
    }

    #[test]
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
    )]
    fn lanes_invert_bit_for_bit_as_one_run() {
        use crate::numeric::lanes::F4;
        crate::numeric::lanes::require_batches();
        let p = [116_325.0, 141_325.0, 200_000.0, 104_325.0];
        for law in laws() {
            let qs = [-1.5, -0.5, -0.03, -1e-9, 0.0, 0.02, 0.06, 0.5, 1.5, 3.0];
            for w in qs.windows(4) {
                let out = F4::inverse_of_ratio(F4::from_fn(|i| w[i]), F4::from_fn(|i| p[i]), &law);
                for i in 0..4 {
                    let one = f64::inverse_of_ratio(w[i], p[i], &law);
                    assert_eq!(out.to_array()[i].to_bits(), one.to_bits(), "q = {}", w[i]);
                }
            }
        }
    }
}
