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
use crate::controller::observer::{Observer, ObserverDiscretization};
use crate::model::flow::{FlowLaw, InverseOfRatio};
use crate::model::kernel::{GeometryConstants, Intermediates};
use crate::model::params::Plant;
use crate::run::reference::RefPoint;

/// The nested-sliding-surface controller (25).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nested {
    k1: f64,
    k2: f64,
    observer: Observer,
    model: Plant,
    folded: Folded,
}

/// The model's constants as the law's hot path uses them.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Folded {
    geometry: GeometryConstants<f64>,
    rt: f64,
    inv_mass: f64,
    /// `1/(ρ0 C)` of each line: `[motor][inflow, outflow]`.
    inv_rho_c: [[f64; 2]; 2],
    /// The model's flow law, for (19).
    law: FlowLaw,
}

/// What one evaluation of the law gives: the relative flows `Q/(C P)` wanted into each pouch
/// (through the conductance of their direction) and the model's force `F_p`, N.
#[derive(Debug, Clone, Copy)]
struct LawOutput<T> {
    /// `u = num/den`, kg/s (not needed for the set points: unused, it is not computed).
    mass_flow: T,
    relative_flows: [T; 2],
    force: T,
}

impl Nested {
    /// The law with gains `k1`, `k2` (s⁻¹) and observer gain `alpha`, believing `model`.
    pub fn new(k1: f64, k2: f64, alpha: f64, model: &Plant) -> Self {
        let inv = |c: f64| 1.0 / (model.rho_anr * c);
        Self {
            k1,
            k2,
            observer: Observer { alpha },
            model: *model,
            folded: Folded {
                geometry: GeometryConstants::of(model),
                rt: model.gas_factor(),
                inv_mass: 1.0 / model.mass,
                inv_rho_c: [
                    [inv(model.conductance1), inv(model.conductance1_out)],
                    [inv(model.conductance2), inv(model.conductance2_out)],
                ],
                law: model.flow_law(),
            },
        }
    }

    /// The mass flow `u` into motor 1 (kg/s) that imposes `τ̇ = −K2 τ`.
    pub fn mass_flow(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> f64 {
        self.law(m, r, s.f_hat).mass_flow
    }

    /// The law, its divisions shared: `w4 = 1/(2ν σ4)`, `w3` and `1/V1`, `1/V2` from the
    /// plant kernel's geometry ([`GeometryConstants::at`], one reciprocal), `F_p = −κ1 (P1 − P_atm) w4 + κ2 (P2 − P_atm) w3`,
    /// `∂F_p/∂x = −2ν (κ1 (P1 − P_atm) w4³ + κ2 (P2 − P_atm) w3³)`, `∂F_p/∂P1 = −κ1 w4`,
    /// `∂F_p/∂P2 = κ2 w3`, `V̇1 = −κ1 ẋ w4`, `V̇2 = κ2 ẋ w3`; then `u = num/den` and the relative
    /// flows `u/(ρ0 C1 P1)`, `−u/(ρ0 C2 P2)` from one more reciprocal, `1/(den P1 P2)`.
    /// One run (`T = f64`) or one per lane, the same operations.
    #[inline(always)]
    fn law<T: InverseOfRatio>(&self, m: &Measurement<T>, r: &RefPoint, f_hat: T) -> LawOutput<T> {
        let p = &self.model;
        let f = &self.folded;
        let k = T::splat;
        let Intermediates {
            w4,
            w3,
            inv_vol1,
            inv_vol2,
        } = f.geometry.splat::<T>().at(m.x);
        let (g1, g2) = (m.p1 - k(p.p_atm), m.p2 - k(p.p_atm));
        let (kappa1, kappa2) = (k(p.kappa1), k(p.kappa2));
        let force = -(kappa1 * g1 * w4) + kappa2 * g2 * w3;
        let dfdx =
            -(k(f.geometry.two_nu) * (kappa1 * g1 * w4 * w4 * w4 + kappa2 * g2 * w3 * w3 * w3));
        let (dfdp1, dfdp2) = (-(kappa1 * w4), kappa2 * w3);
        let f_tot = self.observer.estimate(p, f_hat, m.xdot);
        let xdd_hat = (-(k(p.damping) * m.xdot) + force + f_tot) * k(f.inv_mass);
        let (k1, k2) = (self.k1, self.k2);
        let e = k(r.x) - m.x;
        let ed = k(r.v) - m.xdot;
        let edd = k(r.a) - xdd_hat;
        let jerk =
            k(r.j) + k(k1 + 2.0 * k2) * edd + k(2.0 * k1 * k2 + k2 * k2) * ed + k(k1 * k2 * k2) * e;
        let (dv1, dv2) = (-(kappa1 * m.xdot * w4), kappa2 * m.xdot * w3);
        let (a1, a2) = (k(f.rt) * inv_vol1, k(f.rt) * inv_vol2);
        let gamma = k(p.gamma);
        let (b1, b2) = (
            -(gamma * m.p1 * dv1 * inv_vol1),
            -(gamma * m.p2 * dv2 * inv_vol2),
        );
        let num =
            k(p.mass) * jerk + k(p.damping) * xdd_hat - dfdx * m.xdot - dfdp1 * b1 - dfdp2 * b2;
        let den = dfdp1 * a1 - dfdp2 * a2;
        // u/(P1 P2) = num · inv_den; motor 1 fills when u ≥ 0, motor 2 when u ≤ 0.
        let scaled = num * (k(1.0) / (den * m.p1 * m.p2));
        let zero = k(0.0);
        let c = &f.inv_rho_c;
        let into1 = T::select_ge(scaled, zero, k(c[0][0]), k(c[0][1]));
        let into2 = T::select_ge(-scaled, zero, k(c[1][0]), k(c[1][1]));
        LawOutput {
            mass_flow: num / den,
            relative_flows: [scaled * m.p2 * into1, -scaled * m.p1 * into2],
            force,
        }
    }

    /// Set points (Pa absolute) of the relative flows, by (19).
    #[inline(always)]
    fn set_points_of<T: InverseOfRatio>(&self, law: &LawOutput<T>, m: &Measurement<T>) -> [T; 2] {
        let flow_law = &self.folded.law;
        [
            T::inverse_of_ratio(law.relative_flows[0], m.p1, flow_law),
            T::inverse_of_ratio(law.relative_flows[1], m.p2, flow_law),
        ]
    }

    /// The raw set points (Pa absolute) at measurement `m`, reference `r` and observer state
    /// `f_hat`: one run or one per lane (the digital loop's update).
    #[inline(always)]
    pub(crate) fn raw_set_points<T: InverseOfRatio>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        f_hat: T,
    ) -> [T; 2] {
        self.set_points_of(&self.law(m, r, f_hat), m)
    }

    /// The observer and the model it believes.
    pub(crate) fn observer(&self) -> (&Observer, &Plant) {
        (&self.observer, &self.model)
    }

    /// Continuous time's evaluation at one stage: the raw set points and the observer's rate
    /// `dF̂/dt` (MODEL.md §3), from one evaluation of the law.
    #[inline(always)]
    pub(crate) fn stage<T: InverseOfRatio>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        f_hat: T,
    ) -> ([T; 2], T) {
        let law = self.law(m, r, f_hat);
        let rate = self.observer.rate(&self.model, f_hat, m.xdot, law.force);
        (self.set_points_of(&law, m), rate)
    }
}

impl Controller for Nested {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Nested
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
    use crate::model::flow;

    /// The law as MODEL.md §4.1 writes it, through the plant's own functions.
    fn reference_mass_flow(c: &Nested, m: &Measurement, r: &RefPoint, s: &ControllerState) -> f64 {
        let p = &c.model;
        let g = p.geometry(m.x);
        let f_p = p.force(&g, m.p1, m.p2);
        let d = p.force_partials(&g, m.p1, m.p2);
        let f_tot = c.observer.estimate(p, s.f_hat, m.xdot);
        let xdd_hat = (-p.damping * m.xdot + f_p + f_tot) / p.mass;
        let (k1, k2) = (c.k1, c.k2);
        let jerk = r.j
            + (k1 + 2.0 * k2) * (r.a - xdd_hat)
            + (2.0 * k1 * k2 + k2 * k2) * (r.v - m.xdot)
            + k1 * k2 * k2 * (r.x - m.x);
        let (dv1, dv2) = p.volume_rates(&g, m.xdot);
        let rt = p.gas_factor();
        let (b1, b2) = (-p.gamma * m.p1 * dv1 / g.v1, -p.gamma * m.p2 * dv2 / g.v2);
        let num = p.mass * jerk + p.damping * xdd_hat - d.dx * m.xdot - d.dp1 * b1 - d.dp2 * b2;
        num / (d.dp1 * rt / g.v1 - d.dp2 * rt / g.v2)
    }

    #[test]
    fn the_folded_law_matches_the_reference_equations() {
        let mut rng = crate::random::rng::seeded(5);
        let model = crate::model::params::PlantParams {
            conductance1_out: Some(3.1e-11),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let c = Nested::new(320.0, 360.0, 40.0, &model);
        for _ in 0..5000 {
            let (m, r, s) = crate::controller::random_inputs(&mut rng, &model);
            let u = c.mass_flow(&m, &r, &s);
            let want = reference_mass_flow(&c, &m, &r, &s);
            assert!((u - want).abs() <= 1e-10 * want.abs(), "u {u} vs {want}");
            // The set points are (19) of that flow into motor 1 and out of motor 2.
            let sp = c.set_points(&m, &r, &s);
            let q = want / model.rho_anr;
            let b = model.flow_law();
            let expect = [
                flow::inverse_directional(q, m.p1, model.conductance1, model.conductance1_out, &b),
                flow::inverse_directional(-q, m.p2, model.conductance2, model.conductance2_out, &b),
            ];
            for (a, e) in sp.iter().zip(expect) {
                assert!((a - e).abs() <= 1e-9 * e, "set point {a} vs {e}");
            }
        }
    }
}
