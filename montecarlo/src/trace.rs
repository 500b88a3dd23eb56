//! `pouch-mc trace`: one nominal run, its time series as CSV.
//!
//! Columns `t_s,x_mm,xd_mm,p1_mbar,p2_mbar,p1_cmd_mbar,p2_cmd_mbar,fd_hat_n`: gauge pressures,
//! one row per control update (digital) or every 1 ms (continuous); `fd_hat_n` is empty where
//! the controller has no observer or is not yet enabled.

use std::path::Path;

use pouch_sim::closed_loop::{RunOutcome, Sample, Scenario, simulate};
use pouch_sim::units::{m_to_mm, pa_to_mbar_gauge};

use crate::McError;
use crate::output::write_atomically;
use crate::sweep::Sweep;
use crate::uncertainty::Uncertainty;

/// The CSV header.
pub const HEADER: &str = "t_s,x_mm,xd_mm,p1_mbar,p2_mbar,p1_cmd_mbar,p2_cmd_mbar,fd_hat_n";

/// Checks the parts of `study` a trace does not use (`[uncertainty]`, `[sweep]`), so that a
/// trace also validates the file a Monte-Carlo run or a gain map would read.
pub fn check_whole_study(study: &pouch_sim::study::Study) -> Result<(), McError> {
    Uncertainty::from_study(study).map_err(McError::Uncertainty)?;
    Sweep::from_study(study)?;
    Ok(())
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
