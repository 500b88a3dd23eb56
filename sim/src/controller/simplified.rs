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
use crate::controller::observer::{Observer, ObserverDiscretization};
use crate::model::kernel::GeometryConstants;
use crate::model::params::Plant;
use crate::numeric::lanes::Real;
use crate::run::reference::RefPoint;

/// The simplified controller (33).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Simplified {
    k1: f64,
    beta: f64,
    observer: Observer,
    model: Plant,
    geometry: GeometryConstants<f64>,
}

/// One evaluation of the law: the gauge set point of motor 1, Pa, and the model's force, N.
#[derive(Debug, Clone, Copy)]
struct LawOutput<T> {
    p1_gauge: T,
    force: T,
}

impl Simplified {
    /// The law with gain `k1` (s⁻¹), gauge pressure sum `beta` (Pa) and observer gain `alpha`,
    /// believing `model`.
    pub fn new(k1: f64, beta: f64, alpha: f64, model: &Plant) -> Self {
        Self {
            k1,
            beta,
            observer: Observer { alpha },
            model: *model,
            geometry: GeometryConstants::of(model),
        }
    }

    /// The law with its divisions shared: with `d4 = 2ν σ4`, `d3 = 2ν σ3`,
    /// `P1_g = N d4 d3 / (κ1 d3 + κ2 d4)` for the numerator `N` of (33), and
    /// `F_p = (−κ1 (P1 − P_atm) d3 + κ2 (P2 − P_atm) d4) / (d4 d3)`; one run or one per lane.
    #[inline(always)]
    fn law<T: Real>(&self, m: &Measurement<T>, r: &RefPoint, f_hat: T) -> LawOutput<T> {
        let p = &self.model;
        let k = T::splat;
        let (sigma4, sigma3) = self.geometry.splat::<T>().sigmas(m.x);
        let two_nu = k(self.geometry.two_nu);
        let (d4, d3) = (two_nu * sigma4, two_nu * sigma3);
        let f_tot = self.observer.estimate(p, f_hat, m.xdot);
        let e = k(r.x) - m.x;
        let ed = k(r.v) - m.xdot;
        let xdd_star = k(r.a) + k(2.0 * self.k1) * ed + k(self.k1 * self.k1) * e;
        let num = -(k(p.damping) * m.xdot) + f_tot - k(p.mass) * xdd_star;
        let (k1d3, k2d4) = (k(p.kappa1) * d3, k(p.kappa2) * d4);
        let p1_gauge = (k2d4 * k(self.beta) + num * d4 * d3) / (k1d3 + k2d4);
        let force = (-(k1d3 * (m.p1 - k(p.p_atm))) + k2d4 * (m.p2 - k(p.p_atm))) / (d4 * d3);
        LawOutput { p1_gauge, force }
    }

    #[inline(always)]
    fn set_points_of<T: Real>(&self, law: &LawOutput<T>) -> [T; 2] {
        let p_atm = T::splat(self.model.p_atm);
        [
            p_atm + law.p1_gauge,
            p_atm + (T::splat(self.beta) - law.p1_gauge),
        ]
    }

    /// The raw set points (Pa absolute) at measurement `m`, reference `r` and observer state
    /// `f_hat`: one run or one per lane (the digital loop's update).
    #[inline(always)]
    pub(crate) fn raw_set_points<T: Real>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        f_hat: T,
    ) -> [T; 2] {
        self.set_points_of(&self.law(m, r, f_hat))
    }

    /// The observer and the model it believes.
    pub(crate) fn observer(&self) -> (&Observer, &Plant) {
        (&self.observer, &self.model)
    }

    /// Continuous time's evaluation at one stage: the raw set points and `dF̂/dt`.
    #[inline(always)]
    pub(crate) fn stage<T: Real>(&self, m: &Measurement<T>, r: &RefPoint, f_hat: T) -> ([T; 2], T) {
        let law = self.law(m, r, f_hat);
        let rate = self.observer.rate(&self.model, f_hat, m.xdot, law.force);
        (self.set_points_of(&law), rate)
    }
}

impl Controller for Simplified {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Simplified
    }

    fn set_points(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> [f64; 2] {
        self.raw_set_points(m, r, s.f_hat)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_folded_law_matches_the_reference_equations() {
        let mut rng = crate::random::rng::seeded(8);
        let p = Plant::default();
        let c = Simplified::new(180.0, 30_000.0, 40.0, &p);
        for _ in 0..5000 {
            let (m, r, s) = crate::controller::random_inputs(&mut rng, &p);
            // (33) as MODEL.md §4.2 writes it.
            let g = p.geometry(m.x);
            let f_tot = c.observer.estimate(&p, s.f_hat, m.xdot);
            let xdd_star = r.a + 2.0 * c.k1 * (r.v - m.xdot) + c.k1 * c.k1 * (r.x - m.x);
            let (w1, w2) = (
                p.kappa1 / (2.0 * p.nu * g.sigma4),
                p.kappa2 / (2.0 * p.nu * g.sigma3),
            );
            let want = (w2 * c.beta - p.damping * m.xdot + f_tot - p.mass * xdd_star) / (w1 + w2);
            let law = c.law(&m, &r, s.f_hat);
            assert!((law.p1_gauge - want).abs() <= 1e-9 * want.abs().max(1.0));
            let force = p.force(&g, m.p1, m.p2);
            assert!((law.force - force).abs() <= 1e-12 * force.abs().max(1.0));
        }
    }
}
