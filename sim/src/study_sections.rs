//! The sections of a study file as written, with their defaults (MODEL.md §6 for the
//! reference, disturbance and cycling of `[run]`; §5 for the digital loop's `[digital]`, in
//! [`crate::digital`]): `[run]` ([`RunSection`], checked by [`RunSection::validate`]) and
//! `[solver]` ([`SolverSection`]). [`crate::study`] reads them and checks the study as a whole.

use serde::{Deserialize, Serialize};

/// The reference kinds of MODEL.md §6.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryKind {
    /// Smoothed steps (Table 3).
    Cubic,
    /// 0.05 Hz sine.
    Sine,
    /// A constant position.
    Hold,
}

/// Continuous or digital time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeKind {
    /// Controller inside the right-hand side.
    Continuous,
    /// Sampled loop of `[digital]`.
    Digital,
}

/// Disturbance kinds of MODEL.md §6.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceKind {
    /// None.
    None,
    /// `−0.2 ln(0.1 (1 + t))` N.
    PaperLog,
    /// `disturbance_amplitude`.
    Constant,
    /// `disturbance_amplitude` from `disturbance_time` on.
    Step,
    /// `disturbance_amplitude · sin(2π disturbance_frequency t)`.
    Sine,
    /// Bounded-rate random signal.
    Random,
}

/// `[run]`: the scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSection {
    /// Run length, s; default 22 (cubic, hold) or 24 (sine).
    pub duration: Option<f64>,
    /// Controller enable time, s.
    pub t_on: f64,
    /// Reference kind.
    pub trajectory: TrajectoryKind,
    /// Reference amplitude (cubic step height, sine amplitude), mm.
    pub amplitude: f64,
    /// Sine frequency, Hz.
    pub frequency: f64,
    /// Time at which the reference starts moving, s.
    pub trajectory_start: f64,
    /// Position held by `hold`, mm.
    pub hold_position: f64,
    /// Continuous or digital time.
    pub time: TimeKind,
    /// Disturbance kind.
    pub disturbance: DisturbanceKind,
    /// Amplitude of constant, step, sine and random disturbances, N.
    pub disturbance_amplitude: f64,
    /// Time of the step, s.
    pub disturbance_time: f64,
    /// Frequency of the sine disturbance, Hz.
    pub disturbance_frequency: f64,
    /// Rate bound of the random disturbance, N/s.
    pub disturbance_rate: f64,
    /// Knot spacing of the random disturbance, s.
    pub disturbance_spacing: f64,
    /// Parameter-cycling amplitude (MODEL.md §6), 0 ≤ a < 1.
    pub cycling: f64,
    /// Lower set-point limit, mbar gauge.
    pub p_min: f64,
    /// Upper set-point limit, mbar gauge.
    pub p_max: f64,
    /// Calibration pressure before `t_on`, mbar gauge.
    pub p_rest: f64,
    /// Seed of sensor noise and random disturbances.
    pub seed: u64,
}

impl Default for RunSection {
    fn default() -> Self {
        Self {
            duration: None,
            t_on: 4.0,
            trajectory: TrajectoryKind::Cubic,
            amplitude: 1.0,
            frequency: 0.05,
            trajectory_start: 4.0,
            hold_position: 0.0,
            time: TimeKind::Continuous,
            disturbance: DisturbanceKind::PaperLog,
            disturbance_amplitude: 0.1,
            disturbance_time: 10.0,
            disturbance_frequency: 0.5,
            disturbance_rate: 0.2,
            disturbance_spacing: 0.5,
            cycling: 0.0,
            p_min: 30.0,
            p_max: 400.0,
            p_rest: 150.0,
            seed: 1,
        }
    }
}

/// `[solver]`: integrator settings.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSection {
    /// Longest integrator step, s: an upper bound on the step the engine chooses
    /// ([`crate::step_rule`]); `None` leaves the step to the engine.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step: Option<f64>,
}

impl SolverSection {
    /// The upper bound, s (∞ when none is given).
    pub fn longest_step(&self) -> f64 {
        self.step.unwrap_or(f64::INFINITY)
    }
}

impl RunSection {
    /// Refuses values that no run can have: non-finite or negative times and rates, a cycling
    /// amplitude outside [0, 1), set-point limits out of order. The message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let r = self;
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("`{key}` must be a finite number > 0, got {v}"))
            }
        };
        let nonneg = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("`{key}` must be a finite number >= 0, got {v}"))
            }
        };
        if let Some(d) = r.duration {
            positive("duration", d)?;
        }
        nonneg("t_on", r.t_on)?;
        nonneg("amplitude", r.amplitude)?;
        positive("frequency", r.frequency)?;
        nonneg("trajectory_start", r.trajectory_start)?;
        nonneg("disturbance_time", r.disturbance_time)?;
        nonneg("disturbance_frequency", r.disturbance_frequency)?;
        nonneg("disturbance_rate", r.disturbance_rate)?;
        positive("disturbance_spacing", r.disturbance_spacing)?;
        if !r.disturbance_amplitude.is_finite() {
            return Err("`disturbance_amplitude` must be finite".into());
        }
        if !(0.0..1.0).contains(&r.cycling) {
            return Err(format!("`cycling` must be in [0, 1), got {}", r.cycling));
        }
        if !(r.p_min.is_finite() && r.p_max.is_finite() && r.p_min < r.p_max) {
            return Err(format!(
                "`p_min` ({}) must be below `p_max` ({})",
                r.p_min, r.p_max
            ));
        }
        if !r.p_rest.is_finite() {
            return Err("`p_rest` must be finite".into());
        }
        Ok(())
    }
}
