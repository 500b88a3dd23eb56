//! The summary of one run that `pouch-mc trace` prints: a table, or one JSON object.

use serde::Serialize;

use pouch_sim::closed_loop::{RunOutcome, Scenario, TimeMode};
use pouch_sim::theory::{self, TheoryConstants};

/// The §8 bound in report units.
#[derive(Debug, Clone, Serialize)]
pub struct BoundReport {
    /// ρ, mm.
    pub rho_mm: f64,
    /// Smallest α for which it holds, s⁻¹.
    pub alpha_min: f64,
    /// Whether K2 > K1 (nested only; true otherwise).
    pub k2_exceeds_k1: bool,
    /// Whether the gains meet every condition.
    pub conditions_met: bool,
}

/// The Monte-Carlo sample a trace replays.
#[derive(Debug, Clone, Serialize)]
pub struct SampleReport {
    /// Sample index.
    pub index: u64,
    /// Master seed of the run.
    pub seed: u64,
    /// Seed of the sensor noise (as in `runs.parquet`).
    pub noise_seed: u64,
    /// Seed of a random disturbance (as in `runs.parquet`).
    pub disturbance_seed: u64,
    /// The drawn parameters by name.
    pub drawn: serde_json::Map<String, serde_json::Value>,
}

/// Everything `trace` reports about a run.
#[derive(Debug, Clone, Serialize)]
pub struct TraceReport {
    /// Study file.
    pub study: String,
    /// Controller id.
    pub controller: String,
    /// The gains by name.
    pub gains: serde_json::Map<String, serde_json::Value>,
    /// `continuous` or `digital`.
    pub time: String,
    /// `ok`, `diverged`, `oscillating` or `saturated`.
    pub status: String,
    /// RMSE of e from t_on, mm.
    pub rmse_mm: f64,
    /// RMS of the reference over the same samples, mm (the scale of `poor_tracking`).
    pub reference_rms_mm: f64,
    /// MAE, mm.
    pub mae_mm: f64,
    /// max |e|, mm.
    pub max_error_mm: f64,
    /// Peak gauge pressure of motor 1, mbar.
    pub peak_p1_mbar: f64,
    /// Peak gauge pressure of motor 2, mbar.
    pub peak_p2_mbar: f64,
    /// Time with a set point at a clamp, s.
    pub clamp_time_s: f64,
    /// Share of the time after t_on at a clamp.
    pub clamp_share: f64,
    /// RMS of the high-passed error over the final window, mm.
    pub oscillation_error_mm: f64,
    /// RMS of the high-passed differential command over the final window, mbar.
    pub oscillation_command_mbar: f64,
    /// Dominant oscillation frequency, Hz (null when not oscillating).
    pub oscillation_hz: Option<f64>,
    /// Time reached, s.
    pub t_end_s: f64,
    /// Stroke-end contacts.
    pub stroke_contacts: u64,
    /// Samples in the statistics.
    pub samples: usize,
    /// The §8 bound, or null for PID.
    pub bound: Option<BoundReport>,
    /// The CSV written.
    pub trace: String,
    /// Its data rows.
    pub rows: usize,
    /// The Monte-Carlo sample replayed (null for the nominal run).
    pub sample: Option<SampleReport>,
    /// What the study cannot mean as written.
    pub warnings: Vec<String>,
}

impl TraceReport {
    /// Collects the report of `outcome`.
    pub fn new(
        study: &str,
        scenario: &Scenario,
        theory_constants: &TheoryConstants,
        outcome: &RunOutcome,
        trace: &str,
        rows: usize,
    ) -> Self {
        let gains = scenario
            .controller
            .gains()
            .into_iter()
            .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
            .collect();
        let bound =
            theory::bound(&scenario.controller, &scenario.model, theory_constants).map(|b| {
                BoundReport {
                    rho_mm: b.rho_m * 1e3,
                    alpha_min: b.alpha_min,
                    k2_exceeds_k1: b.k2_exceeds_k1,
                    conditions_met: b.conditions_met,
                }
            });
        let m = &outcome.metrics;
        Self {
            study: study.to_string(),
            controller: scenario.controller.kind().id().to_string(),
            gains,
            time: match scenario.time {
                TimeMode::Continuous => "continuous".into(),
                TimeMode::Digital(_) => "digital".into(),
            },
            status: outcome.status.as_str().into(),
            rmse_mm: m.rmse_mm,
            reference_rms_mm: m.reference_rms_mm,
            mae_mm: m.mae_mm,
            max_error_mm: m.max_error_mm,
            peak_p1_mbar: m.peak_p1_mbar,
            peak_p2_mbar: m.peak_p2_mbar,
            clamp_time_s: m.clamp_time_s,
            clamp_share: outcome.clamp_share,
            oscillation_error_mm: outcome.oscillation.error_rms_mm,
            oscillation_command_mbar: outcome.oscillation.command_rms_mbar,
            oscillation_hz: Some(outcome.oscillation.frequency_hz).filter(|f| f.is_finite()),
            t_end_s: outcome.t_end,
            stroke_contacts: outcome.stroke_contacts,
            samples: m.samples,
            bound,
            trace: trace.to_string(),
            rows,
            sample: None,
            warnings: Vec::new(),
        }
    }

    /// A table for people.
    pub fn to_table(&self) -> String {
        let gains = self
            .gains
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect::<Vec<_>>()
            .join(", ");
        let mut out = String::new();
        let mut row = |k: &str, v: String| out.push_str(&format!("{k:<13}{v}\n"));
        row("study", self.study.clone());
        row("controller", format!("{} ({gains})", self.controller));
        row("time", self.time.clone());
        if let Some(s) = &self.sample {
            row("sample", sample_text(s));
        }
        row("status", self.status.clone());
        row("max |e|", format!("{:.4} mm", self.max_error_mm));
        row("MAE", format!("{:.6} mm", self.mae_mm));
        row(
            "RMSE",
            format!(
                "{:.6} mm ({:.2} of the reference's RMS, {:.4} mm)",
                self.rmse_mm,
                self.rmse_mm / self.reference_rms_mm,
                self.reference_rms_mm
            ),
        );
        row("peak P1", format!("{:.1} mbar", self.peak_p1_mbar));
        row("peak P2", format!("{:.1} mbar", self.peak_p2_mbar));
        row(
            "at a clamp",
            format!(
                "{:.3} s ({:.1} % of the time after t_on)",
                self.clamp_time_s,
                100.0 * self.clamp_share
            ),
        );
        row(
            "final window",
            format!(
                "high-passed error {:.4} mm RMS, command {:.1} mbar RMS{}",
                self.oscillation_error_mm,
                self.oscillation_command_mbar,
                self.oscillation_hz
                    .map(|f| format!(", oscillating at {f:.1} Hz"))
                    .unwrap_or_default()
            ),
        );
        row("§8 bound", self.bound_text());
        row("trace", format!("{} ({} rows)", self.trace, self.rows));
        out
    }

    /// The §8 bound in words: ρ and whether its conditions hold (none for PID).
    fn bound_text(&self) -> String {
        match &self.bound {
            Some(b) => format!(
                "ρ = {:.3e} mm; needs {}α > {:.3}: {}",
                b.rho_mm,
                if self.controller == "nested" {
                    "K2 > K1 and "
                } else {
                    ""
                },
                b.alpha_min,
                if b.conditions_met { "met" } else { "NOT met" }
            ),
            None => "none (PID)".into(),
        }
    }
}

/// A replayed sample in words: its index, the run's seed, its noise and disturbance seeds and
/// the drawn values.
fn sample_text(s: &SampleReport) -> String {
    let drawn = s
        .drawn
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!(
        "{} of the run with seed {} (noise seed {}, disturbance seed {}){}",
        s.index,
        s.seed,
        s.noise_seed,
        s.disturbance_seed,
        if drawn.is_empty() {
            String::new()
        } else {
            format!("; {drawn}")
        }
    )
}
