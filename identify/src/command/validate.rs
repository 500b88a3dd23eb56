//! `pouch-id validate`: a fitted model against held-out recordings as a command — its flags
//! ([`ValidateArgs`]), the checks of the report folder before any work, the validation
//! ([`crate::estimate::validate`]) and its overlays ([`crate::output::report::write_overlays`]).

use std::path::PathBuf;

use crate::command::cli::IdError;
use crate::estimate::validate::{Validation, fitted_params, held_out_problem, validate};
use crate::output::report::{overlay_files, write_overlays};

/// The flags of `pouch-id validate`.
#[derive(clap::Args, Debug, Clone)]
pub struct ValidateArgs {
    /// The fit file (`pouch-id fit --out`).
    pub fit: PathBuf,
    /// Held-out recordings (CSV).
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// Values of the parameters not in the fit file (TOML; MODEL.md defaults otherwise).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Use the position channel only.
    #[arg(long)]
    pub position_only: bool,
    /// Write measured-vs-simulated overlays (PNG, SVG) into this folder.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Replace existing overlays.
    #[arg(long)]
    pub force: bool,
}

/// Runs `pouch-id validate`: reads the fit and the held-out recordings, refuses a report
/// folder that cannot take the overlays, validates, and draws the overlays (with `--report`).
pub fn validate_command(args: &ValidateArgs) -> Result<Validation, IdError> {
    let base = fitted_params(&args.fit, args.params.as_deref())?;
    let problem = held_out_problem(base, &args.data, args.position_only)?;
    if let Some(d) = &args.report {
        if d.exists() && !d.is_dir() {
            return Err(IdError::Usage(format!(
                "--report {}: exists and is not a folder",
                d.display()
            )));
        }
        if !args.force
            && let Some(f) = overlay_files(&problem, d).into_iter().find(|f| f.exists())
        {
            return Err(IdError::Exists(f.display().to_string()));
        }
    }
    let (v, sims) = validate(&problem, &args.fit)?;
    if let Some(d) = &args.report {
        let folder = crate::output::folder::OutFolder::open(d)?;
        let p_atm = problem
            .spec
            .base
            .resolve()
            .map_err(|e| IdError::Usage(e.to_string()))?
            .p_atm;
        let mut set = folder.staging();
        write_overlays(&problem, &sims, p_atm, &mut set)?;
        folder.commit(set)?;
    }
    Ok(v)
}
