//! The article's analytic ultimate bounds and gain conditions, MODEL.md §8.
//!
//! Controller (25): `ρ = ε/(K1K2) · √((1/K1)(1/(K2 M²) + K_i/α))`, valid when `K2 > K1` and
//! `α > σ5² / (M² (K2 − K1) K_i)` with `σ5 = K1 + 2K2 − c/M`.
//! Controller (33): `ρ = ε √(K_j / (K1³ α))`, valid when `α > 1/(M² K1 K_j)`.
//! ε bounds `|Ḟ_d|`; `K_i`, `K_j` are the article's Lyapunov weights. PID has no such bound.

use serde::{Deserialize, Serialize};

use crate::controller::ControllerSpec;
use crate::model::params::Plant;

/// The constants the bounds depend on (defaults: MODEL.md §8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TheoryConstants {
    /// ε, bound on |Ḟ_d|, N/s.
    pub epsilon: f64,
    /// K_i of (25)'s Lyapunov function.
    pub k_i: f64,
    /// K_j of (33)'s Lyapunov function.
    pub k_j: f64,
}

impl Default for TheoryConstants {
    fn default() -> Self {
        Self {
            epsilon: 0.2,
            k_i: 3e5,
            k_j: 0.5,
        }
    }
}

/// An ultimate error bound with the conditions under which it holds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bound {
    /// ρ, m.
    pub rho_m: f64,
    /// The smallest α for which the bound holds, s⁻¹.
    pub alpha_min: f64,
    /// Whether `K2 > K1` (always true for (33), which has no such condition).
    pub k2_exceeds_k1: bool,
    /// Whether every condition holds.
    pub conditions_met: bool,
}

/// The §8 bound of `spec` with the model's M and c, or `None` for PID.
pub fn bound(spec: &ControllerSpec, model: &Plant, c: &TheoryConstants) -> Option<Bound> {
    let m = model.mass;
    match *spec {
        ControllerSpec::Nested(g) => {
            let (k1, k2, alpha) = (g.k1, g.k2, g.alpha);
            let rho =
                c.epsilon / (k1 * k2) * ((1.0 / k1) * (1.0 / (k2 * m * m) + c.k_i / alpha)).sqrt();
            let sigma5 = k1 + 2.0 * k2 - model.damping / m;
            let k2_exceeds_k1 = k2 > k1;
            let alpha_min = if k2_exceeds_k1 {
                sigma5 * sigma5 / (m * m * (k2 - k1) * c.k_i)
            } else {
                f64::INFINITY
            };
            Some(Bound {
                rho_m: rho,
                alpha_min,
                k2_exceeds_k1,
                conditions_met: k2_exceeds_k1 && alpha > alpha_min,
            })
        }
        ControllerSpec::Simplified(g) => {
            let rho = c.epsilon * (c.k_j / (g.k1.powi(3) * g.alpha)).sqrt();
            let alpha_min = 1.0 / (m * m * g.k1 * c.k_j);
            Some(Bound {
                rho_m: rho,
                alpha_min,
                k2_exceeds_k1: true,
                conditions_met: g.alpha > alpha_min,
            })
        }
        ControllerSpec::Pid(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::{NestedGains, PidGains, SimplifiedGains};

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn figures_of_model_md_section_8() {
        let model = Plant::default();
        let k = TheoryConstants::default();
        let n = ControllerSpec::Nested(NestedGains {
            k1: 320.0,
            k2: 360.0,
            alpha: 40.0,
        });
        let b = bound(&n, &model, &k).unwrap();
        assert!(rel(b.rho_m, 8.41e-6) < 2e-3, "ρ(25) = {}", b.rho_m);
        assert!(rel(b.alpha_min, 9.09) < 2e-3, "α_min(25) = {}", b.alpha_min);
        assert!(b.conditions_met);
        let s = ControllerSpec::Simplified(SimplifiedGains {
            k1: 180.0,
            alpha: 40.0,
            beta: 300.0,
        });
        let b = bound(&s, &model, &k).unwrap();
        assert!(rel(b.rho_m, 9.26e-6) < 2e-3, "ρ(33) = {}", b.rho_m);
        assert!(rel(b.alpha_min, 3.09) < 2e-3, "α_min(33) = {}", b.alpha_min);
        assert!(bound(&ControllerSpec::Pid(PidGains::default()), &model, &k).is_none());
    }

    #[test]
    fn conditions_fail_when_violated() {
        let model = Plant::default();
        let k = TheoryConstants::default();
        let n = ControllerSpec::Nested(NestedGains {
            k1: 320.0,
            k2: 360.0,
            alpha: 5.0,
        });
        assert!(!bound(&n, &model, &k).unwrap().conditions_met);
        let n = ControllerSpec::Nested(NestedGains {
            k1: 360.0,
            k2: 320.0,
            alpha: 40.0,
        });
        let b = bound(&n, &model, &k).unwrap();
        assert!(!b.k2_exceeds_k1 && !b.conditions_met);
    }
}
