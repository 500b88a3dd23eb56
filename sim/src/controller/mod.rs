//! The three controllers of MODEL.md §4 behind one interface, [`Controller`].
//!
//! Every controller sees the same [`Measurement`] and [`RefPoint`], uses the **model**
//! parameters it was built with (nominal or identified) while the plant runs on the true ones,
//! and returns regulator set points (absolute Pa) that the loop then clamps to
//! `[P_min, P_max]` (§2.3). Internal states — the observer's `F̂`, the PID integral — live in a
//! [`ControllerState`] that the loop integrates (continuous time) or advances once per sample
//! (digital time), so one implementation serves both (§5).

mod nested;
pub mod observer;
mod pid;
mod simplified;
mod spec;

pub use nested::Nested;
pub use pid::Pid;
pub use simplified::Simplified;
pub use spec::{
    AnyController, ControllerKind, ControllerSpec, NestedGains, PidGains, SimplifiedGains,
};

use crate::controller::observer::ObserverDiscretization;
use crate::numeric::lanes::Lanes;
use crate::run::reference::RefPoint;

/// What the controller reads: position, velocity (true in continuous time, estimated in
/// digital time) and absolute pouch pressures, SI.
/// One run's (`f64`) or, inside the crate's batches, one per lane.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement<T = f64> {
    /// x, m.
    pub x: T,
    /// ẋ, m/s.
    pub xdot: T,
    /// P1, Pa absolute.
    pub p1: T,
    /// P2, Pa absolute.
    pub p2: T,
}

/// Internal states of a controller.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerState {
    /// The observer's `F̂`, N (nested, simplified).
    pub f_hat: f64,
    /// The PID's error integral, mm s.
    pub integral: f64,
}

/// `dF̂/dt` of an observer-based law at measurement `m` (model force from the measured
/// pressures), as a controller-state rate.
pub fn observer_rate(
    observer: &crate::controller::observer::Observer,
    model: &crate::model::params::Plant,
    m: &Measurement,
    s: &ControllerState,
) -> ControllerState {
    let f_p = model.force(&model.geometry(m.x), m.p1, m.p2);
    ControllerState {
        f_hat: observer.rate(model, s.f_hat, m.xdot, f_p),
        integral: 0.0,
    }
}

/// The observer state one sampling period later, as a controller state.
pub fn observer_advance(
    observer: &crate::controller::observer::Observer,
    model: &crate::model::params::Plant,
    m: &Measurement,
    s: &ControllerState,
    dt: f64,
    scheme: ObserverDiscretization,
) -> ControllerState {
    ControllerState {
        f_hat: observer_step(observer, model, m, s.f_hat, dt, scheme),
        integral: 0.0,
    }
}

/// `F̂` one sampling period later (the digital loop), from the model's force at the measured
/// position and pressures; one run (`f64`) or one per lane, the same operations.
#[inline(always)]
pub(crate) fn observer_step<T: Lanes<W>, const W: usize>(
    observer: &crate::controller::observer::Observer,
    model: &crate::model::params::Plant,
    m: &Measurement<T>,
    f_hat: T,
    dt: f64,
    scheme: ObserverDiscretization,
) -> T {
    let f_p = model.force_of_sigmas(model.sigmas(m.x), m.p1, m.p2);
    observer.advance(model, f_hat, m.xdot, f_p, dt, scheme)
}

/// A tracking controller of the pouch pair.
pub trait Controller {
    /// Which of the §4 laws this is.
    fn kind(&self) -> ControllerKind;

    /// Regulator set points (absolute Pa) before clamping.
    fn set_points(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> [f64; 2];

    /// Time derivative of the internal states; `clamped` says whether a set point is at a limit.
    fn state_rate(
        &self,
        m: &Measurement,
        r: &RefPoint,
        s: &ControllerState,
        clamped: bool,
    ) -> ControllerState;

    /// The internal states one sampling period `dt` later (digital time). The default is a
    /// forward-Euler step of [`Controller::state_rate`].
    fn advance(
        &self,
        m: &Measurement,
        r: &RefPoint,
        s: &ControllerState,
        clamped: bool,
        dt: f64,
        _scheme: ObserverDiscretization,
    ) -> ControllerState {
        let rate = self.state_rate(m, r, s, clamped);
        ControllerState {
            f_hat: s.f_hat + dt * rate.f_hat,
            integral: s.integral + dt * rate.integral,
        }
    }

    /// The controller's estimate `F̂_tot` of the disturbance, N, if it has an observer.
    fn disturbance_estimate(&self, m: &Measurement, s: &ControllerState) -> Option<f64>;

    /// Whether the law cancels the viscous damping `−c ẋ` in closed loop (nested and
    /// simplified do, PID does not). The integrator then leaves the `−c/M` mode to the explicit
    /// stages instead of treating it exactly.
    fn cancels_damping(&self) -> bool;
}

/// Random measurements, references and observer states around the operating range of `p`,
/// for the laws' tests against their reference equations.
#[cfg(test)]
pub(crate) fn random_inputs(
    rng: &mut impl rand::Rng,
    p: &crate::model::params::Plant,
) -> (Measurement, RefPoint, ControllerState) {
    use rand::RngExt;
    let m = Measurement {
        x: rng.random_range(p.x_min()..p.x_max()),
        xdot: rng.random_range(-0.05..0.05),
        p1: p.p_atm + rng.random_range(3e3..4e4),
        p2: p.p_atm + rng.random_range(3e3..4e4),
    };
    let r = RefPoint {
        x: rng.random_range(-1e-3..1e-3),
        v: rng.random_range(-1e-3..1e-3),
        a: rng.random_range(-1e-3..1e-3),
        j: rng.random_range(-1e-3..1e-3),
    };
    let s = ControllerState {
        f_hat: rng.random_range(-0.5..0.5),
        integral: 0.0,
    };
    (m, r, s)
}
