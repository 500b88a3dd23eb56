//! The integrator's step, chosen by the engine (MODEL.md §5: halving the plant step must move a
//! run's RMSE by less than 1 %).
//!
//! What limits the step of the fixed-step ETDRK4 ([`crate::numeric::integrator`]) is the smoothness of
//! the flow law where a pouch sits on its regulator pressure (MODEL.md §2.1). With the article's
//! pure (17) (`laminar_ratio = 1`) the flow is `∝ √(P_up − P)` there, the solution is not
//! smooth and every fixed-step method loses its order: the 1 % halving rule holds at
//! [`PURE_LAW_STEP`] = 1 ms and fails beyond (measured with `examples/accuracy`, see the
//! README's "Numerical notes"; with Krogstad's stages 1.25 ms keeps it on the bundled studies'
//! nominal and noisy runs but not on three `ok` corner cells of `gain_limits`, +4.4 % the
//! worst, which 1 ms keeps). With the default laminar branch (`laminar_ratio = 0.999`) the
//! flow is linear within `(1 − b_lam) P ≈ 1.2 mbar` of the regulator pressure, with time
//! constant `V (1 − b_lam) / (γ R_s T0 ρ0 C k_lam) ≈ 4 ms` at mid-stroke, and the step is
//! [`LAMINAR_STEP`] = 2.5 ms, four per 10 ms control period. The next longer step that divides
//! the period, 10/3 ms, was measured on every digital run of the bundled studies and does not
//! keep the rule: the mean RMSE of `memory_1s`'s `pid` (200 samples of noise and random
//! disturbance) moves by +4.8 % against 5/3 ms, `rig_noise`'s `nested` by +0.5 %; 5 ms moves
//! `rig_noise`'s `nested` by +1.4 % against 2.5 ms. (Those are Cox–Matthews' stages, with which
//! 2.5 ms itself moved `memory_1s`'s `pid` by +2.0 %; with Krogstad's,
//! [`crate::numeric::integrator`], it moves −0.5 % at 2.5 ms and −1.8 % at 10/3 ms: README
//! "Numerical notes".) A narrower laminar
//! region (`0.999 < b_lam < 1`) is steeper and falls back to the pure law's step; a wider one
//! keeps [`LAMINAR_STEP`].
//!
//! The step is a longest step, not the step taken: the stepper cuts every interval (a control
//! period, the 1 ms sampling of a continuous run) into the fewest equal steps no longer than
//! it, `n = ⌈T / h⌉` up to rounding of the times (10 ms in four steps, 20 ms in eight, 5 ms in
//! two, 7 ms in three of 7/3 ms, 1 and 2 ms in one; a longest step of 10/3 ms would cut 10 ms
//! in three, not four, whatever the rounding of `0.01 / (0.01 / 3)`).
//! Explicit stability is not this rule's business: the stepper cuts every step further where
//! the mechanical stiffness asks for it ([`crate::numeric::stepper`]), and the study's `[solver] step`
//! is an upper bound on top.

use crate::model::params::Plant;

/// The step with the article's pure (17), s.
pub const PURE_LAW_STEP: f64 = 1e-3;

/// The longest step with the default laminar branch, s: a quarter of the rig's 10 ms control
/// period.
pub const LAMINAR_STEP: f64 = 2.5e-3;

/// The widest laminar ratio for which [`LAMINAR_STEP`] was measured (the default).
pub const LAMINAR_STEP_RATIO: f64 = 0.999;

/// The step for a run whose plant is `plant` and whose controllers believe `model` (the
/// nested law's inverse (19) sits inside the right-hand side in continuous time): the shorter
/// of the two laws' steps.
pub fn automatic_step(plant: &Plant, model: &Plant) -> f64 {
    let law_step = |p: &Plant| {
        if p.laminar_ratio <= LAMINAR_STEP_RATIO {
            LAMINAR_STEP
        } else {
            PURE_LAW_STEP
        }
    };
    law_step(plant).min(law_step(model))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pure_law_falls_back_to_one_millisecond() {
        let laminar = Plant::default();
        let pure = Plant {
            laminar_ratio: 1.0,
            ..laminar
        };
        assert_eq!(automatic_step(&laminar, &laminar), LAMINAR_STEP);
        assert_eq!(automatic_step(&pure, &laminar), PURE_LAW_STEP);
        assert_eq!(automatic_step(&laminar, &pure), PURE_LAW_STEP);
        let narrow = Plant {
            laminar_ratio: 0.9999,
            ..laminar
        };
        assert_eq!(automatic_step(&narrow, &narrow), PURE_LAW_STEP);
    }
}
