//! The plant's right-hand side for the integrator's hot path.
//!
//! The same equations as [`Plant::rates`] (MODEL.md §2, (13)–(17)), rearranged so that each
//! evaluation needs four square roots and one division: with `σ4 = √(δL1/ν)`,
//! `w4 = 1/(2ν σ4)` (and `σ3`, `w3` alike), `F_p = −κ1 (P1 − P_atm) w4 + κ2 (P2 − P_atm) w3`,
//! `V̇1 = −κ1 ẋ w4`, `V̇2 = κ2 ẋ w3`; `w4`, `w3`, `1/V1`, `1/V2` come from the one reciprocal
//! `1/(2ν σ4 V1 · 2ν σ3 V2)`, and the flow law needs none (see `mass_flow`); constants are
//! folded once. A test holds it to [`Plant::rates`] at 1e-12.
//!
//! [`PlantKernel::rates_and_stiffness`] also returns the stiffness of the mechanical mode
//! ([`Plant::mechanical_stiffness`]) from the same intermediate values: with `σ4 = √(ν δL1)/ν`,
//! `−∂F_p/∂x = 2ν (κ1 (P1 − P_atm) w4³ + κ2 (P2 − P_atm) w3³)` and the pneumatic springs are
//! `γ κi² wi² Pi / Vi` (`w4` with motor 1, `w3` with motor 2).

use crate::model::params::Plant;
use crate::model::plant::{DELTA_L_FLOOR, P1, P2, V, X};
use crate::numeric::lanes::{Lanes, Real};

/// Constants of one [`Plant`] (or, with `T = F4`, of one plant per lane) folded for
/// [`PlantKernel::rates`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantKernel<T = f64> {
    geometry: GeometryConstants<T>,
    nu: T,
    p_atm: T,
    damping: T,
    inv_mass: T,
    gamma: T,
    rt: T,
    rho_c1: T,
    rho_c2: T,
    rho_c1_out: T,
    rho_c2_out: T,
    b: T,
    one_minus_2b: T,
    inv_one_minus_b: T,
    b_lam: T,
    laminar_gain: T,
}

impl PlantKernel {
    /// Folds the constants of `p`.
    pub fn new(p: &Plant) -> Self {
        Self {
            geometry: GeometryConstants::of(p),
            nu: p.nu,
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
            one_minus_2b: 1.0 - 2.0 * p.critical_ratio,
            inv_one_minus_b: 1.0 / (1.0 - p.critical_ratio),
            b_lam: p.laminar_ratio,
            laminar_gain: p.flow_law().laminar_gain(),
        }
    }
}

impl<T: Real> PlantKernel<T> {
    /// One kernel per lane (with one lane, that kernel as it is).
    pub(crate) fn of_lanes<const W: usize>(k: &[PlantKernel; W]) -> Self
    where
        T: Lanes<W>,
    {
        let g = |f: fn(&PlantKernel) -> f64| T::from_fn(|i| f(&k[i]));
        Self {
            geometry: GeometryConstants {
                upper: g(|k| k.geometry.upper),
                x0: g(|k| k.geometry.x0),
                inv_nu: g(|k| k.geometry.inv_nu),
                two_nu: g(|k| k.geometry.two_nu),
                v0: g(|k| k.geometry.v0),
                kappa1: g(|k| k.geometry.kappa1),
                kappa2: g(|k| k.geometry.kappa2),
            },
            nu: g(|k| k.nu),
            p_atm: g(|k| k.p_atm),
            damping: g(|k| k.damping),
            inv_mass: g(|k| k.inv_mass),
            gamma: g(|k| k.gamma),
            rt: g(|k| k.rt),
            rho_c1: g(|k| k.rho_c1),
            rho_c2: g(|k| k.rho_c2),
            rho_c1_out: g(|k| k.rho_c1_out),
            rho_c2_out: g(|k| k.rho_c2_out),
            b: g(|k| k.b),
            one_minus_2b: g(|k| k.one_minus_2b),
            inv_one_minus_b: g(|k| k.inv_one_minus_b),
            b_lam: g(|k| k.b_lam),
            laminar_gain: g(|k| k.laminar_gain),
        }
    }
}

impl<T: Real> PlantKernel<T> {
    /// Mass flow ρ0 Q (kg/s) through a line with `rho_c = ρ0 [C_in, C_out]`, ISO 6358 (17)
    /// with its laminar branch (MODEL.md §2.1), without a division: with `hi`, `lo` the higher
    /// and lower of `P_up`, `P` and `r = lo/hi`, subsonic
    /// `hi √(1 − ((r − b)/(1 − b))²) = √((hi − lo)((1 − 2b) hi + lo)) / (1 − b)`, whose first
    /// factor is exact where `r → 1`; laminar (`lo > b_lam hi`) `k_lam (hi − lo)/(1 − b_lam)`.
    #[inline(always)]
    fn mass_flow(&self, p_up: T, p: T, rho_c: [T; 2]) -> T {
        // Filling (`P_up ≥ P`) through C_in; emptying through C_out.
        let hi = T::select_ge(p_up, p, p_up, p);
        let lo = T::select_ge(p_up, p, p, p_up);
        let rho_c = T::select_ge(p_up, p, rho_c[0], -rho_c[1]);
        let product = (hi - lo) * (self.one_minus_2b * hi + lo);
        let subsonic = product.max(T::splat(0.0)).sqrt() * self.inv_one_minus_b;
        let turbulent = T::select_gt(lo, self.b * hi, subsonic, hi);
        let laminar = (hi - lo) * self.laminar_gain;
        rho_c * T::select_gt(lo, self.b_lam * hi, laminar, turbulent)
    }

    /// `(ẋ, ẍ, Ṗ1, Ṗ2)` for state `y`, regulator outputs `p_up` (Pa) and disturbance `f_d` (N).
    #[inline(always)]
    pub fn rates(&self, y: &[T; 4], p_up: [T; 2], f_d: T) -> [T; 4] {
        self.evaluate(y, p_up, f_d).0
    }

    /// [`Self::rates`] and the mechanical stiffness `k` (N/m) at `y`, for the same price but a
    /// few multiplications.
    #[inline(always)]
    pub fn rates_and_stiffness(&self, y: &[T; 4], p_up: [T; 2], f_d: T) -> ([T; 4], T) {
        let (rates, e) = self.evaluate(y, p_up, f_d);
        (rates, self.stiffness_from(y, &e))
    }

    /// The mechanical stiffness `k` (N/m) at `y` alone (the stability rule of steps with an
    /// input inside the right-hand side).
    #[inline(always)]
    pub fn stiffness(&self, y: &[T; 4]) -> T {
        self.stiffness_from(y, &self.geometry(y[X]))
    }

    #[inline(always)]
    fn stiffness_from(&self, y: &[T; 4], e: &Intermediates<T>) -> T {
        let (w4, w3) = (e.w4, e.w3);
        let geometric = T::splat(2.0)
            * self.nu
            * (self.geometry.kappa1 * (y[P1] - self.p_atm) * w4 * w4 * w4
                + self.geometry.kappa2 * (y[P2] - self.p_atm) * w3 * w3 * w3);
        let pneumatic = self.gamma
            * (self.geometry.kappa1 * self.geometry.kappa1 * w4 * w4 * y[P1] * e.inv_vol1
                + self.geometry.kappa2 * self.geometry.kappa2 * w3 * w3 * y[P2] * e.inv_vol2);
        let abs = geometric.max(-geometric);
        abs + pneumatic
    }

    /// The inverse of the mass, 1/kg.
    #[inline(always)]
    pub fn inv_mass(&self) -> T {
        self.inv_mass
    }

    /// `w4`, `w3`, `1/V1`, `1/V2` at `x` ([`GeometryConstants::at`]).
    #[inline(always)]
    fn geometry(&self, x: T) -> Intermediates<T> {
        self.geometry.at(x)
    }

    #[inline(always)]
    fn evaluate(&self, y: &[T; 4], p_up: [T; 2], f_d: T) -> ([T; 4], Intermediates<T>) {
        let (v, p1, p2) = (y[V], y[P1], y[P2]);
        let g = self.geometry(y[X]);
        let (w4, w3, inv_vol1, inv_vol2) = (g.w4, g.w3, g.inv_vol1, g.inv_vol2);
        let f_p = -(self.geometry.kappa1 * (p1 - self.p_atm) * w4)
            + self.geometry.kappa2 * (p2 - self.p_atm) * w3;
        let m1 = self.mass_flow(p_up[0], p1, [self.rho_c1, self.rho_c1_out]);
        let m2 = self.mass_flow(p_up[1], p2, [self.rho_c2, self.rho_c2_out]);
        let dvol1 = -(self.geometry.kappa1 * v * w4);
        let dvol2 = self.geometry.kappa2 * v * w3;
        (
            [
                v,
                (-(self.damping * v) + f_p + f_d) * self.inv_mass,
                (self.rt * m1 - self.gamma * p1 * dvol1) * inv_vol1,
                (self.rt * m2 - self.gamma * p2 * dvol2) * inv_vol2,
            ],
            Intermediates {
                w4,
                w3,
                inv_vol1,
                inv_vol2,
            },
        )
    }
}

/// Values of one evaluation that the stiffness (and the nested law) reuse: `w4 = 1/(2ν σ4)`,
/// `w3 = 1/(2ν σ3)`, `1/V1`, `1/V2`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Intermediates<T> {
    pub(crate) w4: T,
    pub(crate) w3: T,
    pub(crate) inv_vol1: T,
    pub(crate) inv_vol2: T,
}

/// What the geometry at a position needs of one plant (or, with `T = F4`, of one per lane).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GeometryConstants<T> {
    pub(crate) upper: T,
    pub(crate) x0: T,
    pub(crate) inv_nu: T,
    pub(crate) two_nu: T,
    pub(crate) v0: T,
    pub(crate) kappa1: T,
    pub(crate) kappa2: T,
}

impl GeometryConstants<f64> {
    /// Those of `p`.
    pub(crate) fn of(p: &Plant) -> Self {
        Self {
            upper: p.stroke - p.x0,
            x0: p.x0,
            inv_nu: 1.0 / p.nu,
            two_nu: 2.0 * p.nu,
            v0: p.dead_volume,
            kappa1: p.kappa1,
            kappa2: p.kappa2,
        }
    }

    /// The same in every lane.
    #[inline(always)]
    pub(crate) fn splat<T: Real>(&self) -> GeometryConstants<T> {
        GeometryConstants {
            upper: T::splat(self.upper),
            x0: T::splat(self.x0),
            inv_nu: T::splat(self.inv_nu),
            two_nu: T::splat(self.two_nu),
            v0: T::splat(self.v0),
            kappa1: T::splat(self.kappa1),
            kappa2: T::splat(self.kappa2),
        }
    }
}

impl<T: Real> GeometryConstants<T> {
    /// `σ4 = √(δL1/ν)` and `σ3 = √(δL2/ν)` at `x`, the contractions floored (MODEL.md §2, §2.4).
    #[inline(always)]
    pub(crate) fn sigmas(&self, x: T) -> (T, T) {
        let floor = T::splat(DELTA_L_FLOOR);
        let dl1 = (self.upper - x).max(floor);
        let dl2 = (self.x0 + x).max(floor);
        ((dl1 * self.inv_nu).sqrt(), (dl2 * self.inv_nu).sqrt())
    }

    /// `w4`, `w3`, `1/V1`, `1/V2` at `x`: with `σ4 = √(δL1/ν)`, `1/w4 = 2ν σ4`,
    /// `V1 = V0 + κ1 σ4` (and motor 2 alike), the four reciprocals from one division.
    #[inline(always)]
    pub(crate) fn at(&self, x: T) -> Intermediates<T> {
        let (sigma4, sigma3) = self.sigmas(x);
        let (d4, d3) = (self.two_nu * sigma4, self.two_nu * sigma3);
        let (vol1, vol2) = (
            self.v0 + self.kappa1 * sigma4,
            self.v0 + self.kappa2 * sigma3,
        );
        let (motor1, motor2) = (d4 * vol1, d3 * vol2);
        let inv = T::splat(1.0) / (motor1 * motor2);
        let (inv1, inv2) = (inv * motor2, inv * motor1);
        Intermediates {
            w4: inv1 * vol1,
            w3: inv2 * vol2,
            inv_vol1: inv1 * d4,
            inv_vol2: inv2 * d3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn matches_the_reference_equations() {
        let mut rng = crate::random::rng::seeded(3);
        for (nu, laminar_ratio) in [(1.5, 0.999), (3.5, 1.0), (4.2, 0.999), (3.5, 0.99)] {
            // Outflow through a narrower line than inflow, so both directions are checked.
            let plant = crate::model::params::PlantParams {
                nu,
                laminar_ratio,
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
                // Half the set points within 300 Pa of the pouch: the laminar branch.
                let near = |rng: &mut crate::random::rng::SeededRng, p: f64| {
                    if rng.random_range(0.0..1.0) < 0.5 {
                        p + rng.random_range(-300.0..300.0)
                    } else {
                        plant.p_atm + rng.random_range(0.0..100_000.0)
                    }
                };
                let p_up = [near(&mut rng, y[2]), near(&mut rng, y[3])];
                let f_d = rng.random_range(-1.0..1.0);
                let (a, stiffness) = k.rates_and_stiffness(&y, p_up, f_d);
                let b = plant.rates(&y, p_up, f_d);
                let reference = plant.mechanical_stiffness(&y);
                assert!(
                    (stiffness - reference).abs() <= 1e-12 * reference,
                    "stiffness {stiffness} vs {reference}"
                );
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
