//! The plant's right-hand side for the integrator's hot path.
//!
//! The same equations as [`Plant::rates`] (MODEL.md §2, (13)–(17)), rearranged so that each
//! evaluation needs four square roots and six divisions: with `w4 = 1/(2ν σ4) = ½/√(ν δL1)`
//! (and `w3` alike), `σ4 = 2 δL1 w4`, `F_p = −κ1 (P1 − P_atm) w4 + κ2 (P2 − P_atm) w3`,
//! `V̇1 = −κ1 ẋ w4`, `V̇2 = κ2 ẋ w3`; constants are folded once. A test holds it to
//! [`Plant::rates`] at 1e-12.

use crate::params::Plant;
use crate::plant::{DELTA_L_FLOOR, P1, P2, V, X};

/// Constants of one [`Plant`] folded for [`PlantKernel::rates`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantKernel {
    upper: f64,
    x0: f64,
    nu: f64,
    kappa1: f64,
    kappa2: f64,
    v0: f64,
    p_atm: f64,
    damping: f64,
    inv_mass: f64,
    gamma: f64,
    rt: f64,
    rho_c1: f64,
    rho_c2: f64,
    rho_c1_out: f64,
    rho_c2_out: f64,
    b: f64,
    inv_one_minus_b: f64,
}

impl PlantKernel {
    /// Folds the constants of `p`.
    pub fn new(p: &Plant) -> Self {
        Self {
            upper: p.stroke - p.x0,
            x0: p.x0,
            nu: p.nu,
            kappa1: p.kappa1,
            kappa2: p.kappa2,
            v0: p.dead_volume,
            p_atm: p.p_atm,
            damping: p.damping,
            inv_mass: 1.0 / p.mass,
            gamma: p.gamma,
            rt: p.gas_factor(),
            rho_c1: p.rho_anr * p.conductance1,
            rho_c2: p.rho_anr * p.conductance2,
            rho_c1_out: p.rho_anr * p.conductance1_out,
            rho_c2_out: p.rho_anr * p.conductance2_out,
            b: p.critical_ratio,
            inv_one_minus_b: 1.0 / (1.0 - p.critical_ratio),
        }
    }

    /// Mass flow ρ0 Q (kg/s) through a line with `rho_c = ρ0 [C_in, C_out]`, ISO 6358 (17).
    #[inline(always)]
    fn mass_flow(&self, p_up: f64, p: f64, rho_c: [f64; 2]) -> f64 {
        let (hi, lo, sign, rho_c) = if p_up >= p {
            (p_up, p, 1.0, rho_c[0])
        } else {
            (p, p_up, -1.0, rho_c[1])
        };
        let r = lo / hi;
        let factor = if r > self.b {
            let s = (r - self.b) * self.inv_one_minus_b;
            (1.0 - s * s).max(0.0).sqrt()
        } else {
            1.0
        };
        sign * rho_c * hi * factor
    }

    /// `(ẋ, ẍ, Ṗ1, Ṗ2)` for state `y`, regulator outputs `p_up` (Pa) and disturbance `f_d` (N).
    #[inline(always)]
    pub fn rates(&self, y: &[f64; 4], p_up: [f64; 2], f_d: f64) -> [f64; 4] {
        let (x, v, p1, p2) = (y[X], y[V], y[P1], y[P2]);
        let dl1 = (self.upper - x).max(DELTA_L_FLOOR);
        let dl2 = (self.x0 + x).max(DELTA_L_FLOOR);
        let w4 = 0.5 / (self.nu * dl1).sqrt();
        let w3 = 0.5 / (self.nu * dl2).sqrt();
        let vol1 = self.v0 + self.kappa1 * 2.0 * dl1 * w4;
        let vol2 = self.v0 + self.kappa2 * 2.0 * dl2 * w3;
        let f_p = -self.kappa1 * (p1 - self.p_atm) * w4 + self.kappa2 * (p2 - self.p_atm) * w3;
        let m1 = self.mass_flow(p_up[0], p1, [self.rho_c1, self.rho_c1_out]);
        let m2 = self.mass_flow(p_up[1], p2, [self.rho_c2, self.rho_c2_out]);
        let dvol1 = -self.kappa1 * v * w4;
        let dvol2 = self.kappa2 * v * w3;
        [
            v,
            (-self.damping * v + f_p + f_d) * self.inv_mass,
            (self.rt * m1 - self.gamma * p1 * dvol1) / vol1,
            (self.rt * m2 - self.gamma * p2 * dvol2) / vol2,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    #[test]
    fn matches_the_reference_equations() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for nu in [1.5, 3.5, 4.2] {
            // Outflow through a narrower line than inflow, so both directions are checked.
            let plant = crate::params::PlantParams {
                nu,
                conductance1_out: Some(3.1e-11),
                conductance2_out: Some(2.2e-11),
                ..Default::default()
            }
            .resolve()
            .unwrap();
            let k = PlantKernel::new(&plant);
            for _ in 0..2000 {
                let y = [
                    rng.random_range(plant.x_min()..plant.x_max()),
                    rng.random_range(-0.05..0.05),
                    plant.p_atm + rng.random_range(0.0..50_000.0),
                    plant.p_atm + rng.random_range(0.0..50_000.0),
                ];
                let p_up = [
                    plant.p_atm + rng.random_range(0.0..100_000.0),
                    plant.p_atm + rng.random_range(0.0..100_000.0),
                ];
                let f_d = rng.random_range(-1.0..1.0);
                let a = k.rates(&y, p_up, f_d);
                let b = plant.rates(&y, p_up, f_d);
                // ẍ is a small difference of forces of a few N: compare at that scale.
                let force_scale = (plant.damping * y[1].abs() + f_d.abs() + 10.0) / plant.mass;
                // Ṗ is a difference of flow and compression: compare at the scale of the terms.
                let g = plant.geometry(y[0]);
                let (m1, m2) = plant.mass_flows(p_up, y[2], y[3]);
                let (dv1, dv2) = plant.volume_rates(&g, y[1]);
                let rt = plant.gas_factor();
                let s1 = (rt * m1.abs() + plant.gamma * y[2] * dv1.abs()) / g.v1;
                let s2 = (rt * m2.abs() + plant.gamma * y[3] * dv2.abs()) / g.v2;
                let scales = [b[0].abs(), force_scale, s1, s2];
                for ((u, w), s) in a.iter().zip(b).zip(scales) {
                    assert!((u - w).abs() <= 1e-12 * s.max(1e-9), "{a:?} vs {b:?}");
                }
            }
        }
    }
}
