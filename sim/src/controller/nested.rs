//! Nested sliding surface with pressure dynamics, article (25), MODEL.md §4.1; id `nested`.
//!
//! `ζ = ė + K1 e`, `τ = ζ̇ + K2 ζ`, and the law imposes `τ̇ = −K2 τ`, i.e. the jerk
//! ```text
//! x⃛* = x⃛_d + (K1 + 2K2) ë + (2K1K2 + K2²) ė + K1 K2² e,  ë = ẍ_d − ẍ̂,  ẍ̂ = (−c ẋ + F_p + F̂_tot)/M
//! ```
//! With `ṁ1 = u`, `ṁ2 = −u`, `Ṗi = ai ṁi + bi`, `ai = γ R_s T0 / Vi`, `bi = −γ Pi V̇i / Vi`:
//! ```text
//! u = (M x⃛* + c ẍ̂ − (∂F_p/∂x) ẋ − ∂F_p/∂P1 b1 − ∂F_p/∂P2 b2) / (∂F_p/∂P1 a1 − ∂F_p/∂P2 a2)
//! ```
//! then `P_up,1 = inverse(u/ρ0, P1, C1)`, `P_up,2 = inverse(−u/ρ0, P2, C2)` by (19).

use super::{
    Controller, ControllerKind, ControllerState, Measurement, observer_advance, observer_rate,
};
use crate::flow;
use crate::observer::{Observer, ObserverDiscretization};
use crate::params::Plant;
use crate::reference::RefPoint;

/// The nested-sliding-surface controller (25).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nested {
    /// K1, s⁻¹.
    pub k1: f64,
    /// K2, s⁻¹.
    pub k2: f64,
    /// The I&I observer (gain α).
    pub observer: Observer,
    /// The parameters the controller believes.
    pub model: Plant,
}

impl Nested {
    /// The mass flow `u` into motor 1 (kg/s) that imposes `τ̇ = −K2 τ`.
    pub fn mass_flow(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> f64 {
        let p = &self.model;
        let g = p.geometry(m.x);
        let f_p = p.force(&g, m.p1, m.p2);
        let d = p.force_partials(&g, m.p1, m.p2);
        let f_tot = self.observer.estimate(p, s.f_hat, m.xdot);
        let xdd_hat = (-p.damping * m.xdot + f_p + f_tot) / p.mass;
        let (k1, k2) = (self.k1, self.k2);
        let e = r.x - m.x;
        let ed = r.v - m.xdot;
        let edd = r.a - xdd_hat;
        let jerk = r.j + (k1 + 2.0 * k2) * edd + (2.0 * k1 * k2 + k2 * k2) * ed + k1 * k2 * k2 * e;
        let (dv1, dv2) = p.volume_rates(&g, m.xdot);
        let rt = p.gas_factor();
        let (a1, a2) = (rt / g.v1, rt / g.v2);
        let (b1, b2) = (-p.gamma * m.p1 * dv1 / g.v1, -p.gamma * m.p2 * dv2 / g.v2);
        let num = p.mass * jerk + p.damping * xdd_hat - d.dx * m.xdot - d.dp1 * b1 - d.dp2 * b2;
        let den = d.dp1 * a1 - d.dp2 * a2;
        num / den
    }
}

impl Controller for Nested {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Nested
    }

    fn set_points(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> [f64; 2] {
        let p = &self.model;
        let q = self.mass_flow(m, r, s) / p.rho_anr;
        let b = p.critical_ratio;
        [
            flow::inverse_directional(q, m.p1, p.conductance1, p.conductance1_out, b),
            flow::inverse_directional(-q, m.p2, p.conductance2, p.conductance2_out, b),
        ]
    }

    fn state_rate(
        &self,
        m: &Measurement,
        _r: &RefPoint,
        s: &ControllerState,
        _clamped: bool,
    ) -> ControllerState {
        observer_rate(&self.observer, &self.model, m, s)
    }

    fn advance(
        &self,
        m: &Measurement,
        _r: &RefPoint,
        s: &ControllerState,
        _clamped: bool,
        dt: f64,
        scheme: ObserverDiscretization,
    ) -> ControllerState {
        observer_advance(&self.observer, &self.model, m, s, dt, scheme)
    }

    fn disturbance_estimate(&self, m: &Measurement, s: &ControllerState) -> Option<f64> {
        Some(self.observer.estimate(&self.model, s.f_hat, m.xdot))
    }

    fn cancels_damping(&self) -> bool {
        true
    }
}
