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
//!
//! The two drivers, one per time mode, are `continuous` and [`crate::run::digital_loop`], each
//! written once over the lane type ([`crate::numeric::lanes`]): [`simulate`] runs one scenario with
//! width 1, [`simulate_batch`] four at a time with width 4, the same code.

use crate::analysis::classify::{ClassifySettings, Oscillation, OscillationDetector};
use crate::analysis::metrics::{Metrics, MetricsAccumulator, RunStatus};
use crate::controller::{ControllerSpec, Measurement};
use crate::model::params::Plant;
use crate::model::plant::{P1, P2, V, X};
use crate::model::units::{PA_PER_MBAR, m_to_mm, mbar_gauge_to_pa, pa_to_mbar_gauge};
use crate::numeric::lanes::Real;
use crate::numeric::stepper::{R1, R2, STATE_LEN};
use crate::run::digital::{Converter, DigitalSettings};
use crate::run::disturbance::Disturbance;
use crate::run::reference::Trajectory;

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
    /// [`crate::numeric::step_rule::automatic_step`], unless `fixed_step`.
    pub step: f64,
    /// Take `step` as it is, beyond the automatic step (for studies of the integrator itself).
    pub fixed_step: bool,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Thresholds of the oscillating / saturated classification.
    pub classify: ClassifySettings,
}

impl Scenario {
    /// The frequencies at which the study forces the loop periodically, Hz: a `sine`
    /// reference's and a `sine` disturbance's ([`crate::analysis::classify`] removes their harmonics).
    pub fn forcing_hz(&self) -> Vec<f64> {
        let mut f = Vec::new();
        if let Trajectory::Sine { frequency, .. } = self.trajectory {
            f.push(frequency);
        }
        if let Disturbance::Sine { frequency, .. } = self.disturbance {
            f.push(frequency);
        }
        f
    }

    /// The integrator's longest step for intervals of `interval` seconds (the control period or
    /// the continuous sampling): the shorter of the interval, `step` and, unless `fixed_step`,
    /// the step the flow laws allow ([`crate::numeric::step_rule::automatic_step`]).
    pub fn plant_step(&self, interval: f64) -> f64 {
        let step = if self.fixed_step {
            self.step
        } else {
            self.step.min(crate::numeric::step_rule::automatic_step(
                &self.plant,
                &self.model,
            ))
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
#[derive(Debug, Clone, Copy, PartialEq)]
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
        self.output_lanes(raw)
    }

    /// Clamps to `[P_min, P_max]` and passes the DAC (an ideal one passes the value as it is);
    /// returns the set points and whether a clamp acted.
    #[inline(always)]
    pub(crate) fn output(&self, raw: [f64; 2]) -> ([f64; 2], bool) {
        let (out, flag) = self.output_lanes(raw);
        (out, flag > 0.5)
    }

    /// [`Self::output`] for one run or one per lane: the set points, and 1 where a clamp acted
    /// (or a set point is NaN), else 0.
    #[inline(always)]
    pub(crate) fn output_lanes<T: Real>(&self, raw: [T; 2]) -> ([T; 2], T) {
        let (lo, hi) = (T::splat(self.lo), T::splat(self.hi));
        let (c1, f1) = clamp_one(raw[0], lo, hi);
        let (c2, f2) = clamp_one(raw[1], lo, hi);
        ([self.dac(c1), self.dac(c2)], f1.max(f2))
    }

    /// A clamped set point through the DAC, in mbar gauge (an ideal one passes it as it is).
    #[inline(always)]
    fn dac<T: Real>(&self, c: T) -> T {
        if self.dac.lsb == 0.0 {
            c
        } else {
            let p_atm = T::splat(self.p_atm);
            mbar_gauge_to_pa(self.dac.convert(pa_to_mbar_gauge(c, p_atm)), p_atm)
        }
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
        TimeMode::Digital(d) => {
            crate::run::digital_loop::run_digital_alone(scenario, &d, on_sample)
        }
    }
}

/// Runs every scenario (no time series), four at a time in lockstep ([`crate::numeric::lanes`]):
/// digital ones with the same settings, duration and `t_on`, continuous ones with the same
/// controller, model, reference and limits as well. A batch runs the drivers of [`simulate`]
/// with four lanes instead of one (the same code), so each outcome is bit for bit that of its
/// scenario alone; only the speed differs. Where the CPU cannot run batches (no AVX2), or the
/// scenarios cannot share one, they run alone.
pub fn simulate_batch(scenarios: &[Scenario]) -> Vec<RunOutcome> {
    let mut out = Vec::with_capacity(scenarios.len());
    let mut rest = scenarios;
    while let Some(first) = rest.first() {
        let same = rest
            .iter()
            .take(crate::numeric::lanes::LANES)
            .take_while(|s| {
                s.time == first.time && s.duration == first.duration && s.t_on == first.t_on
            })
            .count();
        let group: Vec<&Scenario> = rest[..same].iter().collect();
        let batched = match first.time {
            TimeMode::Digital(d) => crate::run::digital_loop::run_digital_batch(&group, &d),
            TimeMode::Continuous => crate::run::continuous::run_continuous_batch(&group),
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
            detector: OscillationDetector::new(s.classify, s.t_on, t_end, dt)
                .with_forcing(&s.forcing_hz(), dt),
            settings: s.classify,
            p_atm: s.plant.p_atm,
            dt,
            closed_span: (t_end - s.t_on).max(dt),
        }
    }

    #[inline(always)]
    pub(crate) fn push(&mut self, s: &Sample, clamped: bool) {
        let e_mm = m_to_mm(s.xd - s.x);
        self.acc.push_with_reference(
            e_mm,
            m_to_mm(s.xd),
            pa_to_mbar_gauge(s.p1, self.p_atm),
            pa_to_mbar_gauge(s.p2, self.p_atm),
            clamped,
            self.dt,
        );
        let u_mbar = 0.5 * (s.p1_cmd - s.p2_cmd) / PA_PER_MBAR;
        self.detector.push(s.t, e_mm, u_mbar);
    }

    /// The outcome; `failure` is the time of a divergence, `counters` the stepper's (steps,
    /// stroke-end contacts).
    pub(crate) fn outcome(
        &self,
        failure: Option<f64>,
        t_end: f64,
        (steps, stroke_contacts): (u64, u64),
    ) -> RunOutcome {
        let metrics = self.acc.finish();
        let oscillation = self.detector.finish();
        let clamp_share = metrics.clamp_time_s / self.closed_span;
        let status = if failure.is_some() {
            RunStatus::Diverged
        } else if oscillation.persistent {
            RunStatus::Oscillating
        } else if clamp_share > self.settings.saturation_share {
            RunStatus::Saturated
        } else if self
            .settings
            .tracks_poorly(metrics.rmse_mm, metrics.reference_rms_mm)
        {
            RunStatus::PoorTracking
        } else {
            RunStatus::Ok
        };
        RunOutcome {
            status,
            metrics,
            oscillation,
            clamp_share,
            t_end: failure.unwrap_or(t_end),
            stroke_contacts,
            steps,
        }
    }
}

/// The continuous-time run of `s`, whatever time mode it names; `on_sample` also sees the
/// whole state `y` (for linearising along the run).
pub fn simulate_continuous(
    s: &Scenario,
    on_sample: impl FnMut(&Sample, &[f64; STATE_LEN]),
) -> RunOutcome {
    crate::run::continuous::run_continuous_alone(s, on_sample)
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use crate::analysis::metrics::RunStatus;
    use crate::numeric::lanes::alone_build::{AloneBuild, alone_build, alone_in};
    use crate::numeric::lanes::require_batches;
    use crate::run::disturbance::Disturbance;

    /// A run alone's status, and the run and every sample of it as text (`{:?}` prints every
    /// bit of a number; all NaNs print alike).
    fn run_alone(s: &Scenario) -> (RunStatus, String) {
        let mut samples = Vec::new();
        let out = simulate(s, |x| samples.push(*x));
        (out.status, format!("{out:?} {samples:?}"))
    }

    /// Runs alone take the AVX-512 or AVX2 build of their drivers where the CPU has it
    /// ([`crate::numeric::lanes::Lanes::vectorized`]); every outcome and sample is the baseline
    /// build's, bit for bit, in each build this CPU has: digital runs of each law with sensor
    /// noise, quantization and `random` disturbances (`rig_noise`), with a regulator lag, one
    /// pushed to divergence, continuous runs (`paper_sim`), and the gain maps' prediction
    /// (open-loop plants: `run::open_loop`'s tests).
    #[test]
    #[cfg_attr(
        not(pouch_batches),
        ignore = "this CPU has no AVX2: runs alone take the baseline build, so the comparison would set it against itself"
    )]
    fn runs_alone_are_the_same_in_the_vector_and_baseline_builds() {
        require_batches();
        assert_ne!(alone_build(), AloneBuild::Baseline);
        let builds: Vec<AloneBuild> = [AloneBuild::Avx512, AloneBuild::Avx2]
            .into_iter()
            .filter(|b| b.supported())
            .collect();
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies");
        let study = |name: &str| crate::config::study::Study::from_path(&dir.join(name)).unwrap();
        let (noisy, continuous) = (study("rig_noise.toml"), study("paper_sim.toml"));
        let mut scenarios = Vec::new();
        for c in 0..3 {
            for k in 0..3 {
                let mut s = noisy.scenario(c);
                s.seed = 11 + k;
                s.plant.mass *= 1.0 + 0.05 * k as f64;
                match (k, &mut s.time) {
                    (1, TimeMode::Digital(d)) => d.regulator_tau = 0.02,
                    (2, _) => s.disturbance = Disturbance::Constant(600.0),
                    _ => {}
                }
                scenarios.push(s);
            }
            scenarios.push(continuous.scenario(c));
        }
        let mut statuses = Vec::new();
        for s in &scenarios {
            let baseline = alone_in(AloneBuild::Baseline, || run_alone(s));
            for &b in &builds {
                assert_eq!(alone_in(b, || run_alone(s)).1, baseline.1, "{b:?}");
            }
            statuses.push(baseline.0);
        }
        assert!(statuses.contains(&RunStatus::Diverged));

        // The gain maps' linearised prediction: its period map steps `DigitalLoop::integrate`.
        let predict = || {
            format!(
                "{:?}",
                crate::analysis::sampled_stability::predict(&scenarios[0], 2.0)
            )
        };
        let baseline = alone_in(AloneBuild::Baseline, predict);
        assert!(baseline.starts_with("Some("), "{baseline}");
        for &b in &builds {
            assert_eq!(alone_in(b, predict), baseline, "{b:?}");
        }
    }
}
