//! The step plan (MODEL.md §5): an interval cut into equal chunks no longer than the
//! configured step, and each chunk into equal steps with `h ≤ 2/ρ`, `ρ = √(k/M)` (+ `c/M` when
//! that mode is left explicit, + `1/τ` with a regulator lag); lanes that need different counts
//! for a chunk are grouped by count. Steps shorter than [`MIN_SUBSTEP`] are refused
//! ([`StepFailure::Stiff`]).

use super::{Lockstep, MIN_SUBSTEP, STATE_LEN, StepFailure, Stepper, gather};
use crate::numeric::lanes::{Lanes, lane_bits};

/// The lanes that agree on a step count, one group per count in lane order: `(count,
/// members)` in the first `len` slots.
#[inline(always)]
pub(super) fn groups<const W: usize>(
    counts: &[Option<usize>; W],
) -> ([(usize, [bool; W]); W], usize) {
    let mut out = [(0, [false; W]); W];
    let mut len = 0;
    let mut done = [false; W];
    for i in 0..W {
        let Some(n) = counts[i].filter(|_| !done[i]) else {
            continue;
        };
        let mut members = [false; W];
        for l in i..W {
            if !done[l] && counts[l] == Some(n) {
                members[l] = true;
                done[l] = true;
            }
        }
        out[len] = (n, members);
        len += 1;
    }
    (out, len)
}

impl<T: Lanes<W>, const W: usize> Lockstep<'_, T, W> {
    /// Chunks of at most the longest step that cut `[t0, t1]` into equal parts: their number
    /// and length.
    #[inline]
    pub(crate) fn chunks(&self, t0: f64, t1: f64) -> (usize, f64) {
        let span = t1 - t0;
        // `t1 − t0` of a nominal `max_step` interval is off by rounding of the times: up to
        // ~4e-15 s at t ≈ 20 s, 3.5e-12 relative to 1 ms. A tolerance of 1e-12 turned a quarter
        // of such intervals into two chunks (28 000 steps where 22 000 were due, measured).
        let chunks = (span / self.max_step * (1.0 - 1e-9)).ceil().max(1.0) as usize;
        (chunks, span / chunks as f64)
    }

    /// Refuses `n` sub-steps of a chunk of length `chunk` that starts at `t` when they would be
    /// shorter than [`MIN_SUBSTEP`].
    #[inline]
    pub(crate) fn check_substeps(chunk: f64, n: usize, t: f64) -> Result<(), StepFailure> {
        if n > 1 && chunk / (n as f64) < MIN_SUBSTEP {
            return Err(StepFailure::Stiff { t });
        }
        Ok(())
    }

    /// The stability bound `ρ` (1/s) of each lane for steps with an input inside the
    /// right-hand side: `√(k/M)`, plus `c/M` unless `exact_damping`, plus `1/τ` with a lag.
    #[inline(always)]
    pub(super) fn stability_rho(&self, ys: &[&mut [f64; STATE_LEN]; W], exact_damping: bool) -> T {
        let y: [T; 4] = gather(ys);
        let kernel = &self.kernels[0];
        let mut rho = (kernel.stiffness(&y) * kernel.inv_mass()).sqrt();
        if !exact_damping {
            rho = rho + -T::from_fn(|i| self.damping_rates[0][i]);
        }
        if self.regulator_tau > 0.0 {
            rho = rho + T::splat(1.0 / self.regulator_tau);
        }
        rho
    }

    /// The groups of active lanes that take a chunk of length `chunk` in the same number of
    /// steps, from each lane's stability bound `rho` (1/s): `(count, members)` in the first
    /// `len` slots. Almost always every lane takes the floor's count ([`Self::uniform_count`]):
    /// one group, at once.
    #[inline(always)]
    pub(super) fn plan(
        &self,
        active: &mut [bool; W],
        failures: &mut [Option<StepFailure>; W],
        chunk: f64,
        start: f64,
        rho: T,
    ) -> ([(usize, [bool; W]); W], usize) {
        if let Some(n) = self.uniform_count(active, chunk, start, rho) {
            let mut out = [(0, [false; W]); W];
            out[0] = (n, *active);
            return (out, 1);
        }
        let counts = self.counts(active, failures, chunk, start, &rho.to_array());
        groups(&counts)
    }

    /// The floor's count of steps when every active lane is within one step of the stability
    /// rule (`chunk ρ / 2 ≤ 1`, as [`substeps`] decides, for all lanes in one vector
    /// operation) and the floor's steps are not too short; `None` otherwise.
    #[inline(always)]
    pub(super) fn uniform_count(
        &self,
        active: &[bool; W],
        chunk: f64,
        start: f64,
        rho: T,
    ) -> Option<usize> {
        let x = T::splat(chunk) * rho / T::splat(2.0);
        let n = self.min_substeps;
        let beyond = T::gt_bits(x, T::splat(1.0)) & lane_bits(active);
        (beyond == 0 && Self::check_substeps(chunk, n, start).is_ok()).then_some(n)
    }

    /// Each active lane's step count for a chunk of length `chunk` from the stability bounds
    /// `rho`; a lane whose count is too stiff to follow fails ([`StepFailure::Stiff`]) and
    /// leaves the lanes.
    #[inline(always)]
    pub(super) fn counts(
        &self,
        active: &mut [bool; W],
        failures: &mut [Option<StepFailure>; W],
        chunk: f64,
        start: f64,
        rho: &[f64; W],
    ) -> [Option<usize>; W] {
        let mut counts = [None; W];
        for i in 0..W {
            if !active[i] {
                continue;
            }
            let n = self.substeps_for(chunk, rho[i]);
            if let Err(f) = Self::check_substeps(chunk, n, start) {
                failures[i] = Some(f);
                active[i] = false;
            } else {
                counts[i] = Some(n);
            }
        }
        counts
    }

    /// Steps over `span` for the stability bound `ρ` (1/s), at least the floor.
    #[inline]
    pub(super) fn substeps_for(&self, span: f64, rho: f64) -> usize {
        substeps(span, rho).max(self.min_substeps)
    }
}

impl Stepper<'_> {
    /// Equal steps over `span` for an explicit step bound `h ≤ 2/ρ` ([`substeps`]).
    #[inline]
    pub fn substeps(span: f64, rho: f64) -> usize {
        substeps(span, rho)
    }
}

/// Equal steps over `span` for an explicit step bound `h ≤ 2/ρ`.
#[inline]
pub fn substeps(span: f64, rho: f64) -> usize {
    let x = span * rho / 2.0;
    // The usual case without a call to `ceil` (a library call on baseline x86-64).
    if x <= 1.0 || x.is_nan() {
        return 1;
    }
    let n = x.ceil();
    if n.is_finite() { n as usize } else { 1 }
}
