//! Open-loop runs: the plant under a schedule of regulator set points (step tests, the
//! recordings that identification fits; MODEL.md §9's open-loop anchor).
//!
//! Each command holds from its time until the next one; the plant is integrated with the same
//! stepper as the closed loop (ETDRK4, stability sub-steps, stroke-end projection) and sampled
//! at the requested times. `HeldIntervals` cuts the time line into the pieces between command
//! switches and sample times; one driver walks it for one plant (`f64`) or four in lockstep
//! (`F4`), written once over the lane type ([`crate::numeric::lanes`]).

use crate::model::params::Plant;
use crate::model::plant::{P1, P2, V, X};
use crate::numeric::lanes::{F4, LANES, Lanes};
use crate::numeric::stepper::{LanePlant, Lockstep, R1, R2, STATE_LEN};
use crate::run::disturbance::Disturbance;

/// One piece of the time line over which the set points hold.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeldInterval {
    from: f64,
    to: f64,
    set_points: [f64; 2],
    /// Whether `to` is the next sample time (the state is recorded there).
    at_sample: bool,
}

/// The held intervals from `t0` to the last sample time, cut at command switches and samples.
struct HeldIntervals<'a> {
    schedule: &'a [(f64, [f64; 2])],
    sample_times: &'a [f64],
    next_cmd: usize,
    next_sample: usize,
    t: f64,
    held: [f64; 2],
}

impl<'a> HeldIntervals<'a> {
    /// Before the first command, the initial pressures hold.
    fn new(
        t0: f64,
        initial: [f64; 4],
        schedule: &'a [(f64, [f64; 2])],
        sample_times: &'a [f64],
    ) -> Self {
        Self {
            schedule,
            sample_times,
            next_cmd: 0,
            next_sample: 0,
            t: t0,
            held: schedule
                .first()
                .map(|c| c.1)
                .unwrap_or([initial[P1], initial[P2]]),
        }
    }
}

impl Iterator for HeldIntervals<'_> {
    type Item = HeldInterval;

    fn next(&mut self) -> Option<HeldInterval> {
        let &ts = self.sample_times.get(self.next_sample)?;
        while self.next_cmd < self.schedule.len()
            && self.schedule[self.next_cmd].0 <= self.t + 1e-12
        {
            self.held = self.schedule[self.next_cmd].1;
            self.next_cmd += 1;
        }
        let to = match self.schedule.get(self.next_cmd) {
            Some(&(tc, _)) if tc < ts - 1e-12 => tc,
            _ => ts,
        };
        let at_sample = to >= ts - 1e-12;
        if at_sample {
            self.next_sample += 1;
        }
        let from = std::mem::replace(&mut self.t, to);
        Some(HeldInterval {
            from,
            to,
            set_points: self.held,
            at_sample,
        })
    }
}

/// The stepper's state vector for plant state `initial`, regulators at the pouch pressures.
fn initial_state(initial: [f64; 4]) -> [f64; STATE_LEN] {
    let mut y = [0.0; STATE_LEN];
    y[..4].copy_from_slice(&initial);
    (y[R1], y[R2]) = (initial[P1], initial[P2]);
    y
}

/// The plant state `(x, ẋ, P1, P2)` at each sample time (all `≥ t0`), starting from `initial`
/// at `t0`; or the time at which the state stopped being finite. Steps are at most `max_step`
/// long, and every `max_step` chunk of the held interval that starts at `t` takes at least
/// `min_substeps(t)` of them ([`Lockstep::set_min_substeps`]; `|_| 1` for the stability rule
/// alone).
#[allow(clippy::too_many_arguments)]
pub fn simulate_open_loop(
    plant: &Plant,
    t0: f64,
    initial: [f64; 4],
    schedule: &[(f64, [f64; 2])],
    sample_times: &[f64],
    disturbance: &Disturbance,
    max_step: f64,
    min_substeps: impl Fn(f64) -> usize,
) -> Result<Vec<[f64; 4]>, f64> {
    let run = OpenLoop {
        t0,
        initial,
        schedule,
        sample_times,
        disturbance,
        max_step,
        min_substeps: &min_substeps,
    };
    let [result] = run
        .lanes::<f64, 1>(&[plant])
        .expect("one run can always be stepped");
    result
}

/// [`simulate_open_loop`] for several plants under the same schedule, four at a time in
/// lockstep where the CPU can ([`crate::numeric::lanes`]): the same driver, so each result is bit for
/// bit that of the plant alone.
#[allow(clippy::too_many_arguments)]
pub fn simulate_open_loop_batch(
    plants: &[Plant],
    t0: f64,
    initial: [f64; 4],
    schedule: &[(f64, [f64; 2])],
    sample_times: &[f64],
    disturbance: &Disturbance,
    max_step: f64,
    min_substeps: impl Fn(f64) -> usize,
) -> Vec<Result<Vec<[f64; 4]>, f64>> {
    let run = OpenLoop {
        t0,
        initial,
        schedule,
        sample_times,
        disturbance,
        max_step,
        min_substeps: &min_substeps,
    };
    let mut results = Vec::with_capacity(plants.len());
    for group in plants.chunks(LANES) {
        // Unused lanes repeat the last plant; their results are dropped.
        let pick: [&Plant; LANES] = std::array::from_fn(|i| &group[i.min(group.len() - 1)]);
        match run.lanes::<F4, LANES>(&pick) {
            Some(out) => results.extend(out.into_iter().take(group.len())),
            None => {
                for p in group {
                    let [r] = run.lanes::<f64, 1>(&[p]).expect("one run");
                    results.push(r);
                }
            }
        }
    }
    results
}

/// What an open-loop run is, but its plant.
struct OpenLoop<'a, M> {
    t0: f64,
    initial: [f64; 4],
    schedule: &'a [(f64, [f64; 2])],
    sample_times: &'a [f64],
    disturbance: &'a Disturbance,
    max_step: f64,
    min_substeps: &'a M,
}

impl<M: Fn(f64) -> usize> OpenLoop<'_, M> {
    /// The run of each of `W` plants in lockstep, or `None` when the CPU cannot run the lanes.
    #[allow(clippy::type_complexity)]
    fn lanes<T: Lanes<W>, const W: usize>(
        &self,
        plants: &[&Plant; W],
    ) -> Option<[Result<Vec<[f64; 4]>, f64>; W]> {
        let mut stepper = Lockstep::<T, W>::try_new(plants.map(|plant| LanePlant {
            plant,
            cycling: 0.0,
            max_step: self.max_step,
            regulator_tau: 0.0,
            disturbance: self.disturbance,
        }))?;
        let mut ys = [initial_state(self.initial); W];
        let mut active = [true; W];
        let mut failed: [Option<f64>; W] = [None; W];
        let mut outs: [Vec<[f64; 4]>; W] =
            std::array::from_fn(|_| Vec::with_capacity(self.sample_times.len()));
        let intervals = HeldIntervals::new(self.t0, self.initial, self.schedule, self.sample_times);
        // The whole loop compiled for the lanes' instructions (AVX2 with `F4`, the widest build
        // with `f64`): the steps inline into it instead of each interval calling into a
        // vectorized function.
        T::vectorized(
            #[inline(always)]
            || {
                for iv in intervals {
                    stepper.set_min_substeps((self.min_substeps)(iv.from));
                    let mut lanes = ys.each_mut();
                    let failures = stepper.advance_held_vectorized(
                        &mut lanes,
                        &[iv.set_points; W],
                        &mut active,
                        iv.from,
                        iv.to,
                        false,
                    );
                    for (slot, f) in failed.iter_mut().zip(failures) {
                        if let Some(f) = f {
                            *slot = Some(f.time());
                        }
                    }
                    if iv.at_sample {
                        for i in (0..W).filter(|&i| active[i]) {
                            outs[i].push([ys[i][X], ys[i][V], ys[i][P1], ys[i][P2]]);
                        }
                    }
                    if !active.iter().any(|&a| a) {
                        break;
                    }
                }
            },
        );
        let mut outs = outs.into_iter();
        Some(std::array::from_fn(|i| {
            let out = outs.next().expect("W results");
            match failed[i] {
                Some(t) => Err(t),
                None => Ok(out),
            }
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::units::mbar_gauge_to_pa;

    /// A plant alone against the stroke end (sub-steps) is the baseline build's, bit for bit, in
    /// each wider build this CPU has (`Lanes::vectorized` of `f64`; the closed-loop runs:
    /// `run::closed_loop`'s tests).
    #[cfg(target_arch = "x86_64")]
    #[test]
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: runs alone take the baseline build, so the comparison would set it against itself"
    )]
    fn plants_alone_are_the_same_in_the_vector_and_baseline_builds() {
        use crate::numeric::lanes::alone_build::{AloneBuild, alone_in};
        crate::numeric::lanes::require_batches();
        let p = Plant::default();
        let pa = |m| mbar_gauge_to_pa(m, p.p_atm);
        let y0 = [0.0, 0.0, pa(150.0), pa(150.0)];
        let schedule = [(0.0, [pa(150.0), pa(150.0)]), (0.5, [pa(30.0), pa(350.0)])];
        let times: Vec<f64> = (0..=300).map(|i| i as f64 * 0.01).collect();
        let none = &Disturbance::None;
        let open = || simulate_open_loop(&p, 0.0, y0, &schedule, &times, none, 1e-3, |_| 1);
        let baseline = format!("{:?}", alone_in(AloneBuild::Baseline, open));
        for b in [AloneBuild::Avx512, AloneBuild::Avx2] {
            if b.supported() {
                assert_eq!(format!("{:?}", alone_in(b, open)), baseline, "{b:?}");
            }
        }
    }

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
            |_| 1,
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

    /// The batch's bookkeeping on any CPU: four lanes of the portable lane type (no AVX2).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn portable_lanes_equal_plants_alone_on_any_cpu() {
        let base = Plant::default();
        let pa = |m| mbar_gauge_to_pa(m, base.p_atm);
        let plants: Vec<Plant> = (0..3)
            .map(|k| Plant {
                nu: base.nu * (1.0 + 0.2 * k as f64),
                ..base
            })
            .collect();
        let schedule = [(0.0, [pa(150.0), pa(150.0)]), (0.1, [pa(0.0), pa(900.0)])];
        let times: Vec<f64> = (1..=60).map(|i| i as f64 * 0.01).collect();
        let run = OpenLoop {
            t0: 0.0,
            initial: [0.0, 0.0, pa(150.0), pa(150.0)],
            schedule: &schedule,
            sample_times: &times,
            disturbance: &Disturbance::None,
            max_step: 1e-3,
            min_substeps: &|t: f64| if t < 0.3 { 1 } else { 3 },
        };
        let lanes = [&plants[0], &plants[1], &plants[2], &plants[2]];
        let batch = run
            .lanes::<crate::numeric::lanes::Portable4, LANES>(&lanes)
            .unwrap();
        for (p, b) in plants.iter().zip(&batch) {
            let [alone] = run.lanes::<f64, 1>(&[p]).unwrap();
            assert_eq!(format!("{alone:?}"), format!("{b:?}"));
            assert!(alone.is_ok());
        }
    }

    #[test]
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
    )]
    fn batched_plants_equal_plants_alone_bit_for_bit() {
        crate::numeric::lanes::require_batches();
        let base = Plant::default();
        let pa = |m| mbar_gauge_to_pa(m, base.p_atm);
        let plants: Vec<Plant> = (0..6)
            .map(|k| Plant {
                nu: base.nu * (1.0 + 0.1 * k as f64),
                damping: base.damping * (1.0 - 0.05 * k as f64),
                ..base
            })
            .collect();
        let y0 = [0.0, 0.0, pa(150.0), pa(150.0)];
        // A step to the stroke end and back: stiff stability sub-steps on the way.
        let schedule = [
            (0.0, [pa(150.0), pa(150.0)]),
            (0.1, [pa(0.0), pa(900.0)]),
            (0.6, [pa(400.0), pa(20.0)]),
        ];
        let times: Vec<f64> = (1..=120).map(|i| i as f64 * 0.01).collect();
        // Without a floor, with one of 3 sub-steps, and with 3 after 0.3 s only (as fits use).
        let floors: [fn(f64) -> usize; 3] = [|_| 1, |_| 3, |t| if t < 0.3 { 1 } else { 3 }];
        for floor in floors {
            let batch = simulate_open_loop_batch(
                &plants,
                0.0,
                y0,
                &schedule,
                &times,
                &Disturbance::None,
                1e-3,
                floor,
            );
            for (p, b) in plants.iter().zip(&batch) {
                let none = &Disturbance::None;
                let alone = simulate_open_loop(p, 0.0, y0, &schedule, &times, none, 1e-3, floor);
                assert_eq!(format!("{alone:?}"), format!("{b:?}"));
            }
        }
    }
}
