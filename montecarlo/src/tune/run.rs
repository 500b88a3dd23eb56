//! `pouch-mc tune`: the whole command, from study file to output folder.
//!
//! Per tuned controller: N samples of `[uncertainty]` are drawn once (seed stream `seed`) and
//! every candidate runs on all of them (common random numbers, rayon over batches of four
//! samples, outcomes in sample order: the same for any thread count); the search
//! ([`crate::tune::search`]) minimises the cost of [`crate::tune::objective`]. Each candidate
//! also gets the spectral radius of its nominal linearised loop
//! ([`pouch_sim::analysis::sampled_stability`]), and with `[tune] prune_rho` a candidate above it is not
//! simulated (counted and reported as pruned).
//!
//! **Validation**: the winner, its gains rounded to four significant digits (as `best.toml`
//! writes them), and the study's own gains (the baseline) are re-run on
//! `validation_factor × N` fresh samples from a different seed stream
//! ([`validation_seed`]); the reported figures, the verdict and `best.toml` use those.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use indicatif::ProgressBar;
use serde::Serialize;

use pouch_sim::analysis::sampled_stability::{StabilityPrediction, predict};
use pouch_sim::config::study::Study;
use pouch_sim::controller::ControllerSpec;
use pouch_sim::run::closed_loop::{RunOutcome, Scenario};

use crate::McError;
use crate::output::origin::Origin;
use crate::sampling::uncertainty::{Draw, Sampler, Uncertainty, splitmix64};
use crate::study::run::{read_study, thread_pool};
use crate::study::runner::{progress_bar, run_on_draws};
use crate::study::stats::{Figures, PairedSummary, RunFigures};
use crate::tune::objective::{CandidateFigures, least_samples};
use crate::tune::search::{Phase, SearchSettings, StopReason, search};
use crate::tune::settings::{ControllerTune, TuneSettings};

/// Seconds between the linearisation points of the spectral-radius prediction.
pub const PREDICTION_SPACING: f64 = 1.0;

/// Significant digits of the winner's gains (as written to `best.toml`, and validated).
pub const DIGITS: i32 = 4;

/// Options of `tune`.
#[derive(Debug, Clone)]
pub struct TuneOptions {
    /// Samples per candidate (N).
    pub samples: u64,
    /// Candidates per controller (default: `[tune] budget`).
    pub budget: Option<usize>,
    /// Tune only this controller (kind or 1-based position).
    pub controller: Option<String>,
    /// Output folder.
    pub out: PathBuf,
    /// Master seed (default: the study's `[run] seed`).
    pub seed: Option<u64>,
    /// Worker threads (default: every core).
    pub threads: Option<usize>,
    /// Replace earlier results.
    pub force: bool,
    /// Draw a progress bar.
    pub progress: bool,
}

/// One simulated (or pruned) candidate.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// The controller with the candidate's gains.
    pub spec: ControllerSpec,
    /// Where the search put it.
    pub phase: Phase,
    /// Its figures over the N samples.
    pub figures: CandidateFigures,
    /// The nominal loop's prediction (none in continuous time).
    pub prediction: Option<StabilityPrediction>,
    /// Not simulated: ρ above `prune_rho`.
    pub pruned: bool,
}

/// What the fresh samples say of the winner against the baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The winner meets the constraint and its objective is no worse than the baseline's.
    Improves,
    /// The winner meets the constraint but its objective is worse than the baseline's.
    NoBetter,
    /// The winner does not meet the constraint on the fresh samples; the baseline does.
    KeepBaseline,
    /// Neither meets the constraint: no robust gains were found in the ranges.
    NoneRobust,
}

impl Verdict {
    /// The verdict in words.
    pub fn describe(&self) -> &'static str {
        match self {
            Verdict::Improves => {
                "tuned gains meet the constraint and are no worse than the baseline"
            }
            Verdict::NoBetter => {
                "tuned gains meet the constraint but are worse than the baseline on fresh samples: keep the baseline"
            }
            Verdict::KeepBaseline => {
                "tuned gains miss the constraint on fresh samples: keep the baseline"
            }
            Verdict::NoneRobust => {
                "neither the tuned nor the baseline gains meet the constraint: no robust gains in these ranges"
            }
        }
    }

    /// The recommended controller: the winner or the baseline.
    pub fn recommends_winner(&self) -> bool {
        matches!(self, Verdict::Improves | Verdict::NoneRobust)
    }
}

/// The tuning of one controller.
#[derive(Debug, Clone)]
pub struct ControllerResult {
    /// What was tuned.
    pub tune: ControllerTune,
    /// Every candidate, in evaluation order.
    pub candidates: Vec<Candidate>,
    /// Index of the best candidate.
    pub best: usize,
    /// Why the search stopped.
    pub stop: StopReason,
    /// The winner, gains rounded to [`DIGITS`] significant digits.
    pub winner: ControllerSpec,
    /// The study's own controller.
    pub baseline: ControllerSpec,
    /// The winner on the fresh samples.
    pub winner_validated: CandidateFigures,
    /// The baseline on the same fresh samples.
    pub baseline_validated: CandidateFigures,
    /// The winner's prediction.
    pub winner_prediction: Option<StabilityPrediction>,
    /// The baseline's prediction.
    pub baseline_prediction: Option<StabilityPrediction>,
    /// RMSE(winner) − RMSE(baseline) on the fresh samples: where neither diverged, and where
    /// both are ok.
    pub paired: PairedSummary,
    /// What the fresh samples say.
    pub verdict: Verdict,
}

impl ControllerResult {
    /// Candidates pruned by the spectral radius.
    pub fn pruned(&self) -> usize {
        self.candidates.iter().filter(|c| c.pruned).count()
    }

    /// The searched gains the winner holds at an end of their range (within 0.1 % of the
    /// range, in its scale): the optimum may lie beyond, and the range wants widening.
    pub fn at_bounds(&self) -> Vec<String> {
        let gains = self.winner.gains();
        self.tune
            .ranges
            .iter()
            .filter_map(|r| {
                let v = gains.iter().find(|(n, _)| *n == r.name)?.1;
                let u = r.position(v);
                (!(1e-3..=1.0 - 1e-3).contains(&u)).then(|| {
                    format!(
                        "{} = {v} at its {} bound",
                        r.name,
                        if u < 0.5 { "lower" } else { "upper" }
                    )
                })
            })
            .collect()
    }
}

/// Where a tuning's numbers came from.
#[derive(Debug, Clone, Serialize)]
pub struct TuneProvenance {
    /// Tool, version, study file and its SHA-256, the search samples' master seed and
    /// generator.
    #[serde(flatten)]
    pub origin: Origin,
    /// Samples per candidate.
    pub samples: u64,
    /// Seed of the validation samples.
    pub validation_seed: u64,
    /// Validation samples.
    pub validation_samples: u64,
    /// Candidates per controller.
    pub budget: usize,
    /// The objective (`p95`, …).
    pub objective: String,
    /// The chance constraint's least lower bound.
    pub min_fraction_ok: f64,
    /// Its interval's confidence.
    pub confidence: f64,
    /// Whether every search ran to its end (false after Ctrl-C).
    pub complete: bool,
}

/// A finished tuning.
#[derive(Debug)]
pub struct TuneResult {
    /// The study.
    pub study: Study,
    /// Its `[tune]` (with the budget used).
    pub settings: TuneSettings,
    /// Per tuned controller.
    pub controllers: Vec<ControllerResult>,
    /// Provenance.
    pub provenance: TuneProvenance,
    /// Wall time, s.
    pub seconds: f64,
}

/// The validation samples' seed stream: derived from the search's, never equal to it.
pub fn validation_seed(seed: u64) -> u64 {
    splitmix64(seed ^ 0x7661_6c69_6461_7465)
}

/// `value` rounded to `digits` significant digits.
pub fn round_significant(value: f64, digits: i32) -> f64 {
    if value == 0.0 || !value.is_finite() {
        return value;
    }
    let scale = 10f64.powi(digits - 1 - value.abs().log10().floor() as i32);
    let r = (value * scale).round() / scale;
    // Printing the rounded value must give the value validated: go through its shortest text.
    format!("{r}").parse().unwrap_or(r)
}

fn draws(
    name: &str,
    study: &Study,
    unc: &Uncertainty,
    seed: u64,
    n: u64,
) -> Result<Vec<Draw>, McError> {
    let sampler = Sampler::new(study, unc, seed, n);
    (0..n)
        .map(|i| sampler.draw(i))
        .collect::<Result<_, _>>()
        .map_err(|d| McError::Usage(format!("{name}: {d}")))
}

fn with_controller(study: &Study, c: usize, spec: ControllerSpec) -> Scenario {
    let mut s = study.scenario(c);
    s.controller = spec;
    s
}

/// Applies `--budget` and `--controller` to the study's `[tune]` settings and refuses sample
/// counts that cannot show the required fraction ok (or are out of bounds).
fn apply_options(
    settings: &mut TuneSettings,
    study: &Study,
    name: &str,
    opts: &TuneOptions,
) -> Result<(), McError> {
    if let Some(b) = opts.budget {
        if b == 0 || b > crate::tune::settings::MAX_BUDGET {
            return Err(McError::Usage(format!(
                "--budget must be in [1, {}], got {b}",
                crate::tune::settings::MAX_BUDGET
            )));
        }
        settings.budget = b;
    }
    if let Some(kind) = &opts.controller {
        let wanted = study.find_controller(kind)?;
        settings.controllers.retain(|c| c.controller == wanted);
        if settings.controllers.is_empty() {
            return Err(McError::Study(pouch_sim::StudyError::Invalid {
                path: name.to_string(),
                section: "tune".into(),
                message: format!(
                    "--controller {kind}: the study has no [tune.{kind}] table naming its gains"
                ),
            }));
        }
    }
    crate::study::run::RunOptions {
        samples: opts.samples,
        out: opts.out.clone(),
        seed: None,
        threads: opts.threads,
        shard: None,
        force: opts.force,
        progress: false,
        resume: false,
        checkpoint_every: crate::study::runner::CHUNK,
        note: |_| {},
    }
    .check_counts()?;
    let least = least_samples(settings);
    if opts.samples < least {
        return Err(McError::Usage(format!(
            "--samples {}: with fewer than {least} samples not even all ok can show a fraction ok ≥ {} at {} % confidence (Clopper–Pearson); use --samples {least} or more",
            opts.samples,
            settings.min_fraction_ok,
            100.0 * settings.confidence
        )));
    }
    Ok(())
}

/// What the search and the validation of every tuned controller read.
struct Tuning<'a> {
    study: &'a Study,
    settings: &'a TuneSettings,
    /// The N samples every candidate runs on.
    search_draws: &'a [Draw],
    /// The fresh samples of the validation.
    fresh: &'a [Draw],
    samples: u64,
    validation_n: u64,
    seed: u64,
    pool: &'a rayon::ThreadPool,
    progress: &'a ProgressBar,
}

/// A controller's search: every candidate evaluated (in order), the best, why it stopped.
struct Searched {
    candidates: Vec<Candidate>,
    best: usize,
    stop: StopReason,
}

impl Tuning<'_> {
    /// Searches the gains of `ct` ([`search`], from its baseline), each candidate on the search
    /// samples unless its prediction prunes it.
    fn search(&self, ct: &ControllerTune, interrupt: &AtomicBool) -> Searched {
        let (study, settings, c) = (self.study, self.settings, ct.controller);
        let evaluate = |u: &[f64]| {
            let values: Vec<f64> = ct.ranges.iter().zip(u).map(|(r, u)| r.at(*u)).collect();
            let spec = ct.spec(study, &values);
            let template = with_controller(study, c, spec);
            let prediction = predict(&template, PREDICTION_SPACING);
            let pruned = matches!((settings.prune_rho, prediction), (Some(limit), Some(p)) if p.rho_max > limit);
            let figures = if pruned {
                CandidateFigures::pruned(prediction.map_or(f64::NAN, |p| p.rho_max))
            } else {
                let outcomes = self
                    .pool
                    .install(|| run_on_draws(&template, self.search_draws));
                CandidateFigures::of(&outcomes, settings)
            };
            self.progress.inc(self.samples);
            let cost = figures.cost;
            (
                cost,
                Candidate {
                    spec,
                    phase: Phase::Start,
                    figures,
                    prediction,
                    pruned,
                },
            )
        };
        let baseline_u: Vec<f64> = ct
            .ranges
            .iter()
            .zip(ct.baseline(study))
            .map(|(r, v)| r.position(v))
            .collect();
        let found = search(
            ct.ranges.len(),
            Some(baseline_u),
            SearchSettings {
                budget: settings.budget,
                starts: settings.starts,
                seed: splitmix64(self.seed ^ c as u64),
            },
            interrupt,
            &evaluate,
        );
        let candidates: Vec<Candidate> = found
            .evaluations
            .into_iter()
            .map(|e| Candidate {
                phase: e.phase,
                ..e.figures
            })
            .collect();
        Searched {
            candidates,
            best: found.best,
            stop: found.stop,
        }
    }

    /// Validates the search's best of `ct` (its gains rounded to [`DIGITS`]) against the
    /// study's own gains on the fresh samples, and gives the verdict.
    fn validate(&self, ct: &ControllerTune, searched: Searched) -> ControllerResult {
        let (study, settings, c) = (self.study, self.settings, ct.controller);
        let winner = rounded(searched.candidates[searched.best].spec, ct);
        let baseline = study.controllers[c];
        let run = |spec: ControllerSpec| -> Vec<RunOutcome> {
            let out = self
                .pool
                .install(|| run_on_draws(&with_controller(study, c, spec), self.fresh));
            self.progress.inc(self.validation_n);
            out
        };
        let (w_out, b_out) = (run(winner), run(baseline));
        let winner_validated = CandidateFigures::of(&w_out, settings);
        let baseline_validated = CandidateFigures::of(&b_out, settings);
        ControllerResult {
            tune: ct.clone(),
            best: searched.best,
            stop: searched.stop,
            winner,
            baseline,
            winner_prediction: predict(&with_controller(study, c, winner), PREDICTION_SPACING),
            baseline_prediction: predict(&with_controller(study, c, baseline), PREDICTION_SPACING),
            paired: paired(&w_out, &b_out),
            verdict: verdict(&winner_validated, &baseline_validated),
            winner_validated,
            baseline_validated,
            candidates: searched.candidates,
        }
    }
}

/// `spec` with each tuned gain of `ct` rounded to [`DIGITS`] significant digits.
fn rounded(spec: ControllerSpec, ct: &ControllerTune) -> ControllerSpec {
    let mut winner = spec;
    for r in &ct.ranges {
        let v = winner
            .gains()
            .iter()
            .find(|(n, _)| *n == r.name)
            .expect("a gain of the law")
            .1;
        winner
            .set_gain(&r.name, round_significant(v, DIGITS))
            .expect("a gain of the law");
    }
    winner
}

/// The verdict of the validated winner against the validated baseline.
fn verdict(winner: &CandidateFigures, baseline: &CandidateFigures) -> Verdict {
    match (winner.feasible, baseline.feasible) {
        (true, false) => Verdict::Improves,
        (true, true) if winner.objective_mm <= baseline.objective_mm => Verdict::Improves,
        (true, true) => Verdict::NoBetter,
        (false, true) => Verdict::KeepBaseline,
        (false, false) => Verdict::NoneRobust,
    }
}

/// Runs `tune` on the study at `path`.
pub fn run_tune(
    path: &Path,
    opts: &TuneOptions,
    interrupt: &AtomicBool,
) -> Result<TuneResult, McError> {
    let name = path.display().to_string();
    let (study, text) = read_study(path)?;
    let mut settings = TuneSettings::from_study(&study)?;
    let unc = Uncertainty::from_study(&study).map_err(McError::Uncertainty)?;
    apply_options(&mut settings, &study, &name, opts)?;
    let validation_n = opts
        .samples
        .checked_mul(settings.validation_factor)
        .filter(|n| *n <= crate::study::run::MAX_SAMPLES)
        .ok_or_else(|| McError::Usage("--samples × validation_factor is too large".into()))?;
    let started = Instant::now();
    let seed = opts.seed.unwrap_or(study.run.seed);
    let vseed = validation_seed(seed);
    let search_draws = draws(&name, &study, &unc, seed, opts.samples)?;
    let fresh = draws(&name, &study, &unc, vseed, validation_n)?;
    let mut folder = crate::output::folder::ResultFolder::open(&opts.out, opts.force)?;
    folder.notes.iter().for_each(|n| eprintln!("pouch-mc: {n}"));
    let pool = thread_pool(opts.threads)?;
    let per_controller = settings.budget as u64 * opts.samples + 2 * validation_n;
    let progress = progress_bar(
        per_controller * settings.controllers.len() as u64,
        opts.progress,
    );
    let tuning = Tuning {
        study: &study,
        settings: &settings,
        search_draws: &search_draws,
        fresh: &fresh,
        samples: opts.samples,
        validation_n,
        seed,
        pool: &pool,
        progress: &progress,
    };
    let mut results = Vec::new();
    let mut complete = true;
    for ct in &settings.controllers {
        let searched = tuning.search(ct, interrupt);
        if searched.stop == StopReason::Interrupted {
            complete = false;
        }
        results.push(tuning.validate(ct, searched));
        if !complete {
            break;
        }
    }
    progress.finish_and_clear();
    let provenance = TuneProvenance {
        origin: Origin::new("pouch-mc tune", &name, &text, seed),
        samples: opts.samples,
        validation_seed: vseed,
        validation_samples: validation_n,
        budget: settings.budget,
        objective: settings.objective.name(),
        min_fraction_ok: settings.min_fraction_ok,
        confidence: settings.confidence,
        complete,
    };
    let mut result = TuneResult {
        study,
        settings,
        controllers: results,
        provenance,
        seconds: 0.0,
    };
    crate::tune::output::write(&result, &mut folder)?;
    result.seconds = started.elapsed().as_secs_f64();
    Ok(result)
}

/// The paired comparison of the winner (a) and the baseline (b) on the same samples
/// ([`crate::study::stats`]' paired summary: over the samples where neither diverged, and where both
/// are ok).
fn paired(winner: &[RunOutcome], baseline: &[RunOutcome]) -> PairedSummary {
    let mut figures = Figures::with_capacity(2, winner.len());
    for (i, (w, b)) in winner.iter().zip(baseline).enumerate() {
        for (c, o) in [w, b].into_iter().enumerate() {
            figures
                .push(RunFigures::new(i as u64, c, o.status, &o.metrics))
                .expect("in order");
        }
    }
    figures.statistics().pairs.remove(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_keeps_four_significant_digits_and_prints_back() {
        assert_eq!(round_significant(123.456, 4), 123.5);
        assert_eq!(round_significant(0.0123456, 4), 0.01235);
        assert_eq!(round_significant(98765.0, 4), 98770.0);
        assert_eq!(format!("{}", round_significant(0.1 + 0.2, 4)), "0.3");
        assert_ne!(validation_seed(1), 1);
        assert_ne!(validation_seed(1), validation_seed(2));
    }
}
