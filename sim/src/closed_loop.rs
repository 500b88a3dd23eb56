//! The closed-loop driver: owns time, sampling and recording (MODEL.md §4.4, §5, §7).
//!
//! Every run starts at rest at the calibration point (`x = 0`, `ẋ = 0`, `P1 = P2 = P_rest`).
//! Until `t_on` both set points are `P_rest` and the observer does not run; the disturbance acts
//! from `t = 0`. Then:
//! - **continuous**: the controller and observer see the true state inside the right-hand side
//!   at every integrator stage; samples every 1 ms;
//! - **digital**: at `t_k = k T_s` the controller reads quantized, noisy measurements,
//!   estimates the velocity by the first difference, computes its set points with the current
//!   `F̂`, then advances its states by one step of `T_s`; the set points are clamped, pass the
//!   DAC, wait the latency and are held until the next update; one sample per update.

use crate::classify::{ClassifySettings, Oscillation, OscillationDetector};
use crate::controller::{AnyController, Controller, ControllerSpec, ControllerState, Measurement};
use crate::digital::{Converter, DigitalSettings};
use crate::disturbance::Disturbance;
use crate::lanes::Real;
use crate::metrics::{Metrics, MetricsAccumulator, RunStatus};
use crate::params::Plant;
use crate::plant::{P1, P2, V, X};
use crate::reference::Trajectory;
use crate::stepper::{Drive, F_HAT, INTEGRAL, R1, R2, STATE_LEN, StepFailure, Stepper};
use crate::units::{PA_PER_MBAR, m_to_mm, mbar_gauge_to_pa, pa_to_mbar_gauge};

/// Sample spacing of continuous-time runs, s (MODEL.md §7).
pub const CONTINUOUS_SAMPLE: f64 = 1e-3;

/// The most samples one run may record (control updates in digital time, `duration /`
/// [`CONTINUOUS_SAMPLE`] in continuous time): each is a row of a trace, and the classifier's
/// final window holds up to that many. Two million rows are a 2000 s continuous run, or a 22 s
/// run sampled every 11 µs (the rig's is 2200 rows at 10 ms); a trace of them is ~140 MB of CSV.
pub const MAX_ROWS: f64 = 2e6;

/// Continuous or digital time (MODEL.md §5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeMode {
    /// The article's simulations.
    Continuous,
    /// The rig's sampled loop.
    Digital(DigitalSettings),
}

/// One fully described closed-loop run.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The true plant.
    pub plant: Plant,
    /// What the controller believes.
    pub model: Plant,
    /// The law and its gains.
    pub controller: ControllerSpec,
    /// The reference.
    pub trajectory: Trajectory,
    /// The disturbance `F_d(t)`.
    pub disturbance: Disturbance,
    /// Run length, s.
    pub duration: f64,
    /// Controller enable time, s.
    pub t_on: f64,
    /// Parameter-cycling amplitude a (MODEL.md §6); 0 for none.
    pub cycling: f64,
    /// Software set-point limits, mbar gauge (§2.3).
    pub p_min_mbar: f64,
    /// Software set-point limits, mbar gauge (§2.3).
    pub p_max_mbar: f64,
    /// Calibration pressure of both motors before `t_on`, mbar gauge.
    pub p_rest_mbar: f64,
    /// Continuous or digital.
    pub time: TimeMode,
    /// Longest integrator step, s: the study's `[solver] step` (∞ when the study leaves the
    /// step to the engine). The engine takes the shorter of it and
    /// [`crate::step_rule::automatic_step`], unless `fixed_step`.
    pub step: f64,
    /// Take `step` as it is, beyond the automatic step (for studies of the integrator itself).
    pub fixed_step: bool,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Thresholds of the oscillating / saturated classification.
    pub classify: ClassifySettings,
}

impl Scenario {
    /// The integrator's longest step for intervals of `interval` seconds (the control period or
    /// the continuous sampling): the shorter of the interval, `step` and, unless `fixed_step`,
    /// the step the flow laws allow ([`crate::step_rule::automatic_step`]).
    pub fn plant_step(&self, interval: f64) -> f64 {
        let step = if self.fixed_step {
            self.step
        } else {
            self.step
                .min(crate::step_rule::automatic_step(&self.plant, &self.model))
        };
        step.min(interval)
    }
}

/// One recorded instant (SI, absolute pressures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// t, s.
    pub t: f64,
    /// True position, m.
    pub x: f64,
    /// True velocity, m/s.
    pub xdot: f64,
    /// Reference, m.
    pub xd: f64,
    /// Pouch pressure 1, Pa.
    pub p1: f64,
    /// Pouch pressure 2, Pa.
    pub p2: f64,
    /// Commanded set point 1 (after clamp and DAC), Pa.
    pub p1_cmd: f64,
    /// Commanded set point 2 (after clamp and DAC), Pa.
    pub p2_cmd: f64,
    /// The controller's disturbance estimate F̂_tot, N (none for PID or before `t_on`).
    pub fd_hat: Option<f64>,
}

/// What a run produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOutcome {
    /// ok, diverged, oscillating or saturated.
    pub status: RunStatus,
    /// §7 figures over the samples from `t_on` until the end (or the divergence).
    pub metrics: Metrics,
    /// The limit-cycle detector's findings over the final window.
    pub oscillation: Oscillation,
    /// Share of the time from `t_on` to the end at a clamp.
    pub clamp_share: f64,
    /// Time reached, s.
    pub t_end: f64,
    /// Steps at which the block was projected back onto the stroke.
    pub stroke_contacts: u64,
    /// Integrator steps taken.
    pub steps: u64,
}

/// Pressure limits and the output path of set points.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Actuation {
    pub(crate) lo: f64,
    pub(crate) hi: f64,
    pub(crate) p_atm: f64,
    pub(crate) dac: Converter,
}

impl Actuation {
    /// [`Self::output`] with an ideal DAC (continuous time), for one run or one per lane: the
    /// set points clamped as `f64::clamp` does, and 1 where a clamp acted (or a set point is
    /// NaN), else 0.
    #[inline(always)]
    pub(crate) fn clamp_ideal<T: Real>(&self, raw: [T; 2]) -> ([T; 2], T) {
        debug_assert!(self.dac.lsb == 0.0, "an ideal DAC");
        let (lo, hi) = (T::splat(self.lo), T::splat(self.hi));
        let (c1, f1) = clamp_one(raw[0], lo, hi);
        let (c2, f2) = clamp_one(raw[1], lo, hi);
        ([c1, c2], f1.max(f2))
    }

    /// Clamps to `[P_min, P_max]` and passes the DAC (an ideal one passes the value as it is);
    /// returns the set points and whether a clamp acted.
    #[inline(always)]
    pub(crate) fn output(&self, raw: [f64; 2]) -> ([f64; 2], bool) {
        let mut clamped = false;
        let mut out = [0.0; 2];
        for (o, r) in out.iter_mut().zip(raw) {
            let (c, flag) = clamp_one(r, self.lo, self.hi);
            clamped |= flag > 0.5;
            *o = if self.dac.lsb == 0.0 {
                c
            } else {
                let gauge_mbar = (c - self.p_atm) / PA_PER_MBAR;
                self.p_atm + self.dac.convert(gauge_mbar) * PA_PER_MBAR
            };
        }
        (out, clamped)
    }
}

/// `r` clamped to `[lo, hi]` as `f64::clamp` does, and 1 where the clamp acted or `r` is NaN,
/// else 0 (a function, not a closure: it must stay inline in vector code).
#[inline(always)]
fn clamp_one<T: Real>(r: T, lo: T, hi: T) -> (T, T) {
    let (zero, one) = (T::splat(0.0), T::splat(1.0));
    let low = T::select_gt(lo, r, lo, r);
    let c = T::select_gt(low, hi, hi, low);
    // Inside [lo, hi] (false for NaN): not clamped.
    let flag = T::select_ge(r, lo, T::select_gt(r, hi, one, zero), one);
    (c, flag)
}

/// Runs `scenario`, calling `on_sample` at every sample; keeps no time series itself.
pub fn simulate(scenario: &Scenario, mut on_sample: impl FnMut(&Sample)) -> RunOutcome {
    match scenario.time {
        TimeMode::Continuous => simulate_continuous(scenario, |sample, _| on_sample(sample)),
        TimeMode::Digital(d) => crate::digital_loop::run_digital(scenario, &d, on_sample),
    }
}

/// Runs every scenario (no time series), four at a time in lockstep ([`crate::lanes`]):
/// digital ones with the same settings, duration and `t_on`, continuous ones with the same
/// controller, model, reference and limits as well. Each outcome is bit-for-bit that of
/// [`simulate`] on its scenario alone; only the speed differs.
pub fn simulate_batch(scenarios: &[Scenario]) -> Vec<RunOutcome> {
    let mut out = Vec::with_capacity(scenarios.len());
    let mut rest = scenarios;
    while let Some(first) = rest.first() {
        let same = rest
            .iter()
            .take(crate::lanes::LANES)
            .take_while(|s| {
                s.time == first.time && s.duration == first.duration && s.t_on == first.t_on
            })
            .count();
        let group: Vec<&Scenario> = rest[..same].iter().collect();
        let batched = match first.time {
            TimeMode::Digital(d) => crate::digital_loop::run_digital_lanes(&group, &d),
            TimeMode::Continuous => crate::continuous_lanes::run_continuous_lanes(&group),
        };
        match batched {
            Some(outcomes) => out.extend(outcomes),
            None => out.extend(group.iter().map(|s| simulate(s, |_| {}))),
        }
        rest = &rest[same..];
    }
    out
}

pub(crate) fn initial_state(s: &Scenario) -> [f64; STATE_LEN] {
    let p = mbar_gauge_to_pa(s.p_rest_mbar, s.plant.p_atm);
    let mut y = [0.0; STATE_LEN];
    (y[P1], y[P2], y[R1], y[R2]) = (p, p, p, p);
    y
}

pub(crate) fn actuation(s: &Scenario, dac: Converter) -> Actuation {
    let p_atm = s.plant.p_atm;
    Actuation {
        lo: mbar_gauge_to_pa(s.p_min_mbar, p_atm),
        hi: mbar_gauge_to_pa(s.p_max_mbar, p_atm),
        p_atm,
        dac,
    }
}

pub(crate) fn measurement(y: &[f64; STATE_LEN]) -> Measurement {
    Measurement {
        x: y[X],
        xdot: y[V],
        p1: y[P1],
        p2: y[P2],
    }
}

/// The running figures of a run: §7 metrics and the classification's detector.
pub(crate) struct Recorder {
    acc: MetricsAccumulator,
    detector: OscillationDetector,
    settings: ClassifySettings,
    p_atm: f64,
    dt: f64,
    closed_span: f64,
}

impl Recorder {
    pub(crate) fn new(s: &Scenario, dt: f64, t_end: f64) -> Self {
        Self {
            acc: MetricsAccumulator::default(),
            detector: OscillationDetector::new(s.classify, s.t_on, t_end, dt),
            settings: s.classify,
            p_atm: s.plant.p_atm,
            dt,
            closed_span: (t_end - s.t_on).max(dt),
        }
    }

    #[inline]
    pub(crate) fn push(&mut self, s: &Sample, clamped: bool) {
        let e_mm = m_to_mm(s.xd - s.x);
        self.acc.push(
            e_mm,
            pa_to_mbar_gauge(s.p1, self.p_atm),
            pa_to_mbar_gauge(s.p2, self.p_atm),
            clamped,
            self.dt,
        );
        let u_mbar = 0.5 * (s.p1_cmd - s.p2_cmd) / PA_PER_MBAR;
        self.detector.push(s.t, e_mm, u_mbar);
    }

    /// The outcome; `failure` is the time of a divergence.
    pub(crate) fn outcome(&self, failure: Option<f64>, t_end: f64, st: &Stepper) -> RunOutcome {
        let metrics = self.acc.finish();
        let oscillation = self.detector.finish();
        let clamp_share = metrics.clamp_time_s / self.closed_span;
        let status = if failure.is_some() {
            RunStatus::Diverged
        } else if oscillation.persistent {
            RunStatus::Oscillating
        } else if clamp_share > self.settings.saturation_share {
            RunStatus::Saturated
        } else {
            RunStatus::Ok
        };
        RunOutcome {
            status,
            metrics,
            oscillation,
            clamp_share,
            t_end: failure.unwrap_or(t_end),
            stroke_contacts: st.contacts,
            steps: st.steps,
        }
    }
}

pub(crate) fn failure_time(f: StepFailure) -> f64 {
    f.time()
}

/// The continuous-time run of `s`, whatever time mode it names; `on_sample` also sees the
/// whole state `y` (for linearising along the run).
pub fn simulate_continuous(
    s: &Scenario,
    on_sample: impl FnMut(&Sample, &[f64; STATE_LEN]),
) -> RunOutcome {
    run_continuous(s, &s.controller.build(&s.model), on_sample)
}

fn run_continuous(
    s: &Scenario,
    ctrl: &AnyController,
    mut on_sample: impl FnMut(&Sample, &[f64; STATE_LEN]),
) -> RunOutcome {
    let act = actuation(s, Converter::new(0, 1.0));
    let rest = [mbar_gauge_to_pa(s.p_rest_mbar, s.plant.p_atm); 2];
    let dt = CONTINUOUS_SAMPLE;
    let n = (s.duration / dt).round() as usize;
    let on_index = ((s.t_on / dt) - 1e-9).ceil().max(0.0) as usize;
    let mut stepper = Stepper::new(&s.plant, s.cycling, s.plant_step(dt), 0.0);
    let mut rec = Recorder::new(s, dt, n as f64 * dt);
    let f_d = |t: f64| s.disturbance.at(t);
    let mut y = initial_state(s);
    let command_now = |t: f64, side: f64, y: &[f64; STATE_LEN]| -> ([f64; 2], bool, [f64; 2]) {
        let m = measurement(y);
        let r = s.trajectory.at_on_side(t, side);
        let (sp, flag, dz) = ctrl.stage(&m, &r, [y[F_HAT], y[INTEGRAL]], &act);
        (sp, flag > 0.5, dz)
    };
    // The sample at `t` asks for the command at `(t, y)` on the side the first step's first
    // stage asks for next: remembered, it is computed once (the same bits either way). Only
    // a stage at the sample's time can match, so the time is compared first.
    type Command = ([f64; 2], bool, [f64; 2]);
    let remembered: std::cell::Cell<(f64, f64)> = std::cell::Cell::new((f64::NAN, f64::NAN));
    let remembered_at: std::cell::Cell<[f64; STATE_LEN]> = std::cell::Cell::new([0.0; STATE_LEN]);
    let remembered_command: std::cell::Cell<Command> =
        std::cell::Cell::new(([0.0; 2], false, [0.0; 2]));
    let command = |t: f64, side: f64, y: &[f64; STATE_LEN]| -> Command {
        if remembered.get() == (t, side) && remembered_at.get() == *y {
            return remembered_command.get();
        }
        command_now(t, side, y)
    };
    let sample_command = |t: f64, side: f64, y: &[f64; STATE_LEN]| -> Command {
        let c = command_now(t, side, y);
        remembered.set((t, side));
        remembered_at.set(*y);
        remembered_command.set(c);
        c
    };
    for j in 0..=n {
        let t = j as f64 * dt;
        let closed = j >= on_index;
        if j == on_index {
            y[F_HAT] = 0.0;
            y[INTEGRAL] = 0.0;
        }
        let (sp, clamped, fd_hat) = if closed {
            // The middle of the first step as the stepper computes it (one chunk of `t1 − t0`).
            let (sp, clamped, _) = sample_command(t, t + 0.5 * ((t + dt) - t), &y);
            let z = ControllerState {
                f_hat: y[F_HAT],
                integral: y[INTEGRAL],
            };
            (sp, clamped, ctrl.disturbance_estimate(&measurement(&y), &z))
        } else {
            (rest, false, None)
        };
        let sample = Sample {
            t,
            x: y[X],
            xdot: y[V],
            xd: s.trajectory.at(t).x,
            p1: y[P1],
            p2: y[P2],
            p1_cmd: sp[0],
            p2_cmd: sp[1],
            fd_hat,
        };
        on_sample(&sample, &y);
        if closed {
            rec.push(&sample, clamped);
        }
        if j == n {
            break;
        }
        let result = if closed {
            let mut drive = Drive::Closed {
                input: |t: f64, side: f64, y: &[f64; STATE_LEN]| {
                    let (sp, _, dz) = command(t, side, y);
                    (sp, dz)
                },
                exact_damping: !ctrl.cancels_damping(),
            };
            stepper.advance(&mut y, t, t + dt, &mut drive, true, &f_d)
        } else {
            stepper.advance(&mut y, t, t + dt, &mut Drive::held(rest), false, &f_d)
        };
        if let Err(f) = result {
            return rec.outcome(Some(failure_time(f)), t, &stepper);
        }
    }
    rec.outcome(None, n as f64 * dt, &stepper)
}
