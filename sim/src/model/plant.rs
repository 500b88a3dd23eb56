//! The plant of MODEL.md §2: geometry, pneumatic force and the equations of motion.
//!
//! ```text
//! σ4 = √(δL1 / ν),  σ3 = √(δL2 / ν),  δL1 = x_M − x0 − x,  δL2 = x0 + x  (δL ≥ 1e-6 m)
//! V1 = V0 + κ1 σ4,  V2 = V0 + κ2 σ3                                        (8), (9)
//! F_p = −κ1 (P1 − P_atm) / (2ν σ4) + κ2 (P2 − P_atm) / (2ν σ3)              (11), (12)
//! M ẍ = −c ẋ + F_p + F_d                                                   (13)
//! Ṗi = γ (R_s T0 ṁi − Pi V̇i) / Vi,  V̇1 = −κ1 ẋ/(2ν σ4),  V̇2 = +κ2 ẋ/(2ν σ3)   (14)–(16)
//! ```
//! with `ṁi = ρ0 Qi` from [`crate::model::flow`]. Forces use gauge pressure, gas law and orifice
//! absolute pressure (§2 **\[choice\]**). The state is `y = (x, ẋ, P1, P2)`.

use crate::model::flow;
use crate::model::params::Plant;
use crate::numeric::lanes::Real;

/// Floor on the contraction δL inside σ, m (§2.4).
pub const DELTA_L_FLOOR: f64 = 1e-6;
/// Margin between the projected position and the stroke ends, m (§2.4).
pub const STROKE_MARGIN: f64 = 1e-6;

/// Index of the position in a state vector.
pub const X: usize = 0;
/// Index of the velocity in a state vector.
pub const V: usize = 1;
/// Index of the pressure of motor 1 in a state vector.
pub const P1: usize = 2;
/// Index of the pressure of motor 2 in a state vector.
pub const P2: usize = 3;

/// Geometric quantities at one position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// σ4 = √(δL1/ν), motor 1.
    pub sigma4: f64,
    /// σ3 = √(δL2/ν), motor 2.
    pub sigma3: f64,
    /// V1, m³.
    pub v1: f64,
    /// V2, m³.
    pub v2: f64,
}

/// Partial derivatives of `F_p` (article (11)–(12)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcePartials {
    /// ∂F_p/∂x, N/m.
    pub dx: f64,
    /// ∂F_p/∂P1, m².
    pub dp1: f64,
    /// ∂F_p/∂P2, m².
    pub dp2: f64,
}

impl Plant {
    /// Lowest admissible position, m.
    #[inline]
    pub fn x_min(&self) -> f64 {
        -self.x0 + STROKE_MARGIN
    }

    /// Highest admissible position, m.
    #[inline]
    pub fn x_max(&self) -> f64 {
        self.stroke - self.x0 - STROKE_MARGIN
    }

    /// σ4, σ3 at position `x`; one run (`f64`) or one per lane, the same operations
    /// (`Real::max` is `f64::max` against the floor, a number).
    #[inline(always)]
    pub fn sigmas<T: Real>(&self, x: T) -> (T, T) {
        let k = T::splat;
        let dl1 = ((k(self.stroke) - k(self.x0)) - x).max(k(DELTA_L_FLOOR));
        let dl2 = (k(self.x0) + x).max(k(DELTA_L_FLOOR));
        ((dl1 / k(self.nu)).sqrt(), (dl2 / k(self.nu)).sqrt())
    }

    /// σ4, σ3 and the volumes at position `x`.
    #[inline]
    pub fn geometry(&self, x: f64) -> Geometry {
        let (sigma4, sigma3) = self.sigmas(x);
        Geometry {
            sigma4,
            sigma3,
            v1: self.dead_volume + self.kappa1 * sigma4,
            v2: self.dead_volume + self.kappa2 * sigma3,
        }
    }

    /// Pneumatic force F_p (11)–(12) along +x, N, from absolute pressures.
    #[inline]
    pub fn force(&self, g: &Geometry, p1: f64, p2: f64) -> f64 {
        self.force_of_sigmas((g.sigma4, g.sigma3), p1, p2)
    }

    /// [`Self::force`] from σ4, σ3 ([`Self::sigmas`]); one run or one per lane.
    #[inline(always)]
    pub fn force_of_sigmas<T: Real>(&self, (sigma4, sigma3): (T, T), p1: T, p2: T) -> T {
        let k = T::splat;
        let two_nu = k(2.0 * self.nu);
        k(-self.kappa1) * (p1 - k(self.p_atm)) / (two_nu * sigma4)
            + k(self.kappa2) * (p2 - k(self.p_atm)) / (two_nu * sigma3)
    }

    /// ∂F_p/∂x, ∂F_p/∂P1, ∂F_p/∂P2 at `x` (zero x-derivative of a floored σ is ignored).
    #[inline]
    pub fn force_partials(&self, g: &Geometry, p1: f64, p2: f64) -> ForcePartials {
        let two_nu = 2.0 * self.nu;
        let four_nu2 = two_nu * two_nu;
        ForcePartials {
            dx: -self.kappa1 * (p1 - self.p_atm) / (four_nu2 * g.sigma4 * g.sigma4 * g.sigma4)
                - self.kappa2 * (p2 - self.p_atm) / (four_nu2 * g.sigma3 * g.sigma3 * g.sigma3),
            dp1: -self.kappa1 / (two_nu * g.sigma4),
            dp2: self.kappa2 / (two_nu * g.sigma3),
        }
    }

    /// Volume rates (V̇1, V̇2), m³/s, at velocity `xdot` (16).
    #[inline]
    pub fn volume_rates(&self, g: &Geometry, xdot: f64) -> (f64, f64) {
        let two_nu = 2.0 * self.nu;
        (
            -self.kappa1 * xdot / (two_nu * g.sigma4),
            self.kappa2 * xdot / (two_nu * g.sigma3),
        )
    }

    /// γ R_s T0, the factor that turns mass flow into `P V` rate, J/kg.
    #[inline]
    pub fn gas_factor(&self) -> f64 {
        self.gamma * self.gas_constant * self.temperature
    }

    /// Mass flows (ṁ1, ṁ2), kg/s, from the regulator outputs `p_up` into pouches at `p1`, `p2`.
    #[inline]
    pub fn mass_flows(&self, p_up: [f64; 2], p1: f64, p2: f64) -> (f64, f64) {
        let law = self.flow_law();
        (
            self.rho_anr
                * flow::flow_directional(
                    p_up[0],
                    p1,
                    self.conductance1,
                    self.conductance1_out,
                    &law,
                ),
            self.rho_anr
                * flow::flow_directional(
                    p_up[1],
                    p2,
                    self.conductance2,
                    self.conductance2_out,
                    &law,
                ),
        )
    }

    /// Right-hand side of (13)–(16) for state `y = (x, ẋ, P1, P2)`, regulator outputs `p_up`
    /// (absolute Pa) and disturbance `f_d` (N).
    #[inline]
    pub fn rates(&self, y: &[f64; 4], p_up: [f64; 2], f_d: f64) -> [f64; 4] {
        let (x, v, p1, p2) = (y[X], y[V], y[P1], y[P2]);
        let g = self.geometry(x);
        let f_p = self.force(&g, p1, p2);
        let (m1, m2) = self.mass_flows(p_up, p1, p2);
        let (dv1, dv2) = self.volume_rates(&g, v);
        let rt = self.gas_factor();
        [
            v,
            (-self.damping * v + f_p + f_d) / self.mass,
            (rt * m1 - self.gamma * p1 * dv1) / g.v1,
            (rt * m2 - self.gamma * p2 * dv2) / g.v2,
        ]
    }

    /// Right-hand side of (13)–(16) without the supply-line flow: mechanics and adiabatic
    /// compression at fixed gas mass (the second half of the stepper's splitting).
    #[inline]
    pub fn mechanics_rates(&self, y: &[f64; 4], f_d: f64) -> [f64; 4] {
        let (x, v, p1, p2) = (y[X], y[V], y[P1], y[P2]);
        let g = self.geometry(x);
        let f_p = self.force(&g, p1, p2);
        let (dv1, dv2) = self.volume_rates(&g, v);
        [
            v,
            (-self.damping * v + f_p + f_d) / self.mass,
            -self.gamma * p1 * dv1 / g.v1,
            -self.gamma * p2 * dv2 / g.v2,
        ]
    }

    /// Projects the position onto the stroke (§2.4) and zeroes an outward velocity.
    ///
    /// Returns whether the block touched an end.
    #[inline]
    pub fn project_onto_stroke(&self, y: &mut [f64; 4]) -> bool {
        let (lo, hi) = (self.x_min(), self.x_max());
        if y[X] < lo {
            y[X] = lo;
            y[V] = y[V].max(0.0);
            true
        } else if y[X] > hi {
            y[X] = hi;
            y[V] = y[V].min(0.0);
            true
        } else {
            false
        }
    }

    /// Stiffness of the mechanical mode, `k = −∂F_p/∂x − Σ ∂F_p/∂Pi · ∂Ṗi/∂x·(1/ẋ)`, N/m: the
    /// geometric spring plus the two pneumatic springs at fixed gas mass. The integrator uses
    /// `√(k/M)` to keep explicit steps inside their stability region near the stroke ends.
    #[inline]
    pub fn mechanical_stiffness(&self, y: &[f64; 4]) -> f64 {
        let g = self.geometry(y[X]);
        let fp = self.force_partials(&g, y[P1], y[P2]);
        let two_nu = 2.0 * self.nu;
        // ∂Ṗi/∂ẋ = −γ Pi (∂V̇i/∂ẋ) / Vi.
        let dp1_dv = self.gamma * y[P1] * self.kappa1 / (two_nu * g.sigma4 * g.v1);
        let dp2_dv = -self.gamma * y[P2] * self.kappa2 / (two_nu * g.sigma3 * g.v2);
        (-fp.dx).abs() + (fp.dp1 * dp1_dv).abs() + (fp.dp2 * dp2_dv).abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::units::mbar_gauge_to_pa;

    fn pa(mbar: f64) -> f64 {
        mbar_gauge_to_pa(mbar, 101_325.0)
    }

    #[test]
    fn force_is_balanced_at_mid_stroke_with_equal_pressures() {
        let p = Plant::default();
        let g = p.geometry(0.0);
        assert!(p.force(&g, pa(150.0), pa(150.0)).abs() < 1e-15);
        // More pressure in motor 2 pulls toward +x.
        assert!(p.force(&g, pa(150.0), pa(200.0)) > 0.0);
    }

    #[test]
    fn force_partials_match_finite_differences() {
        let p = Plant::default();
        for &(x, p1, p2) in &[
            (0.0, 150.0, 150.0),
            (0.003, 30.0, 350.0),
            (-0.004, 390.0, 40.0),
        ] {
            let (p1, p2) = (pa(p1), pa(p2));
            let fp = p.force_partials(&p.geometry(x), p1, p2);
            let f = |x: f64, p1: f64, p2: f64| p.force(&p.geometry(x), p1, p2);
            let hx = 1e-7;
            let dx = (f(x + hx, p1, p2) - f(x - hx, p1, p2)) / (2.0 * hx);
            let hp = 1.0;
            let dp1 = (f(x, p1 + hp, p2) - f(x, p1 - hp, p2)) / (2.0 * hp);
            let dp2 = (f(x, p1, p2 + hp) - f(x, p1, p2 - hp)) / (2.0 * hp);
            assert!(
                ((fp.dx - dx) / dx).abs() < 1e-6,
                "∂F/∂x {} vs {}",
                fp.dx,
                dx
            );
            assert!(((fp.dp1 - dp1) / dp1).abs() < 1e-8);
            assert!(((fp.dp2 - dp2) / dp2).abs() < 1e-8);
        }
    }

    #[test]
    fn volume_rates_are_the_time_derivative_of_the_volumes() {
        let p = Plant::default();
        let (x, v, h) = (0.001, 0.02, 1e-7);
        let (dv1, dv2) = p.volume_rates(&p.geometry(x), v);
        let ga = p.geometry(x - h * v);
        let gb = p.geometry(x + h * v);
        assert!(((gb.v1 - ga.v1) / (2.0 * h) - dv1).abs() < 1e-9 * dv1.abs());
        assert!(((gb.v2 - ga.v2) / (2.0 * h) - dv2).abs() < 1e-9 * dv2.abs());
    }

    #[test]
    fn at_rest_at_the_calibration_point_nothing_moves() {
        let p = Plant::default();
        let y = [0.0, 0.0, pa(150.0), pa(150.0)];
        let r = p.rates(&y, [pa(150.0), pa(150.0)], 0.0);
        assert!(r.iter().all(|d| d.abs() < 1e-12), "{r:?}");
    }

    #[test]
    fn closed_pouch_obeys_the_adiabatic_law() {
        // With no flow (P_up = P), (14) reduces to d(P V^γ)/dt = 0.
        let p = Plant::default();
        let y = [0.001, 0.03, pa(200.0), pa(120.0)];
        let r = p.rates(&y, [y[P1], y[P2]], 0.0);
        let g = p.geometry(y[X]);
        let (dv1, dv2) = p.volume_rates(&g, y[V]);
        assert!((r[P1] * g.v1 + p.gamma * y[P1] * dv1).abs() < 1e-9 * y[P1] * dv1.abs());
        assert!((r[P2] * g.v2 + p.gamma * y[P2] * dv2).abs() < 1e-9 * y[P2] * dv2.abs());
    }

    #[test]
    fn projection_clamps_and_zeroes_outward_velocity() {
        let p = Plant::default();
        let mut y = [0.01, 0.5, pa(0.0), pa(0.0)];
        assert!(p.project_onto_stroke(&mut y));
        assert_eq!(y[X], p.x_max());
        assert_eq!(y[V], 0.0);
        let mut y = [-0.01, 0.5, pa(0.0), pa(0.0)];
        assert!(p.project_onto_stroke(&mut y));
        assert_eq!(y[V], 0.5, "inward velocity is kept");
        let mut y = [0.0, 0.5, pa(0.0), pa(0.0)];
        assert!(!p.project_onto_stroke(&mut y));
    }
}
