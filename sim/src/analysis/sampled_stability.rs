//! Prediction of the digital loop's stability: the spectral radius of the linearised
//! sampled-data loop along the nominal run ([`crate::analysis::linearize`]).
//!
//! The state carried over a period `T_s` is
//! `z = (x, ẋ, P1, P2, [R1, R2 with a regulator lag], F̂ or I, x̃_{k−1}, v̂, applied set points,
//! set points waiting out the latency)`; the period map is the digital loop of
//! [`crate::run::digital_loop`] in small-signal form: exact sensors, no clamps, no DAC (the plant,
//! zero-order hold, latency, velocity estimator, observer and controller are all in it).
//!
//! Operating points: the **continuous-time** nominal run of the same scenario (smooth, and
//! defined even where the sampled loop is not stable), at `t_on + 0.5 s` and then every
//! `spacing` seconds, rounded to the sampling grid. At each point `z` is built from the
//! continuous state (`x̃_{k−1} = x − ẋ T_s`, `v̂ = ẋ`, every held or pending set point equal to
//! the law's output there) and `ρ_j = ρ(∂Φ^M/∂z)^(1/M)`: the spectral radius per period of
//! the map over a horizon of `M` periods ([`HORIZON`] = 0.1 s), which for a time-invariant
//! linear loop is `ρ(∂Φ/∂z)` itself, and which along a time-varying nonlinear run measures
//! whether small perturbations grow over the horizon rather than over one period. The
//! prediction is the worst point, `ρ = max_j ρ_j`: below `1 + 10⁻³` (a marginal band, for the
//! conserved air mass of `nested`) predicts a loop that tracks, above it one that does not.
//! The frequency is that of the dominant eigenvalue of one period, `|arg λ| / (2π T_s)`.
//!
//! **Finite-difference steps.** With the default laminar branch of the flow law (§2.1,
//! `laminar_ratio < 1` in plant and model) the map is differentiable where a pouch sits at its
//! set point (the flow is linear within `(1 − b_lam) P ≈ 1.2 mbar` of it), and the Jacobian is
//! the derivative: central differences of `10⁻⁶` times the typical magnitudes (0.01 Pa,
//! 1 nm, …), deep inside the laminar region. With the article's pure (17)
//! (`laminar_ratio = 1`) the slope at zero pressure drop is infinite and the infinitesimal
//! linearisation does not exist (measured: ρ of the `pid` loop at 100 Hz moved from 0.99 to 27
//! as the step shrank from 1 mbar to 0.01 Pa); the steps are then one resolution step
//! (0.01 mm, 1 mm/s, 1 mbar, 1 mN), the secant gain that the rig's quantized loop sees.

use crate::analysis::linearize::{SampledLoop, dominant_eigenvalue, period_jacobian};
use crate::controller::{Controller, ControllerKind, ControllerState};
use crate::model::plant::{V, X};
use crate::numeric::stepper::{F_HAT, INTEGRAL, R1, R2, STATE_LEN, Stepper};
use crate::run::closed_loop::{Scenario, TimeMode, measurement, simulate_continuous};
use crate::run::digital::DigitalSettings;
use crate::run::digital_loop::DigitalLoop;

/// Length of the linearisation horizon, s.
pub const HORIZON: f64 = 0.1;

/// Width of the marginal band above ρ = 1 that does not count as growth (the nested law keeps
/// the total air mass, `ṁ2 = −ṁ1`: an eigenvalue of exactly 1 up to differencing error).
pub const MARGINAL: f64 = 1e-3;

/// What the linearisation predicts for one scenario.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StabilityPrediction {
    /// Worst spectral radius over the operating points.
    pub rho_max: f64,
    /// Median spectral radius over the operating points.
    pub rho_median: f64,
    /// Frequency of the dominant eigenvalue at the worst point, Hz.
    pub frequency_hz: f64,
    /// Operating points used.
    pub points: usize,
}

impl StabilityPrediction {
    /// Whether the loop is predicted to be (locally) stable everywhere along the run: no
    /// growth beyond the marginal band `ρ < 1 + MARGINAL`.
    pub fn stable(&self) -> bool {
        self.rho_max < 1.0 + MARGINAL
    }
}

/// One period of the small-signal loop from a given state, at a fixed update index.
struct Period<'a> {
    lp: DigitalLoop<'a>,
    stepper: Stepper<'a>,
    /// Whether the flow laws of plant and model are differentiable at zero pressure drop
    /// (laminar branch): infinitesimal rather than resolution-step differences.
    differentiable: bool,
    k0: usize,
    periods: usize,
    slots: Vec<usize>,
    internal: Internal,
    pending: usize,
}

#[derive(Clone, Copy)]
enum Internal {
    FHat,
    Integral,
}

impl Period<'_> {
    fn set(&mut self, z: &[f64]) {
        let mut it = z.iter().copied();
        for &i in &self.slots {
            self.lp.y[i] = it.next().expect("state length");
        }
        let v = it.next().expect("state length");
        match self.internal {
            Internal::FHat => self.lp.z.f_hat = v,
            Internal::Integral => self.lp.z.integral = v,
        }
        self.lp.x_prev = Some(it.next().expect("state length"));
        self.lp.v_hat = it.next().expect("state length");
        self.lp.applied = [it.next().expect("len"), it.next().expect("len")];
        for p in self.lp.pending.iter_mut() {
            p.1 = [it.next().expect("len"), it.next().expect("len")];
        }
        self.lp.k = self.k0;
    }
}

impl SampledLoop for Period<'_> {
    fn state(&self) -> Vec<f64> {
        let mut z: Vec<f64> = self.slots.iter().map(|&i| self.lp.y[i]).collect();
        z.push(match self.internal {
            Internal::FHat => self.lp.z.f_hat,
            Internal::Integral => self.lp.z.integral,
        });
        z.push(self.lp.x_prev.unwrap_or(self.lp.y[X]));
        z.push(self.lp.v_hat);
        z.extend(self.lp.applied);
        for p in &self.lp.pending {
            z.extend(p.1);
        }
        z
    }

    fn scales(&self) -> Vec<f64> {
        let mut s: Vec<f64> = self
            .slots
            .iter()
            .map(|&i| match i {
                X => 1e-3,
                V => 1e-2,
                _ => 1e4,
            })
            .collect();
        s.push(match self.internal {
            Internal::FHat => 0.1,
            Internal::Integral => 1.0,
        });
        s.extend([1e-3, 1e-2, 1e4, 1e4]);
        s.extend(std::iter::repeat_n(1e4, 2 * self.pending));
        s
    }

    fn fd_steps(&self) -> Vec<f64> {
        if self.differentiable {
            return self.scales().iter().map(|s| 1e-6 * s).collect();
        }
        let mut s: Vec<f64> = self
            .slots
            .iter()
            .map(|&i| match i {
                X => 1e-5,
                V => 1e-3,
                _ => 100.0,
            })
            .collect();
        s.push(match self.internal {
            Internal::FHat => 1e-3,
            Internal::Integral => 1e-3,
        });
        s.extend([1e-5, 1e-3, 100.0, 100.0]);
        s.extend(std::iter::repeat_n(100.0, 2 * self.pending));
        s
    }

    fn period_map(&mut self, z: &[f64]) -> Vec<f64> {
        let times: Vec<f64> = self.lp.pending.iter().map(|p| p.0).collect();
        self.set(z);
        for _ in 0..self.periods {
            self.lp.update();
            // A stroke contact or a non-finite state leaves y as it is: the map is then not
            // smooth there, and the prediction says so through a non-finite or large ρ.
            let _ = self.lp.integrate(&mut self.stepper, false);
        }
        let out = self.state();
        // Restore the queue's shape (one entry was pushed, those due were applied).
        self.lp.pending = times.into_iter().map(|t| (t, [0.0; 2])).collect();
        let mut out = out;
        out.truncate(z.len());
        out.resize(z.len(), 0.0);
        out
    }
}

/// The longest delay (latency plus regulator dead time), in sampling periods, that the
/// prediction linearises: each waiting set point is two more dimensions of the period map,
/// whose Jacobian and eigenvalues cost about the cube of the count (measured: a 4 s latency at
/// 100 Hz took 13 s for 4 samples of 3 cells).
pub const MAX_PREDICTION_DELAY_PERIODS: f64 = 100.0;

/// The spectral-radius prediction for `s` in digital time with `d`, linearised every
/// `spacing` seconds along the continuous-time nominal run; `None` without a digital loop or
/// with a delay beyond [`MAX_PREDICTION_DELAY_PERIODS`].
pub fn predict(s: &Scenario, spacing: f64) -> Option<StabilityPrediction> {
    predict_all(&[s], spacing).pop().flatten()
}

/// [`predict`] of each of `scenarios`, in order. Consecutive scenarios that differ only in
/// their time mode (a gain map's cells along its `ts`, `latency`, … axes) have the same
/// continuous-time nominal run ([`same_nominal_run`]): it is run once for all of them, and
/// each takes its operating points from it, the same states as from a run of its own.
pub fn predict_all(scenarios: &[&Scenario], spacing: f64) -> Vec<Option<StabilityPrediction>> {
    scenarios
        .chunk_by(|a, b| same_nominal_run(a, b))
        .flat_map(|group| predict_group(group, spacing))
        .collect()
}

/// Whether `a` and `b` have the same continuous-time nominal run: equal in everything but the
/// time mode, which that run does not read.
pub fn same_nominal_run(a: &Scenario, b: &Scenario) -> bool {
    let continuous = |s: &Scenario| Scenario {
        time: TimeMode::Continuous,
        ..s.clone()
    };
    continuous(a) == continuous(b)
}

/// The update indices of the operating points of `s` (none without a digital loop or with a
/// delay beyond [`MAX_PREDICTION_DELAY_PERIODS`]) and its digital settings.
fn operating_updates(s: &Scenario, spacing: f64) -> Option<(DigitalSettings, Vec<usize>)> {
    let TimeMode::Digital(d) = s.time else {
        return None;
    };
    if (d.latency + d.regulator_dead_time) / d.ts > MAX_PREDICTION_DELAY_PERIODS {
        return None;
    }
    let ts = d.ts;
    let mut targets = Vec::new();
    let mut t = s.t_on + 0.5;
    while t <= s.duration - ts {
        targets.push((t / ts).round() as usize);
        t += spacing;
    }
    targets.dedup();
    Some((d, targets))
}

/// The predictions of `group`, scenarios with one nominal run ([`same_nominal_run`]).
fn predict_group(group: &[&Scenario], spacing: f64) -> Vec<Option<StabilityPrediction>> {
    let plans: Vec<Option<(DigitalSettings, Vec<usize>)>> = group
        .iter()
        .map(|s| operating_updates(s, spacing))
        .collect();
    let Some(first) = group.first() else {
        return Vec::new();
    };
    if plans.iter().all(Option::is_none) {
        return vec![None; group.len()];
    }
    // Per scenario: its operating points so far (update index, state) and its next target.
    let mut states: Vec<Vec<(usize, [f64; STATE_LEN])>> = vec![Vec::new(); group.len()];
    let mut next = vec![0; group.len()];
    simulate_continuous(first, |sample, y| {
        for ((plan, states), next) in plans.iter().zip(&mut states).zip(&mut next) {
            let Some((d, targets)) = plan else {
                continue;
            };
            while *next < targets.len() && sample.t >= targets[*next] as f64 * d.ts - 5e-10 {
                if (sample.t - targets[*next] as f64 * d.ts).abs() < 5e-4 {
                    states.push((targets[*next], *y));
                }
                *next += 1;
            }
        }
    });
    group
        .iter()
        .zip(plans)
        .zip(states)
        .map(|((s, plan), states)| plan.and_then(|(d, _)| prediction(s, &d, states)))
        .collect()
}

/// The prediction of `s` from its operating points `states` (update index, continuous state).
fn prediction(
    s: &Scenario,
    d: &DigitalSettings,
    states: Vec<(usize, [f64; STATE_LEN])>,
) -> Option<StabilityPrediction> {
    let mut rhos = Vec::new();
    let mut worst = (f64::NEG_INFINITY, f64::NAN);
    for (k, y) in states {
        let (rho, angle) = radius_at(s, d, k, &y);
        if !rho.is_finite() {
            worst = (f64::INFINITY, f64::NAN);
            rhos.push(f64::INFINITY);
            continue;
        }
        if rho > worst.0 {
            worst = (rho, angle / (2.0 * std::f64::consts::PI * d.ts));
        }
        rhos.push(rho);
    }
    if rhos.is_empty() {
        return None;
    }
    rhos.sort_by(f64::total_cmp);
    Some(StabilityPrediction {
        rho_max: worst.0,
        rho_median: rhos[rhos.len() / 2],
        frequency_hz: worst.1,
        points: rhos.len(),
    })
}

/// ρ per period over the horizon and the dominant angle of one period, at update `k` from
/// continuous state `y`.
fn radius_at(s: &Scenario, d: &DigitalSettings, k: usize, y: &[f64; STATE_LEN]) -> (f64, f64) {
    let m = horizon_periods(d.ts);
    let (rho_m, _) = dominant_eigenvalue(&jacobian_at(s, d, k, y, m));
    let (_, angle) = dominant_eigenvalue(&jacobian_at(s, d, k, y, 1));
    (rho_m.powf(1.0 / m as f64), angle)
}

/// Periods in the linearisation horizon: [`HORIZON`] seconds, at least one period.
pub fn horizon_periods(ts: f64) -> usize {
    ((HORIZON / ts).round() as usize).max(1)
}

/// The scaled Jacobian of `periods` periods of the loop at update `k` from continuous state
/// `y` (see the module docs).
pub fn jacobian_at(
    s: &Scenario,
    d: &DigitalSettings,
    k: usize,
    y: &[f64; STATE_LEN],
    periods: usize,
) -> nalgebra::DMatrix<f64> {
    let mut lp = DigitalLoop::new(s, d, true);
    let ts = d.ts;
    lp.k = k;
    lp.y = *y;
    lp.z = ControllerState {
        f_hat: y[F_HAT],
        integral: y[INTEGRAL],
    };
    lp.x_prev = Some(y[X] - y[V] * ts);
    lp.v_hat = y[V];
    let (sp, _) = lp.output(&measurement(y), &s.trajectory.at(ts * k as f64));
    lp.applied = sp;
    (lp.y[R1], lp.y[R2]) = (sp[0], sp[1]);
    // Commands of earlier updates that are still waiting at t_k.
    let delay = d.latency + d.regulator_dead_time;
    let t = k as f64 * ts;
    let mut waiting = Vec::new();
    let mut i = 1;
    while t - i as f64 * ts + delay > t + 1e-12 {
        waiting.push((t - i as f64 * ts + delay, sp));
        i += 1;
    }
    waiting.reverse();
    lp.pending = waiting.into_iter().collect();
    let internal = match lp.controller().kind() {
        ControllerKind::Pid => Internal::Integral,
        _ => Internal::FHat,
    };
    let mut period = Period {
        differentiable: s.plant.flow_law().is_laminar() && s.model.flow_law().is_laminar(),
        slots: lp.plant_slots(),
        pending: lp.pending.len(),
        stepper: lp.stepper(),
        lp,
        k0: k,
        periods,
        internal,
    };
    period_jacobian(&mut period)
}
