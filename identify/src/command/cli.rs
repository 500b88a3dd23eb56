//! The commands of `pouch-id`, over the library (argument structs live in `main.rs`).

use std::path::{Path, PathBuf};

use pouch_sim::model::params::PlantParams;

use crate::estimate::fit::{FitResult, ParamResult, fit};
use crate::estimate::problem::{FitProblem, FitSpec, default_bounds};
use crate::recording::data::{DataError, read_recording};
use pouch_sim::config::fit_file::{FitCombination, FitFile, FitSection};

/// Errors of `pouch-id`: user errors (exit 2) and failures (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum IdError {
    /// A recording that cannot be used.
    #[error(transparent)]
    Data(#[from] DataError),
    /// Bad arguments or parameter files.
    #[error("{0}")]
    Usage(String),
    /// An existing output.
    #[error("{0}: exists already; pass --force to replace it")]
    Exists(String),
    /// The model could not be simulated at any start.
    #[error("{0}")]
    Fit(String),
    /// Writing failed.
    #[error("{path}: cannot write: {message}")]
    Write {
        /// File.
        path: String,
        /// Why.
        message: String,
        /// Whether the user can fix it (permission, a missing folder, …): exit status 2.
        users: bool,
    },
}

impl IdError {
    /// Exit status.
    pub fn exit_code(&self) -> u8 {
        match self {
            IdError::Write { users: true, .. } => 2,
            IdError::Write { .. } | IdError::Fit(_) => 1,
            _ => 2,
        }
    }

    /// A write to `path` that failed with `e`.
    pub fn write_io(path: &Path, e: &std::io::Error) -> Self {
        IdError::Write {
            path: path.display().to_string(),
            message: e.to_string(),
            users: pouch_sim::output::files::io_error_is_users(e.kind()),
        }
    }

    /// A write to `path` that failed for a reason other than the file system's (encoding).
    pub fn write_other(path: &Path, message: String) -> Self {
        IdError::Write {
            path: path.display().to_string(),
            message,
            users: false,
        }
    }
}

/// Reads `--params`: MODEL.md names at top level (a `[fit]` table, as in a fit file, is
/// ignored) or in a `[plant]` table.
pub fn read_params(path: Option<&Path>) -> Result<PlantParams, IdError> {
    let Some(path) = path else {
        return Ok(PlantParams::default());
    };
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| IdError::Usage(format!("{name}: cannot read: {e}")))?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| {
        IdError::Usage(format!(
            "{name}: {}",
            pouch_sim::config::toml_error::at_key(&text, &e)
        ))
    })?;
    table.remove("fit");
    // Either bare parameters or a [plant] table (as `fit --out` writes), not both: a key beside
    // the table would otherwise be dropped without a word.
    let table = match table.remove("plant") {
        Some(toml::Value::Table(t)) => {
            if let Some(key) = table.keys().next() {
                return Err(IdError::Usage(format!(
                    "{name}: `{key}` is outside the [plant] table; put it inside [plant]"
                )));
            }
            t
        }
        Some(other) => {
            return Err(IdError::Usage(format!(
                "{name}: `plant` must be a table of parameters, got {}",
                other.type_str()
            )));
        }
        None => table,
    };
    let p: PlantParams = table.try_into().map_err(|e: toml::de::Error| {
        IdError::Usage(format!("{name}: {}", e.to_string().trim_end()))
    })?;
    p.resolve()
        .map_err(|e| IdError::Usage(format!("{name}: {e}")))?;
    Ok(p)
}

/// Refuses, before any work, a file path that cannot be written: a folder, or one whose folder
/// does not exist (user errors).
pub fn check_file_destination(path: &Path) -> Result<(), IdError> {
    match pouch_sim::output::files::destination_problem(path) {
        Some(problem) => Err(IdError::Usage(problem)),
        None => Ok(()),
    }
}

/// Writes `text` to `path` unless it exists and not `force` (also one that appears meanwhile);
/// whole or not at all ([`pouch_sim::output::staging::write_file`]).
pub fn write_file(path: &Path, text: &str, force: bool) -> Result<(), IdError> {
    if path.exists() && !force {
        return Err(IdError::Exists(path.display().to_string()));
    }
    pouch_sim::output::staging::write_file(path, force, |w| w.write_all(text.as_bytes())).map_err(
        |e| {
            if e.source.kind() == std::io::ErrorKind::AlreadyExists && !force {
                IdError::Exists(path.display().to_string())
            } else {
                e.into()
            }
        },
    )
}

/// Options of `fit`.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Recordings.
    pub data: Vec<PathBuf>,
    /// Base parameters.
    pub params: Option<PathBuf>,
    /// Names to fit.
    pub fit: Vec<String>,
    /// Fit the position channel only.
    pub position_only: bool,
    /// Fit inflow and outflow conductances separately: each fitted `conductanceN` brings
    /// `conductanceN_out` (starting at the inflow value).
    pub directional: bool,
    /// Latin-hypercube starts besides the given one.
    pub starts: usize,
    /// Seed of the starts.
    pub seed: u64,
}

impl FitOptions {
    /// `pouch-id fit`'s defaults for recordings `data`: the four default parameters
    /// (`nu, damping, conductance1, conductance2`) from MODEL.md values, pressures used where
    /// recorded, one conductance per line, 8 Latin-hypercube starts with seed 1.
    pub fn new(data: Vec<PathBuf>) -> Self {
        Self {
            data,
            params: None,
            fit: ["nu", "damping", "conductance1", "conductance2"]
                .map(String::from)
                .to_vec(),
            position_only: false,
            directional: false,
            starts: 8,
            seed: 1,
        }
    }
}

/// Refuses a parameter name that `PlantParams` does not know, naming the option it came from.
pub fn check_parameter_name(option: &str, name: &str) -> Result<(), IdError> {
    if PlantParams::NAMES.contains(&name) {
        Ok(())
    } else {
        Err(IdError::Usage(format!(
            "{option}: unknown parameter `{name}`; known: {}",
            PlantParams::NAMES.join(", ")
        )))
    }
}

/// The problem `opts` describe.
pub fn build_problem(opts: &FitOptions) -> Result<FitProblem, IdError> {
    let base = read_params(opts.params.as_deref())?;
    let plant = base.resolve().map_err(|e| IdError::Usage(e.to_string()))?;
    let recordings = opts
        .data
        .iter()
        .map(|p| read_recording(p, &plant))
        .collect::<Result<Vec<_>, _>>()?;
    let mut names = opts.fit.clone();
    if opts.directional {
        for line in ["conductance1", "conductance2"] {
            let out = format!("{line}_out");
            if names.iter().any(|n| n == line) && !names.contains(&out) {
                names.push(out);
            }
        }
    }
    let mut base = base;
    for (line, given) in [
        ("conductance1", base.conductance1_out.is_some()),
        ("conductance2", base.conductance2_out.is_some()),
    ] {
        // The outflow conductance starts where the inflow one is, unless given.
        let out = format!("{line}_out");
        if names.contains(&out)
            && !given
            && let Some(v) = base.value(line)
        {
            base.set(&out, v)
                .map_err(|e| IdError::Usage(e.to_string()))?;
        }
    }
    let mut lower = Vec::new();
    let mut upper = Vec::new();
    for (i, name) in names.iter().enumerate() {
        if names[..i].contains(name) {
            return Err(IdError::Usage(format!("--fit: `{name}` is named twice")));
        }
        if name == "pouches" {
            return Err(IdError::Usage(
                "`pouches` is a count and cannot be fitted".into(),
            ));
        }
        check_parameter_name("--fit", name)?;
        let v = base.value(name).ok_or_else(|| {
            IdError::Usage(format!(
                "--fit: `{name}` has no value: the --params do not resolve"
            ))
        })?;
        let (lo, hi) = default_bounds(name, v);
        lower.push(lo);
        upper.push(hi);
    }
    let spec = FitSpec {
        names,
        base,
        lower,
        upper,
    };
    Ok(FitProblem::new(recordings, spec, !opts.position_only))
}

/// Runs the fit.
pub fn run_fit(opts: &FitOptions) -> Result<(FitProblem, FitResult), IdError> {
    let problem = build_problem(opts)?;
    let result = fit(&problem, opts.starts, opts.seed)
        // Every start failing is the data's or the parameters' doing (a set point or a
        // recorded state the model cannot follow): the user's to fix, exit status 2.
        .map_err(|e| {
            IdError::Usage(format!(
                "no start could be simulated: {e}; check the recordings' values and --params"
            ))
        })?;
    Ok((problem, result))
}

/// The fit file of result `r` of recordings `sources` ([`FitFile`]: estimates at top level,
/// uncertainty in `[fit]`, covariance in natural units), pointing at `posterior` samples if
/// given (a path relative to the fit file).
pub fn fit_file(r: &FitResult, sources: &[PathBuf], posterior: Option<String>) -> FitFile {
    let each = |f: &dyn Fn(&ParamResult) -> f64| r.parameters.iter().map(f).collect::<Vec<_>>();
    FitFile {
        estimates: r
            .parameters
            .iter()
            .map(|p| (p.name.clone(), p.estimate))
            .collect(),
        fit: FitSection {
            names: r.parameters.iter().map(|p| p.name.clone()).collect(),
            std_error: each(&|p| p.std_error),
            ci95_low: each(&|p| p.ci95[0]),
            ci95_high: each(&|p| p.ci95[1]),
            identifiable: r.parameters.iter().map(|p| p.identifiable).collect(),
            verdict: r
                .parameters
                .iter()
                .map(|p| p.verdict.id().to_string())
                .collect(),
            reduced_chi2: r.reduced_chi2,
            variance_scale: r.variance_scale,
            covariance: r
                .parameters
                .iter()
                .enumerate()
                .map(|(a, pa)| {
                    r.parameters
                        .iter()
                        .enumerate()
                        .map(|(b, pb)| r.correlation[a][b] * pa.std_error * pb.std_error)
                        .collect()
                })
                .collect(),
            log_covariance: r.log_covariance.clone(),
            posterior,
            sources: sources.iter().map(|p| p.display().to_string()).collect(),
            combinations: r
                .combinations
                .iter()
                .map(|c| FitCombination {
                    of: c.of.clone(),
                    exponent: c.exponent,
                    value: c.value,
                    relative_std_error: c.relative_std_error,
                })
                .collect(),
        },
    }
}

/// `fit.toml`'s text ([`fit_file`]).
pub fn fit_toml(r: &FitResult, sources: &[PathBuf], posterior: Option<String>) -> String {
    fit_file(r, sources, posterior).to_toml()
}

/// The table printed by `fit`.
pub fn fit_table(r: &FitResult) -> String {
    let mut s = format!(
        "{:<14}{:>14}{:>14}{:>30}  {}\n",
        "parameter", "estimate", "std error", "95 % profile interval", "verdict"
    );
    for p in &r.parameters {
        let ci = format!(
            "[{}{:.4e}, {:.4e}{}]",
            if p.ci95_closed[0] { "" } else { "≤" },
            p.ci95[0],
            p.ci95[1],
            if p.ci95_closed[1] { "" } else { "≥" }
        );
        let verdict = p.verdict_with_note();
        s.push_str(&format!(
            "{:<14}{:>14.5e}{:>14.3e}{:>30}  {}\n",
            p.name, p.estimate, p.std_error, ci, verdict
        ));
    }
    for c in &r.combinations {
        s.push_str(&format!(
            "determined: {} = {:.5e} (± {:.2} %, one standard error)\n",
            c.expression,
            c.value,
            100.0 * c.relative_std_error
        ));
    }
    s.push_str(&format!(
        "\nreduced χ² {:.3} over {} residuals, residual lag-1 autocorrelation {:.2}: intervals use variance scale {:.2}\n{} starts converged, {} at the best cost\n",
        r.reduced_chi2,
        r.residuals,
        r.residual_autocorrelation,
        r.variance_scale,
        r.starts,
        r.starts_at_best
    ));
    if let Some(w) = r.interval_widening.iter().copied().reduce(f64::max)
        && w > 1.0 + 1e-9
    {
        s.push_str(&format!(
            "quantized channels' correlated rounding errors widen the intervals by ×{}\n",
            r.interval_widening
                .iter()
                .zip(&r.parameters)
                .map(|(w, p)| format!("{w:.2} ({})", p.name))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    for w in &r.warnings {
        s.push_str(&format!("warning: {w}\n"));
    }
    for (ch, v) in &r.channel_rmse {
        s.push_str(&format!("RMSE {ch} = {v:.5}\n"));
    }
    // Rows named, columns numbered as the rows: names are too long for column heads.
    let width = r.parameters.iter().map(|p| p.name.len()).max().unwrap_or(0) + 6;
    s.push_str(&format!(
        "correlation:\n  {:<width$}{}\n",
        "",
        (1..=r.parameters.len())
            .map(|i| format!("{:>7}", format!("[{i}]")))
            .collect::<String>()
    ));
    for (i, (row, p)) in r.correlation.iter().zip(&r.parameters).enumerate() {
        s.push_str(&format!(
            "  {:<width$}{}\n",
            format!("[{}] {}", i + 1, p.name),
            row.iter()
                .map(|v| format!("{:>7}", format!("{v:+.3}")))
                .collect::<String>()
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::IdError;
    use std::io::{Error, ErrorKind};
    use std::path::Path;

    #[test]
    fn a_write_the_user_can_fix_exits_2_a_machine_failure_1() {
        let path = Path::new("fit.toml");
        let io = |kind| IdError::write_io(path, &Error::from(kind)).exit_code();
        assert_eq!(io(ErrorKind::PermissionDenied), 2);
        assert_eq!(io(ErrorKind::NotFound), 2);
        assert_eq!(io(ErrorKind::StorageFull), 1);
        assert_eq!(IdError::write_other(path, "png".into()).exit_code(), 1);
    }
}
