//! Immersion-and-invariance disturbance observer, article (20)–(22), MODEL.md §3.
//!
//! With `η = M α ẋ` and the estimate `F̂_tot = F̂ + M α ẋ` of `F_d`,
//! ```text
//! dF̂/dt = −α (F̂ + M α ẋ) − α (−c ẋ + F_p(x, P1, P2))
//! ```
//! so that `Δ = F̂_tot − F_d` obeys `Δ̇ = −α Δ − Ḟ_d`. The observer uses the controller's model
//! parameters, never the plant's, and starts at the enable time with `F̂ = 0`.

use crate::model::params::Plant;
use crate::numeric::lanes::{Lanes, Real};

/// How the digital loop advances the observer over one sampling period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObserverDiscretization {
    /// Forward Euler (the rig's firmware, MODEL.md §5).
    #[default]
    Euler,
    /// Exact for inputs held over the period: `F̂⁺ = e^{−αT} F̂ + (1 − e^{−αT}) w/α`.
    Exact,
}

/// The I&I observer with gain α, s⁻¹.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observer {
    /// α, s⁻¹.
    pub alpha: f64,
}

impl Observer {
    /// The estimate `F̂_tot = F̂ + M α ẋ` of the disturbance, N; one run (`f64`) or one per
    /// lane.
    #[inline(always)]
    pub fn estimate<T: Real>(&self, model: &Plant, f_hat: T, xdot: T) -> T {
        f_hat + T::splat(model.mass * self.alpha) * xdot
    }

    /// `dF̂/dt` given the measured velocity and the model's pneumatic force `f_p`; one run or
    /// one per lane.
    #[inline(always)]
    pub fn rate<T: Real>(&self, model: &Plant, f_hat: T, xdot: T, f_p: T) -> T {
        let a = self.alpha;
        let k = T::splat;
        k(-a) * (f_hat + k(model.mass * a) * xdot) - k(a) * (k(-model.damping) * xdot + f_p)
    }

    /// `F̂` one sampling period `dt` later, inputs held, with the chosen discretization; one run
    /// (`f64`) or one per lane (the exact scheme's exponential lane by lane).
    #[inline(always)]
    pub fn advance<T: Lanes<W>, const W: usize>(
        &self,
        model: &Plant,
        f_hat: T,
        xdot: T,
        f_p: T,
        dt: f64,
        scheme: ObserverDiscretization,
    ) -> T {
        let rate = self.rate(model, f_hat, xdot, f_p);
        match scheme {
            ObserverDiscretization::Euler => f_hat + T::splat(dt) * rate,
            ObserverDiscretization::Exact => {
                let (f_hat, rate) = (f_hat.to_array(), rate.to_array());
                T::from_fn(|i| {
                    // dF̂/dt = −α F̂ + w with w held.
                    let w = rate[i] + self.alpha * f_hat[i];
                    let decay = (-self.alpha * dt).exp();
                    decay * f_hat[i] + (1.0 - decay) * w / self.alpha
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_and_euler_agree_for_small_steps() {
        let model = Plant::default();
        let obs = Observer { alpha: 40.0 };
        let (f_hat, v, fp) = (0.1, 0.002, -0.05);
        let dt = 1e-6;
        let e = obs.advance(&model, f_hat, v, fp, dt, ObserverDiscretization::Euler);
        let x = obs.advance(&model, f_hat, v, fp, dt, ObserverDiscretization::Exact);
        assert!((e - x).abs() < 1e-9, "{e} vs {x}");
    }

    #[test]
    fn exact_step_reaches_the_fixed_point_of_a_held_input() {
        let model = Plant::default();
        let obs = Observer { alpha: 10.0 };
        let (v, fp) = (0.0, 0.3);
        // Fixed point: F̂ = −F_p when ẋ = 0, so that F̂_tot = −F_p balances the force.
        let f = obs.advance(&model, 0.0, v, fp, 10.0, ObserverDiscretization::Exact);
        assert!((f + fp).abs() < 1e-12);
    }
}
