//! The continuous-time run (MODEL.md §4.4, §5 continuous, §7), for one run or a batch in
//! lockstep, written once over the lane type ([`crate::numeric::lanes`]).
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
//! cycling, in one `F4` ([`crate::numeric::stepper::Lockstep`]): the same code, so each lane's outcome is
//! the run alone.

use crate::controller::{AnyController, Controller, ControllerState, Measurement};
use crate::model::flow::InverseOfRatio;
use crate::model::plant::{P1, P2, V, X};
use crate::model::units::mbar_gauge_to_pa;
use crate::numeric::lanes::{F4, LANES, Lanes};
use crate::numeric::stepper::{F_HAT, INTEGRAL, Input, LanePlant, Lockstep, STATE_LEN};
use crate::run::closed_loop::{
    Actuation, CONTINUOUS_SAMPLE, Recorder, RunOutcome, Sample, Scenario, actuation, initial_state,
    measurement,
};
use crate::run::digital::Converter;
use crate::run::reference::{RefPoint, Trajectory};

/// The controller inside the right-hand side.
struct ControllerInput<'a> {
    ctrl: &'a AnyController,
    act: &'a Actuation,
    trajectory: &'a Trajectory,
    /// The reference at the last stage (the two middle stages share theirs): the same function
    /// of the time, so remembering it changes no bit.
    last: Option<(f64, f64, RefPoint)>,
}

impl<'a> ControllerInput<'a> {
    /// `ctrl` under the limits `act`, following `trajectory`, with nothing remembered yet.
    fn new(ctrl: &'a AnyController, act: &'a Actuation, trajectory: &'a Trajectory) -> Self {
        Self {
            ctrl,
            act,
            trajectory,
            last: None,
        }
    }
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
    let mut input = ControllerInput::new(&ctrl, &act, &s0.trajectory);
    let on_index = ((s0.t_on / dt) - 1e-9).ceil().max(0.0) as usize;
    // The whole loop in one function compiled for the lanes' instructions, the steps inlined
    // into it.
    T::vectorized(
        #[inline(always)]
        || {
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
                    closed_interval(
                        &mut runs,
                        &mut stepper,
                        &mut input,
                        &active.clone(),
                        t,
                        j < n,
                        &mut on_sample,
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
                    stepper.advance_held_vectorized(&mut ys, &sp, &mut active, t, t + dt, false)
                };
                for (i, f) in failures.into_iter().enumerate() {
                    if let Some(f) = f {
                        runs[i].outcome =
                            Some(runs[i].rec.outcome(Some(f.time()), t, stepper.counters(i)));
                        active[i] = false;
                    }
                }
                if j == n {
                    break;
                }
            }
        },
    );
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
) -> [Option<crate::numeric::stepper::StepFailure>; W] {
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
    stepper.advance_with_vectorized(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::ControllerSpec;
    use crate::numeric::stepper::Stepper;
    use nalgebra::DMatrix;

    /// The states the continuous right-hand side moves without a regulator lag.
    const MOVING: [usize; 6] = [X, V, P1, P2, F_HAT, INTEGRAL];

    /// The Jacobian of the closed-loop right-hand side (controller inside, MODEL.md §5) at
    /// `(t, y)`, over [`MOVING`], by central differences; with `exact_damping` the `−c/M` mode
    /// that ETDRK4 treats exactly is taken out of the velocity's row (what is left to the
    /// explicit stages).
    fn closed_loop_jacobian(s: &Scenario, t: f64, y: &[f64; STATE_LEN]) -> DMatrix<f64> {
        let ctrl = s.controller.build(&s.model);
        let act = actuation(s, Converter::new(0, 1.0));
        let mut input = ControllerInput::new(&ctrl, &act, &s.trajectory);
        let mut stepper = Stepper::new(&s.plant, 0.0, 1e-3, 0.0, &s.disturbance);
        let scale = [1e-3, 1e-2, 1e5, 1e5, 0.1, 1.0];
        let n = MOVING.len();
        let mut j = DMatrix::zeros(n, n);
        for (c, &k) in MOVING.iter().enumerate() {
            let h = 1e-7 * scale[c];
            let mut rates = |sign: f64| {
                let mut z = *y;
                z[k] += sign * h;
                stepper.evaluate(&[&mut z], &mut input, t, t).2
            };
            let (fp, fm) = (rates(1.0), rates(-1.0));
            for (r, &i) in MOVING.iter().enumerate() {
                j[(r, c)] = (fp[i] - fm[i]) / (2.0 * h);
            }
        }
        if !ctrl.cancels_damping() {
            j[(1, 1)] += s.plant.damping / s.plant.mass;
        }
        j
    }

    /// The longest step for which classical RK4, the explicit part of ETDRK4 here, is stable on
    /// every eigenvalue `λ` of `j`: `|R(λh)| ≤ 1` with `R(z) = 1 + z + z²/2 + z³/6 + z⁴/24`
    /// (on the negative real axis `h ≤ 2.785/|λ|`), by bisection, s; modes slower than 1 s⁻¹ are
    /// left out.
    fn longest_stable_step(j: &DMatrix<f64>) -> f64 {
        let ev = j.complex_eigenvalues();
        let stable = |h: f64| {
            // The neutral modes (the pouches' total mass under `nested`, an unused state) are 0
            // up to the differences' round-off, which may have either sign: left out.
            ev.iter().filter(|l| l.norm() > 1.0).all(|l| {
                let z = *l * h;
                (z.powi(4) / 24.0 + z.powi(3) / 6.0 + z * z / 2.0 + z + 1.0).norm() <= 1.0 + 1e-12
            })
        };
        let (mut lo, mut hi) = (0.0, 0.1);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if stable(mid) { lo = mid } else { hi = mid }
        }
        lo
    }

    /// What bounds the continuous run's step (README, "Continuous runs"): the closed loop's
    /// fastest modes that the explicit stages see, along the Table 1 runs of `paper_sim`.
    /// `nested` has its design poles `−K1, −K2, −K2` and the observer's `−α` (MODEL.md §3, §4.1:
    /// a known answer for the Jacobian) wherever no set point is clamped, and the damping mode
    /// `≈ −c/M` while one is (the 25 ms after `t_on`); `simplified` cancels the damping through the
    /// pouches' pressure lag and keeps a real mode near `c/M` all along (`−1640 s⁻¹` at `t_on`, `−1810 s⁻¹` from 5 s); `pid` (whose
    /// `−c/M` ETDRK4 treats exactly) keeps a pair near `−117 ± 1206i s⁻¹`. So a step beyond
    /// 1.54 ms (`simplified`), 2.4 ms (`pid`) or, during the clamp, 1.73 ms (`nested`) is
    /// unstable (7.7 ms for `nested` outside it).
    #[test]
    fn the_fastest_closed_loop_modes_bound_the_step() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/paper_sim.toml");
        let study = crate::config::study::Study::from_path(&path).unwrap();
        for c in 0..study.controllers.len() {
            let s = study.scenario(c);
            let times = [4.002, 4.05, 5.0, 8.0, 11.0, 14.0, 17.0, 20.0];
            let mut states = Vec::new();
            run_continuous_alone(&s, |sample, y| {
                if times.iter().any(|t| (sample.t - t).abs() < 1e-9) {
                    states.push((sample.t, *y));
                }
            });
            assert_eq!(states.len(), times.len());
            let damping_rate = s.plant.damping / s.plant.mass;
            for (t, y) in &states {
                let j = closed_loop_jacobian(&s, *t, y);
                let mut ev: Vec<_> = j.complex_eigenvalues().iter().copied().collect();
                ev.sort_by(|a, b| a.re.total_cmp(&b.re));
                let h = longest_stable_step(&j);
                let what = format!(
                    "{:?} at t = {t} s: λ {ev:.0?}, stable to {h:.2e} s",
                    s.controller.kind()
                );
                println!("{what}");
                match s.controller {
                    ControllerSpec::Nested(g) if *t > 4.03 => {
                        let mut want = [-g.k2, -g.k2, -g.k1, -g.alpha];
                        want.sort_by(f64::total_cmp);
                        for (l, w) in ev.iter().zip(want) {
                            assert!((l.re - w).abs() < 0.05 * w.abs() + 15.0, "{what}");
                        }
                        assert!(h > 7e-3, "{what}");
                    }
                    ControllerSpec::Nested(_) => {
                        assert!(
                            (ev[0].re + damping_rate).abs() < 0.1 * damping_rate,
                            "{what}"
                        );
                        assert!(h < 1.8e-3, "{what}");
                    }
                    ControllerSpec::Simplified(_) => {
                        assert!(ev[0].re < -0.95 * damping_rate && ev[0].im == 0.0, "{what}");
                        assert!(h < 1.75e-3, "{what}");
                    }
                    ControllerSpec::Pid(_) if *t > 4.03 => {
                        let fastest = ev.iter().map(|l| l.norm()).fold(0.0, f64::max);
                        assert!(fastest > 1100.0, "{what}");
                        assert!(h < 2.5e-3, "{what}");
                    }
                    ControllerSpec::Pid(_) => {}
                }
            }
        }
    }
}
