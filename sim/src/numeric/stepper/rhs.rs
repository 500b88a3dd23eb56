//! The right-hand sides the [`super::Lockstep`] integrates (MODEL.md §2.4, (13)–(17)): the
//! whole closed-loop state with an input inside (a controller, or set points through regulator
//! lags `Ṙi = (Si − Ri)/τ`), and the plant alone under held set points.

use super::{LaneDisturbance, R1, R2, STATE_LEN};
use crate::model::kernel::PlantKernel;
use crate::model::plant::{P1, P2, V, X};
use crate::numeric::integrator::{Exponential, Rhs, rk4_step_from};
use crate::numeric::lanes::{Lanes, Real};

/// The set points and the controller states' rates inside the right-hand side, at one stage.
pub(crate) trait Input<T> {
    /// `(set points (Pa abs), clamp flag (1 where a clamp acted, else 0), (dF̂/dt, dI/dt))` at
    /// stage time `tt` and state `s`, of a step whose middle is `side` (for inputs with jumps).
    fn stage(&mut self, tt: f64, side: f64, s: &[T; STATE_LEN]) -> ([T; 2], T, [T; 2]);
}

/// Set points held over an interval (with a regulator lag, the lag's input).
pub(crate) struct Held<T>(pub(crate) [T; 2]);

impl<T: Real> Input<T> for Held<T> {
    #[inline(always)]
    fn stage(&mut self, _: f64, _: f64, _: &[T; STATE_LEN]) -> ([T; 2], T, [T; 2]) {
        let zero = T::splat(0.0);
        (self.0, zero, [zero; 2])
    }
}

/// The whole state's rates with an input inside the right-hand side (a controller, or set
/// points through regulator lags); `side` is the middle of the step, for inputs with jumps.
pub(super) struct FullRhs<'s, 'a, T, I, const W: usize> {
    pub(super) kernel: &'s PlantKernel<T>,
    pub(super) tau: f64,
    pub(super) side: f64,
    pub(super) input: &'s mut I,
    pub(super) disturbance: &'s mut LaneDisturbance<'a, T, W>,
}

impl<T: Lanes<W>, I: Input<T>, const W: usize> FullRhs<'_, '_, T, I, W> {
    /// The input's set points and clamp flag at `(tt, s)`, and the rates there.
    #[inline(always)]
    pub(super) fn evaluate(&mut self, tt: f64, s: &[T; STATE_LEN]) -> ([T; 2], T, [T; STATE_LEN]) {
        let (sp, flag, dz) = self.input.stage(tt, self.side, s);
        let lag = self.tau > 0.0;
        let p_up = if lag { [s[R1], s[R2]] } else { sp };
        let d = self
            .kernel
            .rates(&[s[X], s[V], s[P1], s[P2]], p_up, self.disturbance.at(tt));
        let zero = T::splat(0.0);
        let (dr1, dr2) = if lag {
            let tau = T::splat(self.tau);
            ((sp[0] - s[R1]) / tau, (sp[1] - s[R2]) / tau)
        } else {
            (zero, zero)
        };
        (sp, flag, [d[0], d[1], d[2], d[3], dr1, dr2, dz[0], dz[1]])
    }
}

impl<T: Lanes<W>, I: Input<T>, const W: usize> Rhs<T, STATE_LEN> for FullRhs<'_, '_, T, I, W> {
    #[inline(always)]
    fn rates(&mut self, tt: f64, s: &[T; STATE_LEN]) -> [T; STATE_LEN] {
        self.evaluate(tt, s).2
    }
}

/// One ETDRK4 step of the plant alone under held set points `sp` from `(t, y)`, of length
/// `coef.h`, with `F_d` at the step's start, middle and end in `fd` and `first` = the rates at
/// `(t, y)`: of one plant (`T = f64`) or one per lane (`T = F4`), the same operations.
#[inline(always)]
pub(crate) fn held_plant_step<T: Real>(
    kernel: &PlantKernel<T>,
    y: &[T; 4],
    sp: [T; 2],
    fd: [T; 3],
    t: f64,
    first: [T; 4],
    coef: &Exponential<T>,
) -> [T; 4] {
    let mut rhs = HeldRhs {
        kernel,
        sp,
        fd,
        t,
        t_half: t + 0.5 * coef.h,
    };
    rk4_step_from::<T, 4, V>(&mut rhs, t, y, first, coef)
}

/// The plant's rates under held set points over one step from `t`, with `F_d` at the step's
/// start, middle and end.
struct HeldRhs<'a, T> {
    kernel: &'a PlantKernel<T>,
    sp: [T; 2],
    fd: [T; 3],
    t: f64,
    t_half: f64,
}

impl<T: Real> Rhs<T, 4> for HeldRhs<'_, T> {
    #[inline(always)]
    fn rates(&mut self, tt: f64, s: &[T; 4]) -> [T; 4] {
        let d = if tt == self.t {
            self.fd[0]
        } else if tt == self.t_half {
            self.fd[1]
        } else {
            self.fd[2]
        };
        self.kernel.rates(s, self.sp, d)
    }
}
