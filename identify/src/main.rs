//! `pouch-id`: identification of pouch-motor model parameters from step recordings.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use pouch_identify::cli::{
    FitOptions, IdError, build_problem, check_file_destination, check_parameter_name, fit_table,
    fit_toml, read_params, run_fit, write_file,
};
use pouch_identify::grid;
use pouch_identify::synth::{StepTest, step_csv};

#[derive(Parser)]
#[command(
    name = "pouch-id",
    version,
    about = "Identify pouch-motor model parameters from step recordings"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fit parameters to one or more recordings, with standard errors, correlations and
    /// profile-likelihood intervals.
    Fit {
        /// Recordings (CSV).
        #[arg(required = true)]
        data: Vec<PathBuf>,
        /// Values of the parameters not fitted, and the start of those fitted (TOML).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Parameters to fit (MODEL.md names).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "nu,damping,conductance1,conductance2"
        )]
        fit: Vec<String>,
        /// Fit the position channel only, even where pressures were recorded.
        #[arg(long)]
        position_only: bool,
        /// Inflow and outflow conductances separately (adds conductance1_out, conductance2_out
        /// for each fitted conductance).
        #[arg(long)]
        directional: bool,
        /// Latin-hypercube starts besides the given one.
        #[arg(long, default_value_t = 8)]
        starts: usize,
        /// Seed of the starts.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Write the estimates and their uncertainty here (TOML).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write overlay and profile plots and the residuals (Parquet) into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace an existing output.
        #[arg(long)]
        force: bool,
    },
    /// The article's grid search: the fit's cost and each channel's RMSE over one parameter,
    /// every other one fixed.
    Grid {
        /// Recordings (CSV).
        #[arg(required = true)]
        data: Vec<PathBuf>,
        /// The parameter (MODEL.md name).
        #[arg(long)]
        param: String,
        /// First value.
        #[arg(long)]
        from: f64,
        /// Last value (included).
        #[arg(long)]
        to: f64,
        /// Spacing.
        #[arg(long)]
        step: f64,
        /// Values of every other parameter (TOML; MODEL.md defaults otherwise).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Use the position channel only.
        #[arg(long)]
        position_only: bool,
        /// Output folder for grid.parquet and the plot (default results/grid_<param>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
    },
    /// Write a synthetic step recording made with given parameters.
    Simulate {
        /// Parameters (TOML; MODEL.md defaults otherwise).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Set points after the step, mbar gauge: P1,P2.
        #[arg(long, value_delimiter = ',', default_value = "30,350")]
        step: Vec<f64>,
        /// Record exact values instead of the sensors' noise and quantization.
        #[arg(long)]
        no_noise: bool,
        /// Length, s.
        #[arg(long, default_value_t = 3.0)]
        duration: f64,
        /// Seed of the noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing output.
        #[arg(long)]
        force: bool,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "pouch-id: error: {}",
                pouch_sim::error::excerpt(&e.to_string())
            );
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(cli: Cli) -> Result<(), IdError> {
    match cli.command {
        Command::Fit {
            data,
            params,
            fit,
            position_only,
            directional,
            starts,
            seed,
            out,
            report,
            json,
            force,
        } => {
            if let Some(o) = &out
                && o.exists()
                && !force
            {
                return Err(IdError::Exists(o.display().to_string()));
            }
            // Where the outputs cannot go is known before the fit: say so before it runs.
            if let Some(d) = &report
                && d.exists()
                && !d.is_dir()
            {
                return Err(IdError::Usage(format!(
                    "--report {}: exists and is not a folder",
                    d.display()
                )));
            }
            if let Some(o) = &out {
                check_file_destination(o)?;
            }
            if let Some(d) = &report
                && !force
                && d.join("residuals.parquet").exists()
            {
                return Err(IdError::Exists(
                    d.join("residuals.parquet").display().to_string(),
                ));
            }
            let opts = FitOptions {
                data: data.clone(),
                params,
                fit,
                position_only,
                directional,
                starts,
                seed,
            };
            let (problem, result) = run_fit(&opts)?;
            if let Some(d) = &report {
                pouch_identify::report::check_report(&problem, &result, d, force)?;
            }
            if let Some(d) = &report {
                pouch_identify::report::write_report(&problem, &result, d, force)?;
            }
            if let Some(o) = &out {
                write_file(o, &fit_toml(&problem, &result, &data), force)?;
            }
            if json {
                println!("{}", serde_json::to_string(&result).expect("serializes"));
            } else {
                print!("{}", fit_table(&result));
            }
            Ok(())
        }
        Command::Grid {
            data,
            param,
            from,
            to,
            step,
            params,
            position_only,
            out,
            json,
            force,
        } => {
            check_parameter_name("--param", &param)?;
            let values = grid::grid_values(from, to, step)?;
            let out = out.unwrap_or_else(|| PathBuf::from("results").join(format!("grid_{param}")));
            let opts = FitOptions {
                data,
                params,
                fit: vec![param.clone()],
                position_only,
                directional: false,
                starts: 0,
                seed: 0,
            };
            let problem = build_problem(&opts)?;
            let points = grid::run_grid(&problem, &values);
            let recordings: Vec<String> =
                problem.recordings.iter().map(|r| r.path.clone()).collect();
            grid::write_grid(&out, &param, &points, problem.len(), &recordings, force)?;
            if json {
                println!(
                    "{}",
                    serde_json::json!({
                        "param": param,
                        "out": out.display().to_string(),
                        "best": grid::best(&points).map(|b| b.value),
                        "warnings": grid::warnings(&param, &points, problem.len()),
                        "points": points,
                    })
                );
            } else {
                print!("{}", grid::grid_table(&param, &points, problem.len()));
                println!("→ {}", out.display());
            }
            Ok(())
        }
        Command::Simulate {
            params,
            step,
            no_noise,
            duration,
            seed,
            out,
            force,
        } => {
            if step.len() != 2 || step.iter().any(|v| !v.is_finite()) {
                return Err(IdError::Usage(format!(
                    "--step takes two set points P1,P2 in mbar, got {step:?}"
                )));
            }
            if !(duration > 0.5 && duration.is_finite()) {
                return Err(IdError::Usage(format!(
                    "--duration must exceed the step time 0.5 s, got {duration}"
                )));
            }
            // One row per 10 ms: a day is 8.6 million rows; beyond that is a typo, not a test.
            if duration > 86_400.0 {
                return Err(IdError::Usage(format!(
                    "--duration is at most 86400 s (one day), got {duration}"
                )));
            }
            // A set point below vacuum or beyond the regulators' range is a typo too.
            if step.iter().any(|&p| !(-1000.0..=9000.0).contains(&p)) {
                return Err(IdError::Usage(format!(
                    "--step set points must be within -1000..9000 mbar gauge (vacuum to the \
                     regulators' range), got {step:?}"
                )));
            }
            check_file_destination(&out)?;
            let plant = read_params(params.as_deref())?
                .resolve()
                .map_err(|e| IdError::Usage(e.to_string()))?;
            let test = StepTest {
                step_mbar: [step[0], step[1]],
                duration,
                noise: !no_noise,
                seed,
                ..StepTest::default()
            };
            let csv = step_csv(&plant, &test).map_err(|t| {
                IdError::Fit(format!("the simulation stopped being finite at t = {t} s"))
            })?;
            write_file(&out, &csv, force)
        }
    }
}
