//! The sampled loop of MODEL.md §5, one control period at a time.
//!
//! At `t_k = k T_s` the controller reads quantized, noisy measurements, estimates the velocity
//! by the (optionally low-passed) first difference, computes its set points with the current
//! `F̂`, then advances its states by one step of `T_s`; the set points are clamped, pass the
//! DAC, wait the latency (plus the regulators' dead time) and are held until the next update.
//! The plant is integrated between updates, switching set points as they arrive.
//!
//! [`DigitalLoop`] holds everything that carries over from one period to the next but the
//! plant's stepper, so that the loop can be run (one run, or four in lockstep: the same driver
//! over the lane type, [`crate::numeric::stepper::Lockstep`], so a batch is the runs alone by
//! construction) and also linearised over a period
//! ([`crate::analysis::sampled_stability`]): in its *small-signal* form the sensors are exact and the
//! clamps and the DAC are left out (quantizers have zero slope almost everywhere, which would
//! hide the feedback).

mod update;

use std::collections::VecDeque;

use update::{Sensors, update_lanes};

use crate::random::normals::Normals;
use crate::random::rng::seeded;

use crate::controller::observer::ObserverDiscretization;
use crate::controller::{AnyController, ControllerState, Measurement};
use crate::model::flow::InverseOfRatio;
use crate::model::plant::{P1, P2, V, X};
use crate::model::units::mbar_gauge_to_pa;
use crate::numeric::lanes::{F4, LANES, Lanes};
use crate::numeric::stepper::{LanePlant, Lockstep, R1, R2, STATE_LEN, StepFailure, Stepper};
use crate::run::closed_loop::{
    Actuation, Recorder, RunOutcome, Sample, Scenario, actuation, initial_state,
};
use crate::run::digital::{Converter, DigitalSettings};
use crate::run::reference::RefPoint;

/// The digital loop between two updates: plant, held and pending set points, controller states
/// and the velocity estimator's memory.
#[derive(Debug)]
pub struct DigitalLoop<'a> {
    scenario: &'a Scenario,
    ctrl: AnyController,
    ts: f64,
    delay: f64,
    filter: f64,
    observer: ObserverDiscretization,
    regulator_tau: f64,
    act: Actuation,
    /// Set points before `t_on` (calibration pressure through the DAC).
    rest: [f64; 2],
    sensors: Sensors,
    small_signal: bool,
    /// Update index k: the next update happens at `k T_s`.
    pub k: usize,
    /// Plant, regulators (and unused controller slots).
    pub y: [f64; STATE_LEN],
    /// Set points acting now, Pa absolute.
    pub applied: [f64; 2],
    /// Set points waiting for their time of application.
    pub pending: VecDeque<(f64, [f64; 2])>,
    /// Controller states.
    pub z: ControllerState,
    /// Previous position measurement (none before the first update), m.
    pub x_prev: Option<f64>,
    /// Velocity estimate, m/s.
    pub v_hat: f64,
}

impl<'a> DigitalLoop<'a> {
    /// The loop of `s` at rest before its first update; `small_signal` as in the module docs.
    pub fn new(s: &'a Scenario, d: &DigitalSettings, small_signal: bool) -> Self {
        let dac = if small_signal {
            Converter::new(0, 1.0)
        } else {
            Converter::new(d.dac_bits, d.dac_range)
        };
        let act = actuation(s, dac);
        let p_atm = s.plant.p_atm;
        let (rest, _) = act.output([mbar_gauge_to_pa(s.p_rest_mbar, p_atm); 2]);
        Self {
            scenario: s,
            ctrl: s.controller.build(&s.model),
            ts: d.ts,
            delay: d.latency + d.regulator_dead_time,
            filter: d.ts / (d.velocity_filter + d.ts),
            observer: d.observer,
            regulator_tau: d.regulator_tau,
            act,
            rest,
            sensors: Sensors {
                position_step: d.position_step,
                position_noise: d.position_noise,
                pressure: Converter::new(d.pressure_bits, d.pressure_range),
                pressure_noise: d.pressure_noise,
                p_atm,
                normals: Normals::new(seeded(s.seed)),
                exact: small_signal,
            },
            small_signal,
            k: 0,
            y: initial_state(s),
            applied: rest,
            pending: VecDeque::new(),
            z: ControllerState::default(),
            x_prev: None,
            v_hat: 0.0,
        }
    }

    /// Time of the next update, s.
    pub fn t(&self) -> f64 {
        self.k as f64 * self.ts
    }

    /// The controller of the loop.
    pub fn controller(&self) -> &AnyController {
        &self.ctrl
    }

    /// Whether the controller is running at the next update.
    pub fn closed(&self) -> bool {
        self.t() >= self.scenario.t_on - 1e-9
    }

    /// The set points of the controller for measurement `m` and reference `r` at the next
    /// update, after the clamps and the DAC (none of them in small-signal form), and whether a
    /// clamp acted.
    pub fn output(&self, m: &Measurement, r: &RefPoint) -> ([f64; 2], bool) {
        let raw = self
            .ctrl
            .raw_set_points(m, r, [self.z.f_hat, self.z.integral]);
        if self.small_signal {
            (raw, false)
        } else {
            self.act.output(raw)
        }
    }

    /// The update at `t_k`: measures, estimates the velocity, computes and queues the set
    /// points, advances the controller's states. Returns the sample and whether a clamp acted.
    pub fn update(&mut self) -> (Sample, bool) {
        update_lanes::<f64, 1>(&mut [self], &[true])[0].expect("an active lane")
    }

    /// Whether `other`'s update computes as this one's (the same controller, reference,
    /// sensors, clamps and DAC, at the same update), so that the two run it in one pass of
    /// [`update_lanes`].
    fn shares_update(&self, other: &DigitalLoop) -> bool {
        self.ctrl == other.ctrl
            && self.scenario.trajectory == other.scenario.trajectory
            && self.scenario.t_on == other.scenario.t_on
            && self.act == other.act
            && self.sensors.reads_as(&other.sensors)
            && (
                self.ts,
                self.delay,
                self.filter,
                self.observer,
                self.small_signal,
                self.k,
            ) == (
                other.ts,
                other.delay,
                other.filter,
                other.observer,
                other.small_signal,
                other.k,
            )
            && self.x_prev.is_some() == other.x_prev.is_some()
    }

    /// How the plant of this loop is integrated ([`Stepper`], or one lane of a batch).
    pub fn lane_plant(&self) -> LanePlant<'a> {
        let s = self.scenario;
        LanePlant {
            plant: &s.plant,
            cycling: s.cycling,
            max_step: s.plant_step(self.ts),
            regulator_tau: self.regulator_tau,
            disturbance: &s.disturbance,
        }
    }

    /// A stepper for this loop's plant, to [`Self::integrate`] with.
    pub fn stepper(&self) -> Stepper<'a> {
        Stepper::try_new([self.lane_plant()]).expect("one run can always be stepped")
    }

    /// Integrates the plant with `stepper` (made by [`Self::stepper`]) to the next update,
    /// switching set points as they arrive; a stroke-end contact fails when `contact_fails`.
    pub fn integrate(
        &mut self,
        stepper: &mut Stepper,
        contact_fails: bool,
    ) -> Result<(), StepFailure> {
        let failed = f64::vectorized(
            #[inline(always)]
            || integrate_lanes(&mut [self], stepper, &mut [true], contact_fails),
        );
        match failed[0] {
            Some(f) => Err(f),
            None => Ok(()),
        }
    }

    /// Whether the regulators have a lag (their outputs are states).
    pub fn has_regulator_lag(&self) -> bool {
        self.regulator_tau > 0.0
    }

    /// Indices of `y` that carry state between periods.
    pub fn plant_slots(&self) -> Vec<usize> {
        let mut v = vec![X, V, P1, P2];
        if self.has_regulator_lag() {
            v.extend([R1, R2]);
        }
        v
    }

    /// Applies the set points whose time has come by `t_now`.
    fn apply_pending(&mut self, t_now: f64) {
        while let Some(&(t_apply, next)) = self.pending.front() {
            if t_apply <= t_now + 1e-12 {
                self.applied = next;
                self.pending.pop_front();
            } else {
                break;
            }
        }
    }

    /// Where the current held interval ends: the next set point's arrival or `t_next`.
    fn interval_end(&self, t_next: f64) -> f64 {
        match self.pending.front() {
            Some(&(t_apply, _)) if t_apply < t_next - 1e-12 => t_apply,
            _ => t_next,
        }
    }
}

/// Runs `s` in digital time, calling `on_sample` at every update.
pub(crate) fn run_digital_alone(
    s: &Scenario,
    d: &DigitalSettings,
    mut on_sample: impl FnMut(&Sample),
) -> RunOutcome {
    let [out] = run_digital::<f64, 1>(&[s], 1, d, |_, sample| on_sample(sample))
        .expect("one run can always be stepped");
    out.expect("the run ends")
}

/// Runs up to [`LANES`] scenarios with the same digital settings, duration and `t_on` in
/// lockstep: the driver of [`run_digital_alone`] with four lanes, so each outcome is that of
/// the run alone. `None` when the plants cannot step together (cycling, different longest
/// steps) or the CPU cannot run a batch.
pub(crate) fn run_digital_batch(
    scenarios: &[&Scenario],
    d: &DigitalSettings,
) -> Option<Vec<RunOutcome>> {
    let used = scenarios.len();
    assert!(
        (1..=LANES).contains(&used),
        "1 to {LANES} scenarios per batch"
    );
    let s0 = scenarios[0];
    assert!(
        scenarios
            .iter()
            .all(|s| s.duration == s0.duration && s.t_on == s0.t_on),
        "a batch shares its duration and t_on"
    );
    // Unused lanes repeat the last run and are never active.
    let lanes: [&Scenario; LANES] = std::array::from_fn(|i| scenarios[i.min(used - 1)]);
    let out = run_digital::<F4, LANES>(&lanes, used, d, |_, _| {})?;
    Some(
        out.into_iter()
            .take(used)
            .map(|o| o.expect("every run ends"))
            .collect(),
    )
}

/// The runs of `scenarios` (the first `used`; the others are never active and have no outcome)
/// in lockstep, `on_sample(lane, sample)` at every update.
fn run_digital<T: Lanes<W> + InverseOfRatio, const W: usize>(
    scenarios: &[&Scenario; W],
    used: usize,
    d: &DigitalSettings,
    mut on_sample: impl FnMut(usize, &Sample),
) -> Option<[Option<RunOutcome>; W]> {
    let n = (scenarios[0].duration / d.ts).round() as usize;
    let mut loops: [DigitalLoop; W] = scenarios.map(|s| DigitalLoop::new(s, d, false));
    let mut stepper = Lockstep::<T, W>::try_new(loops.each_ref().map(|lp| lp.lane_plant()))?;
    let mut recorders: [Recorder; W] = scenarios.map(|s| Recorder::new(s, d.ts, n as f64 * d.ts));
    let mut active: [bool; W] = std::array::from_fn(|i| i < used);
    let mut outcomes: [Option<RunOutcome>; W] = [None; W];
    // Every active lane is at the same update; `lead` is one of them.
    // Lanes that share their update (in a study's batches, always) make it in one pass.
    let shared = loops.iter().all(|lp| lp.shares_update(&loops[0]));
    // The whole loop compiled for the lanes' instructions (AVX2 with `F4`, the widest build
    // with `f64`), so that the update, the steps and the recorders inline into one another
    // instead of each interval calling into two vectorized functions.
    T::vectorized(
        #[inline(always)]
        || {
            while let Some(lead) = (0..W).find(|&i| active[i]) {
                let closed = loops[lead].closed();
                let updates = if shared {
                    update_lanes::<T, W>(&mut loops.each_mut(), &active)
                } else {
                    std::array::from_fn(|i| active[i].then(|| loops[i].update()))
                };
                for (i, update) in updates.iter().enumerate() {
                    let Some((sample, clamped)) = update else {
                        continue;
                    };
                    on_sample(i, sample);
                    if closed {
                        recorders[i].push(sample, *clamped);
                    }
                }
                if loops[lead].k == n {
                    break;
                }
                let t = loops[lead].t();
                let failures =
                    integrate_lanes(&mut loops.each_mut(), &mut stepper, &mut active, closed);
                for (i, f) in failures.into_iter().enumerate() {
                    if let Some(f) = f {
                        outcomes[i] =
                            Some(recorders[i].outcome(Some(f.time()), t, stepper.counters(i)));
                    }
                }
            }
        },
    );
    for i in (0..W).filter(|&i| active[i]) {
        outcomes[i] = Some(recorders[i].outcome(None, n as f64 * d.ts, stepper.counters(i)));
    }
    Some(outcomes)
}

/// [`DigitalLoop::integrate`] of the active lanes at once (every lane at the same update,
/// with set points arriving at the same times); returns each lane's failure. Called inside
/// [`Lanes::vectorized`].
#[inline(always)]
fn integrate_lanes<T: Lanes<W>, const W: usize>(
    loops: &mut [&mut DigitalLoop; W],
    stepper: &mut Lockstep<T, W>,
    active: &mut [bool; W],
    contact_fails: bool,
) -> [Option<StepFailure>; W] {
    let lead = (0..W).find(|&i| active[i]).expect("an active lane");
    let t = loops[lead].t();
    let t_next = t + loops[lead].ts;
    let mut failures = [None; W];
    let mut t_now = t;
    loop {
        for i in (0..W).filter(|&i| active[i]) {
            loops[i].apply_pending(t_now);
        }
        let t_stop = loops[lead].interval_end(t_next);
        let sp = loops.each_ref().map(|lp| lp.applied);
        let mut ys = loops.each_mut().map(|lp| &mut lp.y);
        let failed =
            stepper.advance_held_vectorized(&mut ys, &sp, active, t_now, t_stop, contact_fails);
        for (slot, f) in failures.iter_mut().zip(failed) {
            if f.is_some() {
                *slot = f;
            }
        }
        t_now = t_stop;
        if t_stop >= t_next - 1e-12 || !active.iter().any(|&a| a) {
            break;
        }
    }
    for (lp, _) in loops.iter_mut().zip(*active).filter(|(_, a)| *a) {
        lp.k += 1;
    }
    failures
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::analysis::metrics::RunStatus;
    use crate::controller::observer::ObserverDiscretization;
    use crate::numeric::lanes::Portable4;
    use crate::run::closed_loop::TimeMode;
    use crate::run::disturbance::Disturbance;

    /// Lanes of one controller, reference and sensors (a study's batch: plants, noise seeds and
    /// disturbances differ) share their update ([`DigitalLoop::shares_update`]) and make it in
    /// one pass over the lanes ([`update_lanes`]); each lane's outcome and every sample is
    /// that of its run alone, bit for bit: for each law, with sensor noise, a latency, a
    /// filtered velocity, both observer discretizations, clamps acting and a failing lane.
    fn shared_updates_equal_runs_alone<T: Lanes<LANES> + InverseOfRatio>() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/paper_rig.toml");
        let study = crate::config::study::Study::from_path(&path).unwrap();
        let mut clamped = 0;
        for c in 0..3 {
            for variant in 0..2 {
                let lanes: Vec<Scenario> = (0..LANES)
                    .map(|k| {
                        let mut s = study.scenario(c);
                        let f = 1.0 + 0.04 * (k as f64 - 1.5);
                        s.plant.mass *= f;
                        s.plant.kappa1 /= f;
                        s.seed = 7 + k as u64;
                        if let TimeMode::Digital(d) = &mut s.time {
                            d.position_noise = 0.004;
                            d.pressure_noise = 0.4;
                            d.latency = 0.004 * variant as f64;
                            d.velocity_filter = 0.01 * variant as f64;
                            if variant == 1 {
                                d.observer = ObserverDiscretization::Exact;
                            }
                        }
                        if k == 3 {
                            // Pushed against a stroke end: this lane fails, alone and here.
                            s.disturbance = Disturbance::Constant(600.0);
                        }
                        s
                    })
                    .collect();
                let TimeMode::Digital(d) = lanes[0].time else {
                    panic!("a digital study")
                };
                let refs: [&Scenario; LANES] = std::array::from_fn(|i| &lanes[i]);
                let loops = refs.map(|s| DigitalLoop::new(s, &d, false));
                assert!(loops.iter().all(|lp| lp.shares_update(&loops[0])));
                let mut samples: Vec<Vec<Sample>> = vec![Vec::new(); LANES];
                let out =
                    run_digital::<T, LANES>(&refs, LANES, &d, |i, s| samples[i].push(*s)).unwrap();
                let mut statuses = Vec::new();
                for (i, s) in lanes.iter().enumerate() {
                    let mut alone_samples = Vec::new();
                    let alone = run_digital_alone(s, &d, |s| alone_samples.push(*s));
                    assert_eq!(format!("{alone:?}"), format!("{:?}", out[i].unwrap()));
                    assert_eq!(format!("{alone_samples:?}"), format!("{:?}", samples[i]));
                    clamped += usize::from(alone.clamp_share > 0.0);
                    statuses.push(alone.status);
                }
                assert_eq!(statuses[3], RunStatus::Diverged, "{statuses:?}");
                assert!(statuses[..3].iter().all(|s| *s != RunStatus::Diverged));
            }
        }
        assert!(clamped > 0, "no run clamped its set points");
    }

    #[test]
    fn shared_updates_equal_runs_alone_on_any_cpu() {
        shared_updates_equal_runs_alone::<Portable4>();
    }

    #[test]
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: batches run alone, so lane i == run alone would compare a run with itself"
    )]
    fn shared_updates_in_vector_lanes_equal_runs_alone() {
        crate::numeric::lanes::require_batches();
        shared_updates_equal_runs_alone::<F4>();
    }

    /// Lanes with different controllers do not share their update: each makes its own, and
    /// is still its run alone (`portable_lanes_equal_runs_alone_on_any_cpu` runs them).
    #[test]
    fn different_controllers_do_not_share_an_update() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/paper_rig.toml");
        let study = crate::config::study::Study::from_path(&path).unwrap();
        let (a, b) = (study.scenario(0), study.scenario(1));
        let TimeMode::Digital(d) = a.time else {
            panic!("a digital study")
        };
        let (la, lb) = (
            DigitalLoop::new(&a, &d, false),
            DigitalLoop::new(&b, &d, false),
        );
        assert!(la.shares_update(&DigitalLoop::new(&a, &d, false)));
        assert!(!la.shares_update(&lb));
    }

    /// The batch's bookkeeping (one pass per sub-step count, failing lanes, idle lanes) on any
    /// CPU: four lanes of the portable lane type, which needs no AVX2, give each run's outcome
    /// bit for bit.
    #[test]
    fn portable_lanes_equal_runs_alone_on_any_cpu() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/paper_rig.toml");
        let study = crate::config::study::Study::from_path(&path).unwrap();
        let mut scenarios = Vec::new();
        for k in 0..3 {
            for c in 0..3 {
                let mut s = study.scenario(c);
                let f = 1.0 + 0.03 * (k as f64 - 1.0);
                s.plant.mass *= f;
                s.plant.damping /= f;
                if k == 2 {
                    // Against a stroke end: sub-steps that differ from lane to lane, a divergence.
                    s.disturbance = Disturbance::Constant(60.0);
                }
                scenarios.push(s);
            }
        }
        // Then the same with a regulator lag (the whole state's steps).
        let lagged: Vec<Scenario> = scenarios
            .iter()
            .map(|s| {
                let mut s = s.clone();
                if let TimeMode::Digital(d) = &mut s.time {
                    d.regulator_tau = 0.02;
                }
                s
            })
            .collect();
        let mut statuses = Vec::new();
        // 4 + 4 + 1 of each: the second batch mixes pushed and free plants, the last has idle
        // lanes.
        for group in scenarios.chunks(LANES).chain(lagged.chunks(LANES)) {
            let TimeMode::Digital(d) = group[0].time else {
                panic!("a digital study")
            };
            let lanes: [&Scenario; LANES] = std::array::from_fn(|i| &group[i.min(group.len() - 1)]);
            let out = run_digital::<Portable4, LANES>(&lanes, group.len(), &d, |_, _| {}).unwrap();
            for (i, s) in group.iter().enumerate() {
                let alone = run_digital_alone(s, &d, |_| {});
                assert_eq!(format!("{alone:?}"), format!("{:?}", out[i].unwrap()));
                statuses.push((alone.status, alone.steps));
            }
            assert!(
                out[group.len()..].iter().all(Option::is_none),
                "idle lanes have no outcome"
            );
        }
        assert!(
            statuses.iter().any(|s| s.0 == RunStatus::Diverged),
            "{statuses:?}"
        );
        assert!(
            statuses.iter().any(|s| s.0 == RunStatus::Ok),
            "{statuses:?}"
        );
        // The pushed runs took extra sub-steps: lanes of one batch stepped apart.
        assert!(
            statuses[4..8].iter().any(|s| s.1 != statuses[4].1),
            "{statuses:?}"
        );
    }
}
