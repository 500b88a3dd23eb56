//! The identification problem: weighted residuals of simulated against recorded channels.
//!
//! For parameters `θ = ln p` (log-parametrisation keeps every parameter positive and turns
//! bounds into a box), each recording is simulated open loop from its first row (at rest, with
//! its recorded pressures, or its set points when pressures are absent), its set points held
//! row to row, and compared at its sample times:
//! ```text
//! r = [(x_sim − x)/σ_x ; (P1_sim − P1)/σ_P1 ; (P2_sim − P2)/σ_P2]   per recording
//! ```
//! σ of each channel and recording is estimated from the data ([`crate::recording::data::noise_sd`]).
//! A simulation that fails is an error value, never a large number.

use std::sync::Arc;

use pouch_sim::model::params::{Plant, PlantParams};
use pouch_sim::numeric::lanes::LANES;
use pouch_sim::numeric::stepper::Stepper;
use pouch_sim::run::disturbance::Disturbance;
use pouch_sim::run::open_loop::simulate_open_loop_batch;
use rayon::prelude::*;

use crate::estimate::sim_count::SimCount;
use crate::recording::data::{Recording, noise_sd, quantum};
use crate::recording::quantization::Channel;

/// Integrator step for fits with the article's pure (17) (`laminar_ratio = 1`), s. Against
/// 0.1 ms steps on the shared step test, 1 ms steps are off by at most 2.6e-5 mm and 0.02 mbar
/// (measured). 2 ms steps (2.3e-4 mm) are 30 % faster but their error is coherent over a
/// recording: on a well-identified synthetic fit (four conductances) they moved an estimate by
/// 0.6 of its standard error.
///
/// The fit keeps this step with the default laminar law too. The engine's laminar step
/// ([`pouch_sim::numeric::step_rule::LAMINAR_STEP`], 2.5 ms) was tried: on the shared
/// recordings it moved the ν estimate from 4.439 (0.1 ms steps) to 3.992, 0.080 of its 95 %
/// interval's log width, against 4.419 (0.004 of the width) at 1 ms — a coherent error along
/// the ν–conductance ridge, beyond the twentieth of a width that `identify/tests/fit_step.rs`
/// allows (README, Performance, "pouch-id fit").
pub const FIT_STEP: f64 = 1e-3;

/// Step of the optimiser's forward-difference Jacobian, in log space. Forward differences are
/// biased by `O(h)`: at 1e-4 that bias, not the data, set the gradient along the ν–conductance
/// ridge, and LM stalled there with rejected steps (measured: tens of wasted iterations per
/// start). The simulated residuals are smooth to ~1e-6 of the cost near the optimum (the
/// stability sub-step count is the only discrete choice), so 1e-6 stays well above that noise.
pub const FORWARD_STEP: f64 = 1e-6;

/// Fitted parameters, their box (natural units) and the values of all others.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSpec {
    /// MODEL.md names of the fitted parameters.
    pub names: Vec<String>,
    /// Values of every parameter (fitted ones: the starting point).
    pub base: PlantParams,
    /// Lower bounds.
    pub lower: Vec<f64>,
    /// Upper bounds.
    pub upper: Vec<f64>,
}

/// Default search box of a parameter around its starting value.
pub fn default_bounds(name: &str, start: f64) -> (f64, f64) {
    match name {
        "nu" => (0.5, 20.0),
        "damping" => (1.0, 5000.0),
        _ => (start / 10.0, start * 10.0),
    }
}

/// Channel weights of one recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// σ of position, m.
    pub x: f64,
    /// σ of the pressures, Pa (when used).
    pub p: Option<[f64; 2]>,
}

/// A simulation that did not finish.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct SimFailure(pub String);

/// Recordings, what to fit, and the weights.
#[derive(Debug, Clone)]
pub struct FitProblem {
    /// The data.
    pub recordings: Vec<Recording>,
    /// What is fitted.
    pub spec: FitSpec,
    /// Per recording.
    pub weights: Vec<Weights>,
    /// Per recording and row: sub-steps every chunk ([`FitProblem::step`]) of the interval from
    /// that row takes at least ([`substep_floor`]).
    pub min_substeps: Vec<Vec<usize>>,
    /// The integrator step, s ([`FIT_STEP`]).
    pub step: f64,
    /// The simulations made of this problem, by it and its clones.
    pub count: Arc<SimCount>,
}

/// Margin on the frequency `√(k/M)` of the recorded states when [`substep_floor`] picks the
/// fit's sub-step count (1.5: 2.25 times the stiffness).
pub const SUBSTEP_MARGIN: f64 = 1.5;

/// The shortest sub-step the floor asks for, s (16 sub-steps of a 1 ms step); the stepper's own
/// stability rule still adds more where a simulated state needs them.
pub const MIN_FLOOR_SUBSTEP: f64 = 62.5e-6;

/// Rows either side of a recorded state whose sub-step need it covers: the simulated
/// trajectory may lead or lag the recorded one by this many samples (20 ms at 100 Hz).
pub const SUBSTEP_WINDOW: usize = 2;

/// The sub-step floor of a recording for steps of `step`, row by row: the stepper's stability
/// rule (`h ≤ 2/ρ`, [`Stepper::substeps`]) at the recorded states (at rest, with the recorded pressures or else
/// the set points) with the base parameters, the frequency raised by [`SUBSTEP_MARGIN`], the
/// most over the rows within [`SUBSTEP_WINDOW`], sub-steps no shorter than
/// [`MIN_FLOOR_SUBSTEP`]. The interval that starts at a row takes at least that row's count in
/// every chunk of `step`.
///
/// Left to itself the stepper chooses each chunk's sub-steps from the simulated state, and where
/// the count switches (2 ↔ 3 near a stroke end) the simulation jumps: the cost is then not a
/// smooth function of the parameters, and near the shared recordings' stroke end re-fits stopped
/// in false minima up to 2.7 in Δχ² above the profile (measured: at damping 64.4 re-fits from
/// five starts found Δχ² 5.48–69.7; with a fixed count all five agree on 2.83). A floor taken
/// from the data, not from the parameters being fitted, keeps the count fixed wherever the
/// simulation stays near the recording.
pub fn substep_floor(recording: &Recording, base: &PlantParams, step: f64) -> Vec<usize> {
    let n = recording.t.len();
    let most = ((step / MIN_FLOOR_SUBSTEP).round() as usize).max(1);
    let Ok(plant) = base.resolve() else {
        return vec![1; n];
    };
    let need: Vec<usize> = (0..n)
        .map(|i| {
            let p = recording
                .p
                .as_ref()
                .map_or(recording.cmd[i], |p| [p[0][i], p[1][i]]);
            let k = plant.mechanical_stiffness(&[recording.x[i], 0.0, p[0], p[1]]);
            Stepper::substeps(step, SUBSTEP_MARGIN * (k / plant.mass).sqrt()).clamp(1, most)
        })
        .collect();
    (0..n)
        .map(|i| {
            let window = i.saturating_sub(SUBSTEP_WINDOW)..(i + SUBSTEP_WINDOW + 1).min(n);
            need[window].iter().copied().max().unwrap_or(1)
        })
        .collect()
}

impl FitProblem {
    /// A problem, simulated with steps of [`FIT_STEP`]; pressures enter when every recording
    /// has them and `use_pressure`.
    pub fn new(recordings: Vec<Recording>, spec: FitSpec, use_pressure: bool) -> Self {
        let weights = recordings
            .iter()
            .map(|r| Weights {
                x: noise_sd(&r.x),
                p: r.p
                    .as_ref()
                    .filter(|_| use_pressure)
                    .map(|p| [noise_sd(&p[0]), noise_sd(&p[1])]),
            })
            .collect();
        let step = FIT_STEP;
        let min_substeps = recordings
            .iter()
            .map(|r| substep_floor(r, &spec.base, step))
            .collect();
        Self {
            recordings,
            spec,
            weights,
            min_substeps,
            step,
            count: Arc::default(),
        }
    }

    /// The same problem simulated with steps of `step` (s), its sub-step floor taken again for
    /// that step: e.g. to check a fit's step against a finer one.
    pub fn at_step(&self, step: f64) -> Self {
        let min_substeps = self
            .recordings
            .iter()
            .map(|r| substep_floor(r, &self.spec.base, step))
            .collect();
        Self {
            min_substeps,
            step,
            count: Arc::default(),
            ..self.clone()
        }
    }

    /// Number of residuals.
    pub fn len(&self) -> usize {
        self.recordings
            .iter()
            .zip(&self.weights)
            .map(|(r, w)| r.t.len() * if w.p.is_some() { 3 } else { 1 })
            .sum()
    }

    /// Whether there are no residuals.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The parameters at log values `theta`.
    pub fn params(&self, theta: &[f64]) -> Result<PlantParams, SimFailure> {
        let mut p = self.spec.base.clone();
        for (name, th) in self.spec.names.iter().zip(theta) {
            p.set(name, th.exp())
                .map_err(|e| SimFailure(e.to_string()))?;
        }
        Ok(p)
    }

    /// Simulated `(x, ẋ, P1, P2)` of every recording at its sample times.
    pub fn simulate(&self, params: &PlantParams) -> Result<Vec<Vec<[f64; 4]>>, SimFailure> {
        self.simulate_many(std::slice::from_ref(params))
            .pop()
            .expect("one result per parameter set")
    }

    /// [`Self::simulate`] for several parameter sets, four plants at a time in lockstep
    /// (bit-for-bit the sets alone), the batches of every recording in parallel (rayon).
    pub fn simulate_many(
        &self,
        params: &[PlantParams],
    ) -> Vec<Result<Vec<Vec<[f64; 4]>>, SimFailure>> {
        let resolved: Vec<Result<Plant, SimFailure>> = params
            .iter()
            .map(|p| p.resolve().map_err(|e| SimFailure(e.to_string())))
            .collect();
        let plants: Vec<Plant> = resolved
            .iter()
            .filter_map(|r| r.as_ref().ok().copied())
            .collect();
        let batches = plants.len().div_ceil(LANES) * self.recordings.len();
        self.count.add(plants.len(), batches);
        // Every batch of every recording at once: a round of three batches of two recordings
        // is six tasks, even on two cores.
        let tasks: Vec<(usize, &[Plant])> = (0..self.recordings.len())
            .flat_map(|i| plants.chunks(LANES).map(move |group| (i, group)))
            .collect();
        let runs: Vec<Vec<Result<Vec<[f64; 4]>, f64>>> = tasks
            .par_iter()
            .map(|&(i, group)| self.simulate_recording(i, group))
            .collect();
        let mut per_plant: Vec<Result<Vec<Vec<[f64; 4]>>, SimFailure>> =
            (0..plants.len()).map(|_| Ok(Vec::new())).collect();
        let groups = plants.len().div_ceil(LANES);
        for (k, batch) in runs.into_iter().enumerate() {
            let (i, first) = (k / groups.max(1), (k % groups.max(1)) * LANES);
            for (acc, run) in per_plant[first..].iter_mut().zip(batch) {
                if let Ok(sims) = acc {
                    match run {
                        Ok(sim) => sims.push(sim),
                        Err(t) => {
                            *acc = Err(SimFailure(format!(
                                "{}: the simulation stopped being finite at t = {t} s",
                                self.recordings[i].path
                            )))
                        }
                    }
                }
            }
        }
        let mut per_plant = per_plant.into_iter();
        resolved
            .into_iter()
            .map(|r| match r {
                Ok(_) => per_plant.next().expect("a run per plant"),
                Err(e) => Err(e),
            })
            .collect()
    }

    /// The open-loop runs of `plants` (at most [`LANES`]: one batch) over recording `i`, from
    /// its first row, its set points held row to row, sampled at its rows.
    fn simulate_recording(&self, i: usize, plants: &[Plant]) -> Vec<Result<Vec<[f64; 4]>, f64>> {
        let (r, floor) = (&self.recordings[i], &self.min_substeps[i]);
        // The row whose interval holds `t` (intervals start at rows).
        let floor_at = |t: f64| floor[r.t.partition_point(|&s| s <= t).saturating_sub(1)];
        let p0 = r.p.as_ref().map_or(r.cmd[0], |p| [p[0][0], p[1][0]]);
        let schedule: Vec<(f64, [f64; 2])> =
            r.t.iter().copied().zip(r.cmd.iter().copied()).collect();
        simulate_open_loop_batch(
            plants,
            r.t[0],
            [r.x[0], 0.0, p0[0], p0[1]],
            &schedule,
            &r.t,
            &Disturbance::None,
            self.step,
            floor_at,
        )
    }

    /// Weighted residuals at log values `theta`.
    pub fn residuals(&self, theta: &[f64]) -> Result<Vec<f64>, SimFailure> {
        let sims = self.simulate(&self.params(theta)?)?;
        Ok(self.weighted(&sims))
    }

    /// [`Self::residuals`] at several points, simulated four at a time.
    pub fn residuals_many(&self, thetas: &[Vec<f64>]) -> Vec<Result<Vec<f64>, SimFailure>> {
        let params: Vec<Result<PlantParams, SimFailure>> =
            thetas.iter().map(|t| self.params(t)).collect();
        let ok: Vec<PlantParams> = params
            .iter()
            .filter_map(|p| p.as_ref().ok().cloned())
            .collect();
        let mut sims = self.simulate_many(&ok).into_iter();
        params
            .into_iter()
            .map(|p| {
                p?;
                let s = sims.next().expect("a simulation per parameter set")?;
                Ok(self.weighted(&s))
            })
            .collect()
    }

    /// The weighted residuals of simulations `sims` (one per recording).
    pub fn weighted(&self, sims: &[Vec<[f64; 4]>]) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.len());
        for ((r, w), sim) in self.recordings.iter().zip(&self.weights).zip(sims) {
            out.extend(sim.iter().zip(&r.x).map(|(s, x)| (s[0] - x) / w.x));
            if let (Some(wp), Some(p)) = (w.p, &r.p) {
                for ch in 0..2 {
                    out.extend(
                        sim.iter()
                            .zip(&p[ch])
                            .map(|(s, m)| (s[2 + ch] - m) / wp[ch]),
                    );
                }
            }
        }
        out
    }

    /// The channels of the residual vector with their error model ([`crate::recording::quantization`]):
    /// each channel's step `q` from its data, its white-noise sd `√(w² − q²/12)` (none where
    /// the weight is the quantization floor), and as its true values the simulations `sims`
    /// at the estimate.
    pub fn channels(&self, sims: &[Vec<[f64; 4]>]) -> Vec<Channel> {
        let mut out = Vec::new();
        let mut offset = 0;
        for ((r, w), sim) in self.recordings.iter().zip(&self.weights).zip(sims) {
            let mut push = |y: &[f64], weight: f64, state: usize| {
                let q = quantum(y);
                out.push(Channel {
                    offset,
                    weight,
                    quantum: q,
                    white_sd: (weight * weight - q * q / 12.0).max(0.0).sqrt(),
                    truth: sim.iter().map(|s| s[state]).collect(),
                });
                offset += y.len();
            };
            push(&r.x, w.x, 0);
            if let (Some(wp), Some(p)) = (w.p, &r.p) {
                push(&p[0], wp[0], 2);
                push(&p[1], wp[1], 3);
            }
        }
        out
    }

    /// Jacobian of the residuals in log space by central differences, column by column.
    pub fn jacobian(&self, theta: &[f64]) -> Result<nalgebra::DMatrix<f64>, SimFailure> {
        let all: Vec<usize> = (0..theta.len()).collect();
        self.jacobian_columns(theta, &all)
    }

    /// The Jacobian's `columns` only (the others are zero): a profile's fixed parameter costs
    /// no simulations.
    pub fn jacobian_columns(
        &self,
        theta: &[f64],
        columns: &[usize],
    ) -> Result<nalgebra::DMatrix<f64>, SimFailure> {
        let n = theta.len();
        let m = self.len();
        let mut j = nalgebra::DMatrix::zeros(m, n);
        let h = 1e-4;
        let mut points = Vec::with_capacity(2 * columns.len());
        for &k in columns {
            for step in [h, -h] {
                let mut a = theta.to_vec();
                a[k] += step;
                points.push(a);
            }
        }
        let mut rs = self.residuals_many(&points).into_iter();
        for &k in columns {
            let (ra, rb) = (rs.next().expect("+h")?, rs.next().expect("-h")?);
            for i in 0..m {
                j[(i, k)] = (ra[i] - rb[i]) / (2.0 * h);
            }
        }
        Ok(j)
    }

    /// The Jacobian's `columns` by forward differences from the residuals `r0` at `theta`:
    /// half the simulations of [`FitProblem::jacobian_columns`], for the optimiser's steps
    /// (the covariance uses central differences).
    pub fn jacobian_forward(
        &self,
        theta: &[f64],
        r0: &[f64],
        columns: &[usize],
    ) -> Result<nalgebra::DMatrix<f64>, SimFailure> {
        let points: Vec<Vec<f64>> = forward_points(theta, columns).collect();
        self.forward_columns(theta.len(), r0, columns, self.residuals_many(&points))
    }

    /// The residuals at `theta` and, from the same batch of simulations, the Jacobian's
    /// `columns` by forward differences there ([`FitProblem::jacobian_forward`]'s values): the
    /// optimiser's trial point and the Jacobian it needs if the trial is accepted, four lanes
    /// at a time. The Jacobian is `None` when one of its points cannot be simulated.
    pub fn residuals_with_jacobian(
        &self,
        theta: &[f64],
        columns: &[usize],
    ) -> Result<(Vec<f64>, Option<nalgebra::DMatrix<f64>>), SimFailure> {
        let points = trial_points(theta, columns);
        self.trial_with_jacobian(theta.len(), columns, self.residuals_many(&points))
    }

    /// The residuals and Jacobian of [`FitProblem::residuals_with_jacobian`] from `results`,
    /// the residuals at [`trial_points`]`(θ, columns)` (`n` = the length of θ), however they
    /// were simulated.
    pub fn trial_with_jacobian(
        &self,
        n: usize,
        columns: &[usize],
        mut results: Vec<Result<Vec<f64>, SimFailure>>,
    ) -> Result<(Vec<f64>, Option<nalgebra::DMatrix<f64>>), SimFailure> {
        let shifted = results.split_off(1);
        let r0 = results.pop().expect("the trial point")?;
        let j = self.forward_columns(n, &r0, columns, shifted).ok();
        Ok((r0, j))
    }

    /// The Jacobian (`n` columns, those not in `columns` zero) from the residuals `r0` at θ and
    /// `shifted`, those at θ + [`FORWARD_STEP`] along each of `columns` ([`forward_points`]).
    pub fn forward_columns(
        &self,
        n: usize,
        r0: &[f64],
        columns: &[usize],
        shifted: Vec<Result<Vec<f64>, SimFailure>>,
    ) -> Result<nalgebra::DMatrix<f64>, SimFailure> {
        let m = self.len();
        let mut j = nalgebra::DMatrix::zeros(m, n);
        for (&k, ra) in columns.iter().zip(shifted) {
            let ra = ra?;
            for i in 0..m {
                j[(i, k)] = (ra[i] - r0[i]) / FORWARD_STEP;
            }
        }
        Ok(j)
    }

    /// RMSE of each channel (x in mm, pressures in mbar) at natural parameters `params`.
    pub fn channel_rmse(&self, params: &PlantParams) -> Result<Vec<(String, f64)>, SimFailure> {
        Ok(self.channel_rmse_of(&self.simulate(params)?))
    }

    /// [`FitProblem::channel_rmse`] of simulations `sims` (one per recording).
    pub fn channel_rmse_of(&self, sims: &[Vec<[f64; 4]>]) -> Vec<(String, f64)> {
        let mut out = Vec::new();
        let rms = |d: Vec<f64>| (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        for (r, sim) in self.recordings.iter().zip(sims) {
            out.push((
                format!("{}:x_mm", r.path),
                rms(sim
                    .iter()
                    .zip(&r.x)
                    .map(|(s, x)| (s[0] - x) * 1e3)
                    .collect()),
            ));
            if let Some(p) = &r.p {
                for ch in 0..2 {
                    let d = sim
                        .iter()
                        .zip(&p[ch])
                        .map(|(s, m)| (s[2 + ch] - m) / 100.0)
                        .collect();
                    out.push((format!("{}:p{}_mbar", r.path, ch + 1), rms(d)));
                }
            }
        }
        out
    }
}

/// The points of [`FitProblem::residuals_with_jacobian`]: `theta`, then [`forward_points`].
pub fn trial_points(theta: &[f64], columns: &[usize]) -> Vec<Vec<f64>> {
    std::iter::once(theta.to_vec())
        .chain(forward_points(theta, columns))
        .collect()
}

/// `theta` shifted by [`FORWARD_STEP`] along each of `columns`, in order.
pub fn forward_points<'a>(
    theta: &'a [f64],
    columns: &'a [usize],
) -> impl Iterator<Item = Vec<f64>> + 'a {
    columns.iter().map(|&k| {
        let mut a = theta.to_vec();
        a[k] += FORWARD_STEP;
        a
    })
}
