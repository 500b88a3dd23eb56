//! The continuous-time run (MODEL.md §4.4, §5 continuous, §7), for one run or a batch in
//! lockstep, written once over the lane type ([`crate::lanes`]).
//!
//! Every run starts at rest at the calibration point; until `t_on` both set points are
//! `P_rest` (the plant alone under held set points). From `t_on` the controller and observer
//! see the true state inside the right-hand side at every integrator stage
//! ([`AnyController::stage`], [`Actuation::clamp_ideal`]); samples every
//! [`CONTINUOUS_SAMPLE`]. A sample's command is the evaluation at `(t, y)` on the side of the
//! next step's first stage, and that evaluation is also the first stage's rates where they ask
//! for the same side (one chunk, one step).
//!
//! One run is width 1 (`f64`); a batch ([`run_continuous_batch`]) is four runs with the same
//! controller, model, reference, limits, duration, `t_on` and longest step, and no parameter
//! cycling, in one `F4` ([`crate::stepper::Lockstep`]): the same code, so each lane's outcome is
//! the run alone.

use crate::closed_loop::{
    Actuation, CONTINUOUS_SAMPLE, Recorder, RunOutcome, Sample, Scenario, actuation, initial_state,
    measurement,
};
use crate::controller::{AnyController, Controller, ControllerState, Measurement};
use crate::digital::Converter;
use crate::flow::InverseOfRatio;
use crate::lanes::{F4, LANES, Lanes};
use crate::plant::{P1, P2, V, X};
use crate::reference::{RefPoint, Trajectory};
use crate::stepper::{F_HAT, INTEGRAL, Input, LanePlant, Lockstep, STATE_LEN};
use crate::units::mbar_gauge_to_pa;

/// The controller inside the right-hand side.
struct ControllerInput<'a> {
    ctrl: &'a AnyController,
    act: &'a Actuation,
    trajectory: &'a Trajectory,
    /// The reference at the last stage (the two middle stages share theirs): the same function
    /// of the time, so remembering it changes no bit.
    last: Option<(f64, f64, RefPoint)>,
}

impl<T: InverseOfRatio> Input<T> for ControllerInput<'_> {
    #[inline(always)]
    fn stage(&mut self, tt: f64, side: f64, s: &[T; STATE_LEN]) -> ([T; 2], T, [T; 2]) {
        let r = match self.last {
            Some((t, sd, r)) if t == tt && sd == side => r,
            _ => {
                let r = self.trajectory.at_on_side(tt, side);
                self.last = Some((tt, side, r));
                r
            }
        };
        let m = Measurement {
            x: s[X],
            xdot: s[V],
            p1: s[P1],
            p2: s[P2],
        };
        self.ctrl.stage(&m, &r, [s[F_HAT], s[INTEGRAL]], self.act)
    }
}

/// One lane's run.
struct Run {
    y: [f64; STATE_LEN],
    rec: Recorder,
    rest: [f64; 2],
    outcome: Option<RunOutcome>,
}

/// Runs up to [`LANES`] continuous-time scenarios in lockstep; each outcome is that of the run
/// alone. `None` when they cannot share a batch (see the module docs) or the CPU cannot run
/// one.
pub(crate) fn run_continuous_batch(scenarios: &[&Scenario]) -> Option<Vec<RunOutcome>> {
    let used = scenarios.len();
    assert!(
        (1..=LANES).contains(&used),
        "1 to {LANES} scenarios per batch"
    );
    // Unused lanes repeat the last run and are never active.
    let lanes: [&Scenario; LANES] = std::array::from_fn(|i| scenarios[i.min(used - 1)]);
    let out = run_continuous::<F4, LANES>(&lanes, used, |_, _, _| {})?;
    Some(
        out.into_iter()
            .take(used)
            .map(|o| o.expect("every run ends"))
            .collect(),
    )
}

/// The continuous-time run of `s`, whatever time mode it names; `on_sample` sees every sample
/// and the whole state `y`.
pub(crate) fn run_continuous_alone(
    s: &Scenario,
    mut on_sample: impl FnMut(&Sample, &[f64; STATE_LEN]),
) -> RunOutcome {
    let [out] = run_continuous::<f64, 1>(&[s], 1, |_, sample, y| on_sample(sample, y))
        .expect("one run can always be stepped");
    out.expect("the run ends")
}

/// The runs of `scenarios` in lockstep (the first `used` of them; the others are never active
/// and have no outcome),
/// `on_sample(lane, sample, y)` at every sample; `None` when they cannot share a batch.
fn run_continuous<T: Lanes<W> + InverseOfRatio, const W: usize>(
    scenarios: &[&Scenario; W],
    used: usize,
    mut on_sample: impl FnMut(usize, &Sample, &[f64; STATE_LEN]),
) -> Option<[Option<RunOutcome>; W]> {
    let s0 = scenarios[0];
    let ctrl = s0.controller.build(&s0.model);
    let dt = CONTINUOUS_SAMPLE;
    let alike = |s: &&Scenario| {
        s.duration == s0.duration
            && s.t_on == s0.t_on
            && s.trajectory == s0.trajectory
            && s.controller.build(&s.model) == ctrl
            && s.p_min_mbar == s0.p_min_mbar
            && s.p_max_mbar == s0.p_max_mbar
            && s.plant.p_atm == s0.plant.p_atm
    };
    if W > 1 && !scenarios.iter().all(alike) {
        return None;
    }
    let mut stepper = Lockstep::<T, W>::try_new(scenarios.map(|s| LanePlant {
        plant: &s.plant,
        cycling: s.cycling,
        max_step: s.plant_step(dt),
        regulator_tau: 0.0,
        disturbance: &s.disturbance,
    }))?;
    let n = (s0.duration / dt).round() as usize;
    let mut runs: [Run; W] = scenarios.map(|s| Run {
        y: initial_state(s),
        rec: Recorder::new(s, dt, n as f64 * dt),
        rest: [mbar_gauge_to_pa(s.p_rest_mbar, s.plant.p_atm); 2],
        outcome: None,
    });
    let mut active: [bool; W] = std::array::from_fn(|i| i < used);
    let act = actuation(s0, Converter::new(0, 1.0));
    let mut input = ControllerInput {
        ctrl: &ctrl,
        act: &act,
        trajectory: &s0.trajectory,
        last: None,
    };
    let on_index = ((s0.t_on / dt) - 1e-9).ceil().max(0.0) as usize;
    for j in 0..=n {
        if !active.iter().any(|&a| a) {
            break;
        }
        let t = j as f64 * dt;
        if j == on_index {
            for r in &mut runs {
                r.y[F_HAT] = 0.0;
                r.y[INTEGRAL] = 0.0;
            }
        }
        let failures = if j >= on_index {
            T::vectorized(
                #[inline(always)]
                || {
                    closed_interval(
                        &mut runs,
                        &mut stepper,
                        &mut input,
                        &active.clone(),
                        t,
                        j < n,
                        &mut on_sample,
                    )
                },
            )
        } else {
            let xd = s0.trajectory.at(t).x;
            for (i, r) in runs.iter().enumerate().filter(|&(i, _)| active[i]) {
                let sample = sample_at(r, xd, t, r.rest, None);
                on_sample(i, &sample, &r.y);
            }
            // Samples before `t_on` enter no metric.
            let sp = runs.each_ref().map(|r| r.rest);
            let mut ys = runs.each_mut().map(|r| &mut r.y);
            stepper.advance_held(&mut ys, &sp, &mut active, t, t + dt, false)
        };
        for (i, f) in failures.into_iter().enumerate() {
            if let Some(f) = f {
                runs[i].outcome = Some(runs[i].rec.outcome(Some(f.time()), t, stepper.counters(i)));
                active[i] = false;
            }
        }
        if j == n {
            break;
        }
    }
    for (i, r) in runs.iter_mut().enumerate().filter(|(i, _)| active[*i]) {
        r.outcome = Some(r.rec.outcome(None, n as f64 * dt, stepper.counters(i)));
    }
    Some(runs.map(|r| r.outcome))
}

/// Lane `r`'s sample at `t` under the commands `sp`, with the reference `xd` there.
#[inline(always)]
fn sample_at(r: &Run, xd: f64, t: f64, sp: [f64; 2], fd_hat: Option<f64>) -> Sample {
    Sample {
        t,
        x: r.y[X],
        xdot: r.y[V],
        xd,
        p1: r.y[P1],
        p2: r.y[P2],
        p1_cmd: sp[0],
        p2_cmd: sp[1],
        fd_hat,
    }
}

/// The closed-loop sample at `t` of every active lane and, when `advance`, the interval
/// `[t, t + 1 ms]`; returns each lane's failure.
#[inline(always)]
fn closed_interval<T: Lanes<W> + InverseOfRatio, const W: usize>(
    runs: &mut [Run; W],
    stepper: &mut Lockstep<T, W>,
    input: &mut ControllerInput,
    active: &[bool; W],
    t: f64,
    advance: bool,
    on_sample: &mut impl FnMut(usize, &Sample, &[f64; STATE_LEN]),
) -> [Option<crate::stepper::StepFailure>; W] {
    let dt = CONTINUOUS_SAMPLE;
    let t1 = t + dt;
    // The middle of the first step as the stepper computes it (one chunk of `t1 − t0`).
    let side = t + 0.5 * (t1 - t);
    let (sp, flag, rates) = {
        let ys = runs.each_mut().map(|r| &mut r.y);
        stepper.evaluate(&ys, input, t, side)
    };
    let (sp, flag) = ([sp[0].to_array(), sp[1].to_array()], flag.to_array());
    let ctrl = input.ctrl;
    let xd = input.trajectory.at(t).x;
    for (i, r) in runs.iter_mut().enumerate().filter(|&(i, _)| active[i]) {
        let z = ControllerState {
            f_hat: r.y[F_HAT],
            integral: r.y[INTEGRAL],
        };
        let fd_hat = ctrl.disturbance_estimate(&measurement(&r.y), &z);
        let sample = sample_at(r, xd, t, [sp[0][i], sp[1][i]], fd_hat);
        on_sample(i, &sample, &r.y);
        r.rec.push(&sample, flag[i] > 0.5);
    }
    if !advance {
        return [None; W];
    }
    let mut active = *active;
    let mut ys = runs.each_mut().map(|r| &mut r.y);
    let exact = !ctrl.cancels_damping();
    stepper.advance_with(
        &mut ys,
        &mut active,
        t,
        t1,
        input,
        exact,
        true,
        Some((side, rates)),
    )
}
