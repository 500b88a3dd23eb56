//! Open-loop runs: the plant under a schedule of regulator set points (step tests, the
//! recordings that identification fits; MODEL.md §9's open-loop anchor).
//!
//! Each command holds from its time until the next one; the plant is integrated with the same
//! stepper as the closed loop (Lawson RK4, stability sub-steps, stroke-end projection) and
//! sampled at the requested times.

use crate::disturbance::Disturbance;
use crate::params::Plant;
use crate::plant::{P1, P2, V, X};
use crate::stepper::{Drive, R1, R2, STATE_LEN, StepFailure, Stepper};

/// The plant state `(x, ẋ, P1, P2)` at each sample time (all `≥ t0`), starting from `initial`
/// at `t0`; or the time at which the state stopped being finite.
pub fn simulate_open_loop(
    plant: &Plant,
    t0: f64,
    initial: [f64; 4],
    schedule: &[(f64, [f64; 2])],
    sample_times: &[f64],
    disturbance: &Disturbance,
    max_step: f64,
) -> Result<Vec<[f64; 4]>, f64> {
    let mut stepper = Stepper::new(plant, 0.0, max_step, 0.0);
    let mut y = [0.0; STATE_LEN];
    y[..4].copy_from_slice(&initial);
    (y[R1], y[R2]) = (initial[P1], initial[P2]);
    let f_d = |t: f64| disturbance.at(t);
    let mut out = Vec::with_capacity(sample_times.len());
    let mut t = t0;
    let mut next_cmd = 0;
    let mut held = schedule
        .first()
        .map(|c| c.1)
        .unwrap_or([initial[P1], initial[P2]]);
    for &ts in sample_times {
        // Advance to ts, switching commands at their times.
        loop {
            while next_cmd < schedule.len() && schedule[next_cmd].0 <= t + 1e-12 {
                held = schedule[next_cmd].1;
                next_cmd += 1;
            }
            let stop = match schedule.get(next_cmd) {
                Some(&(tc, _)) if tc < ts - 1e-12 => tc,
                _ => ts,
            };
            let mut drive = Drive::held(held);
            stepper
                .advance(&mut y, t, stop, &mut drive, false, &f_d)
                .map_err(|f| match f {
                    StepFailure::NonFinite { t } | StepFailure::StrokeContact { t } => t,
                })?;
            t = stop;
            if stop >= ts - 1e-12 {
                break;
            }
        }
        out.push([y[X], y[V], y[P1], y[P2]]);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::units::mbar_gauge_to_pa;

    #[test]
    fn step_settles_at_the_closed_form_equilibrium() {
        // At rest with gauge pressures g1, g2 and κ1 = κ2: g1/σ4 = g2/σ3, so
        // δL1/δL2 = (g1/g2)² with δL1 + δL2 = x_M.
        let p = Plant::default();
        let pa = |m| mbar_gauge_to_pa(m, p.p_atm);
        let y0 = [0.0, 0.0, pa(150.0), pa(150.0)];
        let schedule = [(0.0, [pa(150.0), pa(150.0)]), (0.5, [pa(30.0), pa(350.0)])];
        let out = simulate_open_loop(
            &p,
            0.0,
            y0,
            &schedule,
            &[3.0, 6.0],
            &Disturbance::None,
            1e-3,
        )
        .unwrap();
        let ratio: f64 = (30.0f64 / 350.0).powi(2);
        let dl2 = p.stroke / (1.0 + ratio);
        let x_eq = dl2 - p.x0;
        assert!(
            (out[1][0] - x_eq).abs() < 1e-7,
            "x(6 s) = {} vs {}",
            out[1][0],
            x_eq
        );
        // MODEL.md §9: x(3 s) = 5.420 mm.
        assert!(
            (out[0][0] * 1e3 - 5.420).abs() < 0.01,
            "x(3 s) = {} mm",
            out[0][0] * 1e3
        );
    }
}
