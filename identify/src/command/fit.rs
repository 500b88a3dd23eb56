//! `pouch-id fit`: its flags ([`FitArgs`]); the checks of every destination before any work
//! (fit file, posterior samples beside it, report folder); the fit ([`crate::estimate::fit`]), its
//! report ([`crate::output::report`]), posterior samples ([`crate::mcmc::posterior`]) and fit file
//! ([`crate::command::cli::fit_toml`]); and what is printed ([`FitRun::json`], [`FitRun::table`]).

use std::path::PathBuf;

use crate::command::cli::{
    FitOptions, IdError, check_file_destination, fit_table, fit_toml, run_fit, write_file,
};
use crate::estimate::fit::FitResult;
use crate::estimate::problem::FitProblem;
use crate::mcmc::posterior::{
    Posterior, check_posterior_options, posterior_file, sample_posterior,
};
use crate::output::report::write_parquet_file;

/// The flags of `pouch-id fit`.
#[derive(clap::Args, Debug, Clone)]
pub struct FitArgs {
    /// Recordings (CSV).
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// Values of the parameters not fitted, and the start of those fitted (TOML).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Parameters to fit (MODEL.md names).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "nu,damping,conductance1,conductance2"
    )]
    pub fit: Vec<String>,
    /// Fit the position channel only, even where pressures were recorded.
    #[arg(long)]
    pub position_only: bool,
    /// Inflow and outflow conductances separately (adds conductance1_out, conductance2_out
    /// for each fitted conductance).
    #[arg(long)]
    pub directional: bool,
    /// Latin-hypercube starts besides the given one.
    #[arg(long, default_value_t = 8)]
    pub starts: usize,
    /// Seed of the starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write the estimates and their uncertainty here (TOML).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also draw about N posterior samples (affine-invariant ensemble MCMC in log space;
    /// N = 4000 when omitted), written beside --out as STEM.posterior.parquet, which the
    /// fit file points at.
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "4000")]
    pub posterior: Option<usize>,
    /// Walkers of the posterior's ensemble (even, at least 4).
    #[arg(long, default_value_t = crate::mcmc::posterior::DEFAULT_WALKERS)]
    pub walkers: usize,
    /// Write overlay and profile plots and the residuals (Parquet) into this folder.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Replace an existing output.
    #[arg(long)]
    pub force: bool,
}

/// What `pouch-id fit` found: the fit, and its posterior samples with their file.
#[derive(Debug)]
pub struct FitRun {
    /// The fit.
    pub result: FitResult,
    /// The posterior samples and where they were written (with `--posterior`).
    pub posterior: Option<(Posterior, PathBuf)>,
}

impl FitArgs {
    /// The fit's options.
    fn options(&self) -> FitOptions {
        FitOptions {
            data: self.data.clone(),
            params: self.params.clone(),
            fit: self.fit.clone(),
            position_only: self.position_only,
            directional: self.directional,
            starts: self.starts,
            seed: self.seed,
        }
    }

    /// Where the outputs cannot go is known before the fit: says so before it runs. Returns the
    /// posterior samples' file (with `--posterior`).
    fn check_destinations(&self) -> Result<Option<PathBuf>, IdError> {
        let posterior_path = match (self.posterior, &self.out) {
            (None, _) => None,
            (Some(_), None) => {
                return Err(IdError::Usage(
                    "--posterior writes its samples beside the fit file: give --out FIT.toml"
                        .into(),
                ));
            }
            (Some(n), Some(o)) => {
                check_posterior_options(n, self.walkers)?;
                let p = posterior_file(o);
                if p.exists() && !self.force {
                    return Err(IdError::Exists(p.display().to_string()));
                }
                Some(p)
            }
        };
        if let Some(o) = &self.out
            && o.exists()
            && !self.force
        {
            return Err(IdError::Exists(o.display().to_string()));
        }
        if let Some(d) = &self.report
            && d.exists()
            && !d.is_dir()
        {
            return Err(IdError::Usage(format!(
                "--report {}: exists and is not a folder",
                d.display()
            )));
        }
        if let Some(o) = &self.out {
            check_file_destination(o)?;
        }
        if let Some(d) = &self.report
            && !self.force
            && d.join("residuals.parquet").exists()
        {
            return Err(IdError::Exists(
                d.join("residuals.parquet").display().to_string(),
            ));
        }
        Ok(posterior_path)
    }
}

/// Runs `pouch-id fit`: checks the destinations, fits, writes the report, draws and writes
/// `n` posterior samples into `path` (with `--posterior`), writes the fit file. `progress`
/// shows the posterior's progress on stderr.
pub fn fit_command(args: &FitArgs, progress: bool) -> Result<FitRun, IdError> {
    let posterior_path = args.check_destinations()?;
    let (problem, result) = run_fit(&args.options())?;
    if let Some(d) = &args.report {
        crate::output::report::check_report(&problem, &result, d, args.force)?;
        crate::output::report::write_report(&problem, &result, d, args.force)?;
    }
    let posterior = match (args.posterior, posterior_path) {
        (Some(n), Some(p)) => {
            let post = draw_posterior(args, n, &p, &problem, &result, progress)?;
            Some((post, p))
        }
        _ => None,
    };
    if let Some(o) = &args.out {
        let relative = posterior
            .as_ref()
            .and_then(|(_, p)| p.file_name().map(|n| n.to_string_lossy().into_owned()));
        write_file(o, &fit_toml(&result, &args.data, relative), args.force)?;
    }
    Ok(FitRun { result, posterior })
}

/// Draws about `n` posterior samples of the fit and writes them to `path` (Parquet, with
/// their provenance).
fn draw_posterior(
    args: &FitArgs,
    n: usize,
    path: &std::path::Path,
    problem: &FitProblem,
    result: &FitResult,
    progress: bool,
) -> Result<Posterior, IdError> {
    let bar = progress_bar(progress);
    let post = sample_posterior(
        problem,
        result,
        n,
        args.walkers,
        args.seed,
        |done, total| {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
        },
    )
    .map_err(IdError::Fit)?;
    bar.finish_and_clear();
    let df = post
        .frame()
        .map_err(|e| IdError::write_other(path, e.to_string()))?;
    let recordings: Vec<String> = problem.recordings.iter().map(|r| r.path.clone()).collect();
    let provenance = crate::output::provenance::provenance(
        "posterior",
        &recordings,
        serde_json::json!({
            "draws": n, "walkers": args.walkers, "seed": args.seed,
            "rng": pouch_sim::random::rng::RNG_NAME,
        }),
    );
    write_parquet_file(path, &df, &provenance, args.force)?;
    Ok(post)
}

/// A progress bar on stderr (hidden unless `show`).
fn progress_bar(show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(0);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} posterior steps (ETA {eta})",
        )
        .expect("valid template"),
    );
    pb
}

impl FitRun {
    /// One JSON object: the fit, with its posterior and the posterior's file.
    pub fn json(&self) -> String {
        let mut v = serde_json::to_value(&self.result).expect("serializes");
        if let Some((p, path)) = &self.posterior {
            v["posterior"] = serde_json::to_value(p).expect("serializes");
            v["posterior"]["file"] = path.display().to_string().into();
        }
        v.to_string()
    }

    /// The table for people: the fit, then the posterior and its file.
    pub fn table(&self) -> String {
        let mut s = fit_table(&self.result);
        if let Some((p, path)) = &self.posterior {
            s.push_str(&p.table());
            s.push_str(&format!("→ {}\n", path.display()));
        }
        s
    }
}
