//! Simplified sliding surface without pressure dynamics, article (33), MODEL.md §4.2; id
//! `simplified`.
//!
//! Pressures are the input, with gauge `P1 + P2 = β`. `ζ = ė + K1 e` with `ζ̇ = −K1 ζ` gives
//! `ẍ* = ẍ_d + 2K1 ė + K1² e`; solving `M ẍ* = −c ẋ + F_p + F̂_tot` for the gauge `P1`:
//! ```text
//! P1_g = (κ2 β /(2ν σ3) − c ẋ + F̂_tot − M ẍ*) / (κ1/(2ν σ4) + κ2/(2ν σ3)),   P2_g = β − P1_g
//! ```

use super::{
    Controller, ControllerKind, ControllerState, Measurement, observer_advance, observer_rate,
};
use crate::observer::{Observer, ObserverDiscretization};
use crate::params::Plant;
use crate::reference::RefPoint;

/// The simplified controller (33).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Simplified {
    /// K1, s⁻¹.
    pub k1: f64,
    /// β: the gauge pressure sum P1 + P2, Pa.
    pub beta: f64,
    /// The I&I observer (gain α).
    pub observer: Observer,
    /// The parameters the controller believes.
    pub model: Plant,
}

impl Controller for Simplified {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Simplified
    }

    fn set_points(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> [f64; 2] {
        let p = &self.model;
        let g = p.geometry(m.x);
        let f_tot = self.observer.estimate(p, s.f_hat, m.xdot);
        let e = r.x - m.x;
        let ed = r.v - m.xdot;
        let xdd_star = r.a + 2.0 * self.k1 * ed + self.k1 * self.k1 * e;
        let two_nu = 2.0 * p.nu;
        let w1 = p.kappa1 / (two_nu * g.sigma4);
        let w2 = p.kappa2 / (two_nu * g.sigma3);
        let p1_gauge =
            (w2 * self.beta - p.damping * m.xdot + f_tot - p.mass * xdd_star) / (w1 + w2);
        let p2_gauge = self.beta - p1_gauge;
        [p.p_atm + p1_gauge, p.p_atm + p2_gauge]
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
