//! Four continuous-time runs in lockstep (MODEL.md §5, continuous): each lane's controller sits
//! inside its right-hand side, evaluated at every stage for all four at once.
//!
//! The lanes take the steps the run alone takes (`closed_loop::run_continuous`): the same 1 ms
//! sampling, the same chunks and stability sub-steps, the same ETDRK4 stages over the whole
//! state, with the controllers' stage written once over [`Real`]
//! ([`AnyController::stage`], [`Actuation::clamp_ideal`]). Lanes that need the same number of
//! stability sub-steps for a chunk step together (almost always all of them, one step; where
//! plants differ near the rule's threshold, one vector pass per count, the other lanes carried
//! along unchanged). Before `t_on` the plants run open loop through the held-interval lane
//! stepper. So every outcome is bit-for-bit the run alone. A batch needs the same controller,
//! model, reference, limits, duration, `t_on` and longest step in every lane, and no parameter
//! cycling; otherwise the runs go alone.

use crate::closed_loop::{
    Actuation, CONTINUOUS_SAMPLE, Recorder, RunOutcome, Sample, Scenario, actuation, failure_time,
    initial_state, measurement,
};
use crate::controller::{AnyController, Controller, ControllerState, Measurement};
use crate::digital::Converter;
use crate::disturbance::Disturbance;
use crate::integrator::{Exponential, Rhs, rk4_step_from};
use crate::kernel::PlantKernel;
use crate::lane_stepper::{Lane, LaneStepper};
use crate::lanes::{F4, LANES, Real};
use crate::plant::{P1, P2, V, X};
use crate::reference::{RefPoint, Trajectory};
use crate::stepper::{F_HAT, INTEGRAL, STATE_LEN, StepFailure, Stepper};
use crate::units::mbar_gauge_to_pa;

/// One lane's run.
struct Run<'a> {
    scenario: &'a Scenario,
    stepper: Stepper,
    y: [f64; STATE_LEN],
    rec: Recorder,
    rest: [f64; 2],
    active: bool,
    outcome: Option<RunOutcome>,
}

/// What all lanes share.
struct Shared<'a> {
    ctrl: AnyController,
    act: Actuation,
    trajectory: &'a Trajectory,
    exact_damping: bool,
    kernel: PlantKernel<F4>,
    /// `c/M` of each lane's plant, 1/s (the stability rule, where the law leaves that mode
    /// explicit).
    damping_rate: F4,
    /// The stiff mode each lane's ETDRK4 steps treat exactly: `−c/M` where the law leaves the
    /// damping to the plant, 0 where it cancels it (as `Stepper::full_step`).
    lambda: [f64; LANES],
    /// Coefficients of whole chunks and of sub-steps (each repeats step after step).
    coefficients: Option<Exponential<F4>>,
    sub_coefficients: Option<Exponential<F4>>,
    disturbances: [&'a Disturbance; LANES],
    shared_disturbance: bool,
}

/// The lanes' closed-loop rates: the controllers' stage and the plants' rates.
struct ClosedLanes<'a, 'b> {
    shared: &'b Shared<'a>,
    side: f64,
    /// The reference and the disturbances at the last stage time (the two middle stages share
    /// theirs): the same functions of the time, so remembering them changes no bit.
    last: Option<(f64, RefPoint, F4)>,
}

impl<'a, 'b> ClosedLanes<'a, 'b> {
    fn new(shared: &'b Shared<'a>, side: f64) -> Self {
        Self {
            shared,
            side,
            last: None,
        }
    }

    /// The reference and the lanes' disturbances at `tt`.
    #[inline(always)]
    fn inputs(&mut self, tt: f64) -> (RefPoint, F4) {
        if let Some((t, r, fd)) = self.last
            && t == tt
        {
            return (r, fd);
        }
        let sh = self.shared;
        let r = sh.trajectory.at_on_side(tt, self.side);
        let fd = if sh.shared_disturbance {
            F4::splat(sh.disturbances[0].at(tt))
        } else {
            F4::from_fn(|i| sh.disturbances[i].at(tt))
        };
        self.last = Some((tt, r, fd));
        (r, fd)
    }
}

impl ClosedLanes<'_, '_> {
    /// The set points, their clamp flag and the rates at `(tt, s)`.
    #[inline(always)]
    fn evaluate(&mut self, tt: f64, s: &[F4; STATE_LEN]) -> ([F4; 2], F4, [F4; STATE_LEN]) {
        let (r, fd) = self.inputs(tt);
        let sh = self.shared;
        let m = Measurement {
            x: s[X],
            xdot: s[V],
            p1: s[P1],
            p2: s[P2],
        };
        let (sp, flag, dz) = sh.ctrl.stage(&m, &r, [s[F_HAT], s[INTEGRAL]], &sh.act);
        let d = sh.kernel.rates(&[s[X], s[V], s[P1], s[P2]], sp, fd);
        let zero = F4::splat(0.0);
        (sp, flag, [d[0], d[1], d[2], d[3], zero, zero, dz[0], dz[1]])
    }
}

impl Rhs<F4, STATE_LEN> for ClosedLanes<'_, '_> {
    #[inline(always)]
    fn rates(&mut self, tt: f64, s: &[F4; STATE_LEN]) -> [F4; STATE_LEN] {
        self.evaluate(tt, s).2
    }
}

/// Runs up to [`LANES`] continuous-time scenarios in lockstep; each outcome is bit-for-bit that
/// of the run alone. `None` when they cannot share a batch (see the module docs).
pub(crate) fn run_continuous_lanes(scenarios: &[&Scenario]) -> Option<Vec<RunOutcome>> {
    let used = scenarios.len();
    assert!(
        (1..=LANES).contains(&used),
        "1 to {LANES} scenarios per batch"
    );
    if !crate::lanes::available() {
        return None;
    }
    let s0 = scenarios[0];
    let ctrl = s0.controller.build(&s0.model);
    let dt = CONTINUOUS_SAMPLE;
    let alike = |s: &&Scenario| {
        s.duration == s0.duration
            && s.t_on == s0.t_on
            && s.plant_step(dt) == s0.plant_step(dt)
            && s.cycling == 0.0
            && s.trajectory == s0.trajectory
            && s.controller.build(&s.model) == ctrl
            && s.p_min_mbar == s0.p_min_mbar
            && s.p_max_mbar == s0.p_max_mbar
            && s.plant.p_atm == s0.plant.p_atm
    };
    if !scenarios.iter().all(alike) {
        return None;
    }
    let pick = |i: usize| scenarios[i.min(used - 1)];
    let mut runs: [Run; LANES] = std::array::from_fn(|i| {
        let s = pick(i);
        let n = (s.duration / dt).round() as usize;
        Run {
            scenario: s,
            stepper: Stepper::new(&s.plant, s.cycling, s.plant_step(dt), 0.0),
            y: initial_state(s),
            rec: Recorder::new(s, dt, n as f64 * dt),
            rest: [mbar_gauge_to_pa(s.p_rest_mbar, s.plant.p_atm); 2],
            active: i < used,
            outcome: None,
        }
    });
    let disturbances = std::array::from_fn(|i| &pick(i).disturbance);
    let mut held = LaneStepper::new(std::array::from_fn(|i| &runs[i].stepper), disturbances)?;
    let mut shared = Shared {
        ctrl,
        act: actuation(s0, Converter::new(0, 1.0)),
        trajectory: &s0.trajectory,
        exact_damping: !ctrl.cancels_damping(),
        kernel: PlantKernel::lanes(&std::array::from_fn(|i| *runs[i].stepper.kernel())),
        damping_rate: F4::from_fn(|i| -runs[i].stepper.damping_rate()),
        lambda: std::array::from_fn(|i| {
            if ctrl.cancels_damping() {
                0.0
            } else {
                runs[i].stepper.damping_rate()
            }
        }),
        coefficients: None,
        sub_coefficients: None,
        disturbances,
        shared_disturbance: disturbances.iter().all(|d| *d == disturbances[0]),
    };
    let n = (s0.duration / dt).round() as usize;
    let on_index = ((s0.t_on / dt) - 1e-9).ceil().max(0.0) as usize;
    for j in 0..=n {
        if !runs.iter().any(|r| r.active) {
            break;
        }
        let t = j as f64 * dt;
        let closed = j >= on_index;
        if j == on_index {
            for r in &mut runs {
                r.y[F_HAT] = 0.0;
                r.y[INTEGRAL] = 0.0;
            }
        }
        if closed {
            // SAFETY: compiled for AVX2, which this CPU has (`lanes::available` above).
            #[allow(unused_unsafe)]
            unsafe {
                closed_interval(&mut runs, &mut shared, t, j < n)
            };
        } else if j < n {
            // Samples before `t_on` enter no metric.
            advance_held(&mut runs, &mut held, t, t + dt);
        }
        if j == n {
            break;
        }
    }
    for r in runs.iter_mut().filter(|r| r.active) {
        r.outcome = Some(r.rec.outcome(None, n as f64 * dt, &r.stepper));
    }
    Some(
        runs.into_iter()
            .take(used)
            .map(|r| r.outcome.expect("every lane ends"))
            .collect(),
    )
}

/// The samples at `t` of every active lane in closed loop, from the lanes' `evaluation` at
/// `(t, y)` (the command on the side of the next step's first stage, as the run alone computes
/// it).
#[inline(always)]
fn record_closed_samples(
    runs: &mut [Run; LANES],
    sh: &Shared,
    t: f64,
    evaluation: &([F4; 2], F4, [F4; STATE_LEN]),
) {
    let xd = sh.trajectory.at(t).x;
    let (sp, flag, _) = evaluation;
    for (i, r) in runs.iter_mut().enumerate().filter(|(_, r)| r.active) {
        let y = r.y;
        let z = ControllerState {
            f_hat: y[F_HAT],
            integral: y[INTEGRAL],
        };
        let sample = Sample {
            t,
            x: y[X],
            xdot: y[V],
            xd,
            p1: y[P1],
            p2: y[P2],
            p1_cmd: sp[0].lane(i),
            p2_cmd: sp[1].lane(i),
            fd_hat: sh.ctrl.disturbance_estimate(&measurement(&y), &z),
        };
        r.rec.push(&sample, flag.lane(i) > 0.5);
    }
}

/// The lanes' states as vectors.
#[inline(always)]
fn gather(runs: &[Run; LANES]) -> [F4; STATE_LEN] {
    // A loop, not `array::from_fn`: that one was kept out of line, outside the AVX2 code.
    let mut y = [F4::splat(0.0); STATE_LEN];
    for (j, v) in y.iter_mut().enumerate() {
        *v = F4::from_fn(|i| runs[i].y[j]);
    }
    y
}

/// The closed-loop sample at `t` and, when `advance`, the interval `[t, t + 1 ms]`: the first
/// step's first stage is the sample's evaluation where both ask for the same side (one chunk,
/// one step), as the run alone remembers it.
#[cfg_attr(target_arch = "x86_64", target_feature(enable = "avx2"))]
fn closed_interval(runs: &mut [Run; LANES], sh: &mut Shared, t: f64, advance: bool) {
    let dt = CONTINUOUS_SAMPLE;
    let t1 = t + dt;
    let side = t + 0.5 * (t1 - t);
    let y = gather(runs);
    let evaluation = ClosedLanes::new(sh, side).evaluate(t, &y);
    record_closed_samples(runs, sh, t, &evaluation);
    if advance {
        advance_closed(runs, sh, t, t1, (side, evaluation.2));
    }
}

/// Ends lane `r` at the failure `f` of the interval that starts at `t`.
fn fail(r: &mut Run, f: StepFailure, t: f64) {
    r.outcome = Some(r.rec.outcome(Some(failure_time(f)), t, &r.stepper));
    r.active = false;
}

/// `[t0, t1]` open loop under the calibration set points (before `t_on`).
fn advance_held(runs: &mut [Run; LANES], held: &mut LaneStepper, t0: f64, t1: f64) {
    let mut it = runs.iter_mut();
    let mut lanes: [Lane; LANES] = std::array::from_fn(|_| {
        let r = it.next().expect("LANES runs");
        Lane {
            stepper: &mut r.stepper,
            y: &mut r.y,
            sp: r.rest,
            disturbance: &r.scenario.disturbance,
            active: r.active,
        }
    });
    let failures = held.advance(&mut lanes, t0, t1, false);
    for (r, f) in runs.iter_mut().zip(failures) {
        if let Some(f) = f {
            fail(r, f, t0);
        }
    }
}

/// `[t0, t1]` in closed loop, the lanes together where they agree on the sub-steps; `known` is
/// the lanes' rates at `(t0, y)` on the side it names.
#[inline(always)]
fn advance_closed(
    runs: &mut [Run; LANES],
    sh: &mut Shared,
    t0: f64,
    t1: f64,
    known: (f64, [F4; STATE_LEN]),
) {
    let lead = runs.iter().position(|r| r.active).expect("an active lane");
    let (chunks, chunk) = runs[lead].stepper.chunks(t0, t1);
    for c in 0..chunks {
        let start = t0 + c as f64 * chunk;
        // Each lane's stability sub-steps; lanes that agree step together, one group per count
        // (almost always a single group).
        let mut counts = stability_substeps(runs, sh, chunk);
        // A lane too stiff to follow fails as it does alone ([`Stepper::check_substeps`]).
        for (r, n) in runs.iter_mut().zip(counts.iter_mut()) {
            if let Some(m) = *n
                && let Err(f) = Stepper::check_substeps(chunk, m, start)
            {
                fail(r, f, t0);
                *n = None;
            }
        }
        let mut done = [false; LANES];
        for i in 0..LANES {
            let Some(n) = counts[i].filter(|_| !done[i]) else {
                continue;
            };
            let members: [bool; LANES] = std::array::from_fn(|l| !done[l] && counts[l] == Some(n));
            for (d, m) in done.iter_mut().zip(members) {
                *d |= m;
            }
            let known = (c == 0).then_some(&known);
            steps_together(runs, sh, members, start, chunk / n as f64, n, known, t0);
        }
        if !runs.iter().any(|r| r.active) {
            return;
        }
    }
}

/// Each active lane's stability sub-steps for `chunk` ([`Stepper::stability_substeps`], the
/// stiffness and `√(k/M) + c/M` for the four plants at once, the same operations).
#[inline(always)]
fn stability_substeps(runs: &[Run; LANES], sh: &Shared, chunk: f64) -> [Option<usize>; LANES] {
    let y = gather(runs);
    let k = sh.kernel.stiffness(&[y[X], y[V], y[P1], y[P2]]);
    let mut rho = (k * sh.kernel.inv_mass()).sqrt();
    if !sh.exact_damping {
        rho = rho + sh.damping_rate;
    }
    let rho = rho.to_array();
    std::array::from_fn(|i| {
        let r = &runs[i];
        r.active.then(|| r.stepper.substeps_for(chunk, rho[i]))
    })
}

/// `n` steps of `h` from `start` of the lanes in `members` (the others are carried along
/// unchanged); `known` is the rates at `(start, y)` on the side it names, if known. A lane that
/// fails ends at the interval start `t0`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn steps_together(
    runs: &mut [Run; LANES],
    sh: &mut Shared,
    members: [bool; LANES],
    start: f64,
    h: f64,
    n: usize,
    known: Option<&(f64, [F4; STATE_LEN])>,
    t0: f64,
) {
    let slot = if n == 1 {
        &mut sh.coefficients
    } else {
        &mut sh.sub_coefficients
    };
    let coef = LaneStepper::coefficients(&sh.lambda, slot, h);
    for k in 0..n {
        let t = start + k as f64 * h;
        let y = gather(runs);
        let side = t + 0.5 * h;
        let mut rhs = ClosedLanes::new(sh, side);
        let first = match known {
            Some((s, rates)) if k == 0 && *s == side => *rates,
            _ => rhs.rates(t, &y),
        };
        let out = rk4_step_from::<F4, STATE_LEN, V>(&mut rhs, t, &y, first, &coef);
        for (i, r) in runs.iter_mut().enumerate() {
            if !(members[i] && r.active) {
                continue;
            }
            for (slot, v) in r.y.iter_mut().zip(&out) {
                *slot = v.lane(i);
            }
            if let Err(f) = r.stepper.finish_step(&mut r.y, t + h, true) {
                fail(r, f, t0);
            }
        }
        if !(0..LANES).any(|i| members[i] && runs[i].active) {
            // Every member failed: the rest of the sub-steps would change nothing.
            break;
        }
    }
}
