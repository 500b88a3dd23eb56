//! One cell of a gain-limit map: what each of its runs leaves behind (`RunRecord`), and the
//! cell's figures from them ([`CellSummary`]): the status counts ([`pouch_sim::analysis::classify`]), the
//! fraction ok with its 95 % Clopper–Pearson interval, p50 and p95 of the RMSE over the runs
//! that did not diverge, the median dominant frequency of the oscillating runs, the median RMS
//! of the high-passed error over the final window, the §8 bound (MODEL.md §8) and the
//! spectral-radius prediction ([`pouch_sim::analysis::sampled_stability`]), and the note that says in
//! words where prediction and simulation disagree, which to trust and why
//! ([`CellSummary::note`]). A cell is ok when at least [`OK_SHARE`] of its samples are.

use pouch_sim::analysis::classify::ClassifySettings;
use pouch_sim::analysis::sampled_stability::StabilityPrediction;
use pouch_sim::analysis::theory::Bound;
use pouch_sim::{RunOutcome, RunStatus};

use crate::map::gain_limits::OK_SHARE;
use crate::map::sweep::Cell;
use crate::sampling::special::clopper_pearson;
use crate::study::stats::quantile;

/// What one run of a cell leaves behind.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RunRecord {
    pub(crate) status: RunStatus,
    pub(crate) rmse_mm: f64,
    pub(crate) oscillation_hz: f64,
    pub(crate) oscillation_error_mm: f64,
}

impl RunRecord {
    /// What the map keeps of a run's outcome.
    pub(crate) fn of(o: &RunOutcome) -> Self {
        RunRecord {
            status: o.status,
            rmse_mm: o.metrics.rmse_mm,
            oscillation_hz: o.oscillation.frequency_hz,
            oscillation_error_mm: o.oscillation.error_rms_mm,
        }
    }
}

/// The figures of one cell.
#[derive(Debug, Clone)]
pub struct CellSummary {
    /// The cell.
    pub cell: Cell,
    /// Samples run.
    pub n: u64,
    /// Runs per status: ok, diverged, oscillating, saturated.
    pub n_ok: u64,
    /// Diverged runs.
    pub n_diverged: u64,
    /// Oscillating runs.
    pub n_oscillating: u64,
    /// Saturated runs.
    pub n_saturated: u64,
    /// Runs that track poorly.
    pub n_poor_tracking: u64,
    /// 95 % Clopper–Pearson interval of the fraction ok.
    pub fraction_ok_ci: (f64, f64),
    /// Median RMSE of the runs that did not diverge, mm.
    pub rmse_p50_mm: f64,
    /// 95th percentile of the same, mm.
    pub rmse_p95_mm: f64,
    /// Median dominant frequency of the oscillating runs, Hz.
    pub oscillation_hz: f64,
    /// Median RMS of the high-passed error over the final window of the runs that did not
    /// diverge, mm (what is left of a limit cycle; compare with `[classify] error_rms_mm`).
    pub oscillation_error_p50_mm: f64,
    /// The §8 bound with the cell's gains (none for PID).
    pub bound: Option<Bound>,
    /// The spectral-radius prediction (none in continuous time).
    pub prediction: Option<StabilityPrediction>,
    /// At least 95 % of the samples ok.
    pub cell_ok: bool,
}

impl CellSummary {
    /// Fraction of ok samples.
    pub fn fraction_ok(&self) -> f64 {
        self.n_ok as f64 / self.n.max(1) as f64
    }

    /// Whether prediction and simulation agree (none without a prediction).
    pub fn agreement(&self) -> Option<bool> {
        self.prediction.map(|p| p.stable() == self.cell_ok)
    }

    /// A cell of `n` samples, `n_ok` of them ok and the rest oscillating at 16 Hz (0.02 mm),
    /// RMSE p50/p95 0.05/0.1 mm, without bound or prediction.
    #[cfg(test)]
    pub(crate) fn for_test(cell: Cell, n: u64, n_ok: u64) -> Self {
        Self {
            cell,
            n,
            n_ok,
            n_diverged: 0,
            n_oscillating: n - n_ok,
            n_saturated: 0,
            n_poor_tracking: 0,
            fraction_ok_ci: clopper_pearson(n_ok, n, 0.05),
            rmse_p50_mm: 0.05,
            rmse_p95_mm: 0.1,
            oscillation_hz: 16.0,
            oscillation_error_p50_mm: 0.02,
            bound: None,
            prediction: None,
            cell_ok: n_ok as f64 >= OK_SHARE * n as f64,
        }
    }

    /// The count of each failing status ([`RunStatus::FAILURES`] order).
    pub fn failures(&self) -> [(RunStatus, u64); 4] {
        [
            (RunStatus::Diverged, self.n_diverged),
            (RunStatus::Oscillating, self.n_oscillating),
            (RunStatus::Saturated, self.n_saturated),
            (RunStatus::PoorTracking, self.n_poor_tracking),
        ]
    }

    /// The most frequent failing status (the first in precedence on a tie), if any run failed.
    pub fn dominant_failure(&self) -> Option<RunStatus> {
        self.failures()
            .into_iter()
            .filter(|f| f.1 > 0)
            .fold(None, |best: Option<(RunStatus, u64)>, f| match best {
                Some(b) if b.1 >= f.1 => Some(b),
                _ => Some(f),
            })
            .map(|f| f.0)
    }

    /// What the map says about the cell, in words: the simulated verdict, and where the
    /// prediction disagrees with it, which to trust and why. `classify` holds the thresholds.
    pub fn note(&self, classify: &ClassifySettings) -> String {
        let sim = format!(
            "{:.0} % of {} samples ok ({} diverged, {} oscillating, {} saturated, {} poor tracking)",
            100.0 * self.fraction_ok(),
            self.n,
            self.n_diverged,
            self.n_oscillating,
            self.n_saturated,
            self.n_poor_tracking,
        );
        let Some(p) = self.prediction else {
            return format!(
                "{sim}; no prediction (continuous time, or a delay beyond {} sampling periods)",
                pouch_sim::analysis::sampled_stability::MAX_PREDICTION_DELAY_PERIODS
            );
        };
        let rho = format!("ρ = {:.3}", p.rho_max);
        if p.stable() == self.cell_ok {
            return format!(
                "agree: predicted {} ({rho}); {sim}",
                if p.stable() { "stable" } else { "unstable" }
            );
        }
        if !p.stable() {
            // Unstable in small signals, tracking in the simulation.
            return format!(
                "DISAGREE, trust the simulation: the linearised loop is unstable ({rho}, {:.1} Hz), but the growth saturates in a small limit cycle — {:.4} mm RMS of high-passed error (median), below the {} mm threshold (one encoder step) — bounded by the flow law's square root, the quantizers and the clamps; {sim}. The loop tracks; the prediction only warns of that residual cycle",
                p.frequency_hz, self.oscillation_error_p50_mm, classify.error_rms_mm
            );
        }
        let why = match self.dominant_failure() {
            Some(RunStatus::Oscillating) => format!(
                "the simulated loop sustains a limit cycle ({:.1} Hz, {}): encoder and DAC steps, sensor noise or the clamps keep it going, and the prediction, with exact sensors and no clamps, cannot see them",
                self.oscillation_hz,
                if self.oscillation_error_p50_mm > classify.error_rms_mm {
                    format!("{:.4} mm RMS of error", self.oscillation_error_p50_mm)
                } else {
                    format!(
                        "in the set points: the error stays at {:.4} mm RMS, under the {} mm threshold, while the command chatters beyond {} mbar",
                        self.oscillation_error_p50_mm,
                        classify.error_rms_mm,
                        classify.command_rms_mbar
                    )
                }
            ),
            Some(RunStatus::PoorTracking) => format!(
                "the loop is stable but does not follow the reference (RMSE above {} of the reference's RMS): stability is not tracking",
                classify.tracking_share
            ),
            Some(RunStatus::Saturated) => "the set points sit at the clamps, which the small-signal prediction leaves out".into(),
            Some(RunStatus::Diverged) => "runs hit a stroke end or blow up: a large-signal failure the small-signal prediction does not cover".into(),
            _ => "the samples' spread: some of the uncertain plants fail".into(),
        };
        let spread = if self.fraction_ok_ci.1 >= OK_SHARE {
            " (the interval of the fraction ok reaches 95 %: more samples may decide the cell)"
        } else {
            ""
        };
        format!(
            "DISAGREE, trust the simulation: predicted stable ({rho}), but {why}; {sim}{spread}"
        )
    }
}

/// The figures of `cell` from its runs (in sample order), with its §8 bound and prediction.
pub(crate) fn summarize_cell(
    cell: &Cell,
    runs: &[RunRecord],
    bound: Option<Bound>,
    prediction: Option<StabilityPrediction>,
) -> CellSummary {
    let count = |s: RunStatus| runs.iter().filter(|r| r.status == s).count() as u64;
    let n = runs.len() as u64;
    let n_ok = count(RunStatus::Ok);
    let mut rmse: Vec<f64> = runs
        .iter()
        .filter(|r| r.status != RunStatus::Diverged && r.rmse_mm.is_finite())
        .map(|r| r.rmse_mm)
        .collect();
    rmse.sort_by(f64::total_cmp);
    let mut residual: Vec<f64> = runs
        .iter()
        .filter(|r| r.status != RunStatus::Diverged && r.oscillation_error_mm.is_finite())
        .map(|r| r.oscillation_error_mm)
        .collect();
    residual.sort_by(f64::total_cmp);
    let mut hz: Vec<f64> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Oscillating && r.oscillation_hz.is_finite())
        .map(|r| r.oscillation_hz)
        .collect();
    hz.sort_by(f64::total_cmp);
    let q = |v: &[f64], p: f64| {
        if v.is_empty() {
            f64::NAN
        } else {
            quantile(v, p)
        }
    };
    CellSummary {
        cell: cell.clone(),
        n,
        n_ok,
        n_diverged: count(RunStatus::Diverged),
        n_oscillating: count(RunStatus::Oscillating),
        n_saturated: count(RunStatus::Saturated),
        n_poor_tracking: count(RunStatus::PoorTracking),
        fraction_ok_ci: clopper_pearson(n_ok, n, 0.05),
        rmse_p50_mm: q(&rmse, 0.5),
        rmse_p95_mm: q(&rmse, 0.95),
        oscillation_hz: q(&hz, 0.5),
        oscillation_error_p50_mm: q(&residual, 0.5),
        bound,
        prediction,
        cell_ok: n > 0 && n_ok as f64 >= OK_SHARE * n as f64,
    }
}

/// `v` when it is finite (a null in the tables otherwise).
pub(crate) fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn predicted(rho: f64) -> Option<StabilityPrediction> {
        Some(StabilityPrediction {
            rho_max: rho,
            rho_median: rho,
            frequency_hz: 16.7,
            points: 18,
        })
    }

    fn cell(n_ok: u64, rho: f64) -> CellSummary {
        let c = Cell {
            controller: 0,
            values: vec![0.01],
        };
        CellSummary {
            prediction: predicted(rho),
            oscillation_error_p50_mm: 0.003,
            ..CellSummary::for_test(c, 200, n_ok)
        }
    }

    #[test]
    fn notes_say_which_to_trust_and_why() {
        let classify = ClassifySettings::default();
        // Table 2 PID at 10 ms: unstable in small signals, every sample ok.
        let note = cell(200, 1.2).note(&classify);
        assert!(note.starts_with("DISAGREE, trust the simulation"), "{note}");
        assert!(note.contains("saturates in a small limit cycle"), "{note}");
        assert!(note.contains("0.0030 mm"), "{note}");
        assert!(
            note.contains("below the 0.01 mm threshold (one encoder step)"),
            "{note}"
        );
        assert!(note.contains("100 % of 200 samples ok"), "{note}");
        // Predicted stable, but oscillating: quantization the prediction cannot see.
        let loud = CellSummary {
            oscillation_error_p50_mm: 0.02,
            ..cell(0, 0.9)
        };
        let note = loud.note(&classify);
        assert!(note.contains("predicted stable (ρ = 0.900)"), "{note}");
        assert!(
            note.contains("limit cycle (16.0 Hz, 0.0200 mm RMS of error)"),
            "{note}"
        );
        assert!(note.contains("exact sensors"), "{note}");
        // A cycle in the set points only (velocity quanta at 1 ms): said so.
        let quiet = CellSummary {
            oscillation_error_p50_mm: 0.0026,
            ..cell(0, 0.999)
        };
        let note = quiet.note(&classify);
        assert!(note.contains("in the set points"), "{note}");
        assert!(
            note.contains("the command chatters beyond 20 mbar"),
            "{note}"
        );
        // Agreement is said as such; 186 of 200 (93 %) reaches 95 % in its interval.
        assert!(
            cell(0, 1.5)
                .note(&classify)
                .starts_with("agree: predicted unstable")
        );
        let close = cell(186, 0.9);
        assert!(!close.cell_ok);
        assert!(close.note(&classify).contains("more samples may decide"));
        assert_eq!(close.dominant_failure(), Some(RunStatus::Oscillating));
    }
}
