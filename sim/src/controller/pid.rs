//! PID baseline, MODEL.md §4.3; id `pid`.
//!
//! Error in mm, output `u` in bar: `u = Kp e + Ki ∫e + Kd ė`, `P2_g = P_mid + u`,
//! `P1_g = P_mid − u` (P_mid = 150 mbar by default); the integral stops growing while a set
//! point is clamped (anti-windup).

use super::{Controller, ControllerKind, ControllerState, Measurement};
use crate::controller::observer::ObserverDiscretization;
use crate::model::units::{M_PER_MM, PA_PER_MBAR};
use crate::numeric::lanes::Real;
use crate::run::closed_loop::Actuation;
use crate::run::reference::RefPoint;

/// Pascal per bar.
const PA_PER_BAR: f64 = 1000.0 * PA_PER_MBAR;

/// The PID controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    /// Kp, bar/mm.
    pub kp: f64,
    /// Ki, bar/(mm s).
    pub ki: f64,
    /// Kd, bar s/mm.
    pub kd: f64,
    /// P_mid, absolute Pa.
    pub p_mid: f64,
}

impl Pid {
    /// The error in mm, `(x_d − x) / (1 mm)`; one run or one per lane.
    #[inline(always)]
    fn error_mm<T: Real>(x: T, r: f64) -> T {
        (T::splat(r) - x) / T::splat(M_PER_MM)
    }

    /// The raw set points `P_mid ∓ u` and the error in mm.
    #[inline(always)]
    fn law<T: Real>(&self, m: &Measurement<T>, r: &RefPoint, integral: T) -> ([T; 2], T) {
        let k = T::splat;
        let e = Self::error_mm(m.x, r.x);
        let ed = Self::error_mm(m.xdot, r.v);
        let u = (k(self.kp) * e + k(self.ki) * integral + k(self.kd) * ed) * k(PA_PER_BAR);
        ([k(self.p_mid) - u, k(self.p_mid) + u], e)
    }

    /// The raw set points `P_mid ∓ u` at measurement `m`, reference `r` and integral
    /// `integral`: one run or one per lane (the digital loop's update).
    #[inline(always)]
    pub(crate) fn raw_set_points<T: Real>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        integral: T,
    ) -> [T; 2] {
        self.law(m, r, integral).0
    }

    /// The states `(F̂, ∫e)` one sampling period `dt` later, by forward Euler: the integral
    /// holds where `flag` (1 where a set point is at a limit, else 0) is set. One run or one
    /// per lane.
    #[inline(always)]
    pub(crate) fn step<T: Real>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        z: [T; 2],
        flag: T,
        dt: f64,
    ) -> [T; 2] {
        let (zero, dt) = (T::splat(0.0), T::splat(dt));
        let rate = T::select_gt(flag, T::splat(0.5), zero, Self::error_mm(m.x, r.x));
        [z[0] + dt * zero, z[1] + dt * rate]
    }

    /// Continuous time's evaluation at one stage: the set points clamped by `act`, the clamp's
    /// flag (1 where a set point is at a limit, else 0) and `d∫e/dt`, which is 0 where the flag
    /// is set. One run or one per lane.
    #[inline(always)]
    pub(crate) fn stage<T: Real>(
        &self,
        m: &Measurement<T>,
        r: &RefPoint,
        integral: T,
        act: &Actuation,
    ) -> ([T; 2], T, T) {
        let (raw, e) = self.law(m, r, integral);
        let (sp, flag) = act.clamp_ideal(raw);
        (
            sp,
            flag,
            T::select_gt(flag, T::splat(0.5), T::splat(0.0), e),
        )
    }
}

impl Controller for Pid {
    fn kind(&self) -> ControllerKind {
        ControllerKind::Pid
    }

    fn set_points(&self, m: &Measurement, r: &RefPoint, s: &ControllerState) -> [f64; 2] {
        self.raw_set_points(m, r, s.integral)
    }

    fn state_rate(
        &self,
        m: &Measurement,
        r: &RefPoint,
        _s: &ControllerState,
        clamped: bool,
    ) -> ControllerState {
        let integral = if clamped {
            0.0
        } else {
            Self::error_mm(m.x, r.x)
        };
        ControllerState {
            f_hat: 0.0,
            integral,
        }
    }

    fn advance(
        &self,
        m: &Measurement,
        r: &RefPoint,
        s: &ControllerState,
        clamped: bool,
        dt: f64,
        _scheme: ObserverDiscretization,
    ) -> ControllerState {
        let flag = if clamped { 1.0 } else { 0.0 };
        let [f_hat, integral] = self.step(m, r, [s.f_hat, s.integral], flag, dt);
        ControllerState { f_hat, integral }
    }

    fn disturbance_estimate(&self, _m: &Measurement, _s: &ControllerState) -> Option<f64> {
        None
    }

    fn cancels_damping(&self) -> bool {
        false
    }
}
