//! `pouch-mc trace`: one run, its time series as CSV — the nominal scenario, or with
//! `--sample I` exactly sample `I` of a Monte-Carlo run ([`sample_scenario`]: the same draw,
//! sensor-noise and disturbance seeds, so its figures equal the `runs.parquet` row bit for bit).
//!
//! Columns `t_s,x_mm,xd_mm,p1_mbar,p2_mbar,p1_cmd_mbar,p2_cmd_mbar,fd_hat_n`: gauge pressures,
//! one row per control update (digital) or every 1 ms (continuous); `fd_hat_n` is empty where
//! the controller has no observer or is not yet enabled.
//!
//! The command's steps: [`TracePlan::new`] reads and checks the study and the destination
//! before any run, [`TracePlan::run`] runs and writes the CSV and returns the report.

use std::path::Path;

use pouch_sim::closed_loop::{RunOutcome, Sample, Scenario, simulate};
use pouch_sim::units::{m_to_mm, pa_to_mbar_gauge};

use pouch_sim::study::Study;

use crate::McError;
use crate::output::write_atomically;
use crate::report::{SampleReport, TraceReport};
use crate::sweep::Sweep;
use crate::uncertainty::{Draw, Plan, Sampler, Uncertainty};

/// The CSV header.
pub const HEADER: &str = "t_s,x_mm,xd_mm,p1_mbar,p2_mbar,p1_cmd_mbar,p2_cmd_mbar,fd_hat_n";

/// Checks the parts of `study` a trace does not use (`[uncertainty]`, `[sweep]`), so that a
/// trace also validates the file a Monte-Carlo run or a gain map would read.
pub fn check_whole_study(study: &pouch_sim::study::Study) -> Result<(), McError> {
    Uncertainty::from_study(study).map_err(McError::Uncertainty)?;
    Sweep::from_study(study)?;
    Ok(())
}

/// A trace ready to run: the study, the scenario of the controller (nominal or replayed), and
/// the replayed sample with its draw.
#[derive(Debug, Clone)]
pub struct TracePlan {
    /// The study file as given.
    pub name: String,
    /// The study.
    pub study: Study,
    /// The scenario to run.
    pub scenario: Scenario,
    /// The replayed sample and its draw (with `--sample`).
    pub replay: Option<(Replay, Draw)>,
}

impl TracePlan {
    /// Reads the study at `path` (every section checked, [`check_whole_study`]), finds
    /// `controller` (a kind or a 1-based position), draws the replayed sample, and refuses an
    /// output `out` that cannot be written — all before any run.
    pub fn new(
        path: &Path,
        controller: &str,
        replay: Option<Replay>,
        out: &Path,
        force: bool,
    ) -> Result<Self, McError> {
        let study = Study::from_path(path)?;
        check_whole_study(&study)?;
        let index = study.find_controller(controller)?;
        let replay = replay
            .map(|r| sample_scenario(&study, index, &r).map(|d| (r, d)))
            .transpose()?;
        crate::output::check_writable(out, force)?;
        let (scenario, replay) = match replay {
            Some((r, (s, draw))) => (s, Some((r, draw))),
            None => (study.scenario(index), None),
        };
        Ok(Self {
            name: path.display().to_string(),
            study,
            scenario,
            replay,
        })
    }

    /// What the study says it will not do ([`Study::warnings`]).
    pub fn warnings(&self) -> Vec<String> {
        self.study.warnings()
    }

    /// Runs the trace, writes its CSV to `out` and returns the report.
    pub fn run(&self, out: &Path, force: bool) -> Result<TraceReport, McError> {
        let scenario = &self.scenario;
        let (outcome, samples) = run(scenario);
        write_csv(out, &samples, scenario.plant.p_atm, force)?;
        let report = TraceReport::new(
            &self.name,
            scenario,
            &self.study.theory,
            &outcome,
            &out.display().to_string(),
            samples.len(),
        );
        Ok(TraceReport {
            warnings: self.warnings(),
            sample: self.replay.as_ref().map(|(r, draw)| SampleReport {
                index: r.sample,
                seed: r.seed.unwrap_or(self.study.run.seed),
                noise_seed: draw.seed,
                disturbance_seed: draw.seed,
                drawn: drawn_values(&self.study, draw),
            }),
            ..report
        })
    }
}

/// Which sample of a Monte-Carlo run to replay.
#[derive(Debug, Clone, Copy)]
pub struct Replay {
    /// Sample index (0-based, as in `runs.parquet`).
    pub sample: u64,
    /// Master seed of the run (default: the study's `[run] seed`).
    pub seed: Option<u64>,
    /// Samples of the run (`--samples`): needed for a Latin hypercube, whose sample `I`
    /// depends on the count.
    pub samples: Option<u64>,
}

/// The scenario of controller `index` on sample `replay.sample` of a Monte-Carlo run of
/// `study`, and its draw.
pub fn sample_scenario(
    study: &pouch_sim::study::Study,
    index: usize,
    replay: &Replay,
) -> Result<(Scenario, Draw), McError> {
    let unc = Uncertainty::from_study(study).map_err(McError::Uncertainty)?;
    let i = replay.sample;
    let total = match (unc.plan, replay.samples) {
        (_, Some(n)) if i >= n => {
            return Err(McError::Usage(format!(
                "--sample {i} is not one of the run's {n} samples (0 to {})",
                n.saturating_sub(1)
            )));
        }
        (_, Some(n)) => n,
        (Plan::LatinHypercube, None) if unc.dimensions() > 0 => {
            return Err(McError::Usage(format!(
                "{}: [uncertainty] draws a Latin hypercube, whose sample {i} depends on the sample count: give --samples N as in the run",
                study.path
            )));
        }
        (_, None) => i.saturating_add(1),
    };
    let seed = replay.seed.unwrap_or(study.run.seed);
    let draw = Sampler::new(study, &unc, seed, total)
        .draw(i)
        .map_err(|e| McError::Usage(format!("{}: {e}", study.path)))?;
    Ok((crate::runner::scenario(study, index, &draw), draw))
}

/// The drawn values of `draw` by their column names.
pub fn drawn_values(
    study: &pouch_sim::study::Study,
    draw: &Draw,
) -> serde_json::Map<String, serde_json::Value> {
    let columns = Uncertainty::from_study(study)
        .map(|u| u.columns())
        .unwrap_or_default();
    columns
        .into_iter()
        .zip(&draw.values)
        .map(|(k, v)| (k, serde_json::json!(v)))
        .collect()
}

/// Runs `scenario` and keeps its samples.
pub fn run(scenario: &Scenario) -> (RunOutcome, Vec<Sample>) {
    let mut samples = Vec::new();
    let outcome = simulate(scenario, |s| samples.push(*s));
    (outcome, samples)
}

/// One CSV row for `s` (mm, mbar gauge, N).
pub fn csv_row(s: &Sample, p_atm: f64) -> String {
    let fd = s.fd_hat.map(|f| format!("{f:.6}")).unwrap_or_default();
    format!(
        "{:.6},{:.7},{:.7},{:.4},{:.4},{:.4},{:.4},{}",
        s.t,
        m_to_mm(s.x),
        m_to_mm(s.xd),
        pa_to_mbar_gauge(s.p1, p_atm),
        pa_to_mbar_gauge(s.p2, p_atm),
        pa_to_mbar_gauge(s.p1_cmd, p_atm),
        pa_to_mbar_gauge(s.p2_cmd, p_atm),
        fd
    )
}

/// Writes the samples to `path` (atomically; an existing file only with `force`).
pub fn write_csv(path: &Path, samples: &[Sample], p_atm: f64, force: bool) -> Result<(), McError> {
    write_atomically(path, force, |w| {
        writeln!(w, "{HEADER}")?;
        for s in samples {
            writeln!(w, "{}", csv_row(s, p_atm))?;
        }
        Ok(())
    })
}
